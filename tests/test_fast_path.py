"""The batched chain (calib.robot.chain_batch; on the compiled path an evaluation's poses and
Jacobian come from the one pass, calib.robot.kernels_pose) and the fit around it give today's
numbers: poses, frames and Jacobians of every model on a loop robot and plain arms, and three
fits (the whole Jacobian at 90 and 300 poses, by chunks at 5,000), against the outputs the
code before the rewrite saved (scripts/fast_path_reference.py), within 1e-12 relative; and
the batched frames against an independent product of 4x4 DH matrices written here."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from calib.fit.identify import identify
from calib.fit.models import make_model
from calib.robot import chain_batch
from calib.robot.description import load_robot

ROOT = Path(__file__).resolve().parents[1]
REF = np.load(ROOT / "tests" / "data" / "fast_path_reference.npz")
CASES = sorted({k.split("_")[0] for k in REF.files if k.startswith("eval")})
RTOL = 1e-12


def close(got: np.ndarray, want: np.ndarray, what: str) -> None:
    """Equal within RTOL of the array's largest entry (columns of zeros stay zero)."""
    scale = float(np.abs(want).max()) or 1.0
    err = float(np.abs(got - want).max())
    assert err <= RTOL * scale, f"{what}: off by {err:.3g} (scale {scale:.3g})"


@pytest.fixture
def numpy_path(monkeypatch):
    """Evaluations on the numpy code, as a command on a small file runs them (numba not
    loaded: calib.robot.chain_batch.compiled false)."""
    monkeypatch.setattr(chain_batch, "compiled", lambda: False)


def _evaluations() -> dict[str, tuple]:
    out = {}
    for key in CASES:
        stem, name, closure = (str(v) for v in REF[f"{key}_case"])
        robot = load_robot(ROOT / "calib" / "robots" / f"{stem}.toml")
        model = make_model(name, robot, closure=closure)
        ev = model.evaluate(
            REF[f"{key}_q"], REF[f"{key}_x"], base_T=REF[f"{key}_B"], tool_T=REF[f"{key}_T"],
            jacobian=True,
        )  # fmt: skip
        out[key] = (stem, name, closure, ev)
    return out


@pytest.fixture(scope="module")
def evaluations() -> dict[str, tuple]:
    """The evaluations on the compiled kernels (`compiled_path`, for the module)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(chain_batch, "compiled", lambda: True)
        return _evaluations()


@pytest.mark.parametrize("key", CASES)
def test_evaluation_equals_the_saved_one(evaluations, key):
    stem, name, closure, ev = evaluations[key]
    what = f"{stem} {name} {closure}"
    close(ev.poses, REF[f"{key}_poses"], f"{what} poses")
    close(ev.jacobian, REF[f"{key}_J"], f"{what} Jacobian")
    frames = np.stack([ev.frames[n] for n in sorted(ev.frames)])
    close(frames, REF[f"{key}_frames"], f"{what} frames")


def test_the_numpy_path_equals_the_saved_evaluations(numpy_path):
    """The same on the numpy code a small command runs (calib.robot.chain_batch.compiled)."""
    for key, (stem, name, closure, ev) in _evaluations().items():
        what = f"numpy path: {stem} {name} {closure}"
        close(ev.poses, REF[f"{key}_poses"], f"{what} poses")
        close(ev.jacobian, REF[f"{key}_J"], f"{what} Jacobian")


def test_every_kind_of_model_is_covered(evaluations):
    kinds = {(name, closure) for _, name, closure, _ in evaluations.values()}
    assert len(kinds) >= 9  # serial, loop, both closures, compliance, gravity, transmission


# A fit's parameters are not reproducible to 1e-12: changing the measured positions by one
# unit in the last place moves them by 1e-11 to 1e-10 of their largest value (measured on
# these three campaigns: 1.0e-10, 3.0e-11, 1.2e-11), the condition of the problem. The fits
# are held to FIT_RTOL of the largest parameter and a millionth of each one's std.
FIT_RTOL = 1e-9


@pytest.mark.parametrize("path", ["compiled", "numpy"])
@pytest.mark.parametrize("n", [90, 300, 5000])
def test_fit_equals_the_saved_one(n, path, request):
    if path == "compiled":
        request.getfixturevalue("compiled_path")
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from campaigns import campaign

    _, seed, iterations = (int(v) for v in REF[f"fit{n}_seed"])
    model, q, P, R = campaign(n, seed=seed)
    cal = identify(model, q, P, R, robust=False)
    assert cal.iterations == iterations
    want = REF[f"fit{n}_x"]
    off = np.abs(cal.x - want)
    assert off.max() <= FIT_RTOL * np.abs(want).max()
    assert np.all(off <= 1e-6 * np.sqrt(np.diag(REF[f"fit{n}_cov"])))
    close(cal.base_T, REF[f"fit{n}_B"], f"{n} poses: base frame")
    close(cal.tool_T, REF[f"fit{n}_T"], f"{n} poses: tool frame")
    close(np.array([h.cost for h in cal.history]), REF[f"fit{n}_cost"], f"{n} poses: costs")
    cov, want_cov = cal.cov, REF[f"fit{n}_cov"]
    assert np.abs(cov - want_cov).max() <= FIT_RTOL * np.abs(want_cov).max()


def _dh(theta: float, d: float, a: float, alpha: float, beta: float) -> np.ndarray:
    """Rz(theta) Tz(d) Tx(a) Rx(alpha) Ry(beta), written out on its own."""
    c, s = math.cos(theta), math.sin(theta)
    Rz = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    T = np.eye(4)
    T[0, 3], T[2, 3] = a, d
    ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    Rx = np.array([[1, 0, 0, 0], [0, ca, -sa, 0], [0, sa, ca, 0], [0, 0, 0, 1.0]])
    Ry = np.array([[cb, 0, sb, 0], [0, 1, 0, 0], [-sb, 0, cb, 0], [0, 0, 0, 1.0]])
    return Rz @ T @ Rx @ Ry


def test_batched_chain_equals_a_product_of_dh_matrices():
    """Every frame of a random 5-link chain at 4 poses, against the matrix product pose by
    pose: a wrong link, joint or column index in `chain_batch` (the frames of
    `Evaluation.frames` and of a spatial loop on either path) changes some frame."""
    rng = np.random.default_rng(3)
    L, n = 5, 4
    th = rng.uniform(-3, 3, (L, n))
    d, a, alpha, beta = (rng.uniform(-1, 1, L) for _ in range(4))
    B = np.eye(4)
    B[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    B[:3, 3] = rng.normal(size=3)
    G, Gr = chain_batch.chain(
        B, np.cos(th), np.sin(th), chain_batch.link_matrices(d, a, alpha, beta)
    )
    F = chain_batch.matrices(G)  # (L + 1, N, 4, 4)
    T = np.eye(4) @ rng.normal(size=(4, 4))
    T[3] = (0, 0, 0, 1)
    for p in range(n):
        want = B.copy()
        np.testing.assert_allclose(F[0, p], want, atol=1e-14)
        for i in range(L):
            turned = want @ _dh(th[i, p], 0.0, 0.0, 0.0, 0.0)
            np.testing.assert_allclose(chain_batch.matrices(Gr[i])[p], turned, atol=1e-14)
            want = want @ _dh(th[i, p], d[i], a[i], alpha[i], beta[i])
            np.testing.assert_allclose(F[i + 1, p], want, atol=1e-14)
        np.testing.assert_allclose(chain_batch.poses(G[-1], T)[p], want @ T, atol=1e-14)
