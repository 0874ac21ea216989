"""What reported numbers mean, on cases whose truth is written here: the outlier threshold of a
position-only pose (scipy's chi2), a transmission gain and a serial compliance gain as the
joint shift they stand for (angles from the description TOML by tomllib), a loop robot with
a joint-map offset against tests/handmodel.py, the selection's limit margin, and the
summary's residual in millimetres."""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from calib.design.criteria import Constraints
from calib.fit.calibration import Calibration
from calib.fit.gauss_newton import Iteration
from calib.fit.identify import identify
from calib.fit.models import make_model
from calib.fit.robust import ALPHA, outliers, pose_scores
from calib.robot.description import load_robot
from calib.robot.kinematics import evaluate
from calib.robot.structure import parallelogram_structure, serial_structure
from calib.use.export import summary_markdown
from tests.conftest import probe_frame, random_q, tracker_frame
from tests.handmodel import HandRobot, forward

ROBOTS = Path(__file__).resolve().parent.parent / "calib" / "robots"


# --- the outlier threshold of a position-only pose -------------------------------------------


def test_a_position_only_pose_is_scored_with_three_rows():
    """99 position-only poses whose scores are exactly chi2(3)'s median (the variance factor
    is then 1) and one 8 sigma off along x: chi2(3)'s 1e-12 quantile is 7.7 sigma
    (scipy), so it is rejected; chi2(6)'s, 8.3 sigma, would keep it. Catches position-only
    poses scored with k = 6 (the threshold of a pose with orientation)."""
    assert math.sqrt(chi2.isf(ALPHA, 3)) == pytest.approx(7.7, abs=0.05)
    assert math.sqrt(chi2.isf(ALPHA, 6)) == pytest.approx(8.3, abs=0.05)
    sigma = 5e-5
    r = np.zeros((100, 6))
    r[:, 3] = math.sqrt(chi2.median(3)) * sigma
    r[0, 3] = 8.0 * sigma
    s2, k = pose_scores(r, np.zeros(100, dtype=bool), sigma, 1e-4)
    assert k.tolist() == [3] * 100
    assert s2[0] == pytest.approx(64.0)
    bad, v, thr = outliers(s2, k, np.ones(100, dtype=bool), n_parameters=0)
    assert v == pytest.approx(1.0)
    assert thr[3] == pytest.approx(chi2.isf(ALPHA, 3), rel=1e-9)
    assert np.flatnonzero(bad).tolist() == [0]
    # with an orientation the same pose scores its six rows and stays
    _, ko = pose_scores(r, np.ones(100, dtype=bool), sigma, 1e-4)
    assert ko.tolist() == [6] * 100


# --- transmission gains: the joint shift they stand for --------------------------------------


def _chain_angle(data: dict, link: str, q: np.ndarray, joints: list[str]) -> np.ndarray:
    """A link's chain angle (N,) [rad] from the TOML by hand: theta + sign q + offset +
    couplings (the variable defaults to the joint of the link's place among the actuated)."""
    table = next(t for t in data["links"] if t["name"] == link)
    actuated = [t["name"] for t in data["links"] if t.get("joint") == "actuated"]
    var = table.get("variable", joints[actuated.index(link)])
    m = data.get("joint_map", {}).get(var, {})
    out = math.radians(table.get("theta_deg", 0.0)) + m.get("sign", 1) * q[:, joints.index(var)]
    out = out + math.radians(m.get("offset_deg", 0.0))
    for other, c in m.get("coupling", {}).items():
        out = out + c * q[:, joints.index(other)]
    return out


def test_transmission_gains_are_harmonics_of_the_joints_own_angle():
    """The KUKA's joint map offsets joints 2 and 3 by +-90 deg: TE2c_2 = a means the chain
    angle of link 2 moves by a cos(2 v), v = q2 + 90 deg its joint's own (mapped) angle, and
    TE2s_3 = b by b sin(2 v3), v3 = q3 - 90 deg. The plain serial model at joints shifted by
    that (written out here) puts the probe where the model with the gains does. Catches the
    second harmonic's phase without the harmonic (cos(2 q + 90 deg)): predictions of a fit
    are unchanged (the pair cos, sin spans the same) but the reported gains mean another
    error."""
    robot = load_robot("kuka_kr6r900sixx")
    m = make_model("serial+transmission", robot)
    plain = make_model("serial", robot)
    q = random_q(robot, 30, 5)
    x = np.zeros(len(m.parameters))
    a, b, c = 3e-3, -2e-3, 1.5e-3
    x[m.parameters.index("TE2c_2")] = a
    x[m.parameters.index("TE2s_3")] = b
    x[m.parameters.index("TE1s_2")] = c
    v2 = q[:, 1] + math.pi / 2
    v3 = q[:, 2] - math.pi / 2
    shifted = q.copy()
    shifted[:, 1] += a * np.cos(2 * v2) + c * np.sin(v2)
    shifted[:, 2] += b * np.sin(2 * v3)
    got = m.evaluate(q, x).poses
    want = plain.evaluate(shifted, np.zeros(len(plain.parameters))).poses
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_a_fit_reports_the_transmission_error_it_was_given():
    """Noise-free data of the KUKA whose joint 2 lags by 2 mrad cos(2 v2) (v2 = q2 + 90 deg,
    the joint's own angle), frames given: serial+transmission reports TE2c_2 = 2 mrad and
    every other gain 0. Catches a gain that fits the data but means another phase."""
    robot = load_robot("kuka_kr6r900sixx")
    m = make_model("serial+transmission", robot)
    plain = make_model("serial", robot)
    rng = np.random.default_rng(3)
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    q = random_q(robot, 40, 6)
    shifted = q.copy()
    shifted[:, 1] += 2e-3 * np.cos(2 * (q[:, 1] + math.pi / 2))
    T = plain.evaluate(shifted, np.zeros(len(plain.parameters)), base_T=base_T, tool_T=tool_T)
    P = T.poses
    cal = identify(m, q, P[:, :3, 3], P[:, :3, :3], base_T=base_T, tool_T=tool_T, robust=False)
    got = dict(zip(m.parameters, cal.x))
    assert got["TE2c_2"] == pytest.approx(2e-3, abs=1e-8)
    others = [v for k, v in got.items() if k.startswith("TE") and k != "TE2c_2"]
    assert np.abs(others).max() < 1e-8


# --- serial compliance gains: the forearm's absolute angle -----------------------------------


def _variant(tmp_path: Path, name: str, edit) -> tuple[Path, dict]:
    """A copy of a shipped description with `edit(data_text) -> text` applied."""
    text = edit((ROBOTS / f"{name}.toml").read_text())
    path = tmp_path / f"{name}_variant.toml"
    path.write_text(text)
    return path, tomllib.loads(text)


def _irb120_with_offsets(text: str) -> str:
    # link 3 with a nominal theta of 20 deg, and q3 mapped with an offset of -90 deg
    head, sep, tail = text.partition('name = "3"')
    tail = re.sub(r"theta_deg = [-0-9.]+", "theta_deg = 20.0", tail, count=1)
    text = head + sep + tail
    assert not re.search(r"^\[joint_map\]", text, re.M)  # the identity: no table
    return text.replace(
        "\n[tool_frame]", "\n[joint_map]\nq3 = { offset_deg = -90.0 }\n\n[tool_frame]", 1
    )


def test_serial_compliance_gains_follow_the_forearms_absolute_angle(tmp_path):
    """An IRB 120 whose link 3 has a nominal theta of 20 deg and whose q3 has a joint-map
    offset of -90 deg: G1 = g1 turns joint 2 by g1 cos(th2), G2 = g2 and G3 = g3 turn joint 3
    by g2 cos(th2 + th3) + g3 sin(th2 + th3), th the chain angles (theta + q + offset, from
    the TOML by hand), the Eq. 23-25 meaning. Catches the nominal theta_3 (or the offset)
    dropped from the phase: the fit still fits, but G2/G3 are gains of another angle."""
    path, data = _variant(tmp_path, "abb_irb120", _irb120_with_offsets)
    robot = load_robot(path)
    assert math.degrees(robot.link("3").theta) == pytest.approx(20.0)
    m = make_model("serial+compliance", robot)
    plain = make_model("serial", robot)
    q = random_q(robot, 30, 8)
    g = {"G1": 2e-3, "G2": -3e-3, "G3": 1.5e-3}
    x = np.zeros(len(m.parameters))
    for k, v in g.items():
        x[m.parameters.index(k)] = v
    joints = list(robot.joints)
    th2 = _chain_angle(data, "2", q, joints)
    th23 = th2 + _chain_angle(data, "3", q, joints)
    shifted = q.copy()
    shifted[:, 1] += g["G1"] * np.cos(th2)
    shifted[:, 2] += g["G2"] * np.cos(th23) + g["G3"] * np.sin(th23)
    got = m.evaluate(q, x).poses
    want = plain.evaluate(shifted, np.zeros(len(plain.parameters))).poses
    np.testing.assert_allclose(got, want, atol=1e-12)


# --- a loop robot with a joint-map offset ----------------------------------------------------


def _h4_with_offsets(text: str) -> str:
    return text.replace(
        "\n[tool_frame]",
        "\n[joint_map]\nq2 = { offset_deg = 2.0 }\nq2p = { offset_deg = -1.5 }\n\n[tool_frame]",
        1,
    )


@pytest.mark.parametrize("kind", ["serial", "parallelogram"])
def test_a_loop_robot_with_joint_map_offsets_equals_the_hand_model(tmp_path, kind):
    """The Smart H4 with joint-map offsets on the upper arm (+2 deg) and the crank (-1.5 deg),
    errors on every parameter, a base and a probe frame: calib's Model 1 (the virtual joint
    pi + crank - upper + theta_forearm, each through its joint map) and Model 2 equal
    tests/handmodel.py (which reads the joint map from the TOML itself). No shipped loop
    robot has such an offset. Catches the virtual joint's offset as (ou - oc), 2 (oc - ou)
    = 7 deg off."""
    assert not re.search(r"^\[joint_map\]", (ROBOTS / "smart_h4.toml").read_text(), re.M)
    path, _ = _variant(tmp_path, "smart_h4", _h4_with_offsets)
    robot = load_robot(path)
    hand = HandRobot.from_text(path.read_text())
    rng = np.random.default_rng(11)
    s = (parallelogram_structure if kind == "parallelogram" else serial_structure)(
        robot, compliance=False
    )
    errors = {n: rng.uniform(-4e-3, 4e-3) for n in s.candidates}
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    q = hand.configurations(20, 4)
    calib_T = evaluate(s, q, errors, base_T=base_T, tool_T=tool_T).poses
    hand_T = forward(hand, q, errors, serial=kind == "serial", base_T=base_T, tool_T=tool_T)
    np.testing.assert_allclose(calib_T, hand_T, rtol=0, atol=1e-12)
    # and the offsets matter: the description without them is centimetres away
    plain = forward(HandRobot.load(), q, errors, serial=kind == "serial", base_T=base_T,
                    tool_T=tool_T)  # fmt: skip
    assert np.abs(plain - hand_T)[:, :3, 3].max() > 1e-2


# --- the selection's joint-limit margin -------------------------------------------------------


def test_limit_margin_shrinks_the_joint_limits(robot):
    """A margin of 0.1 rad: a configuration 0.05 rad inside a limit is refused, one 0.15 rad
    inside is not, and none beyond a limit passes. Catches the margin widening the limits
    (configurations beyond them handed to the robot)."""
    q = random_q(robot, 1, 3)[0]
    lo, hi = robot.lower, robot.upper
    c = Constraints(limit_margin=0.1)
    rows = []
    for j in (0, 3):
        for at, want in ((lo[j] + 0.05, True), (lo[j] + 0.15, False), (hi[j] - 0.05, True),
                         (hi[j] - 0.15, False), (hi[j] + 0.05, True)):  # fmt: skip
            r = q.copy()
            r[j] = at
            rows.append((r, want))
    refused = c.reasons(robot, np.array([r for r, _ in rows]))["joint limits"]
    assert refused.tolist() == [w for _, w in rows]


# --- the summary's residual ------------------------------------------------------------------


def test_summary_residual_is_in_millimetres(robot):
    """A fit whose last iteration has a mean position residual of 0.1234 mm: summary.md says
    "residual mean 0.1234 mm". Catches the metres printed under mm (0.0001 mm)."""
    model = make_model("parallelogram", robot)
    n = len(model.parameters)
    last = Iteration(3, 1.0, 1.5e-4, 2e-5, 1.234e-4, 0.0, 0.0)
    cal = Calibration(model, np.zeros(n), np.eye(n) * 1e-12, np.eye(4), np.eye(4), 3, True,
                      (last,), 5e-5, 1.7e-4, 1.0, 20)  # fmt: skip
    text = summary_markdown(cal)
    assert "residual mean 0.1234 mm" in text
    assert f"rms orientation {math.degrees(2e-5):.5f} deg" in text
