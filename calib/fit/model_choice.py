"""Which model to use: the same cross-validation folds for every candidate model, compared.

`h4 crossvalidate --model serial,serial+compliance,serial+gravity` deals the configurations
into folds once (`calib.fit.crossvalidation.assign_folds`) and cross-validates every model on
those very folds, so the models' held-out errors differ by the models only, not by which
configurations happened to be held out together. The comparison table has, per model, its
parameter count, the pooled held-out position error (mean, max, over every held-out row), the
standard error of that mean, and the calibration residual (mean of the folds' means,
largest max).

The choice (`choose`) is the one-standard-error rule (Breiman et al. 1984; Hastie,
Tibshirani & Friedman, The Elements of Statistical Learning, Sec. 7.10): among the models
whose every fold fitted, take the smallest held-out mean error; then the model with the fewest
parameters whose held-out mean is within one standard error of that smallest one. Why not
simply the smallest: a held-out mean is itself an estimate, scattered from fold to fold; a
difference smaller than that scatter is not evidence that the richer model predicts better,
and the model with fewer parameters extrapolates more safely beyond the campaign's
configurations (an unneeded term can only add variance there). The report says which of the
two the choice is: "smallest held-out error" (nothing simpler is within one standard error)
or "simplest within one standard error of the smallest" (naming the model with the smallest).

The standard error of a model's held-out mean is the standard deviation (ddof 1) of its
folds' held-out means over the square root of the number of folds (each fold equally
weighted: the folds differ in size by at most one configuration); for the rule it is the
best model's. A model with a failed fold is not chosen (its pooled error leaves rows out).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from calib.errors import CalibError
from calib.fit.crossvalidation import CrossValidation, FoldResult, assign_folds, crossvalidate
from calib.fit.identify import FitOptions
from calib.fit.models import Model

RULE = "one standard error"


@dataclass(frozen=True)
class ModelScore:
    """One model's line of the comparison: name, parameter count, the pooled held-out
    position error [mm] (mean, max), the standard error of the mean [mm] (None with fewer
    than two fitted folds), the calibration residual [mm] (mean of the folds' means, largest
    max), and its doubtful and failed folds (1-based)."""

    model: str
    parameters: int
    held_out_mean_mm: float | None
    held_out_max_mm: float | None
    standard_error_mm: float | None
    residual_mean_mm: float | None
    residual_max_mm: float | None
    doubtful_folds: tuple[int, ...]
    failed_folds: tuple[int, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "model": self.model,
            "parameters": self.parameters,
            "held_out": {"position_mm": {"mean": self.held_out_mean_mm,
                                         "max": self.held_out_max_mm}},
            "standard_error_mm": self.standard_error_mm,
            "calibration_residual": {"position_mm": {"mean": self.residual_mean_mm,
                                                     "max": self.residual_max_mm}},
            "doubtful_folds": list(self.doubtful_folds),
            "failed_folds": list(self.failed_folds),
        }  # fmt: skip


@dataclass(frozen=True)
class Choice:
    """The model to use, the model with the smallest held-out mean (`best`), the rule and
    which branch of it decided ("smallest held-out error" or "simplest within one standard
    error of the smallest"), and the threshold [mm]: best mean + its standard error."""

    model: str
    best: str
    rule: str
    reason: str
    threshold_mm: float

    def to_dict(self) -> dict[str, Any]:
        return {"model": self.model, "best": self.best, "rule": self.rule,
                "reason": self.reason, "threshold_mm": self.threshold_mm}  # fmt: skip

    def sentence(self) -> str:
        if self.model == self.best:
            return (
                f"Use {self.model}: the smallest held-out error, and no model with fewer "
                f"parameters is within one standard error of it (below {self.threshold_mm:.4f}"
                " mm)."
            )
        return (
            f"Use {self.model}: the simplest model within one standard error of the smallest "
            f"held-out error ({self.best}; below {self.threshold_mm:.4f} mm): the difference is "
            "within the folds' scatter, and fewer parameters extrapolate more safely."
        )


def fold_means(cv: CrossValidation) -> np.ndarray:
    """The held-out mean position error [mm] of every fitted fold."""
    return np.array([f.held_out.mean_mm for f in cv.fitted if f.held_out is not None])


def score(cv: CrossValidation, parameters: int) -> ModelScore:
    """The comparison line of one model's cross-validation."""
    p = cv.pooled()
    means = fold_means(cv)
    se = float(means.std(ddof=1) / math.sqrt(len(means))) if len(means) >= 2 else None
    held, res = p["held_out"]["position_mm"], p["calibration_residual"]["position_mm"]
    return ModelScore(
        cv.model, parameters, held["mean"], held["max"], se, res["mean"], res["max"],
        tuple(f.fold for f in cv.doubtful), tuple(f.fold for f in cv.failed),
    )  # fmt: skip


def choose(scores: Sequence[ModelScore]) -> Choice | None:
    """The one-standard-error rule over the models whose every fold fitted (module docstring);
    None when no model qualifies. Ties in parameter count go to the model listed first."""
    ok = [s for s in scores if not s.failed_folds and s.held_out_mean_mm is not None]
    if not ok:
        return None
    best = min(ok, key=lambda s: s.held_out_mean_mm)  # type: ignore[arg-type, return-value]
    assert best.held_out_mean_mm is not None
    threshold = best.held_out_mean_mm + (best.standard_error_mm or 0.0)
    within = [s for s in ok if s.held_out_mean_mm <= threshold]  # type: ignore[operator]
    chosen = min(within, key=lambda s: s.parameters)
    reason = (
        "smallest held-out error"
        if chosen.model == best.model
        else "simplest within one standard error of the smallest"
    )
    return Choice(chosen.model, best.model, RULE, reason, threshold)


@dataclass(frozen=True)
class Comparison:
    """Every model's cross-validation on the same folds (`folds`: each row's fold, 0-based),
    their comparison lines and the choice."""

    path: str
    k: int
    seed: int | None
    in_order: bool
    leave_one_out: bool
    folds: np.ndarray
    results: tuple[CrossValidation, ...]
    scores: tuple[ModelScore, ...]
    notes: tuple[str, ...] = field(default=())

    @property
    def choice(self) -> Choice | None:
        return choose(self.scores)

    def to_dict(self) -> dict[str, Any]:
        choice = self.choice
        return {
            "models": [s.model for s in self.scores],
            "data": self.path,
            "folds": self.k,
            "leave_one_out": self.leave_one_out,
            "seed": self.seed,
            "in_order": self.in_order,
            "comparison": [s.to_dict() for s in self.scores],
            "choice": None if choice is None else choice.to_dict(),
            "crossvalidations": [cv.to_dict() for cv in self.results],
            "notes": list(self.notes),
        }


def compare(
    models: Sequence[Model],
    data: Any,
    options: FitOptions,
    bounds: tuple[float, float],
    *,
    k: int | None = 5,
    seed: int = 0,
    in_order: bool = False,
    progress: Callable[[str, FoldResult, int], None] | None = None,
    notes: tuple[str, ...] = (),
) -> Comparison:
    """Cross-validate every model on the same folds (assign_folds once), then score them.
    progress(model name, fold result, K) after every fold. CalibError for a model named twice."""
    names = [m.name for m in models]
    if len(set(names)) != len(names):
        twice = next(n for n in names if names.count(n) > 1)
        raise CalibError(f"--model: {twice} is listed twice")
    folds = assign_folds(data, k, seed, in_order)
    results = []
    for m in models:

        def each(result: FoldResult, n: int, name: str = m.name) -> None:
            if progress is not None:
                progress(name, result, n)

        cv = crossvalidate(m, data, options, bounds, k=k, seed=seed, in_order=in_order,
                           progress=each, notes=notes, folds=folds)  # fmt: skip
        results.append(cv)
    first = results[0]
    scores = tuple(score(cv, len(m.parameters)) for cv, m in zip(results, models, strict=True))
    return Comparison(
        data.path, first.k, first.seed, in_order, first.leave_one_out, folds,
        tuple(results), scores, notes,
    )  # fmt: skip


def _mm(v: float | None, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def comparison_markdown(c: Comparison, title: str) -> str:
    """The comparison table (positions mm), the choice and its rule, doubtful and failed
    folds, the notes."""
    head = ["model", "parameters", "held-out mean / max [mm]", "standard error [mm]",
            "calibration residual mean / max [mm]", "doubtful / failed folds"]  # fmt: skip
    choice = c.choice
    lines = [f"# {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in c.scores:
        mark = " (chosen)" if choice is not None and s.model == choice.model else ""
        lines.append(
            f"| {s.model}{mark} | {s.parameters} | {_mm(s.held_out_mean_mm)} / "
            f"{_mm(s.held_out_max_mm)} | {_mm(s.standard_error_mm, 4)} | "
            f"{_mm(s.residual_mean_mm)} / {_mm(s.residual_max_mm)} | "
            f"{len(s.doubtful_folds)} / {len(s.failed_folds)} |"
        )
    lines.append("")
    if choice is None:
        lines.append("No model to choose: every model has a failed fold.")
    else:
        lines.append(choice.sentence() + f" Rule: {choice.rule} (calib.fit.model_choice).")
    lines.append(
        f"Every model on the same {c.k} folds; held-out errors pooled over every held-out row; "
        "standard error: the folds' held-out means' standard deviation / sqrt(folds)."
    )
    for cv in c.results:
        lines += [f"- {cv.model}: fold {f.fold} failed: {f.error}" for f in cv.failed]
        if cv.doubtful:
            lines.append(
                f"- {cv.model}: {len(cv.doubtful)} doubtful folds "
                f"({', '.join(str(f.fold) for f in cv.doubtful[:8])}"
                f"{', ...' if len(cv.doubtful) > 8 else ''})"
            )
    lines += [f"- note: {n}" for n in c.notes]
    return "\n".join(lines).rstrip() + "\n"
