"""firmware/tick_log.py: the board's allocation-free tick recorder (plain asserts, both runtimes)."""

from firmware.controller import TickRecord
from firmware.tick_log import FIELDS, TickLog

try:
    from gc import collect, mem_alloc
except ImportError:  # CPython
    mem_alloc = None


def _rec(t):
    r = TickRecord()
    r.t_us = t
    r.state = 2
    r.velocity_rpm = -t
    r.statusword = 0x237
    r.motor_torque_uNm = 160000
    r.current_mA = 1234
    r.brake = 1
    r.impulse_uNms = 59000
    r.fault = 0
    return r


def test_rows_hold_the_nine_fields_in_order():
    log = TickLog(4)
    log.append(_rec(1000))
    assert log.n == 1 and len(FIELDS) == 9
    assert log.row(0) == [1000, 2, -1000, 0x237, 160000, 1234, 1, 59000, 0]


def test_a_full_log_keeps_the_newest_and_counts_the_lost():
    log = TickLog(3)
    for t in range(5):
        log.append(_rec(t))
    assert [log.row(i)[0] for i in range(log.n)] == [2, 3, 4]
    assert log.overwritten == 2
    log.clear()
    assert log.n == 0
    log.append(_rec(9))
    assert log.row(0)[0] == 9


def test_capacity_is_checked():
    try:
        TickLog(0)
    except ValueError as e:
        assert "capacity" in str(e)
    else:
        raise AssertionError("TickLog(0) accepted")


def test_append_allocates_nothing():
    if mem_alloc is None:
        return
    log = TickLog(8)
    r = _rec(5)

    def run(n):
        k = 0
        while k < n:
            log.append(r)
            k += 1

    run(20)
    collect()
    a = mem_alloc()
    run(1000)
    assert mem_alloc() - a == 0
