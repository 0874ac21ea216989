"""Static equilibrium of the true robot: batched rigid-KKT Newton against time-stepping to rest.

One run, printing JSON: poses/s and the loop-closure violation and probe error for
  - `kkt_batched`: testbed.equilibrium (one mujoco.batch forward per Newton iteration),
  - `kkt_per_pose`: the same solver called for one pose at a time from Python,
  - `time_stepping`: mj_step from the planar-closure start until the velocities die out, with
    MuJoCo's soft connect at three settings (the best by closure is reported),
and the speed ratio. Usage: python benchmarks/bench_equilibrium.py [--poses N] [--seed S]
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import time

import mujoco
import numpy as np

from calib.robot.description import load_robot
from testbed.equilibrium import EquilibriumSolver
from testbed.model import layout, planar_passive
from testbed.model_build import build_true_robot
from testbed.parameters import error_preset
from testbed.workspace import sample_configurations


def time_stepping(true, q, solref, solimp, max_steps=20000, vtol=1e-8):
    """Step each pose to rest; returns seconds per pose, closure violations, probe poses."""
    m = copy.deepcopy(true.model)
    m.eq_solref[0] = solref
    m.eq_solimp[0] = solimp
    m.dof_damping[:] = 10.0 * m.dof_damping  # closer to critical: faster to rest
    # The statics has no contacts; some sampled poses touch themselves (the sampler does not
    # check self-collision), so stepping must not have them either to solve the same problem.
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    # Hold joints 1, 4, 5, 6 as rigidly as stepping allows: heavy armature (no effect on the
    # statics) lets the position servos be 1000 times stiffer than the MJCF's and stay stable.
    for a in range(m.nu):
        dof = m.jnt_dofadr[m.actuator_trnid[a, 0]]
        m.dof_armature[dof] = 1.0e4
        kp = 1.0e9
        m.actuator_gainprm[a, 0] = kp
        m.actuator_biasprm[a, 1] = -kp
        m.actuator_biasprm[a, 2] = -2.0 * np.sqrt(kp * m.dof_armature[dof])
    d = mujoco.MjData(m)
    th_cp, th_l = planar_passive(true.robot, true.errors, q)
    lay = layout(true.robot)  # the MuJoCo names, from the description
    names = lay.actuated
    adr = {n: true.qposadr(n) for n in names + lay.passive}
    coupler, lever = lay.passive
    upper, crank = lay.springs
    viol, probe, steps = [], [], []
    t0 = time.perf_counter()
    for i in range(q.shape[0]):
        mujoco.mj_resetData(m, d)
        for j, n in enumerate(names):
            d.qpos[adr[n]] = q[i, j]
        d.qpos[adr[coupler]], d.qpos[adr[lever]] = th_cp[i], th_l[i]
        m.qpos_spring[adr[upper]] = q[i, names.index(upper)]
        m.qpos_spring[adr[crank]] = q[i, names.index(crank)]
        d.ctrl[:] = [q[i, names.index(n)] for n in lay.held]
        k = 0
        while k < max_steps:
            mujoco.mj_step(m, d, 20)
            k += 20
            if np.abs(d.qvel).max() < vtol:
                break
        mujoco.mj_forward(m, d)
        steps.append(k)
        viol.append(np.linalg.norm(d.site("pin_site").xpos - d.site("frame_4p_site").xpos))
        probe.append(d.site("probe_site").xpos.copy())
    dt = (time.perf_counter() - t0) / q.shape[0]
    return dt, np.array(viol), np.array(probe), int(np.median(steps))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--poses", type=int, default=20000)
    ap.add_argument("--step-poses", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    robot = load_robot()
    rng = np.random.default_rng(args.seed)
    true = build_true_robot(robot, error_preset(robot, "realistic", args.seed))
    q = sample_configurations(robot, args.poses, rng)

    solver = EquilibriumSolver(true)
    solver.solve(q[:100])  # warm up
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        eq = solver.solve(q)
        best = min(best, time.perf_counter() - t0)
    kkt = {
        "poses": args.poses,
        "poses_per_s": args.poses / best,
        "closure_violation_max_m": float(eq.closure_violation.max()),
        "force_residual_max_Nm": float(eq.force_residual.max()),
        "iterations": eq.iterations,
    }
    single = EquilibriumSolver(true, nthread=1)
    n1 = 200
    t0 = time.perf_counter()
    for i in range(n1):
        single.solve(q[i : i + 1])
    per_pose = {"poses": n1, "poses_per_s": n1 / (time.perf_counter() - t0)}

    qs = q[: args.step_poses]
    ref = eq.probe_T[: args.step_poses, :3, 3]
    candidates = [
        ([0.004, 1.0], [0.99, 0.999, 0.001, 0.5, 2.0]),  # the MJCF's own setting
        ([0.002, 1.0], [0.9999, 0.9999, 0.001, 0.5, 2.0]),
        ([0.001, 1.0], [0.9999, 0.9999, 0.001, 0.5, 2.0]),
    ]
    runs = []
    for solref, solimp in candidates:
        dt, viol, probe, steps = time_stepping(true, qs, solref, solimp)
        err = np.linalg.norm(probe - ref, axis=1)
        ok = bool(np.all(np.isfinite(err)))
        runs.append({
            "solref": solref, "solimp": solimp, "poses": len(qs), "poses_per_s": 1.0 / dt,
            "median_steps": steps,
            "closure_violation_max_m": float(viol.max()) if ok else None,
            "probe_error_vs_kkt_max_m": float(err.max()) if ok else None,
            "probe_error_vs_kkt_median_m": float(np.median(err)) if ok else None,
        })  # fmt: skip
    finite = [r for r in runs if r["closure_violation_max_m"] is not None]
    best_ts = min(finite, key=lambda r: r["closure_violation_max_m"])
    print(json.dumps({
        "machine": {"cpus": os.cpu_count(), "mujoco": mujoco.__version__},
        "kkt_batched": kkt,
        "kkt_per_pose": per_pose,
        "time_stepping_best": best_ts,
        "time_stepping_all": runs,
        "speedup_batched_vs_time_stepping": kkt["poses_per_s"] / best_ts["poses_per_s"],
    }, indent=1))  # fmt: skip


if __name__ == "__main__":
    main()
