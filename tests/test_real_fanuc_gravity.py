"""serial+gravity on the real FANUC R-2000iC/165F campaign (docs/real-data/fanuc-boby-klimchik.md)
against an independent reference fit written here, fold by fold.

The reference: the ROS-Industrial URDF's chain (tests/data/fanuc_r2000ic165f.urdf, read with
ElementTree; fanuc_driver's URDF joint_3 = J3 + J2), a redundant error model of its own (a
small rotation and translation at every joint's origin: 36, the tracker-from-base transform:
6, the three SMRs in link_6: 9), and the gravity deflection of every URDF joint 2-6 written by
hand from the frames: the torque at joint j of a first mass moment on link f >= j is
-(up x a_j) . (R_f e_c), for the two local axes e_c across link f's own joint axis (a moment
along it is one of the link before). No calib code: scipy's Levenberg-Marquardt
(least_squares, method "lm") after a Kabsch registration. The data (no licence, not in this
repository) are used where a copy is on the machine; the test skips otherwise."""

from __future__ import annotations

import csv
import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.optimize import least_squares

from calib.cli import main
from tests.test_real_fanuc import URDF, _convert, _real_source

_JOINTS = {j.get("name"): j for j in ET.parse(URDF).getroot().iter("joint")}
ORIGINS = np.array(
    [
        [float(v) for v in _JOINTS[f"joint_{k}"].find("origin").get("xyz").split()]
        for k in range(1, 7)
    ]
)
AXES = np.array(
    [[float(v) for v in _JOINTS[f"joint_{k}"].find("axis").get("xyz").split()] for k in range(1, 7)]
)


def rod(axis, ang):  # (N,3) or (3,), (N,) -> (N,3,3)
    axis = np.broadcast_to(axis, ang.shape + (3,))
    K = np.zeros(ang.shape + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -axis[..., 2], axis[..., 1], -axis[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    s, c = np.sin(ang)[..., None, None], np.cos(ang)[..., None, None]
    return np.eye(3) + s * K + (1 - c) * K @ K


def small(w):  # rotation vector (3,) -> (3,3)
    n = np.linalg.norm(w)
    return np.eye(3) if n == 0 else rod(w / n, np.array(n))


def fk(q, dr=None, dt=None, dq=None):
    """Frames R (N, 6, 3, 3), origins o (N, 6, 3) and joint axes a (N, 6, 3) of links 1-6 in
    base_link at URDF joints q (N, 6), with the errors (dr, dt: (6, 3)) and deflections dq."""
    n = len(q)
    R = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    o = np.zeros((n, 3))
    Rs, os_, axes = [], [], []
    for k in range(6):
        t = ORIGINS[k] + (0 if dt is None else dt[k])
        o = o + R @ t
        if dr is not None:
            R = R @ small(dr[k])
        axes.append(R @ AXES[k])
        ang = q[:, k] + (0 if dq is None else dq[:, k])
        R = R @ rod(AXES[k], ang)
        Rs.append(R)
        os_.append(o)
    return np.stack(Rs, 1), np.stack(os_, 1), np.stack(axes, 1)


def perp(axis):
    i = int(np.argmax(np.abs(axis)))
    return [e for e in range(3) if e != i]


def gravity_columns(q):
    """(N, 6, P): deflection of each URDF joint per unit parameter; P = 30 pairs (j, f, c)."""
    R, _, a = fk(q)
    up = np.array([0.0, 0.0, 1.0])
    cols = []
    for j in range(1, 6):
        for f in range(j, 6):
            for c in perp(AXES[f]):
                col = np.zeros((len(q), 6))
                col[:, j] = -np.einsum("ni,ni->n", np.cross(up, a[:, j]), R[:, f, :, c])
                cols.append(col)
    return np.stack(cols, -1)


def read(path):
    rows = list(csv.DictReader(open(path)))
    q = np.radians([[float(r[f"q{k}_deg"]) for k in range(1, 7)] for r in rows])
    q[:, 2] += q[:, 1]  # fanuc_driver: URDF joint_3 = J3 + J2
    p = np.array([[float(r[c]) for c in ("x_mm", "y_mm", "z_mm")] for r in rows]) * 1e-3
    smr = np.array([int(r["target"][3:]) - 1 for r in rows])
    cfg = [r["pose_id"] for r in rows]
    return q, p, smr, cfg


def unpack(x):
    dr = x[:18].reshape(6, 3)
    dt = x[18:36].reshape(6, 3)
    bw, bt = x[36:39], x[39:42]
    s = x[42:51].reshape(3, 3)
    g = x[51:]
    return dr, dt, bw, bt, s, g


def predict(x, q, smr, G, base0):
    dr, dt, bw, bt, s, g = unpack(x)
    dq = G @ g
    R, o, _ = fk(q, dr, dt, dq)
    pt = np.einsum("nij,nj->ni", R[:, 5], s[smr]) + o[:, 5]
    Rb = base0[0] @ small(bw)
    return pt @ Rb.T + base0[1] + bt


def kabsch(P, Q):
    pc, qc = P.mean(0), Q.mean(0)
    U, _, Vt = np.linalg.svd((P - pc).T @ (Q - qc))
    D = np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ U.T))])
    Rm = Vt.T @ D @ U.T
    return Rm, qc - Rm @ pc


def fit(q, p, smr, gravity=True):
    """The reference's fit: base and SMRs first, then every parameter."""
    G = gravity_columns(q) if gravity else np.zeros((len(q), 6, 0))
    _, o, _ = fk(q)
    base0 = kabsch(o[:, 5], p)
    nx = 51 + G.shape[-1]
    # frames first (base, SMRs), then everything
    mask = np.zeros(nx, bool)
    mask[36:51] = True
    x = np.zeros(nx)

    def xs_full(xs):
        y = x.copy()
        y[mask] = xs
        return y

    r1 = least_squares(
        lambda xs: (predict(xs_full(xs), q, smr, G, base0) - p).ravel(), x[mask], method="lm"
    )
    x = xs_full(r1.x)
    r2 = least_squares(
        lambda xx: (predict(xx, q, smr, G, base0) - p).ravel(), x, method="lm", x_scale="jac"
    )
    return r2.x, G, base0, r2


FOLDS = 3  # in file order: configuration i held out in fold i mod 3


@pytest.mark.slow
def test_serial_gravity_equals_the_reference_fold_by_fold(tmp_path, capsys):
    """`h4 crossvalidate --model serial+gravity --folds 3 --in-order` on the real campaign and
    the reference fit on the same folds: every fold's held-out mean position error agrees
    within 0.02 mm and h4's pooled one is at most the reference's (+2 %), and below
    serial+compliance's on the same folds. (Leave one out, measured: 0.1944 mm h4, 0.1938
    the reference, per fold within 0.013 mm, median 0.0014: the two fits differ only along
    the directions the sweeps determine poorly.) Catches an h4 fit that stops short of the
    optimum, a gravity regressor that spans less (or other torques) than the arm's statics,
    and a held-out prediction that drops the deflections."""
    data = tmp_path / "fanuc.csv"
    assert _convert(_real_source(tmp_path), data).returncode == 0
    capsys.readouterr()
    cmd = ["crossvalidate", str(data), "--robot", "fanuc_r2000ic165f", "--folds", str(FOLDS),
           "--in-order", "--json", "--model", "serial+compliance,serial+gravity"]  # fmt: skip
    assert main(cmd) in (0, 3)
    d = json.loads(capsys.readouterr().out)
    h4 = {cv["model"]: [f["held_out"]["position_mm"]["mean"] for f in cv["fold_results"]]
          for cv in d["crossvalidations"]}  # fmt: skip
    q, p, smr, cfg = read(str(data))
    names = list(dict.fromkeys(cfg))
    fold_of = {n: i % FOLDS for i, n in enumerate(names)}
    folds = np.array([fold_of[c] for c in cfg])
    ref = []
    for f in range(FOLDS):
        tr, te = folds != f, folds == f
        x, _, b0, r = fit(q[tr], p[tr], smr[tr])
        assert r.success
        e = np.linalg.norm(predict(x, q[te], smr[te], gravity_columns(q[te]), b0) - p[te], axis=1)
        ref.append(float(e.mean()) * 1e3)
    # measured: h4 0.247, 0.177, 0.207; the reference 0.249, 0.190, 0.209 mm
    np.testing.assert_allclose(h4["serial+gravity"], ref, rtol=0, atol=0.02)
    assert np.mean(h4["serial+gravity"]) <= 1.02 * np.mean(ref)
    assert np.mean(h4["serial+gravity"]) < np.mean(h4["serial+compliance"])
