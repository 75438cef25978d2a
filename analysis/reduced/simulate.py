"""Time-domain simulation of the reduced (no-slip) model from rest.

Hybrid integration with fixed-step RK4 in stance and the exact ballistic solution
in flight; events (brake at the impulse limit, lift-off when lambda_N < 0,
touchdown, torque resume) are located by bisection on the step length. The
flywheel is a free rotor until the torque resumes by sim_plant.physics.rules
(shared with the full model): at touchdown (the paper's; pause_s after a brake no
flight followed) or pause_s after the brake (the robot's). While the torque is
on in flight the body receives -T as well.

A brake whose impulse would push the contact point into the ground (eq. 6 fails)
is the locked impact of sim_plant.physics.rules (FAILED_LOCKED: flywheel and body
locked with the ground impulse, angular momentum about the contact point kept),
as in the full model; failed_brake="sequential" keeps the rule used before issue
26 (eqs. 8-9, then eq. 5 on the body alone; see rules' docstring).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import numpy.typing as npt
from numba import njit, prange

from analysis.reduced.params import TABLE_I, Params
from analysis.reduced.shapes import OffsetDisc, ReducedShape, contact
from analysis.reduced.stance import Vec, brake_event, normal_force, stance_terms, touchdown_rate
from sim_plant.physics import metrics as M
from sim_plant.physics import rules as R

RESUME_TOUCHDOWN, RESUME_PAUSE = R.RESUME_TOUCHDOWN, R.RESUME_PAUSE
FAILED_LOCKED, FAILED_SEQUENTIAL = R.FAILED_LOCKED, R.FAILED_SEQUENTIAL
_MAX_BRAKES = 20000
_MAX_LATE = 8192  # brakes kept for the second-half window
# status, then sim_plant.physics.metrics.WINDOW_KEYS (7), then hops, brakes in the 2nd half
NSTAT = 10


@njit(cache=True)
def interleave(n: int) -> npt.NDArray[np.int64]:
    """Index order that spreads neighbouring (similar-cost) items over prange's static chunks."""
    out = np.empty(n, dtype=np.int64)
    half = (n + 1) // 2
    for q in range(n):
        out[q] = 2 * q if q < half else 2 * (q - half) + 1
    return out


@njit(cache=True)
def _stance_rhs(sh, P, T, phi, w):
    sx, sy, rho, drho = contact(sh, phi)
    acc = stance_terms(sh, P, phi, w, T)[0]
    return sy * w, w, acc  # dx, dphi, dw


@njit(cache=True)
def _advance(sh, P, mode, T, s, h, o):
    """Advance state s = [x, y, phi, vx, vy, w, wR] by h [s] into o (mode 0 stance, 1 flight)."""
    I = P[1]
    IR = P[2]
    g = P[3]
    if mode == 0:
        x, ph, w = s[0], s[2], s[5]
        a1, b1, c1 = _stance_rhs(sh, P, T, ph, w)
        a2, b2, c2 = _stance_rhs(sh, P, T, ph + 0.5 * h * b1, w + 0.5 * h * c1)
        a3, b3, c3 = _stance_rhs(sh, P, T, ph + 0.5 * h * b2, w + 0.5 * h * c2)
        a4, b4, c4 = _stance_rhs(sh, P, T, ph + h * b3, w + h * c3)
        o[0] = x + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        o[2] = ph + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        o[5] = w + h / 6.0 * (c1 + 2.0 * c2 + 2.0 * c3 + c4)
        sx, sy, rho, drho = contact(sh, o[2])
        o[1] = -sy
        o[3] = sy * o[5]
        o[4] = -sx * o[5]
    else:
        o[0] = s[0] + s[3] * h
        o[1] = s[1] + s[4] * h - 0.5 * g * h * h
        o[2] = s[2] + s[5] * h - 0.5 * T / I * h * h
        o[3] = s[3]
        o[4] = s[4] - g * h
        o[5] = s[5] - T / I * h
    o[6] = s[6] + T / IR * h


@njit(cache=True)
def _events(sh, P, mode, T, o, k, dz_lim, brake_armed):
    """Bit mask of events at state o: 1 brake, 2 lift-off, 4 touchdown."""
    ev = 0
    if brake_armed and k * (o[6] - o[5]) >= dz_lim:
        ev |= 1
    if mode == 0:
        if normal_force(sh, P, o[2], o[5], T) < 0.0:
            ev |= 2
    else:
        if o[1] + contact(sh, o[2])[1] <= 0.0:
            ev |= 4
    return ev


@njit(cache=True)
def run(sh: Vec, P: Vec, T_set: float, dz_lim: float, duration: float, dt: float, resume: int, pause: float,
        decim: int, traj: Vec, brakes: Vec, stats: Vec, s0: Vec, mode0: int,
        failed: int = FAILED_LOCKED) -> int:
    """Simulate from rest (or from s0 if s0[0] is finite); fills traj rows
    [t, x, y, phi, mode, torque_on] and brakes rows [t, dzeta, phi-, dphi-, took_off].

    s0 = [x, y, phi, vx, vy, w, wR] with mode0 (0 stance, 1 flight) starts a run just
    after a brake (torque off until it resumes). resume: RESUME_TOUCHDOWN or
    RESUME_PAUSE; failed: FAILED_LOCKED or FAILED_SEQUENTIAL (sim_plant.physics.rules).

    Returns the number of trajectory rows written. stats (NSTAT) gets status
    (0 ok, 1 too many events), the window metrics of sim_plant.physics.metrics
    (WINDOW_KEYS), hops (brakes followed by a flight of >= MIN_FLIGHT_S) and the
    brakes of the second half: the one definition shared with the full model and HIL.
    """
    I = P[1]
    IR = P[2]
    k = I * IR / (I + IR)
    s = np.zeros(7)
    o = np.zeros(7)
    sx, sy, rho, drho = contact(sh, 0.0)
    s[1] = -sy
    mode = 0
    torque_on = True
    t_resume = math.inf
    if math.isfinite(s0[0]):
        for i in range(7):
            s[i] = s0[i]
        mode = mode0
        torque_on = False
        t_resume = pause
    t = 0.0
    t_mid = 0.5 * duration
    x_mid = math.nan
    imp2 = 0.0
    nb2 = 0
    hops = 0
    nbr = 0
    late_t = np.empty(_MAX_LATE)
    late_x = np.empty(_MAX_LATE)
    late_i = np.empty(_MAX_LATE)
    n_all = 0
    flew = False
    t_lift = t if mode == 1 else math.inf
    flew_since = mode == 1  # a flight started since the last brake (rules.torque_resumes)
    nrow = 0
    step = 0
    n_events = 0
    status = 0
    max_events = 200 * int(duration / dt + 1)
    while t < duration:
        if not torque_on and t < t_resume < t + dt:
            h = t_resume - t
        else:
            h = min(dt, duration - t)
        if math.isnan(x_mid) and t + h >= t_mid:
            h = max(t_mid - t, 0.0)
        Tn = T_set if torque_on else 0.0
        _advance(sh, P, mode, Tn, s, h, o)
        ev = _events(sh, P, mode, Tn, o, k, dz_lim, torque_on or mode == 1)
        if ev != 0 and h > 0.0:
            lo = 0.0
            hi = h
            for _ in range(48):
                mid = 0.5 * (lo + hi)
                _advance(sh, P, mode, Tn, s, mid, o)
                if _events(sh, P, mode, Tn, o, k, dz_lim, torque_on or mode == 1) != 0:
                    hi = mid
                else:
                    lo = mid
            h = hi
            _advance(sh, P, mode, Tn, s, h, o)
            ev = _events(sh, P, mode, Tn, o, k, dz_lim, torque_on or mode == 1)
        for i in range(7):
            s[i] = o[i]
        t += h
        if math.isnan(x_mid) and t >= t_mid:
            x_mid = s[0]
        if ev != 0:
            n_events += 1
            if n_events > max_events:
                status = 1
                break
        if mode == 1 and t - t_lift >= M.MIN_FLIGHT_S - 1e-9:
            flew = True
        if ev & 4:
            t_lift = math.inf
            s[5] = touchdown_rate(sh, P, s[2], s[3], s[4], s[5])
            sx, sy, rho, drho = contact(sh, s[2])
            s[1] = -sy
            s[3] = sy * s[5]
            s[4] = -sx * s[5]
            mode = 0
        elif ev & 1:
            phi_b = s[2]
            w_old = s[5]
            dzeta, took_off, at_once = brake_event(sh, P, mode, s, failed)
            if nbr < brakes.shape[0]:
                brakes[nbr, 0] = t
                brakes[nbr, 1] = dzeta
                brakes[nbr, 2] = phi_b
                brakes[nbr, 3] = w_old
                brakes[nbr, 4] = 1.0 if took_off else 0.0
                nbr += 1
            if n_all > 0 and flew:
                hops += 1
            n_all += 1
            flew = False
            if t >= t_mid:
                imp2 += dzeta
                if nb2 < _MAX_LATE:
                    late_t[nb2] = t
                    late_x[nb2] = s[0]
                    late_i[nb2] = dzeta
                    nb2 += 1
                else:
                    status = 1
            torque_on = at_once and resume == RESUME_TOUCHDOWN
            t_resume = t + pause
            flew_since = took_off
            if took_off and mode == 0:
                mode = 1
                t_lift = t
        elif ev & 2:
            mode = 1
            t_lift = t
            flew_since = True
        # times shifted by the brake's: t >= t_resume is since_brake >= pause
        if not torque_on and R.torque_resumes(resume, t, t_resume, flew_since, mode == 1):
            torque_on = True
        if decim > 0 and step % decim == 0 and nrow < traj.shape[0]:
            traj[nrow, 0] = t
            traj[nrow, 1] = s[0]
            traj[nrow, 2] = s[1]
            traj[nrow, 3] = s[2]
            traj[nrow, 4] = mode
            traj[nrow, 5] = 1.0 if torque_on else 0.0
            nrow += 1
        step += 1
    if mode == 1 and t - t_lift >= M.MIN_FLIGHT_S - 1e-9:
        flew = True
    if n_all > 0 and flew:
        hops += 1
    w = np.zeros(M.N_WINDOW)
    M.window_metrics(late_t, late_x, late_i, nb2, t_mid, x_mid, t, s[0], w)
    stats[0] = status
    for j in range(M.N_WINDOW):
        stats[1 + j] = w[j]
    stats[8] = hops
    stats[9] = nb2
    return nrow if decim > 0 else nbr


@njit(cache=True, parallel=True)
def run_batch(sh: Vec, P: Vec, T: Vec, dz: Vec, duration: float, dt: float, resume: int, pause: float,
              failed: int = FAILED_LOCKED) -> Vec:
    """Many runs in parallel; returns stats (N x NSTAT). failed: FAILED_LOCKED or FAILED_SEQUENTIAL."""
    n = T.shape[0]
    out = np.zeros((n, NSTAT))
    order = interleave(n)
    for q in prange(n):
        i = order[q]
        traj = np.zeros((1, 6))
        brakes = np.zeros((1, 5))
        st = np.zeros(NSTAT)
        s0 = np.full(7, math.nan)
        run(sh, P, T[i], dz[i], duration, dt, resume, pause, 0, traj, brakes, st, s0, 0, failed)
        for j in range(NSTAT):
            out[i, j] = st[j]
    return out


def _metrics(st, duration_s):
    out = {"status": "ok" if st[0] == 0 else "too many events (chattering contact)"}
    for j, key in enumerate(M.WINDOW_KEYS):
        out[key] = float(st[1 + j])
    out["window_cycles"] = int(st[5])
    out["hops"] = int(st[8])
    out["brakes_second_half"] = int(st[9])
    return out


def _check(T_Nm, dz_Nms, duration_s, dt_s, resume, pause_s, failed_brake="locked"):
    for name, v in (("flywheel_torque_Nm", T_Nm), ("impulse_limit_Nms", dz_Nms), ("duration_s", duration_s),
                    ("dt_s", dt_s), ("pause_s", pause_s)):
        if not np.all(np.isfinite(v)):
            raise ValueError("%s must be finite, got %r" % (name, v))
    if np.any(np.asarray(T_Nm) <= 0.0) or np.any(np.asarray(T_Nm) > 10.0):
        raise ValueError("flywheel_torque_Nm must be in (0, 10] Nm, got %r" % (T_Nm,))
    if np.any(np.asarray(dz_Nms) <= 0.0) or np.any(np.asarray(dz_Nms) > 1.0):
        raise ValueError("impulse_limit_Nms must be in (0, 1] Nms, got %r" % (dz_Nms,))
    if not (0.0 < duration_s <= 3600.0):
        raise ValueError("duration_s must be in (0, 3600] s, got %r" % (duration_s,))
    if not (0.0 < dt_s <= 1e-2):
        raise ValueError("dt_s must be in (0, 0.01] s, got %r" % (dt_s,))
    if resume not in ("touchdown", "pause"):
        raise ValueError("resume must be 'touchdown' or 'pause', got %r" % (resume,))
    if pause_s < 0.0:
        raise ValueError("pause_s must be >= 0 s, got %r" % (pause_s,))
    if failed_brake not in R.FAILED_BRAKE_NAMES:
        raise ValueError("failed_brake must be one of %s, got %r" % (", ".join(R.FAILED_BRAKE_NAMES), failed_brake))


def simulate_reduced(flywheel_torque_Nm: float, impulse_limit_Nms: float, duration_s: float = 20.0,
                     resume: str = "touchdown", pause_s: float = 0.1, dt_s: float = 2e-4,
                     shape: ReducedShape | None = None, params: Params | None = None, trajectory: bool = False,
                     decimate: int = 5, failed_brake: str = "locked") -> dict[str, Any]:
    """One run from rest; metrics over the second half of the run.

    failed_brake: "locked" (default) or "sequential", the rule for a brake that does
    not lift off (sim_plant.physics.rules).

    flywheel_torque_Nm is the flywheel torque [Nm]. Returns the figures of merit of
    sim_plant.physics.metrics (mean_speed_m_per_s, impulse_per_distance_Ns, hops,
    gait_period_s, the window), and with trajectory=True arrays
    t_s, x_m, y_m, phi_rad, mode (0 stance, 1 flight), torque_on, brake_t_s, brake_dzeta_Nms.
    """
    _check(flywheel_torque_Nm, impulse_limit_Nms, duration_s, dt_s, resume, pause_s, failed_brake)
    sh = (shape or OffsetDisc()).vector
    P = (params or TABLE_I).as_array()
    n_steps = int(duration_s / dt_s) + 1
    rows = n_steps // decimate + 2 if trajectory else 1
    traj = np.zeros((rows, 6))
    brakes = np.zeros((_MAX_BRAKES if trajectory else 1, 5))
    st = np.zeros(NSTAT)
    n = run(sh, P, float(flywheel_torque_Nm), float(impulse_limit_Nms), float(duration_s), float(dt_s),
            RESUME_PAUSE if resume == "pause" else RESUME_TOUCHDOWN, float(pause_s),
            decimate if trajectory else 0, traj, brakes, st, np.full(7, np.nan), 0,
            R.FAILED_BRAKE_NAMES[failed_brake])
    out = _metrics(st, duration_s)
    out.update(model="reduced", flywheel_torque_Nm=float(flywheel_torque_Nm), impulse_limit_Nms=float(impulse_limit_Nms),
               duration_s=float(duration_s), resume=resume, failed_brake=failed_brake)
    if trajectory:
        nb = int(np.count_nonzero(brakes[:, 0] > 0.0))
        out.update(t_s=traj[:n, 0], x_m=traj[:n, 1], y_m=traj[:n, 2], phi_rad=traj[:n, 3],
                   mode=traj[:n, 4].astype(np.int8), torque_on=traj[:n, 5].astype(np.int8),
                   brake_t_s=brakes[:nb, 0], brake_dzeta_Nms=brakes[:nb, 1],
                   brake_took_off=brakes[:nb, 4].astype(bool))
    return out


def simulate_reduced_batch(flywheel_torque_Nm: npt.ArrayLike, impulse_limit_Nms: npt.ArrayLike,
                           duration_s: float = 20.0, resume: str = "touchdown", pause_s: float = 0.1,
                           dt_s: float = 2e-4, shape: ReducedShape | None = None,
                           params: Params | None = None, failed_brake: str = "locked") -> dict[str, npt.NDArray[Any]]:
    """Parallel runs from rest; returns a dict of arrays (same metric names as simulate_reduced)."""
    T = np.ascontiguousarray(flywheel_torque_Nm, dtype=float).ravel()
    dz = np.ascontiguousarray(impulse_limit_Nms, dtype=float).ravel()
    if T.shape != dz.shape:
        raise ValueError("torque and impulse-limit arrays differ in length: %d vs %d" % (T.size, dz.size))
    if T.size:
        _check(T, dz, duration_s, dt_s, resume, pause_s, failed_brake)
    sh = (shape or OffsetDisc()).vector
    P = (params or TABLE_I).as_array()
    st = run_batch(sh, P, T, dz, float(duration_s), float(dt_s),
                   RESUME_PAUSE if resume == "pause" else RESUME_TOUCHDOWN, float(pause_s),
                   R.FAILED_BRAKE_NAMES[failed_brake])
    rows = [_metrics(r, duration_s) for r in st]
    keys = ("mean_speed_m_per_s", "impulse_per_distance_Ns", "hops", "gait_period_s")
    res = {k: np.array([r[k] for r in rows], dtype=float) for k in keys}
    res["status_ok"] = st[:, 0] == 0
    return res


def simulate(model: str = "reduced", flywheel_torque_Nm: float = 0.384, impulse_limit_Nms: float = 0.059,
             duration_s: float = 20.0, resume: str = "touchdown", pause_s: float = 0.1, dt_s: float = 2e-4,
             trajectory: bool = False, **kw: Any) -> dict[str, Any]:
    """Run one simulation from rest with model 'reduced' or 'full' (sim_plant.physics).

    flywheel_torque_Nm: torque at the flywheel (the paper's model; the experiment's
    0.16 Nm motor torque is 0.384 Nm here). Both models report the metrics of
    sim_plant.physics.metrics under the same keys.
    """
    if model == "reduced":
        return simulate_reduced(flywheel_torque_Nm, impulse_limit_Nms, duration_s, resume, pause_s, dt_s,
                                trajectory=trajectory, **kw)
    if model == "full":
        return _simulate_full(flywheel_torque_Nm, impulse_limit_Nms, duration_s, resume, pause_s, dt_s, **kw)
    raise ValueError("model must be 'reduced' or 'full', got %r" % (model,))


def _simulate_full(T, dz, duration_s, resume, pause_s, dt_s, params=None, mu=None):
    """The full model (sim_plant.physics) from rest; mu (None: params' or Table I's) sets its friction."""
    _check(T, dz, duration_s, dt_s, resume, pause_s)
    from sim_plant.physics import RobotParams, simulate_batch
    params = params if params is not None else RobotParams()
    params = params if mu is None else dataclasses.replace(params, mu=float(mu))
    res = simulate_batch(np.array([float(T)]), np.array([float(dz)]), duration_s=float(duration_s),
                         dt_s=float(dt_s), pause_s=float(pause_s), resume=resume, params=params)
    out = {"model": "full", "flywheel_torque_Nm": float(T), "impulse_limit_Nms": float(dz),
           "duration_s": float(duration_s), "resume": resume, "mu": params.mu}
    for k, v in dict(res).items():
        out[k] = np.asarray(v).ravel()[0].item()
    out.update({k: int(out[k]) for k in ("hops", "window_cycles", "engagements")})
    out["brakes_second_half"] = out.pop("engagements")
    out["status"] = "ok" if out["finite"] else "state became non-finite"
    return out
