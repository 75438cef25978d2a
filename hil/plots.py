"""PNG figures of one HIL run, drawn from the run folder's own tables."""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from atomic_io import savefig_atomic

FloatArray = npt.NDArray[np.float64]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def read_table(path: str) -> dict[str, npt.NDArray[Any]]:
    """A CSV table of the run folder as a dict of numpy arrays (strings kept as str)."""
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise ValueError("%s is empty" % path)
    cols = rows[0]
    out: dict[str, npt.NDArray[Any]] = {}
    for j, name in enumerate(cols):
        vals = [r[j] for r in rows[1:] if len(r) == len(cols)]
        try:
            out[name] = np.array([float(v) for v in vals])
        except ValueError:
            out[name] = np.array(vals)
    return out


def plot_run(folder: str, cycles_to_fold: int = 7) -> list[str]:
    """Write trajectory.png, gait_cycle.png, flywheel.png and speed_vs_impulse.png into
    ``folder``; returns their paths."""
    plt = _plt()
    plant = read_table(os.path.join(folder, "plant.csv"))
    hops = read_table(os.path.join(folder, "hops.csv"))
    with open(os.path.join(folder, "summary.json"), encoding="utf-8") as f:
        summary = json.load(f)
    paths = []
    t, x, y, phi = plant["t_s"], plant["x_m"], plant["y_m"], plant["phi_rad"]
    hop_t = hops.get("t_s", np.array([]))

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, v, label in zip(axes, (x, y, phi), ("CoM $x$ [m]", "CoM $y$ [m]", r"$\phi$ [rad]")):
        ax.plot(t, v, lw=1)
        ax.set_ylabel(label)
        for th in hop_t:
            ax.axvline(th, color="0.8", lw=0.5, zorder=0)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title("CoM trajectory (grey: brake engagements)")
    paths.append(_save(fig, folder, "trajectory.png"))

    # Fig. 11 analogue: the converged hops (those of the speed window, the second half's
    # whole gait cycles) folded onto one gait cycle, black; the full model under the ideal
    # controller with the same control, red, as in the paper.
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    w0, w1 = summary.get("speed_window_s") or (t[0], t[-1])
    conv = hop_t[(hop_t >= w0 - 1e-9) & (hop_t <= w1 + 1e-9)]
    conv = conv[-(cycles_to_fold + 1):]
    n_hil = _fold(axes, t, x, y, phi, conv, "k")
    n_sim = 0
    if summary.get("flywheel_torque_Nm"):
        sim = simulated_cycles(summary["flywheel_torque_Nm"], summary["impulse_limit_Nms"],
                               summary.get("duration_s") or float(t[-1]))
        if sim is not None:
            n_sim = _fold(axes, *sim, "r")
    for ax, label in zip(axes, ("$x - x_{start}$ [m]", "$y$ [m]", r"$\phi$ [rad]")):
        ax.set_ylabel(label)
    axes[-1].set_xlabel("gait cycle [%] (from one brake engagement to the next)")
    axes[0].set_title("Fig. 11 analogue: %d converged HIL hops (black), %d simulated (red, full model)"
                      % (n_hil, n_sim), fontsize=9)
    paths.append(_save(fig, folder, "gait_cycle.png"))

    fig, axes = plt.subplots(2, 1, figsize=(8, 6))
    axes[0].plot(t, plant["flywheel_rel_speed_rad_s"], lw=1)
    axes[0].set_xlabel("time [s]")
    axes[0].set_ylabel("flywheel speed rel. body [rad/s]")
    if len(hop_t):
        axes[1].plot(np.arange(1, len(hop_t) + 1), hops["impulse_Nms"], "o-", label="transferred (plant)")
        axes[1].axhline(summary["impulse_limit_Nms"], color="r", ls="--", label="impulse limit")
        axes[1].legend()
    axes[1].set_xlabel("hop")
    axes[1].set_ylabel(r"impulse $d\zeta$ [Nms]")
    paths.append(_save(fig, folder, "flywheel.png"))

    run = {"mean_speed_m_per_s": summary.get("mean_speed_m_per_s") or 0.0,
           "impulse_per_distance_Ns": summary.get("impulse_per_distance_Ns"),
           "motor_torque_Nm": summary.get("motor_torque_Nm")}
    paths.append(plot_speed_vs_impulse([run], os.path.join(folder, "speed_vs_impulse.png"), None,
                                       "This run beside the cube of eq. 21 (Fig. 12 analogue)"))
    return paths


def _fold(axes, t, x, y, phi, starts, colour):
    """Plot each cycle between consecutive starts over 0-100 %; returns the cycles drawn."""
    n = 0
    for a, b in zip(starts, starts[1:]):
        m = (t >= a) & (t <= b)
        if m.sum() < 3:
            continue
        pct = 100.0 * (t[m] - a) / (b - a)
        axes[0].plot(pct, x[m] - x[m][0], colour, lw=0.8)
        axes[1].plot(pct, y[m], colour, lw=0.8)
        axes[2].plot(pct, phi[m], colour, lw=0.8)
        n += 1
    return n


def simulated_cycles(flywheel_torque_Nm: float, impulse_limit_Nms: float, duration_s: float, n_cycles: int = 10,
                     pause_s: float = 0.1) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray] | None:
    """The full model from rest under the ideal controller (torque back 100 ms after the
    brake, as the robot's), run for at least 20 s (the paper's convergence time): (t, x, y,
    phi, starts) of its last n_cycles."""
    duration_s = max(20.0, float(duration_s))
    from analysis.sweep.options import SweepOptions
    from analysis.sweep.trajectory import simulate_trajectory

    tr = simulate_trajectory(float(flywheel_torque_Nm), float(impulse_limit_Nms),
                             SweepOptions(duration_s=float(duration_s), resume="pause", pause_s=pause_s), decimate=5)
    bt = tr["brake_t_s"]
    bt = bt[bt >= 0.5 * duration_s][-(n_cycles + 1):]
    if bt.size < 2:
        return None
    return tr["t_s"], tr["x_m"], tr["y_m"], tr["phi_rad"], bt


def plot_speed_vs_impulse(results: Sequence[dict[str, Any]], path: str, epsilon_fit: float | None = None,
                          title: str = "", experiments: Sequence[dict[str, Any]] = ()) -> str:
    """The Fig. 12 analogue, for one run or a grid of runs: converged speed [m/s] against
    impulse per travelled distance [Ns], coloured by motor torque, beside the cube of eq. 21
    (eps = 0, the paper's 0.87, and the fitted eps when given). Writes ``path``; returns it."""
    plt = _plt()

    from analysis import notation as sym
    from analysis.cube_curves import plot_cube_curves

    u = np.array([r["mean_speed_m_per_s"] for r in results], dtype=float)
    y = np.array([r[sym.IPD_KEY] if r.get(sym.IPD_KEY) is not None else np.nan
                  for r in results], dtype=float)
    T = np.array([r.get("motor_torque_Nm") or np.nan for r in results], dtype=float)
    good = np.isfinite(y) & (u > 0) & (y > 0)
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    if len(results) > 1:
        sc = ax.scatter(y[good], u[good], c=T[good], cmap="viridis", edgecolors="k", s=40, label="HIL runs")
        fig.colorbar(sc, ax=ax, label=sym.MOTOR_TORQUE_LABEL)
    else:
        ax.plot(y[good], u[good], "ro", ms=8, label="this run")
    for i, e in enumerate(experiments):  # measured lab runs (hil.run_report.experiment_point)
        ax.plot(e[sym.IPD_KEY], e["mean_speed_m_per_s"], "r*", ms=14, mec="k",
                label="experiment (measured)" if i == 0 else None)
    top = max(1.0, float(u[good].max()) * 1.3) if good.any() else 1.0
    plot_cube_curves(ax, np.linspace(0.03, top, 200), epsilon_fit)
    ax.set_xscale("log")
    ax.set_xlabel(sym.IPD_LABEL)
    ax.set_ylabel("converged speed [m/s]")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    savefig_atomic(fig, path, dpi=120)
    plt.close(fig)
    return path


def _save(fig, folder, name):
    path = os.path.join(folder, name)
    fig.tight_layout()
    savefig_atomic(fig, path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path
