"""`h4 simulate` through testbed.simulate.add_arguments / run."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from calib.data.dataset import read_dataset
from calib.errors import CalibError
from testbed import simulate


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    simulate.add_arguments(p)
    return p.parse_args(list(argv))


def test_writes_dataset_and_truth(tmp_path, robot):
    out = tmp_path / "DATA.csv"
    simulate.run(_args("--out", str(out), "--poses", "12", "--seed", "4", "--noise-mm", "0",
                       "--noise-deg", "0"))  # fmt: skip
    data = read_dataset(out)
    truth = json.loads((tmp_path / "DATA.truth.json").read_text())
    assert len(data) == 12 and data.extra["pose_id"] == [str(i) for i in range(12)]
    assert set(data.extra["split"]) == {"calibration", "validation"}
    true = np.array(truth["true_poses"])
    # Noise off: the file holds the truth, to the last bit that the CSV carries.
    np.testing.assert_allclose(data.positions, true[:, :3, 3], atol=1e-12)
    np.testing.assert_allclose(data.rotations, true[:, :3, :3], atol=1e-12)
    assert set(truth) >= {"errors", "base_T", "tool_T", "true_poses"}
    assert truth["equilibrium"]["closure_violation_max_m"] < 1e-12
    # Same seed, same data.
    out2 = tmp_path / "AGAIN.csv"
    simulate.run(_args("--out", str(out2), "--poses", "12", "--seed", "4", "--noise-mm", "0",
                       "--noise-deg", "0"))  # fmt: skip
    assert out2.read_text() == out.read_text()


def test_joints_file_and_errors_file(tmp_path, robot):
    joints = tmp_path / "J.csv"
    joints.write_text("q1_deg,q2_deg,q2p_deg,q4_deg,q5_deg,q6_deg\n0,-90,-187,0,30,0\n")
    errors = tmp_path / "E.json"
    errors.write_text(json.dumps({"errors": {"a_2": 1e-3}}))
    out = tmp_path / "D.csv"
    simulate.run(_args("--out", str(out), "--joints", str(joints), "--errors", str(errors),
                       "--no-gravity"))  # fmt: skip
    truth = json.loads((tmp_path / "D.truth.json").read_text())
    assert truth["errors"] == {"a_2": 1e-3}
    assert truth["physics"]["gravity"] is False
    np.testing.assert_allclose(read_dataset(out).q[0], np.radians([0, -90, -187, 0, 30, 0]))


@pytest.mark.parametrize(
    ("joints", "errors", "message"),
    [
        ("0,-90,-91,0,30,0", None, r"J.csv: row 2: q2p = -91.0000 deg is outside its limits"),
        ("0,-60,-236,0,30,0", None, r"J.csv: row 2: loop angle .* singularity margin"),
        ("0,-90,-187,0,30,0", {"a_9": 0.0}, r"E.json: unknown parameter 'a_9'"),
        ("0,-90,-187,0,30,0", {"a_3p": 0.9}, r"E.json: error set: .* cannot close"),
    ],
)
def test_bad_input_is_one_clear_error_and_no_file(tmp_path, joints, errors, message):
    jp = tmp_path / "J.csv"
    jp.write_text("q1_deg,q2_deg,q2p_deg,q4_deg,q5_deg,q6_deg\n" + joints + "\n")
    argv = ["--out", str(tmp_path / "D.csv"), "--joints", str(jp)]
    if errors is not None:
        (tmp_path / "E.json").write_text(json.dumps(errors))
        argv += ["--errors", str(tmp_path / "E.json")]
    with pytest.raises(CalibError, match=message) as info:
        simulate.run(_args(*argv))
    assert "\n" not in str(info.value)
    assert not (tmp_path / "D.csv").exists() and not (tmp_path / "D.truth.json").exists()
