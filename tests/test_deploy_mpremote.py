"""``robbit deploy`` with the real mpremote (1.29, PyPI) against the real MicroPython
1.29 (WebAssembly under Node) behind a raw REPL on a pseudo-terminal
(tests/mp_serial_board.py): the probe, the whole copy, and the deployed .mpy image
booting; and the real mpremote's answer for a port with no board. Missing Node or
mpremote skips locally but fails under CI=true."""

import subprocess
import sys

import pytest

from host import board_probe as B
from host import deploy as D
from host import micropython_runtime as mp
from tests.support.need import need


def mpremote():
    try:
        return D.find_mpremote()
    except D.DeployError as e:
        need(False, str(e))


def robbit(*argv):
    return subprocess.run([sys.executable, "-m", "robbit", *argv], capture_output=True, text=True, timeout=600,
                          cwd=str(D.REPO_ROOT))


@pytest.fixture
def board(tmp_path):
    need(mp.available(), mp.INSTALL_HINT)
    mpremote()
    from tests.mp_serial_board import SerialBoard

    empty = tmp_path / "empty"
    empty.mkdir()
    b = SerialBoard(empty)
    yield b
    b.close()


def test_the_real_mpremote_probe_reads_micropython_1_29(board):
    info = B.probe_board(board.port, mpremote())
    assert info.name == "micropython" and info.version[:2] == (1, 29) and info.mpy & 0x3FF == 0x306
    assert B.check_board(info, []) is info
    assert board.executed[-1] == B.PROBE_CODE and board.soft_resets >= 1  # mpremote soft-reset first


def test_deploy_through_the_real_mpremote_writes_every_file_and_the_image_boots(board, tmp_path):
    staging = tmp_path / "staging"
    r = robbit("deploy", "--port", board.port, "--staging", str(staging), "--reset", "none")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "board on %s: MicroPython 1.29." % board.port in r.stdout
    staged = sorted(p.relative_to(staging).as_posix() for p in staging.rglob("*") if p.is_file())
    listing = board.session.exec(
        "import os\n"
        "def _walk(p, out):\n"
        "    for n in os.listdir(p):\n"
        "        q = p + '/' + n if p else n\n"
        "        if os.stat(q)[0] & 0x4000:\n"
        "            _walk(q, out)\n"
        "        else:\n"
        "            out.append('%s %d' % (q, os.stat(q)[6]))\n"
        "_o = []\n_walk('firmware', _o)\n_o.append('main.py %d' % os.stat('main.py')[6])\n"
        "print('\\n'.join(sorted(_o)))\n")
    on_board = dict(line.rsplit(" ", 1) for line in listing.splitlines())
    assert sorted(on_board) == staged
    for name in staged:
        assert int(on_board[name]) == (staging / name).stat().st_size, name
    # the board's main.py runs the compiled image: it imports and then finds no CAN driver
    out = board.session.exec("exec(open('main.py').read())\nimport firmware.board.main as _m\nprint(_m.__file__)\n")
    assert "robbit: cannot open the board's ports: OSError: this board has neither machine.CAN" in out
    assert out.strip().splitlines()[-1].endswith("firmware/board/main.mpy")


def test_the_real_mpremote_on_a_port_without_a_board_is_one_line():
    exe = mpremote()
    r = robbit("deploy", "--port", "/dev/robbit-no-such-port", "--no-compile")
    assert r.returncode == 3  # a device that could not be opened (README's exit statuses)
    assert "no-such-port" not in r.stdout and "main.py" not in r.stdout  # not the file table first
    assert "mpremote devs`" in r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.startswith("robbit deploy: no MicroPython board on /dev/robbit-no-such-port: mpremote: "
                               "failed to access /dev/robbit-no-such-port"), r.stderr
    assert exe
