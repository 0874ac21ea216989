"""The chain's frames for all poses at once, component-major (the fit's hot path).

A frame is four columns (x, y, z axes and origin), each three components; the frames of a chain
of L links at N poses are kept as one array G (L + 1, 4, 3, N) in which every component of every
column is a contiguous row of N values. Link i (Eq. 7, Rz(theta) Tz(d) Tx(a) Rx(alpha)
Ry(beta)) takes frame i to frame i + 1 in two steps, each a handful of numpy calls over all
poses:

- the joint's rotation: x' = c x + s y, y' = c y - s x (c, s: the cosines and sines of the
  joint angles), z and the origin unchanged; `Gr[i]` = [x', y', z, o] (x' is also the axis of
  the link's a and alpha in the Jacobian's screws);
- the link's constant part: every column of frame i + 1 is a fixed combination of the four
  columns of Gr[i] (the rotation Rx(alpha) Ry(beta), and the origin o + a x' + d z).

The steps are compiled, one pass over the poses per link (`calib.robot.kernels.chain`); this
module keeps the layout's conversions. The (N, 4, 4) frames of `Evaluation.frames` are made
from G only when read (`LazyFrames`): a fit never reads them.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping

import numpy as np


def matrices(G: np.ndarray) -> np.ndarray:
    """Frames (..., 4, 3, N) as (..., N, 4, 4) homogeneous matrices."""
    lead = G.shape[:-3]
    n = G.shape[-1]
    F = np.empty((*lead, n, 4, 4))
    F[..., :3, :] = np.moveaxis(G, -1, -3).swapaxes(-1, -2)
    F[..., 3, :3] = 0.0
    F[..., 3, 3] = 1.0
    return F


def poses(G_last: np.ndarray, tool_T: np.ndarray) -> np.ndarray:
    """(N, 4, 4) probe poses from the last frame G_last (4, 3, N) and the tool (4, 4)."""
    n = G_last.shape[-1]
    cols = (tool_T.T @ G_last.reshape(4, 3 * n)).reshape(4, 3, n)
    return matrices(cols)


class LazyFrames(Mapping[str, np.ndarray]):
    """`Evaluation.frames` (name -> (N, 4, 4)) made from the component-major frames on first
    read: names maps each frame's name to a (4, 3, N) array."""

    def __init__(self, names: dict[str, np.ndarray]) -> None:
        self._soa = names
        self._done: dict[str, np.ndarray] = {}

    def __getitem__(self, key: str) -> np.ndarray:
        got = self._done.get(key)
        if got is None:
            got = self._done[key] = matrices(self._soa[key])
        return got

    def __iter__(self) -> Iterator[str]:
        return iter(self._soa)

    def __len__(self) -> int:
        return len(self._soa)
