"""Expedited SDO client (upload and download of objects up to 4 bytes).

A non-blocking state machine: ``upload``/``download`` send the request, the owner
feeds every frame from 0x580+id to ``on_frame`` and calls ``poll(now_us)`` until the
state leaves BUSY. For commissioning only: never in the control tick.
"""

from firmware.compat import const
from firmware.epos2 import cob
from firmware.ticks import ticks_diff

IDLE = const(0)
BUSY = const(1)
DONE = const(2)
ABORTED = const(3)  # the server aborted: see ``abort_code``
TIMEOUT = const(4)  # no answer within ``timeout_us``
PROTOCOL = const(5)  # an answer we cannot use (e.g. a segmented upload)
SEND_FAILED = const(6)  # the port refused the request: see ``port_status``

ABORT_TOGGLE = const(0x05030000)
ABORT_TIMEOUT = const(0x05040000)
ABORT_COMMAND = const(0x05040001)
ABORT_UNSUPPORTED_ACCESS = const(0x06010000)
ABORT_WRITE_ONLY = const(0x06010001)
ABORT_READ_ONLY = const(0x06010002)
ABORT_NO_OBJECT = const(0x06020000)
ABORT_NOT_MAPPABLE = const(0x06040041)
ABORT_PDO_LENGTH = const(0x06040042)
ABORT_PARAM_INCOMPATIBLE = const(0x06040043)
ABORT_HARDWARE = const(0x06060000)
ABORT_TYPE_LENGTH = const(0x06070010)
ABORT_NO_SUBINDEX = const(0x06090011)
ABORT_VALUE_RANGE = const(0x06090030)
ABORT_VALUE_TOO_HIGH = const(0x06090031)
ABORT_VALUE_TOO_LOW = const(0x06090032)
ABORT_GENERAL = const(0x08000000)
ABORT_STORE = const(0x08000020)
ABORT_LOCAL_CONTROL = const(0x08000021)
ABORT_DEVICE_STATE = const(0x08000022)
ABORT_NO_DATA = const(0x060A0023)
ABORT_MAXON_NMT_STATE = const(0x0F00FFC0)

_ABORTS = (
    (ABORT_TOGGLE, "TOGGLE_NOT_ALTERNATED"),
    (ABORT_TIMEOUT, "SDO_TIMEOUT"),
    (ABORT_COMMAND, "INVALID_COMMAND_SPECIFIER"),
    (ABORT_UNSUPPORTED_ACCESS, "UNSUPPORTED_ACCESS"),
    (ABORT_WRITE_ONLY, "WRITE_ONLY_OBJECT"),
    (ABORT_READ_ONLY, "READ_ONLY_OBJECT"),
    (ABORT_NO_OBJECT, "OBJECT_DOES_NOT_EXIST"),
    (ABORT_NOT_MAPPABLE, "OBJECT_NOT_MAPPABLE"),
    (ABORT_PDO_LENGTH, "PDO_LENGTH_EXCEEDED"),
    (ABORT_PARAM_INCOMPATIBLE, "PARAMETER_INCOMPATIBLE"),
    (ABORT_HARDWARE, "HARDWARE_ERROR"),
    (ABORT_TYPE_LENGTH, "TYPE_LENGTH_MISMATCH"),
    (ABORT_NO_SUBINDEX, "SUBINDEX_DOES_NOT_EXIST"),
    (ABORT_VALUE_RANGE, "VALUE_RANGE_EXCEEDED"),
    (ABORT_VALUE_TOO_HIGH, "VALUE_TOO_HIGH"),
    (ABORT_VALUE_TOO_LOW, "VALUE_TOO_LOW"),
    (ABORT_GENERAL, "GENERAL_ERROR"),
    (ABORT_STORE, "CANNOT_STORE"),
    (ABORT_LOCAL_CONTROL, "LOCAL_CONTROL"),
    (ABORT_DEVICE_STATE, "WRONG_DEVICE_STATE"),
    (ABORT_NO_DATA, "NO_DATA_AVAILABLE"),
    (ABORT_MAXON_NMT_STATE, "WRONG_NMT_STATE"),
)

_STATE_NAMES = ("IDLE", "BUSY", "DONE", "ABORTED", "TIMEOUT", "PROTOCOL", "SEND_FAILED")


def abort_name(code):
    """Name of an SDO abort code; unknown codes are shown in hex."""
    for value, name in _ABORTS:
        if value == code:
            return name
    return "ABORT_0x%08X" % code


def state_name(state):
    if 0 <= state < len(_STATE_NAMES):
        return _STATE_NAMES[state]
    return "UNKNOWN"


class SdoClient:
    """Expedited SDO client for one server (node ``node_id``).

    After DONE, ``value`` holds the uploaded unsigned value (``signed(bits)`` for a
    signed view). One transfer at a time; a new request replaces a pending one.
    """

    def __init__(self, port, node_id, timeout_us=100000):
        self.port = port
        self.node_id = node_id
        self.rx_id = cob.SDO_TX + node_id
        self.tx_id = cob.SDO_RX + node_id
        self.timeout_us = timeout_us
        self._buf = bytearray(8)
        self.state = IDLE
        self.index = 0
        self.subindex = 0
        self.value = 0
        self.size = 0
        self.abort_code = 0
        self.port_status = 0
        self.written = 0
        self._upload = False
        self._started_us = 0

    def _begin(self, now_us, command, index, subindex, value, size):
        b = self._buf
        b[0] = command
        b[1] = index & 0xFF
        b[2] = (index >> 8) & 0xFF
        b[3] = subindex & 0xFF
        for i in range(4):
            b[4 + i] = (value >> (8 * i)) & 0xFF if i < size else 0
        self.index = index
        self.subindex = subindex
        self.abort_code = 0
        self.value = 0
        self._started_us = now_us
        self.port_status = self.port.send(self.tx_id, b, 8)
        self.state = BUSY if self.port_status == 0 else SEND_FAILED
        return self.port_status

    def upload(self, now_us, index, subindex):
        """Request object ``index:subindex``; returns the port status."""
        self._upload = True
        self.size = 0
        return self._begin(now_us, 0x40, index, subindex, 0, 0)

    def download(self, now_us, index, subindex, value, size):
        """Write ``value`` (``size`` 1, 2 or 4 bytes, little-endian) to the object."""
        if size < 1 or size > 4:
            self.state = PROTOCOL
            return -3
        self._upload = False
        self.size = size
        self.written = value  # for describe(): a refusal names the value too
        # expedited, size indicated, n = 4 - size unused bytes
        command = 0x23 | ((4 - size) << 2)
        return self._begin(now_us, command, index, subindex, value & ((1 << (8 * size)) - 1), size)

    def on_frame(self, data, dlc):
        """Feed one frame received on 0x580+id; frames of other transfers are ignored."""
        if self.state != BUSY or dlc < 8:
            return
        if (data[1] | (data[2] << 8)) != self.index or data[3] != self.subindex:
            return
        command = data[0]
        scs = command >> 5
        if scs == 4:  # abort
            self.abort_code = data[4] | (data[5] << 8) | (data[6] << 16) | (data[7] << 24)
            self.state = ABORTED
        elif self._upload and scs == 2:
            if not command & 0x02:  # segmented: not supported by this client
                self._send_abort(ABORT_COMMAND)
                self.state = PROTOCOL
                return
            n = 4
            if command & 0x01:
                n = 4 - ((command >> 2) & 0x03)
            v = 0
            for i in range(n):
                v |= data[4 + i] << (8 * i)
            self.value = v
            self.size = n
            self.state = DONE
        elif not self._upload and scs == 3:
            self.state = DONE
        else:
            self.state = PROTOCOL

    def poll(self, now_us):
        """Current state; turns BUSY into TIMEOUT (and aborts the server) when late."""
        if self.state == BUSY and ticks_diff(now_us, self._started_us) > self.timeout_us:
            self._send_abort(ABORT_TIMEOUT)
            self.abort_code = ABORT_TIMEOUT
            self.state = TIMEOUT
        return self.state

    def signed(self, bits):
        """``value`` read as a two's-complement integer of ``bits`` bits."""
        v = self.value & ((1 << bits) - 1)
        if v & (1 << (bits - 1)):
            v -= 1 << bits
        return v

    def _send_abort(self, code):
        b = self._buf
        b[0] = 0x80
        b[1] = self.index & 0xFF
        b[2] = (self.index >> 8) & 0xFF
        b[3] = self.subindex & 0xFF
        b[4] = code & 0xFF
        b[5] = (code >> 8) & 0xFF
        b[6] = (code >> 16) & 0xFF
        b[7] = (code >> 24) & 0xFF
        self.port.send(self.tx_id, b, 8)

    def describe(self):
        """Readable outcome of the last transfer (commissioning logs)."""
        s = "SDO %s 0x%04X:%02X%s %s" % (
            "upload" if self._upload else "download",
            self.index,
            self.subindex,
            "" if self._upload else " = %d" % self.written,
            state_name(self.state),
        )
        if self.state == ABORTED or self.state == TIMEOUT:
            s += " (%s, 0x%08X)" % (abort_name(self.abort_code), self.abort_code)
        return s
