"""Adapters from a MicroPython board's peripherals to the firmware port interfaces
(``firmware.ports``): ``pyb.CAN`` (STM32) as a CAN port (``machine.CAN``, MicroPython
>= 1.28, is in ``firmware.board.machine_can``; ``open_can`` picks what the board has),
``machine.UART`` as a byte port, and a ``machine.Pin`` as the operator stop.

All per-tick methods are allocation-free: frames are copied through preallocated
bytearrays and memoryviews of every length 0..8 made at construction (slicing a
buffer in the tick would allocate a new memoryview each time). The peripheral objects
are passed in, so that the adapters run against any object with the same methods.
"""

from firmware.compat import const
from firmware.ports import ERR_ARG, ERR_FULL, ERR_LINK, OK

_TX_MAILBOXES = const(3)  # bxCAN: three transmit mailboxes
_INFO_TX_PENDING = const(5)  # CAN.info(list)[5]: pending transmit messages
_BUS_OFF = const(4)  # pyb.CAN.BUS_OFF (the object's own constant is used when it has one)
_ERROR_PASSIVE = const(3)  # pyb.CAN.ERROR_PASSIVE
_MAX_RX_SKIP = const(16)  # unusable frames (RTR, extended) skipped per recv_into


class PybCanPort:
    """CAN port on a ``pyb.CAN`` object already initialised (see ``open_pyb_can``).

    ``fifo``: the receive FIFO the catch-all filter feeds. ``legacy_recv``: True for
    MicroPython < 1.20, whose ``recv(fifo, list)`` fills [id, rtr, fmi, data]; newer
    releases fill [id, extended, rtr, fmi, data]. Counters: ``rx_skipped`` (RTR or
    extended frames dropped), ``tx_full`` (sends refused: all mailboxes busy),
    ``passive_sends`` (sent while ERROR_PASSIVE: still allowed), ``rx_full`` and
    ``rx_overruns`` (the FIFO full / a frame lost to it: ``on_rx_event``, the
    ``rxcallback`` that ``open_pyb_can`` installs). BUS_OFF: sends are ERR_LINK.
    """

    def __init__(self, can, fifo=0, legacy_recv=False):
        self.can = can
        self.fifo = fifo
        self._bus_off = getattr(can, "BUS_OFF", _BUS_OFF)
        self._passive = getattr(can, "ERROR_PASSIVE", _ERROR_PASSIVE)
        self.passive_sends = 0
        self.rx_full = 0
        self.rx_overruns = 0
        self._rx_buf = bytearray(8)
        self._rx_mv = memoryview(self._rx_buf)
        if legacy_recv:
            self._rx_list = [0, False, 0, self._rx_mv]
            self._i_ext = -1
            self._i_rtr = 1
            self._i_data = 3
        else:
            self._rx_list = [0, False, False, 0, self._rx_mv]
            self._i_ext = 1
            self._i_rtr = 2
            self._i_data = 4
        self._tx_buf = bytearray(8)
        mv = memoryview(self._tx_buf)
        self._tx_views = [mv[:k] for k in range(9)]
        self._info = [0] * 8
        self.rx_skipped = 0
        self.tx_full = 0

    def send(self, can_id, data, n):
        if n < 0 or n > 8 or can_id < 0 or can_id > 0x7FF:
            return ERR_ARG
        can = self.can
        st = can.state()
        if st == self._bus_off:
            return ERR_LINK
        if st == self._passive:
            self.passive_sends += 1
        if can.info(self._info)[_INFO_TX_PENDING] >= _TX_MAILBOXES:
            self.tx_full += 1
            return ERR_FULL
        buf = self._tx_buf
        for i in range(n):
            buf[i] = data[i]
        try:
            can.send(self._tx_views[n], can_id, timeout=0)
        except OSError:  # a mailbox filled between info() and send(): transient
            self.tx_full += 1
            return ERR_FULL
        return OK

    def on_rx_event(self, bus, reason):
        """pyb.CAN rxcallback: reason 1 the FIFO is full, 2 a frame was lost to it."""
        if reason == 1:
            self.rx_full += 1
        elif reason == 2:
            self.rx_overruns += 1

    def recv_into(self, msg):
        can = self.can
        fifo = self.fifo
        lst = self._rx_list
        skipped = 0
        while skipped < _MAX_RX_SKIP:
            if not can.any(fifo):
                return False
            can.recv(fifo, lst, timeout=0)
            if lst[self._i_rtr] or (self._i_ext >= 0 and lst[self._i_ext]):
                skipped += 1
                self.rx_skipped += 1
                continue
            n = len(lst[self._i_data])  # recv resizes the memoryview to the DLC
            dst = msg[2]
            src = self._rx_buf
            for i in range(n):
                dst[i] = src[i]
            msg[0] = lst[0]
            msg[1] = n
            return True
        return False


class UartBytePort:
    """Byte port on a ``machine.UART`` made with ``timeout=0`` (see ``open_uart``).

    ``write`` copies into a preallocated buffer (``capacity`` bytes a call; longer
    writes go out in pieces) so that a partial write never needs a slice.
    """

    def __init__(self, uart, capacity=64):
        self.uart = uart
        self._tx_buf = bytearray(capacity)
        mv = memoryview(self._tx_buf)
        self._tx_views = [mv[:k] for k in range(capacity + 1)]
        self.capacity = capacity
        self.short_writes = 0

    def write(self, buf, n):
        if n < 0 or n > len(buf):
            return ERR_ARG
        done = 0
        cap = self.capacity
        tx = self._tx_buf
        while done < n:
            k = n - done
            if k > cap:
                k = cap
            for i in range(k):
                tx[i] = buf[done + i]
            w = self.uart.write(self._tx_views[k])
            if w is None:  # timeout: nothing accepted
                w = 0
            done += w
            if w < k:
                self.short_writes += 1
                break
        return done

    def readinto(self, buf):
        uart = self.uart
        if not uart.any():
            return 0
        n = uart.readinto(buf)
        if n is None:
            return 0
        return n


class StopPin:
    """Operator stop on a digital input: ``__call__()`` is True while the pin reads
    ``active`` (0 for a button to ground on a pulled-up input)."""

    def __init__(self, pin, active=0):
        self.pin = pin
        self.active = active

    def __call__(self):
        return self.pin.value() == self.active


def open_pyb_can(bus=1, bitrate=1000000, fifo=0, pyb_module=None):
    """``pyb.CAN`` in NORMAL mode at ``bitrate`` bit/s with a catch-all filter on
    ``fifo``, as a CAN port. Only on boards with ``pyb.CAN`` (STM32). ``pyb_module``:
    the module to use (default: ``import pyb``)."""
    pyb = pyb_module
    if pyb is None:
        import pyb

    can = pyb.CAN(bus)
    can.init(pyb.CAN.NORMAL, baudrate=bitrate, auto_restart=False)
    can.setfilter(0, pyb.CAN.MASK16, fifo, (0, 0, 0, 0))
    port = PybCanPort(can, fifo)
    can.rxcallback(fifo, port.on_rx_event)
    return port


CAN_DRIVERS = ("auto", "machine", "pyb")


def can_driver_of(machine_module=None, pyb_module=None):
    """'machine' when the board has ``machine.CAN``, else 'pyb' when it has
    ``pyb.CAN``, else None. The modules may be given (tests); default: import them."""
    if machine_module is None:
        try:
            import machine as machine_module
        except ImportError:
            machine_module = None
    if machine_module is not None and hasattr(machine_module, "CAN"):
        return "machine"
    if pyb_module is None:
        try:
            import pyb as pyb_module
        except ImportError:
            pyb_module = None
    if pyb_module is not None and hasattr(pyb_module, "CAN"):
        return "pyb"
    return None


def open_can(bus=1, bitrate=1000000, driver="auto", machine_module=None, pyb_module=None):
    """The board's CAN port: ``machine.CAN`` (the driver of MicroPython >= 1.28) when
    the board has it, else ``pyb.CAN``; ``driver`` 'machine' or 'pyb' forces one.
    OSError naming what is missing when the board has neither (or not the forced one)."""
    if driver not in CAN_DRIVERS:
        raise ValueError("CAN driver must be one of %s, got %r" % (", ".join(CAN_DRIVERS), driver))
    have = can_driver_of(machine_module, pyb_module)
    if driver == "auto":
        driver = have
        if driver is None:
            raise OSError("this board has neither machine.CAN (MicroPython >= 1.28 on stm32, alif, "
                          "mimxrt) nor pyb.CAN")
    if driver == "machine":
        if machine_module is None:
            import machine as machine_module
        if not hasattr(machine_module, "CAN"):
            raise OSError("board.can_driver is machine but this board has no machine.CAN")
        from firmware.board.machine_can import open_machine_can

        return open_machine_can(bus, bitrate, machine_module.CAN)
    if pyb_module is None:
        try:
            import pyb as pyb_module
        except ImportError:
            raise OSError("board.can_driver is pyb but this board has no pyb module")
    if not hasattr(pyb_module, "CAN"):
        raise OSError("board.can_driver is pyb but this board has no pyb.CAN")
    return open_pyb_can(bus, bitrate, pyb_module=pyb_module)


def open_uart(uart_id=2, baudrate=115200):
    """``machine.UART`` 8N1 at ``baudrate`` with no blocking reads or writes."""
    import machine

    uart = machine.UART(uart_id, baudrate)
    uart.init(baudrate, bits=8, parity=None, stop=1, timeout=0, timeout_char=0)
    return UartBytePort(uart)


def open_stop_pin(name, active=0):
    """``StopPin`` on the input ``name`` (pulled up when ``active`` is 0, else down)."""
    import machine

    pull = machine.Pin.PULL_UP if active == 0 else machine.Pin.PULL_DOWN
    return StopPin(machine.Pin(name, machine.Pin.IN, pull), active)
