"""Fig. 4a/4b (fixed-point controls) and Fig. 5a (their stability) over the take-off
angle-energy grid."""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from analysis import notation as sym
from analysis.figures.common import pyplot
from atomic_io import savefig_atomic


def _map(ax, res, values, label, cmap="viridis"):
    phi = res["phi_rad"]
    E = res["energy_J"]
    m = ax.pcolormesh(phi, E, np.ma.masked_invalid(values), shading="nearest", cmap=cmap)
    ax.set_xlabel(sym.PHI_TO_LABEL)
    ax.set_ylabel(sym.E_TO_LABEL)
    ax.figure.colorbar(m, ax=ax, label=label)
    return m


def _mark_slip(ax, res, demand, mu=1.0, colour="w"):
    """Crosses where eq. 5's no-slip touchdown needs more friction than mu."""
    if demand is None:
        return
    bad = np.isfinite(demand) & (demand > mu)
    ax.plot(res["phi_rad"][bad], res["energy_J"][bad], "x", color=colour, ms=2.5, mew=0.6,
            label="eq. 5 touchdown needs %s > %s = %g" % (sym.FRICTION_DEMAND, sym.MU, mu))


def fig4(res: Mapping[str, npt.NDArray[Any]], out_dir: str, demand: npt.NDArray[np.float64] | None = None) -> list[str]:
    """Fig. 4a (T* [Nm], colour clipped at the 95th percentile: a few points near phi = 0
    need torques of several Nm) and 4b (dzeta* [Nms]); white x: eq. 5 infeasible with
    mu = 1 (demand from analysis.friction). Returns the two paths. T* is flywheel torque."""
    plt = pyplot()
    paths = []
    for key, label, name, title in (
            ("T_Nm", "fixed-point flywheel torque %s [Nm] (clipped at p95)" % sym.T_STAR, "fig4a_torque.png",
             "Fig. 4a: torque %s [Nm]" % sym.T),
            ("dzeta_Nms", "fixed-point impulse limit %s [Nms]" % sym.DZETA_LIM_STAR, "fig4b_impulse.png",
             "Fig. 4b: impulse limit %s [Nms]" % sym.DZETA_LIM)):
        fig, ax = plt.subplots(figsize=(6, 4.5))
        vals = res[key]
        if key == "T_Nm":
            # a few points near phi = 0 need large torques; clip the colour scale to the bulk
            hi = np.nanpercentile(vals, 95) if np.isfinite(vals).any() else 1.0
            _map(ax, res, np.minimum(vals, hi), label)
        else:
            _map(ax, res, vals, label)
        _mark_slip(ax, res, demand)
        if demand is not None:
            ax.legend(loc="upper right", fontsize=6)
        ax.set_title("%s (white: no fixed point)" % title)
        fig.tight_layout()
        p = os.path.join(out_dir, name)
        savefig_atomic(fig, p, dpi=120)
        plt.close(fig)
        paths.append(p)
    return paths


def fig5a(res: Mapping[str, npt.NDArray[Any]], out_dir: str, cls: npt.NDArray[np.int64] | None = None,
          demand: npt.NDArray[np.float64] | None = None) -> str:
    """Fig. 5a: max |eigenvalue| of the linearised return map, unstable points dotted and
    coloured by what they converge to (period k, aperiodic); blue x: eq. 5 infeasible with mu = 1."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.5))
    _map(ax, res, np.minimum(res["max_abs_eig"], 1.0), "max. absolute eigenvalue %s (clipped at 1)" % sym.LAMBDA_MAX,
         cmap="magma")
    un = res["max_abs_eig"] > 1.0
    ax.plot(res["phi_rad"][un], res["energy_J"][un], "k.", ms=1.5, label="unstable (%s > 1)" % sym.LAMBDA_MAX)
    if cls is not None:
        for code, colour, name in ((2, "tab:cyan", "period 2"), (4, "tab:green", "period 4"),
                                   (8, "tab:orange", "period 8"), (-1, "tab:red", "aperiodic")):
            sel = cls == code
            if sel.any():
                ax.plot(res["phi_rad"][sel], res["energy_J"][sel], ".", color=colour, ms=2,
                        label="unstable -> %s (%d)" % (name, int(sel.sum())))
        other = (cls > 0) & ~np.isin(cls, (2, 4, 8))
        if other.any():
            ax.plot(res["phi_rad"][other], res["energy_J"][other], ".", color="tab:purple", ms=2,
                    label="unstable -> other period (%d)" % int(other.sum()))
    _mark_slip(ax, res, demand, colour="tab:blue")
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title("Fig. 5a: stability of the fixed points")
    fig.tight_layout()
    p = os.path.join(out_dir, "fig5a_stability.png")
    savefig_atomic(fig, p, dpi=120)
    plt.close(fig)
    return p
