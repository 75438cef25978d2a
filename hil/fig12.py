"""Fig. 12 analogue: the HIL robot over the experiment's control range.

Each control of a grid over the experiment's motor torque T in [0.1, 0.3] Nm (0.24-0.72
Nm at the flywheel through the 2.4 gear) and dzeta_lim in [0.04, 0.07] Nms is
one lock-step HIL run of 6 s from rest (the paper's experiments), through the whole
protocol stack; its converged speed against its impulse per travelled distance is
plotted beside the cube of eq. 21 and, when a full-model sweep is given, the cube
curve fitted to the sweep's most impulse-effective stable points (the paper's red line).
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import multiprocessing
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from analysis.progress import bar
from host.recording import write_json_atomic

MOTOR_TORQUE_RANGE_NM = (0.1, 0.3)  # Table I, at the motor shaft
DZETA_RANGE_NMS = (0.04, 0.07)


def _one(args):
    T, D, duration_s, out_root = args
    from hil.lockstep import run_lockstep
    from hil.scenario import Scenario

    folder, s = run_lockstep(Scenario(motor_torque_Nm=float(T), impulse_limit_Nms=float(D), duration_s=duration_s),
                             out_root=out_root, progress=False, plots=False)
    return {"motor_torque_Nm": float(T), "impulse_limit_Nms": float(D), "folder": folder,
            "mean_speed_m_per_s": s["mean_speed_m_per_s"], "impulse_per_distance_Ns": s["impulse_per_distance_Ns"],
            "hops": s["hops"], "gait_period_s": s["gait_period_s"], "faults": [f["fault"] for f in s["faults"]]}


def hil_grid(out_dir: str, n: int = 4, duration_s: float = 6.0, workers: int = 2,
             progress: bool = True) -> list[dict[str, Any]]:
    """Run the n x n control grid; returns the list of per-run results (also fig12.json)."""
    if not 1 <= n <= 20:
        raise ValueError("fig12 grid must be 1..20 controls per axis, got %r" % (n,))
    os.makedirs(out_dir, exist_ok=True)
    runs_dir = os.path.join(out_dir, "hil_runs")
    jobs = [(T, D, duration_s, runs_dir) for T in np.linspace(*MOTOR_TORQUE_RANGE_NM, n) for D in np.linspace(*DZETA_RANGE_NMS, n)]
    results = []
    ctx = multiprocessing.get_context("spawn")
    pbar = bar(len(jobs), "fig12", "HIL runs", enabled=progress, tqdm_unit="run", every_s=0.0)
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        for r in pool.map(_one, jobs):
            results.append(r)
            if pbar is not None:
                pbar.update(1)
    if pbar is not None:
        pbar.close()
    write_json_atomic(os.path.join(out_dir, "fig12.json"), results)
    return results


def plot_fig12(results: Sequence[dict[str, Any]], out_dir: str, epsilon_fit: float | None = None,
               experiments: Sequence[dict[str, Any]] = ()) -> str:
    """Write fig12_hil_speed_vs_impulse.png for a grid of runs; returns its path."""
    from hil.plots import plot_speed_vs_impulse

    return plot_speed_vs_impulse(
        results, os.path.join(out_dir, "fig12_hil_speed_vs_impulse.png"), epsilon_fit,
        r"HIL robot, %d controls, motor torque $T$ in [0.1, 0.3] Nm, $d\zeta_{\mathrm{lim}}$ in [0.04, 0.07] Nms"
        % len(results),
        experiments=experiments)


def load_epsilon_fit(sweep_dir: str) -> float | None:
    """The fitted restitution from a full-model sweep's summary.json, or None."""
    path = os.path.join(sweep_dir, "summary.json")
    if not os.path.isfile(path):
        return None
    with open(path) as f:
        return json.load(f).get("epsilon_fit")
