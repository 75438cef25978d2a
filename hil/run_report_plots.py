"""The report's figure: flywheel speed, current, impulse per hop, brake commands and
acknowledgements, all against t = seconds since the controller's start."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from atomic_io import savefig_atomic

if TYPE_CHECKING:
    from hil.run_report import RunFolder


def plot_report(run: RunFolder, brake_frames: Sequence[dict[str, Any]], path: str, gear_ratio: float = 2.4) -> None:
    """Write the four-panel PNG to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hil.run_report import hop_estimates

    tk = run.ticks
    t = tk.get("t_s", [])
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    w = [v * 2 * math.pi / 60.0 / gear_ratio for v in tk.get("velocity_rpm", [])]
    ax[0].plot(t, w, lw=0.8)
    ax[0].set_ylabel("flywheel speed\nrel. to body [rad/s]")
    ax[1].plot(t, tk.get("current_mA", []), lw=0.8)
    ax[1].set_ylabel("motor current [mA]")
    ax[2].plot(t, [v * 1e-6 for v in tk.get("impulse_uNms", [])], lw=0.8, label="impulse estimate")
    est = hop_estimates(tk)
    if est:
        ax[2].plot([e[0] for e in est], [e[1] for e in est], "o", label="estimate at brake command")
    moved = run.transferred_impulses()
    if moved and est:
        n = min(len(moved), len(est))
        ax[2].plot([est[i][0] for i in range(n)], moved[:n], "x", ms=9, label="transferred (plant)")
    limit = run.summary.get("impulse_limit_Nms")
    if limit:
        ax[2].axhline(limit, ls="--", lw=0.8, color="k", label="impulse limit")
    ax[2].set_ylabel("impulse [Nms]")
    ax[2].legend(loc="lower right", fontsize=8)
    ax[3].step(t, tk.get("brake", []), where="post", lw=0.8, label="brake commanded")
    for kind, mark, y in (("ACK", "v", 1.1), ("IN_PLACE", "^", 1.2)):
        ts = [f["t_s"] for f in brake_frames if f["type"] == kind]
        if ts:
            ax[3].plot(ts, [y] * len(ts), mark, ms=5, label="board %s" % kind)
    ax[3].set_ylabel("brake")
    ax[3].set_ylim(-0.1, 1.35)
    ax[3].legend(loc="center right", fontsize=8)
    ax[3].set_xlabel("t [s] since the controller's start")
    fig.suptitle("%s (%s)" % (run.path.rstrip("/").split("/")[-1], run.kind), fontsize=9)
    fig.tight_layout()
    savefig_atomic(fig, path, dpi=100)
    plt.close(fig)


def _cycles(t, cols, starts):
    """Rows of ``cols`` between consecutive ``starts``, as (cycle progress [%], values)."""
    import numpy as np

    t = np.asarray(t, dtype=float)
    out = []
    for a, b in zip(starts, starts[1:]):
        m = (t >= a) & (t <= b)
        if m.sum() >= 3:
            out.append((100.0 * (t[m] - a) / (b - a), [np.asarray(c, dtype=float)[m] for c in cols]))
    return out


def plot_fig11(track: dict[str, Any], starts: Sequence[float], path: str, sim: dict[str, Any] | None = None,
               sim_starts: Sequence[float] = (), title: str = "") -> int:
    """The Fig. 11 analogue: CoM x (from each cycle's start), y and phi over one control
    cycle (brake command to brake command), experiment in black, simulation in red.
    ``track`` and ``sim``: dicts of t_s, x_m, y_m, phi_rad lists. Returns the cycle count."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    n = 0
    for series, st, colour, label in ((track, starts, "k", "experiment"), (sim, sim_starts, "r", "simulation")):
        if not series:
            continue
        for i, (pct, (x, y, phi)) in enumerate(_cycles(series["t_s"], (series["x_m"], series["y_m"],
                                                                       series["phi_rad"]), list(st))):
            n += colour == "k"
            kw = {"color": colour, "lw": 0.8, "label": label if i == 0 else None}
            axes[0].plot(pct, x - x[0], **kw)
            axes[1].plot(pct, y, **kw)
            axes[2].plot(pct, phi, **kw)
    for ax, label in zip(axes, ("x from cycle start [m]", "y [m]", "phi [rad]")):
        ax.set_ylabel(label)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("cycle progress [%] (brake command to brake command)")
    axes[0].set_title(title or "Fig. 11 analogue", fontsize=9)
    fig.tight_layout()
    savefig_atomic(fig, path, dpi=100)
    plt.close(fig)
    return n
