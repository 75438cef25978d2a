"""One lab session for a whole campaign: the devices opened, pre-flight run and the
operator's arm given once (by the caller, the CLI's ``robbit run`` steps), then a run
per plan entry, each in its own folder under DIR/runs/ with its own controller.

Between runs the drive is held disabled with both links serviced
(``LabSession.hold_disabled``) while the operator carries the robot back; each run
starts by commissioning the drive afresh (``LabSession.next_run``: enabled, its watch of
this PC on again) and ends, as every lab run, in the safe state with the drive's watch
switched off. The drive's CiA 402 state is thus the series' own signal of "between
runs" (disabled) and "a run starts" (enabled again), which the rehearsal rig reads.
"""

from __future__ import annotations

import os
import time
from typing import Any, Callable

from firmware.config import ConfigError
from host.fault_event import fault_words
from host.lab import LabSession, PreflightError
from host.lab_config import LabConfig
from hil.campaign.plan import PlanEntry
from hil.campaign.state import CampaignState

RUNS_DIR = "runs"


def run_lab(lab: LabConfig, entry: PlanEntry) -> LabConfig:
    """``lab`` with the controls of ``entry`` (its torque [Nm], impulse limit [Nms]);
    ConfigError when the lab's limits refuse them."""
    control = dict(lab.control_fields, motor_torque_Nm=entry.motor_torque_Nm,
                   impulse_limit_Nms=entry.impulse_limit_Nms)
    return LabConfig(dict(lab.as_dict(), control=control))


def run_labs(lab: LabConfig, plan: list[PlanEntry]) -> dict[int, LabConfig]:
    """Every run's lab configuration (run_lab), checked before any device is opened;
    ConfigError naming the run whose controls are refused."""
    out = {}
    for e in plan:
        try:
            out[e.run] = run_lab(lab, e)
        except ConfigError as err:
            raise ConfigError("run %d (T = %.3f Nm, dzeta_lim = %.4f Nms): %s"
                              % (e.run, e.motor_torque_Nm, e.impulse_limit_Nms, err)) from None
    return out


def preflight_lab(labs: dict[int, LabConfig]) -> LabConfig:
    """The run whose control needs the most current: pre-flight checks the drive's
    output limit against it, so that no later run is refused by the drive."""
    return max(labs.values(), key=lambda lab: abs(lab.control.current_mA))


def attempt_folder(out: str, state: CampaignState, entry: PlanEntry) -> str:
    """DIR/runs/<run name>, with _try<N> from the second attempt on (no folder reused)."""
    tries = 1 + sum(1 for a in state.runs[entry.run]["attempts"] if a.get("folder"))
    name = entry.name if tries == 1 else "%s_try%d" % (entry.name, tries)
    return os.path.join(out, RUNS_DIR, name)


def gait_figures(folder: str) -> dict[str, Any]:
    """hops (brake commands) and gait period [s] (the mean interval of the brake
    commands in the run's second half; None with fewer than two) of a recorded run."""
    from hil.run_report import ReportError, RunFolder, hop_estimates

    try:
        run = RunFolder(folder)
    except ReportError:
        return {"hops": 0, "gait_period_s": None}
    times = [t for t, _ in hop_estimates(run.ticks)]
    t_end = run.ticks["t_s"][-1] if run.ticks.get("t_s") else 0.0
    late = [t for t in times if t >= 0.5 * t_end]
    period = (late[-1] - late[0]) / (len(late) - 1) if len(late) >= 2 else None
    return {"hops": len(times), "gait_period_s": None if period is None else round(period, 6)}


class CampaignSession:
    """The runs of a campaign in ``out`` on the open, pre-flighted and armed ``session``
    (module docstring); ``labs``: each run's lab configuration (run_labs)."""

    def __init__(self, session: LabSession, labs: dict[int, LabConfig], out: str, duration_s: float,
                 state: CampaignState) -> None:
        self.session = session
        self.labs = labs
        self.out = out
        self.duration_s = duration_s
        self.state = state
        self.history: int | None = None  # the error history's count at the last reading

    def error_history_change(self) -> tuple[list[int] | None, str]:
        """The drive's error history against the last reading (the first: a baseline):
        (the new EMCY codes, newest first, or None when it cannot be read, the line
        saying so)."""
        from firmware.epos2.emcy import fault_name

        try:
            count, codes = self.session.error_history()
        except RuntimeError as e:
            return None, "drive error history: cannot be read (%s)" % e
        before, self.history = self.history, count
        if before is None:
            return [], "drive error history: %d entries before the first run" % count
        new = codes[:max(0, count - before)] if count >= before else codes
        if not new:
            return [], "drive error history: no new entry (%d in all)" % count
        return new, "drive error history: %d NEW: %s; robbit epos2 --config LAB.toml faults after the campaign" % (
            len(new), ", ".join("0x%04X %s" % (c & 0xFFFF, fault_name(c & 0xFFFF)) for c in new))

    def enable(self, entry: PlanEntry) -> tuple[str, list | None]:
        """The run's folder and the drive commissioned for it: (folder, None), or
        (folder, the failed rows) when the drive could not be enabled (the robot safe)."""
        folder = attempt_folder(self.out, self.state, entry)
        try:
            self.session.next_run(self.labs[entry.run], folder)
        except PreflightError as e:
            return folder, e.report
        return folder, None

    def run(self, folder: str, on_tick: Callable[[float, Any], None] | None = None,
            on_fault: Callable[[dict], None] | None = None) -> dict[str, Any]:
        """The armed run into ``folder`` (enabled by ``enable``); its attempt record:
        status (done, faulted, interrupted), folder, fault, hops, gait period [s]."""
        started = time.time()
        timing = self.session.run(self.duration_s, on_tick=on_tick, on_fault=on_fault)
        fault = fault_words(timing["faults"][0]) if timing["faults"] else None
        status = "interrupted" if timing.get("stopped_by") else "faulted" if fault else "done"
        attempt = {"status": status, "folder": os.path.relpath(folder, self.out), "fault": fault,
                   "stopped_by": timing.get("stopped_by"), "started_unix_s": round(started, 3),
                   "duration_s": self.duration_s}
        attempt.update(gait_figures(folder))
        return attempt
