"""Progress: plain lines in a pipe (no carriage returns), for `robbit hil` and the sweep."""

import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_hil_progress_in_a_pipe_is_plain_lines(tmp_path):
    r = subprocess.run([sys.executable, "-m", "robbit", "hil", "--duration-s", "2.5", "--no-plots", "--out",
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


def test_plain_progress_writes_at_most_every_few_seconds_and_always_the_end(capsys):
    from analysis.progress import PlainProgress

    now = [0.0]
    p = PlainProgress(10, "fixed points", "energy rows", every_s=5.0, clock=lambda: now[0])
    for _ in range(10):
        now[0] += 1.0
        p.update(1)
    err = capsys.readouterr().err.splitlines()
    # 5 s and 10 s: one line per 5 s, the last at the end
    assert err == ["fixed points: 5 / 10 energy rows (50 %), 5 s", "fixed points: 10 / 10 energy rows (100 %), 10 s"]


def test_the_bar_on_a_terminal_is_tqdm_and_off_is_none(monkeypatch):
    from analysis.progress import PlainProgress, bar

    assert bar(3, "x", "items", enabled=False) is None
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False, raising=False)
    assert isinstance(bar(3, "x", "items"), PlainProgress)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    b = bar(3, "x", "items")
    assert type(b).__name__ == "tqdm"
    b.close()
