"""Issue 16, defects 5 and 6: every listed user input gets one clear line and a
non-zero exit (no traceback, no hang), the output place is checked before anything is
computed, and silently accepted mistakes are refused with the reason."""

import argparse
import os
import re

import pytest

from robbit.cli import build_parser, main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _one_line_error(capsys, argv, words, codes=(2,)):
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse refusals exit 2 with usage + one error line
        rc = e.code
    err = capsys.readouterr().err
    assert rc in codes, (rc, err)
    assert "Traceback" not in err
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith(("usage:", " "))]
    assert len(lines) == 1, err
    assert re.search(words, lines[0]), lines[0]
    return lines[0]


@pytest.fixture
def files(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    (tmp_path / "adir").mkdir()
    (tmp_path / "inf.toml").write_text("[control]\nmotor_torque_Nm = inf\n")
    (tmp_path / "big.toml").write_text("[run]\nduration_s = " + "9" * 5000 + "\n")
    (tmp_path / "utf.toml").write_bytes(b'[run]\nrecord = "\xff"\n')
    (tmp_path / "deep.toml").write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    (tmp_path / "inf.json").write_text('{"controller": {"motor_torque_Nm": Infinity}}')
    (tmp_path / "deep.json").write_text('{"a":' + "[" * 100000 + "]" * 100000 + "}")
    (tmp_path / "utf.json").write_bytes(b'{"controller": {"motor_torque_Nm": "\xff"}}')
    return tmp_path


@pytest.mark.parametrize("argv, words", [
    (["hil", "--out", "{d}/afile", "--duration-s", "0.5"], r"--out .*afile is a file, not a folder"),
    (["hil", "--out", "/proc/robbit-test", "--duration-s", "0.5"], r"/proc is not writable"),
    (["figures", "--out", "{d}/afile"], r"is a file, not a folder"),
    (["sweep", "--out", "{d}/afile", "--grid", "2"], r"is a file, not a folder"),
    (["fixed-points", "--out", "{d}/afile/sub", "--grid", "2"], r"afile is a file"),
    (["report", "{d}", "--out", "{d}/afile"], r"is a file, not a folder"),
    (["epos2", "--sdo-timeout-s", "nan", "info"], r"--sdo-timeout-s must be in \[.*\].*'nan'"),
    (["epos2", "--interface", "virtual", "scan", "--wait-s", "1e9"], r"--wait-s must be in \["),
    (["epos2", "--interface", "virtual", "write-motor", "--output-mA", "-5"], r"--output-mA must be in \[\d+, 65535\]"),
    (["epos2", "--interface", "virtual", "--node-id", "0", "info"], r"--node-id must be in \[1, 127\], got '?0'?"),
    (["run", "--config", "{d}/inf.toml", "--check"], r"control.motor_torque_Nm must be a finite number"),
    (["run", "--config", "{d}/big.toml", "--check"], r"has a value that cannot be read: Exceeds the limit"),
    (["run", "--config", "{d}/utf.toml", "--check"], r"is not UTF-8 text"),
    (["run", "--config", "{d}/deep.toml", "--check"], r"nested too deeply|not valid TOML"),
    (["run", "--config", "{d}/adir", "--check"], r"adir cannot be read: it is a folder; give the .toml file"),
    (["deploy", "--dry-run", "--config", "{d}/inf.json"], r"motor_torque_Nm must be a finite number"),
    (["deploy", "--dry-run", "--config", "{d}/deep.json"], r"nested too deeply"),
    (["deploy", "--dry-run", "--config", "{d}/utf.json"], r"UTF-8|motor_torque_Nm"),
    (["deploy", "--dry-run", "--config", "{d}/adir"], r"adir"),
    (["hil", "--seed", "9" * 5000, "--out", "{d}/o"], r"argument --seed: invalid int value"),
    (["rig", "--write-config", "{d}/adir"], r"adir is a folder; give a file name"),
    (["sweep", "--out", "{d}/s", "--grid", "0"], r"--grid must be in \[1, 1000\] points per axis, got 0"),
    (["sweep", "--out", "{d}/s", "--chunk-size", "9" * 5000], r"--chunk-size must be in \[1, 1000000\] controls"),
    (["sweep", "--out", "{d}/s", "--dt-s", "nan"], r"--dt-s must be in \[1e-07, 0.01\] s, got 'nan'"),
    (["sweep", "--out", "{d}/s", "--pause-s", "-1"], r"--pause-s must be in \[0.0, 10.0\] s"),
])
def test_bad_input_is_one_line_and_a_non_zero_exit(capsys, files, argv, words):
    argv = [a.replace("{d}", str(files)) for a in argv]
    _one_line_error(capsys, argv, words, codes=(1, 2))


def test_nothing_is_computed_before_the_output_place_is_checked(capsys, files, monkeypatch):
    import hil.lockstep

    def never(*a, **k):
        raise AssertionError("the run started although --out is a file")

    monkeypatch.setattr(hil.lockstep, "run_lockstep", never)
    _one_line_error(capsys, ["hil", "--out", str(files / "afile" / "runs")], r"afile is a file")
    assert not (files / "o").exists()


@pytest.mark.parametrize("argv, words", [
    (["hil", "--shape", "disc:", "--duration-s", "0.5"], r"'disc:' has nothing after the colon"),
    (["hil", "--shape", "ellipse:nan,0.1", "--duration-s", "0.5"], r"lengths must be finite"),
    (["hil", "--fault", "can_drop", "--duration-s", "1"], r"fault at 1.5 s is not before the run's end"),
    (["rig", "--fault", "can_drop", "--duration-s", "1"], r"fault at 1.500 s is not before the run's end"),
    (["hil", "--clock", "realtime", "--fault", "can_drop"], r"--fault is not injected with --clock realtime"),
    (["hil", "--clock", "realtime", "--runtime", "micropython"], r"runs in lock-step only|cannot run with --clock realtime"),
])
def test_silently_accepted_mistakes_are_refused(capsys, files, argv, words):
    _one_line_error(capsys, argv + ["--out", str(files / "o")] if argv[0] == "hil" else argv, words)
    assert not (files / "o").exists()  # refused before any run folder


def test_version_and_defaults_in_every_help(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert re.match(r"robbit \d+\.\d+", capsys.readouterr().out)
    parser = build_parser()
    sub = next(a for a in parser._actions if a.choices and "hil" in a.choices)
    for name, p in sub.choices.items():
        text = p.format_help()
        for action in p._actions:
            if action.option_strings and action.default not in (None, False, [], argparse.SUPPRESS) and action.help \
                    and action.dest != "help" and not isinstance(action.default, bool):
                flag = action.option_strings[-1]
                # each such option shows its default (ours or argparse's "(default: ...)")
                options = text[text.index("options:"):]
                m = re.search(r"^  (?:-\w[^,]*, )?%s\b.*?(?=^  -|\Z)" % re.escape(flag), options, re.M | re.S)
                assert m, (name, flag)
                block = m.group(0)
                assert re.search(r"default:? %s\b" % re.escape(str(action.default)), " ".join(block.split())), \
                    (name, flag, block)


def test_output_files_are_readable_by_the_lab_group(tmp_path):
    import stat

    from analysis.sweep.store import atomic_write_bytes

    old = os.umask(0o002)  # a lab account's usual umask
    try:
        path = tmp_path / "chunk.npz"
        atomic_write_bytes(str(path), b"data")
    finally:
        os.umask(old)
    mode = stat.S_IMODE(path.stat().st_mode)
    assert mode & stat.S_IRGRP and mode & stat.S_IROTH, oct(mode)


def test_an_out_path_that_is_not_utf8_is_printed_not_a_traceback(tmp_path):
    """A folder name with a byte that is not UTF-8 (found by benchmarks/soak.py): the run
    goes on and its output lines carry the name escaped."""
    import subprocess
    import sys

    robbit = os.path.join(os.path.dirname(sys.executable), "robbit")
    out = os.fsdecode(os.fsencode(str(tmp_path)) + b"/fp\xff")
    r = subprocess.run([robbit, "fixed-points", "--grid", "2", "--out", out], capture_output=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert b"Traceback" not in r.stderr
    assert b"fp\\udcff" in r.stdout
