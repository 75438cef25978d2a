"""Physics measurements of issue 12: the full model against the paper's reduced model.

Prints and writes bench_physics_vs_reduced.json and full_vs_reduced_differing.csv (the
controls beyond the targets, classified) beside itself:
  1. full vs reduced terminal speed over the fixed-point controls of the 30 x 30 grid
     (touchdown resume, 20 s from rest, dt 2e-4 s) at mu = 1 and mu = 100, the controls
     that differ classified: slip (eq. 5's touchdown needs more friction than mu) or
     bistable from rest (the reduced model started on the fixed point keeps another speed
     than from rest) or other;
  2. the issue's example control at dt 2e-4 / 1e-4 / 5e-5 s;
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


def full_vs_reduced():
    res = fixed_points.fixed_point_grid(30, 30)
    ok = np.isfinite(res["T_Nm"]) & (res["dzeta_Nms"] > 0)
    T, D = res["T_Nm"][ok], res["dzeta_Nms"][ok]
    phi, dphi, eig = res["phi_rad"][ok], res["dphi0_rad_s"][ok], res["max_abs_eig"][ok]
    dem = touchdown_friction_demand(res)[ok]
    ur = simulate_reduced_batch(T, D, 20.0, "touchdown", 0.1, 2e-4)["mean_speed_m_per_s"]
    out = {"n_controls": int(T.size), "friction_demand": demand_summary(dem, T)}
    for mu, bound in ((1.0, 0.035), (100.0, 0.01)):
        uf = simulate_batch(T, D, duration_s=20.0, dt_s=2e-4, resume="touchdown",
                            params=RobotParams(mu=mu))["mean_speed_m_per_s"]
        d = np.abs(uf - ur)
        rows = []
        for i in np.nonzero(d > bound)[0]:
            u_fp = reduced_from_fixed_point(phi[i], dphi[i], T[i], D[i])
            cls = ("slip" if dem[i] > mu else
                   "bistable from rest" if abs(u_fp - ur[i]) > bound else "other")
            rows.append({"T_Nm": round(float(T[i]), 4), "dzeta_Nms": round(float(D[i]), 5),
                         "phi_rad": round(float(phi[i]), 3), "dphi_rad_s": round(float(dphi[i]), 3),
                         "max_abs_eig": round(float(eig[i]), 3), "friction_demand": round(float(dem[i]), 3),
                         "u_full": round(float(uf[i]), 4), "u_reduced_from_rest": round(float(ur[i]), 4),
                         "u_reduced_from_fixed_point": round(float(u_fp), 4), "class": cls})
        inside = T <= 0.3
        out["mu_%g" % mu] = {
            "median_abs_du_m_s": float(np.median(d)), "p90_abs_du_m_s": float(np.percentile(d, 90)),
            "pearson_r": float(np.corrcoef(uf, ur)[0, 1]),
            "median_abs_du_T_le_0.3Nm": float(np.median(d[inside])),
            "bound_m_s": bound, "n_beyond_bound": len(rows),
            "classes": dict(Counter(r["class"] for r in rows)), "controls_beyond_bound": rows}
    return out


def example_control():
    out = {}
    for dt in (2e-4, 1e-4, 5e-5):
        r = simulate_batch([0.18169], [0.048058], duration_s=20.0, dt_s=dt, resume="touchdown")
        out["full_dt_%g" % dt] = float(r["mean_speed_m_per_s"][0])
    out["reduced"] = simulate("reduced", 0.18169, 0.048058, 20.0)["mean_speed_m_per_s"]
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
