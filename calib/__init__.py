"""calib: kinematic calibration of serial robots, plain or with a parallelogram (To & Webb, 2012).

Pure numpy/scipy: robot descriptions as data, exact kinematics with the four-bar closure,
the paper's models with analytic Jacobians, identifiability, Gauss-Newton identification.
"""

from calib.description import Robot, load_robot
from calib.errors import CalibError, IdentifiabilityError, SingularConfigurationError

__all__ = [
    "CalibError",
    "IdentifiabilityError",
    "Robot",
    "SingularConfigurationError",
    "load_robot",
]
