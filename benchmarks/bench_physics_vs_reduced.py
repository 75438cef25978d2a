"""Physics measurements of issues 12 and 26: the full model against the paper's reduced model.

Prints and writes bench_physics_vs_reduced.json and full_vs_reduced_differing.csv (the
controls beyond the targets, classified) beside itself:
  1. full vs reduced terminal speed over the fixed-point controls of the 30 x 30 grid
     (touchdown resume, 20 s from rest, dt 2e-4 s) at mu = 1 and mu = 100. At mu = 1 the
     controls that differ are classified as before: slip (eq. 5's touchdown needs more
     friction than mu), bistable from rest (the reduced model started on the fixed point
     keeps another speed than from rest) or other. At mu = 100, by a cause that survives
     dt -> 0 and mu -> 1e6 (issue 26): "slip at mu 100" (the full model at mu = 1e6
     agrees), "dt" (agrees at mu = 1e6 and dt = 5e-5 s), "multistable" (the reduced model
     started with T or dzeta_lim changed by 1e-6 reaches the full model's speed: another
     attractor of the same dynamics), "irregular" (those perturbed runs spread beyond the
     bound without reaching it: sensitive dependence) or "other";
  2. the full model's own dt convergence over the 566 controls (dt 2e-4 against 5e-5 s,
     mu = 100 and mu = 1e6), and the issue's example controls at dt 2e-4 / 1e-4 / 5e-5 s;
  3. the full model started on the reduced fixed point (phi0 -0.2 rad, dphi0 -2 rad/s):
     take-off state per hop at three dt, drift over 10 hops at mu = 1 and 100;
  4. gait period at the experiment's control, read as motor torque (0.384 Nm at the
     flywheel) and as flywheel torque (0.16 Nm), reduced and full, both resume modes.

    .venv/bin/python benchmarks/bench_physics_vs_reduced.py
"""
import json
import os
import sys
from collections import Counter

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from analysis import fixed_points  # noqa: E402
from analysis.friction import demand_summary, touchdown_friction_demand  # noqa: E402
from analysis.reduced.params import TABLE_I  # noqa: E402
from analysis.reduced.return_map import NDIAG, STANCE_DT_S  # noqa: E402
from analysis.reduced.shapes import OffsetDisc, contact  # noqa: E402
from analysis.reduced.simulate import NSTAT, RESUME_TOUCHDOWN, run, simulate, simulate_reduced_batch  # noqa: E402
from sim_plant.physics import Disc, RobotParams, simulate_batch  # noqa: E402
from sim_plant.physics.hops import pretakeoff_state, run_hops  # noqa: E402

SH = OffsetDisc().vector
P = TABLE_I.as_array()


def reduced_from_fixed_point(phi, dphi, T, dz, duration_s=20.0):
    sx, sy = contact(SH, phi)[:2]
    s0 = np.array([0.0, -sy, phi, sy * dphi, -sx * dphi, dphi + dz / P[1], dphi + dz / P[1]])
    st = np.zeros(NSTAT)
    run(SH, P, T, dz, duration_s, 2e-4, RESUME_TOUCHDOWN, 0.0, 0, np.zeros((1, 6)), np.zeros((1, 5)), st, s0, 1)
    return st[1]


def full_speeds(T, D, mu, dt=2e-4):
    return simulate_batch(T, D, duration_s=20.0, dt_s=dt, resume="touchdown",
                          params=RobotParams(mu=mu))["mean_speed_m_per_s"]


def perturbed_reduced(T, D):
    """Reduced speeds (rows) with T, then dzeta_lim, changed by -1e-6 and +1e-6 (relative)."""
    runs = [(T * (1 + e), D) for e in (-1e-6, 1e-6)] + [(T, D * (1 + e)) for e in (-1e-6, 1e-6)]
    return np.array([simulate_reduced_batch(t, d, 20.0, "touchdown", 0.1, 2e-4)["mean_speed_m_per_s"]
                     for t, d in runs])


def classify_mu100(T, D, uf, ur, bound):
    """Causes of the mu = 100 differences (module docstring), one per control."""
    big = full_speeds(T, D, 1e6)
    fine = full_speeds(T, D, 1e6, 5e-5)
    pert = perturbed_reduced(T, D)
    out = []
    for i in range(T.size):
        if abs(big[i] - ur[i]) <= bound:
            out.append("slip at mu 100")
        elif abs(fine[i] - ur[i]) <= bound:
            out.append("dt")
        elif np.any(np.abs(pert[:, i] - uf[i]) <= bound):
            out.append("multistable")
        elif np.ptp(np.append(pert[:, i], ur[i])) > bound:
            out.append("irregular")
        else:
            out.append("other")
    return out, big, fine, pert


def _row(i, T, D, phi, dphi, eig, dem, uf, ur, u_fp, cls):
    return {"T_Nm": round(float(T[i]), 4), "dzeta_Nms": round(float(D[i]), 5),
            "phi_rad": round(float(phi[i]), 3), "dphi_rad_s": round(float(dphi[i]), 3),
            "max_abs_eig": round(float(eig[i]), 3), "friction_demand": round(float(dem[i]), 3),
            "u_full": round(float(uf[i]), 4), "u_reduced_from_rest": round(float(ur[i]), 4),
            "u_reduced_from_fixed_point": round(float(u_fp), 4), "class": cls}


def full_vs_reduced():
    res = fixed_points.fixed_point_grid(30, 30)
    ok = np.isfinite(res["T_Nm"]) & (res["dzeta_Nms"] > 0)
    T, D = res["T_Nm"][ok], res["dzeta_Nms"][ok]
    phi, dphi, eig = res["phi_rad"][ok], res["dphi0_rad_s"][ok], res["max_abs_eig"][ok]
    dem = touchdown_friction_demand(res)[ok]
    ur = simulate_reduced_batch(T, D, 20.0, "touchdown", 0.1, 2e-4)["mean_speed_m_per_s"]
    out = {"n_controls": int(T.size), "friction_demand": demand_summary(dem, T)}
    for mu, bound in ((1.0, 0.035), (100.0, 0.01)):
        uf = full_speeds(T, D, mu)
        d = np.abs(uf - ur)
        idx = np.nonzero(d > bound)[0]
        u_fp = [reduced_from_fixed_point(phi[i], dphi[i], T[i], D[i]) for i in idx]
        if mu == 1.0:
            classes = ["slip" if dem[i] > mu else "bistable from rest" if abs(u - ur[i]) > bound else "other"
                       for i, u in zip(idx, u_fp)]
        else:
            classes = classify_mu100(T[idx], D[idx], uf[idx], ur[idx], bound)[0]
        rows = [_row(i, T, D, phi, dphi, eig, dem, uf, ur, u, c) for i, u, c in zip(idx, u_fp, classes)]
        inside = T <= 0.3
        out["mu_%g" % mu] = {
            "median_abs_du_m_s": float(np.median(d)), "p90_abs_du_m_s": float(np.percentile(d, 90)),
            "pearson_r": float(np.corrcoef(uf, ur)[0, 1]),
            "median_abs_du_T_le_0.3Nm": float(np.median(d[inside])),
            "median_abs_du_demand_le_mu": float(np.median(d[dem <= mu])),
            "n_within_bound": int(np.sum(d <= bound)), "bound_m_s": bound, "n_beyond_bound": len(rows),
            "classes": dict(Counter(r["class"] for r in rows)), "controls_beyond_bound": rows}
    out["dt_convergence"] = dt_convergence(T, D)
    return out


def dt_convergence(T, D):
    """|u(dt 2e-4) - u(dt 5e-5)| / |u(dt 5e-5)| over the controls, median and p95."""
    out = {}
    for mu in (100.0, 1e6):
        a, c = full_speeds(T, D, mu), full_speeds(T, D, mu, 5e-5)
        rel = np.abs(a - c) / np.abs(c)
        out["mu_%g" % mu] = {"median_rel": float(np.median(rel)), "p95_rel": float(np.percentile(rel, 95)),
                             "n_beyond_2pc": int(np.sum(rel > 0.02))}
    return out


def example_control():
    """Issue 26's examples at mu = 100: full at three dt, reduced (both failed-brake rules)."""
    out = {}
    for T, dz in ((0.181694, 0.048058), (0.1811, 0.06483), (0.76564277, 0.04978153)):
        row = {}
        for dt in (2e-4, 1e-4, 5e-5):
            row["full_dt_%g" % dt] = float(full_speeds(np.array([T]), np.array([dz]), 100.0, dt)[0])
        for rule in ("locked", "sequential"):
            row["reduced_" + rule] = simulate("reduced", T, dz, 20.0, failed_brake=rule)["mean_speed_m_per_s"]
        out["T %g dzeta %g" % (T, dz)] = row
    return out


def on_fixed_point():
    jac, diag = np.zeros((2, 4)), np.zeros(NDIAG)
    st, T, dz, res, _ = fixed_points.newton(SH, P, -0.2, -2.0, 0.2, 0.05, STANCE_DT_S, fixed_points.TOL,
                                            fixed_points.MAXIT, jac, diag)
    out = {"T_Nm": T, "dzeta_Nms": dz}
    shp = Disc(0.2, 0.1)
    for mu in (1.0, 100.0):
        prm = RobotParams(mu=mu)
        per = {}
        for dt in (2e-4, 1e-4, 5e-5):
            rows, _ = run_hops(T, dz, 1, pretakeoff_state(prm, shp, -0.2, -2.0, dz), prm, shp, dt_s=dt)
            per["%g" % dt] = [float(rows[1, 1]), float(rows[1, 2])]
        rows, _ = run_hops(T, dz, 10, pretakeoff_state(prm, shp, -0.2, -2.0, dz), prm, shp, dt_s=2e-4)
        out["mu_%g" % mu] = {"one_hop_takeoff_phi_dphi": per,
                             "max_dphi_per_hop_rad": float(np.abs(np.diff(rows[:, 1])).max()),
                             "phi_after_10_hops_rad": float(rows[-1, 1])}
    return out


def gait_periods():
    out = {}
    for label, T in (("motor 0.16 Nm = flywheel 0.384 Nm", 0.384), ("flywheel 0.16 Nm", 0.16)):
        row = {}
        for resume in ("touchdown", "pause"):
            for model in ("reduced", "full"):
                r = simulate(model, T, 0.059, 20.0, resume=resume, pause_s=0.1)
                row["%s_%s" % (model, resume)] = {"gait_period_s": r["gait_period_s"],
                                                  "mean_speed_m_per_s": r["mean_speed_m_per_s"]}
        out[label] = row
    return out


def main():
    out = {"full_vs_reduced": full_vs_reduced(), "example_control": example_control(),
           "on_fixed_point": on_fixed_point(), "gait_period_experiment": gait_periods()}
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "bench_physics_vs_reduced.json")
    with open(path, "w") as f:
        json.dump(out, f, indent=1)
    # the controls beyond the targets, classified: a table kept in the repository
    csv_path = os.path.join(os.path.dirname(path), "full_vs_reduced_differing.csv")
    with open(csv_path, "w") as f:
        keys = ("T_Nm", "dzeta_Nms", "phi_rad", "dphi_rad_s", "max_abs_eig", "friction_demand", "u_full",
                "u_reduced_from_rest", "u_reduced_from_fixed_point", "class")
        f.write("mu," + ",".join(keys) + "\n")
        for mu in ("mu_1", "mu_100"):
            for r in out["full_vs_reduced"][mu]["controls_beyond_bound"]:
                f.write(mu[3:] + "," + ",".join(str(r[k]) for k in keys) + "\n")
    brief = {k: v for k, v in out.items() if k != "full_vs_reduced"}
    fr = {k: ({kk: vv for kk, vv in v.items() if kk != "controls_beyond_bound"} if isinstance(v, dict) else v)
          for k, v in out["full_vs_reduced"].items()}
    print(json.dumps({"full_vs_reduced": fr, **brief}, indent=1))
    print("written", path)


if __name__ == "__main__":
    main()
