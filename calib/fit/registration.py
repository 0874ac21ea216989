"""Verifying a calibration later (issue 30): the robot fixed, only a new set-up's frames fitted.

A calibration is checked the way it was made, but rarely in the same set-up: the tracker stands
elsewhere, the probe or the reflector nest was mounted again. Its robot parameters still hold;
its `base_T` (tracker from robot base) and `tool_T` (flange from probe), and the targets'
offsets, do not. `register_frames` fits only the named frames to a file's measurements, the
robot's parameters (base and tool parameters included: they sit between the frames) fixed:

    pose_row = B @ P(q_row, x) @ T @ target_row,   P = the calibrated model in its own frames,

with B = B0 Exp(xi_B) (the base frame, turned about the robot base's origin, so that a tracker
metres away does not make rotation and translation one), T = T0 Exp(xi_T) and each target's
offset o_t = o0_t + delta_t, weighted least squares on the rows' residuals (as the fit weighs
them) by Gauss-Newton. B0 is a Kabsch fit of the predicted probe points on the measured ones
when the base is registered (a tracker anywhere, turned any way), else the calibration's; T0
and o0 the calibration's (a re-mounted probe moves by millimetres). What the rows cannot
determine (the tool's rotation from positions of one point) stays the calibration's, and the
degrees of freedom absorbed are the rank of the fit.

`evaluate_registered` is `h4 evaluate --register`: the frames fitted on a file's
`split=calibration` rows and the statistics on its validation rows (or, without a split
column, both on every row, said with the degrees of freedom absorbed). `check_same_set_up` is
the refusal without `--register`: a median misfit of centimetres that a registration of base
and tool removes is a new set-up, not a robot error of centimetres.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from calib.errors import CalibError
from calib.fit.calibration import Calibration
from calib.fit.evaluation import error_stats, predicted_errors
from calib.fit.rigid import pose_residuals
from calib.fit.robust import ALPHA, outliers
from calib.fit.target_files import TARGET_COLUMN, has_target_columns, rows_from_dataset
from calib.robot.transforms import kabsch, matrix_from_rotvec

FRAMES = ("base", "tool", "targets")
# without --register: a file whose median position misfit is above REFUSE_MISFIT [m] and that a
# registration of base and tool brings REFUSE_GAIN times lower was measured in another set-up
REFUSE_MISFIT = 0.01
REFUSE_GAIN = 5.0
MAX_ITERATIONS = 30
MAX_ROUNDS = 10  # refits of the outlier rejection
STEP = 1e-7  # central differences of the residuals [m, rad]: exact to ~1e-12 at these sizes
FINAL_STEP = 1e-9  # [m, rad] the largest step `_final_step` takes without the cost's test


class NewSetUpError(CalibError):
    """A file measured in another set-up than the calibration (its frames differ): its median
    position misfit [m] as the calibration predicts it and once base and tool are registered."""

    def __init__(self, message: str, *, path: str, misfit: float, registered: float) -> None:
        super().__init__(message, path=path)
        self.misfit = misfit
        self.registered = registered


def parse_frames(text: str) -> tuple[str, ...]:
    """`--register base,tool` -> ("base", "tool"), in FRAMES order; CalibError for a name not
    in FRAMES, an empty list, or tool with targets (the tool frame moves every target with it:
    the two are one set of freedoms)."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in FRAMES]
    if bad or not names:
        raise CalibError(
            f"--register: {bad[0] if bad else text!r} is not a frame to register "
            f"(frames: {', '.join(FRAMES)}; e.g. --register base,tool)"
        )
    if "tool" in names and "targets" in names:
        raise CalibError(
            "--register: tool and targets together: the tool frame moves every target with "
            "it; register the tool (a probe or nest mounted again as a whole) or the targets "
            "(reflectors set again one by one)"
        )
    return tuple(f for f in FRAMES if f in names)


@dataclass(frozen=True)
class Registration:
    """The calibration in the frames of a new set-up: `calibration` (the robot's parameters as
    they were; base_T, tool_T, the targets' offsets fitted), the frames registered, the
    degrees of freedom absorbed (`dof`: the rank of the fit), the rows fitted, the median
    position misfit [m] on them before and after, and whether Gauss-Newton converged."""

    calibration: Calibration
    frames: tuple[str, ...]
    dof: int
    rows: int
    misfit_before: float
    misfit_after: float
    converged: bool
    rejected: tuple[int, ...] = ()  # rows left out as outliers (calib.fit.robust), 0-based

    def to_dict(self) -> dict[str, Any]:
        return {
            "frames": list(self.frames),
            "degrees_of_freedom": self.dof,
            "rows": self.rows,
            "median_misfit_before_mm": 1e3 * self.misfit_before,
            "median_misfit_after_mm": 1e3 * self.misfit_after,
            "converged": self.converged,
            "rejected_rows": len(self.rejected),
            "base_T": self.calibration.base_T.tolist(),
            "tool_T": self.calibration.tool_T.tolist(),
            **(
                {"targets": {t.name: t.offset.tolist() for t in self.calibration.targets}}
                if self.calibration.targets
                else {}
            ),
        }


@dataclass(frozen=True)
class _Problem:
    """The registration's least squares: the model's poses P (N, 4, 4) in its own frames, each
    row's target index (into `offsets0`, (T, 3); none: the probe), the measurements, the
    weights (N, 6) and which frame components are free."""

    P: np.ndarray
    target: np.ndarray | None
    offsets0: np.ndarray
    turns: np.ndarray | None  # (N, 3, 3) each row's target rotation in the probe frame
    B0: np.ndarray
    T0: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    weights: np.ndarray
    free: np.ndarray  # (12 + 3 T,) bool: base (w, v), tool (w, v), every target's offset

    def subset(self, keep: np.ndarray) -> _Problem:
        """The problem of the rows `keep` (N,) bool."""
        return replace(
            self, P=self.P[keep], target=None if self.target is None else self.target[keep],
            turns=None if self.turns is None else self.turns[keep],
            positions=self.positions[keep], rotations=self.rotations[keep],
            weights=self.weights[keep],
        )  # fmt: skip

    def scores(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each row's squared weighted residual s2 (N,) and its measurement count k (N,)."""
        r = self.residuals(x).reshape(-1, 6)
        return np.sum(r**2, axis=1), np.count_nonzero(self.weights, axis=1)

    def frames(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        full = np.zeros(self.free.size)
        full[self.free] = x
        return (
            self.B0 @ _exp(full[:6]),
            self.T0 @ _exp(full[6:12]),
            self.offsets0 + full[12:].reshape(-1, 3),
        )

    def predict(self, x: np.ndarray) -> np.ndarray:
        B, T, o = self.frames(x)
        poses = B @ self.P @ T
        if self.target is not None:
            poses = poses.copy()
            poses[:, :3, 3] += np.einsum("nij,nj->ni", poses[:, :3, :3], o[self.target])
            if self.turns is not None:
                poses[:, :3, :3] = poses[:, :3, :3] @ self.turns
        return poses

    def residuals(self, x: np.ndarray) -> np.ndarray:
        r = pose_residuals(self.predict(x), self.positions, self.rotations) * self.weights
        return r.reshape(-1)

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        cols = []
        for k in range(x.size):
            d = np.zeros_like(x)
            d[k] = STEP
            cols.append((self.residuals(x + d) - self.residuals(x - d)) / (2 * STEP))
        return np.stack(cols, axis=1)


def _exp(xi: np.ndarray) -> np.ndarray:
    """A small rigid motion: rotation vector xi[:3], translation xi[3:]."""
    T = np.eye(4)
    T[:3, :3] = matrix_from_rotvec(xi[:3])
    T[:3, 3] = xi[3:]
    return T


def register_frames(
    cal: Calibration,
    q: np.ndarray,
    positions: np.ndarray,
    rotations: np.ndarray,
    has_orientation: np.ndarray,
    frames: Sequence[str],
    *,
    target: Sequence[str] | None = None,
    sigma: np.ndarray | None = None,
) -> Registration:
    """Fit the named `frames` (FRAMES) of `cal` to measurements of a new set-up, the robot's
    parameters fixed (module docstring). q (N, n) [rad]; positions (N, 3) [m]; rotations
    (N, 3, 3) (I where none) in the tracker frame; target: each row's target name (a
    calibration with targets); sigma (N, 6) [rad x3, m x3] per row (default the calibration's
    sigma_pos, sigma_rot). CalibError for `targets` on a calibration without any."""
    frames = tuple(frames)
    if "targets" in frames and not cal.targets:
        raise CalibError(
            "--register targets: the calibration has no targets (one probe): register its tool"
        )
    problem = _problem(cal, q, positions, rotations, has_orientation, frames, target, sigma)
    measured = int(np.count_nonzero(problem.weights))
    if measured < int(problem.free.sum()):
        raise CalibError(
            f"{len(q)} rows give {measured} measurements, fewer than the "
            f"{int(problem.free.sum())} degrees of freedom of registering {' and '.join(frames)}"
        )
    before = _median_misfit(replace(problem, B0=cal.base_T), np.zeros(int(problem.free.sum())))
    x, converged, dof, rejected = _robust_fit(problem)
    B, T, o = problem.frames(x)
    targets = tuple(replace(t, offset=o[k]) for k, t in enumerate(cal.targets))
    new = replace(cal, base_T=B, tool_T=T, targets=targets)
    after = _median_misfit(problem, x)
    return Registration(new, frames, dof, len(q), before, after, converged, rejected)


def _robust_fit(problem: _Problem) -> tuple[np.ndarray, bool, int, tuple[int, ...]]:
    """Gauss-Newton on every row, then without the rows whose chi2 score exceeds the threshold
    of calib.fit.robust (as `h4 calibrate` rejects them: a tracker blunder must not move the
    frames), refitted until the rejected set is stable. The solution, converged, the rank,
    the rejected rows' indices."""
    x, converged, dof = _gauss_newton(problem, np.zeros(int(problem.free.sum())))
    keep = np.ones(len(problem.P), dtype=bool)
    for _ in range(MAX_ROUNDS):
        s2, k = problem.scores(x)
        out, _, _ = outliers(s2, k, keep, x.size, ALPHA)
        if np.array_equal(~out, keep) or int((~out).sum()) * 3 < x.size:
            break
        keep = ~out
        x, converged, dof = _gauss_newton(problem.subset(keep), x)
    return x, converged, dof, tuple(int(i) for i in np.flatnonzero(~keep))


def _problem(
    cal: Calibration,
    q: np.ndarray,
    positions: np.ndarray,
    rotations: np.ndarray,
    has_orientation: np.ndarray,
    frames: tuple[str, ...],
    target: Sequence[str] | None,
    sigma: np.ndarray | None,
) -> _Problem:
    """The poses in the model's own frames, the start (a Kabsch base when it is registered),
    the weights and the free components."""
    n = len(q)
    P = cal.model.evaluate(q, cal.x).poses
    if not np.all(np.isfinite(P)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(P.reshape(n, -1)), axis=1))[0])
        raise CalibError(f"pose {bad}: the calibration predicts no finite pose to register")
    idx, offsets0, turns = _targets(cal, target, n)
    s = np.empty((n, 6))
    s[:, :3], s[:, 3:] = cal.sigma_rot, cal.sigma_pos
    if sigma is not None:
        s[:] = sigma
    w = 1.0 / s
    has_rot = np.asarray(has_orientation, dtype=bool)
    w[~has_rot, :3] = 0.0
    B0, T0 = cal.base_T, cal.tool_T
    free = np.zeros(12 + offsets0.size, dtype=bool)
    if "base" in frames:
        free[:6] = True
        points = (P @ T0)[:, :3, 3]
        if idx is not None:
            points = points + np.einsum("nij,nj->ni", (P @ T0)[:, :3, :3], offsets0[idx])
        B0 = kabsch(points, positions)
    if "tool" in frames:
        free[9:12] = True
        # the tool's rotation moves the probe point only through target offsets: positions of
        # one point alone leave it where it was
        free[6:9] = bool(has_rot.any()) or (idx is not None and len(np.unique(idx)) > 1)
    if "targets" in frames:
        free[12:] = True
    return _Problem(P, idx, offsets0, turns, B0, T0, positions, rotations, w, free)


def _targets(
    cal: Calibration, target: Sequence[str] | None, n: int
) -> tuple[np.ndarray | None, np.ndarray, np.ndarray | None]:
    """Each row's index into the calibration's targets (None: one probe without targets), their
    offsets (T, 3), and each row's target rotation (N, 3, 3) in the probe frame (None when no
    target has one); a further 6-DoF probe's rotation is kept, only offsets are registered."""
    if not cal.targets:
        return None, np.zeros((0, 3)), None
    names = [t.name for t in cal.targets]
    rows = list(target) if target is not None else [names[0]] * n
    missing = [t for t in rows if t not in names]
    if missing:
        raise CalibError(
            f"target {missing[0]!r} is not one of the calibration's ({', '.join(names)})"
        )
    idx = np.array([names.index(t) for t in rows], dtype=int)
    offsets = np.array([t.offset for t in cal.targets], dtype=float)
    if all(t.rotation is None for t in cal.targets):
        return idx, offsets, None
    R = np.array([np.eye(3) if t.rotation is None else t.rotation for t in cal.targets])
    return idx, offsets, R[idx]


def _gauss_newton(problem: _Problem, x: np.ndarray) -> tuple[np.ndarray, bool, int]:
    """Gauss-Newton with step halving from x; minimum-norm steps, so a direction the rows do
    not determine stays where it started. The solution, converged, the rank. Where it stops,
    the last step is taken without the cost's test when it is a rounding-level one
    (`_final_step`)."""
    r = problem.residuals(x)
    cost = float(r @ r)
    rank = 0
    for _ in range(MAX_ITERATIONS):
        step, rank = _step(problem, x, r)
        t = 1.0
        while t > 1e-4:
            x_new = x + t * step
            r_new = problem.residuals(x_new)
            cost_new = float(r_new @ r_new)
            if cost_new <= cost:
                break
            t *= 0.5
        else:
            return _final_step(x, step), True, rank
        gain = cost - cost_new
        x, r, cost = x_new, r_new, cost_new
        if gain <= 1e-12 * max(cost, 1e-300) or float(np.abs(t * step).max()) < 1e-12:
            return _final_step(x, _step(problem, x, r)[0]), True, rank
    return x, False, rank


def _step(problem: _Problem, x: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, int]:
    """The minimum-norm Gauss-Newton step at x (residuals r) and the Jacobian's rank."""
    step, _, rank, _sv = np.linalg.lstsq(problem.jacobian(x), -r, rcond=1e-9)
    return step, int(rank)


def _final_step(x: np.ndarray, step: np.ndarray) -> np.ndarray:
    """x moved by the Gauss-Newton step there when it moves no component by more than
    FINAL_STEP. Near the minimum the cost's own rounding (positions metres from the tracker:
    about 1e-12 of it, the change a step of 1e-11 m makes) decides whether such a step lowers
    it, so the iteration stopped at a point that depends on the rounding's draw, 5e-11 m from
    the minimum on a 12-row file (the median misfit 8e-7 of itself elsewhere on another CPU);
    the step goes to where J^T r = 0 whatever the draw."""
    return x + step if float(np.abs(step).max()) <= FINAL_STEP else x


def _median_misfit(problem: _Problem, x: np.ndarray) -> float:
    d = problem.predict(x)[:, :3, 3] - problem.positions
    return float(np.median(np.linalg.norm(d, axis=1)))


# --- a dataset file ---------------------------------------------------------------------------


def dataset_targets(cal: Calibration, data: Any) -> list[str] | None:
    """The target each row of a dataset measured (its target column, else the calibration's
    one target), None for a one-probe calibration."""
    if not cal.targets:
        return None
    if TARGET_COLUMN in data.extra:
        return [t.strip() for t in data.extra[TARGET_COLUMN]]
    return [cal.targets[0].name] * len(data)


def register_dataset(cal: Calibration, data: Any, frames: Sequence[str]) -> Registration:
    """register_frames on a calib.data.dataset.Dataset's rows (its target and sigma columns)."""
    sigma = None
    if has_target_columns(data):
        sigma = rows_from_dataset(data, cal.sigma_pos, cal.sigma_rot).sigma
    return register_frames(
        cal, data.q, data.positions, data.rotations, data.has_orientation, frames,
        target=dataset_targets(cal, data), sigma=sigma,
    )  # fmt: skip


@dataclass(frozen=True)
class RegisteredEvaluation:
    """`h4 evaluate --register`: the registration, the statistics (as `h4 evaluate --json`) of
    the registered calibration on the rows scored, and whether those are the rows the frames
    were fitted on (`in_sample`: then the statistics are lowered by `registration.dof`)."""

    registration: Registration
    stats: dict[str, Any]
    scored: Any  # the Dataset scored
    in_sample: bool

    def note(self) -> str:
        r = self.registration
        what = " and ".join(r.frames)
        head = (
            f"registered {what} ({r.dof} degrees of freedom; the robot's parameters kept) on "
            f"{r.rows} rows: median position misfit {1e3 * r.misfit_before:.3f} mm -> "
            f"{1e3 * r.misfit_after:.3f} mm"
            + (f" ({len(r.rejected)} outlying rows left out)" if r.rejected else "")
        )
        if self.in_sample:
            avoid = (
                "--split validation scores other rows"
                if "split" in self.scored.extra
                else "a split column with calibration and validation rows avoids it"
            )
            return head + (
                f"; scored on the same rows, so the {r.dof} degrees of freedom absorbed some of "
                f"the error ({avoid})"
            )
        return head + f"; scored on {len(self.scored)} other rows"

    def to_dict(self) -> dict[str, Any]:
        return {
            **self.stats,
            "registration": {**self.registration.to_dict(), "scored_in_sample": self.in_sample},
        }


def evaluate_registered(
    cal: Calibration,
    data: Any,
    frames: Sequence[str],
    split: str | None = None,
    chunk: int | None = None,
) -> RegisteredEvaluation:
    """The frames registered on the `split=calibration` rows of `data` when it has a split
    column (else on every row), the statistics on the rows of `split` (default validation;
    without a split column every row), predicted by chunks of rows (`predicted_errors`)."""
    has_split = "split" in data.extra
    fit_rows = data.split("calibration") if has_split else data
    scored = data.split(split or "validation") if has_split else data.split(split or "")
    reg = register_dataset(cal, fit_rows, frames)
    errors = predicted_errors(reg.calibration, scored, dataset_targets(cal, scored) or [], chunk)
    stats = error_stats(errors, per_pose=False)
    in_sample = not has_split or (split or "validation") == "calibration"
    return RegisteredEvaluation(reg, stats, scored, in_sample)


def cross_registered(cal: Calibration, data: Any, frames: Sequence[str]) -> np.ndarray:
    """(N, 4, 4) a prediction of every row of `data` by `cal` in a set-up registered without
    it: the configurations (calib.fit.target_files.configuration_keys) dealt alternately into two
    halves, the frames registered on one half predict the other, and the other way round (how
    `h4 crossvalidate --register` scores a fold: as if its configurations were measured in a
    new set-up, the registration never fitted on the rows it scores)."""
    from calib.fit.target_files import configuration_keys

    keys = configuration_keys(data)
    index = {k: i for i, k in enumerate(dict.fromkeys(keys))}
    if len(index) < 2:
        raise CalibError(f"{data.path}: one configuration: no half left to register on")
    half = np.array([index[k] % 2 for k in keys])
    out = np.empty((len(data), 4, 4))
    for h in (0, 1):
        scored = half == h
        reg = register_dataset(cal, data.subset(~scored), frames)
        rows = data.subset(scored)
        out[scored] = reg.calibration.predict_targets(rows.q, dataset_targets(cal, rows) or [])
    return out


def check_same_set_up(
    cal: Calibration, data: Any, where: str | None = None, misfit: float | None = None
) -> None:
    """Refuse (NewSetUpError) a dataset measured in another set-up: its median position misfit
    above REFUSE_MISFIT and REFUSE_GAIN times lower once base and tool (base and targets, for
    a calibration with targets) are registered; the message hints at --register. `misfit`:
    that median [m] when the caller has it (PoseErrors.median_position), else computed here."""
    if misfit is None:
        predicted = cal.predict_targets(data.q, dataset_targets(cal, data) or [])
        misfit = float(np.median(np.linalg.norm(predicted[:, :3, 3] - data.positions, axis=1)))
    if not (np.isfinite(misfit) and misfit > REFUSE_MISFIT):
        return  # a calibration that predicts no finite pose: the statistics say so
    frames = ("base", "tool")
    reg = register_dataset(cal, data, frames)
    if reg.misfit_after * REFUSE_GAIN >= misfit:
        return  # registering does not explain it: the statistics say what is wrong
    path = where or str(data.path)
    raise NewSetUpError(
        f"{path}: measured in another set-up than the calibration: median position misfit "
        f"{1e3 * misfit:.1f} mm, {1e3 * reg.misfit_after:.3f} mm once base and tool are "
        "registered (a tracker set up again, a probe mounted again): pass --register base,tool "
        "to fit those frames with the robot's parameters kept",
        path=path, misfit=misfit, registered=reg.misfit_after,
    )  # fmt: skip
