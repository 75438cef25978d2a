"""How good a least-squares fit is and what its data support: parameter covariance
from the Jacobian, the condition of the problem, and the parameters to report."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .record import Array, IntArray

SUPPORTED_REL_SIGMA = 0.2  # a parameter known to better than 20 % of its value is reported


@dataclass(frozen=True)
class FitQuality:
    """``sigma`` per parameter (same units as the parameters), the residual scale
    ``s`` (rms of the scaled residuals over the degrees of freedom), the Jacobian's
    condition number, ``supported`` per parameter and the poorly determined
    directions (unit vectors over the parameters, with their relative sigma)."""

    sigma: Array
    s: float
    condition: float
    supported: tuple[bool, ...]
    weak_directions: tuple[tuple[tuple[float, ...], float], ...]


def quality(jac: Array, resid: Array, values: Array, scale: Array, clusters: IntArray | None = None) -> FitQuality:
    """The fit's quality at ``values`` (parameters), ``jac`` = d resid / d (values /
    scale). Covariance in the scaled coordinates by the SVD (a singular direction gets
    an infinite sigma instead of a made-up number): with ``clusters`` (a label per
    residual: one hop of one run) the cluster-robust sandwich (J^T J)^-1 (sum over
    clusters of J_c^T r_c r_c^T J_c) (J^T J)^-1, since a replay's residuals are
    correlated within a hop and the model's own error dominates the tracking noise;
    without, s^2 (J^T J)^-1."""
    m, n = jac.shape
    dof = max(m - n, 1)
    s = float(np.sqrt(resid @ resid / dof))
    u, sv, vt = np.linalg.svd(jac, full_matrices=False)
    tiny = sv <= sv.max() * 1e-9 if sv.size else np.zeros(0, dtype=bool)
    inv = np.where(tiny, 0.0, 1.0 / np.where(tiny, 1.0, sv) ** 2)
    if clusters is None:
        var_scaled = (vt.T ** 2) @ inv * s * s
    else:
        bread = vt.T @ np.diag(inv) @ vt
        meat = np.zeros((n, n))
        for c in np.unique(clusters):
            g = jac[clusters == c].T @ resid[clusters == c]
            meat += np.outer(g, g)
        ncl = np.unique(clusters).size
        meat *= ncl / max(ncl - n, 1)  # small-sample correction
        var_scaled = np.diag(bread @ meat @ bread).copy()
    var_scaled[np.any(np.abs(vt[tiny]) > 1e-3, axis=0)] = np.inf
    sigma = np.sqrt(var_scaled) * np.abs(scale)
    rel = sigma / np.maximum(np.abs(values), 1e-300)
    weak = tuple((tuple(float(v) for v in vt[i]), float(s / sv[i]) if not tiny[i] else float("inf"))
                 for i in range(n) if tiny[i] or s / sv[i] > SUPPORTED_REL_SIGMA)
    cond = float(sv.max() / sv.min()) if sv.size and sv.min() > 0 else float("inf")
    return FitQuality(sigma, s, cond, tuple(bool(r < SUPPORTED_REL_SIGMA) for r in rel), weak)
