"""The board's whole firmware inside MicroPython in the lock-step loop: speed, per-tick
cost, heap, allocations and the deployed size (issue 14).

    .venv/bin/python benchmarks/bench_board_micropython.py [--duration S] [--repeat N]

Measured in one run, interleaved rounds:
- lock-step factor (virtual s / wall s of the hopping phase) of the default scenario
  with the board firmware inside MicroPython, against the same board firmware on CPython
  and the lab-PC runtime on CPython (the baselines of the same run);
- per-tick cost inside MicroPython: the time one control tick's step takes in the
  interpreter, timed there with ``performance.now()`` (``time.ticks_us`` has 1 ms
  resolution in the WebAssembly port); the clock read's own cost is measured too and
  subtracted in the corrected figures;
- heap: a separate traced run collects the garbage before every step and reads
  ``gc.mem_alloc()``: the live heap (interpreter modules, firmware compiled from its
  .py sources, relay buffers) and its peak (live + what one step allocated); and the
  heap the deployed image takes, imported from its .mpy files and started;
- allocations per control tick after start-up (gc.mem_alloc around the firmware's run
  in each step): must be 0;
- deployed size: ``robbit deploy``'s staged .mpy files (mpy-cross 1.29) against a
  pyboard's 1 MB flash, and the peak heap against its 192 KB RAM.
Writes results/board_micropython.json beside this file.
"""

import argparse
import json
import os
import statistics
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

PYBOARD_RAM_BYTES = 192 * 1024  # STM32F405 on a PYBv1.1
PYBOARD_FLASH_BYTES = 1024 * 1024


def lockstep_factor(runtime, duration_s, folder):
    from hil.board_run import run_board_lockstep
    from hil.lockstep import run_lockstep
    from hil.scenario import Scenario

    harness = []
    if runtime == "lab":
        folder, _ = run_lockstep(Scenario(duration_s=duration_s), folder=folder, progress=False, plots=False)
    else:
        folder, _ = run_board_lockstep(Scenario(duration_s=duration_s), runtime, folder=folder,
                                       harness_out=harness)
    with open(os.path.join(folder, "timing.json")) as f:
        timing = json.load(f)
    return timing, (harness[0] if harness else None)


def clock_overhead_us(n=2000):
    """Median cost of one performance.now() read inside MicroPython, in us."""
    from host.micropython_runtime import MicroPythonSession

    with MicroPythonSession() as s:
        out = s.exec(
            "from js import performance as _p\n"
            "def _c():\n    return int(_p.now() * 1000.0)\n"
            "d = []\n"
            "for i in range(%d):\n    a = _c()\n    b = _c()\n    d.append(b - a)\n"
            "d.sort()\nprint(d[len(d) // 2])\n" % n)
    return int(out.strip())


def pct(values, q):
    v = sorted(values)
    return v[min(len(v) - 1, (len(v) * q) // 100)]


HEAP_SCRIPT = """
import gc
gc.collect(); a0 = gc.mem_alloc()
import firmware.board.main as m
gc.collect(); a1 = gc.mem_alloc()
from firmware.board.relay import BoardSession
gc.collect(); a2 = gc.mem_alloc()
bs = BoardSession(None, 0, None)
for i in range(5):
    bs.step([i * 1000, 0, 0, 0, 0])
gc.collect(); a3 = gc.mem_alloc()
print(a1 - a0, a2 - a1, a3 - a2, 1 if m.__file__.endswith('.mpy') else 0)
"""


def deployed_size():
    """The staged image's size, and the heap it takes once imported from its .mpy files
    in MicroPython and started (the relay seam, not deployed, is added from source and
    its import subtracted; its port buffers stay in the run's figure)."""
    import shutil

    from host import deploy as D
    from host import micropython_runtime as mp

    with tempfile.TemporaryDirectory() as d:
        entries = D.stage(d)
        mpy = sum(e.size for e in entries if e.kind == "mpy")
        total = sum(e.size for e in entries)
        py = sum(os.path.getsize(e.origin) for e in entries if e.kind == "mpy")
        shutil.copy(os.path.join(D.FIRMWARE_DIR, "board", "relay.py"), os.path.join(d, "firmware", "board"))
        r = mp.run_script(HEAP_SCRIPT, mounts=((os.path.join(d, "firmware"), "/firmware"),), check=True)
        imp, relay, run, from_mpy = [int(v) for v in r.stdout.split()]
        assert from_mpy == 1, "the image was not imported from its .mpy files"
        return {"mpy_files": sum(1 for e in entries if e.kind == "mpy"), "mpy_bytes": mpy,
                "all_files_bytes": total, "py_source_bytes": py, "mpy_cross": D.mpy_cross_version(),
                "heap_import_bytes": imp, "heap_run_objects_bytes": run, "heap_relay_import_bytes": relay,
                "heap_firmware_bytes": imp + run}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=3.0, metavar="S", help="hopping time per run [s] (3)")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved rounds (3)")
    args = ap.parse_args(argv)
    from host.micropython_version import release_text

    factors = {"micropython": [], "board_cpython": [], "lab_cpython": []}
    cost, alloc = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeat):
            for key, runtime in (("lab_cpython", "lab"), ("board_cpython", "cpython"), ("micropython", "micropython")):
                timing, h = lockstep_factor(runtime, args.duration, os.path.join(tmp, "%s_%d" % (key, r)))
                factors[key].append(timing["realtime_factor"])
                if key == "micropython":
                    cost.extend(h.cost_us)
                    alloc.extend(h.alloc_bytes)
        # heap: one traced run (a collection before every step: slower, not timed)
        from hil.board_run import run_board_lockstep
        from hil.scenario import Scenario

        harness = []
        run_board_lockstep(Scenario(duration_s=min(args.duration, 2.0)), "micropython",
                           folder=os.path.join(tmp, "heap"), harness_out=harness, trace_heap=True)
        heap = harness[0].heap[-1]
    overhead = clock_overhead_us()
    size = deployed_size()
    res = {
        "micropython_release": release_text(),
        "duration_s": args.duration, "repeat": args.repeat,
        "lockstep_factor_median": {k: statistics.median(v) for k, v in factors.items()},
        "lockstep_factor_runs": factors,
        "micropython_vs_board_cpython": statistics.median(factors["micropython"]) / statistics.median(factors["board_cpython"]),
        "micropython_vs_lab_cpython": statistics.median(factors["micropython"]) / statistics.median(factors["lab_cpython"]),
        # paired within each round (the machine's load changes between rounds)
        "micropython_vs_board_cpython_rounds": [m / b for m, b in zip(factors["micropython"], factors["board_cpython"])],
        "tick_cost_us": {"median": pct(cost, 50), "p99": pct(cost, 99), "max": max(cost), "ticks": len(cost),
                         "clock_read_us": overhead,
                         "median_corrected": pct(cost, 50) - overhead, "p99_corrected": pct(cost, 99) - overhead},
        "allocations_per_tick": {"ticks": len(alloc), "ticks_allocating": sum(1 for a in alloc if a),
                                 "max_bytes": max(alloc)},
        "heap_bytes": dict(heap),
        "deployed": size,
        "pyboard": {"ram_bytes": PYBOARD_RAM_BYTES, "flash_bytes": PYBOARD_FLASH_BYTES,
                    "peak_heap_of_ram": heap["peak_bytes"] / PYBOARD_RAM_BYTES,
                    "deployed_heap_of_ram": size["heap_firmware_bytes"] / PYBOARD_RAM_BYTES,
                    "mpy_of_flash": size["mpy_bytes"] / PYBOARD_FLASH_BYTES},
        "load_average": os.getloadavg(),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "board_micropython.json"), "w") as f:
        json.dump(res, f, indent=2, sort_keys=True)
    f = res["lockstep_factor_median"]
    print("board firmware in lock-step, %.1f s x %d rounds (MicroPython %s)" % (args.duration, args.repeat,
                                                                                  release_text()))
    print("  lock-step factor, median [x real time]: MicroPython %.2f  board on CPython %.2f  lab PC on CPython %.2f"
          % (f["micropython"], f["board_cpython"], f["lab_cpython"]))
    print("  MicroPython / board CPython %.3f (rounds: %s)   MicroPython / lab CPython %.3f"
          % (res["micropython_vs_board_cpython"], " ".join("%.3f" % x for x in res["micropython_vs_board_cpython_rounds"]),
             res["micropython_vs_lab_cpython"]))
    print("  lock-step factor per round: %s" % "; ".join("%s %s" % (k, " ".join("%.2f" % x for x in v))
                                                         for k, v in factors.items()))
    t = res["tick_cost_us"]
    print("  per-tick cost in MicroPython [us]: median %d  p99 %d  max %d over %d ticks (clock read %d us: "
          "corrected median %d, p99 %d)" % (t["median"], t["p99"], t["max"], t["ticks"], t["clock_read_us"],
                                            t["median_corrected"], t["p99_corrected"]))
    a = res["allocations_per_tick"]
    print("  allocations per control tick: %d of %d ticks allocated, max %d bytes" % (
        a["ticks_allocating"], a["ticks"], a["max_bytes"]))
    print("  heap [bytes]: live %d (max %d), peak %d, interpreter heap %d; peak = %.1f %% of a pyboard's 192 KB RAM"
          % (heap["live_bytes"], heap["live_max_bytes"], heap["peak_bytes"], heap["heap_bytes"],
             100.0 * res["pyboard"]["peak_heap_of_ram"]))
    print("  deployed: %d .mpy files, %d bytes (%.1f %% of 1 MB flash; the .py sources: %d bytes)" % (
        size["mpy_files"], size["mpy_bytes"], 100.0 * res["pyboard"]["mpy_of_flash"], size["py_source_bytes"]))
    print("  deployed image in MicroPython [bytes of heap]: import %d + run objects %d = %d (%.1f %% of 192 KB RAM)" % (
        size["heap_import_bytes"], size["heap_run_objects_bytes"], size["heap_firmware_bytes"],
        100.0 * res["pyboard"]["deployed_heap_of_ram"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
