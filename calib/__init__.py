"""calib: kinematic calibration of serial robots, plain or with a parallelogram (To & Webb, 2012).

Pure numpy/scipy: robot descriptions as data, exact kinematics with the four-bar closure,
the paper's models with analytic Jacobians, identifiability, Gauss-Newton identification.

The rooms, by stage (docs/layout.md; each package's docstring says what it may import):
`calib.robot` what the robot is, `calib.data` measurement files in and result files out,
`calib.fit` the identification and whether to believe it, `calib.design` what to measure,
`calib.use` using a calibration; `calib.cli` the `h4` command line. On this floor, which every
room may use: `calib.errors`, `calib.blas`, `calib.provenance`. The module paths of before
(`calib.identify`, ...) still import, for one release (`calib._moved`).

The public names below are imported when first used, so that `h4` (calib.cli) starts without
numpy and a Ctrl-C while it starts is still its own one line (issue 24 #12).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from calib import _moved

if TYPE_CHECKING:
    from calib.errors import CalibError, IdentifiabilityError, SingularConfigurationError
    from calib.robot.description import Robot, load_robot

_moved.install()

_HOME = {
    "CalibError": "calib.errors",
    "IdentifiabilityError": "calib.errors",
    "SingularConfigurationError": "calib.errors",
    "Robot": "calib.robot.description",
    "load_robot": "calib.robot.description",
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
