"""A campaign's figures: fig12.png (the tracked runs' converged speed against their
impulse per travelled distance, the same controls in the lock-step HIL, the cube of
eq. 21: hil.plots / analysis.cube_curves) and fig11.png (one tracked run's cycles
beside its control's lock-step HIL run: hil.run_report_plots.plot_fig11).

The lock-step HIL runs are kept in DIR/hil_runs/ with an index (hil_runs.json), so a
second report reuses them.
"""

from __future__ import annotations

import json
import os
from typing import Any, Callable

from atomic_io import write_json_atomic
from hil.campaign.state import CampaignState

HIL_DIR = "hil_runs"


def controls_of(state: CampaignState, config: str | None) -> dict[int, Any]:
    """Each run's ControllerConfig: the lab configuration's control with the run's
    torque and impulse limit (the control's defaults when the file cannot be read)."""
    from firmware.config import ConfigError, ControllerConfig
    from host.lab_config import load_lab_config

    fields: dict[str, Any] = {}
    if config:
        try:
            fields = dict(load_lab_config(config).control_fields)
        except (ConfigError, OSError):
            fields = {}
    return {e.run: ControllerConfig(**dict(fields, motor_torque_Nm=e.motor_torque_Nm,
                                           impulse_limit_Nms=e.impulse_limit_Nms)) for e in state.plan}


def hil_runs(out: str, controls: list[tuple[float, float]], duration_s: float,
             say: Callable[[str], None]) -> dict[tuple[float, float], dict[str, Any]]:
    """The lock-step HIL run (hil.fig12's result dict, with its folder) of each
    (torque [Nm], impulse limit [Nms]) in ``controls``, run once and kept in DIR/hil_runs/."""
    from hil.fig12 import _one

    root = os.path.join(out, HIL_DIR)
    index_path = os.path.join(root, "hil_runs.json")
    try:
        with open(index_path, encoding="utf-8") as f:
            index = {(r["motor_torque_Nm"], r["impulse_limit_Nms"]): r for r in json.load(f)}
    except (OSError, ValueError, KeyError):
        index = {}
    for T, D in controls:
        if (T, D) not in index or not os.path.isdir(index[(T, D)]["folder"]):
            say("lock-step HIL run of T = %.3f Nm, dzeta_lim = %.4f Nms (%.1f s) ..." % (T, D, duration_s))
            index[(T, D)] = _one((T, D, duration_s, root))
            write_json_atomic(index_path, list(index.values()))
    return {c: index[c] for c in controls}


def _tracked(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in rows if r["speed_source"] == "tracking" and r["status"] == "done"
            and r["impulse_per_distance_Ns"]]


def draw_fig12(out: str, rows: list[dict[str, Any]], duration_s: float, with_hil: bool,
               say: Callable[[str], None]) -> str:
    """DIR/fig12.png; the line that says what it shows."""
    from hil.plots import plot_speed_vs_impulse

    tracked = _tracked(rows)
    controls = sorted({(r["motor_torque_Nm"], r["impulse_limit_Nms"]) for r in rows})
    hil = list(hil_runs(out, controls, duration_s, say).values()) if with_hil else []
    if not hil:  # the model's points stand in (--no-hil)
        hil = [dict(r, mean_speed_m_per_s=r["mean_speed_m_per_s"] or 0.0) for r in rows if r["speed_source"] == "model"]
    path = plot_speed_vs_impulse(hil, os.path.join(out, "fig12.png"), None,
                                 "campaign %s: %d tracked runs (stars)\nbeside %d %s, and the cube of eq. 21"
                                 % (os.path.basename(os.path.normpath(out)), len(tracked), len(hil),
                                    "lock-step HIL runs of the same controls" if with_hil else "model points"),
                                 experiments=tracked)
    return "Fig. 12 %s: %d tracked runs, %d %s" % (path, len(tracked), len(hil),
                                                    "lock-step HIL runs" if with_hil else "model points")


def late_cycles(ticks: dict[str, list[float]]) -> list[float]:
    """The brake commands [s] of the run's second half (Fig. 11: without the transient)."""
    from hil.run_report import hop_estimates

    t_end = ticks["t_s"][-1] if ticks.get("t_s") else 0.0
    return [t for t, _ in hop_estimates(ticks) if t >= 0.5 * t_end]


def draw_fig11(out: str, rows: list[dict[str, Any]], run: int | None, duration_s: float, with_hil: bool,
               say: Callable[[str], None]) -> str:
    """DIR/fig11.png of run ``run`` (None: the first tracked one); the line saying so."""
    from hil.run_report import RunFolder, read_pose_csv
    from hil.run_report_plots import plot_fig11

    tracked = [r for r in _tracked(rows) if run is None or r["run"] == run]
    if not tracked:
        return ("Fig. 11: no tracked run %sto draw: fig11.png not written; give --fig11-run K of a tracked run"
                % ("%d " % run if run else ""))
    r = tracked[0]
    folder = RunFolder(os.path.join(out, r["folder"]))
    sim = sim_starts = None
    if with_hil:
        h = hil_runs(out, [(r["motor_torque_Nm"], r["impulse_limit_Nms"])], duration_s, say)
        hil = RunFolder(next(iter(h.values()))["folder"])
        sim, sim_starts = read_pose_csv(os.path.join(hil.path, "plant.csv")), late_cycles(hil.ticks)
    path = os.path.join(out, "fig11.png")
    n = plot_fig11(read_pose_csv(os.path.join(folder.path, "tracking.csv")), late_cycles(folder.ticks), path,
                   sim=sim, sim_starts=sim_starts or (),
                   title="Fig. 11 analogue: campaign run %d (T = %.3f Nm, dzeta_lim = %.4f Nms)\ntracked (black)%s"
                         % (r["run"], r["motor_torque_Nm"], r["impulse_limit_Nms"],
                            " beside the lock-step HIL (red)" if sim else ""))
    return "Fig. 11 %s: run %d, %d tracked cycles of the second half" % (path, r["run"], n)
