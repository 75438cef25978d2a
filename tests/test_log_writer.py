"""The run logs' writer (hil/log_writer.py): the second process writes exactly what the
inline writer writes, keeps everything flushed when the harness is killed, and a
writer that dies is a clear error."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import can
import pytest

from hil.log_writer import InlineLogWriter, LogWriterError, ProcessLogWriter, make_log_writer

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

FRAMES = [(0.001 * k, 0x181, bytearray(b"\x37\x01\x10\x00\x00\x00"), k % 2 == 0) for k in range(50)]
ROWS = [(0.001 * k, 3, 1234 + k, 0x137, 160000, -1250, 0, 45000, 0) for k in range(50)]
CSV = [(0.004 * k, 0.1 + k, -0.05, 1.234, 0.2, 55.5, "roll", k % 2) for k in range(50)]


def _write_all(writer, folder):
    can_sink = writer.sink(os.path.join(folder, "can.log"), "candump", "can0")
    rows_sink = writer.sink(os.path.join(folder, "ticks.csv"), "rows", "%r,%d,%d,%d,%d,%d,%d,%d,%d\n",
                            header="t_s,a,b,c,d,e,f,g,h\n")
    csv_sink = writer.sink(os.path.join(folder, "plant.csv"), "csv", header="t,x,y,p,dx,w,phase,b\n")
    for k in range(0, 50, 10):  # five flushes, the lists reused in between
        can_sink.records.extend(FRAMES[k:k + 10])
        rows_sink.records.extend(ROWS[k:k + 10])
        csv_sink.records.extend(CSV[k:k + 10])
        writer.flush()
        assert not can_sink.records and can_sink.count == k + 10
    writer.close()


def _read(folder, name):
    with open(os.path.join(folder, name), encoding="utf-8") as f:
        return f.read()


def test_the_process_writer_writes_what_the_inline_writer_writes(tmp_path):
    a, b = tmp_path / "inline", tmp_path / "process"
    a.mkdir()
    b.mkdir()
    _write_all(InlineLogWriter(), str(a))
    _write_all(ProcessLogWriter(), str(b))
    for name in ("can.log", "ticks.csv", "plant.csv"):
        assert _read(str(a), name) == _read(str(b), name), name
    assert _read(str(b), "ticks.csv").splitlines()[1] == "0.0,3,1234,311,160000,-1250,0,45000,0"
    assert _read(str(b), "plant.csv").splitlines()[2] == "0.004,1.1,-0.05,1.234,0.2,55.5,roll,1"
    # the CAN log is python-can's: its reader gets the frames back
    msgs = list(can.LogReader(os.path.join(str(b), "can.log")))
    assert len(msgs) == 50
    assert [m.arbitration_id for m in msgs] == [0x181] * 50
    assert msgs[3].timestamp == pytest.approx(0.003) and bytes(msgs[3].data) == bytes(FRAMES[3][2])
    assert [m.is_rx for m in msgs[:2]] == [False, True]  # T: sent by the controller's adapter


def test_a_bad_sink_is_refused_at_once_and_the_writer_still_closes(tmp_path):
    w = ProcessLogWriter()
    with pytest.raises(ValueError, match="unknown log sink kind 'xml'"):
        w.sink(str(tmp_path / "a.log"), "xml")
    with pytest.raises(FileNotFoundError):
        w.sink(str(tmp_path / "no" / "such" / "dir.log"), "csv")
    s = w.sink(str(tmp_path / "ok.csv"), "csv", header="a\n")
    s.records.append((1,))
    w.close()
    assert _read(str(tmp_path), "ok.csv") == "a\n1\n"
    with pytest.raises(ValueError, match="'auto', 'process' or 'inline'"):
        make_log_writer("thread")


def test_auto_writes_inline_on_one_cpu(monkeypatch):
    import hil.log_writer as lw

    monkeypatch.setattr(lw, "usable_cpus", lambda: 1)
    assert isinstance(make_log_writer("auto"), InlineLogWriter)
    monkeypatch.setattr(lw, "usable_cpus", lambda: 2)
    w = make_log_writer("auto")
    assert isinstance(w, ProcessLogWriter)
    w.close()


def test_closing_after_the_writer_died_is_a_clear_error(tmp_path):
    w = ProcessLogWriter()
    s = w.sink(str(tmp_path / "a.csv"), "csv")
    s.records.append((1, 2))
    w._proc.kill()
    w._proc.wait()
    with pytest.raises(LogWriterError, match="log writer gone"):
        w.close()


def test_a_rig_whose_writer_died_still_closes_every_file_and_bus(tmp_path):
    from hil.lockstep import LockstepRig
    from hil.scenario import Scenario

    rig = LockstepRig(Scenario(duration_s=0.5), str(tmp_path), log_writer="process")
    rig.rec.ticks.append((0.0,) + (0,) * 8)
    rig.log_writer._proc.kill()
    rig.log_writer._proc.wait()
    shut = []
    for bus in (rig.ctl_bus, rig.emu_bus):
        real = bus.shutdown
        bus.shutdown = (lambda real=real, bus=bus: (shut.append(bus), real()))
    with pytest.raises(LogWriterError):
        rig.close()
    assert rig.rec._events.closed and rig.rec.hops._f.closed and rig._brake_log.closed
    assert len(shut) == 2


def test_sink_paths_do_not_depend_on_the_working_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    w = ProcessLogWriter()
    s = w.sink("rel.csv", "csv", header="a\n")
    monkeypatch.chdir("/")
    s.records.append((7,))
    w.close()
    assert _read(str(tmp_path), "rel.csv") == "a\n7\n"


def test_a_writer_that_dies_is_a_clear_error(tmp_path):
    w = ProcessLogWriter()
    s = w.sink(str(tmp_path / "a.csv"), "csv")
    w._proc.kill()
    w._proc.wait()
    s.records.append((1, 2))
    with pytest.raises(LogWriterError, match="log writer gone"):
        w.flush()
    w.close()  # closing after the failure neither hangs nor raises again


_KILLED_HARNESS = textwrap.dedent("""
    import os, signal, sys
    sys.path.insert(0, %r)
    from hil.log_writer import ProcessLogWriter
    w = ProcessLogWriter()
    s = w.sink(os.path.join(%r, "ticks.csv"), "rows", "%%d,%%r\\n", header="k,t_s\\n")
    for k in range(3000):
        s.records.append((k, k * 1e-3))
        if k %% 100 == 99:
            w.flush()
    s.records.append((-1, -1.0))  # never flushed: lost with the harness
    os.kill(os.getpid(), signal.SIGKILL)
""")


def test_a_killed_harness_loses_nothing_it_flushed(tmp_path):
    folder = str(tmp_path)
    p = subprocess.run([sys.executable, "-c", _KILLED_HARNESS % (ROOT, folder)], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == -signal.SIGKILL, p.stderr
    deadline = time.monotonic() + 20
    lines = []
    while time.monotonic() < deadline:  # the orphaned writer reads its pipe to the end
        lines = _read(folder, "ticks.csv").splitlines()
        if len(lines) >= 1 + 3000:
            break
        time.sleep(0.05)
    lines = _read(folder, "ticks.csv").splitlines()
    assert lines[0] == "k,t_s"
    assert len(lines) == 1 + 3000
    assert lines[-1] == "2999,%r" % (2999 * 1e-3)
