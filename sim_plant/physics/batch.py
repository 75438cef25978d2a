"""Parallel sweeps of the paper's ideal controller on N independent robots.

Each robot starts at rest in the stable equilibrium and runs the same
kernel.step as Plant. Controller per robot: flywheel torque T while charging;
when the impulse I_S I_R/(I_S+I_R) * w_rel reaches dzeta_lim the brake engages
at once (no pin wait) and the torque is zero. The brake is released as soon as
the momentum exchange is over (the step after the lock: the relative speed has
collapsed), as the robot's firmware does and as the paper describes (the brake
is disengaged in flight): a brake held into the touchdown would make the impact
see I_S + I_R and hand the flywheel a dt-dependent share of it (issue 12).
The torque resumes separately, by the one rule of sim_plant.physics.rules
(torque_resumes): after pause_s ('pause') or at the first touchdown after a
flight ('touchdown'; pause_s when no flight followed: a failed brake, eq. 6).
A failed brake itself is the locked impact of rules.locked_impact_rate, which the
kernel's step solves (the locked pair together with the contact impulse).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit, prange

from . import kernel as K
from . import metrics as M
from . import rules
from .params import RobotParams
from .shapes import Disc, Shape

RESUME_MODES = rules.RESUME_NAMES

_CHARGE = 0
_PAUSE = 1


MAX_LATE_ENGAGEMENTS = 8192  # per robot in the second half: a period above 1.2 ms at 20 s


@njit(cache=True)
def _paused_step(s, p, tab, T, t_brake, pause_s, resume_mode, flew):
    """One step p[P_DT] with the torque off after a brake; returns (engaged, resumed, stepped).

    The torque resumes by rules.torque_resumes, at its time within the step: at a
    touchdown (kernel.step_h's tau_td) or where pause_s ends (the step is split).
    stepped is False when it resumes at the step's start (the caller then charges).
    """
    h = p[K.P_DT]
    t0 = s[K.S_T]
    in_flight = s[K.S_PHASE] == K.PHASE_FLIGHT
    if rules.torque_resumes(resume_mode, t0 - t_brake, pause_s, flew, in_flight):
        return 0, True, False
    if resume_mode == rules.RESUME_TOUCHDOWN and flew:
        e = K.step_h(s, p, tab, 0.0, T, h)
        return e, s[K.S_PHASE] != K.PHASE_FLIGHT, True
    t_res = t_brake + pause_s - t0
    if t_res >= h:
        return K.step_h(s, p, tab, 0.0, 0.0, h), False, True
    e = 0
    if t_res > 1e-9 * h:
        e = K.step_h(s, p, tab, 0.0, 0.0, t_res)
    return e + K.step_h(s, p, tab, T, T, h - max(t_res, 0.0)), True, True


# controller state (ctl) of controller_step: mode, flew since the brake, brake time (s)
C_MODE = 0
C_FLEW = 1
C_TBRAKE = 2
N_CTL = 3


def controller_state() -> npt.NDArray[np.float64]:
    """A fresh controller state for controller_step: charging, no brake yet."""
    return np.array([_CHARGE, 0.0, -math.inf])


@njit(cache=True)
def controller_step(s: K.Vec, p: K.Vec, tab: K.Vec, T: float, dz_lim: float, i_red: float, pause_s: float,
                    resume_mode: int, ctl: K.Vec, scratch: K.Vec) -> int:
    """One step p[P_DT] of the paper's ideal controller on state s; returns 1 if the brake engaged.

    Charging (torque T) until i_red w_rel reaches dz_lim, located in the step
    (kernel.charge_step); the brake is released the step after the lock; the torque
    resumes by rules.torque_resumes at its time in the step (_paused_step). ctl:
    controller_state(), updated in place. The one controller of the sweeps (_batch)
    and of the recorded paths (analysis.sweep.trajectory).
    """
    engaged = 0
    if ctl[C_MODE] == _PAUSE:
        if s[K.S_LOCKED] != 0.0:
            # the lock step is over: the relative speed has collapsed
            s[K.S_BLOCK] = 0.0
            s[K.S_LOCKED] = 0.0
        if s[K.S_PHASE] == K.PHASE_FLIGHT:
            ctl[C_FLEW] = 1.0
        engaged, resumed, stepped = _paused_step(s, p, tab, T, ctl[C_TBRAKE], pause_s, resume_mode,
                                                 ctl[C_FLEW] != 0.0)
        if resumed:
            ctl[C_MODE] = _CHARGE
            if not stepped:
                engaged = K.charge_step(s, p, tab, T, i_red, dz_lim, scratch)
    else:
        engaged = K.charge_step(s, p, tab, T, i_red, dz_lim, scratch)
    if engaged:
        ctl[C_MODE] = _PAUSE
        ctl[C_FLEW] = 0.0
        ctl[C_TBRAKE] = s[K.S_ENG_T]
    return engaged


@njit(cache=True, parallel=True)
def _batch(T, dz_lim, p, tab, s0, nsteps, pause_s, resume_mode, out):
    n = T.shape[0]
    half = nsteps // 2
    h = p[K.P_DT]
    i_red = p[K.P_IS] * p[K.P_IR] / (p[K.P_IS] + p[K.P_IR])
    for r in prange(n):
        s = s0[r].copy()
        scratch = np.empty(K.N_STATE)
        ctl = np.array([float(_CHARGE), 0.0, -math.inf])
        t0 = s[K.S_T]
        t_eng = np.empty(MAX_LATE_ENGAGEMENTS)
        x_eng = np.empty(MAX_LATE_ENGAGEMENTS)
        i_eng = np.empty(MAX_LATE_ENGAGEMENTS)
        x_half = s[K.S_X]
        imp = 0.0
        n_late = 0
        n_all = 0
        hops = 0
        overflow = False
        for k in range(nsteps):
            if k == half:
                x_half = s[K.S_X]
            engaged = controller_step(s, p, tab, T[r], dz_lim[r], i_red, pause_s, resume_mode, ctl, scratch)
            if engaged:
                if n_all > 0 and s[K.S_ENG_FLEW] != 0.0:
                    hops += 1
                n_all += 1
                if k >= half:
                    imp += s[K.S_ENG_IDEAL]
                    if n_late < MAX_LATE_ENGAGEMENTS:
                        t_eng[n_late] = s[K.S_ENG_T]
                        x_eng[n_late] = s[K.S_ENG_X]
                        i_eng[n_late] = s[K.S_ENG_IDEAL]
                        n_late += 1
                    else:
                        overflow = True
        if n_all > 0 and s[K.S_FLEW] != 0.0:
            hops += 1
        w = np.zeros(M.N_WINDOW)
        M.window_metrics(t_eng, x_eng, i_eng, n_late, t0 + half * h, x_half, s[K.S_T], s[K.S_X], w)
        out[r, 0] = w[0]
        out[r, 1] = w[1]
        out[r, 2] = hops
        out[r, 3] = w[2]
        out[r, 4] = n_late
        out[r, 5] = imp
        out[r, 6] = w[3]
        out[r, 7] = s[K.S_X]
        out[r, 8] = s[K.S_FALLBACK]
        ok = 1.0
        for i in range(K.S_PHASE):
            if not math.isfinite(s[i]):
                ok = 0.0
        if overflow:
            ok = 0.0
        out[r, 9] = ok
        out[r, 10] = w[4]
        out[r, 11] = w[5]
        out[r, 12] = w[6]


_OUT_KEYS = ("mean_speed_m_per_s", "impulse_per_distance_Ns", "hops", "gait_period_s",
             "engagements", "impulse_sum_Nms", "distance_m", "x_final_m",
             "lcp_fallbacks", "finite", "window_cycles", "window_start_s", "window_end_s")


def rest_state(shape: Shape) -> npt.NDArray[np.float64]:
    """Kernel state vector at rest in the shape's stable equilibrium on the ground."""
    s = np.zeros(K.N_STATE)
    s[K.S_PHI] = shape.rest_angle_rad
    s[K.S_Y] = shape.rest_height_m
    s[K.S_PHASE] = K.PHASE_ROLL
    return s


def simulate_batch(T_Nm: npt.ArrayLike, dzeta_lim_Nms: npt.ArrayLike, duration_s: float = 20.0, dt_s: float = 2e-4,
                   pause_s: float = 0.1, resume: str = "pause", params: RobotParams | None = None,
                   shape: Shape | None = None,
                   state0: npt.ArrayLike | None = None) -> dict[str, npt.NDArray[np.float64]]:
    """Run N robots; returns a dict of float arrays of length N.

    T_Nm is the flywheel torque (N m; the paper's model speaks flywheel torque).
    Figures of merit as defined in sim_plant.physics.metrics (one definition for every
    model and the HIL): mean_speed_m_per_s and impulse_per_distance_Ns over the whole
    gait cycles of the second half (ideal impulses I_S I_R/(I_S+I_R) w_rel), hops
    (engagements followed by a flight of >= 1 ms, whole run), gait_period_s (mean
    cycle in the window), window_cycles, window_start_s, window_end_s; plus
    engagements (in the second half), impulse_sum_Nms (second half), distance_m (of
    the window), x_final_m, lcp_fallbacks, finite (1.0 if the state stayed finite).
    state0: None (rest) or a kernel state vector (N_STATE) every robot starts from.
    """
    T = np.ascontiguousarray(T_Nm, dtype=np.float64).ravel()
    dz = np.ascontiguousarray(dzeta_lim_Nms, dtype=np.float64).ravel()
    if T.shape != dz.shape:
        raise ValueError("T_Nm and dzeta_lim_Nms must have the same length (%d != %d)"
                         % (T.size, dz.size))
    if not (np.all(np.isfinite(T)) and np.all(np.isfinite(dz))):
        raise ValueError("T_Nm and dzeta_lim_Nms must be finite")
    if np.any(dz <= 0.0):
        raise ValueError("dzeta_lim_Nms must be > 0")
    for name, v in (("duration_s", duration_s), ("dt_s", dt_s), ("pause_s", pause_s)):
        if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ValueError("%s must be a finite number >= 0, got %r" % (name, v))
    if not 1e-7 <= dt_s <= 1e-2:
        raise ValueError("dt_s must be within [1e-7, 1e-2] s, got %r" % (dt_s,))
    if resume not in RESUME_MODES:
        raise ValueError("resume must be one of %r, got %r" % (tuple(RESUME_MODES), resume))
    params = params if params is not None else RobotParams()
    shape = shape if shape is not None else Disc(params.R_m, params.a_m)
    p = K.pack_params(params, shape, dt_s)
    nsteps = int(round(duration_s / dt_s))
    s0 = rest_state(shape) if state0 is None else np.asarray(state0, dtype=np.float64)
    if s0.shape != (K.N_STATE,):
        raise ValueError("state0 must be a kernel state vector of %d values" % K.N_STATE)
    out = np.zeros((T.size, len(_OUT_KEYS)))
    _batch(T, dz, p, shape.table, np.ascontiguousarray(np.tile(s0, (max(T.size, 1), 1))), nsteps,
           float(pause_s), RESUME_MODES[resume], out)
    return {k: out[:, i].copy() for i, k in enumerate(_OUT_KEYS)}
