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
  columns of Gr[i] (the rotation Rx(alpha) Ry(beta), and the origin o + a x' + d z), so one
  (4 x 4) by (4, 3 N) matrix product writes the whole frame.

numpy's stacked 4x4 matmul, which this replaced, ran at under 1 Gflop/s here (each product a
short loop of its own); these products run over 3 N numbers at a time. Once numba is loaded
(`compiled`), an evaluation of a chain with a planar loop or none takes the same steps in one
compiled pass (`calib.robot.kernels_pose`, which writes the poses and the Jacobian only);
these make the frames of a spatial loop and of `Evaluation.frames` on either path. The
(N, 4, 4) frames are made from G only when read (`LazyFrames`): a fit never reads them.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator, Mapping
from pathlib import Path

import numpy as np

# From this many poses a fit loads the compiled kernels (`use_kernels_for`): there one fit's
# saving, about 10 us of CPU per pose, pays for their load, about 0.5 s of CPU.
COMPILED_MIN_POSES = 50_000
_KERNELS = {"on": False}  # whether `use_kernels` has run in this process


def compiled() -> bool:
    """Whether evaluations run the compiled kernels (`calib.robot.kernels_pose`): once
    `use_kernels` has run in this process (a process that fits many times, as
    benchmarks/bench_fit.py, or a large fit: `use_kernels_for`); else the numpy code (this
    module, `calib.robot.four_bar`), with the same results to rounding, so that a command on
    a small file never pays for numba. One switch per process, so that every evaluation of a
    run takes the same path (importing calib.robot.kernels alone does not turn it on)."""
    return _KERNELS["on"]


def use_kernels() -> None:
    """Every evaluation from now on in this process on the compiled kernels (numba's import
    and the kernels' load, or their compilation the first time after an install: then a line
    on stderr says so, since it takes 10-30 s with nothing else to show)."""
    import calib.robot.kernels_pose as kernels

    if not _KERNELS["on"] and not kernels_cached(kernels):
        print(
            "h4: compiling the fit's kernels (once after an install, 10-30 s)",
            file=sys.stderr,
            flush=True,
        )
    _KERNELS["on"] = True


def kernels_cached(kernels: object) -> bool:
    """Whether numba's cache holds the compiled one-pass kernel (`calib.robot.kernels_pose`'s
    `evaluate`, the longest to compile: its index file in the cache folder numba chose);
    True when that cannot be told (a numba without the attribute)."""
    try:
        folder = Path(kernels.evaluate._cache._cache_path)  # type: ignore[attr-defined]
    except AttributeError:
        return True
    return any(folder.glob("kernels_pose.evaluate-*.nbi"))


def use_kernels_for(poses: int) -> None:
    """`use_kernels` before a fit of `poses` poses when it has COMPILED_MIN_POSES or more."""
    if poses >= COMPILED_MIN_POSES:
        use_kernels()


def link_matrices(d: np.ndarray, a: np.ndarray, alpha: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """(L, 4, 4) CT per link with frame i + 1's columns = CT @ Gr[i]'s [x', y', z, o]: column
    j < 3 combines x', y', z by column j of Rx(alpha) Ry(beta); the origin is o + a x' + d z.
    d, a, alpha, beta: (L,) [m, m, rad, rad]."""
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    CT = np.zeros((len(d), 4, 4))
    # Rx(alpha) Ry(beta) = [[cb, 0, sb], [sa sb, ca, -sa cb], [-ca sb, sa, ca cb]], transposed
    CT[:, 0, 0], CT[:, 0, 1], CT[:, 0, 2] = cb, sa * sb, -ca * sb
    CT[:, 1, 1], CT[:, 1, 2] = ca, sa
    CT[:, 2, 0], CT[:, 2, 1], CT[:, 2, 2] = sb, -sa * cb, ca * cb
    CT[:, 3, 0], CT[:, 3, 2], CT[:, 3, 3] = a, d, 1.0
    return CT


def base_columns(B: np.ndarray, n: int, out: np.ndarray) -> None:
    """A single frame B (4, 4) at every pose into out (4, 3, N) (n: N)."""
    out[...] = B[:3, :4].T[:, :, None]


def step(G_i: np.ndarray, c: np.ndarray, s: np.ndarray, CT: np.ndarray, Gr_i: np.ndarray,
         G_next: np.ndarray, work: np.ndarray) -> None:  # fmt: skip
    """One link: frame G_i (4, 3, N) turned by the joint (cos c, sin s, (N,)) into Gr_i
    (4, 3, N), then by the link's constant part CT (`link_matrices`) into G_next (4, 3, N);
    work: scratch (2, 2, 3, N)."""
    xy = G_i[:2]
    np.multiply(xy, c, out=work[0])  # c x, c y
    np.multiply(xy, s, out=work[1])  # s x, s y
    np.add(work[0, 0], work[1, 1], out=Gr_i[0])  # x' = c x + s y
    np.subtract(work[0, 1], work[1, 0], out=Gr_i[1])  # y' = c y - s x
    Gr_i[2:] = G_i[2:]
    n = G_i.shape[-1]
    np.matmul(CT, Gr_i.reshape(4, 3 * n), out=G_next.reshape(4, 3 * n))


def chain(
    B: np.ndarray, cos: np.ndarray, sin: np.ndarray, CT: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The frames G (L + 1, 4, 3, N) of a chain from base frame B (4, 4) and the turned frames
    Gr (L, 4, 3, N), for joint cosines and sines (L, N) and link matrices CT (L, 4, 4)
    (`link_matrices`)."""
    L, n = cos.shape
    G = np.empty((L + 1, 4, 3, n))
    Gr = np.empty((L, 4, 3, n))
    work = np.empty((2, 2, 3, n))
    base_columns(B, n, G[0])
    for i in range(L):
        step(G[i], cos[i], sin[i], CT[i], Gr[i], G[i + 1], work)
    return G, Gr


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
