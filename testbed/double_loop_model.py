"""The MuJoCo twin of a robot with loops beyond the parallelogram (a palletizer, issue 28).

Every link of the description's tree (`calib.robot.double_loop`) is a body `link_<L>`: it sits
at the end frame of its parent and carries the hinge `joint_<L>` of its link (actuated and
passive links; a fixed link has none), its children at its own end frame Rz(theta) Tz(d) Tx(a)
Rx(alpha) Ry(beta) (nominal plus error; the hinge adds the joint variable, or the closure's
angle minus theta for a passive link). Each loop is closed by a `connect` equality (site
semantics) holding a site at the end of its lever on a site at the end of its upper arm. The
loops' joints are compliant: the equalities are soft (solref, solimp as the Smart H4's closure)
and the joints that carry the arm's weight (the parallelogram's upper arm and crank) are springs
about their commands; axes 1 and 4 are held by position servos.

`closed_poses` closes the loops with MuJoCo's own kinematics (Newton on the passive hinges over
the equalities' site residuals, `mj_jacSite`), the oracle of the twin's probe without gravity.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import mujoco
import numpy as np

from calib.robot.description import KINDS, Robot
from calib.robot.double_loop import DoubleLoopStructure, double_loop_structure, evaluate_double_loop
from calib.robot.transforms import dh_transforms, quat_from_matrix, transform_from_rt
from testbed.model import default_tool_T, joint_values
from testbed.parameters import TestbedError

KG_PER_M = 60.0  # [kg/m] of a link's rod (an assumption: about the IRB 460's 925 kg overall)
SPRING = 1.5e6  # [Nm/rad] of the weight-carrying joints: the Smart H4 twin's (the same class)
PROBE_KG = 5.0  # the probe's mass [kg] (the Smart H4 twin's default payload)


@dataclass(frozen=True)
class DoubleLoopTwin:
    """A compiled twin: the model, its structure (names), the hinge of each joint variable
    and of each passive link, and each loop's two sites."""

    robot: Robot
    errors: dict[str, float]
    structure: DoubleLoopStructure
    spec: mujoco.MjSpec
    model: mujoco.MjModel
    tool_T: np.ndarray
    actuated: tuple[str, ...]  # hinge names in robot.joints order
    passive: tuple[str, ...]  # hinge names of the loops' couplers and levers
    sites: tuple[tuple[str, str], ...]  # per loop: (upper arm's end, lever's end)
    springs: tuple[str, ...] = ()  # hinge names of the weight-carrying joints
    plane: np.ndarray | None = None  # (2, 3): the arm plane's x, y in its root link's body
    slides: tuple[str, ...] = ()  # per loop: the slide of its pin along the hinges' axis


def _check(s: DoubleLoopStructure, errors: Mapping[str, float]) -> dict[str, float]:
    out = {}
    for name, v in errors.items():
        if name not in s.index():
            raise TestbedError(f"error set: unknown parameter {name!r} for {s.robot.name}")
        out[name] = float(v)
    return out


def _end(s: DoubleLoopStructure, e: Mapping[str, float], name: str) -> np.ndarray:
    """Link `name`'s constant transform (nominal plus error), its theta included."""
    vals = [s.by_name[name].link.value(k) + e.get(f"{k}_{name}", 0.0) for k in KINDS]
    return dh_transforms(np.array([vals[0]]), *vals[1:])[0]


def _base(e: Mapping[str, float]) -> np.ndarray:
    from calib.robot.transforms import rot_x, rot_y, rot_z

    B = np.eye(4)
    R = rot_x(e.get("alpha_0", 0.0)) @ rot_y(e.get("beta_0", 0.0)) @ rot_z(e.get("theta_0", 0.0))
    B[:3, :3] = R
    B[:3, 3] = [e.get("a_0", 0.0), e.get("b_0", 0.0), 0.0]
    B[:3, 3] += R[:, 2] * e.get("d_0", 0.0)
    return B


def _pose(T: np.ndarray) -> dict[str, list[float]]:
    return {
        "pos": [float(v) for v in T[:3, 3]],
        "quat": [float(v) for v in quat_from_matrix(T[:3, :3])],
    }


def build_double_loop_twin(
    robot: Robot,
    errors: Mapping[str, float] | None = None,
    *,
    gravity: bool = False,
    tool_T: np.ndarray | None = None,
    payload_kg: float = PROBE_KG,
    slides: bool = False,
) -> DoubleLoopTwin:
    """Compile the twin of `robot` (nominal plus `errors`, the double-loop structure's names);
    payload_kg: the probe's mass (with its bracket) at the probe frame. slides: close each
    loop on a pin `pin_<loop>` at the upper arm's end that slides along the hinges' axis
    (`slide_<loop>`), so that tilted hinges (a path link's d, alpha, beta) do not
    over-constrain it (the exported twin's: its loops carry no load; under load MuJoCo's soft
    equality on so light a pin gives way, 1.5 mm at the probe at rest, so the testbed's twin,
    whose errors stay in the plane, closes on the upper arm's end site itself)."""
    s = double_loop_structure(robot, base=True, tool=True)
    e = _check(s, errors or {})
    tool = default_tool_T() if tool_T is None else np.asarray(tool_T, float)
    spec = mujoco.MjSpec()
    spec.modelname = robot.name
    spec.compiler.degree = False
    spec.option.gravity = [0.0, 0.0, -9.81 if gravity else 0.0]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    children: dict[str, list[str]] = {}
    for tl in s.all_links():
        children.setdefault(tl.parent, []).append(tl.name)
    base = spec.worldbody.add_body(name="base", **_pose(_base(e)))
    base.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.35, 0.1, 0], pos=[0, 0, 0.1],
                  rgba=[0.3, 0.3, 0.3, 1], contype=0, conaffinity=0)  # fmt: skip
    bodies = {"0": base}
    ends = {"0": np.eye(4)}
    loop_links = {n for lp in s.loops for n in (lp.coupler, lp.lever)}
    springs = (robot.loop.upper_arm, robot.loop.crank)

    def add(name: str, parent: str) -> None:
        tl = s.by_name[name]
        body = bodies[parent].add_body(name=f"link_{name}", **_pose(ends[parent]))
        if tl.source != "fixed":
            j = body.add_joint(name=f"joint_{name}", type=mujoco.mjtJoint.mjJNT_HINGE,
                               axis=[0, 0, 1], damping=[50.0 if name in loop_links else 2e3, 0, 0],
                               armature=1.0)  # fmt: skip
            if name in springs:
                j.stiffness = [SPRING, 0.0, 0.0]
        T = _end(s, e, name)
        length = float(np.linalg.norm(T[:3, 3]))
        if length > 1e-9:
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, *T[:3, 3]],
                          size=[0.04 if name in loop_links else 0.08, 0, 0], contype=0,
                          conaffinity=0, rgba=[0.95, 0.45, 0.1, 1] if name not in loop_links
                          else [0.2, 0.4, 0.9, 1], density=0.0)  # fmt: skip
        mass = KG_PER_M * length + 1.0
        body.mass = mass
        body.ipos = (0.5 * T[:3, 3]).tolist()
        body.inertia = [0.01 * mass + 1e-3] * 3
        body.explicitinertial = True
        bodies[name], ends[name] = body, T
        body.add_site(name=f"end_{name}", pos=[float(v) for v in T[:3, 3]], size=[0.02, 0, 0])
        for c in children.get(name, []):
            add(c, name)

    for c in children["0"]:
        add(c, "0")
    last = s.chain[-1].name
    flange = bodies[last].add_body(name="flange", **_pose(ends[last]))
    flange.add_site(name="flange_site")
    probe = flange.add_body(name="probe", **_pose(tool))
    probe.add_site(name="probe_site")
    probe.mass, probe.ipos, probe.inertia = payload_kg, [0, 0, 0], [0.01, 0.01, 0.01]
    probe.explicitinertial = True
    sites = []
    for lp in s.loops:
        held = f"end_{lp.upper_arm}"
        if slides:  # 3 equations for the loop's 2 hinges and the slide, as the H4 twin's pin
            held = f"pin_{lp.name}"
            pin = bodies[lp.upper_arm].add_body(name=held, **_pose(ends[lp.upper_arm]))
            pin.add_joint(name=f"slide_{lp.name}", type=mujoco.mjtJoint.mjJNT_SLIDE,
                          axis=[0, 0, 1], damping=[50.0, 0, 0], armature=1.0)  # fmt: skip
            pin.mass, pin.ipos, pin.inertia = 1e-3, [0, 0, 0], [1e-6, 1e-6, 1e-6]
            pin.explicitinertial = True
            pin.add_site(name=held, size=[0.015, 0, 0])
        eq = spec.add_equality(name=f"closure_{lp.name}", type=mujoco.mjtEq.mjEQ_CONNECT,
                               objtype=mujoco.mjtObj.mjOBJ_SITE, name1=held,
                               name2=f"end_{lp.lever}")  # fmt: skip
        eq.solref = [0.004, 1.0]
        eq.solimp = [0.99, 0.999, 0.001, 0.5, 2.0]
        sites.append((held, f"end_{lp.lever}"))
    by_var = {lk.variable: lk.name for lk in robot.links if lk.variable is not None}
    actuated = tuple(f"joint_{by_var[v]}" for v in robot.joints)
    for jn in actuated:
        if jn.removeprefix("joint_") not in springs:
            spec.add_actuator(name=jn.replace("joint", "actuator"), target=jn,
                              trntype=mujoco.mjtTrn.mjTRN_JOINT)  # fmt: skip
            spec.actuators[-1].set_to_position(kp=1.0e6, dampratio=1.0)
    passive = tuple(f"joint_{n}" for lp in s.loops for n in (lp.coupler, lp.lever))
    model = spec.compile()
    plane = ends[s.root][:3, :2].T.copy()
    return DoubleLoopTwin(robot, e, s, spec, model, tool, actuated, passive, tuple(sites),
                          tuple(f"joint_{n}" for n in springs), plane,
                          tuple(f"slide_{lp.name}" for lp in s.loops if slides))  # fmt: skip


def closed_poses(
    twin: DoubleLoopTwin,
    q: np.ndarray,
    tol: float = 1e-13,
    max_iter: int = 30,
    info: dict[str, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The probe poses (N, 4, 4) [m] of the twin at controller joints q (N, n) with every loop
    closed by MuJoCo's own kinematics (no gravity, no statics), and each pose's largest closure
    residual (N,) [m]. Newton (least squares: a planar loop's connect has a redundant row) on
    the passive hinges, from the nominal loops' angles; TestbedError when a pose does not
    close. info: a dict to receive each pose's `qpos` (N, nq) and Newton `iterations` (N,)."""
    m = twin.model
    d = mujoco.MjData(m)
    q = np.atleast_2d(np.asarray(q, float))
    v = joint_values(twin.robot, q)
    nominal = evaluate_double_loop(twin.structure, q).passive
    qa = [int(m.jnt_qposadr[m.joint(j).id]) for j in twin.actuated]
    qp = [int(m.jnt_qposadr[m.joint(j).id]) for j in twin.passive]
    dp = [int(m.jnt_dofadr[m.joint(j).id]) for j in twin.passive]
    qs = [int(m.jnt_qposadr[m.joint(j).id]) for j in twin.slides]
    ds = [int(m.jnt_dofadr[m.joint(j).id]) for j in twin.slides]
    theta = [twin.structure.by_name[j.removeprefix("joint_")].link.theta for j in twin.passive]
    site_ids = [(m.site(a).id, m.site(b).id) for a, b in twin.sites]
    probe = m.site("probe_site").id
    out = np.empty((q.shape[0], 4, 4))
    worst = np.empty(q.shape[0])
    qpos, its = np.empty((q.shape[0], m.nq)), np.zeros(q.shape[0], int)
    jp, jq = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for i in range(q.shape[0]):
        d.qpos[:] = 0.0
        d.qpos[qa] = v[i]
        d.qpos[qp] = [
            nominal[j.removeprefix("joint_")][i] - th for j, th in zip(twin.passive, theta)
        ]
        for its[i] in range(max_iter):
            mujoco.mj_kinematics(m, d)
            r = np.concatenate([d.site_xpos[b] - d.site_xpos[a] for a, b in site_ids])
            worst[i] = float(np.abs(r).max())
            if worst[i] < tol:
                break
            mujoco.mj_comPos(m, d)
            rows = []
            for a, b in site_ids:
                mujoco.mj_jacSite(m, d, jp, None, b)
                mujoco.mj_jacSite(m, d, jq, None, a)
                rows.append((jp - jq)[:, dp + ds])
            step = np.linalg.lstsq(np.vstack(rows), -r, rcond=None)[0]
            d.qpos[qp + qs] += step
        if worst[i] >= tol:
            raise TestbedError(f"pose {i}: the twin's loops do not close ({worst[i]:.3g} m)")
        qpos[i] = d.qpos
        out[i] = transform_from_rt(d.site_xmat[probe].reshape(3, 3), d.site_xpos[probe])
    if info is not None:
        info.update(qpos=qpos, iterations=its)
    return out, worst


def static_poses(
    twin: DoubleLoopTwin,
    q: np.ndarray,
    force_tol: float = 1e-6,
    max_iter: int = 60,
    *,
    qpos_out: list[np.ndarray] | None = None,
    info: dict[str, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The probe poses (N, 4, 4) [m] of the twin in static equilibrium at controller joints q
    (N, n) under the twin's gravity, and the deflections (N, 2) [rad] of its springs from
    their commands. Axes 1 and 4 are held; the springs and the passive hinges are free; the
    loops are rigid constraints (in the arm plane, 2 rows per loop, whose third connect row is
    redundant; with the pins' slides, 3 rows and the slides free). A KKT Newton with MuJoCo's
    kinematics and gravity forces (`mj_rne`), the stiffness as the Hessian (the gravity's own
    stiffness left out: linear convergence at its ratio to the springs', about 1e-3);
    TestbedError when a pose does not converge. qpos_out: a list that receives the MuJoCo
    joint values (N, nq) at equilibrium (for a recording's robot); info: a dict to receive
    each pose's `qpos` (N, nq), Newton `iterations` (N,), `closure` residual (N,) [m] and
    `force` residual (N,) [Nm]."""
    m = twin.model
    d = mujoco.MjData(m)
    q = np.atleast_2d(np.asarray(q, float))
    v = joint_values(twin.robot, q)
    nominal = evaluate_double_loop(twin.structure, q).passive
    free = twin.springs + twin.passive + twin.slides
    fq = [int(m.jnt_qposadr[m.joint(j).id]) for j in free]
    fd = [int(m.jnt_dofadr[m.joint(j).id]) for j in free]
    qa = [int(m.jnt_qposadr[m.joint(j).id]) for j in twin.actuated]
    spring_cols = [twin.actuated.index(j) for j in twin.springs]
    K = np.array([float(m.jnt_stiffness[m.joint(j).id]) for j in free])
    theta = [twin.structure.by_name[j.removeprefix("joint_")].link.theta for j in twin.passive]
    site_ids = [(m.site(a).id, m.site(b).id) for a, b in twin.sites]
    probe = m.site("probe_site").id
    planar = not twin.slides
    body1 = m.body(f"link_{twin.structure.root}").id
    nf, nc = len(free), (2 if planar else 3) * len(site_ids)
    out = np.empty((q.shape[0], 4, 4))
    deflection = np.empty((q.shape[0], len(twin.springs)))
    jp, jq = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    bias = np.zeros(m.nv)
    qpos, its = np.empty((q.shape[0], m.nq)), np.zeros(q.shape[0], int)
    closure, force = np.empty(q.shape[0]), np.empty(q.shape[0])
    for i in range(q.shape[0]):
        d.qpos[:] = 0.0
        d.qpos[qa] = v[i]
        ns = len(twin.springs)
        d.qpos[fq[ns : ns + len(twin.passive)]] = [
            nominal[j.removeprefix("joint_")][i] - th for j, th in zip(twin.passive, theta)
        ]
        x_cmd = d.qpos[fq].copy()
        lam = np.zeros(nc)
        for its[i] in range(max_iter):
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            # the loops in frame 1's plane (x, y in the world); with slides, all 3 rows
            E = twin.plane @ d.xmat[body1].reshape(3, 3).T if planar else np.eye(3)
            r = np.concatenate([E @ (d.site_xpos[b] - d.site_xpos[a]) for a, b in site_ids])
            rows = []
            for a, b in site_ids:
                mujoco.mj_jacSite(m, d, jp, None, b)
                mujoco.mj_jacSite(m, d, jq, None, a)
                rows.append(E @ (jp - jq)[:, fd])
            C = np.vstack(rows)
            mujoco.mj_rne(m, d, 0, bias)
            f = -bias[fd] - K * (d.qpos[fq] - x_cmd) + C.T @ lam
            closure[i], force[i] = np.abs(r).max(), np.abs(f).max()
            if closure[i] < 1e-13 and force[i] < force_tol:
                break
            A = np.block([[-np.diag(K), C.T], [C, np.zeros((nc, nc))]])
            step = np.linalg.solve(A, -np.concatenate([f, r]))
            d.qpos[fq] += step[:nf]
            lam += step[nf:]
        else:
            raise TestbedError(f"pose {i}: the twin's statics did not converge")
        deflection[i] = d.qpos[fq[: len(twin.springs)]] - v[i, spring_cols]
        qpos[i] = d.qpos
        out[i] = transform_from_rt(d.site_xmat[probe].reshape(3, 3), d.site_xpos[probe])
    if info is not None:
        info.update(qpos=qpos, iterations=its, closure=closure, force=force)
    if qpos_out is not None:
        qpos_out.append(qpos)
    return out, deflection


@dataclass(frozen=True)
class Reached:
    """Where a true robot goes at commanded joints: probe poses (N, 4, 4) in its base frame
    and the MuJoCo joint values (N, nq) (the fields of `testbed.equilibrium.Equilibrium`
    that the experiments read)."""

    probe_T: np.ndarray
    qpos: np.ndarray


class DoubleLoopSolver:
    """`testbed.equilibrium.EquilibriumSolver`'s `solve` for a `[[loops]]` twin: its statics
    (`testbed.double_loop_model.static_poses`)."""

    def __init__(self, twin: DoubleLoopTwin) -> None:
        self.twin = twin

    def solve(self, q: np.ndarray) -> Reached:
        out: list[np.ndarray] = []
        probe, _ = static_poses(self.twin, np.atleast_2d(q), qpos_out=out)
        return Reached(probe, out[0])


def nominal_twin_xml(robot: Robot) -> str:
    """The text of mjcf/<robot>/<robot>.xml for a robot with `[[loops]]`: its nominal twin
    (`build_double_loop_twin`, gravity on, the probe's PROBE_KG) with the springs' springref
    and a keyframe `home` (every loop closed by `closed_poses`, the servos' ctrl) at the
    description's home joints, so that the file rests at home in MuJoCo's own simulation."""
    twin = build_double_loop_twin(robot, {}, gravity=True)
    home = np.array([robot.home])
    info: dict[str, np.ndarray] = {}
    closed_poses(twin, home, info=info)
    qpos = info["qpos"][0]
    m = twin.model
    spec = twin.spec
    for j in twin.springs:
        spec.joint(j).springref = float(qpos[m.jnt_qposadr[m.joint(j).id]])
    ctrl = [float(qpos[m.jnt_qposadr[m.actuator_trnid[a, 0]]]) for a in range(m.nu)]
    spec.add_key(name="home", qpos=[float(v) for v in qpos], ctrl=ctrl)
    spec.compile()
    stem = robot.path.rsplit("/", 1)[-1].removesuffix(".toml") or robot.name
    header = f"""<!--
  {robot.title}: the nominal true robot of the testbed (a twin of its [[loops]], issue 28).
  Source: {robot.source}.
  GENERATED by `python -m testbed.model {stem}` from calib/robots/{stem}.toml through
  testbed.double_loop_model.build_double_loop_twin; do not edit by hand
  (tests/test_palletizer_io.py checks it is up to date). Each loop is closed by a connect
  equality closure_<loop> between the sites end_<upper arm> and end_<lever>; the springs
  {", ".join(twin.springs)} ({SPRING:.3g} Nm/rad) turn about their springref, the home
  command (set qpos_spring to another command for its statics); keyframe `home` has every loop
  closed. Numbers are printed to 6 significant digits; the testbed builds its twin through
  MjSpec at full precision. Provenance of every number: README.md beside this file.
-->
"""
    return header + spec.to_xml()
