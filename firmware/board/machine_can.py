"""``machine.CAN`` (MicroPython >= 1.28: stm32, then alif and mimxrt) as a firmware CAN port.

The documented API (docs/library/machine.CAN.rst of MicroPython 1.28/1.29) and what
this port does with each of its outcomes:

- ``send(id, data, flags)`` queues into a priority-ordered transmit queue of
  ``TX_QUEUE_LEN`` and returns the buffer index, or ``None`` when the queue is full or
  (without ``FLAG_UNORDERED``) a frame of the same id is still queued: ERR_FULL here,
  counted in ``tx_full`` (the drive must see SDO requests and PDOs of one id in order,
  so the port never passes FLAG_UNORDERED). In the bus-off state, or stopped, send
  raises OSError: ERR_LINK, checked with ``state()`` first so nothing raises in the tick.
- ``state()``: STATE_ACTIVE / STATE_WARNING send as usual; STATE_PASSIVE still sends
  (the controller only stops signalling active errors) and counts ``passive_sends``;
  STATE_BUS_OFF stays until ``restart()`` (``restart`` here, never automatic: the
  drive's heartbeat consumer ends the torque meanwhile).
- ``recv(list)`` fills [id, memoryview resized to the DLC, flags, errors] without
  allocating, or returns None. Frames with FLAG_RTR or FLAG_EXT_ID are skipped
  (``rx_skipped``); the error bits RECV_ERR_OVERRUN (frames were lost) and
  RECV_ERR_FULL (the FIFO is full) are counted in ``rx_overruns`` / ``rx_full``.

The constants are read from the CAN object itself (their values are port specific).
All per-tick methods are allocation-free.
"""

from firmware.compat import const
from firmware.ports import ERR_ARG, ERR_FULL, ERR_LINK, OK

_MAX_RX_SKIP = const(16)  # unusable frames (RTR, extended) skipped per recv_into


class MachineCanPort:
    """CAN port on an initialised ``machine.CAN`` object (see ``open_machine_can``)."""

    def __init__(self, can):
        self.can = can
        self._bus_off = can.STATE_BUS_OFF
        self._stopped = can.STATE_STOPPED
        self._passive = can.STATE_PASSIVE
        self._skip_flags = can.FLAG_RTR | can.FLAG_EXT_ID
        self._err_overrun = can.RECV_ERR_OVERRUN
        self._err_full = can.RECV_ERR_FULL
        self._rx_buf = bytearray(8)
        self._rx_list = [0, memoryview(self._rx_buf), 0, 0]
        self._tx_buf = bytearray(8)
        mv = memoryview(self._tx_buf)
        self._tx_views = [mv[:k] for k in range(9)]
        self.tx_full = 0
        self.passive_sends = 0
        self.rx_skipped = 0
        self.rx_overruns = 0
        self.rx_full = 0

    def send(self, can_id, data, n):
        if n < 0 or n > 8 or can_id < 0 or can_id > 0x7FF:
            return ERR_ARG
        can = self.can
        st = can.state()
        if st == self._bus_off or st == self._stopped:
            return ERR_LINK
        if st == self._passive:
            self.passive_sends += 1
        buf = self._tx_buf
        for i in range(n):
            buf[i] = data[i]
        try:
            idx = can.send(can_id, self._tx_views[n], 0)
        except OSError:  # went bus-off between state() and send()
            return ERR_LINK
        if idx is None:
            self.tx_full += 1
            return ERR_FULL
        return OK

    def recv_into(self, msg):
        can = self.can
        lst = self._rx_list
        skipped = 0
        while skipped < _MAX_RX_SKIP:
            if can.recv(lst) is None:
                return False
            errs = lst[3]
            if errs:
                if errs & self._err_overrun:
                    self.rx_overruns += 1
                if errs & self._err_full:
                    self.rx_full += 1
            if lst[2] & self._skip_flags:
                skipped += 1
                self.rx_skipped += 1
                continue
            src = lst[1]  # resized to the DLC by recv
            n = len(src)
            dst = msg[2]
            for i in range(n):
                dst[i] = src[i]
            msg[0] = lst[0]
            msg[1] = n
            return True
        return False

    def restart(self):
        """Leave bus-off (machine.CAN.restart; also drops what was queued to send)."""
        self.can.restart()


def open_machine_can(bus=1, bitrate=1000000, can_class=None):
    """``machine.CAN(bus, bitrate)`` in normal mode accepting every frame, as a port.
    ``can_class``: the CAN class to use (default ``machine.CAN``)."""
    if can_class is None:
        from machine import CAN as can_class
    can = can_class(bus, bitrate)
    can.set_filters(None)  # receive all: the clients pick their COB-IDs
    return MachineCanPort(can)
