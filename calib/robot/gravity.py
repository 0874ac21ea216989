"""Models 5 and 6 (beyond the paper): joint deflections from a static gravity model.

The paper's compliance terms (Eq. 22-25) assume each joint's gravity torque is a fixed sine
wave of one joint angle; but the wrist moves the forearm's centre of mass, and the payload with
it. Here the torque comes from the whole arm instead.

Physics. Every rigid body b is attached to a body frame f (the frame of the link it turns
with); its potential in gravity g (along -`up`) is V_b = g up . (m_b o_f + R_f mu_b), with
o_f, R_f the frame's origin and rotation in the robot's base frame and mu_b = m_b r_b its first
mass moment in frame f: linear in (m_b, mu_b). The static torque at an actuated joint j of the
loop (upper arm 2, crank 2') is tau_j = -dV/dq_j, the derivative taken through the loop (the
passive coupler and lever angles are functions of q2, q2'; their derivatives come from the
closure, `calib.robot.four_bar.solve_closure`). A spring of stiffness k_j deflects the joint by
delta_j = tau_j / k_j. So delta_j(q) = Y_j(q) . p_j with

    Y_j[m_f]  = -up . d o_f / d q_j                 [m]
    Y_j[mu_f] = -R_f^T (up x d omega_f / d q_j)     [-]   (three components)
    p_j       = g (m_f, mu_f) / k_j                 [rad/m, rad]

summed over the body frames. The regressor is computed from the NOMINAL kinematics at the
commanded joints, with gravity along -z of the robot base frame (before the base parameters):
the deflection is then linear in p and the regressor does not depend on the parameters, so it
is computed once per pose set (it is cached by the joint values) and the Jacobian column of a
parameter is exactly (angle column of its joint) x (its regressor column). What that neglects
is second order: the geometric errors, the base tilt and the deflection itself change the
torque by about 1e-3 of itself, about 1 urad, a few micrometres at the probe.

Body frames: the upper arm's frame and every frame of the chain from the crank on that turns
(fixed links are rigid with the frame before them: frame 3 with the lever 4'). Bodies that ride
on a frame (the crank's counterweight on 2', the forearm housing on 4', the flange, bracket,
probe and payload on 6) are all in that frame's four numbers, so the payload enters as part of
the flange frame's mass moment: a different payload is a different calibration.

Parameter names: `K{joint}_{component}_{frame}`, joint the deflected link (`2`, `2p`),
component `mx`, `my`, `mz` (first mass moment along the frame's axes) or `m` (mass at the
frame's origin), frame a link name; e.g. `K2p_mx_4` is g mu_x(bodies on frame 4) / k_2'.
Values in rad (`m`: rad/m). Every (joint, component, frame) is a candidate; most are dependent
(a mass at a frame's origin is a moment of the frame before it; moments along a joint's axis
exert no torque; coaxial joints and the parallelogram make others coincide). The identified set
is chosen numerically, per joint, by Gram-Schmidt in candidate order (frames from the base out,
then mx, my, mz, m) over random configurations: a column is kept when it is not a combination
of those kept before it and of a constant (a constant deflection is the joint's theta offset,
identified with the geometry). The kept column's value is then a base parameter: its own
physical value plus what the dependent columns fold into it (`GravityModel.reduce`). For the
Smart H4: 56 candidates, 10 kept: K2_mx_2, K2_my_2 (joint 2 sees cos and sin of the upper
arm's angle only: the forearm translates with it), K2p_mx_2p, K2p_my_2p (the forearm's angle),
and K2p_mx/my of frames 4, 5 and 6 (each wrist frame turning about its own axis).

A plain arm (`serial+gravity`, Model 6, `serial_gravity_model`): the same physics on the
serial chain, without a loop. Every actuated link of the chain is a body frame and a deflected
joint; link j's angle turns every frame f from j on about the z axis of the frame before j
(origin p), so d omega_f / d q_j = z and d o_f / d q_j = z x (o_f - p), and frames before j do
not enter its torque (`serial_regressor`). The candidates and their minimal set are chosen per
joint as above: 30 terms on the shipped 6-axis arms (joint j keeps two moments of each frame
from j on; a vertical joint 1 gets none). The payload rides on the last frame (the flange).

Cost: the regressor takes about 1.7 ms at 90 poses and is computed once per pose set; a 90-pose
fit of Model 5 takes about 5 ms against 4.3 ms for Model 4 (6.5 ms when the regressor of those
joints is not cached yet; single-threaded BLAS, this project's 2-core machine).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from calib.errors import CalibError
from calib.robot.description import Robot
from calib.robot.four_bar import solve_closure
from calib.robot.kinematics import evaluate
from calib.robot.sampling import chain_angle, random_configurations
from calib.robot.structure import Structure, parallelogram_structure

COMPONENTS = ("mx", "my", "mz", "m")
STANDARD_GRAVITY = 9.81  # [m/s^2], only to convert masses to parameters (`parameters_from_bodies`)
SELECTION_POSES = 300
SELECTION_SEED = 0
SELECTION_RTOL = 1e-6  # exact dependencies leave ~1e-15 of a column
_CACHE_SIZE = 4


@dataclass(frozen=True)
class GravityColumn:
    """One candidate: deflection of joint link `joint` per unit (g/k) moment `component` of the
    bodies on frame `frame`."""

    name: str
    joint: str
    frame: str
    component: str


@dataclass(frozen=True, eq=False)
class GravityModel:
    """The gravity regressor of a robot (a `calib.robot.structure.DeflectionModel`).

    columns: every candidate (the structure's candidates); selected: a minimal identifiable set
    of their names; reduction: (joint link -> (kept names, constant row + kept rows x all
    columns)), how physical column values fold into the kept ones (`reduce`).
    """

    robot: Robot
    columns: tuple[GravityColumn, ...]
    selected: tuple[str, ...]
    reduction: dict[str, tuple[tuple[str, ...], np.ndarray]]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    kind: str = "parallelogram"  # whose statics: the loop's (Model 5) or a plain chain's
    _cache: dict[bytes, np.ndarray] = field(default_factory=dict, repr=False)

    @property
    def gains(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.columns)

    @property
    def links(self) -> tuple[str, ...]:
        return tuple(c.joint for c in self.columns)

    @property
    def frames(self) -> tuple[str, ...]:
        """The body frames, from the base out (the last one carries the flange and payload)."""
        return tuple(dict.fromkeys(c.frame for c in self.columns))

    @property
    def joints(self) -> tuple[str, ...]:
        """The joint links that have an identified gravity term (a torque gravity gives)."""
        return tuple(j for j, (kept, _) in self.reduction.items() if kept)

    def basis(self, q: np.ndarray) -> np.ndarray:
        """(N, C) regressor at joints q (N, n_joints) [rad]; cached for the last few q."""
        q = np.ascontiguousarray(q, dtype=float)
        key = q.shape[0].to_bytes(8, "little") + q.tobytes()
        Y = self._cache.get(key)
        if Y is None:
            compute = serial_regressor if self.kind == "serial" else regressor
            Y = compute(self.robot, self.columns, q, self.up)
            Y.setflags(write=False)
            if len(self._cache) >= _CACHE_SIZE:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = Y
        return Y

    def reduce(self, values: Mapping[str, float]) -> dict[str, float]:
        """Physical column values (any candidates, SI) -> the same deflections in the selected
        set, plus the constant part as `theta_{joint}` offsets."""
        unknown = [k for k in values if k not in self.gains]
        if unknown:
            raise CalibError(f"no gravity column {unknown[0]!r}")
        out: dict[str, float] = {}
        names = self.gains
        for joint, (kept, C) in self.reduction.items():
            p = np.array([values.get(n, 0.0) if c.joint == joint else 0.0
                          for n, c in zip(names, self.columns)])  # fmt: skip
            b = C @ p
            out[f"theta_{joint}"] = float(b[0])
            out.update(zip(kept, b[1:].tolist()))
        return out


def parameters_from_bodies(
    model: GravityModel,
    bodies: Mapping[str, Sequence[tuple[float, npt.ArrayLike]]],
    stiffness: Mapping[str, float],
    g: float = STANDARD_GRAVITY,
) -> dict[str, float]:
    """Physical candidate values from masses: `bodies[frame] = [(mass [kg], centre of mass in
    that frame (3,) [m]), ...]`; `stiffness[joint link]` in Nm/rad. Every column of every joint."""
    frames = {c.frame for c in model.columns}
    for f in bodies:
        if f not in frames:
            raise CalibError(f"no body frame {f!r} (frames: {', '.join(sorted(frames))})")
    out: dict[str, float] = {}
    for c in model.columns:
        k = stiffness[c.joint]
        m = sum(mass for mass, _ in bodies.get(c.frame, ()))
        mu = sum(
            (mass * np.asarray(r, dtype=float) for mass, r in bodies.get(c.frame, ())),
            np.zeros(3),
        )
        v = m if c.component == "m" else float(mu["xyz".index(c.component[1])])
        out[c.name] = g * v / k
    return out


def _loop_joints(robot: Robot) -> tuple[tuple[str, str], ...]:
    """(link, joint variable) of the two actuated loop links: upper arm, crank."""
    p = robot.loop
    out = []
    for name in (p.upper_arm, p.crank):
        v = robot.link(name).variable
        assert v is not None
        out.append((name, v))
    return tuple(out)


def _gravity_joints(robot: Robot, all_joints: bool) -> tuple[str, ...]:
    """The joints whose deflections the model carries: the loop's two, and with all_joints
    every other actuated link of the chain (joint 1, the wrist), in chain order."""
    loop = tuple(name for name, _ in _loop_joints(robot))
    if not all_joints:
        return loop
    others = [n for n in robot.chain if robot.link(n).joint == "actuated" and n not in loop]
    order = [n for n in robot.chain if n in loop or n in others]
    p = robot.loop
    return tuple(dict.fromkeys([*order[: order.index(p.crank)], p.upper_arm, *order]))


def body_frames(robot: Robot) -> tuple[str, ...]:
    """The frames bodies ride on: the upper arm, then the moving chain links from the crank."""
    p = robot.loop
    chain = list(robot.chain)
    after = chain[chain.index(p.crank) :]
    return (p.upper_arm, *[n for n in after if robot.link(n).joint != "fixed"])


@lru_cache(maxsize=8)
def _nominal(robot: Robot) -> Structure:
    return parallelogram_structure(robot, base=False, tool=False)


def regressor(
    robot: Robot,
    columns: Sequence[GravityColumn],
    q: np.ndarray,
    up: tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> np.ndarray:
    """(N, len(columns)) deflection regressor at joints q (N, n_joints) from the nominal
    kinematics (module docstring)."""
    s = _nominal(robot)
    ev = evaluate(s, q)
    fr = ev.frames
    n = q.shape[0]
    cz = s.closure
    assert cz is not None
    ua = cz.upper_arm
    links = {cl.name: cl for cl in s.chain}
    (u_name, _), (c_name, _) = _loop_joints(robot)
    _, _, d = solve_closure(
        chain_angle(robot, u_name, q),  # the joint map and the theta offsets applied
        chain_angle(robot, c_name, q),
        ua.link.a,
        links[c_name].link.a,
        links[cz.coupler].link.a,
        links[cz.lever].link.a,
        want_derivatives=True,
    )
    upv = np.asarray(up, dtype=float)
    # link order along each body frame's path from the base, with its parent frame
    chain = [cl.name for cl in s.chain]
    parent = {name: (chain[i - 1] if i else "0") for i, name in enumerate(chain)}
    parent[ua.name] = parent[c_name]
    path = {name: chain[: i + 1] for i, name in enumerate(chain)}
    path[ua.name] = [*chain[: chain.index(c_name)], ua.name]

    def sensitivity(name: str, var: str) -> np.ndarray | float:
        """d (total angle of link `name`) / d (angle of the loop joint `var`: the upper arm's
        or the crank's link angle, the other held; a joint map's couplings do not enter)."""
        cl = ua if name == ua.name else links[name]
        if cl.source == "actuated":
            return 1.0 if name == var else 0.0
        if cl.source == "passive":
            col = 0 if name == cz.coupler else 1
            return (d["phi_u"][:, col] if var == u_name else 0.0) + (
                d["phi_c"][:, col] if var == c_name else 0.0
            )
        return 0.0

    by_joint = {c.joint: c.joint for c in columns}
    motions: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]] = {}
    for frame, var in dict.fromkeys((c.frame, by_joint[c.joint]) for c in columns):
        # d omega_f / d q_var = sum_k s_k z_k; d up.o_f / d q_var = up . sum_k s_k z_k x (o_f - p_k)
        w = np.zeros((n, 3))
        v = np.zeros((n, 3))
        o_f = fr[frame][:, :3, 3]
        for k in path[frame]:
            sk = sensitivity(k, var)
            # a float (an actuated link's 1 or 0) tested as one: np.all on a 0-d array is
            # about 30 us, and this loop runs in every regressor of every deflection
            if (sk == 0.0) if isinstance(sk, float) else np.all(np.asarray(sk) == 0.0):
                continue
            P = fr[parent[k]]
            axis = P[:, :3, 2] * np.asarray(sk)[..., None]
            w += axis
            v += _cross(axis, o_f - P[:, :3, 3])
        # -(R_f^T (up x omega)) for the moments, -(up . v) for the mass
        motions[(frame, var)] = (
            -np.einsum("nji,nj->ni", fr[frame][:, :3, :3], _cross(upv, w)),
            -(v @ upv),
        )
    Y = np.empty((n, len(columns)))
    for j, c in enumerate(columns):
        moments, mass = motions[(c.frame, by_joint[c.joint])]
        Y[:, j] = mass if c.component == "m" else moments[:, "xyz".index(c.component[1])]
    return Y


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis, `a` of b's shape or one vector (3,) for all of b (np.cross's
    axis handling, and np.broadcast_arrays, cost more than the product here)."""
    out = np.empty(b.shape)
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _select(Y: np.ndarray, rtol: float) -> list[int]:
    """Columns of Y kept in order: each not a combination of a constant and those before it."""
    n = Y.shape[0]
    Q = [np.full(n, 1.0 / np.sqrt(n))]
    kept = []
    scale = max(float(np.linalg.norm(Y, axis=0).max()), 1e-300)
    for j in range(Y.shape[1]):
        y = Y[:, j]
        norm = float(np.linalg.norm(y))
        if norm <= rtol * scale:
            continue
        r = y.copy()
        for _ in range(2):  # twice is enough (Kahan)
            B = np.stack(Q, axis=1)
            r -= B @ (B.T @ r)
        if np.linalg.norm(r) > rtol * norm:
            Q.append(r / np.linalg.norm(r))
            kept.append(j)
    return kept


@lru_cache(maxsize=8)
def gravity_model(robot: Robot, all_joints: bool = False) -> GravityModel:
    """The gravity model of a robot: all candidate columns and the selected minimal set.
    all_joints: the deflections of every actuated joint (joint 1, the wrist) too, not only the
    loop's two (the all-joint compliance option, `+joints`); a joint gravity gives no torque
    (a vertical joint 1) gets no parameter."""
    return _selected_model(
        robot, body_frames(robot), _gravity_joints(robot, all_joints), "parallelogram"
    )


def _selected_model(
    robot: Robot, frames: tuple[str, ...], joints: tuple[str, ...], kind: str
) -> GravityModel:
    """Every (joint, frame, component) candidate and, per joint, its minimal identifiable set
    and the reduction of every candidate into it (module docstring)."""
    columns = tuple(
        GravityColumn(f"K{joint}_{comp}_{frame}", joint, frame, comp)
        for joint in joints
        for frame in frames
        for comp in COMPONENTS
    )
    q = random_configurations(robot, SELECTION_POSES, np.random.default_rng(SELECTION_SEED))
    Y = (serial_regressor if kind == "serial" else regressor)(robot, columns, q)
    selected: list[str] = []
    reduction: dict[str, tuple[tuple[str, ...], np.ndarray]] = {}
    overall = max(float(np.linalg.norm(Y, axis=0).max()), 1e-300)
    for joint in joints:
        idx = [i for i, c in enumerate(columns) if c.joint == joint]
        if float(np.linalg.norm(Y[:, idx], axis=0).max()) <= 1e-9 * overall:
            kept: list[int] = []  # no gravity torque at this joint (rounding only)
        else:
            kept = [idx[k] for k in _select(Y[:, idx], SELECTION_RTOL)]
        names = tuple(columns[i].name for i in kept)
        selected += names
        A = np.column_stack([np.ones(len(q)), Y[:, kept]])
        C = np.zeros((1 + len(kept), len(columns)))  # the joint's columns in its kept ones
        C[:, idx] = np.linalg.lstsq(A, Y[:, idx], rcond=None)[0]
        C[np.abs(C) < 1e-10] = 0.0
        reduction[joint] = (names, C)
    return GravityModel(robot, columns, tuple(selected), reduction, kind=kind)


# --- a plain serial arm's statics (`serial+gravity`) -------------------------------------------


def serial_body_frames(robot: Robot) -> tuple[str, ...]:
    """A plain arm's body frames: every actuated link of its chain (a fixed link rides on the
    frame before it), from the base out; the last carries the flange, probe and payload."""
    return tuple(n for n in robot.chain if robot.link(n).joint == "actuated")


@lru_cache(maxsize=8)
def serial_gravity_model(robot: Robot) -> GravityModel:
    """The statics of a plain serial chain (`serial+gravity`): the deflection of every actuated
    joint (its link's angle) from the gravity torque of the masses on its own and every later
    body frame, over its stiffness; the candidates and their minimal identifiable set chosen as
    for Model 5 (a joint gravity gives no torque, a vertical joint 1, gets no parameter).
    CalibError for a robot with a loop (its statics is Model 5's)."""
    if robot.has_loop:
        raise CalibError(
            f"{robot.path}: robot {robot.name} has a parallelogram: the statics of its loop is "
            "parallelogram+gravity (Model 5), not a plain chain's (serial+gravity)"
        )
    frames = serial_body_frames(robot)
    return _selected_model(robot, frames, frames, "serial")


@lru_cache(maxsize=8)
def _nominal_serial(robot: Robot) -> Structure:
    from calib.robot.structure import serial_structure

    return serial_structure(robot, base=False, tool=False)


def serial_regressor(
    robot: Robot,
    columns: Sequence[GravityColumn],
    q: np.ndarray,
    up: tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> np.ndarray:
    """(N, len(columns)) deflection regressor of a plain chain at joints q (N, n_joints) from
    the nominal kinematics: link j's angle turns every frame from j on about the z axis of the
    frame before j, through its origin p, so d omega_f / d theta_j = z and d o_f / d theta_j =
    z x (o_f - p) for frames f at or after j (zero before it); then as `regressor`."""
    s = _nominal_serial(robot)
    fr = evaluate(s, q).frames
    order = [cl.name for cl in s.chain]
    before = {name: (order[i - 1] if i else "0") for i, name in enumerate(order)}
    upv = np.asarray(up, dtype=float)
    Y = np.zeros((q.shape[0], len(columns)))
    for j, c in enumerate(columns):
        if order.index(c.frame) < order.index(c.joint):
            continue  # a body before the joint does not hang from it
        P, F = fr[before[c.joint]], fr[c.frame]
        z = P[:, :3, 2]
        if c.component == "m":
            Y[:, j] = -(_cross(z, F[:, :3, 3] - P[:, :3, 3]) @ upv)
        else:
            Y[:, j] = -np.einsum("ni,ni->n", F[:, :3, "xyz".index(c.component[1])],
                                 _cross(upv, z))  # fmt: skip
    return Y
