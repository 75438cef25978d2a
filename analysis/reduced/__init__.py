"""Reduced (analytic, no-slip) model of a strictly convex hopper with a flywheel.

Stance: rolling constraint (paper eqs. 1-3, eq. 15 for the off-centred disc);
brake: momentum exchange (eqs. 8-9); take-off test (eq. 6); ballistic flight
(eqs. 12-14); inelastic no-slip touchdown (eq. 5).
"""
from analysis.reduced.params import Params, TABLE_I
from analysis.reduced.shapes import OffsetDisc, Ellipse

__all__ = ["Params", "TABLE_I", "OffsetDisc", "Ellipse"]
