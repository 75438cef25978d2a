# cython: annotation_typing=False
"""Heartbeats of the emulated EPOS2 (``Heartbeat``, a part of ``Epos2Emulator``): the
drive's own, produced every 0x1017 ms, and the ones it consumes (0x1016: up to two
producers, each with its timeout). A consumed producer is watched from its first
heartbeat on; its loss is reported once (the drive's state machine reacts, 0x6007),
and watching starts again at the next heartbeat.

(``annotation_typing=False``: see dictionary.py.)
"""

from __future__ import annotations

from collections.abc import Callable

from sim_plant.epos2_emulator.dictionary import DriveDictionary


class Heartbeat:
    """Heartbeat production and consumption of one emulated drive (see module docstring).

    ``next_s``: when the next heartbeat goes out [s] (None: not producing);
    ``consumers``: producer node -> when its last heartbeat came [s] (empty: nothing
    watched). ``emit(can_id, data)`` sends a frame, ``clock()`` is the drive's time [s].
    """

    def __init__(self, dictionary: DriveDictionary, emit: Callable[[int, bytes], None], node_id: int,
                 clock: Callable[[], float]) -> None:
        self.node_id = node_id
        self._cache = dictionary.cache  # the same dict, never rebound: cleared in place
        self._od = dictionary.value
        self._emit = emit
        self._clock = clock
        self.reset()
        dictionary.writers[0x1017] = self._write_period
        dictionary.writers[0x1016] = self._write_consumers

    def reset(self) -> None:
        """Power-on: not producing, nothing watched."""
        self.next_s: float | None = None
        self.consumers: dict[int, float] = {}

    def period_s(self) -> float:
        """The producer period (0x1017) [s]; 0 when not producing."""
        return self._od(0x1017, 0) / 1000.0

    def start(self, now_s: float) -> None:
        """Boot-up at ``now_s`` [s]: the first heartbeat one period later (if producing)."""
        self.next_s = now_s + self.period_s() if self.period_s() else None

    def produce(self, nmt_state: int) -> None:
        """Send the heartbeat due at ``next_s`` with ``nmt_state``; schedule the next one."""
        due_s = self.next_s
        assert due_s is not None, "produce() sends a heartbeat that is due: next_s is set"
        self._emit(0x700 + self.node_id, bytes([nmt_state]))
        period = self.period_s()
        self.next_s = due_s + period if period else None

    def on_frame(self, can_id: int, data: bytes, now_s: float) -> bool:
        """A heartbeat frame (0x701..0x77F) at ``now_s`` [s]; False when no entry consumes it."""
        for node, _ in self.consumer_entries():
            if can_id == 0x700 + node and len(data) >= 1:
                self.consumers[node] = now_s
                return True
        return False

    def consumer_entries(self) -> tuple[tuple[int, int], ...]:
        """(producer node, timeout in ms) of the active 0x1016 entries, until the OD changes."""
        entries = self._cache.get(-40)
        if entries is None:
            entries = []
            for sub in (1, 2):
                value = self._od(0x1016, sub)
                node, time_ms = (value >> 16) & 0x7F, value & 0xFFFF
                if node and time_ms:
                    entries.append((node, time_ms))
            entries = tuple(entries)
            self._cache[-40] = entries
        return entries

    def lost(self, now_s: float) -> bool:
        """Whether a watched producer's heartbeat is overdue at ``now_s`` [s] (then
        watching stops until its next heartbeat: one loss, one reaction)."""
        consumers = self.consumers
        entries = self._cache.get(-40)
        if entries is None:
            entries = self.consumer_entries()
        for node, time_ms in entries:
            last = consumers.get(node)
            if last is not None and now_s - last > time_ms / 1000.0:
                consumers.clear()
                return True
        return False

    def _write_period(self, index, subindex, value):
        now_s = self._clock()
        self.next_s = now_s + value / 1000.0 if value else None

    def _write_consumers(self, index, subindex, value):
        self.consumers = {}  # monitoring starts at each producer's first heartbeat
