"""Benchmark: does simavr keep up with the wall clock as the real-time brake board?

(1) the image alone, paced to the wall clock in 0.5 ms steps as the brake pty's thread
    paces it (sim_plant/avr_board/paced.py), for ``--seconds``: simulated MHz while
    running, the share of real time simavr needed (worst 250 ms window), the AVR's
    time against the wall time, how far behind the wall clock a step ended;
(2) the real-time HIL (``robbit hil --clock realtime``) with ``--brake-board avr``
    and with the Python board, interleaved rounds in the same run: the same figures
    from timing.json's ``avr_pacing``, and for both boards hops, faults, the controller's
    p99 period error and the brake command -> engagement delay.

    .venv/bin/python benchmarks/bench_brake_avr_realtime.py [--seconds 5] [--repeat 3] [--duration 3]
Writes benchmarks/results/brake_avr_realtime.json. Not part of the test suite.
"""

import argparse
import json
import os
import platform
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from hil.lockstep import make_brake_board  # noqa: E402
from hil.realtime import run_realtime_hil  # noqa: E402
from hil.scenario import Scenario  # noqa: E402
from sim_plant.avr_board.paced import PacedAvrBoard  # noqa: E402

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "brake_avr_realtime.json")


def paced_alone(seconds):
    """pacing() of the image (the scenario's build) advanced to the wall clock."""
    sc = Scenario(brake_board="avr", brake_boot_ms=0)
    board = make_brake_board(sc, 0, avr_class=PacedAvrBoard)
    t0 = time.monotonic_ns()
    try:
        while time.monotonic_ns() - t0 < seconds * 1e9:
            board.advance((time.monotonic_ns() - t0) // 1000)
            time.sleep(0.0005)
        return board.pacing()
    finally:
        board.close()


def hil_round(board, duration, root):
    folder, summary = run_realtime_hil(Scenario(duration_s=duration, clock="realtime", brake_board=board),
                                       out_root=root, plots=False, progress=False)
    with open(os.path.join(folder, "timing.json")) as f:
        timing = json.load(f)
    return {"board": board, "hops": summary["hops"], "faults": [f["fault"] for f in summary["faults"]],
            "period_error_p99_us": timing.get("period_error_p99_us"),
            "brake_command_to_engagement_median_ms": timing["brake_command_to_engagement_ms"]["median"],
            "avr_pacing": timing.get("avr_pacing")}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="the image alone, paced [s] (5)")
    ap.add_argument("--repeat", type=int, default=3, help="real-time HIL rounds per board (3)")
    ap.add_argument("--duration", type=float, default=3.0, help="hopping time of each HIL run [s] (3)")
    a = ap.parse_args()
    load0 = os.getloadavg()
    alone = paced_alone(a.seconds)
    print("image alone, %.0f s paced: %s simulated MHz while running (16 needed, headroom %sx), worst 250 ms "
          "window %.2f of real time, AVR %.3f s in %.3f s wall, step ended behind by p50 %s / p99 %s / max %s ms"
          % (a.seconds, alone["simulated_MHz"], alone["realtime_headroom"], alone["busy_max"], alone["avr_s"],
             alone["wall_s"], alone["behind_ms"]["p50"], alone["behind_ms"]["p99"], alone["behind_ms"]["max"]))
    rounds = []
    with tempfile.TemporaryDirectory() as root:
        for i in range(a.repeat):
            for board in ("avr", "python"):
                r = hil_round(board, a.duration, root)
                rounds.append(r)
                p = r["avr_pacing"]
                print("round %d %-6s hops %2d faults %-28s p99 period error %8.1f us  command->engagement %6s ms%s"
                      % (i + 1, board, r["hops"], ",".join(r["faults"]) or "none", r["period_error_p99_us"] or 0,
                         r["brake_command_to_engagement_median_ms"],
                         "" if not p else "  simavr %s MHz, worst window %.2f, AVR/wall %.4f, behind max %s ms"
                         % (p["simulated_MHz"], p["busy_max"], p["avr_over_wall"], p["behind_ms"]["max"])))
    out = {"date": time.strftime("%Y-%m-%d"), "machine": platform.machine(), "cpus": os.cpu_count(),
           "loadavg_before": load0, "loadavg_after": os.getloadavg(), "args": vars(a), "alone": alone,
           "rounds": rounds}
    os.makedirs(os.path.dirname(RESULTS), exist_ok=True)
    with open(RESULTS, "w") as f:
        json.dump(out, f, indent=2)
    print("load average %.1f -> %.1f; wrote %s" % (load0[0], out["loadavg_after"][0], RESULTS))


if __name__ == "__main__":
    main()
