"""Two clocks without a shared trigger: the controller's (ticks.csv, s since its start)
and the motion capture's (Motive's Time, s since the take's start), aligned on the
brake engagements.

The controller sees an engagement as the collapse of the flywheel's speed after a brake
command (velocity_rpm falling through half its value at the command); the tracking sees
it as a jump of the body's pitch rate (the flywheel's momentum goes into the body), a
kink in phi. The jumps of one sign are engagements, of the other landings; both signs
are tried and the better match kept, so a wrong ``phi_sign`` does not matter here.

Each controller event is paired with the tracked one nearest under a trial offset (every
pair's difference is a trial), the offset kept that pairs the most events, and then
t_controller = offset + (1 + drift) t_tracking fitted by least squares to the pairs. The
residual (RMS of the pairs' differences after the fit [ms]) says how well it holds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

PAIR_TOLERANCE_S = 0.015  # a controller and a tracked event this close under an offset are a pair
MIN_EVENTS = 3  # fewer pairs than this is no alignment
MIN_SHARE = 0.6  # at least this share of the engagements inside the take must be paired
OUTLIER_FLOOR_S = 0.003  # the final pairing keeps differences up to at least this
MAX_RESIDUAL_MS = 5.0  # a worse fit is not the same run
MAX_DRIFT = 1e-3  # two crystal clocks differ by far less than 1000 ppm
JUMP_SHARE = 0.4  # a pitch-rate jump this share of the typical largest one is an event
MIN_GAP_S = 0.04  # two events of one sign are at least this far apart


class AlignError(ValueError):
    """The tracking matches no run: one line saying why."""


@dataclass(frozen=True)
class Alignment:
    """t_controller [s] = ``offset_s`` + (1 + ``drift``) t_tracking [s]; ``residual_ms``
    (RMS) and ``max_ms`` of the ``pairs`` events after the fit; ``events`` the
    controller's engagements, ``tracked`` the tracked jumps of the sign used (+1/-1)."""

    offset_s: float
    drift: float
    residual_ms: float
    max_ms: float
    pairs: int
    events: int
    tracked: int
    sign: int

    def controller_t(self, t_tracking: float) -> float:
        """A tracking time [s] in the controller's time base [s]."""
        return self.offset_s + (1.0 + self.drift) * t_tracking

    def line(self) -> str:
        """The alignment in words, for the report."""
        return ("aligned on %d of %d brake engagements: offset %+.4f s, drift %+.0f ppm, residual %.2f ms RMS "
                "(max %.2f ms)" % (self.pairs, self.events, self.offset_s, self.drift * 1e6, self.residual_ms,
                                   self.max_ms))


def engagements(t_s: Sequence[float], velocity_rpm: Sequence[float], brake: Sequence[float],
                collapse: float = 0.5, within_s: float = 0.5) -> list[float]:
    """The brake engagements the controller saw [s]: after each brake command (rising
    edge of ``brake``), the time |velocity_rpm| falls through ``collapse`` of its value
    at the command (interpolated between ticks), within ``within_s``; a command whose
    flywheel never collapses (stood still, or the brake failed) gives none."""
    out = []
    for i in range(1, len(t_s)):
        if not (brake[i] and not brake[i - 1]):
            continue
        level = collapse * abs(velocity_rpm[i])
        if level <= 0:
            continue
        for k in range(i + 1, len(t_s)):
            if t_s[k] - t_s[i] > within_s:
                break
            if abs(velocity_rpm[k]) < level:
                a, b = abs(velocity_rpm[k - 1]), abs(velocity_rpm[k])
                frac = (a - level) / (a - b) if a > b else 1.0
                out.append(t_s[k - 1] + frac * (t_s[k] - t_s[k - 1]))
                break
    return out


def pitch_jumps(t_s: Sequence[float], phi_rad: Sequence[float], sign: int) -> list[float]:
    """The times [s] of the jumps of the pitch rate of one ``sign`` (+1 up, -1 down):
    kinks of phi (NaN where lost), each timed between frames by the crossing of the
    lines fitted to the frames before and after it."""
    rate = [(phi_rad[i + 1] - phi_rad[i]) / (t_s[i + 1] - t_s[i]) for i in range(len(t_s) - 1)]
    jump = [sign * (rate[i + 1] - rate[i - 1]) if 0 < i < len(rate) - 1 else math.nan for i in range(len(rate))]
    peaks = [i for i in range(1, len(jump) - 1) if jump[i] > 0 and jump[i] >= jump[i - 1] and jump[i] > jump[i + 1]]
    if not peaks:
        return []
    top = sorted((jump[i] for i in peaks), reverse=True)
    typical = top[min(len(top) - 1, 2)]  # the third largest: one or two outliers do not set the scale
    out: list[float] = []
    for i in peaks:
        if jump[i] < JUMP_SHARE * typical:
            continue
        t = _kink(t_s, phi_rad, i)
        if t is not None and (not out or t - out[-1] >= MIN_GAP_S):
            out.append(t)
    return out


def _kink(t_s: Sequence[float], phi: Sequence[float], i: int, n: int = 3) -> float | None:
    """Where the line through the ``n`` frames up to ``i`` crosses the one through the
    ``n`` frames from ``i + 1`` (the kink lies in frame interval ``i``) [s]; None when
    a frame there was lost or the crossing falls outside the interval's neighbours."""
    if i - n + 1 < 0 or i + n >= len(t_s):
        return None
    before = [(t_s[k], phi[k]) for k in range(i - n + 1, i + 1)]
    after = [(t_s[k], phi[k]) for k in range(i + 1, i + 1 + n)]
    if any(math.isnan(p) for _, p in before + after):
        return None
    (m1, b1), (m2, b2) = _line(before), _line(after)
    if m1 == m2:
        return None
    t = (b2 - b1) / (m1 - m2)
    dt = t_s[i + 1] - t_s[i]
    return t if t_s[i] - dt <= t <= t_s[i + 1] + dt else None


def _line(pts: Sequence[tuple[float, float]]) -> tuple[float, float]:
    """Least-squares slope and intercept through ``pts``."""
    n = len(pts)
    mt, mp = sum(t for t, _ in pts) / n, sum(p for _, p in pts) / n
    stt = sum((t - mt) ** 2 for t, _ in pts)
    m = sum((t - mt) * (p - mp) for t, p in pts) / stt
    return m, mp - m * mt


def align(events: Sequence[float], tracked: Sequence[float], span: tuple[float, float] | None = None,
          sign: int = 1, drift: bool = False) -> Alignment:
    """Align the controller's ``events`` [s] with the ``tracked`` ones [s] (module
    docstring), fitting the clocks' rate too when ``drift`` (worth it over long takes:
    over a 6 s run a crystal's 100 ppm is 0.6 ms, less than the fitted rate's own error);
    ``span`` the take's (first, last) time [s], to count the engagements it could have
    seen. AlignError saying why when they do not match."""
    if len(events) < MIN_EVENTS:
        raise AlignError("the run has %d brake engagements; at least %d are needed to align the clocks"
                         % (len(events), MIN_EVENTS))
    if len(tracked) < MIN_EVENTS:
        raise AlignError("the tracking shows %d pitch-rate jumps; at least %d are needed to align the clocks (do "
                         "[tracking] forward_axis and up_axis span the robot's plane?)" % (len(tracked), MIN_EVENTS))
    fit = (_best_offset(events, tracked), 0.0)
    pairs: list[tuple[float, float]] = []
    for last in (False, False, True):  # pair under the fit, fit the pairs again
        pairs = _pairs(events, tracked, fit, _outlier_tolerance(pairs, fit) if last else PAIR_TOLERANCE_S)
        if len(pairs) < MIN_EVENTS:
            break
        fit = _fit(pairs, drift)
    return _judged(events, tracked, pairs, fit, span, sign)


def _outlier_tolerance(pairs: Sequence[tuple[float, float]], fit: tuple[float, float]) -> float:
    """The pairing tolerance [s] that drops outliers (a lost frame moved a jump, a
    landing met an engagement): four robust sigmas (1.4826 MAD) of the pairs'
    differences under ``fit``, at least OUTLIER_FLOOR_S, at most PAIR_TOLERANCE_S."""
    if not pairs:
        return PAIR_TOLERANCE_S
    o, drift = fit
    res = sorted(abs(c - o - (1.0 + drift) * m) for c, m in pairs)
    mad = res[len(res) // 2]
    return min(PAIR_TOLERANCE_S, max(OUTLIER_FLOOR_S, 4 * 1.4826 * mad))


def _best_offset(events: Sequence[float], tracked: Sequence[float]) -> float:
    """The trial offset (controller minus tracked time [s]) that pairs the most events,
    the smaller squared error among equals."""
    best: tuple[int, float, float] = (-1, 0.0, 0.0)
    for c in events:
        for m in tracked:
            o = c - m
            d = [abs(e - _nearest(tracked, e - o) - o) for e in events]
            close = [x for x in d if x <= PAIR_TOLERANCE_S]
            score = (len(close), -sum(x * x for x in close), o)
            if score[:2] > best[:2]:
                best = score
    return best[2]


def _nearest(values: Sequence[float], x: float) -> float:
    """The element of the sorted ``values`` nearest ``x``."""
    import bisect

    k = bisect.bisect_left(values, x)
    near = [values[j] for j in (k - 1, k) if 0 <= j < len(values)]
    return min(near, key=lambda v: abs(v - x))


def _pairs(events: Sequence[float], tracked: Sequence[float], fit: tuple[float, float],
           tolerance_s: float) -> list[tuple[float, float]]:
    """(controller, tracked) times [s] paired under ``fit`` (offset, drift), each
    pair within ``tolerance_s``."""
    o, drift = fit
    out = []
    for e in events:
        m = _nearest(tracked, (e - o) / (1.0 + drift))
        if abs(o + (1.0 + drift) * m - e) <= tolerance_s:
            out.append((e, m))
    return out


def _fit(pairs: Sequence[tuple[float, float]], drift: bool) -> tuple[float, float]:
    """(offset [s], drift) of c = offset + (1 + drift) m by least squares; the offset
    alone unless ``drift``, and with fewer than four pairs or a drift no clock has."""
    n = len(pairs)
    mc, mm = sum(c for c, _ in pairs) / n, sum(m for _, m in pairs) / n
    smm = sum((m - mm) ** 2 for _, m in pairs)
    if drift and n >= 4 and smm > 0:
        slope = sum((m - mm) * (c - mc) for c, m in pairs) / smm
        if abs(slope - 1.0) <= MAX_DRIFT:
            return mc - slope * mm, slope - 1.0
    return mc - mm, 0.0


def _judged(events: Sequence[float], tracked: Sequence[float], pairs: Sequence[tuple[float, float]],
            fit: tuple[float, float], span: tuple[float, float] | None, sign: int) -> Alignment:
    """The Alignment of ``pairs`` under ``fit``, or AlignError when too few events pair
    or the residual is too large."""
    o, drift = fit
    inside = [e for e in events if span is None or
              span[0] <= (e - o) / (1.0 + drift) <= span[1]] or list(events)
    if len(pairs) < max(MIN_EVENTS, math.ceil(MIN_SHARE * len(inside))):
        raise AlignError("only %d of the run's %d brake engagements meet a pitch-rate jump of the tracking "
                         "(within %.0f ms under any one offset): not this run's take"
                         % (len(pairs), len(inside), PAIR_TOLERANCE_S * 1e3))
    res = [(c - o - (1.0 + drift) * m) * 1e3 for c, m in pairs]
    rms = math.sqrt(sum(r * r for r in res) / len(res))
    if rms > MAX_RESIDUAL_MS:
        raise AlignError("the brake engagements and the pitch-rate jumps differ by %.1f ms RMS after the best fit "
                         "(at most %.0f ms): not this run's take" % (rms, MAX_RESIDUAL_MS))
    return Alignment(offset_s=o, drift=drift, residual_ms=rms, max_ms=max(abs(r) for r in res), pairs=len(pairs),
                     events=len(inside), tracked=len(tracked), sign=sign)


def align_take(events: Sequence[float], t_s: Sequence[float], phi_rad: Sequence[float],
               drift: bool = False) -> Alignment:
    """The better Alignment (``align``) of ``events`` [s] with the pitch-rate jumps of
    either sign of a take (``t_s`` [s], ``phi_rad``, NaN where lost); AlignError (the
    first sign's reason) when neither matches."""
    span = (t_s[0], t_s[-1]) if t_s else None
    found, why = [], []
    for sign in (1, -1):
        try:
            found.append(align(events, pitch_jumps(t_s, phi_rad, sign), span, sign, drift))
        except AlignError as e:
            why.append(str(e))
    if not found:
        raise AlignError(why[0])
    return max(found, key=lambda a: (a.pairs, -a.residual_ms))
