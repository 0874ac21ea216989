"""Issue 24 #2: a campaign of a few configurations measured many times over, each repeat
under its own pose_id, must not pass as a campaign of that many configurations. A fit
counts distinct configurations (the same joints, and target), and `h4 check` says so."""

from __future__ import annotations

import json

import numpy as np

from calib.cli import main
from calib.data.dataset import write_dataset
from calib.fit.plausibility import distinct_configurations
from tests.conftest import noisy_campaign


def _repeated(robot, path, n_conf: int, repeats: int) -> None:
    """`n_conf` configurations each measured `repeats` times (fresh tracker noise each
    time), every row under a pose_id of its own."""
    q, true, _ = noisy_campaign(robot, "parallelogram", n=n_conf)
    rng = np.random.default_rng(5)
    qq = np.repeat(q, repeats, axis=0)
    poses = np.repeat(true, repeats, axis=0)
    poses[:, :3, 3] += rng.normal(scale=0.05e-3, size=(len(qq), 3))
    write_dataset(path, qq, poses, {"pose_id": [f"p{i}" for i in range(len(qq))]})


def test_distinct_configurations_by_hand():
    """Rows 0 and 2 share joints; row 3 is row 0 at another target; -0.0 is 0.0. Catches
    counting by row or by pose_id, and a target ignored."""
    q = np.array([[0.0, 1.0], [0.5, 1.0], [-0.0, 1.0], [0.0, 1.0]])
    assert distinct_configurations(q).tolist() == [0, 1, 0, 0]
    assert distinct_configurations(q, ["a", "a", "a", "b"]).tolist() == [0, 1, 0, 2]


def test_seven_configurations_eight_times_over_are_doubtful(tmp_path, capsys, robot):
    """The issue's reproduction: 7 configurations x 8 (distinct pose_ids) fitted with exit 0
    and no doubt. Now exit 3 (doubtful) naming the 7 distinct configurations, as the 7 rows
    alone are; a proper campaign of 56 configurations stays without that doubt. Catches a
    count of rows (or of pose_ids) in the measurement doubt."""
    data = tmp_path / "D.csv"
    _repeated(robot, data, 7, 8)
    code = main(["calibrate", str(data), "--model", "2", "--out", str(tmp_path / "P.json")])
    err = capsys.readouterr().err
    assert code == 3, err
    assert "too few measurements" in err and "only 7 distinct configurations" in err, err

    proper = tmp_path / "proper.csv"
    _repeated(robot, proper, 56, 1)
    code = main(["calibrate", str(proper), "--model", "2", "--out", str(tmp_path / "P2.json")])
    err = capsys.readouterr().err
    assert "too few measurements" not in err, err


def test_check_says_how_many_distinct_configurations(tmp_path, capsys, robot):
    """`h4 check` on the repeated campaign: holds 56 rows but 7 distinct configurations, and
    a note says a fit counts 7. Catches a check that reports the pose_id count only."""
    data = tmp_path / "D.csv"
    _repeated(robot, data, 7, 8)
    assert main(["check", str(data), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["holds"]["rows"] == 56
    assert report["holds"]["distinct_configurations"] == 7
    notes = [f["message"] for f in report["findings"]]
    assert any("only 7 distinct configurations" in m for m in notes), notes
