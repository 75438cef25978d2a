"""Fig. 4a/4b (fixed-point controls) and Fig. 5a (their stability) over the take-off
angle-energy grid."""
import os

import numpy as np

from analysis.figures.common import pyplot


def _map(ax, res, values, label, cmap="viridis"):
    phi = res["phi_rad"]
    E = res["energy_J"]
    m = ax.pcolormesh(phi, E, np.ma.masked_invalid(values), shading="nearest", cmap=cmap)
    ax.set_xlabel("take-off angle phi_TO [rad]")
    ax.set_ylabel("take-off energy E_TO [J]")
    ax.figure.colorbar(m, ax=ax, label=label)
    return m


def fig4(res, out_dir):
    """Fig. 4a (T* [Nm]) and 4b (dzeta* [Nms]); returns the two paths."""
    plt = pyplot()
    paths = []
    for key, label, name in (("T_Nm", "fixed-point torque T* [Nm]", "fig4a_torque.png"),
                             ("dzeta_Nms", "fixed-point impulse limit dzeta* [Nms]", "fig4b_impulse.png")):
        fig, ax = plt.subplots(figsize=(6, 4.5))
        vals = res[key]
        if key == "T_Nm":
            # a few points near phi = 0 need large torques; clip the colour scale to the bulk
            hi = np.nanpercentile(vals, 95) if np.isfinite(vals).any() else 1.0
            _map(ax, res, np.minimum(vals, hi), label)
        else:
            _map(ax, res, vals, label)
        ax.set_title("Fig. 4%s: %s (white: no fixed point)" % ("a" if key == "T_Nm" else "b", key))
        fig.tight_layout()
        p = os.path.join(out_dir, name)
        fig.savefig(p, dpi=120)
        plt.close(fig)
        paths.append(p)
    return paths


def fig5a(res, out_dir, cls=None):
    """Fig. 5a: max |eigenvalue| of the linearised return map, unstable points dotted."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.5))
    _map(ax, res, np.minimum(res["max_abs_eig"], 1.0), "max |eigenvalue| (clipped at 1)", cmap="magma")
    un = res["max_abs_eig"] > 1.0
    ax.plot(res["phi_rad"][un], res["energy_J"][un], "k.", ms=1.5, label="unstable (|lambda| > 1)")
    if cls is not None:
        p2 = cls == 2
        ax.plot(res["phi_rad"][p2], res["energy_J"][p2], ".", color="tab:cyan", ms=1.5,
                label="unstable, converges to period 2")
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title("Fig. 5a: stability of the fixed points")
    fig.tight_layout()
    p = os.path.join(out_dir, "fig5a_stability.png")
    fig.savefig(p, dpi=120)
    plt.close(fig)
    return p
