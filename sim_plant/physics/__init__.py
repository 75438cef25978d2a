"""Rigid-body plant of Robbit: planar body + flywheel, unilateral Coulomb
contact solved exactly per step, pin brake; numba kernels shared by the
stepping Plant (HIL) and simulate_batch (sweeps)."""

from __future__ import annotations

from sim_plant.numba_cache import ensure_cache_dir

ensure_cache_dir()  # before the first @njit(cache=True) kernel is defined below

from .params import RobotParams, ParamError
from .shapes import Disc, Ellipse, CurveShape, Shape, ShapeError
from .plant import Plant, PlantInputError, PlantDivergedError, Engagement, PHASE_NAMES
from .batch import simulate_batch, rest_state

__all__ = ["RobotParams", "ParamError", "Disc", "Ellipse", "CurveShape", "Shape", "ShapeError",
           "Plant", "PlantInputError", "PlantDivergedError", "Engagement", "PHASE_NAMES",
           "simulate_batch", "rest_state"]
