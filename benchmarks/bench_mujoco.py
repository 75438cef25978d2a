"""Benchmark: MuJoCo `rollout` of the 3-DoF Robbit disc vs our sweep kernel.

The MJCF is the planar model of Table I: slide x, slide z and hinge (body
angle) joints, a flywheel on a hinge about the same axis, motor torque on the
flywheel hinge (its reaction acts on the body), a disc foot (cylinder R =
0.2 m, centre a = 0.1 m above the CoM) on a plane with friction 1, Euler at
dt = 2e-4 s. The flywheel's axle is put through the CoM: the planar model
lumps m = m_S + m_R at the CoM, where only I_R of the flywheel matters.
rollout is open loop (no brake logic can run inside it), so each robot gets a
constant torque in the experiment's range; it runs the same number of
robot-steps as the sweep (N robots x duration / dt) with nthread data, in
time blocks (the full state history of 900 x 100000 steps would not fit in
memory; the blocks' output buffer is reused). The sweep side is our kernel
through run_sweep with its default layout.

    .venv/bin/python benchmarks/bench_mujoco.py [--robots 900] [--duration 20] [--threads 2]
Prints a table and writes bench_mujoco.json beside this file (or --json PATH).
"""
import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

MJCF = """
<mujoco model="robbit_disc">
  <option timestep="{dt}" integrator="Euler" gravity="0 0 -9.81"/>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" friction="1 0 0" condim="3"/>
    <body name="body" pos="0 0 {y0}">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="z" type="slide" axis="0 0 1"/>
      <joint name="phi" type="hinge" axis="0 1 0"/>
      <inertial pos="0 0 0" mass="{mS}" diaginertia="{IS} {IS} {IS}"/>
      <geom name="foot" type="cylinder" size="{R} 0.02" pos="0 0 {a}" euler="90 0 0"
            friction="1 0 0" condim="3"/>
      <body name="flywheel" pos="0 0 0">
        <joint name="rotor" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 0" mass="{mR}" diaginertia="{IR} {IR} {IR}"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="tau" joint="rotor" gear="1"/>
  </actuator>
</mujoco>
"""


def build_model(dt_s=2e-4, R_m=0.2, a_m=0.1):
    import mujoco
    xml = MJCF.format(dt=dt_s, y0=R_m - a_m, mS=0.974, mR=0.431, IS=3e-3, IR=1.5e-3, R=R_m, a=a_m)
    return mujoco.MjModel.from_xml_string(xml)


def bench_mujoco(n_robots, duration_s, dt_s, threads, block_steps=500):
    import mujoco
    from mujoco import rollout
    model = build_model(dt_s)
    datas = [mujoco.MjData(model) for _ in range(threads)]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    d0 = mujoco.MjData(model)
    mujoco.mj_forward(model, d0)
    s0 = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, d0, s0, spec)
    state = np.tile(s0, (n_robots, 1))
    T = np.linspace(0.1, 0.3, n_robots).reshape(n_robots, 1, 1)
    nsteps = int(round(duration_s / dt_s))
    block = min(block_steps, nsteps)
    out = np.empty((n_robots, block, s0.size))
    rollout.rollout(model, datas, state, T, nstep=10, persistent_pool=True)  # warm the pool
    t0 = time.perf_counter()
    done = 0
    while done < nsteps:
        k = min(block, nsteps - done)
        buf = out if k == block else np.empty((n_robots, k, s0.size))
        rollout.rollout(model, datas, state, T, nstep=k, state=buf, persistent_pool=True)
        state = buf[:, -1, :].copy()
        done += k
    wall = time.perf_counter() - t0
    rollout.shutdown_persistent_pool()
    # index of x in the full-physics state: [time, qpos...]
    x = state[:, 1]
    return {"robots": n_robots, "steps_per_robot": nsteps, "robot_steps": n_robots * nsteps,
            "wall_s": wall, "robot_steps_per_s": n_robots * nsteps / wall, "threads": threads,
            "block_steps": block, "x_final_m_median": float(np.median(x)),
            "finite": int(np.all(np.isfinite(state), axis=1).sum())}


def model_check(T_Nm=0.16, t_s=1.0, dt_s=2e-4):
    """Same model? Constant torque from rest in both engines: (ours, mujoco) of
    (|x| m, body angle rad, flywheel angle relative to the body rad)."""
    import mujoco
    from sim_plant.physics import Plant
    pl = Plant(dt_s=dt_s)
    pl.advance(t_s, T_Nm)
    m = build_model(dt_s)
    d = mujoco.MjData(m)
    d.ctrl[0] = T_Nm
    for _ in range(int(round(t_s / dt_s))):
        mujoco.mj_step(m, d)
    # mujoco's hinge about +y turns the other way round in x: compare |x|
    return ((abs(pl.x), pl.phi, pl.rel_angle_rad), (abs(float(d.qpos[0])), float(d.qpos[2]), float(d.qpos[3])))


def bench_sweep(n_robots, duration_s, dt_s):
    from analysis.sweep import SweepOptions, box_controls, run_sweep
    g = int(round(np.sqrt(n_robots)))
    c = box_controls(g)
    T, dz = c["T_Nm"][:n_robots], c["dzeta_lim_Nms"][:n_robots]
    t0 = time.perf_counter()
    r = run_sweep(T, dz, SweepOptions(duration_s=duration_s, dt_s=dt_s), progress=False)
    wall = time.perf_counter() - t0
    steps = T.size * int(round(duration_s / dt_s))
    return {"robots": int(T.size), "robot_steps": steps, "wall_s": wall, "robot_steps_per_s": steps / wall,
            "backend": r["info"]["backend"], "finite": int(r["finite"].sum())}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=900)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--dt", type=float, default=2e-4)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "bench_mujoco.json"))
    a = ap.parse_args(argv)
    import mujoco
    ours, mj_chk = model_check()
    print("model check, 0.16 Nm for 1 s from rest: |x| m, phi rad, flywheel rel. angle rad")
    print("  ours   %.5f %.5f %.3f\n  mujoco %.5f %.5f %.3f" % (ours + mj_chk))
    sw = bench_sweep(a.robots, a.duration, a.dt)
    mj = bench_mujoco(a.robots, a.duration, a.dt, a.threads)
    ratio = sw["robot_steps_per_s"] / mj["robot_steps_per_s"]
    rows = [("robbit sweep (%s)" % sw["backend"], sw), ("mujoco %s rollout, nthread=%d" % (mujoco.__version__, a.threads), mj)]
    print("%-52s %12s %10s %16s %12s" % ("engine", "robot-steps", "wall [s]", "robot-steps/s", "ns/step"))
    for name, r in rows:
        print("%-52s %12d %10.2f %16.3g %12.0f" % (name, r["robot_steps"], r["wall_s"], r["robot_steps_per_s"],
                                                  1e9 / r["robot_steps_per_s"]))
    print("speed ratio sweep / mujoco: %.2f (same run, load average %.2f)" % (ratio, os.getloadavg()[0]))
    res = {"sweep": sw, "mujoco": mj, "ratio_sweep_over_mujoco": ratio, "mujoco_version": mujoco.__version__,
           "duration_s": a.duration, "dt_s": a.dt, "model_check": {"ours": ours, "mujoco": mj_chk},
           "loadavg_1min": os.getloadavg()[0],
           "note": "mujoco rollout is open loop (constant torque, no brake); same robot-step count"}
    with open(a.json, "w") as f:
        json.dump(res, f, indent=1, sort_keys=True)
    print("wrote %s" % a.json)


if __name__ == "__main__":
    main()
