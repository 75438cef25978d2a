"""One JSON key per quantity, its unit in its name: every JSON the tools write (a HIL run's
summary.json, timing.json and events.jsonl, lock-step, real-time and with a fault; a lab
run's on emulated devices; the report's report.json and measured.json; the JSON of
simulate, fixed-points, stability, hil and sweep; the sweep's summary.json and
manifest.json; fig12.json), walked key by key against the unit rule and an explicit list
of the keys that have no unit."""

import contextlib
import glob
import io
import json
import os
import re

import pytest

from robbit.cli import main

UNIT = re.compile(r"_(s|ms|us|ns|Nm|Nms|Ns|m|m_per_s|rpm|mA|J|rad|rad_s|deg|N|Hz|MHz|bit_per_s|bytes|us_per_deg|kgm2)$")

# keys that are no physical quantity, each for a reason
UNITLESS = {
    # counts
    "hops", "brake_commands", "brake_engagements", "can_frames", "window_cycles", "brakes_second_half",
    "driven_against_block_stretches", "ticks", "fixed_points", "stable", "unstable", "chunks", "ran_chunks",
    "reused_chunks", "n_chunks", "n_controls", "chunk_size", "finite", "forward", "lcp_fallbacks",
    "robot_steps", "skipped_no_fixed_point", "epsilon_fit_points", "epsilon_fit_most_stable_points",
    "brake_frames", "frames", "crc_errors", "length_errors", "skipped_bytes", "boot", "grid",
    "stable_fixed_points", "n", "controller_exit", "priority", "requested_priority",
    # ratios and dimensionless figures
    "realtime_factor", "gear_ratio", "epsilon_fit", "epsilon_fit_most_stable", "epsilon_fit_body_mass_only",
    "mu", "share_infeasible", "share_within_10pct", "pearson_r",
    # the Newton residual mixes rad and rad/s (analysis/fixed_points.py): max(|dphi|, |d(dphi/dt)|)
    "max_residual",
    # statistics of the quantity named (with its unit) by the key above them
    "min", "median", "max",
    # names, labels, text, flags
    "kind", "state", "fault", "faults", "detail", "drive", "brake", "clock", "runtime", "shape", "seed",
    "brake_board", "speed_hold", "model", "resume", "failed_brake", "status", "source", "distance_source", "folder", "summary",
    "states",
    "statusword", "experiment_point", "time_base", "stopped_by", "stop_reason", "reason", "signals",
    "error", "warning", "report", "realtime", "harness", "controller", "policy", "memory_locked",
    "preempt_rt", "errors", "expect", "detected", "recovered", "disarmed", "startup_error", "torque_applied",
    "fault_injection", "pin_probe", "ran", "pins_known", "brake_port", "can", "interface", "channel",
    "backend", "controls", "files", "fingerprint", "options", "params", "written", "reasons",
    "unstable_converge_to", "touchdown_friction_demand", "reduced_vs_full_speed", "available",
    "brake_link_errors", "signal", "drive_error", "brake_block_inserted_at_end", "brake_commanded_released",
    "recording", "recording_detail", "doc", "fig3", "box_maps",
    # the real-time loop's pacing (host/realtime.py, host/pacing.py): counts, shares of
    # one CPU, flags, CPU numbers and the sections that hold them
    "missed_deadlines", "gc_in_slack", "cpu_share", "spin_share", "rt_share_limit", "learned",
    "wake_late_beyond_cap", "cpus", "loop", "rt_throttle",
    # the board firmware's runs (hil/board_run.py): its boots and the firmware's name
    "boots", "firmware",
    # the emulated board's tick (--runtime mcu): instruction counts and their cycle factor
    "board_tick_instructions_p50", "board_tick_instructions_p99", "board_tick_instructions_max",
    "board_cycles_per_instruction",
}
# maps whose keys are labels (reason names, class names, file names, link directions)
LABEL_MAPS = {"reasons", "unstable_converge_to", "files", "brake_link_errors", "touchdown_friction_demand",
              "reduced_vs_full_speed"}
# names a quantity had before it got its one key (the key it has now)
RENAMED = {"speed_m_s": "mean_speed_m_per_s", "median_abs_diff_m_s": "median_abs_diff_m_per_s",
           "T_le_0.3Nm": "flywheel_torque_le_0.3Nm", "T_gt_0.6Nm": "flywheel_torque_gt_0.6Nm",
           "window_start_s": "speed_window_s", "window_end_s": "speed_window_s", "ms": "elapsed_ms"}


def problems_of(doc, where):
    """The keys of ``doc`` that break the rule, as 'where.key: why'."""
    out = []

    def walk(o, path, labels):
        if isinstance(o, dict):
            for k, v in o.items():
                here = "%s.%s" % (path, k)
                if k in RENAMED:
                    out.append("%s: say %s" % (here, RENAMED[k]))
                elif not labels:
                    if "torque" in k.lower() and "motor" not in k and "flywheel" not in k:
                        out.append("%s: motor or flywheel torque?" % here)
                    elif k.endswith("_m_s"):
                        out.append("%s: m/s is _m_per_s" % here)
                    elif not UNIT.search(k) and k not in UNITLESS:
                        out.append("%s: no unit in the name and not a unitless key" % here)
                walk(v, here, k in LABEL_MAPS)
        elif isinstance(o, list):
            for v in o:
                walk(v, path + "[]", False)

    walk(doc, where, False)
    return out


def _docs(path):
    with open(path, encoding="utf-8") as f:
        text = f.read()
    if path.endswith(".jsonl"):
        return [json.loads(ln) for ln in text.splitlines() if ln.strip()]
    return [json.loads(text)]


def _stdout_json(argv):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
        rc = main([str(a) for a in argv])
    assert rc in (0, 6), (argv, rc)
    return json.loads(buf.getvalue())


def _lab_run(root):
    """A one-second robbit run on the EPOS2 emulator (python-can's virtual bus) and the
    brake emulator on a pseudo-terminal, as tests/test_lab_run.py runs it."""
    from tests.support.brake import pty_brake
    from tests.support.drive import running_drive
    from tests.support.runs import lab_config

    with running_drive() as drive, pty_brake() as brake:
        cfg = lab_config(root, drive.channel, brake.path,
                         run={"duration_s": 1.0, "record": os.path.join(root, "labruns"), "overrun_ms": 50.0},
                         control={"stall_check_ms": 0.0, "stale_after_us": 50000,
                                  "brake_stop_ms": 0.0})  # a free flywheel: no brake stops it
        folder = os.path.join(root, "lab")
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            assert main(["run", "--config", cfg, "--yes", "--folder", folder]) == 0
    return folder


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """{name: [documents]} of everything a short session of the tools writes."""
    root = str(tmp_path_factory.mktemp("json"))
    docs = {}
    runs = []
    for name, extra in (("fault", ["--fault", "drive_emcy"]), ("hold", ["--speed-hold"]),
                        ("realtime", ["--clock", "realtime", "--duration-s", "1"])):
        out = _stdout_json(["hil", "--duration-s", "2.5", "--no-plots", "--json", "--out", os.path.join(root, name)]
                           + extra)
        docs["hil --json (%s)" % name] = [out]
        runs.append(out["folder"])
    runs.append(_lab_run(root))
    for folder in runs:
        for path in sorted(glob.glob(os.path.join(folder, "*.json*")) + glob.glob(os.path.join(folder, "*", "*.json*"))):
            docs[os.path.relpath(path, root)] = _docs(path)
        docs["report --json %s" % os.path.basename(folder)] = [
            _stdout_json(["report", folder, "--no-plots", "--json", "--distance-m", "0.8"])]
        for path in glob.glob(os.path.join(folder, "report", "*.json")) + [os.path.join(folder, "measured.json")]:
            docs[os.path.relpath(path, root)] = _docs(path)
    fp = os.path.join(root, "fp")
    docs["fixed-points --json"] = [_stdout_json(["fixed-points", "--grid", "6", "--out", fp, "--json",
                                                 "--no-progress"])]
    docs["stability --json"] = [_stdout_json(["stability", "--in", fp, "--json", "--no-progress", "--cycles", "30"])]
    docs["simulate --json"] = [_stdout_json(["simulate", "--duration-s", "1", "--json"])]
    sw = os.path.join(root, "sweep")
    docs["sweep --json"] = [_stdout_json(["sweep", "--grid", "4", "--duration-s", "0.5", "--workers", "0", "--no-fig3", "--no-progress", "--out", sw, "--json"])]
    for name in ("summary.json", "manifest.json"):
        docs["sweep/" + name] = _docs(os.path.join(sw, name))
    from hil.fig12 import hil_grid

    with contextlib.redirect_stderr(io.StringIO()):
        hil_grid(os.path.join(root, "fig12"), n=1, duration_s=1.0, workers=1, progress=False)
    docs["fig12.json"] = _docs(os.path.join(root, "fig12", "fig12.json"))
    return docs


def test_the_session_wrote_what_the_rule_is_checked_on(written):
    names = " ".join(written)
    for part in ("summary.json", "timing.json", "events.jsonl", "controller/timing.json", "report.json",
                 "measured.json", "lab/summary.json", "sweep/summary.json", "fig12.json", "stability --json"):
        assert part in names, part
    keys = set()
    for docs in written.values():
        for d in docs:
            keys |= set(json.dumps(d).split('"')[1::2])
    # the faulted run's injection report, the speed hold's pin probe, the reduced-model comparison
    assert {"fault_injection", "pin_probe", "elapsed_ms", "reduced_vs_full_speed", "flywheel_torque_Nm",
            "motor_torque_Nm", "bitrate_bit_per_s", "speed_window_s"} <= keys


def test_every_key_has_its_unit_or_is_a_listed_unitless_one(written):
    problems = []
    for name, docs in written.items():
        for doc in docs:
            problems += problems_of(doc, name)
    assert not problems, "\n".join(sorted(set(problems)))


def test_the_report_states_each_quantity_once(written):
    (rep,) = next(d for n, d in written.items() if n.startswith("report --json") and d[0]["kind"] == "hil-lockstep")
    assert "hop_impulses_transferred_Nms" in rep and "hop_impulses_Nms" not in rep["summary"]
    assert "faults" in rep and "faults" not in rep["summary"]


@pytest.mark.parametrize("doc, words", [
    ({"torque_Nm": 0.1}, "motor or flywheel"),
    ({"summary": {"speed_m_s": 1}}, "say mean_speed_m_per_s"),
    ({"mean_speed": 1.0}, "no unit"),
    ({"files": [{"drift_m_s": 1}]}, "m/s is _m_per_s"),
])
def test_the_rule_catches_a_key_without_its_unit(doc, words):
    (problem,) = problems_of(doc, "doc")
    assert words in problem
