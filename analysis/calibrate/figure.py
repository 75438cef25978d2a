"""The calibration's figure: per run, the tracked pose (x, phi) and the flywheel's
relative speed against the nominal and the calibrated replays."""

from __future__ import annotations

from collections.abc import Sequence

from .body import Replay
from .record import Recording


def calibration_figure(path: str, recs: Sequence[Recording], nominal: Sequence[Replay],
                       calibrated: Sequence[Replay]) -> None:
    """Write the figure to ``path`` (PNG): a column per run (at most 4), rows x [m],
    phi [rad] and w_rel [rad/s] against t [s]."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = min(len(recs), 4)
    fig, axes = plt.subplots(3, n, figsize=(4.2 * n, 7.5), squeeze=False, sharex="col")
    for j in range(n):
        rec, nom, cal = recs[j], nominal[j], calibrated[j]
        ax_x, ax_phi, ax_w = axes[0][j], axes[1][j], axes[2][j]
        if rec.pose is not None:
            ax_x.plot(rec.pose.t_s, rec.pose.x_m, "k.", ms=1.5, label="tracked")
            ax_phi.plot(rec.pose.t_s, rec.pose.phi_rad, "k.", ms=1.5, label="tracked")
        for sim, style, label in ((nom, "C0-", "nominal"), (cal, "C3-", "calibrated")):
            ax_x.plot(sim.t_pose_s, sim.x_m, style, lw=0.9, label=label)
            ax_phi.plot(sim.t_pose_s, sim.phi_rad, style, lw=0.9, label=label)
            ax_w.plot(sim.t_speed_s, sim.w_rad_s, style, lw=0.9, label=label)
        ax_w.plot(rec.t_s, rec.w_rel_rad_s, "k-", lw=0.5, label="drive reading")
        ax_x.set_title(rec.name[:40], fontsize=8)
        ax_x.set_ylabel("x [m]")
        ax_phi.set_ylabel("phi [rad]")
        ax_w.set_ylabel("w_rel [rad/s]")
        ax_w.set_xlabel("t [s]")
    axes[0][0].legend(fontsize=7)
    axes[2][0].legend(fontsize=7)
    fig.suptitle("calibration: tracked pose and flywheel speed vs nominal and calibrated replay (hop by hop)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
