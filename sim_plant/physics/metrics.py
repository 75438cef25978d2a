"""The one definition of a run's figures of merit (issue 12), shared by the full model's
batch and Plant runs, the reduced model, the sweep and the HIL summary.

- hops: brake engagements after which the robot flew, a flight of at least
  MIN_FLIGHT_S before the next engagement (or the end of the run), over the whole run;
- speed window: the whole gait cycles of the second half, from the first to the last
  brake engagement at or after the half time (a rocking robot's x swings within a
  cycle, so a window that cuts cycles measures the swing); with fewer than two
  engagements there, the plain second half;
- mean speed: distance over the window / its duration (m/s, signed, +x forward);
- impulse per distance: the transferred impulses of the window's cycles (one per cycle:
  all but the window's last engagement) over |distance| (Ns = Nms per m);
- gait period: window duration / number of cycles in it (mean engagement interval).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from numba import njit

from .kernel import MIN_FLIGHT_S  # noqa: F401  (the one threshold, kept by the kernel)
N_WINDOW = 7
WINDOW_KEYS = ("mean_speed_m_per_s", "impulse_per_distance_Ns", "gait_period_s", "distance_m",
               "window_cycles", "window_start_s", "window_end_s")


@njit(cache=True)
def window_metrics(t_eng: npt.NDArray[np.float64], x_eng: npt.NDArray[np.float64], imp_eng: npt.NDArray[np.float64],
                   n: int, t_half: float, x_half: float, t_end: float, x_end: float,
                   out: npt.NDArray[np.float64]) -> None:
    """Fill out[0:7] (WINDOW_KEYS) from the n engagements of the second half.

    t_eng [s], x_eng [m] (CoM x at the engagement), imp_eng [Nms] (transferred impulse);
    x_half, x_end: CoM x at t_half and t_end, used only with fewer than two engagements.
    """
    if n >= 2:
        dist = x_eng[n - 1] - x_eng[0]
        span = t_eng[n - 1] - t_eng[0]
        imp = 0.0
        for i in range(n - 1):
            imp += imp_eng[i]
        out[2] = span / (n - 1)
        out[4] = n - 1
        out[5] = t_eng[0]
        out[6] = t_eng[n - 1]
    else:
        dist = x_end - x_half
        span = t_end - t_half
        imp = 0.0
        for i in range(n):
            imp += imp_eng[i]
        out[2] = math.nan
        out[4] = 0
        out[5] = t_half
        out[6] = t_end
    out[0] = dist / span if span > 0.0 else math.nan
    out[1] = imp / abs(dist) if dist != 0.0 else math.inf
    out[3] = dist


def window_dict(t_eng_s: Sequence[float] | npt.NDArray[np.float64], x_eng_m: Sequence[float] | npt.NDArray[np.float64],
                imp_eng_Nms: Sequence[float] | npt.NDArray[np.float64], t_half_s: float, x_half_m: float,
                t_end_s: float, x_end_m: float) -> dict[str, float | int]:
    """window_metrics for Python callers: engagements of the second half as sequences."""
    t = np.ascontiguousarray(t_eng_s, dtype=np.float64)
    x = np.ascontiguousarray(x_eng_m, dtype=np.float64)
    imp = np.ascontiguousarray(imp_eng_Nms, dtype=np.float64)
    if not (t.shape == x.shape == imp.shape):
        raise ValueError("engagement arrays differ in length: %d, %d, %d" % (t.size, x.size, imp.size))
    out = np.zeros(N_WINDOW)
    window_metrics(t, x, imp, t.size, float(t_half_s), float(x_half_m), float(t_end_s), float(x_end_m), out)
    d = {k: float(v) for k, v in zip(WINDOW_KEYS, out)}
    d["window_cycles"] = int(out[4])
    return d
