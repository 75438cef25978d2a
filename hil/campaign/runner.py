"""The operator's loop over a campaign's plan: for the next run not finished a prompt
(put the robot at rest on the start mark; Enter runs it, ``s`` skips it, ``r`` runs the
last one again, ``q`` stops the campaign), the run, its record in the state file.

The prompt and the run are the caller's (``ask(text) -> answer``, ``run_one(entry) ->
attempt``: the CLI's terminal and lab session), so that this loop is the campaign's
state machine alone. A faulted, interrupted or failed run stays the next one: its
prompt names what happened and the operator runs it again (once the cause is fixed)
or skips it. A Ctrl-C at the prompt or anywhere in a run leaves the state saved.
"""

from __future__ import annotations

from typing import Any, Callable

from hil.campaign.plan import PlanEntry
from hil.campaign.state import CampaignState

Ask = Callable[[str], str]
RunOne = Callable[[PlanEntry], dict[str, Any]]
Say = Callable[[str], None]

ANSWERS = {"": "run", "s": "skip", "r": "again", "q": "stop"}


def controls_text(e: PlanEntry) -> str:
    """The run's controls in words with units."""
    return "motor torque T = %.3f Nm, impulse limit dzeta_lim = %.4f Nms" % (e.motor_torque_Nm, e.impulse_limit_Nms)


class CampaignRunner:
    """Runs ``state``'s plan (module docstring); ``say(text)`` tells the operator."""

    def __init__(self, state: CampaignState, ask: Ask, run_one: RunOne, say: Say) -> None:
        self.state = state
        self.ask = ask
        self.run_one = run_one
        self.say = say

    def go(self) -> str:
        """Until every run is finished ("finished"), the operator's ``q`` ("stopped") or
        a run interrupted ("interrupted"); a KeyboardInterrupt at a prompt is re-raised
        after the state is saved."""
        state = self.state
        while True:
            entry = state.next_entry()
            if entry is None:
                state.save(stopped="")
                return "finished"
            try:
                action = self._answer(entry)
            except (KeyboardInterrupt, EOFError):
                state.save(stopped="interrupted at the prompt of run %d" % entry.run)
                raise
            if action == "stop":
                state.save(stopped="stopped by the operator before run %d" % entry.run)
                return "stopped"
            if action == "skip":
                state.skip(entry.run)
                self.say("run %d skipped (%s)" % (entry.run, controls_text(entry)))
                continue
            target = entry if action == "run" else state.entry(state.last_run or entry.run)
            if self._run(target) == "interrupted":
                return "interrupted"

    def _run(self, entry: PlanEntry) -> str:
        """Run ``entry`` once and record the attempt; its status."""
        try:
            attempt = self.run_one(entry)
        except KeyboardInterrupt:
            self.state.save(stopped="interrupted before run %d started" % entry.run)
            raise
        self.state.record(entry.run, attempt)
        if attempt["status"] == "interrupted":
            self.state.save(stopped="interrupted in run %d" % entry.run)
        return attempt["status"]

    def _answer(self, entry: PlanEntry) -> str:
        """The operator's choice for ``entry``: run, skip, again or stop (asked until
        the answer is one of them)."""
        text = self.prompt(entry)
        while True:
            answer = self.ask(text).strip().lower()
            action = ANSWERS.get(answer)
            if action == "again" and self.state.last_run is None:
                self.say("no run yet to run again: Enter runs run %d" % entry.run)
                continue
            if action is not None:
                return action
            self.say("%r is none of the answers: Enter (run), s (skip), r (the last again), q (stop)" % answer)

    def prompt(self, entry: PlanEntry) -> str:
        """The prompt for ``entry``: which run, its controls, what happened to it before,
        the answers."""
        state = self.state
        done = sum(1 for e in state.plan if state.status(e.run) in ("done", "skipped"))
        head = "run %d (%d of %d finished): %s" % (entry.run, done, len(state.plan), controls_text(entry))
        before = state.status(entry.run)
        latest = state.latest(entry.run) or {}
        if before == "faulted":
            head += "\n  it faulted last time (%s): fix the cause, then run it again or skip it" % latest.get("fault")
        elif before == "interrupted":
            head += "\n  it was interrupted last time: it runs again from the start"
        elif before == "failed":
            failed = state.runs[entry.run]["attempts"][-1]
            head += "\n  the drive could not be enabled for it last time (%s): fix that, then run it" % failed.get("why")
        again = "r: run %d again, " % state.last_run if state.last_run is not None else ""
        return ("%s\n  put the robot at rest on the start mark; Enter: run, s: skip, %sq: stop the campaign > "
                % (head, again))
