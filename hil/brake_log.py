"""The frames of a brake_link.log (``t_us tx|rx hex`` lines, as the harness and the lab
write them), reassembled with the protocol's own parser: read by ``robbit report``
(hil.run_report.decode_brake_log) and by the calibration (hil.calibrate_io)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from firmware.brake import protocol as bp


@dataclass(frozen=True)
class LoggedFrame:
    """One brake-link frame of a brake_link.log: the line's time stamp [us], its
    direction as logged ('tx' host->board, 'rx'), the frame's type, sequence number and
    payload."""

    t_us: int
    direction: str
    msg_type: int
    seq: int
    payload: bytes


def brake_log_frames(path: str, parsers: dict[str, Any] | None = None) -> Iterator[LoggedFrame]:
    """The frames of a brake_link.log (``t_us tx|rx hex`` lines), in order; lines that
    are not such a line are passed over. ``parsers``: the two directions'
    ``FrameParser``s, given to read their error counters afterwards."""
    parsers = parsers if parsers is not None else {"tx": bp.FrameParser(), "rx": bp.FrameParser()}
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            parts = line.split()
            if len(parts) != 3 or parts[1] not in parsers:
                continue
            try:
                t_us, data = int(parts[0]), bytes.fromhex(parts[2])
            except ValueError:
                continue
            parser = parsers[parts[1]]
            for b in data:
                parser.push(b)
                while parser.next_frame():
                    yield LoggedFrame(t_us, parts[1], parser.msg_type, parser.seq,
                                      bytes(parser.payload[:parser.length]))
