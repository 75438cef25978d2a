"""Reading a run folder afterwards: HIL (lock-step or real-time), rehearsal-rig and lab runs.

One time base for everything shown: **t = seconds since the controller's start** (its
first control tick, ``t0``; the ``start`` event). The files keep their own clocks and are
converted here:

  ticks.csv, events.jsonl, hops.csv   already in t (lock-step: hops too)
  can.log        lab/rig: time.monotonic() s (``t0_monotonic_s`` in timing.json and the
                 start event); lock-step: virtual seconds (``t0_s`` in the start event)
  brake_link.log microsecond ticks of the controller's clock (2**30 wrap; lab/rig:
                 ``t0_ticks_us``; lock-step: virtual us, ``t0_s``)

A real-time HIL folder holds the controller's own folder in ``controller/``; the
plant's ``hops.csv`` there is in the harness's time, shown by hop number only.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from firmware.brake import protocol as bp
from firmware.states import fault_name, state_name
from hil.brake_log import brake_log_frames
from host.fault_event import fault_cause, fault_words
from hil.summary import interpolate

BRAKE_TYPES = {bp.T_ENGAGE: "ENGAGE", bp.T_RELEASE: "RELEASE", bp.T_PING: "PING", bp.T_CONFIG: "CONFIG",
               bp.T_RESYNC: "RESYNC", bp.T_READY: "READY", bp.T_ACK: "ACK", bp.T_IN_PLACE: "IN_PLACE",
               bp.T_HEARTBEAT: "HEARTBEAT", bp.T_NAK: "NAK", bp.T_SYNCED: "SYNCED"}
BRAKE_STATE_BITS = ((bp.STATE_ENGAGED, "engaged"), (bp.STATE_INSERTED, "inserted"), (bp.STATE_MOVING, "moving"),
                    (bp.STATE_HOST_LOST, "host-lost"))


class ReportError(ValueError):
    """The folder is not a run folder (the message says what is missing)."""


def _u32(p: bytes | bytearray, off: int) -> int:
    return p[off] | (p[off + 1] << 8) | (p[off + 2] << 16) | (p[off + 3] << 24)


def brake_fields(msg_type: int, payload: bytes | bytearray) -> str:
    """The payload of one brake frame in words."""
    p = payload
    try:
        if msg_type == bp.T_CONFIG:
            return "released %d deg, engaged %d deg, travel %d deg" % (p[0], p[1], p[2])
        if msg_type == bp.T_READY:
            return "protocol %d, firmware %d, board %d us" % (p[0], p[1], _u32(p, 2))
        if msg_type in (bp.T_ACK, bp.T_IN_PLACE):
            return "of %s, board %d us" % (BRAKE_TYPES.get(p[0], "0x%02X" % p[0]), _u32(p, 1))
        if msg_type == bp.T_HEARTBEAT:
            flags = [name for bit, name in BRAKE_STATE_BITS if p[6] & bit] or ["released"]
            return "board %d us, rx errors %d, state %s" % (_u32(p, 0), p[4] | (p[5] << 8), "+".join(flags))
        if msg_type == bp.T_NAK:
            return "reason %d, of %s" % (p[0], BRAKE_TYPES.get(p[1], "0x%02X" % p[1]))
    except IndexError:
        pass
    return bytes(p).hex() if p else ""


def decode_brake_log(path: str, to_t: Callable[[int], float] = lambda t_us: t_us * 1e-6,
                     ) -> tuple[list[dict[str, Any]], dict[str, dict[str, int]]]:
    """Frames of a brake_link.log, in order: dicts t_s, dir ('host->board' or
    'board->host'), type, seq, fields. Returns (frames, counters per direction)."""
    parsers = {"tx": bp.FrameParser(), "rx": bp.FrameParser()}
    frames = [{"t_s": round(to_t(fr.t_us), 6), "dir": "host->board" if fr.direction == "tx" else "board->host",
               "type": BRAKE_TYPES.get(fr.msg_type, "0x%02X" % fr.msg_type), "seq": fr.seq,
               "fields": brake_fields(fr.msg_type, fr.payload)} for fr in brake_log_frames(path, parsers)]
    counters = {("host->board" if k == "tx" else "board->host"): {"frames": p.frames, "crc_errors": p.crc_errors,
                                                                  "length_errors": p.length_errors,
                                                                  "skipped_bytes": p.skipped_bytes}
                for k, p in parsers.items()}
    return frames, counters


def _json(path: str) -> Any:
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def read_events(path: str) -> list[dict[str, Any]]:
    """The events.jsonl rows (a line cut short by a crash is dropped; no file: none)."""
    out = []
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            for line in f:
                try:
                    out.append(json.loads(line))
                except ValueError:
                    pass  # a line cut short by a crash
    except OSError:
        pass
    return out


def read_ticks(path: str) -> dict[str, list[float]]:
    """ticks.csv as columns of numbers (a last line cut short by a crash is dropped)."""
    cols: dict[str, list[float]] = {}
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if not header:
            return {}
        cols = {h: [] for h in header}
        for row in reader:
            if len(row) != len(header):
                continue
            try:
                values = [float(v) for v in row]
            except ValueError:
                continue
            for h, v in zip(header, values):
                cols[h].append(v)
    return cols


def transitions(ticks: Mapping[str, Sequence[float]]) -> list[tuple[float, str, str, str]]:
    """(t_s, state name, statusword hex, fault name) at every change of state or fault."""
    out = []
    last = None
    for i, t in enumerate(ticks.get("t_s", [])):
        key = (int(ticks["state"][i]), int(ticks["fault"][i]))
        if key != last:
            out.append((t, state_name(key[0]), "0x%04X" % int(ticks["statusword"][i]), fault_name(key[1])))
            last = key
    return out


def hop_estimates(ticks: Mapping[str, Sequence[float]]) -> list[tuple[float, float]]:
    """(t_s, impulse estimate [Nms]) at each brake command (rising edge of the brake column)."""
    out = []
    prev: float = 0
    for i, b in enumerate(ticks.get("brake", [])):
        if b and not prev:
            out.append((ticks["t_s"][i], ticks["impulse_uNms"][i] * 1e-6))
        prev = b
    return out


class RunFolder:
    """A run folder read for the report (see module docstring for the time base)."""

    def __init__(self, path: str) -> None:
        if not os.path.isdir(path):
            raise ReportError("%s is not a folder; give a run folder (robbit run / hil print its name)" % path)
        self.path = path
        ctl = os.path.join(path, "controller")
        kind = "hil-realtime" if os.path.isdir(ctl) else None
        self.ctl_path = ctl if kind else path
        if not os.path.exists(os.path.join(self.ctl_path, "ticks.csv")):
            raise ReportError("%s has no ticks.csv: not a run folder (or the run never started)" % path)
        self.summary: dict[str, Any] = _json(os.path.join(path, "summary.json")) or {}
        self.timing: dict[str, Any] = _json(os.path.join(self.ctl_path, "timing.json")) or {}
        self.events = read_events(os.path.join(self.ctl_path, "events.jsonl"))
        self.start = next((e for e in self.events if e.get("kind") == "start"), {})
        if kind is None:
            if self.summary.get("kind") == "lab" or "t0_monotonic_s" in self.start:
                channel = str(self.summary.get("can", {}).get("channel", ""))
                # the rig's adapter is a pseudo-terminal, named by a link of the rig's
                # (hil.rig.PortLinks: .../robbit.../rig-PID-.../can); a real one is not
                rig = channel.startswith("/dev/pts/") or ("/robbit" in channel and "/rig-" in channel)
                kind = "rehearsal (rig)" if rig else "lab"
            else:
                kind = "hil-%s" % self.summary.get("clock", "lockstep")
        self.kind = kind  # hil-lockstep, hil-realtime, lab or rehearsal (rig)
        self.ticks = read_ticks(os.path.join(self.ctl_path, "ticks.csv"))
        measured = _json(os.path.join(path, "measured.json"))
        if measured:  # a tape or tracking measurement stored by an earlier report
            self.add_measurement(measured)

    def add_measurement(self, measured: Mapping[str, Any]) -> None:
        """Take a measured distance (measured.json: distance_m, source) as the run's."""
        self.summary["distance_m"] = measured["distance_m"]
        self.summary["distance_source"] = measured["source"]

    # -- the one time base ---------------------------------------------------------
    def can_t(self, ts: float) -> float:
        """t [s since the controller's start] of a can.log time stamp."""
        if "t0_monotonic_s" in self.start:
            return ts - self.start["t0_monotonic_s"]
        return ts - self.start.get("t0_s", 0.0)

    def brake_t(self, t_us: int) -> float:
        """t [s since the controller's start] of a brake_link.log time stamp [us]."""
        from firmware.ticks import ticks_diff

        if "t0_ticks_us" in self.start:
            return ticks_diff(t_us & ((1 << 30) - 1), self.start["t0_ticks_us"]) * 1e-6
        return t_us * 1e-6 - self.start.get("t0_s", 0.0)

    def brake_frames(self) -> tuple[list[dict[str, Any]], dict[str, dict[str, int]]]:
        """decode_brake_log of the folder's brake_link.log (none: no frames)."""
        path = os.path.join(self.ctl_path, "brake_link.log")
        if not os.path.exists(path):
            return [], {}
        return decode_brake_log(path, self.brake_t)

    def can_frames(self) -> list[tuple[float, Any, int, bytes, bool]]:
        """can.log read with python-can's own reader: (t_s, channel, can_id, data, is_rx)."""
        path = os.path.join(self.ctl_path, "can.log")
        if not os.path.exists(path):
            return []
        import can

        out = []
        try:
            for m in can.LogReader(path):
                out.append((self.can_t(m.timestamp), m.channel, m.arbitration_id, bytes(m.data), m.is_rx))
        except (ValueError, IndexError):
            pass  # a last line cut short by a crash: keep what was read
        return out

    def transferred_impulses(self) -> list[float]:
        """The plant's impulse per hop [Nms] (HIL only: a lab robot's is not observed)."""
        path = os.path.join(self.path, "hops.csv")
        if not os.path.exists(path):
            return []
        with open(path, newline="") as f:
            return [float(r["impulse_Nms"]) for r in csv.DictReader(f) if r.get("impulse_Nms")]

    def faults(self) -> list[dict[str, Any]]:
        """The run's fault rows (summary, timing or events, whichever has them)."""
        return self.summary.get("faults") or self.timing.get("faults") or [
            e for e in self.events if e.get("kind") == "fault"]


def text_report(run: RunFolder, brake_frames: Sequence[Mapping[str, Any]],
                counters: Mapping[str, Mapping[str, int]], max_brake_lines: int = 40) -> list[str]:
    """The report as lines of text (what ``robbit report`` prints)."""
    s, lines = run.summary, []
    lines.append("run folder   %s (%s)" % (run.path, run.kind))
    lines.append("time base    t = s since the controller's start (first tick); every time below is in it")
    what = ["%s = %s" % (k, s[k]) for k in ("motor_torque_Nm", "impulse_limit_Nms", "duration_s", "shape", "runtime",
                                            "clock", "seed") if k in s]
    if what:
        lines.append("what ran     " + ", ".join(what))
    hops = s.get("hops", run.timing.get("hops"))
    lines.append("hops         %s" % ("-" if hops is None else hops))
    if "distance_m" in s:
        lines.append("distance     %.3f m%s" % (s["distance_m"], " (measured: %s)" % s["distance_source"]
                                                 if s.get("distance_source") else " (plant)"))
    for key, label in (("mean_speed_m_per_s", "mean speed   %.3f m/s"),):
        if s.get(key) is not None:
            lines.append(label % s[key])
    faults = run.faults()
    lines.append("faults       %s" % ("; ".join("%s at %.3f s%s" % (f["fault"], f["t_s"], " (%s)" % fault_cause(f)
                                                                     if fault_cause(f) else "")
                                               for f in faults) or "none"))
    if run.timing.get("stopped_by"):
        lines.append("stopped by   %s" % run.timing["stopped_by"])
    lines.append("ended        %s" % ("faulted (%s)" % fault_words(faults[0]) if faults else
                                      "interrupted" if run.timing.get("stopped_by") else "as planned"))
    for k in ("period_error_p50_us", "period_error_p99_us", "period_error_max_us"):
        if run.timing.get(k) is not None:
            lines.append("%-12s %.1f us" % (k.replace("period_error_", "period err ").replace("_us", ""),
                                            run.timing[k]))
    lines.append("states (t s, state, statusword, fault):")
    for t, st, sw, fl in transitions(run.ticks)[:60]:
        lines.append("  %9.4f  %-7s %s  %s" % (t, st, sw, fl))
    est = hop_estimates(run.ticks)
    moved = run.transferred_impulses()
    if est:
        lines.append("impulse per hop (estimate at the brake command%s) [Nms]:" % (
            " | transferred, plant" if moved else ""))
        for i, (t, e) in enumerate(est):
            lines.append("  hop %3d at %8.3f s  %.5f%s" % (i + 1, t, e, "  | %.5f" % moved[i] if i < len(moved) else ""))
    frames = run.can_frames()
    if frames:
        ids: dict[int, int] = {}
        for fr in frames:
            ids[fr[2]] = ids.get(fr[2], 0) + 1
        lines.append("can.log: %d frames on %s, t %.3f .. %.3f s; by COB-ID: %s" % (
            len(frames), ", ".join(sorted({str(fr[1]) for fr in frames})), frames[0][0], frames[-1][0],
            ", ".join("0x%03X %d" % (k, v) for k, v in sorted(ids.items()))))
    lines.append("brake link: %d frames decoded; %s" % (len(brake_frames), "; ".join(
        "%s %d bad CRC, %d bad length, %d stray bytes" % (d, c["crc_errors"], c["length_errors"], c["skipped_bytes"])
        for d, c in counters.items())))
    shown = [f for f in brake_frames if f["type"] not in ("PING", "HEARTBEAT")]
    for f in shown[:max_brake_lines]:
        lines.append("  %9.4f  %-11s %-9s seq %3d  %s" % (f["t_s"], f["dir"], f["type"], f["seq"], f["fields"]))
    if len(shown) > max_brake_lines:
        lines.append("  ... %d more (all frames, pings and heartbeats too: report/brake_link.txt)"
                     % (len(shown) - max_brake_lines))
    return lines


def read_pose_csv(path: str) -> dict[str, list[float]]:
    """t_s, x_m, y_m, phi_rad columns of a tracking CSV or a plant.csv, as lists."""
    cols: dict[str, list[float]] = {"t_s": [], "x_m": [], "y_m": [], "phi_rad": []}
    with open(path, newline="", encoding="utf-8") as f:
        for r in csv.DictReader(f):
            try:
                vals = [float(r[k]) for k in cols]
            except (KeyError, TypeError, ValueError):
                continue
            for k, v in zip(cols, vals):
                cols[k].append(v)
    return cols


def read_tracking(path: str) -> dict[str, Any]:
    """A tracking CSV (header t_s,x_m,y_m,phi_rad; t in s since the controller's start,
    x, y in m, phi in rad): the distance travelled in x [m] (the converged speed is taken
    from it with the run's cycles, ``experiment_point``). ReportError naming the problem
    otherwise."""
    import math

    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError) as e:
        raise ReportError("tracking CSV %s cannot be read: %s" % (path, e)) from None
    need = ("t_s", "x_m", "y_m", "phi_rad")
    if not rows or any(c not in rows[0] for c in need):
        raise ReportError("tracking CSV %s needs a header %s and rows" % (path, ",".join(need)))
    try:
        t = [float(r["t_s"]) for r in rows]
        x = [float(r["x_m"]) for r in rows]
    except (TypeError, ValueError) as e:
        raise ReportError("tracking CSV %s: %s" % (path, e)) from None
    if len(t) < 2 or not all(math.isfinite(v) for v in t + x) or any(b <= a for a, b in zip(t, t[1:])):
        raise ReportError("tracking CSV %s: needs at least two rows, finite values, t_s increasing" % path)
    return {"distance_m": round(x[-1] - x[0], 6), "source": "tracking %s" % os.path.basename(path)}


def experiment_point(run: RunFolder) -> dict[str, Any] | None:
    """The run as a point of the Fig. 12 analogue, from a measured distance: converged
    speed [m/s] and impulse per travelled distance [Ns], with the controller's impulse
    estimate per hop (the transferred impulse of a real robot is not observed).

    With a tracking CSV (tracking.csv, t_s in the report's time base) as
    ``hil.summary.summarize`` takes the simulation's: over the second half, from the
    first to the last brake command in it (whole cycles: a rocking robot's x swings
    within one), the impulses of the cycles in between. With a tape, over the whole run.
    None without a measurement."""
    m = _json(os.path.join(run.path, "measured.json"))
    if not m:
        return None
    est = hop_estimates(run.ticks)
    track_path = os.path.join(run.path, "tracking.csv")
    if os.path.exists(track_path):
        pose = read_pose_csv(track_path)
        t, x = pose["t_s"], pose["x_m"]
        t_half = t[0] + 0.5 * (t[-1] - t[0])
        late = [(tc, e) for tc, e in est if t_half <= tc <= t[-1]]
        if len(late) >= 2:
            t0, t1 = late[0][0], late[-1][0]
            impulse = sum(e for _, e in late[:-1])
        else:
            t0, t1 = t_half, t[-1]
            impulse = sum(e for tc, e in est if t0 <= tc < t1)
        dist = interpolate(t, x, t1) - interpolate(t, x, t0)
        speed = dist / (t1 - t0) if t1 > t0 else None
    else:
        duration = run.ticks["t_s"][-1] if run.ticks.get("t_s") else None
        impulse, dist = sum(e for _, e in est), m["distance_m"]
        speed = dist / duration if duration else None
    if not dist or dist <= 0 or not impulse or speed is None:
        return None
    return {"mean_speed_m_per_s": round(speed, 6), "impulse_per_distance_Ns": round(impulse / dist, 6),
            "motor_torque_Nm": run.summary.get("motor_torque_Nm"), "source": m["source"]}
