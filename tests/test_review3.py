"""Review 3: the mutations of scripts/mutate.py (section "review 3") that survived the suite,
each killed here by a quick test whose expected value is computed by hand (a row number
counted in the file written, a mirror's determinant, a degree in radians), not by calib.

Each test names the mistake it catches; none fits a model (they run in milliseconds)."""

from __future__ import annotations

import argparse
import math
from types import SimpleNamespace

import numpy as np
import pytest

from calib.data import table
from calib.data.dataset import Dataset
from calib.errors import CalibError, InputFormatError

# --- calib/data/table.py: the rows an encoding error names, chunks, configuration numbers ----


def _lines(n: int) -> list[bytes]:
    """A header and n-1 data rows, each row k (1-based, header = 1) naming its own number."""
    return [b"a,b"] + [f"{k},{k}".encode() for k in range(2, n + 1)]


@pytest.mark.parametrize("end", [b"\n", b"\r\n", b"\r"], ids=["LF", "CRLF", "CR"])
@pytest.mark.parametrize("block", [table.BLOCK_BYTES, 16, 7])
@pytest.mark.parametrize(("bad", "what"), [(b"\x00", "NUL byte"), (b"\xe9", "not UTF-8")])
def test_an_encoding_error_names_the_row_that_holds_it(
    tmp_path, monkeypatch, end, block, bad, what
):
    """A NUL byte or a Latin-1 byte on row 9 of the file (counted here: the header is row 1)
    is named as row 9, whether the file is looked at in one block or in blocks of 16 or 7
    bytes (a big file's rows past its first block; 7 splits CR LF pairs across blocks), with
    LF, CR LF or CR line ends (Excel for Mac writes CR; the csv reader numbers its rows).
    Catches a row counted from 0, the line breaks of earlier blocks forgotten, a lone CR not
    counted (every row named row 1: a real bug this review fixed) and a CR LF split across
    blocks counted twice."""
    lines = _lines(12)
    lines[8] = b"9,x" + bad
    path = tmp_path / "t.csv"
    path.write_bytes(end.join(lines) + end)
    monkeypatch.setattr(table, "BLOCK_BYTES", block)
    with pytest.raises(InputFormatError) as info:
        table.read_table(path)
    assert info.value.row == 9 and "row 9:" in str(info.value) and what in str(info.value)


def test_a_cr_only_file_reads_as_rows(tmp_path):
    """The rows of a CR-only file are those the encoding check counts: rows 2 and 3."""
    path = tmp_path / "t.csv"
    path.write_bytes(b"a,b\r1,2\r3,4\r")
    assert [line for line, _ in table.read_table(path)[1]] == [2, 3]


def test_a_duplicated_column_is_named_by_its_1_based_columns(tmp_path):
    """Header x,y,z,y: column y at columns 2 and 4, as a spreadsheet numbers them."""
    path = tmp_path / "t.csv"
    path.write_text("x,y,z,y\n1,2,3,4\n")
    with pytest.raises(InputFormatError, match=r"columns 2 and 4\)"):
        table.read_table(path)


def test_first_seen_ids_number_in_order_of_first_appearance():
    """Keys 5, 1, 5, 3, 1 -> 0, 1, 0, 2, 1 (by hand). Catches the argsort of the first rows
    used as the numbering (its inverse permutation forgotten)."""
    ids = np.array([[5, 0], [1, 0], [5, 0], [3, 0], [1, 0]])
    assert table.first_seen_ids(ids).tolist() == [0, 1, 0, 2, 1]


def test_spans_cover_every_row_once():
    """11 rows by 5: 0-5, 5-10, 10-11; one row: 0-1. Catches a last chunk of one row lost."""
    assert [(s.start, s.stop) for s in table.spans(11, 5)] == [(0, 5), (5, 10), (10, 11)]
    assert [(s.start, s.stop) for s in table.spans(1, 5)] == [(0, 1)]


@pytest.mark.parametrize("text", ["0", "-3", "ten"])
def test_a_chunk_size_that_is_no_positive_count_is_one_error(monkeypatch, text):
    """H4_ROWS_PER_CHUNK=0 (or -3, ten): a CalibError naming the variable, not a range() with
    step 0 later."""
    monkeypatch.setenv(table.CHUNK_ENV, text)
    with pytest.raises(CalibError, match=table.CHUNK_ENV):
        table.rows_per_chunk()


# --- calib/use/iso9283.py: the refusals of measured cycles -----------------------------------


def _cycles_data(q: np.ndarray, pose_ids: list[str], cycles: list[str]) -> Dataset:
    """A dataset of identity poses at joints q (N, 6), rows numbered from 2 as in a file."""
    n = len(pose_ids)
    return Dataset(np.asarray(q, float), np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)),
                   np.ones(n, bool), {"pose_id": pose_ids, "cycle": cycles},
                   np.arange(2, n + 2), "cycles.csv")  # fmt: skip


def _five_poses_two_cycles() -> tuple[np.ndarray, list[str], list[str]]:
    from calib.use.iso9283 import POSE_IDS

    q = np.repeat(np.arange(5.0)[:, None] * 0.1, 2, axis=0) @ np.ones((1, 6))
    return q, [p for p in POSE_IDS for _ in range(2)], ["1", "2"] * 5


class _Identity:
    """A calibration that predicts the identity pose everywhere (only `predict` is used)."""

    def predict(self, q: np.ndarray) -> np.ndarray:
        return np.tile(np.eye(4), (len(q), 1, 1))


def test_iso9283_refuses_a_pose_commanded_to_other_joints_in_a_later_cycle():
    """P3's cycle 2 (file row 7) at other joints than its cycle 1 (row 6): the command pose
    of cycle 1 is not that of cycle 2, so AP would mix two poses; refused naming both rows.
    Catches the check of the joints dropped."""
    from calib.use.iso9283 import figures_from_dataset

    q, pid, cyc = _five_poses_two_cycles()
    figures_from_dataset(_cycles_data(q, pid, cyc), _Identity())  # the unedited file: accepted
    q[5, 2] += 1e-3
    with pytest.raises(CalibError, match=r"row 7: pose P3 commanded to other joints .*row 6"):
        figures_from_dataset(_cycles_data(q, pid, cyc), _Identity())


def test_iso9283_one_cycle_per_pose_names_the_file():
    """Each pose measured once (rows 2-6): no repeatability without a second cycle; the
    refusal names the file and the row, as every refusal of bad input does (it named only the
    pose: a real bug this review fixed)."""
    from calib.use.iso9283 import POSE_IDS, figures_from_dataset

    data = _cycles_data(np.zeros((5, 6)), list(POSE_IDS), ["1"] * 5)
    with pytest.raises(CalibError, match=r"^cycles.csv: row 2: pose P1 has 1 cycle; ISO 9283"):
        figures_from_dataset(data, _Identity())


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ((4, "pose_id", "P2"), r"row 6: pose P2 cycle 1 again \(first at row 4\)"),
        ((4, "pose_id", "P6"), r"row 6, column pose_id: 'P6' is not one of P1, P2"),
        ((4, "cycle", "1.5"), r"row 6, column cycle: '1.5' is not a whole number"),
    ],
)
def test_iso9283_cycles_that_cannot_be_grouped_are_one_line(edit, message):
    """Row 6 (P3's first cycle) relabelled: as P2's cycle 1 again (a duplicate that would
    silently replace row 4), as pose P6, with cycle 1.5: a CalibError naming the row, not a
    replaced measurement, a KeyError or a ValueError."""
    from calib.use.iso9283 import group_cycles

    _, pid, cyc = _five_poses_two_cycles()
    k, column, value = edit
    (pid if column == "pose_id" else cyc)[k] = value
    with pytest.raises(CalibError, match=message):
        group_cycles(pid, cyc, np.arange(2, len(pid) + 2), "cycles.csv")


# --- calib/fit/params_check.py: frames and numbers of a hand-edited PARAMS.json -------------


@pytest.mark.parametrize(
    ("T", "message"),
    [
        (np.diag([1.0, 1.0, -1.0, 1.0]), "its rotation is not one"),  # a mirror: det -1
        (np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1e-3, 1]]), "last row"),
    ],
)
def test_a_frame_that_is_no_rigid_transform_is_refused(T, message):
    """A mirror image (orthogonal, det -1 by hand) and a last row 0 0 0.001 1: neither a rigid
    transform. Catches the determinant or the last row left unchecked."""
    from calib.fit.params_check import rigid_transform

    rigid_transform(np.eye(4).tolist(), "base_T", "P.json")  # a rigid one: accepted
    with pytest.raises(CalibError, match=f"base_T is not a rigid transform .*{message}"):
        rigid_transform(T.tolist(), "base_T", "P.json")


def test_a_zero_noise_sigma_is_refused_and_zero_allowed_where_stated():
    """sigma_position_m 0 divides the weights by zero: refused; a variance factor of 0 (a
    perfect fit) is allowed with zero=True."""
    from calib.fit.params_check import positive

    with pytest.raises(CalibError, match="sigma_position_m must be positive, got 0"):
        positive(0.0, "sigma_position_m", "P.json")
    assert positive(0.0, "variance_factor", "P.json", zero=True) == 0.0


def test_a_gain_over_a_radian_of_deflection_is_refused():
    """G1 = 5 rad of joint deflection per unit load: no fit writes it (the bound of other
    parameters is 1 rad, not the full turn of an angle); theta_1 = 5 rad is within a turn."""
    from calib.fit.params_check import parameter_values

    assert parameter_values({"theta_1": 5.0}, ["theta_1"], 2.0, "P.json")[0] == 5.0
    with pytest.raises(CalibError, match=r"parameters.G1 = 5 is not a possible deviation"):
        parameter_values({"G1": 5.0}, ["G1"], 2.0, "P.json")


# --- calib/cli/common.py: the fit flags' units -----------------------------------------------


def _calibrate_args(*flags: str) -> argparse.Namespace:
    from calib.cli.dispatch import build_parser

    return build_parser().parse_args(
        ["calibrate", "D.csv", "--model", "2", "--out", "P.json", *flags]
    )


def test_fit_flags_in_millimetres_and_degrees_become_si(robot):
    """--noise-mm 0.1 --noise-deg 0.02 -> 1e-4 m and 0.02 * pi / 180 = 3.4907e-4 rad;
    --max-deviation-mm 5 --max-deviation-deg 1 -> 5e-3 m, 1.7453e-2 rad (by hand). Catches a
    flag's value taken in the SI unit its name does not say."""
    from calib.cli.common import _bounds, _fit_options

    args = _calibrate_args("--noise-mm", "0.1", "--noise-deg", "0.02",
                           "--max-deviation-mm", "5", "--max-deviation-deg", "1")  # fmt: skip
    opts = _fit_options(args)
    assert opts.sigma_pos == pytest.approx(1e-4, rel=1e-12)
    assert opts.sigma_rot == pytest.approx(3.490658503988659e-4, rel=1e-12)
    assert _bounds(args, robot) == pytest.approx((5e-3, 1.7453292519943295e-2), rel=1e-12)


# --- calib/data/table.py and dataset.py: the chunked reader's order of refusals --------------

HEADER = "q1_deg,q2_deg,q2p_deg,q4_deg,q5_deg,q6_deg,x_mm,y_mm,z_mm"


def test_malformed_csv_further_down_is_named_before_the_header(tmp_path):
    """A header without z_mm and, on row 4, a cell over the csv module's field limit: the
    whole-file reader named the malformed row first, so must the chunked one (it checks the
    header before reading the rows). Catches the rest of the file left unread."""
    from calib.data.dataset import read_dataset

    path = tmp_path / "d.csv"
    big = "9" * 200_000
    path.write_text(f"{HEADER[:-5]}\n" + "0,0,0,0,0,0,1,2\n" * 2 + f"0,0,0,0,0,0,1,{big}\n")
    with pytest.raises(InputFormatError, match=r"row 4: malformed CSV") as info:
        read_dataset(path)
    assert info.value.row == 4


def test_a_row_of_spaces_is_no_row(tmp_path):
    """A row of blank cells (spaces: a spreadsheet's empty line) between rows 2 and 4 is
    skipped, not read as a row of empty cells."""
    path = tmp_path / "t.csv"
    path.write_text("a,b\n1,2\n  ,   \n3,4\n")
    _, rows = table.read_table(path)
    assert [line for line, _ in rows] == [2, 4]


# --- calib/fit/plausibility.py: the doubts' counts -------------------------------------------


def _fit(robot, n_params: int, rejected: list[int], parameters: dict | None = None):
    """A converged fit's fields that `doubts` reads (robust rejection of rows `rejected`)."""
    from calib.fit.plausibility import deviation_bounds

    assert deviation_bounds(robot)  # the robot's bounds exist; the tests pass their own
    robust = SimpleNamespace(rejected=[SimpleNamespace(index=i) for i in rejected],
                             stable=True, rounds=1)  # fmt: skip
    return SimpleNamespace(robust=robust, converged=True, iterations=3, variance_factor=1.0,
                           x=np.zeros(n_params), parameters=parameters or {},
                           model=SimpleNamespace(robot=robot))  # fmt: skip


def test_few_measurements_count_only_the_rows_kept(robot):
    """10 position-only configurations, 2 rejected, 9 parameters: the 8 kept give 24 residuals
    < 3 x 9 = 27 (by hand): doubtful; the 10 would give 30. Catches the rejected rows counted."""
    from calib.fit.plausibility import doubts

    codes = [d.code for d in doubts(_fit(robot, 9, [3, 7]), np.zeros(10, bool),
                                    bounds=(1.0, 1.0))]  # fmt: skip
    assert "few measurements" in codes
    assert "few measurements" not in [
        d.code for d in doubts(_fit(robot, 9, []), np.zeros(10, bool), bounds=(1.0, 1.0))
    ]


def test_an_orientation_only_on_a_rejected_row_counts_nothing(robot):
    """5 configurations, two rows each (10 rows); only row 1 (configuration 0) has an
    orientation and it is rejected: 5 x 3 = 15 residuals < 3 x 6 = 18, doubtful. Counting
    configuration 0's orientation from its rejected row would give 18 (by hand)."""
    from calib.fit.plausibility import doubts

    has_rot = np.zeros(10, bool)
    has_rot[1] = True
    configurations = np.repeat(np.arange(5), 2)
    found = doubts(_fit(robot, 6, [1]), has_rot, configurations=configurations,
                   bounds=(1.0, 1.0))  # fmt: skip
    assert [d.code for d in found] == ["few measurements"]
    assert "15 residuals" in found[0].message


def test_an_angle_deviation_is_compared_with_the_angle_bound(robot):
    """Bounds 3 mm and 0.5 deg = 8.73e-3 rad: theta of 5e-3 rad (0.29 deg) is plausible though
    larger than 3e-3; 1e-2 rad is not; a length of 5e-3 m is not. Catches an angle compared
    with the length bound."""
    from calib.fit.plausibility import implausible_deviations

    link = robot.all_link_names(tool=False)[1]
    values = {f"theta_{link}": 5e-3, f"alpha_{link}": 1e-2, f"a_{link}": 5e-3}
    found = implausible_deviations(_fit(robot, 3, [], values), (3e-3, math.radians(0.5)))
    assert sorted(k for k, _ in found) == sorted([f"alpha_{link}", f"a_{link}"])


def test_the_same_joints_at_two_targets_are_two_configurations():
    """Rows at the same joints: targets A, B, A -> configurations 0, 1, 0; no target column:
    one configuration. Catches the target left out of what a configuration is."""
    from calib.fit.plausibility import distinct_configurations

    q = np.zeros((3, 6))
    assert distinct_configurations(q, ["A", "B", "A"]).tolist() == [0, 1, 0]
    assert distinct_configurations(q).tolist() == [0, 0, 0]


# --- calib/robot/loop_checks.py: a palletizer's [[loops]] ------------------------------------


def test_a_loop_without_its_margin_gets_5_degrees_and_writes_degrees(tmp_path):
    """The IRB 460's level_base loop with its singularity_margin_deg line removed: the
    documented default 5 deg (0.08727 rad); the description written back (PARAMS.json's) says
    10.0 for level_wrist, as its TOML. Catches a default of 0 and radians under a _deg key."""
    from calib.robot.description import ROBOTS_DIR, load_robot, robot_to_dict

    text = (ROBOTS_DIR / "abb_irb460.toml").read_text()
    line = 'lever = "t"\nsingularity_margin_deg = 10.0\n'
    assert line in text
    path = tmp_path / "irb460.toml"
    path.write_text(text.replace(line, 'lever = "t"\n'))
    robot = load_robot(path)
    assert robot.extra_loops[0].singularity_margin == pytest.approx(0.0872664626, rel=1e-9)
    loops = robot_to_dict(robot)["loops"]
    assert loops[1]["singularity_margin_deg"] == pytest.approx(10.0, rel=1e-12)


# --- calib/fit/prior.py: the report of what the prior held -----------------------------------


def test_the_prior_report_gives_the_data_std_in_the_parameters_units(robot):
    """Normal equations scaled by column norms (A = (J/n)^T (J/n)), as the fit keeps them: the
    report's std from the data alone must be that of J^T J (numpy's inverse here), not of A.
    J's columns differ in scale by 1e3 so the two differ. Catches the scaling dropped."""
    from calib.fit.gauss_newton import Prior
    from calib.fit.prior import prior_report

    rng = np.random.default_rng(3)
    J = rng.normal(size=(40, 3)) * np.array([1e3, 1.0, 1e-2])
    norms = np.linalg.norm(J, axis=0)
    A = (J / norms).T @ (J / norms)
    precision = np.array([0.0, 0.0, 1e8])  # a prior that holds the third parameter hard
    cov = np.linalg.inv(J.T @ J + np.diag(precision))
    names = ("x_a", "x_b", "x_c")
    report = prior_report(robot, names, np.array([0.0, 0.0, 1e-4]), Prior(precision),
                          SimpleNamespace(A=A, norms=norms), cov, 1.0)  # fmt: skip
    want = math.sqrt(np.linalg.inv(J.T @ J)[2, 2])
    assert report["held"]["x_c"]["data_std"] == pytest.approx(want, rel=1e-9)


# --- calib/design/bound.py: the bound per configuration --------------------------------------


def test_the_design_bound_scales_as_one_over_k():
    """lower_bound 2 mm^2 for one configuration: 8 configurations at least 0.25 mm^2 (RMS
    0.5 mm), and a variance of 0.5 mm^2 needs at least 4 configurations (by hand)."""
    from calib.design.bound import DesignBound

    b = DesignBound(np.ones(1), 2.0, 2.0, 2.0, 0.0, 1, np.zeros(1, int))
    assert b.variance_bound(8) == pytest.approx(0.25)
    assert b.rms_bound(8) == pytest.approx(0.5)
    assert b.min_configurations(0.5) == pytest.approx(4.0)


# --- calib/design/criteria.py: the loop-angle margin of pose selection -----------------------


def test_the_gamma_margin_shrinks_the_loop_angle_limits(robot):
    """Smart H4 configurations whose loop angle is set (by the crank) to 1 deg inside each
    gamma limit: refused with a 2 deg gamma_margin, accepted without; 3 deg inside: accepted
    with it. Catches the margin widening the limits instead of shrinking them."""
    from calib.design.criteria import Constraints
    from calib.robot.sampling import crank_for_gamma

    glo, ghi = robot.gamma_limits
    one, three = math.radians(1.0), math.radians(3.0)
    gammas = np.array([glo + one, ghi - one, glo + three, ghi - three])
    q = np.tile(np.asarray(robot.home, float), (4, 1))
    crank_for_gamma(robot, q, gammas)
    within = ~Constraints().reasons(robot, q)["joint limits"]
    assert within.all()  # the crank's joint stayed inside its own limits
    assert not Constraints().reasons(robot, q)["loop-angle limits"].any()
    refused = Constraints(gamma_margin=math.radians(2.0)).reasons(robot, q)["loop-angle limits"]
    assert refused.tolist() == [True, True, False, False]


# --- calib/fit/coverage.py: the covered ranges' warning and check ----------------------------


def _covering(ranges: dict, columns: tuple[str, ...]):
    """A calibration's fields that `outside_warning` reads: its covered ranges, its columns."""
    robot = SimpleNamespace(joint_columns=columns)
    return SimpleNamespace(extra={"coverage": {"joint_ranges_deg": ranges}},
                           model=SimpleNamespace(robot=robot))  # fmt: skip


def test_the_outside_warning_names_the_rows_of_the_whole_file():
    """Five rows looked at two at a time; the fourth (index 3) has q1 = 20 deg outside the
    covered -10..10: the warning names label 3 ('row 5' of the file), not its place (1) in
    the second chunk."""
    from calib.fit.coverage import outside_warning

    q = np.radians(np.array([[0.0], [5.0], [-5.0], [20.0], [1.0]]))
    labels = [f"row {k + 2}" for k in range(5)]
    line = outside_warning(_covering({"q1_deg": [-10.0, 10.0]}, ("q1_deg",)), q, labels,
                           "D.csv", chunk=2)  # fmt: skip
    assert line is not None and "1 of 5 rows" in line and "(row 5)" in line


def test_a_reversed_covered_range_is_refused():
    """coverage.joint_ranges_deg.q1_deg = [10, -10] (highest first: an edited file) is refused
    naming the key; [-10, 10] is read back."""
    from calib.fit.coverage import checked_coverage

    assert checked_coverage({"joint_ranges_deg": {"q1_deg": [-10, 10]}}, "P.json")
    with pytest.raises(CalibError, match=r"coverage.joint_ranges_deg.q1_deg must be \[lowest"):
        checked_coverage({"joint_ranges_deg": {"q1_deg": [10, -10]}}, "P.json")


# --- calib/fit/prior.py: the summary's table of what the prior held --------------------------


def test_the_prior_table_shows_angles_in_degrees_and_lengths_in_mm():
    """theta_2 held at 1e-3 rad = 0.0573 deg (by hand), d_1 at 1e-3 m = 1 mm."""
    from calib.fit.prior import Held, held_markdown

    items = (
        Held("theta_2", 1e-3, 1e-2, 2e-3, 3e-3, 5e-4),
        Held("d_1", 1e-3, 1e-2, 2e-3, 3e-3, 5e-4),
    )
    text = held_markdown(items, (2e-3, math.radians(0.2)))
    assert "| theta_2 | 0.0573 deg | 0.573 deg | 0.115 deg | 0.0286 deg |" in text
    assert "| d_1 | 1 mm | 10 mm | 2 mm | 0.5 mm |" in text


# --- calib/robot/double_loop.py: a palletizer's joint map ------------------------------------


def test_a_palletizers_joint_offset_adds_to_the_chain_angle():
    """The IRB 460 with ax2's zero 3 deg away (joint map offset_deg 3: chain angle = q + 3
    deg, docs/robots.md) predicts at q what the unmapped robot predicts at q + 3 deg on ax2.
    Catches the offset subtracted."""
    from calib.robot.description import load_robot, robot_from_dict, robot_to_dict
    from calib.robot.double_loop import double_loop_structure, evaluate_double_loop

    plain = load_robot("abb_irb460")
    d = robot_to_dict(plain)
    d["joint_map"] = {"ax2": {"offset_deg": 3.0}}
    mapped = robot_from_dict(d, "mapped")
    q = np.radians([[10.0, 20.0, 30.0, 40.0], [-20.0, 5.0, 60.0, 0.0]])
    shifted = q + np.radians([0.0, 3.0, 0.0, 0.0])
    a = evaluate_double_loop(double_loop_structure(mapped), q).poses
    b = evaluate_double_loop(double_loop_structure(plain), shifted).poses
    np.testing.assert_allclose(a, b, atol=1e-12)


# --- calib/cli/campaign.py: h4.toml and --config ---------------------------------------------


def _h4(capsys, *argv: object) -> tuple[int, str]:
    from calib import cli

    try:
        rc = cli.main([str(a) for a in argv])
    except SystemExit as exc:
        rc = int(exc.code or 0)
    return rc, capsys.readouterr().err


def test_config_equals_file_is_the_campaign(tmp_path, monkeypatch, capsys):
    """`--config=FILE` (one argument) names the campaign as `--config FILE` does: the robot
    comes from it. Catches the = form ignored (the current folder's h4.toml or nothing)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "other.toml").write_text('robot = "abb_irb120"\n')
    _, err = _h4(capsys, "check", "x.csv", "--config=other.toml")
    assert "robot abb_irb120 (from" in err


def test_a_setting_of_true_is_no_number(tmp_path, monkeypatch, capsys):
    """noise_mm = true in an h4.toml: one line naming the file and the key, not 1 mm."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "h4.toml").write_text("noise_mm = true\n")
    rc, err = _h4(capsys, "check", "x.csv")
    assert rc == 2 and "noise_mm = True is not a positive number" in err and "h4.toml" in err
    assert len(err.strip().splitlines()) == 1


# --- calib/fit/target_files.py: a target file's sigma columns --------------------------------


def _measured(extra: dict[str, list[str]], has_rot: list[bool]) -> Dataset:
    """Rows at zero joints with identity poses and the given extra columns (rows from 2)."""
    n = len(has_rot)
    return Dataset(np.zeros((n, 6)), np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)),
                   np.array(has_rot), extra, np.arange(2, n + 2), "T.csv")  # fmt: skip


def test_per_row_sigma_columns_become_si():
    """sigma_x_mm,sigma_y_mm,sigma_z_mm 0.1,0.3,0.5 and 0.2,0.4,0.6 -> 1e-4 .. 6e-4 m; sigma_deg
    0.02 and 0.04 -> 3.4907e-4 and 6.9813e-4 rad (by hand). Catches millimetres taken as
    metres and degrees as radians."""
    from calib.fit.target_files import rows_from_dataset

    extra = {"sigma_x_mm": ["0.1", "0.2"], "sigma_y_mm": ["0.3", "0.4"],
             "sigma_z_mm": ["0.5", "0.6"], "sigma_deg": ["0.02", "0.04"]}  # fmt: skip
    sigma = rows_from_dataset(_measured(extra, [True, True])).sigma
    np.testing.assert_allclose(sigma[:, 3:], [[1e-4, 3e-4, 5e-4], [2e-4, 4e-4, 6e-4]], rtol=1e-12)
    np.testing.assert_allclose(sigma[:, :3], [[3.490658503988659e-4] * 3,
                                              [6.981317007977318e-4] * 3], rtol=1e-12)  # fmt: skip


@pytest.mark.parametrize(
    ("extra", "has_rot", "message"),
    [
        ({"sigma_x_mm": ["0.1"], "sigma_y_mm": ["0.1"]}, [False], "sigma_z_mm: per-axis sigma"),
        ({"sigma_mm": ["0.1"], "sigma_x_mm": ["0.1"], "sigma_y_mm": ["0.1"],
          "sigma_z_mm": ["0.1"]}, [False], "both sigma_mm and sigma_x_mm"),
        ({"sigma_deg": ["0.01", " "]}, [False, True], "row 3, column sigma_deg: missing sigma"),
    ],
)  # fmt: skip
def test_sigma_columns_that_do_not_say_one_thing_are_refused(extra, has_rot, message):
    """Two of the three per-axis columns (a KeyError traceback), sigma_mm beside the per-axis
    ones (which one holds?), a blank sigma_deg on a row that has an orientation (row 3; a
    blank one on a position-only row is fine): one CalibError naming the column."""
    from calib.fit.target_files import rows_from_dataset

    with pytest.raises(CalibError, match=message):
        rows_from_dataset(_measured(extra, has_rot))
    if "sigma_deg" in extra:  # the blank cell on a position-only row: accepted
        rows_from_dataset(_measured({"sigma_deg": ["0.01", " "]}, [True, False]))


def test_one_joints_under_two_pose_ids_are_two_configurations():
    """Rows at the same joints with pose_id a and b: two configurations (a pose_id reused for
    other joints, or joints read anew, is another configuration); without pose_id one."""
    from calib.fit.target_files import configuration_keys

    assert len(set(configuration_keys(_measured({"pose_id": ["a", "b"]}, [False] * 2)))) == 2
    assert len(set(configuration_keys(_measured({}, [False] * 2)))) == 1
