"""A learned residual correction (`+residual` on any model): kernel ridge regression in joint space.

What the calibrated model leaves (real arms: gear errors, elasticity the model lacks) is often
smooth in the joints. The correction is a 6-vector field f(q) = [dtheta; dp] (a small turn about
the measurement frame's axes at the probe, and a shift [m]) that moves the model's predicted
probe pose: R' = exp(dtheta) R, p' = p + dp. A target at offset o of the probe moves by
dp + dtheta x (R o), so reflector rows of one configuration observe its turn too.

The regression is a Gaussian process (kernel ridge regression with its predicted uncertainty)
on the calibration rows' residuals, each row whitened by its measurement sigma:

- kernel: k(q, q') = exp(-|c(q - q')|^2 / (2 l^2)), c the chord 2 sin(dq / 2) per joint (a turn
  of 360 deg is the same pose), the prior of each component tau^2 sigma^2 (the stated noise of
  that axis, so position and orientation share one tau);
- noise: rho tau^2 per whitened measurement (rho: the regularisation);
- l and rho are chosen by leave-one-configuration-out inside the calibration rows (closed form,
  every target of a configuration held out together), among LENGTHS x RHOS and "no correction":
  the choice with the smallest mean whitened error of the held-out rows. When no correction
  beats none by MIN_GAIN, and by more than one standard error of that gain (the gain's
  scatter over the configurations: on the real FANUC campaign with serial+compliance, one of
  36 leave-one-out folds chose a 2.9 % gain whose standard error was 4.8 %, and predicted its
  held-out configuration 11 % worse), the correction is zero (`active` False), and says so.
- it never extrapolates: the correction is multiplied by a taper of the distance d (in units of
  l) from the query to the nearest calibration configuration, 1 up to D_INSIDE, 0 from D_OUTSIDE
  (a half cosine between). Queries beyond D_INSIDE are reported (`Correction.outside`).

Everything needed to reproduce it (the training joints, residuals, weights and lever arms, l,
rho, tau^2, the weights B of f(q) = taper * sum_g k(q, c_g) B_g) is in PARAMS.json
(`to_dict`); `from_dict` recomputes B from the stored rows and refuses a file where they
disagree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from calib.errors import CalibError
from calib.robot.transforms import matrix_from_rotvec, skew

LENGTHS = (0.1, 0.2, 0.4, 0.8)  # kernel length scales tried [rad, chord]: at most a support
# of 2 x 0.8 rad (92 deg) of joint motion around a calibration configuration
RHOS = tuple(float(r) for r in np.logspace(-2, 3, 11))  # regularisations tried
D_INSIDE = 2.0  # full correction within this many length scales of a calibration configuration
D_OUTSIDE = 3.0  # none beyond this
MAX_MEASUREMENTS = 4000  # whitened scalars a correction is learned from (a Cholesky of that size)
MIN_GAIN = 0.02  # a correction is chosen only when it lowers the inner held-out error by this
LOAD_RTOL = 1e-6  # how closely PARAMS.json's weights must be reproduced from its rows


class CorrectionFileError(CalibError):
    """PARAMS.json's residual_correction is malformed or does not reproduce its weights.
    key: the entry at fault."""

    def __init__(self, message: str, *, key: str) -> None:
        super().__init__(message)
        self.key = key


# --- the kernel and the observation operators -------------------------------------------------


def chord(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """(Na, Nb) squared chord distance sum_j (2 sin((qa_j - qb_j) / 2))^2 [rad^2]
    (= sum_j 2 - 2 cos(qa_j - qb_j))."""
    d2 = 2.0 * qa.shape[1] - 2.0 * (np.cos(qa) @ np.cos(qb).T + np.sin(qa) @ np.sin(qb).T)
    return np.maximum(d2, 0.0)


def taper(d: np.ndarray) -> np.ndarray:
    """1 for d <= D_INSIDE, 0 for d >= D_OUTSIDE, a half cosine between."""
    t = np.clip((d - D_INSIDE) / (D_OUTSIDE - D_INSIDE), 0.0, 1.0)
    return 0.5 * (1.0 + np.cos(math.pi * t))


def operators(lever: np.ndarray) -> np.ndarray:
    """(N, 6, 6) A with residual = A f for f = [dtheta; dp]: rotation rows I, position rows
    [-skew(R o), I] (a turn dtheta moves the target at R o from the probe by dtheta x R o)."""
    n = lever.shape[0]
    A = np.zeros((n, 6, 6))
    A[:, :3, :3] = np.eye(3)
    A[:, 3:, 3:] = np.eye(3)
    A[:, 3:, :3] = -skew(lever)
    return A


@dataclass(frozen=True)
class Rows:
    """What a correction learns from: joints q (N, n) [rad], residuals y (N, 6) [rad x3; m x3]
    (measured minus the model's prediction), weights w (N, 6) (1 / sigma; 0 where nothing was
    measured), lever (N, 3) [m] the target's offset from the probe in the measurement frame,
    and config (N,) each row's configuration (index into the distinct q)."""

    q: np.ndarray
    y: np.ndarray
    w: np.ndarray
    lever: np.ndarray

    @property
    def config(self) -> tuple[np.ndarray, np.ndarray]:
        """The distinct configurations (M, n) and each row's index into them."""
        c, inv = np.unique(np.round(self.q, 12), axis=0, return_inverse=True)
        return c, inv.reshape(-1)


class _Whitened:
    """The rows as whitened scalar measurements: z (n,), their configuration g (n,), row (n,),
    P (n, 6): a_m D^1/2 (a_m the row of w A, D the prior's axis scales sigma^2), D (6,)."""

    def __init__(self, rows: Rows) -> None:
        self.centres, of_row = rows.config
        w = rows.w
        sigma = np.where(w > 0, 1.0 / np.where(w > 0, w, 1.0), 0.0)
        # the prior's scale per axis: the median stated sigma of the axis group
        sr = float(np.median(sigma[:, :3][w[:, :3] > 0])) if np.any(w[:, :3] > 0) else 0.0
        sp = float(np.median(sigma[:, 3:][w[:, 3:] > 0]))
        if sr == 0.0:  # no orientation measured: the turn's prior from the lever arms
            sr = sp / max(float(np.max(np.linalg.norm(rows.lever, axis=1))), 0.05)
        self.D = np.array([sr] * 3 + [sp] * 3) ** 2
        A = operators(rows.lever)
        i, c = np.nonzero(w > 0)
        self.row, self.comp = i, c
        self.g = of_row[i]
        a = w[i, c][:, None] * A[i, c, :]  # (n, 6)
        self.P = a * np.sqrt(self.D)[None, :]
        self.z = rows.y[i, c] * w[i, c]
        self.n_rows = rows.q.shape[0]
        # each configuration's measurements, in order (a stable sort: linear in the rows)
        order = np.argsort(self.g, kind="stable")
        ends = np.cumsum(np.bincount(self.g, minlength=len(self.centres)))
        self.blocks = np.split(order, ends[:-1])
        sizes: dict[int, list[int]] = {}
        for k, b in enumerate(self.blocks):
            sizes.setdefault(len(b), []).append(k)
        self.by_size = {s: np.array(ks) for s, ks in sizes.items()}
        # a measurement that sees both the turn and the shift (a lever arm) couples them;
        # without (one probe) the six components are independent
        self.coupled = bool(np.any(np.any(self.P[:, :3] != 0.0, axis=1)
                                   & np.any(self.P[:, 3:] != 0.0, axis=1)))  # fmt: skip
        # independent components, each seen once per configuration: every [H^-1]_BB diagonal
        self._eig: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self.separable = not self.coupled and all(
            len(np.unique(self.comp[b])) == len(b) for b in self.blocks
        )

    def kernel(self, length: float) -> np.ndarray:
        """K~ (n, n) of the whitened measurements (tau = 1)."""
        Kc = np.exp(-chord(self.centres, self.centres) / (2 * length**2))
        return Kc[np.ix_(self.g, self.g)] * (self.P @ self.P.T)

    def eig(self, length: float) -> tuple[np.ndarray, np.ndarray]:
        """K~ = U diag(lam) U^T (kept: `choose` and the scores of the length it chose share
        it). Without lever arms (one probe) the six components are independent: one
        eigendecomposition per component (36 times cheaper than the whole)."""
        if length not in self._eig:
            self._eig[length] = self._decompose(length)
        return self._eig[length]

    def _decompose(self, length: float) -> tuple[np.ndarray, np.ndarray]:
        if self.coupled:
            lam, U = np.linalg.eigh(self.kernel(length))
            return np.maximum(lam, 0.0), U
        # each component's block of K~ alone (the whole n x n kernel is most of the time at
        # 1,000 poses and never needed here)
        Kc = np.exp(-chord(self.centres, self.centres) / (2 * length**2))
        n = len(self.z)
        U = np.zeros((n, n))
        lam = np.zeros(n)
        col = 0
        # a component whose measurements share one weight has K~_cc = p^2 Kc(g, g): components
        # on the same configurations share the eigenvectors of Kc(g, g), their eigenvalues scaled
        shared: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        for c in range(6):
            m = np.flatnonzero(self.comp == c)
            if m.size == 0:
                continue
            p = self.P[m, c]
            gm, Pm = self.g[m], self.P[m]
            if np.all(p == p[0]):
                key = gm.tobytes()
                if key not in shared:
                    shared[key] = np.linalg.eigh(Kc[np.ix_(gm, gm)] * (Pm @ Pm.T) / p[0] ** 2)
                lc, Uc = shared[key][0] * p[0] ** 2, shared[key][1]
            else:
                lc, Uc = np.linalg.eigh(Kc[np.ix_(gm, gm)] * (Pm @ Pm.T))
            U[m, col : col + m.size] = Uc
            lam[col : col + m.size] = np.maximum(lc, 0.0)
            col += m.size
        return lam, U


def _nearest(centres: np.ndarray, q: np.ndarray, skip_self: bool = False) -> np.ndarray:
    """(Nq,) chord distance [rad] from each q to the nearest of `centres` (itself excluded)."""
    d2 = chord(q, centres)
    if skip_self:  # q is centres
        np.fill_diagonal(d2, np.inf)
    return np.sqrt(np.min(d2, axis=1)) if centres.shape[0] else np.full(q.shape[0], np.inf)


# --- choosing l and rho by leave one configuration out ------------------------------------------


@dataclass(frozen=True)
class Choice:
    """One candidate of the inner cross-validation: length (None: no correction), rho, and the
    mean whitened error of the held-out rows (every configuration held out once)."""

    length: float | None
    rho: float | None
    score: float


def _block_loo(
    w: _Whitened,
    U: np.ndarray,
    lam: np.ndarray,
    rho: float,
    t_self: np.ndarray,
    squares: np.ndarray | None = None,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Leave-one-configuration-out residuals e (n,) whitened (the taper of each configuration's
    distance to the others applied), and each block's [H^-1]_BB (for Mahalanobis scores):
    e_B = [H^-1]_BB^-1 (H^-1 z)_B, H = K~ + rho I = U diag(lam + rho) U^T. squares: U * U,
    when the caller keeps it over several rho (separable rows only)."""
    inv = 1.0 / (lam + rho)
    alpha = U @ (inv * (U.T @ w.z))
    if w.separable:  # [H^-1]_BB diagonal (U is block-diagonal by component): its diagonal alone
        h = (U * U if squares is None else squares) @ inv
        e = w.z - t_self[w.g] * (w.z - alpha / h)
        return e, [h[b] for b in w.blocks]  # the diagonals
    e = np.empty_like(w.z)
    hinv_blocks: list[np.ndarray] = [np.empty((0, 0))] * len(w.blocks)
    for _size, ks in w.by_size.items():
        idx = np.stack([w.blocks[k] for k in ks])  # (b, s)
        UB = U[idx]  # (b, s, n)
        HB = (UB * inv) @ UB.transpose(0, 2, 1)  # a batched product (einsum's was 10x slower)
        eB = np.linalg.solve(HB, alpha[idx][..., None])[..., 0]
        zB = w.z[idx]
        e[idx] = zB - t_self[ks][:, None] * (zB - eB)
        for j, k in enumerate(ks):
            hinv_blocks[k] = HB[j]
    return e, hinv_blocks


def _row_errors(w: _Whitened, e: np.ndarray) -> np.ndarray:
    """(N_rows,) the whitened error norm of each row from per-measurement errors e."""
    out = np.zeros(w.n_rows)
    np.add.at(out, w.row, e**2)
    return np.sqrt(out)


def choose(w: _Whitened, robust: bool = False) -> tuple[Choice, list[Choice]]:
    """The candidate with the smallest mean (robust: median) held-out whitened row error, and
    every candidate tried (the first: no correction). A correction is chosen only when it
    beats none by MIN_GAIN and (the mean) by more than one standard error of the gain
    (`gain_standard_error`): a gain within the configurations' scatter is not evidence."""
    stat = np.median if robust else np.mean
    errors_none = _row_errors(w, w.z)
    none = Choice(None, None, float(stat(errors_none)))
    tried, errors = [none], [errors_none]
    for length in LENGTHS:
        lam, U = w.eig(length)
        t_self = taper(_nearest(w.centres, w.centres, skip_self=True) / length)
        squares = U * U if w.separable else None
        for rho in RHOS:
            e, _ = _block_loo(w, U, lam, rho, t_self, squares)
            errors.append(_row_errors(w, e))
            tried.append(Choice(length, rho, float(stat(errors[-1]))))
    k = min(range(len(tried)), key=lambda i: tried[i].score)
    best = tried[k]
    if best.score > (1.0 - MIN_GAIN) * none.score:  # not worth its variance: none
        return none, tried
    if not robust and none.score - best.score <= gain_standard_error(w, errors_none, errors[k]):
        return none, tried
    return best, tried


def gain_standard_error(w: _Whitened, before: np.ndarray, after: np.ndarray) -> float:
    """The standard error of the mean gain (before - after) over the rows (N_rows,), the
    rows of one configuration taken together (they are held out together, and share its
    error): sqrt(M) std(D_g) / N for the configurations' summed gains D_g (M of them)."""
    of_row = np.zeros(w.n_rows, dtype=int)
    of_row[w.row] = w.g  # every row has a measurement
    D = np.bincount(of_row, weights=before - after, minlength=len(w.centres))
    if len(D) < 2:
        return math.inf
    return math.sqrt(len(D)) * float(np.std(D, ddof=1)) / len(before)


# --- the correction ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Prediction:
    """The correction at query joints: f (N, 6) [rad x3; m x3] (zero where `outside`), its std
    (N, 6) (the prior's far away), the distance (N,) to the nearest calibration configuration in
    length scales, the taper (N,) applied."""

    f: np.ndarray
    std: np.ndarray
    distance: np.ndarray
    taper: np.ndarray

    @property
    def outside(self) -> np.ndarray:
        """(N,) rows beyond D_INSIDE: the correction reduced, zero beyond D_OUTSIDE."""
        return self.distance > D_INSIDE

    @property
    def zeroed(self) -> np.ndarray:
        """(N,) rows where the correction returned to zero (beyond D_OUTSIDE)."""
        return self.distance >= D_OUTSIDE


@dataclass(frozen=True)
class Correction:
    """A learned residual correction (module docstring). active False: the inner
    cross-validation chose none (f = 0 everywhere)."""

    rows: Rows
    length: float | None
    rho: float | None
    tau2: float
    weights: np.ndarray  # (M, 6) B_g
    centres: np.ndarray  # (M, n)
    tried: tuple[Choice, ...] = ()

    @property
    def active(self) -> bool:
        return self.length is not None

    def predict(self, q: npt.ArrayLike, std: bool = False) -> Prediction:
        q = np.atleast_2d(np.asarray(q, dtype=float))
        n = q.shape[0]
        if not self.active:
            zero = np.zeros((n, 6))  # nothing to reduce: no row is "outside"
            return Prediction(zero, zero.copy(), np.full(n, np.nan), np.zeros(n))
        assert self.length is not None
        d2 = chord(q, self.centres)
        d = np.sqrt(np.min(d2, axis=1)) / self.length
        t = taper(d)
        Kq = np.exp(-d2 / (2 * self.length**2))
        f = t[:, None] * (Kq @ self.weights)
        s = self._std(q, Kq) if std else np.zeros_like(f)
        return Prediction(f, s, d, t)

    def _std(self, q: np.ndarray, Kq: np.ndarray) -> np.ndarray:
        """Posterior std (N, 6) of f at q (without the taper)."""
        assert self.rho is not None
        w = _Whitened(self.rows)
        L = np.linalg.cholesky(w.kernel(self.length or 1.0) + self.rho * np.eye(len(w.z)))
        sD = np.sqrt(w.D)
        out = np.empty((q.shape[0], 6))
        for i in range(q.shape[0]):
            # cov(f(q), z_m) / tau^2 = k(q, c_gm) D^1/2 P_m
            C = (Kq[i, w.g][:, None] * w.P) * sD[None, :]  # (n, 6)
            V = np.linalg.solve(L, C)
            var = w.D - np.einsum("ni,ni->i", V, V)
            out[i] = np.sqrt(np.maximum(self.tau2 * var, 0.0))
        return out

    def to_dict(self) -> dict[str, Any]:
        r = self.rows
        return {
            "method": "kernel ridge regression (Gaussian process) in joint space "
            "(calib.fit.residual)",
            "active": self.active,
            "length_scale_rad": self.length,
            "regularisation": self.rho,
            "tau2": self.tau2,
            "taper_length_scales": [D_INSIDE, D_OUTSIDE],
            "joints_rad": r.q.tolist(),
            "residuals": r.y.tolist(),
            "weights_per_row": r.w.tolist(),
            "lever_m": r.lever.tolist(),
            "weights": self.weights.tolist(),
            "inner_cross_validation": [
                {"length_scale_rad": c.length, "regularisation": c.rho, "score": c.score}
                for c in self.tried
            ],
            "note": "cannot be written to a robot controller: a table of joint-space weights, "
            "applied by h4 evaluate / crossvalidate / compensate",
        }


def learn(rows: Rows, robust: bool = False) -> Correction:
    """The correction of `rows` (the calibration's residuals): l and rho by `choose`, tau^2 by
    maximum likelihood, the weights B. CalibError when the rows exceed MAX_MEASUREMENTS."""
    w = _Whitened(rows)
    if len(w.z) > MAX_MEASUREMENTS:
        raise CalibError(
            f"+residual: {len(w.z)} measured coordinates, more than {MAX_MEASUREMENTS} "
            "(the correction solves a system of that size): calibrate from fewer rows"
        )
    best, tried = choose(w, robust)
    if best.length is None:
        return Correction(rows, None, None, 0.0, np.zeros((0, 6)), w.centres[:0], tuple(tried))
    return _fitted(rows, w, best.length, float(best.rho or 0.0), tuple(tried))


def _fitted(
    rows: Rows, w: _Whitened, length: float, rho: float, tried: tuple[Choice, ...]
) -> Correction:
    H = w.kernel(length) + rho * np.eye(len(w.z))
    alpha = np.linalg.solve(H, w.z)
    tau2 = float(w.z @ alpha) / len(w.z)
    # f(q) = sum_m k(q, c_gm) D^1/2 P_m alpha_m = sum_g k(q, c_g) B_g
    contrib = w.P * np.sqrt(w.D)[None, :] * alpha[:, None]
    B = np.zeros((len(w.centres), 6))
    np.add.at(B, w.g, contrib)
    return Correction(rows, length, rho, tau2, B, w.centres, tried)


def correction_from_dict(data: dict[str, Any], where: str = "PARAMS.json") -> Correction:
    """Read back `Correction.to_dict`, recompute its weights from its rows and refuse
    (CorrectionFileError) a file whose weights they do not reproduce to LOAD_RTOL."""
    key = "residual_correction"
    try:
        q = np.array(data["joints_rad"], dtype=float)
        n = q.shape[0]
        rows = Rows(
            q,
            np.array(data["residuals"], dtype=float).reshape(n, 6),
            np.array(data["weights_per_row"], dtype=float).reshape(n, 6),
            np.array(data["lever_m"], dtype=float).reshape(n, 3),
        )
        active = bool(data["active"])
        length = None if data["length_scale_rad"] is None else float(data["length_scale_rad"])
        rho = None if data["regularisation"] is None else float(data["regularisation"])
        stored = np.array(data["weights"], dtype=float).reshape(-1, 6)
    except KeyError as exc:
        raise CorrectionFileError(f"{where}: {key}: missing key {exc.args[0]!r}", key=key) from None
    except (TypeError, ValueError) as exc:
        raise CorrectionFileError(f"{where}: {key}: malformed: {exc}", key=key) from None
    arrays = (rows.q, rows.y, rows.w, rows.lever, stored)
    if q.ndim != 2 or not all(np.all(np.isfinite(a)) for a in arrays):
        raise CorrectionFileError(f"{where}: {key}: joints and weights must be finite", key=key)
    if not active:
        return Correction(rows, None, None, 0.0, np.zeros((0, 6)), q[:0])
    if length is None or rho is None or not (length > 0 and rho > 0):
        raise CorrectionFileError(
            f"{where}: {key}: an active correction needs a positive length_scale_rad and "
            "regularisation", key=key,
        )  # fmt: skip
    w = _Whitened(rows)
    cal = _fitted(rows, w, length, rho, ())
    scale = float(np.abs(cal.weights).max()) or 1.0
    if cal.weights.shape != stored.shape or np.abs(cal.weights - stored).max() > LOAD_RTOL * scale:
        raise CorrectionFileError(
            f"{where}: {key}: its weights are not those its rows give (edited or damaged: "
            "calibrate again)", key=key,
        )  # fmt: skip
    return cal


def apply(poses: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Probe poses (N, 4, 4) moved by the correction f (N, 6): R' = exp(dtheta) R, p' = p + dp."""
    out = poses.copy()
    out[:, :3, :3] = matrix_from_rotvec(f[:, :3]) @ poses[:, :3, :3]
    out[:, :3, 3] += f[:, 3:]
    return out
