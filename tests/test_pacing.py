"""host/pacing.py and the real-time runner's pacing (host/realtime.py): the spin learned
from the wake-up lateness and capped well below the kernel's real-time throttling, no
burst of back-to-back ticks after a stall, the cyclic collector only in slack time."""

import gc
import os
import time
import weakref

from host.pacing import BIN_US, SlackCollector, SpinLearner
from host.realtime import REANCHOR_FRACTION, run_realtime
from host.sched import rt_throttle


def _learn(learner, samples_us):
    for s in samples_us:
        learner.note(int(s * 1000))
        learner.note_work(20_000)


def test_spin_is_the_learned_p999_plus_margin():
    sl = SpinLearner(1000, quantile=0.999, margin_us=50, window=5000)
    _learn(sl, [60] * 100)
    assert sl.spin_us == sl.cap_us == 500 - 20  # cautious until it has learned
    # 60 us mostly, one wake-up in 500 at 150 us: p99.9 is in the 150 us bin
    _learn(sl, [150 if i % 500 == 0 else 60 for i in range(4000)])
    assert sl.lateness_us == 150 + BIN_US and not sl.beyond_cap
    assert sl.spin_us == sl.lateness_us + 50


def test_spin_follows_a_load_that_goes_away():
    sl = SpinLearner(1000, window=1000)
    _learn(sl, [300] * 3000)
    loaded = sl.spin_us
    _learn(sl, [40] * 1000)
    assert sl.spin_us == loaded  # a tail is not forgotten at once
    _learn(sl, [40] * 12000)  # the histogram forgets by halving every window
    assert sl.spin_us < loaded and sl.spin_us <= 40 + BIN_US + 50


def test_a_tail_beyond_reach_spins_at_the_cap_and_the_cap_leaves_room_for_the_tick():
    sl = SpinLearner(1000, cpu_ceiling=0.5, window=1000)
    for i in range(3000):
        sl.note(5_000_000 if i % 100 == 0 else 80_000)  # 1 % of wake-ups 5 ms late (a stalled vCPU)
        sl.note_work(200_000)  # a 200 us tick
    assert sl.beyond_cap
    assert sl.cap_us == 500 - 200 and sl.spin_us == sl.cap_us  # spin + tick = half a CPU


def test_one_stretched_tick_does_not_take_the_spin_away():
    sl = SpinLearner(1000, window=1000)
    for i in range(3000):
        sl.note(80_000)
        sl.note_work(9_000_000 if i == 1500 else 30_000)  # one tick stalled 9 ms
    assert sl.cap_us >= 500 - 30 - 10


class _StallingLoop:
    def __init__(self, stall_at, stall_s):
        self.t = []
        self.stall_at = stall_at
        self.stall_s = stall_s
        self.gc_on = []

    def begin(self):
        pass

    def tick(self):
        self.t.append(time.monotonic_ns())
        self.gc_on.append(gc.isenabled())
        if len(self.t) == self.stall_at:
            time.sleep(self.stall_s)

    def safe(self):
        pass


def test_after_a_stall_the_schedule_moves_on_without_a_burst_of_ticks():
    period_us = 1000
    loop = _StallingLoop(100, 0.006)
    stats = run_realtime(loop, period_us, duration_s=0.3)
    errors_us = stats.errors_us  # the runner's own tick-to-tick period errors
    assert max(errors_us) > 5000  # the stall
    # catching up would tick ~6 times back to back (errors near -1000 us); a tick is
    # never earlier than its deadline, and that is a period after a tick late by more
    # than a quarter period
    assert min(errors_us) >= -period_us / REANCHOR_FRACTION, min(errors_us)
    assert stats.loop["missed_deadlines"] >= 5


def test_the_loop_stays_well_below_the_rt_throttle_and_says_what_it_spun():
    granted = False
    try:  # the learned spin is for a real-time thread (root here; elsewhere the fixed one)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        granted = True
    except OSError:
        pass
    try:
        stats = run_realtime(_StallingLoop(0, 0), 1000, duration_s=0.5)
    finally:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    lp = stats.loop
    if granted:
        assert lp["learned"] and 0 < lp["spin_us"] <= lp["spin_cap_us"] <= 500
    else:
        assert not lp["learned"] and lp["spin_us"] == 100
    assert 0 <= lp["spin_share"] <= lp["cpu_share"] <= 0.6
    assert lp["cpu_share"] < (rt_throttle()["rt_share_limit"] or 1.0)


def test_gc_is_off_in_the_ticks_and_collects_cycles_in_the_slack():
    class Node:
        pass

    refs = []

    class CyclingLoop(_StallingLoop):
        def tick(self):
            super().tick()
            for _ in range(100):  # cycles reference counting cannot free
                a, b = Node(), Node()
                a.b, b.a = b, a
                refs.append(weakref.ref(a))

    was = gc.isenabled()
    loop = CyclingLoop(0, 0)
    stats = run_realtime(loop, 1000, duration_s=0.5)
    assert not any(loop.gc_on)  # never in a tick
    assert gc.isenabled() == was
    assert stats.loop["gc_in_slack"] >= 10
    made = len(refs)
    dead = sum(1 for r in refs if r() is None)
    assert dead >= made - 5000, (dead, made)  # at most the last ticks' cycles wait for the end


def test_slack_collector_waits_for_slack():
    c = SlackCollector(threshold=0, min_slack_ns=300_000)
    c.begin()
    try:
        assert c.maybe_collect(100_000) == 0 and c.collections == 0
        assert c.maybe_collect(1_000_000) > 0 and c.collections == 1
    finally:
        c.end()


def test_rt_throttle_is_what_the_kernel_says(tmp_path):
    got = rt_throttle()
    with open("/proc/sys/kernel/sched_rt_runtime_us") as f:
        assert got["sched_rt_runtime_us"] == int(f.read())
    with open("/proc/sys/kernel/sched_rt_period_us") as f:
        assert got["sched_rt_period_us"] == int(f.read())
    (tmp_path / "sched_rt_runtime_us").write_text("-1\n")
    (tmp_path / "sched_rt_period_us").write_text("1000000\n")
    assert rt_throttle(str(tmp_path))["rt_share_limit"] is None  # -1: not throttled
    (tmp_path / "sched_rt_runtime_us").write_text("950000\n")
    assert rt_throttle(str(tmp_path))["rt_share_limit"] == 0.95
    assert rt_throttle(os.path.join(str(tmp_path), "none"))["rt_share_limit"] is None


def test_a_tick_that_leaves_no_time_to_sleep_still_sets_the_cap():
    sl = SpinLearner(1000, cpu_ceiling=0.5)
    assert sl.spin_us <= 250  # before anything is known: half the ceiling
    for _ in range(30):
        sl.note_work(600_000)  # 600 us ticks: the loop never sleeps, note() never runs
    assert sl.spin_us == sl.min_us  # the tick alone is over the ceiling: no spin on top


def test_a_thread_without_real_time_scheduling_keeps_a_short_fixed_spin():
    import subprocess
    import sys

    code = ("import json; from host.realtime import run_realtime\n"
            "class L:\n def begin(self): pass\n def tick(self): pass\n def safe(self): pass\n"
            "print(json.dumps(run_realtime(L(), 1000, duration_s=0.2).loop))")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=True)
    loop = __import__("json").loads(out.stdout)
    if os.sched_getscheduler(0) == os.SCHED_OTHER:  # the child inherits the policy
        assert loop["learned"] is False and loop["spin_us"] == 100
