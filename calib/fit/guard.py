"""A guard for every model option: corrections larger than the calibration rows supported.

A model option (`+compliance`, `+gravity`, `+transmission`, `+joints`, `+residual`) adds a
correction to the geometric model. Fitted on a campaign, each is pinned down only where the
campaign measured: at a configuration unlike the calibration rows a transmission harmonic or a
gravity term can move the prediction by far more than it moved any calibration row (an outside
check saw `+transmission` predict 14.7 mm off on one held-out configuration, where the plain
model's worst was 1.67 mm). The data never supported such a correction, and nothing else
singles it out.

For each option of a calibration, its correction at joints q is how far it moves the predicted
probe position: the calibration's prediction minus that of the same rows fitted without the
option (`plain_fits`; at the calibration rows both fit the data, so they differ by what the
option adds there), and for `+residual` the learned correction's shift. A query is flagged when
the correction exceeds GUARD_FACTOR times the largest it makes at any calibration row, plus
GUARD_FLOOR_SIGMA times the position sigma (so that options at the noise are left alone).

`h4 crossvalidate` checks every fold's held-out rows (naming them); `h4 calibrate` checks
GUARD_SAMPLES configurations drawn within the joint ranges the calibration rows cover (naming
the worst by their joints). Both flag a correction only where it is also poorly determined by
the option's own parameters (their covariance leaves it a std over a third of its size): a
physical option fitted well may rightly move a configuration unlike the rows more than any.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from calib.fit.models import split_options
from calib.fit.plausibility import Doubt

GUARD_FACTOR = 2.0
GUARD_FLOOR_SIGMA = 5.0
GUARD_SAMPLES = 400
GUARD_SEED = 0


def options_of(name: str) -> list[str]:
    """The options of model `name` that change its parameters: the base model's own
    (compliance, gravity) and the suffixes (joints, transmission); not residual."""
    base, opts = split_options(name)
    own = base.partition("+")[2]
    return ([own] if own else []) + [o for o in opts if o != "residual"]


def without(name: str, option: str) -> str:
    """Model `name` without `option` (and without +residual): `parallelogram+gravity+joints`
    without gravity is `parallelogram` (joints needs gravity)."""
    base, opts = split_options(name)
    kept = [o for o in opts if o not in (option, "residual")]
    if option == base.partition("+")[2]:
        base = base.partition("+")[0]
        kept = [o for o in kept if o != "joints"]
    return "+".join([base, *kept])


def corrections(cal: Any, plain: dict[str, Any], q: np.ndarray) -> dict[str, np.ndarray]:
    """Each option's correction (N,) [m] at joints q: how far the calibration's probe
    position is from that of `plain[option]` (the same rows fitted without the option), and
    for +residual the learned correction's shift."""
    out: dict[str, np.ndarray] = {}
    if plain:
        full = cal.predict_parametric(q)[:, :3, 3]
        for name, other in plain.items():
            out[name] = np.linalg.norm(full - other.predict_parametric(q)[:, :3, 3], axis=1)
    c = cal.correction
    if c is not None and c.active:
        out["residual"] = np.linalg.norm(c.predict(q).f[:, 3:], axis=1)
    return out


@dataclass(frozen=True)
class Excess:
    """An option whose correction exceeds what the calibration rows supported: the option,
    the queries (indices) flagged with their corrections [m], the limit [m] and the largest
    correction at a calibration row [m]."""

    option: str
    index: tuple[int, ...]
    value: tuple[float, ...]
    limit: float
    supported: float


def excesses(cal: Any, plain: dict[str, Any], q_train: np.ndarray, q: np.ndarray) -> list[Excess]:
    """The options whose correction at any of `q` exceeds GUARD_FACTOR x its largest at
    `q_train` + GUARD_FLOOR_SIGMA x the calibration's sigma_pos."""
    sigma = cal.sigma_pos
    train = corrections(cal, plain, q_train)
    test = corrections(cal, plain, q)
    out = []
    for name, c in test.items():
        supported = float(train[name].max()) if train[name].size else 0.0
        limit = GUARD_FACTOR * supported + GUARD_FLOOR_SIGMA * sigma
        bad = np.flatnonzero(c > limit)
        if bad.size:
            order = bad[np.argsort(-c[bad])]
            out.append(Excess(name, tuple(order.tolist()), tuple(c[order].tolist()), limit,
                              supported))  # fmt: skip
    return out


def _doubt(e: Excess, names: Sequence[str], where: str) -> Doubt:
    shown = ", ".join(f"{names[i]} {v * 1e3:.3g} mm" for i, v in zip(e.index[:4], e.value[:4]))
    more = f" and {len(e.index) - 4} more" if len(e.index) > 4 else ""
    return Doubt(
        "option extrapolates",
        f"+{e.option} moves {where} by more than the calibration rows supported: {shown}{more} "
        f"(at most {e.supported * 1e3:.3g} mm at any calibration row; limit "
        f"{GUARD_FACTOR:g}x that + {GUARD_FLOOR_SIGMA:g} sigma = {e.limit * 1e3:.3g} mm): an "
        "extrapolation of the option, not a measured correction",
    )


def held_out_doubts(cal: Any, plain: dict[str, Any], train: Any, test: Any) -> list[Doubt]:
    """crossvalidate's guard: the held-out rows (named by their labels) where an option's
    correction exceeds what the fold's training rows supported."""
    names = [test.row_label(i) for i in range(len(test))]
    return [_doubt(e, names, "held-out rows") for e in _loose(cal, plain, train.q, test.q)]


def range_doubts(cal: Any, plain: dict[str, Any], q_train: np.ndarray) -> list[Doubt]:
    """calibrate's guard: GUARD_SAMPLES configurations drawn (seeded) within the joint ranges
    the calibration rows cover; the flagged ones named by their joints [deg]."""
    rng = np.random.default_rng(GUARD_SEED)
    lo, hi = q_train.min(axis=0), q_train.max(axis=0)
    q = _evaluable(cal, plain, lo + (hi - lo) * rng.random((GUARD_SAMPLES, q_train.shape[1])))
    names = ["joints (" + ", ".join(f"{math.degrees(v):.1f}" for v in row) + ") deg" for row in q]
    where = f"configurations within the calibration's joint ranges ({GUARD_SAMPLES} drawn)"
    return [_doubt(e, names, where) for e in _loose(cal, plain, q_train, q)]


def _loose(cal: Any, plain: dict[str, Any], q_train: np.ndarray, q: np.ndarray) -> list[Excess]:
    """`excesses`, each kept to the queries where the option's own parameters leave its
    correction undetermined (std over a third of it): beyond the rows a physical option
    fitted well (gravity, compliance) may rightly move a prediction more than at any row."""
    out = []
    for e in excesses(cal, plain, q_train, q):
        loose = [i for i, v in zip(e.index, e.value)
                 if _option_std(cal, plain.get(e.option), q[i : i + 1]) > v / 3]  # fmt: skip
        if loose:
            value = tuple(e.value[e.index.index(i)] for i in loose)
            out.append(Excess(e.option, tuple(loose), value, e.limit, e.supported))
    return out


def _option_std(cal: Any, other: Any, q: np.ndarray) -> float:
    """The std [m] of the probe position that the option's own parameters (those of `cal`
    that `other`, the fit without the option, lacks) leave at q, from cal's covariance;
    infinite for +residual (not a parameter) and when unknown."""
    if other is None:
        return math.inf
    names = cal.model.parameters
    idx = [i for i, n in enumerate(names) if n not in set(other.model.parameters)]
    if not idx:
        return math.inf
    ev = cal.model.evaluate(q, cal.x, base_T=cal.base_T, tool_T=cal.tool_T, jacobian=True)
    J = ev.jacobian[0][3:][:, idx]  # (3, k)
    C = cal.cov[np.ix_(idx, idx)]
    return float(math.sqrt(max(np.trace(J @ C @ J.T), 0.0)))


def _evaluable(cal: Any, plain: dict[str, Any], q: np.ndarray) -> np.ndarray:
    """The configurations of q every calibration can evaluate (a drawn one may fold a
    parallelogram flat: left out)."""
    from calib.errors import SingularConfigurationError

    good = np.ones(len(q), dtype=bool)
    for c in (cal, *plain.values()):
        while good.any():
            idx = np.flatnonzero(good)
            try:
                c.predict_parametric(q[idx])
                break
            except SingularConfigurationError as exc:
                if exc.pose is None:
                    return q[:0]
                good[idx[int(exc.pose)]] = False
    return q[good]


def plain_fits(
    model: Any, data: Any, options: Any, bounds: tuple[float, float], start: Any = None
) -> dict[str, Any]:
    """The calibrations of `data` without each of the model's options (calib.fit.fit_dataset, as
    the model was fitted); an option whose plain fit fails is left out of the guard. start:
    where each starts (calib.fit.warm_start.Start, e.g. the model's own fit of `data`: the
    parameters they share; each decides which it can identify); None: the nominal robot."""
    from dataclasses import replace

    from calib.errors import CalibError
    from calib.fit.fit_dataset import calibrate_dataset
    from calib.fit.models import make_model

    s = model.structure
    out = {}
    if start is not None:
        options = replace(options, start=start.without_dropped())
    for option in options_of(model.name):
        try:
            other = make_model(without(model.name, option), model.robot, base=s.base,
                               tool=s.tool, closure=s.closure_kind)  # fmt: skip
            out[option], _ = calibrate_dataset(other, data, options, bounds)
        except CalibError:
            continue
    return out
