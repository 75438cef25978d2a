"""The controller's half of the robot, assembled in one place: the EPOS2 client on a CAN
port, the brake client on a byte port, the hop controller, the latest measurement, the
control loop (read -> update -> write) and the one fault row.

The lab session builds it on the real adapters (python-can, pyserial), the lock-step rig
on its in-process pair; the ports and the configurations are the driver's, the wiring is
this module's. ``firmware.board`` assembles the same parts on the board itself.
"""

from __future__ import annotations

from typing import Any

from firmware.brake.client import BrakeClient, BrakeConfig
from firmware.controller import HopController
from firmware.epos2.client import Epos2Client, Epos2Config
from firmware.loop import ControlLoop
from firmware.measurement import Measurement
from host.fault_event import fault_event


class ControllerSide:
    """``controller`` (a HopController) with its devices' clients and its loop.

    ``can_port``/``brake_port``: firmware ports (``firmware.ports``); ``clock``: the tick
    clock (``ticks_us``); ``overrun_us``: a tick later than this past its due time is an
    overrun fault [us] (None: the loop's default, five periods)."""

    def __init__(self, clock: Any, controller: HopController, can_port: Any, drive_config: Epos2Config,
                 brake_port: Any, brake_config: BrakeConfig, overrun_us: int | None = None) -> None:
        self.clock = clock
        self.controller = controller
        self.meas = Measurement()
        self.drive = Epos2Client(can_port, drive_config)
        self.brake = BrakeClient(brake_port, brake_config)
        self.loop = ControlLoop(clock, controller, self.drive, self.brake, self.meas, overrun_us=overrun_us)

    def fault_row(self, t_s: float, fault_code: int) -> dict[str, Any]:
        """The fault row (host.fault_event) of the controller's fault ``fault_code`` at
        ``t_s`` [s from the run's start]: its detail, the drive's and the brake's words."""
        return fault_event(t_s, fault_code, self.controller.fault_detail, self.brake.fault_name(),
                           drive=self.drive.error_text())

    def service_links(self, now_us: int) -> None:
        """Keep both links alive without a run: zero current with SYNC and the master
        heartbeat, the brake polled (its pings and timers)."""
        self.drive.read(now_us, self.meas)
        self.drive.write(now_us, 0)
        self.brake.poll(now_us, self.meas)
