"""The exception types that `calib` raises for bad input.

Every message is one line that names what is wrong (the file, row, pose, column or parameter),
so that the command line can print it as it is and exit non-zero without a traceback. The data
a caller may want to act on is carried as attributes (`path`, `row`, `column`, and the fields of
each subclass), so that nothing has to be parsed back out of the text.
"""

from __future__ import annotations


class CalibError(ValueError):
    """Bad input to calib: the message names the file, row, pose or parameter at fault.

    path, row (1-based line in its file), column: where, when known (else None)."""

    def __init__(
        self,
        message: str,
        *,
        path: str | None = None,
        row: int | None = None,
        column: str | None = None,
    ) -> None:
        super().__init__(message)
        self.path = path
        self.row = row
        self.column = column


class SingularConfigurationError(CalibError):
    """A configuration at or near the parallelogram singularity, or one the loop cannot close.

    pose: the index of the configuration in the batch that was evaluated (None when unknown);
    detail: what is wrong with it, without the name of the pose. `named` and `shifted` rename
    the pose (a file's row label, a chunk's offset) without parsing the message."""

    def __init__(
        self,
        message: str,
        *,
        pose: int | None = None,
        detail: str | None = None,
        path: str | None = None,
        row: int | None = None,
        column: str | None = None,
    ) -> None:
        super().__init__(message, path=path, row=row, column=column)
        self.pose = pose
        self.detail = message if detail is None else detail

    @classmethod
    def at_pose(cls, pose: int, detail: str) -> SingularConfigurationError:
        """The error of configuration `pose` of a batch: "pose N: detail"."""
        return cls(f"pose {pose}: {detail}", pose=pose, detail=detail)

    def named(
        self, label: str, *, path: str | None = None, row: int | None = None
    ) -> SingularConfigurationError:
        """The same error with its pose called `label` (e.g. "DATA.csv: row 5 (pose_id 3)"),
        and the file and its line that label names as `path` and `row` where given."""
        return SingularConfigurationError(
            f"{label}: {self.detail}",
            pose=self.pose,
            detail=self.detail,
            path=self.path if path is None else path,
            row=self.row if row is None else row,
            column=self.column,
        )

    def shifted(self, start: int) -> SingularConfigurationError:
        """The error of a chunk's pose i as pose start + i of the whole batch."""
        if self.pose is None:
            return self
        return SingularConfigurationError.at_pose(self.pose + start, self.detail)


class IdentifiabilityError(CalibError):
    """A pose set that does not identify every parameter of the model."""


class OutputOverlapError(CalibError):
    """An output path of a command that is one of its inputs, or another of its outputs.

    output / output_role: the path and what it was to hold; other / other_role: the input (or
    output) it would replace."""

    def __init__(
        self, message: str, *, output: str, output_role: str, other: str, other_role: str
    ) -> None:
        super().__init__(message, path=output)
        self.output = output
        self.output_role = output_role
        self.other = other
        self.other_role = other_role


class InputFormatError(CalibError):
    """A file that cannot be read exactly: its encoding, separator, header or a cell.

    detail: a short name of the problem (`encoding`, `separator`, `duplicate column`,
    `split value`, `csv`)."""

    def __init__(
        self,
        message: str,
        *,
        path: str,
        detail: str,
        row: int | None = None,
        column: str | None = None,
    ) -> None:
        super().__init__(message, path=path, row=row, column=column)
        self.detail = detail


class UnitsError(CalibError):
    """Measured positions whose scale does not fit the robot: ratio = measured / nominal spread;
    factor, unit: the known units mistake it matches (e.g. 25.4, "inches"), None if none."""

    def __init__(
        self, message: str, *, path: str | None, ratio: float, factor: float | None,
        unit: str | None,
    ) -> None:  # fmt: skip
        super().__init__(message, path=path)
        self.ratio = ratio
        self.factor = factor
        self.unit = unit


class OrientationMisfitError(CalibError):
    """Orientations that miss the nominal robot (median `misfit_deg` after registration) in
    every convention tried, while the positions fit it (`position_misfit_mm`)."""

    def __init__(
        self, message: str, *, path: str | None, misfit_deg: float, position_misfit_mm: float
    ) -> None:
        super().__init__(message, path=path)
        self.misfit_deg = misfit_deg
        self.position_misfit_mm = position_misfit_mm


class QuaternionConventionError(CalibError):
    """Orientations that fit the robot only under another quaternion convention (`convention`,
    e.g. "qx,qy,qz,qw conjugate"). misfit_deg: median angle after
    registration, by convention."""

    def __init__(
        self, message: str, *, path: str | None, convention: str,
        misfit_deg: dict[str, float],
    ) -> None:  # fmt: skip
        super().__init__(message, path=path)
        self.convention = convention
        self.misfit_deg = misfit_deg


class JointLimitError(CalibError):
    """A joint value with no representative (value + k * 360 deg) inside its limits.

    joint: the joint variable; value_deg; limits_deg (lower, upper); radians: whether the
    values given look like radians."""

    def __init__(
        self, message: str, *, path: str | None, row: int | None, joint: str, value_deg: float,
        limits_deg: tuple[float, float], radians: bool,
    ) -> None:  # fmt: skip
        super().__init__(message, path=path, row=row, column=f"{joint}_deg")
        self.joint = joint
        self.value_deg = value_deg
        self.limits_deg = limits_deg
        self.radians = radians


class DoubtfulResultError(CalibError):
    """A result the tool doubts, refused under --strict; reasons: the named doubts."""

    def __init__(self, message: str, *, reasons: tuple[str, ...]) -> None:
        super().__init__(message)
        self.reasons = reasons


class DescriptionError(CalibError):
    """A robot description that cannot be used; `path` (the file), `table` (e.g. "limits",
    "[links] 3") and `key` (or None for the whole table) say where."""

    def __init__(self, message: str, *, path: str, table: str, key: str | None = None) -> None:
        super().__init__(message)
        self.path = path
        self.table = table
        self.key = key


class JointConventionError(CalibError):
    """Measurements that fit the nominal robot only when one joint column is read another way
    (the description's [joint_map] or a link's theta is likely wrong): `joint` the joint
    variable, `change` how it was read (e.g. "-q3", "q3 + 90 deg", "q3 + q2"), misfit_mm the
    median position misfit after registration as given and as changed."""

    def __init__(
        self, message: str, *, path: str | None, joint: str, change: str,
        misfit_mm: tuple[float, float],
    ) -> None:  # fmt: skip
        super().__init__(message, path=path)
        self.joint = joint
        self.change = change
        self.misfit_mm = misfit_mm
