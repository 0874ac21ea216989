"""h4 compensate against an outside oracle (issue 23's "must show"): scipy's least_squares.

For targets of the nominal robot inside the limits (home, |q5| < 10 deg on a fifth of them,
half taught on the nominal model at their joints, half a validation file's poses: 0.5 mm and
0.03 deg off, so that the nominal solve has to move), and calibrations of the H4's Models 1,
2, 4, 5 and of a plain arm's (ABB IRB 120) serial models (1, 3, 6): every target that scipy's
Levenberg-Marquardt, started from the given joints on the calibrated model, reaches exactly
(position 1e-9 m, orientation 1e-9 rad, inside the joint and loop limits) is solved by
`compensate` with the position within 1e-6 mm (checked here at the returned joints); and no
target is called out of reach unless this test's own multi-start scipy solve (the given
joints, the wrist flipped, eight configurations inside the limits) fails too.

The oracle's residual is written here (rotation as |R - R_target|_F / 2, position), its
Jacobian by central differences of the calibrated model's forward kinematics in one batched
call per iteration; nothing of calib's solver is used. scipy runs on every target compensate
does not solve and on a sample of those it does (`_check`). Quick: Model 2 on 150 targets;
slow: every model on 500.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from calib.robot.description import load_robot
from calib.use.compensation import compensate
from tests.conftest import kinematic_truth
from tests.conftest import random_q as _random_q

H = 1e-7  # [rad] central differences of the oracle's Jacobian
SANITY = 40  # solved targets the oracle is also run on


def _targets(robot, cal, n, seed):
    """n configurations inside the limits (home first, |q5| < 10 deg on the first n/5), the
    nominal model's poses there, every second one moved 0.5 mm / 0.03 deg (rms)."""
    from testbed.workspace import sample_configurations

    rng = np.random.default_rng(seed)
    q = sample_configurations(robot, n, rng, limit_margin_deg=3.0, gamma_margin_deg=3.0,
                              wrist_margin_deg=0.0, min_height=-10.0)  # fmt: skip
    i5 = robot.joint_index("q5")
    q[: n // 5, i5] = rng.uniform(-math.radians(10), math.radians(10), n // 5)
    q[0] = robot.home
    zero = np.zeros(len(cal.x))
    T = cal.model.evaluate(q, zero, base_T=cal.base_T, tool_T=cal.tool_T).poses.copy()
    odd = np.arange(1, n, 2)
    T[odd, :3, 3] += rng.normal(scale=0.5e-3 / math.sqrt(3), size=(odd.size, 3))
    w = rng.normal(scale=math.radians(0.03) / math.sqrt(3), size=(odd.size, 3))
    T[odd, :3, :3] = _rotvec(w) @ T[odd, :3, :3]
    return q, T


def _rotvec(w):
    """Rodrigues, written out: rotation matrices (N, 3, 3) of rotation vectors (N, 3)."""
    th = np.linalg.norm(w, axis=1)[:, None, None]
    K = np.zeros((len(w), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    K = K - np.swapaxes(K, 1, 2)
    thn = np.where(th > 0, th, 1.0)
    return np.eye(3) + np.sin(th) / thn * K + (1 - np.cos(th)) / thn**2 * K @ K


def _in_limits(robot, q):
    """q moved by whole turns into the joint limits where it can be, and whether it (and the
    loop angle, for a robot with a loop) is inside them."""
    lo, hi = np.asarray(robot.lower), np.asarray(robot.upper)
    q = np.where(q > hi, q - 2 * np.pi * np.ceil((q - hi) / (2 * np.pi)), q)
    q = np.where(q < lo, q + 2 * np.pi * np.ceil((lo - q) / (2 * np.pi)), q)
    ok = bool(np.all((q >= lo - 1e-9) & (q <= hi + 1e-9)))
    if robot.parallelogram is not None:
        p = robot.parallelogram
        g = (
            q[robot.joint_index(robot.link(p.upper_arm).variable)]
            - q[robot.joint_index(robot.link(p.crank).variable)]
        )
        ok &= bool(robot.gamma_limits[0] - 1e-9 <= g <= robot.gamma_limits[1] + 1e-9)
    return q, ok


def _scipy_exact(cal, T, q0):
    """least_squares (LM) from q0 on the calibrated model: (joints, exact inside the limits)."""
    nj = q0.size
    E = np.vstack([np.zeros(nj), H * np.eye(nj), -H * np.eye(nj)])

    def res_of(P):
        return np.concatenate([(P[:, :3, :3] - T[:3, :3]).reshape(len(P), 9) / 2.0,
                               P[:, :3, 3] - T[:3, 3]], axis=1)  # fmt: skip

    def fun(q):
        return res_of(cal.predict(q[None]))[0]

    def jac(q):
        r = res_of(cal.predict(q + E))
        return ((r[1 : nj + 1] - r[nj + 1 :]) / (2 * H)).T

    sol = least_squares(fun, q0, jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    P = cal.predict(sol.x[None])[0]
    exact = np.linalg.norm(P[:3, 3] - T[:3, 3]) < 1e-9 and _angle(P[:3, :3], T[:3, :3]) < 1e-9
    q, inside = _in_limits(cal.model.robot, sol.x)
    return q, bool(exact and inside)


def _angle(Ra, Rb):
    chord = np.linalg.norm(Ra - Rb) / (2.0 * math.sqrt(2.0))
    return 2.0 * math.asin(min(1.0, chord))


def _multi_start_reaches(cal, T, q0, seed):
    """Whether any of: q0, q0 with the wrist flipped (q4 + 180, -q5, q6 + 180), eight
    configurations inside the limits, reaches T exactly inside the limits."""
    robot = cal.model.robot
    i4, i5, i6 = (robot.joint_index(j) for j in ("q4", "q5", "q6"))
    flip = q0.copy()
    flip[[i4, i5, i6]] = [q0[i4] + np.pi, -q0[i5], q0[i6] + np.pi]
    starts = [q0, flip, *_random_q(robot, 8, seed)]
    return any(_scipy_exact(cal, T, s)[1] for s in starts)


def _check(robot_name, model, n, seed):
    """The two assertions. scipy runs where they need it: on every target compensate did not
    solve (the implication "scipy exact => compensated" can only fail there), and on a
    seeded sample of SANITY solved ones, where it must be exact nine times in ten (the
    oracle works on this model, so its silence elsewhere means something)."""
    robot = load_robot(robot_name) if robot_name else load_robot()
    cal = kinematic_truth(robot, model, seed)
    q, T = _targets(robot, cal, n, seed)
    res = compensate(cal, T, q)
    reached = cal.predict(res.q)
    pos = np.linalg.norm(reached[:, :3, 3] - T[:, :3, 3], axis=1)
    solved = res.ok & (pos < 1e-9)
    assert solved.sum() > 0.9 * n, (model, solved.sum())
    sample = np.random.default_rng(seed).choice(np.flatnonzero(solved), SANITY, replace=False)
    sane = sum(_scipy_exact(cal, T[i], q[i])[1] for i in sample)
    assert sane >= 0.9 * SANITY, (model, sane)
    miss = [int(i) for i in np.flatnonzero(~solved) if _scipy_exact(cal, T[i], q[i])[1]]
    assert not miss, [(i, res.reasons[i], pos[i]) for i in miss[:5]]
    for i in np.flatnonzero(~res.ok):
        if "out of reach" in res.reasons[i]:
            assert not _multi_start_reaches(cal, T[i], q[i], seed + i), res.reasons[i]
    return solved, res


def test_every_target_scipy_reaches_is_compensated_model_2(robot):
    """Quick: Model 2 on 150 targets (home, 30 with |q5| < 10 deg). Catches a compensation
    that skips a target whose nominal solve stalls (issue 23: "nominal solution: out of
    reach" at q5 = 2.3 deg, which scipy reaches from the given joints)."""
    _check(None, "parallelogram", 150, 1)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("robot_name", "model"),
    [
        (None, "serial"),
        (None, "parallelogram"),
        (None, "parallelogram+compliance"),
        (None, "parallelogram+gravity"),
        ("abb_irb120", "serial"),
        ("abb_irb120", "serial+compliance"),
        ("abb_irb120", "serial+gravity"),
    ],
)
def test_every_target_scipy_reaches_is_compensated(robot_name, model):
    """Every model on 500 targets (home, 100 with |q5| < 10 deg)."""
    _check(robot_name, model, 500, 2)
