"""The spatial closure on the parallelogram's own assembly, or a refusal: never a silent jump
to another solution of the loop equations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calib.errors import SingularConfigurationError
from calib.robot.four_bar import solve_closure
from calib.robot.spatial_closure import solve_spatial_closure
from tests.handmodel import link, planar_passive

# A loop 1.6 deg from folding flat (below any robot's singularity margin, but
# `solve_spatial_closure` takes margin=0 by default) with out-of-plane errors of 0.03-0.09
# (m, rad): Newton from the planar solution converges, to an exactly closed loop, on another
# assembly. Found by sampling 6000 such loops; (d, a, alpha, beta) of each link.
UPPER = (0.09, 1.05, -0.082, -0.064)
CRANK = (-0.084, 0.45, 0.044, 0.061)
COUPLER = (-0.031, 1.05, 0.094, 0.092)
LEVER = (-0.036, 0.45, -0.086, -0.013)
PHI_C = 0.148
PHI_U = PHI_C + math.radians(-1.6)


def _closure_residual(th: np.ndarray) -> np.ndarray:
    """Frame 4' origin in frame 2's x, y (the testbed's closure), by tests/handmodel.py."""
    F2 = link(PHI_U, *UPPER)
    F4 = link(PHI_C, *CRANK) @ link(th[0], *COUPLER) @ link(th[1], *LEVER)
    rel = F4[:3, 3] - F2[:3, 3]
    return np.array([F2[:3, 0] @ rel, F2[:3, 1] @ rel])


def test_newton_jump_to_another_assembly_is_refused():
    """The loop above among two ordinary ones: solve_spatial_closure refuses it, naming it
    (pose 1), instead of returning passive angles 0.2 rad or more from the parallelogram's.
    Catches the branch-jump guard removed (the forearm would be put on a loop the robot cannot
    assemble, silently). The jump is real: a plain Newton written here from the planar
    solution closes the loop exactly, far from the planar angles."""
    th = np.array(planar_passive(PHI_U, PHI_C, UPPER[1], CRANK[1], COUPLER[1], LEVER[1]))
    for _ in range(30):  # Newton with a central-difference 2 x 2 Jacobian
        r = _closure_residual(th)
        J = np.empty((2, 2))
        for k in range(2):
            e = np.zeros(2)
            e[k] = 1e-7
            J[:, k] = (_closure_residual(th + e) - _closure_residual(th - e)) / 2e-7
        th = th - np.linalg.solve(J, r)
    assert np.linalg.norm(_closure_residual(th)) < 1e-12  # closed ...
    planar = np.array(planar_passive(PHI_U, PHI_C, UPPER[1], CRANK[1], COUPLER[1], LEVER[1]))
    assert abs(math.remainder(th[0] - planar[0], 2 * math.pi)) > 0.2  # ... on another assembly

    phi_c = np.array([0.3, PHI_C, -1.0])
    phi_u = phi_c + np.radians([90.0, -1.6, 70.0])
    with pytest.raises(SingularConfigurationError, match=r"^pose 1: the spatial loop closure"):
        solve_spatial_closure(phi_u, phi_c, UPPER, CRANK, COUPLER, LEVER)
    # the two ordinary loops alone are solved, close to the planar four-bar
    sc = solve_spatial_closure(phi_u[[0, 2]], phi_c[[0, 2]], UPPER, CRANK, COUPLER, LEVER)
    cp, _, _ = solve_closure(phi_u[[0, 2]], phi_c[[0, 2]], 1.05, 0.45, 1.05, 0.45)
    assert np.all(sc.residual < 1e-14) and np.all(np.abs(sc.coupler - cp) < 0.2)
