"""The figures of merit of one run, from the plant's own record of what happened."""

from __future__ import annotations

import bisect
import statistics
from typing import Any, Iterable, Sequence

from sim_plant.physics.metrics import window_dict


def hop_count(engagement_details: Sequence[Any], flew_since_last: bool) -> int:
    """Hops as sim_plant.physics.metrics defines them: engagements followed by a flight
    of >= 1 ms (each detail's previous_flew says it of the one before; the plant's
    flew_since_engagement of the last)."""
    flags = [bool(e.previous_flew) for e in engagement_details[1:]]
    if engagement_details:
        flags.append(bool(flew_since_last))
    return sum(flags)


def summarize(t_s: Sequence[float], x_m: Sequence[float], engagements: Sequence[tuple[float, float, float]],
              impulse_limit_Nms: float, faults: Iterable[dict[str, Any]] = (), extra: dict[str, Any] | None = None,
              hops: int | None = None) -> dict[str, Any]:
    """Summary of a run from rest.

    ``t_s``, ``x_m``: plant time and CoM x samples; ``engagements``: (t_s, impulse_Nms,
    rel_speed_before_rad_s) per brake engagement measured in the plant; ``hops`` from
    hop_count (None: every engagement counts). Speed, impulse per distance and gait
    period follow the one definition of sim_plant.physics.metrics (the whole gait
    cycles of the second half), shared with ``robbit simulate`` and the sweep.
    """
    if len(t_s) < 2:
        raise ValueError("a summary needs at least two plant samples")
    t_end = t_s[-1]
    t_half = t_s[0] + 0.5 * (t_end - t_s[0])
    i_half = next(i for i, t in enumerate(t_s) if t >= t_half)
    late = [e for e in engagements if e[0] >= t_s[i_half]]
    w = window_dict([e[0] for e in late], [interpolate(t_s, x_m, e[0]) for e in late], [e[1] for e in late],
                    t_s[i_half], x_m[i_half], t_end, x_m[-1])
    impulses = [e[1] for e in engagements]
    errors = [imp - impulse_limit_Nms for imp in impulses]
    p95_abs = percentile([abs(e) for e in errors], 95)  # None when there are none
    out = {
        "duration_s": round(t_end - t_s[0], 6),
        "distance_m": round(x_m[-1] - x_m[0], 6),
        "mean_speed_m_per_s": round(w["mean_speed_m_per_s"], 6) if w["mean_speed_m_per_s"] == w["mean_speed_m_per_s"] else 0.0,
        "mean_speed_whole_run_m_per_s": round((x_m[-1] - x_m[0]) / (t_end - t_s[0]), 6),
        "impulse_per_distance_Ns": round(w["impulse_per_distance_Ns"], 6) if abs(w["distance_m"]) > 1e-9 else None,
        "speed_window_s": [round(w["window_start_s"], 6), round(w["window_end_s"], 6)],
        "window_cycles": w["window_cycles"],
        "hops": len(engagements) if hops is None else int(hops),
        "brake_engagements": len(engagements),
        "gait_period_s": round(w["gait_period_s"], 6) if w["window_cycles"] else None,
        "impulse_limit_Nms": impulse_limit_Nms,
        "hop_impulses_Nms": [round(v, 6) for v in impulses],
        "impulse_error_median_Nms": round(statistics.median(errors), 6) if errors else None,
        "impulse_error_p95_abs_Nms": None if p95_abs is None else round(p95_abs, 6),
        "faults": list(faults),
    }
    if extra:
        out.update(extra)
    return out


def interpolate(t_s: Sequence[float], x_m: Sequence[float], t: float) -> float:
    """x at time t, linear between the samples (t_s ascending); held at either end."""
    i = bisect.bisect_left(t_s, t)
    if i <= 0:
        return x_m[0]
    if i >= len(t_s):
        return x_m[-1]
    t0, t1 = t_s[i - 1], t_s[i]
    w = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
    return x_m[i - 1] + w * (x_m[i] - x_m[i - 1])


def percentile(values: Iterable[float], q: float) -> float | None:
    """The q-th percentile (0..100) of ``values``, linearly interpolated; None if empty."""
    s = sorted(values)
    if not s:
        return None
    k = (len(s) - 1) * q / 100.0
    lo = int(k)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)
