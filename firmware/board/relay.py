# robbit: no-deploy  (test seam: `robbit deploy` leaves this module off the board)
"""Relay ports for running the board entry point against emulated devices: frames and
bytes are queued in preallocated buffers on each side of a test harness.

``RelayCanPort`` / ``RelayBytePort`` are firmware ports (allocation-free ``send``,
``recv_into``, ``write``, ``readinto``) whose far side (``push``/``take``) is driven
by the harness. ``BoardSession`` runs ``firmware.board.main.steps`` one wait at a time
for a harness in another runtime: ``step(ints)`` takes the time, the stop/interrupt
flags and what the devices sent as integers, advances the run to its next wait and
returns what the board sent as a line of integers (format in ``step``).
"""

from firmware.board import board_config
from firmware.board.main import Outcome, steps
from firmware.clock import VirtualClock
from firmware.ports import ERR_ARG, ERR_FULL, ERR_LINK, OK
from firmware.tick_log import TickLog
from firmware.ticks import ticks_diff, ticks_us

try:
    from gc import mem_alloc
except ImportError:  # CPython: allocation is not measured
    mem_alloc = None


class RelayCanPort:
    """CAN port whose bus is a harness: ``push`` delivers a frame, ``take(i)`` reads
    the i-th frame sent since ``clear_tx``; ``tx_n`` counts them. ``bus_off`` True:
    sends fail with ERR_LINK (the adapter is bus-off)."""

    def __init__(self, capacity=64):
        self.capacity = capacity
        self._rx = [[0, 0, bytearray(8)] for _ in range(capacity)]
        self._rx_head = 0
        self._rx_n = 0
        self._tx = [[0, 0, bytearray(8)] for _ in range(capacity)]
        self.tx_n = 0
        self.rx_dropped = 0
        self.bus_off = False

    def send(self, can_id, data, n):
        if n < 0 or n > 8 or can_id < 0 or can_id > 0x7FF:
            return ERR_ARG
        if self.bus_off:
            return ERR_LINK
        if self.tx_n >= self.capacity:
            return ERR_FULL
        f = self._tx[self.tx_n]
        f[0] = can_id
        f[1] = n
        d = f[2]
        for i in range(n):
            d[i] = data[i]
        self.tx_n += 1
        return OK

    def recv_into(self, msg):
        if self._rx_n == 0:
            return False
        f = self._rx[self._rx_head]
        msg[0] = f[0]
        msg[1] = f[1]
        d = msg[2]
        s = f[2]
        for i in range(f[1]):
            d[i] = s[i]
        self._rx_head = (self._rx_head + 1) % self.capacity
        self._rx_n -= 1
        return True

    # -- harness side ------------------------------------------------------------------
    def push(self, can_id, data):
        """Queue a received frame (``data``: up to 8 ints or bytes); False when full."""
        if self._rx_n >= self.capacity:
            self.rx_dropped += 1
            return False
        f = self._rx[(self._rx_head + self._rx_n) % self.capacity]
        f[0] = can_id
        f[1] = len(data)
        for i in range(len(data)):
            f[2][i] = data[i]
        self._rx_n += 1
        return True

    def take(self, i):
        """The i-th frame sent: [can_id, dlc, bytearray(8)] (only data[:dlc] is valid)."""
        return self._tx[i]

    def clear_tx(self):
        self.tx_n = 0


class RelayBytePort:
    """Byte port whose device is a harness: ``push`` delivers bytes, ``tx``/``tx_n``
    hold the bytes written since ``clear_tx``."""

    def __init__(self, capacity=512):
        self.capacity = capacity
        self._rx = bytearray(capacity)
        self._rx_head = 0
        self._rx_n = 0
        self.tx = bytearray(capacity)
        self.tx_n = 0
        self.rx_dropped = 0

    def write(self, buf, n):
        if n < 0 or n > len(buf):
            return ERR_ARG
        room = self.capacity - self.tx_n
        if n > room:
            n = room
        tx = self.tx
        base = self.tx_n
        for i in range(n):
            tx[base + i] = buf[i]
        self.tx_n = base + n
        return n

    def readinto(self, buf):
        n = self._rx_n
        if n > len(buf):
            n = len(buf)
        rx = self._rx
        head = self._rx_head
        cap = self.capacity
        for i in range(n):
            buf[i] = rx[head]
            head += 1
            if head == cap:
                head = 0
        self._rx_head = head
        self._rx_n -= n
        return n

    def push(self, data):
        """Queue received bytes; those beyond the free room are dropped (counted)."""
        cap = self.capacity
        for b in data:
            if self._rx_n >= cap:
                self.rx_dropped += 1
                continue
            self._rx[(self._rx_head + self._rx_n) % cap] = b
            self._rx_n += 1

    def clear_tx(self):
        self.tx_n = 0


class BoardSession:
    """``steps`` driven one wait at a time by a harness in another runtime.

    ``config``: a dict in the board file format; ``start_us``: the first clock value;
    ``cost_clock()``: microseconds (int) to time each step with (default the runtime's
    ``ticks_us``, whose resolution is 1 ms under the WebAssembly port); with the
    default, the step's time leaves out the allocation count around it.
    """

    def __init__(self, config, start_us=0, ticks=None, can_capacity=64, byte_capacity=512, cost_clock=None):
        self.cost_clock = cost_clock if cost_clock is not None else ticks_us
        self._tight = cost_clock is None  # the step timed without the allocation count
        self.clock = VirtualClock(start_us)
        self.can = RelayCanPort(can_capacity)
        self.uart = RelayBytePort(byte_capacity)
        self.stop_flag = False
        self.outcome = Outcome()
        self.alive = True
        self.ticks = TickLog(8)
        self.last_alloc = 0
        self.cfg = board_config.build(config)
        self._gen = steps(self.can, self.uart, self.clock, self.cfg, ticks, self._stop, self.outcome, self.ticks)

    def _stop(self):
        return self.stop_flag

    def step(self, v):
        """One exchange. ``v`` (ints): now_us, flags (bit 0: stop, bit 1: the CAN
        adapter is bus-off), interrupt (0 none, 1 KeyboardInterrupt, 2 close),
        n_frames, then per frame can_id, dlc, 8 data bytes, then n_bytes and the bytes.
        Returns "alive deadline alloc_bytes cost_us phase n_frames [can_id dlc
        d0..d7]... n_bytes [b]... n_ticks [9 record fields]..." and, once ended,
        " reason phase ticks hops state fault detail brake_fault safed".
        ``alloc_bytes`` is the heap allocated by the run itself during this step
        (MicroPython; -1 where it cannot be measured); ``cost_us`` the time the run
        took in this step (the runtime's microsecond ticks); the records are the
        control ticks run in this step (``firmware.tick_log`` fields)."""
        self.clock.now = v[0]
        self.stop_flag = (v[1] & 1) != 0
        self.can.bus_off = (v[1] & 2) != 0
        k = 4
        for _ in range(v[3]):
            self.can.push(v[k], v[k + 2:k + 2 + v[k + 1]])
            k += 10
        nb = v[k]
        self.uart.push(v[k + 1:k + 1 + nb])
        self.can.clear_tx()
        self.uart.clear_tx()
        self.ticks.clear()
        deadline = v[0]
        # gc.mem_alloc() walks the whole heap (hundreds of thousands of instructions on
        # a board): with ticks_us, which allocates nothing, it stays out of the timed
        # window; a given cost clock may allocate, so there the allocation window is
        # inside the timed one
        tight = self._tight
        if not tight:
            t0 = self.cost_clock()
        a = mem_alloc() if mem_alloc is not None else 0
        if tight:
            t0 = ticks_us()
        if self.alive:
            try:
                if v[2] == 1:
                    deadline = self._gen.throw(KeyboardInterrupt())
                elif v[2] == 2:
                    self._gen.close()
                    self.alive = False
                else:
                    deadline = next(self._gen)
            except StopIteration:
                self.alive = False
        if tight:
            cost = ticks_diff(ticks_us(), t0)  # a board's ticks_us wraps
        alloc = (mem_alloc() - a) if mem_alloc is not None else -1
        if not tight:
            cost = ticks_diff(self.cost_clock(), t0)
        self.last_alloc = alloc
        parts = ["%d %d %d %d %d %d" % (1 if self.alive else 0, deadline, alloc, cost, self.outcome.phase,
                                        self.can.tx_n)]
        for i in range(self.can.tx_n):
            f = self.can.take(i)
            d = f[2]
            parts.append("%d %d %d %d %d %d %d %d %d %d" % (f[0], f[1], d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7]))
        parts.append("%d" % self.uart.tx_n)
        for i in range(self.uart.tx_n):
            parts.append("%d" % self.uart.tx[i])
        parts.append("%d" % self.ticks.n)
        for i in range(self.ticks.n):
            r = self.ticks.row(i)
            parts.append("%d %d %d %d %d %d %d %d %d" % (r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]))
        if not self.alive:
            o = self.outcome
            parts.append("%d %d %d %d %d %d %d %d %d" % (o.reason, o.phase, o.ticks, o.hops, o.state, o.fault,
                                                     o.detail, o.brake_fault, 1 if o.safed else 0))
        return " ".join(parts)
