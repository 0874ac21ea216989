"""Warm starts: a fit that starts from another fit's solution instead of the nominal robot.

Cross-validation (calib.fit.crossvalidation) fits the same model on K overlapping subsets of
one campaign, and each fold refits again for its guard (calib.fit.guard.plain_fits: the model
without each option) and without its outlier rejection. Each of those fits is the problem a
fit from the nominal robot solves (the same rows, frames registered on them, parameters,
prior), started elsewhere: the folds from the fit of every row (`full_start`, fitted once),
a fold's refits from the fold's own fit (`start_of`; the fit of every row is
calib.fit.crossvalidation.full_start). Only the path to the minimum changes.

A `Start` holds values by parameter name (the model's and, for a file of targets, the free
target offsets `<target>_x` and each further 6-DoF probe's rotation), and the parameters left
at nominal from the start (`dropped`: the full fit's unidentifiable ones, decided once so that
every fold fits the same parameters; a refit without an option decides its own, as it would
from the nominal robot). The frames are not part of it: each fit registers its own on its
rows as it does from the nominal robot (with a prior on the parameters, other frames would
be another problem: measured on the UR10e campaign, a fold's minimum moved by 1 %), so the
base and tool parameters start from the other fit's corrections of nearly the same frames.

`FitOptions.start` carries it to calib.fit.identify.fit and calib.fit.targets.fit_rows
(`applied`, `warm_problem`); the outlier rejection's refits already start from the last fit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Start:
    """Where a fit starts (module docstring): `values` by parameter name, the parameters
    `dropped` from the start (with their reasons), and each target's rotation in the probe
    frame (`rotations`, by target name: the 6-DoF probes beyond the first)."""

    values: dict[str, float]
    dropped: tuple[tuple[str, str], ...] = ()
    rotations: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def without_dropped(self) -> Start:
        """The same start, every parameter free (the fit decides what it can identify)."""
        return replace(self, dropped=())


def start_of(cal: Any) -> Start:
    """The Start at calibration `cal`: its parameters, the parameters it dropped, its target
    offsets (by component, `<target>_x`) and rotations."""
    values = dict(zip(cal.model.parameters, (float(v) for v in cal.x)))
    rotations = {}
    for t in cal.targets:
        values.update({f"{t.name}_{a}": float(v) for a, v in zip("xyz", t.offset)})
        if t.rotation is not None:
            rotations[t.name] = np.array(t.rotation)
    return Start(values, tuple(cal.dropped), rotations)


def applied(model: Any, options: Any) -> tuple[Any, Any, tuple[tuple[str, str], ...]]:
    """For calib.fit.identify.fit: the model restricted to the start's parameters (those it
    dropped left out), the options starting there (x0; `start` cleared), and the dropped
    parameters (to name in the result)."""
    from calib.fit.models import Model

    s: Start = options.start
    dropped = tuple((n, r) for n, r in s.dropped if n in model.parameters)
    gone = {n for n, _ in dropped}
    if gone:
        kept = tuple(n for n in model.parameters if n not in gone)
        model = Model(model.name, model.structure, kept)
    x0 = np.array([s.values.get(n, 0.0) for n in model.parameters])
    return model, replace(options, start=None, x0=x0), dropped


def warm_problem(
    problem: Any, start: Start, restricted: Callable[[Any, tuple[str, ...]], Any]
) -> tuple[Any, np.ndarray, dict[str, str]]:
    """For calib.fit.targets: its `problem` (registered on its rows, as from the nominal
    robot) restricted (`restricted(problem, kept names)`) to the parameters the start did not
    drop, the start vector (a rotation parameter d_t from the start's rotation R_t =
    exp(d_t) R0_t) and the dropped parameters."""
    from calib.robot.transforms import rotvec_from_matrix

    dropped = {n: r for n, r in start.dropped if n in problem.names}
    if dropped:
        problem = restricted(problem, tuple(n for n in problem.names if n not in dropped))
    values = dict(start.values)
    names = problem.rows.names
    for t in np.flatnonzero(problem.turn.any(axis=1)):
        R = start.rotations.get(names[t])
        if R is not None:
            d = rotvec_from_matrix(R @ problem.R0[t].T)
            values.update({f"{names[t]}_r{a}": float(v) for a, v in zip("xyz", d)})
    x0 = problem.start()
    x = np.array([values.get(n, float(v)) for n, v in zip(problem.names, x0)])
    return problem, x, dropped
