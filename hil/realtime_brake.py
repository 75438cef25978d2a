"""The brake board behind a pseudo-terminal for the wall-clock harnesses (the real-time
HIL, hil/realtime.py, and the rehearsal rig, hil/rig.py).

``python``: the Python twin (``BrakeEmulator``). ``avr``: the sketch's real image,
built for the scenario's servo, run by simavr and paced to the wall clock
(``sim_plant.avr_board.paced.PacedAvrBoard``); its Timer1 pulse widths drive the servo
model whose block the plant sees. Either way the controller opens the pty as it
opens the Uno's USB serial port, and a reset follows each open.
"""

from __future__ import annotations

from typing import Any

from hil.lockstep import StartUpError, make_brake_board
from hil.robot import servo_params
from hil.scenario import Scenario
from sim_plant.brake_emulator import BrakeEmulator, PtyBrakeEmulator


def realtime_brake_board(sc: Scenario) -> PtyBrakeEmulator:
    """A started ``PtyBrakeEmulator`` with the brake board of ``sc``; StartUpError
    (naming ``--brake-board avr`` and the fix) when the AVR image cannot run here."""
    if sc.brake_board == "python":
        return PtyBrakeEmulator(BrakeEmulator(servo=servo_params(sc),
                                              boot_delay_us=sc.brake_boot_ms * 1000))
    from sim_plant.avr_board.paced import PacedAvrBoard

    board = make_brake_board(sc, 0, avr_class=PacedAvrBoard)
    try:
        return PtyBrakeEmulator(board)
    except OSError as e:  # no pty left
        board.close()
        raise StartUpError("--brake-board avr: no pseudo-terminal for the board: %s" % e.strerror) from None


def brake_board_failure(brake: PtyBrakeEmulator) -> str | None:
    """The text of what ended the board's service early (None: it ran to the end)."""
    e = brake.error
    return None if e is None else "%s: %s" % (type(e).__name__, e)


def brake_timing(sc: Scenario, brake: PtyBrakeEmulator) -> dict[str, Any]:
    """timing.json's fields of the board: which, and for the AVR how simavr kept up."""
    out: dict[str, Any] = {"brake_board": sc.brake_board}
    if sc.brake_board == "avr":
        from sim_plant.avr_board.paced import PacedAvrBoard

        with brake.lock:
            board = brake.emu
            assert isinstance(board, PacedAvrBoard)  # realtime_brake_board's board for "avr"
            out["avr_pacing"] = board.pacing()
            pulses = list(board.model.pulses)  # (period start cycle, high ticks), this boot
        # the servo as the image drove it on pin 9: each new width (0.5 us timer ticks)
        out["avr_servo"] = {"new_widths": len(pulses),
                            "pulse_widths_us": sorted({w / 2.0 for _, w in pulses})}
    return out
