"""Brake link framing (host <-> Arduino), shared by the firmware client and the emulator.

Frame (all multi-byte fields little-endian)::

    0xA5 | LEN | TYPE | SEQ | PAYLOAD[LEN] | CRC16 lo | CRC16 hi

LEN is the payload length (0..MAX_PAYLOAD). The CRC is CRC-16/CCITT-FALSE
(poly 0x1021, init 0xFFFF, no reflection, no final xor; check "123456789" -> 0x29B1)
over LEN, TYPE, SEQ and PAYLOAD. The full specification and the payload of each
message type are in firmware/arduino_brake/README.md; the C++ twin is
firmware/arduino_brake/brake_protocol.cpp.

Everything here works on preallocated buffers and small ints so that the control
tick never allocates. Board times on the wire are u32 microseconds; ``get_u30``
reads them modulo 2**30 (the ticks period) so they stay small ints on MicroPython
and can be compared with ``ticks_diff``.
"""

from firmware.compat import const

START = const(0xA5)
MAX_PAYLOAD = const(8)
OVERHEAD = const(6)  # start, len, type, seq, crc16
MAX_FRAME = const(14)  # OVERHEAD + MAX_PAYLOAD
PROTOCOL_VERSION = const(1)

# host -> board
T_ENGAGE = const(0x01)
T_RELEASE = const(0x02)
T_PING = const(0x03)
T_CONFIG = const(0x04)
T_RESYNC = const(0x05)  # start the sequence windows over (any state, any SEQ)
# board -> host
T_READY = const(0x81)
T_ACK = const(0x82)
T_IN_PLACE = const(0x83)
T_HEARTBEAT = const(0x84)
T_NAK = const(0x85)
T_SYNCED = const(0x86)  # RESYNC's answer

# payload lengths per type (a frame with another length is refused)
LEN_ENGAGE = const(0)
LEN_RELEASE = const(0)
LEN_PING = const(0)
LEN_CONFIG = const(3)  # released_deg u8, engaged_deg u8, engage_travel_deg u8
LEN_RESYNC = const(0)
LEN_READY = const(6)  # proto_version u8, fw_version u8, board_us u32
LEN_ACK = const(5)  # command type u8, actuation board_us u32
LEN_IN_PLACE = const(5)  # command type u8, in-place board_us u32
LEN_HEARTBEAT = const(7)  # board_us u32, rx_errors u16, state u8
LEN_NAK = const(2)  # reason u8, offending type u8
LEN_SYNCED = const(6)  # board_us u32, state u8 (HEARTBEAT's bits), last command's SEQ u8 before (0: none)

# HEARTBEAT state bits
STATE_ENGAGED = const(0x01)  # commanded engaged
STATE_INSERTED = const(0x02)  # block in the gap (servo model)
STATE_MOVING = const(0x04)  # servo travelling
STATE_HOST_LOST = const(0x08)  # the board released on its own: the host fell silent

# Sequence numbers 1..255 (0 is READY's), in two spaces: commands (ENGAGE, RELEASE,
# CONFIG) and PINGs. A SEQ 1..SEQ_WINDOW ahead of the last accepted one of its space is
# new, anything else stale (replayed, delayed, forged) and rejected; see the README.
# A RESYNC (any SEQ, answered SYNCED with the same SEQ) releases the brake, restores the
# board's built-in geometry and starts both windows over: the next SEQ of each is new.
SEQ_WINDOW = const(127)

_MASK30 = const(0x3FFFFFFF)


def seq_ahead(seq, ref):
    """How far (0..254) ``seq`` is ahead of ``ref`` in the cyclic space 1..255."""
    return (seq - ref + 255) % 255


def expected_length(msg_type):
    """Payload length in bytes required for ``msg_type``, or -1 for an unknown type."""
    if msg_type == T_ENGAGE or msg_type == T_RELEASE or msg_type == T_PING or msg_type == T_RESYNC:
        return 0
    if msg_type == T_CONFIG:
        return LEN_CONFIG
    if msg_type == T_READY:
        return LEN_READY
    if msg_type == T_ACK or msg_type == T_IN_PLACE:
        return LEN_ACK
    if msg_type == T_HEARTBEAT:
        return LEN_HEARTBEAT
    if msg_type == T_NAK:
        return LEN_NAK
    if msg_type == T_SYNCED:
        return LEN_SYNCED
    return -1


def crc16_update(crc, byte):
    """One byte into CRC-16/CCITT-FALSE; ``crc`` and the result are 0..0xFFFF."""
    crc ^= byte << 8
    for _ in range(8):
        if crc & 0x8000:
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF
        else:
            crc = (crc << 1) & 0xFFFF
    return crc


def crc16(buf, start, end):
    """CRC-16/CCITT-FALSE of ``buf[start:end]`` without slicing."""
    crc = 0xFFFF
    i = start
    while i < end:
        crc = crc16_update(crc, buf[i])
        i += 1
    return crc


def put_u16(buf, off, value):
    buf[off] = value & 0xFF
    buf[off + 1] = (value >> 8) & 0xFF


def put_u32(buf, off, value):
    """Write the low 32 bits of ``value`` (board time, us) little-endian."""
    buf[off] = value & 0xFF
    buf[off + 1] = (value >> 8) & 0xFF
    buf[off + 2] = (value >> 16) & 0xFF
    buf[off + 3] = (value >> 24) & 0xFF


def get_u16(buf, off):
    return buf[off] | (buf[off + 1] << 8)


def get_u30(buf, off):
    """A little-endian u32 at ``off`` modulo 2**30 (stays a small int on MicroPython)."""
    return (buf[off] | (buf[off + 1] << 8) | (buf[off + 2] << 16) | ((buf[off + 3] & 0x3F) << 24)) & _MASK30


def encode_into(out, msg_type, seq, payload, n):
    """Write one frame carrying ``payload[:n]`` into ``out``; returns the frame length.

    ``out`` needs OVERHEAD + n bytes; ``payload`` may be None when ``n`` is 0.
    Returns -1 (and writes nothing) when ``n`` is out of range or ``out`` is too short.
    """
    total = n + OVERHEAD
    if n < 0 or n > MAX_PAYLOAD or len(out) < total:
        return -1
    out[0] = START
    out[1] = n
    out[2] = msg_type & 0xFF
    out[3] = seq & 0xFF
    i = 0
    while i < n:
        out[4 + i] = payload[i]
        i += 1
    crc = crc16(out, 1, 4 + n)
    out[4 + n] = crc & 0xFF
    out[5 + n] = crc >> 8
    return total


def encode(msg_type, seq, payload=b""):
    """Allocating convenience for tests and the emulator: the frame as bytes."""
    n = len(payload)
    if n > MAX_PAYLOAD:
        raise ValueError("brake frame payload too long: %d > %d bytes" % (n, MAX_PAYLOAD))
    out = bytearray(OVERHEAD + n)
    encode_into(out, msg_type, seq, payload, n)
    return bytes(out)


class FrameParser:
    """Byte-at-a-time frame receiver that resynchronises after garbage.

    Usage (allocation-free)::

        parser.push(byte)
        while parser.next_frame():
            use(parser.msg_type, parser.seq, parser.payload, parser.length)

    A candidate frame starts at a START byte. If its length is impossible or its CRC
    does not match, only that START byte is discarded and the following bytes are
    scanned again, so a real frame hidden inside a false candidate is still found.
    Bytes dropped while hunting and bad frames are counted.
    """

    def __init__(self):
        self._buf = bytearray(MAX_FRAME)
        self._n = 0
        self.payload = bytearray(MAX_PAYLOAD)
        self.length = 0
        self.msg_type = 0
        self.seq = 0
        self.frames = 0  # good frames
        self.crc_errors = 0
        self.length_errors = 0
        self.skipped_bytes = 0  # bytes outside any frame (garbage, broken starts)

    @property
    def errors(self):
        """Bad frames seen (CRC or length)."""
        return self.crc_errors + self.length_errors

    def reset(self):
        """Forget any partial frame (e.g. after the link was reopened)."""
        self._n = 0

    def push(self, byte):
        """Append one received byte (0..255). Call ``next_frame`` after each push."""
        if self._n >= MAX_FRAME:  # only if next_frame was not called: keep going
            self._discard(1)
        self._buf[self._n] = byte
        self._n += 1

    def next_frame(self):
        """Take the next complete good frame from the buffer; True when one is ready."""
        buf = self._buf
        while self._n > 0:
            if buf[0] != START:
                self._discard(1)
                continue
            if self._n < 2:
                return False
            n = buf[1]
            if n > MAX_PAYLOAD:
                self.length_errors += 1
                self._discard(1)
                continue
            total = n + OVERHEAD
            if self._n < total:
                return False
            crc = crc16(buf, 1, 4 + n)
            if (buf[4 + n] | (buf[5 + n] << 8)) != crc:
                self.crc_errors += 1
                self._discard(1)
                continue
            self.msg_type = buf[2]
            self.seq = buf[3]
            self.length = n
            payload = self.payload
            i = 0
            while i < n:
                payload[i] = buf[4 + i]
                i += 1
            self.frames += 1
            self._shift(total)
            return True
        return False

    def _discard(self, k):
        """Drop ``k`` bytes that belong to no frame, then skip to the next START."""
        buf = self._buf
        n = self._n
        i = k
        while i < n and buf[i] != START:
            i += 1
        self.skipped_bytes += i
        self._shift(i)

    def _shift(self, k):
        # manual copy: a slice would allocate on MicroPython
        buf = self._buf
        n = self._n
        i = k
        while i < n:
            buf[i - k] = buf[i]
            i += 1
        self._n = n - k if n > k else 0
