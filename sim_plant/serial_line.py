"""One direction of the brake board's UART line, with its line time.

A byte sent at ``t_ns`` starts when the line is free and arrives ``byte_ns`` later
(one 8N1 frame: start bit, 8 data bits, stop bit); the bytes of a burst follow one
another back to back. Times are unwrapped host nanoseconds (ints).
"""

from __future__ import annotations

# 10 bits at 115200 baud, the brake link's rate (firmware/arduino_brake/arduino_brake.ino)
BYTE_NS = 10 * 1000000000 // 115200  # 86805 ns


class SerialLine:
    """Bytes on the wire, in order, each with its arrival time."""

    def __init__(self, byte_ns: int = BYTE_NS) -> None:
        if not isinstance(byte_ns, int) or byte_ns < 0:
            raise ValueError("byte_ns must be an int >= 0, got %r" % (byte_ns,))
        self.byte_ns = byte_ns
        self._q: list[tuple[int, int]] = []  # (arrival ns, byte), oldest first
        self._head = 0
        self._free_ns = 0  # when the last byte queued has arrived

    def send(self, t_ns: int, data: bytes | bytearray) -> None:
        """Queue ``data`` at ``t_ns``: the first byte starts once the line is free."""
        t = t_ns if t_ns > self._free_ns else self._free_ns
        for b in data:
            t += self.byte_ns
            self._q.append((t, b))
        self._free_ns = t

    def next_ns(self) -> int | None:
        """Arrival time of the oldest byte on the wire, or None."""
        return self._q[self._head][0] if self._head < len(self._q) else None

    def pop(self) -> tuple[int, int]:
        """(arrival ns, byte) of the oldest byte on the wire."""
        item = self._q[self._head]
        self._head += 1
        if self._head == len(self._q):
            self._q.clear()
            self._head = 0
        return item

    def take(self, t_ns: int) -> bytes:
        """The bytes that have arrived by ``t_ns``, in order."""
        out = bytearray()
        while self._head < len(self._q) and self._q[self._head][0] <= t_ns:
            out.append(self._q[self._head][1])
            self._head += 1
        if self._head == len(self._q):
            self._q.clear()
            self._head = 0
        return bytes(out)

    def clear(self) -> None:
        """The line is cut (a reset): what was on it is lost."""
        self._q.clear()
        self._head = 0
