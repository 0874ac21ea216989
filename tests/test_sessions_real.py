"""`--register` on real measurements (issue 30): Boby & Klimchik's FANUC R-2000iC/165F campaign
(three SMRs, 36 configurations; read only where a copy is on the machine, see
tests/test_real_fanuc.py), its tracker frame moved by a rigid motion chosen here. The oracles:
that motion itself (the registered base must be it, the statistics those of the file where it
was measured), and an independent fit of the base and the three offsets by scipy's
least_squares, written here (quaternion-free: a rotation vector by Rodrigues' formula)."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from calib.cli import main
from calib.data.dataset import read_dataset
from calib.fit.calibration import load_calibration
from tests.test_real_fanuc import _convert, _real_source

ROBOT = "fanuc_r2000ic165f"


def _rot(w: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(w))
    if th == 0:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


MOVE_R = _rot(np.radians(25.0) * np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81]))
MOVE_T = np.array([1.5, -2.0, 0.3])  # [m]: the tracker set up 2.5 m away and turned 25 deg


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    d = tmp_path_factory.mktemp("real")
    data = d / "fanuc.csv"
    assert _convert(_real_source(d), data).returncode == 0
    params = d / "p.json"
    cmd = ["calibrate", str(data), "--robot", ROBOT, "--model", "serial", "--out", str(params)]
    assert main(cmd) == 0
    rows = list(csv.reader(data.open()))
    head = rows[0]
    k = [head.index(c) for c in ("x_mm", "y_mm", "z_mm")]
    for r in rows[1:]:
        p = MOVE_R @ np.array([float(r[i]) for i in k]) + 1e3 * MOVE_T
        for i, v in zip(k, p):
            r[i] = repr(float(v))
    moved = d / "moved.csv"
    with moved.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    return data, moved, params


def test_a_moved_tracker_is_registered_exactly_on_real_data(real, capsys):
    data, moved, params = real
    capsys.readouterr()
    assert main(["evaluate", str(params), str(data), "--json"]) == 0
    here = json.loads(capsys.readouterr().out)["position_mm"]
    assert main(["evaluate", str(params), str(moved)]) == 2  # 2.5 m away: refused
    assert "--register base,tool" in capsys.readouterr().err
    assert main(["evaluate", str(params), str(moved), "--register", "base", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    # to 1e-4 mm: the calibration stops at its convergence tolerance, not exactly at the optimum
    assert out["position_mm"]["mean"] == pytest.approx(here["mean"], abs=1e-4)
    assert out["position_mm"]["max"] == pytest.approx(here["max"], abs=1e-4)
    cal = load_calibration(str(params))
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = MOVE_R, MOVE_T
    assert np.allclose(np.array(out["registration"]["base_T"]), M @ cal.base_T, atol=1e-6)
    assert out["registration"]["degrees_of_freedom"] == 6
    assert "in_sample" not in out and out["registration"]["scored_in_sample"]


def test_base_and_targets_agree_with_an_independent_fit(real, capsys):
    """Base and the three SMR offsets registered on the moved real file, h4 against scipy's
    least_squares on the same 15 unknowns (the calibrated robot's flange-side poses from its
    model, everything else written here): the same mean error to 1e-5 mm."""
    _data, moved, params = real
    capsys.readouterr()
    args = ["evaluate", str(params), str(moved), "--register", "base,targets", "--json"]
    assert main(args) == 0
    got = json.loads(capsys.readouterr().out)
    cal = load_calibration(str(params))
    d = read_dataset(moved, cal.model.robot.joint_columns)
    P = cal.model.evaluate(d.q, cal.x).poses @ cal.tool_T  # probe frame, robot base frame
    names = sorted({t.strip() for t in d.extra["target"]})
    idx = np.array([names.index(t.strip()) for t in d.extra["target"]])
    o0 = np.array([{t.name: t.offset for t in cal.targets}[n] for n in names])

    B = cal.base_T
    R0, t0 = MOVE_R @ B[:3, :3], MOVE_R @ B[:3, 3] + MOVE_T  # the start: the tracker's move

    def residuals(z: np.ndarray, rows: np.ndarray) -> np.ndarray:
        R, t = _rot(z[:3]) @ R0, z[3:6] + t0
        o = o0 + z[6:].reshape(-1, 3)
        p = np.einsum("nij,nj->ni", P[rows, :3, :3], o[idx[rows]]) + P[rows, :3, 3]
        return ((p @ R.T + t) - d.positions[rows]).reshape(-1)

    def fit(rows: np.ndarray) -> np.ndarray:
        tight = dict(xtol=1e-15, ftol=1e-15, gtol=1e-15, method="lm")
        return least_squares(residuals, np.zeros(15), args=(rows,), **tight).x

    every = np.ones(len(d), dtype=bool)
    z = fit(every)
    # the blunders, by hand: rows more than 1 mm off (the real file's c12: 2 mm; others 0.3)
    kept = np.linalg.norm(residuals(z, every).reshape(-1, 3), axis=1) < 1e-3
    assert int((~kept).sum()) == got["registration"]["rejected_rows"] == 3
    z = fit(kept)
    err = np.linalg.norm(residuals(z, every).reshape(-1, 3), axis=1)
    assert got["position_mm"]["mean"] == pytest.approx(1e3 * err.mean(), abs=1e-5)
    assert got["registration"]["degrees_of_freedom"] == 15
