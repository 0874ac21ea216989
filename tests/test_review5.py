"""Review 5: tests written against the mutations of review 5 (scripts/mutate.py, its block), in
the modules no mutation had looked at: the dataset readers' units, the ISO 9283 figures and
table, the payload and compensate flags, select and the exit statuses, the exported serial
chain's limits, the limits' boundaries, the simulated tracker's nest and range noise, the gym
environment's observation and truncation, a target campaign's candidates, the recordings'
units. Each oracle is outside the code under test: numbers typed by hand, a homogeneous
product written here, the corners of the joint box, the file's own columns.

Two real bugs, fixed: `h4 compensate`'s targets reader knew only `x_mm` and `*_deg` (a
program in `*_rad` was ignored and echoed into JOINTS.csv beside the `*_deg` columns, a file
h4 then refused as mixed units; `x_m` was a missing column), and `h4 simulate --probes N
--targets M` named the reflectors' rows after the probes when the last probe was never seen.
"""

from __future__ import annotations

import csv
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from calib.cli import main
from calib.errors import CalibError
from calib.robot.description import load_robot

H4_RAD = ["q1_rad", "q2_rad", "q2p_rad", "q4_rad", "q5_rad", "q6_rad"]


@pytest.fixture(scope="module")
def h4():
    return load_robot("smart_h4")


def _write(path: Path, header: list[str], rows: list[list[object]]) -> Path:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows([[str(c) for c in r] for r in rows])
    return path


def _read_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    with path.open() as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


# --- calib/data/dataset.py: units, the quaternion's norm, split cells ---------------------------

Q_RAD = [0.1, -1.5, -3.0, 0.2, 0.3, -0.4]
P_M = [1.25, -0.5, 2.0]


def test_a_file_in_metres_and_radians_is_read_as_its_numbers(tmp_path, h4):
    """x_m,y_m,z_m and *_rad columns hold SI already: read as typed, bit for bit (not as
    millimetres, not as degrees). Catches a reader that scales every position by 1e-3 or turns
    every joint through math.radians whatever the header says."""
    from calib.data.dataset import read_dataset

    path = _write(tmp_path / "si.csv", [*H4_RAD, "x_m", "y_m", "z_m"], [[*Q_RAD, *P_M]])
    d = read_dataset(path, h4.joint_columns)
    assert d.q[0].tolist() == Q_RAD
    assert d.positions[0].tolist() == P_M


def test_a_quaternion_of_norm_1_2_is_refused_naming_the_row(tmp_path, h4):
    """A typo in one quaternion cell (qw 1.2): a one-line refusal naming file and row, not a
    silently normalised rotation. Catches a norm tolerance of 0.5."""
    from calib.data.dataset import read_dataset

    header = [*h4.joint_columns, "x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz"]
    rows = [
        [0, -90, -187, 0, 0, 0, 1, 2, 3, 1, 0, 0, 0],
        [0, -90, -187, 0, 0, 0, 1, 2, 3, 1.2, 0, 0, 0],
    ]
    path = _write(tmp_path / "q.csv", header, rows)
    with pytest.raises(CalibError) as exc:
        read_dataset(path, h4.joint_columns)
    assert str(path) in str(exc.value) and "row 3" in str(exc.value) and "1.2" in str(exc.value)


def test_split_cells_with_spaces_select_their_rows(tmp_path, h4):
    """`calibration ` and ` validation` (a space beside the comma) pass the split check, so they
    must select their rows: row 2 is the calibration row, row 3 the validation row. Catches a
    split() that compares the cells unstripped (no row has split = calibration)."""
    from calib.data.dataset import read_dataset

    header = ["split", *h4.joint_columns, "x_mm", "y_mm", "z_mm"]
    rows = [
        ["calibration ", 1, -90, -187, 0, 0, 0, 1, 2, 3],
        [" validation", 2, -90, -187, 0, 0, 0, 4, 5, 6],
    ]
    d = read_dataset(_write(tmp_path / "s.csv", header, rows), h4.joint_columns)
    cal, val = d.split("calibration"), d.split("validation")
    assert cal.rows.tolist() == [2] and val.rows.tolist() == [3]
    assert cal.positions[0].tolist() == pytest.approx([1e-3, 2e-3, 3e-3], abs=1e-15)


# --- calib/use/iso9283.py: the components, the orientation RP, the table ----------------------


def _pose(p_mm, a_deg: float = 0.0) -> np.ndarray:
    """A pose at p_mm [mm] turned by a_deg about x (R = Rx(a): rpy (a, 0, 0))."""
    c, s = math.cos(math.radians(a_deg)), math.sin(math.radians(a_deg))
    T = np.eye(4)
    T[:3, :3] = [[1, 0, 0], [0, c, -s], [0, s, c]]
    T[:3, 3] = 1e-3 * np.asarray(p_mm, dtype=float)
    return T


@pytest.fixture(scope="module")
def figures():
    """Four cycles at (1, 2, 3) mm +- 1 mm along x (every distance from the barycentre 1 mm:
    S_l = 0, RP = 1 mm; AP = sqrt(1 + 4 + 9) mm, APx 1, APy 2, APz 3) turned 0.1, 0.2, 0.3,
    0.2 deg about x against a command at the origin (APa = 0.2 deg; S_a = sqrt(0.02 / 3) deg
    with n - 1, RPa = 3 S_a)."""
    from calib.use.iso9283 import pose_figures

    attained = np.array(
        [_pose([0, 2, 3], 0.1), _pose([2, 2, 3], 0.2), _pose([0, 2, 3], 0.3), _pose([2, 2, 3], 0.2)]
    )
    return pose_figures(attained, np.eye(4), "P1")


def test_iso9283_components_and_orientation_repeatability_by_hand(figures):
    """Catches APy reported from the z component and RPa from the population std (n)."""
    d = figures.to_dict()
    assert (d["APx_mm"], d["APy_mm"], d["APz_mm"]) == pytest.approx((1, 2, 3), abs=1e-9)
    assert d["AP_mm"] == pytest.approx(math.sqrt(14), abs=1e-9)
    assert d["RP_mm"] == pytest.approx(1.0, abs=1e-9)
    assert d["APa_deg"] == pytest.approx(0.2, abs=1e-9)
    assert d["RPa_deg"] == pytest.approx(3 * math.sqrt(0.02 / 3), abs=1e-9)


def test_iso9283_table_columns_are_what_their_headers_say(figures):
    """h4 iso9283's Markdown table: the AP [mm] column holds AP (3.7417), RP [mm] holds RP
    (1.0000), APa [deg] 0.2000. Catches AP and RP swapped in the row."""
    from calib.use.iso9283 import figures_table_markdown

    lines = figures_table_markdown({"P1": figures}).splitlines()
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    row = [c.strip() for c in lines[2].strip("|").split("|")]
    cell = dict(zip(head, row, strict=True))
    assert cell["AP [mm]"] == f"{math.sqrt(14):.4f}" and cell["RP [mm]"] == "1.0000"
    assert cell["APa [deg]"] == "0.2000" and cell["n"] == "4"


# --- h4 compensate: its columns, the program note, the payload flags -------------------------


@pytest.fixture(scope="module")
def compensated(tmp_path_factory, h4):
    """h4 compensate of four targets that a kinematic truth reaches at joints q (the truth's
    own predictions, in the tracker frame), rows 2-5 of the targets file."""
    from calib.data.dataset import dataset_csv
    from tests.conftest import kinematic_truth, random_q

    d = tmp_path_factory.mktemp("compensated")
    cal = kinematic_truth(h4, "parallelogram")
    (d / "P.json").write_text(cal.to_json())
    q = random_q(h4, 4, 7)
    (d / "T.csv").write_text(dataset_csv(q, cal.predict(q), {"pose_id": ["a", "b", "c", "d"]}))
    assert main(["compensate", str(d / "P.json"), str(d / "T.csv"), "--out", str(d / "J.csv")]) == 0
    return q, *_read_csv(d / "J.csv"), d


def test_compensate_nominal_columns_are_degrees_and_target_rows_the_lines(compensated):
    """JOINTS.csv's *_nominal_deg columns: the nominal robot's solution, which differs from
    the truth's joints q by the truth's small errors (within a degree here), in degrees;
    target_row: the target's line in its file (header = line 1: rows 2-5). Catches the
    nominal joints written in radians and a target_row one line early."""
    q, header, rows, _ = compensated
    nominal = [c for c in header if c.endswith("_nominal_deg")]
    assert len(nominal) == 6
    got = np.array([[float(r[header.index(c)]) for c in nominal] for r in rows])
    np.testing.assert_allclose(got, np.degrees(q), atol=1.0)
    assert [int(r[header.index("target_row")]) for r in rows] == [2, 3, 4, 5]
    assert [r[header.index("pose_id")] for r in rows] == ["a", "b", "c", "d"]


def test_compensate_reads_targets_in_metres_and_radians_as_in_mm_and_degrees(compensated):
    """The same targets file with x_m,y_m,z_m and the program's joints as *_rad (the spellings
    a dataset may use, docs/interfaces.md): the same JOINTS.csv, header and joints (to 1e-6
    deg). Before review 5 read_targets knew only x_mm and *_deg: x_m was a missing column and
    *_rad columns were taken for other columns, the program's joints ignored and echoed into
    JOINTS.csv beside the *_deg ones (a file h4's reader refuses: mixed units). Catches the
    units not resolved and *_rad joints read as degrees."""
    _, header, rows, d = compensated
    th, tr = _read_csv(d / "T.csv")
    si_header = [c.replace("_mm", "_m").replace("_deg", "_rad") for c in th]
    scale = [
        1e-3 if c.endswith("_mm") else math.pi / 180 if c.endswith("_deg") else None for c in th
    ]
    si_rows = [[v if k is None else repr(k * float(v)) for v, k in zip(r, scale)] for r in tr]
    _write(d / "T_si.csv", si_header, si_rows)
    argv = ["compensate", str(d / "P.json"), str(d / "T_si.csv"), "--out", str(d / "J_si.csv")]
    assert main([*argv, "--program"]) == 0
    h2, r2 = _read_csv(d / "J_si.csv")
    assert h2 == header
    joints = [i for i, c in enumerate(header) if c.endswith("_deg") and c != "target_row"]
    got = np.array([[float(r[i]) for i in joints] for r in r2])
    want = np.array([[float(r[i]) for i in joints] for r in rows])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)


def test_compensate_calls_only_strictly_increasing_pose_ids_a_program():
    """The note on --program: p1, p2, p3 counts up; p1, p1, p2 (a point measured twice) and
    p3, p2 do not. Catches a non-strict comparison."""
    from calib.cli.compensate import _ordered

    assert _ordered(["p1", "p2", "p3"]) and _ordered(["a 7", "b 9"])
    assert not _ordered(["p1", "p1", "p2"]) and not _ordered(["p3", "p2"])
    assert not _ordered(["p1"]) and not _ordered(["p1", "x"])


def test_calibrate_payload_com_flag_is_x_y_z_in_millimetres():
    """h4 calibrate --payload-kg 5 --payload-com-mm 10,20,30: PARAMS.json's payload is 5 kg at
    (0.01, 0.02, 0.03) m. Catches the centre of mass taken as metres or its axes swapped."""
    from types import SimpleNamespace

    from calib.cli.calibrate import _carried_payload

    got = _carried_payload(SimpleNamespace(payload_kg=5.0, payload_com_mm="10,20,30"))
    assert got["payload"]["mass_kg"] == 5.0
    assert got["payload"]["com_m"] == pytest.approx([0.01, 0.02, 0.03], abs=1e-15)


def test_compensate_payload_com_flag_is_x_y_z_in_millimetres(monkeypatch, tmp_path, h4):
    """h4 compensate --payload-kg 5 --payload-com-mm 10,20,30 hands the payload change a
    centre of mass (0.01, 0.02, 0.03) m in the probe frame (with_payload replaced here by a
    probe that records it). Catches the axes swapped."""
    import calib.use.payload as payload
    from tests.conftest import kinematic_truth

    class Seen(Exception):
        pass

    def record(cal, new, calibrated_with, stiffness):
        raise Seen(new)

    monkeypatch.setattr(payload, "with_payload", record)
    (tmp_path / "P.json").write_text(kinematic_truth(h4, "parallelogram+compliance").to_json())
    _write(tmp_path / "T.csv", ["x_mm", "y_mm", "z_mm"], [[1000, 0, 1000]])
    argv = ["compensate", str(tmp_path / "P.json"), str(tmp_path / "T.csv"), "--out",
            str(tmp_path / "J.csv"), "--payload-kg", "5", "--payload-com-mm", "10,20,30",
            "--calibration-payload-kg", "0", "--joint-stiffness", "2=1.5e6,2p=1.5e6"]  # fmt: skip
    with pytest.raises(Seen) as exc:
        main(argv)
    new = exc.value.args[0]
    assert new.mass_kg == 5.0 and new.com == pytest.approx((0.01, 0.02, 0.03), abs=1e-15)
    assert not (tmp_path / "J.csv").exists()


# --- calib/use/export.py: the serial chain's joint limits --------------------------------------


def test_serial_chain_limits_are_the_range_over_the_joint_box(h4):
    """The exported serial chain of the Smart H4 (its virtual joint a combination of q2 and q2p
    of opposite signs): each chain joint's limits are the smallest and largest value of its
    combination over the controller's joint box, found here at the box's 64 corners (a linear
    function's extremes). Catches interval arithmetic that forgets a negative coefficient
    (lower limit from every joint's lower limit)."""
    import itertools

    from calib.use.export import serial_chain
    from tests.conftest import kinematic_truth

    chain = serial_chain(kinematic_truth(h4, "serial"))
    corners = np.array(list(itertools.product(*zip(h4.lower, h4.upper, strict=True))))
    mixed = 0
    for joint, (lo, hi) in zip(chain.joints, chain.robot.limits, strict=True):
        v = corners @ np.asarray(joint.coeffs)
        assert (lo, hi) == pytest.approx((v.min(), v.max()), abs=1e-12), joint.name
        mixed += min(joint.coeffs) < 0 < max(joint.coeffs)
    assert mixed  # the virtual joint: the case the interval arithmetic is about


# --- calib/robot/sampling.py: the limits' boundaries -------------------------------------------


def test_a_joint_at_its_limit_is_within_and_a_loop_angle_at_its_limit_is_not(h4):
    """within_limits: the joint limits are closed (the joint rule's representatives, and a
    controller, take a joint at its limit) and the loop angle's open ("strictly inside": at
    the limit the parallelogram folds flat). The boundary configurations are built here: a
    joint set to its limit, the description's loop-angle limits set to the loop angle at home.
    Catches open joint limits and closed loop-angle limits."""
    from calib.robot.sampling import gamma_of, within_limits

    q = np.array([h4.home], dtype=float)
    assert within_limits(h4, q)[0]
    for j in range(len(h4.joints)):
        for limit in (h4.lower[j], h4.upper[j]):
            qj = q.copy()
            qj[0, j] = limit
            if (gamma_of(h4, qj)[0] - h4.gamma_limits[0]) * (
                gamma_of(h4, qj)[0] - h4.gamma_limits[1]
            ) < 0:
                assert within_limits(h4, qj, loop=False)[0] and within_limits(h4, qj)[0], j
    # the loop angle at home as either limit of the description (the limits are data)
    g0 = float(gamma_of(h4, q)[0])
    for limits in ((g0, g0 + 0.5), (g0 - 0.5, g0)):
        at = replace(h4, gamma_limits=limits)
        assert within_limits(at, q, loop=False)[0]
        assert not within_limits(at, q)[0], limits
    assert within_limits(replace(h4, gamma_limits=(g0 - 1e-9, g0 + 1e-9)), q)[0]


# --- testbed/tracker.py: the nest's reflectors, their range noise, merged campaigns ----------


@pytest.fixture(scope="module")
def nest():
    """A tracker 3-5 m away, turned any way; 40 probe poses about the base; the nest."""
    from testbed.tracker import NEST_OFFSETS, Tracker
    from tests.conftest import tracker_frame

    rng = np.random.default_rng(11)
    probe = np.tile(np.eye(4), (40, 1, 1))
    for k in range(40):
        w = rng.normal(size=3)
        c, s = math.cos(np.linalg.norm(w)), math.sin(np.linalg.norm(w))
        u = w / np.linalg.norm(w)
        K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
        probe[k, :3, :3] = np.eye(3) + s * K + (1 - c) * K @ K  # Rodrigues, written here
        probe[k, :3, 3] = rng.uniform(-1.5, 1.5, 3)
    base_T = tracker_frame(rng)
    return Tracker, base_T, probe, np.array(NEST_OFFSETS)


def test_reflectors_sit_at_their_nest_offsets_and_their_noise_grows_with_the_range(nest):
    """measure_points without noise: each reflector at base_T @ probe_T @ (offset, 1), the
    homogeneous product written here; with 0.02 mm + 5 ppm, each row's sigma is 0.02 mm plus
    5 um per metre of its distance from the tracker (the tracker's origin, in the base frame
    from the inverse of base_T). Catches the probe's rotation transposed, ppm taken as mm per
    metre and the range measured from the robot's base."""
    from testbed.tracker import measure_points

    Tracker, base_T, probe, offsets = nest
    m = measure_points(Tracker(base_T, noise_mm=0.0), probe, offsets, np.random.default_rng(1))
    want = [(base_T @ probe[c] @ np.append(offsets[t], 1.0))[:3]
            for c, t in zip(m.config, m.target, strict=True)]  # fmt: skip
    np.testing.assert_allclose(m.points, want, rtol=0, atol=1e-12)
    assert len(m.config) == 40 * len(offsets)

    noisy = measure_points(Tracker(base_T, noise_mm=0.02), probe, offsets,
                           np.random.default_rng(1), noise_ppm=5.0)  # fmt: skip
    origin = np.linalg.inv(base_T)[:3, 3]
    in_base = np.array([(probe[c] @ np.append(offsets[t], 1.0))[:3]
                        for c, t in zip(noisy.config, noisy.target, strict=True)])  # fmt: skip
    dist = np.linalg.norm(in_base - origin, axis=1)
    np.testing.assert_allclose(noisy.sigma, 0.02e-3 + 5e-6 * dist, rtol=1e-9)
    assert 3.0 < dist.mean() < 6.5  # a range that tells the tracker from the base apart


def test_every_configuration_keeps_a_reflector_and_merged_targets_stay_apart(nest):
    """With 95 % of the reflectors out of sight every configuration still has a row (the
    docstring's "one per configuration always stays"). Two 6-DoF probes and the nest's four
    reflectors merged as h4 simulate --probes 2 --targets 4 does: the probes are targets 0
    and 1, the reflectors 2-5 (the names probe1, probe2, smr1.. in that order), also when
    the second probe is never seen. Before review 5 the shift was the largest probe index
    seen + 1: with the last probe out of sight in every configuration (`h4 simulate --probes
    2 --targets 2 --missing 0.8 --poses 4 --seed 3` had no probe row at all) the reflectors'
    rows were named probe1, probe2. Catches the kept reflector dropped and both shifts."""
    from dataclasses import fields

    from testbed.tracker import (
        PointMeasurement,
        measure_frames,
        measure_points,
        merge_measurements,
        probe_frames,
    )

    Tracker, base_T, probe, offsets = nest
    tracker = Tracker(base_T)
    for seed in range(3):
        m = measure_points(
            tracker, probe, offsets, np.random.default_rng(seed), missing_fraction=0.95
        )
        assert set(m.config.tolist()) == set(range(40)), seed
    frames = measure_frames(tracker, probe, probe_frames(2), np.random.default_rng(5))
    points = measure_points(tracker, probe, offsets, np.random.default_rng(4))
    keep = frames.target == 0  # as if the second probe were out of sight everywhere
    first_only = PointMeasurement(*(getattr(frames, f.name)[keep] for f in fields(frames)))
    for first in (frames, first_only):
        both = merge_measurements(first, points, 2)
        reflector = both.target >= 2
        assert reflector.sum() == len(points.config)
        assert set(both.target[reflector].tolist()) == {2, 3, 4, 5}
        assert both.has_orientation[~reflector].all() and not both.has_orientation[reflector].any()
        np.testing.assert_array_equal(np.sort(both.target[reflector] - 2), np.sort(points.target))
        assert np.all(np.diff(both.config) >= 0)


# --- testbed/env.py: the observation's progress and eigenvalues, the truncation ----------------


def test_env_truncates_at_the_budget_and_observes_its_progress():
    """A budget of 3: steps 1 and 2 are not truncated, step 3 is; observation 12 is steps /
    budget, 13 the fraction of the steps so far that measured (counted here from info), 15..
    the information matrix's log10 eigenvalues largest first (non-increasing, and spread once
    something is measured). Catches truncation a step late, the fraction divided by the budget
    and the eigenvalues smallest first."""
    from testbed.env import GreedyPolicy, H4CalibrationEnv

    env = H4CalibrationEnv(budget=3, n_validation=20)
    env.reset(seed=3)
    policy = GreedyPolicy(30, 3)
    measured = 0
    for k in range(1, 4):
        # the first step commands home (not facing the tracker: refused), the others measure
        a = env.action_of_q(env.robot.home) if k == 1 else policy(env)
        obs, _, terminated, truncated, info = env.step(a)
        assert info["measured"] == (k != 1), (k, info["reason"])
        measured += info["measured"]
        assert (terminated, truncated) == (False, k == 3), k
        assert obs[12] == pytest.approx(k / 3) and obs[13] == pytest.approx(measured / k)
        ev = obs[15:]
        assert np.all(np.diff(ev) <= 0), k
    assert ev[0] > ev[-1] + 1


# --- calib/design/target_selection.py: a target campaign's candidates --------------------------


def test_target_candidates_count_three_residuals_a_reflector_and_take_the_files_sigma(tmp_path):
    """A simulated campaign of 12 configurations, three reflectors each (position only): each
    configuration's row count is 3 per reflector row of the file, the position sigma the
    median of the file's sigma_mm column (in metres). Catches a reflector counted as six
    residuals and the position and orientation sigmas swapped."""
    from calib.data.dataset import read_dataset
    from calib.design.target_selection import dataset_candidates
    from calib.fit.models import make_model
    from tests.conftest import simulated_irb120_smrs

    header, rows = simulated_irb120_smrs(tmp_path / "S.csv", "--poses", "12")
    robot = load_robot("abb_irb120")
    tc = dataset_candidates(
        make_model("serial", robot), read_dataset(tmp_path / "S.csv", robot.joint_columns)
    )
    per_config: dict[str, int] = {}
    for r in rows:
        per_config[r[header.index("pose_id")]] = per_config.get(r[header.index("pose_id")], 0) + 1
    assert tc.candidates.row_counts.tolist() == [3 * n for n in per_config.values()]
    sigma = np.median([float(r[header.index("sigma_mm")]) for r in rows]) * 1e-3
    assert tc.candidates.sigma_pos == pytest.approx(sigma, rel=1e-12)
    assert not tc.candidates.orientation


# --- testbed/recording.py: units of the bars, arrows, histograms, convergence ------------------


class _Recorder:
    """A stand-in for a rerun RecordingStream that keeps what is logged."""

    def __init__(self) -> None:
        self.logged: list[tuple[str, object]] = []

    def log(self, path: str, archetype: object, static: bool = False) -> None:
        self.logged.append((path, archetype))


def test_parameter_bars_show_each_kind_in_its_unit(monkeypatch):
    """The recordings' parameter table: a_1 = 1e-4 m and b_0 = -2e-4 m as lengths, +0.1000 and
    -0.2000 mm; theta_1 = 1 deg as an angle, +1.0000 deg; G2 = 3e-6 rad as compliance,
    +3.0000 urad. Catches the base's b_* left out of the lengths and compliance scaled by 1e3."""
    import testbed.recording as rec

    texts: list[str] = []
    monkeypatch.setattr(rec, "log_markdown", lambda r, path, text: texts.append(text))
    names = ["a_1", "b_0", "theta_1", "G2"]
    values = np.array([1e-4, -2e-4, math.radians(1.0), 3e-6])
    groups = rec.log_parameter_bars(_Recorder(), "p", names, values, "test")
    assert groups == ["lengths", "angles", "compliance"]
    table = texts[0]
    for name, shown in (("a_1", "+0.1000"), ("b_0", "-0.2000"), ("theta_1", "+1.0000"),
                        ("G2", "+3.0000")):  # fmt: skip
        line = next(ln for ln in table.splitlines() if f"`{name}`" in ln)
        assert f"| {shown} |" in line, line
    assert "### lengths [mm]" in table and "### compliance [µrad]" in table


def test_error_arrows_are_magnified_to_about_a_tenth_of_a_metre():
    """magnification: a round factor (1, 2, 5 x 10^k) at most target / length: 0.1 mm arrows
    x1000, 0.3 mm x200, 0.04 mm x2000, 0.2 m x1 (never below one). Catches the decade rounded up."""
    from testbed.recording import magnification

    assert magnification(1e-4) == 1000 and magnification(3e-4) == 200
    assert magnification(4e-5) == 2000 and magnification(0.2) == 1 and magnification(0.0) == 1


def test_error_histograms_are_fractions_and_convergence_is_in_millimetres(monkeypatch):
    """Two series of 4 and 8 errors, one bin each: both bars of height 1 (fractions of their
    series, so models of different row counts compare); the convergence series of residuals
    1e-4 m and 1e-6 m read log10 of millimetres, -1 and -3. Catches counts for fractions and
    the residual's log of metres."""
    import rerun as rr

    import testbed.recording as rec
    from calib.fit.gauss_newton import Iteration

    heights: list[np.ndarray] = []
    monkeypatch.setattr(rr, "BarChart", lambda values, **kw: heights.append(np.asarray(values)))
    edges = np.array([-2.0, -1.0, 0.0])
    series = {"a": (np.full(4, 0.5), (1, 2, 3)), "b": (np.full(8, 0.5), (4, 5, 6))}
    rec.log_error_histogram(_Recorder(), series, edges)
    np.testing.assert_allclose(heights, [[0.0, 1.0], [0.0, 1.0]])
    history = [
        Iteration(0, 1.0, 1e-4, 0.0, 1e-4, 0.0, 0.0),
        Iteration(1, 0.01, 1e-6, 0.0, 1e-6, 0.0, 0.0),
    ]
    it, v = rec.convergence_series(history)["log10_mean_position_mm"]
    np.testing.assert_allclose(v, [-1.0, -3.0], atol=1e-12)
    assert it.tolist() == [0.0, 1.0]


def test_calibrate_writes_its_side_files_beside_params_without_the_json_suffix(tmp_path):
    """docs/interfaces.md: --out PARAMS.json writes PARAMS.robot.toml and PARAMS.summary.md
    beside it; an --out without .json keeps its whole name (fit -> fit.robot.toml). Catches
    PARAMS.json.robot.toml."""
    from calib.cli.calibrate import _side_path

    out = tmp_path / "run" / "PARAMS.json"
    assert _side_path(str(out), ".robot.toml") == tmp_path / "run" / "PARAMS.robot.toml"
    assert _side_path(str(out), ".summary.md") == tmp_path / "run" / "PARAMS.summary.md"
    assert _side_path(str(tmp_path / "fit"), ".robot.toml") == tmp_path / "fit.robot.toml"


# --- exit statuses: h4 check, h4 select --k 0 ----------------------------------------------------


def test_check_exits_2_on_a_file_it_calls_not_usable(tmp_path, capsys, h4):
    """h4 check: a file with a cell that is not a number is NOT usable, exit status 2 (a
    script stops before calibrating); the same file corrected is usable, exit 0. Catches a
    check that always exits 0."""
    from calib.data.dataset import dataset_csv
    from tests.conftest import kinematic_truth, random_q

    q = random_q(h4, 8, 1)
    text = dataset_csv(q, kinematic_truth(h4, "parallelogram").predict(q), orientation=False)
    (tmp_path / "good.csv").write_text(text)
    lines = text.splitlines()
    cells = lines[2].split(",")
    cells[4] = "ten"
    lines[2] = ",".join(cells)
    (tmp_path / "bad.csv").write_text("\n".join(lines) + "\n")
    assert main(["check", str(tmp_path / "good.csv")]) == 0
    assert "usable" in capsys.readouterr().out
    assert main(["check", str(tmp_path / "bad.csv")]) == 2
    out = capsys.readouterr().out
    assert "NOT usable" in out and "'ten'" in out


def test_select_k_0_is_refused_in_one_line_and_writes_nothing(tmp_path, capsys, h4):
    """h4 select --k 0: exit 2, `--k must be at least 1`, no output file. Catches a file of no
    rows written instead."""
    header = [*h4.joint_columns]
    cand = _write(tmp_path / "C.csv", header, [[10 * k, -90, -187, 0, 0, 0] for k in range(5)])
    out = tmp_path / "chosen.csv"
    assert main(["select", str(cand), "--k", "0", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--k must be at least 1, got 0" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
