"""OptiTrack Motive's CSV export, read as the robot's planar pose (and written, for the
rig and the tests).

The layout is Motive's own ("Data Export: CSV" in Motive's manual, docs.optitrack.com;
a real export of format version 1.23 to compare with: ropensci/pathviewr
``inst/extdata/pathviewr_motive_example_data.csv``, read there by ``read_motive_csv``)::

    Format Version,1.23,Take Name,...,Capture Frame Rate,250.000000,Export Frame Rate,250.000000,
        Capture Start Time,...,Total Frames in Take,N,Total Exported Frames,N,
        Rotation Type,Quaternion,Length Units,Meters,Coordinate Space,Global
    (an empty row)
    ,Type,Rigid Body,Rigid Body,...          one cell per data column
    ,Name,robbit,robbit,...
    ,ID,"9E20...",...
    ,,Rotation,Rotation,Rotation,Rotation,Position,Position,Position,Mean Marker Error
    Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,
    0,0.000000,0.001,-0.002,0.003,0.999,0.1,0.2,0.3,0.0001
    ...

A frame in which Motive lost the rigid body has its cells left empty. Motive's world is
right-handed with Y up by default; positions are in the header's Length Units, the
rotation a unit quaternion (X, Y, Z, W) from the rigid body's frame to the world's.

The robot moves in a vertical plane: its x is along the world axis ``forward_axis``, its
y along ``up_axis`` (lab.toml ``[tracking]``), and its phi the rotation about their
normal (forward x up, right-handed) times ``phi_sign``; phi = 0 where the rigid body's
frame is the world's (Motive's default when a rigid body is made).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from atomic_io import write_text_atomic

AXES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")
# Motive's Length Units [m per unit]
LENGTH_UNITS = {"Meters": 1.0, "Centimeters": 0.01, "Millimeters": 0.001}
# faster than this over a whole take is not a hopping robot in metres (mm read as m)
PLAUSIBLE_SPEED_M_PER_S = 20.0


class MotiveError(ValueError):
    """A Motive export that cannot be read as the robot's pose: one line, cause and fix."""


@dataclass(frozen=True)
class AxisMapping:
    """Which Motive axes are the robot's: ``forward_axis`` its x, ``up_axis`` its y
    (each one of AXES), ``phi_sign`` (+1 or -1) the sign of phi about forward x up;
    ``rigid_body`` the rigid body's name in Motive."""

    rigid_body: str = "robbit"
    forward_axis: str = "+X"
    up_axis: str = "+Y"
    phi_sign: int = 1

    def vectors(self) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """The world vectors (forward, up, normal = forward x up) of the robot's plane."""
        f, u = axis_vector(self.forward_axis), axis_vector(self.up_axis)
        n = (f[1] * u[2] - f[2] * u[1], f[2] * u[0] - f[0] * u[2], f[0] * u[1] - f[1] * u[0])
        return f, u, n


def axis_vector(axis: str) -> tuple[float, float, float]:
    """The unit vector of ``axis`` ("+X" .. "-Z"; "X" is "+X")."""
    a = axis.strip().upper()
    a = a if a[:1] in "+-" else "+" + a
    if a not in AXES:
        raise MotiveError("axis %r is not one of %s" % (axis, ", ".join(AXES)))
    v = [0.0, 0.0, 0.0]
    v["XYZ".index(a[1])] = 1.0 if a[0] == "+" else -1.0
    return (v[0], v[1], v[2])


@dataclass
class MotiveTake:
    """A Motive take read as the robot's pose: per exported frame ``frame`` (Motive's
    frame number), ``t_s`` (Motive's Time [s]), ``x_m``, ``y_m``, ``phi_rad`` (NaN where
    the rigid body was lost); ``rate_hz`` the export frame rate, ``header`` the first
    row's fields, ``units_m`` the Length Units [m], ``body`` the rigid body's name."""

    path: str
    body: str
    header: dict[str, str]
    rate_hz: float
    units_m: float
    frame: list[int] = field(default_factory=list)
    t_s: list[float] = field(default_factory=list)
    x_m: list[float] = field(default_factory=list)
    y_m: list[float] = field(default_factory=list)
    phi_rad: list[float] = field(default_factory=list)

    @property
    def lost(self) -> int:
        """Frames in which the rigid body was lost."""
        return sum(1 for v in self.x_m if math.isnan(v))


def planar(q_xyzw: Sequence[float], p_xyz: Sequence[float], mapping: AxisMapping) -> tuple[float, float, float]:
    """The robot's (x [m], y [m], phi [rad] in (-pi, pi]) from a rigid body's rotation
    quaternion (X, Y, Z, W, body to world) and position [m]: phi is the angle the body's
    forward axis is turned toward up, in the plane (forward, up)."""
    f, u, _ = mapping.vectors()
    qx, qy, qz, qw = q_xyzw
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw) or 1.0
    qx, qy, qz, qw = qx / norm, qy / norm, qz / norm, qw / norm
    # R f for the rotation matrix R of the unit quaternion
    r = ((1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)),
         (2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)),
         (2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)))
    rf = [sum(r[i][j] * f[j] for j in range(3)) for i in range(3)]
    phi = math.atan2(_dot(rf, u), _dot(rf, f)) * mapping.phi_sign
    return _dot(p_xyz, f), _dot(p_xyz, u), phi


def _dot(a: Sequence[float], b: Sequence[float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def read_motive_csv(path: str, mapping: AxisMapping | None = None) -> MotiveTake:
    """The take in the Motive CSV export ``path`` as the robot's planar pose (module
    docstring; phi unwrapped over the frames). MotiveError, one line naming the file,
    the cause and the fix, for anything else."""
    mapping = mapping or AxisMapping()
    rows = _rows(path)
    header = _metadata(path, rows)
    units_m = _units(path, header)
    rate_hz = _rate(path, header)
    columns, data_at = _columns(path, rows, mapping.rigid_body)
    take = MotiveTake(path=path, body=mapping.rigid_body, header=header, rate_hz=rate_hz, units_m=units_m)
    for line, row in enumerate(rows[data_at:], start=data_at + 1):
        if not any(c.strip() for c in row):
            continue
        _add_frame(take, path, line, row, columns, mapping)
    if sum(1 for v in take.x_m if not math.isnan(v)) < 2:
        raise MotiveError("%s: rigid body %r is tracked in fewer than two frames; check it was tracked during the take"
                          % (path, mapping.rigid_body))
    _unwrap(take.phi_rad)
    _check_plausible(take)
    return take


def _rows(path: str) -> list[list[str]]:
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            return list(csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise MotiveError("Motive CSV %s cannot be read: %s" % (path, getattr(e, "strerror", None) or e)) from None


def _metadata(path: str, rows: list[list[str]]) -> dict[str, str]:
    """The first row's name, value pairs (Format Version, Take Name, ...)."""
    if not rows or not rows[0] or rows[0][0].strip() != "Format Version":
        raise MotiveError("%s is not a Motive CSV export: its first row must start with 'Format Version' (export "
                          "from Motive with 'Header information' on)" % path)
    cells = rows[0]
    return {cells[i].strip(): cells[i + 1].strip() for i in range(0, len(cells) - 1, 2)}


def _units(path: str, header: dict[str, str]) -> float:
    rotation, units = header.get("Rotation Type"), header.get("Length Units")
    if rotation != "Quaternion":
        raise MotiveError("%s: %s; export again from Motive with Rotation Type 'Quaternion'" % (
            path, "Rotation Type is %r" % rotation if rotation is not None else "its header row has no Rotation Type"))
    if units not in LENGTH_UNITS:
        raise MotiveError("%s: %s; export again from Motive with Units 'Meters'" % (
            path, "Length Units %r is not one of %s" % (units, ", ".join(LENGTH_UNITS)) if units is not None
            else "its header row has no Length Units"))
    return LENGTH_UNITS[units]


def _rate(path: str, header: dict[str, str]) -> float:
    try:
        rate = float(header.get("Export Frame Rate", "nan"))
    except ValueError:
        rate = math.nan
    if not (math.isfinite(rate) and rate > 0):
        raise MotiveError("%s: Export Frame Rate %r is not a frame rate in Hz; the header row is damaged: export again"
                          % (path, header.get("Export Frame Rate", "missing")))
    return rate


def _columns(path: str, rows: list[list[str]], body: str) -> tuple[dict[str, int], int]:
    """The column of each of the rigid body's Rotation X/Y/Z/W (keys qx .. qw) and
    Position X/Y/Z (px .. pz), and the index of the first data row."""
    at = next((i for i, r in enumerate(rows) if len(r) > 1 and r[0].strip() == "Frame"
               and r[1].strip().startswith("Time")), None)
    labels = {r[1].strip(): r for r in rows[:at] if len(r) > 1 and not r[0].strip()} if at else {}
    if at is None or "Type" not in labels or "Name" not in labels or at < 1:
        raise MotiveError("%s: no 'Type', 'Name' and 'Frame,Time (Seconds)' header rows; export again from Motive "
                          "with 'Header information' on and 'Rigid Bodies' on" % path)
    types, names, kinds, axes = labels["Type"], labels["Name"], rows[at - 1], rows[at]
    mine = [c for c in range(2, len(names)) if names[c].strip() == body
            and c < len(types) and types[c].strip() == "Rigid Body"]
    if not mine:
        known = sorted({names[c].strip() for c in range(2, min(len(names), len(types)))
                        if types[c].strip() == "Rigid Body" and names[c].strip()})
        raise MotiveError("%s: no rigid body named %r; its rigid bodies: %s (set [tracking] rigid_body in lab.toml)"
                          % (path, body, ", ".join(known) or "none"))
    cols = {}
    for c in mine:
        kind, axis = (kinds[c].strip() if c < len(kinds) else ""), (axes[c].strip() if c < len(axes) else "")
        if kind in ("Rotation", "Position") and axis in "XYZW" and axis:
            cols[("q" if kind == "Rotation" else "p") + axis.lower()] = c
    missing = [k for k in ("qx", "qy", "qz", "qw", "px", "py", "pz") if k not in cols]
    if missing:
        what = ", ".join(("Rotation " if k[0] == "q" else "Position ") + k[1].upper() for k in missing)
        raise MotiveError("%s: rigid body %r has no %s column; export again from Motive with Rigid Bodies on and "
                          "Rotation Type 'Quaternion'" % (path, body, what))
    return cols, at + 1


def _add_frame(take: MotiveTake, path: str, line: int, row: list[str], cols: dict[str, int],
               mapping: AxisMapping) -> None:
    """One data row into ``take`` (NaN pose where any of the body's cells is empty)."""
    try:
        frame, t = int(row[0]), float(row[1])
        cells = {k: row[c].strip() if c < len(row) else "" for k, c in cols.items()}
        v = {k: float(s) for k, s in cells.items() if s}
    except (ValueError, IndexError):
        raise MotiveError("%s line %d: %r is not a frame number, time and numbers; the file is damaged: export "
                          "again" % (path, line, ",".join(row[:4]))) from None
    if take.t_s and not t > take.t_s[-1]:
        raise MotiveError("%s line %d: Time %.6f s does not increase; the file is damaged: export again"
                          % (path, line, t))
    take.frame.append(frame)
    take.t_s.append(t)
    if len(v) < len(cols) or not all(math.isfinite(x) for x in v.values()):
        pose = (math.nan, math.nan, math.nan)
    else:
        s = take.units_m
        pose = planar((v["qx"], v["qy"], v["qz"], v["qw"]), (v["px"] * s, v["py"] * s, v["pz"] * s), mapping)
    take.x_m.append(pose[0])
    take.y_m.append(pose[1])
    take.phi_rad.append(pose[2])


def _unwrap(phi: list[float]) -> None:
    """Unwrap ``phi`` [rad] in place across the tracked frames (NaN kept)."""
    last, turns = None, 0.0
    for i, p in enumerate(phi):
        if math.isnan(p):
            continue
        if last is not None:
            turns -= 2 * math.pi * round((p + turns - last) / (2 * math.pi))
        phi[i] = p + turns
        last = phi[i]


def _check_plausible(take: MotiveTake) -> None:
    """A take whose positions move faster than a robot can over the whole take was
    exported in other units than the header says (mm as m)."""
    pts = [(t, x, y) for t, x, y in zip(take.t_s, take.x_m, take.y_m) if not math.isnan(x)]
    span = max(math.hypot(x - pts[0][1], y - pts[0][2]) for _, x, y in pts)
    duration = pts[-1][0] - pts[0][0]
    if duration > 0 and span / duration > PLAUSIBLE_SPEED_M_PER_S:
        raise MotiveError("%s: the rigid body moves %.0f m in %.1f s, too far for the robot: the positions are not "
                          "in the header's Length Units (%s; mm?); export again from Motive with Units 'Meters'"
                          % (take.path, span, duration, take.header.get("Length Units")))


def write_motive_csv(path: str, t_s: Sequence[float], x_m: Sequence[float], y_m: Sequence[float],
                     phi_rad: Sequence[float], mapping: AxisMapping | None = None, rate_hz: float = 250.0,
                     take_name: str = "Take", lost: Sequence[int] = (), start_time: str = "2024-01-01 12.00.00.000 PM",
                     units: str = "Meters", depth_m: float = 0.0) -> None:
    """Write the robot's pose (``t_s`` [s] of Motive's clock, one frame per ``1/rate_hz``,
    x, y [m], phi [rad]) as Motive exports a rigid body (module docstring): frames whose
    index is in ``lost`` left empty, positions in ``units`` (a LENGTH_UNITS name),
    ``depth_m`` [m] along the plane's normal. For the rig's truth and the tests."""
    mapping = mapping or AxisMapping()
    f, u, n = mapping.vectors()
    scale, lost_set = 1.0 / LENGTH_UNITS[units], set(lost)
    fh = io.StringIO()
    w = csv.writer(fh, lineterminator="\n")
    w.writerows(_header_rows(mapping.rigid_body, rate_hz, len(t_s), take_name, start_time, units))
    for k, (t, x, y, phi) in enumerate(zip(t_s, x_m, y_m, phi_rad)):
        if k in lost_set:
            w.writerow([k, "%.6f" % t] + [""] * 8)
            continue
        half = 0.5 * phi * mapping.phi_sign
        q = [n[i] * math.sin(half) for i in range(3)] + [math.cos(half)]
        p = [(x * f[i] + y * u[i] + depth_m * n[i]) * scale for i in range(3)]
        w.writerow([k, "%.6f" % t] + ["%.6f" % v for v in q + p] + ["0.000120"])
    write_text_atomic(path, fh.getvalue())


def _header_rows(body: str, rate_hz: float, frames: int, take_name: str, start_time: str,
                 units: str) -> list[list[str]]:
    """Motive's header rows (format version 1.23) for one rigid body ``body``."""
    meta = ["Format Version", "1.23", "Take Name", take_name, "Take Notes", "",
            "Capture Frame Rate", "%.6f" % rate_hz, "Export Frame Rate", "%.6f" % rate_hz,
            "Capture Start Time", start_time, "Total Frames in Take", str(frames),
            "Total Exported Frames", str(frames), "Rotation Type", "Quaternion", "Length Units", units,
            "Coordinate Space", "Global"]
    return [meta, [], ["", "Type"] + ["Rigid Body"] * 8, ["", "Name"] + [body] * 8, ["", "ID"] + ["1"] * 8,
            ["", ""] + ["Rotation"] * 4 + ["Position"] * 3 + ["Mean Marker Error"],
            ["Frame", "Time (Seconds)", "X", "Y", "Z", "W", "X", "Y", "Z", ""]]
