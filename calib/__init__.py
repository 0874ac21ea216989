"""calib: kinematic calibration of serial robots, plain or with a parallelogram (To & Webb, 2012).

Pure numpy/scipy: robot descriptions as data, exact kinematics with the four-bar closure,
the paper's models with analytic Jacobians, identifiability, Gauss-Newton identification.

The names below are imported when first used, so that `h4` (calib.cli) starts without numpy
and a Ctrl-C while it starts is still its own one line (issue 24 #12).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from calib.description import Robot, load_robot
    from calib.errors import CalibError, IdentifiabilityError, SingularConfigurationError

_HOME = {
    "CalibError": "calib.errors",
    "IdentifiabilityError": "calib.errors",
    "SingularConfigurationError": "calib.errors",
    "Robot": "calib.description",
    "load_robot": "calib.description",
}


def __getattr__(name: str) -> Any:
    if name not in _HOME:
        raise AttributeError(f"module 'calib' has no attribute {name!r}")
    return getattr(importlib.import_module(_HOME[name]), name)


__all__ = [
    "CalibError",
    "IdentifiabilityError",
    "Robot",
    "SingularConfigurationError",
    "load_robot",
]
