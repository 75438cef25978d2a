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
from .record import VELOCITY_LAG_S, VELOCITY_SAMPLE_S, Array, IntArray, Recording, engagement_times

BODY_PARAMETERS = ("I_R_kgm2", "I_S_kgm2", "a_m", "mu")
# residual scales: what one unit of residual means in each channel
SCALE = {"x_m": 2e-3, "y_m": 2e-3, "phi_rad": 0.02, "w_rad_s": 1.0}
POSE_RATE_HZ = 125.0  # the tracked pose is compared at most this often
SPEED_RATE_HZ = 125.0
# the reading of tick t_k is the shaft's mean speed over the sample before t_k - lag
SPEED_DELAY_S = VELOCITY_LAG_S + 0.5 * VELOCITY_SAMPLE_S
EVENT_GUARD_S = 4e-3  # speed readings this close to an engagement or a release are not compared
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
    return dataclasses.replace(params, **values)  # type: ignore[arg-type]  # float fields by name


def _events(rec: Recording, out_lead_s: float = 0.0) -> list[tuple[float, bool]]:
    """(t_s, True: the pin meets the block / False: the block out) in time order: the
    block out ``out_lead_s`` before the board's IN_PLACE of the release (mapped to the
    controller's clock within the link's delays: the fit finds the lead), at the next
    tick (the harness gives the plant the block's state at its ticks; on a real robot
    this rounds by a tick at most)."""
    ev = [(t, True) for t, _, _ in engagement_times(rec)]
    ev += [(_next_tick(rec.t_s, c.t_out_s - out_lead_s), False) for c in rec.cycles if math.isfinite(c.t_out_s)]
    return sorted(ev)


def _next_tick(t: Array, t_s: float) -> float:
    """The first tick at or after ``t_s`` [s] (``t_s`` itself past the last)."""
    k = int(np.searchsorted(t, t_s - 1e-9))
    return float(t[k]) if k < t.size else t_s


ANCHOR_LEAD_S = 0.045  # each hop's replay starts this long before its engagement
RATE_WINDOW_S = 0.08  # the Savitzky-Golay window of the pose's rates at an anchor
SETTLE_S = 0.05  # after a release the robot may still fly or slide this long
ANCHOR_GAP_S = 0.01


def anchors(rec: Recording) -> list[float]:
    """Where the replay restarts from the tracked state [s]: the run's start, then in
    the middle of each later charge (from SETTLE_S after the previous release to
    ANCHOR_GAP_S before the engagement), where the body rolls smoothly for the pose's
    smoothing window (RATE_WINDOW_S) on either side; ANCHOR_LEAD_S before the
    engagement when that charge is too short."""
    out = [float(rec.t_s[0])]
    if rec.pose is None:
        return out
    releases = sorted(c.t_out_s for c in rec.cycles if math.isfinite(c.t_out_s))
    for t_eng, _, _ in engagement_times(rec):
        before = [t for t in releases if t < t_eng]
        lo, hi = (before[-1] + SETTLE_S if before else out[0]), t_eng - ANCHOR_GAP_S
        t_a = 0.5 * (lo + hi) if hi - lo >= RATE_WINDOW_S else t_eng - ANCHOR_LEAD_S
        if t_a > out[-1] + 0.05:
            out.append(t_a)
    return out


ROLLING_TOLERANCE_M_S = 0.05  # a tracked dx this close to the rolling one is taken as rolling


def _tracked_state(rec: Recording, plant: Plant, t_s: float, smooth: Array) -> dict[str, float]:
    """The plant state at ``t_s`` from the tracked pose smoothed (``smooth``: rows x,
    phi, dx/dt, dphi/dt at the pose's samples) and the speed reading (the flywheel),
    the foot on the ground (its normal speed zero); dx the rolling one when the
    tracked rate agrees with it within ROLLING_TOLERANCE_M_S."""
    pose = rec.pose
    assert pose is not None
    x, phi, dx, w = (float(np.interp(t_s, pose.t_s, row)) for row in smooth)
    sx, sy = (float(v) for v in plant.shape.sigma(phi)[:2])
    w_rel = float(np.interp(t_s + SPEED_DELAY_S, rec.t_s, rec.w_rel_rad_s))
    if abs(dx - sy * w) < ROLLING_TOLERANCE_M_S:  # rolling: the constraint is cleaner than the rate
        dx = sy * w
    return {"x": x, "phi": phi, "dphi": w, "dx": dx, "dy": -sx * w, "dphi_R": w + w_rel}


def smoothed_pose(rec: Recording) -> Array:
    """Rows x [m], phi [rad], dx/dt [m/s], dphi/dt [rad/s] of the tracked pose, by
    Savitzky-Golay fits over RATE_WINDOW_S (the window ends before the engagement
    ANCHOR_LEAD_S after an anchor)."""
    pose = rec.pose
    assert pose is not None
    dt = float(np.median(np.diff(pose.t_s)))
    win = max(5, int(round(RATE_WINDOW_S / dt)) | 1)
    return np.array([savgol_filter(pose.x_m, win, 3, delta=dt), savgol_filter(pose.phi_rad, win, 3, delta=dt),
                     savgol_filter(pose.x_m, win, 3, deriv=1, delta=dt),
                     savgol_filter(pose.phi_rad, win, 3, deriv=1, delta=dt)])


def replay(rec: Recording, params: RobotParams, drive: DriveFit, out_lead_s: float = 0.0) -> Replay:
    """``rec`` replayed on ``params`` (its disc R_m, a_m) with the drive's A and B, hop
    by hop from each of ``anchors`` (multiple shooting: a hopping robot's open-loop
    replay over a whole run amplifies every small difference at each touchdown), the
    first from rest at the run's start; the block out ``out_lead_s`` [s] before the
    release's IN_PLACE (``_events``)."""
    t = rec.t_s
    plant = Plant(params, Disc(params.R_m, params.a_m), dt_s=2e-4)
    # the shaft's current at t: the reading of t - (current lag - speed delay) (drive.py's pairing)
    i_now = np.interp(t - drive.current_lag_s + SPEED_DELAY_S, t, rec.current_A)
    events = _events(rec, out_lead_s)
    out = np.full((t.size, 4), np.nan)
    starts = anchors(rec)
    smooth = smoothed_pose(rec) if len(starts) > 1 else np.zeros((4, 0))
    ok = True
    for j, t0 in enumerate(starts):
        k0 = int(np.searchsorted(t, t0))
        k1 = int(np.searchsorted(t, starts[j + 1])) if j + 1 < len(starts) else t.size - 1
        if j == 0:
            x0 = float(np.median(rec.pose.x_m[:5])) if rec.pose is not None else 0.0
            state = {"x": x0, "phi": plant.shape.rest_angle_rad}
        else:
            state = _tracked_state(rec, plant, float(t[k0]), smooth)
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
    # a reading that straddles the engagement or the release is a mean over a step:
    # left out (a tick's misplacement would weigh as much as the whole hop)
    for te, _ in _events(rec, 0.0):
        ts = ts[np.abs(ts - SPEED_DELAY_S - te) > EVENT_GUARD_S]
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


def residual_clusters(rec: Recording, sim: Replay, offset: int) -> IntArray:
    """A label per residual of ``residuals(rec, sim)``: the hop (anchor segment) its
    time falls in, numbered from ``offset``."""
    edges = np.array(anchors(rec)[1:])
    parts = []
    if rec.pose is not None and sim.t_pose_s.size:
        parts += [np.searchsorted(edges, sim.t_pose_s, side="right")] * 3
    parts.append(np.searchsorted(edges, sim.t_speed_s, side="right"))
    return np.concatenate(parts) + offset


def clusters_of(recs: Sequence[Recording], prior: RobotParams, drive: DriveFit, out_lead_s: float = 0.0) -> IntArray:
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
    determined directions, the evaluations, and the release lead [s] the replays used."""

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
    release_lead_s: float = 0.0


RELEASE_LEADS_S = (0.0, 1e-3, 2e-3, 3e-3, 4e-3)  # the release leads tried: the ticks' grid


def best_lead(recs: Sequence[Recording], params: RobotParams, drive: DriveFit) -> float:
    """The release lead [s] (RELEASE_LEADS_S) whose replays on ``params`` fit best: how
    much earlier than the board's IN_PLACE of the release, mapped to the controller's
    clock through the link's delays, the block let the flywheel go."""
    costs = []
    for lead in RELEASE_LEADS_S:
        r = residual_function(recs, params, drive, (), lead)(np.zeros(0))
        costs.append(float(r @ r))
    return RELEASE_LEADS_S[int(np.argmin(costs))]


def fit_body(recs: Sequence[Recording], prior: RobotParams, drive: DriveFit,
             names: Sequence[str] = BODY_PARAMETERS, max_evaluations: int = 60,
             say: Callable[[str], None] | None = None) -> BodyFit:
    """The body fit (``_fit_at``) at the release lead that fits the prior best, then at
    the neighbouring leads (a tick earlier or later, from the fit so far) while one of
    them fits better: the lead and the body are fitted together. The lead is known to a
    tick only: half of what the neighbours' fits move each parameter is added to its
    sigma (in quadrature) as the release timing's share."""
    lead = round(best_lead(recs, prior, drive), 6)
    if say:
        say("body: release lead %.0f ms fits the prior best; fitting there" % (lead * 1e3))
    best = _fit_at(recs, prior, prior, drive, names, max_evaluations, lead)
    tried, used = {lead}, best.evaluations
    neighbours: list[BodyFit] = []
    while True:
        start = with_values(prior, dict(zip(best.names, best.values)))
        step = [round(c, 6) for c in (best.release_lead_s - 1e-3, best.release_lead_s + 1e-3)
                if RELEASE_LEADS_S[0] - 1e-9 <= c <= RELEASE_LEADS_S[-1] + 1e-9 and round(c, 6) not in tried]
        if say and step:
            say("body: cost %.4g at %.0f ms; trying the release lead at %s ms" % (
                best.cost_after, best.release_lead_s * 1e3, " and ".join("%.0f" % (c * 1e3) for c in step)))
        fits = [_fit_at(recs, prior, start, drive, names, max(10, max_evaluations // 3), c) for c in step]
        tried.update(step)
        used += sum(f.evaluations for f in fits)
        better = min(fits, key=lambda f: f.cost_after) if fits else None
        if better is None or better.cost_after >= best.cost_after:
            neighbours += fits
            return _with_timing_share(dataclasses.replace(best, evaluations=used), neighbours)
        neighbours = [best] + [f for f in fits if f is not better]
        best = dataclasses.replace(better, cost_before=best.cost_before)


def _with_timing_share(fit: BodyFit, neighbours: Sequence[BodyFit]) -> BodyFit:
    """``fit`` with half the largest change of each parameter at a neighbouring release
    lead added to its sigma in quadrature."""
    near = [n for n in neighbours if abs(n.release_lead_s - fit.release_lead_s) < 1.5e-3]
    if not near:
        return fit
    shift = np.max([np.abs(np.array(n.values) - np.array(fit.values)) for n in near], axis=0)
    sigma = np.hypot(np.array(fit.sigma), 0.5 * shift)
    rel = sigma / np.maximum(np.abs(np.array(fit.values)), 1e-300)
    from .stats import SUPPORTED_REL_SIGMA

    return dataclasses.replace(fit, sigma=tuple(float(v) for v in sigma),
                               supported=tuple(bool(a and r < SUPPORTED_REL_SIGMA) for a, r in zip(fit.supported, rel)))


def _fit_at(recs: Sequence[Recording], prior: RobotParams, start: RobotParams, drive: DriveFit,
            names: Sequence[str], max_evaluations: int, out_lead_s: float) -> BodyFit:
    """least_squares (trust region, bounded to [0.3, 3] x the prior; the CoM inside the
    disc) over the values of ``names`` relative to the prior, from ``start``. The
    Jacobian by finite differences of 1 % (a replay has contact events: smaller steps
    see their jumps)."""
    from scipy.optimize import least_squares

    from .stats import quality

    names = tuple(names)
    base = np.array([float(getattr(prior, n)) for n in names])
    fun = residual_function(recs, prior, drive, names, out_lead_s)
    u0 = np.array([float(getattr(start, n)) for n in names]) / base
    lo = np.full(len(names), 0.3)
    hi = np.full(len(names), 3.0)
    if "a_m" in names:  # the CoM inside the disc
        hi[names.index("a_m")] = 0.95 * prior.R_m / prior.a_m if prior.a_m > 0 else 3.0
    u0 = np.clip(u0, lo, hi)
    r0 = residual_function(recs, prior, drive, (), out_lead_s)(np.zeros(0))
    res = least_squares(fun, u0, bounds=(lo, hi), diff_step=1e-2, x_scale=1.0, max_nfev=max_evaluations,
                        method="trf")
    q = quality(res.jac, res.fun, base * res.x, base, clusters_of(recs, prior, drive, out_lead_s))
    return BodyFit(names, tuple(float(v) for v in base * res.x), tuple(float(v) for v in q.sigma), q.supported,
                   0.5 * float(r0 @ r0), float(res.cost), q.s, q.condition, q.weak_directions, int(res.nfev),
                   out_lead_s)
