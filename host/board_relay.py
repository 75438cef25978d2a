"""The board's whole firmware driven one wait at a time from CPython.

``firmware.board.relay.BoardSession`` runs the board entry point (``firmware.board.main
.steps``: brake READY, EPOS2 commissioning, the control loop with its recorder) against
relay ports; each ``step(ints)`` hands it the time and what the devices sent, runs it to
its next wait and returns what the board sent as a line of integers. Two drivers with
one interface, so that a harness cannot tell them apart except by the runtime:

- ``LocalBoard``: the BoardSession in this CPython process;
- ``MicroPythonBoard``: the BoardSession inside a ``MicroPythonSession`` (the pinned
  MicroPython under Node); its configuration's derived integers are checked equal to
  CPython's (``ControllerRelayMismatch`` otherwise).

``step(now_us, flags, interrupt, frames, data) -> BoardReply``; ``frames`` are
(can_id, bytes) pairs, ``data`` the brake link's bytes. ``FLAG_STOP``/``FLAG_BUS_OFF``
make ``flags``.
"""

from __future__ import annotations

import json
import time
from collections import namedtuple
from typing import Sequence

from host.micropython_runtime import INT32_LIMIT, MicroPythonError, MicroPythonSession, check_derived

FLAG_STOP = 1  # operator stop
FLAG_BUS_OFF = 2  # the board's CAN adapter is bus-off: its sends fail with ERR_LINK
INTERRUPT_NONE, INTERRUPT_KBD, INTERRUPT_CLOSE = 0, 1, 2
OUTCOME_FIELDS = ("reason", "phase", "ticks", "hops", "state", "fault", "detail", "brake_fault", "safed")

BoardReply = namedtuple("BoardReply", "alive deadline alloc_bytes cost_us phase frames data ticks outcome")
BoardReply.__doc__ = """One step's answer: ``alive`` (bool), ``deadline`` (the board's next
wait, ticks us), ``alloc_bytes`` (heap the run allocated in the step; -1 on CPython),
``cost_us`` (the runtime's time for the step), ``phase`` (firmware.board.main.PHASE_*),
``frames`` [(can_id, bytes)], ``data`` (bytes to the brake), ``ticks`` [9-tuples of the
control ticks run, firmware.tick_log.FIELDS], ``outcome`` (dict of OUTCOME_FIELDS once
the run has ended, else None)."""


def board_config_text(config: dict) -> str:
    """The board configuration dict as the JSON text both runtimes parse."""
    return json.dumps(config, sort_keys=True)


def encode_step(now_us: int, flags: int, interrupt: int, frames: Sequence[tuple[int, bytes]],
                data: bytes) -> list[int]:
    """The ints of one BoardSession.step request."""
    v = [now_us, flags, interrupt, len(frames)]
    for can_id, payload in frames:
        n = len(payload)
        v.append(can_id)
        v.append(n)
        v.extend(payload)
        v.extend((0,) * (8 - n))
    v.append(len(data))
    v.extend(data)
    return v


def parse_reply(v: Sequence[int]) -> BoardReply:
    """BoardReply from the ints of a BoardSession.step reply."""
    alive, deadline, alloc, cost, phase, nf = v[:6]
    k = 6
    frames = []
    for _ in range(nf):
        frames.append((v[k], bytes(v[k + 2:k + 2 + v[k + 1]])))
        k += 10
    nb = v[k]
    data = bytes(v[k + 1:k + 1 + nb])
    k += 1 + nb
    nt = v[k]
    k += 1
    ticks = [tuple(v[k + 9 * i:k + 9 * i + 9]) for i in range(nt)]
    k += 9 * nt
    outcome = None
    if not alive:
        outcome = dict(zip(OUTCOME_FIELDS, v[k:k + 9]))
    return BoardReply(bool(alive), deadline, alloc, cost, phase, frames, data, ticks, outcome)


class LocalBoard:
    """The board firmware in this CPython process (the reference run)."""

    runtime = "cpython"

    def __init__(self, config: dict, start_us: int = 0, ticks: int | None = None) -> None:
        from firmware.board.relay import BoardSession

        self.session = BoardSession(json.loads(board_config_text(config)), start_us, ticks,
                                    cost_clock=lambda: time.perf_counter_ns() // 1000)
        self.cfg = self.session.cfg

    def step(self, now_us: int, flags: int = 0, interrupt: int = 0, frames: Sequence[tuple[int, bytes]] = (),
             data: bytes = b"") -> BoardReply:
        """One BoardSession step (see the module docstring)."""
        line = self.session.step(encode_step(now_us, flags, interrupt, frames, data))
        return parse_reply([int(x) for x in line.split()])


_BOARD_CODE = """
import json as _json
from firmware.board.relay import BoardSession as _BS
try:
    from js import performance as _perf  # microsecond resolution; time.ticks_us has 1 ms here
    def _cost_us():
        return int(_perf.now() * 1000.0)
except ImportError:
    _cost_us = None
%(name)s = _BS(_json.loads(%(config)r), %(start)d, %(ticks)s, cost_clock=_cost_us)
%(name)s_heap = [0, 0, 0, 0]  # live heap after a collection: last, max; peak live + step alloc; steps
if %(trace)s:
    import gc as _gc
    def %(name)s_step(*v):
        _gc.collect()  # live heap only: the garbage of earlier steps is not the firmware's
        h = %(name)s_heap
        live = _gc.mem_alloc()
        r = %(name)s.step(v)
        a = %(name)s.last_alloc
        h[0] = live
        if live > h[1]:
            h[1] = live
        if a > 0 and live + a > h[2]:
            h[2] = live + a
        if live > h[2]:
            h[2] = live
        h[3] += 1
        return r
else:
    def %(name)s_step(*v):
        return %(name)s.step(v)
def %(name)s_heapinfo(line):
    import gc
    h = %(name)s_heap
    return '%%d %%d %%d %%d %%d' %% (h[0], h[1], h[2], h[3], gc.mem_free() + gc.mem_alloc())
def %(name)s_derived(line):
    c = %(name)s.cfg.controller
    return ' '.join(['%%d' %% getattr(c, n) for n in line.split()])
"""


class MicroPythonBoard:
    """The board firmware inside a MicroPython session, one ``call_ints`` per step."""

    runtime = "micropython"
    _count = 0

    def __init__(self, session: MicroPythonSession, config: dict, start_us: int = 0, ticks: int | None = None,
                 trace_heap: bool = False) -> None:
        from firmware.board import board_config

        text = board_config_text(config)
        self.cfg = board_config.build(json.loads(text))  # refuses bad values here, same ConfigError
        MicroPythonBoard._count += 1
        self.name = "_board%d" % MicroPythonBoard._count
        self.session = session
        session.exec(_BOARD_CODE % {"name": self.name, "config": text, "start": start_us,
                                    "ticks": "None" if ticks is None else "%d" % ticks,
                                    "trace": "True" if trace_heap else "False"})
        check_derived(session, self.name + "_derived", self.cfg.controller)
        self._fn = self.name + "_step"

    def step(self, now_us: int, flags: int = 0, interrupt: int = 0, frames: Sequence[tuple[int, bytes]] = (),
             data: bytes = b"") -> BoardReply:
        """One BoardSession step inside MicroPython (see the module docstring)."""
        v = encode_step(now_us, flags, interrupt, frames, data)
        if not -INT32_LIMIT <= now_us < INT32_LIMIT:
            raise ValueError("board time %d is outside int32" % now_us)
        reply = self.session.request("I %s %s\n" % (self._fn, " ".join(["%d" % x for x in v])))
        if reply[:2] != "R ":
            raise MicroPythonError("unexpected reply to a board step: %r" % reply)
        return parse_reply([int(x) for x in reply[2:].split()])

    def heap(self) -> dict[str, int]:
        """With ``trace_heap``: {'live_bytes' (after a collection, last step),
        'live_max_bytes', 'peak_bytes' (live + what one step allocated, max), 'steps',
        'heap_bytes' (the interpreter's heap)}. The live heap holds the interpreter's
        modules, the firmware's objects and the relay's buffers."""
        v = [int(x) for x in self.session.call(self.name + "_heapinfo", "").split()]
        return dict(zip(("live_bytes", "live_max_bytes", "peak_bytes", "steps", "heap_bytes"), v))

    def close(self) -> None:
        """Forget the board's objects in the interpreter (the session stays up)."""
        self.session.exec("del %s, %s_step, %s_derived, %s_heap, %s_heapinfo\n" % ((self.name,) * 5))
