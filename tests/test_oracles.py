"""Oracles from outside the code: Table I as printed, a pose computed by hand, a forward model
written separately (tests/handmodel.py), and the testbed's bodies read from MuJoCo's own model
fields. Everything else in the suite compares calib with calib or the testbed with calib (the
testbed builds its bodies with calib's `dh_transforms`), so an error they share (Eq. 7, the
description's numbers, the closure) would be invisible there; here it is not."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pytest

from calib.fit.identify import identify
from calib.fit.models import make_model
from calib.robot.kinematics import evaluate
from calib.robot.structure import parallelogram_structure, serial_structure
from tests.conftest import probe_frame, tracker_frame
from tests.handmodel import HandRobot, base, forward, link, planar_passive, rot_x

REPO = Path(__file__).resolve().parent.parent
XML = REPO / "mjcf" / "comau_smart_h4" / "smart_h4.xml"

# To & Webb (2012), Table I ("Nominal DH parameters of the Smart H4 robot", p. 964), as printed:
# link -> (theta [deg], None where it is the joint variable with zero offset; d [m]; a [m];
# alpha [deg]). Primes restored from Fig. 1 and the table's footnote ("link does not belong to
# the chain 1 2' ... 6": link 2). The text extraction prints d_1 as "1".
TABLE1 = {
    "1": (None, 1.0, 0.2, -90.0),
    "2": (None, 0.0, 1.05, 0.0),
    "2p": (None, 0.0, 0.45, 0.0),
    "3p": (None, 0.0, 1.05, 0.0),
    "4p": (None, 0.0, 0.45, 0.0),
    "3": (-83.0, 0.0, 0.25, -90.0),
    "4": (None, 1.1395, 0.0, -60.0),
    "5": (None, 1.159, 0.0, 60.0),
    "6": (None, 0.2176, 0.0, 0.0),
}
# Sec. 2.4: frame 6 takes alpha_6 = -90 deg, the virtual frame 7 alpha_7 = +90 deg, a = d = 0.
TOOL_ALPHA_6, TOOL_ALPHA_7 = -90.0, 90.0
# The XML prints 6 significant digits: numbers below 10 are off by at most 5e-6.
XML_ROUNDING = 5e-6


def table1_link(name: str, theta: float = 0.0, alpha_deg: float | None = None) -> np.ndarray:
    """Eq. 7 with Table I's printed numbers; theta: the joint variable [rad] (added to the
    printed offset of a fixed link)."""
    th, d, a, al = TABLE1[name]
    alpha = al if alpha_deg is None else alpha_deg
    return link(theta + math.radians(th or 0.0), d, a, math.radians(alpha))


def test_description_is_table_I_as_printed():
    """Catches a changed number in calib/robots/smart_h4.toml (e.g. alpha_4 -60 -> -61, with
    the XML regenerated from it, which every other test follows), a link of the wrong kind,
    and a chain or loop that is not the paper's (Eq. 1-2, Fig. 1)."""
    data = tomllib.loads((REPO / "calib" / "robots" / "smart_h4.toml").read_text())
    links = {t["name"]: t for t in data["links"]}
    assert set(links) == set(TABLE1)
    for name, (theta, d, a, alpha) in TABLE1.items():
        t = links[name]
        assert (t.get("d_m", 0.0), t.get("a_m", 0.0), t.get("alpha_deg", 0.0)) == (d, a, alpha), (
            name
        )
        assert t.get("beta_deg", 0.0) == 0.0, name
        if theta is None:
            assert t["joint"] in ("actuated", "passive") and t.get("theta_deg", 0.0) == 0.0, name
        else:
            assert t["joint"] == "fixed" and t["theta_deg"] == theta, name
    assert data["robot"]["chain"] == ["1", "2p", "3p", "4p", "3", "4", "5", "6"]
    assert [links[n]["joint"] for n in ("3p", "4p")] == ["passive", "passive"]
    p = data["parallelogram"]
    assert (p["upper_arm"], p["crank"], p["coupler"], p["lever"]) == ("2", "2p", "3p", "4p")
    assert data["tool_frame"]["alpha_6_deg"] == TOOL_ALPHA_6
    assert data["tool_frame"]["alpha_deg"] == TOOL_ALPHA_7


# The flange (frame 7 = Table I's frame 6) at home, q = (0, -90, -187, 0, 0, 0) deg, by hand:
# alpha_1 = -90 turns z1 onto y0 and y1 onto -z0; q2 = -90 points the upper arm up (z0), so
# frame 2 is at (0.2, 0, 1 + 1.05). The lever is anti-parallel to the crank (Eq. 6), so x4' is
# at pi + q2p = -7 deg in the arm plane and x3 at -7 - 83 = -90 deg: up again, frame 3 at
# z = 2.05 + 0.25 with z3 (the forearm) along x0. Link 4 runs 1.1395 along x0 and tilts the
# next axis by -60 deg about x4 = z0: link 5 runs 1.159 along (cos 60, -sin 60, 0); alpha_5 =
# +60 turns it back, so link 6 runs 0.2176 along x0, with x6 = z0, y6 = -y0, z6 = x0.
HOME_DEG = (0.0, -90.0, -187.0, 0.0, 0.0, 0.0)
HOME_FLANGE = np.array(
    [
        [0.0, 0.0, 1.0, 0.2 + 1.1395 + 1.159 * math.cos(math.radians(60)) + 0.2176],
        [0.0, -1.0, 0.0, -1.159 * math.sin(math.radians(60))],
        [1.0, 0.0, 0.0, 1.0 + 1.05 + 0.25],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


def _mujoco_kinematics(m: mujoco.MjModel, qpos: dict[str, float]) -> mujoco.MjData:
    d = mujoco.MjData(m)
    for name, v in qpos.items():
        d.qpos[m.jnt_qposadr[m.joint(name).id]] = v
    mujoco.mj_kinematics(m, d)
    return d


def _site_T(d: mujoco.MjData, name: str) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = d.site(name).xmat.reshape(3, 3)
    T[:3, 3] = d.site(name).xpos
    return T


def test_home_pose_computed_by_hand(robot):
    """The flange at home from Table I by hand (the comment above): catches a wrong number in
    the description or the XML, a wrong Eq. 7 or tool frame in calib, in the testbed or in
    tests/handmodel.py, and a home configuration that is not upper arm up, forearm level."""
    assert tuple(round(math.degrees(v), 9) for v in robot.home) == HOME_DEG
    home = np.radians([HOME_DEG])
    for structure in (parallelogram_structure(robot), serial_structure(robot)):
        np.testing.assert_allclose(evaluate(structure, home).poses[0], HOME_FLANGE, atol=1e-15)
    np.testing.assert_allclose(forward(HandRobot.load(), home)[0], HOME_FLANGE, atol=1e-15)
    # the committed MJCF, read by MuJoCo: passive joints at Eq. 6 (theta3' = q2 - q2',
    # theta4' = pi - q2 + q2')
    m = mujoco.MjModel.from_xml_path(str(XML))
    q = dict(zip(("joint_1", "joint_2", "joint_2p", "joint_4", "joint_5", "joint_6"), home[0]))
    q["joint_3p"] = home[0, 1] - home[0, 2]
    q["joint_4p"] = math.pi - home[0, 1] + home[0, 2]
    d = _mujoco_kinematics(m, q)
    np.testing.assert_allclose(_site_T(d, "flange_site"), HOME_FLANGE, atol=2 * XML_ROUNDING)
    # the loop is closed there: the pin (end of the upper arm) on frame 4'
    np.testing.assert_allclose(d.site("pin_site").xpos, [0.2, 0.0, 2.05], atol=XML_ROUNDING)
    np.testing.assert_allclose(d.site("frame_4p_site").xpos, [0.2, 0.0, 2.05], atol=XML_ROUNDING)


def _shifted(T: np.ndarray, dx: float, dz: float) -> np.ndarray:
    out = T.copy()
    out[0, 3] += dx
    out[2, 3] += dz
    return out


# Two more by hand from the home pose. Waist turned by 90 deg: the whole arm turned about z0
# (x -> y, y -> -x). Upper arm 20 deg forward (q2 = -70) with the crank kept: the
# parallelogram keeps the forearm's orientation (it depends on q2' only, Eq. 6), so the
# flange moves with the end of the upper arm, by 1.05 (sin 20, 0, cos 20 - 1), and turns not.
OTHER_POSES_BY_HAND = [
    ((90.0, -90.0, -187.0, 0.0, 0.0, 0.0), None),  # Rz(90) @ HOME_FLANGE, in the test
    (
        (0.0, -70.0, -187.0, 0.0, 0.0, 0.0),
        _shifted(
            HOME_FLANGE,
            1.05 * math.sin(math.radians(20)),
            1.05 * (math.cos(math.radians(20)) - 1.0),
        ),
    ),
]


@pytest.mark.parametrize("index", [0, 1])
def test_other_poses_computed_by_hand(robot, index):
    """The waist and the parallelogram by hand (the comment above): catches a waist turning
    the wrong way, and a loop that does not keep the forearm's orientation when the upper arm
    moves (a wrong passive angle or branch), in calib and in tests/handmodel.py."""
    q_deg, expected = OTHER_POSES_BY_HAND[index]
    if expected is None:
        Rz90 = np.array([[0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0, 0, 1, 0], [0, 0, 0, 1]])
        expected = Rz90 @ HOME_FLANGE
    q = np.radians([q_deg])
    for structure in (parallelogram_structure(robot), serial_structure(robot)):
        np.testing.assert_allclose(evaluate(structure, q).poses[0], expected, atol=1e-15)
    np.testing.assert_allclose(forward(HandRobot.load(), q)[0], expected, atol=1e-15)


@pytest.mark.parametrize("kind", ["parallelogram", "serial"])
def test_calib_kinematics_equals_the_separately_written_model(robot, kind):
    """Every candidate parameter in error (+-4e-3, the paper's simulation), compliance gains,
    a base and a probe frame: calib's forward kinematics equals tests/handmodel.py (plain 4x4
    products, the four-bar by the law of cosines) to rounding. Catches a shared mistake in
    Eq. 7's order, the base of Eq. 21, the tool frame, the serial virtual joint, the compliance
    terms or the closure's branch, which the finite-difference tests cannot see."""
    rng = np.random.default_rng(21)
    s = (parallelogram_structure if kind == "parallelogram" else serial_structure)(
        robot, compliance=True
    )
    errors = {n: rng.uniform(-4e-3, 4e-3) for n in s.candidates}
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    hand = HandRobot.load()
    q = hand.configurations(25, 3)
    calib_T = evaluate(s, q, errors, base_T=base_T, tool_T=tool_T).poses
    hand_T = forward(hand, q, errors, serial=kind == "serial", base_T=base_T, tool_T=tool_T)
    # 1e-12: some fifteen 4x4 products of numbers up to 5 m, each rounding at 1e-16 relative
    np.testing.assert_allclose(calib_T, hand_T, rtol=0, atol=1e-12)
    # and the errors matter: the nominal model is millimetres away
    assert np.abs(forward(hand, q, serial=kind == "serial", base_T=base_T, tool_T=tool_T)
                  - hand_T)[:, :3, 3].max() > 1e-3  # fmt: skip


def test_fit_reproduces_data_of_the_separately_written_model(robot):
    """Model 4 fitted to noise-free data that tests/handmodel.py made (errors in every one of
    Model 4's 37 parameters, a tracker 3-5 m away, a probe bracket): the fit leaves nothing
    and predicts held-out configurations to 1e-6 mm. Catches what a fit checked only against
    calib's own `evaluate` cannot: a mistake that the data generator and the fit share."""
    rng = np.random.default_rng(5)
    model = make_model("parallelogram+compliance", robot)
    errors = {n: rng.uniform(-1e-3, 1e-3) for n in model.parameters}
    base_T, tool_T = tracker_frame(rng, (3.0, 5.0)), probe_frame(rng)
    hand = HandRobot.load()
    q, qv = hand.configurations(60, 7), hand.configurations(30, 8)
    meas = forward(hand, q, errors, base_T=base_T, tool_T=tool_T)
    held = forward(hand, qv, errors, base_T=base_T, tool_T=tool_T)
    cal = identify(model, q, meas[:, :3, 3], meas[:, :3, :3])
    assert cal.converged
    pred = cal.predict(qv)
    # exact data and a model that contains it: what is left is Newton's stopping point and
    # rounding (about 1e-12 m); 1e-9 m leaves room and is 1e6 below the errors' effect
    assert np.abs(pred[:, :3, 3] - held[:, :3, 3]).max() < 1e-9
    assert np.abs(pred[:, :3, :3] - held[:, :3, :3]).max() < 1e-9
    nominal = make_model("parallelogram+compliance", robot)
    start = identify(nominal, q, meas[:, :3, 3], meas[:, :3, :3], max_iterations=0)
    assert np.abs(start.predict(qv)[:, :3, 3] - held[:, :3, 3]).max() > 1e-3


# The testbed's tree (testbed/model.py, mjcf/comau_smart_h4/README.md): body -> (parent,
# joint it carries, the link whose constant transform places it in its parent).
TREE = {
    "link_1": ("base", "joint_1", None),
    "link_2": ("link_1", "joint_2", "1"),
    "pin": ("link_2", "pin_slide", "2"),
    "link_2p": ("link_1", "joint_2p", "1"),
    "link_3p": ("link_2p", "joint_3p", "2p"),
    "link_4p": ("link_3p", "joint_4p", "3p"),
    "forearm": ("link_4p", None, "4p"),
    "link_4": ("forearm", "joint_4", "3"),
    "link_5": ("link_4", "joint_5", "4"),
    "link_6": ("link_5", "joint_6", "5"),
    "flange": ("link_6", None, "6+7"),
}


def _body_T(m: mujoco.MjModel, body: str) -> np.ndarray:
    T = np.eye(4)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, m.body(body).quat)
    T[:3, :3] = R.reshape(3, 3)
    T[:3, 3] = m.body(body).pos
    return T


def _check_tree(m: mujoco.MjModel, expected: dict[str, np.ndarray], atol: float) -> None:
    for body, (parent, joint, _) in TREE.items():
        b = m.body(body)
        assert m.body(int(b.parentid[0])).name == parent, body
        if joint is None:
            assert b.jntnum[0] == 0, body
        else:
            j = m.joint(joint)
            assert j.bodyid[0] == b.id, (body, joint)
            kind = (
                mujoco.mjtJoint.mjJNT_SLIDE if joint == "pin_slide" else mujoco.mjtJoint.mjJNT_HINGE
            )
            assert j.type[0] == kind, joint
            np.testing.assert_array_equal(j.axis, [0.0, 0.0, 1.0])
            np.testing.assert_array_equal(j.pos, [0.0, 0.0, 0.0])
        np.testing.assert_allclose(
            _body_T(m, body), expected[body], rtol=0, atol=atol, err_msg=body
        )


def test_committed_mjcf_bodies_are_table_I():
    """MuJoCo's own fields of the committed smart_h4.xml (body_pos, body_quat, jnt_axis,
    parents) against Eq. 7 with Table I's printed numbers, not calib's dh_transforms: catches
    a changed description with the XML regenerated from it (alpha_4 -60 -> -61), a wrong Eq. 7
    or base mapping in the testbed, and a body hung on the wrong parent."""
    m = mujoco.MjModel.from_xml_path(str(XML))
    expected = {"link_1": np.eye(4), "pin": table1_link("2")}
    for body, (_, _, lk) in TREE.items():
        if lk is None or body in expected:
            continue
        if lk == "6+7":  # frame 6 with alpha_6 of Sec. 2.4, then the virtual frame 7
            expected[body] = table1_link("6", alpha_deg=TOOL_ALPHA_6) @ rot_x(
                math.radians(TOOL_ALPHA_7)
            )
        else:
            expected[body] = table1_link(lk)
    np.testing.assert_allclose(_body_T(m, "base"), np.eye(4), atol=0)
    _check_tree(m, expected, XML_ROUNDING)


def test_perturbed_testbed_bodies_and_probe_are_the_description_plus_errors(robot):
    """A true robot with every error type (`realistic` preset), compiled through MjSpec: each
    body's placement from MuJoCo's fields equals Eq. 7 written here with the TOML's numbers
    plus the errors, the base Eq. 21; and with in-plane loop errors only, MuJoCo's forward
    kinematics at 20 configurations puts the probe where tests/handmodel.py does and closes
    the loop. Catches an error applied to the wrong link, kind or sign in the testbed, a wrong
    base, and a testbed that follows calib into a shared mistake."""
    from testbed.model import Physics
    from testbed.model_build import build_true_robot
    from testbed.parameters import error_preset, planar_loop_only

    hand = HandRobot.load()

    def lk(name: str, e: dict[str, float], alpha: float | None = None) -> np.ndarray:
        def v(kind: str) -> float:
            return hand.nominal(name, kind) + e.get(f"{kind}_{name}", 0.0)

        return link(v("theta"), v("d"), v("a"), v("alpha") if alpha is None else alpha, v("beta"))

    for errors in (error_preset(robot, "realistic", 3), planar_loop_only(robot, error_preset(
            robot, "paper", 4))):  # fmt: skip
        true = build_true_robot(robot, errors, Physics(gravity=False))
        m = true.model
        e = errors
        expected = {"link_1": np.eye(4), "pin": lk("2", e)}
        for body, (_, _, name) in TREE.items():
            if name is None or body in expected:
                continue
            if name == "6+7":
                alpha6 = math.radians(TOOL_ALPHA_6) + e.get("alpha_6", 0.0)
                f7 = link(
                    e.get("theta_7", 0.0),
                    e.get("d_7", 0.0),
                    e.get("a_7", 0.0),
                    math.radians(TOOL_ALPHA_7) + e.get("alpha_7", 0.0),
                    e.get("beta_7", 0.0),
                )
                expected[body] = lk("6", e, alpha6) @ f7
            else:
                expected[body] = lk(name, e)
        _check_tree(m, expected, 1e-12)
        B = base(*(e.get(f"{k}_0", 0.0) for k in ("a", "b", "alpha", "beta", "theta", "d")))
        np.testing.assert_allclose(_body_T(m, "base"), B, atol=1e-12)
    # the last error set has in-plane loop errors only: the planar four-bar closes the loop
    q = hand.configurations(20, 11)
    want = forward(hand, q, errors, tool_T=true.tool_T)
    for i, qi in enumerate(q):
        th_u = qi[1] + errors.get("theta_2", 0.0)
        th_c = qi[2] + errors.get("theta_2p", 0.0)
        a = {n: hand.nominal(n, "a") + errors.get(f"a_{n}", 0.0) for n in ("2", "2p", "3p", "4p")}
        th_cp, th_l = planar_passive(th_u, th_c, a["2"], a["2p"], a["3p"], a["4p"])
        qpos = dict(zip(("joint_1", "joint_2", "joint_2p", "joint_4", "joint_5", "joint_6"), qi))
        qpos["joint_3p"], qpos["joint_4p"] = th_cp, th_l
        d = _mujoco_kinematics(m, qpos)
        np.testing.assert_allclose(_site_T(d, "probe_site"), want[i], atol=1e-12)
        gap = d.site("pin_site").xpos - d.site("frame_4p_site").xpos
        assert np.linalg.norm(gap) < 1e-12
