"""CPython and MicroPython take identical decisions, tick by tick.

The same script file (tests/firmware/scenario.py: stand-in plant, noise, clock
wrap-around, stale and drive faults, stop, resets) runs under both interpreters and
prints one line per tick; the traces must be equal line for line.
"""

import os
import subprocess
import sys
from pathlib import Path

from firmware.states import BRAKE, CHARGE, FAULT, FAULT_DRIVE, FAULT_STALE, FLIGHT, STOP
from host import micropython_runtime as mpr
from tests.support.need import need_micropython

REPO = Path(__file__).resolve().parent.parent
SCENARIO = REPO / "tests" / "firmware" / "scenario.py"
MOUNTS = (("firmware", "/firmware"), ("tests/firmware", "/tests/firmware"))


def _cpython_trace():
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run([sys.executable, str(SCENARIO)], capture_output=True, text=True, env=env,
                          cwd=str(REPO), timeout=60)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.splitlines()


def _micropython_trace():
    need_micropython()
    res = mpr.run_script(SCENARIO, timeout_s=50.0, mounts=MOUNTS)
    assert res.returncode == 0, res.stderr
    return res.stdout.splitlines()


def test_tick_records_identical_in_both_runtimes():
    from tests.firmware.scenario import N_TICKS

    cp = _cpython_trace()
    mp = _micropython_trace()
    assert len(cp) == N_TICKS, "CPython trace has %d lines" % len(cp)
    for k in range(min(len(cp), len(mp))):
        assert cp[k] == mp[k], "first difference at tick %d:\n CPython     %s\n MicroPython %s" % (k, cp[k], mp[k])
    assert len(mp) == len(cp), "MicroPython trace has %d lines, CPython %d" % (len(mp), len(cp))

    # The identity is only worth something if the trace exercised the hard cases.
    rows = [[int(v) for v in ln.split()] for ln in cp]
    t_us = [r[1] for r in rows]
    assert sum(1 for a, b in zip(t_us, t_us[1:]) if b < a) == 1  # the clock wrapped once
    states = set(r[2] for r in rows)
    assert {CHARGE, BRAKE, FLIGHT, FAULT, STOP} <= states
    faults = set(r[9] for r in rows)
    assert FAULT_STALE in faults and FAULT_DRIVE in faults
    assert any(r[3] < 0 for r in rows)  # noise around zero: negative speeds, floor shifts
    assert rows[-1][10] >= 10  # hops
    assert rows[-1][2] in (CHARGE, BRAKE, FLIGHT)  # running again after the last reset
