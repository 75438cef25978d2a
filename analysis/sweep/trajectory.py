"""One robot's CoM path under the sweep's ideal controller (for Fig. 3).

The controller is the one of simulate_batch, step for step (flywheel torque T
while charging; ideal brake at the impulse limit, released the step after the
lock; torque back after pause_s or at the first touchdown), driven through the stepping Plant so the path is
recorded; the final x equals simulate_batch's x_final_m.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from sim_plant.physics import Plant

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
    pl = Plant(params, shape, dt_s=dt)
    n = int(round(options.duration_s / dt))
    pause_steps = int(round(options.pause_s / dt))
    touchdown = options.resume == "touchdown"
    i_red = params.reduced_inertia_kgm2
    rows = np.empty((n // decimate + 2, 4))
    nr = 0
    charging = True
    count = 0
    flew = False
    T = float(T_Nm)
    lim = float(dzeta_lim_Nms)
    for k in range(n):
        if k % decimate == 0:
            rows[nr] = (pl.t_s, pl.x, pl.y, pl.phi)
            nr += 1
        tau = 0.0
        in_flight = pl.phase == "flight"
        if charging:
            if i_red * pl.rel_speed_rad_s >= lim:
                pl.engage_now()
                charging = False
                count = 0
                flew = False
            else:
                tau = T
        else:
            count += 1
            if pl.brake_locked:
                pl.set_block(False)   # momentum exchange over: brake out (issue 12)
            if in_flight:
                flew = True
            resume = (not in_flight) if (touchdown and flew) else count >= pause_steps
            if resume:
                pl.set_block(False)
                charging = True
                tau = T
        pl.advance(dt, tau)
    rows[nr] = (pl.t_s, pl.x, pl.y, pl.phi)
    nr += 1
    return {"t_s": rows[:nr, 0].copy(), "x_m": rows[:nr, 1].copy(), "y_m": rows[:nr, 2].copy(),
            "phi_rad": rows[:nr, 3].copy(), "brake_t_s": np.array([e[0] for e in pl.engagements]),
            "x_final_m": pl.x}
