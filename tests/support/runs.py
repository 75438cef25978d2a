"""Runs as the tests make and read them: a lab file for ``robbit run`` on emulated
devices, what a run folder holds, real-time runs tried once more when only the host's
timing spoiled them, ``robbit`` in this process, and ``robbit rig`` as a process."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import pathlib
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from typing import NamedTuple

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# faults that only say the host missed its deadlines (this 2-core machine is shared, no
# real-time kernel): a run that ends in one of these is tried once more; any other
# fault fails the test at once
TIMING_FAULTS = ("control loop overrun", "stale measurement")
ATTEMPTS = 2


# -- a lab file, a run folder -----------------------------------------------------------------

def lab_config(where: str | os.PathLike, channel: str, brake_port: str, **sections: dict) -> str:
    """Path of ``where``/lab.toml written for ``robbit run``: the drive on the virtual CAN
    ``channel``, the brake on ``brake_port``, 0.5 s runs recorded under ``where``/runs, no
    status line; ``sections`` (section -> {field: value}) update or add to that."""
    from hil.realtime import write_lab_toml

    path = os.path.join(where, "lab.toml")
    data = {"can": {"interface": "virtual", "channel": channel, "bitrate": 1000000, "node_id": 1},
            "brake": {"port": brake_port, "baudrate": 115200, "ready_timeout_s": 0.5},
            "run": {"duration_s": 0.5, "record": os.path.join(where, "runs"), "display_hz": 0.0}}
    for k, v in sections.items():
        data.setdefault(k, {}).update(v)
    write_lab_toml(path, data)
    return path


def read_json(path: str | os.PathLike):
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def read_csv(path: str | os.PathLike) -> list[dict[str, str]]:
    """The rows of a CSV file with a header, as {column: text}."""
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def read_events(folder: str | os.PathLike) -> list[dict]:
    """The events of ``folder``/events.jsonl, in order."""
    with open(os.path.join(folder, "events.jsonl"), encoding="utf-8") as f:
        return [json.loads(line) for line in f]


@dataclasses.dataclass(frozen=True)
class RunFolder:
    """The folder a test gives ``robbit run --folder``: ``str(run_folder)`` is the argument."""

    path: pathlib.Path

    def __str__(self) -> str:
        return str(self.path)

    def events(self) -> list[dict]:
        return read_events(self.path)

    def lines(self, name: str) -> list[str]:
        """The lines of one of its files, without their ends."""
        with open(self.path / name, encoding="utf-8") as f:
            return f.read().splitlines()


# -- real-time runs on a shared host ----------------------------------------------------------

class Recording(NamedTuple):
    """A finished run: its folder, its summary and its timing.json."""

    folder: str
    summary: dict
    timing: dict


def host_timing(faults: list[dict], timing_faults: tuple[str, ...] = TIMING_FAULTS) -> bool:
    """True when ``faults`` (a summary's) are there and all say only that the host missed
    deadlines: ``timing_faults``, or the drive's silence as the controller heard it (the
    emulated drive is a process on this shared host too; seen once, 67.6 ms without a
    frame from it in a CI run)."""
    return bool(faults) and all(f["fault"] in timing_faults
                                or (f["fault"] == "drive fault" and "DRIVE_SILENT" in f.get("drive", ""))
                                for f in faults)


def retried_run(run: Callable[[int], tuple[str, dict]], timing_faults: tuple[str, ...] = TIMING_FAULTS) -> Recording:
    """``run(attempt)`` -> (folder, summary), once more while a run ends in nothing but
    host-timing faults (host_timing); the last run's Recording."""
    for attempt in range(ATTEMPTS):
        folder, summary = run(attempt)
        if not host_timing(summary["faults"], timing_faults):
            break
    return Recording(folder, summary, read_json(os.path.join(folder, "timing.json")))


# -- robbit in this process, robbit rig as a process ------------------------------------------

def run_cli(argv: list[str], capsys) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of ``robbit`` in this process; argparse's own
    refusals (SystemExit) count as exit statuses."""
    from robbit.cli import main

    try:
        rc = main(argv)
    except SystemExit as e:
        rc = e.code
    out, err = capsys.readouterr()
    return rc, out, err


def start_rig(where: pathlib.Path, *extra: str) -> tuple[subprocess.Popen, pathlib.Path]:
    """``robbit rig`` started with ``extra`` options, recording under ``where``/runs,
    its log in ``where``/rig.log; (the process, the lab file it wrote) once it says it is
    ready (at most 120 s)."""
    cfg = where / "rig.toml"
    log = open(where / "rig.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "robbit", "rig", "--write-config", str(cfg), "--record",
                             str(where / "runs"), "--status-every-s", "0.5"] + list(extra),
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=log, text=True)
    deadline = time.monotonic() + 120
    while not cfg.exists() or "rig ready" not in (where / "rig.log").read_text():
        assert proc.poll() is None, (where / "rig.log").read_text()
        assert time.monotonic() < deadline, "rig did not start"
        time.sleep(0.2)
    return proc, cfg


def stop_rig(proc: subprocess.Popen, where: pathlib.Path) -> tuple[str, str]:
    """Ctrl-C to the rig; (what it printed, its log)."""
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=30)
    return out, (where / "rig.log").read_text()


def run_against_rig(proc: subprocess.Popen, cfg: pathlib.Path, where: pathlib.Path,
                    **relaxed: dict) -> tuple[subprocess.CompletedProcess, str, str]:
    """``robbit run --yes --no-display`` as a process (at most 180 s) on the rig's lab
    file ``cfg`` with ``relaxed`` (section -> {field: value}) written over it, as
    ``where``/relaxed.toml: a loaded shared machine must not fault the controller on its
    timing checks first. The rig is stopped after it, whatever happened; (the run, what
    the rig printed, the rig's log)."""
    import tomllib

    from hil.wall_devices import toml_text

    sections = tomllib.loads(cfg.read_text())
    for name, fields in relaxed.items():
        sections[name].update(fields)
    relaxed_cfg = where / "relaxed.toml"
    relaxed_cfg.write_text(toml_text(sections))
    try:
        r = subprocess.run([sys.executable, "-m", "robbit", "run", "--config", str(relaxed_cfg), "--yes",
                            "--no-display"], cwd=ROOT, capture_output=True, text=True, timeout=180)
    finally:
        out, log = stop_rig(proc, where)
    return r, out, log
