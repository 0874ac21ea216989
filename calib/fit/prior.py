"""The prior of a MAP fit: how far a manufactured robot's links plausibly deviate from nominal.

A narrow campaign (a small grid of joint values in front of the tracker) leaves combinations
of parameters undetermined: the least-squares optimum lies at the end of a long valley where
d_1 and the tool's d trade hundreds of millimetres, predicting the campaign's own region well
and the rest of the workspace badly. The prior x_k ~ N(0, sigma_k^2) on the deviations of the
chain's links (d, a lengths; theta, alpha, beta angles) lets the fit move such a direction
only as far as the data pay for it.

Sizes (`[plausibility]` of the description, `prior_length_m` and `prior_angle_deg`; these
defaults where absent): 2 mm and 0.2 deg, several times the deviations calibrations of
industrial arms identify (the paper's Table V on the real H4: about 1 mm and 0.02 deg on the
parallelogram, a few tenths of a mm elsewhere; the testbed's `realistic` preset draws 0.3 mm,
0.02 deg, joint offsets 0.03 deg from it), so that where the data determine a parameter the
prior does not move it measurably. The base and tool frames (registered on the data, any
size), compliance gains, gravity moments and other model terms have no prior.

`held` reports, per parameter the prior constrains markedly, its std from the data alone and
with the prior, and how far the prior held it: the one Gauss-Newton step from the MAP
estimate to the data's own optimum, A_data^-1 (precision x).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from calib.fit.gauss_newton import Prior, data_covariance

DEFAULT_LENGTH_M = 2e-3
DEFAULT_ANGLE_DEG = 0.2
LENGTH_KINDS = ("d", "a", "b")
ANGLE_KINDS = ("theta", "alpha", "beta")
# a parameter is "held" when the prior shrinks its std to less than this fraction of the
# data's own
HELD_STD_RATIO = 0.5


def prior_sizes(robot: Any) -> tuple[float, float]:
    """(length [m], angle [rad]) sigmas of the prior: the description's (its defaults are
    DEFAULT_LENGTH_M, DEFAULT_ANGLE_DEG)."""
    length, angle = robot.prior_sizes
    return float(length), float(angle)


def link_prior_sigma(robot: Any, name: str) -> float:
    """The prior's sigma of parameter `name` (inf: none): a length or angle of a chain link
    (not the base 0, not the tool frame)."""
    kind, _, link = name.rpartition("_")
    if link not in set(robot.all_link_names(tool=False)):
        return math.inf
    length, angle = prior_sizes(robot)
    if kind in LENGTH_KINDS:
        return length
    if kind in ANGLE_KINDS:
        return angle
    return math.inf


def make_prior(robot: Any, names: tuple[str, ...] | list[str]) -> Prior:
    """The prior on parameters `names` (those without one, e.g. target offsets, get 0)."""
    sigma = np.array([link_prior_sigma(robot, n) for n in names])
    return Prior(np.where(np.isfinite(sigma), 1.0 / sigma**2, 0.0))


@dataclass(frozen=True)
class Held:
    """One parameter the prior held: its value (MAP), std from the data alone (inf when they
    do not determine it), std with the prior, the prior's sigma, and the shift to the data's
    own optimum the prior prevented (linearised)."""

    name: str
    value: float
    data_std: float
    std: float
    sigma: float
    shift: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "value": self.value,
            "data_std": self.data_std if math.isfinite(self.data_std) else None,
            "std": self.std,
            "prior_sigma": self.sigma,
            "held_by": self.shift,
        }


def held(
    names: tuple[str, ...],
    x: np.ndarray,
    prior: Prior,
    cov: np.ndarray,
    data_information: np.ndarray,
) -> tuple[Held, ...]:
    """The parameters whose std (from `cov`, with the prior) is below HELD_STD_RATIO of the
    data's own, largest shift first. data_information: Jw^T Jw / vf (P, P), the data's
    information; the shift is its (pseudo-)inverse times the prior's pull, precision x."""
    data_std, inverse = _data_std(data_information)
    shift = inverse @ (prior.precision * x)
    std = np.sqrt(np.clip(np.diag(cov), 0, None))
    out = []
    for k in np.argsort(-np.abs(shift), kind="stable"):
        if prior.precision[k] <= 0 or not std[k] < HELD_STD_RATIO * data_std[k]:
            continue
        out.append(
            Held(names[k], float(x[k]), float(data_std[k]), float(std[k]),
                 float(1.0 / math.sqrt(prior.precision[k])), float(shift[k]))
        )  # fmt: skip
    return tuple(out)


def _data_std(information: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each parameter's std from the data's information matrix alone (inf where it touches a
    direction the data do not determine), and the information's pseudo-inverse."""
    s = np.sqrt(np.clip(np.diag(information), 0, None))
    s[s == 0] = 1.0
    lam, V = np.linalg.eigh(information / np.outer(s, s))
    null = lam <= 1e-12 * max(float(lam[-1]), 1e-300)
    inv_lam = np.where(null, 0.0, 1.0 / np.where(null, 1.0, lam))
    inverse = (V * inv_lam) @ V.T / np.outer(s, s)
    var = np.diag(inverse).copy()
    touches_null = (np.abs(V[:, null]) > 1e-6).any(axis=1) if null.any() else np.zeros(len(s), bool)
    std = np.where(touches_null, math.inf, np.sqrt(np.clip(var, 0, None)))
    return std, inverse


def _unit(name: str, v: float) -> str:
    kind = name.rpartition("_")[0]
    if kind in ANGLE_KINDS:
        return f"{math.degrees(v):.3g} deg"
    return f"{v * 1e3:.3g} mm"


def held_markdown(items: tuple[Held, ...], sizes: tuple[float, float]) -> str:
    """The summary's section on the prior: its sizes and what it held."""
    head = (
        f"\n## Prior\n\nMAP fit: the chain's link deviations ~ N(0, {sizes[0] * 1e3:g} mm) "
        f"for lengths, N(0, {math.degrees(sizes[1]):g} deg) for angles (the description's "
        "`[plausibility]` prior_length_m, prior_angle_deg; `--prior none` turns it off).\n\n"
    )
    if not items:
        return head + "The data determine every parameter: the prior held none.\n"
    rows = "".join(
        f"| {h.name} | {_unit(h.name, h.value)} | "
        f"{_unit(h.name, h.data_std) if math.isfinite(h.data_std) else 'undetermined'} | "
        f"{_unit(h.name, h.std)} | {_unit(h.name, h.shift)} |\n"
        for h in items
    )
    return (
        head + "The parameters it held (std less than half of the data's own), with the shift to "
        "the data's own optimum that it prevented (linearised):\n\n"
        "| parameter | value | std, data alone | std, with prior | held by |\n"
        "|---|---:|---:|---:|---:|\n" + rows
    )


def data_poorly_determined(
    normals: Any, variance_factor: float, names: tuple[str, ...]
) -> list[dict[str, Any]]:
    """calib.fit.coverage.poorly_determined of the data's own covariance (no prior) from their
    scaled normal equations; [] when they do not determine every parameter (singular)."""
    from calib.fit.coverage import poorly_determined

    vf = variance_factor if variance_factor > 0 and math.isfinite(variance_factor) else 1.0
    return poorly_determined(data_covariance(normals, vf), names)


def prior_report(
    robot: Any,
    names: tuple[str, ...],
    x: np.ndarray,
    prior: Prior | None,
    normals: Any,
    cov: np.ndarray,
    variance_factor: float,
) -> dict[str, Any]:
    """PARAMS.json's `prior`: off, or its sizes and the parameters it held (`held`), from
    the data's scaled normal equations `normals` (calib.fit.gauss_newton.Normals) at x."""
    if prior is None or not prior.active:
        return {"enabled": False}
    vf = variance_factor if variance_factor > 0 and math.isfinite(variance_factor) else 1.0
    information = normals.A * np.outer(normals.norms, normals.norms) / vf
    items = held(names, x, prior, cov, information)
    length, angle = prior_sizes(robot)
    return {
        "enabled": True,
        "length_sigma_m": length,
        "angle_sigma_deg": math.degrees(angle),
        "held": {h.name: h.to_dict() for h in items},
    }


def report_markdown(report: dict[str, Any]) -> str:
    """The summary's section from PARAMS.json's `prior` entry ('' when there is none)."""
    if not report:
        return ""
    if not report.get("enabled"):
        return "\n## Prior\n\nNone (`--prior none`): the plain least-squares fit.\n"
    items = tuple(
        Held(n, h["value"], math.inf if h["data_std"] is None else h["data_std"], h["std"],
             h["prior_sigma"], h["held_by"])
        for n, h in report["held"].items()
    )  # fmt: skip
    return held_markdown(items, (report["length_sigma_m"], math.radians(report["angle_sigma_deg"])))
