"""What one recorded run gives the calibration, in SI units and on one time base
(t = s since the controller's start), independent of where it was read from."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class BrakeCycle:
    """One brake engagement as the link shows it: ``t_cmd_s`` (ENGAGE sent), the board's
    servo travel time ``travel_s`` (its ACK to its IN_PLACE, board clock), ``t_in_place_s``
    (IN_PLACE on the controller's clock), ``t_out_s`` (the block out of the gap again: the
    RELEASE's IN_PLACE; nan when the run ended before)."""

    t_cmd_s: float
    travel_s: float
    t_in_place_s: float
    t_out_s: float


@dataclass(frozen=True)
class Pose:
    """A tracked (or plant.csv) pose: t [s], x, y [m], phi [rad], equal lengths."""

    t_s: Array
    x_m: Array
    y_m: Array
    phi_rad: Array


@dataclass(frozen=True)
class Recording:
    """One run: the controller's ticks (``t_s``, the drive's current ``current_A``, the
    flywheel's speed relative to the body ``w_rel_rad_s`` at the flywheel, the brake
    command ``brake``), its brake cycles, the tracked pose (None: not tracked), the
    servo travel the board was configured with (``travel_deg``; None: not in the log)
    and the control it ran (``motor_torque_Nm``, ``impulse_limit_Nms``)."""

    name: str
    t_s: Array
    current_A: Array
    w_rel_rad_s: Array
    brake: Array
    cycles: tuple[BrakeCycle, ...]
    pose: Pose | None
    travel_deg: float | None = None
    motor_torque_Nm: float = float("nan")
    impulse_limit_Nms: float = float("nan")
    duration_s: float = float("nan")
    extra: dict[str, float] = field(default_factory=dict)


# The drive's velocity reading lags the shaft: an encoder difference over one sample
# (1 ms) read at the next tick (the EPOS2 emulator and the drive's 0x606C).
VELOCITY_LAG_S = 1e-3
VELOCITY_SAMPLE_S = 1e-3


def engagement_times(rec: Recording) -> list[tuple[float, float, float]]:
    """(t_s, w_rel before [rad/s], w_rel after [rad/s]) of each collapse of the flywheel's
    relative speed after a brake command: the tick whose speed fell to under 90 % of the
    one before; the instant inside the velocity sample from the fraction left (the
    reading is the mean over its sample)."""
    w, t, out = rec.w_rel_rad_s, rec.t_s, []
    for c in rec.cycles:
        k = int(np.searchsorted(t, c.t_cmd_s))
        while k + 1 < t.size and not (w[k + 1] < 0.9 * w[k] and w[k] > 1.0):
            k += 1
            if not np.isfinite(c.t_out_s) and t[k] > c.t_cmd_s + 1.0:
                break
            if np.isfinite(c.t_out_s) and t[k] > c.t_out_s + 0.05:
                break
        if k + 1 >= t.size or not w[k + 1] < 0.9 * w[k]:
            continue
        after = w[k + 2] if k + 2 < t.size else w[k + 1]
        frac = min(max((w[k + 1] - after) / (w[k] - after), 0.0), 1.0) if w[k] != after else 0.0
        t_eng = t[k + 1] - VELOCITY_LAG_S - (1.0 - frac) * VELOCITY_SAMPLE_S
        out.append((float(t_eng), float(w[k]), float(after)))
    return out

