"""A forward model of the robot written apart from calib, as an oracle for the tests.

It reads the description TOML with tomllib (not `calib.robot.description`), builds every link with
plain 4x4 products of elementary transforms written here (not `calib.robot.transforms`), one pose at
a time, and solves the paper's planar four-bar by the law of cosines, choosing the assembly
branch by closeness to the nominal parallelogram (not by calib's sign rule). If calib's Eq. 7,
base (Eq. 21), tool frame (Sec. 2.4), serial virtual joint (Eq. 3), compliance (Eq. 23-25) or
closure were wrong, calib and this model would disagree.

Speed does not matter here: tests use it on tens of poses.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROBOTS = Path(__file__).resolve().parent.parent / "calib" / "robots"


def rot_z(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)


def rot_x(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]], dtype=float)


def rot_y(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]], dtype=float)


def trans(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [x, y, z]
    return T


def link(theta: float, d: float, a: float, alpha: float, beta: float = 0.0) -> np.ndarray:
    """Eq. 7 of the paper: Rot(z, theta) Tran(z, d) Tran(x, a) Rot(x, alpha) Rot(y, beta)."""
    return rot_z(theta) @ trans(z=d) @ trans(x=a) @ rot_x(alpha) @ rot_y(beta)


def base(a: float, b: float, alpha: float, beta: float, theta: float, d: float) -> np.ndarray:
    """Eq. 21: Tran(x, a0) Tran(y, b0) Rot(x, alpha0) Rot(y, beta0) Rot(z, theta0) Tran(z, d0)."""
    return trans(x=a) @ trans(y=b) @ rot_x(alpha) @ rot_y(beta) @ rot_z(theta) @ trans(z=d)


@dataclass
class HandRobot:
    """The raw tables of a description TOML, angles converted from degrees here."""

    data: dict

    @classmethod
    def load(cls, name: str = "smart_h4") -> HandRobot:
        return cls.from_text((ROBOTS / f"{name}.toml").read_text())

    @classmethod
    def from_text(cls, text: str) -> HandRobot:
        return cls(tomllib.loads(text))

    @property
    def joints(self) -> list[str]:
        return list(self.data["robot"]["joints"])

    @property
    def chain(self) -> list[str]:
        return list(self.data["robot"]["chain"])

    def table(self, name: str) -> dict:
        for t in self.data["links"]:
            if t["name"] == name:
                return t
        raise KeyError(name)

    def nominal(self, name: str, kind: str) -> float:
        t = self.table(name)
        if kind in ("theta", "alpha", "beta"):
            return math.radians(t.get(f"{kind}_deg", 0.0))
        return float(t.get(f"{kind}_m", 0.0))

    def mapped(self, variable: str, qv: dict[str, float]) -> float:
        """The chain angle [rad] the controller's joint `variable` drives, before the link's
        theta: `sign * q + offset + sum(coupling_k * q_k)` of its [joint_map] entry, the
        joint value itself without one (read from the TOML here, not calib's JointMap)."""
        m = self.data.get("joint_map", {}).get(variable, {})
        out = m.get("sign", 1) * qv[variable] + math.radians(m.get("offset_deg", 0.0))
        for other, k in m.get("coupling", {}).items():
            out += k * qv[other]
        return float(out)

    @property
    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        lim = self.data["limits"]
        lo = np.radians([lim[j][0] for j in self.joints])
        hi = np.radians([lim[j][1] for j in self.joints])
        return lo, hi

    @property
    def gamma_limits(self) -> tuple[float, float]:
        g = self.data["limits"]["gamma"]
        return math.radians(g[0]), math.radians(g[1])

    def configurations(self, n: int, seed: int) -> np.ndarray:
        """n configurations [rad] uniform in the joint limits with the loop angle q_upper -
        q_crank inside its limits (rejection sampling written here, not calib's)."""
        rng = np.random.default_rng(seed)
        lo, hi = self.limits
        p = self.data["parallelogram"]
        iu = self.joints.index(self.table(p["upper_arm"])["variable"])
        ic = self.joints.index(self.table(p["crank"])["variable"])
        glo, ghi = self.gamma_limits
        out: list[np.ndarray] = []
        while len(out) < n:
            q = rng.uniform(lo, hi)
            if glo + 0.02 < q[iu] - q[ic] < ghi - 0.02:
                out.append(q)
        return np.array(out)


def planar_passive(phi_u: float, phi_c: float, a_u: float, a_c: float, a_cp: float, a_l: float):
    """The four-bar in the loop plane: crank (a_c at absolute angle phi_c) and upper arm (a_u
    at phi_u) from the common axis; the coupler (a_cp) from the crank's end meets the lever
    (a_l) that ends at the upper arm's end. Law of cosines; of the two assemblies, the one
    whose coupler is closer to parallel with the upper arm (the nominal parallelogram).
    Returns the DH angles (coupler relative to crank, lever relative to coupler)."""
    P = a_c * np.array([math.cos(phi_c), math.sin(phi_c)])
    Q = a_u * np.array([math.cos(phi_u), math.sin(phi_u)])
    D = Q - P
    L = math.hypot(*D)
    half = math.acos((L**2 + a_cp**2 - a_l**2) / (2 * L * a_cp))
    best = None
    for sign in (1.0, -1.0):
        psi3 = math.atan2(D[1], D[0]) + sign * half
        off = abs(math.remainder(psi3 - phi_u, 2 * math.pi))
        if best is None or off < best[0]:
            best = (off, psi3)
    assert best is not None
    psi3 = best[1]
    E = Q - (P + a_cp * np.array([math.cos(psi3), math.sin(psi3)]))
    psi4 = math.atan2(E[1], E[0])
    return psi3 - phi_c, psi4 - psi3


def forward(
    hand: HandRobot,
    q: np.ndarray,
    errors: dict[str, float] | None = None,
    *,
    serial: bool = False,
    base_T: np.ndarray | None = None,
    tool_T: np.ndarray | None = None,
    tool: bool = True,
) -> np.ndarray:
    """Probe poses (N, 4, 4): base_T BASE(errors) [chain] tool_T, for configurations q (N, 6).

    Parallelogram structure (serial=False): branch 1-2'-3'-4'-3-4-5-6(-7), passive angles from
    `planar_passive`, compliance G1 cos(theta_2) on joint 2 and G2 cos(theta_2') +
    G3 sin(theta_2') on joint 2' (Eq. 23-25). Serial structure (Eq. 3): 1-2-3v-4-5-6(-7) with the
    virtual joint angle pi + q_crank - q_upper + theta_forearm. errors: deviations by name (SI).
    tool: with the virtual frame 7 of Sec. 2.4 (frame 6 gets alpha_6 of [tool_frame]).
    """
    e = errors or {}
    base_T = np.eye(4) if base_T is None else base_T
    tool_T = np.eye(4) if tool_T is None else tool_T
    para = hand.data["parallelogram"]
    up, cr, cp, lv = para["upper_arm"], para["crank"], para["coupler"], para["lever"]
    chain = hand.chain
    forearm = chain[chain.index(lv) + 1]
    last = chain[-1]
    tf = hand.data["tool_frame"]

    def val(name: str, kind: str) -> float:
        if name == "7":
            nominal = math.radians(tf.get(f"{kind}_deg", 0.0)) if kind in (
                "theta", "alpha", "beta"
            ) else float(tf.get(f"{kind}_m", 0.0))  # fmt: skip
        elif name == last and kind == "alpha" and tool:
            nominal = math.radians(tf["alpha_6_deg"])
        else:
            nominal = hand.nominal(name, kind)
        return nominal + e.get(f"{kind}_{name}", 0.0)

    def T(name: str, theta: float) -> np.ndarray:
        return link(theta, val(name, "d"), val(name, "a"), val(name, "alpha"), val(name, "beta"))

    out = []
    for qi in np.atleast_2d(q):
        qv = dict(zip(hand.joints, qi, strict=True))

        def actuated(name: str, qv: dict[str, float] = qv) -> float:
            return hand.nominal(name, "theta") + hand.mapped(hand.table(name)["variable"], qv)

        F = base_T @ base(
            *(e.get(f"{k}_0", 0.0) for k in ("a", "b", "alpha", "beta", "theta", "d"))
        )
        names = list(chain) + (["7"] if tool else [])
        if serial:
            th_up = actuated(up)
            th_v = math.pi + actuated(cr) - th_up + hand.nominal(forearm, "theta")
            th_up_total = th_up + e.get(f"theta_{up}", 0.0) + e.get("G1", 0.0) * math.cos(th_up)
            # Model 3: G2 cos + G3 sin of the forearm's absolute angle theta_2 + theta_3v
            absolute = th_up + th_v
            th_v_total = (
                th_v + e.get(f"theta_{forearm}", 0.0)
                + e.get("G2", 0.0) * math.cos(absolute) + e.get("G3", 0.0) * math.sin(absolute)
            )  # fmt: skip
            seq = [(names[0], None), (up, th_up_total), (forearm, th_v_total)]
            seq += [(n, None) for n in names[names.index(forearm) + 1 :]]
        else:
            th_u = actuated(up)
            th_c = actuated(cr)
            phi_u = th_u + e.get(f"theta_{up}", 0.0) + e.get("G1", 0.0) * math.cos(th_u)
            phi_c = (
                th_c + e.get(f"theta_{cr}", 0.0)
                + e.get("G2", 0.0) * math.cos(th_c) + e.get("G3", 0.0) * math.sin(th_c)
            )  # fmt: skip
            th_cp, th_l = planar_passive(
                phi_u, phi_c, val(up, "a"), val(cr, "a"), val(cp, "a"), val(lv, "a")
            )
            fixed = {cr: phi_c, cp: th_cp, lv: th_l}
            seq = [(n, fixed.get(n)) for n in names]
        for name, theta in seq:
            if theta is None:
                if name == "7" or hand.table(name)["joint"] == "fixed":
                    theta = (0.0 if name == "7" else hand.nominal(name, "theta")) + e.get(
                        f"theta_{name}", 0.0
                    )
                    if name == "7":
                        theta += math.radians(tf.get("theta_deg", 0.0))
                else:
                    theta = actuated(name) + e.get(f"theta_{name}", 0.0)
            F = F @ T(name, theta)
        out.append(F @ tool_T)
    return np.array(out)
