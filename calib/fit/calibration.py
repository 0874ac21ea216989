"""The result of a fit, `Calibration` (its parameters, covariance, the fit's record, the target
offsets), and its PARAMS.json form: `calibration_from_dict`, `load_calibration`. Split from
calib.fit.identify (issue 27, phase 2), which produces it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from calib.errors import CalibError
from calib.fit import params_check as pc
from calib.fit.coverage import checked_coverage
from calib.fit.gauss_newton import (
    Iteration,
)
from calib.fit.identifiability import SIGMA_POS, SIGMA_ROT
from calib.fit.models import Model, make_model
from calib.fit.robust import (
    RobustReport,
)
from calib.robot.description import robot_from_dict, robot_to_dict


@dataclass(frozen=True)
class TargetOffset:
    """A measured target on the tool (calib.fit.targets): its name, offset (3,) [m] in the probe
    frame, the offset's std (3,) [m] (0 where the gauge fixes it), and whether it is a 6-DoF
    probe. The first 6-DoF probe's frame is the probe frame; every other one has its own
    `rotation` (3, 3) in it, with `rotation_std` (3,) [rad] (about the probe frame's axes);
    None for a reflector and for the probe that defines the frame."""

    name: str
    offset: np.ndarray
    std: np.ndarray
    orientation: bool = False
    rotation: np.ndarray | None = None
    rotation_std: np.ndarray | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "offset_m": self.offset.tolist(),
            "std_m": self.std.tolist(),
            "orientation": self.orientation,
        }
        if self.rotation is not None:
            out["rotation"] = self.rotation.tolist()
            std = np.zeros(3) if self.rotation_std is None else self.rotation_std
            out["rotation_std_rad"] = std.tolist()
        return out

    def pose(self) -> np.ndarray:
        """(4, 4) the target's frame in the probe frame."""
        R = np.eye(3) if self.rotation is None else self.rotation
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, self.offset
        return T


@dataclass(frozen=True)
class Calibration:
    """An identified model: parameter values (deviations from nominal, SI), their covariance,
    the base and tool frames, the convergence history. Predicts poses for new joint values."""

    model: Model
    x: np.ndarray
    cov: np.ndarray
    base_T: np.ndarray
    tool_T: np.ndarray
    iterations: int
    converged: bool
    history: tuple[Iteration, ...]
    sigma_pos: float
    sigma_rot: float
    variance_factor: float  # a-posteriori: chi2 / (rows - parameters)
    n_poses: int
    extra: dict[str, Any] = field(default_factory=dict)
    # parameters of the requested model left at nominal because the data cannot identify them,
    # each with the reason (position-only rows: the tool orientation and what depends on it)
    dropped: tuple[tuple[str, str], ...] = ()
    # what the outlier rejection did (None: off); the fit used the other poses
    robust: RobustReport | None = None
    # (N, 6) residuals [rotation; position] of every given pose at the solution (rejected too)
    residuals: np.ndarray | None = field(default=None, repr=False, compare=False)
    # the targets measured (calib.fit.targets), each at its offset in the probe frame; empty for
    # a dataset of one probe without a target column
    targets: tuple[TargetOffset, ...] = ()
    # the learned residual correction of a `+residual` model (calib.fit.residual.Correction),
    # applied to every prediction; None for the others (and while the model is fitted)
    correction: Any = field(default=None, repr=False, compare=False)

    @property
    def parameters(self) -> dict[str, float]:
        return dict(zip(self.model.parameters, self.x.tolist()))

    @property
    def std(self) -> dict[str, float]:
        return dict(zip(self.model.parameters, np.sqrt(np.diag(self.cov)).tolist()))

    def predict(self, q: npt.ArrayLike) -> np.ndarray:
        """Probe poses (N, 4, 4) in the measurement frame at joints q (N, 6) [rad], the
        residual correction applied where the calibration has one (`predict_parametric`:
        without it)."""
        poses = self.predict_parametric(q)
        if self.correction is None:
            return poses
        from calib.fit.residual import apply

        return apply(poses, self.correction.predict(q).f)

    def predict_parametric(self, q: npt.ArrayLike) -> np.ndarray:
        """Probe poses (N, 4, 4) of the model's parameters alone (no residual correction):
        what an exported description or a controller can reproduce."""
        return self.model.evaluate(q, self.x, base_T=self.base_T, tool_T=self.tool_T).poses

    def predict_targets(self, q: npt.ArrayLike, target: list[str]) -> np.ndarray:
        """Poses (N, 4, 4) of the named targets (one name per row of q): the probe pose moved
        to the target's offset. Raises CalibError for a target the calibration does not know."""
        poses = self.predict(q)
        if not self.targets:
            return poses
        known = {t.name: t.pose() for t in self.targets}
        missing = [t for t in target if t not in known]
        if missing:
            raise CalibError(
                f"target {str(missing[0])!r} is not one of the calibration's "
                f"({', '.join(sorted(known))})"
            )
        return poses @ np.array([known[t] for t in target]).reshape(-1, 4, 4)

    def predicted_position_cov(self, q: npt.ArrayLike) -> np.ndarray:
        """(N, 3, 3) covariance of predicted probe positions from the parameter covariance."""
        ev = self.model.evaluate(q, self.x, base_T=self.base_T, tool_T=self.tool_T, jacobian=True)
        assert ev.jacobian is not None
        Jp = ev.jacobian[:, 3:, :]
        return np.einsum("nip,pq,njq->nij", Jp, self.cov, Jp)

    def to_dict(self) -> dict[str, Any]:
        return {
            "model": self.model.name,
            "robot": self.model.robot.name,
            "base": self.model.structure.base,
            "tool": self.model.structure.tool,
            "closure": self.model.structure.closure_kind,
            "parameters": self.parameters,
            "std": self.std,
            "iterations": self.iterations,
            "converged": self.converged,
            "units": "SI: m, rad; parameters are deviations from the nominal description",
            "nominal": {n: self.model.structure.nominal_value(n) for n in self.model.parameters},
            "base_T": self.base_T.tolist(),
            "tool_T": self.tool_T.tolist(),
            "covariance": self.cov.tolist(),
            "sigma_position_m": self.sigma_pos,
            "sigma_orientation_rad": self.sigma_rot,
            "variance_factor": self.variance_factor,
            "n_poses": self.n_poses,
            "history": [vars(h) for h in self.history],
            "dropped": dict(self.dropped),
            "robust": {"enabled": False}
            if self.robust is None
            else {"enabled": True, **self.robust.to_dict()},
            "description": robot_to_dict(self.model.robot),
            **({"targets": {t.name: t.to_dict() for t in self.targets}} if self.targets else {}),
            **(
                {"residual_correction": self.correction.to_dict()}
                if self.correction is not None
                else {}
            ),
            **self.extra,
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2) + "\n"


def calibration_from_dict(data: dict[str, Any], where: str = "PARAMS.json") -> Calibration:
    """Read back what `Calibration.to_dict` wrote. Raises CalibError on a malformed file."""
    try:
        model = _model_from_dict(data, where)
        nominal = {n: model.structure.nominal_value(n) for n in model.parameters}
        x = pc.parameter_values(
            data["parameters"], model.parameters, pc.robot_extent(nominal), where
        )
        dropped = tuple((str(k), str(v)) for k, v in dict(data.get("dropped", {})).items())
        _check_complete(data, model, dropped, where)
        cov = (
            pc.numbers(data["covariance"], (len(x), len(x)), "covariance", where)
            if "covariance" in data
            else np.zeros((len(x), len(x)))
        )
        base_T = pc.rigid_transform(data["base_T"], "base_T", where)
        tool_T = pc.rigid_transform(data["tool_T"], "tool_T", where)
        targets = tuple(
            _target_from_dict(str(name), t, where)
            for name, t in dict(data.get("targets", {})).items()
        )
        correction = _correction_from_dict(data, model, where)
    except KeyError as exc:
        raise CalibError(f"{where}: missing key {exc.args[0]!r}") from None
    except (TypeError, ValueError) as exc:
        if isinstance(exc, CalibError):
            raise
        raise CalibError(f"{where}: malformed: {exc}") from None
    if base_T.shape != (4, 4) or tool_T.shape != (4, 4) or cov.shape != (len(x), len(x)):
        raise CalibError(f"{where}: base_T and tool_T must be 4x4 and covariance P x P")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(base_T)) and np.all(np.isfinite(tool_T))):
        raise CalibError(f"{where}: parameters and frames must be finite numbers")
    return Calibration(
        model=model,
        x=x,
        cov=cov,
        base_T=base_T,
        tool_T=tool_T,
        history=(),
        **_fit_record(data, where),
        dropped=dropped,
        targets=targets,
        correction=correction,
        extra=_extra_from_dict(data, where),
    )


def _model_from_dict(data: dict[str, Any], where: str) -> Model:
    """The calibrated model a PARAMS.json names: its robot description (the robot it names
    must be that description's), model name, frames and parameter names."""
    robot = robot_from_dict(data["description"], where)
    if "robot" in data and data["robot"] != robot.name:
        raise CalibError(
            f"{where}: calibrated for robot {data['robot']!r} but its description is of "
            f"{robot.name!r}"
        )
    if not isinstance(data["parameters"], dict):
        raise CalibError(f"{where}: parameters must be an object of values by name")
    try:
        return make_model(
            data["model"],
            robot,
            base=pc.flag(data.get("base", True), "base", where),
            tool=pc.flag(data.get("tool", True), "tool", where),
            parameters=tuple(data["parameters"]),
            closure=str(data.get("closure", "planar")),
        )
    except CalibError as exc:
        raise CalibError(f"{where}: {exc}") from None


def _extra_from_dict(data: dict[str, Any], where: str) -> dict[str, Any]:
    """What a Calibration carries beside its fit: the doubts, the payload carried during the
    measurements (calib.use.compensation reads it) and the joint ranges measured
    (calib.fit.coverage: evaluate and compensate warn outside them)."""
    return {
        "doubtful": [str(r) for r in data.get("doubtful", []) or []],
        **({"payload": data["payload"]} if data.get("payload") is not None else {}),
        **(
            {"coverage": checked_coverage(data["coverage"], where)}
            if data.get("coverage") is not None
            else {}
        ),
    }


def _fit_record(data: dict[str, Any], where: str) -> dict[str, Any]:
    """Calibration's iterations, converged, sigmas, variance factor and n_poses from a
    PARAMS.json, each checked (calib.fit.params_check)."""
    get = data.get
    return {
        "iterations": pc.whole(get("iterations", 0), "iterations", where),
        "converged": pc.flag(get("converged", True), "converged", where),
        "sigma_pos": pc.positive(get("sigma_position_m", SIGMA_POS), "sigma_position_m", where),
        "sigma_rot": pc.positive(
            get("sigma_orientation_rad", SIGMA_ROT), "sigma_orientation_rad", where
        ),
        "variance_factor": pc.positive(
            get("variance_factor", 1.0), "variance_factor", where, zero=True
        ),
        "n_poses": pc.whole(get("n_poses", 0), "n_poses", where),
    }


def _correction_from_dict(data: dict[str, Any], model: Model, where: str) -> Any:
    """PARAMS.json's residual_correction (calib.fit.residual), checked: present exactly when the
    model is a `+residual` one, its weights reproduced from its rows."""
    from calib.fit.models import has_residual
    from calib.fit.residual import correction_from_dict

    entry = data.get("residual_correction")
    if not has_residual(model.name):
        if entry is not None:
            raise CalibError(
                f"{where}: residual_correction given for model {model.name}, which has no "
                "+residual (the model name and the correction disagree)"
            )
        return None
    if not isinstance(entry, dict):
        raise CalibError(
            f"{where}: model {model.name} needs its residual_correction (an object), "
            "missing or malformed"
        )
    correction = correction_from_dict(entry, where)
    if correction.rows.q.shape[1:] != (len(model.robot.joints),):
        raise CalibError(
            f"{where}: residual_correction.joints_rad has {correction.rows.q.shape[1:]} "
            f"columns, the robot {len(model.robot.joints)} joints"
        )
    return correction


def _target_from_dict(name: str, t: dict[str, Any], where: str) -> TargetOffset:
    """A TargetOffset read back from PARAMS.json's `targets`."""
    rotation = rotation_std = None
    if t.get("rotation") is not None:
        rotation = np.array(t["rotation"], dtype=float).reshape(3, 3)
        # orthonormal and not a mirror (det +1), as params_check.rigid_transform asks of base_T
        if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6) or (
            np.linalg.det(rotation) < 0
        ):
            raise CalibError(f"{where}: targets.{name}.rotation is not a rotation matrix")
        rotation_std = np.array(t.get("rotation_std_rad", [0.0] * 3), dtype=float).reshape(3)
    key = f"targets.{name}"
    offset = pc.numbers(t["offset_m"], (3,), f"{key}.offset_m", where)
    if np.abs(offset).max() > pc.MAX_TRANSLATION:
        raise CalibError(f"{where}: {key}.offset_m is over {pc.MAX_TRANSLATION:g} m")
    return TargetOffset(
        name,
        offset,
        pc.numbers(t.get("std_m", [0.0, 0.0, 0.0]), (3,), f"{key}.std_m", where),
        pc.flag(t.get("orientation", False), f"{key}.orientation", where),
        rotation,
        rotation_std,
    )


def _check_complete(
    data: dict[str, Any], model: Model, dropped: tuple[tuple[str, str], ...], where: str
) -> None:
    """Every parameter of the model is in the file, or listed as dropped: a parameter that is
    neither would be used at nominal without a word."""
    full = make_model(
        model.name,
        model.robot,
        base=model.structure.base,
        tool=model.structure.tool,
        closure=model.structure.closure_kind,
    ).parameters
    gone = {n for n, _ in dropped}
    missing = [n for n in full if n not in model.parameters and n not in gone]
    if missing:
        raise CalibError(
            f"{where}: parameters has no value for {', '.join(missing)} of model {model.name} "
            "(and does not list it under dropped): the file is incomplete",
            path=where,
            column=missing[0],
        )


def load_calibration(path: str) -> Calibration:
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except FileNotFoundError:
        raise CalibError(f"{path}: no such file") from None
    except UnicodeDecodeError:
        raise CalibError(f"{path}: not UTF-8 text (a PARAMS.json is UTF-8 JSON)") from None
    except IsADirectoryError:
        raise CalibError(f"{path}: is a folder, not a PARAMS.json") from None
    except json.JSONDecodeError as exc:
        raise CalibError(f"{path}: not valid JSON: {exc.msg} at line {exc.lineno}") from None
    except RecursionError:
        raise CalibError(f"{path}: not a PARAMS.json (JSON nested too deeply)") from None
    if not isinstance(data, dict):
        raise CalibError(f"{path}: expected a JSON object")
    return calibration_from_dict(data, path)
