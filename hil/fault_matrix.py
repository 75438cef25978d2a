"""The fault matrix: every injectable fault, one lock-step run each, judged against
what the fault's definition expects (hil/faults.py), with the recording checked."""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import can

from atomic_io import atomic_write
from firmware.ticks import TICKS_PERIOD, ticks_diff
from hil.faults import FAULTS, Fault, make_fault
from hil.lockstep import run_lockstep
from host.recording import write_json_atomic
from hil.scenario import Scenario

COLUMNS = ("fault", "expect", "detected", "detection_ms", "safe_ms", "bound_ms", "recovered", "recording", "verdict")


def check_recording(folder: str) -> tuple[bool, str]:
    """Every table of the run folder parses; returns (ok, detail)."""
    try:
        with open(os.path.join(folder, "ticks.csv"), newline="") as f:
            ticks = list(csv.DictReader(f))
        with open(os.path.join(folder, "plant.csv"), newline="") as f:
            plant = list(csv.DictReader(f))
        with open(os.path.join(folder, "events.jsonl")) as f:
            events = [json.loads(line) for line in f if line.strip()]
        frames = sum(1 for _ in can.LogReader(os.path.join(folder, "can.log")))
        with open(os.path.join(folder, "summary.json")) as f:
            json.load(f)
    except Exception as e:  # any unreadable file fails the check, with its reason
        return False, "%s: %s" % (type(e).__name__, e)
    ok = len(ticks) > 0 and len(plant) > 0 and frames > 0 and any(e["kind"] == "start" for e in events)
    return ok, "%d ticks, %d plant rows, %d CAN frames, %d events" % (len(ticks), len(plant), frames, len(events))


def host_watchdog_release(folder: str) -> dict[str, Any] | None:
    """The brake board's own release after the host fell silent, from the recording:
    the host's last byte before the cut (brake_link.log, tx), the first plant record
    after it with the block out of the gap (plant.csv). A dict of times in ms from the
    host's last byte (``release_ms`` None if the block never left), or None if no cut
    is recorded (events.jsonl, ``host_cut``)."""
    with open(os.path.join(folder, "events.jsonl")) as f:
        events = [json.loads(line) for line in f if line.strip()]
    cut = next((e for e in events if e["kind"] == "host_cut"), None)
    if cut is None:
        return None
    t0_ticks = int(round(next(e for e in events if e["kind"] == "start")["t0_s"] * 1e6)) & (TICKS_PERIOD - 1)
    last_s = None
    with open(os.path.join(folder, "brake_link.log")) as f:
        for line in f:
            ticks, direction, _ = line.split()
            t_s = ticks_diff(int(ticks), t0_ticks) * 1e-6
            if direction == "tx" and t_s < cut["t_s"] - 1e-9:  # the cut precedes that tick's writes
                last_s = t_s
    if last_s is None:  # the cut needs a host that sent before it
        raise ValueError("%s: the brake link log has no host byte before the cut at %s s" % (folder, cut["t_s"]))
    out_s = None
    with open(os.path.join(folder, "plant.csv"), newline="") as f:
        for r in csv.DictReader(f):
            if float(r["t_s"]) > cut["t_s"] and r["block_inserted"] == "0":
                out_s = float(r["t_s"])
                break
    return {"cut_ms": round((cut["t_s"] - last_s) * 1e3, 1),
            "release_ms": None if out_s is None else round((out_s - last_s) * 1e3, 1),
            "host_timeout_ms": cut["host_timeout_ms"], "release_bound_ms": cut["release_bound_ms"]}


def judge_release(rel: Mapping[str, Any] | None) -> str:
    """'pass' when the board released on its own: not before its watchdog's timeout
    (earlier, something still reached it) and within the bound."""
    if rel is None:
        return "the host was never cut off (the brake never engaged after the injection)"
    if rel["release_ms"] is None:
        return "the board never released the block on its own"
    if not rel["host_timeout_ms"] <= rel["release_ms"] <= rel["release_bound_ms"]:
        return "the board released %s ms after the host's last byte, expected %s..%s ms" % (
            rel["release_ms"], rel["host_timeout_ms"], rel["release_bound_ms"])
    return "pass"


def judge(row: Mapping[str, Any], fault: Fault, hops: int, baseline_hops: int) -> str:
    """The verdict for one row: 'pass' or the reason it fails."""
    if not row["recording"]:
        return "recording unreadable"
    if fault.expect == "startup":
        if not row.get("startup_error") or row.get("torque_applied"):
            return "start-up fault not reported, or torque applied"
        return "pass" if row["recovered"] == fault.transient else "recovery %s" % row["recovered"]
    if fault.expect == "tolerated":
        if row["detected"] is not None:
            return "faulted (%s) where it should be tolerated" % row["detected"]
        return "pass" if hops >= baseline_hops - 1 else "gait lost: %d hops against %d" % (hops, baseline_hops)
    if row["detected"] not in fault.detect_names:
        return "detected %r, expected one of %s" % (row["detected"], ", ".join(fault.detect_names))
    if row["safe_ms"] is None or row["safe_ms"] > row["bound_ms"]:
        return "safe state after %s ms, bound %s ms" % (row["safe_ms"], row["bound_ms"])
    if fault.transient and not row["recovered"]:
        return "did not resume after the reset"
    if fault.board_releases:
        return judge_release(row.get("board_release"))
    return "pass"


def run_matrix(out_root: str, names: Iterable[str] | None = None, duration_s: float = 3.5, seed: int = 0,
               progress: Callable[[dict[str, Any]], object] | None = None,
               brake_board: str = "python") -> list[dict[str, Any]]:
    """Run the matrix; returns the rows (dicts with COLUMNS and more). ``brake_board``:
    the Python twin or the sketch's AVR image (hil.scenario.BRAKE_BOARDS)."""
    names = sorted(FAULTS) if names is None else list(names)
    _, base = run_lockstep(Scenario(duration_s=duration_s, seed=seed, brake_board=brake_board), out_root=out_root,
                           progress=False,
                           plots=False)
    rows: list[dict[str, Any]] = []
    for name in names:
        fault = make_fault(name)
        folder, summary = run_lockstep(Scenario(duration_s=duration_s, seed=seed, faults=(name,),
                                                brake_board=brake_board),
                                       out_root=out_root, progress=False, plots=False)
        report = dict(summary["fault_injection"][0])
        ok, detail = check_recording(folder)
        row: dict[str, Any] = {"fault": name, "expect": fault.expect, "detected": report.get("detected"),
               "detection_ms": report.get("detection_ms"), "safe_ms": report.get("safe_ms"),
               "bound_ms": report.get("bound_ms"), "recovered": bool(report.get("recovered")),
               "recording": ok, "recording_detail": detail, "folder": folder, "hops": summary["hops"],
               "doc": fault.doc}
        if fault.expect == "startup":
            row.update(startup_error=report.get("startup_error"), torque_applied=report.get("torque_applied"),
                       detected="start-up refused", bound_ms=None)
        elif fault.expect == "tolerated":
            row["bound_ms"] = None
        if fault.board_releases:
            row["board_release"] = host_watchdog_release(folder)
        row["verdict"] = judge(row, fault, summary["hops"], base["hops"])
        rows.append(row)
        if progress:
            progress(row)
    return rows


def _cell(v: object) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return str(v)


def markdown_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The matrix as a Markdown table, with a line per board release after it."""
    lines = ["| fault | what is injected | expected | detected as | detection [ms] | safe state [ms] "
             "| bound [ms] | resumed after reset | recording | verdict |",
             "| --- | --- | --- | --- | ---: | ---: | ---: | --- | --- | --- |"]
    for r in rows:
        rec = _cell(r["recovered"]) if r["expect"] != "tolerated" else "n/a (no fault)"
        lines.append("| %s | %s | %s | %s | %s | %s | %s | %s | %s | %s |" % (
            r["fault"], r["doc"], r["expect"], _cell(r["detected"]), _cell(r["detection_ms"]),
            _cell(r["safe_ms"]), _cell(r["bound_ms"]), rec, "readable" if r["recording"] else "BROKEN",
            r["verdict"]))
    for r in rows:
        rel = r.get("board_release")
        if rel and rel["release_ms"] is not None:
            lines.append("\n%s: the board's own watchdog released the block %s ms after the host's last byte "
                         "(its timeout %s ms, bound %s ms; the cut came %s ms after that byte)\n"
                         % (r["fault"], rel["release_ms"], rel["host_timeout_ms"], rel["release_bound_ms"],
                            rel["cut_ms"]))
    return "\n".join(lines) + "\n"


def write_matrix(rows: Sequence[Mapping[str, Any]], path_md: str, path_json: str) -> None:
    """The matrix as Markdown (``path_md``) and JSON (``path_json``, without the run folders)."""
    with atomic_write(path_md, "w") as f:
        f.write("# Fault matrix\n\nWritten by `tests/test_fault_matrix.py` (lock-step HIL, 3.5 s from rest, "
                "fault at 1.5 s; times from the injection).\n\n")
        f.write(markdown_table(rows))
    # run folders are temporary: keep the file the same from run to run
    write_json_atomic(path_json, [{k: v for k, v in r.items() if k != "folder"} for r in rows])
