"""Scripted experiments, registered by name in one place: `h4 run NAME`.

Each experiment is a small function `(ctx: RunContext) -> None` that wires library calls together
and fills `ctx.results`, `ctx.summary` and the rerun recording `ctx.rec`; `run_experiment` makes
the run folder and writes config.json, results.json, summary.md and recording.rrd.
"""

from __future__ import annotations

from testbed.experiments.runner import EXPERIMENTS, Experiment, RunContext, register, run_experiment

# Importing the modules registers their experiments.
from testbed.experiments import paper_sim, pose_selection, table4  # noqa: F401  (isort: skip)
from testbed.experiments import compensation, iso9283  # noqa: F401  (isort: skip)
from testbed.experiments import unmodelled  # noqa: F401  (isort: skip)
from testbed.experiments import targets  # noqa: F401  (isort: skip)
from testbed.experiments import sessions  # noqa: F401  (isort: skip)

__all__ = ["EXPERIMENTS", "Experiment", "RunContext", "register", "run_experiment"]
