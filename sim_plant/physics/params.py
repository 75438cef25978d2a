"""Physical parameters of the planar two-body Robbit model (paper Table I).

Units are SI and in the field names. The translating mass is m = m_S + m_R
lumped at the centre of mass; I_S is the body's moment of inertia about the
CoM, I_R the flywheel's about its axle (the disc centre).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, asdict


class ParamError(ValueError):
    """A physical parameter is missing, non-finite or out of its range."""


@dataclass(frozen=True)
class RobotParams:
    """Table I defaults; every value is checked on construction."""
    m_S_kg: float = 0.974
    m_R_kg: float = 0.431
    I_S_kgm2: float = 3e-3
    I_R_kgm2: float = 1.5e-3
    g_m_s2: float = 9.81
    mu: float = 1.0
    R_m: float = 0.2          # default foot: disc radius
    a_m: float = 0.1          # default foot: CoM to disc centre
    n_pins: int = 3           # brake pins on the flywheel, equally spaced
    pin_phase_rad: float = 0.0  # relative angle at which pin 0 sits at the block

    def __post_init__(self) -> None:
        positive = ("m_S_kg", "m_R_kg", "I_S_kgm2", "I_R_kgm2", "R_m")
        for name in positive:
            v = getattr(self, name)
            if not _finite(v) or v <= 0.0:
                raise ParamError("%s must be a finite number > 0, got %r" % (name, v))
        for name in ("g_m_s2", "mu", "a_m"):
            v = getattr(self, name)
            if not _finite(v) or v < 0.0:
                raise ParamError("%s must be a finite number >= 0, got %r" % (name, v))
        if not self.a_m < self.R_m:
            raise ParamError("a_m (%r) must be smaller than R_m (%r): the CoM must lie "
                             "inside the disc" % (self.a_m, self.R_m))
        if isinstance(self.n_pins, bool) or not isinstance(self.n_pins, int) or self.n_pins < 1:
            raise ParamError("n_pins must be an int >= 1, got %r" % (self.n_pins,))
        if not _finite(self.pin_phase_rad):
            raise ParamError("pin_phase_rad must be finite, got %r" % (self.pin_phase_rad,))

    @property
    def m_kg(self) -> float:
        """Translating mass m = m_S + m_R (kg)."""
        return self.m_S_kg + self.m_R_kg

    @property
    def reduced_inertia_kgm2(self) -> float:
        """I_S I_R / (I_S + I_R): impulse per rad/s of relative speed (eqs. 8-9)."""
        return self.I_S_kgm2 * self.I_R_kgm2 / (self.I_S_kgm2 + self.I_R_kgm2)

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def _finite(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
