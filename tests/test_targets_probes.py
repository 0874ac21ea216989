"""Multi-target campaigns beyond the fit (issue 14): `h4 check` listing every target and sigma
mistake at once, pose selection that picks configurations with all their targets' rows, and
several 6-DoF probes per configuration.

Oracles: hand-made bad files; an information matrix built here from finite differences of the
target points' positions (the model's forward poses moved by hand to each target, offsets as
separate unknowns), not from calib.fit.targets' Jacobian; a kinematic truth of calib's own model
with errors on every parameter (exact data, so the fit must reach rounding)."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from calib.data.dataset import Dataset, read_dataset
from calib.design.bound import design_bound
from calib.design.target_selection import select_target_configurations
from calib.fit.calibration import calibration_from_dict
from calib.fit.models import make_model
from calib.fit.target_rows import make_rows
from calib.fit.targets import identify_targets
from calib.robot.description import load_robot
from calib.robot.transforms import matrix_from_rotvec, rotvec_from_matrix, transform_from_rt
from testbed.cli import main
from tests.conftest import probe_frame, random_q, simulated_irb120_smrs, tracker_frame, write_csv

IRB120 = "abb_irb120"


@pytest.fixture(scope="module")
def irb120():
    return load_robot(IRB120)


@pytest.fixture(scope="module")
def smr_file(tmp_path_factory):
    """A simulated three-SMR campaign of the IRB 120 (every target seen everywhere)."""
    return simulated_irb120_smrs(tmp_path_factory.mktemp("smr") / "GOOD.csv", "--seed", "3")


def test_check_lists_the_four_target_and_sigma_mistakes_at_once(tmp_path, capsys, smr_file):
    """An empty target cell (line 3), a target twice in one configuration (line 6, the same
    configuration as line 5), a zero sigma (line 8) and a negative sigma (line 10): `h4 check`
    names all four, each with its row and column, in the text report and in the JSON, and
    exits 2; the good file exits 0. Catches a checker that stops at the first finding (as
    calibrate does), a zero sigma let through as an infinite weight, and a duplicate target
    looked for across the whole file instead of per configuration (the good file would fail:
    every configuration has the same three targets)."""
    header, rows = smr_file
    rows = [list(r) for r in rows]
    t, s = header.index("target"), header.index("sigma_mm")
    rows[1][t] = ""  # line 3
    assert rows[4][header.index("pose_id")] == rows[3][header.index("pose_id")]
    rows[4][t] = rows[3][t]  # line 6: line 5's target, in line 5's configuration
    rows[6][s] = "0"  # line 8
    rows[8][s] = "-0.02"  # line 10
    bad = tmp_path / "BAD.csv"
    write_csv(bad, header, rows)
    assert main(["check", str(bad), "--robot", IRB120]) == 2
    text = capsys.readouterr().out
    errors = [ln.strip() for ln in text.splitlines() if ln.strip().startswith("error:")]
    expected = {
        "row 3, column target": "empty target name",
        "row 6, column target": "twice in one configuration",
        "row 8, column sigma_mm": "sigma must be a positive number, got 0",
        "row 10, column sigma_mm": "sigma must be a positive number, got -0.02",
    }
    assert len(errors) == 4, text
    for where, says in expected.items():
        assert any(where in e and says in e for e in errors), (where, text)
    assert main(["check", str(bad), "--robot", IRB120, "--json"]) == 2
    rep = json.loads(capsys.readouterr().out)
    assert not rep["usable"]
    found = {(f["row"], f["column"]) for f in rep["findings"] if f["fatal"]}
    assert found == {(3, "target"), (6, "target"), (8, "sigma_mm"), (10, "sigma_mm")}, found
    good = tmp_path / "GOOD.csv"
    write_csv(good, header, smr_file[1])
    assert main(["check", str(good), "--robot", IRB120]) == 0
    assert "error:" not in capsys.readouterr().out


# --- pose selection: configurations with all their targets' rows -----------------------------

NEST = {"smr1": np.zeros(3), "smr2": np.array([0.08, 0, 0]), "smr3": np.array([0.03, 0.065, 0])}


def _smr_pool(robot, n=40, seed=0, missing=0.25):
    """A three-SMR pool of the nominal IRB 120 (so the registration is exact: the oracle below
    linearises where the candidate set does), a tracker metres away, targets missing at random
    (at least one seen per configuration), a sigma of its own per row. Returns the Dataset and
    what built it."""
    model = make_model("serial", robot)
    rng = np.random.default_rng(seed)
    B, T = tracker_frame(rng), probe_frame(rng)
    q = random_q(robot, n, 40 + seed)
    probe = model.evaluate(q, np.zeros(len(model.parameters)), base_T=B, tool_T=T).poses
    Q, P, names, pose_id, sig = [], [], [], [], []
    for i in range(n):
        seen = [t for t in NEST if rng.random() >= missing] or ["smr1"]
        for t in seen:
            Q.append(q[i])
            P.append(probe[i, :3, :3] @ NEST[t] + probe[i, :3, 3])
            names.append(t)
            pose_id.append(str(i))
            sig.append(rng.uniform(0.03, 0.12))  # mm
    m = len(Q)
    data = Dataset(
        q=np.array(Q), positions=np.array(P), rotations=np.tile(np.eye(3), (m, 1, 1)),
        has_orientation=np.zeros(m, dtype=bool),
        extra={"target": names, "pose_id": pose_id, "sigma_mm": [repr(s) for s in sig]},
        rows=np.arange(m) + 2, path="POOL.csv",
    )  # fmt: skip
    return model, data, B, T, np.array(sig) * 1e-3


def _oracle_blocks(model, data, B, T, sig, free):
    """Per configuration (pose_id), the stacked weighted position rows of every target seen
    there by central differences of p = (B F(q, x) T) [o_t; 1] in (x, free offset components):
    written here, independent of calib.fit.targets' analytic Jacobian and of its grouping. Also
    every row's unweighted Jacobian (for the validation weight)."""
    nx = len(model.parameters)
    names = list(model.parameters) + [f"{t}_{'xyz'[c]}" for t, c in free]

    def points(x, offsets):
        poses = model.evaluate(data.q, x, base_T=B, tool_T=T).poses
        o = np.array([offsets[t] for t in data.extra["target"]])
        return np.einsum("nij,nj->ni", poses[:, :3, :3], o) + poses[:, :3, 3]

    h = 1e-6
    J = np.zeros((len(data), 3, len(names)))
    for j in range(len(names)):
        xs = []
        for s in (+1, -1):
            x = np.zeros(nx)
            off = {t: o.copy() for t, o in NEST.items()}
            if j < nx:
                x[j] = s * h
            else:
                t, c = free[j - nx]
                off[t][c] += s * h
            xs.append(points(x, off))
        J[:, :, j] = (xs[0] - xs[1]) / (2 * h)
    blocks: dict[str, list[np.ndarray]] = {}
    for i, p in enumerate(data.extra["pose_id"]):
        blocks.setdefault(p, []).append(J[i] / sig[i])
    return names, {p: np.concatenate(b) for p, b in blocks.items()}, J


def test_selection_of_an_smr_pool_scores_configurations_with_all_their_targets(irb120):
    """A 40-configuration pool of three SMRs, a quarter of the points out of sight, a sigma per
    row: `h4 select`'s library path chooses k configurations, and its `validation` value (the
    expected RMS error of the targets' predicted positions over the pool's points) equals the
    one computed here from finite-difference blocks: each chosen configuration's rows of every
    target seen there, stacked, with the nest's three free offset components among the
    parameters. Catches blocks of one target per configuration (the information of the
    others missing), the offsets left out of the parameters (a smaller variance), rows chosen
    instead of configurations (indices past the configuration count, or k rows' information),
    and each row's own sigma ignored."""
    model, data, B, T, sig = _smr_pool(irb120)
    k = 14
    sel, tc = select_target_configurations(model, data, k, "validation")
    cands = tc.candidates
    free = [("smr2", 0), ("smr3", 0), ("smr3", 1)]
    names, blocks, J = _oracle_blocks(model, data, B, T, sig, free)
    assert cands.parameters == tuple(names) and tc.dropped == {}
    assert cands.q.shape[0] == len(blocks) == 40  # one candidate per configuration
    assert len(sel.indices) == k and len(set(sel.indices.tolist())) == k
    chosen_rows = tc.rows_of(sel)
    chosen_ids = {data.extra["pose_id"][i] for _, i in chosen_rows}
    assert len(chosen_ids) == k  # whole configurations ...
    assert len(chosen_rows) == sum(len(blocks[p]) // 3 for p in chosen_ids)  # ... every row
    assert sum(len(blocks[p]) // 3 for p in chosen_ids) > k  # and several targets per one
    M = sum(blocks[p].T @ blocks[p] for p in chosen_ids)
    Jp = J.reshape(-1, J.shape[-1])
    expected = math.sqrt(np.trace(np.linalg.solve(M, Jp.T @ Jp)) / len(data)) * 1e3
    assert sel.value == pytest.approx(expected, rel=1e-5), (sel.value, expected)
    assert design_bound(cands).rms_bound(k) <= sel.value  # the pool's certified floor holds
    # the selection helped: a random k configurations of the pool predict worse
    rng = np.random.default_rng(1)
    ids = sorted(blocks)
    for _ in range(5):
        pick = rng.choice(len(ids), k, replace=False)
        Mr = sum(blocks[ids[i]].T @ blocks[ids[i]] for i in pick)
        rand = math.sqrt(np.trace(np.linalg.solve(Mr, Jp.T @ Jp)) / len(data)) * 1e3
        assert rand > expected


def test_h4_select_on_a_target_file_writes_whole_configurations(tmp_path, capsys, smr_file):
    """`h4 select` on a three-SMR campaign file: K configurations, each written with every one
    of its rows (the same rank on all of them, the file line in candidate_row), nothing else.
    Catches a CLI that picks K rows (K lines out, configurations cut apart) or writes one row
    per chosen configuration."""
    header, rows = smr_file
    pool = tmp_path / "POOL.csv"
    write_csv(pool, header, rows)
    out = tmp_path / "CHOSEN.csv"
    cmd = ["select", str(pool), "--robot", IRB120, "--model", "serial", "--k", "8"]
    assert main([*cmd, "--criterion", "validation", "--out", str(out)]) == 0
    assert "(24 rows)" in capsys.readouterr().out
    with out.open() as fh:
        got = list(csv.DictReader(fh))
    pid = header.index("pose_id")
    by_rank: dict[str, set[str]] = {}
    for r in got:
        by_rank.setdefault(r["selection_rank"], set()).add(r["pose_id"])
        assert rows[int(r["candidate_row"]) - 2][pid] == r["pose_id"]  # the row it came from
    assert sorted(by_rank, key=int) == [str(i) for i in range(8)]
    assert all(len(p) == 1 for p in by_rank.values())
    chosen = {p for ps in by_rank.values() for p in ps}
    assert len(chosen) == 8
    assert len(got) == sum(1 for r in rows if r[pid] in chosen)  # every row of each, no other


# --- several 6-DoF probes per configuration ---------------------------------------------------


def _mixed_campaign(robot, seed, n, missing=0.2):
    """A kinematic truth (serial model of the IRB 120, errors on every parameter, a tracker
    metres away turned any way) measured by two 6-DoF probes and two SMRs per configuration,
    each out of sight at random: rows (q, positions, rotations, has_orientation, names) and the
    truth. probe_a (first by name) is the probe frame; probe_b sits at its own frame in it."""
    model = make_model("serial", robot)
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1e-3, 1e-3, len(model.parameters))
    B, T = tracker_frame(rng), probe_frame(rng)
    frames = {
        "probe_a": np.eye(4),
        "probe_b": transform_from_rt(matrix_from_rotvec([0.4, -1.1, 0.7]), [0.06, -0.03, 0.02]),
        "s1": transform_from_rt(np.eye(3), [0.03, 0.05, -0.01]),
        "s2": transform_from_rt(np.eye(3), [-0.04, 0.02, 0.03]),
    }
    q = random_q(robot, n, 300 + seed)
    probe = model.evaluate(q, x, base_T=B, tool_T=T).poses
    Q, P, R, has, names = [], [], [], [], []
    for i in range(n):
        seen = [t for t in frames if rng.random() >= missing] or ["probe_a"]
        for t in seen:
            pose = probe[i] @ frames[t]
            Q.append(q[i])
            P.append(pose[:3, 3])
            R.append(pose[:3, :3])
            has.append(t.startswith("probe"))
            names.append(t)
    return model, x, B, T, frames, (np.array(Q), np.array(P), np.array(R), np.array(has), names)


def test_two_6dof_probes_and_two_smrs_recover_every_frame_exactly(irb120):
    """Two 6-DoF probes and two SMRs in one campaign, a fifth of them out of sight at random,
    exact data: the fit recovers the second probe's frame in the first's (offset to 1e-6 m,
    rotation to 1e-6 deg), the SMRs' offsets to 1e-6 m, and predicts held-out poses of every
    target to 1e-4 mm and 1e-5 deg, also after PARAMS.json is written and read back. Catches
    the old refusal of a second 6-DoF probe, a second probe whose rotation is not a parameter
    (its orientation rows would not fit: errors of degrees), a wrong sign or frame of its
    rotation's Jacobian (no convergence to rounding), and a rotation lost in PARAMS.json."""
    model, x, B, T, frames, (Q, P, R, has, names) = _mixed_campaign(irb120, 5, 60)
    assert len(set(names)) == 4 and not all(has) and any(has)
    rows = make_rows(Q, P, R, has_orientation=has, target=names)
    cal = identify_targets(model, rows, robust=False)
    assert cal.dropped == () and cal.converged
    got = {t.name: t for t in cal.targets}
    assert got["probe_a"].rotation is None and np.abs(got["probe_a"].offset).max() == 0
    for name in ("probe_b", "s1", "s2"):
        assert np.abs(got[name].offset - frames[name][:3, 3]).max() < 1e-6, name
    rb = got["probe_b"].rotation
    assert rb is not None and got["s1"].rotation is None
    assert _angle_deg(rb, frames["probe_b"][:3, :3]) < 1e-6
    again = calibration_from_dict(json.loads(cal.to_json()))
    qv = random_q(irb120, 25, 999)
    held = model.evaluate(qv, x, base_T=B, tool_T=T).poses
    for c in (cal, again):
        for name, F in frames.items():
            want = held @ F
            pred = c.predict_targets(qv, [name] * len(qv))
            assert np.abs(pred[:, :3, 3] - want[:, :3, 3]).max() * 1e3 < 1e-4, name
            if name.startswith("probe"):
                assert _angle_deg(pred[:, :3, :3], want[:, :3, :3]).max() < 1e-5, name


def _angle_deg(A, B):
    return np.degrees(np.linalg.norm(rotvec_from_matrix(A @ np.swapaxes(B, -1, -2)), axis=-1))


def test_simulated_campaign_of_two_probes_and_two_smrs_calibrates_to_rounding(tmp_path, capsys):
    """`h4 simulate --targets 2 --probes 2` (the MuJoCo testbed, noise-free, no gravity):
    qw..qz on the probes' rows only, and `h4 calibrate` recovers the truth file's frames (the
    second probe's offset and rotation, the SMRs' offsets, to 1e-6 m / 1e-6 deg) and predicts
    the held-out rows of every target to 1e-4 mm and 1e-5 deg (checked against the truth
    file and by `h4 evaluate`). Catches a simulated second probe written in another frame
    than the truth says, and quaternion cells written on a reflector's row."""
    data = tmp_path / "DATA.csv"
    assert main([
        "simulate", "--robot", IRB120, "--targets", "2", "--probes", "2", "--poses", "50",
        "--validation-fraction", "0.4", "--no-gravity", "--noise-mm", "0", "--noise-deg", "0",
        "--noise-ppm", "0", "--seed", "4", "--out", str(data),
    ]) == 0  # fmt: skip
    truth = json.loads(data.with_name("DATA.truth.json").read_text())
    params = tmp_path / "PARAMS.json"
    cmd = ["calibrate", str(data), "--robot", IRB120, "--model", "serial", "--out", str(params)]
    assert main([*cmd, "--prior", "none"]) == 0  # exact data: the plain fit, not the MAP
    cal = calibration_from_dict(json.loads(params.read_text()))
    d = read_dataset(data, cal.model.robot.joint_columns)
    assert set(d.extra["target"]) == {"probe1", "probe2", "smr1", "smr2"}
    assert np.array_equal(d.has_orientation, [t.startswith("probe") for t in d.extra["target"]])
    got = {t.name: t for t in cal.targets}
    for name, F in truth["target_frames"].items():
        F = np.array(F)
        assert np.abs(got[name].offset - F[:3, 3]).max() < 1e-6, name
        R = np.eye(3) if got[name].rotation is None else got[name].rotation
        assert _angle_deg(R, F[:3, :3]) < 1e-6, name
    assert got["probe2"].rotation is not None
    val = np.array([s == "validation" for s in d.extra["split"]])
    names = [t for t, v in zip(d.extra["target"], val) if v]
    pred = cal.predict_targets(d.q[val], names)
    true = np.array(truth["true_poses"])[val]
    assert np.abs(pred[:, :3, 3] - true[:, :3, 3]).max() * 1e3 < 1e-4
    probe = np.array([n.startswith("probe") for n in names])
    assert _angle_deg(pred[probe, :3, :3], true[probe, :3, :3]).max() < 1e-5
    capsys.readouterr()
    assert main(["evaluate", str(params), str(data), "--split", "validation", "--json"]) == 0
    stats = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert stats["position_mm"]["max"] < 1e-4 and stats["orientation_deg"]["max"] < 1e-5


def _summary_rows(text: str) -> dict[str, list[str]]:
    """The targets table of a summary: target name -> its cells after the name."""
    head = next(i for i, ln in enumerate(text.splitlines()) if ln.startswith("| target |"))
    rows = {}
    for ln in text.splitlines()[head + 2 :]:
        if not ln.startswith("|"):
            break
        cells = [c.strip() for c in ln.strip("|").split("|")]
        rows[cells[0]] = cells[1:]
    return rows


def test_summary_shows_each_extra_probes_rotation_in_degrees_with_its_std(tmp_path):
    """`h4 calibrate` on a noisy simulated campaign of two 6-DoF probes and two SMRs: the
    summary's targets table gives probe2's rotation in the probe frame as a rotation vector in
    degrees and its std in degrees, matching PARAMS.json's `rotation` (converted here by
    scipy, not calib) and `rotation_std_rad` to the printed digits, near the truth file's
    frame (within 5 std + 0.001 deg), and a non-zero std; probe1 is named the probe frame and
    the SMRs position only. Catches the rotations left out of the summary (the old table had
    offsets only), radians printed as degrees, the transposed (inverse) rotation, and the
    offset's std printed as the rotation's."""
    from scipy.spatial.transform import Rotation

    data = tmp_path / "DATA.csv"
    assert main([
        "simulate", "--robot", IRB120, "--targets", "2", "--probes", "2", "--poses", "60",
        "--validation-fraction", "0.3", "--seed", "6", "--out", str(data),
    ]) == 0  # fmt: skip
    params = tmp_path / "PARAMS.json"
    cmd = ["calibrate", str(data), "--robot", IRB120, "--model", "serial", "--out", str(params)]
    assert main(cmd) in (0, 3)  # 3: a doubtful result still writes its files
    saved = {t: v for t, v in json.loads(params.read_text())["targets"].items()}
    truth = json.loads(data.with_name("DATA.truth.json").read_text())["target_frames"]
    rows = _summary_rows(tmp_path.joinpath("PARAMS.summary.md").read_text())
    assert set(rows) == {"probe1", "probe2", "smr1", "smr2"}
    rotvec_deg, std_deg = (np.array([float(v) for v in c.split(",")]) for c in rows["probe2"][2:4])
    want = Rotation.from_matrix(np.array(saved["probe2"]["rotation"])).as_rotvec(degrees=True)
    want_std = np.degrees(saved["probe2"]["rotation_std_rad"])
    np.testing.assert_allclose(rotvec_deg, want, atol=6e-6)
    np.testing.assert_allclose(std_deg, want_std, atol=6e-6)
    assert std_deg.min() > 0
    true = Rotation.from_matrix(np.array(truth["probe2"])[:3, :3]).as_rotvec(degrees=True)
    assert np.all(np.abs(rotvec_deg - true) < 5 * std_deg + 1e-3), (rotvec_deg, true, std_deg)
    assert rows["probe1"][2] == "the probe frame"
    assert all(rows[s][2].startswith("(a reflector") for s in ("smr1", "smr2"))
