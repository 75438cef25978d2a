"""The cube of eq. 21 drawn beside the disc's points, one line style per curve in every
figure (Fig. 7 of the reduced and the full model, the Fig. 12 analogue, a run's point).

Styles follow the paper: Fig. 7's solid blue line for eps = 0 and dashed blue for the
paper's eps = 0.87; Fig. 12's solid red line for the fit to the most impulse-effective
stable simulated points (the same fit in Fig. 7 and Fig. 12, so the same line).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from analysis import notation
from analysis.cube import PAPER_EPSILON, cube_impulse_per_distance_Ns

CUBE_EPS0_STYLE: dict[str, Any] = {"color": "tab:blue", "ls": "-", "lw": 1.2}
CUBE_PAPER_STYLE: dict[str, Any] = {"color": "tab:blue", "ls": "--", "lw": 1.2}
CUBE_FIT_STYLE: dict[str, Any] = {"color": "tab:red", "ls": "-", "lw": 1.5}


def fit_label(eps: float) -> str:
    """The fitted curve's legend entry (the same words in Fig. 7 and Fig. 12)."""
    return "cube, %s fitted to the best stable simulated points" % notation.eps_text(eps)


def plot_cube_curves(ax: Any, speeds_m_s: npt.ArrayLike, epsilon_fit: float | None = None) -> None:
    """Eq. 21's impulse per travelled distance [Ns] against speed [m/s] on ``ax`` (x:
    impulse per distance, y: speed): eps = 0, the paper's 0.87 and, when finite,
    ``epsilon_fit``."""
    us = np.asarray(speeds_m_s, dtype=float)
    ax.plot(cube_impulse_per_distance_Ns(us, 0.0), us, label="cube, %s (eq. 21)" % notation.eps_text(0.0),
            **CUBE_EPS0_STYLE)
    ax.plot(cube_impulse_per_distance_Ns(us, PAPER_EPSILON), us,
            label="cube, %s (paper)" % notation.eps_text(PAPER_EPSILON), **CUBE_PAPER_STYLE)
    if epsilon_fit is not None and np.isfinite(epsilon_fit):
        ax.plot(cube_impulse_per_distance_Ns(us, epsilon_fit), us, label=fit_label(epsilon_fit), **CUBE_FIT_STYLE)
