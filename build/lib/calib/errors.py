"""The one exception type that `calib` raises for bad input.

Every message is one line that names what is wrong (the file, row, pose, column or parameter),
so that the command line can print it as it is and exit non-zero without a traceback.
"""

from __future__ import annotations


class CalibError(ValueError):
    """Bad input to calib: the message names the file, row, pose or parameter at fault."""


class SingularConfigurationError(CalibError):
    """A configuration at or near the parallelogram singularity, or one the loop cannot close."""


class IdentifiabilityError(CalibError):
    """A pose set that does not identify every parameter of the model."""
