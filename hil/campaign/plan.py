"""A campaign's plan: the controls to run, every (motor torque, impulse limit) pair in
an order shuffled from a seed, kept in DIR/plan.json.

A control axis is given as a list (``0.1,0.2,0.3``) or as ``START:STOP:COUNT`` (COUNT
values evenly from START to STOP, both included). The plan never changes once written:
``robbit campaign resume`` reads it back.
"""

from __future__ import annotations

import math
import os
import random
from dataclasses import asdict, dataclass
from typing import Any

from atomic_io import write_json_atomic

PLAN_FILE = "plan.json"
MAX_RUNS = 400  # a week of 6 s runs with the robot carried back each time is far fewer


class PlanError(ValueError):
    """An axis or a plan file that cannot be used; the text names the option and the fix."""


@dataclass(frozen=True)
class PlanEntry:
    """One run of the plan: its number ``run`` (1.., the run order) and its controls."""

    run: int
    motor_torque_Nm: float
    impulse_limit_Nms: float

    @property
    def name(self) -> str:
        """The run's folder name under DIR/runs/: number and controls."""
        return "%03d_T%.3fNm_D%.4fNms" % (self.run, self.motor_torque_Nm, self.impulse_limit_Nms)


def parse_axis(text: str, option: str, unit: str, lo: float, hi: float) -> list[float]:
    """The values of ``option`` (``a,b,c`` or ``START:STOP:COUNT``) in [``lo``, ``hi``]
    [``unit``], without repeats, in the given order; PlanError naming what is wrong."""
    text = text.strip()
    try:
        if ":" in text:
            values = _span(text)
        else:
            values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise PlanError("%s %s: give numbers in %s as a list (0.1,0.2,0.3) or START:STOP:COUNT (0.1:0.3:3)"
                        % (option, text, unit)) from None
    if not values:
        raise PlanError("%s is empty: give at least one value in %s" % (option, unit))
    for v in values:
        if not (math.isfinite(v) and lo <= v <= hi):
            raise PlanError("%s %s: %g %s is outside [%g, %g] %s" % (option, text, v, unit, lo, hi, unit))
    unique = list(dict.fromkeys(round(v, 9) for v in values))
    return unique


def _span(text: str) -> list[float]:
    """START:STOP:COUNT as COUNT values from START to STOP; ValueError when malformed."""
    parts = text.split(":")
    if len(parts) != 3:
        raise ValueError(text)
    start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
    if not 1 <= count <= MAX_RUNS:
        raise ValueError(text)
    if count == 1:
        return [start]
    return [start + (stop - start) * k / (count - 1) for k in range(count)]


def make_plan(torques_Nm: list[float], limits_Nms: list[float], seed: int) -> list[PlanEntry]:
    """Every (torque [Nm], impulse limit [Nms]) pair, shuffled by ``random.Random(seed)``
    (the same seed, the same order), numbered 1.. in run order."""
    pairs = [(t, d) for t in torques_Nm for d in limits_Nms]
    if len(pairs) > MAX_RUNS:
        raise PlanError("%d runs planned; at most %d: give fewer values" % (len(pairs), MAX_RUNS))
    random.Random(seed).shuffle(pairs)
    return [PlanEntry(k + 1, t, d) for k, (t, d) in enumerate(pairs)]


def write_plan(folder: str, plan: list[PlanEntry], meta: dict[str, Any]) -> str:
    """DIR/plan.json: ``meta`` (seed, duration_s, config, axes) and the runs; its path."""
    path = os.path.join(folder, PLAN_FILE)
    write_json_atomic(path, dict(meta, runs=[asdict(e) for e in plan]))
    return path


def read_plan(folder: str) -> tuple[list[PlanEntry], dict[str, Any]]:
    """(the runs, the rest of plan.json) of the campaign ``folder``; PlanError when
    there is none or it cannot be read."""
    import json

    path = os.path.join(folder, PLAN_FILE)
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
        runs = [PlanEntry(int(r["run"]), float(r["motor_torque_Nm"]), float(r["impulse_limit_Nms"]))
                for r in data.pop("runs")]
    except FileNotFoundError:
        raise PlanError("%s has no %s: not a campaign folder; start one with robbit campaign run --out %s"
                        % (folder, PLAN_FILE, folder)) from None
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise PlanError("%s cannot be read (%s: %s); it is written once by robbit campaign run"
                        % (path, type(e).__name__, e)) from None
    return runs, data
