"""The board's whole firmware on an emulated Cortex-M: its control tick in instructions,
the heap, and the projection to a pyboard (issue 27).

    .venv/bin/python benchmarks/bench_board_mcu.py [--duration S] [--machine M ...]

The board firmware (firmware/board/main.py through firmware.board.relay.BoardSession)
runs inside MicroPython 1.29 on QEMU's mps2-an385 (Cortex-M3) and mps2-an500
(Cortex-M7) under ``-icount shift=0`` (host/mcu_runtime.py), in lock-step with the
plant of the default scenario, its frames and bytes relayed as for the WebAssembly
runtime (host/board_relay.MicroPythonBoard). Per control tick:

- the tick's cost: ``time.ticks_us()`` read inside the firmware's relay seam around the
  run's advance to its next wait (the control tick and what the board does in it; the
  relay's parsing and formatting excluded), 1 us = 1000 instructions;
- the relay's cost apart: the guest's time for the whole call minus the tick's;
- heap: ``gc.mem_free()`` at boot (nothing loaded), and from a second run that
  collects before every step (host/board_relay ``trace_heap``): the live heap once
  started (firmware imported from its .mpy files, its objects, the relay's buffers)
  and its peak (live + what one step allocated).

The projection to the pyboard v1.1 (STM32F405, Cortex-M4 at 168 MHz) multiplies the
instructions by ``CYCLES_PER_INSTRUCTION``. The WebAssembly port's figure (the same
tick timed in the interpreter under Node on a PC) is printed beside it. Writes
results/board_mcu.json beside this file.
"""

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from host.mcu_budget import (CYCLES_PER_INSTRUCTION, CYCLES_PER_INSTRUCTION_RANGE,  # noqa: E402
                              HEAP_BUDGET, PYBOARD_HZ, TICK_BUDGET)

# Cycles per instruction: host/mcu_budget.py (the upper end of 1.1-1.5, shared/mcu/README.md:
# MicroPython's interpreter on a Cortex-M4 from flash behind the ART accelerator); a
# budget is checked against the slow case.
TICK_PERIOD_MS = 1.0
PYBOARD_HEAP_BYTES = 100 * 1024  # MicroPython's heap on a PYBv1.1 (of its 192 KB RAM)
# The WebAssembly port under Node (benchmarks/bench_board_micropython.py --duration 3
# --repeat 3, issue 27): median, p99, max of the same tick, in us of the host PC.
WASM_TICK_US = {"median": 774, "p99": 1685, "max": 2160}


class _Recorded:
    """The session's board steps: per call, the guest's time for the call and the
    step's own cost (the reply's 4th field) and its number of control ticks."""

    def __init__(self, session):
        self.session = session
        self.steps = []  # (call_us, step_cost_us, n_ticks, alive)
        request = session.request

        def recorded(line):
            reply = request(line)
            if line.startswith("I ") and "_step " in line.split(" ", 2)[1] + " ":
                v = reply[2:].split()
                nf = int(v[5])
                k = 6 + 10 * nf
                nb = int(v[k])
                nt = int(v[k + 1 + nb])
                self.steps.append((session.request_cost_us[-1], int(v[3]), nt, v[0] == "1"))
            return reply

        session.request = recorded


def run_on_mcu(machine, duration_s, folder, trace_heap=False):
    """One lock-step run of the default scenario with the board firmware on ``machine``;
    returns (harness, recorded steps, heap free at boot)."""
    from hil.board_run import BoardHarness
    from hil.lockstep import LockstepRig, record_run
    from hil.scenario import Scenario
    from host.mcu_runtime import McuSession

    sc = Scenario(duration_s=duration_s).validate()
    wiring = dataclasses.replace(sc, runtime="cpython").validate()  # the rig's own clients stay idle
    session = McuSession(machine, timeout_s=60.0)
    rec = _Recorded(session)
    os.makedirs(folder, exist_ok=True)
    with session:
        rig = LockstepRig(wiring, folder, log_writer="auto")
        rig.sc = sc
        harness = BoardHarness(rig, session, trace_heap=trace_heap)
        record_run(rig, harness.run, folder, session, False, False)
    return harness, rec.steps, session.heap_free_at_boot


def pct(values, q):
    v = sorted(values)
    return v[min(len(v) - 1, (len(v) * q) // 100)]


def measure(machine, duration_s, tmp):
    """The figures of one machine (dict)."""
    t0 = time.perf_counter()
    harness, steps, free_at_boot = run_on_mcu(machine, duration_s, os.path.join(tmp, machine))
    wall = time.perf_counter() - t0
    ticks = [cost for (call, cost, nt, alive) in steps if nt and alive]
    relay = [call - cost for (call, cost, nt, alive) in steps if nt and alive]
    heap_harness, _, _ = run_on_mcu(machine, min(duration_s, 1.0), os.path.join(tmp, machine + "-heap"),
                                    trace_heap=True)
    heap = heap_harness.heap[-1]
    p99 = pct(ticks, 99) * 1000
    return {
        "machine": machine, "duration_s": duration_s, "control_ticks": len(ticks), "wall_s": round(wall, 2),
        "board_tick_instructions_p50": pct(ticks, 50) * 1000,
        "board_tick_instructions_p99": p99,
        "board_tick_instructions_max": max(ticks) * 1000,
        "board_relay_instructions_p50": pct(relay, 50) * 1000,
        "board_relay_instructions_p99": pct(relay, 99) * 1000,
        "board_cycles_per_instruction": CYCLES_PER_INSTRUCTION,
        "board_tick_projected_p99_ms": round(p99 * CYCLES_PER_INSTRUCTION / PYBOARD_HZ * 1e3, 3),
        "board_tick_projected_p99_ms_range": [round(p99 * c / PYBOARD_HZ * 1e3, 3)
                                              for c in CYCLES_PER_INSTRUCTION_RANGE],
        "board_heap_free_at_boot_bytes": free_at_boot,
        "board_heap_after_start_bytes": heap["live_max_bytes"],
        "board_heap_peak_bytes": heap["peak_bytes"],
        "board_heap_total_bytes": heap["heap_bytes"],
        "allocating_ticks": sum(1 for a in harness.alloc_bytes if a),
    }


def verdict(r):
    """Does the tick fit the pyboard (p99 within the budget), does the heap?"""
    tick_ok = r["board_tick_projected_p99_ms"] <= TICK_BUDGET * TICK_PERIOD_MS
    heap_ok = r["board_heap_after_start_bytes"] <= HEAP_BUDGET * PYBOARD_HEAP_BYTES
    # the clock a Cortex-M4 would need for the tick at p99 within the budget
    need_hz = r["board_tick_instructions_p99"] * CYCLES_PER_INSTRUCTION / (TICK_BUDGET * TICK_PERIOD_MS * 1e-3)
    return {"tick_fits_pyboard": tick_ok, "heap_fits_pyboard": heap_ok, "clock_needed_mhz": round(need_hz / 1e6)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=2.0, metavar="S", help="hopping time per run [s] (2)")
    ap.add_argument("--machine", action="append", choices=("mps2-an385", "mps2-an500"),
                    help="QEMU machine (repeatable; default both)")
    args = ap.parse_args(argv)
    machines = args.machine or ["mps2-an385", "mps2-an500"]
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for m in machines:
            r = measure(m, args.duration, tmp)
            r.update(verdict(r))
            results[m] = r
    out = {"machines": results, "wasm_tick_us": WASM_TICK_US, "pyboard_hz": PYBOARD_HZ,
           "cycles_per_instruction": CYCLES_PER_INSTRUCTION,
           "cycles_per_instruction_range": CYCLES_PER_INSTRUCTION_RANGE,
           "pyboard_heap_bytes": PYBOARD_HEAP_BYTES,
           "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "board_mcu.json"), "w") as f:
        json.dump(out, f, indent=2, sort_keys=True)
    print("board firmware on an emulated Cortex-M, %.1f s of the default scenario (-icount shift=0)" % args.duration)
    for m, r in results.items():
        print("  %s: %d control ticks, instructions per tick p50 %d  p99 %d  max %d (relay apart: p50 %d, p99 %d)"
              % (m, r["control_ticks"], r["board_tick_instructions_p50"], r["board_tick_instructions_p99"],
                 r["board_tick_instructions_max"], r["board_relay_instructions_p50"],
                 r["board_relay_instructions_p99"]))
        lo, hi = r["board_tick_projected_p99_ms_range"]
        print("    pyboard v1.1 (168 MHz, %.1f cycles/instruction): p99 %.2f ms per 1 ms tick (%.2f-%.2f ms at "
              "%.1f-%.1f); fits the 50 %% budget: %s; a Cortex-M4 would need %d MHz"
              % (CYCLES_PER_INSTRUCTION, r["board_tick_projected_p99_ms"], lo, hi, CYCLES_PER_INSTRUCTION_RANGE[0],
                 CYCLES_PER_INSTRUCTION_RANGE[1], "yes" if r["tick_fits_pyboard"] else "NO", r["clock_needed_mhz"]))
        print("    heap [bytes]: free at boot %d, in use after start-up %d, peak %d (of %d); within 60 %% of a "
              "pyboard's ~100 KB heap: %s" % (r["board_heap_free_at_boot_bytes"], r["board_heap_after_start_bytes"],
                                               r["board_heap_peak_bytes"], r["board_heap_total_bytes"],
                                               "yes" if r["heap_fits_pyboard"] else "NO"))
    print("  WebAssembly port under Node on the PC, same tick [us]: median %(median)d  p99 %(p99)d  max %(max)d"
          % WASM_TICK_US)
    return 0


if __name__ == "__main__":
    sys.exit(main())
