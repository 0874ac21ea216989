"""The paper's preferred parameter names, in order, for deriving a minimal set (Section 3.2):
shared by the open and single-loop models (calib.fit.models) and the palletizer's loops
(calib.fit.double_loop_models)."""

from __future__ import annotations

import math
from collections.abc import Collection, Iterable, Mapping
from typing import Any

from calib.robot.description import KINDS

PARALLEL_TOL = 0.01  # |sin(alpha)| below which a link's axes count as parallel (a calibrated
# description keeps its nominal's naming)


def preference_order(
    links: Iterable[Any],
    keys: Mapping[str, Mapping[str, str]],
    *,
    first: list[str],
    tool: str | None,
    levers: Collection[str],
    candidates: Iterable[str],
    index: Collection[str],
) -> list[str]:
    """`first`, then per link (each with .name, .link, .source) theta, d, a, alpha (beta for d
    where its axes are parallel), no theta for a passive link, only the length of a loop's
    lever (rigid with what follows it, whose link carries its tilts), the tool's theta and d;
    then the links' other names and the other candidates, those of `index` only."""
    first = list(first)
    rest: list[str] = []
    for cl in links:
        k = keys[cl.name]
        if cl.name == tool:
            first += [k["theta"], k["d"]]
            rest += [k["a"], k["alpha"], k["beta"]]
            continue
        parallel = abs(math.sin(cl.link.alpha)) < PARALLEL_TOL
        kinds = ["theta", "a", "alpha", "beta"] if parallel else ["theta", "d", "a", "alpha"]
        if cl.source == "passive":
            kinds.remove("theta")  # the closure gives the angle: no offset of its own
        if cl.name in levers:
            kinds = ["a"]  # rigid with the forearm: its tilts are the forearm link's
        first += [k[x] for x in kinds]
        rest += [k[x] for x in KINDS if x not in kinds]
    rest += [n for n in candidates if n not in first and n not in rest]
    return first + [n for n in rest if n in index]
