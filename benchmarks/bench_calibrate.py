"""Benchmark: how long ``robbit calibrate`` takes on three 6 s runs (issue 25's target:
under a minute on the 2-core machine).

Makes three tracked "robot" recordings with the lock-step HIL under the proof test's
plant file (tests/test_calibrate.py: the servo 40 % slower, I_R +15 %, kt -10 %, mu 0.7,
a_m -5 %; tracking from plant.csv at 250 Hz plus noise) at the test's calibration
controls, then times the calibration (reading, drive, brake and body fits, report and
figure) in-process, --repeat times, and prints the wall and CPU time of each phase with
the fitted values against the truth. Writes benchmarks/results/calibrate.json. Not
part of the test suite.

    .venv/bin/python benchmarks/bench_calibrate.py [--duration 6] [--repeat 1]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=6.0, help="length of each recording [s]")
    ap.add_argument("--repeat", type=int, default=1, help="calibrations to time")
    args = ap.parse_args()
    import test_calibrate as proof
    from hil.calibrate import calibrate
    from hil.robot import default_plant

    with tempfile.TemporaryDirectory(prefix="bench-calibrate-") as root:
        t0 = time.perf_counter()
        _, folders = proof.make_recordings(root, duration_s=args.duration)
        t_rec = time.perf_counter() - t0
        rounds = []
        for _ in range(args.repeat):
            lines: list[tuple[float, str]] = []
            w0, c0 = time.perf_counter(), time.process_time()
            cal = calibrate(folders, default_plant(), lambda s: lines.append((time.perf_counter() - w0, s)))
            rounds.append({"wall_s": round(time.perf_counter() - w0, 2), "cpu_s": round(time.process_time() - c0, 2),
                           "phases": [(round(t, 2), s) for t, s in lines],
                           "evaluations": cal.body.evaluations if cal.body else 0})
    truth = proof.truth_values()
    fitted = {k: {"value": e["value"], "sigma": e["sigma"], "truth": truth.get(k)}
              for k, e in cal.parameters.items() if k in truth}
    result = {"runs": len(folders), "duration_s": args.duration, "recording_wall_s": round(t_rec, 2),
              "calibrations": rounds, "fitted": fitted, "load_average": os.getloadavg()}
    for r in rounds:
        print("calibration of %d x %.0f s runs: %.1f s wall, %.1f s CPU, %d body evaluations"
              % (len(folders), args.duration, r["wall_s"], r["cpu_s"], r["evaluations"]))
        for t, s in r["phases"]:
            print("  %6.2f s  %s" % (t, s))
    for k, v in fitted.items():
        print("  %-28s %.6g +- %.2g (truth %.6g)" % (k, v["value"], v["sigma"] or 0.0, v["truth"]))
    out = os.path.join(ROOT, "benchmarks", "results")
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "calibrate.json"), "w") as f:
        json.dump(result, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
