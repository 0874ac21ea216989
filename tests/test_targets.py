"""Several reflectors per configuration, per-row uncertainty (issue 14): the IRB 120 campaign
an outside check runs (three SMRs, positions in mm in a tracker frame metres away and turned,
targets missing in some configurations, a few outliers), the target offsets, the gauge, the
weighting and the refusals.

Oracles: the MuJoCo testbed's truth file (true probe poses, nest offsets), a kinematic truth of
calib's own model with errors on every parameter (exact data, so the fit must reach rounding),
and hand-made bad files."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from calib.data.dataset import read_dataset
from calib.fit.calibration import load_calibration
from calib.fit.models import make_model
from calib.fit.target_rows import make_rows, register_targets
from calib.fit.targets import identify_targets
from calib.robot.description import load_robot
from calib.robot.transforms import matrix_from_rotvec, rotvec_from_matrix, transform_from_rt
from testbed.cli import main
from tests.conftest import probe_frame, random_q, simulated_irb120_smrs, tracker_frame, write_csv

IRB120 = "abb_irb120"


@pytest.fixture(scope="module")
def irb120():
    return load_robot(IRB120)


def _simulate(tmp_path: Path, *args: str) -> Path:
    out = tmp_path / "DATA.csv"
    assert main(["simulate", "--robot", IRB120, "--targets", "3", "--out", str(out), *args]) == 0
    return out


def _angle_deg(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    return np.degrees(np.linalg.norm(rotvec_from_matrix(A @ np.swapaxes(B, -1, -2)), axis=-1))


def test_three_smrs_noise_free_recover_probe_poses_and_offsets(tmp_path, capsys):
    """Three SMRs, no orientation in the file, a tracker 5-6 m away at any yaw, 10 % of the
    points out of sight: held-out probe positions to 1e-4 mm, orientations to 1e-5 deg, the
    offsets to 1e-6 m. Catches a wrong sign of the target point's velocity (v + w x R o), a
    registration that assumes one point per configuration, a nest frame defined otherwise
    than the testbed's (orientations off by the nest's turn) and an offset mis-assigned to a
    target."""
    data = _simulate(
        tmp_path, "--poses", "70", "--validation-fraction", "0.4", "--no-gravity",
        "--noise-mm", "0", "--noise-deg", "0", "--noise-ppm", "0", "--seed", "4",
    )  # fmt: skip
    header = data.read_text().splitlines()[0].split(",")
    assert "target" in header and "qw" not in header
    params = tmp_path / "PARAMS.json"
    cmd = ["calibrate", str(data), "--robot", IRB120, "--model", "serial", "--out", str(params)]
    assert main([*cmd, "--prior", "none"]) == 0  # exact data: the plain fit, not the MAP
    cal = load_calibration(str(params))
    assert cal.dropped == ()  # three targets fix the tool's orientation
    truth = json.loads(data.with_name("DATA.truth.json").read_text())
    d = read_dataset(data, cal.model.robot.joint_columns)
    val = np.array([s == "validation" for s in d.extra["split"]])
    assert len(set(d.extra["pose_id"])) * 3 > len(d)  # some targets are missing
    predicted = cal.predict(d.q[val])
    true = np.array(truth["true_probe_poses"])[val]
    assert np.abs(predicted[:, :3, 3] - true[:, :3, 3]).max() * 1e3 < 1e-4
    assert _angle_deg(predicted[:, :3, :3], true[:, :3, :3]).max() < 1e-5
    stored = json.loads(params.read_text())["targets"]
    assert sorted(stored) == ["smr1", "smr2", "smr3"]
    for name, offset in truth["targets"].items():
        assert np.abs(np.array(stored[name]["offset_m"]) - offset).max() < 1e-6
    assert main(["evaluate", str(params), str(data), "--split", "validation", "--json"]) == 0
    stats = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert stats["position_mm"]["max"] < 1e-4


def test_irb120_campaign_with_noise_and_outliers_names_the_outliers(tmp_path, capsys):
    """The outside check's path with a real tracker's noise (per-point sigma growing with
    distance, written as sigma_mm) and 3 % outliers of 5 mm: every outlier and nothing else is
    rejected, and the held-out points are predicted to the noise level. Catches an outlier
    test that ignores the per-row sigma (the threshold would be off by the ratio) and rows
    mislabelled after rejection."""
    data = _simulate(
        tmp_path, "--poses", "120", "--validation-fraction", "0.5", "--outliers", "0.03",
        "--seed", "7",
    )  # fmt: skip
    params = tmp_path / "PARAMS.json"
    cmd = ["calibrate", str(data), "--robot", IRB120, "--model", "serial+compliance"]
    assert main([*cmd, "--out", str(params)]) == 0
    truth = json.loads(data.with_name("DATA.truth.json").read_text())
    stored = json.loads(params.read_text())
    rows = np.array([r["row"] for r in stored["robust"]["rejected"]])
    split = np.array(truth["split"])
    outlier = np.array(truth["outlier"]) & (split == "calibration")
    assert outlier.sum() >= 3
    lines = np.flatnonzero(split == "calibration") + 2  # file lines of the calibration rows
    assert sorted(rows.tolist()) == sorted(lines[outlier[split == "calibration"]].tolist())
    cal = load_calibration(str(params))
    d = read_dataset(data, cal.model.robot.joint_columns)
    val = (np.array(truth["split"]) == "validation") & ~np.array(truth["outlier"])
    pred = cal.predict_targets(d.q[val], [t for t, v in zip(d.extra["target"], val) if v])
    err = np.linalg.norm(pred[:, :3, 3] - np.array(truth["true_poses"])[val, :3, 3], axis=1)
    assert err.mean() * 1e3 < 0.05, err.mean() * 1e3  # noise is ~0.08 mm per axis


def _kinematic_truth(robot, seed, n=60, model="serial"):
    m = make_model(model, robot)
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1e-3, 1e-3, len(m.parameters))
    B, T = tracker_frame(rng), probe_frame(rng)
    return m, x, B, T, random_q(robot, n, 100 + seed)


def _points(model, x, B, T, q, offsets, rng, missing=0.0):
    probe = model.evaluate(q, x, base_T=B, tool_T=T).poses
    Q, P, names, cfg = [], [], [], []
    for i in range(len(q)):
        for name, o in offsets.items():
            if rng.random() < missing:
                continue
            Q.append(q[i])
            P.append(probe[i, :3, :3] @ o + probe[i, :3, 3])
            names.append(name)
            cfg.append(i)
    return np.array(Q), np.array(P), names, np.array(cfg)


NEST = {"a": np.zeros(3), "b": np.array([0.07, 0, 0]), "c": np.array([0.02, 0.06, 0])}


def test_registration_finds_base_and_flange_offsets_from_points_alone(irb120):
    """Exact points of three targets from the nominal robot, a tracker turned by up to 180
    deg: the registration alone (no Gauss-Newton) returns the base and each target's offset in
    the flange frame to rounding. Catches a registration that starts from the identity
    rotation (fails for large turns) or solves offsets per row instead of per target."""
    m = make_model("serial", irb120)
    rng = np.random.default_rng(5)
    for _ in range(3):
        B = transform_from_rt(matrix_from_rotvec(rng.normal(size=3) * 2), rng.normal(size=3) * 4)
        flange_off = {k: rng.normal(scale=0.08, size=3) for k in "xyz"}
        q = random_q(irb120, 40, 9)
        Q, P, names, _ = _points(m, np.zeros(len(m.parameters)), B, np.eye(4), q, flange_off, rng)
        rows = make_rows(Q, P, target=names)
        base, u = register_targets(m.evaluate(Q, np.zeros(len(m.parameters))).poses, rows)
        assert np.abs(base - B).max() < 1e-9
        for k, name in enumerate(rows.names):
            assert np.abs(u[k] - flange_off[name]).max() < 1e-9


def test_two_targets_drop_the_rotation_about_their_line(irb120):
    """Two SMRs cannot see the turn about the line through them: exactly one tool rotation is
    dropped and named, the points are still predicted exactly. One SMR: three, as for
    position-only data. Catches a gauge that leaves the frame's freedom in the offsets (a
    singular fit) or fixes more than the targets define (a wrong fit)."""
    m, x, B, T, q = _kinematic_truth(irb120, 1)
    rng = np.random.default_rng(0)
    for offsets, n_dropped in (({k: NEST[k] for k in "ab"}, 1), ({"a": NEST["a"]}, 3)):
        Q, P, names, _ = _points(m, x, B, T, q, offsets, rng)
        cal = identify_targets(m, make_rows(Q, P, target=names), robust=False)
        assert len(cal.dropped) == n_dropped, cal.dropped
        assert all(r.startswith("a combination of") for _, r in cal.dropped)
        pred = cal.predict_targets(Q, names)
        assert np.abs(pred[:, :3, 3] - P).max() < 1e-9


def test_a_6dof_probe_among_smrs_keeps_its_frame(irb120):
    """A 6-DoF probe target (rows with orientation) and two SMRs: the probe frame is the
    probe's, the SMRs' offsets are free in it and come out exactly. Catches a gauge that puts
    the nest frame over a measured probe frame."""
    m, x, B, T, q = _kinematic_truth(irb120, 2)
    probe = m.evaluate(q, x, base_T=B, tool_T=T).poses
    smr = {"s1": np.array([0.03, -0.02, 0.01]), "s2": np.array([-0.05, 0.04, 0.02])}
    Q, P, names, _ = _points(m, x, B, T, q, smr, np.random.default_rng(1))
    Q = np.concatenate([q, Q])
    P = np.concatenate([probe[:, :3, 3], P])
    R = np.concatenate([probe[:, :3, :3], np.tile(np.eye(3), (len(names), 1, 1))])
    has = np.arange(len(Q)) < len(q)
    rows = make_rows(Q, P, R, has_orientation=has, target=["tmac"] * len(q) + names)
    cal = identify_targets(m, rows, robust=False)
    assert cal.dropped == ()
    qv = random_q(irb120, 30, 77)
    held = m.evaluate(qv, x, base_T=B, tool_T=T).poses
    pred = cal.predict(qv)
    assert np.abs(pred[:, :3, 3] - held[:, :3, 3]).max() < 1e-9
    assert _angle_deg(pred[:, :3, :3], held[:, :3, :3]).max() < 1e-7
    off = {t.name: t.offset for t in cal.targets}
    for k, o in smr.items():
        assert np.abs(off[k] - o).max() < 1e-9


def test_per_row_sigma_fits_closer_than_one_global_sigma(irb120):
    """A quarter of the points has 4x the noise, given per row: weighting by it predicts the
    held-out truth clearly better than one global sigma (by theory ~1.9x in RMS; measured
    1.43-2.55, mean 1.84, over five campaigns; required mean 1.4x, which a fit ignoring the
    per-row sigma cannot meet: it gives exactly 1.0).
    Catches sigma read but not applied, applied squared twice or inverted."""
    ratios = []
    for seed in range(5):
        m, x, B, T, q = _kinematic_truth(irb120, 10 + seed, n=50)
        rng = np.random.default_rng(seed)
        Q, P, names, _ = _points(m, x, B, T, q, NEST, rng)
        sig = np.where(rng.random(len(P)) < 0.25, 0.2e-3, 0.05e-3)
        noisy = P + rng.normal(size=P.shape) * sig[:, None]
        qv = random_q(irb120, 40, 500 + seed)
        held = m.evaluate(qv, x, base_T=B, tool_T=T).poses[:, :3, 3]
        errs = []
        for sigma in (np.repeat(sig[:, None], 3, axis=1), None):
            rows = make_rows(Q, noisy, target=names, sigma=sigma, sigma_pos=float(sig.mean()))
            cal = identify_targets(m, rows, robust=False)
            errs.append(np.sqrt(np.mean(np.sum((cal.predict(qv)[:, :3, 3] - held) ** 2, 1))))
        ratios.append(errs[1] / errs[0])
    assert np.mean(ratios) > 1.4, ratios


def test_outlier_test_scales_by_each_rows_sigma(irb120):
    """Points with a stated sigma of 0.5 mm and noise to match are kept; the same residuals
    judged by a global 0.02 mm would be rejected. Catches an outlier score that uses the
    global sigma when the file gives one per row."""
    m, x, B, T, q = _kinematic_truth(irb120, 3, n=60)
    rng = np.random.default_rng(3)
    Q, P, names, _ = _points(m, x, B, T, q, NEST, rng)
    sig = np.where(np.arange(len(P)) % 5 == 0, 0.5e-3, 0.02e-3)
    noisy = P + rng.normal(size=P.shape) * sig[:, None]
    rows = make_rows(Q, noisy, target=names, sigma=np.repeat(sig[:, None], 3, axis=1))
    cal = identify_targets(m, rows)
    assert cal.robust is not None and cal.robust.rejected == ()
    glob = identify_targets(m, make_rows(Q, noisy, target=names, sigma_pos=0.02e-3))
    assert glob.robust is not None and len(glob.robust.rejected) > 0


@pytest.fixture(scope="module")
def good_file(tmp_path_factory):
    return simulated_irb120_smrs(tmp_path_factory.mktemp("t") / "GOOD.csv")


@pytest.mark.parametrize(
    ("column", "row", "value", "says"),
    [
        ("target", 3, "", "empty target name"),
        ("target", 3, "smr1", "twice in one configuration"),
        ("sigma_mm", 5, "0", "sigma must be a positive number"),
        ("sigma_mm", 5, "-0.01", "sigma must be a positive number"),
        ("sigma_mm", 6, "", "missing sigma"),
    ],
)
def test_bad_target_and_sigma_cells_are_refused_by_row_and_column(
    tmp_path, capsys, good_file, column, row, value, says
):
    """One line naming the file, row (file line) and column; exit 2; no PARAMS.json. Catches
    a sigma of zero turned into an infinite weight, an empty target becoming a target of its
    own, a duplicate silently averaged."""
    header, rows = good_file
    rows = [list(r) for r in rows]
    rows[row - 2][header.index(column)] = value
    bad = tmp_path / "BAD.csv"
    write_csv(bad, header, rows)
    out = tmp_path / "P.json"
    code = main(["calibrate", str(bad), "--robot", IRB120, "--model", "serial", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert f"row {row}, column {column}" in err[0] and says in err[0], err[0]
    assert not out.exists()


def test_evaluate_refuses_a_target_the_calibration_does_not_know(tmp_path, capsys, good_file):
    """A held-out file naming a reflector the calibration never saw: refused by row."""
    header, rows = good_file
    data = tmp_path / "D.csv"
    write_csv(data, header, rows)
    params = tmp_path / "P.json"
    assert main(["calibrate", str(data), "--robot", IRB120, "--out", str(params),
                 "--model", "serial"]) == 0  # fmt: skip
    rows = [list(r) for r in rows]
    rows[0][header.index("target")] = "smr9"
    write_csv(data, header, rows)
    capsys.readouterr()
    assert main(["evaluate", str(params), str(data)]) == 2
    err = capsys.readouterr().err
    assert "row 2" in err and "smr9" in err


def test_experiment_targets_three_smrs_reach_the_probe_within_1_3x():
    """`h4 run targets`: the same configurations measured by three SMRs and by the 6-DoF
    probe; the compliance-aware models' held-out position error against the truth with three
    SMRs is within 1.3x the probe's, and one SMR loses the tool orientation (named). Catches
    campaigns on different configurations (the comparison would be noise), a nest frame other
    than the probe's (orientation errors of the nest's turn), sigma_mm ignored."""
    from testbed.experiments.targets import run

    res = run(seed=0, models=("parallelogram+compliance", "parallelogram+gravity"))
    for m in res["models"]:
        assert res["smr3_over_probe"][m] < 1.3, res["smr3_over_probe"]
        c = res["campaigns"]
        assert c["smr3"][m]["dropped"] == [] and c["probe6dof"][m]["dropped"] == []
        assert len(c["smr1"][m]["dropped"]) == 3
        o3 = c["smr3"][m]["validation_true"]["orientation_deg"]["mean"]
        assert o3 < 0.05  # the nest frame is the probe frame


def _to_si_file(src: Path, dst: Path, robot) -> None:
    """The same campaign in m and rad: every number converted exactly as the reader converts
    the mm/deg file (1e-3 * v, math.radians(v)), so the SI values are the same doubles."""
    with src.open() as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    joint = set(robot.joint_columns)
    new_header = []
    for h in header:
        if h in joint:
            new_header.append(h.removesuffix("_deg") + "_rad")
        elif h in ("x_mm", "y_mm", "z_mm"):
            new_header.append(h.removesuffix("_mm") + "_m")
        else:
            new_header.append(h)
    out = [new_header]
    for r in rows[1:]:
        cells = []
        for h, c in zip(header, r):
            if h in joint:
                cells.append(repr(math.radians(float(c))))
            elif h in ("x_mm", "y_mm", "z_mm"):
                cells.append(repr(1e-3 * float(c)))
            else:
                cells.append(c)
        out.append(cells)
    write_csv(dst, out[0], out[1:])


def test_the_same_campaign_in_m_rad_and_mm_deg_gives_the_same_params(tmp_path, irb120):
    """PARAMS.json from the m/rad file equals the mm/deg one's to 1e-12 relative, every key
    (parameters, std, frames, targets). Catches a scale applied twice or not at all, the
    joints of a *_rad column converted again, metres read as millimetres."""
    mm = _simulate(tmp_path, "--poses", "40", "--seed", "2")
    si = tmp_path / "SI.csv"
    _to_si_file(mm, si, irb120)
    assert "x_m" in si.read_text().splitlines()[0].split(",")
    outs = []
    for src in (mm, si):
        out = tmp_path / f"{src.stem}.json"
        cmd = ["calibrate", str(src), "--robot", IRB120, "--model", "serial", "--out", str(out)]
        assert main(cmd) == 0
        outs.append(json.loads(out.read_text()))
    a, b = outs
    for key in ("parameters", "std"):
        for n, v in a[key].items():
            assert abs(b[key][n] - v) <= 1e-12 * max(abs(v), 1e-9), (key, n, v, b[key][n])
    for key in ("base_T", "tool_T"):
        assert np.allclose(a[key], b[key], rtol=1e-12, atol=1e-15)
    for t in a["targets"]:
        assert np.allclose(a["targets"][t]["offset_m"], b["targets"][t]["offset_m"], atol=1e-15)


@pytest.mark.parametrize(
    ("rename", "units", "says"),
    [
        ({"x_mm": "x_m"}, None, "mixed units"),
        ({"q2_deg": "q2_rad"}, None, "mixed units"),
        ({"x_mm": "x", "y_mm": "y", "z_mm": "z"}, None, "carry no unit"),
        ({}, "m", "--units m but the columns are x_mm"),
    ],
)
def test_mixed_or_missing_units_are_refused(tmp_path, capsys, good_file, rename, units, says):
    """One file mixing m and mm (or deg and rad), bare x,y,z without --units, --units against
    the header: one line, exit 2, nothing written. Catches a reader that picks one of two
    spellings silently."""
    header, rows = good_file
    bad = tmp_path / "BAD.csv"
    write_csv(bad, [rename.get(h, h) for h in header], rows)
    out = tmp_path / "P.json"
    cmd = ["calibrate", str(bad), "--robot", IRB120, "--model", "serial", "--out", str(out)]
    code = main(cmd + (["--units", units] if units else []))
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and says in err[0], err
    assert not out.exists()


def test_bare_xyz_with_units_m_reads_metres(tmp_path, good_file, irb120):
    """x,y,z with --units m: the same SI positions as x_m,y_m,z_m."""
    header, rows = good_file
    f = tmp_path / "B.csv"
    ix = [header.index(c) for c in ("x_mm", "y_mm", "z_mm")]
    rows = [[repr(1e-3 * float(c)) if j in ix else c for j, c in enumerate(r)] for r in rows]
    write_csv(f, [{"x_mm": "x", "y_mm": "y", "z_mm": "z"}.get(h, h) for h in header], rows)
    d = read_dataset(f, irb120.joint_columns, "m")
    assert np.allclose(d.positions, np.array([[float(r[j]) for j in ix] for r in rows]), 0, 0)


def test_check_lists_every_finding_at_once(tmp_path, capsys, good_file):
    """h4 check on a file with five different mistakes names all five with their rows and
    exits 2; on the good file it exits 0 and reports the targets and the model's rank. Catches
    a checker that stops at the first problem (as calibrate does)."""
    header, rows = good_file
    rows = [list(r) for r in rows]
    rows[1][header.index("target")] = ""  # line 3
    rows[4][header.index("target")] = rows[3][header.index("target")]  # line 6 = line 5's
    rows[4][header.index("pose_id")] = rows[3][header.index("pose_id")]
    rows[6][header.index("x_mm")] = "abc"  # line 8
    rows[8][header.index("sigma_mm")] = "-1"  # line 10
    rows[9][header.index("sigma_mm")] = ""  # line 11
    bad = tmp_path / "BAD.csv"
    write_csv(bad, header, rows)
    assert main(["check", str(bad), "--robot", IRB120, "--json"]) == 2
    rep = json.loads(capsys.readouterr().out)
    found = {(f["row"], f["column"]) for f in rep["findings"] if f["fatal"]}
    assert found == {(3, "target"), (6, "target"), (8, "x_mm"), (10, "sigma_mm"),
                     (11, "sigma_mm")}, found  # fmt: skip
    good = tmp_path / "GOOD.csv"
    write_csv(good, header, good_file[1])
    assert main(["check", str(good), "--robot", IRB120, "--model", "serial", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["usable"] and set(rep["holds"]["targets"]) == {"smr1", "smr2", "smr3"}
    assert rep["identifiability"]["rank"] == rep["identifiability"]["parameters"]


def test_a_tracker_frame_far_away_and_turned_any_way_changes_nothing(tmp_path, capsys):
    """The outside check's file with its positions moved 20 m and turned upside down (a rigid
    transform of the tracker frame), no split column, pose_id per configuration: calibrate
    and evaluate give the same held-out statistics as the original file. Catches a
    registration that needs a tracker near the robot or roughly aligned with it."""
    data = _simulate(tmp_path, "--poses", "60", "--validation-fraction", "0.5", "--seed", "9")
    with data.open() as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    ix = [header.index(c) for c in ("x_mm", "y_mm", "z_mm")]
    isplit = header.index("split")
    R = matrix_from_rotvec([2.9, 0.4, -0.3])
    t = np.array([-20000.0, 13000.0, 4000.0])
    files = {}
    for name, move in (("A", False), ("B", True)):
        cal_rows, val_rows = [], []
        for r in rows[1:]:
            r = list(r)
            if move:
                p = R @ np.array([float(r[j]) for j in ix]) + t
                for j, v in zip(ix, p):
                    r[j] = repr(float(v))
            split = r.pop(isplit)
            (cal_rows if split == "calibration" else val_rows).append(r)
        h = [c for c in header if c != "split"]
        write_csv(tmp_path / f"{name}.csv", h, cal_rows)
        write_csv(tmp_path / f"{name}_val.csv", h, val_rows)
        params = tmp_path / f"{name}.json"
        cmd = ["calibrate", str(tmp_path / f"{name}.csv"), "--robot", IRB120, "--model", "serial"]
        assert main([*cmd, "--out", str(params)]) == 0
        capsys.readouterr()
        assert main(["evaluate", str(params), str(tmp_path / f"{name}_val.csv"), "--json"]) == 0
        files[name] = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    a, b = files["A"]["position_mm"], files["B"]["position_mm"]
    assert a["mean"] < 0.2
    assert abs(a["mean"] - b["mean"]) < 1e-6 and abs(a["max"] - b["max"]) < 1e-6


def test_radians_under_a_degree_header_are_refused(tmp_path, capsys, good_file):
    """Joint values written in radians in *_deg columns: calibrate refuses with the cause
    named, nothing written; h4 check lists it. Catches a reader that takes them as tiny
    degrees (the fit would then wander far from any robot)."""
    header, rows = good_file
    jc = [i for i, h in enumerate(header) if h.endswith("_deg")]
    rows = [[repr(math.radians(float(c))) if j in jc else c for j, c in enumerate(r)]
            for r in rows]  # fmt: skip
    bad = tmp_path / "RAD.csv"
    write_csv(bad, header, rows)
    out = tmp_path / "P.json"
    code = main(["calibrate", str(bad), "--robot", IRB120, "--model", "serial", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "look like radians" in err[0], err
    assert not out.exists()
    assert main(["check", str(bad), "--robot", IRB120]) == 2
    assert "look like radians" in capsys.readouterr().out


def test_identifiability_counts_the_target_offsets(tmp_path, capsys, good_file):
    """h4 identifiability on a three-SMR file: the model's 30 parameters plus the nest's 3
    free offset components, all identifiable; the same file with one target: 30 parameters,
    the tool's 3 rotations dependent. Catches offsets left out of the analysis (it would
    report the three-SMR file like a one-SMR one)."""
    header, rows = good_file
    f = tmp_path / "T.csv"
    write_csv(f, header, rows)
    assert main(["identifiability", str(f), "--robot", IRB120, "--model", "serial", "--json"]) == 0
    a = json.loads(capsys.readouterr().out)
    assert (a["parameters"], a["rank"]) == (33, 33)
    it = header.index("target")
    write_csv(f, header, [r for r in rows if r[it] == "smr2"])
    assert main(["identifiability", str(f), "--robot", IRB120, "--model", "serial", "--json"]) == 0
    a = json.loads(capsys.readouterr().out)
    assert (a["parameters"], a["rank"]) == (30, 27)


def test_a_file_in_metres_labelled_mm_is_refused_with_the_cause(tmp_path, capsys, good_file):
    """The three-SMR file's positions divided by 1000 under x_mm,y_mm,z_mm: calibrate
    refuses naming metres (nothing written), h4 check lists it. Catches the units check
    skipped on the target path (the fit would return a robot a thousand times too small)."""
    header, rows = good_file
    ix = [header.index(c) for c in ("x_mm", "y_mm", "z_mm")]
    rows = [[repr(1e-3 * float(c)) if j in ix else c for j, c in enumerate(r)] for r in rows]
    bad = tmp_path / "M.csv"
    write_csv(bad, header, rows)
    out = tmp_path / "P.json"
    code = main(["calibrate", str(bad), "--robot", IRB120, "--model", "serial", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "metres" in err[0], err
    assert not out.exists()
    assert main(["check", str(bad), "--robot", IRB120]) == 2
    assert "metres" in capsys.readouterr().out


def test_per_axis_sigma_columns_weight_like_sigma_mm(tmp_path, good_file):
    """sigma_x_mm,sigma_y_mm,sigma_z_mm equal to sigma_mm give the same parameters to
    rounding; doubling sigma_z_mm alone changes them. Catches the per-axis columns read but
    not used, or used for the wrong axis."""
    header, rows = good_file
    js = header.index("sigma_mm")
    h3 = [h for h in header if h != "sigma_mm"] + ["sigma_x_mm", "sigma_y_mm", "sigma_z_mm"]
    same = [[c for j, c in enumerate(r) if j != js] + [r[js]] * 3 for r in rows]
    zbig = [[c for j, c in enumerate(r) if j != js] + [r[js], r[js], repr(4 * float(r[js]))]
            for r in rows]  # fmt: skip
    out = {}
    for name, hh, rr in (("one", header, rows), ("same", h3, same), ("zbig", h3, zbig)):
        f = tmp_path / f"{name}.csv"
        write_csv(f, hh, rr)
        p = tmp_path / f"{name}.json"
        cmd = ["calibrate", str(f), "--robot", IRB120, "--model", "serial", "--out", str(p)]
        assert main(cmd) == 0
        out[name] = json.loads(p.read_text())["parameters"]
    for n, v in out["one"].items():
        assert abs(out["same"][n] - v) <= 1e-12 * max(abs(v), 1e-9)
    assert max(abs(out["zbig"][n] - v) for n, v in out["one"].items()) > 1e-7
