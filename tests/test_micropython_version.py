"""One MicroPython release everywhere (host/micropython_version.py): the npm pin and its
lock, the PyPI pins of mpy-cross and mpremote, and what the installed tools report.
Missing tools skip locally but fail under CI=true."""

import os
import subprocess

from host import deploy as D
from host import micropython_runtime as mp
from host import micropython_version as V
from tests.support.need import need


def test_every_manifest_pins_the_release():
    pins = V.manifest_pins()
    assert set(pins) == {"npm", "npm-lock", "mpy-cross", "mpremote"}
    assert V.check_pins(pins) == []
    assert pins["npm"] == pins["npm-lock"]


def test_a_stray_pin_is_named():
    pins = dict(V.manifest_pins(), **{"mpy-cross": ">=1.22", "npm": "1.27.0"})
    problems = V.check_pins(pins)
    assert len(problems) == 2
    assert any("mpy-cross pins '>=1.22'" in p and "==1.29.*" in p for p in problems)
    assert any("npm pins '1.27.0'" in p for p in problems)


def test_version_parsing_of_real_tool_output():
    assert V.parse_version("MicroPython v1.29.0-6.gc763859f35 on 2026-08-25") == (1, 29, 0)
    assert V.parse_version("mpremote 1.29.0") == (1, 29, 0)
    assert V.same_release((1, 29, 3)) and not V.same_release((1, 28, 0))
    assert V.parse_version("no version") is None
    assert V.mpy_abi_text(774) == "v6.3"  # sys.implementation._mpy of 1.29 (0x306)


def test_installed_tools_are_the_release():
    need(mp.available(), mp.INSTALL_HINT)
    version, mpy = V.interpreter_version()
    assert V.same_release(version) and mpy == V.MPY_VERSION | (V.MPY_SUB_VERSION << 8)
    figures, problems = V.check_installed()
    assert problems == [], problems
    assert "mpy v6.3" in figures["mpy-cross"]


def test_mpy_cross_output_carries_the_pinned_format(tmp_path):
    try:
        exe = D.find_mpy_cross()
    except D.DeployError as e:
        need(False, str(e))
    src = tmp_path / "m.py"
    src.write_text("x = 1\n")
    subprocess.run([exe, "-o", str(tmp_path / "m.mpy"), str(src)], check=True)
    head = (tmp_path / "m.mpy").read_bytes()[:2]
    assert head == b"M" + bytes([V.MPY_VERSION])


def test_the_check_command_exits_zero_on_this_setup():
    need(mp.available(), mp.INSTALL_HINT)
    r = subprocess.run([os.sys.executable, "-m", "host.micropython_version"], capture_output=True, text=True,
                       cwd=str(V.REPO_ROOT), timeout=120)
    assert r.returncode == 0, r.stderr
    assert "MicroPython release pinned: 1.29" in r.stdout
