"""A new user's first hour (issue 26): a campaign folder that remembers its robot (`h4 init`,
h4.toml), help that states every default and describes every option, and each rough edge the
issue found, through the command line as a user meets it.

Oracles are the files the commands write (their columns, PARAMS.json's robot and model), the
parser's own option lists, and the repository's mjcf/ folder before and after."""

from __future__ import annotations

import argparse
import csv
import io
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from calib import cli
from calib.cli import campaign

ROOT = Path(__file__).resolve().parents[1]


def h4(capsys, *argv: object) -> tuple[int, str, str]:
    try:
        rc = cli.main([str(a) for a in argv])
    except SystemExit as exc:  # argparse's refusals
        rc = int(exc.code or 0)
    out = capsys.readouterr()
    return rc, out.out, out.err


def header(path: Path) -> list[str]:
    with path.open(newline="") as fh:
        return next(csv.reader(fh))


# ------------------------------------------------------------------ the campaign folder


@pytest.mark.slow
def test_a_campaign_gives_robot_and_model_once(tmp_path, monkeypatch, capsys):
    """`h4 init --robot abb_irb120 --model serial` once: simulate writes the IRB 120's joint
    columns, calibrate fits its serial model without --model or --robot, says where the robot
    came from, and a flag overrides the setting. Catches h4.toml read but not applied, applied
    over an explicit flag, or applied silently."""
    monkeypatch.chdir(tmp_path)
    rc, _, _ = h4(capsys, "init", "--robot", "abb_irb120", "--model", "serial")
    assert rc == 0 and (tmp_path / "h4.toml").is_file()
    rc, _, err = h4(capsys, "simulate", "--poses", "30", "--out", "data.csv")
    assert rc == 0, err
    assert "robot abb_irb120 (from h4.toml in this folder" in err
    cols = header(tmp_path / "data.csv")
    assert "q3_deg" in cols and "q2p_deg" not in cols  # the IRB 120's joints, not the H4's
    rc, _, err = h4(capsys, "calibrate", "data.csv", "--out", "p.json")
    assert rc == 0, err
    params = json.loads((tmp_path / "p.json").read_text())
    assert params["model"] == "serial"
    assert "abb_irb120" in json.dumps(params["robot"])[:2000]
    rc, _, err = h4(capsys, "calibrate", "data.csv", "--model", "3", "--out", "c.json")
    assert rc == 0, err
    assert json.loads((tmp_path / "c.json").read_text())["model"] == "serial+compliance"
    rc, _, err = h4(capsys, "crossvalidate", "data.csv", "--folds", "3")
    assert rc == 0, err


def test_config_flag_and_its_refusals(tmp_path, monkeypatch, capsys):
    """--config FILE from another folder; a refusal of a replaced h4.toml, an unknown key and
    a wrong type, each in one line naming the file (and the key). Catches a settings file that
    is silently ignored, or a typo in it that changes nothing."""
    monkeypatch.chdir(tmp_path)
    assert h4(capsys, "init", "--robot", "abb_irb120")[0] == 0
    assert h4(capsys, "init", "--robot", "ur10e", "--config", "other.toml")[0] == 0
    assert 'robot = "ur10e"' in (tmp_path / "other.toml").read_text()
    rc, _, err = h4(capsys, "init", "--robot", "smart_h4")
    assert rc == 2 and "exists" in err and len(err.strip().splitlines()) == 1
    other = tmp_path / "elsewhere"
    other.mkdir()
    monkeypatch.chdir(other)
    _, _, err = h4(
        capsys, "check", ROOT / "docs/examples/iso9283-poses.csv", "--config", "../h4.toml"
    )
    assert "robot abb_irb120 (from " in err  # the file is the H4's: refused, but by the IRB's
    bad = tmp_path / "bad.toml"
    bad.write_text('robot = "abb_irb120"\nmodle = "serial"\n')
    rc, _, err = h4(capsys, "check", "x.csv", "--config", bad)
    assert rc == 2 and "unknown key 'modle'" in err and str(bad) in err
    bad.write_text("noise_mm = -1\n")
    rc, _, err = h4(capsys, "check", "x.csv", "--config", bad)
    assert rc == 2 and "noise_mm" in err and len(err.strip().splitlines()) == 1


def test_a_required_model_may_come_from_the_campaign(tmp_path, monkeypatch, capsys):
    """Without h4.toml, `h4 calibrate` without --model is refused naming the flag and the
    setting (it was argparse's `required`, which a setting must be able to satisfy)."""
    monkeypatch.chdir(tmp_path)
    rc, _, err = h4(capsys, "calibrate", "x.csv", "--out", "p.json")
    assert rc == 2 and "--model is required" in err and "h4.toml" in err


def test_another_robots_joint_columns_name_the_robot(tmp_path, monkeypatch, capsys):
    """A q1..q6 file checked and calibrated as the default Smart H4 names the robots whose
    joints these are and the --robot to pass; a file fitting no robot says so; a file of the
    H4 missing one joint column stays a missing column. Catches the bare 'missing column
    q2p_deg' of the issue."""
    monkeypatch.chdir(tmp_path)
    rc, _, _ = h4(capsys, "simulate", "--robot", "abb_irb120", "--poses", "5", "--out", "irb.csv")
    assert rc == 0
    rc, out, _ = h4(capsys, "check", "irb.csv")
    assert rc == 2 and "pass --robot abb_irb120 " in out  # the one of six q1..q6 robots it fits
    rc, _, err = h4(capsys, "calibrate", "irb.csv", "--model", "1", "--out", "p.json")
    assert rc == 2 and "abb_irb120" in err and "pass --robot" in err
    assert len(err.strip().splitlines()) == 1
    odd = tmp_path / "odd.csv"
    odd.write_text("a_deg,b_deg,x_mm,y_mm,z_mm\n1,2,3,4,5\n")
    rc, _, err = h4(capsys, "calibrate", odd, "--model", "1", "--out", "p.json")
    assert rc == 2 and "fit no shipped robot" in err
    h4_file = tmp_path / "h4.csv"
    h4_file.write_text(
        "q1_deg,q2_deg,q2p_deg,q4_deg,q5_deg,x_mm,y_mm,z_mm\n0,-90,-180,0,30,1,2,3\n"
    )
    rc, _, err = h4(capsys, "calibrate", h4_file, "--model", "1", "--out", "p.json")
    assert rc == 2 and "q6_deg" in err and "--robot" not in err


# ------------------------------------------------------------------ help that guides


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    return campaign.subcommands(cli.build_parser(cli.installed_plugins()))


def test_every_option_is_described_and_states_its_default():
    """Every option of every command has a help text, and every option with a default shows
    it (or says in words what happens without it). Catches a new option added without help,
    and a silent default like simulate's --validation-fraction 0.25."""
    subs = _subcommands()
    assert {"init", "calibrate", "simulate", "run", "export", "identifiability"} <= set(subs)
    for name, sub in subs.items():
        formatter = sub._get_formatter()
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            assert action.help, f"h4 {name} {action.option_strings or action.dest}: no help"
            default = action.default
            if isinstance(default, campaign.Default):
                default = default.value
            empty = isinstance(default, list | tuple) and not default  # repeatable, none given
            if action.option_strings and not empty and default not in (None, False):
                text = formatter._get_help_string(action) or ""
                assert "default" in text.lower(), f"h4 {name} {action.option_strings}: {text}"
    assert "(default: 0.25)" in subs["simulate"].format_help()


def test_top_level_help_has_the_workflow_and_exit_statuses(capsys):
    """`h4 --help`: the campaign's commands in order and the exit statuses 0, 2, 3, 130."""
    rc, out, _ = h4(capsys, "--help")
    assert rc == 0
    order = [out.index(f"h4 {c}") for c in ("init", "check", "calibrate", "evaluate", "export")]
    assert order == sorted(order)
    for status in ("0 ", "2 ", "3 ", "130"):
        assert f"\n  {status}" in out


@pytest.mark.slow
def test_run_list_offers_robot_only_where_it_is_taken(capsys):
    """table3, fig5 and table5 reproduce the paper on its robot: --list does not offer them a
    robot option (they refuse any other robot), table4 does."""
    _, out, _ = h4(capsys, "run", "--list")
    lines = {ln.split()[0]: ln for ln in out.splitlines() if ln.strip()}
    for name in ("table3", "fig5", "table5"):
        assert "robot" not in lines[name].split("[options:")[-1] or "[options:" not in lines[name]
        assert "Smart H4 only" in lines[name]
    assert "options: robot" in lines["table4"]


# ------------------------------------------------------------------ rough edges


@pytest.mark.slow
def test_testbed_model_of_your_own_description(tmp_path, monkeypatch, capsys):
    """`python -m testbed.model my_arm` (the README's old step 4) is one line, no traceback;
    a description of one's own without --out is refused and writes nothing into the
    repository's mjcf/; with --out the twin is written there and MuJoCo loads its scene."""
    before = sorted(p for p in (ROOT / "mjcf").rglob("*") if p.is_file())
    stamps = {p: p.stat().st_mtime_ns for p in before}

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "testbed.model", *args],
            cwd=tmp_path, capture_output=True, text=True,
        )  # fmt: skip

    res = run("my_arm")  # as the user ran it: a process, whose traceback would show
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "my_arm" in res.stderr
    from testbed import model_build as twin_model

    own = tmp_path / "my_arm.toml"
    own.write_text((ROOT / "calib/robots/abb_irb120.toml").read_text())
    monkeypatch.chdir(tmp_path)
    assert twin_model.main(["my_arm.toml"]) == 2
    assert "--out" in capsys.readouterr().err
    assert twin_model.main(["my_arm.toml", "--out", "twin"]) == 0
    after = sorted(p for p in (ROOT / "mjcf").rglob("*") if p.is_file())
    assert after == before and all(p.stat().st_mtime_ns == stamps[p] for p in after)
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(tmp_path / "twin" / "scene.xml"))
    assert model.njnt >= 6


@pytest.fixture(scope="module")
def plain_arm_calibration(tmp_path_factory):
    """A serial+compliance calibration of the IRB 120 twin (30 configurations)."""
    d = tmp_path_factory.mktemp("plain")
    for argv in (
        ["simulate", "--robot", "abb_irb120", "--poses", "30", "--out", d / "data.csv"],
        ["calibrate", d / "data.csv", "--robot", "abb_irb120", "--model", "3",
         "--out", d / "p.json"],
    ):  # fmt: skip
        assert cli.main([str(a) for a in argv]) == 0
    return d


@pytest.mark.slow
def test_export_advice_for_a_plain_arms_compliance_model_leads_somewhere(
    plain_arm_calibration, capsys
):
    """URDF and MJCF both refuse serial+compliance; neither may send the user to the other
    (the circle of the issue): both name the rigid model to calibrate and the table, which
    must then work."""
    d = plain_arm_calibration
    rc, _, urdf = h4(capsys, "export", d / "p.json", "--format", "urdf", "--out", d / "x.urdf")
    assert rc == 2 and "--model serial" in urdf and "--format table" in urdf
    assert "--format mjcf" not in urdf
    rc, _, mjcf = h4(capsys, "export", d / "p.json", "--format", "mjcf", "--out", d / "t/x.xml")
    assert rc == 2 and "--model serial" in mjcf and "--format table" in mjcf
    assert "--format urdf" not in mjcf
    rc, _, err = h4(capsys, "export", d / "p.json", "--format", "table", "--out", d / "params")
    assert rc == 0, err and (d / "params.csv").is_file()


@pytest.mark.slow
def test_counts_are_rows_of_the_csv_and_residuals(tmp_path, capsys):
    """Six configurations fitting the IRB 120's 30 serial parameters: the doubt says 6 rows of
    the CSV give 36 residuals (the issue's '36 rows for 30 parameters' counted residuals as
    rows); simulate's output counts configurations and the validation split."""
    rc, out, _ = h4(
        capsys, "simulate", "--robot", "abb_irb120", "--poses", "8",
        "--validation-fraction", "0.25", "--out", tmp_path / "few.csv",
    )  # fmt: skip
    assert rc == 0 and "8 configurations: 6 for calibration, 2 for validation" in out
    rc, _, err = h4(
        capsys, "calibrate", tmp_path / "few.csv", "--robot", "abb_irb120", "--model", "1",
        "--out", tmp_path / "p.json",
    )  # fmt: skip
    assert rc == 3
    assert "6 rows of the CSV give 36 residuals" in err and "30 parameters" in err


@pytest.mark.slow
def test_check_says_whether_poorly_determined_parameters_are_a_worry(tmp_path, capsys):
    """The ideal 3-SMR simulation lists poorly determined parameters (issue: without saying
    whether to worry): the note says it is usual and what judges the fit."""
    data = tmp_path / "smr.csv"
    assert h4(capsys, "simulate", "--poses", "40", "--targets", "3", "--out", data)[0] == 0
    rc, out, _ = h4(capsys, "check", data, "--model", "4")
    assert rc == 0 and "poorly determined" in out
    note = next(ln for ln in out.splitlines() if "poorly determined" in ln)
    assert "usual for a full model" in note and "crossvalidate" in note


def test_simulate_explains_its_statics_line(tmp_path, capsys):
    """The unexplained `closure <= 1.5e-15 m, 4 Newton iterations`: now in words, what was
    solved and what the number is."""
    rc, out, _ = h4(capsys, "simulate", "--poses", "5", "--out", tmp_path / "d.csv")
    assert rc == 0 and "closure <=" not in out
    assert "static equilibrium under gravity and joint springs" in out
    assert "the largest gap left in the loop" in out and "round-off" in out


@pytest.mark.slow
def test_joints_keep_their_columns_and_cycles_feed_iso9283(tmp_path, capsys):
    """`h4 simulate --joints` keeps the file's other columns (pose_id, a note) and --cycles N
    writes N cycles with a cycle column, which `h4 iso9283` takes as it is. Catches the
    issue's dropped pose_id and cycle columns (nothing could write a cycles file)."""
    joints = ROOT / "docs/examples/iso9283-poses.csv"
    cycles = tmp_path / "cycles.csv"
    rc, _, err = h4(capsys, "simulate", "--joints", joints, "--cycles", "4", "--out", cycles)
    assert rc == 0, err
    rows = list(csv.DictReader(io.StringIO(cycles.read_text())))
    assert len(rows) == 20
    assert [r["pose_id"] for r in rows[:5]] == ["P1", "P2", "P3", "P4", "P5"]
    assert sorted({r["cycle"] for r in rows}) == ["1", "2", "3", "4"]
    data = tmp_path / "data.csv"
    assert h4(capsys, "simulate", "--poses", "40", "--out", data)[0] == 0
    assert h4(capsys, "calibrate", data, "--model", "2", "--out", tmp_path / "p.json")[0] == 0
    rc, out, err = h4(capsys, "iso9283", cycles, tmp_path / "p.json", "--json")
    assert rc == 0, err
    assert "P5" in out
    x = tmp_path / "x.csv"
    rc, _, err = h4(capsys, "simulate", "--poses", "5", "--cycles", "2", "--out", x)
    assert rc == 2 and "--cycles" in err


def test_a_sweeps_log_never_goes_quiet(monkeypatch):
    """On a log (not a terminal) the sweep prints a line per finished task and one every
    HEARTBEAT_S seconds while none finishes (the issue: minutes of silence)."""
    from testbed import sweep

    now = [0.0]
    monkeypatch.setattr(sweep.time, "perf_counter", lambda: now[0])
    log = io.StringIO()
    progress = sweep.Progress(total=3, skipped=0, stream=log)
    progress.show()
    assert log.getvalue() == ""  # nothing new yet
    now[0] = sweep.HEARTBEAT_S + 1
    progress.show()
    assert log.getvalue().count("\n") == 1  # the heartbeat
    progress.done = 1
    progress.show()
    assert log.getvalue().count("\n") == 2  # a task finished
    progress.show()
    assert log.getvalue().count("\n") == 2


def test_pose_selection_means_skip_empty_columns_without_a_warning():
    """The pose-selection curves average over robots and repeats where a value exists: a K no
    selection reached is NaN, not numpy's 'Mean of empty slice' RuntimeWarning leaking to the
    user (the oracle: numpy's nanmean on the columns that have values)."""
    import warnings

    import numpy as np

    from testbed.experiments.pose_selection import nanmean_columns

    a = np.array([[1.0, np.nan, 2.0], [3.0, np.nan, np.nan]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = nanmean_columns(a)
    assert got[0] == np.nanmean(a[:, 0]) and got[2] == np.nanmean(a[:, 2])
    assert np.isnan(got[1])


def test_screenshot_files_are_named_after_their_tabs():
    """`screenshot_rrd.py --all-tabs` names each file after the tab the viewer shows, in the
    blueprint as the viewer returns it (children `/view/<uuid>`, names in ViewBlueprint), not
    by the random id (the issue's UUID file names); a container tab after its views."""
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        from screenshot_rrd import _tab_name, tab_variants
    finally:
        sys.path.pop(0)
    u1, u2, u3 = "0f1e-aa", "9c2d-bb", "77ab-cc"
    bp = {
        "/viewport": {"ViewportBlueprint": {"root_container": "root"}},
        "/container/root": {"ContainerBlueprint": {"container_kind": "Tabs",
                            "contents": [f"/view/{u1}", "/container/inner"]}},
        "/container/inner": {"ContainerBlueprint": {"container_kind": "Vertical",
                             "contents": [f"/view/{u2}", f"/view/{u3}"]}},
        f"/view/{u1}": {"ViewBlueprint": {"display_name": "summary"}},
        f"/view/{u2}": {"ViewBlueprint": {"display_name": "3D: the robot [m]"}},
        f"/view/{u3}": {"ViewBlueprint": {}},
    }  # fmt: skip
    names = [_tab_name(child, bp, {u3: "errors"}) for child, _ in tab_variants(bp)]
    assert names == ["summary", "3D_the_robot_m_+_errors"]
    assert _tab_name("/view/ffff", {}, {}) == "tab"


# ------------------------------------------------------------------ a walk by three new users
# (the FANUC tracker campaign of docs/real-data, the IRB 460 palletizer, a ROS-I URDF)


def _expander():
    import importlib.util

    spec = importlib.util.spec_from_file_location("expand_xacro", ROOT / "scripts/expand_xacro.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    "namespace",
    ["http://wiki.ros.org/xacro", "http://ros.org/wiki/xacro", "http://www.ros.org/wiki/xacro"],
)
def test_expand_xacro_reads_each_namespace_xacro_accepts(namespace):
    """ROS-I's motoman files declare xmlns:xacro="http://ros.org/wiki/xacro", the FANUC files
    "http://wiki.ros.org/xacro": the expander found no macro in the first ("expected exactly
    one, found 0"). Oracle: the XML of the expansion, read back by ElementTree; `${pi/2}`
    evaluated by hand, the material macro and the include dropped."""
    import xml.etree.ElementTree as ET

    source = f"""<?xml version="1.0"?>
<robot xmlns:xacro="{namespace}">
  <xacro:macro name="arm" params="prefix">
    <xacro:include filename="$(find x)/materials.xacro"/>
    <link name="${{prefix}}base_link"><visual><xacro:material_blue/></visual></link>
    <link name="${{prefix}}link_1"/>
    <joint name="${{prefix}}joint_1" type="revolute">
      <origin xyz="0 0 0.5" rpy="0 ${{pi/2}} 0"/>
      <parent link="${{prefix}}base_link"/><child link="${{prefix}}link_1"/>
      <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>
    </joint>
  </xacro:macro>
</robot>"""
    root = ET.fromstring(_expander().expand(source, "arm"))
    assert [el.get("name") for el in root.iter("link")] == ["base_link", "link_1"]
    (joint,) = root.iter("joint")
    assert joint.find("parent").get("link") == "base_link"
    pitch = float(joint.find("origin").get("rpy").split()[1])
    assert pitch == pytest.approx(1.5707963267948966, abs=1e-15)
    assert not [el for el in root.iter() if "xacro" in el.tag or el.tag == "visual"]


def _describe(capsys, urdf: Path, out: Path) -> dict:
    import tomllib

    rc, _, err = h4(capsys, "describe", urdf, "--tip", "tool0", "--out", out)
    assert rc == 0, err
    return tomllib.loads(out.read_text())


def test_describe_reads_a_truncated_pi_as_pi(tmp_path, capsys):
    """ROS-I's motoman URDFs turn tool0 by `rpy="3.1415926 -1.570796 0"`: read exactly, the
    description got a 33 nm link, a 9.3 deg zero offset split between the last joint and an
    extra fixed link turning about (nearly) the same axis, and `h4 identifiability` a
    condition number of 3e7 with theta_6, theta_7 std 1e4 deg. Oracle: the description of the
    same URDF written with pi to 16 digits (the shipped tests/data file)."""
    exact = (ROOT / "tests/data/fanuc_r2000ic165f.urdf").read_text()
    assert 'rpy="3.141592653589793 -1.5707963267948966 0"' in exact
    truncated = exact.replace(
        'rpy="3.141592653589793 -1.5707963267948966 0"', 'rpy="3.1415926 -1.570796 0"'
    )
    (tmp_path / "exact.urdf").write_text(exact)
    (tmp_path / "cut.urdf").write_text(truncated)
    want = _describe(capsys, tmp_path / "exact.urdf", tmp_path / "exact.toml")
    got = _describe(capsys, tmp_path / "cut.urdf", tmp_path / "cut.toml")
    assert got["robot"]["chain"] == want["robot"]["chain"] == [str(k) for k in range(1, 7)]
    for a, b in zip(got["links"], want["links"], strict=True):
        for key in ("theta_deg", "d_m", "a_m", "alpha_deg", "beta_deg"):
            assert a[key] == pytest.approx(b[key], abs=1e-9), (a["name"], key)
    rc, _, err = h4(capsys, "describe", "--check", tmp_path / "cut.toml", tmp_path / "cut.urdf",
                    "--tip", "tool0")  # fmt: skip
    assert rc == 0, err


def test_twin_of_a_description_with_a_sub_micrometre_link(tmp_path, monkeypatch):
    """A description whose link is 30 nm long (what a URDF's rounding leaves) made
    `h4 simulate` end in MuJoCo's traceback "fromto points too close in geom"; now the link is
    drawn as a point and the twin is built. A spec MuJoCo refuses is one line naming the
    description (TestbedError), not a traceback."""
    text = (ROOT / "calib/robots/abb_irb120.toml").read_text()
    wrist = "a_m = 0.0          # [PS] axes 4, 5, 6 meet at the wrist centre"
    assert wrist in text
    (tmp_path / "arm.toml").write_text(text.replace(wrist, "a_m = 3.0e-8"))
    monkeypatch.chdir(tmp_path)
    import mujoco

    from calib.robot.description import load_robot
    from testbed.model import default_tool_T, physics_for
    from testbed.model_build import build_true_robot, compile_spec
    from testbed.parameters import TestbedError

    arm = load_robot("arm.toml")
    true = build_true_robot(arm, {}, physics_for(arm), default_tool_T())  # what simulate builds
    assert true.model.njnt >= 6

    bad = mujoco.MjSpec()
    bad.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0, 0, 0],
                           size=[0.01, 0, 0])  # fmt: skip
    with pytest.raises(TestbedError, match=r"arm\.toml: MuJoCo cannot build the twin") as exc:
        compile_spec(bad, load_robot("arm.toml"))
    assert "\n" not in str(exc.value)


def test_check_counts_configurations_once():
    """On the FANUC file (36 configurations of 3 SMRs, 108 rows) `h4 check` printed
    "configurations: 36" and then "distinct configurations: 108" (rows of distinct joints
    and target). The count now shows only where rows repeat, named for what it counts."""
    from calib.fit.check import Report

    smr = Report("f.csv", {"rows": 108, "configurations": 36, "targets": {"smr1": 36},
                           "distinct_configurations": 108}).text()  # fmt: skip
    assert "configurations: 36" in smr and "108" not in smr.split("rows: 108", 1)[1]
    repeated = Report("r.csv", {"rows": 56, "configurations": 56,
                                "distinct_configurations": 7}).text()  # fmt: skip
    assert "distinct rows (joints): 7" in repeated


def test_a_level_flange_asks_for_the_probe_offset(tmp_path, monkeypatch, capsys):
    """The IRB 460's loops keep the flange level, so its probe's height merges with the base's
    and a loop model fits several times worse without --tool-mm (docs/palletizers.md): the
    user who follows the README's ten lines never learnt it. `h4 calibrate` and
    `crossvalidate` now say so before the fit (the note comes before the dataset is read), not
    with --tool-mm, nor for a robot without [[loops]]; `h4 simulate` of such a robot prints the
    probe's offset it simulated (oracle: the twin's tool frame given here)."""
    from types import SimpleNamespace

    from testbed.simulate import probe_offset_line

    monkeypatch.chdir(tmp_path)
    for command in ("calibrate", "crossvalidate"):
        rc, _, err = h4(capsys, command, "no.csv", "--robot", "abb_irb460", "--model", "2",
                        "--out", "p.json")  # fmt: skip
        assert rc == 2 and "--tool-mm X,Y,Z" in err and "docs/palletizers.md" in err, err
        rc, _, err = h4(capsys, command, "no.csv", "--robot", "abb_irb460", "--model", "2",
                        "--tool-mm", "100,0,150", "--out", "p.json")  # fmt: skip
        assert rc == 2 and "--tool-mm" not in err, err
    rc, _, err = h4(capsys, "calibrate", "no.csv", "--robot", "abb_irb120", "--model", "1",
                    "--out", "p.json")  # fmt: skip
    assert rc == 2 and "--tool-mm" not in err, err
    from calib.robot.description import load_robot

    tool = np.eye(4)
    tool[:3, 3] = [0.1, -0.0025, 0.15]
    probe = SimpleNamespace(true=SimpleNamespace(tool_T=tool), offsets=None)
    line = probe_offset_line(probe, load_robot("abb_irb460"))
    assert line is not None and "--tool-mm 100,-2.5,150" in line
    smrs = SimpleNamespace(true=SimpleNamespace(tool_T=tool), offsets=np.array([[0.0, 0.01, 0]]))
    line = probe_offset_line(smrs, load_robot("abb_irb460"))
    assert line is not None and "first SMR" in line and "--tool-mm 100,7.5,150" in line
    assert probe_offset_line(probe, load_robot("abb_irb120")) is None


def test_select_says_what_its_number_is(tmp_path, capsys):
    """`h4 select` printed "validation = 0.0404798" (an RMS error in mm) and "D = 3.05" with
    nothing saying what either is or which way is better."""
    from calib.cli.select import CRITERION_MEANS
    from calib.design.criteria import CRITERIA
    from calib.robot.description import load_robot
    from calib.robot.sampling import random_configurations

    assert set(CRITERION_MEANS) == set(CRITERIA)
    robot = load_robot("abb_irb120")
    q = np.degrees(random_configurations(robot, 60, np.random.default_rng(0)))
    path = tmp_path / "candidates.csv"
    rows = [",".join(f"{v:.6f}" for v in row) for row in q]
    path.write_text("\n".join([",".join(robot.joint_columns), *rows]) + "\n")
    argv = ["--robot", "abb_irb120", "--model", "serial", "--k", "12", "--criterion", "validation"]
    rc, out, err = h4(capsys, "select", path, *argv, "--out", tmp_path / "c.csv")
    assert rc == 0, err
    assert re.search(r"validation = [0-9.e-]+ mm \(expected RMS position error", out), out


def test_init_names_the_robot_it_wrote(tmp_path, monkeypatch, capsys):
    """`h4 init --robot abb_irb460 --model parallelogram` said "model parallelogram
    (abb_irb460)", the robot's name in brackets after the model; now the robot's title follows
    the robot."""
    monkeypatch.chdir(tmp_path)
    rc, out, err = h4(capsys, "init", "--robot", "abb_irb460", "--model", "parallelogram")
    assert rc == 0, err
    assert "robot abb_irb460 (ABB IRB 460-110/2.4), model parallelogram;" in out, out


@pytest.mark.slow
def test_simulate_says_whose_split_it_wrote(tmp_path, monkeypatch, capsys):
    """`h4 select` keeps the candidates' columns, `split` among them, and `h4 simulate --joints`
    wrote that column over its own split while printing its own counts ("30 configurations"
    with --validation-fraction 0, "22 for calibration, 8 for validation" by default) and
    keeping its own in DATA.truth.json: `h4 calibrate` then fitted 24 of the 30 chosen
    configurations. The printed counts and the truth now are the file's, and it says whose."""
    monkeypatch.chdir(tmp_path)
    joints = tmp_path / "chosen.csv"
    joints.write_text(
        "split,q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n"
        "calibration,0,10,10,0,30,0\nvalidation,20,0,20,10,40,0\n"
        "calibration,-20,-10,0,-10,50,10\ncalibration,40,5,-5,20,-40,0\n"
    )
    argv = ("simulate", "--robot", "abb_irb120", "--joints", joints, "--out", "d.csv")
    rc, out, err = h4(capsys, *argv, "--validation-fraction", "0")
    assert rc == 0, err
    assert "3 for calibration, 1 for validation; the split column of" in out, out
    rows = list(csv.DictReader((tmp_path / "d.csv").open()))
    assert [r["split"] for r in rows] == ["calibration", "validation", "calibration", "calibration"]
    truth = json.loads((tmp_path / "d.truth.json").read_text())
    assert truth["split"] == [r["split"] for r in rows]


@pytest.mark.slow
def test_controller_table_gives_gains_in_degrees(plain_arm_calibration, capsys):
    """The controller table's list of what is not a link value was "SI (rad, rad/m)" beside a
    table in degrees, and did not say that a deflected joint's zero offset is the table's plus
    its deviation. Oracle: PARAMS.json's parameters [rad], converted here."""
    d = plain_arm_calibration
    rc, _, err = h4(capsys, "export", d / "p.json", "--format", "table", "--out", d / "gains")
    assert rc == 0, err
    text = (d / "gains.md").read_text()
    assert "SI (rad" not in text and "plus its deviation here" in text
    listed = dict(re.findall(r"^- `(\w+)` = (\S+) deg$", text, flags=re.M))
    params = json.loads((d / "p.json").read_text())["parameters"]
    assert {"G1", "G2", "G3"} <= set(listed), text
    for name, value in listed.items():
        assert float(value) == pytest.approx(np.degrees(params[name]), rel=1e-5), name


def test_a_branching_urdf_names_the_links_to_give_as_tip(tmp_path, capsys):
    """ROS-I URDFs branch at base_link; the refusal said "give --tip LINK" without naming one.
    Oracle: the file's links that are no joint's parent, read here with ElementTree."""
    import xml.etree.ElementTree as ET

    urdf = ROOT / "tests/data/fanuc_r2000ic165f.urdf"
    root = ET.parse(urdf).getroot()
    parents = {j.find("parent").get("link") for j in root.iter("joint")}
    leaves = {lk.get("name") for lk in root.iter("link")} - parents
    assert "tool0" in leaves and len(leaves) > 1
    rc, _, err = h4(capsys, "describe", urdf, "--out", tmp_path / "x.toml")
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    named = set(re.search(r"end a branch: ([^;]+);", err).group(1).split(", "))
    assert named == leaves, err
    assert not (tmp_path / "x.toml").exists()


def test_a_misspelt_column_is_named_beside_the_missing_one(tmp_path, capsys):
    """A header with `q3deg` for `q3_deg` was refused as "missing column q3_deg" alone, and
    the list of required columns named the quaternion, which reflector files leave out."""
    row = "0,10,20,0,30,0,500,0,600"
    bad = tmp_path / "bad.csv"
    bad.write_text(f"q1_deg,q2_deg,q3deg,q4_deg,q5_deg,q6_deg,x_mm,y_mm,z_mm\n{row}\n")
    rc, out, _ = h4(capsys, "check", bad, "--robot", "abb_irb120")
    assert rc == 2 and "missing column (the file has 'q3deg': misspelt?)" in out, out
    rc, _, err = h4(capsys, "calibrate", bad, "--robot", "abb_irb120", "--model", "1",
                    "--out", tmp_path / "p.json")  # fmt: skip
    assert rc == 2 and "missing column q3_deg, the file has 'q3deg': misspelt?" in err, err
    assert "x_mm,y_mm,z_mm; with orientation qw,qx,qy,qz" in err, err
    far = tmp_path / "far.csv"
    far.write_text(f"q1_deg,q2_deg,elbow,q4_deg,q5_deg,q6_deg,x_mm,y_mm,z_mm\n{row}\n")
    rc, _, err = h4(capsys, "calibrate", far, "--robot", "abb_irb120", "--model", "1",
                    "--out", tmp_path / "p.json")  # fmt: skip
    assert rc == 2 and "missing column q3_deg" in err and "misspelt?" not in err, err


def test_a_row_of_decimal_commas_says_so(tmp_path, capsys):
    """A spreadsheet's decimal commas (`555,658`) split each number into two cells: the refusal
    said "20 cells, the header has 11" alone. A trailing comma is told apart, and a row with
    a genuinely extra cell gets no hint."""
    head = "q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg,x_mm,y_mm,z_mm\n"
    cases = {
        "0,10,20,0,30,0,555,658,-2741,572,613,197": "decimal commas?",
        "0,10,20,0,30,0,555.6,-2741.5,613.1,": "a trailing comma?",
        "0,10,20,0,30,0,555.6,-2741.5,613.1,extra": None,
    }
    for k, (row, hint) in enumerate(cases.items()):
        path = tmp_path / f"r{k}.csv"
        path.write_text(head + row + "\n")
        rc, _, err = h4(capsys, "calibrate", path, "--robot", "abb_irb120", "--model", "1",
                        "--out", tmp_path / "p.json")  # fmt: skip
        assert rc == 2 and "row 2:" in err and "the header has 9" in err, err
        assert (hint in err) if hint else ("?" not in err.split("the header has 9")[1]), err
        rc, out, _ = h4(capsys, "check", path, "--robot", "abb_irb120")
        assert rc == 2 and ((hint in out) if hint else "comma?" not in out), out
