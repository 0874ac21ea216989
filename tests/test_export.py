"""h4 export: the MJCF twin, the URDF and the controller table against oracles of their own.

The MJCF twin is checked by MuJoCo's kinematics (the loop solved here by a Newton on the
twin's own closure sites), the URDF by a 4x4 product written here from the parsed XML, the
table by the description's own link values read back from the CSV.
"""

from __future__ import annotations

import csv
import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest

from calib.fit.calibration import Calibration, load_calibration
from calib.fit.models import make_model
from calib.robot.description import load_robot
from calib.robot.sampling import random_configurations
from testbed.cli import main
from tests.conftest import probe_frame, tracker_frame

RIGID = [("abb_irb120", "serial"), ("smart_h4", "parallelogram"), ("abb_irb4400l", "parallelogram")]


def _params(
    tmp_path: Path, robot_name: str, model_name: str, seed: int = 0, tool_T=None, **kw
) -> Path:
    """PARAMS.json of a known calibration: every parameter of the model off nominal by up to
    1 mm / 1 mrad, a tracker frame metres away and a probe on a bracket (or `tool_T`)."""
    robot = load_robot(robot_name)
    model = make_model(model_name, robot, **kw)
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1e-3, 1e-3, len(model.parameters))
    cov = np.diag(rng.uniform(1e-10, 1e-8, len(x)))
    tool = probe_frame(rng) if tool_T is None else tool_T
    cal = Calibration(model, x, cov, tracker_frame(rng), tool, 3, True, (), 5e-5, 1.7e-4, 1.0, 50)
    path = tmp_path / f"{robot_name}.json"
    path.write_text(cal.to_json())
    return path


def _hinges(robot, q: np.ndarray) -> np.ndarray:
    """MuJoCo hinge values of the actuated joints: the joint map, from the description."""
    C = np.array([robot.drive(v)[0] for v in robot.joints])
    o = np.array([robot.drive(v)[1] for v in robot.joints])
    return q @ C.T + o


def _site(d: mujoco.MjData, name: str) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = d.site(name).xmat.reshape(3, 3)
    T[:3, 3] = d.site(name).xpos
    return T


def _twin_poses(xml: Path, robot, q: np.ndarray) -> np.ndarray:
    """Probe in tracker of the twin at controller joints q: actuated hinges set; the loop's
    free joints (all joints not actuated) solved by Newton on the distance of the builder's
    closure sites, continued from the twin's closed `home` keyframe in 8 steps (so it stays
    on the assembly branch of the real robot)."""
    m = mujoco.MjModel.from_xml_path(str(xml))
    d = mujoco.MjData(m)
    by_var = {lk.variable: lk.name for lk in robot.links if lk.variable is not None}
    act = [m.jnt_qposadr[m.joint(f"joint_{by_var[v]}").id] for v in robot.joints]
    free = [j for j in range(m.njnt) if m.jnt_qposadr[j] not in act]
    dofs = [m.jnt_dofadr[j] for j in free]
    adr = [m.jnt_qposadr[j] for j in free]
    home = m.key("home").qpos.copy()
    out = np.empty((len(q), 4, 4))
    for i, qi in enumerate(_hinges(robot, q)):
        d.qpos[:] = home
        for t in np.linspace(0.0, 1.0, 9)[1:] if free else [1.0]:
            d.qpos[act] = (1 - t) * home[act] + t * qi
            for _ in range(30 if free else 0):
                mujoco.mj_kinematics(m, d)
                mujoco.mj_comPos(m, d)
                r = d.site("pin_site").xpos - d.site("frame_4p_site").xpos
                if np.abs(r).max() < 1e-15:
                    break
                ja, jb = np.zeros((3, m.nv)), np.zeros((3, m.nv))
                mujoco.mj_jacSite(m, d, ja, None, m.site("pin_site").id)
                mujoco.mj_jacSite(m, d, jb, None, m.site("frame_4p_site").id)
                d.qpos[adr] -= np.linalg.solve((ja - jb)[:, dofs], r)
        mujoco.mj_kinematics(m, d)
        out[i] = np.linalg.inv(_site(d, "tracker")) @ _site(d, "probe")
    return out


@pytest.mark.slow
@pytest.mark.parametrize(("robot_name", "model_name"), RIGID)
def test_mjcf_twin_kinematics_equals_the_calibration(tmp_path, robot_name, model_name):
    """MuJoCo's kinematics of the exported twin (loop solved) equals load_calibration(PARAMS)
    .predict to 1e-9 m and 1e-9 rad at 200 configurations, and scene.xml loads beside it.
    Catches deviations not folded into the twin, a tracker site at base_T instead of its
    inverse, a probe site not at tool_T, a joint map not applied, the planar closure's
    difference (the loop models use the spatial closure the builder has)."""
    kw = {"closure": "spatial"} if model_name == "parallelogram" else {}
    params = _params(tmp_path, robot_name, model_name, **kw)
    out = tmp_path / "twin" / "calibrated.xml"
    out.parent.mkdir()
    assert main(["export", str(params), "--format", "mjcf", "--out", str(out)]) == 0
    mujoco.MjModel.from_xml_path(str(out.with_name("scene.xml")))
    cal = load_calibration(str(params))
    robot = cal.model.robot
    q = random_configurations(robot, 200, np.random.default_rng(7))
    twin = _twin_poses(out, robot, q)
    want = cal.predict(q)
    assert np.abs(twin[:, :3, 3] - want[:, :3, 3]).max() < 1e-9
    assert np.abs(twin[:, :3, :3] - want[:, :3, :3]).max() < 1e-9


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        (math.sin(y)),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _urdf_fk(path: Path, values: dict[str, float], link: str) -> np.ndarray:
    """Pose of `link` in the root link: the URDF's joints as a 4x4 product, from the XML."""
    root = ET.parse(path).getroot()
    joints = {j.find("child").get("link"): j for j in root.findall("joint")}
    T = np.eye(4)
    while link in joints:
        j = joints[link]
        o = j.find("origin")
        A = np.eye(4)
        A[:3, :3] = _rpy(*map(float, o.get("rpy").split()))
        A[:3, 3] = list(map(float, o.get("xyz").split()))
        if j.get("type") == "revolute":
            mimic = j.find("mimic")
            if mimic is None:
                v = values[j.get("name")]
            else:
                v = values[mimic.get("joint")] * float(mimic.get("multiplier")) + float(
                    mimic.get("offset")
                )
            R = np.eye(4)
            axis = np.array(list(map(float, j.find("axis").get("xyz").split())))
            R[:3, :3] = _axis_angle(axis, v)
            A = A @ R
        T = A @ T
        link = j.find("parent").get("link")
    return T


def test_urdf_of_the_irb120_equals_the_calibration(tmp_path):
    """The IRB 120's URDF, parsed here and chained as 4x4 products, puts `probe` in `tracker`
    where the calibration predicts it, to 1e-9 m and 1e-9 rad at 200 configurations; it also
    loads in yourdfpy where installed. Catches an rpy convention other than URDF's fixed
    axes, an origin rounded or wrong at 90 deg pitch (the probe's bracket), a joint offset
    not folded in,
    a tracker frame placed the wrong way round."""
    from calib.robot.transforms import rot_y, rot_z

    tool = np.eye(4)  # a bracket turning the probe 90 deg about the flange's y axis: an origin
    tool[:3, :3] = rot_y(math.pi / 2 - 1e-7) @ rot_z(
        0.3
    )  # at pitch 90 deg, where arcsin loses digits
    tool[:3, 3] = [0.1, 0.0, 0.15]
    params = _params(tmp_path, "abb_irb120", "serial", seed=2, tool_T=tool)
    out = tmp_path / "irb120.urdf"
    assert main(["export", str(params), "--format", "urdf", "--out", str(out)]) == 0
    cal = load_calibration(str(params))
    robot = cal.model.robot
    q = random_configurations(robot, 200, np.random.default_rng(3))
    by_var = {lk.variable: lk.name for lk in robot.links if lk.variable is not None}
    for qi, want in zip(q, cal.predict(q), strict=True):
        values = {f"joint_{by_var[v]}": float(x) for v, x in zip(robot.joints, qi, strict=True)}
        got = np.linalg.inv(_urdf_fk(out, values, "tracker")) @ _urdf_fk(out, values, "probe")
        assert np.abs(got[:3, 3] - want[:3, 3]).max() < 1e-9
        assert np.abs(got[:3, :3] - want[:3, :3]).max() < 1e-9
    yourdfpy = pytest.importorskip("yourdfpy")
    u = yourdfpy.URDF.load(str(out), load_meshes=False, build_scene_graph=True)
    assert len(u.actuated_joint_names) == len(robot.joints)


@pytest.mark.slow
def test_urdf_of_the_h4_states_its_approximation_error(tmp_path):
    """The Smart H4's URDF (ideal parallelogram, mimic joints) states in its header the
    largest error of that approximation over the sampled workspace, and that equals the error
    measured here with a 4x4 chain of the parsed file (values: the loop joint = crank's minus
    upper arm's chain angle, from the description's joint map), at the same configurations.
    At home, where the origins were taken, the URDF is exact. Catches an error assumed instead
    of computed, one computed on other configurations, a loop joint value of the wrong sign."""
    params = _params(tmp_path, "smart_h4", "parallelogram", seed=4)
    out = tmp_path / "h4.urdf"
    assert main(["export", str(params), "--format", "urdf", "--out", str(out)]) == 0
    text = out.read_text()
    stated = float(text.split("approximation_error_mm = ")[1].split()[0])
    n = int(text.split("largest over ")[1].split()[0])
    seed = int(text.split("seed ")[1].split(",")[0])
    cal = load_calibration(str(params))
    robot = cal.model.robot
    p = robot.parallelogram
    q = random_configurations(robot, n, np.random.default_rng(seed))
    by_var = {lk.variable: lk.name for lk in robot.links if lk.variable is not None}
    cu, ou = robot.drive(robot.link(p.upper_arm).variable)
    cc, oc = robot.drive(robot.link(p.crank).variable)
    want = cal.predict(q)
    worst = 0.0
    for qi, wi in zip(q, want, strict=True):
        values = {f"joint_{by_var[v]}": float(x) for v, x in zip(robot.joints, qi, strict=True)}
        values[f"joint_{p.lever}"] = float(np.dot(cc, qi) + oc - np.dot(cu, qi) - ou)
        got = np.linalg.inv(_urdf_fk(out, values, "tracker")) @ _urdf_fk(out, values, "probe")
        worst = max(worst, float(np.linalg.norm(got[:3, 3] - wi[:3, 3])))
    assert stated == pytest.approx(worst * 1e3, rel=1e-6)
    assert stated > 1e-3  # 1 mm deviations on the loop's links: not an exact parallelogram
    home = np.array([robot.home])
    values = {f"joint_{by_var[v]}": float(x) for v, x in zip(robot.joints, home[0], strict=True)}
    values[f"joint_{p.lever}"] = float(np.dot(cc, home[0]) + oc - np.dot(cu, home[0]) - ou)
    got = np.linalg.inv(_urdf_fk(out, values, "tracker")) @ _urdf_fk(out, values, "probe")
    assert np.abs(got - cal.predict(home)[0]).max() < 1e-9
    pytest.importorskip("yourdfpy").URDF.load(str(out), load_meshes=False)


def test_table_holds_the_calibrated_link_values(tmp_path):
    """The CSV's values are the nominal description plus the identified deviation in mm and
    deg, with the deviation's std. Catches a deviation not added, a unit slip (m or rad in a
    mm or deg column), a std from another parameter."""
    params = _params(tmp_path, "abb_irb120", "serial", seed=5)
    out = tmp_path / "table"
    assert main(["export", str(params), "--format", "table", "--out", str(out)]) == 0
    data = json.loads(params.read_text())
    rows = {r["link"]: r for r in csv.DictReader(out.with_suffix(".csv").open())}
    robot = load_robot("abb_irb120")
    for name, kind, col, k in (("2", "a", "a_mm", 1e3), ("3", "d", "d_mm", 1e3),
                               ("4", "alpha", "alpha_deg", 180 / math.pi)):  # fmt: skip
        nominal = getattr(robot.link(name), kind)
        dev = data["parameters"][f"{kind}_{name}"]
        assert float(rows[name][col]) == pytest.approx((nominal + dev) * k, abs=1e-6)
        std = data["std"][f"{kind}_{name}"]
        assert float(rows[name][col.replace("_mm", "_std_mm").replace("_deg", "_std_deg")]) == (
            pytest.approx(std * k, abs=1e-6)
        )
    assert "| link |" in out.with_suffix(".md").read_text()


def test_bad_exports_say_one_line_and_write_nothing(tmp_path, capsys):
    """A compliance model to URDF names what it would leave out; a PARAMS.json of another
    robot (--robot) or a truncated one: one line, exit 2, no file. Catches a URDF silently
    dropping the compliance gains, a traceback, a half-written output."""
    comp = _params(tmp_path, "abb_irb120", "serial+compliance")
    out = tmp_path / "x.urdf"
    assert main(["export", str(comp), "--format", "urdf", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "leave out" in err and "G1" in err
    assert main(["export", str(comp), "--format", "urdf", "--out", str(out),
                 "--robot", "smart_h4"]) == 2  # fmt: skip
    assert "not 'comau_smart_h4'" in capsys.readouterr().err
    cut = tmp_path / "cut.json"
    cut.write_text(comp.read_text()[:200])
    for fmt in ("urdf", "mjcf", "table"):
        assert main(["export", str(cut), "--format", fmt, "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and "cut.json" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["abb_irb120.json", "cut.json"]


@pytest.mark.slow
@pytest.mark.parametrize("robot_name", ["smart_h4", "abb_irb4400l"])
def test_mjcf_compliance_twin_statics_reproduce_the_deflections(tmp_path, robot_name):
    """A parallelogram+compliance calibration of testbed data, exported: the file's static
    equilibrium with gravity (MuJoCo's forces, the testbed's Newton, springs about the
    commanded angles) reproduces the calibration's prediction to 1 % of the deflection's size
    (prediction with the compliance gains minus without) at 100 configurations. Catches a
    stiffness of A / G taken the wrong way up, the balance mass on the crank left out (the
    IRB 4400L's identified (G2, G3) has a phase no default mass gives), the wrist's weight
    left in (the model's form cannot follow it; caught on the IRB 4400L), the deflected
    joints' offset deviations dropped."""
    from calib.use.export import calibrated_robot
    from testbed.equilibrium import EquilibriumSolver
    from testbed.model import Physics, TrueRobot, layout

    data, params = tmp_path / "data.csv", tmp_path / "params.json"
    assert main(["simulate", "--robot", robot_name, "--out", str(data), "--poses", "120",
                 "--seed", "0"]) == 0  # fmt: skip
    assert main(["calibrate", str(data), "--robot", robot_name, "--out", str(params),
                 "--model", "parallelogram+compliance", "--closure", "spatial"]) == 0  # fmt: skip
    out = tmp_path / "twin.xml"
    assert main(["export", str(params), "--format", "mjcf", "--out", str(out)]) == 0
    cal = load_calibration(str(params))
    robot, _, gains = calibrated_robot(cal)
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.opt.gravity[2] < 0
    errors = {k: v for k, v in gains.items() if k.startswith("theta_")}
    sites = ("pin_site", "frame_4p_site", "probe_site", "flange_site")
    # the solver reads only the effects from the physics (none in a twin): the twin's
    # springs and masses are in its own MjModel
    true = TrueRobot(robot, errors, Physics(), None, m, cal.tool_T,  # type: ignore[arg-type]
                     {s: m.site(s).id for s in sites})  # fmt: skip
    q = random_configurations(robot, 100, np.random.default_rng(11))
    eq = EquilibriumSolver(true).solve(q)
    twin = np.linalg.inv(_site_T(m, "tracker")) @ eq.probe_T
    want = cal.predict(q)
    x0 = cal.x.copy()
    for k, name in enumerate(cal.model.parameters):
        if name in ("G1", "G2", "G3"):
            x0[k] = 0.0
    rigid = cal.model.evaluate(q, x0, base_T=cal.base_T, tool_T=cal.tool_T).poses
    deflection = np.linalg.norm(want[:, :3, 3] - rigid[:, :3, 3], axis=1).max()
    assert deflection > 1e-4  # the compliance moves the probe by a tenth of a millimetre or more
    assert np.linalg.norm(twin[:, :3, 3] - want[:, :3, 3], axis=1).max() < 0.01 * deflection
    assert len(layout(robot).springs) == 2


def _site_T(m: mujoco.MjModel, name: str) -> np.ndarray:
    """A worldbody site's pose from the model's fields."""
    T = np.eye(4)
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, m.site(name).quat)
    T[:3, :3] = mat.reshape(3, 3)
    T[:3, 3] = m.site(name).pos
    return T


def test_mjcf_export_writes_twin_and_scene_all_or_none(tmp_path, monkeypatch, capsys):
    """The twin and its scene.xml are one group: when the scene cannot be put in place, an
    existing twin file keeps its old bytes and no new file is left behind. Catches the twin
    written on its own before the scene (a twin without its scene, or an old one replaced by
    half of a new export)."""
    import os

    import calib.data.outputs

    params = _params(tmp_path, "abb_irb120", "serial")
    out = tmp_path / "twin" / "irb120.xml"
    out.parent.mkdir()
    out.write_text("old twin")
    real_replace = os.replace

    def failing_replace(src, dst):
        if Path(dst).name == "scene.xml":
            raise OSError("disk full")
        return real_replace(src, dst)

    monkeypatch.setattr(calib.data.outputs.os, "replace", failing_replace)
    assert main(["export", str(params), "--format", "mjcf", "--out", str(out)]) != 0
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "disk full" in err
    assert out.read_text() == "old twin"
    assert sorted(p.name for p in out.parent.iterdir()) == ["irb120.xml"]
    monkeypatch.setattr(calib.data.outputs.os, "replace", real_replace)
    assert main(["export", str(params), "--format", "mjcf", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.parent.iterdir()) == ["irb120.xml", "scene.xml"]
    assert "irb120.xml" in (out.parent / "scene.xml").read_text()
