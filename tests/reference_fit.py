"""An independent reference calibration: scipy's Levenberg-Marquardt on a redundant
product-of-exponentials model written here (none of calib's kinematics, registration or
solver), for comparing h4's fits fold by fold.

The model: joint screws S_i (unit axis w_i through point p_i, twist (w_i, p_i x w_i)) of the
nominal arm at its zero configuration, taken from an outside source (MuJoCo's model fields, a
URDF or a DH table chained in the test); the measured point (or frame) of target t at joints q

    y = B  E_1 exp(S_1 q_1)  ...  E_n exp(S_n q_n)  X_t

with B the base frame, E_i a full 6-DoF error frame before every joint (the joint's offset
among them: redundant, which LM's damping tolerates) and X_t the target in the world at the
zero configuration (a point, or a frame). Every frame is 6 parameters: a rotation vector r
and a translation t, F = [R(r), t]. The start: the nominal arm (E = I), B and X from a small
LM on those alone, started from the Kabsch fit of the nominal points (no registration of
calib's).

The Jacobian is analytic (`ReferenceFit.jacobian`, checked against central differences in
tests/test_real_campaigns.py). A frame F_k = [R(r_k), t_k] after the prefix P_k (the
product before it) moves the point y by dy = (R_P w) x (y - c_k) + R_P dt for a change
(dr, dt) with w = J_l(r_k) dr, c_k = P_k t_k its origin in the world and J_l SO(3)'s left
Jacobian of the rotation vector (R(r + dr) = exp(J_l(r) dr) R(r) to first order); the
predicted rotation turns by R_P w in the world. A rotation residual log(R_m R^T) changes by
-J_r^-1(log(R_m R^T)) of that turn (J_r the right Jacobian).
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


def left_jacobian(r: np.ndarray) -> np.ndarray:
    """(..., 3, 3) SO(3)'s left Jacobian of rotation vectors (..., 3):
    I + (1 - cos t) / t^2 [r] + (t - sin t) / t^3 [r]^2 (series for small t)."""
    t = np.linalg.norm(r, axis=-1)[..., None, None]
    K = _hat(r)
    small = t < 1e-6
    ts = np.where(small, 1.0, t)
    a = np.where(small, 0.5 - t**2 / 24.0, (1.0 - np.cos(ts)) / ts**2)
    b = np.where(small, 1.0 / 6.0 - t**2 / 120.0, (ts - np.sin(ts)) / ts**3)
    return np.eye(3) + a * K + b * (K @ K)


def right_jacobian_inverse(r: np.ndarray) -> np.ndarray:
    """(..., 3, 3) the inverse of SO(3)'s right Jacobian: I + [r] / 2 + (1 / t^2 - (1 + cos t)
    / (2 t sin t)) [r]^2 (series for small t); log(exp(r) exp(e)) = r + J_r^-1(r) e."""
    t = np.linalg.norm(r, axis=-1)[..., None, None]
    K = _hat(r)
    small = t < 1e-6
    ts = np.where(small, 1.0, t)
    c = np.where(small, 1.0 / 12.0 + t**2 / 720.0,
                 1.0 / ts**2 - (1.0 + np.cos(ts)) / (2.0 * ts * np.sin(ts)))  # fmt: skip
    return np.eye(3) + 0.5 * K + c * (K @ K)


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

    def _links(self, qpos: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, list]:
        """(N, 4, 4) B prod_i E_i exp(S_i q_i), and each frame's (prefix (N, 4, 4) or None for
        the identity, its parameter offset): B, then E_1 ... E_n."""
        T = np.broadcast_to(_frame(p[:6]), (len(qpos), 4, 4)).copy()
        links: list = [(None, 0)]
        for i in range(len(self.screws)):
            links.append((T, 6 + 6 * i))
            T = (
                T
                @ _frame(p[6 + 6 * i : 12 + 6 * i])
                @ twist_exp(self.screws[i] * qpos[:, i : i + 1])
            )
        return T, links

    def chain(self, qpos: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
        """(N, 4, 4) B prod_i E_i exp(S_i q_i)."""
        return self._links(qpos, self.p if p is None else p)[0]

    def _targets(self, p: np.ndarray) -> np.ndarray:
        k = 6 if self.frames else 3
        off = 6 + 6 * len(self.screws)
        return p[off : off + k * self.n_targets].reshape(self.n_targets, k)

    def predict(self, qpos: np.ndarray, target: np.ndarray, p: np.ndarray | None = None):
        """Points (N, 3), or frames (N, 4, 4), of targets `target` (N,) at joints qpos."""
        p = self.p if p is None else p
        return self._predict(self.chain(qpos, p), target, p)

    def _predict(self, T: np.ndarray, target: np.ndarray, p: np.ndarray):
        X = self._targets(p)[target]
        if not self.frames:
            return np.einsum("nij,nj->ni", T[:, :3, :3], X) + T[:, :3, 3]
        F = np.tile(np.eye(4), (len(X), 1, 1))
        F[:, :3, :3] = Rotation.from_rotvec(X[:, :3]).as_matrix()
        F[:, :3, 3] = X[:, 3:]
        return T @ F

    def jacobian(self, qpos: np.ndarray, target: np.ndarray, p: np.ndarray):
        """The prediction (as `predict`) and its derivatives: dy (N, 3, P) of the points (the
        frames' origins) and dw (N, 3, P) of the frames' turn in the world (zero for points)
        (module docstring)."""
        N, P = len(qpos), len(p)
        T, links = self._links(qpos, p)
        pred = self._predict(T, target, p)
        y = pred if not self.frames else pred[:, :3, 3]
        dy, dw = np.zeros((N, 3, P)), np.zeros((N, 3, P))
        for prefix, off in links:
            r, t = p[off : off + 3], p[off + 3 : off + 6]
            if prefix is None:
                R_P, c = np.broadcast_to(np.eye(3), (N, 3, 3)), np.broadcast_to(t, (N, 3))
            else:
                R_P, c = (
                    prefix[:, :3, :3],
                    np.einsum("nij,j->ni", prefix[:, :3, :3], t) + prefix[:, :3, 3],
                )
            M = R_P @ left_jacobian(r)
            dy[:, :, off : off + 3] = -_hat(y - c) @ M
            dy[:, :, off + 3 : off + 6] = R_P
            dw[:, :, off : off + 3] = M
        k, base = (6 if self.frames else 3), 6 + 6 * len(self.screws)
        X = self._targets(p)
        for tt in range(self.n_targets):
            rows = np.flatnonzero(target == tt)
            off = base + k * tt
            R_T = T[rows, :3, :3]
            if self.frames:  # the rotation turns the frame, not its origin
                dw[rows, :, off : off + 3] = R_T @ left_jacobian(X[tt, :3])
            dy[rows, :, off + k - 3 : off + k] = R_T
        return pred, dy, dw


def _residuals(
    fit: ReferenceFit, p: np.ndarray, qpos, target, measured, rotations, sigma
) -> np.ndarray:
    pred = fit.predict(qpos, target, p)
    return _stack(fit, pred, measured, rotations, sigma)[0]


def _stack(fit, pred, measured, rotations, sigma):
    """The residual vector, and (frames) the rotation residuals (N, 3) unscaled."""
    if not fit.frames:
        return ((measured - pred) / sigma[0]).ravel(), None
    dp = (measured - pred[:, :3, 3]) / sigma[0]
    dR = rotations @ np.swapaxes(pred[:, :3, :3], 1, 2)
    phi = Rotation.from_matrix(dR).as_rotvec()
    return np.concatenate([dp, phi / sigma[1]], axis=1).ravel(), phi


def _residual_jacobian(fit, p, qpos, target, measured, rotations, sigma) -> np.ndarray:
    """d residuals / dp (analytic): -dy / sigma_p, and -J_r^-1(phi) dw / sigma_r."""
    pred, dy, dw = fit.jacobian(qpos, target, p)
    N = len(qpos)
    if not fit.frames:
        return (-dy / sigma[0]).reshape(3 * N, -1)
    _, phi = _stack(fit, pred, measured, rotations, sigma)
    dr = -np.einsum("nij,njp->nip", right_jacobian_inverse(phi), dw) / sigma[1]
    return np.concatenate([-dy / sigma[0], dr], axis=1).reshape(6 * N, -1)


def fit_reference(
    screws: np.ndarray,
    qpos: np.ndarray,
    target: np.ndarray,
    measured: np.ndarray,
    rotations: np.ndarray | None = None,
    sigma: tuple[float, float] = (1.0, 1.0),
    x_start: np.ndarray | None = None,
) -> ReferenceFit:
    """LM ('lm', MINPACK, the analytic Jacobian) on the redundant model from the nominal arm;
    measured (N, 3) positions [m] of targets `target` (N,) (and rotations (N, 3, 3) for
    frames); sigma: position [m] and rotation [rad] weights. x_start (T, 3): each target's
    starting point in the world at the zero configuration (e.g. the nominal flange's origin)."""
    n, k = len(screws), 3 if rotations is None else 6
    nt = int(target.max()) + 1
    fit = ReferenceFit(np.asarray(screws, float), np.zeros(6 + 6 * n + k * nt), nt, k == 6)
    args = (qpos, target, measured, rotations, sigma)
    small = _registration(fit, args, x_start)
    fit.p = small
    r = least_squares(
        lambda p: _residuals(fit, p, *args), small,
        jac=lambda p: _residual_jacobian(fit, p, *args),
        method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=20000,
    )  # fmt: skip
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


def _registration(fit: ReferenceFit, args: tuple, x_start) -> np.ndarray:
    """The nominal arm (E = I) with the base and the targets fitted alone (LM), from the
    base that Kabsch puts on the nominal points x_start (each target's start in the world
    at the zero configuration, e.g. the flange) and, for frames, each target's rotation
    from its first row."""
    qpos, target, measured, rotations, _ = args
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

    def full(sub: np.ndarray) -> np.ndarray:
        p = p0.copy()
        p[free] = sub
        return p

    r = least_squares(
        lambda s: _residuals(fit, full(s), *args), p0[free],
        jac=lambda s: _residual_jacobian(fit, full(s), *args)[:, free],
        method="lm", max_nfev=5000,
    )  # fmt: skip
    return full(r.x)
