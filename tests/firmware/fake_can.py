"""Fakes of MicroPython's two CAN drivers with their documented semantics, for the
board's CAN ports (runs on CPython and inside MicroPython; allocation-free on the
paths a port uses in its tick, so a port's own allocations can be measured).

``FakeMachineCan`` follows docs/library/machine.CAN.rst (MicroPython 1.28/1.29):
``send`` returns the buffer index or None (queue of TX_QUEUE_LEN full, or a frame of
the same id queued without FLAG_UNORDERED), raises OSError when bus-off or stopped;
``recv(list)`` fills [id, memoryview resized to the DLC, flags, errors] or returns
None; nothing is received before ``set_filters``; ``state()`` follows TEC/REC (96
warning, 128 passive, > 255 bus-off, which only ``restart()`` leaves); the receive
error bits RECV_ERR_FULL / RECV_ERR_OVERRUN are reset on each ``recv``. Its constants
have values of its own: a port must read them from the object.

``FakePybCan`` follows docs/library/pyb.CAN.rst: ``send(data, id, timeout=0)`` raises
OSError when all three mailboxes are busy; ``state()`` STOPPED .. BUS_OFF;
``info(list)``; ``recv(fifo, list)`` fills [id, extended, rtr, fmi, memoryview];
``rxcallback(fifo, fun)`` is called with reason 0 (a frame into an empty FIFO), 1
(the FIFO is now full) or 2 (a frame was lost to the full FIFO).

Bus side (the test's): ``deliver(id, data, flags)`` puts a frame into the receive
FIFO (3 deep, like bxCAN's), ``transmit()`` takes the next queued frame off the bus
(lowest id first) as (id, bytes), ``set_errors(tec, rec)`` moves the error state.
"""


class _Views:
    """Views of every length 0..8 over a caller's 8-byte buffer: the driver "resizes
    the memoryview in place" (C code); pure Python replaces it by one of these."""

    def __init__(self, mv):
        if len(mv) < 8:
            raise ValueError("the receive memoryview must hold 8 bytes")
        self.views = [mv[:k] for k in range(9)]
        self.full = self.views[8]


class _Fifo:
    def __init__(self, depth):
        self.depth = depth
        self.slots = [[0, 0, 0, bytearray(8)] for _ in range(depth)]  # id, flags, dlc, data
        self.head = 0
        self.n = 0

    def push(self, can_id, data, flags):
        if self.n >= self.depth:
            return False
        s = self.slots[(self.head + self.n) % self.depth]
        s[0] = can_id
        s[1] = flags
        s[2] = len(data)
        for i in range(len(data)):
            s[3][i] = data[i]
        self.n += 1
        return True

    def pop(self):
        s = self.slots[self.head]
        self.head = (self.head + 1) % self.depth
        self.n -= 1
        return s


class FakeMachineCan:
    """``machine.CAN`` as documented (classic CAN, one receive FIFO)."""

    STATE_STOPPED = 20
    STATE_ACTIVE = 21
    STATE_WARNING = 22
    STATE_PASSIVE = 23
    STATE_BUS_OFF = 24
    FLAG_RTR = 0x10
    FLAG_EXT_ID = 0x20
    FLAG_UNORDERED = 0x40
    RECV_ERR_FULL = 0x1
    RECV_ERR_OVERRUN = 0x2
    TX_QUEUE_LEN = 3
    MODE_NORMAL = 0
    RX_FIFO_DEPTH = 3

    def __init__(self, id, *args, **kwargs):
        self.id = id
        self.bitrate = None
        self._filters_set = False
        self._tx = [[False, 0, 0, bytearray(8)] for _ in range(self.TX_QUEUE_LEN)]  # used, id, n, data
        self._rx = _Fifo(self.RX_FIFO_DEPTH)
        self._errs = 0
        self._views = None
        self._views_of = None
        self.tec = 0
        self.rec = 0
        self._bus_off = False
        self.initialised = False
        self.restarts = 0
        if args or kwargs:
            self.init(*args, **kwargs)

    def init(self, bitrate, mode=0, sample_point=75, sjw=1, tseg1=None, tseg2=None):
        self.bitrate = bitrate
        self.initialised = True

    def set_filters(self, filters):
        if filters is not None:
            raise ValueError("this fake accepts only None (receive everything)")
        self._filters_set = True

    def state(self):
        if not self.initialised:
            return self.STATE_STOPPED
        if self._bus_off:
            return self.STATE_BUS_OFF
        worst = self.tec if self.tec > self.rec else self.rec
        if worst >= 128:
            return self.STATE_PASSIVE
        if worst >= 96:
            return self.STATE_WARNING
        return self.STATE_ACTIVE

    def send(self, id, data, flags=0):
        st = self.state()
        if st == self.STATE_BUS_OFF or st == self.STATE_STOPPED:
            raise OSError(5)  # EIO
        free = -1
        for i in range(self.TX_QUEUE_LEN):
            slot = self._tx[i]
            if slot[0]:
                if slot[1] == id and not (flags & self.FLAG_UNORDERED):
                    return None  # same id queued: the hardware could not keep the order
            elif free < 0:
                free = i
        if free < 0:
            return None  # queue full
        slot = self._tx[free]
        slot[0] = True
        slot[1] = id
        slot[2] = len(data)
        for i in range(len(data)):
            slot[3][i] = data[i]
        return free

    def recv(self, arg=None):
        if self._rx.n == 0:
            return None
        if arg is None:
            raise ValueError("this fake needs the list argument (the allocation-free form)")
        if arg is not self._views_of:
            self._views = _Views(arg[1])
            self._views_of = arg
        errs = self._errs
        if self._rx.n >= self._rx.depth:
            errs |= self.RECV_ERR_FULL
        self._errs = 0  # reset each time recv returns
        s = self._rx.pop()
        full = self._views.full
        n = s[2]
        for i in range(n):
            full[i] = s[3][i]
        arg[0] = s[0]
        arg[1] = self._views.views[n]
        arg[2] = s[1]
        arg[3] = errs
        return arg

    def get_counters(self, lst=None):
        pending = 0
        for slot in self._tx:
            if slot[0]:
                pending += 1
        if lst is None:
            lst = [0] * 8
        lst[0] = self.tec
        lst[1] = self.rec
        lst[5] = pending
        lst[6] = self._rx.n
        return lst

    def restart(self):
        self._bus_off = False
        self.tec = 0
        self.rec = 0
        self.restarts += 1
        for slot in self._tx:
            slot[0] = False  # restart cancels what was waiting to be sent

    def deinit(self):
        self.initialised = False

    # -- bus side ------------------------------------------------------------------------
    def deliver(self, can_id, data, flags=0):
        """A frame from the bus; False when it is filtered out or lost to a full FIFO."""
        if not self._filters_set or not self.initialised or self._bus_off:
            return False
        if not self._rx.push(can_id, data, flags):
            self._errs |= self.RECV_ERR_OVERRUN
            return False
        return True

    def transmit(self):
        """The next frame onto the bus (lowest id first) as (id, bytes), or None."""
        best = -1
        for i in range(self.TX_QUEUE_LEN):
            slot = self._tx[i]
            if slot[0] and (best < 0 or slot[1] < self._tx[best][1]):
                best = i
        if best < 0:
            return None
        slot = self._tx[best]
        slot[0] = False
        return slot[1], bytes(slot[3][:slot[2]])

    def set_errors(self, tec, rec=0):
        self.tec = tec
        self.rec = rec
        if tec > 255:
            self._bus_off = True


class FakePybCan:
    """``pyb.CAN`` as documented (bxCAN: three transmit mailboxes, FIFOs 3 deep)."""

    STOPPED = 0
    ERROR_ACTIVE = 1
    ERROR_WARNING = 2
    ERROR_PASSIVE = 3
    BUS_OFF = 4
    NORMAL = 0
    MASK16 = 0
    MAILBOXES = 3

    def __init__(self, bus):
        self.bus = bus
        self.initialised = False
        self._tx = _Fifo(self.MAILBOXES)
        self._rx = [_Fifo(3), _Fifo(3)]
        self._callbacks = [None, None]
        self._views = None
        self._views_of = None
        self.tec = 0
        self.rec = 0
        self._bus_off = False
        self.filter_fifo = None

    def init(self, mode, baudrate=0, auto_restart=False, **kw):
        self.initialised = True
        self.auto_restart = auto_restart

    def setfilter(self, bank, mode, fifo, params, **kw):
        self.filter_fifo = fifo

    def rxcallback(self, fifo, fun):
        self._callbacks[fifo] = fun

    def state(self):
        if not self.initialised:
            return self.STOPPED
        if self._bus_off:
            return self.BUS_OFF
        worst = self.tec if self.tec > self.rec else self.rec
        if worst >= 128:
            return self.ERROR_PASSIVE
        if worst >= 96:
            return self.ERROR_WARNING
        return self.ERROR_ACTIVE

    def info(self, lst=None):
        if lst is None:
            lst = [0] * 8
        lst[0] = self.tec
        lst[1] = self.rec
        lst[5] = self._tx.n
        lst[6] = self._rx[0].n
        lst[7] = self._rx[1].n
        return lst

    def send(self, data, id, timeout=0, rtr=False):
        if self.state() == self.BUS_OFF:
            raise OSError(5)
        if not self._tx.push(id, data, 0):
            raise OSError(16)  # EBUSY: all mailboxes in use
        return None

    def any(self, fifo):
        return self._rx[fifo].n > 0

    def recv(self, fifo, lst=None, timeout=5000):
        f = self._rx[fifo]
        if f.n == 0:
            raise OSError(110)  # ETIMEDOUT
        if lst is not self._views_of:
            self._views = _Views(lst[4])
            self._views_of = lst
        s = f.pop()
        full = self._views.full
        for i in range(s[2]):
            full[i] = s[3][i]
        lst[0] = s[0]
        lst[1] = (s[1] & 2) != 0  # extended
        lst[2] = (s[1] & 1) != 0  # rtr
        lst[3] = 0
        lst[4] = self._views.views[s[2]]
        return lst

    def restart(self):
        self._bus_off = False
        self.tec = 0

    # -- bus side ------------------------------------------------------------------------
    def deliver(self, can_id, data, rtr=False, extended=False):
        fifo = self.filter_fifo if self.filter_fifo is not None else 0
        f = self._rx[fifo]
        cb = self._callbacks[fifo]
        was_empty = f.n == 0
        if not f.push(can_id, data, (1 if rtr else 0) | (2 if extended else 0)):
            if cb is not None:
                cb(self, 2)
            return False
        if cb is not None:
            if was_empty:
                cb(self, 0)
            elif f.n == f.depth:
                cb(self, 1)
        return True

    def transmit(self):
        if self._tx.n == 0:
            return None
        s = self._tx.pop()
        return s[0], bytes(s[3][:s[2]])

    def set_errors(self, tec, rec=0):
        self.tec = tec
        self.rec = rec
        if tec > 255:
            self._bus_off = True


class FakeModule:
    """A module object with a ``CAN`` attribute (or none), for the driver choice."""

    def __init__(self, can_class=None):
        if can_class is not None:
            self.CAN = can_class
