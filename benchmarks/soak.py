"""The soak: >= 100,000 inputs per parser through the fuzz targets of tests/fuzz/
(the code the CI suite runs a few thousand times), the robbit command line with
adversarial arguments, and kill tests of recordings. Prints the reliability table of
the README and writes benchmarks/soak.json.

    .venv/bin/python benchmarks/soak.py [--inputs 100000] [--cli-random 60] [--kills 12] [--jobs 2]

Per target: inputs, crashes (an exception other than a failed invariant), hangs (an
input not done within --hang-s), invariant failures (the safe state not held, a
misleading result), each failure kind once with an example. Command lines: one
subprocess each; clean = a non-zero exit whose stderr holds no traceback (argparse's
usage line plus one error line counts as clean); a timeout is one still running after
--cli-timeout-s (a hang, or bad input taken for a valid long job). Kills: ``robbit hil`` SIGKILLed at a random moment; its folder must
stay readable (whole CSV rows but the last, JSON lines, a readable CAN log, JSON files
whole or absent).
"""

import argparse
import csv
import json
import multiprocessing
import os
import random
import signal
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


class _Hang(Exception):
    pass


def _alarm(signum, frame):
    raise _Hang()


def _record(res, kind, example):
    k = res["kinds"].setdefault(kind, {"count": 0, "example": example})
    k["count"] += 1


def soak_target(name, n, seed, hang_s):
    """Run ``n`` inputs of one target in this process; returns its result row."""
    from tests.fuzz import targets as T

    signal.signal(signal.SIGALRM, _alarm)
    res = {"target": name, "inputs": 0, "crashes": 0, "hangs": 0, "invariant_failures": 0, "kinds": {}}
    rng = random.Random(seed)
    t0 = time.monotonic()
    if name == "slcan_lines_python_can":
        rig = T.SlcanRig()
        gen, check = T.gen_slcan_line, rig.check
    else:
        gen, check = T.TARGETS[name]
    try:
        for _ in range(n):
            x = gen(rng)
            signal.setitimer(signal.ITIMER_REAL, hang_s)
            try:
                check(x)
            except _Hang:
                res["hangs"] += 1
                _record(res, "hang", repr(x)[:300])
            except AssertionError as e:
                res["invariant_failures"] += 1
                _record(res, "invariant: %s" % str(e)[:120], repr(x)[:300])
            except TimeoutError as e:  # the slcan rig's own: a line that wedged the receive path
                res["hangs"] += 1
                _record(res, "hang: %s" % str(e)[:120], repr(x)[:300])
            except Exception as e:  # a crash: the finding this soak is for
                res["crashes"] += 1
                _record(res, "crash: %s: %s" % (type(e).__name__, str(e)[:100]), repr(x)[:300])
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            res["inputs"] += 1
    finally:
        if name == "slcan_lines_python_can":
            res["rx_bad_lines"] = rig.port.rx_bad_lines
            rig.close()
    res["wall_s"] = round(time.monotonic() - t0, 1)
    return res


def soak_cpp(n, seed, batch=5000):
    """The C++ core under ASan/UBSan, compared with the Python parser input by input."""
    from tests.fuzz import cpp
    from tests.fuzz.targets import HOST_TYPES, brake_stream

    res = {"target": "brake_frames_cpp_asan_ubsan", "inputs": 0, "crashes": 0, "hangs": 0,
           "invariant_failures": 0, "kinds": {}}
    t0 = time.monotonic()
    rng = random.Random(seed)
    with tempfile.TemporaryDirectory() as d:
        exe = cpp.build(d)
        while res["inputs"] < n:
            k = min(batch, n - res["inputs"])
            inputs = [brake_stream(rng, HOST_TYPES) if rng.random() < 0.8
                      else bytes(rng.randrange(256) for _ in range(rng.randrange(64))) for _ in range(k)]
            try:
                results = cpp.run_batch(exe, inputs)
            except subprocess.TimeoutExpired:
                res["hangs"] += k
                _record(res, "hang (batch)", "")
            except AssertionError as e:
                res["crashes"] += 1
                _record(res, "crash/sanitizer: %s" % str(e)[:200], "")
            else:
                for data, r in zip(inputs, results):
                    try:
                        cpp.check_against_python([data], [r])
                    except AssertionError as e:
                        res["invariant_failures"] += 1
                        _record(res, "invariant: %s" % str(e)[:80], data.hex())
            res["inputs"] += k
    res["wall_s"] = round(time.monotonic() - t0, 1)
    return res


# -- the command line ------------------------------------------------------------------
BAD_VALUES = ["nan", "inf", "-inf", "-5", "0", "1e9", "1e999", "9" * 5000, "", "abc", "\udcff", "-0",
              "0x10", "1,5", " 1", "--"]
BAD_PATHS = ["/proc/version", "/proc/nonexistent/x", "/proc", "/dev/null", "", "x" * 5000, "\udcff", "/etc/passwd"]
PATH_OPTIONS = ("--out", "--in", "--config", "--folder", "--port", "--scheduler")
OPTIONS = {
    "hil": ["--torque", "--impulse-limit-Nms", "--duration-s", "--shape", "--runtime", "--clock", "--latency-ms",
            "--seed", "--out", "--fault"],
    "simulate": ["--model", "--torque", "--impulse-limit-Nms", "--duration-s", "--resume-mode"],
    "fixed-points": ["--grid", "--out"],
    "stability": ["--in"],
    "sweep": ["--grid", "--duration-s", "--out", "--scheduler", "--controls"],
    "figures": ["--out"],
    "run": ["--config", "--duration-s", "--folder"],
    "epos2": ["--sdo-timeout-s", "--node-id", "--wait-s", "--output-mA"],
    "deploy": ["--port"],
    "accel": [],
}
FIXED_CASES = [
    ["hil", "--out", "/proc/version"], ["hil", "--out", "/proc/nonexistent/x"], ["hil", "--shape", "disc:"],
    ["hil", "--shape", "ellipse:1"], ["hil", "--fault", "nope"], ["hil", "--duration-s", "nan"],
    ["hil", "--duration-s", "1e9"], ["hil", "--torque", "inf"], ["hil", "--seed", "9" * 5000],
    ["simulate", "--duration-s", "-1"], ["simulate", "--model", "x"], ["fixed-points", "--grid", "1"],
    ["stability", "--in", "/nonexistent"], ["stability", "--in", "/etc/passwd"], ["sweep", "--grid", "0.5"],
    ["sweep", "--scheduler", "tcp://256.0.0.1:1"], ["run", "--config", "/"], ["run", "--config", "/nonexistent"],
    ["run", "--config", "/dev/null"], ["epos2", "scan", "--sdo-timeout-s", "nan"], ["epos2", "info", "--node-id", "0"],
    ["epos2", "write-motor", "--output-mA", "-5"], ["epos2", "scan", "--wait-s", "1e9"], ["deploy", "--port", ""],
    ["accel", "nope"], ["nope"], ["hil", "--runtime", "\udcff"], ["figures", "--out", "/proc/version"],
]


def cli_cases(n_random, seed):
    rng = random.Random(seed)
    cases = [list(c) for c in FIXED_CASES]
    for _ in range(n_random):
        cmd = rng.choice(list(OPTIONS))
        argv = [cmd] + (["scan"] if cmd == "epos2" else [])
        for _ in range(rng.randrange(1, 3)):
            if OPTIONS[cmd]:
                opt = rng.choice(OPTIONS[cmd])
                argv += [opt, rng.choice(BAD_PATHS if opt in PATH_OPTIONS else BAD_VALUES)]
        cases.append(argv)
    return cases


def run_cli_case(argv, timeout_s):
    env = dict(os.environ, PYTHONIOENCODING="utf-8", MPLBACKEND="Agg")
    args = [a.encode("utf-8", "surrogateescape") for a in argv]
    with tempfile.TemporaryDirectory() as cwd:
        try:
            p = subprocess.run([sys.executable, "-m", "robbit"] + args, cwd=cwd, capture_output=True,
                               timeout=timeout_s, env=dict(env, PYTHONPATH=ROOT))
        except subprocess.TimeoutExpired:  # a hang, or an input accepted as a valid long job
            return {"argv": argv, "verdict": "timeout"}
    err = p.stderr.decode("utf-8", "replace")
    lines = [l for l in err.splitlines() if l.strip() and not l.startswith("usage:") and not l.startswith(" ")]
    if "Traceback" in err:
        verdict = "traceback"
    elif p.returncode == 0:
        verdict = "accepted"
    elif len(lines) <= 1:
        verdict = "clean"
    else:
        verdict = "several lines"
    return {"argv": argv, "verdict": verdict, "exit": p.returncode, "last_line": (lines[-1] if lines else "")[:200]}


# -- kill tests of recordings ----------------------------------------------------------
def kill_case(seed, out_root):
    rng = random.Random(seed)
    folder = os.path.join(out_root, "kill%d" % seed)
    p = subprocess.Popen([sys.executable, "-m", "robbit", "hil", "--duration-s", "6", "--out", folder, "--seed",
                          str(seed)], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(rng.uniform(0.5, 4.0))
    p.send_signal(signal.SIGKILL)
    p.wait()
    return check_recording(folder)


def check_recording(root):
    """Problems found in what a killed run left behind (empty: readable)."""
    import can

    problems = []
    runs = [os.path.join(root, d) for d in os.listdir(root)] if os.path.isdir(root) else []
    runs = [r for r in runs if os.path.isdir(r)] or ([root] if os.path.isdir(root) else [])
    for folder in runs:
        for name in os.listdir(folder):
            path = os.path.join(folder, name)
            try:
                if name.endswith(".csv"):
                    with open(path, newline="", encoding="utf-8") as f:
                        rows = list(csv.reader(f))
                    if rows:
                        bad = [r for r in rows[1:-1] if len(r) != len(rows[0])]
                        if bad:
                            problems.append("%s: %d broken rows" % (name, len(bad)))
                elif name.endswith(".jsonl"):
                    with open(path, encoding="utf-8") as f:
                        lines = f.read().split("\n")
                    for line in lines[:-1]:
                        json.loads(line)
                elif name.endswith(".json"):
                    with open(path, encoding="utf-8") as f:
                        json.load(f)
                elif name == "can.log":
                    with open(path, encoding="utf-8") as f:
                        whole = f.read().split("\n")[:-1]  # the last line may be cut by the kill
                    with tempfile.NamedTemporaryFile("w", suffix=".log", delete=False) as g:
                        g.write("\n".join(whole) + "\n")
                    try:
                        sum(1 for _ in can.LogReader(g.name))
                    finally:
                        os.unlink(g.name)
                elif name.endswith(".png"):
                    with open(path, "rb") as f:
                        if not f.read().endswith(b"IEND\xaeB`\x82"):
                            problems.append("%s truncated" % name)
            except Exception as e:
                problems.append("%s: %s: %s" % (name, type(e).__name__, str(e)[:100]))
    return {"seed": None, "runs": len(runs), "problems": problems}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--inputs", type=int, default=100000, help="inputs per parser (default 100,000)")
    ap.add_argument("--cli-random", type=int, default=60, help="random command lines beside the fixed ones")
    ap.add_argument("--cli-timeout-s", type=float, default=30.0)
    ap.add_argument("--kills", type=int, default=12, help="killed lock-step recordings")
    ap.add_argument("--hang-s", type=float, default=5.0, help="longest time one input may take [s]")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=16)
    ap.add_argument("--json", default=os.path.join(ROOT, "benchmarks", "soak.json"))
    a = ap.parse_args(argv)
    from tests.fuzz.targets import TARGETS

    t0 = time.monotonic()
    names = list(TARGETS) + ["slcan_lines_python_can"]
    with multiprocessing.get_context("spawn").Pool(a.jobs) as pool:
        jobs = [pool.apply_async(soak_target, (name, a.inputs, a.seed + i, a.hang_s)) for i, name in enumerate(names)]
        jobs.append(pool.apply_async(soak_cpp, (a.inputs, a.seed + 99)))
        cli = pool.starmap_async(run_cli_case, [(c, a.cli_timeout_s) for c in cli_cases(a.cli_random, a.seed)])
        rows = [j.get() for j in jobs]
        cli_results = cli.get()
    with tempfile.TemporaryDirectory() as d:
        kills = []
        for i in range(a.kills):
            k = kill_case(a.seed + i, d)
            k["seed"] = a.seed + i
            kills.append(k)
    report = {"args": vars(a), "targets": rows, "cli": cli_results, "kills": kills,
              "wall_s": round(time.monotonic() - t0, 1)}
    from atomic_io import write_json_atomic

    write_json_atomic(a.json, report)
    print("| parser / target | inputs | crashes | hangs | safe state / invariants held |")
    print("| --- | ---: | ---: | ---: | --- |")
    for r in rows:
        held = "yes" if r["invariant_failures"] == 0 else "NO (%d)" % r["invariant_failures"]
        print("| %s | %d | %d | %d | %s |" % (r["target"], r["inputs"], r["crashes"], r["hangs"], held))
    verdicts = {}
    for c in cli_results:
        verdicts[c["verdict"]] = verdicts.get(c["verdict"], 0) + 1
    print("| command lines (robbit, adversarial) | %d | %d tracebacks | %d timeouts | clean one-line error: %d; "
          "accepted: %d; several lines: %d |" % (len(cli_results), verdicts.get("traceback", 0), verdicts.get("timeout", 0),
                                   verdicts.get("clean", 0), verdicts.get("accepted", 0),
                                   verdicts.get("several lines", 0)))
    bad_kills = [k for k in kills if k["problems"]]
    print("| recordings killed (SIGKILL during robbit hil) | %d | - | - | readable: %d of %d |"
          % (len(kills), len(kills) - len(bad_kills), len(kills)))
    for r in rows:
        for kind, v in r["kinds"].items():
            print("  %s: %s x%d, e.g. %s" % (r["target"], kind, v["count"], v["example"][:160]))
    for c in cli_results:
        if c["verdict"] not in ("clean",):
            print("  cli %s: %s -> %s" % (c["verdict"], " ".join(c["argv"])[:120], c.get("last_line", "")[:120]))
    for k in bad_kills:
        print("  kill seed %d: %s" % (k["seed"], k["problems"]))
    print("wall %.0f s; details in %s" % (report["wall_s"], a.json))


if __name__ == "__main__":
    main()
