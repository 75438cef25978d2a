"""benchmarks/trace_stalls.py reads the kernel's own trace text: these excerpts are
lines ftrace wrote on this machine (issue 16), cut down to the events that matter."""

import importlib.util
import os

import pytest

_PATH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks", "trace_stalls.py")
_spec = importlib.util.spec_from_file_location("trace_stalls", _PATH)
trace_stalls = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(trace_stalls)

# CPU 1 under the hog load: the harness (27388, SCHED_FIFO) sleeps for its 1 ms step and
# a hog runs; the next event on that CPU, the timer that wakes the harness, comes 9.5 ms
# later: no tick in between, the virtual CPU itself was not running
SILENT_CPU = """\
         python3-27296   [001] d.h.. 20917.650716: local_timer_entry: vector=236
         python3-27296   [001] dNh3. 20917.650718: sched_wakeup: comm=python pid=27388 prio=59 target_cpu=001
         python3-27296   [001] d..2. 20917.650726: sched_switch: prev_comm=python3 prev_pid=27296 prev_prio=120 prev_state=R ==> next_comm=python next_pid=27388 next_prio=59
          python-27388   [001] d..2. 20917.650812: sched_switch: prev_comm=python prev_pid=27388 prev_prio=59 prev_state=S ==> next_comm=python next_pid=26751 next_prio=120
          python-26751   [001] dNh.. 20917.660360: local_timer_entry: vector=236
          python-26751   [001] dNh.. 20917.660362: hrtimer_expire_entry: hrtimer=00000000b1fde908 function=hrtimer_wakeup now=20917660361143
          python-26751   [001] dNh3. 20917.660369: sched_wakeup: comm=python pid=27388 prio=59 target_cpu=001
          python-26751   [001] d..2. 20917.660399: sched_switch: prev_comm=python prev_pid=26751 prev_prio=120 prev_state=R ==> next_comm=python next_pid=27388 next_prio=59
"""

# a SCHED_FIFO task (28934) blocks reading an empty tty: its stack comes after another
# CPU's event, and the flush worker wakes it 69 us later
BLOCKED_READ = """\
          python-28934   [000] d..2. 21333.509306: sched_switch: prev_comm=python prev_pid=28934 prev_prio=59 prev_state=D ==> next_comm=bash next_pid=28966 next_prio=120
          python-28951   [001] d..2. 21333.509320: sched_switch: prev_comm=python prev_pid=28951 prev_prio=59 prev_state=S ==> next_comm=kworker/u8:1 next_pid=27613 next_prio=120
          python-28934   [000] d..2. 21333.509324: <stack trace>
 => trace_event_raw_event_sched_switch
 => __schedule
 => schedule
 => schedule_timeout
 => wait_for_completion
 => __flush_work
 => n_tty_read
 => tty_read
 => vfs_read
 => do_syscall_64
    kworker/u8:1-27613   [001] d..4. 21333.509357: sched_wakeup: comm=python pid=28934 prio=59 target_cpu=000
          python-28966   [000] d..2. 21333.509375: sched_switch: prev_comm=bash prev_pid=28966 prev_prio=120 prev_state=R ==> next_comm=python next_pid=28934 next_prio=59
"""


def test_a_cpu_without_even_a_timer_interrupt_is_a_silence():
    silences, waits, _ = trace_stalls.parse(SILENT_CPU.splitlines(True), 6.0)
    assert len(silences) == 1
    t, cpu, d, busy = silences[0]
    assert (t, cpu, busy) == (20917.650812, 1, "python/26751(p120)")
    assert d * 1e3 == pytest.approx(9.548, abs=1e-3)
    assert waits == []  # the harness was asleep, not waiting for a CPU
    assert trace_stalls.parse(SILENT_CPU.splitlines(True), 10.0)[0] == []  # under the threshold


def test_a_blocked_tty_read_is_found_by_its_stack_across_other_cpus_lines():
    waits = trace_stalls.blocked_waits(BLOCKED_READ.splitlines(True))
    assert list(waits) == [("python/28934", "n_tty_read")]  # not the generic __flush_work
    assert waits[("python/28934", "n_tty_read")][0] * 1e6 == pytest.approx(69, abs=1)
