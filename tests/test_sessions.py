"""Verifying a calibration later (issue 30): a calibration of session 1 judged on a session 2 of
the testbed (the tracker elsewhere, the probe mounted again, another day), against the truth.

The oracle of the calibrated model's error in session 2 comes from the truth files alone: the
calibration predicts in session 1's frames, and the true set-ups say how those map to session
2's (tracker: B2 B1^-1 on the left; probe: T1^-1 T2 on the right), so the prediction in session
2 is B2 B1^-1 cal.predict(q) T1^-1 T2, compared with session 2's true and measured poses. No
registration code takes part in it.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from calib.data.dataset import read_dataset
from calib.errors import CalibError
from calib.fit.calibration import load_calibration
from calib.fit.registration import (
    NewSetUpError,
    check_same_set_up,
    evaluate_registered,
    parse_frames,
)
from testbed.cli import main

SEED = 3
NOISE_MM = 0.05


def _sim(out: Path, *args: object) -> Path:
    assert main(["simulate", "--out", str(out), "--seed", str(SEED), *map(str, args)]) == 0
    return out


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    """Session 1 and 2 of one robot (seed 3, 90 poses each), Model 4 calibrated on session 1."""
    d = tmp_path_factory.mktemp("sessions")
    s1 = _sim(d / "s1.csv")
    s2 = _sim(d / "s2.csv", "--session", 2)
    params = d / "p4.json"
    assert main(["calibrate", str(s1), "--model", "4", "--out", str(params)]) == 0
    return d, s1, s2, params


def _truth(path: Path) -> dict:
    return json.loads(path.with_name(path.stem + ".truth.json").read_text())


def _oracle(cal, t1: dict, t2: dict, q: np.ndarray) -> np.ndarray:
    """The calibration's prediction in session 2's frames, from the true set-ups alone."""
    B1, T1 = np.array(t1["base_T"]), np.array(t1["tool_T"])
    B2, T2 = np.array(t2["base_T"]), np.array(t2["tool_T"])
    return B2 @ np.linalg.inv(B1) @ cal.predict(q) @ np.linalg.inv(T1) @ T2


def _json(capsys) -> dict:
    return json.loads(capsys.readouterr().out)


def test_session_2_is_another_set_up_of_the_same_robot(sessions):
    """The tracker moved by metres and turned, the probe re-mounted by SESSION_MOUNT_MM, the
    lengths grown by another day's strain; the robot's own errors otherwise the same."""
    _d, s1, s2, _ = sessions
    t1, t2 = _truth(s1), _truth(s2)
    B1, B2 = np.array(t1["base_T"]), np.array(t2["base_T"])
    assert np.linalg.norm(B1[:3, 3] - B2[:3, 3]) > 0.5
    T = np.linalg.inv(np.array(t1["tool_T"])) @ np.array(t2["tool_T"])
    assert np.linalg.norm(T[:3, 3]) == pytest.approx(3e-3, rel=1e-9)
    angle = np.degrees(np.arccos((np.trace(T[:3, :3]) - 1) / 2))
    assert angle == pytest.approx(0.5, rel=1e-6)
    e1, e2 = t1["errors"], t2["errors"]
    assert e1["theta_2"] == e2["theta_2"]  # an angle: no thermal growth
    assert e1["a_2"] != e2["a_2"]  # a length: another day's
    assert abs(e2["a_2"] - e1["a_2"]) < 2e-5 * 1.5  # the strain times the nominal length


def test_evaluate_register_gives_the_true_error_of_session_2(sessions, capsys):
    """Registered on session 2's calibration rows, scored on its validation rows: the mean
    position error equals the oracle's against the measurements within a fraction of the noise,
    and the true error (against the noise-free poses) within the noise. Catches the robot's
    parameters left out or refitted, the frames fitted on the rows scored, a wrong frame
    order."""
    _d, s1, s2, params = sessions
    assert main(["evaluate", str(params), str(s2), "--register", "base,tool", "--json"]) == 0
    out = _json(capsys)
    cal = load_calibration(str(params))
    data = read_dataset(s2, cal.model.robot.joint_columns)
    val = data.split("validation")
    t2 = _truth(s2)
    idx = [i for i, s in enumerate(t2["split"]) if s == "validation"]
    pred = _oracle(cal, _truth(s1), t2, val.q)
    measured = np.linalg.norm(pred[:, :3, 3] - val.positions, axis=1).mean() * 1e3
    true = np.linalg.norm(pred[:, :3, 3] - np.array(t2["true_poses"])[idx, :3, 3], axis=1)
    got = out["position_mm"]["mean"]
    assert out["n"] == len(idx)
    assert got == pytest.approx(measured, abs=0.2 * NOISE_MM)
    assert abs(got - true.mean() * 1e3) < np.sqrt(3) * NOISE_MM
    reg = out["registration"]
    assert reg["rows"] == len(data.split("calibration")) and reg["degrees_of_freedom"] == 12
    assert not reg["scored_in_sample"]
    # the registered frames are session 2's true ones, up to the calibration's own base and
    # tool parameters: compare where they put the probe, not the matrices
    assert reg["median_misfit_before_mm"] > 1000 and reg["median_misfit_after_mm"] < 0.2


def test_evaluate_without_register_is_refused_with_the_hint(sessions, capsys):
    _d, s1, s2, params = sessions
    assert main(["evaluate", str(params), str(s2)]) == 2
    errors = [e for e in capsys.readouterr().err.splitlines() if e.startswith("h4: error")]
    err = errors[0] if len(errors) == 1 else ""  # one line (a coverage warning may precede it)
    assert str(s2) in err and "--register base,tool" in err
    # the calibration's own session is not refused
    assert main(["evaluate", str(params), str(s1), "--split", "validation", "--json"]) == 0
    assert _json(capsys)["position_mm"]["mean"] < 0.3


def test_a_remounted_probe_is_refused_and_a_robot_error_is_not(sessions):
    """A probe moved by 30 mm in its own frame (a few centimetres: a rigid change) is refused;
    20 mm errors that vary with the joints (no registration removes them) are not: those are
    the statistics' to show. Catches the threshold in millimetres instead of metres."""
    _d, s1, _s2, params = sessions
    cal = load_calibration(str(params))
    data = read_dataset(s1, cal.model.robot.joint_columns)
    moved = data.positions + np.einsum("nij,j->ni", data.rotations, [0.03, 0.0, 0.0])
    with pytest.raises(NewSetUpError) as exc:
        check_same_set_up(cal, _with_positions(data, moved))
    assert exc.value.misfit == pytest.approx(0.03, rel=0.05)
    assert exc.value.registered < 0.5e-3
    wavy = data.positions + 0.02 * np.sin(5 * data.q[:, :3])
    check_same_set_up(cal, _with_positions(data, wavy))  # not refused
    check_same_set_up(cal, data)


def _with_positions(data, positions):
    from dataclasses import replace

    return replace(data, positions=positions)


def test_frames_are_fitted_on_the_calibration_rows(sessions):
    """A 1 mm shift of the validation rows alone shows as a 1 mm error: the frames were fitted
    on the calibration rows. Fitted on the rows scored, the shift would vanish."""
    _d, _s1, s2, params = sessions
    cal = load_calibration(str(params))
    data = read_dataset(s2, cal.model.robot.joint_columns)
    val = np.array([s == "validation" for s in data.extra["split"]])
    shifted = data.positions + np.where(val[:, None], [1e-3, 0.0, 0.0], 0.0)
    res = evaluate_registered(cal, _with_positions(data, shifted), ("base", "tool"))
    assert res.stats["position_mm"]["mean"] > 0.8
    assert not res.in_sample and res.registration.rows == int((~val).sum())
    assert np.array_equal(res.registration.calibration.x, cal.x)


def test_without_a_split_column_the_output_says_what_was_absorbed(sessions, tmp_path, capsys):
    _d, _s1, s2, params = sessions
    rows = list(csv.reader(s2.open()))
    k = rows[0].index("split")
    plain = tmp_path / "plain.csv"
    with plain.open("w", newline="") as fh:
        csv.writer(fh).writerows([r[:k] + r[k + 1 :] for r in rows])
    assert main(["evaluate", str(params), str(plain), "--register", "base"]) == 0
    out = capsys.readouterr().out
    assert "on 90 rows" in out and "6 degrees of freedom" in out and "absorbed" in out


@pytest.mark.parametrize(
    ("text", "words"),
    [("base,elbow", "'elbow' is not a frame"), ("tool,targets", "tool and targets together"),
     ("", "is not a frame")],
)  # fmt: skip
def test_bad_frames_say_one_line(text, words):
    with pytest.raises(CalibError, match=words):
        parse_frames(text)


def test_register_targets_needs_targets(sessions, capsys):
    _d, _s1, s2, params = sessions
    assert main(["evaluate", str(params), str(s2), "--register", "targets"]) == 2
    assert "has no targets" in capsys.readouterr().err


@pytest.mark.slow
def test_reflectors_re_set_are_registered_by_their_offsets(tmp_path, capsys):
    """SMRs: calibrated on session 1's three reflectors; in session 2 the nest is mounted
    again. Registering the base and every target's offset (positions only: the offsets
    absorb the nest's move) gives the same error as registering base and tool, and the true
    one within the noise."""
    s1 = _sim(tmp_path / "r1.csv", "--targets", 3)
    s2 = _sim(tmp_path / "r2.csv", "--targets", 3, "--session", 2)
    params = tmp_path / "r.json"
    assert main(["calibrate", str(s1), "--model", "4", "--out", str(params)]) == 0
    capsys.readouterr()
    means = {}
    for frames in ("base,targets", "base,tool"):
        assert main(["evaluate", str(params), str(s2), "--register", frames, "--json"]) == 0
        out = _json(capsys)
        means[frames] = out["position_mm"]["mean"]
        dof = out["registration"]["degrees_of_freedom"]
        assert dof == (6 + 9 if frames == "base,targets" else 12)
    assert means["base,targets"] == pytest.approx(means["base,tool"], abs=0.2 * NOISE_MM)
    assert means["base,tool"] < 0.25


CYCLES = 10


def _iso_file(d: Path, s1: Path) -> Path:
    """A verification campaign of session 2: 40 configurations (split=calibration, for the
    registration) and 10 cycles of five poses P1-P5 (split=validation), at joints of
    session 1's file."""
    rows = list(csv.reader(s1.open()))
    head, body = rows[0], rows[1:]
    joints = [c for c in head if c.endswith("_deg")]
    cols = [head.index(c) for c in joints]
    picked = body[:40] + [body[40 + k] for _ in range(CYCLES) for k in range(5)]
    jfile = d / "iso_joints.csv"
    with jfile.open("w", newline="") as fh:
        csv.writer(fh).writerows([joints] + [[r[c] for c in cols] for r in picked])
    out = _sim(d / "iso.csv", "--session", 2, "--joints", jfile, "--validation-fraction", 50 / 90)
    rows = list(csv.reader(out.open()))
    head, body = rows[0], rows[1:]
    k_id, k_split = head.index("pose_id"), head.index("split")
    for i, r in enumerate(body[40:]):
        assert r[k_split] == "validation"
        r[k_id] = f"P{i % 5 + 1}"
        r.append(str(i // 5))
    for r in body[:40]:
        r.append("")
    with out.open("w", newline="") as fh:
        csv.writer(fh).writerows([head + ["cycle"]] + body)
    return out


def test_iso9283_register_reproduces_the_ap_of_the_truth(sessions, capsys):
    """The AP of each pose as h4 iso9283 --register reports it (frames registered on the
    file's calibration rows) against the truth's: the distance of the pose's noise-free
    attained position from the calibration's command in session 2's true frames. The 10
    cycles' barycentre carries sqrt(3) 0.05 / sqrt(10) = 0.027 mm of noise. Catches the frames
    fitted on the cycles (the AP absorbed), the robot's parameters not kept."""
    d, s1, _s2, params = sessions
    iso = _iso_file(d, s1)
    capsys.readouterr()
    assert main(["iso9283", str(iso), str(params), "--register", "base,tool", "--json"]) == 0
    figs = _json(capsys)
    cal = load_calibration(str(params))
    data = read_dataset(iso, cal.model.robot.joint_columns)
    t2 = _truth(iso)
    true = np.array(t2["true_poses"])
    command = _oracle(cal, _truth(s1), t2, data.q)
    ap_true = {f"P{k + 1}": np.linalg.norm(true[40 + k, :3, 3] - command[40 + k, :3, 3]) * 1e3
               for k in range(5)}  # fmt: skip
    got = {p: f["AP_mm"] for p, f in figs.items()}
    assert min(ap_true.values()) > 0.02  # the calibration's error there is worth measuring
    for p in got:
        assert got[p] == pytest.approx(ap_true[p], abs=0.06), p
    assert np.mean(list(got.values())) == pytest.approx(np.mean(list(ap_true.values())), abs=0.03)
    # without --register: refused with the hint, not an AP of metres
    assert main(["iso9283", str(iso), str(params)]) == 2
    assert "--register base,tool" in capsys.readouterr().err


def test_cross_registered_never_registers_on_the_rows_it_scores(sessions):
    """Every other configuration shifted by 1 mm: each half is predicted in frames registered
    on the other, so every row shows the 1 mm (registered on the rows scored, the shift
    would vanish). Catches an in-sample registration in h4 crossvalidate --register."""
    from calib.fit.registration import cross_registered

    _d, _s1, s2, params = sessions
    cal = load_calibration(str(params))
    data = read_dataset(s2, cal.model.robot.joint_columns)
    odd = np.arange(len(data)) % 2 == 1  # one row per configuration, in file order
    shifted = _with_positions(data, data.positions + np.where(odd[:, None], [0, 1e-3, 0], 0.0))
    pred = cross_registered(cal, shifted, ("base", "tool"))
    err = np.linalg.norm(pred[:, :3, 3] - shifted.positions, axis=1)
    assert np.median(err) > 0.8e-3
    plain = cross_registered(cal, data, ("base", "tool"))
    assert np.median(np.linalg.norm(plain[:, :3, 3] - data.positions, axis=1)) < 0.2e-3


def test_cross_registered_keeps_a_configurations_smrs_together():
    """Three SMRs at each of 10 configurations of an IRB 120 (the exact serial truth of
    tests/conftest.py with its target offsets): configuration k03's three rows moved by
    0.02 mm. Its rows are predicted in frames registered on the other half of the
    configurations, so their predictions do not change at all (to rounding); rows of the
    other half do (their frames saw the move). Catches rows, not configurations, dealt into
    the halves (a configuration's other SMRs registering the frames its rows are scored in)."""
    from dataclasses import replace

    from calib.data.dataset import Dataset
    from calib.fit.identify import TargetOffset
    from calib.fit.registration import cross_registered
    from calib.robot.description import load_robot
    from tests.conftest import kinematic_truth, random_q

    robot = load_robot("abb_irb120")
    offsets = ([0.0, 0.0, 0.0], [0.08, 0.0, 0.0], [0.02, 0.06, 0.0])
    targets = tuple(TargetOffset(f"smr{t + 1}", np.array(o), np.zeros(3))
                    for t, o in enumerate(offsets))  # fmt: skip
    cal = replace(kinematic_truth(robot, "serial", seed=2), targets=targets)
    q = np.repeat(random_q(robot, 10, 4), 3, axis=0)
    names = [t.name for t in targets] * 10
    P = cal.predict_targets(q, names)[:, :3, 3]
    extra = {"target": names, "pose_id": [f"k{i // 3:02d}" for i in range(30)]}
    data = Dataset(q, P, np.tile(np.eye(3), (30, 1, 1)), np.zeros(30, bool), extra)
    moved = np.zeros(30, bool)
    moved[9:12] = True  # k03
    shifted = replace(data, positions=P + np.where(moved[:, None], [0.0, 2e-5, 0.0], 0.0))
    before = cross_registered(cal, data, ("base", "tool"))[:, :3, 3]
    after = cross_registered(cal, shifted, ("base", "tool"))[:, :3, 3]
    change = np.linalg.norm(after - before, axis=1)
    assert change[moved].max() < 1e-12, change[moved]
    assert change.max() > 1e-7


@pytest.mark.slow
def test_crossvalidate_register_scores_both_alike(sessions, capsys):
    _d, _s1, s2, _params = sessions
    args = ["crossvalidate", str(s2), "--model", "4", "--folds", "3", "--json"]
    assert main([*args, "--register", "base,tool"]) == 0
    out = _json(capsys)
    assert any("--register base,tool" in n for n in out["notes"])
    pooled = out["pooled"]
    assert pooled["held_out"]["position_mm"]["mean"] < 0.3
    assert pooled["baseline"]["position_mm"]["mean"] > 1.0  # the nominal robot, registered too


@pytest.mark.slow
def test_h4_run_sessions_scores_every_model_in_both_sessions(tmp_path):
    """Two seeds of 40 configurations: every model, nominal included, has its error in its own
    session and after the new set-up; the calibrated models keep theirs (the frames are what
    changed, and the registration takes them), the nominal robot stays millimetres off. Catches
    the set-up left unregistered (metres), the nominal left out or fitted."""
    from testbed.experiments import run_experiment

    out = run_experiment("sessions", seed=0, out=tmp_path / "run", seeds=2, n_poses=40)
    res = json.loads((out / "results.json").read_text())
    assert res["seeds"] == [0, 1] and res["models"][0] == "nominal"
    stats = res["statistics"]
    for m in res["models"]:
        for case in ("own", "later"):
            assert stats[m][case]["position_mm_true"]["mean"] > 0
    assert stats["nominal"]["later"]["position_mm_true"]["mean"] > 1.0
    model4 = stats["parallelogram+compliance"]
    assert model4["later"]["position_mm_true"]["mean"] < 0.3
    assert 0.7 < model4["later_over_own"] < 1.5
    assert all(s[m]["registration_dof"] == 12 for s in res["per_seed"] for m in res["models"])
    assert "after a new set-up" in (out / "summary.md").read_text()
    assert (out / "recording.rrd").stat().st_size > 0


def test_a_calibration_gone_wrong_shows_after_registration(sessions):
    """The robot's parameters are kept, not refitted: a calibration whose a_2 is 0.5 mm off
    shows an error that grows with it on session 2 (refitted on the file, it would read as
    good as the right one)."""
    from dataclasses import replace

    _d, _s1, s2, params = sessions
    cal = load_calibration(str(params))
    x = cal.x.copy()
    x[cal.model.parameters.index("a_2")] += 0.5e-3
    data = read_dataset(s2, cal.model.robot.joint_columns)
    good = evaluate_registered(cal, data, ("base", "tool")).stats["position_mm"]["mean"]
    bad = evaluate_registered(replace(cal, x=x), data, ("base", "tool"))
    assert bad.stats["position_mm"]["mean"] > good + 0.1
    assert np.array_equal(bad.registration.calibration.x, x)


def test_a_tracker_blunder_does_not_move_the_frames(sessions):
    """Three calibration rows 5 mm off (tracker blunders) are left out of the registration, as
    the fit leaves them out: the validation rows' error stays what it was. Without the
    rejection the frames follow the blunders."""
    _d, _s1, s2, params = sessions
    cal = load_calibration(str(params))
    data = read_dataset(s2, cal.model.robot.joint_columns)
    clean = evaluate_registered(cal, data, ("base", "tool"))
    bad = data.positions.copy()
    bad[:3] += [5e-3, -5e-3, 5e-3]  # rows 0-2 are calibration rows
    res = evaluate_registered(cal, _with_positions(data, bad), ("base", "tool"))
    assert res.registration.rejected == (0, 1, 2)
    assert res.stats["position_mm"]["mean"] == pytest.approx(
        clean.stats["position_mm"]["mean"], abs=0.01
    )
