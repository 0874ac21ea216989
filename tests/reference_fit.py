"""An independent reference calibration: scipy's Levenberg-Marquardt on a redundant
product-of-exponentials model written here (none of calib's kinematics, registration or
solver), for comparing h4's fits fold by fold.

The model: joint screws S_i (unit axis w_i through point p_i, twist (w_i, p_i x w_i)) of the
nominal arm at its zero configuration, taken from an outside source (MuJoCo's model fields, a
URDF or a DH table chained in the test); the measured point (or frame) of target t at joints q

    y = B  exp(e_1) exp(S_1 q_1)  ...  exp(e_n) exp(S_n q_n)  X_t

with B the base frame (6 parameters), e_i a full 6-DoF error frame before every joint (6
each, the joint's offset among them: redundant, which LM's damping tolerates) and X_t the
target in the world at the zero configuration (3 for a point, 6 for a frame). The start: the
nominal arm (e = 0), B and X from a small LM on those alone, started from the 24 rotations
of the cube and the best kept (no registration of calib's).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation


def screws_from_axes(axes: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(n, 6) twists (w, v = p x w) of unit axes (n, 3) through points (n, 3), for
    exp([w] theta) about the axis through p: v = -w x p."""
    w = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    return np.concatenate([w, np.cross(points, w)], axis=1)


def _hat(w: np.ndarray) -> np.ndarray:
    """(..., 3, 3) skew matrices."""
    out = np.zeros((*w.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


def twist_exp(xi: np.ndarray) -> np.ndarray:
    """(..., 4, 4) exp of twists (..., 6) = (w, v): rotation by Rodrigues, translation
    (I theta + (1 - cos) W + (theta - sin) W^2) v / theta with W = [w / theta]."""
    xi = np.asarray(xi, float)
    w, v = xi[..., :3], xi[..., 3:]
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    small = th < 1e-9
    t = np.where(small, 1.0, th)
    W = _hat(w) / t
    eye = np.broadcast_to(np.eye(3), W.shape)
    R = eye + np.sin(t) * W + (1 - np.cos(t)) * (W @ W)
    V = eye * t + (1 - np.cos(t)) * W + (t - np.sin(t)) * (W @ W)
    R = np.where(small, eye + _hat(w), R)
    V = np.where(small, eye + 0.5 * _hat(w), V / t)
    out = np.zeros((*xi.shape[:-1], 4, 4))
    out[..., :3, :3] = R
    out[..., :3, 3] = (V @ v[..., None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def _frame(p: np.ndarray) -> np.ndarray:
    """4x4 of a 6-vector (rotation vector, translation)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(p[:3]).as_matrix()
    T[:3, 3] = p[3:]
    return T


@dataclass
class ReferenceFit:
    """A fitted reference model: screws (n, 6), parameters, number of targets, points or
    frames, the final cost and LM's evaluation count."""

    screws: np.ndarray
    p: np.ndarray
    n_targets: int
    frames: bool
    cost: float = 0.0
    nfev: int = 0
    status: int = 0

    def chain(self, qpos: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
        """(N, 4, 4) B prod_i exp(e_i) exp(S_i q_i)."""
        p = self.p if p is None else p
        n = len(self.screws)
        T = np.broadcast_to(_frame(p[:6]), (len(qpos), 4, 4)).copy()
        for i in range(n):
            E = twist_exp(p[6 + 6 * i : 12 + 6 * i])
            T = T @ E @ twist_exp(self.screws[i] * qpos[:, i : i + 1])
        return T

    def _targets(self, p: np.ndarray) -> np.ndarray:
        k = 6 if self.frames else 3
        off = 6 + 6 * len(self.screws)
        return p[off : off + k * self.n_targets].reshape(self.n_targets, k)

    def predict(self, qpos: np.ndarray, target: np.ndarray, p: np.ndarray | None = None):
        """Points (N, 3), or frames (N, 4, 4), of targets `target` (N,) at joints qpos."""
        p = self.p if p is None else p
        T = self.chain(qpos, p)
        X = self._targets(p)[target]
        if not self.frames:
            return np.einsum("nij,nj->ni", T[:, :3, :3], X) + T[:, :3, 3]
        return T @ np.array([_frame(x) for x in X])


def _residuals(
    fit: ReferenceFit, p: np.ndarray, qpos, target, measured, rotations, sigma
) -> np.ndarray:
    pred = fit.predict(qpos, target, p)
    if not fit.frames:
        return ((measured - pred) / sigma[0]).ravel()
    dp = (measured - pred[:, :3, 3]) / sigma[0]
    dR = rotations @ np.swapaxes(pred[:, :3, :3], 1, 2)
    dr = Rotation.from_matrix(dR).as_rotvec() / sigma[1]
    return np.concatenate([dp, dr], axis=1).ravel()


def fit_reference(
    screws: np.ndarray,
    qpos: np.ndarray,
    target: np.ndarray,
    measured: np.ndarray,
    rotations: np.ndarray | None = None,
    sigma: tuple[float, float] = (1.0, 1.0),
    x_start: np.ndarray | None = None,
) -> ReferenceFit:
    """LM ('lm', MINPACK) on the redundant model from the nominal arm; measured (N, 3)
    positions [m] of targets `target` (N,) (and rotations (N, 3, 3) for frames); sigma:
    position [m] and rotation [rad] weights. x_start (T, 3): each target's starting point in
    the world at the zero configuration (e.g. the nominal flange's origin)."""
    n, k = len(screws), 3 if rotations is None else 6
    nt = int(target.max()) + 1
    fit = ReferenceFit(np.asarray(screws, float), np.zeros(6 + 6 * n + k * nt), nt, k == 6)
    small = _registration(fit, qpos, target, measured, rotations, sigma, x_start)
    fit.p = small

    def fun(p: np.ndarray) -> np.ndarray:
        return _residuals(fit, p, qpos, target, measured, rotations, sigma)

    r = least_squares(fun, small, method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=20000)
    fit.p, fit.cost, fit.nfev, fit.status = r.x, float(r.cost), int(r.nfev), int(r.status)
    return fit


def kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """4x4 rigid T minimising |T a - b| over point pairs (N, 3) (SVD; no reflection)."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    U, _, Vt = np.linalg.svd((a - ca).T @ (b - cb))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, cb - R @ ca
    return T


def _registration(fit, qpos, target, measured, rotations, sigma, x_start) -> np.ndarray:
    """The nominal arm (e = 0) with the base and the targets fitted alone (LM), from the
    base that Kabsch puts on the nominal points x_start (each target's start in the world
    at the zero configuration, e.g. the flange) and, for frames, each target's rotation
    from its first row."""
    n, k, nt = len(fit.screws), 6 if fit.frames else 3, fit.n_targets
    off = 6 + 6 * n
    free = np.r_[0:6, off : off + k * nt]
    p0 = np.zeros_like(fit.p)
    T = fit.chain(qpos, p0)
    X = np.asarray(x_start, float)[target]
    nominal = np.einsum("nij,nj->ni", T[:, :3, :3], X) + T[:, :3, 3]
    B = kabsch(nominal, measured)
    p0[:3] = Rotation.from_matrix(B[:3, :3]).as_rotvec()
    p0[3:6] = B[:3, 3]
    for t in range(nt):
        p0[off + k * t + k - 3 : off + k * (t + 1)] = x_start[t]
        if k == 6:
            i = int(np.flatnonzero(target == t)[0])
            Rt = (B[:3, :3] @ T[i, :3, :3]).T @ rotations[i]
            p0[off + 6 * t : off + 6 * t + 3] = Rotation.from_matrix(Rt).as_rotvec()

    def fun(sub: np.ndarray) -> np.ndarray:
        p = p0.copy()
        p[free] = sub
        return _residuals(fit, p, qpos, target, measured, rotations, sigma)

    r = least_squares(fun, p0[free], method="lm", max_nfev=5000)
    p = p0.copy()
    p[free] = r.x
    return p
