"""`h4 export --format mjcf` of a robot with `[[loops]]` (a palletizer): its calibrated twin.

The twin is `testbed.double_loop_model.build_double_loop_twin` of the calibrated description
(`calib.use.export.calibrated_robot`, the identified deviations folded into the link values),
gravity off: a body `link_<L>` per link of the description's tree with its hinge `joint_<L>`
(actuated and passive links), and every loop closed by a `connect` equality between the sites
`end_<upper arm>` and `end_<lever>`, as the testbed's twin closes them. Site `probe` is the
calibration's probe frame, site `tracker` the measurement frame (world = the robot's base).

What a hinged loop cannot carry: a loop is planar (its hinges parallel), so the identified
out-of-plane deviations (d, alpha, beta) of a loop's links are left out of the twin (the
double-loop model's planar closure ignores them off the flange's path, and a tilted path link
would over-constrain the loop's equality); `double_loop_difference` measures what that costs
at the probe and the header states it. The compliance and gravity forms are refused: which
springs and masses give their gains through three loops is not derived yet.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np

from calib.errors import CalibError
from calib.fit.calibration import Calibration
from calib.robot.description import Robot
from calib.robot.transforms import invert_transforms, quat_from_matrix
from testbed.double_loop_model import DoubleLoopTwin, build_double_loop_twin, closed_poses
from testbed.parameters import OUT_OF_PLANE, loop_links

DIFFERENCE_POSES = 100  # configurations the header's difference is measured at (seed 0)


def planar_loops(robot: Robot, nominal: Robot) -> tuple[Robot, list[str]]:
    """The calibrated description `robot` with its loop links' out-of-plane values (d, alpha,
    beta) at those of the `nominal` one, and what was left out ("alpha_3p = 0.0123 deg"...)."""
    loop = set(loop_links(robot))
    left: list[str] = []
    links = []
    for lk in robot.links:
        if lk.name in loop:
            base = nominal.link(lk.name)
            values = {k: base.value(k) for k in OUT_OF_PLANE}
            for k, v in values.items():
                dv = lk.value(k) - v
                if dv != 0.0:
                    unit = ("mm", 1e3) if k == "d" else ("deg", math.degrees(1.0))
                    left.append(f"{k}_{lk.name} = {dv * unit[1]:.3g} {unit[0]}")
            lk = replace(lk, **values)  # type: ignore[arg-type]
        links.append(lk)
    return replace(robot, links=tuple(links)), left


def double_loop_twin(cal: Calibration) -> tuple[DoubleLoopTwin, np.ndarray, list[str]]:
    """The calibrated twin, the measurement-from-base frame, and what it leaves out."""
    from calib.use.export import calibrated_robot

    s = cal.model.structure
    if s.kind == "serial":
        raise CalibError("a serial model's twin is its chain (testbed.export_mjcf.twin_for)")
    robot, base, gains = calibrated_robot(cal)
    if gains:
        raise CalibError(
            f"mjcf: model {cal.model.name}: the twin of a robot with [[loops]] would leave out "
            f"{', '.join(sorted(gains))} (the springs and masses that give them through its "
            "loops are not derived yet); for a twin calibrate the rigid model of the same data "
            "(h4 calibrate --model parallelogram); to keep them, --format table"
        )
    robot, left = planar_loops(robot, cal.model.robot)
    twin = build_double_loop_twin(robot, {}, gravity=False, tool_T=cal.tool_T)
    return twin, base, left


def double_loop_difference(
    cal: Calibration, twin: DoubleLoopTwin, base: np.ndarray, n: int = DIFFERENCE_POSES
) -> tuple[float, float]:
    """Largest position [m] and orientation [rad] difference between the twin's probe (its
    loops closed by MuJoCo's kinematics) and the calibration's prediction, in the measurement
    frame, at n random configurations."""
    from calib.robot.sampling import random_configurations
    from calib.robot.transforms import rotvec_from_matrix

    q = random_configurations(cal.model.robot, n, np.random.default_rng(0))
    probe, _ = closed_poses(twin, q)
    got = base @ probe
    want = cal.predict(q)
    pos = float(np.abs(got[:, :3, 3] - want[:, :3, 3]).max())
    R = np.einsum("nji,njk->nik", got[:, :3, :3], want[:, :3, :3])
    rot = float(np.linalg.norm(rotvec_from_matrix(R), axis=-1).max())
    return pos, rot


def _joint_map(robot: Robot) -> list[str]:
    out = []
    for lk in robot.links:
        if lk.variable is None:
            continue
        coeffs, offset = robot.drive(lk.variable)
        terms = " ".join(f"{c:+.17g}*{j}" for c, j in zip(coeffs, robot.joints) if c)
        out.append(f"    joint_{lk.name} = {terms}" + (f" {offset:+.17g}" if offset else ""))
    return out


def double_loop_mjcf_parts(
    cal: Calibration, out: Path, source: str = ""
) -> tuple[str, mujoco.MjSpec, str]:
    """The twin's header comment, its MjSpec (compiled once: it builds) and the text of its
    scene.xml, which includes OUT (testbed.export_mjcf.mjcf_texts writes them)."""
    from testbed.model_build import scene_xml

    twin, base, left = double_loop_twin(cal)
    spec = twin.spec
    spec.modelname = f"{cal.model.robot.name}_calibrated"
    spec.body("probe").add_site(name="probe", size=[0.005, 0, 0])
    tracker = invert_transforms(base)
    spec.worldbody.add_site(
        name="tracker",
        pos=[float(v) for v in tracker[:3, 3]],
        quat=[float(v) for v in quat_from_matrix(tracker[:3, :3])],
        size=[0.02, 0, 0],
    )
    spec.compile()
    pos, rot = double_loop_difference(cal, twin, base)
    robot = twin.robot
    loops = "; ".join(
        f"{lp.name}: {lp.upper_arm}, {lp.crank}, {lp.coupler}, {lp.lever}"
        for lp in twin.structure.loops
    )
    header = [
        f"<!--\n  {robot.title}: calibrated twin, model {cal.model.name}"
        + (f" ({source})" if source else "")
        + ".",
        "  GENERATED by `h4 export` (format mjcf) through testbed.double_loop_model. Gravity off.",
        _wrap(
            "Loops (upper arm, crank, coupler, lever), each closed by the connect equality "
            f"closure_<loop> of site end_<upper arm> on end_<lever>: {loops}. The equalities "
            "are soft (solref); for the kinematics close them exactly (Newton on the passive "
            "hinges, as testbed.double_loop_model.closed_poses does) or let the model come to "
            "rest. Joint map, hinge values from the controller's joints "
            f"({', '.join(robot.joints)}) [rad]:"
        ),
        *_joint_map(robot),
        _wrap(
            "Site `probe`: the probe frame; site `tracker`: the measurement frame "
            "(PARAMS.json's predictions are the probe's pose relative to it)."
        ),
    ]
    if left:
        header.append(_wrap("Left out (a hinged loop is planar): " + ", ".join(left) + "."))
    header.append(
        _wrap(
            "The twin's probe differs from the calibration's prediction by at most "
            f"{pos * 1e3:.3g} mm and {math.degrees(rot):.3g} deg over {DIFFERENCE_POSES} "
            "configurations (calib.robot.sampling.random_configurations, seed 0)."
        )
        + "\n-->\n"
    )
    return "\n".join(header), spec, _include(scene_xml(robot), out.name)


def _wrap(text: str) -> str:
    """Header prose wrapped at 96 columns, indented two spaces (no final newline)."""
    import textwrap

    return textwrap.fill(text, 96, initial_indent="  ", subsequent_indent="  ")


def _include(scene: str, name: str) -> str:
    """The scene's include line pointed at the twin's file."""
    import re

    return re.sub(r'<include file="[^"]*"/>', f'<include file="{name}"/>', scene, count=1)
