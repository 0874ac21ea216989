"""Rigid transforms over batches: pure functions on (..., 4, 4) and (..., 3, 3) arrays.

Names say what comes out of what (`quat_from_matrix`); batches are leading axes.
Quaternions are (w, x, y, z), unit norm.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import numpy.typing as npt
from scipy.linalg import lapack


def dh_transforms(
    theta: npt.ArrayLike, d: float, a: float, alpha: float, beta: float
) -> np.ndarray:
    """Eq. 7: Rz(theta) Tz(d) Tx(a) Rx(alpha) Ry(beta). theta shape (N,) [rad] -> (N, 4, 4)."""
    th = np.asarray(theta, dtype=float)
    c, s = np.cos(th)[..., None], np.sin(th)[..., None]
    M = _rot_xy(float(alpha), float(beta))  # constant part, rotated by Rz(theta)
    T = np.zeros(th.shape + (4, 4))
    T[..., 0, :3] = c * M[0] - s * M[1]
    T[..., 1, :3] = s * M[0] + c * M[1]
    T[..., 2, :3] = M[2]
    T[..., 0, 3] = a * c[..., 0]
    T[..., 1, 3] = a * s[..., 0]
    T[..., 2, 3] = d
    T[..., 3, 3] = 1.0
    return T


def dh_transforms_batch(
    theta: np.ndarray,
    constants: list[tuple[float, float, float, float]],
    cos_sin: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Eq. 7 for L links at once: theta (L, N) [rad], constants [(d, a, alpha, beta)] * L
    -> (L, N, 4, 4). The same as stacking `dh_transforms` per link, with fewer numpy calls.
    cos_sin: cos(theta) and sin(theta) where the caller has them already."""
    c, s = (np.cos(theta), np.sin(theta)) if cos_sin is None else cos_sin
    c, s = c[..., None], s[..., None]
    M = np.stack([_rot_xy(float(al), float(be)) for _, _, al, be in constants])[:, None]
    d = np.array([k[0] for k in constants])[:, None]
    a = np.array([k[1] for k in constants])[:, None]
    T = np.zeros(theta.shape + (4, 4))
    T[..., 0, :3] = c * M[..., 0, :] - s * M[..., 1, :]
    T[..., 1, :3] = s * M[..., 0, :] + c * M[..., 1, :]
    T[..., 2, :3] = M[..., 2, :]
    T[..., 0, 3] = a * c[..., 0]
    T[..., 1, 3] = a * s[..., 0]
    T[..., 2, 3] = d
    T[..., 3, 3] = 1.0
    return T


@functools.lru_cache(maxsize=4096)
def _rot_xy(alpha: float, beta: float) -> np.ndarray:
    M = rot_x(alpha) @ rot_y(beta)
    M.setflags(write=False)
    return M


def rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def transform_from_rt(R: npt.ArrayLike, t: npt.ArrayLike) -> np.ndarray:
    """(..., 3, 3) and (..., 3) -> (..., 4, 4)."""
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float)
    T = np.zeros(np.broadcast_shapes(R.shape[:-2], t.shape[:-1]) + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert_transforms(T: npt.ArrayLike) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    R = np.swapaxes(T[..., :3, :3], -1, -2)
    return transform_from_rt(R, -np.einsum("...ij,...j->...i", R, T[..., :3, 3]))


def skew(v: npt.ArrayLike) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) with skew(v) @ u = v x u."""
    v = np.asarray(v, dtype=float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def rotvec_from_matrix(R: npt.ArrayLike) -> np.ndarray:
    """Log map SO(3) -> rotation vector [rad], (..., 3, 3) -> (..., 3); exact near 0 and pi.

    From the skew part (theta = atan2(sin, cos), accurate down to 0) where the angle is below
    3 rad, through the quaternion near pi (where the skew part vanishes)."""
    R = np.asarray(R, dtype=float)
    w = np.empty(R.shape[:-2] + (3,))
    np.subtract(R[..., 2, 1], R[..., 1, 2], out=w[..., 0])
    np.subtract(R[..., 0, 2], R[..., 2, 0], out=w[..., 1])
    np.subtract(R[..., 1, 0], R[..., 0, 1], out=w[..., 2])
    sin2 = np.sqrt(np.einsum("...i,...i->...", w, w))  # 2 sin(theta)
    cos2 = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0  # 2 cos(theta)
    theta = np.arctan2(sin2, cos2)
    # theta / (2 sin theta), with its series near 0
    small = sin2 <= 1e-12
    if np.any(small):
        k = np.where(small, 0.5 + theta**2 / 12, theta / np.where(small, 1.0, sin2))
    else:
        k = theta / sin2
    w *= k[..., None]
    far = theta > 3.0
    if np.any(far):
        w[far] = rotvec_from_quat(quat_from_matrix(R[far]))
    return w


def matrix_from_rotvec(w: npt.ArrayLike) -> np.ndarray:
    w = np.asarray(w, dtype=float)
    angle = np.linalg.norm(w, axis=-1)
    half = 0.5 * angle
    # sin(x/2)/x with its series near 0
    k = np.where(
        angle > 1e-8, np.sin(half) / np.where(angle > 1e-8, angle, 1.0), 0.5 - angle**2 / 48
    )
    q = np.concatenate([np.cos(half)[..., None], w * k[..., None]], axis=-1)
    return matrix_from_quat(q)


def quat_from_matrix(R: npt.ArrayLike) -> np.ndarray:
    """(..., 3, 3) -> (..., 4) unit quaternion (w, x, y, z) with w >= 0."""
    R = np.asarray(R, dtype=float)
    if R.shape == (3, 3):
        return _quat_from_one_matrix(R)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    # Four candidates; take the best-conditioned one per element (Shepperd's method).
    cand = np.stack(
        [
            np.stack([1 + m00 + m11 + m22, R[..., 2, 1] - R[..., 1, 2],
                      R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1),
            np.stack([R[..., 2, 1] - R[..., 1, 2], 1 + m00 - m11 - m22,
                      R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0]], -1),
            np.stack([R[..., 0, 2] - R[..., 2, 0], R[..., 0, 1] + R[..., 1, 0],
                      1 - m00 + m11 - m22, R[..., 1, 2] + R[..., 2, 1]], -1),
            np.stack([R[..., 1, 0] - R[..., 0, 1], R[..., 0, 2] + R[..., 2, 0],
                      R[..., 1, 2] + R[..., 2, 1], 1 - m00 - m11 + m22], -1),
        ],
        axis=-2,
    )  # fmt: skip
    diag = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22,
                     1 - m00 - m11 + m22], -1)  # fmt: skip
    best = np.argmax(diag, axis=-1)
    q = np.take_along_axis(cand, best[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def _quat_from_one_matrix(R: np.ndarray) -> np.ndarray:
    """quat_from_matrix of one (3, 3) matrix in Python floats, the same operations in the same
    order (bit for bit): a twin's build converts each body's frame one at a time, where the
    batched version's array set-up took 20 times the arithmetic."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = R.tolist()
    diag = (1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22)
    best = max(range(4), key=diag.__getitem__)  # the first of equal ones, as np.argmax
    if best == 0:
        q = (diag[0], m21 - m12, m02 - m20, m10 - m01)
    elif best == 1:
        q = (m21 - m12, diag[1], m01 + m10, m02 + m20)
    elif best == 2:
        q = (m02 - m20, m01 + m10, diag[2], m12 + m21)
    else:
        q = (m10 - m01, m02 + m20, m12 + m21, diag[3])
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    out = np.array(q) / norm
    return out * (-1.0 if out[0] < 0 else 1.0)


def matrix_from_quat(q: npt.ArrayLike) -> np.ndarray:
    """(..., 4) quaternion (w, x, y, z), normalised here -> (..., 3, 3)."""
    qa = np.asarray(q, dtype=float)
    qa = qa / np.linalg.norm(qa, axis=-1, keepdims=True)
    w, x, y, z = qa[..., 0], qa[..., 1], qa[..., 2], qa[..., 3]
    R = np.empty(qa.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def rotvec_from_quat(q: np.ndarray) -> np.ndarray:
    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    angle = 2 * np.arctan2(s, q[..., 0])
    k = np.where(
        s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0 / np.maximum(q[..., 0], 1e-300)
    )
    return v * k[..., None]


def rpy_from_matrix(R: npt.ArrayLike) -> np.ndarray:
    """Roll-pitch-yaw (X, Y, Z fixed axes: R = Rz(yaw) Ry(pitch) Rx(roll)) [rad], (..., 3)."""
    R = np.asarray(R, dtype=float)
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def matrix_from_rpy(rpy: npt.ArrayLike) -> np.ndarray:
    """(..., 3) roll, pitch, yaw [rad] -> (..., 3, 3) R = Rz(yaw) Ry(pitch) Rx(roll): rotations
    about the fixed x, y, z axes in that order (URDF's and pinocchio's `rpy`, scipy's
    `from_euler("xyz")`); the inverse of `rpy_from_matrix` (pitch within +-90 deg)."""
    a = np.asarray(rpy, dtype=float)
    cr, sr = np.cos(a[..., 0]), np.sin(a[..., 0])
    cp, sp = np.cos(a[..., 1]), np.sin(a[..., 1])
    cy, sy = np.cos(a[..., 2]), np.sin(a[..., 2])
    R = np.empty(a.shape[:-1] + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def project_to_rotation(M: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix (in Frobenius norm) to a 3x3 matrix.

    Through LAPACK's dgesdd, the SVD np.linalg.svd calls, without its per-call checks (the
    registration of every fit takes several; np.linalg.svd where LAPACK reports a failure)."""
    U, _, Vt, info = lapack.dgesdd(M)
    if info != 0:
        U, _, Vt = np.linalg.svd(M)
    R = U @ Vt
    if _det3(R) < 0:  # a reflection: flip the axis of the smallest singular value
        U[:, 2] = -U[:, 2]
        R = U @ Vt
    return R


def _det3(R: np.ndarray) -> float:
    """The determinant of a 3x3 matrix (here of U Vt, +1 or -1: only its sign is used)."""
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


def kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """The rigid transform T (4x4) minimising sum |T src_i - dst_i|^2; points (N, 3)."""
    n = src.shape[0]
    cs, cd = src.sum(axis=0) / n, dst.sum(axis=0) / n  # the means, as np.mean computes them
    R = project_to_rotation((dst - cd).T @ (src - cs))
    T = np.zeros((4, 4))
    T[:3, :3] = R
    T[:3, 3] = cd - R @ cs
    T[3, 3] = 1.0
    return T
