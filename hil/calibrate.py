"""``robbit calibrate``'s work: run folders in, a fitted plant file, a JSON report and a
figure out (issue 25). The fits themselves live in analysis.calibrate; this module
reads the folders (hil.calibrate_io), puts the fits together on the prior plant,
measures the before/after mismatch of each run, and writes the outputs.

What the data cannot separate is written as the combination fitted: the flywheel's
speed gives kt gear / I_R; kt_Nm_per_A follows from it with the body fit's I_R when the
pose supports one, else with the prior's I_R (the report says which). A parameter the
data do not support keeps its prior value and is reported as not determined.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from analysis.calibrate.body import BodyFit, Replay, fit_body, replay
from analysis.calibrate.brake import BrakeFit, fit_brake
from analysis.calibrate.drive import DriveFit, fit_drive
from analysis.calibrate.record import Recording
from analysis.calibrate.stats import SUPPORTED_REL_SIGMA
from hil.calibrate_io import CalibrationInputError, read_recording
from sim_plant.plant_file import PlantFile, check_tables

Say = Callable[[str], None]


@dataclass
class Calibration:
    """Everything one calibration found: the recordings used, the folders skipped (with
    why), the fits (None: not possible), the calibrated plant, per-parameter results
    (value, sigma, unit, how determined) and the per-run mismatch before and after."""

    recordings: list[Recording]
    skipped: list[tuple[str, str]]
    drive: DriveFit | None
    brake: BrakeFit | None
    body: BodyFit | None
    prior: PlantFile
    plant: PlantFile
    parameters: dict[str, dict[str, Any]] = field(default_factory=dict)
    mismatch: list[dict[str, Any]] = field(default_factory=list)
    replays: tuple[list[Replay], list[Replay]] = field(default_factory=lambda: ([], []))


def load_recordings(paths: Sequence[str], gear: float, say: Say) -> tuple[list[Recording], list[tuple[str, str]]]:
    """The folders that can be read (one line each for those that cannot)."""
    recs, skipped = [], []
    for p in paths:
        try:
            rec = read_recording(p, gear)
        except CalibrationInputError as e:
            skipped.append((p, str(e)))
            say("skipped %s" % e)
            continue
        lacks = [w for w, bad in (("brake engagements in brake_link.log", not rec.cycles),
                                  ("a tracked pose (tracking.csv or plant.csv): no body fit", rec.pose is None))
                 if bad]
        say("read %s: %.2f s, %d engagements%s" % (rec.name, rec.t_s[-1] - rec.t_s[0], len(rec.cycles),
                                                   "; lacks " + ", ".join(lacks) if lacks else ""))
        recs.append(rec)
    return recs, skipped


def prior_drive(prior: PlantFile, like: DriveFit) -> DriveFit:
    """The prior plant's drive as a DriveFit (for the nominal replay): its A and B."""
    i_r = prior.number("robot", "I_R_kgm2")
    return DriveFit(prior.number("drive", "kt_Nm_per_A") * prior.number("drive", "gear") / i_r, 0.0,
                    prior.number("drive", "bearing_friction_Nms") / i_r, 0.0, 0, 0, 0.0, like.body_included,
                    like.current_lag_s)


def calibrate(paths: Sequence[str], prior: PlantFile, say: Say, body: bool = True,
              max_evaluations: int = 60) -> Calibration:
    """The calibration of the folders ``paths`` over ``prior``; CalibrationInputError when
    no folder has what any fit needs."""
    gear = prior.number("drive", "gear")
    recs, skipped = load_recordings(paths, gear, say)
    if not recs:
        raise CalibrationInputError("no run folder could be read (%d given); give folders of robbit hil, rig or "
                                    "run with ticks.csv and brake_link.log" % len(paths))
    params = prior.robot_params()
    i_red = params.reduced_inertia_kgm2
    say("drive: fitting kt gear / I_R and the bearing loss on %d runs" % len(recs))
    drive = fit_drive(recs)
    say("brake: servo travel and pin wait of each engagement")
    brake = fit_brake(recs, prior.number("brake", "servo_travel_deg"), i_red)
    tracked = [r for r in recs if r.pose is not None]
    body_fit = None
    if body and drive is not None and tracked:
        say("body: replaying %d tracked runs in the plant and fitting %s (least squares, up to %d evaluations)"
            % (len(tracked), ", ".join(("I_R_kgm2", "I_S_kgm2", "a_m", "mu")), max_evaluations))
        body_fit = fit_body(tracked, params, drive, max_evaluations=max_evaluations, say=say)
    cal = Calibration(recs, skipped, drive, brake, body_fit, prior, prior)
    cal.plant, cal.parameters = calibrated_plant(prior, drive, brake, body_fit)
    if brake is not None:  # each engagement's impulse with the calibrated inertias
        cal.brake = fit_brake(recs, prior.number("brake", "servo_travel_deg"),
                              cal.plant.robot_params().reduced_inertia_kgm2)
    if drive is not None and tracked:
        cal.mismatch, cal.replays = mismatch(tracked, prior, cal.plant, drive,
                                             body_fit.release_lead_s if body_fit else 0.0)
    return cal


def _entry(value: float, sigma: float, unit: str, how: str, supported: bool = True) -> dict[str, Any]:
    return {"value": value, "sigma": sigma, "unit": unit, "determined_by": how, "supported": supported}


def calibrated_plant(prior: PlantFile, drive: DriveFit | None, brake: BrakeFit | None,
                     body: BodyFit | None) -> tuple[PlantFile, dict[str, dict[str, Any]]]:
    """The prior with what the fits support, and a result per fitted quantity."""
    tables = prior.as_dict()
    out: dict[str, dict[str, Any]] = {}
    if body is not None:
        for name, v, s, ok in zip(body.names, body.values, body.sigma, body.supported):
            unit = {"I_R_kgm2": "kg m^2", "I_S_kgm2": "kg m^2", "a_m": "m", "mu": "1"}[name]
            # a value the data do not support is not reported: the prior's stands, with the fit's sigma
            out["robot." + name] = _entry(v if ok else prior.number("robot", name), s, unit,
                                          "body fit (tracked pose)" if ok else
                                          "not determined by the data (sigma over %.0f %% of it): prior kept"
                                          % (100 * SUPPORTED_REL_SIGMA), ok)
            if ok:
                tables["robot"][name] = v
    if drive is not None:
        _drive_entries(tables, out, prior, drive)
    if brake is not None:
        out["brake.servo_travel_time_s"] = _entry(brake.travel_s, brake.travel_sigma_s, "s",
                                                  "board's ACK to IN_PLACE (= servo_travel_deg x servo_us_per_deg)")
        out["brake.servo_us_per_deg"] = _entry(brake.us_per_deg, brake.us_per_deg_sigma, "us/deg",
                                               "travel time over servo_travel_deg from the %s" % brake.travel_from)
        out["brake.pin_wait_mean_s"] = _entry(brake.pin_wait_mean_s, float("nan"), "s", "IN_PLACE to the speed's collapse")
        tables["brake"]["servo_us_per_deg"] = int(round(brake.us_per_deg))
    return check_tables(tables, "the calibrated plant"), out


def _drive_entries(tables: dict[str, dict[str, Any]], out: dict[str, dict[str, Any]], prior: PlantFile,
                   drive: DriveFit) -> None:
    """kt from A with the fitted (or the prior) I_R; the bearing when the data show one."""
    gear = prior.number("drive", "gear")
    i_r_entry = out.get("robot.I_R_kgm2") or {"supported": False}
    split = bool(i_r_entry["supported"])
    i_r = i_r_entry["value"] if split else prior.number("robot", "I_R_kgm2")
    i_r_rel = i_r_entry["sigma"] / i_r if split else 0.0
    a_rel = drive.A_sigma / drive.A_rad_s2_per_A
    out["drive.kt_gear_over_I_R"] = _entry(drive.A_rad_s2_per_A, drive.A_sigma, "rad/s^2 per A",
                                           "flywheel speed under the current (the combination the speed fixes)"
                                           + ("; body reaction included: no pose" if drive.body_included else ""))
    kt = drive.A_rad_s2_per_A * i_r / gear
    out["drive.kt_Nm_per_A"] = _entry(kt, kt * math.hypot(a_rel, i_r_rel), "Nm/A",
                                      "kt gear / I_R x I_R (fitted) / gear" if split else
                                      "kt gear / I_R x I_R of the prior / gear: not separable from speed alone")
    tables["drive"]["kt_Nm_per_A"] = kt
    b, b_sigma = drive.B_per_s * i_r, drive.B_sigma * i_r
    seen = drive.B_per_s > 3.0 * drive.B_sigma
    out["drive.bearing_friction_Nms"] = _entry(b if seen else prior.number("drive", "bearing_friction_Nms"), b_sigma,
                                               "Nm s/rad", "speed decay (coast) and rise" if seen else
                                               "not distinguishable from 0 (%.2g +- %.2g): prior kept" % (b, b_sigma),
                                               seen)
    if seen:
        tables["drive"]["bearing_friction_Nms"] = b
    out["drive.current_lag_s"] = _entry(drive.current_lag_s, float("nan"), "s", "best fit of the speed to the current")


def _rms(sim: Replay, rec: Recording) -> dict[str, float]:
    """The replay's rms differences: x, y [mm], phi [rad], the speed reading [rad/s]."""
    pose = rec.pose
    assert pose is not None
    d = {"x_mm": 1e3 * (sim.x_m - np.interp(sim.t_pose_s, pose.t_s, pose.x_m)),
         "y_mm": 1e3 * (sim.y_m - np.interp(sim.t_pose_s, pose.t_s, pose.y_m)),
         "phi_rad": sim.phi_rad - np.interp(sim.t_pose_s, pose.t_s, pose.phi_rad),
         "w_rad_s": sim.w_rad_s - np.interp(sim.t_speed_s, rec.t_s, rec.w_rel_rad_s)}
    return {k: round(float(np.sqrt(np.nanmean(v * v))), 5) for k, v in d.items()}


def mismatch(recs: Sequence[Recording], prior: PlantFile, cal: PlantFile, drive: DriveFit,
             lead_s: float) -> tuple[list[dict[str, Any]], tuple[list[Replay], list[Replay]]]:
    """Per run: the rms mismatch of the nominal and the calibrated replays (the block
    out ``lead_s`` before the board's release report)."""
    nominal_drive = prior_drive(prior, drive)
    cal_drive = DriveFit(drive.A_rad_s2_per_A, drive.A_sigma, max(drive.B_per_s, 0.0) if
                         cal.number("drive", "bearing_friction_Nms") > 0 else 0.0, drive.B_sigma, drive.samples,
                         drive.segments, drive.rms_rad_s, drive.body_included, drive.current_lag_s)
    rows, noms, cals = [], [], []
    for r in recs:
        nom, after = replay(r, prior.robot_params(), nominal_drive, lead_s), replay(r, cal.robot_params(), cal_drive, lead_s)
        noms.append(nom)
        cals.append(after)
        rows.append({"run": r.name, "before": _rms(nom, r), "after": _rms(after, r)})
    return rows, (noms, cals)


def report_dict(cal: Calibration, out_path: str) -> dict[str, Any]:
    """The JSON report: inputs, each parameter, the fits' quality, the mismatch."""
    body = cal.body
    return {
        "plant_file": out_path,
        "runs": [r.name for r in cal.recordings],
        "skipped": [{"folder": p, "why": w} for p, w in cal.skipped],
        "parameters": cal.parameters,
        "drive_fit": asdict(cal.drive) if cal.drive else None,
        "brake_fit": {k: v for k, v in asdict(cal.brake).items() if k != "engagements"} if cal.brake else None,
        "engagements": [asdict(e) for e in cal.brake.engagements] if cal.brake else [],
        "body_fit": None if body is None else {
            "cost_before": body.cost_before, "cost_after": body.cost_after, "residual_scale": body.residual_scale,
            "condition_number": body.condition, "evaluations": body.evaluations,
            "release_lead_s": body.release_lead_s,
            "poorly_determined_directions": [{"over": list(body.names), "direction": list(d), "relative_sigma": s}
                                             for d, s in body.weak_directions]},
        "mismatch": cal.mismatch,
        "changed": cal.plant.differences(cal.prior),
    }


def write_json(path: str, data: dict[str, Any]) -> None:
    """``data`` as indented JSON at ``path`` (NaN and infinities as null)."""
    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(clean(data), f, indent=1)
        f.write("\n")
    os.replace(tmp, path)
