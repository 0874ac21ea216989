"""Held-out errors from one campaign: k-fold cross-validation by configuration.

An integrator with one measurement campaign wants to know how well a calibration predicts
configurations it was not fitted on, and how much better than the nominal robot. The
configurations (calib.fit.target_files.configuration_keys: every row of one configuration, several
SMRs or probes, stays together) are dealt into K folds, seeded (`assign_folds`). For each
fold the model is fitted on the other folds' rows exactly as `h4 calibrate` fits a file
(calib.fit.fit_dataset.calibrate_dataset: the same FitOptions, outlier rejection and doubts), and
it predicts the held-out rows with the base, tool and target offsets identified in that fit.
The baseline is the nominal robot with only its frames (base, tool, target offsets)
registered on the same training rows (calib.fit.fit_dataset.registered_nominal_dataset: where the
fit starts). Both are scored as `h4 evaluate` scores a file (calib.fit.evaluation).

A fold whose fit fails (CalibError: too few rows, a singular configuration, ...) is kept with
its error; a held-out target that no training row measured is refused before any fit
(UnseenTargetError).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from calib.errors import CalibError
from calib.fit.calibration import Calibration
from calib.fit.evaluation import pose_error_stats, public_stats
from calib.fit.fit_dataset import (
    _keywords,
    calibrate_dataset,
    identify_dataset,
    registered_nominal_dataset,
)
from calib.fit.guard import held_out_doubts, plain_fits
from calib.fit.identify import FitOptions
from calib.fit.models import Model
from calib.fit.target_files import TARGET_COLUMN, configuration_keys
from calib.fit.warm_start import Start, start_of
from calib.robot.transforms import rotvec_from_matrix


class UnseenTargetError(CalibError):
    """A held-out row measures a target that none of its fold's training rows measured: no
    fit of that fold can place it. target: its name; fold: the fold (1-based)."""

    def __init__(self, message: str, *, target: str, fold: int, path: str, row: int) -> None:
        super().__init__(message, path=path, row=row, column=TARGET_COLUMN)
        self.target = target
        self.fold = fold


class FoldsError(CalibError):
    """Folds that cannot be made: K below 2, or more folds than configurations.
    folds: the K asked for; configurations: how many the file has."""

    def __init__(self, message: str, *, path: str, folds: int, configurations: int) -> None:
        super().__init__(message, path=path)
        self.folds = folds
        self.configurations = configurations


# --- the folds --------------------------------------------------------------------------------


def configurations(data: Any) -> tuple[list[str], np.ndarray]:
    """The distinct configurations in order of first appearance, and each row's index into
    them."""
    keys = configuration_keys(data)
    order = list(dict.fromkeys(keys))
    index = {k: i for i, k in enumerate(order)}
    return order, np.array([index[k] for k in keys], dtype=int)


def assign_folds(data: Any, k: int | None, seed: int = 0, in_order: bool = False) -> np.ndarray:
    """The fold (0-based) of every row of `data`: its configuration's. k None: leave one
    configuration out (each configuration a fold, in file order). Otherwise the
    configurations, shuffled by numpy's default_rng(seed) (in file order with `in_order`), are
    dealt round-robin, so the folds' sizes differ by at most one. FoldsError for k < 2 or more
    folds than configurations."""
    names, of_row = configurations(data)
    n = len(names)
    if k is not None and k < 2:
        raise FoldsError(
            f"--folds must be at least 2, got {k}", path=data.path, folds=k, configurations=n
        )
    if n < 2 or (k is not None and n < k):
        what = "leave-one-out" if k is None else f"{k} folds"
        raise FoldsError(
            f"{data.path}: {n} configuration{'s' if n != 1 else ''}, too few for {what} "
            "(every fold holds out at least one, and at least two folds)",
            path=data.path, folds=n if k is None else k, configurations=n,
        )  # fmt: skip
    n_folds = n if k is None else k
    if seed < 0:
        raise CalibError(f"--seed must be >= 0, got {seed}")
    shuffle = not in_order and k is not None  # leave-one-out: the folds in file order
    order = np.random.default_rng(seed).permutation(n) if shuffle else np.arange(n)
    fold_of_configuration = np.empty(n, dtype=int)
    fold_of_configuration[order] = np.arange(n) % n_folds
    return fold_of_configuration[of_row]


def configuration_name(data: Any, i: int) -> str:
    """How a report names row i's configuration: its pose_id, else its row in the file."""
    if "pose_id" in data.extra:
        return data.extra["pose_id"][i].strip()
    return f"row {data.line(i)}"


def check_targets(data: Any, folds: np.ndarray) -> None:
    """Refuse (UnseenTargetError, naming the row, target and fold) a held-out row whose
    target no training row of its fold measured."""
    if TARGET_COLUMN not in data.extra:
        return
    names = np.array([t.strip() for t in data.extra[TARGET_COLUMN]])
    for f in np.unique(folds):
        seen = set(names[folds != f].tolist())
        for i in np.flatnonzero((folds == f) & ~np.isin(names, list(seen))):
            raise UnseenTargetError(
                f"{data.path}: {data.row_label(int(i))}, column target: target {str(names[i])!r} "
                f"is measured only in configurations fold {f + 1} holds out: no fit without "
                "them can place it (measure it in more configurations, or leave its rows out)",
                target=str(names[i]), fold=int(f) + 1, path=data.path,
                row=data.line(int(i)),
            )  # fmt: skip


# --- one fold ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Errors:
    """Per-row errors of predictions against a dataset's rows: position [mm] of every row,
    orientation [deg] of the rows that have one, and `h4 evaluate --json`'s statistics."""

    position_mm: np.ndarray
    orientation_deg: np.ndarray
    stats: dict[str, Any]

    @property
    def mean_mm(self) -> float:
        return float(self.stats["position_mm"]["mean"])


def row_targets(cal: Calibration, data: Any) -> list[str]:
    """The target each row measured: the target column, else the calibration's one target
    (none: a probe without a target column)."""
    if TARGET_COLUMN in data.extra:
        return [t.strip() for t in data.extra[TARGET_COLUMN]]
    return [t.name for t in cal.targets[:1]] * len(data)


def errors(cal: Calibration, data: Any, register: tuple[str, ...] = ()) -> Errors:
    """How `cal` predicts the rows of `data` (as `h4 evaluate` scores them); with `register`
    (frames, calib.fit.registration) in a set-up registered on the other half of them."""
    if register:
        from calib.fit.registration import cross_registered

        predicted = cross_registered(cal, data, register)
    else:
        predicted = cal.predict_targets(data.q, row_targets(cal, data))
    stats = pose_error_stats(predicted, data.positions, data.rotations, data.has_orientation)
    h = data.has_orientation
    dR = data.rotations[h] @ np.swapaxes(predicted[h, :3, :3], -1, -2)
    angle = np.degrees(np.linalg.norm(rotvec_from_matrix(dR), axis=1))
    return Errors(np.array(stats["per_pose_position_mm"]), angle, public_stats(stats))


@dataclass(frozen=True)
class FoldResult:
    """One fold: `fold` (1-based), the configurations it holds out (names), how many rows
    were held out and trained on. Once fitted: the calibration's errors on the held-out
    rows, the registered nominal robot's on the same rows (the baseline), the fit's residual
    on its training rows (every one, rejected too, as `h4 evaluate` on them), the rows the
    outlier rejection left out, the fit's doubts. A fold whose fit or prediction failed has
    `error` (the one-line message) and no errors."""

    fold: int
    configurations: tuple[str, ...]
    held_out_rows: int
    training_rows: int
    held_out: Errors | None = None
    baseline: Errors | None = None
    residual: Errors | None = None
    rejected: tuple[str, ...] = ()
    doubts: tuple[str, ...] = ()
    error: str | None = None
    # +residual: what the fold's inner cross-validation chose ("none", or its length scale and
    # regularisation) and the held-out rows where the correction was reduced or zero (far
    # from every training configuration); None for a model without it
    correction: str | None = None
    outside: tuple[str, ...] = ()
    learned_from: int = 0  # the configurations the fold's correction was learned from
    # a fold whose fit rejected rows: the held-out errors of the same fit without rejection
    # (None: nothing rejected, the two are the same fit)
    without_rejection: Errors | None = None
    # the fit's iterations, whether it converged and why it stopped (calib.fit.gauss_newton)
    iterations: int | None = None
    converged: bool | None = None
    stopped: str | None = None
    # the fold's calibration itself (not written to the report)
    calibration: Calibration | None = field(default=None, repr=False, compare=False)

    @property
    def ratio(self) -> float | None:
        """Held-out mean position error of the calibration over the baseline's."""
        if self.held_out is None or self.baseline is None or self.baseline.mean_mm == 0:
            return None
        return self.held_out.mean_mm / self.baseline.mean_mm

    def to_dict(self) -> dict[str, Any]:
        return {
            "fold": self.fold,
            "configurations": list(self.configurations),
            "held_out_rows": self.held_out_rows,
            "training_rows": self.training_rows,
            "held_out": None if self.held_out is None else self.held_out.stats,
            "baseline": None if self.baseline is None else self.baseline.stats,
            "calibration_residual": None if self.residual is None else self.residual.stats,
            "ratio": self.ratio,
            "rejected": list(self.rejected),
            "doubtful": list(self.doubts),
            "error": self.error,
            "held_out_without_rejection": None
            if self.without_rejection is None
            else self.without_rejection.stats,
            "residual_correction": self.correction,
            "outside_correction": list(self.outside),
            "correction_configurations": self.learned_from,
            "iterations": self.iterations,
            "converged": self.converged,
            "stopped": self.stopped,
        }


def run_fold(
    model: Model,
    data: Any,
    held: np.ndarray,
    fold: int,
    options: FitOptions,
    bounds: tuple[float, float],
    register: tuple[str, ...] = (),
    start: Start | None = None,
) -> FoldResult:
    """Fit on the rows not `held` (bool (N,)), score the held-out ones, and the baseline (both
    with the `register` frames registered anew, `errors`). start: where the fold's fit starts
    (calib.fit.warm_start: the fit of every row; None: the nominal robot); its refits without
    an option (the guard) and without rejection start from the fold's fit."""
    names = tuple(dict.fromkeys(configuration_name(data, int(i)) for i in np.flatnonzero(held)))
    train, test = data.subset(~held), data.subset(held)
    base = FoldResult(fold, names, int(held.sum()), int((~held).sum()))
    try:
        cal, found = calibrate_dataset(model, train, replace(options, start=start), bounds)
        own = start_of(cal) if start is not None else None
        nominal = registered_nominal_dataset(model, train, options)
        guard = _guard(cal, model, train, test, options, bounds, own)
        return replace(
            base, held_out=errors(cal, test, register),
            baseline=errors(nominal, test, register),
            residual=errors(cal, train),
            rejected=tuple(r.label for r in cal.robust.rejected) if cal.robust else (),
            doubts=tuple(d.message for d in [*found, *guard]),
            **_correction_fields(cal, test),
            without_rejection=_without_rejection(cal, model, train, test, options, bounds, own),
            iterations=cal.iterations, converged=cal.converged,
            stopped=cal.extra.get("stopped"), calibration=cal,
        )  # fmt: skip
    except CalibError as exc:
        return replace(base, error=str(exc))


def _guard(
    cal: Calibration,
    model: Model,
    train: Any,
    test: Any,
    options: FitOptions,
    bounds: tuple[float, float],
    start: Start | None = None,
) -> list[Any]:
    """calib.fit.guard on the fold: held-out rows where an option moves the prediction by more
    than the training rows supported (the fits without each option from `start`)."""
    return held_out_doubts(cal, plain_fits(model, train, options, bounds, start), train, test)


def _without_rejection(
    cal: Calibration,
    model: Model,
    train: Any,
    test: Any,
    options: FitOptions,
    bounds: tuple[float, float],
    start: Start | None = None,
) -> Errors | None:
    """The held-out errors of the fold's fit with every training row kept, when its outlier
    rejection dropped some (so a report can say whether the rejection helped); from `start`
    (the fold's fit: the same parameters)."""
    if cal.robust is None or not cal.robust.rejected:
        return None
    plain, _ = calibrate_dataset(model, train, replace(options, robust=False, start=start),
                                 bounds)  # fmt: skip
    return errors(plain, test)


def rejection_effect(cv: CrossValidation) -> dict[str, Any] | None:
    """Over the folds whose fit rejected rows: how many, and their held-out mean with the
    rejection and without (the same rows); None when no fold rejected any."""
    folds = [f for f in cv.fitted if f.without_rejection is not None]
    if not folds:
        return None
    assert all(f.held_out is not None for f in folds)
    rows = sum(f.held_out_rows for f in folds)
    on = sum(float(f.held_out.position_mm.sum()) for f in folds if f.held_out is not None)
    off = sum(float(f.without_rejection.position_mm.sum()) for f in folds
              if f.without_rejection is not None)  # fmt: skip
    return {"folds": len(folds), "rows": rows, "with_mm": on / rows, "without_mm": off / rows}


def correction_text(correction: Any) -> str:
    """How a report names a residual correction's choice."""
    if not correction.active:
        return "none"
    return f"l {correction.length:g} rad, rho {correction.rho:.3g}"


def _correction_fields(cal: Calibration, test: Any) -> dict[str, Any]:
    if cal.correction is None:
        return {}
    p = cal.correction.predict(test.q)
    outside = tuple(test.row_label(int(i)) for i in np.flatnonzero(p.outside))
    learned = len(np.unique(np.round(cal.correction.rows.q, 12), axis=0))
    return {"correction": correction_text(cal.correction), "outside": outside,
            "learned_from": learned}  # fmt: skip


def full_start(model: Any, data: Any, options: Any) -> Start | None:
    """The Start at the fit of every row of `data` (calib.fit.fit_dataset, `options` without
    outlier rejection: a starting point, not a result); None when that fit fails (then every
    fold starts from the nominal robot, as without a start)."""
    plain = replace(options, robust=False, start=None)
    try:
        cal = identify_dataset(model, data, **_keywords(plain))
    except CalibError:
        return None
    return start_of(cal)


# --- all folds --------------------------------------------------------------------------------


def _pooled(values: list[np.ndarray]) -> dict[str, float | None]:
    v = np.concatenate(values) if values else np.zeros(0)
    if v.size == 0:
        return {"mean": None, "std": None, "max": None}
    return {"mean": float(v.mean()), "std": float(v.std()), "max": float(v.max())}


@dataclass(frozen=True)
class CrossValidation:
    """Every fold's result, the model, the folds' definition (k, seed, in file order, leave one
    out) and notes (e.g. the split column ignored)."""

    model: str
    path: str
    k: int
    seed: int | None
    in_order: bool
    leave_one_out: bool
    folds: tuple[FoldResult, ...]
    notes: tuple[str, ...] = field(default=())

    @property
    def fitted(self) -> list[FoldResult]:
        return [f for f in self.folds if f.error is None]

    @property
    def failed(self) -> list[FoldResult]:
        return [f for f in self.folds if f.error is not None]

    @property
    def doubtful(self) -> list[FoldResult]:
        return [f for f in self.folds if f.doubts]

    def pooled(self) -> dict[str, Any]:
        """Every held-out row of the fitted folds (each row is held out once): the
        calibration's and the baseline's errors, their ratio (of the means), and the
        calibration residual (mean of the folds' means, largest max)."""
        ok = self.fitted
        out: dict[str, Any] = {"rows": sum(f.held_out_rows for f in ok)}
        for key in ("held_out", "baseline"):
            errs = [getattr(f, key) for f in ok]
            out[key] = {
                "position_mm": _pooled([e.position_mm for e in errs]),
                "orientation_deg": _pooled([e.orientation_deg for e in errs]),
            }
        cal, nom = out["held_out"]["position_mm"]["mean"], out["baseline"]["position_mm"]["mean"]
        out["ratio"] = None if cal is None or not nom else cal / nom
        residuals = [f.residual.stats["position_mm"] for f in ok if f.residual is not None]
        out["calibration_residual"] = {
            "position_mm": {
                "mean": float(np.mean([r["mean"] for r in residuals])) if residuals else None,
                "max": float(max(r["max"] for r in residuals)) if residuals else None,
            }
        }
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "model": self.model,
            "data": self.path,
            "folds": self.k,
            "leave_one_out": self.leave_one_out,
            "seed": self.seed,
            "in_order": self.in_order,
            "pooled": self.pooled(),
            "fold_results": [f.to_dict() for f in self.folds],
            "doubtful_folds": [f.fold for f in self.doubtful],
            "rejection_effect": rejection_effect(self),
            "failed_folds": [f.fold for f in self.failed],
            "notes": list(self.notes),
        }


def crossvalidate(
    model: Model,
    data: Any,
    options: FitOptions,
    bounds: tuple[float, float],
    *,
    k: int | None = 5,
    seed: int = 0,
    in_order: bool = False,
    progress: Callable[[FoldResult, int], None] | None = None,
    notes: tuple[str, ...] = (),
    register: tuple[str, ...] = (),
    folds: np.ndarray | None = None,
    workers: int | None = None,
    warm: bool = True,
) -> CrossValidation:
    """K-fold cross-validation of `model` on a checked dataset (read, in the joint limits,
    its measurements checked, as `h4 calibrate` has them before fitting): the folds of
    assign_folds(data, k, seed, in_order) (k None: leave one configuration out), refused by
    check_targets, then run_fold for each, `progress(result, K)` after each. folds: each
    row's fold, already made by assign_folds with these k, seed and in_order (a comparison of
    models runs every model on the very same folds, `calib.fit.model_choice`). workers: run
    the folds on a LocalCluster of that many Dask worker processes (`calib.fit.fold_workers`;
    the same results, in the same order); None or 1: one after the other here. warm: every
    fold starts from the fit of all rows, fitted once (calib.fit.warm_start.full_start: the
    same minimum, fewer iterations, and the parameters it could not identify left out of
    every fold alike); False: each from the nominal robot."""
    if folds is None:
        folds = assign_folds(data, k, seed, in_order)
    check_targets(data, folds)
    n = int(folds.max()) + 1
    start = full_start(model, data, options) if warm else None
    calls = [(model, data, folds == f, f + 1, options, bounds, register, start)
             for f in range(n)]  # fmt: skip
    if workers is not None and workers > 1:
        from calib.fit.fold_workers import run_folds

        results = run_folds(run_fold, calls, workers, progress)
    else:
        results = []
        for args in calls:
            result = run_fold(*args)
            if progress is not None:
                progress(result, n)
            results.append(result)
    return CrossValidation(
        model=model.name, path=data.path, k=n, seed=None if k is None or in_order else seed,
        in_order=in_order, leave_one_out=k is None, folds=tuple(results), notes=notes,
    )  # fmt: skip


# --- the report -------------------------------------------------------------------------------


def _pair(stats: dict[str, Any] | None, digits: int = 3) -> str:
    """'mean / max' of a statistics dict, '-' where there are none."""
    if stats is None or stats.get("mean") is None:
        return "-"
    return f"{stats['mean']:.{digits}f} / {stats['max']:.{digits}f}"


def _names(names: tuple[str, ...], shown: int = 4) -> str:
    more = len(names) - shown
    return ", ".join(names[:shown]) + (f" (+{more})" if more > 0 else "")


def _status(f: FoldResult) -> str:
    if f.error is not None:
        return f"failed: {f.error}"
    return "doubtful: " + "; ".join(f.doubts) if f.doubts else "ok"


def _ratio(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def _convergence_line(cv: CrossValidation) -> str:
    """How the folds' fits converged: all, in how many iterations, or which did not."""
    its = [f.iterations for f in cv.fitted if f.iterations is not None]
    span = f"{min(its)}-{max(its)}" if its and min(its) != max(its) else f"{its[0] if its else 0}"
    bad = [f.fold for f in cv.fitted if f.converged is False]
    if not bad:
        return f"Every fold's fit converged, in {span} iterations."
    return f"Folds {', '.join(map(str, bad))} did NOT converge (iterations {span}; the others did)."


def report_markdown(cv: CrossValidation, title: str) -> str:
    """The folds as a markdown table (positions mm; orientations deg where measured), the
    pooled line, the notes."""
    rot = any(f.held_out is not None and f.held_out.orientation_deg.size for f in cv.folds)
    head = ["fold", "held out", "rows", "calibrated mean / max [mm]",
            "nominal mean / max [mm]", "ratio", "fit residual mean / max [mm]"]  # fmt: skip
    if rot:
        head += ["calibrated [deg]", "nominal [deg]"]
    lines = [f"# {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for f in cv.folds:
        cells = [str(f.fold), _names(f.configurations), str(f.held_out_rows)]
        cells += [_pair(e.stats["position_mm"]) if e else "-"
                  for e in (f.held_out, f.baseline)]  # fmt: skip
        cells += [_ratio(f.ratio), _pair(f.residual.stats["position_mm"]) if f.residual else "-"]
        if rot:
            cells += [_pair(e.stats["orientation_deg"], 4) if e else "-"
                      for e in (f.held_out, f.baseline)]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    p = cv.pooled()
    lines += [
        "",
        f"Pooled over {p['rows']} held-out rows of {len(cv.fitted)} fitted folds: calibrated "
        f"{_pair(p['held_out']['position_mm'])} mm (mean / max), the nominal robot with its "
        f"frames registered {_pair(p['baseline']['position_mm'])} mm, ratio "
        f"{_ratio(p['ratio'])}; calibration residual "
        f"{_pair(p['calibration_residual']['position_mm'])} mm"
        " (mean of the folds' means / largest).",
    ]
    if rot:
        lines[-1] += (
            f" Orientation: calibrated {_pair(p['held_out']['orientation_deg'], 4)} deg, nominal "
            f"{_pair(p['baseline']['orientation_deg'], 4)} deg."
        )
    effect = rejection_effect(cv)
    if effect is not None:
        better = effect["with_mm"] < effect["without_mm"]
        same = abs(effect["with_mm"] - effect["without_mm"]) < 5e-4
        verdict = "no different" if same else ("better" if better else "WORSE")
        lines += [
            "",
            f"Outlier rejection dropped rows in {effect['folds']} of {len(cv.fitted)} folds; on "
            f"their {effect['rows']} held-out rows it predicts {verdict} than keeping every row "
            f"(mean {effect['with_mm']:.3f} mm with the rejection, {effect['without_mm']:.3f} mm "
            "without; --no-robust keeps every row).",
        ]
    elif cv.fitted and any(f.rejected == () for f in cv.fitted):
        lines += ["", "Outlier rejection dropped no row in any fold."]
    chosen = [f for f in cv.fitted if f.correction is not None]
    if chosen:
        on = [f for f in chosen if f.correction != "none"]
        far = sum(len(f.outside) for f in chosen)
        lines += [
            "",
            f"Residual correction: chosen by the inner cross-validation in {len(on)} of "
            f"{len(chosen)} folds"
            + (f" (fold {', '.join(str(f.fold) for f in on[:8])}{', ...' if len(on) > 8 else ''})"
               if on and len(on) < len(chosen) else "")
            + f"; {far} held-out rows were too far from their fold's calibration configurations "
            "for it (reduced or zero there).",
        ]  # fmt: skip
    lines += ["", _convergence_line(cv)] if cv.fitted else []
    lines += [""] + [f"- fold {f.fold}: {_status(f)}" for f in cv.folds if f.error or f.doubts]
    lines += [f"- note: {n}" for n in cv.notes]
    return "\n".join(lines).rstrip() + "\n"
