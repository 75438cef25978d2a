"""MicroPython on the emulated Cortex-M (host/mcu_runtime.py): it boots, answers over
the raw REPL and the call loop, cleans QEMU up, and counts instructions
deterministically (-icount shift=0)."""

from __future__ import annotations

import json

import pytest

from host.micropython_runtime import MicroPythonError
from tests.support.need import need_mcu

STEPS = 40  # board steps of the brake-wait phase compared between two boots


def _session(machine="mps2-an385"):
    need_mcu(machine)
    from host.mcu_runtime import McuSession

    return McuSession(machine, timeout_s=30.0)


@pytest.mark.parametrize("machine", ["mps2-an385", "mps2-an500"])
def test_boots_answers_and_stops(machine):
    with _session(machine) as s:
        assert s.version.startswith("1.29.")
        assert 100_000 < s.heap_free_at_boot < 200_000
        assert s.exec("print(6 * 7)\n") == "42\n"
        s.exec("def echo(x):\n    return x\ndef add(*v):\n    return ' '.join([str(a) for a in v])\n")
        assert s.call("echo", "a b c") == "a b c"
        assert s.call_ints("add", [1, -2, 300000]) == [1, -2, 300000]
        assert s.exec("print(1)\n") == "1\n"  # back to the raw REPL after calls
        with pytest.raises(MicroPythonError, match="ZeroDivisionError"):
            s.exec("1 // 0\n")
        with pytest.raises(MicroPythonError, match="KeyError"):
            s.call("no_such_function")
        assert s.call("echo", "still here") == "still here"
        proc = s._proc
    assert proc.poll() is not None  # QEMU is gone


def test_cleans_up_on_an_exception():
    with pytest.raises(RuntimeError):
        with _session() as s:
            proc = s._proc
            raise RuntimeError("the caller fails")
    assert proc.poll() is not None


def test_missing_image_names_the_path(tmp_path, monkeypatch):
    from host import mcu_image as M

    monkeypatch.setenv("ROBBIT_MCU_IMAGES", str(tmp_path))
    with pytest.raises(M.McuUnavailable, match=str(tmp_path)):
        M.find_image("mps2-an385")
    with pytest.raises(ValueError):
        M.find_image("pyboard")


def test_images_beside_the_checkout_or_its_main_checkout(tmp_path):
    from host import mcu_image as M

    main = tmp_path / "main"
    wt = tmp_path / "wt" / "x"
    (main / ".git" / "worktrees" / "x").mkdir(parents=True)
    wt.mkdir(parents=True)
    (wt / ".git").write_text("gitdir: %s\n" % (main / ".git" / "worktrees" / "x"))
    assert M.image_dir(main) == tmp_path / "shared" / "mcu"
    assert M.image_dir(wt) == tmp_path / "shared" / "mcu"  # none beside the worktree


def _board_costs():
    """Per-step cost (virtual us) of the board firmware waiting for the brake's READY."""
    with _session() as s:
        s.exec("import gc\ngc.collect()\nimport firmware.board.relay\ngc.collect()\n")  # as hil/board_run.py
        s.exec("import json\nfrom firmware.board.relay import BoardSession\n"
               "bs = BoardSession(json.loads(%r), 0, None)\n"
               "def step(*v):\n    return bs.step(v)\n" % json.dumps(None))
        costs = []
        for i in range(STEPS):
            reply = s.call_ints("step", [i * 1000, 0, 0, 0, 0])
            costs.append(reply[3])  # alive deadline alloc cost ...
        return costs, s.request_cost_us[:]


def test_instruction_counts_are_deterministic():
    """Two boots, the same steps: the same counts to the clock's resolution. The guest
    reads whole microseconds (1000 instructions) and where a step starts within one
    depends on how long the guest idled waiting for the host, so a reading may differ
    by that one unit, never more."""
    first, first_requests = _board_costs()
    second, second_requests = _board_costs()
    assert min(first) > 5  # thousands of instructions per step (the allocation count outside)
    assert max(abs(a - b) for a, b in zip(first, second)) <= 1
    assert max(abs(a - b) for a, b in zip(first_requests, second_requests)) <= 1
    assert abs(sum(first) - sum(second)) <= len(first) // 4
