"""The control tick with the lab's default supervision (the PC's heartbeat to the drive
every 10 ms) on a real MicroPython: still allocation-free, one heartbeat per 10 ticks."""

from host import micropython_runtime as mp
from tests.support.micropython_tick import TICK_SCRIPT
from tests.support.need import need_micropython


def test_tick_with_master_heartbeat_allocates_nothing_on_micropython():
    need_micropython()
    script = TICK_SCRIPT.replace("Epos2Config()", "Epos2Config(master_heartbeat_ms=10, master_heartbeat_timeout_ms=50)")
    assert script != TICK_SCRIPT
    r = mp.run_script(script, timeout_s=60)
    assert r.returncode == 0, r.stderr
    lines = dict(line.split(" ", 1) for line in r.stdout.strip().splitlines())
    # 1020 ticks: RPDO1 + SYNC each, and a heartbeat every 10 ms (102)
    assert lines["COUNT"].split() == ["1020", "1020", "0", str(2 * 1020 + 102)]
    assert int(lines["ALLOC"]) == 0, "the tick allocated %s bytes in 1000 ticks" % lines["ALLOC"]
