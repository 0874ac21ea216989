"""The fit's set-up at scale (issue 29, branch scale5): the registration's shortcut for poses
that all have a rotation and its sum of the flange rotations, and the joint terms' cosines of
the fixed links taken once. Oracles: the frames the measurements were made through, and the
cosines of the commanded angles written out here from the robot's joint map."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calib.fit.models import make_model
from calib.fit.rigid import register
from calib.robot.kinematics import _turned_rows, evaluate, joint_terms
from calib.robot.sampling import random_configurations
from calib.robot.transforms import matrix_from_rotvec, transform_from_rt


@pytest.fixture(scope="module")
def h4(robot):
    model = make_model("parallelogram+compliance", robot)
    q = random_configurations(robot, 60, np.random.default_rng(5))
    return model.structure, q


def _frames() -> tuple[np.ndarray, np.ndarray]:
    base_T = transform_from_rt(matrix_from_rotvec([0.3, -1.2, 2.1]), [2.5, -1.0, 0.7])
    tool_T = transform_from_rt(matrix_from_rotvec([0.2, 0.4, -0.1]), [0.08, -0.03, 0.2])
    return base_T, tool_T


@pytest.mark.parametrize("measured", ["all", "some"])
def test_registration_finds_the_frames_with_all_or_some_rotations(h4, measured):
    """Exact measurements through known frames; with "some", a third of the poses have no
    rotation and carry the identity in its place (what a file without one reads as): the
    frames must come out either way, so the rotations of the poses without one are never
    summed (the all-rotations shortcut taken only when every pose has one)."""
    structure, q = h4
    base_T, tool_T = _frames()
    flange = evaluate(structure, q).poses
    meas = base_T @ flange @ tool_T
    has = np.ones(len(q), bool)
    rotations = meas[:, :3, :3].copy()
    if measured == "some":
        has[::3] = False
        rotations[~has] = np.eye(3)
    B, T = register(flange, meas[:, :3, 3], rotations, has, tolerance=1e-13)
    np.testing.assert_allclose(B, base_T, atol=1e-9)
    np.testing.assert_allclose(T, tool_T, atol=1e-9)


def test_positions_only_registration_finds_the_base_and_the_probe_offset(h4):
    """Without rotations the translations' sum of the flange rotations still sets the
    probe's offset (the tool rotation is unobservable: I)."""
    structure, q = h4
    base_T, tool_T = _frames()
    flange = evaluate(structure, q).poses
    meas = base_T @ flange @ tool_T
    B, T = register(flange, meas[:, :3, 3], tolerance=1e-13)
    pred = B @ flange @ T
    np.testing.assert_allclose(pred[:, :3, 3], meas[:, :3, 3], atol=1e-7)
    np.testing.assert_allclose(B, base_T, atol=1e-7)


def test_commanded_cosines_are_those_of_the_joint_map(h4):
    """Each turned row's cosine and sine are those of its commanded angle (joint map times
    q, plus the nominal theta and offset, written out here per pose with math.cos), the fixed
    links' (no joint: the Smart H4's 3 and 7) the same at every pose, and bit for bit what
    numpy gives for the whole angle array (the numbers the evaluation took before)."""
    structure, q = h4
    terms = joint_terms(structure, q)
    assert terms.trig is not None
    rows, C, S = terms.trig
    links = {cl.name: cl for cl in structure.all_links()}
    assert np.array_equal(rows, _turned_rows(structure))
    names = [structure._link_names[i] for i in rows]
    assert any(not links[m].coeffs for m in names)  # the fixed links are among them
    for j, name in enumerate(names):
        cl = links[name]
        coeffs = cl.coeffs or (0.0,) * q.shape[1]
        angle = [sum(c * v for c, v in zip(coeffs, pose)) + cl.link.theta + cl.offset
                 for pose in q]  # fmt: skip
        np.testing.assert_allclose(C[j], [math.cos(a) for a in angle], rtol=0, atol=1e-15)
        np.testing.assert_allclose(S[j], [math.sin(a) for a in angle], rtol=0, atol=1e-15)
        full = terms.commanded[name]
        assert np.array_equal(C[j], np.cos(full)) and np.array_equal(S[j], np.sin(full))
    assert C.flags.c_contiguous and S.flags.c_contiguous and C.shape == (len(names), len(q))


@pytest.mark.parametrize("measured", ["all", "some"])
def test_progress_statistics_are_those_of_the_residuals(robot, measured):
    """The last iteration's statistics are the final residuals' as written out here: the rms
    of the orientation residuals over the poses with a rotation only, the rms and mean of the
    position errors over every pose (issue 29, branch regsum: the orientation's sum taken of
    a contiguous copy). Catches the rotations of poses without one counted, or a column of
    the positions in the orientations' sum."""
    model = make_model("parallelogram", robot)
    q = random_configurations(robot, 60, np.random.default_rng(12))
    base_T, tool_T = _frames()
    meas = base_T @ evaluate(model.structure, q, {"a_2": 1e-3}).poses @ tool_T
    rng = np.random.default_rng(13)
    P = meas[:, :3, 3] + rng.normal(scale=5e-5, size=(60, 3))
    R = matrix_from_rotvec(rng.normal(scale=2e-4, size=(60, 3))) @ meas[:, :3, :3]
    has = np.ones(60, bool) if measured == "all" else np.arange(60) % 3 != 0
    from calib.fit.identify import identify

    cal = identify(model, q, P, R, has_orientation=has, robust=False)
    r, last = cal.residuals, cal.history[-1]
    assert r is not None
    rot2 = [sum(v * v for v in r[i, :3]) for i in range(60) if has[i]]
    pos = [math.sqrt(sum(v * v for v in r[i, 3:])) for i in range(60)]
    assert last.rms_orientation == pytest.approx(math.sqrt(sum(rot2) / len(rot2)), rel=1e-12)
    assert last.rms_position == pytest.approx(math.sqrt(sum(p * p for p in pos) / 60), rel=1e-12)
    assert last.mean_position == pytest.approx(sum(pos) / 60, rel=1e-12)
