"""What became of each run of a campaign, kept in DIR/state.json and written atomically
(atomic_io) after every change, so a campaign stopped anywhere -- Ctrl-C, a dead PC, the
operator's ``q`` -- goes on from the file with ``robbit campaign resume DIR``.

A run's status is that of its latest attempt: ``pending`` (never run), ``done`` (ran
its duration without a fault), ``faulted`` (its fault's name kept), ``interrupted``
(Ctrl-C or a signal during it), ``failed`` (the drive could not be enabled for it) or
``skipped`` (the operator's ``s``). Only ``done`` and ``skipped`` runs are finished:
resume goes on with the others, in plan order, and repeats none that is finished.
"""

from __future__ import annotations

import json
import os
import time
from typing import Any

from atomic_io import write_json_atomic
from hil.campaign.plan import PlanEntry

STATE_FILE = "state.json"
FINISHED = ("done", "skipped")
STATUSES = ("pending", "done", "faulted", "interrupted", "failed", "skipped")


class StateError(ValueError):
    """A state file that cannot be read; the text names the file and the fix."""


class CampaignState:
    """The runs' records of the campaign in ``folder`` (module docstring). ``runs``: run
    number -> {"status", "attempts": [attempt dicts, oldest first]}; ``last_run``: the
    run attempted last (the operator's ``r``), or None."""

    def __init__(self, folder: str, plan: list[PlanEntry]) -> None:
        self.folder = folder
        self.plan = plan
        self.runs: dict[int, dict[str, Any]] = {e.run: {"status": "pending", "attempts": []} for e in plan}
        self.last_run: int | None = None
        self.stopped: str | None = None  # why the campaign last stopped (None: it is running or finished)

    @property
    def path(self) -> str:
        return os.path.join(self.folder, STATE_FILE)

    def status(self, run: int) -> str:
        return self.runs[run]["status"]

    def next_entry(self) -> PlanEntry | None:
        """The first run in plan order that is not finished, or None (all are)."""
        return next((e for e in self.plan if self.status(e.run) not in FINISHED), None)

    def entry(self, run: int) -> PlanEntry:
        return next(e for e in self.plan if e.run == run)

    def record(self, run: int, attempt: dict[str, Any]) -> None:
        """Add ``attempt`` (its "status" one of STATUSES, and what the run gave: folder,
        fault, hops ...) to ``run``, make it the run's status and the last run; saved."""
        if attempt.get("status") not in STATUSES:
            raise ValueError("attempt status %r is none of %s" % (attempt.get("status"), STATUSES))
        rec = self.runs[run]
        rec["attempts"].append(dict(attempt, at=time.strftime("%Y-%m-%d %H:%M:%S")))
        rec["status"] = attempt["status"]
        if attempt["status"] != "skipped":
            self.last_run = run
        self.save()

    def skip(self, run: int) -> None:
        """The operator skips ``run`` (saved)."""
        self.record(run, {"status": "skipped"})

    def latest(self, run: int) -> dict[str, Any] | None:
        """The latest attempt of ``run`` that ran (has a folder), or None."""
        return next((a for a in reversed(self.runs[run]["attempts"]) if a.get("folder")), None)

    def counts(self) -> dict[str, int]:
        """How many runs are in each status."""
        out = {s: 0 for s in STATUSES}
        for rec in self.runs.values():
            out[rec["status"]] += 1
        return out

    def save(self, stopped: str | None = None) -> None:
        """DIR/state.json, atomically; ``stopped``: why the campaign stops now."""
        if stopped is not None:
            self.stopped = stopped
        write_json_atomic(self.path, {"last_run": self.last_run, "stopped": self.stopped,
                                      "runs": {str(k): v for k, v in sorted(self.runs.items())}})

    @classmethod
    def load(cls, folder: str, plan: list[PlanEntry]) -> CampaignState:
        """The state saved in ``folder`` (a fresh one when there is no state.json yet);
        StateError when it cannot be read or names runs the plan has not."""
        state = cls(folder, plan)
        try:
            with open(state.path, encoding="utf-8") as f:
                data = json.load(f)
        except FileNotFoundError:
            return state
        except (OSError, ValueError) as e:
            raise StateError("%s cannot be read (%s); it is rewritten whole after every run: restore it from "
                             "a backup, or start again with a new --out" % (state.path, e)) from None
        try:
            for key, rec in data["runs"].items():
                if int(key) not in state.runs or rec["status"] not in STATUSES:
                    raise KeyError(key)
                state.runs[int(key)] = {"status": rec["status"], "attempts": list(rec["attempts"])}
            state.last_run = data.get("last_run")
            state.stopped = data.get("stopped")
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise StateError("%s does not match %s/plan.json (run %s); it is written by robbit campaign"
                             % (state.path, folder, e)) from None
        return state
