"""The payload a calibration carries: the one recorded in PARAMS.json (`recorded_payload`) and
`with_payload`, the calibrated model with the gravity gains of another payload (Model 4's gains
refitted over PAYLOAD_FIT_POSES configurations; a palletizer's through its loops, issue 28).
Split from calib.use.compensation (issue 27, phase 2).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from calib.errors import CalibError
from calib.fit.calibration import Calibration
from calib.fit.models import Model
from calib.robot.double_loop import DoubleLoopStructure
from calib.robot.gravity import (
    STANDARD_GRAVITY,
    GravityModel,
    gravity_model,
    parameters_from_bodies,
)
from calib.robot.kinematics import compliance_factor
from calib.robot.sampling import random_configurations
from calib.use.compensation import POOL_SEED


@dataclass(frozen=True)
class Payload:
    """A payload at the probe: mass [kg] and centre of mass (3,) [m] in the probe frame."""

    mass_kg: float
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def to_dict(self) -> dict[str, object]:
        """PARAMS.json's `payload`: {"mass_kg", "com_m"} (the centre in the probe frame)."""
        return {"mass_kg": self.mass_kg, "com_m": list(self.com)}


def recorded_payload(calibration: Calibration, where: str = "PARAMS.json") -> Payload | None:
    """The payload a calibration records its robot carried while measured (PARAMS.json's
    `payload`), or None where it does not say (files older than the key: unknown, not zero)."""
    entry = calibration.extra.get("payload")
    if entry is None:
        return None
    ok = isinstance(entry, dict) and _finite(entry.get("mass_kg")) and entry["mass_kg"] >= 0
    com = entry.get("com_m", [0.0, 0.0, 0.0]) if isinstance(entry, dict) else None
    if not (ok and isinstance(com, list) and len(com) == 3 and all(map(_finite, com))):
        raise CalibError(
            f'{where}: payload must be {{"mass_kg": M >= 0, "com_m": [x, y, z]}}, got {entry!r}'
        )
    return Payload(float(entry["mass_kg"]), (float(com[0]), float(com[1]), float(com[2])))


def _finite(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


PAYLOAD_FIT_POSES = 400  # configurations Model 4's gains are fitted over (`with_payload`)


def payload_joints(model: Model) -> tuple[str, ...]:
    """The joint links whose stiffness a payload change of `model` needs (the gravity model's
    joints), in name order. CalibError for a model without gravity-aware joint deflections."""
    s = model.structure
    if _double_loop(model):  # a palletizer's: the deflected links of its G terms
        if not s.compliance:
            raise CalibError(
                f"model {model.name}: no gravity-aware joint deflections, so no payload to "
                "change (a payload needs parallelogram+compliance (4) or parallelogram+gravity (5))"
            )
        return tuple(sorted({t.link for t in s.compliance}))
    serial = isinstance(s.gravity, GravityModel) and s.gravity.kind == "serial"
    if not serial and (s.closure is None or (s.gravity is None and not s.compliance)):
        raise CalibError(
            f"model {model.name}: no gravity-aware joint deflections, so no payload to change "
            "(a payload needs parallelogram+compliance (4), parallelogram+gravity (5) or "
            "serial+gravity (6))"
        )
    gm = s.gravity if isinstance(s.gravity, GravityModel) else gravity_model(model.robot)
    if serial:  # every joint gravity turns (not a vertical joint 1)
        return tuple(sorted(gm.joints))
    return tuple(sorted({c.joint for c in gm.columns}))


def with_payload(
    calibration: Calibration,
    payload: Payload,
    calibrated_with: Payload,
    stiffness: Mapping[str, float],
) -> tuple[Calibration, float]:
    """The calibration's parameters for a robot carrying `payload` instead of the payload it
    carried during calibration (`calibrated_with`), and the part of the change the model
    cannot express (RMS over the workspace [rad], 0 for Model 5).

    The payload rides on the last body frame of the gravity model (`calib.robot.gravity`: the
    flange), at tool_T @ com; its change of mass and first moment changes the candidate
    columns by g (dm, d mu) / k_j (stiffness: joint link -> [Nm/rad], for the loop's two
    joints; serial+gravity: every joint gravity turns, `payload_joints`). Model 5 and
    serial+gravity (gravity structures) take them through `GravityModel.reduce` exactly;
    Model 4 (the paper's cosine terms) gets the least-squares fit of its gains and of the
    joints' constant offsets to the deflection change over seeded configurations ("where it
    applies": the rest is returned). A `[[loops]]` robot's Models 4 and 5 (a palletizer's)
    take the payload's forces through their own closures (`_double_loop_change`). Other
    models have no gravity deflection: CalibError."""
    cal = calibration
    model = cal.model
    robot = model.robot
    s = model.structure
    for p, what in ((payload, "payload"), (calibrated_with, "calibration payload")):
        if not (math.isfinite(p.mass_kg) and p.mass_kg >= 0 and all(map(math.isfinite, p.com))):
            raise CalibError(f"{what}: mass {p.mass_kg!r} kg at {p.com!r} m is not a payload")
    joints = payload_joints(model)
    missing = [j for j in joints if not (stiffness.get(j, 0.0) > 0)]
    if missing:
        raise CalibError(
            f"a payload change needs the stiffness of joint link {missing[0]!r} [Nm/rad] "
            f"(links {', '.join(joints)})"
        )
    if _double_loop(model):
        delta, left = _double_loop_change(cal, payload, calibrated_with, stiffness)
        return _shifted(cal, delta, left)
    gm = s.gravity if isinstance(s.gravity, GravityModel) else gravity_model(robot)
    frame = gm.frames[-1]
    R, t = cal.tool_T[:3, :3], cal.tool_T[:3, 3]
    bodies = {
        frame: [
            (payload.mass_kg, R @ np.asarray(payload.com) + t),
            (-calibrated_with.mass_kg, R @ np.asarray(calibrated_with.com) + t),
        ]
    }
    # a joint gravity does not turn (a plain arm's vertical joint 1) has no terms to change
    k = {c.joint: stiffness.get(c.joint, 0.0) or 1.0 for c in gm.columns}
    values = parameters_from_bodies(gm, bodies, k)
    if s.gravity is not None:
        delta, left = gm.reduce(values), 0.0
    else:
        delta, left = _compliance_fit(model, gm, values)
    return _shifted(cal, delta, left)


def _shifted(
    cal: Calibration, delta: Mapping[str, float], left: float
) -> tuple[Calibration, float]:
    """The calibration with `delta` added to its parameters, and `left` grown by any change
    the model has no parameter for."""
    index = {n: i for i, n in enumerate(cal.model.parameters)}
    x = cal.x.copy()
    for name, v in delta.items():
        if name in index:
            x[index[name]] += v
        elif abs(v) > 1e-12:  # a constant deflection the model cannot take: say how much
            left = max(left, abs(v))
    return replace(cal, x=x), left


def _double_loop(model: Model) -> bool:
    """A loop model of a robot with `[[loops]]` (a palletizer's double loop)."""
    return model.robot.has_double_loop and model.structure.kind != "serial"


def _double_loop_change(
    cal: Calibration, payload: Payload, calibrated_with: Payload, stiffness: Mapping[str, float]
) -> tuple[dict[str, float], float]:
    """A `[[loops]]` model's gain and theta offset changes for the payload change, and the RMS
    [rad] of what they leave. Each deflected link's angle deflects by the payload change's
    generalized gravity force on it over its stiffness: the masses times g times the
    derivative of their centres' height along that angle, the loops' closures included (the
    model's own Jacobian column theta_<link> at the centre, in the robot's base frame, which
    stands level: gravity along its -z). Fitted by the link's terms and a constant over
    PAYLOAD_FIT_POSES seeded configurations (on a palletizer the payload translates with the
    levelled wrist, so its forces are exactly a cosine of each angle: nothing is left)."""
    model = cal.model
    s = model.structure
    assert isinstance(s, DoubleLoopStructure)
    q = random_configurations(model.robot, PAYLOAD_FIT_POSES, np.random.default_rng(POOL_SEED))
    errors = {n: v for n, v in cal.parameters.items() if not n.endswith("_0")}  # base level
    links = payload_joints(model)
    force = np.zeros((len(q), len(links)))
    for p, sign in ((payload, 1.0), (calibrated_with, -1.0)):
        centre = cal.tool_T.copy()
        centre[:3, 3] = cal.tool_T[:3, :3] @ np.asarray(p.com) + cal.tool_T[:3, 3]
        J = s.evaluate_own(q, errors, tool_T=centre, jacobian=tuple(f"theta_{j}" for j in links))
        assert J.jacobian is not None
        force -= sign * p.mass_kg * STANDARD_GRAVITY * J.jacobian[:, 5, :]  # rows: rot; pos
    out: dict[str, float] = {}
    left = 0.0
    for i, link in enumerate(links):
        coef, rms = _fit_terms(model, q, link, force[:, i] / stiffness[link])
        out.update(coef)
        left = max(left, rms)
    return out, left


def _fit_terms(
    model: Model, q: np.ndarray, link: str, change: np.ndarray
) -> tuple[dict[str, float], float]:
    """The theta offset and the gains of `link`'s deflection terms that best match a
    deflection change (N,) at q, and the RMS [rad] of what they leave."""
    terms = [t for t in model.structure.compliance if t.link == link]
    A = np.column_stack([np.ones(len(q))] + [compliance_factor(t, q) for t in terms])
    coef, *_ = np.linalg.lstsq(A, change, rcond=None)
    out = {f"theta_{link}": float(coef[0])}
    out.update({t.gain: float(c) for t, c in zip(terms, coef[1:], strict=True)})
    return out, float(np.sqrt(np.mean((change - A @ coef) ** 2)))


def _compliance_fit(
    model: Model, gm: GravityModel, values: Mapping[str, float]
) -> tuple[dict[str, float], float]:
    """Model 4's gain and theta offset changes that best match the gravity model's deflection
    change `values` (candidate columns) over PAYLOAD_FIT_POSES seeded configurations, and the
    RMS [rad] of what they leave."""
    q = random_configurations(model.robot, PAYLOAD_FIT_POSES, np.random.default_rng(POOL_SEED))
    Y = gm.basis(q)
    p = np.array([values.get(c.name, 0.0) for c in gm.columns])
    out: dict[str, float] = {}
    left = 0.0
    for link in dict.fromkeys(gm.links):
        cols = [k for k, c in enumerate(gm.columns) if c.joint == link]
        coef, rms = _fit_terms(model, q, link, Y[:, cols] @ p[cols])
        out.update(coef)
        left = max(left, rms)
    return out, left
