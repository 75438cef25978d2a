"""The EPOS2 client's control tick on a real MicroPython (WebAssembly port under Node):
TPDO/EMCY/heartbeat decode and RPDO+SYNC encode give the same values as on CPython
and allocate nothing once warm. Missing Node skips locally but fails under CI=true."""

from host import micropython_runtime as mp
from tests.support.micropython_tick import TICK_SCRIPT
from tests.support.need import need_micropython


def test_tick_path_on_micropython_allocates_nothing():
    need_micropython()
    r = mp.run_script(TICK_SCRIPT, timeout_s=60)
    assert r.returncode == 0, r.stderr
    lines = dict(line.split(" ", 1) for line in r.stdout.strip().splitlines())
    assert lines["MEAS"].split() == ["311", "-1322", "123456", "1249", "1", "0"]
    assert lines["CUR"].split() == ["1248", "-2965"]
    # RPDO1 and SYNC every 1 ms tick, and the master heartbeat (on by default) every 10 ms
    assert lines["COUNT"].split() == ["1020", "1020", "0", str(2 * 1020 + 1020 // 10)]
    assert int(lines["ALLOC"]) == 0, "the tick allocated %s bytes in 1000 ticks" % lines["ALLOC"]
