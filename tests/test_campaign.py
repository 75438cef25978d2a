"""robbit campaign's state machine without devices: the plan (lists, START:STOP:COUNT,
the seeded shuffle, plan.json), the state file (atomic saves, resume), the runner's
answers (Enter, s, r, q, a fault and its retry, Ctrl-C) and the report's rows."""

from __future__ import annotations

import json
import os

import pytest

from hil.campaign.plan import PlanEntry, PlanError, make_plan, parse_axis, read_plan, write_plan
from hil.campaign.runner import CampaignRunner
from hil.campaign.state import CampaignState, StateError


def test_an_axis_is_a_list_or_a_span():
    assert parse_axis("0.1,0.2,0.3", "--motor-torque-Nm", "Nm", 0.001, 10) == [0.1, 0.2, 0.3]
    assert parse_axis("0.04:0.07:3", "--impulse-limit-Nms", "Nms", 0.0001, 1) == [0.04, 0.055, 0.07]
    assert parse_axis("0.2:0.2:1", "--x", "Nm", 0, 1) == [0.2]
    assert parse_axis("0.1,0.1,0.2", "--x", "Nm", 0, 1) == [0.1, 0.2]  # a repeat is run once


@pytest.mark.parametrize("text, words", [
    ("0.1,abc", "as a list (0.1,0.2,0.3) or START:STOP:COUNT"),
    ("0.1:0.3", "START:STOP:COUNT"),
    ("0.1:0.3:0", "START:STOP:COUNT"),
    ("0.1,20", "20 Nm is outside [0.001, 10] Nm"),
    ("", "is empty"),
])
def test_a_bad_axis_is_named_with_the_fix(text, words):
    with pytest.raises(PlanError) as e:
        parse_axis(text, "--motor-torque-Nm", "Nm", 0.001, 10)
    assert "--motor-torque-Nm" in str(e.value) and words in str(e.value)


def test_the_plan_has_every_pair_once_in_an_order_the_seed_names():
    a = make_plan([0.1, 0.2, 0.3], [0.04, 0.055, 0.07], seed=1)
    assert sorted((e.motor_torque_Nm, e.impulse_limit_Nms) for e in a) == [
        (t, d) for t in (0.1, 0.2, 0.3) for d in (0.04, 0.055, 0.07)]
    assert [e.run for e in a] == list(range(1, 10))
    assert a == make_plan([0.1, 0.2, 0.3], [0.04, 0.055, 0.07], seed=1)
    assert a != make_plan([0.1, 0.2, 0.3], [0.04, 0.055, 0.07], seed=2)
    unshuffled = [(t, d) for t in (0.1, 0.2, 0.3) for d in (0.04, 0.055, 0.07)]
    assert [(e.motor_torque_Nm, e.impulse_limit_Nms) for e in a] != unshuffled


def test_plan_json_reads_back(tmp_path):
    plan = make_plan([0.1, 0.2], [0.05], seed=3)
    write_plan(str(tmp_path), plan, {"seed": 3, "duration_s": 6.0})
    back, meta = read_plan(str(tmp_path))
    assert back == plan and meta["seed"] == 3 and meta["duration_s"] == 6.0
    with pytest.raises(PlanError, match="not a campaign folder; start one with robbit campaign run"):
        read_plan(str(tmp_path / "nothing"))


def _plan():
    return [PlanEntry(1, 0.1, 0.04), PlanEntry(2, 0.2, 0.055), PlanEntry(3, 0.3, 0.07)]


def test_the_state_is_saved_after_every_change_and_resume_repeats_nothing_finished(tmp_path):
    s = CampaignState(str(tmp_path), _plan())
    s.record(1, {"status": "done", "folder": "runs/001"})
    s.record(2, {"status": "faulted", "folder": "runs/002", "fault": "brake link: no ack"})
    again = CampaignState.load(str(tmp_path), _plan())  # what a new process reads
    assert again.status(1) == "done" and again.status(2) == "faulted" and again.last_run == 2
    assert again.next_entry().run == 2  # the faulted run is not finished
    again.skip(2)
    assert CampaignState.load(str(tmp_path), _plan()).next_entry().run == 3
    assert not [f for f in os.listdir(tmp_path) if f != "state.json"]  # no temporary file left behind


def test_a_state_file_of_another_plan_is_refused(tmp_path):
    s = CampaignState(str(tmp_path), _plan())
    s.record(3, {"status": "done", "folder": "runs/003"})
    with pytest.raises(StateError, match="does not match"):
        CampaignState.load(str(tmp_path), _plan()[:2])
    (tmp_path / "state.json").write_text("{broken")
    with pytest.raises(StateError, match="cannot be read"):
        CampaignState.load(str(tmp_path), _plan())


class Script:
    """The operator's answers and the runs' outcomes, in order."""

    def __init__(self, answers, outcomes):
        self.answers = list(answers)
        self.outcomes = list(outcomes)
        self.ran = []
        self.said = []
        self.prompts = []

    def ask(self, text):
        self.prompts.append(text)
        a = self.answers.pop(0)
        if isinstance(a, BaseException):
            raise a
        return a

    def run_one(self, entry):
        self.ran.append(entry.run)
        status = self.outcomes.pop(0)
        return {"status": status, "folder": "runs/%d_%d" % (entry.run, len(self.ran)),
                "fault": "brake link: no ack" if status == "faulted" else None}


def test_a_fault_is_recorded_and_the_operator_runs_it_again_then_skips_r_and_stops(tmp_path):
    s = CampaignState(str(tmp_path), _plan())
    sc = Script(["", "", "x", "r", "q"], ["faulted", "done", "done"])
    assert CampaignRunner(s, sc.ask, sc.run_one, sc.said.append).go() == "stopped"
    assert sc.ran == [1, 1, 1]  # faulted, run again, then r: the last one again
    assert "it faulted last time (brake link: no ack)" in sc.prompts[1]
    assert any("none of the answers" in t for t in sc.said)
    back = CampaignState.load(str(tmp_path), _plan())
    assert [a["status"] for a in back.runs[1]["attempts"]] == ["faulted", "done", "done"]
    assert back.stopped == "stopped by the operator before run 2"


def test_ctrl_c_in_a_run_then_resume_goes_on_with_it_and_repeats_none(tmp_path):
    s = CampaignState(str(tmp_path), _plan())
    sc = Script(["", "", ""], ["done", "interrupted"])
    assert CampaignRunner(s, sc.ask, sc.run_one, sc.said.append).go() == "interrupted"
    back = CampaignState.load(str(tmp_path), _plan())
    assert back.stopped == "interrupted in run 2"
    sc2 = Script(["", "s"], ["done"])
    assert CampaignRunner(back, sc2.ask, sc2.run_one, sc2.said.append).go() == "finished"
    assert sc2.ran == [2]  # run 1 is not repeated; run 3 skipped
    assert CampaignState.load(str(tmp_path), _plan()).counts()["done"] == 2


def test_ctrl_c_at_the_prompt_saves_the_state_and_is_raised(tmp_path):
    s = CampaignState(str(tmp_path), _plan())
    sc = Script(["", KeyboardInterrupt()], ["done"])
    with pytest.raises(KeyboardInterrupt):
        CampaignRunner(s, sc.ask, sc.run_one, sc.said.append).go()
    with open(tmp_path / "state.json") as f:
        data = json.load(f)
    assert data["stopped"] == "interrupted at the prompt of run 2" and data["runs"]["1"]["status"] == "done"


def test_r_before_any_run_says_there_is_none(tmp_path):
    s = CampaignState(str(tmp_path), _plan()[:1])
    sc = Script(["r", ""], ["done"])
    assert CampaignRunner(s, sc.ask, sc.run_one, sc.said.append).go() == "finished"
    assert sc.said[0].startswith("no run yet to run again")


def test_the_report_rows_fall_back_to_the_model_and_keep_every_attempt(tmp_path):
    from hil.campaign.report import KEYS, attempt_rows, table_lines, write_tables

    s = CampaignState(str(tmp_path), _plan())
    s.record(1, {"status": "faulted", "folder": "runs/a", "fault": "brake link: no ack", "hops": 1})
    s.record(1, {"status": "done", "folder": "runs/b", "hops": 12, "gait_period_s": 0.4,
                 "tracking": {"take": "T1.csv", "mean_speed_m_per_s": 0.3, "impulse_per_distance_Ns": 0.5,
                              "residual_ms": 1.0}})
    s.record(2, {"status": "done", "folder": "runs/c", "hops": 10, "gait_period_s": 0.3, "tracking": None})
    rows = attempt_rows(s, {2: {"mean_speed_m_per_s": 0.25, "impulse_per_distance_Ns": 0.6}}, None)
    assert [(r["run"], r["attempt"], r["speed_source"], r["fault"]) for r in rows] == [
        (1, 1, "model", "brake link: no ack"), (1, 2, "tracking", None), (2, 1, "model", None)]
    assert rows[1]["mean_speed_m_per_s"] == 0.3 and rows[2]["mean_speed_m_per_s"] == 0.25
    write_tables(str(tmp_path), rows)
    with open(tmp_path / "campaign.json") as f:
        assert set(json.load(f)[0]) == set(KEYS)
    assert (tmp_path / "campaign.csv").read_text().splitlines()[0] == ",".join(KEYS)
    assert "brake link: no ack" in "\n".join(table_lines(rows))


class FakeRobot:
    """What RigTakes reads of a hil.robot.SimulatedRobot: the drive's state, the plant's
    pose, the board's servo target; put_at_rest counted."""

    class drive:
        state = 0

    class plant:
        x = y = phi = 0.0

    class brake:
        release_commanded = True

    rests = 0

    def put_at_rest(self):
        self.rests += 1
        self.plant.x = 0.0


def test_the_rig_writes_a_take_per_enabled_span_and_puts_the_plant_at_rest(tmp_path):
    from analysis.tracking.motive import read_motive_csv
    from firmware.epos2 import cia402
    from hil.rig_takes import RigTakes

    robot = FakeRobot()
    robot.plant.x = 0.7  # where the last run left it
    takes = RigTakes(robot, str(tmp_path))
    events = []
    for k in range(2000):  # 2 s at 1 kHz: disabled, enabled 0.2..1.2 s, disabled
        now = k * 1e-3
        robot.drive.state = cia402.OPERATION_ENABLED if 200 <= k < 1200 else cia402.SWITCH_ON_DISABLED
        robot.plant.x = 0.5 * (now - 0.2) if robot.drive.state == cia402.OPERATION_ENABLED else robot.plant.x
        robot.brake.release_commanded = not (600 <= k < 650)
        events += takes.step(now)
    takes.close()
    assert robot.rests == 1
    assert [kind for kind, _ in events] == ["take", "take"]
    assert "back at rest on the start mark" in events[0][1]
    (path,) = [str(p) for p in tmp_path.glob("*.csv")]
    take = read_motive_csv(path)
    assert take.rate_hz == 250.0 and abs(len(take.t_s) - 250) <= 1
    assert abs(take.x_m[125] - 0.5 * take.t_s[125]) < 1e-3  # the pose at 250 Hz from the 1 kHz steps
    with open(path[:-4] + ".truth.json") as f:
        assert json.load(f)["engage_commanded_s"] == [0.4]
