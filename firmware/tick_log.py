"""An allocation-free recorder of control-tick records for the board.

``TickLog(capacity)`` keeps the last ``capacity`` ``TickRecord``s as rows of integers
in preallocated lists; ``append(rec)`` (the ``ControlLoop`` recorder interface) copies
the nine fields and allocates nothing. A harness reads the rows with ``row(i)`` (oldest
first) and empties the log with ``clear()``; a board could keep the last second of
ticks for a post-mortem in the same way. ``overwritten`` counts rows lost to a full log.
"""

FIELDS = ("t_us", "state", "velocity_rpm", "statusword", "motor_torque_uNm", "current_mA", "brake",
          "impulse_uNms", "fault")


class TickLog:
    """Ring of the last ``capacity`` tick records (nine ints each)."""

    def __init__(self, capacity=16):
        if capacity < 1:
            raise ValueError("TickLog capacity must be >= 1, got %r" % (capacity,))
        self.capacity = capacity
        self._rows = [[0] * 9 for _ in range(capacity)]
        self._head = 0
        self.n = 0
        self.overwritten = 0

    def append(self, rec):
        """Copy one record in (the oldest row is overwritten when full)."""
        cap = self.capacity
        if self.n == cap:
            self._head = (self._head + 1) % cap
            self.n -= 1
            self.overwritten += 1
        r = self._rows[(self._head + self.n) % cap]
        r[0] = rec.t_us
        r[1] = rec.state
        r[2] = rec.velocity_rpm
        r[3] = rec.statusword
        r[4] = rec.motor_torque_uNm
        r[5] = rec.current_mA
        r[6] = rec.brake
        r[7] = rec.impulse_uNms
        r[8] = rec.fault
        self.n += 1

    def row(self, i):
        """The i-th row held, oldest first (a list of nine ints, reused)."""
        return self._rows[(self._head + i) % self.capacity]

    def clear(self):
        self._head = 0
        self.n = 0
