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
    """Write the four-panel PNG to ``path``: flywheel speed [rad/s], motor current [mA],
    impulse [Nms] and the brake, over the run itself (t from 0, the first control tick,
    to the last); the pre-flight brake test before t = 0 is counted in the brake panel,
    not drawn (brake_link.txt lists it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tk = run.ticks
    t = tk.get("t_s", [])
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    ax[0].plot(t, [v * 2 * math.pi / 60.0 / gear_ratio for v in tk.get("velocity_rpm", [])], lw=0.8)
    ax[0].set_ylabel("flywheel speed\nrel. to body [rad/s]")
    ax[1].plot(t, tk.get("current_mA", []), lw=0.8)
    ax[1].set_ylabel("motor current [mA]")
    _impulse_panel(ax[2], run)
    t_end = float(t[-1]) if len(t) else 0.0
    _brake_panel(ax[3], t, tk.get("brake", []), brake_frames, t_end)
    ax[3].set_xlabel("$t$ [s] since the controller's start (its first tick)")
    ax[3].set_xlim(0.0, t_end if t_end > 0.0 else 1.0)  # the run, not the pre-flight before it
    fig.suptitle("%s (%s)" % (run.path.rstrip("/").split("/")[-1], run.kind), fontsize=9)
    fig.tight_layout()
    savefig_atomic(fig, path, dpi=100)
    plt.close(fig)


def _impulse_panel(ax: Any, run: RunFolder) -> None:
    """The controller's impulse estimate [Nms], its value at each brake command, the
    plant's transferred impulse per hop (HIL) and the impulse limit."""
    from hil.run_report import hop_estimates

    tk = run.ticks
    ax.plot(tk.get("t_s", []), [v * 1e-6 for v in tk.get("impulse_uNms", [])], lw=0.8, label="impulse estimate")
    est = hop_estimates(tk)
    if est:
        ax.plot([e[0] for e in est], [e[1] for e in est], "o", label="estimate at brake command")
    moved = run.transferred_impulses()
    if moved and est:
        n = min(len(moved), len(est))
        ax.plot([est[i][0] for i in range(n)], moved[:n], "x", ms=9, label="transferred (plant)")
    limit = run.summary.get("impulse_limit_Nms")
    if limit:
        ax.axhline(limit, ls="--", lw=0.8, color="k", label=r"impulse limit $d\zeta_{\mathrm{lim}}$")
    ax.set_ylabel(r"impulse $d\zeta$ [Nms]")
    ax.legend(loc="lower right", fontsize=8)


# the brake panel's rows: what the host commanded (0 released, 1 engaged) and, above
# each, the board's answers to it
_ENGAGED, _ACK_UP, _IN_PLACE_UP = 1.0, 0.12, 0.24


def _brake_panel(ax: Any, t: Sequence[float], brake: Sequence[float], frames: Sequence[dict[str, Any]],
                 t_end: float) -> None:
    """The brake as states: commanded released/engaged (a step), the board's ACK and
    IN_PLACE drawn at the state they answer; frames outside the run [0, ``t_end``] s
    (the pre-flight brake test, the release after the end) counted in a note."""
    ax.step(t, [_ENGAGED if b else 0.0 for b in brake], where="post", lw=0.8, label="host command")
    for kind, mark, up, label in (("ACK", "v", _ACK_UP, "board ACK (command taken)"),
                                  ("IN_PLACE", "^", _IN_PLACE_UP, "board IN_PLACE (block there)")):
        rows = [f for f in frames if f["type"] == kind and 0.0 <= f["t_s"] <= t_end]
        if rows:  # at the state each answers: "of ENGAGE" above engaged, "of RELEASE" above released
            level = [(_ENGAGED if f["fields"].startswith("of ENGAGE") else 0.0) + up for f in rows]
            ax.plot([f["t_s"] for f in rows], level, mark, ms=5, label=label)
    ax.set_yticks([0.0, _ENGAGED])
    ax.set_yticklabels(["released", "engaged"])
    ax.set_ylim(-0.15, _ENGAGED + 0.7)  # room for the legend above the answers
    ax.set_ylabel("brake block")
    ax.legend(loc="upper right", fontsize=8, ncol=3)
    before = [f["t_s"] for f in frames if f["t_s"] < 0.0]
    after = sum(1 for f in frames if f["t_s"] > t_end)
    note = []
    if before:
        note.append("pre-flight: %d frames at %.1f..%.1f s, not drawn" % (len(before), min(before), max(before)))
    if after:
        note.append("%d frames after the run's last tick, not drawn" % after)
    if note:
        ax.set_title("; ".join(note) + " (brake_link.txt lists them)", fontsize=8, loc="left", color="0.35")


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
    for ax, label in zip(axes, ("$x$ from cycle start [m]", "$y$ [m]", r"$\phi$ [rad]")):
        ax.set_ylabel(label)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("cycle progress [%] (brake command to brake command)")
    axes[0].set_title(title or "Fig. 11 analogue", fontsize=9)
    fig.tight_layout()
    savefig_atomic(fig, path, dpi=100)
    plt.close(fig)
    return n
