"""Hop-by-hop runs of the full model under the sweep's ideal controller (issue 12).

The controller of simulate_batch (batch.controller_step), step for step, on a Plant's
state, started from any state (for instance exactly on a reduced-model fixed point just
before its take-off) and stopped after a number of brake engagements. Returns the state
just before each engagement: the Poincare section of the paper's return map (pre-take-off
phi, dphi).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from . import kernel as K
from .batch import RESUME_MODES, controller_state, controller_step
from .params import RobotParams
from .plant import Plant
from .shapes import Shape


def pretakeoff_state(params: RobotParams, shape: Shape, phi_rad: float, dphi_rad_s: float, dzeta_lim_Nms: float,
                     margin_Nms: float = 1e-12) -> dict[str, float]:
    """Plant state dict rolling without slip at (phi, dphi) with the flywheel charged to
    dzeta_lim (+ margin): the ideal brake fires at the first step."""
    sx, sy = (float(v) for v in shape.sigma(float(phi_rad)))
    w = float(dphi_rad_s)
    return {"phi": float(phi_rad), "dphi": w, "dx": sy * w, "dy": -sx * w,
            "dphi_R": w + (dzeta_lim_Nms + margin_Nms) / params.reduced_inertia_kgm2}


def run_hops(T_Nm: float, dzeta_lim_Nms: float, n_engagements: int, state: dict[str, float] | None,
             params: RobotParams | None = None, shape: Shape | None = None, dt_s: float = 2e-4,
             resume: str = "touchdown", pause_s: float = 0.1, max_s: float = 60.0,
             ) -> tuple[npt.NDArray[np.float64], Plant]:
    """Step the ideal controller (flywheel torque T_Nm) from state until n_engagements
    brake engagements have happened; returns an (n, 4) array of (t_s, phi_rad,
    dphi_rad_s, x_m) just before each engagement, and the Plant."""
    pl = Plant(params, shape, dt_s=dt_s, state=state)
    s, p, tab = pl._s, pl._p, pl._tab  # the Plant's own kernel state, stepped by the batch's controller
    i_red = pl.params.reduced_inertia_kgm2
    ctl, scratch = controller_state(), np.empty(K.N_STATE)
    rows = []
    for _ in range(int(max_s / dt_s)):
        if controller_step(s, p, tab, T_Nm, dzeta_lim_Nms, i_red, pause_s, RESUME_MODES[resume], ctl, scratch):
            rows.append((s[K.S_ENG_T], s[K.S_ENG_PHI], s[K.S_ENG_DPHI], s[K.S_ENG_X]))
            if len(rows) > n_engagements:
                break
    return np.array(rows[:n_engagements + 1]), pl
