"""The measurement noise the identification weights by, and the weighted Jacobian.

`SIGMA_POS` and `SIGMA_ROT` are the tracker's noise of Sec. 5; `weighted_matrix` divides each
row of a (N, 6, P) Jacobian by its standard deviation, so metres and radians become comparable.
Its own module so that `models` (which derives parameter lists from the weighted Jacobian) and
`identifiability` (which analyses it, on a Model) need not import each other.
"""

from __future__ import annotations

import math

import numpy as np

SIGMA_POS = 0.05e-3  # [m]  tracker position noise (Leica + TMAC, Sec. 5)
SIGMA_ROT = math.radians(0.01)  # [rad]


def weighted_matrix(
    J: np.ndarray,
    sigma_pos: float = SIGMA_POS,
    sigma_rot: float = SIGMA_ROT,
    has_orientation: np.ndarray | None = None,
) -> np.ndarray:
    """(N, 6, P) -> (rows, P), each row divided by its standard deviation; rows of poses without
    orientation dropped."""
    w = np.array([1 / sigma_rot] * 3 + [1 / sigma_pos] * 3)
    Jw = J * w[None, :, None]
    if has_orientation is not None and not np.all(has_orientation):
        keep = np.ones(J.shape[:2], dtype=bool)
        keep[~np.asarray(has_orientation), :3] = False
        return Jw[keep]
    return Jw.reshape(-1, J.shape[-1])
