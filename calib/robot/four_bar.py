"""The parallelogram's loop closures, from the link values alone: the paper's planar four-bar
(Appendix A1, `solve_closure`) and the testbed's spatial closure (`solve_spatial_closure`,
frame 4' on the joint-3 axis; `calib.robot.spatial_closure` explains the choice).

Both `calib.robot.kinematics` (which closes the loop inside `evaluate`) and
`calib.robot.spatial_closure` (which closes it for a structure) import this module; it imports
neither, so the two need not import each other. Pure numpy; vectorised over N poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from calib.errors import SingularConfigurationError
from calib.robot.transforms import dh_transforms


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _unit(angle: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(angle), np.sin(angle)], axis=-1)


def solve_closure(
    phi_u: np.ndarray,
    phi_c: np.ndarray,
    a_u: float,
    a_c: float,
    a_cp: float,
    a_l: float,
    margin: float = 0.0,
    want_derivatives: bool = False,
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """The exact planar four-bar (Appendix A1) on the branch of the nominal parallelogram.

    phi_u, phi_c: (N,) absolute angles [rad] of the upper arm and the crank about the common
    axis; lengths a_u (upper arm), a_c (crank), a_cp (coupler), a_l (lever) [m].
    Returns the passive joint angles (theta_coupler, theta_lever), each (N,), and, if asked,
    their derivatives with respect to "phi_u", "phi_c", "a_u", "a_c", "a_cp", "a_l" as arrays
    of shape (N, 2) (coupler, lever).
    Raises SingularConfigurationError naming the poses that are within `margin` of folding flat
    or that the loop cannot close.
    """
    gamma = phi_u - phi_c
    bad = np.flatnonzero(np.abs(np.sin(gamma)) < max(math.sin(margin), 1e-9))
    if bad.size:
        raise SingularConfigurationError.at_pose(
            int(bad[0]),
            f"parallelogram within {math.degrees(margin):.1f} deg of folding flat "
            f"(q_upper - q_crank = {math.degrees(gamma[bad[0]]):.3f} deg)"
            + (f"; {bad.size - 1} more poses too" if bad.size > 1 else ""),
        )
    P = a_c * _unit(phi_c)
    Q = a_u * _unit(phi_u)
    D = Q - P
    L = np.hypot(D[:, 0], D[:, 1])
    cosb = (L**2 + a_cp**2 - a_l**2) / (2 * L * a_cp)
    bad = np.flatnonzero(~(np.abs(cosb) <= 1.0))
    if bad.size:
        raise SingularConfigurationError.at_pose(
            int(bad[0]),
            "the four-bar cannot close with these lengths"
            + (f"; {bad.size - 1} more poses too" if bad.size > 1 else ""),
        )
    branch = -np.sign(np.sin(gamma))
    psi3 = np.arctan2(D[:, 1], D[:, 0]) + branch * np.arccos(cosb)
    E = D - a_cp * _unit(psi3)
    psi4 = np.arctan2(E[:, 1], E[:, 0])
    th_cp = psi3 - phi_c
    th_l = _wrap(psi4 - psi3)
    th_cp = _wrap(th_cp)
    derivs: dict[str, np.ndarray] = {}
    if want_derivatives:
        # Implicit-function theorem on
        #   F(psi3, psi4; p) = a_c u(phi_c) + a_cp u(psi3) + a_l u(psi4) - a_u u(phi_u) = 0:
        # d psi3 = -(u(psi4) . dF/dp) / (a_cp sin(psi4 - psi3)),
        # d psi4 = +(u(psi3) . dF/dp) / (a_l sin(psi4 - psi3)), written out for each p.
        n = phi_u.shape[0]
        ang = np.empty((5, n))
        ang[0], ang[1] = psi4 - phi_c, psi3 - phi_c
        ang[2], ang[3] = psi4 - phi_u, psi3 - phi_u
        ang[4] = psi4 - psi3
        S, C = np.sin(ang), np.cos(ang)
        d3, d4 = np.empty((6, n)), np.empty((6, n))  # d psi3, d psi4 in the order of `keys`
        keys = ("phi_c", "phi_u", "a_c", "a_cp", "a_l", "a_u")
        d3[0], d3[1], d3[2] = -a_c * S[0], a_u * S[2], -C[0]
        d3[3], d3[4], d3[5] = -C[4], -1.0, C[2]
        d4[0], d4[1], d4[2] = a_c * S[1], -a_u * S[3], C[1]
        d4[3], d4[4], d4[5] = 1.0, C[4], -C[3]
        d3 /= a_cp * S[4]
        d4 /= a_l * S[4]
        out = np.empty((6, n, 2))  # (coupler, lever) = (psi3 - phi_c, psi4 - psi3)
        out[:, :, 0] = d3
        out[0, :, 0] -= 1.0
        np.subtract(d4, d3, out=out[:, :, 1])
        derivs = dict(zip(keys, out))
    return th_cp, th_l, derivs


LinkValues = tuple[float, float, float, float]  # (d, a, alpha, beta) [m, m, rad, rad]


@dataclass(frozen=True)
class SpatialClosure:
    """coupler, lever: (N,) passive joint angles [rad] (the whole DH theta of those links, as
    `solve_closure` returns them); slide: (N,) position of frame 4' along z2 from the origin of
    frame 2 [m]; residual: (N,) distance of frame 4' from the z2 line [m]; iterations."""

    coupler: np.ndarray
    lever: np.ndarray
    slide: np.ndarray
    residual: np.ndarray
    iterations: int


def solve_spatial_closure(
    phi_u: npt.ArrayLike,
    phi_c: npt.ArrayLike,
    upper: LinkValues,
    crank: LinkValues,
    coupler: LinkValues,
    lever: LinkValues,
    margin: float = 0.0,
    tol: float = 1e-14,
    max_iter: int = 20,
) -> SpatialClosure:
    """Passive angles putting the origin of frame 4' on the z axis of frame 2.

    phi_u, phi_c: (N,) total joint angles [rad] of the upper arm and the crank (both about z of
    the frame before them); upper, crank, coupler, lever: each link's (d, a, alpha, beta) with
    errors. Starts from the planar four-bar on the nominal branch (`solve_closure`, which also
    raises SingularConfigurationError near the fold or when the lengths cannot close) and
    raises SingularConfigurationError naming the first pose where Newton does not converge.
    """
    phi_u = np.atleast_1d(np.asarray(phi_u, dtype=float))
    phi_c = np.atleast_1d(np.asarray(phi_c, dtype=float))
    th_cp, th_l, _ = solve_closure(phi_u, phi_c, upper[1], crank[1], coupler[1], lever[1], margin)
    F2 = dh_transforms(phi_u, *upper)  # frame 2 in the frame before the crank
    F2p = dh_transforms(phi_c, *crank)
    x2, y2, z2, o2 = F2[:, :3, 0], F2[:, :3, 1], F2[:, :3, 2], F2[:, :3, 3]
    th = np.stack([th_cp, th_l], axis=1)
    it = 0
    while True:
        F3p = F2p @ dh_transforms(th[:, 0], *coupler)
        F4p = F3p @ dh_transforms(th[:, 1], *lever)
        o4 = F4p[:, :3, 3]
        rel = o4 - o2
        r = np.stack([np.einsum("ni,ni->n", x2, rel), np.einsum("ni,ni->n", y2, rel)], axis=1)
        res = np.linalg.norm(r, axis=1)
        if res.max() < tol or it >= max_iter:
            break
        c1 = np.cross(F2p[:, :3, 2], o4 - F2p[:, :3, 3])
        c2 = np.cross(F3p[:, :3, 2], o4 - F3p[:, :3, 3])
        J = np.empty((len(phi_u), 2, 2))
        J[:, 0, 0] = np.einsum("ni,ni->n", x2, c1)
        J[:, 0, 1] = np.einsum("ni,ni->n", x2, c2)
        J[:, 1, 0] = np.einsum("ni,ni->n", y2, c1)
        J[:, 1, 1] = np.einsum("ni,ni->n", y2, c2)
        th = th - np.linalg.solve(J, r[..., None])[..., 0]
        it += 1
    bad = ~(res < tol) | (np.abs(th[:, 0] - th_cp) > 0.2)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise SingularConfigurationError.at_pose(
            i,
            "the spatial loop closure did not converge "
            f"(frame 4' is {res[i]:.3g} m from the joint-3 axis)",
        )
    slide = np.einsum("ni,ni->n", z2, rel)
    return SpatialClosure(th[:, 0], th[:, 1], slide, res, it)
