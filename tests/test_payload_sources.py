"""Where `h4 compensate --payload-kg` takes its two other inputs from: the payload carried during
calibration (recorded by `h4 calibrate --payload-kg`, or --calibration-payload-kg) and the joint
stiffnesses (the robot description's `stiffness_nm_per_rad`, or --joint-stiffness), the flags
overriding.

Oracle: calib.use.compensation.with_payload and compensate called here with the values written by
hand (their physics is checked against a hand-computed torque in test_compensation_ik.py); what
is under test is which values reach them. The stiffnesses of the two joints differ threefold,
so a swap of joints changes the joints written."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from calib.cli import main
from calib.data.dataset import write_dataset
from calib.errors import DescriptionError
from calib.fit.calibration import load_calibration
from calib.robot.description import ROBOTS_DIR, load_robot, robot_from_dict, robot_to_dict
from calib.use.compensation import compensate
from calib.use.payload import Payload, with_payload
from tests.conftest import noisy_campaign

# the Smart H4's loop joints (this test's robot), with stiffnesses [Nm/rad] that differ
STIFF = {"2": 1.0e6, "2p": 3.0e6}


def _with_stiffness(text: str, stiffness: dict[str, float]) -> str:
    """A description's text with stiffness_nm_per_rad and its source in the named links."""
    for link, k in stiffness.items():
        head = f'name = "{link}"\n'
        assert text.count(head) == 1, link
        text = text.replace(
            head, f'{head}stiffness_nm_per_rad = {k!r}\nstiffness_source = "test: by hand"\n'
        )
    return text


@pytest.fixture(scope="module")
def setup(tmp_path_factory, robot):
    """A Model 4 calibration of a description with STIFF, recorded as carrying 5 kg at
    (0, 0, 50) mm; five targets it reaches."""
    d = tmp_path_factory.mktemp("payload")
    desc = d / "h4_stiff.toml"
    desc.write_text(_with_stiffness((ROBOTS_DIR / "smart_h4.toml").read_text(), STIFF))
    q, _, noisy = noisy_campaign(robot, "parallelogram+compliance")
    write_dataset(d / "DATA.csv", q, noisy)
    params = d / "PARAMS.json"
    args = ["calibrate", str(d / "DATA.csv"), "--model", "4", "--robot", str(desc)]
    payload = ["--payload-kg", "5", "--payload-com-mm", "0,0,50"]
    assert main([*args, "--out", str(params), *payload]) == 0
    cal = load_calibration(str(params))
    targets = d / "T.csv"
    write_dataset(targets, q[:5], cal.predict(q[:5]))
    return d, params, desc, targets, cal, q[:5]


def _compensated(setup, *flags: str, params: Path | None = None) -> np.ndarray:
    d, default_params, _, targets, _, _ = setup
    out = d / "J.csv"
    out.unlink(missing_ok=True)
    p = params or default_params
    assert main(["compensate", str(p), str(targets), "--out", str(out), *flags]) == 0
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    cols = [c for c in rows[0] if c.endswith("_deg") and not c.endswith("_nominal_deg")]
    return np.radians([[float(r[c]) for c in cols] for r in rows])


def _expected(setup, calibrated_with: Payload, stiffness: dict[str, float]) -> np.ndarray:
    _, _, _, _, cal, q = setup
    new, _ = with_payload(cal, Payload(60.0), calibrated_with, stiffness)
    return compensate(new, cal.predict(q), q).q


RECORDED = Payload(5.0, (0.0, 0.0, 0.05))


def test_calibrate_records_the_payload_in_si(setup):
    """--payload-kg 5 --payload-com-mm 0,0,50 is PARAMS.json's payload {5 kg, [0, 0, 0.05] m}
    and the summary says it. Catches the centre of mass left in mm and a payload not
    recorded."""
    d, params, *_ = setup
    entry = json.loads(params.read_text())["payload"]
    assert entry["mass_kg"] == 5.0
    np.testing.assert_allclose(entry["com_m"], [0.0, 0.0, 0.05], rtol=0, atol=1e-15)
    assert "5 kg, centre of mass (0.0, 0.0, 50.0) mm" in (d / "PARAMS.summary.md").read_text()


def test_the_recorded_calibration_payload_is_used(setup, capsys):
    """No --calibration-payload-kg: the 5 kg at 50 mm that PARAMS.json records, not nothing and
    not 5 kg at the flange. Catches the recorded payload ignored (taken as 0 kg) and its centre
    of mass dropped."""
    got = _compensated(setup, "--payload-kg", "60", "--joint-stiffness", "2=1e6,2p=3e6")
    np.testing.assert_allclose(got, _expected(setup, RECORDED, STIFF), rtol=0, atol=1e-12)
    for wrong in (Payload(0.0), Payload(5.0)):
        assert np.abs(got - _expected(setup, wrong, STIFF)).max() > 1e-9
    assert "(calibrated with 5 kg, as " in capsys.readouterr().out


def test_each_joint_takes_its_own_stiffness_from_the_description(setup, capsys):
    """No --joint-stiffness: each loop joint's stiffness_nm_per_rad from the description in
    PARAMS.json. Catches the stiffness of one joint used for the other (or for both) and the
    description's stiffness never read."""
    got = _compensated(setup, "--payload-kg", "60")
    np.testing.assert_allclose(got, _expected(setup, RECORDED, STIFF), rtol=0, atol=1e-12)
    for wrong in ({"2": 3.0e6, "2p": 1.0e6}, {"2": 1.0e6, "2p": 1.0e6}, {"2": 3e6, "2p": 3e6}):
        assert np.abs(got - _expected(setup, RECORDED, wrong)).max() > 1e-9, wrong
    assert "stiffness of 2, 2p from " in capsys.readouterr().out


def test_the_flags_override_the_recorded_payload_and_one_joints_stiffness(setup):
    """--calibration-payload-kg 10 replaces the recorded payload; --joint-stiffness 2p=2e6
    replaces that joint's stiffness only (joint 2 keeps the description's). Catches an
    override that is not applied, and one flag entry dropping the other joint's stiffness."""
    flags = ("--calibration-payload-kg", "10", "--joint-stiffness", "2p=2e6")
    got = _compensated(setup, "--payload-kg", "60", *flags)
    expected = _expected(setup, Payload(10.0), {"2": 1.0e6, "2p": 2.0e6})
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)


def test_a_robot_file_gives_the_stiffness_a_params_json_lacks(setup, tmp_path, capsys):
    """A PARAMS.json written before the key (no payload, no stiffness in its description):
    --payload-kg alone is one line naming what is missing, nothing written; --robot FILE
    with the stiffness and --calibration-payload-kg make it work. Catches an old file
    unreadable, a missing input turned into 0 or a traceback, and --robot's stiffness ignored."""
    _, params, desc, targets, _, _ = setup
    data = json.loads(params.read_text())
    del data["payload"]
    for t in data["description"]["links"]:
        t.pop("stiffness_nm_per_rad", None)
        t.pop("stiffness_source", None)
    old = tmp_path / "OLD.json"
    old.write_text(json.dumps(data))
    out = tmp_path / "J.csv"
    capsys.readouterr()
    for flags, says in (
        ((), f"--payload-kg needs --calibration-payload-kg (what the robot carried when it was "
         f"calibrated): {old} does not record it"),
        (("--calibration-payload-kg", "5"), "--payload-kg needs the stiffness of joint link '2'"),
        (("--calibration-payload-kg", "5", "--joint-stiffness", "2=1e6,3=1e6"),
         "--joint-stiffness: '3' is not a joint link the payload deflects (links 2, 2p)"),
    ):  # fmt: skip
        args = ["compensate", str(old), str(targets), "--out", str(out), "--payload-kg", "60"]
        assert main([*args, *flags]) == 2
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 1 and says in err[0], err
        assert not out.exists()
    got = _compensated(
        setup, "--payload-kg", "60", "--calibration-payload-kg", "5", "--robot", str(desc),
        params=old,
    )  # fmt: skip
    np.testing.assert_allclose(got, _expected(setup, Payload(5.0), STIFF), rtol=0, atol=1e-12)


def test_a_malformed_recorded_payload_is_one_line(setup, tmp_path, capsys):
    """A PARAMS.json whose payload is not {mass_kg >= 0, com_m: 3 numbers}: one line naming
    the file and the key. Catches a negative mass used as a payload."""
    _, params, _, targets, _, _ = setup
    data = json.loads(params.read_text())
    data["payload"] = {"mass_kg": -1.0, "com_m": [0, 0, 0]}
    bad = tmp_path / "BAD.json"
    bad.write_text(json.dumps(data))
    args = ["compensate", str(bad), str(targets), "--out", str(tmp_path / "J.csv")]
    assert main([*args, "--payload-kg", "60", "--joint-stiffness", "2=1e6,2p=1e6"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and f"{bad}: payload must be" in err[0], err


def test_calibrate_payload_flags_are_checked_before_anything_is_written(setup, tmp_path, capsys):
    """--payload-com-mm without --payload-kg, and a negative mass: one line, no PARAMS.json."""
    d = setup[0]
    out = tmp_path / "P.json"
    for flags, says in (
        (("--payload-com-mm", "0,0,1"), "--payload-com-mm needs --payload-kg"),
        (("--payload-kg", "-2"), "--payload-kg must be a mass >= 0 [kg], got -2.0"),
        (("--payload-kg", "2", "--payload-com-mm", "1,2"), "--payload-com-mm: expected three"),
    ):
        args = ["calibrate", str(d / "DATA.csv"), "--model", "4", "--out", str(out), *flags]
        assert main(args) == 2
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 1 and says in err[0], err
        assert not out.exists()


@pytest.mark.parametrize(
    ("keys", "says"),
    [
        ('stiffness_nm_per_rad = -1.0\nstiffness_source = "x"\n', "must be a positive number"),
        ("stiffness_nm_per_rad = 1e6\n", "needs stiffness_source"),
        ('stiffness_source = "x"\n', "stiffness_source without stiffness_nm_per_rad"),
    ],
)
def test_bad_stiffness_in_a_description_names_the_link_and_key(tmp_path, keys, says):
    """Catches a negative or unsourced stiffness accepted, and a stray source ignored."""
    text = (
        (ROBOTS_DIR / "smart_h4.toml").read_text().replace('name = "2p"\n', f'name = "2p"\n{keys}')
    )
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(DescriptionError) as err:
        load_robot(path)
    assert "[[links]] 2 (2p)" in str(err.value) and says in str(err.value), str(err.value)
    assert err.value.key in ("stiffness_nm_per_rad", "stiffness_source")


def test_stiffness_survives_params_json_and_the_calibrated_description(setup):
    """The stiffness and its source go through robot_to_dict / robot_from_dict and into
    PARAMS.robot.toml unchanged. Catches a key dropped on the way (compensate would then ask
    for a stiffness the user gave)."""
    d, _, desc, *_ = setup
    robot = load_robot(desc)
    back = robot_from_dict(robot_to_dict(robot))
    assert back.joint_stiffness() == STIFF == load_robot(d / "PARAMS.robot.toml").joint_stiffness()
    assert back.link("2p").stiffness_source == "test: by hand"
    assert load_robot("smart_h4").joint_stiffness() == {}  # the shipped H4 states none
    assert math.isclose(robot.link("2").stiffness or 0.0, 1.0e6)
