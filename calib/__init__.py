"""calib: kinematic calibration of serial robots, plain or with a parallelogram (To & Webb, 2012).

Pure numpy/scipy: robot descriptions as data, exact kinematics with the four-bar closure,
the paper's models with analytic Jacobians, identifiability, Gauss-Newton identification.

The rooms, by stage (docs/layout.md; each package's docstring says what it may import):
`calib.robot` what the robot is, `calib.data` measurement files in and result files out,
`calib.fit` the identification and whether to believe it, `calib.design` what to measure,
`calib.use` using a calibration; `calib.cli` the `h4` command line. On this floor, which every
room may use: `calib.errors`, `calib.blas`, `calib.provenance`. The module paths of before
(`calib.identify`, ...) still import, for one release (`calib._moved`).
"""

from calib import _moved
from calib.errors import CalibError, IdentifiabilityError, SingularConfigurationError
from calib.robot.description import Robot, load_robot

_moved.install()

__all__ = [
    "CalibError",
    "IdentifiabilityError",
    "Robot",
    "SingularConfigurationError",
    "load_robot",
]
