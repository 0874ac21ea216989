"""The one compiled pass's glue (issue 29, branch chunkglue): the kernel's inputs that depend
on the parameters alone are made once per parameter vector and kept on the structure's plan
(`calib.robot.fused._Plan.fixed`), the chunk's compliance factors stacked once
(`JointTerms.basis`), the driven links' angles written into one array
(`calib.robot.kinematics._direct_angles`). A fit evaluates every chunk at one vector, then at
the next: each evaluation must be that of its own vector, whatever the plan kept before."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from calib.fit.models import make_model
from calib.robot import chain_batch, fused
from calib.robot.kinematics import evaluate, joint_terms
from calib.robot.sampling import random_configurations
from calib.robot.transforms import matrix_from_rotvec, transform_from_rt

N = 40
RTOL = 1e-12


def _close(got: np.ndarray, want: np.ndarray, what: str) -> None:
    scale = float(np.abs(want).max()) or 1.0
    err = float(np.abs(got - want).max())
    assert err <= RTOL * scale, f"{what}: off by {err:.3g} (scale {scale:.3g})"


@pytest.fixture(scope="module")
def problem(robot):
    model = make_model("parallelogram+compliance", robot)
    rng = np.random.default_rng(29)
    q = random_configurations(robot, N, rng)
    base_T = transform_from_rt(matrix_from_rotvec([0.1, -0.2, 2.0]), [3.0, 1.5, -0.4])
    tool_T = transform_from_rt(matrix_from_rotvec([0.0, 0.3, 0.1]), [0.1, 0.02, 0.15])
    w = rng.uniform(0.5, 2.0, (6, N))
    u = rng.normal(size=(6, N))
    # more vectors than a plan keeps, the first two visited again after the others
    xs = [rng.uniform(-2e-3, 2e-3, len(model.parameters)) for _ in range(fused.FIXED_KEPT + 2)]
    return model, q, base_T, tool_T, w, u, [*xs, xs[0], xs[1]]


def _evaluations(model, q, x, base_T, tool_T, w, u, terms):
    kw = {"base_T": base_T, "tool_T": tool_T, "terms": terms}
    buf = np.empty((len(model.parameters), 6, N))
    jw = model.evaluate(q, x, jacobian=True, out=buf, row_weights=w, **kw)
    jtu = model.evaluate(q, x, jacobian=True, times=u, **kw)
    alone = model.evaluate(q, x, **kw)
    return alone.poses, alone.passive, jw.jacobian.copy(), jtu.times


def test_every_vector_is_evaluated_with_its_own_parameters(problem, monkeypatch):
    """On the compiled path, one structure evaluated at eight vectors in turn (two of them
    again after the plan kept others): the poses, passive angles, weighted Jacobian and J^T u
    of each equal the numpy path's at that vector to 1e-12, a revisited vector's bit for bit
    its first evaluation, and the plan keeps at most FIXED_KEPT vectors. Catches a kept share
    looked up by the names alone (every vector evaluated with the first one's link values, loop
    lengths, base errors and theta rotations), or kept without bound."""
    model, q, base_T, tool_T, w, u, xs = problem
    monkeypatch.setattr(chain_batch, "compiled", lambda: False)
    terms = joint_terms(model.structure, q)
    want = [_evaluations(model, q, x, base_T, tool_T, w, u, terms) for x in xs]
    monkeypatch.setattr(chain_batch, "compiled", lambda: True)
    got = [_evaluations(model, q, x, base_T, tool_T, w, u, terms) for x in xs]
    for i, (g, ref) in enumerate(zip(got, want)):
        _close(g[0], ref[0], f"vector {i}: poses")
        for name in ref[1]:
            _close(g[1][name], ref[1][name], f"vector {i}: passive {name}")
        _close(g[2], ref[2], f"vector {i}: weighted Jacobian")
        _close(g[3], ref[3], f"vector {i}: J^T u")
    for again, first in ((-2, 0), (-1, 1)):
        for a, b in zip(got[again][:1] + got[again][2:], got[first][:1] + got[first][2:]):
            assert np.array_equal(a, b)
    plan = fused.plan(model.structure, lambda: np.empty(0))
    assert 1 <= len(plan.kept) <= fused.FIXED_KEPT


def test_stacked_factors_are_the_compliance_terms_in_order(robot):
    """`JointTerms.basis` holds each compliance term's f (c . q + c0) in the structure's order,
    computed here by hand (cos or sin of the joint map's sum), and the factors are its rows.
    Catches the factors stacked in another order or of another term."""
    model = make_model("parallelogram+compliance", robot)
    s = model.structure
    q = random_configurations(robot, 7, np.random.default_rng(3))
    terms = joint_terms(s, q)
    assert terms.basis is not None and terms.basis.shape == (len(s.compliance), 7)
    for row, f, term in zip(terms.basis, terms.factors, s.compliance):
        arg = sum(c * q[:, j] for j, c in enumerate(term.coeffs)) + term.offset
        hand = np.cos(arg) if term.func == "cos" else np.sin(arg)
        np.testing.assert_allclose(row, hand, rtol=0, atol=1e-15)
        assert np.shares_memory(f, terms.basis) and np.array_equal(f, row)


def test_terms_sharing_a_gain_take_the_numpy_paths_factor(robot, monkeypatch):
    """A structure whose last two compliance terms share one gain (one parameter deflecting
    by two factors): the compiled pass with the stacked factors (each term's own) gives the
    numpy path's poses and Jacobian (whose basis rows hold the last term's factor for both)
    to 1e-12. Catches the stacked factors read by term where the Jacobian's table reads them
    by gain."""
    s = make_model("parallelogram+compliance", robot).structure
    c = s.compliance
    shared = replace(s, compliance=(*c[:-1], replace(c[-1], gain=c[-2].gain)))
    q = random_configurations(robot, 9, np.random.default_rng(1))
    e = dict.fromkeys(shared.candidates, 1e-3)
    out = {}
    for path in ("numpy", "compiled"):
        monkeypatch.setattr(chain_batch, "compiled", lambda p=path: p == "compiled")
        terms = joint_terms(shared, q)
        out[path] = evaluate(shared, q, e, jacobian=shared.candidates, terms=terms)
    _close(out["compiled"].poses, out["numpy"].poses, "poses")
    _close(out["compiled"].jacobian, out["numpy"].jacobian, "Jacobian")
