"""A simulated laser tracker with a 6-DoF probe (a Leica tracker with a TMAC, Sec. 5).

The tracker frame sits several metres from the robot, rotated; `base_T` is tracker-from-base
(4x4, metres), so a probe pose T (in the robot's base frame) is measured as base_T @ T, with
Gaussian noise: position per axis `noise_mm`, orientation a rotation vector per axis
`noise_deg` applied on the left (R_meas = exp([w]x) R). A fraction of outliers gets a further
error of `outlier_mm` / `outlier_deg` in a random direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from calib.robot.transforms import invert_transforms, matrix_from_rotvec, rot_x, rot_y, rot_z
from testbed.parameters import TestbedError


@dataclass(frozen=True)
class Measurement:
    """poses: (N, 4, 4) measured probe poses in the tracker frame [m]; true: (N, 4, 4) the
    same without noise; outlier: (N,) which poses got an outlier error."""

    poses: np.ndarray
    true: np.ndarray
    outlier: np.ndarray


@dataclass(frozen=True)
class Tracker:
    """base_T: tracker-from-base (4x4) [m]; noise in mm and degrees (1 sigma, per axis)."""

    base_T: np.ndarray
    noise_mm: float = 0.05
    noise_deg: float = 0.01
    outlier_fraction: float = 0.0
    outlier_mm: float = 5.0
    outlier_deg: float = 0.5

    def __post_init__(self) -> None:
        for name in ("noise_mm", "noise_deg", "outlier_mm", "outlier_deg"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise TestbedError(f"tracker: {name} must be a finite number >= 0, got {v!r}")
        if not 0.0 <= self.outlier_fraction <= 1.0:
            raise TestbedError(
                f"tracker: outlier fraction must be in [0, 1], got {self.outlier_fraction!r}"
            )

    @property
    def position(self) -> np.ndarray:
        """The tracker's origin in the robot's base frame [m]."""
        return invert_transforms(self.base_T)[:3, 3]

    def measure(self, probe_T: npt.ArrayLike, rng: np.random.Generator) -> Measurement:
        """Measure probe poses (N, 4, 4) given in the robot's base frame."""
        T = np.asarray(probe_T, dtype=float)
        true = self.base_T @ T
        n = T.shape[0]
        pos = true[:, :3, 3] + rng.normal(0.0, 1e-3 * self.noise_mm, (n, 3))
        w = rng.normal(0.0, math.radians(self.noise_deg), (n, 3))
        outlier: np.ndarray = np.asarray(rng.random(n) < self.outlier_fraction)
        if outlier.any():
            k = int(outlier.sum())
            dp = rng.normal(size=(k, 3))
            dw = rng.normal(size=(k, 3))
            dp *= 1e-3 * self.outlier_mm / np.linalg.norm(dp, axis=1, keepdims=True)
            dw *= math.radians(self.outlier_deg) / np.linalg.norm(dw, axis=1, keepdims=True)
            pos[outlier] += dp
            w[outlier] += dw
        meas = true.copy()
        meas[:, :3, :3] = matrix_from_rotvec(w) @ true[:, :3, :3]
        meas[:, :3, 3] = pos
        return Measurement(meas, true, outlier)


def tracker_pose(position: npt.ArrayLike, yaw: float, tilt: tuple[float, float] = (0.0, 0.0)):
    """tracker-from-base for a tracker at `position` (base frame) [m], its z axis up tilted by
    tilt = (about x, about y) [rad] and turned by `yaw` [rad] about it."""
    T = np.eye(4)
    T[:3, :3] = rot_x(tilt[0]) @ rot_y(tilt[1]) @ rot_z(yaw)
    T[:3, 3] = np.asarray(position, dtype=float)
    return invert_transforms(T)


def place_tracker(
    rng: np.random.Generator,
    distance: tuple[float, float] = (5.0, 6.0),
    height: tuple[float, float] = (1.2, 1.8),
    azimuth_deg: tuple[float, float] = (-40.0, 40.0),
    **noise: float,
) -> Tracker:
    """A tracker on a tripod in front of the robot (around +x of the base), several metres
    away, at a random yaw and a tilt of up to 2 deg (a tripod is never quite level)."""
    r = rng.uniform(*distance)
    az = math.radians(rng.uniform(*azimuth_deg))
    pos = [r * math.cos(az), r * math.sin(az), rng.uniform(*height)]
    tilt = tuple(math.radians(v) for v in rng.uniform(-2.0, 2.0, 2))
    return Tracker(tracker_pose(pos, rng.uniform(-math.pi, math.pi), tilt), **noise)  # type: ignore[arg-type]


# A reflector nest at the probe frame (issue 14): reflector positions [m] in the probe frame,
# named smr1.., laid out as calib.fit.targets fixes the nest frame (smr1 at the origin, smr2 on
# +x, smr3 in the xy plane, a fourth out of it), so the nest frame is the probe frame.
NEST_OFFSETS = (
    (0.0, 0.0, 0.0),
    (0.080, 0.0, 0.0),
    (0.030, 0.065, 0.0),
    (0.045, 0.025, 0.035),
)


# 6-DoF probes on the bracket beside the nest (`h4 simulate --probes M`): each probe's frame
# in the probe frame (rotation vector [rad], translation [m]). The first is the probe frame
# itself (calib.fit.targets takes the first 6-DoF probe by name as the probe frame, so the nest
# frame and the probe frame coincide, as with reflectors alone); the second is turned.
PROBE_FRAMES = (
    ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    ((0.35, -0.6, 0.9), (-0.05, 0.04, 0.03)),
)


def probe_frames(m: int) -> np.ndarray:
    """(m, 4, 4) the first m PROBE_FRAMES as transforms."""
    out = np.tile(np.eye(4), (m, 1, 1))
    for k, (w, t) in enumerate(PROBE_FRAMES[:m]):
        out[k, :3, :3] = matrix_from_rotvec(np.array(w))
        out[k, :3, 3] = t
    return out


@dataclass(frozen=True)
class PointMeasurement:
    """Reflectors measured per row: row r is target `target[r]` at configuration `config[r]`.
    points / true: (M, 3) [m] in the tracker frame; sigma: (M,) the per-axis std [m] the
    tracker reports for each; outlier: (M,). Rows of 6-DoF probes (`measure_frames`) also
    have `rotations` / `true_rotations` (M, 3, 3) (I for a reflector) and `has_orientation`."""

    config: np.ndarray
    target: np.ndarray
    points: np.ndarray
    true: np.ndarray
    sigma: np.ndarray
    outlier: np.ndarray
    rotations: np.ndarray | None = None
    true_rotations: np.ndarray | None = None
    has_orientation: np.ndarray | None = None


def measure_frames(
    tracker: Tracker,
    probe_T: np.ndarray,
    frames: np.ndarray,
    rng: np.random.Generator,
    noise_ppm: float = 0.0,
    missing_fraction: float = 0.0,
) -> PointMeasurement:
    """Measure 6-DoF probes at `frames` (m, 4, 4) in the probe frame of each probe pose (N, 4,
    4, robot base frame): positions with measure_points' noise, orientations with the
    tracker's noise_deg per axis (on the left, as Tracker.measure); each probe out of sight
    with probability `missing_fraction`; outliers as Tracker.measure's."""
    true_T = tracker.base_T @ np.asarray(probe_T, float)
    n, k = true_T.shape[0], frames.shape[0]
    config, target = np.nonzero(rng.random((n, k)) >= missing_fraction)
    true = true_T[config] @ frames[target]
    dist = np.linalg.norm(true[:, :3, 3], axis=1)
    sigma = 1e-3 * tracker.noise_mm + 1e-6 * noise_ppm * dist
    pts = true[:, :3, 3] + rng.normal(size=(len(config), 3)) * sigma[:, None]
    w = rng.normal(0.0, math.radians(tracker.noise_deg), (len(config), 3))
    outlier = np.asarray(rng.random(len(config)) < tracker.outlier_fraction)
    if outlier.any():
        dp, dw = rng.normal(size=(2, int(outlier.sum()), 3))
        pts[outlier] += 1e-3 * tracker.outlier_mm * dp / np.linalg.norm(dp, axis=1, keepdims=True)
        w[outlier] += (
            math.radians(tracker.outlier_deg) * dw / np.linalg.norm(dw, axis=1, keepdims=True)
        )
    rot = matrix_from_rotvec(w) @ true[:, :3, :3]
    has = np.ones(len(config), dtype=bool)
    return PointMeasurement(
        config, target, pts, true[:, :3, 3], sigma, outlier, rot, true[:, :3, :3], has
    )


def merge_measurements(
    first: PointMeasurement, second: PointMeasurement, first_targets: int
) -> PointMeasurement:
    """Both measurements' rows in one, ordered by configuration (first's rows first within
    one); second's target indices follow first's `first_targets` targets (shifted by that
    count, whether or not first's last targets were ever seen)."""
    shift = first_targets
    eye = np.eye(3)

    def rot(pm: PointMeasurement, true: bool) -> np.ndarray:
        r = pm.true_rotations if true else pm.rotations
        return np.tile(eye, (len(pm.config), 1, 1)) if r is None else r

    def has(pm: PointMeasurement) -> np.ndarray:
        return np.zeros(len(pm.config), bool) if pm.has_orientation is None else pm.has_orientation

    config = np.concatenate([first.config, second.config])
    order = np.argsort(config, kind="stable")
    return PointMeasurement(
        config[order],
        np.concatenate([first.target, second.target + shift])[order],
        np.concatenate([first.points, second.points])[order],
        np.concatenate([first.true, second.true])[order],
        np.concatenate([first.sigma, second.sigma])[order],
        np.concatenate([first.outlier, second.outlier])[order],
        np.concatenate([rot(first, False), rot(second, False)])[order],
        np.concatenate([rot(first, True), rot(second, True)])[order],
        np.concatenate([has(first), has(second)])[order],
    )


def measure_points(
    tracker: Tracker,
    probe_T: np.ndarray,
    offsets: np.ndarray,
    rng: np.random.Generator,
    noise_ppm: float = 0.0,
    missing_fraction: float = 0.0,
) -> PointMeasurement:
    """Measure the reflectors at `offsets` (T, 3) [m] in the probe frame of each probe pose
    (N, 4, 4, robot base frame). Noise per axis: noise_mm + noise_ppm (um per m) times the
    distance from the tracker, as a tracker's specification states it. A reflector is out of
    sight with probability `missing_fraction` (one per configuration always stays)."""
    if not (math.isfinite(noise_ppm) and noise_ppm >= 0):
        raise TestbedError(f"tracker: noise ppm must be >= 0, got {noise_ppm!r}")
    if not 0.0 <= missing_fraction < 1.0:
        raise TestbedError(f"missing fraction must be in [0, 1), got {missing_fraction!r}")
    true_T = tracker.base_T @ np.asarray(probe_T, float)
    n, k = true_T.shape[0], offsets.shape[0]
    seen = rng.random((n, k)) >= missing_fraction
    seen[np.arange(n), rng.integers(0, k, n)] = True
    config, target = np.nonzero(seen)
    true = np.einsum("nij,nj->ni", true_T[config, :3, :3], offsets[target])
    true += true_T[config, :3, 3]
    dist = np.linalg.norm(true, axis=1)  # the tracker sits at its frame's origin
    sigma = 1e-3 * tracker.noise_mm + 1e-6 * noise_ppm * dist
    pts = true + rng.normal(size=true.shape) * sigma[:, None]
    outlier = np.asarray(rng.random(len(config)) < tracker.outlier_fraction)
    if outlier.any():
        dp = rng.normal(size=(int(outlier.sum()), 3))
        pts[outlier] += 1e-3 * tracker.outlier_mm * dp / np.linalg.norm(dp, axis=1, keepdims=True)
    return PointMeasurement(config, target, pts, true, sigma, outlier)
