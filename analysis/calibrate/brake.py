"""The brake side from each engagement: the servo's travel time (the board's ACK to its
IN_PLACE, both on the board's clock), the pin wait (IN_PLACE to the collapse of the
flywheel's relative speed) and the impulse the pin transferred.

Timing alone gives the travel time, travel_deg x us_per_deg: the speed follows when the
board's travel is in the log (its CONFIG) or given by the prior plant, which is then
named as kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .record import Recording, engagement_times

TIMING_RESOLUTION_S = 1e-6  # the board's clock: us


@dataclass(frozen=True)
class Engagement:
    """One engagement of a run: when the brake was commanded and the pin met the block
    [s], the servo's travel time and the pin wait [s], the relative speed before and
    after [rad/s] and the impulse transferred I_S I_R / (I_S + I_R) (w_before - w_after)
    [Nms] (with the inertias given)."""

    t_cmd_s: float
    t_engaged_s: float
    travel_s: float
    pin_wait_s: float
    w_before_rad_s: float
    w_after_rad_s: float
    impulse_Nms: float


@dataclass(frozen=True)
class BrakeFit:
    """The servo: mean travel time ``travel_s`` with its standard error, the speed
    ``us_per_deg`` over ``travel_deg`` (``travel_from``: "log" or "prior") with its
    standard error, the mean pin wait [s] and the engagements it came from."""

    travel_s: float
    travel_sigma_s: float
    travel_deg: float
    travel_from: str
    us_per_deg: float
    us_per_deg_sigma: float
    pin_wait_mean_s: float
    engagements: tuple[Engagement, ...]


def engagements(rec: Recording, reduced_inertia_kgm2: float) -> list[Engagement]:
    """The engagements of ``rec`` whose collapse the ticks show, each matched to the
    brake cycle (command) it followed."""
    out = []
    collapses = engagement_times(rec)
    for t_eng, w0, w1 in collapses:
        before = [c for c in rec.cycles if c.t_cmd_s <= t_eng]
        if not before:
            continue
        c = before[-1]
        out.append(Engagement(c.t_cmd_s, t_eng, c.travel_s, t_eng - c.t_in_place_s, w0, w1,
                              reduced_inertia_kgm2 * (w0 - w1)))
    return out


def fit_brake(recs: list[Recording], prior_travel_deg: float, reduced_inertia_kgm2: float) -> BrakeFit | None:
    """The servo of ``recs``' engagements (None without one). The travel time's error:
    the spread of the cycles over their number, at least the board's us resolution."""
    engs = [e for r in recs for e in engagements(r, reduced_inertia_kgm2)]
    travels = np.array([c.travel_s for r in recs for c in r.cycles if np.isfinite(c.travel_s) and c.travel_s > 0])
    if travels.size == 0:
        return None
    logged = [r.travel_deg for r in recs if r.travel_deg]
    travel_deg, source = (float(logged[0]), "log") if logged else (float(prior_travel_deg), "prior")
    mean = float(np.mean(travels))
    sigma = max(float(np.std(travels, ddof=1) / np.sqrt(travels.size)) if travels.size > 1 else 0.0,
                TIMING_RESOLUTION_S / np.sqrt(12.0))
    waits = [e.pin_wait_s for e in engs]
    return BrakeFit(mean, sigma, travel_deg, source, mean * 1e6 / travel_deg, sigma * 1e6 / travel_deg,
                    float(np.mean(waits)) if waits else float("nan"), tuple(engs))
