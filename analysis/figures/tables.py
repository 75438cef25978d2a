"""What ``robbit figures`` prints about its results, as lines of text with units: the
grid's outcome counts, the friction demand of eq. 5's touchdown and the points chosen
for Fig. 5b (never a Python dict or a numpy repr)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any


def counts_text(counts: Mapping[str, int]) -> str:
    """``{outcome: count}`` as ``"39 ok, 10 no take-off (eq. 6 fails)"`` (most first)."""
    if not counts:
        return "none"
    return ", ".join("%d %s" % (n, name) for name, n in sorted(counts.items(), key=lambda kv: -kv[1]))


def _share(x: float | None) -> str:
    return "-" if x is None else "%.0f %%" % (100.0 * x)


def _median(x: float | None) -> str:
    return "-" if x is None else "%.3f" % x


_DEMAND_ROWS = (("all", "all fixed points"), ("flywheel_torque_le_0.3Nm", "flywheel torque T <= 0.3 Nm"),
                ("flywheel_torque_gt_0.6Nm", "flywheel torque T > 0.6 Nm"))


def demand_lines(summary: Mapping[str, Any], indent: str = "  ") -> list[str]:
    """analysis.friction.demand_summary as a table: per group of fixed points, how many,
    the median |lambda_T / lambda_N| eq. 5's no-slip touchdown needs (a ratio, no unit)
    and the share needing more than mu."""
    mu = summary["mu"]
    lines = ["%sfriction demand of eq. 5's no-slip touchdown |lambda_T/lambda_N| (feasible up to mu = %g):"
             % (indent, mu),
             "%s  %-28s %6s %8s %11s" % (indent, "fixed points", "n", "median", "share > mu")]
    for key, name in _DEMAND_ROWS:
        part = summary.get(key)
        if part is not None:
            lines.append("%s  %-28s %6d %8s %11s" % (indent, name, part["n"], _median(part["median"]),
                                                     _share(part["share_infeasible"])))
    return lines


_TYPE_COLUMNS = (("phi_TO [rad]", "phi_rad", "%.3f"), ("E_TO [J]", "energy_J", "%.3f"),
                 ("T* [Nm]", "T_Nm", "%.3f"), ("dzeta_lim* [Nms]", "dzeta_Nms", "%.4f"),
                 ("|lambda|_max", "max_abs_eig", "%.3f"), ("speed to 1 m [m/s]", "speed_to_1m_m_per_s", "%.3f"))


def types_lines(chosen: Sequence[Mapping[str, Any]], indent: str = "  ") -> list[str]:
    """The fixed points chosen for Fig. 5b's trajectory types (analysis.figures.fig5b)
    as a table: take-off angle [rad] and energy [J], their control T* [Nm] and
    dzeta_lim* [Nms], max |eigenvalue| and the speed to the 1 m mark [m/s]."""
    head = "%s  %-5s" % (indent, "type") + "".join(" %*s" % (len(c), c) for c, _, _ in _TYPE_COLUMNS)
    lines = ["%sFig. 5b trajectory types (fixed points of the grid):" % indent, head]
    for row in chosen:
        cells = "".join(" %*s" % (len(c), fmt % float(row[k])) for c, k, fmt in _TYPE_COLUMNS)
        lines.append("%s  %-5d%s" % (indent, row["type"], cells))
    if not chosen:
        lines.append("%s  none: the grid has no fixed point of any type" % indent)
    return lines
