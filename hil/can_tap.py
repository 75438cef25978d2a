"""Record CAN traffic with virtual time as a python-can log (candump ``.log``:
deterministic, line-oriented, replayable with ``can.LogReader``)."""

from __future__ import annotations

from typing import Any

from hil.log_writer import InlineLogWriter


class CanTap:
    """Writes each frame the harness moves, stamped with virtual time in seconds.

    The lines are those of python-can's ``CanutilsLogWriter`` (``(t) can0 ID#DATA R|T``),
    written directly because the harness logs every frame of every tick. ``frame``
    only keeps the frame; the log writer formats and writes what was kept at each
    ``flush`` (``writer``: a shared ``hil.log_writer`` writer, e.g. a second process;
    by default one of its own, in this process).
    """

    def __init__(self, path: str, channel: str = "can0", writer: Any = None) -> None:
        self.path = path
        self.channel = channel
        self._own_writer = writer is None
        self.writer = InlineLogWriter() if writer is None else writer
        self._append = self.writer.sink(path, "candump", channel).records.append
        self.frames = 0

    def frame(self, t_s: float, can_id: int, data: bytes | bytearray, from_controller: bool) -> None:
        """Log one frame; the controller's frames are marked T (sent by the controller's
        adapter), the drive's R (received by it). ``data`` must not change afterwards
        (python-can messages and the emulator's frames each own theirs)."""
        self._append((t_s, can_id, data, from_controller))
        self.frames += 1

    def flush(self) -> None:
        """Have the writer format and write what was kept."""
        self.writer.flush()

    def close(self) -> None:
        """Flush; close the writer too if it is the tap's own."""
        if self._own_writer:
            self.writer.close()
        else:
            self.writer.flush()
