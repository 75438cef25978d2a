"""The board entry point: configuration, ports, clients, start-up, then the control
loop paced at the configured period, every ending in the safe state.

``steps(...)`` is the whole run as a generator that yields the tick deadline (ticks,
microseconds) each time it would wait; ``run(...)`` drives it and waits. Splitting the
waiting out lets the same code run on a board (busy-wait on the clock), in lock-step
with emulated devices (the wait advances virtual time and pumps the emulators), and
inside MicroPython driven tick by tick from CPython (``firmware.board.relay``).

Start-up: wait for the brake board's READY (polling it), then commission the EPOS2
(the brake is kept polled so its heartbeat runs); then the loop: the controller stays
IDLE until the first drive sample arrives and is started then. The run ends after
``ticks`` control ticks (None: never), when ``stop()`` is true, on a controller
FAULT, on a start-up failure, on KeyboardInterrupt or on any exception; in every case
``ControlLoop.safe`` (zero current with the disable controlword, brake released) is
the last thing done, and ``Outcome`` says why it ended.
"""

from firmware.board import board_config
from firmware.brake.client import BrakeClient
from firmware.compat import const
from firmware.controller import HopController
from firmware.epos2 import client as epos2
from firmware.loop import ControlLoop
from firmware.measurement import Measurement
from firmware.states import FAULT, IDLE, fault_name, state_name
from firmware.ticks import ticks_add, ticks_diff

try:
    from micropython import kbd_intr
except ImportError:  # CPython
    kbd_intr = None

# Outcome.reason
RUNNING = const(0)
END_TICKS = const(1)  # the requested number of control ticks ran
END_STOP = const(2)  # operator stop (stop() true)
END_FAULT = const(3)  # the controller latched FAULT
END_START_FAILED = const(4)  # brake not ready or drive commissioning failed
END_INTERRUPT = const(5)  # KeyboardInterrupt (Ctrl-C on the REPL, mpremote connecting)
END_ERROR = const(6)  # an exception: see Outcome.error
REASON_NAMES = ("running", "ticks done", "operator stop", "controller fault", "start-up failed",
                "interrupted", "error")

# Outcome.phase
PHASE_BRAKE = const(0)  # waiting for the brake board's READY
PHASE_DRIVE = const(1)  # commissioning the drive
PHASE_CONTROL = const(2)  # control loop


class Outcome:
    """Why and where a run ended: ``reason`` (END_*), ``phase`` (PHASE_*), ``ticks``
    (control ticks run), ``hops`` (brake commands), ``state``/``fault``/``detail``
    (controller), ``drive_error`` (text), ``brake_fault`` (code), ``error`` (exception)."""

    def __init__(self):
        self.reason = RUNNING
        self.phase = PHASE_BRAKE
        self.ticks = 0
        self.hops = 0
        self.state = IDLE
        self.fault = 0
        self.detail = 0
        self.drive_error = ""
        self.brake_fault = 0
        self.error = None
        self.safed = False

    def text(self):
        """One line for the console (allocates: never in the tick)."""
        s = "robbit: %s after %d ticks, %d hops, state %s" % (
            REASON_NAMES[self.reason], self.ticks, self.hops, state_name(self.state))
        if self.fault:
            s += ", fault %s (detail 0x%X)" % (fault_name(self.fault), self.detail)
        if self.drive_error:
            s += ", drive: " + self.drive_error
        if self.brake_fault:
            from firmware.brake.codes import fault_name as brake_fault_name

            s += ", brake: " + brake_fault_name(self.brake_fault)
        if self.error is not None:
            s += ", error %s: %s" % (type(self.error).__name__, self.error)
        return s + ("; safe state sent" if self.safed else "; SAFE STATE NOT SENT")


def _brake_failed(brake, out):
    """True (and the outcome says why) when the brake link faulted during start-up."""
    if not brake.fault:
        return False
    out.reason = END_START_FAILED
    out.brake_fault = brake.fault
    return True


def _make_safe(clock, drive, brake, out):
    """Safe frames to the drive and the brake, each attempted even if the other raises
    (a port that raises here is recorded in ``out.error``; ``out.safed`` stays False)."""
    # A second Ctrl-C must not cut the safe frames short.
    if kbd_intr is not None:
        kbd_intr(-1)
    ok = True
    try:
        now = clock.ticks_us()
        for dev in (drive, brake):
            try:
                dev.safe(now)
            except Exception as e:  # noqa: BLE001 - the other device must still be made safe
                ok = False
                if out.error is None:
                    out.error = e
        out.safed = ok
    finally:
        if kbd_intr is not None:
            kbd_intr(3)


def _stop_requested(stop, out):
    """True (and the outcome says so) when the operator asked to stop (``stop()``)."""
    if stop is not None and stop():
        out.reason = END_STOP
        return True
    return False


def _await_brake(clock, brake, meas, period, stop, out):
    """Start-up, phase 1: poll the brake board until it is READY, yielding a tick
    deadline (ticks, µs) every ``period`` µs. Returns the last deadline (ticks, µs),
    or None when the run must end (the brake link faulted or the operator stopped:
    ``out.reason`` says which)."""
    out.phase = PHASE_BRAKE
    deadline = clock.ticks_us()
    brake.begin(deadline)
    while True:
        now = clock.ticks_us()
        brake.poll(now, meas)
        if brake.ready:
            return deadline
        if _brake_failed(brake, out) or _stop_requested(stop, out):
            return None
        deadline = ticks_add(deadline, period)
        yield deadline


def _commission_drive(clock, drive, brake, meas, period, deadline, stop, out):
    """Start-up, phase 2: commission the EPOS2 (the brake kept polled so its
    heartbeat runs), yielding a tick deadline (ticks, µs) every ``period`` µs from
    ``deadline`` on. Returns the last deadline (ticks, µs), or None when the run must
    end (brake fault, commissioning failed, operator stop: ``out.reason`` says which)."""
    out.phase = PHASE_DRIVE
    drive.start_up(clock.ticks_us())
    while True:
        now = clock.ticks_us()
        brake.poll(now, meas)
        if _brake_failed(brake, out):
            return None
        r = drive.start_up_step(now, meas)
        if r == epos2.DONE:
            # only what the drive sends once commissioned counts: a fault statusword
            # read before commissioning's fault reset must not fault the first tick
            meas.reset()
            return deadline
        if r == epos2.FAILED:
            out.reason = END_START_FAILED
            out.drive_error = drive.error_text()
            return None
        if _stop_requested(stop, out):
            return None
        deadline = ticks_add(deadline, period)
        yield deadline


def _control(clock, ctl, drive, brake, meas, recorder, period, ticks, stop, out):
    """The control loop: one ``ControlLoop.tick`` per tick deadline (ticks, µs) yielded
    every ``period`` µs, until ``ticks`` control ticks ran (None: never), the operator
    stops or the controller latches FAULT; ``out.reason`` and ``out.ticks`` say which
    and how many. The controller is started once the first drive sample is in."""
    out.phase = PHASE_CONTROL
    loop = ControlLoop(clock, ctl, drive, brake, meas, recorder)
    deadline = loop.last_us
    n = 0
    while ticks is None or n < ticks:
        deadline = ticks_add(deadline, period)
        yield deadline
        if stop is not None and stop():
            ctl.stop()
            out.reason = END_STOP
            break
        rec = loop.tick()
        n += 1
        out.ticks = n
        if rec.state == FAULT:
            out.reason = END_FAULT
            break
        if ctl.state == IDLE and meas.valid:
            ctl.start()  # the first drive sample is in: charging may begin
        if ticks_diff(loop.last_us, deadline) > period:
            deadline = loop.last_us  # a whole period late: re-anchor, do not burst
    if out.reason == RUNNING:
        out.reason = END_TICKS


def _finish(clock, ctl, drive, brake, out):
    """Every run's end: a run closed from outside counts as interrupted, the
    controller's and the brake's last word go into ``out``, then the safe state."""
    if out.reason == RUNNING:  # closed from outside (GeneratorExit)
        out.reason = END_INTERRUPT
    out.hops = ctl.hops
    out.state = ctl.state
    out.fault = ctl.fault_code
    out.detail = ctl.fault_detail
    if brake.fault and not out.brake_fault:
        out.brake_fault = brake.fault
    _make_safe(clock, drive, brake, out)


def steps(can_port, byte_port, clock, config=None, ticks=None, stop=None, outcome=None, recorder=None):
    """The run as a generator of tick deadlines (see the module docstring).

    ``config``: a ``board_config.BoardConfig`` (None: defaults); ``stop()``: true to
    stop; ``outcome``: the ``Outcome`` to fill (read it after the generator ends);
    ``recorder``: given each control tick's record (``append(rec)``, allocation-free,
    e.g. ``firmware.tick_log.TickLog``).
    """
    cfg = config if config is not None else board_config.build(None)
    out = outcome if outcome is not None else Outcome()
    period = cfg.controller.tick_period_us
    meas = Measurement()
    drive = epos2.Epos2Client(can_port, cfg.drive)
    brake = BrakeClient(byte_port, cfg.brake)
    ctl = HopController(cfg.controller)
    try:
        deadline = yield from _await_brake(clock, brake, meas, period, stop, out)
        if deadline is None:
            return
        deadline = yield from _commission_drive(clock, drive, brake, meas, period, deadline,
                                                stop, out)
        if deadline is None:
            return
        yield from _control(clock, ctl, drive, brake, meas, recorder, period, ticks, stop, out)
    except KeyboardInterrupt:
        out.reason = END_INTERRUPT
    except Exception as e:  # noqa: BLE001 - every exception must end in the safe state
        out.reason = END_ERROR
        out.error = e
    finally:
        _finish(clock, ctl, drive, brake, out)


def busy_wait(clock):
    """The board's pacing: spin on ``clock.ticks_us()`` until the deadline."""

    def wait(deadline):
        while ticks_diff(deadline, clock.ticks_us()) > 0:
            pass

    return wait


def run(can_port, byte_port, clock, ticks=None, config=None, stop=None, wait=None):
    """Run ``steps`` to its end, calling ``wait(deadline)`` between steps (default:
    ``busy_wait(clock)``); returns the ``Outcome``. An exception or KeyboardInterrupt
    raised by ``wait`` is thrown into the run so that it, too, ends in the safe state."""
    out = Outcome()
    if wait is None:
        wait = busy_wait(clock)
    gen = steps(can_port, byte_port, clock, config, ticks, stop, out)
    while True:
        try:
            deadline = next(gen)
        except StopIteration:
            break
        try:
            wait(deadline)
        except BaseException as e:  # noqa: BLE001 - hand it to the run, which makes safe
            try:
                gen.throw(e)
            except StopIteration:
                pass
            break
    return out


def main(config_path=board_config.CONFIG_PATH):
    """Board boot: read the configuration, open the CAN port (machine.CAN, else
    pyb.CAN: ``board.can_driver``), the UART and the stop pin,
    run until stopped, print the outcome. Returns the Outcome (None when the
    configuration is refused or a port cannot be opened: nothing was sent then)."""
    from firmware.board import board_ports
    from firmware.clock import MonotonicClock
    from firmware.config import ConfigError

    try:
        cfg = board_config.load(config_path)
    except ConfigError as e:
        print("robbit: configuration %s refused: %s" % (config_path, e))
        return None
    try:
        can_port = board_ports.open_can(cfg.can_bus, cfg.can_bitrate, cfg.can_driver)
        byte_port = board_ports.open_uart(cfg.uart_id, cfg.uart_baudrate)
        stop = None
        if cfg.stop_pin is not None:
            stop = board_ports.open_stop_pin(cfg.stop_pin, cfg.stop_active)
    except Exception as e:  # noqa: BLE001 - e.g. no CAN driver on this board, bad pin name
        print("robbit: cannot open the board's ports: %s: %s" % (type(e).__name__, e))
        return None
    out = run(can_port, byte_port, MonotonicClock(), config=cfg, stop=stop)
    print(out.text())
    return out
