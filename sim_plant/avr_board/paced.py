"""The AVR image as a real-time brake board: ``AvrBoard`` paced by the wall clock.

``sim_plant.brake_emulator.PtyBrakeEmulator`` serves a board behind a pseudo-terminal,
calling ``advance(now_us)`` with the wall clock every half millisecond or as soon as
the host writes; this subclass runs simavr up to that moment each time and measures
whether it keeps up. All of ``AvrBoard`` stays as it is -- the bytes reach UART0 at
the cycle of their arrival, what the firmware writes leaves one byte time later, the
OCR1A writes drive ``ServoModel`` -- so the fault switches (``never_ack``,
``stall_servo``, ``inject_garbage``, ``hung``, ``vanish``) work as in lock-step.

Keeping up: a step that simulates ``span`` microseconds takes ``took`` microseconds of
wall time inside the runner. Over any window of ``window_us`` simulated time the sum
of ``took`` must stay below ``max_busy`` times the sum of ``span``; a simavr that needs
more wall time than it simulates falls further behind at every step (each step is
longer than the last), so the board fails with ``AvrBoardError`` naming the speed it
reached. A step that starts late because this process was not scheduled is counted
in ``behind_ms`` (how far the AVR was behind the wall clock when a step ended) but
is no failure of simavr's: the next step catches up.

Why not runner.c's own ``--pty`` mode (``PtyAvrBoard``, where the runner owns the pty
and paces itself): the harness must reach the bytes to inject the brake faults (lost
commands, garbage, an unplugged port) and read the servo model at the plant's time;
here they are Python's, as in lock-step, and the pty mode stays the standalone check.
"""

from __future__ import annotations

import collections
import time
from typing import Any

from sim_plant.avr_board.board import CYCLES_PER_US, F_CPU, AvrBoard, AvrBoardError


class PacedAvrBoard(AvrBoard):
    """``AvrBoard`` for a wall-clock caller; ``pacing()`` reports how simavr kept up."""

    def __init__(self, *args: Any, window_us: int = 250000, max_busy: float = 1.0, **kw: Any) -> None:
        if not isinstance(window_us, int) or window_us <= 0:
            raise ValueError("window_us must be an int > 0, got %r" % (window_us,))
        if not 0.0 < max_busy:
            raise ValueError("max_busy must be > 0, got %r" % (max_busy,))
        self.window_us = window_us
        self.max_busy = max_busy
        self._window: collections.deque[tuple[int, int]] = collections.deque()  # (span us, took us) of the latest steps
        self._win_span = 0
        self._win_took = 0
        self.steps = 0
        self.simulated_us = 0  # while the AVR ran (not in its bootloader)
        self.took_us = 0  # wall time spent in simavr for those steps
        self.busy_max = 0.0  # worst window: wall time needed per simulated time
        # per step, the wall clock's lead over the AVR when the step ended, counted in
        # 10 us bins (a rig runs for hours: no list of every step)
        self.behind_bins: collections.Counter[int] = collections.Counter()
        self._wall0_ns: int | None = None  # wall clock at the first simulated step
        self._sim0_us = 0  # and the host time the AVR reached in it
        self._last: tuple[int, int] | None = None  # (wall ns, host us) at the end of the latest step
        super().__init__(*args, **kw)

    def advance(self, now_us: int) -> None:
        """``AvrBoard.advance``, timed: AvrBoardError once simavr falls behind the wall clock."""
        was_running = self._proc is not None and not self.booting
        c0 = self._proc.cycle if self._proc is not None and was_running else 0
        t0 = time.monotonic_ns()
        super().advance(now_us)
        t1 = time.monotonic_ns()
        if not was_running or self._proc is None or self.booting:
            return  # a boot (a process start) is no measure of simavr's speed
        span = self._proc.cycle // CYCLES_PER_US - c0 // CYCLES_PER_US
        if span <= 0:
            return
        took = (t1 - t0) // 1000
        if self._wall0_ns is None:  # the caller read now_us just before this step began
            self._wall0_ns, self._sim0_us = t0, self.t_us
        self.steps += 1
        self.simulated_us += span
        self.took_us += took
        # how far the wall clock is ahead of the AVR now that the step is done
        self.behind_bins[max(0, (t1 - self._wall0_ns) // 1000 - (self.t_us - self._sim0_us)) // 10] += 1
        self._last = (t1, self.t_us)
        self._window.append((span, took))
        self._win_span += span
        self._win_took += took
        while len(self._window) > 1 and self._win_span - self._window[0][0] >= self.window_us:
            s, k = self._window.popleft()
            self._win_span -= s
            self._win_took -= k
        if self._win_span >= self.window_us:
            busy = self._win_took / self._win_span
            self.busy_max = max(self.busy_max, busy)
            if busy > self.max_busy:
                raise AvrBoardError(
                    "simavr cannot keep up with the wall clock: it needed %.0f ms of wall time for the last %.0f ms "
                    "of the AVR's time (%.1f simulated MHz; real time needs %.0f MHz): run fewer jobs on this "
                    "machine, or use --clock lockstep" % (self._win_took / 1e3, self._win_span / 1e3,
                                                           self._win_span * CYCLES_PER_US / max(self._win_took, 1),
                                                           F_CPU / 1e6))

    def reset(self) -> None:
        super().reset()
        self._window = collections.deque()
        self._win_span = self._win_took = 0

    def pacing(self) -> dict[str, Any]:
        """How simavr kept up with the wall clock (for timing.json)."""
        bins = sorted(self.behind_bins.items())
        n = sum(c for _, c in bins)

        def pct(q: float) -> float | None:  # upper edge of the bin that holds the q-th percentile [ms]
            if not n:
                return None
            rank, seen = q / 100.0 * (n - 1), 0
            for b, c in bins:
                seen += c
                if seen > rank:
                    return round((b + 1) * 10 / 1e3, 2)
            return round((bins[-1][0] + 1) * 10 / 1e3, 2)

        mhz = self.simulated_us * CYCLES_PER_US / self.took_us if self.took_us else None
        wall_s: float | None = None
        sim_s: float | None = None
        if self._last is not None and self._wall0_ns is not None:  # both set by the first step
            wall_s = (self._last[0] - self._wall0_ns) / 1e9
            sim_s = (self._last[1] - self._sim0_us) / 1e6
        return {
            # host time the AVR covered (its bootloader included) against the wall clock
            "wall_s": None if wall_s is None else round(wall_s, 3),
            "avr_s": None if sim_s is None else round(sim_s, 3),
            "avr_over_wall": round(sim_s / wall_s, 4) if wall_s and sim_s is not None else None,
            "behind_ms": {"p50": pct(50), "p99": pct(99), "max": pct(100)},
            "simulated_s": round(self.simulated_us / 1e6, 3),
            "simavr_wall_s": round(self.took_us / 1e6, 3),
            "simulated_MHz": None if mhz is None else round(mhz, 1),
            "needed_MHz": F_CPU / 1e6,
            "realtime_headroom": None if mhz is None else round(mhz / (F_CPU / 1e6), 2),
            "busy_max": round(self.busy_max, 3),
            "max_busy": self.max_busy,
            "window_ms": self.window_us / 1e3,
            "steps": self.steps,
            "kept_up": self.busy_max <= self.max_busy,
        }
