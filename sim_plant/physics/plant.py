# cython: annotation_typing=False
"""Stepping plant object for the HIL harness: body + flywheel + contact + brake.

All stepping happens in the numba kernel (kernel.advance), called once per
`advance`; this class only validates inputs and exposes the state in SI
units. Angles in rad, positive counter-clockwise; x forward, y up, ground at
y = 0; positive motor torque spins the flywheel positive and the body
negative, which rolls the robot towards +x.

Compiled by Cython (sim_plant/accel.py): the directive above keeps its type
hints mere hints, not C types, so the compiled copy computes what the source does.
"""

from __future__ import annotations

import math
from collections import namedtuple
from typing import Any

import numpy as np

from . import kernel as K
from .params import RobotParams
from .shapes import Disc, Shape

PHASE_NAMES = ("flight", "roll", "slide")
MAX_ADVANCE_S = 600.0   # one call is one uninterruptible kernel run

Engagement = namedtuple(
    "Engagement",
    "t_s impulse_Nms rel_speed_before_rad_s ideal_impulse_Nms brake_impulse_Nms previous_flew")

STATE_KEYS = ("x", "y", "phi", "phi_R", "dx", "dy", "dphi", "dphi_R")
# the state's indices as plain ints for the readings below: they go through a memoryview
# of the state (a Python float per read, no numpy scalar to build and convert), as the
# harness reads them at every tick
_T, _X, _Y, _PHI, _PHIR = K.S_T, K.S_X, K.S_Y, K.S_PHI, K.S_PHIR
_DX, _DY, _DPHI, _DPHIR = K.S_DX, K.S_DY, K.S_DPHI, K.S_DPHIR
_FN, _FT, _LOCKED, _BLOCK, _PHASE = K.S_FN, K.S_FT, K.S_LOCKED, K.S_BLOCK, K.S_PHASE
_STATE_IDX = (K.S_X, K.S_Y, K.S_PHI, K.S_PHIR, K.S_DX, K.S_DY, K.S_DPHI, K.S_DPHIR)


class PlantInputError(ValueError):
    """A command or initial state given to the plant is invalid."""


class PlantDivergedError(RuntimeError):
    """The integration produced non-finite numbers."""


class Plant:
    """Planar Robbit plant, time-stepped at dt_s (s).

    state: None (rest in the stable equilibrium, CoM below the disc centre)
    or a dict with any of STATE_KEYS (SI units, missing ones 0 except y,
    which defaults to resting on the ground at the given phi).
    """

    def __init__(self, params: RobotParams | None = None, shape: Shape | None = None, dt_s: float = 2e-4,
                 state: dict[str, float] | None = None) -> None:
        self.params = params if params is not None else RobotParams()
        if not isinstance(self.params, RobotParams):
            raise PlantInputError("params must be a RobotParams")
        self.shape = shape if shape is not None else Disc(self.params.R_m, self.params.a_m)
        if not (hasattr(self.shape, "kernel_params") and hasattr(self.shape, "table")):
            raise PlantInputError("shape must be a Disc, Ellipse or CurveShape, got %r"
                                  % (self.shape,))
        if not _is_finite(dt_s) or not 1e-7 <= dt_s <= 1e-2:
            raise PlantInputError("dt_s must be within [1e-7, 1e-2] s, got %r" % (dt_s,))
        self.dt_s = float(dt_s)
        self._p = K.pack_params(self.params, self.shape, self.dt_s)
        self._tab = self.shape.table
        self._s = np.zeros(K.N_STATE)
        self._m = self._s.data  # a memoryview of the same memory: every kernel step shows in it
        self._eng = np.zeros((8, K.ENG_FIELDS))
        self._t_goal_s = 0.0
        self.engagements: list[tuple[float, float, float]] = []  # (t_s, impulse_Nms, rel_speed_before_rad_s)
        self.engagement_details: list[Engagement] = []
        self.set_state(state)

    # -- state ---------------------------------------------------------------------
    def ground_height_m(self, phi_rad: float) -> float:
        """CoM height (m) that puts the foot on the ground at body angle phi_rad."""
        return -float(self.shape.sigma(float(phi_rad))[1])

    def set_state(self, state: dict[str, float] | None = None) -> None:
        """Replace the mechanical state (brake released, time kept)."""
        s = self._s
        t = s[K.S_T]
        s[:] = 0.0
        s[K.S_T] = t
        if state is None:
            state = {"phi": self.shape.rest_angle_rad}
        if not isinstance(state, dict):
            raise PlantInputError("state must be a dict with keys from %r" % (STATE_KEYS,))
        bad = set(state) - set(STATE_KEYS)
        if bad:
            raise PlantInputError("unknown state keys %r; allowed %r" % (sorted(bad), STATE_KEYS))
        for key, idx in zip(STATE_KEYS, _STATE_IDX):
            v = state.get(key, 0.0)
            if not _is_finite(v):
                raise PlantInputError("state[%r] must be finite, got %r" % (key, v))
            s[idx] = float(v)
        y0 = self.ground_height_m(s[K.S_PHI])
        if "y" not in state:
            s[K.S_Y] = y0
        elif s[K.S_Y] < y0 - 1e-6:
            raise PlantInputError("state penetrates the ground by %.3g m (y=%r, contact "
                                  "needs y >= %r)" % (y0 - s[K.S_Y], s[K.S_Y], y0))
        s[K.S_PHASE] = K.PHASE_ROLL if s[K.S_Y] <= y0 + 1e-12 else K.PHASE_FLIGHT
        self._t_goal_s = s[K.S_T]

    def state_dict(self) -> dict[str, float]:
        return {k: float(self._s[i]) for k, i in zip(STATE_KEYS, _STATE_IDX)}

    # -- commands ------------------------------------------------------------------
    def advance(self, duration_s: float, motor_torque_Nm: float) -> None:
        """Integrate duration_s (s) at constant motor torque (N m, on the flywheel).

        Whole substeps of dt_s; a remainder is carried to the next call, so
        the plant time never drifts from the sum of the durations.
        """
        if not _is_finite(duration_s) or not 0.0 <= duration_s <= MAX_ADVANCE_S:
            raise PlantInputError("duration_s must be within [0, %g] s, got %r"
                                  % (MAX_ADVANCE_S, duration_s))
        if not _is_finite(motor_torque_Nm):
            raise PlantInputError("motor_torque_Nm must be finite, got %r" % (motor_torque_Nm,))
        s = self._s
        self._t_goal_s += duration_s
        n = int((self._t_goal_s - self._m[_T]) / self.dt_s + 1e-6)
        if n <= 0:
            return
        ne = K.advance(s, self._p, self._tab, float(motor_torque_Nm), n, self._eng)
        if ne < 0:
            raise PlantDivergedError("plant state became non-finite near t=%.6f s" % s[K.S_T])
        for k in range(min(ne, self._eng.shape[0])):
            row = self._eng[k]
            e = Engagement(float(row[0]), float(row[1]), float(row[2]), float(row[3]), float(row[4]), bool(row[5]))
            self.engagements.append((e.t_s, e.impulse_Nms, e.rel_speed_before_rad_s))
            self.engagement_details.append(e)

    def set_block(self, inserted: bool) -> None:
        """Brake block in (True) or out (False). Out releases a locked pin at once."""
        if not isinstance(inserted, (bool, int)) and not isinstance(inserted, np.bool_):
            raise PlantInputError("inserted must be a bool, got %r" % (inserted,))
        if inserted:
            self._s[K.S_BLOCK] = 1.0
        else:
            self._s[K.S_BLOCK] = 0.0
            self._s[K.S_LOCKED] = 0.0
            self._s[K.S_FORCE] = 0.0

    def engage_now(self) -> None:
        """Ideal brake: insert the block and lock at the next substep, whatever the pins."""
        self._s[K.S_BLOCK] = 1.0
        self._s[K.S_FORCE] = 1.0

    # -- readings ------------------------------------------------------------------
    t_s = property(lambda self: self._m[_T])
    x = property(lambda self: self._m[_X])
    y = property(lambda self: self._m[_Y])
    phi = property(lambda self: self._m[_PHI])
    phi_R = property(lambda self: self._m[_PHIR])
    dx = property(lambda self: self._m[_DX])
    dy = property(lambda self: self._m[_DY])
    dphi = property(lambda self: self._m[_DPHI])
    dphi_R = property(lambda self: self._m[_DPHIR])
    normal_force_N = property(lambda self: self._m[_FN])
    tangential_force_N = property(lambda self: self._m[_FT])
    brake_locked = property(lambda self: self._m[_LOCKED] != 0.0)
    block_inserted = property(lambda self: self._m[_BLOCK] != 0.0)
    motor_work_J = property(lambda self: float(self._s[K.S_WORK]),
                            doc="Cumulative work of the motor torque on the relative angle (J).")
    flew_since_engagement = property(
        lambda self: bool(self._s[K.S_FLEW] != 0.0),
        doc="A flight of >= MIN_FLIGHT_S happened since the last engagement (metrics: a hop).")
    lcp_fallbacks = property(lambda self: int(self._s[K.S_FALLBACK]),
                             doc="Contact steps where no Coulomb case was consistent (expect 0).")

    @property
    def rel_angle_rad(self) -> float:
        """Flywheel angle relative to the body (rad), + = positive motor torque direction."""
        m = self._m
        return m[_PHIR] - m[_PHI]

    @property
    def rel_speed_rad_s(self) -> float:
        m = self._m
        return m[_DPHIR] - m[_DPHI]

    @property
    def phase(self) -> str:
        return PHASE_NAMES[int(self._m[_PHASE])]

    @property
    def phases_in_last_advance(self) -> set[str]:
        """Names of all phases any substep of the last advance ended in (a
        touchdown or lift-off inside one tick shows here, not only in phase)."""
        mask = int(self._s[K.S_PHASE_MASK])
        return {name for i, name in enumerate(PHASE_NAMES) if mask >> i & 1}

    @property
    def gap_m(self) -> float:
        """Height of the lowest foot point above the ground (m)."""
        return self._s[K.S_Y] - self.ground_height_m(self._s[K.S_PHI])

    def energy_J(self) -> float:
        """Kinetic + potential energy (J), potential zero at CoM height 0."""
        s = self._s
        pr = self.params
        m = pr.m_kg
        return (0.5 * m * (s[K.S_DX] ** 2 + s[K.S_DY] ** 2)
                + 0.5 * pr.I_S_kgm2 * s[K.S_DPHI] ** 2
                + 0.5 * pr.I_R_kgm2 * s[K.S_DPHIR] ** 2
                + m * pr.g_m_s2 * s[K.S_Y])

    def angular_momentum_Nms(self) -> float:
        """Total angular momentum about the CoM (N m s): I_S dphi + I_R dphi_R."""
        return self.params.I_S_kgm2 * self._s[K.S_DPHI] + self.params.I_R_kgm2 * self._s[K.S_DPHIR]


def _is_finite(v: Any) -> bool:
    try:
        return math.isfinite(v)
    except TypeError:
        return False
