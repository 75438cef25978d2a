"""Emulated Maxon EPOS2 on CANopen, in lock-step with virtual time.

A canopen ``LocalNode`` serves SDO from the EPOS2 70/10's own factory dictionary
(``factory.py``, from the drive's reference, not our client's EDS), started "factory"
or "studio" (set up with EPOS Studio). Around it this package adds what the library
does not do and the real drive does: NMT states (SDO silent in STOPPED, PDOs only in
OPERATIONAL), boot-up and heartbeat production, heartbeat consumption (0x1016) with
the 0x6007 reaction, bus arbitration among frames sent at the same instant (lowest
COB-ID first), the refusals of the real drive (abort codes), the CiA 402 state machine
with EPOS2 statusword values, RPDO application, TPDOs on SYNC (transmission type
1..240) or on change (254/255), EMCY and FAULT, Current Mode with a first-order current
loop, encoder quantisation and EPOS2-like velocity averaging (scaled by 0x2210:01).

No threads: frames go in with ``notify(can_id, data, t_s)`` (time advances first),
``advance(t_s)`` moves virtual time, ``take_frames()`` returns what the drive sent as
``(t_s, can_id, bytes)``. ``pump(emu, transport, now_s)`` couples it to a transport
(``BusTransport`` for a python-can bus, ``sim_plant.slcan_adapter.SlcanAdapter`` for a
pty); ``RealTimeRunner`` pumps it from a thread with wall-clock time.

The shaft: any object with ``rel_angle_rad`` and ``rel_speed_rad_s`` (flywheel relative
to the body); the emulator writes ``motor_torque_Nm`` (motor side) and
``flywheel_torque_Nm`` (= gear x motor torque). If the object has ``advance(dt_s)``
the emulator integrates it in its substeps (``FreeShaft``); otherwise the harness owns
the physics and the emulator only samples it.

The package, one job per module; the drive is composed of one object of each part:
``dictionary`` (``DriveDictionary``: objects, factory values, stored parameters, the
registries of what each part serves and takes), ``state_machine`` (``StateMachine``,
CiA 402), ``pdo_engine`` (``PdoEngine``, RPDO/TPDO/SYNC), ``motor`` (``MotorModel``,
current loop, encoder, shaft), ``heartbeat`` (``Heartbeat``, produced and consumed),
``network`` (the bus-less canopen Network, the SDO gate), ``drive`` (``Epos2Emulator``:
the parts, power, NMT, dispatch, time), ``transport`` (bus transport, ``pump``,
``RealTimeRunner``).
"""

from sim_plant.epos2_emulator.dictionary import (  # noqa: F401
    ABORT_DEVICE_STATE,
    ABORT_NMT_STATE,
    ABORT_NO_OBJECT,
    ABORT_NOT_MAPPABLE,
    ABORT_PDO_LENGTH,
    ABORT_READ_ONLY,
    ABORT_STORE,
    ABORT_VALUE_RANGE,
    ABORT_VALUE_TOO_HIGH,
    ABORT_VALUE_TOO_LOW,
    EDS_PATH,
    EMCY_CAN_ERROR,
    EMCY_HEARTBEAT,
    EMCY_OVERCURRENT,
    INITIALISING,
    OPERATIONAL,
    PRE_OPERATIONAL,
    RESTORE_SIGNATURE,
    STATUSWORD,
    STOPPED,
    STORE_SIGNATURE,
    SUPPORTED_MODES,
    DriveDictionary,
    EmulatorConfig,
)
from sim_plant.epos2_emulator.drive import Epos2Emulator  # noqa: F401
from sim_plant.epos2_emulator.heartbeat import Heartbeat  # noqa: F401
from sim_plant.epos2_emulator.motor import FreeShaft, MotorModel  # noqa: F401
from sim_plant.epos2_emulator.pdo_engine import PdoEngine  # noqa: F401
from sim_plant.epos2_emulator.state_machine import StateMachine  # noqa: F401
from sim_plant.epos2_emulator.transport import BusTransport, RealTimeRunner, pump  # noqa: F401
