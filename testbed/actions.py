"""The action of `H4Calibration-v0`: a Box [-1, 1]^n mapped onto the configurations that can be
measured, so that an action drawn at random is mostly one the environment accepts.

Each action coordinate is a fraction u = (a + 1) / 2 in [0, 1] of one joint's range, n the
robot's number of joints (any description: a parallelogram robot or a plain serial arm):

- the shoulder (the loop's upper arm, or a plain arm's first weight-carrying joint,
  `calib.robot.structure.weight_carrying_links`): by a warped cumulative distribution over its
  interval (a loop robot's: the part of its limits where some crank angle closes the loop
  within the loop-angle and crank limits) whose density is 1 where some base angle makes the
  probe seen (below) and `floor` elsewhere;
- a loop robot's crank, through the loop angle gamma (`calib.robot.sampling.gamma_of`: the
  upper arm's chain angle minus the crank's, the joint map's couplings and offsets included):
  linearly over the loop angles inside robot.gamma_limits that keep the crank within its own
  limits at this upper-arm angle (the loop-angle limits are built into the parameterisation:
  no action gives a configuration outside them);
- the base joint (the first joint of the chain, a rotation about the base z axis): by a
  warped cumulative distribution over its limits whose density is 1 where the probe (nominal
  kinematics) faces the tracker within the facing angle and is above the minimum height, and
  `floor` elsewhere, so that most of the action's range lands where the tracker sees the
  probe while every angle in the limits stays reachable (the map is a bijection);
- every other joint: linearly over its limits.

The map is computed from the nominal model and the tracker position (what the user knows);
the environment still checks every configuration, so an action that lands where the true
robot is not measurable is refused as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calib.errors import CalibError
from calib.fit.models import Model
from calib.robot.description import Robot
from calib.robot.sampling import crank_for_gamma, gamma_of
from calib.robot.structure import weight_carrying_links

GRID_DEG = 1.0  # resolution of the base joint's facing map [deg]
UPPER_GRID_DEG = 2.0  # resolution of the upper arm's map [deg]
EXISTS_GRID_DEG = 4.0  # base angles tried for "some base angle makes the probe seen" [deg]
CHUNK = 4096  # poses per block of the facing test (bounds its memory)
FLOOR = 0.02  # density of the base joint's map where the probe would not be seen
EDGE = 1e-9  # [rad] kept from the loop-angle and crank limits (refusal compares at 1e-12)


@dataclass(frozen=True)
class ActionMap:
    """Actions (N, n) in [-1, 1] <-> configurations (N, n) [rad] (module docstring).

    model: evaluates the nominal probe poses (parameters at 0) with tool_T; tracker_position:
    base frame [m]; facing_deg and min_height [m] as `calib.design.criteria.facing`."""

    robot: Robot
    model: Model
    tool_T: np.ndarray
    tracker_position: np.ndarray
    facing_deg: float = 60.0
    min_height: float | None = None
    floor: float = FLOOR

    def __post_init__(self) -> None:
        if not 0 < self.floor <= 1:
            raise CalibError(f"action map: floor must be in (0, 1], got {self.floor!r}")

    # -- joints of the loop and the shoulder ----------------------------------------------------

    @property
    def _shoulder(self) -> int:
        """Index of the warped shoulder joint: the loop's upper arm, else the plain chain's
        first weight-carrying link's joint."""
        r = self.robot
        name = r.loop.upper_arm if r.has_loop else weight_carrying_links(r)[0]
        v = r.link(name).variable
        assert v is not None
        return r.joint_index(v)

    @property
    def _loop(self) -> tuple[int, int, float, float]:
        """(upper-arm index, crank index, off, slope): at loop angle gamma the crank's joint is
        slope * q_upper + off - gamma (`crank_for_gamma`): slope 1 for a crank driven by its
        own joint alone (the H4's q2p), 0 for one whose joint map adds the upper arm's (the
        IRB 4400's q3 = crank - upper arm). CalibError for a joint map coupling the loop's
        joints to others."""
        r = self.robot
        up, cr = r.link(r.loop.upper_arm), r.link(r.loop.crank)
        assert up.variable is not None and cr.variable is not None
        iu, ic = r.joint_index(up.variable), r.joint_index(cr.variable)
        (cu, ou), (cc, oc) = r.drive(up.variable), r.drive(cr.variable)
        if any(c for k, c in enumerate(cu) if k != iu) or any(
            c for k, c in enumerate(cc) if k not in (iu, ic)
        ):
            raise CalibError(
                f"action map of robot {r.name}: the loop's upper arm and crank may be driven by "
                "their own joints (and the crank by the upper arm's) only"
            )
        return iu, ic, ou + up.theta - oc - cr.theta, cu[iu] - cc[iu]

    def _gamma_range(self) -> tuple[float, float]:
        """The loop angles at which some upper-arm angle keeps both joints within limits."""
        iu, ic, off, slope = self._loop
        lo, hi = self.robot.lower, self.robot.upper
        glo, ghi = self.robot.gamma_limits
        su = sorted((slope * lo[iu], slope * hi[iu]))
        a = max(glo, su[0] - hi[ic] + off) + EDGE
        b = min(ghi, su[1] - lo[ic] + off) - EDGE
        if a > b:
            raise CalibError(
                f"robot {self.robot.name}: no loop angle within its limits closes the loop "
                "within the upper-arm and crank limits"
            )
        return a, b

    def _upper_range(self, gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N,) upper-arm interval at each loop angle: its limits and the crank's."""
        iu, ic, off, slope = self._loop
        lo, hi = self.robot.lower, self.robot.upper
        if slope == 0.0:  # the crank's joint is off - gamma whatever the upper arm's
            n = np.shape(gamma)
            return np.full(n, lo[iu] + EDGE), np.full(n, hi[iu] - EDGE)
        # lo_c <= slope * q_u + off - gamma <= hi_c
        ends = np.sort([(lo[ic] - off + gamma) / slope, (hi[ic] - off + gamma) / slope], axis=0)
        a = np.maximum(lo[iu], ends[0]) + EDGE
        b = np.minimum(hi[iu], ends[1]) - EDGE
        return a, np.maximum(a, b)

    def _shoulder_range(self, q: np.ndarray, gamma: np.ndarray | None) -> tuple[np.ndarray, ...]:
        """(N,) shoulder interval of each configuration: at its loop angle for a loop robot
        (`_upper_range`), else the joint's limits."""
        if gamma is not None:
            return self._upper_range(gamma)
        i = self._shoulder
        n = q.shape[0]
        return np.full(n, self.robot.lower[i]), np.full(n, self.robot.upper[i])

    @property
    def _base(self) -> int | None:
        """Index of the base joint (first link of the chain, actuated, driven by its own joint
        alone through the joint map), or None (no warp then)."""
        v = self.robot.link(self.robot.chain[0]).variable
        if v is None:
            return None
        i = self.robot.joint_index(v)
        coeffs = self.robot.drive(v)[0]
        return i if all(c == 0.0 for k, c in enumerate(coeffs) if k != i) else None

    @property
    def _base_sign(self) -> float:
        """How the base link turns with its joint (the joint map's sign: +1 or -1)."""
        ib = self._base
        assert ib is not None
        return float(self.robot.drive(self.robot.joints[ib])[0][ib])

    # -- where the probe is seen ----------------------------------------------------------------

    def _probe(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nominal probe positions and facing directions (z axes), (N, 3) each."""
        x0 = np.zeros(len(self.model.parameters))
        T = self.model.evaluate(q, x0, tool_T=self.tool_T).poses
        return T[:, :3, 3], T[:, :3, 2]

    def _base_grid(self, step_deg: float = GRID_DEG) -> np.ndarray:
        ib = self._base
        assert ib is not None
        lo, hi = self.robot.lower[ib], self.robot.upper[ib]
        return np.linspace(lo, hi, max(math.ceil(math.degrees(hi - lo) / step_deg) + 1, 2))

    def _seen(self, p: np.ndarray, d: np.ndarray, rel: np.ndarray) -> np.ndarray:
        """(N, G) whether the probe at p, d (N, 3), turned by rel (N, G) [rad] about the base
        z axis, faces the tracker and is above the minimum height."""
        c, s = np.cos(rel), np.sin(rel)
        t = np.asarray(self.tracker_position, float)
        # the line of sight in the unturned frame: Rz(-rel) t - p
        los = np.stack(
            [
                c * t[0] + s * t[1] - p[:, :1],
                -s * t[0] + c * t[1] - p[:, 1:2],
                np.broadcast_to(t[2] - p[:, 2:3], rel.shape),
            ]
        )
        cosang = np.einsum("kng,nk->ng", los, d) / np.linalg.norm(los, axis=0)
        ok = cosang > math.cos(math.radians(self.facing_deg))
        if self.min_height is not None:
            ok &= (p[:, 2] > self.min_height)[:, None]
        return np.asarray(ok)

    def _cdf(self, ok: np.ndarray, grid: np.ndarray) -> np.ndarray:
        """(N, G) warped CDF over grid (N, G) or (G,): density 1 on cells whose ends are both
        ok, `floor` elsewhere."""
        g = np.broadcast_to(grid, ok.shape)
        density = np.where(ok[:, 1:] & ok[:, :-1], 1.0, self.floor) * np.diff(g, axis=1)
        cdf = np.concatenate([np.zeros((ok.shape[0], 1)), np.cumsum(density, axis=1)], axis=1)
        return cdf / cdf[:, -1:]

    def _base_cdf(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The base joint's grid (G,) and warped CDF (N, G) at each configuration's other
        joints: the probe at base angle phi is Rz(phi - q_b) times its pose at q_b."""
        ib = self._base
        assert ib is not None
        grid = self._base_grid()
        p, d = self._probe(q)
        rel = self._base_sign * (grid[None, :] - q[:, ib : ib + 1])
        return grid, self._cdf(self._seen(p, d, rel), grid)

    def _upper_cdf(self, q: np.ndarray, gamma: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """The shoulder grid (N, S) within each configuration's interval (at its loop angle
        where there is a loop: the crank follows), and the warped CDF (N, S): density 1 where
        some base angle makes the probe seen."""
        iu = self._shoulder
        a, b = self._shoulder_range(q, gamma)
        S = max(math.ceil(math.degrees(float(np.max(b - a))) / UPPER_GRID_DEG) + 1, 2)
        grid = a[:, None] + np.linspace(0.0, 1.0, S)[None, :] * (b - a)[:, None]
        qs = np.repeat(q, S, axis=0)
        qs[:, iu] = grid.ravel()
        if gamma is not None:
            crank_for_gamma(self.robot, qs, np.repeat(gamma, S))
        p, d = self._probe(qs)
        ib = self._base
        if ib is None:
            ok = self._seen(p, d, np.zeros((qs.shape[0], 1)))[:, 0]
        else:
            base = self._base_grid(EXISTS_GRID_DEG)
            ok = np.concatenate(
                [
                    self._seen(
                        p[i : i + CHUNK],
                        d[i : i + CHUNK],
                        self._base_sign * (base - qs[i : i + CHUNK, ib, None]),
                    ).any(axis=1)
                    for i in range(0, qs.shape[0], CHUNK)
                ]
            )
        return grid, self._cdf(ok.reshape(-1, S), grid)

    # -- the map --------------------------------------------------------------------------------

    def _rows(self, x: np.ndarray) -> np.ndarray:
        """x as (N, n) floats, n = the robot's number of joints; CalibError otherwise."""
        a = np.atleast_2d(np.asarray(x, dtype=float))
        n = len(self.robot.joints)
        if a.ndim != 2 or a.shape[1] != n:
            raise CalibError(
                f"action map of robot {self.robot.name}: expected (N, {n}) values (one per "
                f"joint), got shape {np.shape(x)}"
            )
        return a.copy()

    def q_of_action(self, action: np.ndarray) -> np.ndarray:
        """Joint values (N, n) [rad] of actions (N, n) (clipped to [-1, 1])."""
        u = 0.5 * (np.clip(self._rows(action), -1.0, 1.0) + 1.0)
        lo, hi = self.robot.lower, self.robot.upper
        q = lo + u * (hi - lo)
        iu = self._shoulder
        gamma = None
        if self.robot.has_loop:
            _, ic, _, _ = self._loop
            ga, gb = self._gamma_range()
            gamma = ga + u[:, ic] * (gb - ga)
        grid, cdf = self._upper_cdf(q, gamma)
        q[:, iu] = [np.interp(ui, ci, gi) for ui, ci, gi in zip(u[:, iu], cdf, grid)]
        if gamma is not None:
            crank_for_gamma(self.robot, q, gamma)
        ib = self._base
        if ib is not None:
            bgrid, bcdf = self._base_cdf(q)
            q[:, ib] = [np.interp(ui, ci, bgrid) for ui, ci in zip(u[:, ib], bcdf)]
        return q

    def action_of_q(self, q: np.ndarray) -> np.ndarray:
        """The actions (N, n) that command configurations q (N, n) [rad]; where q is outside
        what the map reaches (beyond the joint or loop-angle limits) the nearest one's."""
        lo, hi = self.robot.lower, self.robot.upper
        q = np.clip(self._rows(q), lo, hi)
        iu = self._shoulder
        gamma = None
        if self.robot.has_loop:
            _, ic, _, _ = self._loop
            ga, gb = self._gamma_range()
            gamma = np.clip(gamma_of(self.robot, q), ga, gb)
            ua, ub = self._upper_range(gamma)
            q[:, iu] = np.clip(q[:, iu], ua, ub)
            crank_for_gamma(self.robot, q, gamma)
        u = (q - lo) / (hi - lo)
        if gamma is not None:
            u[:, ic] = (gamma - ga) / (gb - ga)
        grid, cdf = self._upper_cdf(q, gamma)
        u[:, iu] = [np.interp(qi, gi, ci) for qi, gi, ci in zip(q[:, iu], grid, cdf)]
        ib = self._base
        if ib is not None:
            bgrid, bcdf = self._base_cdf(q)
            u[:, ib] = [np.interp(qi, bgrid, ci) for qi, ci in zip(q[:, ib], bcdf)]
        return np.clip(2.0 * u - 1.0, -1.0, 1.0)
