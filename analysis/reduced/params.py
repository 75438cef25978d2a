"""Inertial parameters of the planar model (paper Table I)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sim_plant.physics.params import RobotParams

_TABLE_I = RobotParams()  # the one place Table I's numbers are written


@dataclass(frozen=True)
class Params:
    """Planar model parameters; m = m_S + m_R moves with the body.

    m_S_kg, m_R_kg: body and flywheel mass; I_S_kgm2: body MoI about the CoM;
    I_R_kgm2: flywheel MoI about its axle; g_m_per_s2: gravity. The defaults are
    Table I as ``sim_plant.physics.params.RobotParams`` holds it.
    """

    m_S_kg: float = _TABLE_I.m_S_kg
    m_R_kg: float = _TABLE_I.m_R_kg
    I_S_kgm2: float = _TABLE_I.I_S_kgm2
    I_R_kgm2: float = _TABLE_I.I_R_kgm2
    g_m_per_s2: float = _TABLE_I.g_m_s2

    @property
    def m_kg(self) -> float:
        return self.m_S_kg + self.m_R_kg

    @property
    def k_Nms_per_rad_s(self) -> float:
        """Impulse per rad/s of relative flywheel speed, I_S I_R / (I_S + I_R) (eqs. 8-9)."""
        return self.I_S_kgm2 * self.I_R_kgm2 / (self.I_S_kgm2 + self.I_R_kgm2)

    def as_array(self) -> npt.NDArray[np.float64]:
        """[m, I_S, I_R, g] as float64, the layout the numba kernels take."""
        return np.array([self.m_kg, self.I_S_kgm2, self.I_R_kgm2, self.g_m_per_s2])


TABLE_I = Params()
