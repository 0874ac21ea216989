"""ISO 9283 pose accuracy and repeatability: the formulas against a hand-computed example,
the test cube against its geometry, `h4 iso9283` on measured cycles and its bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from calib.data.dataset import write_dataset
from calib.robot.transforms import rot_x
from calib.use.iso9283 import POSE_IDS, cube_poses, pose_figures
from testbed.cli import main
from tests.test_export import _params


def _pose(p_mm, roll_deg=0.0):
    T = np.eye(4)
    T[:3, :3] = rot_x(math.radians(roll_deg))
    T[:3, 3] = np.array(p_mm) * 1e-3
    return T


def test_figures_equal_a_hand_computed_example():
    """4 cycles at (0,0,0), (2,0,0), (0,0,0), (0,0,0) mm, rolls 0.1, 0.3, 0.2, 0.2 deg, command
    at the origin with roll 0.1 deg. By hand: barycentre (0.5, 0, 0) -> AP = 0.5 mm; l_j =
    0.5, 1.5, 0.5, 0.5 -> mean 0.75, S_l = sqrt(0.75 / 3) = 0.5 -> RP = 0.75 + 3 * 0.5 = 2.25 mm;
    APa = 0.2 - 0.1 = 0.1 deg, S_a = sqrt(0.02 / 3) deg -> RPa = 3 S_a = 0.244949 deg.
    Catches a population std (n instead of n - 1), RP as 3 S_l alone, AP from the mean of
    distances instead of the distance of the mean, the orientation not relative to the
    command."""
    attained = np.array([_pose([0, 0, 0], 0.1), _pose([2, 0, 0], 0.3), _pose([0, 0, 0], 0.2),
                         _pose([0, 0, 0], 0.2)])  # fmt: skip
    f = pose_figures(attained, _pose([0, 0, 0], 0.1), "P1")
    d = f.to_dict()
    assert d["AP_mm"] == pytest.approx(0.5, abs=1e-12)
    assert d["RP_mm"] == pytest.approx(2.25, abs=1e-12)
    assert d["APa_deg"] == pytest.approx(0.1, abs=1e-12)
    assert d["APb_deg"] == pytest.approx(0.0, abs=1e-12)
    assert d["RPa_deg"] == pytest.approx(3 * math.sqrt(0.02 / 3), abs=1e-12)


def test_cube_poses_lie_on_the_diagonal_plane_at_ten_percent():
    """P1 at the centre; P2-P5 on the plane C1-C2-C7-C8 (y - z = const for this cube), each
    at 10 % of the plane's diagonal from a corner, hand-computed for edge 1 at the origin:
    (-0.4, -0.4, -0.4), (0.4, -0.4, -0.4), (0.4, 0.4, 0.4), (-0.4, 0.4, 0.4). Catches 10 % of
    the edge instead of the diagonal, poses on a face instead of the diagonal plane."""
    c = cube_poses(np.zeros(3), 1.0)
    want = [[0, 0, 0], [-0.4, -0.4, -0.4], [0.4, -0.4, -0.4], [0.4, 0.4, 0.4], [-0.4, 0.4, 0.4]]
    np.testing.assert_allclose(c["poses"], want, atol=1e-15)
    assert c["corners"].shape == (8, 3)
    assert np.ptp(c["corners"], axis=0) == pytest.approx([1, 1, 1])


def _cycles(tmp_path, drop=None, sigma=3e-5, n=30):
    """A dataset of n cycles at 5 poses of the IRB 120's calibration: attained = predicted
    + a known bias + Gaussian scatter (sigma per axis)."""
    from calib.fit.calibration import load_calibration
    from calib.robot.sampling import random_configurations

    params = _params(tmp_path, "abb_irb120", "serial")
    cal = load_calibration(str(params))
    robot = cal.model.robot
    q5 = random_configurations(robot, 5, np.random.default_rng(1))
    rng = np.random.default_rng(2)
    q, poses, pid, cyc = [], [], [], []
    for k, pose in enumerate(POSE_IDS):
        target = cal.predict(q5[k : k + 1])[0]
        for c in range(1, n + 1):
            if drop == (pose, c):
                continue
            T = target.copy()
            T[:3, 3] += np.array([1e-4, 0.0, 0.0]) + rng.normal(scale=sigma, size=3)
            q.append(q5[k])
            poses.append(T)
            pid.append(pose)
            cyc.append(c)
    data = tmp_path / "cycles.csv"
    write_dataset(data, np.array(q), np.array(poses), {"pose_id": pid, "cycle": cyc},
                  columns=robot.joint_columns)  # fmt: skip
    return data, params


def test_h4_iso9283_from_measured_cycles(tmp_path, capsys):
    """A known 0.1 mm bias along x and 0.03 mm scatter: AP = 0.1 mm (to the scatter's mean
    error, 0.03 / sqrt(30) * 3), RP about the 3-D Maxwell figure 0.03 * (1.596 + 3 * 0.673) mm
    = 0.108 mm (within 25 % at 30 cycles), APa = 0 (no rotation added). Catches the command
    pose taken from another row, AP relative to the barycentre of all poses, mm / m slips."""
    data, params = _cycles(tmp_path)
    assert main(["iso9283", str(data), str(params), "--json"]) == 0
    figs = json.loads(capsys.readouterr().out)
    assert sorted(figs) == list(POSE_IDS)
    for f in figs.values():
        assert f["n"] == 30
        assert f["AP_mm"] == pytest.approx(0.1, abs=0.02)
        assert f["RP_mm"] == pytest.approx(0.03 * (1.596 + 3 * 0.673), rel=0.25)
        assert abs(f["APa_deg"]) < 1e-9


def _in_base_frame(data, params, out):
    """The cycles file `data` with its poses moved, by hand, into PARAMS.json's base frame:
    p_base = R^T (p - t), R_base = R^T R_tracker, (R, t) = base_T (tracker from base); the
    quaternion rebuilt from the rotation matrix with numpy alone (Shepperd's largest-diagonal
    branch is not needed: these rotations are far from 180 deg)."""
    import csv

    base_T = np.array(json.loads(params.read_text())["base_T"])
    R, t = base_T[:3, :3], base_T[:3, 3]
    with open(data) as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        p = 1e-3 * np.array([float(r[c]) for c in ("x_mm", "y_mm", "z_mm")])
        r["x_mm"], r["y_mm"], r["z_mm"] = (repr(float(v)) for v in 1e3 * (R.T @ (p - t)))
        w, x, y, z = (float(r[c]) for c in ("qw", "qx", "qy", "qz"))
        xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
        Rt = np.array([
            [1 - 2 * (yy + zz), 2 * (xy - z * w), 2 * (xz + y * w)],
            [2 * (xy + z * w), 1 - 2 * (xx + zz), 2 * (yz - x * w)],
            [2 * (xz - y * w), 2 * (yz + x * w), 1 - 2 * (xx + yy)],
        ])  # fmt: skip
        M = R.T @ Rt
        qw = math.sqrt(max(0.0, 1 + np.trace(M))) / 2
        q = [qw, (M[2, 1] - M[1, 2]) / (4 * qw), (M[0, 2] - M[2, 0]) / (4 * qw),
             (M[1, 0] - M[0, 1]) / (4 * qw)]  # fmt: skip
        r["qw"], r["qx"], r["qy"], r["qz"] = (repr(float(v)) for v in q)
    with open(out, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return base_T


def test_h4_iso9283_and_evaluate_read_poses_in_the_robot_base_frame(tmp_path, capsys):
    """`--frame base`: the cycles measured in the robot base frame (PARAMS.json's base_T) give
    the tracker-frame file's figures, and `h4 evaluate --frame base` its errors. Oracle: the
    base-frame file written here by hand (numpy: R^T (p - t), R^T R) from the tracker-frame
    one. Catches base_T inverted or left out, its rotation not applied to the orientations
    (APa off by base_T's rotation), --frame ignored; the line that says which frame was used;
    a bad value is one line, exit 2."""
    data, params = _cycles(tmp_path)
    base_T = _in_base_frame(data, params, tmp_path / "base.csv")
    assert np.abs(base_T[:3, :3] - np.eye(3)).max() > 0.1 and np.linalg.norm(base_T[:3, 3]) > 0.1
    assert main(["iso9283", str(data), str(params), "--json"]) == 0
    tracker = json.loads(capsys.readouterr().out)
    cmd = ["iso9283", str(tmp_path / "base.csv"), str(params), "--json", "--frame", "base"]
    assert main(cmd) == 0
    out = capsys.readouterr()
    base = json.loads(out.out)
    assert "poses of" in out.err and "read in the robot base frame (--frame base)" in out.err
    for pose, f in tracker.items():
        for key, v in f.items():
            if isinstance(v, float):
                assert base[pose][key] == pytest.approx(v, rel=1e-6, abs=1e-9), (pose, key)
    assert max(abs(f["APa_deg"]) for f in base.values()) < 1e-6
    # h4 evaluate reads the same file the same way (one reader: calib.cli.common)
    stats = {}
    for path, flags in ((data, []), (tmp_path / "base.csv", ["--frame", "base"])):
        assert main(["evaluate", str(params), str(path), "--json", *flags]) == 0
        stats[len(flags)] = json.loads(capsys.readouterr().out)
    assert stats[2]["position_mm"] == pytest.approx(stats[0]["position_mm"], rel=1e-6)
    assert stats[2]["orientation_deg"]["max"] < 1e-6  # the rotation applied to orientations
    assert main(["evaluate", str(params), str(data), "--frame", "flange"]) == 2
    assert capsys.readouterr().err.startswith("h4: error: --frame 'flange': not a target frame")
    assert main(["iso9283", str(tmp_path / "base.csv"), str(params)]) != 0  # read as tracker
    capsys.readouterr()
    assert main([*cmd[:-1], "flange"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("h4: error: --frame 'flange': not a target frame")
    assert err.count("\n") == 1


@pytest.mark.parametrize(
    ("drop", "words"), [(("P3", 7), "pose P3 misses cycle 7"), (("P1", 30), "pose P1 misses")]
)
def test_missing_cycles_say_one_line(tmp_path, capsys, drop, words):
    """A pose that misses a cycle the others have: one line naming the pose and cycle, exit
    2. Catches figures computed from unequal cycle sets without a word."""
    data, params = _cycles(tmp_path, drop=drop)
    assert main(["iso9283", str(data), str(params)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and words in err and "cycles.csv" in err


def test_missing_pose_and_columns_say_one_line(tmp_path, capsys):
    """No rows of P5, no cycle column: one line each naming it."""
    data, params = _cycles(tmp_path)
    lines = data.read_text().splitlines()
    head = lines[0].split(",")
    i = head.index("pose_id")
    data.write_text("\n".join([lines[0]] + [r for r in lines[1:] if r.split(",")[i] != "P5"]))
    assert main(["iso9283", str(data), str(params)]) == 2
    assert "no rows of pose P5" in capsys.readouterr().err
    j = head.index("cycle")
    data.write_text("\n".join(",".join(c for k, c in enumerate(r.split(",")) if k != j)
                              for r in lines))  # fmt: skip
    assert main(["iso9283", str(data), str(params)]) == 2
    assert "missing column cycle" in capsys.readouterr().err


@pytest.mark.slow
def test_experiment_on_the_irb120_recovers_the_simulated_repeatability(tmp_path):
    """`h4 run iso9283 --option robot=abb_irb120`: the measured RP (mean over poses and
    models) is within 10 % of the simulated 0.03 mm; every calibrated model's AP is below
    the nominal one by more than 3x (table4's own factors on this robot: 7.9 and 30; the
    AP factors at the cube are reported beside them, not asserted equal: the nominal model
    is better at the workspace's centre than on table4's validation poses); the cube's P2-P5
    sit 10 % of the plane's diagonal from the corners. Catches a scatter sigma taken as the
    RP itself (RP 3.6x too large), a command pose in the base frame instead of the tracker
    frame (AP of metres), the nominal joints sent for every model (factor 1)."""
    from testbed.experiments import run_experiment

    out = run_experiment("iso9283", seed=0, out=tmp_path / "run", robot="abb_irb120")
    res = json.loads((out / "results.json").read_text())
    ms = res["must_show"]
    assert abs(ms["RP / simulated repeatability (mean over poses and models)"] - 1.0) < 0.10
    for name, f in ms["AP factor (nominal / model) vs table4's validation factor"].items():
        assert f["AP_factor"] > 3.0, name
    cube = res["cube"]
    assert cube["edge_mm"] > 50.0
    P = np.array(cube["poses_mm"])
    diag = cube["edge_mm"] * math.sqrt(3)  # the plane C1-C2-C7-C8 is edge x edge sqrt(2)
    centre = np.array(cube["centre_mm"])
    np.testing.assert_allclose(P[0], centre, atol=1e-9)
    for p in P[1:]:
        assert np.linalg.norm(p - centre) == pytest.approx(0.4 * diag, rel=1e-9)
    assert (out / "recording.rrd").stat().st_size > 0
    assert "| P5 |" in (out / "summary.md").read_text()


def test_mean_ap_draws_match_the_hand_computed_scatter():
    """Bias 1 mm along x at 4 poses, sigma 0.1 mm per visit, 25 cycles: the barycentre's
    scatter is 0.1 / 5 = 0.02 mm per axis, so the mean AP is 1 mm with a std of about
    0.02 / sqrt(4) = 0.01 mm (only the x part moves AP to first order). With no bias AP is the
    radius of a 3-D Gaussian: mean 0.02 * 2 sqrt(2 / pi) = 0.0319 mm. Catches the scatter not
    divided by sqrt(cycles), the norm taken over the poses instead of the axes, the mean over
    poses left out."""
    from calib.use.iso9283 import mean_ap_draws

    rng = np.random.default_rng(0)
    bias = np.tile([1e-3, 0.0, 0.0], (4, 1))
    d = mean_ap_draws(bias, 1e-4, 25, 20000, rng)
    assert d.shape == (20000,)
    assert d.mean() == pytest.approx(1e-3, rel=1e-3)
    assert d.std() == pytest.approx(1e-5, rel=0.03)
    d0 = mean_ap_draws(np.zeros((1, 3)), 1e-4, 25, 20000, rng)
    assert d0.mean() == pytest.approx(2e-5 * 2 * math.sqrt(2 / math.pi), rel=0.02)


@pytest.fixture(scope="module")
def h4_seed2(iso9283_seed2_run):
    """`iso9283.run` on the Smart H4, seed 2: the seed whose AP factors sit furthest below
    table4's (README); conftest's one run of the suite, which test_recording reads too."""
    _, results, arrays = iso9283_seed2_run
    return results, arrays


@pytest.mark.slow
def test_ap_is_the_true_error_at_the_compensated_joints(h4_seed2):
    """The oracle is the testbed: its static equilibrium at the joints each model commanded
    (`solve_equilibrium`, not the experiment's solver object), seen in the tracker frame,
    against the command pose. Each model's prediction at its joints reaches the command (the
    joints are compensated), and every pose's AP equals that true error to within 5 sigma of
    the 30 cycles' barycentre scatter (RP 0.03 mm: 0.0083 mm per axis per visit, 0.0015 mm
    for the barycentre). Catches AP against the uncompensated command (the model's prediction
    at the nominal joints: mm off), every model sent the nominal joints, a command in the base
    frame, the scatter left in or drawn per cycle with RP as sigma."""
    from testbed.equilibrium import solve_equilibrium

    res, arrays = h4_seed2
    command, base_T = arrays["command"], arrays["base_T"]
    s = math.hypot(0.03 / 3.6181, 0.001) / math.sqrt(30)  # [mm] per axis, the barycentre
    for name, q in arrays["joints"].items():
        cal = arrays["calibrations"][name]
        reach = cal.predict(q)[:, :3, 3] - command[:, :3, 3]
        assert np.abs(reach).max() < 1e-9, name
        true = base_T @ solve_equilibrium(arrays["true"], q).probe_T
        err_mm = 1e3 * np.linalg.norm(true[:, :3, 3] - command[:, :3, 3], axis=1)
        ap = np.array([res["models"][name][p]["AP_mm"] for p in POSE_IDS])
        np.testing.assert_allclose(ap, err_mm, atol=5 * s, err_msg=name)
        assert res["noise_free_AP_mm"][name] == pytest.approx(err_mm.mean(), rel=1e-9)
    nominal_q = arrays["joints"]["nominal"]
    for name in ("parallelogram+compliance", "parallelogram+gravity"):
        uncompensated = arrays["calibrations"][name].predict(nominal_q)[:, :3, 3]
        wrong = 1e3 * np.linalg.norm(uncompensated - command[:, :3, 3], axis=1)
        assert wrong.mean() > 20 * s, name  # the mutation above would move AP by this much


@pytest.mark.slow
def test_ap_factor_is_the_noise_free_factor_at_the_five_poses(h4_seed2):
    """The AP factor (nominal / model mean AP) falls in the 99.9 % band of the 30 cycles'
    scatter around the noise-free factor at P1-P5 (|z| < 3.3), for every model; the noise-free
    factor equals the ratio of the noise-free mean APs; the placement study's cube at the chosen
    centre reproduces it (same edge, centre and orientation), and over the placements table4's
    factor lies within the 5-95 % spread while the pooled factor is within 2x of it (20 seeds:
    0.75-1.4x); Models 4 and 5 bring AP down more than 5x. Catches a factor taken against
    another model's AP, the placement study on another frame, edge or orientation, the band
    computed without the nominal's own scatter."""
    res, _ = h4_seed2
    ms = res["must_show"]
    band = ms["AP factor within the 99.9% scatter of the cycles around the noise-free factor"]
    nf = res["noise_free_AP_mm"]
    for name, b in band.items():
        assert b["noise_free_factor"] == pytest.approx(nf["nominal"] / nf[name], rel=1e-12)
        assert b["holds"] and abs(b["z"]) < 3.3, name
        assert b["low"] < b["noise_free_factor"] < b["high"], name
        p = res["placements"]["factor"][name]
        assert p["chosen_cube_factor"] == pytest.approx(b["noise_free_factor"], rel=1e-6), name
        assert p["p5"] <= p["table4"] <= p["p95"], name
        assert 0.5 < p["pooled"] / p["table4"] < 2.0, name
    assert res["placements"]["cubes"] >= 30
    ap = res["mean_AP_mm"]
    for name in ("parallelogram+compliance", "parallelogram+gravity"):
        assert ap["nominal"] > 5 * ap[name], name  # README: at least 5.8x and 9.6x, seeds 0-19


def _bisected(reachable, hi: float, steps: int) -> float:
    """The largest edge a plain bisection of [0, hi] reaches: one candidate on its own."""
    lo = 0.0
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if reachable(mid) else (lo, mid)
    return lo


def test_place_cube_takes_the_largest_of_one_bisection_per_candidate(robot, monkeypatch):
    """place_cube runs the candidates' bisections side by side and drops the ones that can no
    longer win; with a reachability written here (each of 6 candidates its own set of
    reachable edges, not monotone, so the candidates part at different steps), its cube is
    the largest of the six plain bisections written above, centred on that candidate's pose.
    Catches a dropped candidate's row given to another (indices after the drop), the winner
    dropped, lo and hi swapped, the smallest or the last candidate taken."""
    from calib.fit.calibration import Calibration
    from calib.fit.models import make_model
    from testbed.experiments import iso9283
    from tests.conftest import random_q

    model = make_model("serial", robot)
    nominal = Calibration(model, np.zeros(len(model.parameters)), np.zeros((0, 0)), np.eye(4),
                          np.eye(4), 0, True, (), 0.0, 0.0, 1.0, 0)  # fmt: skip
    q = random_q(robot, 6, 5)
    p = nominal.predict(q)[:, :3, 3]
    H = float(np.ptp(p, axis=0).min())
    # per candidate (its row of q): reachable edges as fractions of H, holes included
    sets = [[(0.0, 0.30)], [(0.0, 0.12), (0.45, 0.52)], [(0.0, 0.2), (0.26, 0.61)],
            [(0.0, 0.58)], [(0.0, 0.05)], [(0.0, 0.4), (0.5, 0.6)]]  # fmt: skip

    def ok(c: int, edge: float) -> bool:
        return any(a * H <= edge <= b * H for a, b in sets[c])

    def fake(cal, poses, edges, q0):
        assert cal is nominal and len(poses) == len(edges) == len(q0)
        rows = [int(np.flatnonzero((q == r).all(axis=1))[0]) for r in q0]
        for c, pose in zip(rows, poses, strict=True):
            np.testing.assert_allclose(pose[:3, 3], p[c], atol=1e-12)
        return np.array([ok(c, float(e)) for c, e in zip(rows, edges, strict=True)])

    monkeypatch.setattr(iso9283, "_cubes_reachable", fake)
    want = [_bisected(lambda e, c=c: ok(c, e), H, 14) for c in range(6)]
    best = int(np.argmax(want))
    assert sorted(want)[-1] > sorted(want)[-2]  # one winner
    cube, R, q0 = iso9283.place_cube(nominal, q, candidates=6, steps=14)
    np.testing.assert_array_equal(q0, q[best])
    assert np.ptp(cube["corners"][:, 0]) == pytest.approx(want[best], rel=1e-12)
    np.testing.assert_allclose(cube["corners"].mean(axis=0), p[best], atol=1e-12)
    np.testing.assert_allclose(R, nominal.predict(q)[best, :3, :3], atol=1e-12)


def test_cubes_reachable_answers_each_cube_as_its_own_compensate(robot):
    """Two cubes in one call, a small one (10 mm) and one of 20 m (only its centre P1 within
    the reach, the rest refused at once): the answers are those of a `compensate` of each
    cube's 13 points on its own, in the cubes' order. Catches the rows of one cube mixed with
    the other's (a reshape the wrong way: both cubes then unreachable)."""
    from calib.fit.calibration import Calibration
    from calib.fit.models import make_model
    from calib.use.compensation import compensate
    from testbed.experiments import iso9283
    from tests.conftest import random_q

    model = make_model("serial", robot)
    nominal = Calibration(model, np.zeros(len(model.parameters)), np.zeros((0, 0)), np.eye(4),
                          np.eye(4), 0, True, (), 0.0, 0.0, 1.0, 0)  # fmt: skip
    q = random_q(robot, 2, 7)
    poses = nominal.predict(q)
    edges = np.array([0.01, 20.0])
    for order in ([0, 1], [1, 0]):
        got = iso9283._cubes_reachable(nominal, poses[order], edges[order], q[order])
        alone = []
        for k in order:
            c = cube_poses(poses[k, :3, 3], float(edges[k]))
            T = np.tile(poses[k], (13, 1, 1))
            T[:, :3, 3] = np.vstack([c["corners"], c["poses"]])
            alone.append(bool(compensate(nominal, T, np.repeat(q[k : k + 1], 13, axis=0)).ok.all()))
        assert got.tolist() == alone
    assert alone == [False, True]  # the last order: the far cube first
