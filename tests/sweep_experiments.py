"""A probe experiment for the sweep tests: known numbers per seed, a seed that fails on
demand, and a pause to interrupt a sweep in. Importing this module registers it."""

from __future__ import annotations

import time

import rerun as rr
import rerun.blueprint as rrb

from testbed.experiments.runner import RunContext, register

NAME = "sweep-probe"


def probe_scores(seed: int, scale: float = 1.0) -> dict[str, float]:
    """Models a < b always; c is above both on even seeds and below both on odd ones."""
    return {
        "a": scale * seed,
        "b": scale * (seed + 0.5),
        "c": scale * (100.0 if seed % 2 == 0 else -1.0),
    }


OPTIONS = ("scale", "fail_seed", "sleep_s", "label", "record")


@register(NAME, "test probe for h4 sweep", options=OPTIONS)
def probe(ctx: RunContext) -> None:
    time.sleep(float(ctx.options.get("sleep_s", 0.0)))
    if ctx.options.get("record"):  # a recording as an experiment's: entities and a blueprint
        _record(ctx)
    if ctx.seed == ctx.options.get("fail_seed"):
        raise RuntimeError(f"probe failure at seed {ctx.seed}")
    scores = probe_scores(ctx.seed, float(ctx.options.get("scale", 1.0)))
    ctx.results = {"models": list(scores), "score": scores, "started": time.time()}
    if "label" in ctx.options:  # any value, echoed: which grid point this run was
        ctx.results["label"] = ctx.options["label"]
    ctx.summary = [f"probe seed {ctx.seed}"]


RECORDED = ("score/a", "score/b", "score/c", "summary")  # the entities of option `record`


def _record(ctx: RunContext) -> None:
    for k, (model, value) in enumerate(probe_scores(ctx.seed).items()):
        ctx.rec.set_time("model", sequence=k)
        ctx.rec.log(f"score/{model}", rr.Scalars(value))
    ctx.rec.log("summary", rr.TextDocument(f"probe seed {ctx.seed}"), static=True)
    ctx.rec.send_blueprint(rrb.Blueprint(rrb.TimeSeriesView(origin="score")))
