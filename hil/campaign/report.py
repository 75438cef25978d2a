"""A campaign's report: every attempt that ran as a row (controls, hops, gait period,
converged speed and impulse per travelled distance over the second half as
hil.run_report.experiment_point defines them, fault), the speed from the run's Motive
take when one matches it (``speed_source`` "tracking") else the full model's for the
control ("model"); DIR/campaign.csv, DIR/campaign.json, DIR/fig12.png (tracked runs,
the same controls in the lock-step HIL, the cube of eq. 21) and DIR/fig11.png (one
run's tracked cycles beside its lock-step HIL run's).

A run is matched to its take (a Motive CSV export in the lab's ``[tracking] folder``)
by aligning the take's pitch-rate jumps to the run's brake engagements
(hil.motive_tracking): of the takes not yet used the one that pairs most of the run's
engagements with the smallest residual, a take serving one run only; a take that
matches no run is named.
"""

from __future__ import annotations

import csv
import glob
import io
import os
import time
from typing import Any, Callable

from atomic_io import write_json_atomic, write_text_atomic
from hil.campaign.plan import PlanError, read_plan
from hil.campaign.state import CampaignState, StateError

KEYS = ("run", "attempt", "motor_torque_Nm", "impulse_limit_Nms", "status", "hops", "gait_period_s",
        "mean_speed_m_per_s", "impulse_per_distance_Ns", "fault", "speed_source", "take", "alignment_residual_ms",
        "folder")


class CampaignReportError(ValueError):
    """The campaign folder cannot be reported; the text names why and the fix."""


def model_points(controls: dict[int, Any], duration_s: float = 6.0) -> dict[int, dict[str, Any]]:
    """The full model's converged speed [m/s] and impulse per distance [Ns] from rest for
    each run's ControllerConfig in ``controls`` (one batch: sim_plant.physics)."""
    import numpy as np

    from sim_plant.physics import simulate_batch

    runs = sorted(controls)
    if not runs:
        return {}
    cfgs = [controls[k] for k in runs]
    r = simulate_batch(np.array([c.flywheel_torque_Nm for c in cfgs]), np.array([c.impulse_limit_Nms for c in cfgs]),
                       duration_s=duration_s, pause_s=cfgs[0].flight_pause_ms * 1e-3, resume="pause")
    out = {}
    for i, k in enumerate(runs):
        v, ipd = float(r["mean_speed_m_per_s"][i]), float(r["impulse_per_distance_Ns"][i])
        out[k] = {"mean_speed_m_per_s": round(v, 6) if np.isfinite(v) else None,
                  "impulse_per_distance_Ns": round(ipd, 6) if np.isfinite(ipd) else None}
    return out


def takes_folder(config_path: str | None) -> str | None:
    """The ``[tracking] folder`` of the lab configuration (relative: to the working
    directory), or None when none is set or the configuration cannot be read."""
    from firmware.config import ConfigError
    from host.lab_config import load_lab_config

    if not config_path:
        return None
    try:
        folder = load_lab_config(config_path).tracking["folder"]
    except (ConfigError, OSError):
        return None
    return folder or None


def used_takes(state: CampaignState) -> set[str]:
    """The takes already matched to a run of ``state`` (file names)."""
    return {a["tracking"]["take"] for rec in state.runs.values() for a in rec["attempts"]
            if (a.get("tracking") or {}).get("take")}


def _candidates(folder: str, used: set[str], started_s: float | None) -> list[str]:
    """The take files not yet used, those written nearest after ``started_s`` [unix s] first."""
    paths = [p for p in glob.glob(os.path.join(folder, "*.csv")) if os.path.basename(p) not in used]
    t = started_s or time.time()
    return sorted(paths, key=lambda p: (os.path.getmtime(p) < t - 5.0, abs(os.path.getmtime(p) - t)))


def track_run(run_folder: str, config_path: str | None, state: CampaignState, started_s: float | None = None,
              wait_s: float = 0.0) -> dict[str, Any] | None:
    """Match the run in ``run_folder`` to a take of the configuration's tracking folder
    (waiting up to ``wait_s`` [s] for one written after ``started_s``) and store the
    measurement with the run; its tracked point (take, alignment, speed [m/s],
    impulse per distance [Ns]) or None when no take matches."""
    folder = takes_folder(config_path)
    if folder is None or not os.path.isdir(folder):
        return None
    deadline = time.monotonic() + wait_s
    while True:
        got = _match(run_folder, config_path, _candidates(folder, used_takes(state), started_s))
        if got is not None or time.monotonic() >= deadline:
            return got
        time.sleep(0.25)


def best_take(run: Any, config_path: str | None, candidates: list[str]) -> list[str]:
    """``candidates`` that align with the run (a hil.run_report.RunFolder), the best
    first: the most of its engagements paired, then the smallest residual."""
    from analysis.tracking.align import AlignError, align_take, engagements
    from analysis.tracking.motive import MotiveError, read_motive_csv
    from firmware.config import ConfigError
    from hil.motive_tracking import axis_mapping

    ticks = run.ticks
    if not ticks.get("t_s") or "velocity_rpm" not in ticks or "brake" not in ticks:
        return []
    events = engagements(ticks["t_s"], ticks["velocity_rpm"], ticks["brake"])
    scored = []
    for path in candidates:
        try:
            take = read_motive_csv(path, axis_mapping(config_path))
            a = align_take(events, take.t_s, take.phi_rad)
        except (AlignError, MotiveError, ConfigError, OSError):
            continue
        scored.append(((a.pairs / max(1, a.events), -a.residual_ms), path))
    return [p for _, p in sorted(scored, key=lambda x: x[0], reverse=True)]


def _match(run_folder: str, config_path: str | None, candidates: list[str]) -> dict[str, Any] | None:
    """The best of ``candidates`` for the run (best_take), stored and measured; or None."""
    from hil.motive_tracking import motive_tracking
    from hil.run_report import ReportError, RunFolder, experiment_point, read_tracking

    try:
        run = RunFolder(run_folder)
    except ReportError:
        return None
    for path in best_take(run, config_path, candidates):
        got = motive_tracking(run, path, config_path)
        if got.csv_path is None:
            continue
        try:
            measured = read_tracking(got.csv_path)
        except ReportError:
            continue
        write_json_atomic(os.path.join(run.path, "measured.json"), measured)
        with open(got.csv_path, encoding="utf-8") as f:
            write_text_atomic(os.path.join(run.path, "tracking.csv"), f.read())
        run.add_measurement(measured)
        point = experiment_point(run) or {}
        return {"take": os.path.basename(path), "alignment": got.line.split("; ", 1)[-1],
                "residual_ms": _residual(run.path), "mean_speed_m_per_s": point.get("mean_speed_m_per_s"),
                "impulse_per_distance_Ns": point.get("impulse_per_distance_Ns")}
    return None


def _residual(run_path: str) -> float | None:
    import json

    try:
        with open(os.path.join(run_path, "motive", "alignment.json"), encoding="utf-8") as f:
            return round(float(json.load(f)["residual_ms"]), 3)
    except (OSError, ValueError, KeyError):
        return None


def attempt_rows(state: CampaignState, model: dict[int, dict[str, Any]], config_path: str | None) -> list[dict]:
    """One row (KEYS) per attempt that ran, in plan order; an attempt without a take
    yet is matched now (and its match saved in the state)."""
    rows = []
    for e in state.plan:
        ran = [a for a in state.runs[e.run]["attempts"] if a.get("folder")]
        for k, a in enumerate(ran, 1):
            if not a.get("tracking") and a["status"] != "interrupted":
                a["tracking"] = track_run(os.path.join(state.folder, a["folder"]), config_path, state,
                                          a.get("started_unix_s"))
            t = a.get("tracking") or {}
            tracked = t.get("mean_speed_m_per_s") is not None
            src = t if tracked else model.get(e.run, {})
            rows.append({"run": e.run, "attempt": k, "motor_torque_Nm": e.motor_torque_Nm,
                         "impulse_limit_Nms": e.impulse_limit_Nms, "status": a["status"], "hops": a.get("hops"),
                         "gait_period_s": a.get("gait_period_s"), "mean_speed_m_per_s": src.get("mean_speed_m_per_s"),
                         "impulse_per_distance_Ns": src.get("impulse_per_distance_Ns"), "fault": a.get("fault"),
                         "speed_source": "tracking" if tracked else "model", "take": t.get("take"),
                         "alignment_residual_ms": t.get("residual_ms"), "folder": a["folder"]})
    state.save()
    return rows


def table_lines(rows: list[dict[str, Any]]) -> list[str]:
    """The rows as a text table, units in the header."""
    head = "%4s %3s %7s %8s %-11s %4s %8s %9s %9s %-8s %s" % (
        "run", "try", "T [Nm]", "dz [Nms]", "status", "hops", "gait [s]", "v [m/s]", "ipd [Ns]", "speed", "fault")
    out = [head, "-" * len(head)]
    for r in rows:
        out.append("%4d %3d %7.3f %8.4f %-11s %4s %8s %9s %9s %-8s %s" % (
            r["run"], r["attempt"], r["motor_torque_Nm"], r["impulse_limit_Nms"], r["status"], r["hops"] or 0,
            _num(r["gait_period_s"], 3), _num(r["mean_speed_m_per_s"], 3), _num(r["impulse_per_distance_Ns"], 3),
            r["speed_source"], r["fault"] or "-"))
    return out


def _num(v: float | None, digits: int) -> str:
    return "-" if v is None else "%.*f" % (digits, v)


def write_tables(out: str, rows: list[dict[str, Any]]) -> None:
    """DIR/campaign.csv and DIR/campaign.json (a list of rows with KEYS)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=KEYS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: "" if r[k] is None else r[k] for k in KEYS})
    write_text_atomic(os.path.join(out, "campaign.csv"), buf.getvalue())
    write_json_atomic(os.path.join(out, "campaign.json"), rows)


def load(out: str) -> tuple[CampaignState, dict[str, Any]]:
    """The campaign's state and plan.json's meta; CampaignReportError when unreadable."""
    try:
        plan, meta = read_plan(out)
        return CampaignState.load(out, plan), meta
    except (PlanError, StateError) as e:
        raise CampaignReportError(str(e)) from None


def write_report(out: str, config: str | None = None, fig11_run: int | None = None, with_hil: bool = True,
                 say: Callable[[str], None] = lambda s: None) -> list[str]:
    """Everything of the module docstring for the campaign ``out``; the text lines."""
    from hil.campaign.figures import controls_of, draw_fig11, draw_fig12

    state, meta = load(out)
    config = config or meta.get("config")
    controls = controls_of(state, config)
    model = model_points(controls, float(meta.get("duration_s", 6.0)))
    rows = attempt_rows(state, model, config)
    if not rows:
        raise CampaignReportError("%s has no run that ran yet: robbit campaign resume %s" % (out, out))
    write_tables(out, rows)
    lines = table_lines(rows)
    lines += unmatched_lines(state, config)
    lines.append(draw_fig12(out, rows, float(meta.get("duration_s", 6.0)), with_hil, say))
    lines.append(draw_fig11(out, rows, fig11_run, float(meta.get("duration_s", 6.0)), with_hil, say))
    lines.append("report files: %s, %s" % (os.path.join(out, "campaign.csv"), os.path.join(out, "campaign.json")))
    return lines


def unmatched_lines(state: CampaignState, config: str | None) -> list[str]:
    """A line for each take in the tracking folder that matches no run."""
    folder = takes_folder(config)
    if folder is None or not os.path.isdir(folder):
        return ["tracking: no [tracking] folder with takes%s: every speed is the model's"
                % ("" if folder is None else " (%s does not exist)" % folder)]
    used = used_takes(state)
    return ["tracking: take %s matches no run of this campaign" % os.path.basename(p)
            for p in sorted(glob.glob(os.path.join(folder, "*.csv"))) if os.path.basename(p) not in used]
