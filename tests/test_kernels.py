"""The compiled kernels of the fit's hot path (calib.robot.kernels) against numpy written
apart from them: the pose residuals against rotvec_from_matrix (near 0, in between and beyond
3 rad, where the kernel hands over to the quaternion), the base frame against
kinematics._base_transform (the double loop's); a loop folded flat that the one pass
(calib.robot.kernels_pose) hands back to the numpy code, which names its pose; and the
chain's screws (calib.robot.jacobian, numpy on either path since the component-major
kernels were retired) against np.cross on the (N, 4, 4) frames. The chain's frames are held
to a product of DH matrices in tests/test_fast_path.py, the one pass to the numpy path in
tests/test_fused.py, the whole Jacobian to central differences in
tests/test_model_options.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calib.errors import SingularConfigurationError
from calib.fit.models import make_model
from calib.fit.rigid import fit_residuals as pose_residuals
from calib.robot import chain_batch, kernels
from calib.robot.description import load_robot
from calib.robot.jacobian import _chain_screws
from calib.robot.kinematics import _base_transform, _ChainFrames
from calib.robot.sampling import random_configurations
from calib.robot.structure import BASE_KINDS
from calib.robot.transforms import matrix_from_rotvec, rotvec_from_matrix

RNG = np.random.default_rng(29)


def _close(got: np.ndarray, want: np.ndarray, rtol: float = 1e-13) -> None:
    scale = float(np.abs(want).max()) or 1.0
    assert float(np.abs(got - want).max()) <= rtol * scale


def test_a_loop_folded_flat_is_refused_naming_its_pose(monkeypatch):
    """A pose within the loop's margin of folding flat (the upper arm's and the crank's angles
    0.5 margin apart at pose 3 of 5): the one pass says only that one exists (status 1), the
    numpy code it hands back to raises solve_closure's error naming pose 3, the error of the
    numpy path word for word. Catches the one pass's folded test dropped (a pose computed
    through a loop that has no sound solution) and an error without its pose."""
    from calib.robot import kernels_pose

    model = make_model("parallelogram", load_robot())
    cz = model.structure.closure
    ua, crank = cz.upper_arm, model.structure._by_name[cz.crank]
    q = random_configurations(model.robot, 5, np.random.default_rng(2))
    cu, cc = np.asarray(ua.coeffs), np.asarray(crank.coeffs)
    j = int(np.argmax(np.abs(cu - cc)))  # a joint that turns the one against the other

    def apart(row: np.ndarray) -> float:  # phi_u - phi_c: the commanded angles, no errors
        return float(
            row @ cu + ua.link.theta + ua.offset - (row @ cc + crank.link.theta + crank.offset)
        )

    q[3, j] += (0.5 * cz.margin - apart(q[3])) / (cu - cc)[j]
    assert abs(math.sin(apart(q[3]))) < math.sin(cz.margin)
    statuses = []
    kernel = kernels_pose.evaluate

    def recorded(*args):
        statuses.append(kernel(*args))
        return statuses[-1]

    monkeypatch.setattr(kernels_pose, "evaluate", recorded)
    errors = {}
    for path in ("numpy", "compiled"):
        monkeypatch.setattr(chain_batch, "compiled", lambda p=path: p == "compiled")
        with pytest.raises(SingularConfigurationError) as err:
            model.evaluate(q, np.zeros(len(model.parameters)), jacobian=True)
        assert err.value.pose == 3
        errors[path] = str(err.value)
    assert statuses == [1]
    assert errors["compiled"] == errors["numpy"]


@pytest.mark.parametrize("angle", [1e-14, 1e-6, 0.3, 2.9, 3.05, math.pi - 1e-9])
def test_fit_residuals_equal_the_rotation_vector(angle, compiled_path):
    """The residuals' rotation vector of R_meas R_pred^T at rotations of every size against
    rotvec_from_matrix (the quaternion beyond 3 rad, the series near 0), and the positions'
    differences."""
    n = 40
    axes = RNG.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    predicted = np.tile(np.eye(4), (n, 1, 1))
    predicted[:, :3, :3] = matrix_from_rotvec(RNG.normal(size=(n, 3)))
    predicted[:, :3, 3] = RNG.normal(size=(n, 3))
    rotations = matrix_from_rotvec(angle * axes) @ predicted[:, :3, :3]
    positions = RNG.normal(size=(n, 3))
    r = pose_residuals(predicted, positions, rotations)
    dR = rotations @ np.swapaxes(predicted[:, :3, :3], 1, 2)
    np.testing.assert_allclose(r[:, :3], rotvec_from_matrix(dR), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(r[:, :3], axis=1), angle, rtol=1e-6, atol=1e-15)
    np.testing.assert_array_equal(r[:, 3:], positions - predicted[:, :3, 3])


def test_base_frame_equals_the_base_transform():
    """The base frame and the six base screws against _base_transform's frame and axes."""
    T = np.eye(4)
    T[:3, :3] = matrix_from_rotvec([0.3, -1.2, 2.0])
    T[:3, 3] = [1.0, -2.0, 0.5]
    e = RNG.uniform(-0.1, 0.1, 6)
    B, screws = np.empty((4, 4)), np.empty((6, 7))
    kernels.base_frame(T, e, B, screws)
    want, axes = _base_transform(T, dict(zip(BASE_KINDS, e.tolist())))
    _close(B, want)
    for i, kind in enumerate(BASE_KINDS):
        axis, point = axes[kind]
        _close(screws[i, :3], axis)
        if point is None:
            assert screws[i, 6] == 0.0
        else:
            assert screws[i, 6] == 1.0
            _close(screws[i, 3:6], point)


def test_screws_equal_cross_products_of_the_frames():
    """Each link's five screws at 7 poses against [axis; axis x (p - point)] written on the
    (N, 4, 4) frames with np.cross: a wrong axis, point or sign changes them."""
    L, n = 4, 7
    values = RNG.uniform(-1, 1, (4, L))
    th = RNG.uniform(-3, 3, (L, n))
    B = np.eye(4)
    B[:3, :3] = matrix_from_rotvec(RNG.normal(size=3))
    G, Gr = chain_batch.chain(B, np.cos(th), np.sin(th), chain_batch.link_matrices(*values))
    p = RNG.normal(size=(n, 3))
    empty = chain_batch.LazyFrames({})
    cols = _chain_screws(_ChainFrames(G, Gr, empty, empty, np.zeros((6, 7))), p)
    F, Fr = chain_batch.matrices(G), chain_batch.matrices(Gr)
    for i in range(L):
        z, o, o1 = F[i][:, :3, 2], F[i][:, :3, 3], F[i + 1][:, :3, 3]
        x1, y1 = Fr[i][:, :3, 0], F[i + 1][:, :3, 1]
        want = {
            0: (z, np.cross(z, p - o)),
            1: (x1, np.cross(x1, p - o1)),
            2: (y1, np.cross(y1, p - o1)),
            3: (0 * z, z),
            4: (0 * z, x1),
        }
        for k, (w, v) in want.items():
            _close(cols[k, :3, i].T, w)
            _close(cols[k, 3:, i].T, v)


@pytest.mark.slow
def test_only_a_large_fit_loads_numba():
    """A fresh process: evaluations and a fit of 90 poses run without numba (the numpy path:
    its import and the kernels' load would cost a small command more than the fit), a fit of
    COMPILED_MIN_POSES loads the kernels first. Catches the kernels imported at a module's
    top again, or the threshold's test inverted."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from calib.fit.identify import identify\n"
        "from calib.fit.models import make_model\n"
        "from calib.robot import chain_batch\n"
        "from calib.robot.description import load_robot\n"
        "from calib.robot.sampling import random_configurations\n"
        "import numpy as np\n"
        "model = make_model('parallelogram+compliance', load_robot())\n"
        "q = random_configurations(model.robot, 90, np.random.default_rng(0))\n"
        "P = model.evaluate(q, np.zeros(len(model.parameters))).poses[:, :3, 3]\n"
        "identify(model, q, P + 1e-5, robust=False, drop_unidentifiable=True)\n"
        "small = 'numba' in sys.modules\n"
        "chain_batch.use_kernels_for(chain_batch.COMPILED_MIN_POSES - 1)\n"
        "below = 'numba' in sys.modules or chain_batch.compiled()\n"
        "chain_batch.use_kernels_for(chain_batch.COMPILED_MIN_POSES)\n"
        "print(small, below, 'numba' in sys.modules, chain_batch.compiled())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.stdout.split() == ["False", "False", "True", "True"], out.stderr[-2000:]


def test_the_first_compile_says_so_and_a_cached_load_is_silent(tmp_path, monkeypatch, capsys):
    """The compile after an install takes 10-30 s with nothing else on screen: a line says so.
    The cache test reads numba's index file for the one pass's `evaluate` in the folder numba
    chose (a stand-in module here), so an empty folder (a fresh install) prints and a cached
    one does not."""
    from types import SimpleNamespace

    from calib.robot import chain_batch

    cache = SimpleNamespace(_cache=SimpleNamespace(_cache_path=str(tmp_path)))
    fake = SimpleNamespace(evaluate=cache)
    assert not chain_batch.kernels_cached(fake)
    (tmp_path / "kernels.chain-31.py311.nbi").write_bytes(b"")  # a retired kernel's: not it
    assert not chain_batch.kernels_cached(fake)
    (tmp_path / "kernels_pose.evaluate-40.py311.nbi").write_bytes(b"")
    assert chain_batch.kernels_cached(fake)
    assert chain_batch.kernels_cached(SimpleNamespace(evaluate=None))  # cannot tell: silent

    monkeypatch.setitem(chain_batch._KERNELS, "on", False)
    monkeypatch.setattr(chain_batch, "kernels_cached", lambda kernels: False)
    chain_batch.use_kernels()
    assert "compiling the fit's kernels" in capsys.readouterr().err
    monkeypatch.setitem(chain_batch._KERNELS, "on", False)
    monkeypatch.setattr(chain_batch, "kernels_cached", lambda kernels: True)
    chain_batch.use_kernels()
    assert capsys.readouterr().err == ""
