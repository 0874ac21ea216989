"""Issue 3, Must show 3: gravity and the compliant joints 2 and 2'."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from testbed import equilibrium as eqmod
from testbed.equilibrium import EquilibriumSolver, solve_equilibrium
from testbed.model import FREE_JOINTS, Physics
from testbed.model_build import build_true_robot
from testbed.parameters import TestbedError, error_preset
from testbed.workspace import sample_configurations

N = 200


@pytest.fixture(scope="module")
def setup(robot):
    q = sample_configurations(robot, N, np.random.default_rng(21))
    errors = error_preset(robot, "realistic", 21)
    true = build_true_robot(robot, errors)
    return q, errors, true, solve_equilibrium(true, q)


def test_deflection_is_gravity_torque_over_stiffness(setup):
    """At the equilibrium, MuJoCo's gravity force projected on the loop's two free motions
    (null space of the closure Jacobian from mj_jacSite) over the stiffness is the deflection."""
    _, _, true, eq = setup
    m = true.model
    d = mujoco.MjData(m)
    dofs = [int(m.jnt_dofadr[m.joint(n).id]) for n in FREE_JOINTS]
    k = np.array([m.jnt_stiffness[m.joint(n).id] for n in ("joint_2", "joint_2p")])
    jp_pin = np.zeros((3, m.nv))
    jp_4p = np.zeros((3, m.nv))
    predicted = np.empty((N, 2))
    for i in range(N):
        d.qpos[:] = eq.qpos[i]
        mujoco.mj_forward(m, d)
        mujoco.mj_jacSite(m, d, jp_pin, None, m.site("pin_site").id)
        mujoco.mj_jacSite(m, d, jp_4p, None, m.site("frame_4p_site").id)
        Jc = (jp_4p - jp_pin)[:, dofs]  # 3 x 5
        Ja, Jp = Jc[:, :2], Jc[:, 2:]
        Nsp = np.vstack([np.eye(2), -np.linalg.solve(Jp, Ja)])  # free motions of q2, q2'
        tau = -Nsp.T @ d.qfrc_bias[dofs]  # generalized gravity force on them
        predicted[i] = tau / k
    rel = np.abs(eq.deflection - predicted) / np.abs(eq.deflection).max(axis=0)
    assert rel.max() < 1e-3
    # Not trivially zero: deflections of the order of 1e-4 to 1e-3 rad.
    assert np.abs(eq.deflection).max() > 1e-4


def test_doubling_stiffness_halves_deflection(robot, setup):
    q, errors, _, eq = setup
    stiff = build_true_robot(robot, errors, Physics(stiffness_2=3.0e6, stiffness_2p=3.0e6))
    eq2 = solve_equilibrium(stiff, q)
    big = np.abs(eq.deflection) > 1e-5
    ratio = eq2.deflection[big] / eq.deflection[big]
    np.testing.assert_allclose(ratio, 0.5, atol=0.01)


def test_tool_deflection_distribution(robot, setup):
    q, errors, _, eq = setup
    rigid = solve_equilibrium(build_true_robot(robot, errors, Physics(gravity=False)), q)
    d_mm = 1e3 * np.linalg.norm(eq.probe_T[:, :3, 3] - rigid.probe_T[:, :3, 3], axis=1)
    # The stiffness is tuned to about 1 mm at the median (README: 1.13 mm, 95th percentile
    # 1.90 mm); over four seeds of 200 configurations the median was 0.99-1.13 mm and the
    # 95th percentile 1.90-2.11 mm.
    assert 0.9 <= np.median(d_mm) <= 1.35
    assert np.percentile(d_mm, 95) <= 2.3
    assert eq.closure_violation.max() < 1e-12
    assert eq.force_residual.max() < 1e-6


def test_payload_increases_deflection(robot, setup):
    q, errors, _, eq = setup
    heavy = solve_equilibrium(build_true_robot(robot, errors, Physics(payload_kg=60.0)), q)
    assert np.median(np.abs(heavy.deflection[:, 1])) > 1.2 * np.median(np.abs(eq.deflection[:, 1]))
    # Statics: the gravity torque is linear in the payload's mass, so the deflections are
    # affine in it; what bends that line is the deflection moving the lever arms (1e-4 rad,
    # so 1e-4 of the change). Catches a payload placed off the probe frame or counted twice.
    mid = solve_equilibrium(build_true_robot(robot, errors, Physics(payload_kg=32.5)), q)
    change = np.abs(heavy.deflection - eq.deflection).max()
    np.testing.assert_allclose(
        mid.deflection, 0.5 * (eq.deflection + heavy.deflection), rtol=0, atol=1e-3 * change
    )


def test_non_convergence_raises(setup, monkeypatch):
    q, _, true, _ = setup
    monkeypatch.setattr(eqmod, "MAX_ITER", 1)
    with pytest.raises(TestbedError, match=r"equilibrium did not converge at pose \d+"):
        EquilibriumSolver(true).solve(q[:5])


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({1: np.radians(-20.0)}, r"pose 0: q2 = -20.0000 deg is outside its limits"),
        ({1: np.radians(-60.0), 2: np.radians(-200.0)}, r"q2 - q2p = 140.0000 deg is outside"),
        ({1: np.radians(-60.0), 2: np.radians(-236.0)}, r"within the singularity margin"),
    ],
)
def test_bad_configurations_are_refused(robot, setup, change, message):
    _, _, true, _ = setup
    q = np.array(robot.home)[None].copy()
    for j, v in change.items():
        q[0, j] = v
    with pytest.raises(TestbedError, match=message):
        solve_equilibrium(true, q)
