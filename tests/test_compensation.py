"""Compensation (inverse kinematics with the calibrated model), `h4 compensate`, and the
calibrated robot description `h4 calibrate` writes."""

from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest

from calib.data.dataset import write_dataset
from calib.fit.calibration import load_calibration
from calib.fit.models import make_model
from calib.robot.description import load_robot
from calib.use.compensation import compensate
from calib.use.export import calibrated_robot_toml, calibration_from_toml, load_calibrated_robot
from tests.conftest import h4_in_process, noisy_campaign, random_q
from tests.conftest import kinematic_truth as _truth


def h4(*args: str) -> subprocess.CompletedProcess[str]:
    return h4_in_process(*args)  # the command, not the process: no start-up


def _workspace_q(robot, n, seed):
    """Configurations a robot program would use: 5 deg inside the joint limits, the loop and
    the wrist away from their singular configurations (testbed.workspace), and a joint
    Jacobian condition number below 100 (near a singular configuration, millimetres of model
    change can put a pose out of reach, which compensate() then reports)."""
    from calib.use.joint_solve import _condition, joint_jacobian
    from testbed.workspace import sample_configurations

    q = sample_configurations(robot, 3 * n, np.random.default_rng(seed), limit_margin_deg=5.0)
    model = make_model("parallelogram", robot)
    _, J = joint_jacobian(model, q, np.zeros(len(model.parameters)), np.eye(4), np.eye(4))
    return q[_condition(J, np.ones(len(q), bool)) < 100][:n]


@pytest.mark.parametrize("name", ["parallelogram+compliance", "serial+compliance"])
def test_true_parameters_reach_the_targets_to_1e_6_mm(robot, name):
    cal = _truth(robot, name)
    q = _workspace_q(robot, 100, 3)
    # targets taught with the nominal model: the nominal program is q itself
    nominal = cal.model.evaluate(q, np.zeros(len(cal.x)), base_T=cal.base_T, tool_T=cal.tool_T)
    targets = nominal.poses
    res = compensate(cal, targets, q)
    assert res.ok.all(), res.skipped[:3]
    np.testing.assert_allclose(res.q_nominal, q, atol=1e-9)
    reached = cal.predict(res.q)  # the true robot at the compensated joints
    assert np.abs(reached[:, :3, 3] - targets[:, :3, 3]).max() < 1e-9  # m: 1e-6 mm
    dR = reached[:, :3, :3] @ np.swapaxes(targets[:, :3, :3], 1, 2)
    assert np.abs(dR - np.eye(3)).max() < 1e-10  # rad (ORIENTATION_TOL)
    before = np.linalg.norm(cal.predict(q)[:, :3, 3] - targets[:, :3, 3], axis=1)
    assert before.mean() > 1e-3  # the nominal joints missed by millimetres


@pytest.mark.parametrize("seed", [4, 5])
def test_without_a_nominal_program_every_workspace_target_is_solved(robot, seed):
    """Seeds from home, the wrist flips, then seeded workspace samples: with home alone about
    a third of these targets were left unsolved."""
    cal = _truth(robot)
    q = _workspace_q(robot, 30, seed)
    targets = cal.predict(q)
    res = compensate(cal, targets)
    assert res.ok.all(), res.skipped[:3]
    reached = cal.predict(res.q[res.ok])
    assert np.abs(reached[:, :3, 3] - targets[res.ok, :3, 3]).max() < 1e-9


def test_bad_targets_are_named_and_the_others_solved(robot):
    cal = _truth(robot)
    q = random_q(robot, 6, 5)
    q[:, 4] = math.radians(40)
    margin = robot.parallelogram.singularity_margin
    q[2, 2] = q[2, 1] - (margin + math.radians(0.3))  # at the singularity margin
    q[3, 1] = robot.upper[1] + math.radians(0.5)  # beyond the q2 limit
    targets = cal.model.evaluate(q, np.zeros(len(cal.x)), base_T=cal.base_T, tool_T=cal.tool_T)
    targets = targets.poses
    targets[1, :3, 3] += [10.0, 0.0, 0.0]  # 10 m away: out of reach
    labels = [f"row {i + 2}" for i in range(6)]
    res = compensate(cal, targets, q, labels=labels)
    assert res.ok.tolist() == [True, False, False, True, True, True], res.reasons
    assert res.reasons[1].startswith("row 3: out of reach: ")
    assert "beyond the model's reach sphere" in res.reasons[1]
    assert res.reasons[2].startswith(
        "row 4: at or too near the parallelogram singularity (the loop folds flat) (from the "
        "nominal solution; "
    )
    # beyond the q2 limit near the nominal joints: refused there, naming the joint, and
    # solved on another branch, inside the limits
    from calib.use.joint_solve import solve_joints

    near = solve_joints(cal.model, cal.x, targets[3:4], q[3:4], base_T=cal.base_T,
                        tool_T=cal.tool_T)  # fmt: skip
    assert near.reasons[0].startswith("outside the joint limits: q2 = "), near.reasons
    assert res.start[3] == "a configuration of the pool"
    assert np.all(res.q[3] >= robot.lower) and np.all(res.q[3] <= robot.upper), res.q[3]
    reached = cal.predict(res.q[res.ok])
    assert np.abs(reached[:, :3, 3] - targets[res.ok, :3, 3]).max() < 1e-9


def test_calibrated_description_is_a_new_nominal(robot, tmp_path):
    for name in ("parallelogram", "parallelogram+compliance", "serial+compliance"):
        cal = _truth(robot, name, seed=1)
        text, diff = calibrated_robot_toml(cal, "PARAMS.json")
        assert diff < 1e-12, (name, diff)
        path = tmp_path / f"{name}.toml"
        path.write_text(text)
        new = load_robot(path)  # an ordinary description
        assert new.name == robot.name and new.link("1").d != robot.link("1").d
        back = load_calibrated_robot(path)
        q = random_q(robot, 50, 9)
        np.testing.assert_allclose(back.predict(q), cal.predict(q), rtol=0, atol=1e-12)
        assert calibration_from_toml(text).model.parameters == cal.model.parameters


# --- the command line ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory, robot):
    """PARAMS.json of Model 4 from a dataset of known kinematic truth, with 3 corrupted rows."""
    q, true, noisy = noisy_campaign(robot, "parallelogram+compliance")
    noisy[[5, 40, 77], 0, 3] += [0.01, -0.02, 0.03]
    d = tmp_path_factory.mktemp("comp")
    write_dataset(d / "DATA.csv", q, noisy, {"pose_id": [f"p{i}" for i in range(90)]})
    write_dataset(d / "POS.csv", q, noisy, {"pose_id": [f"p{i}" for i in range(90)]}, False)
    out = h4("calibrate", str(d / "DATA.csv"), "--model", "4", "--out", str(d / "PARAMS.json"))
    assert out.returncode == 0, out.stderr
    return d, out.stdout, q, true


def test_h4_calibrate_writes_description_summary_and_rejections(calibrated):
    d, stdout, q, _ = calibrated
    assert "rejected 3 outlying rows" in stdout
    for line in ("row 7 (pose_id p5)", "row 42 (pose_id p40)", "row 79 (pose_id p77)"):
        assert line in stdout
    params = json.loads((d / "PARAMS.json").read_text())
    assert [r["pose_id"] for r in params["robust"]["rejected"]] == ["p5", "p40", "p77"]
    assert [r["row"] for r in params["robust"]["rejected"]] == [7, 42, 79]
    summary = (d / "PARAMS.summary.md").read_text()
    assert "| `a_2p` | 450.0000 |" in summary and "| 42 | p40 |" in summary
    back = load_calibrated_robot(d / "PARAMS.robot.toml")
    cal = load_calibration(str(d / "PARAMS.json"))
    np.testing.assert_allclose(back.predict(q), cal.predict(q), rtol=0, atol=1e-12)


@pytest.mark.slow
def test_h4_calibrate_no_robust_and_position_only(calibrated):
    d, _, _, _ = calibrated
    out = h4("calibrate", str(d / "DATA.csv"), "--model", "4", "--out", str(d / "P2.json"),
             "--no-robust")  # fmt: skip
    # the three blunders kept inflate the variance factor: a doubtful result, exit status 3
    assert out.returncode == 3 and "rejected" not in out.stdout
    assert "doubtful: variance factor" in out.stderr
    assert json.loads((d / "P2.json").read_text())["robust"] == {"enabled": False}
    out = h4("calibrate", str(d / "POS.csv"), "--model", "4", "--out", str(d / "P3.json"))
    assert out.returncode == 0, out.stderr
    assert "dropped 3 parameters the data cannot identify (90 of 90 rows" in out.stdout
    assert set(json.loads((d / "P3.json").read_text())["dropped"]) == {
        "theta_6", "alpha_6", "theta_7"
    }  # fmt: skip


@pytest.mark.slow
def test_h4_compensate_names_bad_rows_and_writes_the_others(calibrated, robot):
    d, _, q, _ = calibrated
    cal = load_calibration(str(d / "PARAMS.json"))
    targets = cal.predict(q[:8])
    path = d / "TARGETS.csv"
    write_dataset(path, q[:8], targets, {"pose_id": [f"t{i}" for i in range(8)]})
    lines = path.read_text().splitlines()
    cells = lines[3].split(",")
    cells[-5] = "abc"  # z_mm of row 4 (pose_id t2)
    lines[3] = ",".join(cells)
    cells = lines[5].split(",")
    cells[-7] = repr(float(cells[-7]) + 9000.0)  # row 6: 9 m further in x: out of reach
    lines[5] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    out = h4("compensate", str(d / "PARAMS.json"), str(path), "--out", str(d / "JOINTS.csv"))
    assert out.returncode == 0, out.stderr
    assert "compensated 6 of 8 targets" in out.stdout
    assert f"{path}: row 4, column z_mm: not a number: 'abc'" in out.stdout
    assert f"{path}: row 6 (pose_id t4): out of reach: " in out.stdout
    assert out.stderr.count("h4: warning: skipped") == 2
    joints = read_dataset_joints(d / "JOINTS.csv")
    assert joints["target_row"] == ["2", "3", "5", "7", "8", "9"]
    reached = cal.predict(np.radians(joints["q"]))
    keep = [0, 1, 3, 5, 6, 7]
    assert np.abs(reached[:, :3, 3] - targets[keep, :3, 3]).max() < 1e-9
    # strict: nothing written
    out = h4("compensate", str(d / "PARAMS.json"), str(path), "--out", str(d / "J2.csv"),
             "--strict")  # fmt: skip
    assert out.returncode == 2 and not (d / "J2.csv").exists()
    assert out.stderr.startswith("h4: error: ") and out.stderr.count("\n") == 1


def read_dataset_joints(path):
    import csv

    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    cols = ("q1_deg", "q2_deg", "q2p_deg", "q4_deg", "q5_deg", "q6_deg")
    return {
        "target_row": [r["target_row"] for r in rows],
        "q": np.array([[float(r[c]) for c in cols] for r in rows]),
    }


@pytest.mark.slow
def test_h4_compensate_refuses_another_model_or_robot(calibrated):
    d, _, q, _ = calibrated
    path = d / "T1.csv"
    cal = load_calibration(str(d / "PARAMS.json"))
    write_dataset(path, q[:2], cal.predict(q[:2]))
    out = h4("compensate", str(d / "PARAMS.json"), str(path), "--out", str(d / "J.csv"),
             "--model", "2")  # fmt: skip
    assert out.returncode == 2
    assert out.stderr == (
        f"h4: error: {d / 'PARAMS.json'}: a calibration of model 'parallelogram+compliance', "
        "not 'parallelogram' (--model 2)\n"
    )
    data = json.loads((d / "PARAMS.json").read_text())
    data["robot"] = "kuka_kr16"
    (d / "OTHER.json").write_text(json.dumps(data))
    out = h4("compensate", str(d / "OTHER.json"), str(path), "--out", str(d / "J.csv"))
    assert out.returncode == 2 and "calibrated for robot 'kuka_kr16'" in out.stderr
    data = json.loads((d / "PARAMS.json").read_text())
    data["parameters"]["K2_mx_2"] = 0.0  # a Model 5 parameter in a Model 4 file
    (d / "MIXED.json").write_text(json.dumps(data))
    out = h4("compensate", str(d / "MIXED.json"), str(path), "--out", str(d / "J.csv"))
    assert out.returncode == 2 and "unknown parameter 'K2_mx_2'" in out.stderr
    assert str(d / "MIXED.json") in out.stderr and out.stderr.count("\n") == 1
    assert not (d / "J.csv").exists()


def _targets_csv(path, poses, quat_rows=None, ids=None):
    """A joint-free targets file: x_mm,y_mm,z_mm,qw,qx,qy,qz (the quaternion left empty on
    rows not in quat_rows), pose_id if given."""
    from calib.robot.transforms import quat_from_matrix

    n = len(poses)
    rows = set(range(n)) if quat_rows is None else set(quat_rows)
    lines = ["x_mm,y_mm,z_mm,qw,qx,qy,qz" + (",pose_id" if ids else "")]
    for i, T in enumerate(poses):
        p = ",".join(repr(1e3 * float(v)) for v in T[:3, 3])
        quat = ",".join(repr(float(v)) for v in quat_from_matrix(T[:3, :3])) if i in rows else ",,,"
        lines.append(f"{p},{quat}" + (f",{ids[i]}" if ids else ""))
    path.write_text("\n".join(lines) + "\n")


def test_h4_compensate_position_only_calibration(calibrated):
    """A position-only calibration (tool orientation left at nominal) is refused for targets
    with a quaternion, naming the row and --position-only (issue 10: a joint 139 deg off was
    written as compensated); with --position-only the positions are reached."""
    d, _, q, _ = calibrated
    out = h4("calibrate", str(d / "POS.csv"), "--model", "4", "--out", str(d / "PO.json"))
    assert out.returncode == 0, out.stderr
    cal = load_calibration(str(d / "PO.json"))
    path = d / "T_PO.csv"
    write_dataset(path, q[:6], cal.predict(q[:6]))
    out = h4("compensate", str(d / "PO.json"), str(path), "--out", str(d / "J_PO.csv"))
    assert out.returncode == 2 and not (d / "J_PO.csv").exists()
    assert out.stderr.count("\n") == 1
    assert f"{path}: row 2: an orientation target, but the calibration is position-only" in (
        out.stderr
    )
    assert "--position-only" in out.stderr and "theta_6" in out.stderr
    out = h4("compensate", str(d / "PO.json"), str(path), "--out", str(d / "J_PO.csv"),
             "--position-only")  # fmt: skip
    assert out.returncode == 0, out.stderr
    reached = cal.predict(np.radians(read_dataset_joints(d / "J_PO.csv")["q"]))
    assert np.abs(reached[:, :3, 3] - cal.predict(q[:6])[:, :3, 3]).max() < 1e-9


def test_h4_compensate_joint_free_file_with_position_only_rows(calibrated):
    """Rows without a quaternion in a file without joints are solved with the others (issue
    10: one such row refused the whole file): positions reached, quaternion rows exactly."""
    d, _, q, _ = calibrated
    cal = load_calibration(str(d / "PARAMS.json"))
    targets = cal.predict(q[10:16])
    path = d / "T_FREE.csv"
    _targets_csv(path, targets, quat_rows=[0, 2, 3, 5])
    out = h4("compensate", str(d / "PARAMS.json"), str(path), "--out", str(d / "J_FREE.csv"))
    assert out.returncode == 0, out.stderr
    assert "compensated 6 of 6 targets" in out.stdout
    reached = cal.predict(np.radians(read_dataset_joints(d / "J_FREE.csv")["q"]))
    assert np.abs(reached[:, :3, 3] - targets[:, :3, 3]).max() < 1e-9
    dR = reached[[0, 2, 3, 5], :3, :3] @ np.swapaxes(targets[[0, 2, 3, 5], :3, :3], 1, 2)
    assert np.abs(dR - np.eye(3)).max() < 1e-9


def test_h4_compensate_program_reports_jumps_and_gaps(calibrated, robot):
    """--program: the largest joint jump against the nominal program's, and an unreachable
    stretch in the middle named as a gap with both sides written. Without the flag, pose_id
    counting up only earns a note (issue 23: every campaign file was treated as a program).
    Catches a program mode that stops at the gap or reports nothing, and one that switches
    itself on."""
    d, _, _, _ = calibrated
    cal = load_calibration(str(d / "PARAMS.json"))
    qp = np.tile(np.array(robot.home) + np.radians([0, 5, -5, 10, 30, 0]), (40, 1))
    qp[:, 0] = np.radians(np.linspace(-60, 60, 40))
    zero = np.zeros(len(cal.x))
    targets = cal.model.evaluate(qp, zero, base_T=cal.base_T, tool_T=cal.tool_T).poses
    targets[15:18, :3, 3] += [6.0, 0.0, 0.0]
    path = d / "PROG.csv"
    write_dataset(path, qp, targets, {"pose_id": [f"p{i + 1}" for i in range(40)]})
    plain = h4("compensate", str(d / "PARAMS.json"), str(path), "--out", str(d / "J_PLAIN.csv"))
    assert plain.returncode == 0, plain.stderr
    assert "program" not in plain.stdout.replace("ordered program", "").replace("--program", "")
    assert (
        f"note: {path}: pose_id counts up from row to row; if the rows are an ordered program "
        "(each point continuing from the previous one), give --program"
    ) in plain.stdout
    out = h4("compensate", str(d / "PARAMS.json"), str(path), "--out", str(d / "J_PROG.csv"),
             "--program")  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "note:" not in out.stdout
    assert "compensated 37 of 40 targets" in out.stdout
    assert "program of 40 points: largest joint jump between neighbours" in out.stdout
    assert (
        f"program gap: {path}: row 17 (pose_id p16) to row 19 (pose_id p18) (3 points) not "
        "solved, the program goes on either side; first: out of reach: "
    ) in out.stdout
    joints = read_dataset_joints(d / "J_PROG.csv")
    assert joints["target_row"] == [str(r) for r in range(2, 17)] + [str(r) for r in range(20, 42)]


def test_h4_compensate_payload_options(calibrated):
    """--payload-kg needs the calibration payload and the stiffness (one line, nothing
    written); with them Model 4's compensation changes by the payload's deflection."""
    d, _, q, _ = calibrated
    cal = load_calibration(str(d / "PARAMS.json"))
    path = d / "T_PL.csv"
    write_dataset(path, q[:5], cal.predict(q[:5]))
    base = ["compensate", str(d / "PARAMS.json"), str(path), "--out", str(d / "J_PL.csv")]
    for extra, msg in (
        (["--payload-kg", "60"], "--payload-kg needs --calibration-payload-kg"),
        (["--payload-com-mm", "0,0,1"], "--payload-com-mm needs --payload-kg"),
        (["--payload-kg", "60", "--calibration-payload-kg", "5", "--joint-stiffness", "2=x"],
         "--joint-stiffness: '2=x' is not LINK=NM_PER_RAD"),
        (["--payload-kg", "60", "--calibration-payload-kg", "5", "--joint-stiffness",
          "2=1.5e6"], "stiffness of joint link '2p'"),
        (["--payload-kg", "60", "--calibration-payload-kg", "5", "--joint-stiffness",
          "2=1.5e6,2p=1.5e6", "--payload-com-mm", "1,2"], "--payload-com-mm: expected three"),
    ):  # fmt: skip
        out = h4(*base, *extra)
        assert out.returncode == 2 and msg in out.stderr, (extra, out.stderr)
        assert out.stderr.count("\n") == 1 and not (d / "J_PL.csv").exists()
    out = h4(*base, "--payload-kg", "60", "--calibration-payload-kg", "5",
             "--joint-stiffness", "2=1.5e6,2p=1.5e6")  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "payload 60 kg (calibrated with 5 kg): joint deflections recomputed" in out.stdout
    heavy = np.radians(read_dataset_joints(d / "J_PL.csv")["q"])
    light = compensate(cal, cal.predict(q[:5]), q[:5]).q
    moved = np.abs(heavy - light).max()
    assert 1e-5 < moved < 1e-2  # the 55 kg's deflection: about 0.3 mrad at joint 2


def test_h4_compensate_program_across_180_reports_the_true_largest_jump(calibrated, robot):
    """A program whose q4 and q6 cross +-180 deg (written wrapped, as a user's file has them:
    q4 175 -> -175, q6 -175 -> 175): the reported largest jump between neighbours is the
    wrapped one, computed here by hand from the written joints (about 0.7 deg, not 359), and
    so is the nominal program's. Catches an unwrapped largest_jump (issue 25, item 4)."""
    d, _, _, _ = calibrated
    cal = load_calibration(str(d / "PARAMS.json"))
    n = 30
    qp = np.tile(np.array(robot.home) + np.radians([20, 5, -5, 0, 35, 0]), (n, 1))
    qp[:, 3] = np.radians(np.linspace(170.0, 190.0, n))
    qp[:, 5] = np.radians(np.linspace(-170.0, -190.0, n))
    qp = np.radians((np.degrees(qp) + 180.0) % 360.0 - 180.0)  # into (-180, 180]
    assert qp[:, 3].min() < -3.0 and qp[:, 3].max() > 3.0  # it does cross
    zero = np.zeros(len(cal.x))
    targets = cal.model.evaluate(qp, zero, base_T=cal.base_T, tool_T=cal.tool_T).poses
    path = d / "PROG180.csv"
    write_dataset(path, qp, targets, {"pose_id": [f"p{i + 1}" for i in range(n)]})
    out = h4("compensate", str(d / "PARAMS.json"), str(path), "--out", str(d / "J180.csv"),
             "--program")  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert f"compensated {n} of {n} targets" in out.stdout
    joints = read_dataset_joints(d / "J180.csv")["q"]  # degrees
    step = np.diff(joints, axis=0)
    true_jump = np.abs((step + 180.0) % 360.0 - 180.0).max()
    nominal_step = np.diff(np.degrees(qp), axis=0)
    nominal_jump = np.abs((nominal_step + 180.0) % 360.0 - 180.0).max()
    assert 0.5 < true_jump < 2.0 and abs(nominal_jump - 20.0 / (n - 1)) < 1e-9
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("program of"))
    assert line == (
        f"program of {n} points: largest joint jump between neighbours {true_jump:.4f} deg "
        f"(nominal program {nominal_jump:.4f} deg)"
    )


def test_largest_jump_wraps_across_180():
    """179 -> -179 deg is a 2 deg move; 0 -> 90 -> 180 steps of 90."""
    from calib.use.compensation import largest_jump

    q = np.radians([[179.0, 0.0], [-179.0, 90.0], [-178.0, 180.0], [0.0, 0.0]])
    assert largest_jump(q[:2], np.ones(2, bool)) == pytest.approx(math.radians(90.0))
    assert largest_jump(q[:3, :1], np.ones(3, bool)) == pytest.approx(math.radians(2.0))
    assert largest_jump(q[:3, :1], np.array([True, False, True])) == pytest.approx(
        math.radians(3.0)
    )


def test_h4_compensate_frame_base_is_base_T_times_the_target(calibrated):
    """--frame base: a base-frame target (position and orientation) is PARAMS.json's base_T
    times it. Oracle: the tracker-frame file built here by hand (numpy) from base_T; both
    files give the same joints. Catches base_T inverted or left out, its rotation not applied
    to the orientation, the translation dropped, and --frame ignored; a bad value is one line."""
    from calib.robot.transforms import matrix_from_quat

    d, _, q, _ = calibrated
    base_T = np.array(json.loads((d / "PARAMS.json").read_text())["base_T"])
    R, t = base_T[:3, :3], base_T[:3, 3]
    assert np.abs(R - np.eye(3)).max() > 0.1 and np.linalg.norm(t) > 0.1  # a frame that shows
    tracker = load_calibration(str(d / "PARAMS.json")).predict(q[20:26])
    Rb = R.T @ tracker[:, :3, :3]  # base-frame poses the robot reaches, by hand
    pb = (tracker[:, :3, 3] - t) @ R
    base = np.tile(np.eye(4), (6, 1, 1))
    base[:, :3, :3], base[:, :3, 3] = Rb, pb
    _targets_csv(d / "T_BASE.csv", base, quat_rows=[0, 1, 2, 3], ids=[f"b{i}" for i in range(6)])
    # the oracle: base_T p_base and R R_base, from the file's own numbers
    rows = [r.split(",") for r in (d / "T_BASE.csv").read_text().splitlines()[1:]]
    by_hand = np.tile(np.eye(4), (6, 1, 1))
    for i, r in enumerate(rows):
        by_hand[i, :3, 3] = R @ (1e-3 * np.array([float(v) for v in r[:3]])) + t
        if r[3]:
            qn = np.array([float(v) for v in r[3:7]])
            by_hand[i, :3, :3] = R @ matrix_from_quat(qn / np.linalg.norm(qn))
    _targets_csv(d / "T_TRACK.csv", by_hand, quat_rows=[0, 1, 2, 3])
    out_t = h4("compensate", d / "PARAMS.json", d / "T_TRACK.csv", "--out", d / "J_T.csv")
    out_b = h4("compensate", d / "PARAMS.json", d / "T_BASE.csv", "--out", d / "J_B.csv",
               "--frame", "base")  # fmt: skip
    assert out_t.returncode == 0 and out_b.returncode == 0, out_t.stderr + out_b.stderr
    assert "compensated 6 of 6 targets" in out_b.stdout
    assert f"targets of {d / 'T_BASE.csv'} read in the robot base frame (--frame base)" in (
        out_b.stdout
    )
    assert "read in the tracker (measurement) frame" in out_t.stdout
    jt, jb = read_dataset_joints(d / "J_T.csv"), read_dataset_joints(d / "J_B.csv")
    qb, qt = np.radians(jb["q"]), np.radians(jt["q"])
    np.testing.assert_allclose(qb[:4], qt[:4], rtol=0, atol=1e-12)  # 6-DoF rows: one solution
    # position-only rows keep the nominal solution's orientation, itself solved only to the
    # solver's tolerance: the file's rounding (1e-16 m) moves their joints by up to 2e-10 rad
    np.testing.assert_allclose(qb[4:], qt[4:], rtol=0, atol=1e-9)
    # and they reach the tracker-frame targets: the orientation rows too
    reached = load_calibration(str(d / "PARAMS.json")).predict(np.radians(jb["q"]))
    assert np.abs(reached[:, :3, 3] - tracker[:, :3, 3]).max() < 1e-9
    assert np.abs(reached[:4, :3, :3] - tracker[:4, :3, :3]).max() < 1e-9
    out = h4("compensate", d / "PARAMS.json", d / "T_BASE.csv", "--out", d / "J_BAD.csv",
             "--frame", "flange")  # fmt: skip
    assert out.returncode == 2 and not (d / "J_BAD.csv").exists()
    assert out.stderr.startswith("h4: error: --frame 'flange': not a target frame")
    assert out.stderr.count("\n") == 1
