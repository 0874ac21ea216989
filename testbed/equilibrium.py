"""Exact static equilibrium of a true robot, batched over poses.

The held joints (`testbed.model.Layout`: the Smart H4's 1, 4, 5, 6) are at their commands. The
free degrees of freedom x are the springs (the H4's joints 2 and 2', about their commanded
angles), the loop's passive joints (3', 4') and the pin slide; a plain arm has only its two
springs (shoulder and elbow) and no constraint. The
loop closure c(x) = p(frame 4' origin) - p(pin) = 0 is a hard constraint: a rigid KKT Newton

    [ -K   J^T ] [dx ]     [ f(x) + J^T lambda ]
    [  J    0  ] [dlam] = -[ c(x)              ]

with f = -qfrc_bias (gravity, at qvel = 0) - K (x - x_cmd), K the joint stiffnesses, and J the
closure Jacobian rebuilt from MuJoCo's joint axes and anchors (`xaxis`, `xanchor`). MuJoCo's own
constraints are switched off in the solver's copy of the model: MuJoCo computes the kinematics
and the gravity forces, one `mujoco.batch.Batch.forward` per iteration for all poses at once.
The constraint is solved exactly at every step (quadratic convergence in c); the force balance
converges at the rate |gravity stiffness| / K, about 1e-3 per iteration at the default physics.
A pose that does not converge raises TestbedError; it is never returned.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import mujoco.batch
import numpy as np
import numpy.typing as npt

from calib.robot.sampling import gamma_of
from calib.robot.transforms import transform_from_rt
from testbed.effects import extra_free_joints
from testbed.model import SLIDE_JOINT, TrueRobot, joint_values, layout, planar_passive
from testbed.parameters import TestbedError

CLOSURE_TOL = 1e-13  # [m]
FORCE_TOL = 1e-7  # [Nm] (or N on the slide)
MAX_ITER = 30


@dataclass(frozen=True)
class Equilibrium:
    """The static equilibrium at N commanded configurations (world = robot's nominal base).

    q: (N, 6) commanded joints [rad]; qpos: (N, nq) MuJoCo joint values at equilibrium;
    probe_T, flange_T: (N, 4, 4) [m]; deflection: (N, 2) actual minus commanded angle of
    joints 2 and 2' [rad]; passive: (N, 2) coupler and lever joint values [rad]; slide: (N,) [m];
    gravity_torque: (N, 5) MuJoCo's qfrc_bias on the free dofs (FREE_JOINTS order) at the
    equilibrium; multiplier: (N, 3) closure force [N]; closure_violation: (N,) |c| [m];
    force_residual: (N,) max |f + J^T lambda| over the free dofs; iterations: Newton steps.
    """

    q: np.ndarray
    qpos: np.ndarray
    probe_T: np.ndarray
    flange_T: np.ndarray
    deflection: np.ndarray
    passive: np.ndarray
    slide: np.ndarray
    gravity_torque: np.ndarray
    multiplier: np.ndarray
    closure_violation: np.ndarray
    force_residual: np.ndarray
    iterations: int
    # qfrc_bias at the actuated dofs (N, n) and the hinge offsets the effects applied (N, n)
    # (`testbed.effects`; zero without them)
    actuated_bias: np.ndarray | None = None
    offsets: np.ndarray | None = None


def check_configurations(true: TrueRobot, q: npt.ArrayLike, where: str = "joints") -> np.ndarray:
    """(N, 6) commanded joints [rad] within the limits and away from the singularity, or a
    TestbedError naming the first bad pose and joint."""
    robot = true.robot
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        q = q[None, :]
    if q.ndim != 2 or q.shape[1] != len(robot.joints):
        raise TestbedError(f"{where}: expected shape (N, {len(robot.joints)}), got {q.shape}")
    if not np.all(np.isfinite(q)):
        i = int(np.flatnonzero(~np.isfinite(q).all(axis=1))[0])
        raise TestbedError(f"{where}: pose {i}: joint values must be finite")
    lo, hi = robot.lower, robot.upper
    tol = 1e-9
    bad = (q < lo - tol) | (q > hi + tol)
    if bad.any():
        i, j = (int(v) for v in np.argwhere(bad)[0])
        raise TestbedError(
            f"{where}: pose {i}: {robot.joints[j]} = {math.degrees(q[i, j]):.4f} deg is outside "
            f"its limits [{math.degrees(lo[j]):.1f}, {math.degrees(hi[j]):.1f}] deg"
        )
    p = robot.parallelogram
    if p is None:
        return q
    iu = robot.joint_index(robot.link(p.upper_arm).variable or "")
    ic = robot.joint_index(robot.link(p.crank).variable or "")
    gamma = gamma_of(robot, q)
    glo, ghi = robot.gamma_limits
    near = np.abs(np.sin(gamma)) < math.sin(p.singularity_margin)
    out = (gamma < glo - tol) | (gamma > ghi + tol)
    for mask, what in ((near, "within the singularity margin"), (out, "outside the limits")):
        if mask.any():
            i = int(np.flatnonzero(mask)[0])
            raise TestbedError(
                f"{where}: pose {i}: loop angle {robot.joints[iu]} - {robot.joints[ic]} = "
                f"{math.degrees(gamma[i]):.4f} deg is {what} (limits "
                f"[{math.degrees(glo):.1f}, {math.degrees(ghi):.1f}] deg, singular at 0 and 180, "
                f"margin {math.degrees(p.singularity_margin):.1f} deg)"
            )
    return q


class EquilibriumSolver:
    """Static equilibrium of one true robot; reuses its batch between calls of the same size."""

    def __init__(self, true: TrueRobot, nthread: int = 0) -> None:
        self.true = true
        m = copy.deepcopy(true.model)
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        self.model = m
        self.nthread = nthread
        self._batch: mujoco.batch.Batch | None = None
        robot = true.robot
        lay = layout(robot)
        self.layout = lay
        slide = (SLIDE_JOINT,) if robot.has_loop else ()
        # the unknowns the effects add (compliant held joints, bending hinges), after the rest
        self.extra = extra_free_joints(true.physics.effects)
        jid = {name: m.joint(name).id for name in lay.actuated + lay.passive + slide + self.extra}
        self.jid = jid
        self.qadr = {n: int(m.jnt_qposadr[j]) for n, j in jid.items()}
        self.dadr = {n: int(m.jnt_dofadr[j]) for n, j in jid.items()}
        free = lay.free + self.extra
        held = tuple(n for n in lay.held if n not in self.extra)
        self.free_q = np.array([self.qadr[n] for n in free])
        self.free_d = np.array([self.dadr[n] for n in free])
        self.held_q = np.array([self.qadr[n] for n in held], dtype=int)
        self.held_cols = np.array([lay.actuated.index(n) for n in held], dtype=int)
        self.act_d = np.array([self.dadr[n] for n in lay.actuated])
        # extra unknowns that are actuated joints: their commands are their references
        self.extra_cols = [(k, lay.actuated.index(n)) for k, n in enumerate(self.extra)
                           if n in lay.actuated]  # fmt: skip
        self.n_base = len(lay.free)  # the extra unknowns' first column in x
        # the springs' columns of the actuated joints (the loop's upper arm and crank first)
        self.iu, self.ic = (lay.actuated.index(n) for n in lay.springs)
        K = [m.jnt_stiffness[jid[n]] for n in lay.springs]
        K = K + [0.0] * (len(lay.free) - len(K)) + [m.jnt_stiffness[jid[n]] for n in self.extra]
        self.K = np.array(K)
        self.extra_sign = self._closure_signs(m) if robot.has_loop else np.zeros((0, 2))
        self.sites = true.ids

    def _closure_signs(self, m: mujoco.MjModel) -> np.ndarray:
        """(E, 2) per extra unknown: does it move frame 4' (+1) and the pin (-1)?"""

        def ancestors(body: int) -> set[int]:
            out = set()
            while body > 0:
                out.add(body)
                body = int(m.body_parentid[body])
            return out

        a4 = ancestors(int(m.site_bodyid[self.true.ids["frame_4p_site"]]))
        ap = ancestors(int(m.site_bodyid[self.true.ids["pin_site"]]))
        bodies = [int(m.jnt_bodyid[self.jid[n]]) for n in self.extra]
        return np.array([[float(b in a4), -float(b in ap)] for b in bodies]).reshape(-1, 2)

    def _get_batch(self, n: int) -> mujoco.batch.Batch:
        if self._batch is None or self._batch.nsim != n:
            self._batch = mujoco.batch.Batch(self.model, n, nthread=self.nthread)
        return self._batch

    def solve(
        self, q: npt.ArrayLike, check: bool = True, offsets: np.ndarray | None = None
    ) -> Equilibrium:
        """Equilibrium at commanded joints q (N, 6) [rad]; offsets (N, 6) [rad] added to the
        commanded hinge values (the effects' transmission errors and backlash, which also move
        the springs' references)."""
        true = self.true
        q = check_configurations(true, q) if check else np.atleast_2d(np.asarray(q, float))
        if not true.robot.has_loop:
            return self._solve_serial(q, offsets)
        n = q.shape[0]
        m = self.model
        th_cp, th_l = planar_passive(true.robot, true.errors, q)
        v, x_cmd = self._commands(q, offsets)
        nf = len(self.free_q)
        x = x_cmd.copy()
        x[:, 2], x[:, 3] = th_cp, th_l
        b = self._get_batch(n)
        qpos = b.bind("qpos")
        bias = b.bind("qfrc_bias")
        xaxis = b.bind("xaxis")
        xanchor = b.bind("xanchor")
        site_xpos = b.bind("site_xpos")
        site_xmat = b.bind("site_xmat")
        qpos[:] = m.qpos0
        qpos[:, self.held_q] = v[:, self.held_cols]
        lam = np.zeros((n, 3))
        K = self.K
        s_pin, s_4p = self.sites["pin_site"], self.sites["frame_4p_site"]
        j = self.jid
        ju, jc, jcp, jl = self.layout.springs + self.layout.passive
        KKT = np.zeros((n, nf + 3, nf + 3))
        KKT[:, np.arange(nf), np.arange(nf)] = -K
        it = 0
        while True:
            qpos[:, self.free_q] = x
            b.forward(stage=int(mujoco.mjtStage.mjSTAGE_VEL))
            p_pin = site_xpos[:, s_pin]
            p_4p = site_xpos[:, s_4p]
            c = p_4p - p_pin
            J = np.empty((n, 3, nf))
            J[:, :, 0] = -_cross(xaxis[:, j[ju]], p_pin - xanchor[:, j[ju]])
            for col, name in ((1, jc), (2, jcp), (3, jl)):
                J[:, :, col] = _cross(xaxis[:, j[name]], p_4p - xanchor[:, j[name]])
            J[:, :, 4] = -xaxis[:, j[SLIDE_JOINT]]
            for k, name in enumerate(self.extra):  # hinges: through whichever end they move
                ax, an = xaxis[:, j[name]], xanchor[:, j[name]]
                s4, sp = self.extra_sign[k]
                J[:, :, 5 + k] = s4 * _cross(ax, p_4p - an) + sp * _cross(ax, p_pin - an)
            g = bias[:, self.free_d]
            f = -g - K * (x - x_cmd)
            r = f + np.einsum("nij,ni->nj", J, lam)
            viol = np.linalg.norm(c, axis=1)
            fres = np.abs(r).max(axis=1)
            if (viol.max() < CLOSURE_TOL and fres.max() < FORCE_TOL) or it >= MAX_ITER:
                break
            KKT[:, :nf, nf:] = np.swapaxes(J, 1, 2)
            KKT[:, nf:, :nf] = J
            rhs = -np.concatenate([r, c], axis=1)
            step = np.linalg.solve(KKT, rhs[..., None])[..., 0]
            x = x + step[:, :nf]
            lam = lam + step[:, nf:]
            it += 1
        bad = (viol >= CLOSURE_TOL) | (fres >= FORCE_TOL) | ~np.isfinite(viol)
        # The branch: a Newton step that jumped to the crossed four-bar would be a wrong pose.
        bad |= np.abs(x[:, 2] - th_cp) > 0.2
        _refuse_unconverged(
            bad, it, lambda i: f"closure {viol[i]:.3g} m, force residual {fres[i]:.3g} Nm"
        )
        return self._result(
            q, v, offsets, (qpos, bias, site_xpos, site_xmat), x, x_cmd, fres, it,
            passive=x[:, 2:4].copy(), slide=x[:, 4].copy(), multiplier=lam,
            closure_violation=viol,
        )  # fmt: skip

    def _commands(self, q: np.ndarray, offsets: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """MuJoCo's hinge values at q (the joint map applied, plus the effects' offsets) and
        the commanded values x_cmd of the free unknowns: the two springs, then the effects'
        unknowns (compliant held joints at their commands, bending hinges at 0)."""
        v = joint_values(self.true.robot, q)
        if offsets is not None:
            v = v + offsets
        x_cmd = np.zeros((q.shape[0], len(self.free_q)))
        x_cmd[:, :2] = v[:, [self.iu, self.ic]]
        for k, col in self.extra_cols:
            x_cmd[:, self.n_base + k] = v[:, col]
        return v, x_cmd

    def _result(
        self,
        q: np.ndarray,
        v: np.ndarray,
        offsets: np.ndarray | None,
        bound: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
        x: np.ndarray,
        x_cmd: np.ndarray,
        fres: np.ndarray,
        it: int,
        **loop: np.ndarray,
    ) -> Equilibrium:
        """The Equilibrium read off the batch at the solution x; `bound`: the batch's qpos,
        qfrc_bias, site_xpos and site_xmat, bound before the solve (a batch fills only the
        arrays bound before its forward pass); `loop`: the fields only a loop has (passive
        angles, slide, multipliers, closure violation)."""
        n = q.shape[0]
        qpos, bias, site_xpos, site_xmat = bound
        probe, flange = self._site_poses(site_xpos, site_xmat, n)
        return Equilibrium(
            q=q,
            qpos=np.array(qpos),
            probe_T=probe,
            flange_T=flange,
            deflection=x[:, :2] - x_cmd[:, :2],
            gravity_torque=np.array(bias[:, self.free_d]),
            force_residual=fres,
            iterations=it,
            actuated_bias=np.array(bias[:, self.act_d]),
            offsets=np.zeros_like(v) if offsets is None else offsets,
            **loop,
        )

    def _site_poses(
        self, site_xpos: np.ndarray, site_xmat: np.ndarray, n: int
    ) -> tuple[np.ndarray, np.ndarray]:
        out = []
        for name in ("probe_site", "flange_site"):
            i = self.sites[name]
            out.append(transform_from_rt(site_xmat[:, i].reshape(n, 3, 3), site_xpos[:, i]))
        return out[0], out[1]

    def _solve_serial(self, q: np.ndarray, offsets: np.ndarray | None = None) -> Equilibrium:
        """A plain arm: no loop, so no constraint; Newton on the springs' balance
        f = -qfrc_bias - K (x - x_cmd) = 0 with the springs' stiffness as the Jacobian (the
        gravity torques' own derivative, |dg/dx| / K, sets the rate, as for the loop). x: the
        two springs, then the effects' unknowns (compliant held joints about their commands,
        bending hinges about 0)."""
        n = q.shape[0]
        m = self.model
        v, x_cmd = self._commands(q, offsets)
        x = x_cmd.copy()
        b = self._get_batch(n)
        qpos = b.bind("qpos")
        bias = b.bind("qfrc_bias")
        site_xpos = b.bind("site_xpos")
        site_xmat = b.bind("site_xmat")
        qpos[:] = m.qpos0
        qpos[:, self.held_q] = v[:, self.held_cols]
        K = self.K
        it = 0
        while True:
            qpos[:, self.free_q] = x
            b.forward(stage=int(mujoco.mjtStage.mjSTAGE_VEL))
            g = bias[:, self.free_d]
            f = -g - K * (x - x_cmd)
            fres = np.abs(f).max(axis=1)
            if fres.max() < FORCE_TOL or it >= MAX_ITER:
                break
            x = x + f / K
            it += 1
        bad = (fres >= FORCE_TOL) | ~np.isfinite(fres)
        _refuse_unconverged(bad, it, lambda i: f"force residual {fres[i]:.3g} Nm")
        return self._result(
            q, v, offsets, (qpos, bias, site_xpos, site_xmat), x, x_cmd, fres, it,
            passive=np.zeros((n, 0)), slide=np.zeros(n), multiplier=np.zeros((n, 0)),
            closure_violation=np.zeros(n),
        )  # fmt: skip


def _refuse_unconverged(bad: np.ndarray, it: int, residuals: Callable[[int], str]) -> None:
    """TestbedError naming the first pose of `bad` (its residuals) and how many more."""
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise TestbedError(
            f"equilibrium did not converge at pose {i} after {it} iterations ({residuals(i)})"
            + (f"; {int(bad.sum()) - 1} more poses too" if bad.sum() > 1 else "")
        )


def concatenate(n: int, parts: list[tuple[np.ndarray, Equilibrium]]) -> Equilibrium:
    """One Equilibrium of n poses from solves of subsets (row indices, result) of them (the
    thermal growth's robots, one per time stamp)."""
    first = parts[0][1]
    out: dict[str, object] = {}
    for f in dataclasses.fields(Equilibrium):
        if f.name == "iterations":
            out[f.name] = max(e.iterations for _, e in parts)
            continue
        v0 = getattr(first, f.name)
        if v0 is None:
            out[f.name] = None
            continue
        arr = np.empty((n, *np.shape(v0)[1:]), dtype=np.asarray(v0).dtype)
        for idx, e in parts:
            arr[idx] = getattr(e, f.name)
        out[f.name] = arr
    return Equilibrium(**out)  # type: ignore[arg-type]


def solve_equilibrium(true: TrueRobot, q: npt.ArrayLike, nthread: int = 0) -> Equilibrium:
    """Static equilibrium of `true` at commanded joints q (N, 6) [rad]; see Equilibrium."""
    return EquilibriumSolver(true, nthread=nthread).solve(q)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of (N, 3) rows: np.cross's own formula without its axis handling, which cost twice
    the product at the equilibrium's sizes (each Newton iteration takes six; every simulated
    campaign solves its equilibrium)."""
    out = np.empty(b.shape)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out
