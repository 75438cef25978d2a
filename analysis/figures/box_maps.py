"""Speed and impulse per distance over a box sweep of the controls (T, dzeta_lim)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from analysis.figures.common import pyplot
from atomic_io import savefig_atomic


def box_maps(arrays: Mapping[str, Any], n: int, path: str) -> str:
    """Speed and impulse per distance over an n x n box sweep (T fastest)."""
    plt = pyplot()
    T = np.asarray(arrays["T_Nm"]).reshape(n, n)
    D = np.asarray(arrays["dzeta_lim_Nms"]).reshape(n, n)
    fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, label in ((axs[0], "mean_speed_m_per_s", "mean speed [m/s]"),
                           (axs[1], "impulse_per_distance_Ns", "impulse per distance [Ns]")):
        v = np.ma.masked_invalid(np.asarray(arrays[key], dtype=float).reshape(n, n))
        m = ax.pcolormesh(T, D, v, shading="nearest")
        fig.colorbar(m, ax=ax, label=label)
        ax.set_xlabel("torque T [Nm]")
        ax.set_ylabel("impulse limit dzeta_lim [Nms]")
    fig.tight_layout()
    savefig_atomic(fig, path, dpi=120)
    plt.close(fig)
    return path
