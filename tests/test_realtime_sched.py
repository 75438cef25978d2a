"""host.sched.request_realtime: SCHED_FIFO and locked memory where the OS allows,
and a report of what was granted (timing.json), with how to grant it when refused.
Checked against the kernel's own view (/proc/<pid>/sched policy, VmLck)."""

import json
import os
import subprocess
import sys

import pytest

CHILD = r"""
import ctypes, json, os, sys
from host.sched import request_realtime  # imported first: nobody cannot read root's interpreter
if len(sys.argv) > 1:
    os.setgid(65534); os.setuid(65534)  # nobody: no CAP_SYS_NICE, rtprio limit 0
got = request_realtime(30)
with open("/proc/self/status") as f:
    got["VmLck_kB"] = int(next(l for l in f if l.startswith("VmLck")).split()[1])
with open("/proc/self/timerslack_ns") as f:
    got["kernel_timerslack_ns"] = int(f.read())
print(json.dumps(got))
"""


def _child(*args):
    r = subprocess.run([sys.executable, "-c", CHILD, *args], capture_output=True, text=True, timeout=60,
                       cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@pytest.mark.skipif(os.geteuid() != 0, reason="granting needs root or CAP_SYS_NICE; the refusal test runs anyway")
def test_granted_as_root_the_kernel_agrees():
    got = _child()
    assert got["policy"] == "SCHED_FIFO" and got["priority"] == 30 and got["errors"] == []
    assert got["memory_locked"] and got["VmLck_kB"] > 1000  # the interpreter's pages, locked
    assert "how_to_grant" not in got
    assert got["timer_slack_ns"] == got["kernel_timerslack_ns"]
    with open("/proc/sys/kernel/sched_rt_runtime_us") as f:
        assert got["rt_throttle"]["sched_rt_runtime_us"] == int(f.read())


def test_refused_without_the_rights_says_so_and_how_to_grant():
    if os.geteuid() != 0:
        got = _child()
    else:
        got = _child("drop")  # become nobody first
    assert got["policy"] == "SCHED_OTHER" and got["priority"] == 0
    assert any("SCHED_FIFO" in e for e in got["errors"])
    assert "rtprio" in got["how_to_grant"] and "PREEMPT_RT" in got["how_to_grant"]
    # a normal thread at least gets its wake-ups without the kernel's 50 us of slack
    assert got["timer_slack_ns"] == got["kernel_timerslack_ns"] == 1


SPAWNER = r"""
import json, os, subprocess, sys, threading
from host.sched import children_without_realtime, request_realtime
request_realtime(30, lock_memory=False)
probe = [sys.executable, "-c", "import os; print(os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)"]
seen = {}
def thread_policy():
    seen["thread_started_inside"] = os.sched_getscheduler(0)
with children_without_realtime():
    seen["inside"] = subprocess.run(probe, capture_output=True, text=True).stdout.split()
    t = threading.Thread(target=thread_policy); t.start(); t.join()
    seen["self_inside"] = os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK
seen["after"] = subprocess.run(probe, capture_output=True, text=True).stdout.split()
seen["self_after"] = os.sched_getscheduler(0)
print(json.dumps(seen))
"""


@pytest.mark.skipif(os.geteuid() != 0, reason="a real-time parent needs root or CAP_SYS_NICE")
def test_a_child_started_without_realtime_starts_normal_and_the_parent_keeps_its_own():
    r = subprocess.run([sys.executable, "-c", SPAWNER], capture_output=True, text=True, timeout=60,
                       cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    assert r.returncode == 0, r.stderr
    seen = json.loads(r.stdout)
    assert seen["inside"] == [str(os.SCHED_OTHER), "0"]  # robbit run asks for its own
    assert seen["thread_started_inside"] == os.SCHED_OTHER
    assert seen["self_inside"] == seen["self_after"] == os.SCHED_FIFO
    assert seen["after"] == [str(os.SCHED_FIFO), "30"]  # the usual inheritance outside the block
