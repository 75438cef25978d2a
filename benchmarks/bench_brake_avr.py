"""Benchmark of the brake board's real AVR image in the loop (issue 13).

(1) simavr's speed: the image alone in build/avr_board_runner, no I/O, simulated MHz
    per wall second and per CPU second of the runner;
(2) lock-step factor (simulated s / wall s of the hopping phase) of the default
    experiment with ``--brake-board avr`` against the Python board, interleaved rounds
    in the same run, medians;
(3) the board's loop time in cycles, from the arrival of a request's last byte on the
    simulated line to the first byte of its answer: PING -> HEARTBEAT (immediate),
    ENGAGE/RELEASE -> the OCR1A write (the actuation), the command's pulse -> its ACK,
    and byte arrival -> ACK (the wait for the next 20 ms pulse included); over the
    default experiment and over a burst of 500 back-to-back requests.

    .venv/bin/python benchmarks/bench_brake_avr.py [--repeat 3] [--duration 6]
Writes benchmarks/results/brake_avr.json. Not part of the test suite.
"""

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from firmware.brake import protocol as P  # noqa: E402
from firmware.clock import VirtualClock  # noqa: E402
from hil import lockstep  # noqa: E402
from hil.lockstep import run_lockstep  # noqa: E402
from hil.scenario import Scenario  # noqa: E402
from host import brake_build  # noqa: E402
from sim_plant.avr_board import RUNNER, AvrBoard  # noqa: E402

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "brake_avr.json")


def simavr_mhz(elf, cycles):
    """(MHz per wall s, MHz per CPU s) of the runner alone for ``cycles``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([str(RUNNER), str(elf)], input=b"R %d\nQ\n" % cycles, check=True, capture_output=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cycles / wall / 1e6, cycles / cpu / 1e6


def frames_with_cycles(uart_log):
    """[(type, seq, cycle of the first byte)] of the board's output."""
    p = P.FrameParser()
    out = []
    for i, (_, b) in enumerate(uart_log):
        p.push(b)
        while p.next_frame():
            out.append((p.msg_type, p.seq, uart_log[i - (p.length + P.OVERHEAD) + 1][0]))
    return out


def request_arrivals(rx_log, cpb):
    """[(type, seq, cycle its last byte has arrived)] of the host's frames, spaced on the
    line as runner.c injects them (one byte time apart, each complete a byte time later)."""
    p = P.FrameParser()
    out = []
    last = None
    for c, data in rx_log:
        for b in data:
            last = c if last is None or c >= last + cpb else last + cpb
            p.push(b)
            while p.next_frame():
                out.append((p.msg_type, p.seq, last + cpb))
    return out


def loop_times(board):
    cpb = board.cycles_per_byte
    reqs = request_arrivals(board.rx_log, cpb)
    outs = frames_with_cycles(board.uart_log)
    writes = [c for c, _ in board.model.pulses]
    res = {"ping_to_heartbeat": [], "command_to_ocr1a_write": [], "pulse_to_ack": [], "arrival_to_ack": []}
    for t, s, c in reqs:
        if t == P.T_PING:
            r = next((rc for rt, rs, rc in outs if rt == P.T_HEARTBEAT and rs == s and rc >= c), None)
            if r is not None:
                res["ping_to_heartbeat"].append(r - c)
        elif t in (P.T_ENGAGE, P.T_RELEASE):
            ack = next((rc for rt, rs, rc in outs if rt == P.T_ACK and rs == s and rc >= c), None)
            if ack is not None:
                res["arrival_to_ack"].append(ack - c)
                starts = [w for w in writes if w <= ack]
                if starts:
                    res["pulse_to_ack"].append(ack - starts[-1])
    # first arrival of each command only (a retry actuates nothing), and only those that
    # change the width: simavr reports an OCR1A write when its value changes
    cmds, seen = [], set()
    for t, s, c in reqs:
        if t in (P.T_ENGAGE, P.T_RELEASE) and (t, s) not in seen:
            seen.add((t, s))
            cmds.append(c)
    for c, nxt in zip(cmds, cmds[1:] + [None]):
        w = next((wc for wc in board.ocr_writes if wc >= c), None)
        if w is not None and (nxt is None or w < nxt):
            res["command_to_ocr1a_write"].append(w - c)
    return {k: {"n": len(v), "median": statistics.median(v) if v else None, "max": max(v) if v else None}
            for k, v in res.items()}


def burst_loop_times(elf):
    board = AvrBoard(image=elf, boot_delay_us=0)
    clock = VirtualClock(0)
    for _ in range(20):
        board.advance(clock.advance_us(100))
    burst = bytearray()
    for i in range(1, 501):
        burst += P.encode(P.T_PING, (i - 1) % 255 + 1)
        if i == 30:
            burst += P.encode(P.T_ENGAGE, 7)
    board.feed(bytes(burst))
    for _ in range(7000):
        board.advance(clock.advance_us(100))
        board.drain()
    out = loop_times(board)
    board.close()
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration", type=float, default=6.0)
    args = ap.parse_args(argv)
    res = {"host": platform.node(), "cpus": os.cpu_count(), "load_avg": os.getloadavg()}
    img = brake_build.build()
    res["image"] = {"flash_bytes": img.flash_bytes, "ram_bytes": img.ram_bytes}
    wall_mhz, cpu_mhz = zip(*(simavr_mhz(img.elf, 16000000 * 5) for _ in range(args.repeat)))
    res["simavr_mhz_wall"] = round(statistics.median(wall_mhz), 1)
    res["simavr_mhz_cpu"] = round(statistics.median(cpu_mhz), 1)
    print("simavr: %.1f simulated MHz per wall s, %.1f per CPU s (16 MHz = real time)"
          % (res["simavr_mhz_wall"], res["simavr_mhz_cpu"]))
    factors = {"python": [], "avr": []}
    boards = []
    real = lockstep.make_brake_board

    def keep(sc, start_us):
        b = real(sc, start_us)
        boards.append(b)
        return b

    lockstep.make_brake_board = keep
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeat):
            for board in ("python", "avr"):
                folder = os.path.join(tmp, "%s%d" % (board, r))
                _, summary = run_lockstep(Scenario(duration_s=args.duration, brake_board=board), folder=folder,
                                          progress=False, plots=False)
                with open(os.path.join(folder, "timing.json")) as f:
                    factors[board].append(args.duration / json.load(f)["wall_s"])
    lockstep.make_brake_board = real
    res["lockstep_factor"] = {k: round(statistics.median(v), 2) for k, v in factors.items()}
    res["lockstep_factor_avr_over_python"] = round(res["lockstep_factor"]["avr"] / res["lockstep_factor"]["python"], 3)
    print("lock-step factor, default %.0f s experiment: python board %.2fx, avr board %.2fx real time (ratio %.2f)"
          % (args.duration, res["lockstep_factor"]["python"], res["lockstep_factor"]["avr"],
             res["lockstep_factor_avr_over_python"]))
    avr_board = next(b for b in boards if isinstance(b, AvrBoard))
    res["loop_cycles_hil"] = loop_times(avr_board)
    res["loop_cycles_burst"] = burst_loop_times(img.elf)
    for k in ("loop_cycles_hil", "loop_cycles_burst"):
        for name, v in res[k].items():
            print("%s %-24s n=%-4d median %s max %s cycles" % (k, name, v["n"], v["median"], v["max"]))
    os.makedirs(os.path.dirname(RESULTS), exist_ok=True)
    with open(RESULTS, "w") as f:
        json.dump(res, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
