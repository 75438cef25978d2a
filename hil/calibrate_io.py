"""Run folders read for the calibration: ``hil.run_report.RunFolder``'s files turned into
``analysis.calibrate.record.Recording`` (SI units, t = s since the controller's start).

The brake link's frames give each engagement's timing: the board stamps its ACK and
IN_PLACE with its own clock [us], which is mapped to the controller's by the smallest
delay seen from a stamp to the frame's arrival. The pose: the folder's tracking.csv
(t_s, x_m, y_m, phi_rad), else the HIL's plant.csv; a lab folder without either has none.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from analysis.calibrate.record import BrakeCycle, Pose, Recording
from firmware.brake import protocol as bp
from hil.brake_log import brake_log_frames
from hil.run_report import ReportError, RunFolder, read_pose_csv

RPM_TO_RAD_S = 2.0 * math.pi / 60.0


class CalibrationInputError(ValueError):
    """A folder cannot be calibrated on: the message names the folder and what is missing."""


@dataclass(frozen=True)
class LinkFrame:
    """A brake frame: controller time [s], direction ('tx' host->board, 'rx'), type,
    the command it answers (ACK/IN_PLACE; else -1), the board's stamp [us] (else -1),
    and its payload."""

    t_s: float
    direction: str
    msg_type: int
    of_type: int
    board_us: int
    payload: bytes


def link_frames(run: RunFolder) -> list[LinkFrame]:
    """The brake_link.log frames of ``run`` in order (none without the file)."""
    path = os.path.join(run.ctl_path, "brake_link.log")
    if not os.path.exists(path):
        return []
    out: list[LinkFrame] = []
    for fr in brake_log_frames(path):
        p = fr.payload
        stamped = fr.msg_type in (bp.T_ACK, bp.T_IN_PLACE) and len(p) >= 5
        out.append(LinkFrame(run.brake_t(fr.t_us), fr.direction, fr.msg_type, p[0] if stamped else -1,
                             int.from_bytes(p[1:5], "little") if stamped else -1, p))
    return out


def brake_cycles(frames: list[LinkFrame]) -> tuple[tuple[BrakeCycle, ...], float | None]:
    """(the ENGAGE cycles, the travel the board was configured with [deg] or None)."""
    stamped = [f for f in frames if f.board_us >= 0]
    offset = min((f.t_s - f.board_us * 1e-6 for f in stamped), default=0.0)
    travel = next((float(f.payload[2]) for f in frames if f.direction == "tx" and f.msg_type == bp.T_CONFIG
                   and len(f.payload) >= 3), None)
    cycles, i = [], 0
    while i < len(frames):
        f = frames[i]
        if f.direction == "tx" and f.msg_type == bp.T_ENGAGE:
            ack = _answer(frames, i, bp.T_ACK, bp.T_ENGAGE)
            ip = _answer(frames, i, bp.T_IN_PLACE, bp.T_ENGAGE)
            rel = next((j for j in range(i + 1, len(frames)) if frames[j].direction == "tx"
                        and frames[j].msg_type == bp.T_RELEASE), None)
            out = _answer(frames, rel, bp.T_IN_PLACE, bp.T_RELEASE) if rel is not None else None
            if ack is not None and ip is not None:
                cycles.append(BrakeCycle(f.t_s, (ip.board_us - ack.board_us) * 1e-6, ip.board_us * 1e-6 + offset,
                                         out.board_us * 1e-6 + offset if out is not None else math.nan))
        i += 1
    return tuple(cycles), travel


def _answer(frames: list[LinkFrame], i: int, msg_type: int, of_type: int) -> LinkFrame | None:
    """The first ``msg_type`` answer to ``of_type`` after frame ``i``, before the next command."""
    for f in frames[i + 1:]:
        if f.direction == "tx" and f.msg_type in (bp.T_ENGAGE, bp.T_RELEASE):
            return None
        if f.direction == "rx" and f.msg_type == msg_type and f.of_type == of_type:
            return f
    return None


def read_pose(run: RunFolder) -> tuple[Pose | None, str]:
    """(the run's pose, where from: tracking.csv, plant.csv or "")."""
    for name in ("tracking.csv", "plant.csv"):
        path = os.path.join(run.path, name)
        if os.path.exists(path):
            cols = read_pose_csv(path)
            if len(cols["t_s"]) >= 15:
                return Pose(*(np.asarray(cols[k], dtype=float) for k in ("t_s", "x_m", "y_m", "phi_rad"))), name
    return None, ""


def read_recording(path: str, gear: float) -> Recording:
    """The run folder ``path`` as a Recording (the motor's speed turned to the flywheel's
    with ``gear``); CalibrationInputError when it has no ticks, current or speed."""
    try:
        run = RunFolder(path)
    except ReportError as e:
        raise CalibrationInputError(str(e)) from None
    ticks = run.ticks
    need = [k for k in ("t_s", "current_mA", "velocity_rpm", "brake") if not ticks.get(k)]
    if need or len(ticks["t_s"]) < 100:
        raise CalibrationInputError("%s: ticks.csv lacks %s; calibrate on a run of at least 0.1 s with the drive's "
                                    "current and speed" % (path, ", ".join(need) or "enough rows"))
    cycles, travel = brake_cycles(link_frames(run))
    pose, source = read_pose(run)
    s = run.summary
    return Recording(name=os.path.basename(os.path.normpath(path)), t_s=np.asarray(ticks["t_s"]),
                     current_A=np.asarray(ticks["current_mA"]) * 1e-3,
                     w_rel_rad_s=np.asarray(ticks["velocity_rpm"]) * RPM_TO_RAD_S / gear,
                     brake=np.asarray(ticks["brake"]), cycles=cycles, pose=pose, travel_deg=travel,
                     motor_torque_Nm=float(s.get("motor_torque_Nm", math.nan)),
                     impulse_limit_Nms=float(s.get("impulse_limit_Nms", math.nan)),
                     duration_s=float(s.get("duration_s", math.nan)), extra={"pose_from_" + source: 1.0} if source else {})
