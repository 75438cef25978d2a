"""Fig. 7: mean speed against impulse per travelled distance, beside the cube of eq. 21
(eps = 0, the paper's 0.87 and eps fitted to the best stable points). One plotter for
the reduced model's and the full model's points."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from analysis import cube
from analysis import notation as sym
from analysis.cube_curves import plot_cube_curves
from analysis.figures.common import pyplot
from atomic_io import savefig_atomic

BEST_FRACTION = 0.2


def usable(speed_m_s: npt.ArrayLike, ipd_Ns: npt.ArrayLike) -> npt.NDArray[np.bool_]:
    """Points that moved forward with a finite, positive impulse per distance."""
    u = np.asarray(speed_m_s, dtype=float)
    y = np.asarray(ipd_Ns, dtype=float)
    return np.isfinite(u) & np.isfinite(y) & (u > 0.0) & (y > 0.0)


def best_points(speed_m_s: npt.ArrayLike, ipd_Ns: npt.ArrayLike, max_abs_eig: npt.ArrayLike | None = None,
                fraction: float = BEST_FRACTION) -> npt.NDArray[np.bool_]:
    """The 'best disc points' the cube restitution is fitted to (see
    ``analysis.cube.best_disc_points``)."""
    return cube.best_disc_points(speed_m_s, ipd_Ns, max_abs_eig, fraction)


def fig7(arrays: Mapping[str, Any], path: str, title: str | None = None) -> dict[str, Any]:
    """Speed vs impulse per travelled distance, brightness = max |eigenvalue|
    (if the arrays have it), cube eps = 0, 0.87 (paper) and eps fitted to the best
    points. Returns {"path", "epsilon_fit", "n_best", "n_plotted"}."""
    plt = pyplot()
    u = np.asarray(arrays["mean_speed_m_per_s"])
    y = np.asarray(arrays["impulse_per_distance_Ns"])
    eig = arrays.get("max_abs_eig")
    good = usable(u, y)
    best = best_points(u, y, eig)
    eps = cube.fit_epsilon(u[best], y[best]) if best.any() else float("nan")
    stab = most_stable(u, y, eig)
    eps_stable = cube.fit_epsilon(u[stab], y[stab]) if stab.any() else float("nan")
    # eq. 21 with the body mass m_S alone (the paper's section II-C names m_S) instead of
    # the translating mass m_S + m_R the curves use
    eps_mS = cube.fit_epsilon(u[best], y[best], params=cube.BODY_ONLY) if best.any() else float("nan")
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    if good.any():
        if eig is not None:
            sc = ax.scatter(y[good], u[good], c=np.minimum(np.asarray(eig)[good], 1.5), cmap="gray",
                            vmin=0.0, vmax=1.5, edgecolors="k", linewidths=0.3, s=16)
            fig.colorbar(sc, ax=ax, label="fixed point's %s (clipped at 1.5)" % sym.LAMBDA_MAX)
        else:
            ax.scatter(y[good], u[good], c="tab:blue", edgecolors="k", linewidths=0.3, s=16)
        ax.scatter(y[best], u[best], facecolors="none", edgecolors="tab:red", s=40, linewidths=0.8,
                   label="best stable points (fit set, %d)" % int(best.sum()))
        us = np.linspace(max(u[good].min() * 0.8, 1e-3), u[good].max() * 1.2, 200)
        plot_cube_curves(ax, us, eps)
        ax.set_xscale("log")
    ax.set_xlabel(sym.IPD_LABEL)
    ax.set_ylabel(sym.SPEED_LABEL)
    ax.set_title(title or "Full model from rest: last half of the run", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    savefig_atomic(fig, path, dpi=120)
    plt.close(fig)
    return {"path": path, "epsilon_fit": float(eps), "n_best": int(best.sum()), "n_plotted": int(good.sum()),
            "epsilon_fit_most_stable": float(eps_stable), "n_most_stable": int(stab.sum()),
            "epsilon_fit_body_mass_only": float(eps_mS)}


def most_stable(speed_m_s: npt.ArrayLike, ipd_Ns: npt.ArrayLike, max_abs_eig: npt.ArrayLike | None,
                fraction: float = BEST_FRACTION) -> npt.NDArray[np.bool_]:
    """Alternative fit set: the forward points with the smallest max |eigenvalue|
    (lowest `fraction` of the stable ones); empty without eigenvalues."""
    good = usable(speed_m_s, ipd_Ns)
    if max_abs_eig is None:
        return np.zeros_like(good)
    e = np.asarray(max_abs_eig, dtype=float)
    good &= e < 1.0
    if not good.any():
        return good
    return good & (e <= np.quantile(e[good], fraction))
