"""The FANUC R-2000iC/165F description and the walkthrough of docs/real-data/
fanuc-boby-klimchik.md, on a synthetic campaign in the layout of Boby & Klimchik's file.

The oracle is the ROS-Industrial URDF (tests/data/fanuc_r2000ic165f.urdf, expanded from
fanuc_r2000ic_support's xacro) chained by a forward model written here from the XML
(ElementTree, Rodrigues rotations about the signed axes: neither calib.robot.describe nor
calib.robot.transforms), fed fanuc_driver's mapping (URDF joint_3 = J3 + J2, J23_factor = 1), and
hand computations of two flange positions. The real data (no licence, not in this repository)
is used only where a copy is found on the machine (`H4_BOBY_KLIMCHIK` or the default mirror
path); the test skips cleanly otherwise.
"""

from __future__ import annotations

import csv
import functools
import importlib.util
import math
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calib.cli import main
from calib.fit.models import make_model
from calib.robot.description import load_robot
from tests.conftest import in_process
from tests.page_quotes import PageRun

ROOT = Path(__file__).resolve().parents[1]
URDF = ROOT / "tests" / "data" / "fanuc_r2000ic165f.urdf"
CONVERT = ROOT / "scripts" / "convert_boby_klimchik.py"
REAL = Path(
    os.environ.get("H4_BOBY_KLIMCHIK", "/work/.mirror/RABKKK+LaserTrackerPoseData4KinIdent/repo")
)


def _rodrigues(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    ex, ey, ez = np.eye(3)
    return _rodrigues(ez, y) @ _rodrigues(ey, p) @ _rodrigues(ex, r)


def urdf_tool0(q_urdf: np.ndarray) -> np.ndarray:
    """tool0 (4x4, base_link frame, metres) of the URDF file at URDF joint values [rad]."""
    return urdf_frames(q_urdf)[-1]


def urdf_frames(q_urdf: np.ndarray) -> list[np.ndarray]:
    """The frames of link_1 .. link_6 and tool0 (4x4, base_link, metres) at URDF joints."""
    joints = {j.get("name"): j for j in ET.parse(URDF).getroot().iter("joint")}
    T = np.eye(4)
    out = []
    chain = [f"joint_{k}" for k in range(1, 7)] + ["link_6-tool0"]
    for name, qi in zip(chain, [*q_urdf, 0.0]):
        j = joints[name]
        o = j.find("origin")
        J = np.eye(4)
        J[:3, 3] = [float(v) for v in o.get("xyz").split()]
        J[:3, :3] = _rpy(*[float(v) for v in o.get("rpy").split()])
        R = np.eye(4)
        if j.get("type") == "revolute":
            axis = np.array([float(v) for v in j.find("axis").get("xyz").split()])
            R[:3, :3] = _rodrigues(axis, qi)
        T = T @ J @ R
        out.append(T)
    return out


def fanuc_to_urdf(q: np.ndarray) -> np.ndarray:
    """fanuc_driver's linkage_transform, J23_factor = 1: URDF joint_3 = J3 + J2."""
    u = np.array(q, float)
    u[..., 2] += u[..., 1]
    return u


def _nominal(robot, q_deg: np.ndarray) -> np.ndarray:
    model = make_model("serial", robot, base=False, tool=False)
    return model.evaluate(np.radians(q_deg), np.zeros(len(model.parameters))).poses


def test_description_equals_the_urdf_in_fanucs_joints():
    """At 50 random controller joint values within the limits (J4/J6 up to +-360) the shipped
    description's flange frame equals the URDF's tool0 fed J3 + J2, to 1e-9 m and 1e-9.
    Catches a missing or wrong-signed J2/J3 coupling in [joint_map], any axis sign or length
    changed from what `h4 describe` derived, and a tool frame other than tool0."""
    robot = load_robot("fanuc_r2000ic165f")
    rng = np.random.default_rng(1)
    q = rng.uniform(np.degrees(robot.lower), np.degrees(robot.upper), size=(50, 6))
    ours = _nominal(robot, q)
    for i in range(len(q)):
        theirs = urdf_tool0(np.radians(fanuc_to_urdf(q[i])))
        np.testing.assert_allclose(ours[i], theirs, atol=1e-9)


@pytest.mark.parametrize(
    ("q_deg", "xz_mm"),
    [
        # J2 = 30, J3 = -30 (a row of the J2/J3 sweep): the elbow keeps its angle to the upper
        # arm; everything after joint 2 turns by 30 deg about +y: x = 312 + 1495 cos 30 +
        # 1300 sin 30, z = 670 - 1495 sin 30 + 1300 cos 30 (1495 = 1280 + 215, 1300 = 1075 + 225)
        ((0, 30, -30, 0, 0, 0), (2256.7080, 1048.3330)),
        # J3 = 30 alone: the forearm (1495 along, 225 up) raised 30 deg from the horizontal:
        # x = 312 + 1495 cos 30 - 225 sin 30, z = 670 + 1075 + 1495 sin 30 + 225 cos 30
        ((0, 0, 30, 0, 0, 0), (1494.2080, 2687.3557)),
    ],
)
def test_flange_by_hand_at_the_datasets_sweeps(q_deg, xz_mm):
    """The flange position at two configurations of the dataset's kind, computed by hand from
    the URDF's lengths. Catches the J2/J3 coupling read as J3 alone (the first case moves by
    hundreds of mm) and J3's sign (the second)."""
    p = _nominal(load_robot("fanuc_r2000ic165f"), np.array([q_deg], float))[0, :3, 3] * 1e3
    np.testing.assert_allclose([p[0], p[1], p[2]], [xz_mm[0], 0.0, xz_mm[1]], atol=1e-3)


def test_describe_check_with_the_drivers_mapping():
    """`h4 describe --check` of the shipped file against the URDF with fanuc_driver's mapping
    exits 0, and with the coupling's sign flipped exits 2: the shipped description is in
    FANUC's joints, not the URDF's (the coupling q3 = { coupling = { q2 = 1.0 } })."""
    base = ["describe", "--check", "fanuc_r2000ic165f", str(URDF), "--tip", "tool0", "--poses"]
    assert main([*base, "20", "--urdf-joints", "q1, q2, q3 + q2, q4, q5, q6"]) == 0
    assert main([*base, "20", "--urdf-joints", "q1, q2, q3 - q2, q4, q5, q6"]) == 2


# ---- a campaign in the layout of N1N2N3Jval.csv -----------------------------------------

# the dataset's single-joint sweeps (J1 alone, J2 with J3 = -J2, J3, J4, J5, J6 alone; J4 and
# J6 through +-360)
SWEEPS = [(-9, 0, 0, 0, 0, 0), (27, 0, 0, 0, 0, 0), (51, 0, 0, 0, 0, 0)]
SWEEPS += [(47, s, -s, 0, 0, 0) for s in (-30, 2, 34, 50)]
SWEEPS += [(47, 0, s, 0, 0, 0) for s in (-55, -25, 5, 20)]
SWEEPS += [(47, 0, 0, s, 0, 0) for s in (-360, -216, 72, 216, 360)]
SWEEPS += [(47, 0, 0, 0, s, 0) for s in (-75, -23, 29, 55)]
SWEEPS += [(47, 0, 0, 0, 0, s) for s in (-360, -72, 72, 216)]

# the three SMRs on the nest, in the flange frame (tool0) [m]: about 245 mm apart
NEST = np.array([[0.195, -0.047, 0.204], [0.050, -0.150, 0.330], [0.010, 0.150, 0.300]])


def write_source(path: Path, noise_mm: float = 0.0, seed: int = 0) -> None:
    """A file in Boby & Klimchik's layout (no header, 21 numbers: N1, N2, N3 [mm, tracker
    frame], six zeros, J1..J6 [deg]) of the URDF robot at the sweeps above."""
    rng = np.random.default_rng(seed)
    R = _rodrigues(np.array([0.01, -0.02, 1.0]), math.radians(22.0))
    t = np.array([-1.39, -3.66, -0.67])  # the tracker 4 m away, as in the real campaign
    lines = []
    for q in SWEEPS:
        T = urdf_tool0(np.radians(fanuc_to_urdf(np.array(q, float))))
        pts = [R @ (T[:3, :3] @ n + T[:3, 3]) + t for n in NEST]
        xyz = np.concatenate(pts) * 1e3 + rng.normal(0.0, noise_mm, 9)
        lines.append(" ".join(f"{v:.18e}" for v in [*xyz, *([0.0] * 6), *q]))
    path.write_text("\n".join(lines) + "\n")


@functools.cache
def _converter() -> Any:
    """scripts/convert_boby_klimchik.py as a module (loaded once)."""
    spec = importlib.util.spec_from_file_location("convert_boby_klimchik", CONVERT)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _convert(src: Path, out: Path, process: bool = False) -> subprocess.CompletedProcess[str]:
    """`convert_boby_klimchik.py SRC --out OUT` as subprocess.run reports it: its main in this
    process (tests/conftest.py's in_process: no interpreter start-up, about 0.3 s of CPU a
    call, 14 calls in the suite), or with `process` the script itself (the refusals' test:
    what the user's shell sees)."""
    args = [str(src), "--out", str(out)]
    if process:
        cmd = [sys.executable, str(CONVERT), *args]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    return in_process(_converter().main, ["convert_boby_klimchik.py", *args])


def test_converter_writes_one_row_per_smr_with_the_controller_joints(tmp_path):
    """The converter's output has 3 rows per source row (targets smr1..smr3 = N1..N3 in that
    order), positions as in the source, and J1..J6 from the source's columns 16-21. Catches
    joints taken from the six zero columns 10-15, the SMRs swapped, or a unit changed."""
    src = tmp_path / "N1N2N3Jval.csv"
    write_source(src)
    r = _convert(src, tmp_path / "d.csv")
    assert r.returncode == 0, r.stderr
    with (tmp_path / "d.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 * len(SWEEPS)
    source = np.loadtxt(src)
    for k, row in enumerate(rows):
        c, s = divmod(k, 3)
        assert row["pose_id"] == f"c{c + 1:02d}" and row["target"] == f"smr{s + 1}"
        xyz = [float(row[a]) for a in ("x_mm", "y_mm", "z_mm")]
        assert xyz == source[c, 3 * s : 3 * s + 3].tolist()
        assert [float(row[f"q{j}_deg"]) for j in range(1, 7)] == list(SWEEPS[c])


def test_converter_refuses_another_layout(tmp_path):
    """A row of another width, or nonzero columns 10-15, is refused by row in one line and
    nothing is written (not converted into a dataset of wrong joints)."""
    src = tmp_path / "s.csv"
    write_source(src)
    lines = src.read_text().splitlines()
    bad = lines[:2] + [" ".join(lines[2].split()[:20])] + lines[3:]
    (tmp_path / "w.csv").write_text("\n".join(bad) + "\n")
    r = _convert(tmp_path / "w.csv", tmp_path / "o.csv", process=True)
    assert r.returncode == 2 and "row 3" in r.stderr and "20 numbers" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "o.csv").exists()
    f = lines[0].split()
    f[11] = "1.0"
    (tmp_path / "z.csv").write_text("\n".join([" ".join(f), *lines[1:]]) + "\n")
    r = _convert(tmp_path / "z.csv", tmp_path / "o.csv", process=True)
    assert r.returncode == 2 and "row 1" in r.stderr and not (tmp_path / "o.csv").exists()


def test_walkthrough_calibrates_the_synthetic_campaign(tmp_path, capsys):
    """The walkthrough's commands on a noise-free synthetic campaign of the nominal URDF robot:
    `h4 check` finds it usable with a nominal misfit below 1e-3 mm, `h4 calibrate --model
    serial` converges with residuals below 1e-3 mm and the SMRs' distances of NEST (the nest
    frame's offsets: smr2 on x at |N2 - N1|). Catches a description or converter that does not
    reproduce the URDF robot in FANUC's joints (a misfit of mm to m), the J4/J6 +-360 rows read
    as other poses, and offsets in other units."""
    src, data = tmp_path / "src.csv", tmp_path / "fanuc.csv"
    write_source(src)
    assert _convert(src, data).returncode == 0
    capsys.readouterr()
    assert main(["check", str(data), "--robot", "fanuc_r2000ic165f", "--json"]) == 0
    import json

    report = json.loads(capsys.readouterr().out)
    assert report["usable"] and report["holds"]["nominal_misfit_mm"]["median"] < 1e-3
    out = tmp_path / "p.json"
    cmd = ["calibrate", str(data), "--robot", "fanuc_r2000ic165f", "--model", "serial"]
    assert main([*cmd, "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(out), str(data), "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert stats["n"] == 3 * len(SWEEPS) and stats["position_mm"]["max"] < 1e-3
    offsets = json.loads(out.read_text())["targets"]
    assert offsets["smr2"]["offset_m"][0] == pytest.approx(np.linalg.norm(NEST[1] - NEST[0]))
    assert np.linalg.norm(offsets["smr3"]["offset_m"]) == pytest.approx(
        np.linalg.norm(NEST[2] - NEST[0])
    )


def test_a_forgotten_coupling_on_a_three_smr_campaign_is_named(tmp_path, capsys):
    """The description without its J2/J3 coupling (what `h4 describe` writes before the user
    sets the joint map) on the 3-SMR campaign: `h4 check` says NOT usable and `h4 calibrate`
    refuses (exit 2, nothing written), both naming `q3 = { sign = 1, coupling = { q2 = 1 } }`.
    Catches calib.fit.plausibility registering one tool offset for every row of a target
    campaign: the nest's 245 mm spread then hides the convention mistake (the check passed
    and calibrate wrote a fit 54 mm off with a_1 1.9 m from nominal)."""
    src, data = tmp_path / "src.csv", tmp_path / "fanuc.csv"
    write_source(src, noise_mm=0.02)
    assert _convert(src, data).returncode == 0
    text = (ROOT / "calib" / "robots" / "fanuc_r2000ic165f.toml").read_text()
    entry = "q3 = { coupling = { q2 = 1.0 } }"
    assert entry in text
    bad = tmp_path / "uncoupled.toml"
    bad.write_text(text.replace(entry, ""))
    capsys.readouterr()
    assert main(["check", str(data), "--robot", str(bad)]) == 2
    report = capsys.readouterr().out
    assert "NOT usable" in report and "q3 = { sign = 1, coupling = { q2 = 1 } }" in report
    out = tmp_path / "p.json"
    cmd = ["calibrate", str(data), "--robot", str(bad), "--model", "serial", "--out", str(out)]
    assert main(cmd) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "coupling = { q2 = 1 }" in err
    assert not out.exists()


def test_summary_of_a_reflector_campaign_says_no_orientation(tmp_path):
    """PARAMS.summary.md of a 3-SMR fit counts rows and targets and says no orientation was
    measured. Catches the summary's "rms orientation 0.00000 deg" on data without any
    orientation (a fit it never made) and "poses" for SMR rows."""
    src, data = tmp_path / "src.csv", tmp_path / "fanuc.csv"
    write_source(src, noise_mm=0.02)
    assert _convert(src, data).returncode == 0
    out = tmp_path / "p.json"
    cmd = ["calibrate", str(data), "--robot", "fanuc_r2000ic165f", "--model", "serial"]
    assert main([*cmd, "--out", str(out)]) == 0
    head = (tmp_path / "p.summary.md").read_text().splitlines()[2]
    assert f"on {3 * len(SWEEPS)} rows (3 targets)" in head
    assert "no orientation measured" in head and "rms orientation" not in head


# ---- the real data, where a copy is on the machine -----------------------------------------


def _real_source(tmp_path: Path) -> Path:
    out = tmp_path / "N1N2N3Jval.csv"
    if (REAL / "N1N2N3Jval.csv").is_file():
        out.write_bytes((REAL / "N1N2N3Jval.csv").read_bytes())
        return out
    r = subprocess.run(
        ["git", "-C", str(REAL), "show", "HEAD:N1N2N3Jval.csv"], capture_output=True, timeout=30
    )
    if r.returncode != 0 or not r.stdout:
        pytest.skip(f"Boby & Klimchik's data not found at {REAL} (set H4_BOBY_KLIMCHIK)")
    out.write_bytes(r.stdout)
    return out


class Walkthrough(PageRun):
    """The walkthrough's scratch folder on the real campaign: `boby/N1N2N3Jval.csv` (the
    clone's file), `r2000ic165f.urdf` (tests/data's expansion of the ROS-I xacro), links to the
    repository's scripts/ and calib/, every command run in it once (tests/page_quotes.PageRun):
    the page's test and the tests of its numbers share the runs (the leave-one-out
    crossvalidate alone is 36 fits)."""


CONVERT_CMD = ("python", "scripts/convert_boby_klimchik.py", "boby/N1N2N3Jval.csv", "--out",
               "fanuc.csv")  # fmt: skip


@pytest.fixture(scope="module")
def walkthrough(tmp_path_factory: pytest.TempPathFactory) -> Walkthrough:
    """The real campaign converted as the walkthrough converts it (skips without the data),
    and smr1_targets.csv (the header and the smr1 rows of fanuc.csv) for its compensate."""
    folder = tmp_path_factory.mktemp("walkthrough")
    (folder / "boby").mkdir()
    _real_source(folder / "boby")
    for name in ("scripts", "calib"):
        (folder / name).symlink_to(ROOT / name)
    (folder / "r2000ic165f.urdf").write_bytes(URDF.read_bytes())
    w = Walkthrough(folder)
    done = w.run(*CONVERT_CMD)
    assert done.returncode == 0, done.stderr
    lines = (folder / "fanuc.csv").read_text().splitlines()
    smr1 = [ln for ln in lines[1:] if ln.split(",")[1] == "smr1"]
    (folder / "smr1_targets.csv").write_text("\n".join([lines[0], *smr1]) + "\n")
    return w


PAGE = ROOT / "docs" / "real-data" / "fanuc-boby-klimchik.md"
# commands of the page that the test does not run, and why (every other one runs)
NOT_RUN = {
    "git clone https://github.com/RABKKK/LaserTrackerPoseData4KinIdent boby": "the network: "
    "the fixture copies the clone's N1N2N3Jval.csv from the machine's copy",
    "git clone https://github.com/ros-industrial/fanuc_experimental": "the network",
    "cp fanuc_experimental/fanuc_r2000ic_support/urdf/r2000ic165f_macro.xacro .": "from that clone",
    "python scripts/expand_xacro.py r2000ic165f_macro.xacro --name fanuc_r2000ic165f --out "
    "r2000ic165f.urdf": "needs the xacro; tests/data/fanuc_r2000ic165f.urdf is its output, "
    "copied in",
    "h4 crossvalidate fanuc.csv --robot fanuc_r2000ic165f --model "
    "serial,serial+compliance,serial+gravity --leave-one-out": "108 fits (about 2 min at load 4-8, "
    "measured 2026-12-24): the suite's bound; test_model_choice and test_real_fanuc_gravity "
    "compare the two models on 6 and 3 folds in file order",
}


def test_the_walkthrough_prints_what_its_page_quotes(walkthrough):
    """Every command of docs/real-data/fanuc-boby-klimchik.md but NOT_RUN, in the page's order
    in one folder (the page's ```toml edit applied to my_r2000.toml where it stands), exits
    with the status it states (`# exit N`, else 0) and prints what the page quotes under it:
    each number as printed, `...` for what is left out (tests/page_quotes.py). Catches the
    page drifting from the code: a row count, a residual, a held-out mean, an exit status or a
    message that changed while the page kept the old one (last session's drift: the serial
    comparison row 0.341 against the printed 0.322, after the rejection changed)."""
    from tests.page_quotes import check_page
    from tests.test_docs import _blocks

    [(toml_line, toml)] = [(b[0], b[2]) for b in _blocks(PAGE) if b[1] == "toml"]
    edited = []

    def edit_where_the_page_does(c) -> None:
        if not edited and c.line > toml_line:  # the user edits my_r2000.toml here
            path = walkthrough.folder / "my_r2000.toml"
            text = path.read_text()
            assert text.count("[joint_map]\n") == 1
            path.write_text(text.replace("[joint_map]\n", "\n".join(toml) + "\n"))
            edited.append(c.line)

    failures = check_page(PAGE, walkthrough, NOT_RUN, edit_where_the_page_does)
    assert edited and not failures, "\n".join(failures)


def test_a_quote_matches_only_what_was_printed():
    """tests/page_quotes.quoted_in by hand (runs without the data): a quote wrapped over two
    page lines matches the one printed line; `...` skips; every number must be printed whole
    (0.27 is not 0.272, 2.017 is not 12.017); fragments in order; a round-off number (below
    1e-9, in scientific notation) matches any such number but not 1e-3. Catches a check that
    passes on a drifted number (prefix or substring matching) or on fragments out of order."""
    from tests.page_quotes import quoted_in

    printed = (
        "h4: fold 1/3: mean 0.272 mm\nPooled over 108 rows: calibrated 12.017 / 0.5 mm, 1.05e-12 mm"
    )
    assert quoted_in(["h4: fold 1/3: mean", "0.272 mm ... Pooled over 108"], printed) is None
    assert quoted_in(["mean 0.27 mm"], printed) is not None
    assert quoted_in(["mean 0.27 ... Pooled"], printed) is not None  # a fragment ends 0.27
    assert quoted_in(["calibrated 2.017 /"], printed) is not None
    assert quoted_in(["... 2.017 / 0.5 mm"], printed) is not None  # a fragment starts 2.017
    assert quoted_in(["... 12.017 / 0.5 mm"], printed) is None
    assert quoted_in(["Pooled over 108 ... fold 1/3"], printed) is not None
    assert quoted_in(["0.5 mm, 3.1e-13 mm"], printed) is None
    assert quoted_in(["0.5 mm, 3.1e-13 mm"], printed.replace("1.05e-12", "1.05e-3")) is not None


def test_the_walkthroughs_compensated_joints(walkthrough):
    """The page's numbers on `h4 compensate`'s output (prose, not printed): J1..J3 within
    0.012 deg (0.0123 measured) of the commanded values at all 36 configurations, c09's J2
    1.996 and J3 -1.998 (commanded 2 and -2). Catches the compensation dropping the J2/J3
    coupling (J3 off by J2) and the page's numbers drifting from it."""
    calibrate = ("h4", "calibrate", "fanuc.csv", "--robot", "fanuc_r2000ic165f", "--model",
                 "serial+compliance", "--out", "compliance.json")  # fmt: skip
    assert walkthrough.run(*calibrate).returncode == 0
    cmd = ("h4", "compensate", "compliance.json", "smr1_targets.csv", "--position-only",
           "--out", "joints.csv")  # fmt: skip
    assert walkthrough.run(*cmd).returncode == 0
    with (walkthrough.folder / "joints.csv").open() as f:
        got = {r["pose_id"]: r for r in csv.DictReader(f)}
    with (walkthrough.folder / "smr1_targets.csv").open() as f:
        asked = {r["pose_id"]: r for r in csv.DictReader(f)}
    assert len(got) == 36
    worst = max(
        abs(float(got[p][f"q{j}_deg"]) - float(asked[p][f"q{j}_deg"]))
        for p in got
        for j in (1, 2, 3)
    )
    assert 0.011 < worst < 0.0125, worst
    assert round(float(got["c09"]["q2_deg"]), 3) == 1.996
    assert round(float(got["c09"]["q3_deg"]), 3) == -1.998


def test_real_campaign_numbers_of_the_walkthrough(walkthrough, capsys):
    """On the real R-2000iC/165F campaign (when present): usable, the nominal robot within
    1 mm (median, after registration), the serial fit's residual mean below 0.3 mm, and
    serial+compliance below 0.2 mm mean and 0.5 mm max: the numbers the walkthrough states.
    Catches a regression of the description, the converter or the targets' fit on real data
    (the uncoupled J3 misses by 110 mm, the R-2000iC/270F's flange by 25 mm)."""
    import json

    capsys.readouterr()
    assert (
        main(
            [
                "check",
                str(walkthrough.folder / "fanuc.csv"),
                "--robot",
                "fanuc_r2000ic165f",
                "--json",
            ]
        )
        == 0
    )
    assert json.loads(capsys.readouterr().out)["holds"]["nominal_misfit_mm"]["median"] < 1.0
    for model, name, mean_mm, max_mm in (
        ("serial", "serial.json", 0.3, None),
        ("serial+compliance", "compliance.json", 0.2, 0.5),
    ):
        cmd = ("h4", "calibrate", "fanuc.csv", "--robot", "fanuc_r2000ic165f", "--model", model,
               "--out", name)  # fmt: skip
        assert walkthrough.run(*cmd).returncode == 0
        done = walkthrough.run("h4", "evaluate", name, "fanuc.csv", "--json")
        assert done.returncode == 0, done.stderr
        stats = json.loads(done.stdout)["position_mm"]
        assert stats["mean"] < mean_mm and (max_mm is None or stats["max"] < max_mm)


def test_the_fanuc_walkthroughs_held_out_numbers(walkthrough):
    """Boby & Klimchik's FANUC campaign (when a copy is on the machine): every third
    configuration held out (`--folds 3 --in-order`, fold 2 = c02, c05, ..., c35) and leave one
    out reproduce the walkthrough's hand-made splits (docs/real-data/fanuc-boby-klimchik.md:
    serial 0.272 / 1.057 mm and 0.322 mean, 2.02 worst; serial+compliance 0.194 / 0.479 and
    0.233, 1.03). With the former rejection by misfit alone serial was 0.226 / 0.717 and 0.341
    (c12 dropped in 32 of 36 leave-one-out folds); issue 31's rejection keeps it.
    Catches folds other than the documented ones on real data, a fold fitted
    otherwise than h4 calibrate fits the hand-made split. (The serial runs are the page's own
    commands: test_the_walkthrough_prints_what_its_page_quotes shares them.)"""
    common = ("h4", "crossvalidate", "fanuc.csv", "--robot", "fanuc_r2000ic165f", "--model")
    for model, third, loo in (
        ("serial", (0.272, 1.057), (0.322, 2.017)),
        ("serial+compliance", (0.194, 0.479), (0.233, 1.027)),
    ):
        # --prior none: the walkthrough's numbers are the plain fit's
        folds = walkthrough.report(*common, model, "--folds", "3", "--in-order", "--prior", "none")
        fold = folds["fold_results"][1]
        assert fold["configurations"] == [f"c{i:02d}" for i in range(2, 37, 3)]
        got = fold["held_out"]["position_mm"]
        assert (got["mean"], got["max"]) == pytest.approx(third, abs=6e-4)
        out = walkthrough.report(*common, model, "--leave-one-out", "--prior", "none")
        pooled = out["pooled"]["held_out"]["position_mm"]
        assert (pooled["mean"], pooled["max"]) == pytest.approx(loo, abs=6e-4)


@pytest.mark.slow
def test_walkthrough_numbers_on_a_noisy_synthetic_campaign(tmp_path, capsys):
    """What the two real-data tests check (this one and test_crossvalidate's), where the copy
    is absent: on a synthetic campaign in the file's layout (the URDF robot, tracker noise
    0.02 mm), `h4 check` finds the nominal robot within the noise (median misfit below 0.1 mm;
    the real one's 1 mm), serial and serial+compliance fit to the noise (residual mean below
    0.04 mm, the 3-D noise's mean length being 0.032 mm), and `h4 crossvalidate --folds 3
    --in-order` holds out every third configuration (fold 2 = c02, c05, ...), leave-one-out
    each once, both predicting held-out rows to the noise. Catches the walkthrough's commands
    broken on its data layout without the data."""
    import json

    src, data = tmp_path / "src.csv", tmp_path / "fanuc.csv"
    write_source(src, noise_mm=0.02, seed=4)
    assert _convert(src, data).returncode == 0
    capsys.readouterr()
    assert main(["check", str(data), "--robot", "fanuc_r2000ic165f", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["holds"]["nominal_misfit_mm"]["median"] < 0.1
    n = len(SWEEPS)
    common = ["crossvalidate", str(data), "--robot", "fanuc_r2000ic165f", "--json"]
    for model in ("serial", "serial+compliance"):
        out = tmp_path / f"{model}.json"
        cmd = ["calibrate", str(data), "--robot", "fanuc_r2000ic165f", "--model", model]
        assert main([*cmd, "--out", str(out)]) == 0
        capsys.readouterr()
        assert main(["evaluate", str(out), str(data), "--json"]) == 0
        stats = json.loads(capsys.readouterr().out)["position_mm"]
        assert stats["mean"] < 0.04 and stats["max"] < 0.15, stats
        assert main([*common, "--model", model, "--folds", "3", "--in-order"]) == 0
        fold = json.loads(capsys.readouterr().out)["fold_results"][1]
        assert fold["configurations"] == [f"c{i:02d}" for i in range(2, n + 1, 3)]
        assert fold["held_out"]["position_mm"]["mean"] < 0.1
    assert main([*common, "--model", "serial", "--leave-one-out"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert len(result["fold_results"]) == n and result["pooled"]["rows"] == 3 * n
    assert result["pooled"]["held_out"]["position_mm"]["mean"] < 0.1


def test_expected_std_by_hand():
    """Identifiability.expected_std is sqrt(diag((J^T J)^-1)) of the weighted Jacobian:
    by hand, columns (2, 0, 0) and (0, 4, 0) give 1/2 and 1/4; (1, 1) and (3, -1) give
    J^T J = [[2, 2], [2, 10]], inverse [[10, -2], [-2, 2]] / 16: sqrt(10/16) and sqrt(2/16).
    least_determined lists lengths (a/b/d, target offsets) in mm and angles in degrees.
    Catches the column scaling left in (std of the scaled Jacobian), a missing square root or
    the diagonal of J^T J instead of its inverse."""
    from calib.fit.identifiability import analyse_matrix, least_determined

    a = analyse_matrix(np.array([[2.0, 0.0], [0.0, 4.0], [0.0, 0.0]]), ("d_1", "theta_2"))
    np.testing.assert_allclose(a.expected_std, [0.5, 0.25], rtol=1e-12)
    b = analyse_matrix(np.array([[1.0, 3.0], [1.0, -1.0]]), ("smr2_x", "alpha_3"))
    np.testing.assert_allclose(b.expected_std, [math.sqrt(10 / 16), math.sqrt(2 / 16)])
    lengths, angles = least_determined(b)
    assert lengths == [f"smr2_x {math.sqrt(10 / 16) * 1e3:.3g} mm"]
    assert angles == [f"alpha_3 {math.degrees(math.sqrt(2 / 16)):.3g} deg"]
    assert analyse_matrix(np.array([[1.0, 1.0], [2.0, 2.0]]), ("a_1", "d_1")).expected_std is None


def test_rank_line_separates_the_models_parameters_from_the_offsets(tmp_path, capsys):
    """`h4 check --model serial` and `h4 identifiability` on the 3-SMR campaign say "rank 33 of
    33 (30 of the model, 3 target offsets)" (30 = 6 links x 4 + base 4 + tool 2 by the derived
    list; 3 = smr2's x and smr3's x, y in the nest frame), so a user comparing with
    `h4 calibrate`'s "30 parameters" is not left guessing. Catches the offsets counted as
    model parameters, or the nest gauge's fixed components counted as free."""
    src, data = tmp_path / "src.csv", tmp_path / "fanuc.csv"
    write_source(src, noise_mm=0.02)
    assert _convert(src, data).returncode == 0
    capsys.readouterr()
    assert main(["check", str(data), "--robot", "fanuc_r2000ic165f", "--model", "serial"]) == 0
    assert "rank 33 of 33 (30 of the model, 3 target offsets)" in capsys.readouterr().out
    cmd = ["identifiability", str(data), "--robot", "fanuc_r2000ic165f", "--model", "serial"]
    assert main(cmd) == 0
    out = capsys.readouterr().out
    assert "rank 33 of 33 (30 of the model, 3 target offsets)" in out
    assert "least determined" in out


def test_forearm_compliance_term_follows_the_forearms_angle():
    """serial+compliance's G2/G3 basis (cos, sin of the term's argument) is of the forearm's
    absolute angle in the arm plane, whatever the chain's axis directions: on the R-2000iC's
    description (from `h4 describe`: joint 3's z flipped, alpha_2 = 180 deg) the argument is
    +-(the URDF forearm's elevation) + a constant at 40 random joints, the elevation taken
    from the URDF frames (joint_4 to joint_5) by this file's forward model. Catches the
    argument summed as theta_2 + theta_3 regardless of the axes (here -90 + 2 J2 + J3 deg, not
    the forearm's -J3: the deflection would follow the wrong angle)."""
    from calib.robot.structure import serial_structure

    robot = load_robot("fanuc_r2000ic165f")
    terms = {t.gain: t for t in serial_structure(robot, compliance=True).compliance}
    rng = np.random.default_rng(3)
    q = rng.uniform(np.degrees(robot.lower), np.degrees(robot.upper), size=(40, 6))
    arg = np.radians(q) @ np.array(terms["G2"].coeffs) + terms["G2"].offset
    assert terms["G3"].coeffs == terms["G2"].coeffs and terms["G3"].offset == terms["G2"].offset
    elevation = []
    for qi in q:
        F = urdf_frames(np.radians(fanuc_to_urdf(qi)))
        d = F[4][:3, 3] - F[3][:3, 3]  # joint_4 origin (link_4) to joint_5 origin (link_5)
        elevation.append(math.atan2(d[2], math.hypot(d[0], d[1]) * np.sign(d @ F[0][:3, 0])))
    elevation = np.array(elevation)
    fits = []
    for sign in (1.0, -1.0):
        c = np.angle(np.exp(1j * (arg - sign * elevation)))
        fits.append(np.ptp(np.unwrap(c)))
    assert min(fits) < 1e-9, fits


def test_check_notes_a_description_of_another_family_member(tmp_path, capsys):
    """The R-2000iC/165F campaign checked against the description with the /125L's forearm
    (d_4 1730 mm instead of 1280, the ROS-I r2000ic125l URDF): still usable (the data are
    fine), with a note that the nominal robot misses by more than 25 mm and asking whether the
    description is the robot measured; positions spread 2.9 (0.4) times the description's
    reach, no units factor, say the description may be of a smaller (larger) robot. Catches
    `h4 check` calling such a file usable without a word (its fit converges to the same
    residual and only the deviations give it away) and a units message that only blames the
    units."""
    src, data = tmp_path / "src.csv", tmp_path / "fanuc.csv"
    write_source(src, noise_mm=0.02)
    assert _convert(src, data).returncode == 0
    text = (ROOT / "calib" / "robots" / "fanuc_r2000ic165f.toml").read_text()
    assert "d_m = -1.28\n" in text
    long = tmp_path / "r2000ic125l.toml"
    long.write_text(text.replace("d_m = -1.28\n", "d_m = -1.73\n"))
    capsys.readouterr()
    assert main(["check", str(data), "--robot", str(long)]) == 0
    out = capsys.readouterr().out
    assert "usable" in out and "NOT usable" not in out
    note = [ln for ln in out.splitlines() if "the nominal robot misses the measurements" in ln]
    assert len(note) == 1 and note[0].startswith("  note:") and str(long) in note[0]
    assert float(note[0].split(" by ")[1].split(" mm")[0]) > 25.0  # 52 mm after registration
    assert main(["check", str(data), "--robot", "fanuc_r2000ic165f"]) == 0
    assert "misses the measurements" not in capsys.readouterr().out
    from calib.errors import UnitsError
    from calib.fit.plausibility import check_scale

    flange = _nominal(load_robot("fanuc_r2000ic165f"), np.array(SWEEPS, float))
    for factor, size in ((2.9, "smaller"), (0.4, "larger")):  # no units factor near either
        with pytest.raises(UnitsError) as exc:
            check_scale(flange, factor * flange[:, :3, 3], "D")
        assert f"the description is of a {size} robot than the one measured" in str(exc.value)
