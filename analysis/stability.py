"""Stability of the fixed points (Fig. 5a) and what unstable ones converge to.

The linearised return map A = d z1 / d z0 (eq. 18) comes from the variational
equations carried by analysis.reduced.return_map.cycle (appendix eqs. 22-34);
jacobian_fd gives the finite-difference counterpart for cross-checks.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt
import numba
from numba import njit, prange

from analysis.progress import bar, chunk_size, one_iteration_at_a_time
from analysis.reduced.params import TABLE_I, Params
from analysis.reduced.return_map import NDIAG, OK, STANCE_DT_S, cycle, return_map
from analysis.reduced.shapes import OffsetDisc, ReducedShape, contact
from analysis.reduced.stance import Vec
from analysis.reduced.simulate import NSTAT, RESUME_TOUCHDOWN, interleave, run

# classification of the iterated map from a perturbed fixed point
CLASS_NONE = 0          # not classified (stable, or no fixed point)
CLASS_APERIODIC = -1    # bounded, no period <= MAX_PERIOD found
CLASS_STOPS = -3        # too few brakes: the gait dies out
MAX_PERIOD = 8
CLASS_NAMES = {CLASS_NONE: "not classified", CLASS_APERIODIC: "aperiodic", CLASS_STOPS: "hopping stops"}


def class_name(code: int) -> str:
    """Readable name of a classification code (k > 0: period-k cycle)."""
    if code > 0:
        return "period %d" % code
    return CLASS_NAMES[int(code)]


def jacobian(phi0: float, dphi0: float, T_Nm: float, dzeta_Nms: float, shape: ReducedShape | None = None,
             params: Params | None = None, dt_s: float = STANCE_DT_S) -> Vec:
    """Analytic (variational) d z1 / d z0 (2x2) at fixed beta."""
    r = return_map(phi0, dphi0, T_Nm, dzeta_Nms, shape, params, dt_s)
    if r["status"] != OK:
        raise ValueError("return map undefined here: %s" % r["reason"])
    return r["jac"][:, :2].copy()


def jacobian_fd(phi0: float, dphi0: float, T_Nm: float, dzeta_Nms: float, shape: ReducedShape | None = None,
                params: Params | None = None, dt_s: float = STANCE_DT_S, eps: float = 1e-6) -> Vec:
    """Central finite-difference d z1 / d z0 (2x2) at fixed beta."""
    z = np.array([phi0, dphi0], dtype=float)
    A = np.zeros((2, 2))
    for j in range(2):
        e = np.zeros(2)
        e[j] = eps * max(1.0, abs(z[j]))
        up, um = z + e, z - e
        zp = return_map(up[0], up[1], T_Nm, dzeta_Nms, shape, params, dt_s)
        zm = return_map(um[0], um[1], T_Nm, dzeta_Nms, shape, params, dt_s)
        if zp["status"] != OK or zm["status"] != OK:
            raise ValueError("return map undefined near the point")
        A[:, j] = (zp["z1"] - zm["z1"]) / (2.0 * e[j])
    return A


@njit(cache=True)
def iterate_map(sh: Vec, P: Vec, phi0: float, dphi0: float, T: float, dz: float, h: float, n: int, zs: Vec) -> int:
    """Iterate the return map n times from (phi0, dphi0); zs (n+1 x 2) gets the iterates.

    Returns the number of successful iterations (< n if the map failed).
    """
    jac = np.zeros((2, 4))
    diag = np.zeros(NDIAG)
    zs[0, 0] = phi0
    zs[0, 1] = dphi0
    for i in range(n):
        st = cycle(sh, P, zs[i, 0], zs[i, 1], T, dz, h, jac, diag)
        if st != OK:
            return i
        zs[i + 1, 0] = diag[5]
        zs[i + 1, 1] = diag[6]
    return n


@njit(cache=True)
def _period(zs, n, tol):
    """Smallest p <= MAX_PERIOD with zs[a] == zs[a - p] over the last MAX_PERIOD rows (n rows)."""
    for p in range(1, MAX_PERIOD + 1):
        good = True
        for q in range(1, MAX_PERIOD + 1):
            a = n - q
            b = a - p
            if b < 0:
                good = False
                break
            if abs(zs[a, 0] - zs[b, 0]) > tol or abs(zs[a, 1] - zs[b, 1]) > tol * max(1.0, abs(zs[a, 1])):
                good = False
                break
        if good:
            return p
    return CLASS_APERIODIC


@njit(cache=True, parallel=True)
def _classify(sh, P, phi, dphi, T, dz, cycle_s, idx, dt, n_cycles, perturb, tol, out):
    """Classify the points ``idx`` (flat indices) into ``out`` in place; each point on its
    own, so any split of the points into calls gives the same codes."""
    m = idx.shape[0]
    I = P[1]
    order = interleave(m)
    for q in prange(m):
        i = idx[order[q]]
        # start just after the brake of the perturbed fixed point, in flight
        ph = phi[i] + perturb
        sx, sy, rho, drho = contact(sh, ph)
        s0 = np.empty(7)
        s0[0] = 0.0
        s0[1] = -sy
        s0[2] = ph
        s0[3] = sy * dphi[i]
        s0[4] = -sx * dphi[i]
        s0[5] = dphi[i] + dz[i] / I
        s0[6] = s0[5]
        brakes = np.zeros((3 * n_cycles + 8, 5))
        traj = np.zeros((1, 6))
        st = np.zeros(NSTAT)
        nb = run(sh, P, T[i], dz[i], n_cycles * cycle_s[i], dt, RESUME_TOUCHDOWN, 0.0, 0, traj,
                 brakes, st, s0, 1)
        if nb < 2 * MAX_PERIOD + 2:
            out[i] = CLASS_STOPS
            continue
        zs = brakes[:nb, 2:4]
        out[i] = _period(zs, nb, tol)


def classify_unstable(result: Mapping[str, Any], n_cycles: int = 150, perturb_rad: float = 1e-4,
                      tol: float = 1e-5, shape: ReducedShape | None = None, params: Params | None = None,
                      dt_s: float = 2e-3, which: str = "unstable", progress: bool = False,
                      chunk_points: int | None = None) -> npt.NDArray[np.int64]:
    """Simulate (reduced model, torque resumes at touchdown) from each fixed point nudged by
    perturb_rad in phi, for n_cycles nominal cycles, and classify the brake-state sequence.

    Brakes that fail to lift the body off (eq. 6) are part of the sequence, as in
    the paper's period-2 gaits. Returns an int array over the grid: k > 0 period-k
    (brakes per period), -1 aperiodic, -3 hopping stops, 0 not classified.
    The points go ``chunk_points`` per call (default: about 30
    calls) so that
    ``progress`` (analysis.progress.bar on stderr) can move; the codes are the same for
    any chunk size.
    """
    sh = (shape or OffsetDisc()).vector
    P = (params or TABLE_I).as_array()
    ok = result["reason"] == OK
    mask = ok & (result["max_abs_eig"] > 1.0) if which == "unstable" else ok
    flat = lambda a: np.ascontiguousarray(np.where(ok, a, 0.0), dtype=float).ravel()
    cyc = flat(result["flight_s"] + result["stance_s"])
    phi, dphi, T, dz = (flat(result[k]) for k in ("phi_rad", "dphi0_rad_s", "T_Nm", "dzeta_Nms"))
    todo = np.flatnonzero(mask.ravel())
    cls = np.zeros(mask.size, dtype=np.int64)
    step = chunk_points or chunk_size(todo.size, numba.get_num_threads())
    pbar = bar(todo.size, "stability", "points", enabled=progress, tqdm_unit="pt")
    with one_iteration_at_a_time():
        for k0 in range(0, todo.size, step):
            part = todo[k0:k0 + step]
            _classify(sh, P, phi, dphi, T, dz, cyc, part, dt_s, int(n_cycles), perturb_rad, tol, cls)
            if pbar is not None:
                pbar.update(part.size)
    if pbar is not None:
        pbar.close()
    return cls.reshape(ok.shape)


def class_counts(cls: npt.NDArray[np.int64]) -> dict[str, int]:
    """{class name: count} for the classified points."""
    codes, counts = np.unique(cls[cls != CLASS_NONE], return_counts=True)
    return {class_name(int(c)): int(n) for c, n in zip(codes, counts)}
