"""The body side from the tracked pose: each recorded run replayed in the numba plant
(sim_plant.physics.Plant) from its own start, with its recorded current (through the
drive fit's A = kt gear / I_R) and its engagements (the pin meeting the block when the
flywheel's speed collapsed, the block out when the board said so), and the robot's
parameters fitted to the tracked x, y, phi and the drive's speed reading by
scipy.optimize.least_squares.

What is fitted (``BODY_PARAMETERS``): the flywheel's and the body's inertias, the CoM
offset and the friction coefficient; the torque per ampere follows from A and the
fitted I_R (the speed alone fixes only their ratio; the body's reaction splits them).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

from sim_plant.physics import Disc, Plant, PlantDivergedError, RobotParams

from .drive import DriveFit
from .record import VELOCITY_LAG_S, VELOCITY_SAMPLE_S, Array, Recording, engagement_times

BODY_PARAMETERS = ("I_R_kgm2", "I_S_kgm2", "a_m", "mu")
# residual scales: what one unit of residual means in each channel
SCALE = {"x_m": 2e-3, "y_m": 2e-3, "phi_rad": 0.02, "w_rad_s": 1.0}
POSE_RATE_HZ = 125.0  # the tracked pose is compared at most this often
SPEED_RATE_HZ = 125.0
# the reading of tick t_k is the shaft's mean speed over the sample before t_k - lag
SPEED_DELAY_S = VELOCITY_LAG_S + 0.5 * VELOCITY_SAMPLE_S
DIVERGED = 1e3  # residual of a replay that diverged


@dataclass(frozen=True)
class Replay:
    """A simulated run at the recording's times: the pose at the tracked samples
    (``t_pose_s``, ``x_m``, ``y_m``, ``phi_rad``) and the speed reading at the ticks
    (``t_speed_s``, ``w_rad_s``); ``ok``: the plant stayed finite."""

    t_pose_s: Array
    x_m: Array
    y_m: Array
    phi_rad: Array
    t_speed_s: Array
    w_rad_s: Array
    ok: bool


def with_values(params: RobotParams, values: dict[str, float]) -> RobotParams:
    """``params`` with the fields in ``values`` replaced."""
    return dataclasses.replace(params, **values)


def _events(rec: Recording, out_lead_s: float) -> list[tuple[float, bool]]:
    """(t_s, True: the pin meets the block / False: the block out) in time order; the
    block leaves the gap ``out_lead_s`` before the board's IN_PLACE of the release (it
    reports the horn one degree past the gap's edge)."""
    ev = [(t, True) for t, _, _ in engagement_times(rec)]
    # the block's state reaches the plant at the controller's ticks (as in the harness;
    # on a real robot this rounds by half a tick at most)
    ev += [(_next_tick(rec.t_s, c.t_out_s - out_lead_s), False) for c in rec.cycles if math.isfinite(c.t_out_s)]
    return sorted(ev)


def _next_tick(t: Array, t_s: float) -> float:
    """The first tick at or after ``t_s`` [s] (``t_s`` itself past the last)."""
    k = int(np.searchsorted(t, t_s - 1e-9))
    return float(t[k]) if k < t.size else t_s


ANCHOR_LEAD_S = 0.025  # each hop's replay starts this long before its engagement


def anchors(rec: Recording) -> list[float]:
    """Where the replay restarts from the tracked state [s]: the run's start, then
    ANCHOR_LEAD_S before each engagement (the body rolls smoothly there, so the pose's
    derivative is clean: its window ends before the engagement's impulse)."""
    out = [float(rec.t_s[0])]
    if rec.pose is not None:
        out += [t - ANCHOR_LEAD_S for t, _, _ in engagement_times(rec) if t - ANCHOR_LEAD_S > out[-1] + 0.05]
    return out


def _tracked_state(rec: Recording, plant: Plant, t_s: float, rates: tuple[Array, Array]) -> dict[str, float]:
    """The plant state at ``t_s`` from the tracked pose (x, phi, their rates) and the
    speed reading (the flywheel), the foot on the ground (its normal speed zero)."""
    pose = rec.pose
    assert pose is not None
    phi = float(np.interp(t_s, pose.t_s, pose.phi_rad))
    w = float(np.interp(t_s, pose.t_s, rates[1]))
    sx = float(plant.shape.sigma(phi)[0])
    w_rel = float(np.interp(t_s + SPEED_DELAY_S, rec.t_s, rec.w_rel_rad_s))
    return {"x": float(np.interp(t_s, pose.t_s, pose.x_m)), "phi": phi, "dphi": w,
            "dx": float(np.interp(t_s, pose.t_s, rates[0])), "dy": -sx * w, "dphi_R": w + w_rel}


def pose_rates(rec: Recording) -> tuple[Array, Array]:
    """dx/dt [m/s] and dphi/dt [rad/s] of the tracked pose (Savitzky-Golay, ~40 ms)."""
    pose = rec.pose
    assert pose is not None
    dt = float(np.median(np.diff(pose.t_s)))
    win = max(5, int(round(0.04 / dt)) | 1)
    return (savgol_filter(pose.x_m, win, 2, deriv=1, delta=dt), savgol_filter(pose.phi_rad, win, 2, deriv=1, delta=dt))


def replay(rec: Recording, params: RobotParams, drive: DriveFit, out_lead_s: float = 0.0) -> Replay:
    """``rec`` replayed on ``params`` (its disc R_m, a_m) with the drive's A and B, hop
    by hop from each of ``anchors`` (multiple shooting: a hopping robot's open-loop
    replay over a whole run amplifies every small difference at each touchdown), the
    first from rest at the run's start; the block out ``out_lead_s`` [s] before the
    release's IN_PLACE (``_events``)."""
    t = rec.t_s
    plant = Plant(params, Disc(params.R_m, params.a_m), dt_s=2e-4)
    i_now = np.interp(t + drive.current_lag_s - SPEED_DELAY_S, t, rec.current_A)
    events = _events(rec, out_lead_s)
    out = np.full((t.size, 4), np.nan)
    starts = anchors(rec)
    rates = pose_rates(rec) if len(starts) > 1 else (np.zeros(0), np.zeros(0))
    ok = True
    for j, t0 in enumerate(starts):
        k0 = int(np.searchsorted(t, t0))
        k1 = int(np.searchsorted(t, starts[j + 1])) if j + 1 < len(starts) else t.size - 1
        if j == 0:
            x0 = float(np.median(rec.pose.x_m[:5])) if rec.pose is not None else 0.0
            state = {"x": x0, "phi": plant.shape.rest_angle_rad}
        else:
            state = _tracked_state(rec, plant, float(t[k0]), rates)
        ok = _run_ticks(plant, state, t, k0, k1, i_now, params, drive, events, out) and ok
    return _sampled(rec, t, out, ok)


def _run_ticks(plant: Plant, state: dict[str, float], t: Array, k0: int, k1: int, i_now: Array,
               params: RobotParams, drive: DriveFit, events: list[tuple[float, bool]], out: Array) -> bool:
    """Ticks k0..k1 of a replay from ``state`` (the block out), filling ``out`` rows
    k0..k1 with x, y, phi, w_rel; False when the plant diverged."""
    try:
        plant.set_block(False)
        plant.set_state(state)
    except ValueError:
        return False
    gain = params.I_R_kgm2 * drive.A_rad_s2_per_A
    loss = params.I_R_kgm2 * max(drive.B_per_s, 0.0)
    e = next((i for i, ev in enumerate(events) if ev[0] >= t[k0]), len(events))
    out[k0] = (plant.x, plant.y, plant.phi, plant.rel_speed_rad_s)
    try:
        for k in range(k0, k1):
            now, end = t[k], t[k + 1]
            tau = gain * i_now[k] - loss * plant.rel_speed_rad_s
            while e < len(events) and events[e][0] < end - 1e-9:
                te, engage = events[e]
                if te > now:
                    plant.advance(te - now, tau)
                    now = te
                if engage:
                    plant.engage_now()
                else:
                    plant.set_block(False)
                e += 1
            plant.advance(end - now, tau)
            out[k + 1] = (plant.x, plant.y, plant.phi, plant.rel_speed_rad_s)
    except PlantDivergedError:
        return False
    return True


def _sampled(rec: Recording, t: Array, out: Array, ok: bool) -> Replay:
    """The replay at the compared instants (POSE_RATE_HZ, SPEED_RATE_HZ)."""
    pose = rec.pose
    if pose is not None:
        step = max(1, int(round(1.0 / (POSE_RATE_HZ * float(np.median(np.diff(pose.t_s)))))))
        tp = pose.t_s[::step]
        tp = tp[(tp >= t[0]) & (tp <= t[-1])]
    else:
        tp = np.zeros(0)
    sstep = max(1, int(round(1.0 / (SPEED_RATE_HZ * float(np.median(np.diff(t)))))))
    ts = t[::sstep]
    ts = ts[ts - SPEED_DELAY_S >= t[0]]
    cols = [np.interp(tp, t, out[:, j]) for j in range(3)]
    w = np.interp(ts - SPEED_DELAY_S, t, out[:, 3])
    return Replay(tp, cols[0], cols[1], cols[2], ts, w, ok and bool(np.all(np.isfinite(out[1:]))))


def residuals(rec: Recording, sim: Replay) -> Array:
    """The scaled differences of ``sim`` from ``rec`` (SCALE): pose, then speed."""
    parts = []
    pose = rec.pose
    if pose is not None and sim.t_pose_s.size:
        for name, simv in (("x_m", sim.x_m), ("y_m", sim.y_m), ("phi_rad", sim.phi_rad)):
            parts.append((simv - np.interp(sim.t_pose_s, pose.t_s, getattr(pose, name))) / SCALE[name])
    parts.append((sim.w_rad_s - np.interp(sim.t_speed_s, rec.t_s, rec.w_rel_rad_s)) / SCALE["w_rad_s"])
    r = np.concatenate(parts)
    if not sim.ok:
        return np.where(np.isfinite(r), r, DIVERGED)
    return r


def residual_clusters(rec: Recording, sim: Replay, offset: int) -> Array:
    """A label per residual of ``residuals(rec, sim)``: the hop (anchor segment) its
    time falls in, numbered from ``offset``."""
    edges = np.array(anchors(rec)[1:])
    parts = []
    if rec.pose is not None and sim.t_pose_s.size:
        parts += [np.searchsorted(edges, sim.t_pose_s, side="right")] * 3
    parts.append(np.searchsorted(edges, sim.t_speed_s, side="right"))
    return np.concatenate(parts) + offset


def clusters_of(recs: Sequence[Recording], prior: RobotParams, drive: DriveFit, out_lead_s: float = 0.0) -> Array:
    """The hop labels of every recording's residuals, in residual_function's order."""
    out, offset = [], 0
    for r in recs:
        c = residual_clusters(r, replay(r, prior, drive, out_lead_s), offset)
        out.append(c)
        offset = int(c.max()) + 1 if c.size else offset
    return np.concatenate(out)


def residual_function(recs: Sequence[Recording], prior: RobotParams, drive: DriveFit,
                      names: Sequence[str], out_lead_s: float = 0.0) -> Callable[[Array], Array]:
    """r(u): every recording's residuals for the parameters ``names`` at ``u`` times
    their prior values (the fit works on these relative values)."""
    base = np.array([float(getattr(prior, n)) for n in names])

    def fun(u: Array) -> Array:
        params = with_values(prior, dict(zip(names, (base * u).tolist())))
        return np.concatenate([residuals(r, replay(r, params, drive, out_lead_s)) for r in recs])

    return fun


@dataclass(frozen=True)
class BodyFit:
    """The body fit: ``names`` fitted, their ``values`` and ``sigma`` (units of the plant
    file), which ones the data ``supported``, the cost (half the sum of squared scaled
    residuals) before and after, the residual scale, the condition number, the poorly
    determined directions, the replays' rms per run and channel, and the evaluations."""

    names: tuple[str, ...]
    values: tuple[float, ...]
    sigma: tuple[float, ...]
    supported: tuple[bool, ...]
    cost_before: float
    cost_after: float
    residual_scale: float
    condition: float
    weak_directions: tuple[tuple[tuple[float, ...], float], ...]
    evaluations: int


def fit_body(recs: Sequence[Recording], prior: RobotParams, drive: DriveFit, out_lead_s: float = 0.0,
             names: Sequence[str] = BODY_PARAMETERS, max_evaluations: int = 60) -> BodyFit:
    """least_squares (trust region, bounded to [0.3, 3] x the prior; mu within the plant
    file's range) over the relative values of ``names``. The Jacobian by finite
    differences of 1 % (a replay has contact events: smaller steps see their jumps)."""
    from scipy.optimize import least_squares

    from .stats import quality

    names = tuple(names)
    base = np.array([float(getattr(prior, n)) for n in names])
    fun = residual_function(recs, prior, drive, names, out_lead_s)
    u0 = np.ones(len(names))
    lo = np.full(len(names), 0.3)
    hi = np.full(len(names), 3.0)
    if "a_m" in names:  # the CoM inside the disc
        hi[names.index("a_m")] = 0.95 * prior.R_m / prior.a_m if prior.a_m > 0 else 3.0
    r0 = fun(u0)
    res = least_squares(fun, u0, bounds=(lo, hi), diff_step=1e-2, x_scale=1.0, max_nfev=max_evaluations,
                        method="trf")
    q = quality(res.jac, res.fun, base * res.x, base, clusters_of(recs, prior, drive, out_lead_s))
    return BodyFit(names, tuple(float(v) for v in base * res.x), tuple(float(v) for v in q.sigma), q.supported,
                   0.5 * float(r0 @ r0), float(res.cost), q.s, q.condition, q.weak_directions, int(res.nfev))
