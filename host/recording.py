# cython: annotation_typing=False
"""One folder per run, written so that a crash leaves everything recorded so far readable.

Tables are CSV files flushed line by line (a killed process loses at most the line being
written); ``summary.json`` is written atomically (temporary file, then rename) at the
end, so it is either absent or complete.

Compiled by Cython (sim_plant/accel.py): the directive above keeps its type hints mere
hints, not C types, so the compiled copy writes what the source does.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING, Any, Protocol

from atomic_io import write_json_atomic  # noqa: F401  (the recording's JSON files; re-exported)

if TYPE_CHECKING:  # the shapes this module takes, for the type checker only (host imports nothing of hil)
    class TickRecord(Protocol):
        """One controller tick as RunRecorder.tick reads it (ints; units in the names)."""

        state: int
        velocity_rpm: int
        statusword: int
        motor_torque_uNm: int
        current_mA: int
        brake: int
        impulse_uNms: int
        fault: int

    class Sink(Protocol):
        """A log file of a LogWriter (hil.log_writer): rows appended to ``records``, ``count`` written."""

        records: list[tuple[Any, ...]]
        count: int

    class LogWriter(Protocol):
        """hil.log_writer's writers, as a SinkTable uses them."""

        def sink(self, path: str, kind: str, arg: Any = None, header: str = "") -> Sink: ...

        def flush(self) -> None: ...

    class Table(Protocol):
        """A CsvTable or a SinkTable."""

        path: str
        columns: tuple[str, ...]

        @property
        def rows(self) -> int: ...

        def append(self, values: Sequence[Any]) -> None: ...

        def flush(self) -> None: ...

        def close(self) -> None: ...


class CsvTable:
    """An append-only CSV table with a header row, flushed after every row."""

    def __init__(self, path: str, columns: Iterable[str], row_format: str | None = None,
                 line_buffered: bool = True) -> None:
        self.path = path
        self.columns = tuple(columns)
        # a %-format for the row (same text as str() of each value, faster than a join)
        self.row_format = row_format
        # line buffered: a killed process loses at most the row being written; otherwise
        # the owner calls flush() at its own pace (a simulation that is killed loses the
        # rows since its last flush)
        self._f = open(path, "w", buffering=1 if line_buffered else -1, encoding="utf-8", newline="\n")
        self._f.write(",".join(self.columns) + "\n")
        self.rows = 0

    def append(self, values: Sequence[Any]) -> None:
        """One row; with a row_format, ``values`` is a tuple."""
        if len(values) != len(self.columns):
            raise ValueError("%s: %d values for %d columns" % (self.path, len(values), len(self.columns)))
        if self.row_format is not None:
            self._f.write(self.row_format % values)
        else:
            self._f.write(",".join(map(str, values)) + "\n")
        self.rows += 1

    def flush(self) -> None:
        if not self._f.closed:
            self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            os.fsync(self._f.fileno())
            self._f.close()


class SinkTable:
    """A CsvTable whose rows a ``hil.log_writer`` writer formats and writes at its
    flush (``row_format`` as for CsvTable; without one, str() of each value)."""

    def __init__(self, writer: LogWriter, path: str, columns: Iterable[str], row_format: str | None = None) -> None:
        self.path = path
        self.columns = tuple(columns)
        self.row_format = row_format
        self.writer = writer
        self.sink = writer.sink(path, "rows" if row_format else "csv", row_format,
                                header=",".join(self.columns) + "\n")
        self._append = self.sink.records.append

    @property
    def rows(self) -> int:
        return self.sink.count + len(self.sink.records)

    def append(self, values: Sequence[Any]) -> None:
        if len(values) != len(self.columns):
            raise ValueError("%s: %d values for %d columns" % (self.path, len(values), len(self.columns)))
        self._append(tuple(values))

    def flush(self) -> None:
        self.writer.flush()

    def close(self) -> None:
        self.writer.flush()  # the writer's owner closes it


def new_run_folder(root: str, label: str) -> str:
    """A fresh folder ``root/<UTC time>_<label>`` (suffixed when it already exists)."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    base = os.path.join(root, "%s_%s" % (stamp, label))
    path, n = base, 1
    while os.path.exists(path):
        n += 1
        path = "%s_%d" % (base, n)
    os.makedirs(path)
    return path


TICK_COLUMNS = ("t_s", "state", "velocity_rpm", "statusword", "motor_torque_uNm", "current_mA", "brake",
                "impulse_uNms", "fault")
PLANT_COLUMNS = ("t_s", "x_m", "y_m", "phi_rad", "dx_m_per_s", "flywheel_rel_speed_rad_s",
                 "flywheel_torque_Nm", "normal_force_N", "tangential_force_N", "phase", "block_inserted")
HOP_COLUMNS = ("hop", "t_s", "impulse_Nms", "impulse_limit_Nms", "rel_speed_before_rad_s")


class RunRecorder:
    """The tables of one run: controller ticks, events and, with a plant, its state and
    hops (``with_plant=False`` on the real robot, whose plant is not observed).

    ``writer``: a ``hil.log_writer`` writer for the per-tick tables (ticks, plant),
    e.g. one in a second process; without it they are written here (``line_buffered``:
    row by row). Hops and events, a few rows per run, are always written here at once.
    """

    def __init__(self, folder: str, with_plant: bool = True, line_buffered: bool = True,
                 writer: LogWriter | None = None) -> None:
        self.folder = folder
        tick_format = "%r,%d,%d,%d,%d,%d,%d,%d,%d\n"
        ticks_path, plant_path = os.path.join(folder, "ticks.csv"), os.path.join(folder, "plant.csv")
        self.ticks: Table
        self.plant: Table | None
        if writer is None:
            self.ticks = CsvTable(ticks_path, TICK_COLUMNS, tick_format, line_buffered=line_buffered)
            self.plant = (CsvTable(plant_path, PLANT_COLUMNS, line_buffered=line_buffered)
                          if with_plant else None)
        else:
            self.ticks = SinkTable(writer, ticks_path, TICK_COLUMNS, tick_format)
            self.plant = SinkTable(writer, plant_path, PLANT_COLUMNS) if with_plant else None
        self.hops = CsvTable(os.path.join(folder, "hops.csv"), HOP_COLUMNS) if with_plant else None
        self._events = open(os.path.join(folder, "events.jsonl"), "w", buffering=1, encoding="utf-8")

    def tick(self, t_s: float, rec: TickRecord) -> None:
        self.ticks.append((t_s, rec.state, rec.velocity_rpm, rec.statusword, rec.motor_torque_uNm,
                           rec.current_mA, rec.brake, rec.impulse_uNms, rec.fault))

    def flush(self) -> None:
        for table in (self.ticks, self.plant, self.hops):
            if table is not None:
                table.flush()

    def event(self, at_s: float, kind: str, **fields: Any) -> None:
        """One line of events.jsonl: ``fields`` and t_s [s, rounded to 1 us] and kind."""
        fields.update(t_s=round(at_s, 6), kind=kind)
        self._events.write(json.dumps(fields, sort_keys=True) + "\n")

    def close(self) -> None:
        """Close every table and the events file; each is closed even if another fails,
        and the first failure is raised afterwards."""
        close_all([table.close for table in (self.ticks, self.plant, self.hops) if table is not None]
                  + [self._events.close])


def close_all(closers: Iterable[Callable[[], object]]) -> None:
    """Call every closer; re-raise the first exception once all have run."""
    first = None
    for close in closers:
        try:
            close()
        except BaseException as exc:  # re-raised below, once the rest are closed
            if first is None:
                first = exc
    if first is not None:
        raise first
