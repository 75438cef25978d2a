"""Fig. 5b counterpart: CoM paths of five fixed points chosen by the paper's description of
trajectory types 1-5, from the reduced model started on each fixed point (just after its
brake), with the speed taken, as in the paper, from the time to reach the 1 m mark.

Selection (documented choice; the paper marks its five points on Fig. 5a without values):
type 1 the highest take-off energy at the smallest |phi_TO| (high frequency, low hops);
type 2 unstable at the median stance/flight ratio of the unstable points; type 3 unstable
with the shortest stance against its flight; type 4 the most stable (smallest max
|eigenvalue|) with E_TO >= 0.1 J; type 5 stable (max |eigenvalue| < 0.9) at the median
energy of those points. (Our unstable fixed points all have stance/flight > 5.)
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from analysis import notation as sym
from analysis.figures.common import pyplot
from analysis.reduced.params import TABLE_I
from analysis.reduced.return_map import OK
from analysis.reduced.shapes import OffsetDisc, contact
from analysis.reduced.simulate import NSTAT, RESUME_TOUCHDOWN, run
from atomic_io import savefig_atomic


def pick_types(res: Mapping[str, npt.NDArray[Any]]) -> tuple[int, int, int, int, int]:
    """Grid indices (flat) of the five trajectory types, or -1 where none fits."""
    ok = (res["reason"] == OK).ravel()
    eig = res["max_abs_eig"].ravel()
    E = res["energy_J"].ravel()
    phi = res["phi_rad"].ravel()
    ratio = (res["stance_s"] / res["flight_s"]).ravel()
    idx = np.arange(ok.size)

    def best(mask, key):
        m = mask & ok & np.isfinite(key)
        return int(idx[m][np.argmin(key[m])]) if m.any() else -1
    un = eig > 1.0
    st = eig < 0.9
    med = np.median(E[ok & st]) if (ok & st).any() else np.nan
    rmed = np.median(ratio[ok & un]) if (ok & un).any() else np.nan
    return (best(np.ones_like(ok), -E + 0.5 * np.abs(phi)), best(un, np.abs(ratio - rmed)),
            best(un, ratio), best(E >= 0.1, eig), best(st, np.abs(E - med)))


def path_from_fixed_point(res: Mapping[str, npt.NDArray[Any]], i: int, distance_m: float = 1.0, dt_s: float = 2e-4,
                          max_s: float = 40.0) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], float]:
    """(x, y, speed to the 1 m mark) of the reduced model from fixed point i (flat index)."""
    sh = OffsetDisc().vector
    P = TABLE_I.as_array()
    f = lambda k: float(res[k].ravel()[i])
    ph, w, T, dz = f("phi_rad"), f("dphi0_rad_s"), f("T_Nm"), f("dzeta_Nms")
    sx, sy = contact(sh, ph)[:2]
    s0 = np.array([0.0, -sy, ph, sy * w, -sx * w, w + dz / P[1], w + dz / P[1]])
    traj = np.zeros((int(max_s / dt_s) // 5 + 2, 6))
    n = run(sh, P, T, dz, max_s, dt_s, RESUME_TOUCHDOWN, 0.0, 5, traj, np.zeros((1, 5)), np.zeros(NSTAT), s0, 1)
    t, x, y = traj[:n, 0], traj[:n, 1], traj[:n, 2]
    hit = np.nonzero(x >= distance_m)[0]
    if hit.size == 0:
        return x, y, float("nan")
    k = hit[0]
    return x[:k + 1], y[:k + 1], distance_m / t[k]


def fig5b(res: Mapping[str, npt.NDArray[Any]], out_dir: str) -> tuple[str, list[dict[str, Any]]]:
    """Write fig5b_trajectory_types.png; returns (path, list of the chosen points)."""
    plt = pyplot()
    fig, axes = plt.subplots(5, 1, figsize=(7, 7), sharex=True)
    chosen = []
    for k, (ax, i) in enumerate(zip(axes, pick_types(res))):
        if i < 0:
            ax.set_ylabel("type %d\n(none)" % (k + 1))
            continue
        x, y, u = path_from_fixed_point(res, i)
        ax.plot(x, y, lw=1)
        eig = float(res["max_abs_eig"].ravel()[i])
        ax.set_ylabel("type %d\n$y$ [m]" % (k + 1), fontsize=8)
        ax.text(1.01, 0.5, "%.2f m/s\n%s = %.2f" % (u, sym.LAMBDA_MAX, eig), transform=ax.transAxes, fontsize=8,
                va="center")
        chosen.append({"type": k + 1, "phi_rad": float(res["phi_rad"].ravel()[i]),
                       "energy_J": float(res["energy_J"].ravel()[i]), "T_Nm": float(res["T_Nm"].ravel()[i]),
                       "dzeta_Nms": float(res["dzeta_Nms"].ravel()[i]), "max_abs_eig": eig,
                       "speed_to_1m_m_per_s": float(u)})
    axes[-1].set_xlim(0.0, 1.0)
    axes[-1].set_xlabel("$x$ [m] (reduced model from the fixed point; speed from the time to 1 m)")
    axes[0].set_title("Fig. 5b counterpart: CoM paths of trajectory types 1-5", fontsize=10)
    fig.tight_layout()
    p = os.path.join(out_dir, "fig5b_trajectory_types.png")
    savefig_atomic(fig, p, dpi=120)
    plt.close(fig)
    return p, chosen
