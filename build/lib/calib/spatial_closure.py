"""The spatial closure of the parallelogram: the testbed's loop, as an exact alternative to the
paper's planar four-bar (Appendix A1).

The planar closure uses only the loop's lengths a and angles theta. Once the loop links carry
out-of-plane errors (d, alpha, beta), frames 2 and 4' can no longer coincide, and which point
meets which line is a modelling choice. The testbed (`mjcf/comau_smart_h4`) closes the loop as
the real joint 3 does to first order: the origin of frame 4' (on the forearm) lies on the z axis
of frame 2 (the joint-3 axis at the end of the upper arm; a pin free to slide along it). That is
two equations in the two passive angles (coupler, lever), solved here by Newton from the planar
solution. With in-plane errors only, the answer is the planar one and the slide is 0.

Pure numpy; vectorised over N poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from calib.errors import SingularConfigurationError
from calib.kinematics import ChainLink, Structure, joint_deflections, solve_closure
from calib.transforms import dh_transforms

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
        raise SingularConfigurationError(
            f"pose {i}: the spatial loop closure did not converge "
            f"(frame 4' is {res[i]:.3g} m from the joint-3 axis)"
        )
    slide = np.einsum("ni,ni->n", z2, rel)
    return SpatialClosure(th[:, 0], th[:, 1], slide, res, it)


def spatial_passive_angles(
    structure: Structure, q: npt.ArrayLike, errors: dict[str, float] | None = None
) -> SpatialClosure:
    """The spatial closure for a parallelogram structure at joints q (N, n_joints) [rad] with
    `errors` (parameter names, SI): the joint angles of the upper arm and the crank are those
    `calib.kinematics.evaluate` uses (offsets, theta errors and compliance deflections)."""
    cz = structure.closure
    if cz is None:
        raise SingularConfigurationError(f"the {structure.kind} structure has no closure")
    q = np.atleast_2d(np.asarray(q, dtype=float))
    e = errors or {}
    links = {cl.name: cl for cl in structure.chain}

    def values(cl: ChainLink) -> LinkValues:
        n = cl.name
        lk = cl.link
        return (
            lk.d + e.get(f"d_{n}", 0.0),
            lk.a + e.get(f"a_{n}", 0.0),
            lk.alpha + e.get(f"alpha_{n}", 0.0),
            lk.beta + e.get(f"beta_{n}", 0.0),
        )

    deflection = joint_deflections(structure, q, e)

    def angle(cl: ChainLink) -> np.ndarray:
        a = cl.link.theta + q @ np.asarray(cl.coeffs) + e.get(f"theta_{cl.name}", 0.0)
        return a + deflection.get(cl.name, 0.0)

    crank = links[cz.crank]
    return solve_spatial_closure(
        angle(cz.upper_arm),
        angle(crank),
        values(cz.upper_arm),
        values(crank),
        values(links[cz.coupler]),
        values(links[cz.lever]),
        cz.margin,
    )
