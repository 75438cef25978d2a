"""Speed and impulse per travelled distance [Ns] over a box sweep of the controls (T, dzeta_lim)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from analysis import notation as sym
from analysis.figures.common import pyplot
from atomic_io import savefig_atomic


def box_maps(arrays: Mapping[str, Any], n: int, path: str) -> str:
    """Speed and impulse per distance over an n x n box sweep (T fastest)."""
    plt = pyplot()
    T = np.asarray(arrays["T_Nm"]).reshape(n, n)
    D = np.asarray(arrays["dzeta_lim_Nms"]).reshape(n, n)
    fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, label in ((axs[0], "mean_speed_m_per_s", sym.SPEED_LABEL),
                           (axs[1], sym.IPD_KEY, sym.IPD_LABEL)):
        v = np.ma.masked_invalid(np.asarray(arrays[key], dtype=float).reshape(n, n))
        m = ax.pcolormesh(T, D, v, shading="nearest")
        fig.colorbar(m, ax=ax, label=label)
        ax.set_xlabel(sym.TORQUE_LABEL)
        ax.set_ylabel(sym.DZETA_LIM_LABEL)
    fig.tight_layout()
    savefig_atomic(fig, path, dpi=120)
    plt.close(fig)
    return path
