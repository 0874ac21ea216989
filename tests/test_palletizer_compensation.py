"""Issue 28: compensation through both loops of a palletizer (ABB IRB 460).

`calib.use.compensation.compensate` solves the joints with the double-loop model's forward
kinematics and Jacobian (`calib.robot.double_loop`). The oracles are outside calib: the MuJoCo
twin's probe with every loop closed by MuJoCo's own kinematics (`closed_poses`), and an
independent solve (scipy's least_squares) on the twin and on the model's forward map."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from calib.fit.identify import identify
from calib.fit.models import make_model
from calib.robot.description import load_robot
from calib.robot.sampling import gamma_of, random_configurations, within_limits
from calib.robot.transforms import rotvec_from_matrix
from calib.use.compensation import compensate
from calib.use.joint_solve import wrap_angle
from testbed.double_loop_model import build_double_loop_twin, closed_poses, static_poses
from testbed.experiments.palletizer import true_errors
from testbed.model import default_tool_T

NAME = "abb_irb460"
N_TARGETS = 12


def _residual(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """[rotation vector (rad x 1 m); position (m)] of A against B, one pose each."""
    w = rotvec_from_matrix((A[:3, :3] @ B[:3, :3].T)[None])[0]
    return np.concatenate([w, A[:3, 3] - B[:3, 3]])


def _fit(robot, model, q, T):
    return identify(make_model(model, robot), q, T[:, :3, 3], T[:, :3, :3], base_T=np.eye(4),
                    tool_T=default_tool_T(), robust=False)  # fmt: skip


def _identifiable_errors(robot, rng):
    """Seeded errors (1 to 3 mm or mrad) on every parameter of the double-loop model that the
    twin carries exactly (the loops' links in their plane only: a hinged loop has no tilt)."""
    model = make_model("parallelogram", robot)
    loop = {n for lp in model.structure.loops for n in (lp.upper_arm, lp.crank, lp.coupler,
                                                        lp.lever)}  # fmt: skip
    out = {}
    for name in model.parameters:
        kind, _, link = name.rpartition("_")
        if not (link in loop and kind not in ("theta", "a")):
            out[name] = float(rng.choice([-1, 1]) * rng.uniform(1e-3, 3e-3))
    return out


@pytest.fixture(scope="module")
def rigid():
    """A noise-free double-loop calibration of the gravity-free twin (seeded in-plane errors),
    new targets from the twin at known configurations, and their compensation."""
    robot = load_robot(NAME)
    rng = np.random.default_rng(28)
    twin = build_double_loop_twin(robot, _identifiable_errors(robot, rng))
    q_cal = random_configurations(robot, 60, rng)
    cal = _fit(robot, "parallelogram", q_cal, closed_poses(twin, q_cal)[0])
    q_true = random_configurations(robot, N_TARGETS, rng)
    targets = closed_poses(twin, q_true)[0]
    comp = compensate(cal, targets, q_true + 0.05)  # a nominal program near the solution
    return robot, twin, cal, q_true, targets, comp


def test_compensation_solves_every_target_of_the_twin(rigid):
    robot, twin, _cal, q_true, targets, comp = rigid
    assert comp.ok.all(), [r for r in comp.reasons if r]
    assert within_limits(robot, comp.q).all()
    # the twin (MuJoCo closing all three loops) at the solved joints is at the targets
    reached = closed_poses(twin, comp.q)[0]
    dp = np.linalg.norm(reached[:, :3, 3] - targets[:, :3, 3], axis=1)
    assert dp.max() < 1e-8, dp.max()
    # the targets came from known joints in the limits: the solve finds those (axis 4, whose
    # range is more than a turn, up to a whole turn)
    assert np.abs(wrap_angle(comp.q - q_true)).max() < 1e-7


def test_an_independent_solve_on_the_twin_agrees(rigid):
    """scipy's least_squares on the MuJoCo twin's probe from the nominal solution (the
    uncalibrated controller's joints) lands on compensate's joints."""
    _robot, twin, _cal, _q_true, targets, comp = rigid
    for i in range(3):
        sol = least_squares(
            lambda q, i=i: _residual(closed_poses(twin, q[None])[0][0], targets[i]),
            comp.q_nominal[i], xtol=1e-14, ftol=1e-14, gtol=1e-14, diff_step=1e-7,
        )  # fmt: skip
        assert np.abs(sol.x - comp.q[i]).max() < 1e-7, (i, sol.x - comp.q[i])


@pytest.fixture(scope="module")
def gravity():
    """The gravity form calibrated on the twin's statics; targets where the twin goes at new
    configurations; compensate against them."""
    robot = load_robot(NAME)
    rng = np.random.default_rng(29)
    twin = build_double_loop_twin(robot, true_errors(robot, rng), gravity=True)
    q_cal = random_configurations(robot, 60, rng)
    cal = _fit(robot, "parallelogram+gravity", q_cal, static_poses(twin, q_cal)[0])
    q_true = random_configurations(robot, N_TARGETS, rng)
    targets = static_poses(twin, q_true)[0]
    comp = compensate(cal, targets, q_true + 0.02)
    return robot, twin, cal, q_true, targets, comp


def test_compensation_through_the_deflections_matches_scipy_on_the_model(gravity):
    """The joints solved with the gravity form (the deflections' derivative in the joint
    Jacobian) are where scipy's least_squares on the model's own forward map lands, within
    the joint and loop-angle limits, and they take the twin to its targets to the model's
    accuracy. Four axes cannot set a 6-DoF target's tilt, which the model's flange differs in
    from the twin's by microradians: compensate puts the position exactly and the orientation
    as near as it can (`orientation_limited`), so scipy's residual weighs the position 1e5
    times."""
    robot, twin, cal, _q_true, targets, comp = gravity
    assert comp.ok.all(), [r for r in comp.reasons if r]
    assert within_limits(robot, comp.q).all()
    assert comp.position_error.max() < 1e-10
    w = np.array([1.0, 1, 1, 1e5, 1e5, 1e5])
    for i in range(2):
        sol = least_squares(
            lambda q, i=i: w * _residual(cal.predict(q[None])[0], targets[i]),
            comp.q_nominal[i], xtol=1e-15, ftol=1e-15, gtol=1e-15,
        )  # fmt: skip
        assert np.abs(sol.x - comp.q[i]).max() < 1e-8, sol.x - comp.q[i]
    reached = static_poses(twin, comp.q)[0]
    dp = np.linalg.norm(reached[:, :3, 3] - targets[:, :3, 3], axis=1)
    assert dp.max() < 1e-4, dp.max()  # the gravity form leaves about 0.03 mm (table4)


def test_a_target_beyond_the_loop_angle_limits_is_refused(rigid):
    """A target the arm reaches only with the drive loop's angle (90 deg + ax2 - ax3 on the
    IRB 460: through the joint map, not a difference of two joints) beyond its limits."""
    robot, _twin, cal, *_ = rigid
    q = np.random.default_rng(3).uniform(robot.lower, robot.upper, (400, len(robot.joints)))
    g = gamma_of(robot, q)
    margin = math.sin(robot.loop.singularity_margin + math.radians(2.0))
    far = (g > robot.gamma_limits[1] + math.radians(3.0)) & (np.abs(np.sin(g)) > margin)
    q = q[far][:1]
    assert q.shape[0] == 1
    comp = compensate(cal, cal.predict(q), q)
    assert not comp.ok[0] and "loop-angle limits" in comp.reasons[0], comp.reasons


def test_h4_compensate_takes_a_palletizer_calibration(rigid, tmp_path):
    """`h4 compensate PARAMS.json TARGETS.csv` on the double loop's calibration: every target
    of the twin written, at the joints that produced it, within the limits."""
    import csv

    from conftest import h4_in_process

    from calib.robot.transforms import quat_from_matrix

    robot, _twin, cal, q_true, targets, _ = rigid
    params = tmp_path / "params.json"
    params.write_text(cal.to_json())
    # the nominal program's joints seed the solve (without them: a seeded pool's, seconds)
    rows = [["x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz", *(f"{j}_deg" for j in robot.joints)]]
    rows += [
        [*(1e3 * T[:3, 3]), *quat_from_matrix(T[:3, :3]), *np.degrees(q + 0.05)]
        for T, q in zip(targets[:4], q_true[:4], strict=True)
    ]
    with open(tmp_path / "targets.csv", "w", newline="") as f:
        csv.writer(f).writerows(rows)
    r = h4_in_process("compensate", params, tmp_path / "targets.csv", "--out",
                      tmp_path / "joints.csv", cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    with open(tmp_path / "joints.csv") as f:
        got = list(csv.DictReader(f))
    assert len(got) == 4
    q = np.radians([[float(row[f"{j}_deg"]) for j in robot.joints] for row in got])
    assert within_limits(robot, q).all()
    assert np.abs(wrap_angle(q - q_true[:4])).max() < 1e-7


@pytest.fixture(scope="module")
def heavy(gravity):
    """The gravity fixture's twin carrying a 60 kg tool instead of its 5 kg probe (same errors,
    at the probe frame), the joint stiffnesses from the twin's MuJoCo model, and the gravity
    form's payload-aware calibration (`with_payload`)."""
    from calib.use.payload import Payload, with_payload
    from testbed.double_loop_model import PROBE_KG

    robot, twin, cal, *_ = gravity
    heavy = build_double_loop_twin(robot, twin.errors, gravity=True, tool_T=twin.tool_T,
                                   payload_kg=60.0)  # fmt: skip
    m = twin.model
    k = {j.removeprefix("joint_"): float(m.jnt_stiffness[m.joint(j).id]) for j in twin.springs}
    aware, left = with_payload(cal, Payload(60.0), Payload(PROBE_KG), k)
    return heavy, aware, left


def test_a_payload_change_moves_the_model_as_it_moves_the_twin(gravity, heavy):
    """The payload-aware gravity form's probe moves, from the calibration's, as the twin's
    statics move from 5 to 60 kg (0.65 mm at most): to 3 % of that move at 20 configurations
    (measured 1.7 %: the true loops' 1-3 mm length errors on 0.25-0.3 m links bend the
    payload's forces off the model's cosines by about 1 %, which `left` reports, 0.5 % of
    the deflection change). Catches the payload's force with the wrong sign, its height taken
    along another axis, the calibration payload not taken off, the probe frame's offset left
    out of the payload's centre."""
    robot, twin, cal, *_ = gravity
    heavy_twin, aware, left = heavy
    q = random_configurations(robot, 20, np.random.default_rng(3))
    move = static_poses(heavy_twin, q)[0][:, :3, 3] - static_poses(twin, q)[0][:, :3, 3]
    pred = aware.predict(q)[:, :3, 3] - cal.predict(q)[:, :3, 3]
    size = float(np.linalg.norm(move, axis=1).max())
    assert size > 3e-4
    assert np.linalg.norm(pred - move, axis=1).max() < 0.03 * size
    assert 0 < left < 1e-5  # rad: reported, a small part of the 3.4e-4 rad change


def test_payload_aware_compensation_reaches_the_heavy_twins_targets(gravity, heavy):
    """Targets where the 60 kg twin goes at 4 known joints: the payload-aware calibration's
    joints (positions: four axes do not set the tilt) take it there to 30 um (measured 3.7 um
    here, 14 um over all 12 targets); compensating as if it still carried 5 kg misses by 0.36
    mm here, 0.61 mm over the 12."""
    _robot, _twin, _cal, q_true, *_ = gravity
    heavy_twin, aware, _ = heavy
    targets = static_poses(heavy_twin, q_true[:4])[0]
    comp = compensate(aware, targets, q_true[:4] + 0.02, position_only=True)
    assert comp.ok.all(), [r for r in comp.reasons if r]
    reached = static_poses(heavy_twin, comp.q)[0]
    assert np.linalg.norm(reached[:, :3, 3] - targets[:, :3, 3], axis=1).max() < 3e-5


def test_a_rigid_palletizer_model_has_no_payload_to_change(rigid):
    """The double loop without deflection terms: a one-line refusal naming the models that
    take a payload; Models 4 and 5 deflect the drive loop's two joints."""
    from calib.errors import CalibError
    from calib.use.payload import payload_joints

    robot, _twin, cal, *_ = rigid
    with pytest.raises(CalibError, match=r"no gravity-aware joint deflections.*\(4\)"):
        payload_joints(cal.model)
    for name in ("parallelogram+compliance", "parallelogram+gravity"):
        assert payload_joints(make_model(name, robot)) == (robot.loop.upper_arm, robot.loop.crank)


def _turn_about_the_vertical(P: np.ndarray) -> np.ndarray:
    """(N,) rad: the heading of the probe's z axis (horizontal on the IRB 460's level flange,
    the default probe frame) in the twin's world (the tracker frame here: base_T is identity)."""
    return np.arctan2(P[:, 1, 2], P[:, 0, 2])


def test_position_only_targets_say_which_turn_they_keep(rigid, tmp_path):
    """Targets without orientation on the 4-axis palletizer: the turn about the vertical is
    free; `h4 compensate` says in one line that it keeps the nominal solution's (and how to
    ask for another: qw,qx,qy,qz), and with --position-only that it is left free. Oracle: the
    twin (MuJoCo closing the loops) at the written joints against the nominal twin (no errors)
    at the written nominal joints: the heading agrees within 0.05 deg (measured 0.008), the
    orientation within the angle the line states (1e-3 deg; the rest is the tilt 4 axes
    cannot hold); with --position-only the heading moves by degrees (measured 4-11) and the
    line says so. Catches the solve no longer keeping the nominal orientation, and a line
    that claims it kept what it let go."""
    import csv
    import re

    from conftest import h4_in_process

    robot, twin, cal, q_true, targets, _ = rigid
    params = tmp_path / "params.json"
    params.write_text(cal.to_json())
    assert np.abs(cal.base_T - np.eye(4)).max() < 1e-12  # the twin's world is the tracker's
    rows = [["x_mm", "y_mm", "z_mm", *(f"{j}_deg" for j in robot.joints)]]
    rows += [[*(1e3 * T[:3, 3]), *np.degrees(q + 0.05)] for T, q in zip(targets[:4], q_true[:4])]
    with open(tmp_path / "targets.csv", "w", newline="") as f:
        csv.writer(f).writerows(rows)
    nominal_twin = build_double_loop_twin(robot)
    heading = {}
    for flags in ((), ("--position-only",)):
        out = tmp_path / f"joints{len(flags)}.csv"
        r = h4_in_process("compensate", params, tmp_path / "targets.csv", "--out", out, *flags,
                          cwd=tmp_path)  # fmt: skip
        assert r.returncode == 0, r.stderr
        [line] = [ln for ln in r.stdout.splitlines() if "the turn 4 axes set" in ln]
        with open(out) as f:
            got = list(csv.DictReader(f))
        q = np.radians([[float(g[f"{j}_deg"]) for j in robot.joints] for g in got])
        qn = np.radians([[float(g[f"{j}_nominal_deg"]) for j in robot.joints] for g in got])
        A, B = closed_poses(twin, q)[0], closed_poses(nominal_twin, qn)[0]
        assert np.abs(A[:, :3, 3] - targets[:4, :3, 3]).max() < 1e-8  # the positions reached
        heading[flags] = np.degrees(np.abs(wrap_angle(_turn_about_the_vertical(A) -
                                                      _turn_about_the_vertical(B))))  # fmt: skip
        angle = np.degrees(np.linalg.norm(rotvec_from_matrix(np.swapaxes(B[:, :3, :3], 1, 2)
                                                             @ A[:, :3, :3]), axis=1))  # fmt: skip
        stated = float(re.search(r"(?:within|up to) ([\d.]+) deg", line).group(1))
        assert stated == pytest.approx(angle.max(), abs=1e-3 + 5e-3 * angle.max())  # 3 digits
        if flags:
            assert line.startswith("4 targets solved for their position only (--position-only)")
            assert "left free" in line and "without --position-only a row without qw" in line
        else:
            assert line.startswith("4 targets without orientation: the turn 4 axes set beyond")
            assert "kept as the nominal solution's" in line and "qw,qx,qy,qz" in line
    assert heading[()].max() < 0.05, heading
    assert heading[("--position-only",)].max() > 1.0, heading
