"""The report's figure: flywheel speed, current, impulse per hop, brake commands and
acknowledgements, all against t = seconds since the controller's start."""

import math


def plot_report(run, brake_frames, path, gear_ratio=2.4):
    """Write the four-panel PNG to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hil.run_report import hop_estimates

    tk = run.ticks
    t = tk.get("t_s", [])
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    w = [v * 2 * math.pi / 60.0 / gear_ratio for v in tk.get("velocity_rpm", [])]
    ax[0].plot(t, w, lw=0.8)
    ax[0].set_ylabel("flywheel speed\nrel. to body [rad/s]")
    ax[1].plot(t, tk.get("current_mA", []), lw=0.8)
    ax[1].set_ylabel("motor current [mA]")
    ax[2].plot(t, [v * 1e-6 for v in tk.get("impulse_uNms", [])], lw=0.8, label="impulse estimate")
    est = hop_estimates(tk)
    if est:
        ax[2].plot([e[0] for e in est], [e[1] for e in est], "o", label="estimate at brake command")
    moved = run.transferred_impulses()
    if moved and est:
        n = min(len(moved), len(est))
        ax[2].plot([est[i][0] for i in range(n)], moved[:n], "x", ms=9, label="transferred (plant)")
    limit = run.summary.get("impulse_limit_Nms")
    if limit:
        ax[2].axhline(limit, ls="--", lw=0.8, color="k", label="impulse limit")
    ax[2].set_ylabel("impulse [Nms]")
    ax[2].legend(loc="lower right", fontsize=8)
    ax[3].step(t, tk.get("brake", []), where="post", lw=0.8, label="brake commanded")
    for kind, mark, y in (("ACK", "v", 1.1), ("IN_PLACE", "^", 1.2)):
        ts = [f["t_s"] for f in brake_frames if f["type"] == kind]
        if ts:
            ax[3].plot(ts, [y] * len(ts), mark, ms=5, label="board %s" % kind)
    ax[3].set_ylabel("brake")
    ax[3].set_ylim(-0.1, 1.35)
    ax[3].legend(loc="center right", fontsize=8)
    ax[3].set_xlabel("t [s] since the controller's start")
    fig.suptitle("%s (%s)" % (run.path.rstrip("/").split("/")[-1], run.kind), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
