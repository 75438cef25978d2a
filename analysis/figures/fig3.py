"""Fig. 3: CoM paths of three feet under one control."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

from analysis import notation as sym
from analysis.figures.common import pyplot
from atomic_io import savefig_atomic


def _mathtext(label: str) -> str:
    """A shape's label (plain text, as summary.json keeps it: "disc R=0.2 m, a=R/2") with
    the paper's radius R and eccentricity a in mathtext."""
    return re.sub(r"(?<![A-Za-z])(R|a)(?![A-Za-z])", r"$\1$", label).replace(" x ", r" $\times$ ")


def fig3(paths: Sequence[tuple[str, Mapping[str, Any]]], path: str, T_Nm: float, dzeta_lim_Nms: float) -> str:
    """CoM paths [(label, trajectory dict)] on one plot."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 3.2))
    for (label, tr), col in zip(paths, ("tab:blue", "tab:green", "tab:red", "k")):
        ax.plot(tr["x_m"], tr["y_m"], color=col, lw=1.0, label=_mathtext(label))
    ax.set_xlabel("$x$ [m]")
    ax.set_ylabel("CoM height $y$ [m]")
    ax.set_title("Fig. 3: CoM paths, %s = %g Nm, %s = %g Nms" % (sym.T, T_Nm, sym.DZETA_LIM, dzeta_lim_Nms))
    ax.legend(fontsize=7)
    ax.set_aspect("auto")
    fig.tight_layout()
    savefig_atomic(fig, path, dpi=120)
    plt.close(fig)
    return path
