"""A run's OptiTrack Motive export as its tracking (``robbit report RUN --tracking-motive
FILE``): the take read with lab.toml's ``[tracking]`` axis mapping
(analysis.tracking.motive), its clock aligned to the controller's on the brake
engagements (analysis.tracking.align), and the pose in the report's time base written
as a tracking CSV (t_s,x_m,y_m,phi_rad), the ``--tracking-csv`` path from there on.

Kept with the run, in ``RUN/motive/``: the export as it came, ``alignment.json`` (offset
[s], drift, residual [ms], pairs) and the aligned pose ``<take>.aligned.csv``.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass

from atomic_io import write_json_atomic, write_text_atomic

from analysis.tracking.align import AlignError, Alignment, align_take, engagements
from analysis.tracking.motive import AxisMapping, MotiveError, MotiveTake, read_motive_csv
from hil.run_report import RunFolder


@dataclass(frozen=True)
class MotiveTracking:
    """What became of a Motive export for a run: ``csv_path`` the aligned tracking CSV
    and ``line`` the alignment in words, or ``problem`` (one line) and neither."""

    csv_path: str | None = None
    line: str = ""
    problem: str | None = None


def axis_mapping(config_path: str | None) -> AxisMapping:
    """The ``[tracking]`` mapping of the lab configuration ``config_path`` (None:
    Motive's defaults, Y up, X forward, rigid body "robbit"); ConfigError if it is bad."""
    if config_path is None:
        return AxisMapping()
    from host.lab_config import load_lab_config

    t = load_lab_config(config_path).tracking
    return AxisMapping(rigid_body=t["rigid_body"], forward_axis=t["forward_axis"], up_axis=t["up_axis"],
                       phi_sign=t["phi_sign"])


def motive_tracking(folder: RunFolder, motive_path: str, config_path: str | None = None,
                    other_measurement: bool = False) -> MotiveTracking:
    """Read, align and store the Motive export ``motive_path`` for the run ``folder``
    (module docstring), with ``config_path``'s [tracking]; ``other_measurement`` when a
    tape or tracking CSV was given too (refused: one measurement a run)."""
    from firmware.config import ConfigError

    if other_measurement:
        return MotiveTracking(problem="give one of --distance-m, --tracking-csv and --tracking-motive")
    try:
        take = read_motive_csv(motive_path, axis_mapping(config_path))
    except (ConfigError, MotiveError) as e:
        return MotiveTracking(problem="--tracking-motive: %s" % e)
    ticks = folder.ticks
    if not ticks.get("t_s") or "velocity_rpm" not in ticks or "brake" not in ticks:
        return MotiveTracking(problem="%s has no ticks with velocity_rpm and brake: nothing to align %s with"
                                      % (folder.path, motive_path))
    events = engagements(ticks["t_s"], ticks["velocity_rpm"], ticks["brake"])
    try:
        alignment = align_take(events, take.t_s, take.phi_rad)
    except AlignError as e:
        return MotiveTracking(problem="--tracking-motive %s matches no run in %s: %s" % (motive_path, folder.path, e))
    path = _store(folder, take, alignment, ticks["t_s"][-1])
    if path is None:
        return MotiveTracking(problem="--tracking-motive %s: no tracked frame falls within the run (0 .. %.3f s) "
                                      "after the alignment; is it this run's take?" % (motive_path, ticks["t_s"][-1]))
    line = "tracking     Motive %s, rigid body %r, %d frames at %.0f Hz (%d lost); %s" % (
        os.path.basename(motive_path), take.body, len(take.t_s), take.rate_hz, take.lost, alignment.line())
    return MotiveTracking(csv_path=path, line=line)


def _store(folder: RunFolder, take: MotiveTake, alignment: Alignment, t_end_s: float) -> str | None:
    """RUN/motive/: the export as it came, alignment.json and the tracked frames within
    the run (0 .. ``t_end_s`` [s], the controller's time base) as ``<take>.aligned.csv``;
    its path, or None when no tracked frame falls within the run."""
    rows = []
    for t, x, y, phi in zip(take.t_s, take.x_m, take.y_m, take.phi_rad):
        tc = alignment.controller_t(t)
        if x == x and 0.0 <= tc <= t_end_s:  # x != x: the frame was lost
            rows.append("%.6f,%.6f,%.6f,%.6f\n" % (tc, x, y, phi))
    if len(rows) < 2:
        return None
    out = os.path.join(folder.path, "motive")
    os.makedirs(out, exist_ok=True)
    name = os.path.basename(take.path)
    if os.path.abspath(take.path) != os.path.abspath(os.path.join(out, name)):
        shutil.copyfile(take.path, os.path.join(out, name))
    aligned = os.path.join(out, os.path.splitext(name)[0] + ".aligned.csv")
    write_text_atomic(aligned, "t_s,x_m,y_m,phi_rad\n" + "".join(rows))
    record = {"motive_file": name, "rigid_body": take.body, "rate_hz": take.rate_hz, "frames": len(take.t_s),
              "lost_frames": take.lost, "offset_s": alignment.offset_s, "drift_ppm": alignment.drift * 1e6,
              "residual_ms": alignment.residual_ms, "max_residual_ms": alignment.max_ms,
              "paired_engagements": alignment.pairs, "engagements": alignment.events,
              "tracked_jumps": alignment.tracked, "jump_sign": alignment.sign,
              "time_base": "t_controller_s = offset_s + (1 + drift_ppm * 1e-6) * t_motive_s"}
    write_json_atomic(os.path.join(out, "alignment.json"), record)
    return aligned
