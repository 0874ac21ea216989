"""The one-pass compiled evaluation (calib.robot.kernels_pose through calib.robot.fused)
against the numpy path a small command runs (calib.robot.chain_batch.compiled false): poses,
passive angles, frames and the Jacobian, weighted or not, of every kind of chain model, at
MANY poses (a whole tile and a short one) and at 5 (one short tile), with the joint terms and
without; and a loop that cannot close raises the numpy path's error."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calib.errors import SingularConfigurationError
from calib.fit.models import make_model
from calib.robot import chain_batch, fused, kernels_pose
from calib.robot.description import load_robot
from calib.robot.kinematics import joint_terms
from calib.robot.sampling import random_configurations
from calib.robot.transforms import matrix_from_rotvec, transform_from_rt

MANY = kernels_pose.TILE + 13  # poses: a whole tile and a short one

ROOT = Path(__file__).resolve().parents[1]
CASES = [
    ("smart_h4", "parallelogram+compliance"),
    ("smart_h4", "parallelogram+gravity"),
    ("smart_h4", "parallelogram+compliance+transmission"),
    ("smart_h4", "serial+compliance"),
    ("abb_irb4400l", "parallelogram+compliance"),
    ("kuka_kr6r900sixx", "serial+gravity"),
    ("ur10e", "serial+compliance+transmission"),
]
RTOL = 1e-12


def _close(got: np.ndarray, want: np.ndarray, what: str) -> None:
    scale = float(np.abs(want).max()) or 1.0
    err = float(np.abs(got - want).max())
    assert err <= RTOL * scale, f"{what}: off by {err:.3g} (scale {scale:.3g})"


def _problem(stem: str, name: str, n: int):
    robot = load_robot(ROOT / "calib" / "robots" / f"{stem}.toml")
    model = make_model(name, robot)
    rng = np.random.default_rng(len(name) + n)
    q = random_configurations(robot, n, rng)
    x = rng.uniform(-2e-3, 2e-3, len(model.parameters))  # every error, gains included
    base_T = transform_from_rt(matrix_from_rotvec([0.1, -0.2, 2.0]), [3.0, 1.5, -0.4])
    tool_T = transform_from_rt(matrix_from_rotvec([0.0, 0.3, 0.1]), [0.1, 0.02, 0.15])
    w = rng.uniform(0.5, 2.0, (6, n))
    w[:3, 1] = 0.0  # a pose without orientation
    return model, q, x, base_T, tool_T, w


def _both(model, q, x, base_T, tool_T, w, monkeypatch, use_terms: bool):
    """The evaluation on the numpy path and on the compiled one, each with the Jacobian
    weighted into memory, unweighted, and the poses alone."""
    out = {}
    for path in ("numpy", "compiled"):
        monkeypatch.setattr(chain_batch, "compiled", lambda p=path: p == "compiled")
        terms = joint_terms(model.structure, q) if use_terms else None
        kw = {"base_T": base_T, "tool_T": tool_T, "terms": terms}
        buf = np.full((len(model.parameters), 6, len(q)), 7.0)
        weighted = model.evaluate(q, x, jacobian=True, out=buf, row_weights=w, **kw)
        assert np.shares_memory(weighted.jacobian, buf)
        plain = model.evaluate(q, x, jacobian=True, **kw)
        alone = model.evaluate(q, x, **kw)
        out[path] = (weighted, plain, alone)
    return out


@pytest.mark.parametrize("n", [MANY, 5])
@pytest.mark.parametrize("use_terms", [True, False])
@pytest.mark.parametrize(("stem", "name"), CASES)
def test_the_one_pass_equals_the_numpy_path(stem, name, use_terms, n, monkeypatch):
    """Catches a wrong row of the angles' table (a turned link's sign, a deflected link
    turned, the upper arm's or crank's cosines for the loop), a wrong formula of the loop's
    passive cosines, a link, screw or column term out of place, a row weighted by another's
    weight, and the poses of a short tile left out; and a four-bar that hands every pose back
    to the numpy code (a wrong length that leaves the loop unable to close: the results are
    then the numpy path's own)."""
    model, q, x, base_T, tool_T, w = _problem(stem, name, n)
    assert fused.applies(model.structure)
    calls = []
    kernel = kernels_pose.evaluate

    def counted(*a):
        calls.append(kernel(*a))
        return calls[-1]

    monkeypatch.setattr(kernels_pose, "evaluate", counted)
    got = _both(model, q, x, base_T, tool_T, w, monkeypatch, use_terms)
    assert calls == [0, 0, 0]  # the compiled evaluations all took the one pass, to its end
    (wn, pn, an), (wc, pc, ac) = got["numpy"], got["compiled"]
    what = f"{stem} {name}"
    for ev_c, ev_n in ((wc, wn), (pc, pn), (ac, an)):
        _close(ev_c.poses, ev_n.poses, f"{what}: poses")
        assert ev_c.passive.keys() == ev_n.passive.keys()
        for k in ev_n.passive:
            _close(ev_c.passive[k], ev_n.passive[k], f"{what}: passive angle {k}")
    _close(pc.jacobian, pn.jacobian, f"{what}: Jacobian")
    _close(wc.jacobian, wn.jacobian, f"{what}: weighted Jacobian")
    np.testing.assert_array_equal(wc.jacobian, pc.jacobian * w.T[:, :, None])
    assert ac.jacobian is None
    assert list(ac.frames) == list(an.frames)
    for k in an.frames:
        _close(ac.frames[k], an.frames[k], f"{what}: frame {k}")


def test_a_spatial_loop_keeps_the_numpy_path():
    """The spatial closure's derivatives need the frames: its structure is not the one
    pass's (it is evaluated on the numpy code on either path)."""
    model = make_model("parallelogram+compliance", load_robot(), closure="spatial")
    assert not fused.applies(model.structure)


def test_a_loop_that_cannot_close_raises_the_numpy_paths_error(monkeypatch):
    """The kernel's status hands the evaluation back to the component-major code, which
    names the pose: the same error as the numpy path, not a NaN pose."""
    model, q, _, base_T, tool_T, _ = _problem("smart_h4", "parallelogram+compliance", 45)
    x = np.zeros(len(model.parameters))
    x[model.parameters.index("a_3p")] = 5.0  # a coupler far too long to close the loop
    errors = {}
    for path in ("numpy", "compiled"):
        monkeypatch.setattr(chain_batch, "compiled", lambda p=path: p == "compiled")
        with pytest.raises(SingularConfigurationError) as info:
            model.evaluate(q, x, jacobian=True, base_T=base_T, tool_T=tool_T)
        errors[path] = str(info.value)
    assert errors["compiled"] == errors["numpy"]


def _transpose_times(J: np.ndarray, u: np.ndarray) -> np.ndarray:
    """J^T u of a (N, 6, P) Jacobian and a (6, N) u, summed here."""
    return np.einsum("irj,ri->j", J, u)


@pytest.mark.parametrize("n", [MANY, 5])
@pytest.mark.parametrize("use_terms", [True, False])
@pytest.mark.parametrize(("stem", "name"), CASES)
def test_the_one_pass_times_u_equals_the_jacobians_transpose(stem, name, use_terms, n, monkeypatch):
    """evaluate(times=u) on the one pass (J^T u without the Jacobian written) against the
    numpy path's Jacobian transposed times u, to 1e-13 of the largest, and its poses the
    numpy path's: catches a wrong sign in a screw's product with u, a row of u paired with
    another row of the screw, a factor of a term dropped, a pose or a tile's poses left out
    of the sum (the short one above all) and u read at another pose."""
    model, q, x, base_T, tool_T, _ = _problem(stem, name, n)
    u = np.random.default_rng(n).normal(size=(6, n))
    u[:3, 1] = 0.0  # a pose without orientation
    modes = []
    kernel = kernels_pose.evaluate

    def counted(*a):
        status = kernel(*a)
        modes.append((a[14], status))  # (a status other than 0 hands back to the numpy code)
        return status

    monkeypatch.setattr(kernels_pose, "evaluate", counted)
    kw = {"base_T": base_T, "tool_T": tool_T}
    got = {}
    for path in ("numpy", "compiled"):
        monkeypatch.setattr(chain_batch, "compiled", lambda p=path: p == "compiled")
        kw["terms"] = joint_terms(model.structure, q) if use_terms else None
        got[path] = model.evaluate(q, x, jacobian=True, times=u, **kw)
    assert modes == [(kernels_pose.TIMES, 0)]
    J = model.evaluate(q, x, jacobian=True, **kw).jacobian  # numpy path (the last set)
    want = _transpose_times(J, u)
    what = f"{stem} {name}"
    for path, ev in got.items():
        assert ev.jacobian is None
        assert np.abs(ev.times - want).max() <= 1e-13 * np.abs(want).max(), f"{what}: {path}"
    _close(got["compiled"].poses, got["numpy"].poses, f"{what}: poses")


@pytest.mark.parametrize("which", ["spatial loop", "double loop"])
def test_times_off_the_one_pass_is_the_jacobians_transpose(which, monkeypatch):
    """A spatial loop and the palletizer's double loop, which the one pass does not take,
    give J^T u as their Jacobian transposed times u (bit for bit the product of the Jacobian
    evaluated alone) on the compiled path too."""
    monkeypatch.setattr(chain_batch, "compiled", lambda: True)
    if which == "spatial loop":
        model = make_model("parallelogram+compliance", load_robot(), closure="spatial")
    else:
        model = make_model("parallelogram", load_robot("abb_irb460"))
    rng = np.random.default_rng(8)
    q = random_configurations(model.robot, 12, rng)
    x = rng.uniform(-1e-4, 1e-4, len(model.parameters))
    u = rng.normal(size=(6, 12))
    ev = model.evaluate(q, x, jacobian=True, times=u)
    J = model.evaluate(q, x, jacobian=True).jacobian
    assert ev.jacobian is None
    Jt = J.transpose(2, 1, 0)
    np.testing.assert_array_equal(ev.times, Jt.reshape(Jt.shape[0], -1) @ u.reshape(-1))
    assert np.abs(ev.times - _transpose_times(J, u)).max() <= 1e-13 * np.abs(ev.times).max()
