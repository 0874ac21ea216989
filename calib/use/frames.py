"""The frames a target or a measured pose can be given in, and what each means: the one list
that `calib.use.compensation.targets_in_tracker` transforms from and that the `--frame` of
h4 compensate, evaluate and iso9283 offers (its help and its refusal, calib.cli.common).

It imports nothing, so that the command line's parser can read it without numpy.
"""

from __future__ import annotations

DEFAULT_FRAME = "tracker"

# name -> (what it is, in the --frame help; what it is, in a refusal's list of the frames)
FRAMES: dict[str, tuple[str, str]] = {
    "tracker": (
        "the measurement (tracker) frame of the calibration data",
        "the measurement frame, the default",
    ),
    "base": (
        "the robot base frame in which PARAMS.json writes the calibrated model: a target "
        "p_base (and orientation R_base) is the tracker-frame target base_T p_base (its "
        "orientation base_T's rotation times R_base), base_T being PARAMS.json's "
        "tracker-from-base transform (4x4, metres); identified base-link "
        "deviations are part of the calibrated robot, not of this frame",
        "the robot base frame of PARAMS.json's base_T",
    ),
}


def frame_help(name: str) -> str:
    """What frame `name` is, as the --frame help says it."""
    return FRAMES[name][0]


def frames_offered() -> str:
    """The frames as a refusal lists them: `tracker (the measurement frame, the default) or
    base (...)`."""
    return " or ".join(f"{name} ({short})" for name, (_, short) in FRAMES.items())
