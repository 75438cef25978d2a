"""The board's two CAN ports against fakes of their drivers' documented semantics
(tests/firmware/fake_can.py): machine.CAN (MicroPython >= 1.28) and pyb.CAN; queue
full, bus-off, error passive, receive overflow, skipped frames, no allocation in the
tick, and the choice between them at start-up. Plain asserts: runs on CPython and
inside MicroPython (tests/test_micropython.py)."""

from firmware.board.board_ports import PybCanPort, can_driver_of, open_can
from firmware.board.machine_can import MachineCanPort, open_machine_can
from firmware.ports import ERR_ARG, ERR_FULL, ERR_LINK, OK
from tests.firmware.fake_can import FakeMachineCan, FakeModule, FakePybCan

try:
    from gc import collect, mem_alloc
except ImportError:  # CPython: allocation is not measured
    mem_alloc = None

DATA = bytearray(b"\x0f\x00\xe0\x04\x00\x00\x00\x00")


def _machine():
    port = open_machine_can(1, 1000000, FakeMachineCan)
    return port.can, port


def _pyb():
    can = FakePybCan(1)
    can.init(FakePybCan.NORMAL, baudrate=1000000)
    can.setfilter(0, FakePybCan.MASK16, 0, (0, 0, 0, 0))
    port = PybCanPort(can, 0)
    can.rxcallback(0, port.on_rx_event)
    return can, port


def _drain(port):
    msg = [0, 0, bytearray(8)]
    got = []
    while port.recv_into(msg):
        got.append((msg[0], bytes(msg[2][:msg[1]])))
    return got


# -- machine.CAN ---------------------------------------------------------------------------
def test_machine_can_opens_with_every_frame_accepted():
    can, port = _machine()
    assert can.bitrate == 1000000 and can.id == 1
    assert can.deliver(0x181, b"\x37\x01")  # set_filters(None) was called: accepted


def test_machine_can_receives_standard_frames_and_skips_rtr_and_extended():
    can, port = _machine()
    can.deliver(0x181, b"\x37\x01\xd6\xfa\xff\xff")
    can.deliver(0x100, b"\x00\x00", FakeMachineCan.FLAG_RTR)
    can.deliver(0x12345, b"\x01", FakeMachineCan.FLAG_EXT_ID)
    assert _drain(port) == [(0x181, b"\x37\x01\xd6\xfa\xff\xff")]
    assert port.rx_skipped == 2
    can.deliver(0x701, b"\x05")
    can.deliver(0x000, b"")
    assert _drain(port) == [(0x701, b"\x05"), (0x000, b"")]  # the view shrinks and grows with the DLC


def test_machine_can_send_and_a_full_queue():
    can, port = _machine()
    assert port.send(0x201, DATA, 4) == OK
    assert port.send(0x080, DATA, 0) == OK
    assert port.send(0x77F, DATA, 1) == OK
    assert port.send(0x601, DATA, 8) == ERR_FULL  # TX_QUEUE_LEN frames queued
    assert port.tx_full == 1
    assert can.transmit() == (0x080, b"")  # priority order: lowest id first
    assert port.send(0x601, DATA, 8) == OK
    assert port.send(0x800, DATA, 1) == ERR_ARG and port.send(0x201, DATA, 9) == ERR_ARG


def test_machine_can_keeps_frames_of_one_id_in_order():
    can, port = _machine()
    assert port.send(0x601, b"\x40\x00\x10\x00", 4) == OK
    # a second SDO request while the first is queued: refused (never FLAG_UNORDERED),
    # so the drive cannot see two requests of one id in the wrong order
    assert port.send(0x601, b"\x2b\x40\x60\x00", 4) == ERR_FULL
    assert can.transmit() == (0x601, b"\x40\x00\x10\x00")
    assert port.send(0x601, b"\x2b\x40\x60\x00", 4) == OK


def test_machine_can_bus_off_is_a_link_error_until_restart():
    can, port = _machine()
    can.set_errors(256)
    assert can.state() == FakeMachineCan.STATE_BUS_OFF
    assert port.send(0x201, DATA, 4) == ERR_LINK  # the driver would raise OSError
    assert can.transmit() is None
    port.restart()
    assert can.restarts == 1 and port.send(0x201, DATA, 4) == OK


def test_machine_can_error_passive_still_sends_and_is_counted():
    can, port = _machine()
    can.set_errors(100)  # warning: as usual
    assert port.send(0x201, DATA, 4) == OK and port.passive_sends == 0
    can.set_errors(130)
    assert can.state() == FakeMachineCan.STATE_PASSIVE
    assert port.send(0x080, DATA, 0) == OK and port.passive_sends == 1
    assert can.transmit() == (0x080, b"")


def test_machine_can_receive_overflow_is_counted_and_the_kept_frames_read():
    can, port = _machine()
    for i in range(5):  # the FIFO holds 3: two frames are lost
        can.deliver(0x181 + i, bytes([i]))
    got = _drain(port)
    assert got == [(0x181, b"\x00"), (0x182, b"\x01"), (0x183, b"\x02")]
    assert port.rx_overruns == 1 and port.rx_full == 1  # flags reset by each recv
    can.deliver(0x181, b"\x09")
    assert _drain(port) == [(0x181, b"\x09")] and port.rx_overruns == 1


def test_machine_can_stopped_controller_is_a_link_error():
    can, port = _machine()
    can.deinit()
    assert port.send(0x201, DATA, 4) == ERR_LINK


def test_machine_can_port_allocates_nothing_per_tick():
    if mem_alloc is None:
        return
    can, port = _machine()
    msg = [0, 0, bytearray(8)]

    def tick(n):
        k = 0
        while k < n:
            can.deliver(0x181, DATA)
            port.recv_into(msg)
            port.send(0x201, DATA, 4)
            can._tx[0][0] = False  # the bus took the frame (without making a bytes object)
            k += 1

    tick(10)
    collect()
    a = mem_alloc()
    tick(500)
    assert mem_alloc() - a == 0


# -- pyb.CAN -------------------------------------------------------------------------------
def test_pyb_can_queue_full_bus_off_and_error_passive():
    can, port = _pyb()
    for cid in (0x201, 0x080, 0x77F):
        assert port.send(cid, DATA, 2) == OK
    assert port.send(0x601, DATA, 8) == ERR_FULL and port.tx_full == 1  # three mailboxes busy
    can.transmit()
    can.set_errors(140)
    assert port.send(0x601, DATA, 8) == OK and port.passive_sends == 1
    can.set_errors(300)
    assert port.send(0x601, DATA, 8) == ERR_LINK


def test_pyb_can_receive_overflow_through_its_rxcallback():
    can, port = _pyb()
    for i in range(5):
        can.deliver(0x181 + i, bytes([i, i]))
    assert port.rx_full == 1 and port.rx_overruns == 2
    assert _drain(port) == [(0x181, b"\x00\x00"), (0x182, b"\x01\x01"), (0x183, b"\x02\x02")]
    can.deliver(0x100, b"", rtr=True)
    can.deliver(0x1234, b"\x01", extended=True)
    assert _drain(port) == [] and port.rx_skipped == 2


# -- the choice at start-up -------------------------------------------------------------------
def test_the_driver_is_chosen_by_what_the_board_has():
    with_machine = FakeModule(FakeMachineCan)
    no_machine = FakeModule()
    with_pyb = FakeModule(FakePybCan)
    assert can_driver_of(with_machine, with_pyb) == "machine"
    assert can_driver_of(no_machine, with_pyb) == "pyb"
    assert can_driver_of(no_machine, no_machine) is None
    assert isinstance(open_can(1, 500000, "auto", with_machine, with_pyb), MachineCanPort)
    port = open_can(1, 500000, "auto", no_machine, with_pyb)
    assert isinstance(port, PybCanPort) and port.can.auto_restart is False
    assert isinstance(open_can(1, 500000, "pyb", with_machine, with_pyb), PybCanPort)


def test_a_board_without_the_driver_is_a_clear_error():
    none = FakeModule()
    for driver, words in (("auto", "neither machine.CAN"), ("machine", "no machine.CAN"), ("pyb", "no pyb.CAN")):
        try:
            open_can(1, 500000, driver, none, none)
        except OSError as e:
            assert words in str(e), str(e)
        else:
            raise AssertionError("no error for driver %s" % driver)
    try:
        open_can(1, 500000, "can0", none, none)
    except ValueError as e:
        assert "auto, machine, pyb" in str(e)
    else:
        raise AssertionError("no error for a bad driver name")
