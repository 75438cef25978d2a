"""Each command's human output ends with what to do next, a robbit command line that
the CLI's own parser accepts; where it is cheap the suggestion is run and its own next
step followed, as a person would. --json output has no next line."""

import json
import os
import shutil

import pytest

from robbit.cli import build_parser, main
from robbit.commands.next_step import commands_in, line

# the placeholders the next lines use for what only the user knows, and a value for each
PLACEHOLDERS = {"M": "2.5", "FILE": "lab.toml", "RUN_DIR": "runs/a_run", "FIGURES_DIR": "figures",
                "SWEEP_DIR": "sweep"}


def _run(capsys, argv):
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _next(text):
    """The one suggested command of ``text``'s next line, parsed with the CLI's parser."""
    found = commands_in(text)
    assert len(found) == 1, text[-2000:]
    words = [PLACEHOLDERS.get(w, w) for w in found[0]]
    args = build_parser().parse_args(words)  # a refused word exits 2 (SystemExit): the test fails
    assert callable(getattr(args, "func", None)), words
    return words


# every next line a test of this module saw printed: the last test pastes them into bash
PRINTED: list[str] = []


@pytest.fixture(autouse=True)
def _collect_next_lines(monkeypatch):
    from robbit.commands import next_step

    real = next_step.line

    def recording(*a, **k):
        text = real(*a, **k)
        PRINTED.append(text)
        return text

    monkeypatch.setattr(next_step, "line", recording)


def test_the_line_quotes_what_a_shell_needs_and_reads_back():
    text = line(["report", "/tmp/a b"], why="why; with a robbit word (and brackets)") + "\n"
    assert text == "next: robbit report '/tmp/a b'  # why; with a robbit word (and brackets)\n"
    assert commands_in(text) == [["report", "/tmp/a b"]]
    assert commands_in("# " + line(["run", "--config", "x"], before="first this")) == [["run", "--config", "x"]]
    assert line(["run"], why="again", before="in another terminal") == "next: robbit run  # in another terminal; again"
    assert commands_in("no next line here: robbit hil") == []


def test_simulate_then_the_full_model_then_the_hil_robot_then_its_report(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the suggested hil run writes runs/ here
    rc, out, _ = _run(capsys, ["simulate", "--duration-s", "1"])
    assert rc == 0
    full = _next(out)
    assert full[:3] == ["simulate", "--model", "full"] and "--duration-s" in full
    rc, out, _ = _run(capsys, full)
    assert rc == 0 and "model full" in out
    hil = _next(out)
    assert hil[0] == "hil" and hil[hil.index("--motor-torque-Nm") + 1] == "0.16"  # 0.384 Nm / gear 2.4
    rc, out, err = _run(capsys, hil + ["--no-plots"])
    assert rc == 0, err
    report = _next(out)
    assert report[0] == "report" and os.path.isdir(report[1])
    rc, out, _ = _run(capsys, report + ["--no-plots"])
    assert rc == 0
    again = _next(out)
    assert again[:3] == ["simulate", "--model", "full"] and again[again.index("--flywheel-torque-Nm") + 1] == "0.384"
    # measured, the run's next step is its Fig. 12 point
    rc, out, _ = _run(capsys, report + ["--no-plots", "--distance-m", "0.9"])
    fig = _next(out)
    assert rc == 0 and fig[0] == "figures" and fig[fig.index("--experiment") + 1] == report[1]


def test_a_control_beyond_the_robot_suggests_the_controls_it_can_give(capsys):
    rc, out, _ = _run(capsys, ["simulate", "--model", "full", "--duration-s", "0.5", "--flywheel-torque-Nm", "2"])
    assert rc == 0 and _next(out)[:3] == ["sweep", "--controls", "box"]


def test_fixed_points_then_stability_then_figures(capsys, tmp_path):
    d = tmp_path / "fp"
    rc, out, err = _run(capsys, ["fixed-points", "--grid", "6", "--out", d, "--no-progress"])
    assert rc == 0
    stab = _next(err)  # stderr: stdout is the summary
    assert stab == ["stability", "--in", str(d)] and not commands_in(out)
    rc, out, err = _run(capsys, stab + ["--no-progress"])
    assert rc == 0
    figs = _next(err)
    assert figs[:3] == ["figures", "--in", str(d)]
    rc, out, err = _run(capsys, ["fixed-points", "--grid", "6", "--out", d, "--with-stability", "--no-progress"])
    assert rc == 0 and _next(err)[:3] == ["figures", "--in", str(d)]


def test_figures_suggests_a_measured_run_beside_them(capsys, tmp_path):
    d = tmp_path / "figs"
    rc, out, err = _run(capsys, ["figures", "--out", d, "--grid", "4", "--sub", "2", "--duration-s", "0.5",
                                 "--sweep-grid", "0", "--fig12-grid", "0"])
    assert rc == 0
    assert all(os.path.exists(p) for p in out.split())  # stdout stays the list of files
    words = _next(err)
    assert words[:5] == ["figures", "--out", str(d), "--in", str(d)] and "--experiment" in words


def test_sweep_suggests_a_control_on_the_hil_robot(capsys, tmp_path):
    rc, out, err = _run(capsys, ["sweep", "--grid", "2", "--duration-s", "0.3", "--controls", "box", "--out",
                                 tmp_path / "s", "--workers", "0", "--no-figures", "--no-fig3", "--no-reduced",
                                 "--no-progress"])
    assert rc == 0, err
    assert _next(out)[0] == "hil"


@pytest.mark.parametrize("argv", [
    ["simulate", "--duration-s", "0.5", "--json"],
    ["fixed-points", "--grid", "4", "--json", "--out", "{d}"],
    ["sweep", "--grid", "2", "--duration-s", "0.2", "--controls", "box", "--workers", "0", "--no-figures",
     "--no-fig3", "--no-reduced", "--json", "--out", "{d}/s"],
    ["hil", "--duration-s", "0.5", "--no-plots", "--json", "--out", "{d}/runs"],
])
def test_json_output_has_no_next_line(capsys, tmp_path, argv):
    rc, out, err = _run(capsys, [a.format(d=tmp_path) for a in argv])
    assert rc == 0
    json.loads(out)
    assert "next:" not in out and "next:" not in err


def test_epos2_commissioning_in_the_order_of_the_runbook(capsys, tmp_path):
    """scan -> info -> faults -> configure-pdo -> store -> run --check, each step the last
    one's next line, on the emulated EPOS2 behind python-can's virtual bus."""
    from sim_plant.epos2_emulator import EmulatorConfig
    from tests.support.drive import DriveOptions, running_drive

    with running_drive(DriveOptions(config=EmulatorConfig(setup="factory", encoder_lines=1024))) as drive:
        lab = tmp_path / "lab.toml"
        lab.write_text('[can]\ninterface = "virtual"\nchannel = "%s"\nnode_id = 1\n' % drive.channel)
        rc, out, err = _run(capsys, ["epos2", "--config", lab, "scan", "--wait-s", "0.2"])
        assert rc == 0 and out == "node id 1 answers (0x1000 read)\n"
        steps = []
        words = _next(err)
        for _ in range(6):
            steps.append(words[words.index("--config") + 2] if words[0] == "epos2" else words[0])
            rc, out, err = _run(capsys, words)
            assert rc == 0, err
            if words[0] == "run":
                break
            words = _next(err)
        assert steps == ["info", "faults", "configure-pdo", "store", "run"]
        assert "[can]" in out  # run --check printed the resolved file
        # a write-motor leads on to the PDOs; a fault in the history to clearing it
        rc, out, err = _run(capsys, ["epos2", "--config", lab, "write-motor", "--pole-pairs", "7"])
        assert rc == 0 and _next(err)[3] == "configure-pdo"


def test_the_bus_options_given_are_carried_into_the_next_step(capsys):
    from robbit.commands import epos2

    args = build_parser().parse_args(["epos2", "--interface", "virtual", "--channel", "x y", "info",
                                      "--node-id", "3"])
    epos2._next(args, ["faults"], why="w")
    words = _next(capsys.readouterr().err)
    assert words == ["epos2", "--interface", "virtual", "--channel", "x y", "--node-id", "3", "faults"]


def test_accel_deploy_and_brake_name_their_next_step(capsys, tmp_path):
    rc, out, _ = _run(capsys, ["accel", "status"])
    assert rc == 0 and _next(out)[0] in ("accel", "hil")
    rc, out, _ = _run(capsys, ["deploy", "--dry-run", "--no-compile"])
    words = _next(out)
    assert rc == 0 and words[:2] == ["deploy", "--port"] and "--no-compile" in words and "--dry-run" not in words
    hexfile = tmp_path / "b.hex"
    hexfile.write_text(":00000001FF\n")
    rc, out, err = _run(capsys, ["brake", "flash", "--port", "/dev/ttyACM9", "--hex", hexfile, "--dry-run"])
    assert rc == 0 and out.startswith("avrdude ") and out.count("\n") == 1  # stdout: the command alone
    assert _next(err) == ["brake", "flash", "--port", "/dev/ttyACM9", "--hex", str(hexfile)]


@pytest.mark.skipif(shutil.which("avr-gcc") is None, reason="no avr-gcc (scripts/setup installs it)")
def test_brake_build_suggests_a_dry_run_of_the_flash(capsys):
    rc, out, _ = _run(capsys, ["brake", "build"])
    assert rc == 0 and _next(out) == ["brake", "flash", "--port", "/dev/ttyACM0", "--dry-run"]


def test_every_command_has_a_next_step():
    """Each command module prints through next_step (or is covered above): a command
    added without a next line fails here."""
    import robbit.cli as cli

    here = os.path.dirname(cli.__file__)
    missing = []
    for name in cli.COMMAND_MODULES:
        src = open(os.path.join(here, *name.split(".")[1:]) + ".py", encoding="utf-8").read()
        if "next_step import" not in src and "save_and_report(" not in src:
            missing.append(name)
    assert not missing, missing



def test_robbit_run_says_what_next_when_not_armed_or_refused(capsys, monkeypatch, tmp_path, drive, brake):
    from tests.support.runs import lab_config

    cfg = lab_config(tmp_path, drive.channel, brake.path)
    monkeypatch.setattr("builtins.input", lambda prompt: "no")
    rc, out, err = _run(capsys, ["run", "--config", cfg, "--folder", tmp_path / "a"])
    assert rc == 5 and _next(err) == ["run", "--config", cfg]
    master, slave = os.openpty()  # a brake port where nothing answers: pre-flight refuses
    try:
        cfg = lab_config(tmp_path, drive.channel, os.ttyname(slave))
        rc, out, err = _run(capsys, ["run", "--config", cfg, "--yes", "--folder", tmp_path / "b"])
    finally:
        os.close(master)
        os.close(slave)
    assert rc == 4 and _next(err) == ["epos2", "--config", cfg, "faults"]


def _paste_into_bash(tmp_path, lines):
    """Each of ``lines`` pasted into bash (one line each, as a person pastes), with a
    ``robbit`` on PATH that records its words; [(exit status, words or None)]."""
    import subprocess

    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    stub = bin_dir / "robbit"
    stub.write_text('#!/bin/sh\nfor w in "$@"; do printf "%s\\037" "$w"; done > "$ROBBIT_WORDS"\n')
    stub.chmod(0o755)
    out = []
    for i, text in enumerate(lines):
        words_file = tmp_path / ("words%d" % i)
        env = dict(os.environ, PATH="%s:%s" % (bin_dir, os.environ["PATH"]), ROBBIT_WORDS=str(words_file))
        r = subprocess.run(["bash", "--norc", "--noprofile"], input=text + "\n", env=env, capture_output=True,
                           text=True, timeout=10)
        words = words_file.read_text().split("\037")[:-1] if words_file.exists() else None
        out.append((r.returncode, r.stderr, words))
    return out


def test_the_lines_printed_here_paste_into_bash_and_run_as_printed(tmp_path):
    """Every next line the tests above saw printed, pasted into bash as it is after
    ``next: ``: bash runs it (no prose outside a comment), and ``robbit`` gets exactly
    the words the line suggests."""
    from robbit.commands.next_step import pasted

    texts = sorted(set(PRINTED))
    if not texts:
        pytest.skip("run with the tests above: they print the next lines pasted here")
    commands = [pasted(t)[0] for t in texts]
    for (rc, err, words), text in zip(_paste_into_bash(tmp_path, commands), texts):
        assert rc == 0 and not err, (text, err)
        assert [words] == commands_in(text), text


def test_the_hard_coded_next_lines_paste_too(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("ROBBIT_ACCEL", "0")
    rc, out, _ = _run(capsys, ["accel", "status"])
    from robbit.commands.next_step import pasted

    (cmd,) = pasted(out)
    ((rc, err, words),) = _paste_into_bash(tmp_path, [cmd])
    assert rc == 0 and not err and cmd.startswith("unset ROBBIT_ACCEL  # ")


def test_the_readme_says_once_how_robbit_gets_on_path_and_then_types_robbit():
    import re

    from tests.support.runs import ROOT

    text = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    assert text.count("source .venv/bin/activate") >= 1
    assert ".venv/bin/robbit" not in text  # every command as `robbit ...`, as the next lines say
    assert re.search(r"`source \.venv/bin/activate` puts `robbit` on PATH", text)
