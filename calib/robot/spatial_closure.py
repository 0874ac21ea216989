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

import numpy as np
import numpy.typing as npt

from calib.errors import SingularConfigurationError
from calib.robot.four_bar import LinkValues, SpatialClosure, solve_spatial_closure
from calib.robot.kinematics import joint_deflections
from calib.robot.structure import ChainLink, Structure

__all__ = ["LinkValues", "SpatialClosure", "solve_spatial_closure", "spatial_passive_angles"]


def spatial_passive_angles(
    structure: Structure, q: npt.ArrayLike, errors: dict[str, float] | None = None
) -> SpatialClosure:
    """The spatial closure for a parallelogram structure at joints q (N, n_joints) [rad] with
    `errors` (parameter names, SI): the joint angles of the upper arm and the crank are those
    `calib.robot.kinematics.evaluate` uses (offsets, theta errors and compliance deflections)."""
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
