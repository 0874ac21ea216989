"""`h4 evaluate` and `h4 identifiability` count rows and configurations apart when a
configuration has several targets (issue 14): a row is one target at one configuration.

Oracle: a file written here with a known number of configurations, targets and rows (a
kinematic truth of calib's serial model of the IRB 120 with three reflectors on a nest, some of
them out of sight), counted by hand."""

from __future__ import annotations

import numpy as np
import pytest

from calib.cli import main
from calib.data.dataset import write_dataset
from calib.fit.models import make_model
from calib.robot.description import load_robot
from tests.conftest import probe_frame, random_q, tracker_frame

NEST = {"a": np.zeros(3), "b": np.array([0.07, 0, 0]), "c": np.array([0.02, 0.06, 0])}


def _three_target_file(path, n_cal: int, n_val: int, hidden: set[tuple[int, str]]) -> None:
    """Noise-free points of NEST's targets at n_cal + n_val configurations (pose_id c0, c1, ...;
    the last n_val are split=validation), leaving out the (configuration, target) in `hidden`."""
    robot = load_robot("abb_irb120")
    model = make_model("serial", robot)
    rng = np.random.default_rng(3)
    x = rng.uniform(-1e-3, 1e-3, len(model.parameters))
    q = random_q(robot, n_cal + n_val, 11)
    probe = model.evaluate(q, x, base_T=tracker_frame(rng), tool_T=probe_frame(rng)).poses
    rows = [(i, t) for i in range(len(q)) for t in NEST if (i, t) not in hidden]
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    for k, (i, t) in enumerate(rows):
        poses[k, :3, 3] = probe[i, :3, :3] @ NEST[t] + probe[i, :3, 3]
    extra = {
        "pose_id": [f"c{i}" for i, _ in rows],
        "target": [t for _, t in rows],
        "split": ["calibration" if i < n_cal else "validation" for i, _ in rows],
    }
    q_rows = q[[i for i, _ in rows]]
    write_dataset(path, q_rows, poses, extra, orientation=False, columns=robot.joint_columns)


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """40 calibration and 6 validation configurations; of the validation ones, c41 misses
    target b and c43 misses a and c: 6 configurations, 3 targets, 18 - 3 = 15 rows."""
    tmp = tmp_path_factory.mktemp("counts")
    data = tmp / "DATA.csv"
    _three_target_file(data, 40, 6, {(41, "b"), (43, "a"), (43, "c"), (5, "c")})
    params = tmp / "PARAMS.json"
    args = ["--robot", "abb_irb120", "--model", "serial", "--out", str(params)]
    assert main(["calibrate", str(data), *args, "--noise-mm", "0.001"]) == 0
    return data, params


def test_calibrate_counts_configurations_and_rows(tmp_path, capsys):
    """calibrate on 5 configurations x 3 targets less one: `from 14 rows of 5 configurations,
    3 targets`. Catches the configurations left unsaid or counted as rows."""
    data = tmp_path / "DATA.csv"
    _three_target_file(data, 5, 0, {(2, "b")})
    args = ["--robot", "abb_irb120", "--model", "serial", "--out", str(tmp_path / "P.json")]
    main(["calibrate", str(data), *args, "--no-robust"])
    out = capsys.readouterr().out
    assert " parameters from 14 rows of 5 configurations, 3 targets, " in out, out


def test_evaluate_counts_configurations_and_rows(campaign, capsys):
    """The held-out file of 6 configurations and 15 rows is announced as such. Catches the rows
    called poses (the old wording, `15 poses`), configurations counted as rows, and targets
    counted with their surrounding spaces or per row."""
    data, params = campaign
    capsys.readouterr()
    assert main(["evaluate", str(params), str(data), "--split", "validation"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.endswith(f"on {data} (15 rows of 6 configurations, 3 targets)"), first


def test_evaluate_of_one_probe_still_says_poses(tmp_path, robot, capsys):
    """A file without a target column has one row per configuration: `N poses` as before.
    Catches the target wording applied where there are no targets."""
    from tests.conftest import noisy_campaign

    q, _, noisy = noisy_campaign(robot, "parallelogram", n=40)
    data = tmp_path / "DATA.csv"
    write_dataset(data, q, noisy)
    params = tmp_path / "PARAMS.json"
    assert main(["calibrate", str(data), "--model", "parallelogram", "--out", str(params)]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(params), str(data)]) == 0
    assert capsys.readouterr().out.splitlines()[0].endswith("(40 configurations)")


def test_identifiability_counts_configurations_and_rows(campaign, capsys):
    """identifiability on the calibration rows: 40 configurations, 119 rows (c5 misses c).
    Catches the count of rows printed as poses."""
    data, _ = campaign
    capsys.readouterr()
    args = ["identifiability", str(data), "--robot", "abb_irb120", "--model", "serial"]
    assert main(args) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("serial on 119 rows of 40 configurations, 3 targets: rank"), first
