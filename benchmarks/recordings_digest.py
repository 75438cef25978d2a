"""Digests of the lock-step recordings, to show that a change kept them byte for byte.

Runs each case below through ``robbit hil --no-plots`` (lock-step: virtual time, so the
same code gives the same bytes) into a scratch folder and prints one line per recorded
file: ``case file sha256``. timing.json (wall time) and the plots are left out, and so
are the emulated Cortex-M's measured tick costs in summary.json (``board_tick_*``, the
``mcu`` cases): the guest reads its clock to 1 us = 1000 instructions and where a tick
starts within one depends on how long it idled for the host, so a p99 moves by a few
thousand instructions from run to run (tests/test_mcu_runtime.py bounds that).

    .venv/bin/python benchmarks/recordings_digest.py > before.txt
    ... change ...
    .venv/bin/python benchmarks/recordings_digest.py > after.txt && diff before.txt after.txt

``--quick`` runs the default case, a seed and the ellipse foot only.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SKIP = {"timing.json"}
QUICK = {
    "default": [],
    "seed3": ["--seed", "3"],
    "ellipse": ["--shape", "ellipse:0.12,0.1"],
}


def fault_names() -> list[str]:
    out = subprocess.run([sys.executable, "-m", "robbit.cli", "hil", "--list-faults"], cwd=REPO,
                         capture_output=True, text=True, check=True).stdout
    # a description too long for the line goes on under the name column, indented
    return [line.split()[0] for line in out.splitlines() if line.strip() and not line[0].isspace()]


def cases(quick: bool) -> dict[str, list[str]]:
    out = dict(QUICK)
    if quick:
        return out
    out.update({
        "speed_hold": ["--speed-hold"],
        "avr": ["--brake-board", "avr"],
        "board": ["--runtime", "board"],
        "micropython": ["--runtime", "micropython"],
        "mcu": ["--runtime", "mcu"],  # the emulated Cortex-M: the board's files but for the label
        "mcu_fault_drive_emcy": ["--runtime", "mcu", "--fault", "drive_emcy"],
    })
    for name in fault_names():
        out["fault_" + name] = ["--fault", name]
        out["board_fault_" + name] = ["--runtime", "board", "--fault", name]
    return out


def _stable_bytes(path: Path) -> bytes:
    """The file's bytes; for a summary.json with measured board tick costs, its JSON
    without them (a summary without them keeps its own bytes, so digests stay comparable)."""
    data = path.read_bytes()
    if path.name != "summary.json" or b'"board_tick_' not in data:
        return data
    summary = {k: v for k, v in json.loads(data).items() if not k.startswith("board_tick_")}
    return json.dumps(summary, sort_keys=True).encode()


def digest_case(name: str, argv: list[str]) -> list[str]:
    with tempfile.TemporaryDirectory(prefix="robbit-digest-") as tmp:
        proc = subprocess.run([sys.executable, "-m", "robbit.cli", "hil", "--no-plots", "--out", tmp, *argv],
                              cwd=REPO, capture_output=True, text=True)
        lines = ["%s rc %d" % (name, proc.returncode)]
        for path in sorted(Path(tmp).rglob("*")):
            if path.is_file() and path.name not in SKIP and path.suffix != ".png":
                rel = path.relative_to(tmp).parts[1:]  # the run folder's name carries a time stamp
                lines.append("%s %s %s" % (name, "/".join(rel), hashlib.sha256(_stable_bytes(path)).hexdigest()))
        return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="three cases only")
    ap.add_argument("--jobs", type=int, default=2, help="cases run at once (2)")
    ap.add_argument("--only", default="", help="comma-separated case names")
    args = ap.parse_args()
    todo = cases(args.quick)
    if args.only:
        todo = {k: v for k, v in todo.items() if k in args.only.split(",")}
    with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        results = dict(zip(todo, pool.map(lambda kv: digest_case(*kv), todo.items())))
    for name in todo:
        print("\n".join(results[name]))
        sys.stderr.write("digest: %s done\n" % name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
