"""Issue 28.9: a real-time run ended by Ctrl-C has no summary.json; its events.jsonl
says why, with an ``aborted`` event, as a lock-step run's does. The devices and the
controller are stand-ins here (the plant loop is interrupted before it steps)."""

import json
import os

import pytest

from hil import realtime
from hil.realtime import RealtimeHil, run_realtime_hil
from hil.scenario import Scenario
from host.recording import RunRecorder


class _Board:
    error = None  # the brake board ran to the end


class _Devices:
    brake = _Board()
    closed = False

    def close(self):
        self.closed = True


def test_ctrl_c_in_a_realtime_run_leaves_an_aborted_event(tmp_path, monkeypatch):
    devices = _Devices()

    def start(self):
        self.devices = devices
        self.rec = RunRecorder(self.folder)

    def serve(self):
        raise KeyboardInterrupt

    monkeypatch.setattr(RealtimeHil, "start", start)
    monkeypatch.setattr(RealtimeHil, "serve", serve)
    monkeypatch.setattr(realtime, "drop_realtime", lambda: None)
    folder = str(tmp_path / "run")
    with pytest.raises(KeyboardInterrupt):
        run_realtime_hil(Scenario(duration_s=1.0), folder=folder, plots=False)
    with open(os.path.join(folder, "events.jsonl")) as f:
        events = [json.loads(line) for line in f]
    assert events[-1]["kind"] == "aborted"
    assert events[-1]["error"] == "KeyboardInterrupt: interrupted (Ctrl-C)"
    assert devices.closed and not os.path.exists(os.path.join(folder, "summary.json"))
