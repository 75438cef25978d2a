"""Lock-step HIL (hil/lockstep.py): what one run records, that it is reproducible, that
both controller runtimes agree, that a crash leaves a readable folder, and that the
physics in the loop stays plausible.

One default 3 s run (the paper's experiment, with plots) is shared by the module; the
other runs are 1-3 s without plots, so the file takes a few seconds of wall time.

Long module: the lock-step run's tests share one default run (module fixture).
"""

import math
import os
import struct

import can
import numpy as np
import pytest

from firmware.brake import protocol as bp
from hil.lockstep import LockstepRig, run_lockstep
from host.recording import HOP_COLUMNS, PLANT_COLUMNS, TICK_COLUMNS
from hil.scenario import Scenario
from tests.support.need import need_micropython
from tests.support.runs import read_csv, read_events, read_json

DURATION_S = 3.0
PERIOD_US = 1000  # ControllerConfig's default tick
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PLOTS = ("trajectory.png", "gait_cycle.png", "flywheel.png", "speed_vs_impulse.png")
BRAKE_TYPES = {bp.T_ENGAGE: "ENGAGE", bp.T_RELEASE: "RELEASE", bp.T_PING: "PING", bp.T_CONFIG: "CONFIG",
               bp.T_READY: "READY", bp.T_ACK: "ACK", bp.T_IN_PLACE: "IN_PLACE", bp.T_HEARTBEAT: "HEARTBEAT",
               bp.T_NAK: "NAK"}
RECORDED = ("ticks.csv", "plant.csv", "hops.csv", "can.log", "brake_link.log", "summary.json")


# -- helpers -------------------------------------------------------------------------
def start_offset_us(folder):
    """Absolute virtual time (us) of tick 0: the devices_ready event, logged right before
    the loop starts; can.log and brake_link.log are stamped in absolute time."""
    ready = [e for e in read_events(folder) if e["kind"] == "devices_ready"]
    assert len(ready) == 1
    return round(ready[0]["t_s"] * 1e6)


def brake_frames(folder):
    """(t_us, direction, type name, seq, payload bytes) of every good brake-link frame,
    parsed per direction with the firmware's own FrameParser; also the parsers."""
    parsers = {"tx": bp.FrameParser(), "rx": bp.FrameParser()}
    frames = []
    with open(os.path.join(folder, "brake_link.log"), encoding="utf-8") as f:
        for line in f:
            t_us, direction, hexdata = line.split()
            p = parsers[direction]
            for byte in bytes.fromhex(hexdata):
                p.push(byte)
                while p.next_frame():
                    frames.append((int(t_us), direction, BRAKE_TYPES[p.msg_type], p.seq,
                                   bytes(p.payload[:p.length])))
    return frames, parsers


def run(tmp_path, name, plots=False, **kw):
    folder = str(tmp_path / name)
    sc = Scenario(**kw)
    return run_lockstep(sc, folder=folder, progress=False, plots=plots)


# -- the shared default run -------------------------------------------------------------
@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("hil_default")
    folder, summary = run_lockstep(Scenario(duration_s=DURATION_S), folder=str(root / "run"), progress=False,
                                   plots=True)
    return folder, summary


# -- default scenario: summary --------------------------------------------------------
def test_default_scenario_hops_at_least_twice_in_3_s(default_run):
    _, summary = default_run
    assert summary["hops"] >= 2
    assert summary["faults"] == []
    assert summary["distance_m"] > 0.05  # it hops forward, not in place


def test_summary_has_every_required_field_with_its_type(default_run):
    folder, summary = default_run
    on_disk = read_json(os.path.join(folder, "summary.json"))
    assert on_disk == summary
    assert isinstance(summary["mean_speed_m_per_s"], float)
    assert isinstance(summary["impulse_per_distance_Ns"], float) and summary["impulse_per_distance_Ns"] > 0
    assert isinstance(summary["hops"], int) and not isinstance(summary["hops"], bool)
    assert isinstance(summary["gait_period_s"], float) and 0.1 < summary["gait_period_s"] < 1.5
    assert isinstance(summary["impulse_limit_Nms"], float) and summary["impulse_limit_Nms"] == 0.059
    imps = summary["hop_impulses_Nms"]
    assert isinstance(imps, list) and len(imps) == summary["brake_engagements"]
    assert all(isinstance(v, float) for v in imps)
    assert isinstance(summary["faults"], list)
    # the hops table and the summary tell the same story
    hops = read_csv(os.path.join(folder, "hops.csv"))
    assert len(hops) == summary["brake_engagements"]
    for row, v in zip(hops, imps):
        assert float(row["impulse_Nms"]) == pytest.approx(v, abs=1e-6)
        assert float(row["impulse_limit_Nms"]) == summary["impulse_limit_Nms"]


def test_summary_speed_matches_plant_table(default_run):
    folder, summary = default_run
    plant = read_csv(os.path.join(folder, "plant.csv"))
    t = [float(r["t_s"]) for r in plant]
    x = [float(r["x_m"]) for r in plant]
    assert summary["distance_m"] == pytest.approx(x[-1] - x[0], abs=1e-6)
    # over whole gait cycles of the second half: first to last engagement there
    hops = [float(r["t_s"]) for r in read_csv(os.path.join(folder, "hops.csv"))]
    late = [h for h in hops if h >= 0.5 * t[-1]]
    if len(late) >= 2:
        a, b = late[0], late[-1]
    else:
        a, b = t[next(k for k, v in enumerate(t) if v >= 0.5 * t[-1])], t[-1]
    assert summary["speed_window_s"] == pytest.approx([a, b], abs=1e-6)
    speed = (float(np.interp(b, t, x)) - float(np.interp(a, t, x))) / (b - a)
    assert summary["mean_speed_m_per_s"] == pytest.approx(speed, abs=1e-5)


# -- default scenario: the run folder ---------------------------------------------------
def test_run_folder_has_every_file(default_run):
    folder, _ = default_run
    for name in ("can.log", "brake_link.log", "ticks.csv", "plant.csv", "hops.csv", "events.jsonl",
                 "summary.json", "timing.json") + PLOTS:
        path = os.path.join(folder, name)
        assert os.path.isfile(path), name
        assert os.path.getsize(path) > 0, name
    for name in PLOTS:
        with open(os.path.join(folder, name), "rb") as f:
            head = f.read(8)
        assert head == PNG_SIGNATURE, name
        assert os.path.getsize(os.path.join(folder, name)) > 5000, name  # a drawn figure, not an empty canvas
    timing = read_json(os.path.join(folder, "timing.json"))
    assert timing["wall_s"] > 0 and timing["realtime_factor"] > 0
    assert not [n for n in os.listdir(folder) if n.endswith(".tmp")]


def test_tables_have_the_documented_columns(default_run):
    folder, _ = default_run
    for name, cols in (("ticks.csv", TICK_COLUMNS), ("plant.csv", PLANT_COLUMNS), ("hops.csv", HOP_COLUMNS)):
        with open(os.path.join(folder, name), encoding="utf-8") as f:
            assert tuple(f.readline().strip().split(",")) == cols, name


def test_ticks_csv_has_one_row_per_control_tick(default_run):
    folder, _ = default_run
    rows = read_csv(os.path.join(folder, "ticks.csv"))
    n_ticks = int(round(DURATION_S * 1e6 / PERIOD_US))
    assert len(rows) == n_ticks + 1  # ticks at 0, 1, ..., n_ticks ms
    for k, r in enumerate(rows):
        assert round(float(r["t_s"]) * 1e6) == k * PERIOD_US
    states = {int(r["state"]) for r in rows}
    assert {1, 2, 3} <= states  # CHARGE, BRAKE and FLIGHT all happened
    assert 4 not in states  # no FAULT


def test_events_start_and_ready(default_run):
    kinds = [e["kind"] for e in read_events(default_run[0])]
    assert kinds[:2] == ["devices_ready", "start"]
    assert "aborted" not in kinds and "fault" not in kinds


# -- default scenario: the CAN log ---------------------------------------------------------
def test_can_log_replays_and_carries_the_cycle_frames(default_run):
    folder, summary = default_run
    msgs = list(can.LogReader(os.path.join(folder, "can.log")))
    assert len(msgs) == summary["can_frames"]
    counts = {}
    for m in msgs:
        counts[m.arbitration_id] = counts.get(m.arbitration_id, 0) + 1
    n_ticks = int(round(DURATION_S * 1e6 / PERIOD_US))
    for cob in (0x080, 0x201, 0x181):
        assert counts.get(cob, 0) >= n_ticks, hex(cob)  # one per cycle, start-up and run
    assert counts.get(0x701, 0) >= DURATION_S * 1000 / 10 * 0.9  # heartbeat every 10 ms
    # timestamps never go back
    assert all(b.timestamp >= a.timestamp for a, b in zip(msgs, msgs[1:]))
    # direction marks: the controller sends SYNC/RPDO1, the drive TPDO1/heartbeat
    assert all(not m.is_rx for m in msgs if m.arbitration_id in (0x080, 0x201))
    assert all(m.is_rx for m in msgs if m.arbitration_id in (0x181, 0x701))


def _frames_by_run_time(folder, cob, layout):
    """{us since the run start: fields} of the frames with COB-ID ``cob`` in can.log,
    each exactly the size of struct ``layout``."""
    t0_us = start_offset_us(folder)
    out = {}
    for m in can.LogReader(os.path.join(folder, "can.log")):
        if m.arbitration_id == cob:
            assert m.dlc == struct.calcsize(layout)
            out[round(m.timestamp * 1e6) - t0_us] = struct.unpack(layout, bytes(m.data))
    return out


def test_tpdo1_velocities_reach_ticks_csv_one_tick_later(default_run):
    folder, _ = default_run
    tpdo = _frames_by_run_time(folder, 0x181, "<Hi")
    rows = read_csv(os.path.join(folder, "ticks.csv"))
    nonzero = 0
    for r in rows:
        t_us = round(float(r["t_s"]) * 1e6)
        sw, rpm = tpdo[t_us - PERIOD_US]  # sampled at the previous tick's SYNC
        assert int(r["velocity_rpm"]) == rpm, t_us
        assert int(r["statusword"]) == sw, t_us
        nonzero += rpm != 0
    assert nonzero > len(rows) // 2  # the flywheel really spun


def test_rpdo1_carries_the_commanded_current(default_run):
    folder, _ = default_run
    rpdo = _frames_by_run_time(folder, 0x201, "<Hh")
    rows = read_csv(os.path.join(folder, "ticks.csv"))
    for r in rows[:-1]:  # the last tick's frames are followed by the safe state, not logged
        cw, current = rpdo[round(float(r["t_s"]) * 1e6)]
        assert cw == 0x000F  # enable operation while running
        assert current == int(r["current_mA"])


# -- default scenario: the brake link log ------------------------------------------------
def test_brake_link_log_parses_into_frames_matching_the_hops(default_run):
    folder, summary = default_run
    frames, parsers = brake_frames(folder)
    for p in parsers.values():
        assert p.errors == 0 and p.skipped_bytes == 0
    t0_us = start_offset_us(folder)
    end_us = t0_us + int(DURATION_S * 1e6)
    engages = [f for f in frames if f[1] == "tx" and f[2] == "ENGAGE"]
    releases = [f for f in frames if f[1] == "tx" and f[2] == "RELEASE"]
    acks = {f[3]: f for f in frames if f[1] == "rx" and f[2] == "ACK"}
    in_place = {f[3]: f for f in frames if f[1] == "rx" and f[2] == "IN_PLACE"}
    assert len(engages) == summary["brake_commands"] >= summary["hops"] >= 2
    assert len(releases) >= len(engages)  # one at start-up and one after every hop
    for t_us, _, _, seq, _ in engages:
        if t_us > end_us - 100000:
            continue  # too close to the end for the servo to get there
        assert acks[seq][4][0] == bp.T_ENGAGE, seq
        assert in_place[seq][4][0] == bp.T_ENGAGE, seq
        assert t_us <= acks[seq][0] <= in_place[seq][0]
    # each hop of the plant follows an ENGAGE reported in place
    hops = read_csv(os.path.join(folder, "hops.csv"))
    placed = sorted(in_place[f[3]][0] for f in engages if f[3] in in_place)
    assert len(hops) <= len(placed)
    for h, t_in_us in zip(hops, placed):
        t_hop_us = float(h["t_s"]) * 1e6 + t0_us
        # the pin may meet the block at once: IN_PLACE then reaches the host the board's
        # reply latency and its 11 bytes' line time (1.1 ms) later, read at the next tick
        assert t_in_us - 3000 <= t_hop_us <= t_in_us + 150000


# -- determinism ---------------------------------------------------------------------------
def _bytes(folder, name):
    with open(os.path.join(folder, name), "rb") as f:
        return f.read()


def test_same_scenario_and_seed_give_identical_files(default_run, tmp_path):
    again, _ = run(tmp_path, "again", duration_s=DURATION_S)
    for name in RECORDED:
        assert _bytes(default_run[0], name) == _bytes(again, name), name


def test_different_seed_changes_the_plant(default_run, tmp_path):
    other, summary = run(tmp_path, "seed1", duration_s=DURATION_S, seed=1)
    assert _bytes(default_run[0], "plant.csv") != _bytes(other, "plant.csv")
    assert summary["seed"] == 1


# -- the two runtimes -------------------------------------------------------------------
def test_micropython_runtime_runs_the_board_firmware_with_the_board_runtimes_logs(tmp_path, monkeypatch):
    # --runtime micropython is the board's whole firmware inside MicroPython (one relay
    # step per wait), logging what --runtime board logs on CPython (more: test_hil_board)
    need_micropython()
    import host.board_relay as br

    steps = []
    real_step = br.MicroPythonBoard.step

    def counting_step(self, *a, **kw):
        steps.append(a[0])
        return real_step(self, *a, **kw)

    monkeypatch.setattr(br.MicroPythonBoard, "step", counting_step)
    from hil.board_run import run_board_lockstep

    with pytest.raises(ValueError, match="board_run"):
        run(tmp_path, "refused", duration_s=0.5, runtime="micropython")
    board, s_board = run_board_lockstep(Scenario(duration_s=0.5, runtime="board"), folder=str(tmp_path / "b"))
    assert steps == []
    folder, summary = run_board_lockstep(Scenario(duration_s=0.5, runtime="micropython"), folder=str(tmp_path / "m"))
    assert len(steps) > 500  # start-up and 501 control ticks, each a step inside MicroPython
    assert summary["runtime"] == "micropython" and s_board["runtime"] == "board"
    for name in ("ticks.csv", "can.log", "brake_link.log", "plant.csv"):
        assert _bytes(board, name) == _bytes(folder, name), name


# -- crash safety -----------------------------------------------------------------------
class Boom(RuntimeError):
    pass


def _fail_after(monkeypatch, module, cls_name, name, t_of, t_fail_s, exc):
    """Make ``name`` of the ``cls_name`` objects that ``module`` builds raise ``exc`` once
    ``t_of(self, args)`` (virtual s) passes t_fail_s. A subclass put in the module's
    name, not a patch of the class: a compiled copy (sim_plant/accel.py) may make the
    class an extension type, whose methods cannot be replaced."""
    real_cls = getattr(module, cls_name)
    real = getattr(real_cls, name)

    raised = []  # the objects whose method raised

    def failing(self, *a, **kw):
        if t_of(self, a) > t_fail_s:
            raised.append(self)
            raise exc
        return real(self, *a, **kw)

    monkeypatch.setattr(module, cls_name, type("Failing" + cls_name, (real_cls,), {name: failing}))
    return raised


@pytest.mark.parametrize("target, exc", [
    ("plant", Boom("plant exploded")),
    ("drive", KeyboardInterrupt()),
], ids=["plant-raises", "ctrl-c-in-drive-emulator"])
def test_a_run_that_fails_midway_leaves_a_readable_folder(tmp_path, monkeypatch, target, exc):
    import hil.robot

    # start-up takes ~0.2 s of virtual time: fail ~0.6 s into the run
    if target == "plant":
        raised = _fail_after(monkeypatch, hil.robot, "Plant", "advance", lambda self, a: self.t_s, 0.8, exc)
    else:
        raised = _fail_after(monkeypatch, hil.robot, "Epos2Emulator", "advance", lambda self, a: a[0], 0.8, exc)
    folder = str(tmp_path / "crash")
    with pytest.raises(type(exc)):
        run_lockstep(Scenario(duration_s=2.0), folder=folder, progress=False, plots=False)
    rows = read_csv(os.path.join(folder, "ticks.csv"))
    assert 300 < len(rows) < 2000
    for k, r in enumerate(rows):  # every row complete and in order up to the failure
        assert len(r) == len(TICK_COLUMNS) and None not in r.values()
        assert round(float(r["t_s"]) * 1e6) == k * PERIOD_US
    plant = read_csv(os.path.join(folder, "plant.csv"))
    assert plant and all(None not in r.values() for r in plant)
    events = read_events(folder)
    assert events[-1]["kind"] == "aborted"
    assert type(exc).__name__ in events[-1]["error"]
    assert events[-1]["t_s"] == pytest.approx(float(rows[-1]["t_s"]), abs=2e-3)
    msgs = list(can.LogReader(os.path.join(folder, "can.log")))  # every line replays
    assert msgs[-1].timestamp * 1e6 >= start_offset_us(folder) + 300000
    brake_frames(folder)  # parses
    assert not os.path.exists(os.path.join(folder, "summary.json"))  # absent, never half-written
    assert not os.path.exists(os.path.join(folder, "summary.json.tmp"))
    assert len(raised) == 1  # the failure came from the part the test made fail, once


# -- physics plausibility --------------------------------------------------------------
@pytest.fixture(scope="module")
def observed_run(tmp_path_factory):
    """A default 3 s run whose plant is observed after every advance (one per 1 ms
    drive substep): CoM height, body angle, energy and cumulative motor work."""
    folder = str(tmp_path_factory.mktemp("hil_physics") / "run")
    os.makedirs(folder)
    rig = LockstepRig(Scenario(duration_s=DURATION_S), folder)
    plant = rig.plant
    real_advance = plant.advance
    samples = []

    def observed(dt_s, torque_Nm):
        real_advance(dt_s, torque_Nm)
        samples.append((plant.t_s, plant.y, plant.phi, plant.energy_J(), plant.motor_work_J, plant.gap_m))

    plant.advance = observed
    e0 = plant.energy_J()
    w0 = plant.motor_work_J
    try:
        summary, _ = rig.run()
    finally:
        rig.close()
    return rig, samples, e0, w0, summary


def test_com_never_below_the_feet_rest_height(observed_run):
    rig, samples, _, _, _ = observed_run
    p = rig.plant
    rest_y = p.ground_height_m(p.shape.rest_angle_rad)
    assert rest_y == pytest.approx(p.params.R_m - p.params.a_m, abs=1e-9)  # disc: R - a
    assert min(s[1] for s in samples) >= rest_y - 1e-6
    # and the foot never sinks into the ground at any angle
    assert min(s[5] for s in samples) >= -1e-6
    assert max(s[1] for s in samples) > rest_y + 0.01  # it does leave the ground


def test_energy_is_bounded_by_the_motor_work(observed_run):
    _, samples, e0, w0, _ = observed_run
    # contact (eps = 0) and the brake only dissipate: E(t) - E0 <= motor work so far
    worst = max(e - e0 - (w - w0) for _, _, _, e, w, _ in samples)
    assert worst <= 1e-3
    assert all(math.isfinite(s[3]) for s in samples)
    # never below the resting potential energy (E0: at rest, CoM at R - a)
    assert min(s[3] for s in samples) >= e0 - 1e-6
    # no runaway: the gait's peak energy in the second half stays near the first half's
    half = samples[-1][0] / 2
    first = max(s[3] for s in samples if s[0] < half) - e0
    second = max(s[3] for s in samples if s[0] >= half) - e0
    assert 0.5 < first < 10.0  # J: the flywheel charged, nothing absurd
    assert second < 1.5 * first


def test_transferred_impulse_per_hop_within_20_percent_of_the_limit(observed_run, default_run):
    _, _, _, _, summary = observed_run
    limit = summary["impulse_limit_Nms"]
    assert summary["hops"] >= 2
    for v in summary["hop_impulses_Nms"]:
        assert abs(v - limit) <= 0.2 * limit
    # the observer changed nothing
    assert summary["hop_impulses_Nms"] == default_run[1]["hop_impulses_Nms"]


def test_a_run_that_fails_while_wiring_still_records_the_abort(tmp_path, monkeypatch):
    """Regression: the rig used to open its logs before the recorder, outside the try
    block, so a refused controller left no events.jsonl and two logs open."""
    import hil.lockstep as ls

    class Refused(RuntimeError):
        pass

    def refusing(cfg):
        raise Refused("controller refused its configuration")

    monkeypatch.setattr(ls, "HopController", refusing)
    folder = str(tmp_path / "wiring")
    with pytest.raises(Refused):
        run_lockstep(Scenario(duration_s=0.5), folder=folder, progress=False, plots=False)
    events = read_events(folder)
    assert events and events[-1]["kind"] == "aborted" and "Refused" in events[-1]["error"]


def test_python_can_virtual_interface_gives_the_same_run(default_run, tmp_path):
    """The in-process lock-step pair is only a faster python-can bus: the run over
    python-can's own 'virtual' interface must be frame for frame the same."""
    folder, _ = run(tmp_path, "virtual", duration_s=DURATION_S, can_interface="virtual")
    for name in ("ticks.csv", "can.log", "plant.csv"):
        assert _bytes(default_run[0], name) == _bytes(folder, name), name


def test_a_killed_run_keeps_its_logs_up_to_the_last_flush(tmp_path):
    """SIGKILL (no cleanup at all): the log writer process still writes what the harness
    had handed it, every 100 ticks, and every line of it parses."""
    import signal
    import subprocess
    import sys
    import time

    out = str(tmp_path / "runs")
    env = dict(os.environ, PYTHONPATH=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    p = subprocess.Popen([sys.executable, "-m", "robbit.cli", "hil", "--duration-s", "60", "--no-plots", "--out", out],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        deadline = time.monotonic() + 60
        ticks = None
        while time.monotonic() < deadline:  # wait for ~1 s of virtual time on disk
            folders = os.listdir(out) if os.path.isdir(out) else []
            if folders:
                ticks = os.path.join(out, folders[0], "ticks.csv")
                if os.path.exists(ticks) and os.path.getsize(ticks) > 40000:
                    break
            time.sleep(0.02)
        else:
            pytest.fail("the run did not start writing ticks.csv")
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait()
    folder = os.path.dirname(ticks)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:  # the orphaned writer drains its pipe, then closes
        rows = read_csv(os.path.join(folder, "ticks.csv"))
        time.sleep(0.2)
        if len(read_csv(os.path.join(folder, "ticks.csv"))) == len(rows):
            break
    assert len(rows) >= 500 and len(rows) % 100 == 1  # whole flushes: ticks 0..100k
    for k, r in enumerate(rows):
        assert len(r) == len(TICK_COLUMNS) and None not in r.values()
        assert round(float(r["t_s"]) * 1e6) == k * PERIOD_US
    msgs = list(can.LogReader(os.path.join(folder, "can.log")))  # every line replays
    assert msgs[-1].timestamp * 1e6 >= start_offset_us(folder) + (len(rows) - 2) * PERIOD_US
    plant = read_csv(os.path.join(folder, "plant.csv"))
    assert plant and all(None not in r.values() for r in plant)
    assert not os.path.exists(os.path.join(folder, "summary.json"))
