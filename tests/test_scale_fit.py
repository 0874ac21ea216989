"""The chunked fit's savings at scale (issue 29): a linearization's kept weighted Jacobians
(calib.fit.normal_equations.KEEP_BYTES) give the gradients the Jacobians evaluated anew give,
and the commanded angles' cosines and sines turned by the theta errors
(calib.robot.kinematics.joint_terms) give the evaluation that takes them of the sums."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from calib.fit import normal_equations
from calib.fit.identify import identify
from calib.fit.models import make_model
from calib.fit.normal_equations import ChunkedNormals
from calib.fit.rigid import fit_residuals
from calib.robot.kinematics import _turned_rows, joint_terms
from tests.conftest import noisy_campaign

N_POSES = 200
CHUNK = 32  # 7 chunks, the last one short (8 poses)


def _chunks(robot, name: str = "parallelogram+compliance"):
    model = make_model(name, robot)
    q, _, meas = noisy_campaign(robot, name, n=N_POSES, seed=3, q_seed=4)
    w = np.tile([1 / np.radians(0.01)] * 3 + [1 / 0.05e-3] * 3, (N_POSES, 1))
    eye = np.eye(4)
    chunks = ChunkedNormals(
        q, meas[:, :3, 3], meas[:, :3, :3], w, eye, eye, CHUNK, fit_residuals
    )  # fmt: skip
    return model, chunks


def test_kept_gradients_equal_the_recomputed_ones(robot, monkeypatch):
    """Jw^T u for residuals u from elsewhere, from the kept Jacobians, equals the one from the
    Jacobians evaluated anew (KEEP_BYTES 0), of every column and of a restriction, at the
    last linearization; one made before it, whose kept ones were dropped, is evaluated anew
    at its own point. Catches a chunk's kept Jacobian used for another chunk (the last, short
    one above all), a restriction's columns not taken, and a gradient from the kept
    Jacobians of another point."""
    model, chunks = _chunks(robot)
    p = len(model.parameters)
    rng = np.random.default_rng(0)
    x1, x2 = rng.normal(scale=1e-4, size=p), rng.normal(scale=1e-4, size=p)
    u = rng.normal(size=(N_POSES, 6))
    _, lin1 = chunks.linearize(model, x1)
    _, lin2 = chunks.linearize(model, x2)
    sel = [0, 3, 7, p - 1]
    kept = [chunks.gradient(lin2, u), chunks.gradient(lin2.restrict(sel), u)]
    old = chunks.gradient(lin1, u)
    monkeypatch.setattr(normal_equations, "KEEP_BYTES", 0)
    fresh = dataclasses.replace(chunks)  # the same problem, nothing kept yet
    _, lin2_anew = fresh.linearize(model, x2)
    assert fresh._kept_for(lin2_anew) == []  # nothing kept under a budget of 0
    want = [fresh.gradient(lin2_anew, u), fresh.gradient(lin2_anew.restrict(sel), u)]
    np.testing.assert_allclose(kept[0], want[0], rtol=1e-13, atol=0)
    np.testing.assert_allclose(kept[1], want[1], rtol=1e-13, atol=0)
    _, lin1_anew = fresh.linearize(model, x1)
    np.testing.assert_allclose(old, fresh.gradient(lin1_anew, u), rtol=1e-13, atol=0)
    assert np.abs(old - kept[0]).max() > 1e-6 * np.abs(old).max()  # the points differ


def test_a_fit_with_kept_jacobians_is_the_fit_without(robot, monkeypatch):
    """The chunked fit with the kept Jacobians takes the same steps to the same solution as
    with every gradient's Jacobian evaluated anew, and evaluates fewer Jacobians."""
    from calib.fit.models import Model

    name = "parallelogram+compliance"
    model = make_model(name, robot)
    q, _, meas = noisy_campaign(robot, name, n=N_POSES, seed=3, q_seed=4)
    P, R = meas[:, :3, 3], meas[:, :3, :3]
    original = Model.evaluate
    counts: list[int] = []

    def counting(self, q, x, **kw):
        counts[-1] += bool(kw.get("jacobian"))
        return original(self, q, x, **kw)

    monkeypatch.setattr(Model, "evaluate", counting)
    fits = []
    # all kept, the first 3 of 7 chunks kept (the others evaluated anew), none kept
    for budget in (normal_equations.KEEP_BYTES, 3 * 6 * CHUNK * len(model.parameters) * 8, 0):
        monkeypatch.setattr(normal_equations, "KEEP_BYTES", budget)
        counts.append(0)
        fits.append(identify(model, q, P, R, chunk=CHUNK, robust=False))
    anew = fits[-1]
    for fit in fits[:2]:
        assert fit.iterations == anew.iterations
        np.testing.assert_array_equal(fit.x, anew.x)
        assert [h.cost for h in fit.history] == [h.cost for h in anew.history]
    assert counts[0] < counts[1] < counts[2]


@pytest.mark.parametrize("path", ["numpy", "compiled"])
def test_turned_cosines_equal_those_of_the_sums(robot, path, request):
    """Poses and Jacobian with the joint terms (the turned links' cosines and sines from the
    commanded angles', turned by their theta errors) equal those without (the cosine of each
    sum at every pose) to 1e-12, with theta errors on every link and compliance gains set:
    catches a wrong sign in the rotation, a theta error left out or taken from another link,
    and a deflected link turned as if it had no deflection."""
    if path == "compiled":
        request.getfixturevalue("compiled_path")
    model = make_model("parallelogram+compliance", robot)
    s = model.structure
    assert len(_turned_rows(s)) >= 4  # links 1, 4, 5, 6 at least: the test has something to turn
    rng = np.random.default_rng(1)
    q, _, _ = noisy_campaign(robot, "parallelogram+compliance", n=50, seed=1, q_seed=2)
    x = np.zeros(len(model.parameters))
    for i, name in enumerate(model.parameters):
        if name.startswith("theta_") or name.startswith("G"):
            x[i] = rng.uniform(-0.02, 0.02)
    terms = joint_terms(s, q)
    got = model.evaluate(q, x, jacobian=True, terms=terms)
    want = model.evaluate(q, x, jacobian=True)
    for a, b in ((got.poses, want.poses), (got.jacobian, want.jacobian)):
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max()


@pytest.mark.parametrize("closure", ["planar", "spatial"])
@pytest.mark.parametrize("path", ["numpy", "compiled"])
def test_the_weighted_jacobian_written_into_memory(robot, path, closure, request):
    """evaluate(out=, row_weights=) writes the Jacobian times the rows' weights into the memory
    given, bit for bit the Jacobian evaluated alone times them, whatever the memory held
    before (each column is written, not added to): catches a column left unweighted, the
    weights of another row or pose, and a column summed onto the memory's old contents. The
    compiled planar loop is the one pass (`calib.robot.kernels_pose`); a spatial loop, on
    either path, and the numpy planar loop are `calib.robot.jacobian._combine`."""
    if path == "compiled":
        request.getfixturevalue("compiled_path")
    model = make_model("parallelogram+compliance", robot, closure=closure)
    q, _, _ = noisy_campaign(robot, "parallelogram+compliance", n=30, seed=7, q_seed=8)
    rng = np.random.default_rng(3)
    x = rng.uniform(-1e-3, 1e-3, size=len(model.parameters))
    w = rng.uniform(0.5, 2.0, size=(6, len(q)))
    w[:3, 4] = 0.0  # a pose without orientation
    J = model.evaluate(q, x, jacobian=True).jacobian
    out = np.full((len(model.parameters), 6, len(q)), 7.0)
    ev = model.evaluate(q, x, jacobian=True, out=out, row_weights=w)
    assert np.shares_memory(ev.jacobian, out)
    np.testing.assert_array_equal(ev.jacobian, J * w.T[:, :, None])


def test_a_double_loop_writes_weights_as_a_chain_does():
    """A structure that evaluates itself (the palletizer's double loop) honours out= and
    row_weights= as the chain does: its Jacobian times the weights in the memory given:
    catches the options dropped for it (a chunked fit of a palletizer would sum unweighted
    Jacobians)."""
    from calib.robot.description import load_robot
    from calib.robot.sampling import random_configurations

    robot = load_robot("abb_irb460")
    model = make_model("parallelogram", robot)
    assert getattr(model.structure, "evaluate_own", None) is not None
    q = random_configurations(robot, 12, np.random.default_rng(4))
    rng = np.random.default_rng(5)
    x = rng.uniform(-1e-4, 1e-4, size=len(model.parameters))
    w = rng.uniform(0.5, 2.0, size=(6, len(q)))
    J = model.evaluate(q, x, jacobian=True).jacobian
    out = np.full((len(model.parameters), 6, len(q)), 7.0)
    ev = model.evaluate(q, x, jacobian=True, out=out, row_weights=w)
    assert np.shares_memory(ev.jacobian, out)
    np.testing.assert_array_equal(ev.jacobian, J * w.T[:, :, None])
