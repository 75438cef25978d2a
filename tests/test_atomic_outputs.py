"""Every finished output file is written atomically (issue 16, defect 7: an
interrupted plot left a truncated PNG). One helper, ``atomic_io``, is used everywhere;
a process killed while it writes leaves the old file or the new one, never half."""

import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from atomic_io import atomic_write, write_json_atomic

ROOT = Path(__file__).resolve().parent.parent
PNG_END = b"IEND\xaeB`\x82"


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "summary.json"
    write_json_atomic(str(path), {"hops": 10})
    before = path.read_bytes()
    with pytest.raises(RuntimeError):
        with atomic_write(str(path), "w") as f:
            f.write('{"hops": ')
            raise RuntimeError("interrupted")
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]
    assert oct(path.stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask():
    m = os.umask(0)
    os.umask(m)
    return m


def test_no_package_writes_a_figure_or_an_npz_past_the_helper():
    """A direct ``savefig(path)`` / ``np.savez(path)`` is what truncated the PNGs."""
    offenders = []
    for pkg in ("analysis", "hil", "host", "robbit", "sim_plant"):
        for f in (ROOT / pkg).rglob("*.py"):
            for n, line in enumerate(f.read_text(encoding="utf-8").splitlines(), 1):
                if re.search(r"\.savefig\(|np\.savez(_compressed)?\((?!f\b|buf\b)", line):
                    offenders.append("%s:%d: %s" % (f.relative_to(ROOT), n, line.strip()))
    assert offenders == [], offenders


PLOTTER = """
import resource, signal, sys
from hil.plots import plot_run
plot_run(sys.argv[1])  # every figure there once, whole
# then the process is killed in the middle of the next write: past this many bytes a
# write raises SIGXFSZ, whose default action ends the process (as a kill would)
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[2]), int(sys.argv[2])))
signal.signal(signal.SIGXFSZ, signal.SIG_DFL)  # CPython ignores it by default
plot_run(sys.argv[1])
"""


def test_a_plot_killed_while_writing_leaves_each_png_whole(tmp_path):
    from hil.lockstep import run_lockstep
    from hil.scenario import Scenario

    folder = str(tmp_path / "run")
    run_lockstep(Scenario(duration_s=1.5), folder=folder, progress=False, plots=False)
    p = subprocess.run([sys.executable, "-c", PLOTTER, folder, "20000"], cwd=str(ROOT), capture_output=True)
    assert p.returncode == -signal.SIGXFSZ, p.stderr.decode()[-2000:]  # it was killed mid-write
    pngs = sorted(Path(folder).glob("*.png"))
    assert [png.name for png in pngs] == ["flywheel.png", "gait_cycle.png", "speed_vs_impulse.png",
                                          "trajectory.png"]
    for png in pngs:
        data = png.read_bytes()
        assert len(data) > 20000 and data.startswith(b"\x89PNG\r\n\x1a\n") and data.endswith(PNG_END), (
            "%s truncated (%d bytes)" % (png.name, len(data)))
