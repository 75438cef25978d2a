"""Tools a test needs: missing ones skip it locally but fail it under CI=true, where
scripts/setup installs every one of them."""

from __future__ import annotations

import os

import pytest


def under_ci() -> bool:
    """True when the environment says CI=true (as GitHub Actions does)."""
    return os.environ.get("CI", "").lower() == "true"


def need(ok: bool, why: str) -> None:
    """Nothing when ``ok``; otherwise skip the calling test with ``why`` (what is missing),
    or fail it under CI. The report names the caller's line (this frame is hidden)."""
    __tracebackhide__ = True
    if not ok:
        if under_ci():
            pytest.fail("required under CI: " + why)
        pytest.skip(why)


def need_micropython() -> None:
    """Node and the pinned MicroPython package (tools/micropython), or skip / fail naming
    what is missing."""
    __tracebackhide__ = True
    from host.micropython_runtime import MicroPythonUnavailable, find_runtime

    try:
        find_runtime()
    except MicroPythonUnavailable as e:
        need(False, "MicroPython under Node: %s" % e)


def need_avr() -> None:
    """The AVR toolchain (avr-gcc, the Arduino core) and the simavr runner, or skip / fail."""
    __tracebackhide__ = True
    from host import brake_build
    from sim_plant.avr_board import missing_runner

    why = brake_build.missing_toolchain() or missing_runner()
    need(not why, "AVR image tests need the toolchain and the simavr runner: %s" % why)


def need_mcu(machine: str = "mps2-an385") -> None:
    """qemu-system-arm and the MicroPython image for ``machine`` (shared/mcu beside the
    checkout), or skip / fail naming what is missing."""
    __tracebackhide__ = True
    from host.mcu_runtime import missing

    why = missing(machine)
    need(not why, "the emulated MCU: %s" % why)
