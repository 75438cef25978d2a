"""Progress: plain lines in a pipe (no carriage returns), for `robbit hil` and the sweep."""

import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_hil_progress_in_a_pipe_is_plain_lines(tmp_path):
    r = subprocess.run([sys.executable, "-m", "robbit", "hil", "--duration", "2.5", "--no-plots", "--out",
                        str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "\r" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip().startswith("t =")]
    assert len(lines) >= 3 and lines[-1].split()[2] == "2.00"  # one line per simulated second
    assert "next: robbit report " in r.stdout


def test_sweep_progress_in_a_pipe_is_plain_lines(capsys, monkeypatch):
    from analysis.sweep import runner

    monkeypatch.setattr(sys.stderr, "isatty", lambda: False, raising=False)
    bar = runner._bar(10, True, 0)
    for _ in range(10):
        bar.update(1)
    bar.close()
    err = capsys.readouterr().err
    assert "\r" not in err and err.strip().splitlines()[-1].startswith("sweep: 10 / 10 controls (100 %)")
