"""The numbers of a PARAMS.json as they are read back: a file edited by hand (or damaged) is
refused with one line naming the key, instead of evaluating to a NaN or null result.

Every number must be a JSON number (not `true`, not a string, not null), finite, and
physically possible:

- a length deviation (d_, a_, b_) at most the robot's extent (the sum of its nominal link
  lengths, at least 1 m): a deviation longer than the robot is no deviation;
- an angle deviation (theta_, alpha_, beta_) at most a full turn (2 pi rad);
- any other parameter (compliance gains, gravity terms: radians of joint deflection) at
  most 1 rad;
- base_T and tool_T rigid transforms (a rotation to 1e-6, last row 0 0 0 1) whose
  translation is under 1 km;
- the covariance finite, the noise sigmas positive, the variance factor non-negative.

These bounds refuse only what no fit could have written; a fit beyond the description's
`[plausibility]` is loaded and stays doubtful (calib.fit.plausibility).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from calib.errors import CalibError

ANGLE_KINDS = ("theta", "alpha", "beta")
LENGTH_KINDS = ("d", "a", "b")
MAX_ANGLE = 2 * math.pi  # [rad] a full turn
MAX_OTHER = 1.0  # [rad] of joint deflection (gains, gravity terms)
MIN_EXTENT = 1.0  # [m]
MAX_TRANSLATION = 1000.0  # [m] of base_T and tool_T


def number(value: Any, key: str, where: str) -> float:
    """`value` as a finite float; CalibError naming `key` when it is not a JSON number
    (a bool, a string, null) or not finite."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CalibError(f"{where}: {key} must be a number, got {_shown(value)}")
    v = float(value)
    if not math.isfinite(v):
        raise CalibError(f"{where}: {key} must be a finite number, got {value!r}")
    return v


def numbers(value: Any, shape: tuple[int, ...], key: str, where: str) -> np.ndarray:
    """A nested list of numbers of `shape` as an array, each checked as `number`."""
    if not shape:
        return np.array(number(value, key, where))
    if not isinstance(value, list) or len(value) != shape[0]:
        size = len(value) if isinstance(value, list) else _shown(value)
        raise CalibError(f"{where}: {key} must be a list of {shape[0]}, got {size}")
    return np.array([numbers(v, shape[1:], f"{key}[{i}]", where) for i, v in enumerate(value)])


def parameter_values(
    parameters: dict[str, Any], names: Sequence[str], extent: float, where: str
) -> np.ndarray:
    """The values of `names` in PARAMS.json's `parameters`, each a number within the bound
    of its kind (module docstring); `extent` [m] the robot's (robot_extent)."""
    out = np.empty(len(names))
    for i, name in enumerate(names):
        v = number(parameters[name], f"parameters.{name}", where)
        kind = name.split("_")[0]
        if kind in LENGTH_KINDS:
            bound, unit = max(extent, MIN_EXTENT), "m (the robot's extent)"
        elif kind in ANGLE_KINDS:
            bound, unit = MAX_ANGLE, "rad (a full turn)"
        else:
            bound, unit = MAX_OTHER, "rad of joint deflection"
        if abs(v) > bound:
            raise CalibError(
                f"{where}: parameters.{name} = {v:.6g} is not a possible deviation "
                f"(|value| at most {bound:.4g} {unit}): was the file edited?"
            )
        out[i] = v
    return out


def robot_extent(nominal: dict[str, float]) -> float:
    """[m] the sum of the absolute nominal lengths (d_, a_, b_) of a model's parameters."""
    return float(sum(abs(v) for k, v in nominal.items() if k.split("_")[0] in LENGTH_KINDS))


def rigid_transform(value: Any, key: str, where: str) -> np.ndarray:
    """A 4x4 rigid transform of numbers (module docstring), else CalibError naming `key`."""
    T = numbers(value, (4, 4), key, where)
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise CalibError(f"{where}: {key} is not a rigid transform (its rotation is not one)")
    if not np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise CalibError(f"{where}: {key} is not a rigid transform (last row not 0 0 0 1)")
    if np.abs(T[:3, 3]).max() > MAX_TRANSLATION:
        raise CalibError(
            f"{where}: {key}'s translation {np.abs(T[:3, 3]).max():.6g} m is over "
            f"{MAX_TRANSLATION:g} m: was the file edited?"
        )
    return T


def positive(value: Any, key: str, where: str, *, zero: bool = False) -> float:
    """A finite number > 0 (>= 0 with `zero`)."""
    v = number(value, key, where)
    if v < 0 or (v == 0 and not zero):
        raise CalibError(f"{where}: {key} must be {'>= 0' if zero else 'positive'}, got {v:g}")
    return v


def whole(value: Any, key: str, where: str) -> int:
    """A whole number >= 0 (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise CalibError(f"{where}: {key} must be a whole number >= 0, got {_shown(value)}")
    return int(value)


def flag(value: Any, key: str, where: str) -> bool:
    """true or false, nothing else."""
    if not isinstance(value, bool):
        raise CalibError(f"{where}: {key} must be true or false, got {_shown(value)}")
    return value


def _shown(value: Any) -> str:
    text = "null" if value is None else repr(value)
    if isinstance(value, bool):
        text = "true" if value else "false"
    return text if len(text) <= 40 else text[:37] + "..."
