"""What a sweep runs: its options (SI units), the model they build, the result columns
and the sweep's input error. Shared by the runner, every backend and the trajectories."""

from __future__ import annotations

import math
from dataclasses import dataclass, asdict, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sim_plant.physics import RobotParams, Shape

OUT_KEYS = ("mean_speed_m_per_s", "impulse_per_distance_Ns", "hops", "gait_period_s",
            "engagements", "impulse_sum_Nms", "distance_m", "x_final_m",
            "lcp_fallbacks", "finite")
SHAPE_KINDS = ("disc", "ellipse")


class SweepError(ValueError):
    """Invalid sweep input (controls, options, backend settings)."""


@dataclass(frozen=True)
class SweepOptions:
    """Run options shared by all controls of a sweep (SI units).

    shape: ("disc", R_m, a_m) or ("ellipse", semi_x_m, semi_y_m, offset_x_m,
    offset_y_m); params: RobotParams overrides as a dict (None = Table I). The
    controls' torque is the flywheel torque (the paper's model); hops, speed window and
    impulse per distance as defined in sim_plant.physics.metrics.
    """
    duration_s: float = 20.0
    dt_s: float = 2e-4
    pause_s: float = 0.1
    resume: str = "touchdown"
    shape: tuple[Any, ...] = ("disc", 0.2, 0.1)
    params: dict[str, float] | None = field(default=None)

    def __post_init__(self) -> None:
        for name in ("duration_s", "dt_s", "pause_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise SweepError("%s must be a finite number >= 0, got %r" % (name, v))
        if self.duration_s <= 0:
            raise SweepError("duration_s must be > 0 s, got %r" % (self.duration_s,))
        if not 1e-7 <= self.dt_s <= 1e-2:
            raise SweepError("dt_s must be within [1e-7, 1e-2] s, got %r" % (self.dt_s,))
        if self.resume not in ("pause", "touchdown"):
            raise SweepError("resume must be 'pause' or 'touchdown', got %r" % (self.resume,))
        sh = tuple(self.shape)
        if not sh or sh[0] not in SHAPE_KINDS or len(sh) != (3 if sh[0] == "disc" else 5):
            raise SweepError("shape must be ('disc', R_m, a_m) or ('ellipse', semi_x_m, "
                             "semi_y_m, offset_x_m, offset_y_m), got %r" % (self.shape,))
        object.__setattr__(self, "shape", (sh[0],) + tuple(float(v) for v in sh[1:]))
        if self.params is not None and not isinstance(self.params, dict):
            raise SweepError("params must be a dict of RobotParams fields or None")

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["shape"] = list(self.shape)
        return d


def build_model(opts: SweepOptions | dict[str, Any]) -> tuple[RobotParams, Shape]:
    """(RobotParams, shape) for SweepOptions or their as_dict()."""
    from sim_plant.physics import Disc, Ellipse, RobotParams
    d = opts.as_dict() if isinstance(opts, SweepOptions) else opts
    params = RobotParams(**(d.get("params") or {}))
    sh = d["shape"]
    if sh[0] == "disc":
        return params, Disc(sh[1], sh[2])
    return params, Ellipse(sh[1], sh[2], (sh[3], sh[4]))
