"""The interface names known without importing python-can are python-can's own, and
`robbit run --check` answers without importing python-can, canopen or numba."""

import json
import re
import os
import subprocess
import sys

import can.interfaces

from host.ports.can_names import LAB_INTERFACES, PYTHON_CAN_BACKENDS, check_interface, valid_interfaces

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_the_table_is_the_installed_python_cans_own():
    assert PYTHON_CAN_BACKENDS == frozenset(can.interfaces.BACKENDS)
    assert set(LAB_INTERFACES) <= PYTHON_CAN_BACKENDS


def test_an_unknown_name_is_refused_naming_the_valid_ones():
    assert check_interface("pcan") is None
    msg = check_interface("peak", "--interface")
    assert msg.startswith("--interface 'peak' is not a python-can interface; valid: pcan, socketcan")
    assert set(valid_interfaces()) == set(can.interfaces.VALID_INTERFACES)


def test_run_check_imports_neither_python_can_nor_canopen(tmp_path):
    cfg = tmp_path / "lab.toml"
    cfg.write_text('[can]\ninterface = "pcan"\n')
    code = ("import sys, json\nfrom robbit import cli\ntry:\n    cli.main(['run', '--config', %r, '--check'])\n"
            "except SystemExit as e:\n    print('rc', e.code, file=sys.stderr)\n"
            "print(json.dumps(sorted(sys.modules)))" % str(cfg))
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120,
                       env=dict(os.environ, PYTHONPATH=ROOT))
    loaded = set(json.loads(p.stdout.strip().splitlines()[-1]))
    assert re.search(r'channel += "PCAN_USBBUS1"', p.stdout), p.stdout + p.stderr  # the check ran and printed the file
    assert not loaded & {"can", "canopen", "numba", "matplotlib", "numpy"}, sorted(loaded & {"can", "canopen"})
