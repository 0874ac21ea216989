"""The campaign science of Table IV, reusable by every experiment that needs it: simulate a
measurement campaign on the MuJoCo testbed, fit the models, their noise-only floors, the
compliance-off variant, the reference ('true') parameter values and issue 4's relations.
`testbed.experiments.table4` presents them (results.json, summary.md, the recording);
`unmodelled`, `iso9283` and others import them from here.

The true robot is the MuJoCo testbed (seeded `realistic` geometric errors, gravity and joint
compliance, a laser tracker with 0.05 mm / 0.01 deg noise). 90 calibration and 90 held-out
validation configurations; each model is fitted on the calibration set and evaluated

- `calibration`: against the noisy measurements it was fitted to (what Table IV reports),
- `validation`: against the noisy measurements of the held-out set (what a user can measure),
- `validation_true`: against the noise-free held-out poses (what only the testbed knows).

The noise-only floor is defined in FLOOR_DEFINITION below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from calib.fit import models as calib_models
from calib.fit.calibration import Calibration
from calib.fit.evaluation import pose_error_stats
from calib.fit.identify import identify
from calib.robot.description import Robot, load_robot
from calib.robot.kinematics import evaluate
from calib.robot.structure import Structure, parallelogram_structure, serial_structure
from testbed.model import Physics, layout, physics_for
from testbed.simulate import Simulation, simulate

N_CALIBRATION = 90
N_VALIDATION = 90
NOISE_MM = 0.05
NOISE_DEG = 0.01
PAPER_MODELS = ("serial", "parallelogram", "serial+compliance", "parallelogram+compliance")
GRAVITY_MODEL = "parallelogram+gravity"  # Model 5, beyond the paper (once calib has it)
FLOOR_DEFINITION = (
    "To compute the noise-only floor of a fitted model, take that calibration's own "
    "predictions at the same calibration configurations as a truth inside the model class, "
    "add the same tracker noise (the very noise realisation of the campaign), fit the same "
    "model again and evaluate on the validation configurations against the noise-free "
    "predictions of the first fit. What is left is the error the tracker's noise alone causes"
    " in this fit; a model whose `validation_true` error equals its floor has no model error "
    "left."
)


def model_names(robot: Robot | None = None) -> tuple[str, ...]:
    """The models of Table IV that apply to `robot` (the loop's only where there is one),
    plus Model 5 once `calib.fit.models` has it."""
    extra = (GRAVITY_MODEL,) if GRAVITY_MODEL in calib_models.MODELS else ()
    names = PAPER_MODELS + extra
    if robot is None:
        return names
    return tuple(n for n in names if n in calib_models.models_for(robot))


def exact_structure(robot: Robot) -> Structure:
    """calib's model of the testbed's rigid robot: the spatial closure of a loop (which
    reproduces the testbed's loop, tests/test_testbed_closure.py), or a plain arm's chain."""
    if robot.has_loop:
        return parallelogram_structure(robot, closure="spatial")
    return serial_structure(robot)


def rigid_model(robot: Robot) -> str:
    """The rigid model of `robot`: the loop's where there is one, else the serial chain's."""
    return "parallelogram" if robot.has_loop else "serial"


@dataclass(frozen=True)
class Campaign:
    """One simulated measurement campaign: calibration rows first, then validation rows."""

    sim: Simulation
    cal: np.ndarray  # (N,) bool
    val: np.ndarray  # (N,) bool

    @property
    def q(self) -> np.ndarray:
        return self.sim.q

    @property
    def measured(self) -> np.ndarray:
        """(N, 4, 4) noisy probe poses in the tracker frame [m]."""
        return self.sim.measurement.poses

    @property
    def true(self) -> np.ndarray:
        """(N, 4, 4) noise-free probe poses in the tracker frame [m]."""
        return self.sim.measurement.true


def campaign(
    seed: int,
    physics: Physics | None = None,
    n_calibration: int = N_CALIBRATION,
    n_validation: int = N_VALIDATION,
    noise_mm: float = NOISE_MM,
    noise_deg: float = NOISE_DEG,
    robot: Robot | None = None,
) -> Campaign:
    """A campaign of `robot` (default: the Smart H4) with `physics` (default: its own)."""
    robot = robot or load_robot()
    n = n_calibration + n_validation
    sim = simulate(
        robot=robot,
        n_poses=n,
        seed=seed,
        preset="realistic",
        physics=physics or physics_for(robot),
        noise_mm=noise_mm,
        noise_deg=noise_deg,
        validation_fraction=n_validation / n,
    )
    split = np.array(sim.split)
    return Campaign(sim, split == "calibration", split == "validation")


def _sigmas(camp: Campaign) -> tuple[float, float]:
    return camp.sim.tracker.noise_mm * 1e-3 or 1e-6, math.radians(
        camp.sim.tracker.noise_deg
    ) or 1e-6


def fit(
    name: str, camp: Campaign, closure: str = "planar", robot: Robot | None = None
) -> Calibration:
    """Fit model `name` on the calibration rows. "nominal": the nominal geometry with only the
    rigid registration of base and tool frames (no iteration). closure applies to the
    parallelogram models."""
    robot = robot or load_robot()
    sp, sr = _sigmas(camp)
    if name == "nominal":
        model = calib_models.make_model(rigid_model(robot), robot)
        iterations = 0
    else:
        model = calib_models.make_model(
            name, robot, closure=closure if name.startswith("parallelogram") else "planar"
        )
        iterations = 50
    m = camp.measured[camp.cal]
    return identify(
        model,
        camp.q[camp.cal],
        m[:, :3, 3],
        m[:, :3, :3],
        sigma_pos=sp,
        sigma_rot=sr,
        max_iterations=iterations,
    )


def noise_floor(calibration: Calibration, camp: Campaign) -> dict[str, Any]:
    """Validation error of the same fit when the truth is this calibration's own prediction
    and only the campaign's tracker noise remains (module docstring)."""
    q_cal, q_val = camp.q[camp.cal], camp.q[camp.val]
    pred_cal = calibration.predict(q_cal)
    pred_val = calibration.predict(q_val)
    meas, true = camp.measured[camp.cal], camp.true[camp.cal]
    positions = pred_cal[:, :3, 3] + (meas[:, :3, 3] - true[:, :3, 3])
    rotations = meas[:, :3, :3] @ np.swapaxes(true[:, :3, :3], -1, -2) @ pred_cal[:, :3, :3]
    refit = identify(
        calibration.model,
        q_cal,
        positions,
        rotations,
        sigma_pos=calibration.sigma_pos,
        sigma_rot=calibration.sigma_rot,
    )
    return pose_error_stats(refit.predict(q_val), pred_val[:, :3, 3], pred_val[:, :3, :3])


@dataclass(frozen=True)
class ModelResult:
    """A fitted model and its errors (full stats, with per-pose lists)."""

    name: str
    calibration: Calibration
    on_calibration: dict[str, Any]
    validation: dict[str, Any]
    validation_true: dict[str, Any]
    floor: dict[str, Any] | None

    def mean(self, which: str = "validation_true") -> float:
        stats = getattr(self, which)
        assert stats is not None
        return float(stats["position_mm"]["mean"])


def study(
    camp: Campaign,
    closure: str = "planar",
    names: tuple[str, ...] | None = None,
    floors: bool = True,
    robot: Robot | None = None,
) -> dict[str, ModelResult]:
    """Fit nominal and each model on a campaign; errors on calibration, validation (noisy)
    and validation (true); the noise-only floor of each fitted model."""
    robot = robot or load_robot()
    out: dict[str, ModelResult] = {}
    for name in ("nominal", *(names or model_names(robot))):
        cal = fit(name, camp, closure, robot)
        mc, mv, tv = camp.measured[camp.cal], camp.measured[camp.val], camp.true[camp.val]
        pred_v = cal.predict(camp.q[camp.val])
        out[name] = ModelResult(
            name=name,
            calibration=cal,
            on_calibration=pose_error_stats(
                cal.predict(camp.q[camp.cal]), mc[:, :3, 3], mc[:, :3, :3]
            ),
            validation=pose_error_stats(pred_v, mv[:, :3, 3], mv[:, :3, :3]),
            validation_true=pose_error_stats(pred_v, tv[:, :3, 3], tv[:, :3, :3]),
            floor=noise_floor(cal, camp) if floors and name != "nominal" else None,
        )
    return out


def compliance_bases(robot: Robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The paper's compliance form at joints q, per spring joint (`testbed.model.Layout`):
    (N, 1) cos of the first spring's angle (G1), (N, 2) cos and sin of the second's
    (G2, G3), from the compliance model's own terms (`calib.robot.kinematics`), so that the form
    follows the joint map and the theta offsets."""
    s = calib_models.make_model(rigid_model(robot) + "+compliance", robot).structure
    cols = []
    for term in s.compliance:
        arg = q @ np.asarray(term.coeffs) + term.offset
        cols.append(np.cos(arg) if term.func == "cos" else np.sin(arg))
    return np.c_[cols[0]], np.c_[cols[1], cols[2]]


def compliance_form_fit(camp: Campaign) -> dict[str, float]:
    """How much of the true joint deflections the paper's compliance form can represent:
    least squares of the first spring's deflection (the H4's joint 2) on G1's cos and of the
    second's (2') on G2's cos and G3's sin over all configurations; rms deflection and rms
    residual [urad], and as torques [Nm] through the testbed's joint stiffness."""
    q = camp.q
    d = camp.sim.equilibrium.deflection
    true = camp.sim.true
    springs = layout(true.robot).springs
    stiffness = [float(true.model.jnt_stiffness[true.model.joint(j).id]) for j in springs]
    b1, b23 = compliance_bases(true.robot, q)
    out: dict[str, float] = {}
    for col, key, basis, k in (
        (0, springs[0], b1, stiffness[0]),
        (1, springs[1], b23, stiffness[1]),
    ):
        coef = np.linalg.lstsq(basis, d[:, col], rcond=None)[0]
        res = d[:, col] - basis @ coef
        out[f"{key}_rms_urad"] = float(np.sqrt(np.mean(d[:, col] ** 2)) * 1e6)
        out[f"{key}_residual_rms_urad"] = float(np.sqrt(np.mean(res**2)) * 1e6)
        out[f"{key}_torque_max_Nm"] = float(np.max(np.abs(d[:, col])) * k)
        out[f"{key}_torque_residual_rms_Nm"] = float(np.sqrt(np.mean(res**2)) * k)
    return out


def reference_values(
    camp: Campaign, calibrations: dict[str, Calibration], robot: Robot | None = None
) -> dict[str, dict[str, float]]:
    """The 'true' value of each identified parameter, per model: what the same model
    identifies from noise-free measurements of the same robot with gravity off (the
    identifiable combinations of the true geometric errors, as in Table III; exact for the
    parallelogram models, the best serial approximation for the serial ones), and for G1-G3
    the least-squares projection of the true deflections on the paper's form. The reference
    fit starts from the same registered base and tool frames as the calibration, so base
    parameters, theta_1 and d_1 mean the same in both."""
    robot = robot or load_robot()
    structure = exact_structure(robot)
    rigid = evaluate(structure, camp.q, camp.sim.true.errors, tool_T=camp.sim.true.tool_T)
    P = camp.sim.tracker.base_T @ rigid.poses
    q = camp.q[camp.cal]
    d = camp.sim.equilibrium.deflection[camp.cal]
    b1, b23 = compliance_bases(robot, q)
    g1 = np.linalg.lstsq(b1, d[:, 0], rcond=None)[0]
    g23 = np.linalg.lstsq(b23, d[:, 1], rcond=None)[0]
    gains = {"G1": float(g1[0]), "G2": float(g23[0]), "G3": float(g23[1])}
    out: dict[str, dict[str, float]] = {}
    for name, cal in calibrations.items():
        if name == "nominal":
            continue
        base = name.split("+")[0]
        model = calib_models.make_model(base, robot)
        ref = identify(
            model,
            q,
            P[camp.cal, :3, 3],
            P[camp.cal, :3, :3],
            sigma_pos=5e-5,
            sigma_rot=1.7e-4,
            base_T=cal.base_T,
            tool_T=cal.tool_T,
        )
        vals = dict(ref.parameters)
        if name.endswith("+compliance"):
            vals.update(gains)
        out[name] = vals
    return out


def must_show(seed: int, robot: Robot | None = None) -> dict[str, Any]:
    """Issue 4's "Must show" relations for one seed of `robot` (default the Smart H4; its
    twin's own physics, `physics_for`), on `validation_true` mean position errors: `holds`
    (name -> bool) and the numbers they compare (`values`, mm and ratios). The loop's
    relations only where there is a loop; Model 5's only once calib has it."""
    robot = robot or load_robot()
    res = study(campaign(seed, robot=robot), robot=robot)
    off = compliance_off(seed, robot)
    m = {n: r.mean() for n, r in res.items()}
    ratio = ratio_to_floor(res)
    orient = {n: r.validation_true["orientation_deg"]["mean"] for n, r in res.items()}
    holds = {"nominal worst": all(m["nominal"] > v for n, v in m.items() if n != "nominal")}
    if robot.has_loop:
        holds |= _loop_relations(m, ratio, orient)
    else:
        holds["compliance: 1 > 3"] = m["serial"] > m["serial+compliance"]
        holds["floors below the fits (ratio > 0.9)"] = min(ratio.values()) > 0.9
    rigid = rigid_model(robot)
    label = _ALIAS[rigid]
    off_ratio: dict[str, float] = {}
    for cl, r in off.items():
        p2, p4 = r[rigid], r[f"{rigid}+compliance"]
        off_ratio[cl] = p2.mean() / p2.mean("floor")
        holds[f"off, {cl}: {label} within 1.2x floor"] = off_ratio[cl] <= 1.2
        holds[f"off, {cl}: {_ALIAS[p4.name]} gains nothing on {label} (> 0.95x)"] = (
            p4.mean() > 0.95 * p2.mean()
        )
    if robot.has_loop:
        s3 = off["planar"]["serial+compliance"]
        holds["off: 3 stays above 3x its floor"] = s3.mean() > 3 * s3.mean("floor")
    return {
        "seed": seed,
        "robot": robot.name,
        "holds": holds,
        "values": {
            "validation_true_mm": m,
            "ratio_to_floor": ratio,
            "orientation_true_deg": orient,
            "off_validation_true_mm": {
                cl: {n: x.mean() for n, x in r.items()} for cl, r in off.items()
            },
            f"off_ratio_to_floor_model{label}": off_ratio,
        },
    }


_ALIAS = {name: alias for alias, name in calib_models.ALIASES.items()}  # "serial" -> "1"


def _loop_relations(
    m: dict[str, float], ratio: dict[str, float], orient: dict[str, float]
) -> dict[str, bool]:
    """The relations of Table IV's models on a loop robot (the paper's, and Model 5's)."""
    holds = {
        "parallelogram: 1 > 2": m["serial"] > m["parallelogram"],
        "parallelogram: 3 > 4": m["serial+compliance"] > m["parallelogram+compliance"],
        "compliance: 1 > 3": m["serial"] > m["serial+compliance"],
        "compliance: 2 > 4": m["parallelogram"] > m["parallelogram+compliance"],
        "1 >= 2 x 4": m["serial"] >= 2 * m["parallelogram+compliance"],
        "4 above its floor (> 1.5x)": ratio["parallelogram+compliance"] > 1.5,
        "floors below the fits (ratio > 0.9)": min(ratio.values()) > 0.9,
        "orientation 2, 4 below 0.01 deg": max(
            orient["parallelogram"], orient["parallelogram+compliance"]
        )
        < 0.01,
    }
    if GRAVITY_MODEL in m:
        holds["5 within 1.5x floor"] = ratio[GRAVITY_MODEL] <= 1.5
        holds["5 beats 4"] = m[GRAVITY_MODEL] < m["parallelogram+compliance"]
    return holds


def compliance_off(
    seed: int, robot: Robot | None = None, floors: bool = True
) -> dict[str, dict[str, ModelResult]]:
    """The compliance-off variant: the same campaign (seed) of `robot` with gravity off, so no
    joint deflects; closure -> `study` for each closure that applies (planar, and spatial
    where there is a loop)."""
    robot = robot or load_robot()
    closures = ("planar", "spatial") if robot.has_loop else ("planar",)
    rigid = campaign(seed, physics_for(robot, gravity=False), robot=robot)
    return {cl: study(rigid, closure=cl, floors=floors, robot=robot) for cl in closures}


def ratio_to_floor(res: dict[str, ModelResult]) -> dict[str, float]:
    """name -> validation_true mean position error / its noise-only floor's (fitted models)."""
    return {n: m.mean() / m.mean("floor") for n, m in res.items() if m.floor is not None}


def compliance_beats_rigid(res: dict[str, ModelResult]) -> dict[str, bool]:
    """Per structure: does the compliance-aware model beat the rigid one on validation_true?"""
    out: dict[str, bool] = {}
    for rigid in ("serial", "parallelogram"):
        if rigid in res and f"{rigid}+compliance" in res:
            out[rigid] = res[f"{rigid}+compliance"].mean() < res[rigid].mean()
    return out
