"""Fixed-point controls beta* = (T*, dzeta*) on a (take-off angle, take-off energy) grid (Fig. 4).

For each pre-take-off state z0 = (phi0, dphi0) we solve Gamma(z0, beta) = z0 for
beta by Newton's method, using the analytic sensitivities of the return map
(d z1 / d beta), warm-started from neighbouring grid points and run in parallel
over grid rows (numba prange). The same evaluation gives d z1 / d z0, the
linearised return map of eq. 18, so stability comes for free.

Take-off energy E [J] is the body's energy just before take-off, kinetic
J(phi0) dphi0^2 / 2 plus potential relative to the resting posture phi = 0;
dphi0 < 0 (forward rolling). Default grid (documented choice, inferred from the
paper's Figs. 4-5 and text): phi0 in [-0.9, -0.05] rad (the disc only takes
off for phi0 < 0, eq. 6; beyond about -0.9 rad the posture alone costs more
than the energy range) and E in [0.01, 0.5] J.
"""

from __future__ import annotations

import math
import os
import time
from typing import Any

import numpy as np
import numpy.typing as npt
import numba
from numba import njit, prange

from analysis.progress import bar, chunk_size, one_iteration_at_a_time
from analysis.reduced.params import TABLE_I, Params
from analysis.reduced.return_map import (
    ENERGY_BELOW_POSTURE, NDIAG, NO_CONVERGENCE, NONPHYSICAL, OK, REASONS, STANCE_DT_S, cycle,
)
from analysis.reduced.shapes import OffsetDisc, ReducedShape
from analysis.reduced.simulate import interleave
from analysis.reduced.stance import Vec, rate_for_energy
from atomic_io import atomic_write

PHI_RANGE_RAD = (-0.9, -0.05)
ENERGY_RANGE_J = (0.01, 0.5)
TOL = 1e-10
MAXIT = 40
# cold-start guesses for (T [Nm], dzeta [Nms])
_T_GUESS = np.array([0.05, 0.1, 0.2, 0.35, 0.6, 1.0])
_DZ_GUESS = np.array([0.01, 0.02, 0.035, 0.05, 0.07, 0.1])

# fixed_point_grid's result: arrays over the grid (axis 0 energy, axis 1 angle) and
# scalars such as elapsed_s (np.float64); later steps add their own keys
GridResult = dict[str, Any]


@njit(cache=True)
def _residual(sh, P, phi0, dphi0, T, dz, h, jac, diag):
    st = cycle(sh, P, phi0, dphi0, T, dz, h, jac, diag)
    if st != OK:
        return st, math.inf, 0.0, 0.0
    r0 = diag[5] - phi0
    r1 = diag[6] - dphi0
    return st, max(abs(r0), abs(r1)), r0, r1


@njit(cache=True)
def newton(sh: Vec, P: Vec, phi0: float, dphi0: float, T: float, dz: float, h: float, tol: float, maxit: int,
           jac: Vec, diag: Vec) -> tuple[int, float, float, float, int]:
    """Newton on beta from (T, dz); returns (status, T, dz, residual, iterations).

    The residual is max(|phi1 - phi0| [rad], |dphi1 - dphi0| [rad/s]). Steps are
    capped to half the current value and backtracked while the residual grows.
    """
    st, res, r0, r1 = _residual(sh, P, phi0, dphi0, T, dz, h, jac, diag)
    if st != OK:
        return st, T, dz, res, 0
    it = 0
    while it < maxit:
        if res < tol:
            return OK, T, dz, res, it
        a = jac[0, 2]
        b = jac[0, 3]
        c = jac[1, 2]
        d = jac[1, 3]
        det = a * d - b * c
        if det == 0.0 or not math.isfinite(det):
            return NO_CONVERGENCE, T, dz, res, it
        dT = -(d * r0 - b * r1) / det
        dD = -(-c * r0 + a * r1) / det
        lim_T = 0.5 * max(abs(T), 0.02)
        lim_D = 0.5 * max(abs(dz), 0.005)
        s = 1.0
        if abs(dT) * s > lim_T:
            s = lim_T / abs(dT)
        if abs(dD) * s > lim_D:
            s = lim_D / abs(dD)
        accepted = False
        for _ in range(12):
            Tn = T + s * dT
            Dn = dz + s * dD
            st2, res2, q0, q1 = _residual(sh, P, phi0, dphi0, Tn, Dn, h, jac, diag)
            if st2 == OK and res2 < res:
                T = Tn
                dz = Dn
                res = res2
                r0 = q0
                r1 = q1
                accepted = True
                break
            s *= 0.5
        it += 1
        if not accepted:
            # restore the Jacobian at the current point before giving up
            _residual(sh, P, phi0, dphi0, T, dz, h, jac, diag)
            return NO_CONVERGENCE, T, dz, res, it
    if res < tol:
        return OK, T, dz, res, it
    return NO_CONVERGENCE, T, dz, res, it


@njit(cache=True)
def _eig_max_abs(A00, A01, A10, A11):
    tr = A00 + A11
    det = A00 * A11 - A01 * A10
    disc = 0.25 * tr * tr - det
    if disc >= 0.0:
        r = math.sqrt(disc)
        return max(abs(0.5 * tr + r), abs(0.5 * tr - r))
    return math.sqrt(abs(det))


@njit(cache=True)
def solve_point(sh: Vec, P: Vec, phi0: float, E: float, T0: float, D0: float, warm: bool, h: float, tol: float,
                maxit: int, out: Vec) -> int:
    """Solve one grid point; out = [status, T, dz, residual, iters, A00, A01, A10, A11, dphi0, diag...]."""
    jac = np.zeros((2, 4))
    diag = np.zeros(NDIAG)
    for i in range(out.shape[0]):
        out[i] = math.nan
    dphi0 = rate_for_energy(sh, P, phi0, E)
    out[9] = dphi0
    if not (dphi0 < 0.0):
        out[0] = ENERGY_BELOW_POSTURE
        return ENERGY_BELOW_POSTURE
    best = -1
    if warm:
        st, T, dz, res, it = newton(sh, P, phi0, dphi0, T0, D0, h, tol, maxit, jac, diag)
        if st == OK and T > 0.0 and dz > 0.0:
            best = 0
    if best < 0:
        # cold start: rank the guesses by their residual, Newton from the best few
        nT = _T_GUESS.shape[0]
        nD = _DZ_GUESS.shape[0]
        score = np.full(nT * nD, math.inf)
        for a in range(nT):
            for b in range(nD):
                stg, rg, _, _ = _residual(sh, P, phi0, dphi0, _T_GUESS[a], _DZ_GUESS[b], h, jac, diag)
                score[a * nD + b] = rg / max(abs(dphi0), 1.0) if stg == OK else math.inf
        order = np.argsort(score)
        st = NO_CONVERGENCE
        T = math.nan
        dz = math.nan
        res = math.inf
        it = 0
        for q in range(6):
            g = order[q]
            if not math.isfinite(score[g]):
                break
            st, T, dz, res, it = newton(sh, P, phi0, dphi0, _T_GUESS[g // nD], _DZ_GUESS[g % nD],
                                        h, tol, maxit, jac, diag)
            if st == OK and T > 0.0 and dz > 0.0:
                break
    if st == OK and not (T > 0.0 and dz > 0.0):
        st = NONPHYSICAL
    out[0] = st
    out[1] = T
    out[2] = dz
    out[3] = res
    out[4] = it
    if st == OK:
        out[5] = jac[0, 0]
        out[6] = jac[0, 1]
        out[7] = jac[1, 0]
        out[8] = jac[1, 1]
        for i in range(NDIAG):
            out[10 + i] = diag[i]
    return st


NOUT = 10 + NDIAG


@njit(cache=True)
def _sweep_row(sh, P, phis, E, row, j0, T0, D0, warm0, h, tol, maxit):
    """Solve one energy row outwards from column j0, warm-starting from the neighbour."""
    n = phis.shape[0]
    ok = warm0
    solve_point(sh, P, phis[j0], E, T0, D0, ok, h, tol, maxit, row[j0])
    for direction in (1, -1):
        j = j0 + direction
        while 0 <= j < n:
            prev = row[j - direction]
            w = prev[0] == OK
            solve_point(sh, P, phis[j], E, prev[1], prev[2], w, h, tol, maxit, row[j])
            j += direction


@njit(cache=True)
def _seed_column(sh, P, phis, Es, j0, h, tol, maxit):
    """The seed column j0, sequential in energy (from the top) so each point warm-starts
    from the last converged one; returns (seedT, seedD), NaN where no seed."""
    nE = Es.shape[0]
    seedT = np.full(nE, math.nan)
    seedD = np.full(nE, math.nan)
    tmp = np.zeros(NOUT)
    warm = False
    T0 = 0.0
    D0 = 0.0
    for i in range(nE - 1, -1, -1):
        st = solve_point(sh, P, phis[j0], Es[i], T0, D0, warm, h, tol, maxit, tmp)
        if st == OK:
            T0 = tmp[1]
            D0 = tmp[2]
            warm = True
            seedT[i] = T0
            seedD[i] = D0
        else:
            warm = False
    return seedT, seedD


@njit(cache=True, parallel=True)
def _rows(sh, P, phis, Es, out, i0, i1, j0, seedT, seedD, h, tol, maxit):
    """Energy rows i0 .. i1-1 of ``out`` (in place), each from its seed outwards. A row
    depends only on its seed, so any split of the rows into calls gives the same bits."""
    order = interleave(i1 - i0)
    for q in prange(i1 - i0):
        i = i0 + order[q]
        w = math.isfinite(seedT[i])
        _sweep_row(sh, P, phis, Es[i], out[i], j0, seedT[i], seedD[i], w, h, tol, maxit)


@njit(cache=True, parallel=True)
def _repair(sh, P, phis, Es, out, h, tol, maxit):
    """Retry failed points from any converged 4-neighbour (in place); returns the number fixed."""
    nE = Es.shape[0]
    nP = phis.shape[0]
    snap = out.copy()
    fixed = np.zeros(nE, dtype=np.int64)
    order = interleave(nE)
    for q in prange(nE):
        i = order[q]
        tmp = np.zeros(NOUT)
        for j in range(nP):
            if snap[i, j, 0] == OK or snap[i, j, 0] == ENERGY_BELOW_POSTURE:
                continue
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                a = i + di
                b = j + dj
                if 0 <= a < nE and 0 <= b < nP and snap[a, b, 0] == OK:
                    st = solve_point(sh, P, phis[j], Es[i], snap[a, b, 1], snap[a, b, 2], True,
                                     h, tol, maxit, tmp)
                    if st == OK:
                        for c in range(NOUT):
                            out[i, j, c] = tmp[c]
                        fixed[i] += 1
                        break
    return fixed.sum()


def fixed_point_grid(n_phi: int = 150, n_E: int = 150, phi_range_rad: tuple[float, float] = PHI_RANGE_RAD,
                     energy_range_J: tuple[float, float] = ENERGY_RANGE_J, shape: ReducedShape | None = None,
                     params: Params | None = None, dt_s: float = STANCE_DT_S, tol: float = TOL, maxit: int = MAXIT,
                     repair_passes: int = 3, progress: bool = False,
                     chunk_rows: int | None = None) -> GridResult:
    """Fixed points and their linearised return maps on an n_E x n_phi grid.

    Returns a dict of arrays (axis 0 energy, axis 1 angle): phi_rad, energy_J, T_Nm,
    dzeta_Nms, residual, reason (codes in analysis.reduced.return_map.REASONS),
    dphi0_rad_s, A (.., 2, 2) linearised map d z1 / d z0, eig (.., 2) complex
    eigenvalues, max_abs_eig, flight_s, stance_s, min_normal_force_N, liftoff
    (True where the stance needs a pulling ground, lambda_N < 0), elapsed_s.

    The rows are solved ``chunk_rows`` energy rows per call (default: about
    30 calls), so that ``progress`` (analysis.progress.bar on stderr) can move;
    the result is the same bits for any chunk size.
    """
    if n_phi < 2 or n_E < 2:
        raise ValueError("grid needs at least 2 x 2 points, got %d x %d" % (n_E, n_phi))
    if not (phi_range_rad[0] < phi_range_rad[1] < 0.0 and phi_range_rad[0] > -math.pi):
        raise ValueError("take-off angles must lie in (-pi, 0) rad for a take-off (eq. 6), got %r"
                         % (phi_range_rad,))
    if not (0.0 <= energy_range_J[0] < energy_range_J[1]):
        raise ValueError("energy range must be increasing and >= 0 J, got %r" % (energy_range_J,))
    sh = (shape or OffsetDisc()).vector
    P = (params or TABLE_I).as_array()
    phis = np.linspace(phi_range_rad[0], phi_range_rad[1], n_phi)
    Es = np.linspace(energy_range_J[0], energy_range_J[1], n_E)
    t0 = time.perf_counter()
    j0 = n_phi // 2
    seedT, seedD = _seed_column(sh, P, phis, Es, j0, dt_s, tol, maxit)
    out = np.full((n_E, n_phi, NOUT), math.nan)
    rows = chunk_rows or chunk_size(n_E, numba.get_num_threads())
    pbar = bar(n_E, "fixed points", "energy rows", enabled=progress, tqdm_unit="row")
    with one_iteration_at_a_time():
        for i0 in range(0, n_E, rows):
            i1 = min(n_E, i0 + rows)
            _rows(sh, P, phis, Es, out, i0, i1, j0, seedT, seedD, dt_s, tol, maxit)
            if pbar is not None:
                pbar.update(i1 - i0)
    if pbar is not None:
        pbar.close()
    for _ in range(repair_passes):
        if _repair(sh, P, phis, Es, out, dt_s, tol, maxit) == 0:
            break
    elapsed = time.perf_counter() - t0
    return _pack(out, phis, Es, elapsed)


def _pack(out, phis, Es, elapsed):
    reason = out[..., 0].astype(np.int64)
    A = out[..., 5:9].reshape(out.shape[:2] + (2, 2))
    ok = reason == OK
    eig = np.full(out.shape[:2] + (2,), np.nan + 0j)
    if ok.any():
        eig[ok] = np.linalg.eigvals(A[ok])
    max_abs = np.where(ok, np.abs(eig).max(axis=-1), np.nan)
    PHI, E = np.meshgrid(phis, Es)
    return {
        "phi_rad": PHI, "energy_J": E, "T_Nm": np.where(ok, out[..., 1], np.nan),
        "dzeta_Nms": np.where(ok, out[..., 2], np.nan), "residual": np.where(ok, out[..., 3], np.nan),
        "iterations": out[..., 4], "reason": reason, "dphi0_rad_s": out[..., 9], "A": A, "eig": eig,
        "max_abs_eig": max_abs, "flight_s": out[..., 10], "stance_s": out[..., 11],
        "min_normal_force_N": out[..., 14], "liftoff": ok & (out[..., 14] < 0.0),
        "elapsed_s": np.float64(elapsed),
    }


def reason_counts(result: GridResult) -> dict[str, int]:
    """{reason text: count} over the grid."""
    codes, counts = np.unique(result["reason"], return_counts=True)
    return {REASONS.get(int(c), "code %d" % c): int(n) for c, n in zip(codes, counts)}


def save_npz(result: GridResult, path: str | os.PathLike[str]) -> None:
    """Write the grid result (plus reason legend) to an .npz file."""
    legend = np.array(["%d: %s" % (k, v) for k, v in sorted(REASONS.items())])
    data: dict[str, Any] = {k: v for k, v in result.items() if k != "reason_legend"}
    path = os.fspath(path)
    if not path.endswith(".npz"):  # what np.savez_compressed does with a file name
        path += ".npz"
    with atomic_write(path, "wb") as f:
        np.savez_compressed(f, reason_legend=legend, **data)


def load_npz(path: str | os.PathLike[str]) -> GridResult:
    """Read a result written by save_npz into a dict of arrays."""
    with np.load(path, allow_pickle=False) as f:
        return {k: f[k] for k in f.files}
