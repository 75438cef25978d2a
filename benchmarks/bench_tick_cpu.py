"""CPU time per control tick of the lock-step HIL, robust to a loaded machine.

On a shared machine wall-clock benches move by 30 % from one minute to the next; the
CPU time of this process moves much less, and the minimum over several runs of each
block of 100 ticks removes most of what other processes still cost (cache, frequency).

    # one tree: R runs of the default 6 s scenario in this process, the first warms numba
    .venv/bin/python benchmarks/bench_tick_cpu.py --runs 4
    # interleaved A/B of trees (or of environments) in fresh processes, N rounds
    .venv/bin/python benchmarks/bench_tick_cpu.py --rounds 5 --runs 3 \\
        base:/tmp/base:ROBBIT_ACCEL_DIR=/tmp/base-accel new:$PWD:ROBBIT_ACCEL=0

A variant is ``name:directory:ENV=value,ENV=value`` (the directory goes on PYTHONPATH
and is the working directory). Prints us/tick of CPU time and the factor of virtual
over CPU time (1 ms of virtual time per tick); the load average is printed with them.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time


def measure(runs: int, clock: str = "cpu") -> str:
    """``runs`` default runs in this process; the per-block minimum over all but the first."""
    from hil.lockstep import LockstepRig, run_lockstep
    from hil.scenario import Scenario
    from sim_plant import accel

    clk = time.process_time if clock == "cpu" else time.perf_counter
    stamps: list[list[float]] = []
    orig = LockstepRig._start_controller

    def start(self: LockstepRig) -> None:
        orig(self)
        flush = self.log_writer.flush
        st: list[float] = []
        stamps.append(st)

        def stamped() -> None:  # the tick loop flushes every 100 ticks
            st.append(clk())
            flush()

        self.log_writer.flush = stamped  # type: ignore[method-assign]

    LockstepRig._start_controller = start  # type: ignore[method-assign]
    for _ in range(runs):
        with tempfile.TemporaryDirectory() as tmp:
            run_lockstep(Scenario(), folder=tmp, plots=False, progress=False, log_writer="inline")
    blocks = [[b - a for a, b in zip(st, st[1:])] for st in stamps[1:]]
    best = [min(col) for col in zip(*blocks)]
    ticks = 100 * len(best)
    tot = sum(best)
    med_run = sorted(sum(b) for b in blocks)[len(blocks) // 2]
    loaded = "/".join(sorted(set(accel.loaded().values())))
    return ("best %.2f us/tick = %.2fx   median-run %.2fx   (%s, %d runs)"
            % (tot / ticks * 1e6, ticks * 1e-3 / tot, ticks * 1e-3 / med_run, loaded, runs - 1))


def interleave(rounds: int, runs: int, specs: list[str]) -> None:
    """Fresh processes per variant and round, interleaved; the best per variant."""
    variants = []
    for spec in specs:
        name, d, envs = (spec.split(":", 2) + [""])[:3]
        env = dict(os.environ, PYTHONPATH=d, PYTHONHASHSEED="0")
        for kv in filter(None, envs.split(",")):
            k, _, v = kv.partition("=")
            env[k] = v
        variants.append((name, d, env))
    res: dict[str, list[float]] = {n: [] for n, _, _ in variants}
    for _ in range(rounds):
        for name, d, env in variants:
            out = subprocess.run([sys.executable, os.path.abspath(__file__), "--runs", str(runs)], env=env, cwd=d,
                                 capture_output=True, text=True)
            m = re.search(r"best ([0-9.]+) us/tick", out.stdout)
            if not m:
                sys.exit("%s failed:\n%s%s" % (name, out.stdout, out.stderr[-3000:]))
            res[name].append(float(m.group(1)))
    print("load %.2f %.2f %.2f" % os.getloadavg())
    b0 = None
    for name, _, _ in variants:
        v = res[name]
        b = min(v)
        b0 = b0 or b
        print("%-24s best %6.2f us/tick = %5.2fx  (x%.3f vs first)   rounds: %s"
              % (name, b, 1e3 / b, b0 / b, " ".join("%.1f" % x for x in v)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=4, help="runs per process (the first warms numba)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--clock", choices=("cpu", "wall"), default="cpu")
    ap.add_argument("variants", nargs="*", help="name:dir:ENV=v,... (none: measure this process)")
    a = ap.parse_args()
    if a.variants:
        interleave(a.rounds, a.runs, a.variants)
    else:
        sys.path.insert(0, os.getcwd())
        print(measure(a.runs, a.clock))


if __name__ == "__main__":
    main()
