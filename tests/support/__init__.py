"""What the tests share, with public names; a helper one test file uses stays in it.

- need: skip a test whose tool is missing, fail it under CI=true instead
- drive: the emulated EPOS2 in real time on a virtual bus, canopen's node on it, a fake CAN port
- epos2_rig: the firmware's EPOS2 client and the emulator in lock-step
- brake: the brake emulator on a pty, brake frames read back, the brake client in lock-step
- runs: lab files, what a run folder holds, host-timing retries, the CLI in-process, ``robbit rig``
- deploy: a fake mpremote on PATH and what ``robbit deploy`` printed
- micropython_tick: the EPOS2 control tick as a MicroPython script

The fixtures built from these are in tests/conftest.py.
"""
