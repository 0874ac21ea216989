"""The rigid frames between a robot and its tracker: `register` (base_T and tool_T from nominal
flange poses and measurements, the fit's starting point), `RegistrationSums` (the same from
sums of the poses folded in chunk by chunk: the fit by chunks'), and `pose_residuals` (a
pose's rotation and position residuals). Split from calib.fit.identify (issue 27, phase 2).
"""

from __future__ import annotations

import numpy as np

from calib.robot import chain_batch
from calib.robot.transforms import (
    kabsch,
    matrix_from_rotvec,
    project_to_rotation,
    rotvec_from_matrix,
    transform_from_rt,
)


def pose_residuals(
    predicted: np.ndarray, positions: np.ndarray, rotations: np.ndarray
) -> np.ndarray:
    """(N, 6) measured minus predicted: [rotation vector of R_meas R_pred^T; position]."""
    dR = rotations @ np.swapaxes(predicted[:, :3, :3], -1, -2)
    out = np.empty((predicted.shape[0], 6))
    out[:, :3] = rotvec_from_matrix(dR)
    np.subtract(positions, predicted[:, :3, 3], out=out[:, 3:])
    return out


def fit_residuals(
    predicted: np.ndarray, positions: np.ndarray, rotations: np.ndarray
) -> np.ndarray:
    """`pose_residuals` compiled where the evaluations are (`calib.robot.chain_batch.compiled`),
    for the fit's iterations (`calib.robot.kernels.pose_residuals`; the rotations beyond 3 rad
    through the quaternion, as there). Equal to it at rounding
    level (tests/test_kernels.py); the registration of `h4 evaluate --register`, whose
    finite differences amplify rounding, keeps the numpy one its golden outputs were made
    with."""
    if not chain_batch.compiled():
        return pose_residuals(predicted, positions, rotations)
    from calib.robot import kernels

    out = np.empty((predicted.shape[0], 6))
    if kernels.pose_residuals(predicted, positions, rotations, out):
        return pose_residuals(predicted, positions, rotations)
    return out


def register(
    flange: np.ndarray,
    positions: np.ndarray,
    rotations: np.ndarray | None = None,
    has_orientation: np.ndarray | None = None,
    iterations: int = 20,
    tolerance: float = 1e-5,
    tool_position: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Rigid registration: base_T, tool_T with measured ~ base_T @ flange @ tool_T.

    tool_position: the tool translation (3,) [m] as far as it is known: where the
    measurements leave the translations' split undetermined (a flange the loops keep level: the
    probe's height along it is the base's), the split that puts the tool nearest it.

    flange: (N, 4, 4) nominal flange poses in the robot base frame; positions (N, 3) and
    rotations (N, 3, 3) measured in the tracker frame. With orientations: Kabsch on positions
    for a first base rotation, then alternating rotation averages for the base and tool
    rotations (rows with orientation only) until they move by less than `tolerance`, then
    linear least squares for both translations. Without: alternating Kabsch and the
    translations, the tool rotation I. A starting point for Gauss-Newton, which refines both.
    """
    RF, pF = flange[:, :3, :3], flange[:, :3, 3]
    # sum_i RF_i for the translations: summed over the whole 4 x 4 poses, which numpy reads
    # contiguously (in half the time of the 3 x 3 blocks), each element in the same order
    RF_sum = flange.sum(axis=0)[:3, :3]
    use_rot = (
        rotations is not None and has_orientation is not None and bool(np.any(has_orientation))
    )
    t_T = np.zeros(3)
    R_T = np.eye(3)
    B = kabsch(pF, positions)
    R_B = B[:3, :3]
    if use_rot:
        # Rotations alone: R_M = R_B R_F R_T; alternate the two rotation averages.
        assert rotations is not None and has_orientation is not None
        m = np.asarray(has_orientation)
        # every pose oriented (the common case): the arrays themselves, the same numbers as
        # the rows taken (no 7 MB gathers per 100,000 poses, issue 29)
        RFm, RMm = (RF, rotations) if m.all() else (RF[m], rotations[m])
        # C[b, a, c, d] = sum_i RF_i[b, a] RM_i[c, d], one 9 x 9 product
        k = RFm.shape[0]
        C = (RFm.reshape(k, 9).T @ RMm.reshape(k, 9)).reshape(3, 3, 3, 3)
        R_B, R_T = _rotation_averages(C, R_B, iterations, tolerance)
        t_B, t_T = _translations(R_B, RF, pF, positions, tool_position, RF_sum)
        return transform_from_rt(R_B, t_B), transform_from_rt(R_T, t_T)
    for _ in range(iterations):
        previous = B
        _, t_T = _translations(B[:3, :3], RF, pF, positions, tool_position, RF_sum)
        B = kabsch(pF + RF @ t_T, positions)
        if np.abs(B - previous).max() < tolerance:
            break
    return B, transform_from_rt(R_T, t_T)


# A flange pose's 16 numbers, row by row: its rotation's 9, its position's 3 (then 0, 0, 0, 1)
_ROT = np.array([0, 1, 2, 4, 5, 6, 8, 9, 10])
_POS = np.array([3, 7, 11])


class RegistrationSums:
    """`register` from sums over the poses, added chunk by chunk (issue 29, branch regsum):
    what it takes from the poses (RF_i, pF_i) and measurements (RM_i, p_i) is sums of products
    of the two, so a chunk's poses can be folded in as they are evaluated and dropped; then
    `register` solves in O(1) by the same steps (Kabsch, rotation averages, translations).

    Kept (F_i a flange pose's 16 numbers, p'_i = p_i - shift with shift the first chunk's mean
    position, so that the products of the tracker's metres do not cancel in Kabsch's
    cross-covariance): the poses n; sum F_i; sum_i RF_i^T pF_i; sum p'_i; sum F_i p'_i^T
    (Kabsch's cross-covariance, and sum_i RF_i^T R_B^T p_i for any R_B); over the poses with
    a rotation, their count and sum F_i (x) RM_i (the rotation averages' 9 x 9 product)."""

    def __init__(self) -> None:
        self.n = 0
        self.oriented = 0
        self.shift: np.ndarray | None = None
        self.flange = np.zeros(16)
        self.flange_turned = np.zeros(3)
        self.positions = np.zeros(3)
        self.cross = np.zeros((16, 3))
        self.rotations = np.zeros((16, 9))

    def add(
        self,
        flange: np.ndarray,
        positions: np.ndarray,
        rotations: np.ndarray | None = None,
        has_orientation: np.ndarray | None = None,
    ) -> None:
        """Fold in a chunk: its flange poses (k, 4, 4), positions (k, 3), rotations (k, 3, 3)
        measured where has_orientation (k,) (None: positions only)."""
        k = flange.shape[0]
        if k == 0:
            return
        F = flange.reshape(k, 16)
        if self.shift is None:
            self.shift = positions.sum(axis=0) / k
        p = positions - self.shift
        ones = np.ones(k)  # the sums as products: numpy's sums over the poses took 5-10x longer
        self.n += k
        self.flange += ones @ F
        rows = flange.reshape(4 * k, 4)  # the poses' rows: the last, (0, 0, 0, 1), adds 0
        self.flange_turned += rows[:, :3].T @ rows[:, 3]  # sum_i RF_i^T pF_i
        self.positions += ones @ p
        self.cross += F.T @ p
        if rotations is None or has_orientation is None:
            return
        m = np.asarray(has_orientation)
        Fm, RM = (F, rotations) if m.all() else (F[m], rotations[m])
        self.oriented += Fm.shape[0]
        self.rotations += Fm.T @ RM.reshape(-1, 9)

    def register(
        self,
        iterations: int = 20,
        tolerance: float = 1e-5,
        tool_position: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """base_T, tool_T as `register` finds them from the poses summed here."""
        if self.n == 0:
            raise ValueError("no poses to register")
        t_T = np.zeros(3)
        B = self._kabsch(t_T)
        if self.oriented:
            C = self.rotations[_ROT].reshape(3, 3, 3, 3)
            R_B, R_T = _rotation_averages(C, B[:3, :3], iterations, tolerance)
            t_B, t_T = self._translations(R_B, tool_position)
            return transform_from_rt(R_B, t_B), transform_from_rt(R_T, t_T)
        for _ in range(iterations):
            previous = B
            _, t_T = self._translations(B[:3, :3], tool_position)
            B = self._kabsch(t_T)
            if np.abs(B - previous).max() < tolerance:
                break
        return B, transform_from_rt(np.eye(3), t_T)

    def _kabsch(self, t_T: np.ndarray) -> np.ndarray:
        """kabsch(pF + RF t_T, positions) from the sums."""
        n, SR = self.n, self.flange[_ROT].reshape(3, 3)
        src = self.flange[_POS] + SR @ t_T  # sum_i (pF_i + RF_i t_T)
        # D[b, a, c] = sum_i RF_i[b, a] p'_i[c]; sum_i (pF_i + RF_i t_T) p'_i^T
        D = self.cross[_ROT].reshape(3, 3, 3)
        cross = self.cross[_POS] + np.einsum("bac,a->bc", D, t_T)
        R = project_to_rotation(cross.T - np.outer(self.positions, src) / n)
        assert self.shift is not None
        return transform_from_rt(R, self.shift + self.positions / n - R @ (src / n))

    def _translations(
        self, R_B: np.ndarray, tool_position: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """`_translations` from the sums: rhs = [sum_i b_i; sum_i RF_i^T R_B^T b_i] with
        b_i = p_i - R_B pF_i = p'_i + shift - R_B pF_i."""
        assert self.shift is not None
        n, SR, c0 = self.n, self.flange[_ROT].reshape(3, 3), self.shift
        D = self.cross[_ROT].reshape(3, 3, 3)
        b_sum = n * c0 + self.positions - R_B @ self.flange[_POS]
        rotated = np.einsum("bac,cb->a", D, R_B) + SR.T @ (R_B.T @ c0) - self.flange_turned
        return _solve_translations(n, R_B @ SR, np.concatenate([b_sum, rotated]), tool_position)


def _translations(
    R_B: np.ndarray,
    RF: np.ndarray,
    pF: np.ndarray,
    positions: np.ndarray,
    tool_position: np.ndarray | None = None,
    RF_sum: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Least squares for t_B, t_T in p_M = R_B (p_F + R_F t_T) + t_B, given R_B; where they
    are singular, the solution with t_T nearest `tool_position` (None: nearest the flange).
    RF_sum: sum_i RF_i where the caller has it (None: summed here)."""
    # Rows [I, R_B RF_i]: the normal matrix is [[n I, S], [S^T, n I]] with S = R_B sum RF_i,
    # since each R_B RF_i is a rotation; a 6 x 6 solve instead of a 3n x 6 least squares.
    n = RF.shape[0]
    b = positions - pF @ R_B.T
    S = R_B @ (RF.sum(axis=0) if RF_sum is None else RF_sum)
    rhs = np.concatenate([b.sum(axis=0), np.einsum("nji,nj->i", RF, b @ R_B)])
    return _solve_translations(n, S, rhs, tool_position)


def _rotation_averages(
    C: np.ndarray, R_B: np.ndarray, iterations: int, tolerance: float
) -> tuple[np.ndarray, np.ndarray]:
    """R_B, R_T from R_M = R_B R_F R_T by alternating rotation averages from R_B until it
    moves by less than `tolerance`; C[b, a, c, d] = sum_i RF_i[b, a] RM_i[c, d] over the
    poses with a rotation."""
    # Both sums are linear in the other rotation: contract the poses out once.
    # sum_i RF_i^T R_B^T RM_i = K_T : R_B,  sum_i RM_i R_T^T RF_i^T = K_B : R_T, and both
    # are arrangements of C.
    K_T = np.einsum("bacd->adcb", C)
    K_B = np.einsum("dcab->adcb", C)
    R_T = np.eye(3)
    for _ in range(iterations):
        R_T = project_to_rotation(np.einsum("adcb,cb->ad", K_T, R_B))
        R_new = project_to_rotation(np.einsum("adcb,cb->ad", K_B, R_T))
        done = np.abs(R_new - R_B).max() < tolerance
        R_B = R_new
        if done:
            break
    return R_B, R_T


def _solve_translations(
    n: int, S: np.ndarray, rhs: np.ndarray, tool_position: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """t_B, t_T from the normal equations [[n I, S], [S^T, n I]] [t_B; t_T] = rhs of
    `_translations`; where they are singular, t_T nearest `tool_position`."""
    N = np.empty((6, 6))
    N[:3, :3] = N[3:, 3:] = n * np.eye(3)
    N[:3, 3:] = S
    N[3:, :3] = S.T
    if np.linalg.cond(N) > 1e12:  # a flange kept level (a palletizer's): the probe's height
        sol = np.linalg.lstsq(N, rhs, rcond=1e-10)[0]  # along it is the base's; take the
        null = np.linalg.svd(N)[2][-1]  # split with the probe nearest the flange (or
        target = np.zeros(3) if tool_position is None else np.asarray(tool_position, float)
        sol -= ((sol[3:] - target) @ null[3:]) / (null[3:] @ null[3:]) * null  # the known)
    else:
        sol = np.linalg.solve(N, rhs)
    return sol[:3], sol[3:]


REFINE_ROWS = 100_000  # rows above which refine keeps register's frames


def refine(
    flange: np.ndarray,
    positions: np.ndarray,
    rotations: np.ndarray,
    has_orientation: np.ndarray,
    frames: tuple[np.ndarray, np.ndarray],
    sigma: tuple[float, float],
) -> tuple[np.ndarray, np.ndarray]:
    """base_T, tool_T of `frames` (register's) refined to the weighted least squares of the
    poses' residuals (positions over `sigma[0]` in metres, orientations over `sigma[1]` in
    radians, rows with orientation only for those): what the fit minimises, the robot held at
    `flange`. `register` takes the rotations from the orientations alone and the
    translations after them, a starting point that can leave the positions much worse than
    the best frames do (the HUST campaign's nominal robot: 0.62 against 0.37 mm mean, the
    tracker 3.5 m away); a baseline of held-out errors and the nominal misfit need the best.
    Without orientations `register` already is the positions' least squares: unchanged; over
    REFINE_ROWS rows too (a fit's work on a million rows: the closed form stands)."""
    m = np.asarray(has_orientation, dtype=bool)
    B0, T0 = frames
    if not m.any() or len(m) > REFINE_ROWS:
        return B0, T0
    RF, pF = flange[:, :3, :3], flange[:, :3, 3]
    Rm = rotations[m]  # the measured orientations, and their rows' flange rotations
    RFm_t = np.ascontiguousarray(np.swapaxes(RF[m], -1, -2))

    def frames_at(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        RB = matrix_from_rotvec(x[:3]) @ B0[:3, :3]
        RT = T0[:3, :3] @ matrix_from_rotvec(x[6:9])
        return RB, B0[:3, 3] + x[3:6], RT, T0[:3, 3] + x[9:]

    def residual(x: np.ndarray) -> np.ndarray:
        RB, tB, RT, tT = frames_at(x)
        p = (pF + RF @ tT) @ RB.T + tB
        # measured R_m times the predicted RB RF RT transposed, as RT^T and RB^T applied to
        # the stacked rows (one product each, not one per row)
        M = np.matmul((Rm.reshape(-1, 3) @ RT.T).reshape(-1, 3, 3), RFm_t)
        dR = rotvec_from_matrix((M.reshape(-1, 3) @ RB.T).reshape(-1, 3, 3))
        return np.concatenate([((positions - p) / sigma[0]).ravel(), (dR / sigma[1]).ravel()])

    from calib.blas import one_blas_thread
    from calib.fit.gauss_newton import small_least_squares

    with one_blas_thread():  # thin products of 3 columns: two threads took h4 check on
        x = small_least_squares(residual, np.zeros(12))  # 100,000 rows from 8 s to 12-19 s
    RB, tB, RT, tT = frames_at(x)
    return transform_from_rt(RB, tB), transform_from_rt(RT, tT)
