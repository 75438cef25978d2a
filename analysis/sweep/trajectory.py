"""One robot's CoM path under the sweep's ideal controller (for Fig. 3).

The controller is the one of simulate_batch, step for step: its own
sim_plant.physics.batch.controller_step (flywheel torque T while charging; ideal
brake where the impulse limit is reached, released the step after the lock;
torque back by sim_plant.physics.rules), stepped here so the path is recorded;
the final x equals simulate_batch's x_final_m.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from sim_plant.physics import kernel as K
from sim_plant.physics.batch import RESUME_MODES, controller_state, controller_step, rest_state

if TYPE_CHECKING:
    from .options import SweepOptions

FIG3_T_NM = 0.38
FIG3_DZETA_NMS = 0.052


def fig3_shapes(R_m: float = 0.2) -> tuple[tuple[str, tuple[Any, ...]], ...]:
    """The paper's Fig. 3 feet as SweepOptions shape specs: the disc (a = R/2) and
    the ellipses 0.75R x 0.25R and 0.5R x 0.25R. The paper does not give the
    ellipses' CoM position; they are taken centred (offset 0), a documented choice."""
    return (("disc R=%.2g m, a=R/2" % R_m, ("disc", R_m, R_m / 2)),
            ("ellipse 0.75R x 0.25R", ("ellipse", 0.75 * R_m, 0.25 * R_m, 0.0, 0.0)),
            ("ellipse 0.5R x 0.25R", ("ellipse", 0.5 * R_m, 0.25 * R_m, 0.0, 0.0)))


def simulate_trajectory(T_Nm: float, dzeta_lim_Nms: float, options: SweepOptions,
                        decimate: int = 10) -> dict[str, Any]:
    """CoM path of one run from rest; options is a SweepOptions.

    Returns dict t_s, x_m, y_m, phi_rad (every `decimate` steps, plus the end),
    brake_t_s (engagement times), x_final_m.
    """
    from .options import build_model, SweepError
    if not (np.isfinite(T_Nm) and np.isfinite(dzeta_lim_Nms) and dzeta_lim_Nms > 0):
        raise SweepError("T_Nm must be finite and dzeta_lim_Nms > 0, got %r, %r" % (T_Nm, dzeta_lim_Nms))
    if isinstance(decimate, bool) or not isinstance(decimate, int) or decimate < 1:
        raise SweepError("decimate must be an int >= 1, got %r" % (decimate,))
    params, shape = build_model(options)
    dt = options.dt_s
    p = K.pack_params(params, shape, dt)
    s = rest_state(shape)
    ctl, scratch = controller_state(), np.empty(K.N_STATE)
    n = int(round(options.duration_s / dt))
    i_red = params.reduced_inertia_kgm2
    rows = np.empty((n // decimate + 2, 4))
    brakes = []
    nr = 0
    for k in range(n):
        if k % decimate == 0:
            rows[nr] = (s[K.S_T], s[K.S_X], s[K.S_Y], s[K.S_PHI])
            nr += 1
        if controller_step(s, p, shape.table, float(T_Nm), float(dzeta_lim_Nms), i_red, options.pause_s,
                           RESUME_MODES[options.resume], ctl, scratch):
            brakes.append(s[K.S_ENG_T])
    rows[nr] = (s[K.S_T], s[K.S_X], s[K.S_Y], s[K.S_PHI])
    nr += 1
    return {"t_s": rows[:nr, 0].copy(), "x_m": rows[:nr, 1].copy(), "y_m": rows[:nr, 2].copy(),
            "phi_rad": rows[:nr, 3].copy(), "brake_t_s": np.array(brakes), "x_final_m": float(s[K.S_X])}
