"""Data in and out for a robot with `[[loops]]` (the IRB 460, issue 28): `h4 simulate` through
the generic path, `h4 calibrate`/`evaluate`/`crossvalidate` with several targets and 6-DoF
rows, the probe's offset from the flange (`--tool-mm`, `--tool-quat`), and the exports.

Oracles: calib's double-loop kinematics for the simulated rows (its agreement with the twin is
tests/test_palletizer.py's, 1e-9 m), the true error set for the fit, MuJoCo's own model fields
(its equality constraints, joints and sites, read from the exported XML) for the MJCF twin, a
4x4 product of the parsed URDF for the serial model's chain (tests/test_export.py's).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from calib.fit.calibration import Calibration, load_calibration
from calib.fit.models import make_model
from calib.robot.description import load_robot
from calib.robot.double_loop import double_loop_structure, evaluate_double_loop
from calib.robot.sampling import random_configurations
from calib.robot.transforms import quat_from_matrix
from testbed.cli import main
from testbed.double_loop_model import build_double_loop_twin, static_poses
from testbed.model import default_tool_T

NAME = "abb_irb460"
# in-plane errors on the loops (what the twin's hinges carry) and tilts off them
ERRORS = {
    "a_2": 1.5e-3, "a_3p": -1.0e-3, "theta_2p": 2e-4, "a_2p": 8e-4, "a_3": -1.2e-3,
    "a_r1": 1.1e-3, "a_g": -0.9e-3, "a_r2": 1.3e-3, "a_w": 7e-4, "d_h": 1e-3, "a_4": -6e-4,
    "alpha_4": 2e-4, "theta_h": 2.5e-4, "a_1": 9e-4, "alpha_1": 2e-4, "theta_2": -3e-4,
    "theta_5": 3e-4, "d_5": 4e-4,
}  # fmt: skip
TOOL_MM = "100,0,150"  # default_tool_T's translation: the adapter's drawing
TOOL_QUAT = ",".join(repr(float(v)) for v in quat_from_matrix(default_tool_T()[:3, :3]))
EXACT = ["--prior", "none", "--no-robust"]
TILT_ORDER_2 = 1e-5  # [m]: the spatial twin against the planar model, second order in the tilts


@pytest.fixture(scope="module")
def robot():
    return load_robot(NAME)


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """A noise-free campaign of the twin without gravity: 24 configurations, a 6-DoF probe and
    two SMRs in each (h4 simulate in-process)."""
    d = tmp_path_factory.mktemp("pallet")
    errors = d / "errors.json"
    errors.write_text(json.dumps(ERRORS))
    data = d / "data.csv"
    argv = ["simulate", "--robot", NAME, "--out", str(data), "--poses", "24", "--no-gravity",
            "--noise-mm", "0", "--noise-deg", "0", "--noise-ppm", "0", "--errors", str(errors),
            "--targets", "2", "--probes", "1", "--missing", "0"]  # fmt: skip
    assert main(argv) == 0
    return d, data, json.loads(data.with_name("data.truth.json").read_text())


@pytest.fixture(scope="module")
def fitted(campaign):
    """h4 calibrate of the campaign with the probe frame from the drawing."""
    d, data, _ = campaign
    out = d / "params.json"
    argv = ["calibrate", str(data), "--robot", NAME, "--model", "parallelogram", "--out",
            str(out), "--tool-mm", TOOL_MM, "--tool-quat", TOOL_QUAT, *EXACT]  # fmt: skip
    assert main(argv) == 0
    return out


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


def _misfit(params: Path, data: Path, robot) -> float:
    """Largest distance [m] of a row's measured point from the calibration's prediction."""
    rows = _rows(data)
    q = np.radians([[float(r[c]) for c in robot.joint_columns] for r in rows])
    pred = load_calibration(str(params)).predict_targets(q, [r["target"] for r in rows])
    got = 1e-3 * np.array([[float(r[c]) for c in ("x_mm", "y_mm", "z_mm")] for r in rows])
    return float(np.linalg.norm(pred[:, :3, 3] - got, axis=1).max())


def test_simulate_writes_the_twin_through_the_generic_path(robot, campaign):
    """Every row (probe1 with its orientation, smr1, smr2) is where calib's double loop puts
    that target at the true errors, in the tracker frame of the truth, to 1e-9 m; the
    probe's rows carry a quaternion, the reflectors' none."""
    _, data, truth = campaign
    rows = _rows(data)
    assert {r["target"] for r in rows} == {"probe1", "smr1", "smr2"}
    assert len(rows) == 3 * 24
    q = np.radians([[float(r[c]) for c in robot.joint_columns] for r in rows])
    s = double_loop_structure(robot)
    flange = evaluate_double_loop(s, q, truth["errors"]).poses
    P = np.array(truth["base_T"]) @ flange @ np.array(truth["tool_T"])
    offsets = {k: np.array([*v, 1.0]) for k, v in truth["targets"].items()}
    want = np.array([P[i] @ offsets[r["target"]] for i, r in enumerate(rows)])[:, :3]
    got = 1e-3 * np.array([[float(r[c]) for c in ("x_mm", "y_mm", "z_mm")] for r in rows])
    assert np.abs(got - want).max() < 1e-9
    probe = [i for i, r in enumerate(rows) if r["target"] == "probe1"]
    quat = np.array([[float(rows[i][c]) for c in ("qw", "qx", "qy", "qz")] for i in probe])
    ref = np.array([quat_from_matrix(P[i][:3, :3]) for i in probe])
    assert np.abs(np.abs(np.einsum("ij,ij->i", quat, ref)) - 1.0).max() < 1e-12
    assert all(rows[i]["qw"] == "" for i in range(len(rows)) if i not in probe)


def test_simulate_with_gravity_deflects_and_refuses_what_the_twin_cannot_carry(
    robot, tmp_path, capsys
):
    """Gravity on: the springs deflect and the loops stay closed. A loop link's tilt and a
    preset other than realistic (the field preset's unmodelled effects) are one-line refusals
    that write nothing."""
    out = tmp_path / "g.csv"
    assert main(["simulate", "--robot", NAME, "--out", str(out), "--poses", "4"]) == 0
    truth = json.loads(out.with_name("g.truth.json").read_text())
    assert np.abs(truth["equilibrium"]["deflection_rad"]).max() > 1e-5
    assert truth["equilibrium"]["closure_violation_max_m"] < 1e-12
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"alpha_3p": 1e-3}))
    for extra, match in ((["--errors", str(bad)], "alpha_3p: the abb_irb460 twin's loops are"),
                         (["--preset", "field"], "the error preset realistic only")):  # fmt: skip
        capsys.readouterr()
        assert main(["simulate", "--robot", NAME, "--out", str(tmp_path / "x.csv"), *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert match in err and "\n" not in err
        assert not (tmp_path / "x.csv").exists()


def test_calibrate_recovers_every_error_from_several_targets(robot, campaign, fitted):
    """h4 calibrate on 6-DoF and SMR rows, the probe frame given: each true error back to
    1e-6 of its size, every other link parameter at 0 to 1e-9 (but theta_1 and d_1, which
    carry the base's turn about and shift along the vertical, Eq. 21, from the tracker's
    registration), and every row's prediction exact."""
    _, data, truth = campaign
    cal = load_calibration(str(fitted))
    got = cal.parameters
    for name, value in ERRORS.items():
        assert abs(got[name] - value) < 1e-6 * abs(value), name
    base = ("theta_1", "d_1")
    link = [n for n in got if n not in ERRORS and not n.endswith("_0") and n not in base]
    assert link and max(abs(got[n]) for n in link) < 1e-9
    rows = _rows(data)
    q = np.radians([[float(r[c]) for c in robot.joint_columns] for r in rows])
    P = np.array(truth["true_poses"])
    pred = cal.predict_targets(q, [r["target"] for r in rows])
    assert np.abs(pred[:, :3, 3] - P[:, :3, 3]).max() < 1e-9


def test_a_level_flange_needs_the_probe_height(robot, campaign, tmp_path):
    """Without the probe's offset the registration puts the probe at the flange's height and
    the fit cannot undo the split (tens of um left on noise-free data); --tool-mm alone
    (the rotation registered) takes it from the drawing: well under 1 um."""
    _, data, _ = campaign

    def fit(*extra: str) -> float:
        out = tmp_path / f"p{len(extra)}.json"
        argv = ["calibrate", str(data), "--robot", NAME, "--model", "parallelogram",
                "--out", str(out), *EXACT, *extra]  # fmt: skip
        assert main(argv) in (0, 3)  # 3: doubtful (the first: its misfit)
        return _misfit(out, data, robot)

    assert fit() > 2e-5
    assert fit("--tool-mm", TOOL_MM) < 1e-6


def test_crossvalidate_on_the_palletizer(campaign, capsys):
    """h4 crossvalidate on 2 folds of the campaign (every row): each fold's fit predicts the
    held-out rows exactly (noise-free), the nominal robot does not."""
    _, data, _ = campaign
    argv = ["crossvalidate", str(data), "--robot", NAME, "--model", "parallelogram", "--folds",
            "2", "--tool-mm", TOOL_MM, "--tool-quat", TOOL_QUAT, "--json", *EXACT]  # fmt: skip
    capsys.readouterr()
    assert main(argv) == 0
    pooled = json.loads(capsys.readouterr().out)["pooled"]
    assert pooled["rows"] == 3 * 24
    assert pooled["held_out"]["position_mm"]["mean"] < 1e-6
    assert pooled["baseline"]["position_mm"]["mean"] > 1.0  # the nominal robot: mm off


def test_tool_flags_refuse_what_they_cannot_mean(tmp_path, campaign, capsys):
    _, data, _ = campaign
    smr = tmp_path / "smr.csv"
    rows = [r for r in _rows(data) if r["target"] != "probe1"]
    with smr.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[k for k in rows[0] if not k.startswith("q")])
        w.writeheader()
        w.writerows({k: v for k, v in r.items() if not k.startswith("q")} for r in rows)
    base = ["calibrate", "--robot", NAME, "--model", "parallelogram", "--out",
            str(tmp_path / "p.json")]  # fmt: skip
    for extra, match in (
        ([str(data), "--tool-quat", TOOL_QUAT], "--tool-quat needs --tool-mm"),
        ([str(data), "--tool-mm", "1,2"], "--tool-mm: expected three numbers"),
        ([str(smr), "--tool-mm", TOOL_MM, "--tool-quat", TOOL_QUAT], "reflectors alone"),
    ):
        capsys.readouterr()
        assert main([*base[:1], *extra[:1], *base[1:], *extra[1:]]) == 2
        assert match in capsys.readouterr().err
    assert not (tmp_path / "p.json").exists()


# --- exports -------------------------------------------------------------------------------


def _calibration(robot, tmp_path: Path, model: str, tilts: bool) -> Path:
    """PARAMS.json of a known calibration: every parameter off by up to 1 mm / 1 mrad, the
    loops' out-of-plane ones only if `tilts`, a tracker frame metres away."""
    from tests.conftest import tracker_frame

    m = make_model(model, robot)
    rng = np.random.default_rng(5)
    x = rng.uniform(-1e-3, 1e-3, len(m.parameters))
    if not tilts:
        loops = {n for lp in (robot.loop, *robot.extra_loops)
                 for n in (lp.upper_arm, lp.crank, lp.coupler, lp.lever)}  # fmt: skip
        for i, name in enumerate(m.parameters):
            kind, _, link = name.rpartition("_")
            if link in loops and kind in ("d", "alpha", "beta"):
                x[i] = 0.0
    cov = np.diag(rng.uniform(1e-10, 1e-8, len(x)))
    cal = Calibration(m, x, cov, tracker_frame(rng), default_tool_T(), 3, True, (), 5e-5, 1e-4,
                      1.0, 50)  # fmt: skip
    path = tmp_path / f"{model}{'_tilted' if tilts else ''}.json"
    path.write_text(cal.to_json())
    return path


def _closed_probe(m: mujoco.MjModel, robot, q: np.ndarray, start: dict[str, np.ndarray]):
    """Probe in tracker at controller joints q, from MuJoCo's own fields: the actuated hinges
    by the description's joint map, every other hinge solved (Newton, least squares) until
    each connect equality's two sites meet, from `start` (passive angles by link)."""
    by_var = {lk.variable: lk.name for lk in robot.links if lk.variable is not None}
    C = np.array([robot.drive(v)[0] for v in robot.joints])
    o = np.array([robot.drive(v)[1] for v in robot.joints])
    act = [int(m.jnt_qposadr[m.joint(f"joint_{by_var[v]}").id]) for v in robot.joints]
    free = [j for j in range(m.njnt) if int(m.jnt_qposadr[j]) not in act]
    qadr = [int(m.jnt_qposadr[j]) for j in free]
    dadr = [int(m.jnt_dofadr[j]) for j in free]
    eqs = [(int(m.eq_obj1id[k]), int(m.eq_obj2id[k])) for k in range(m.neq)]
    assert all(int(m.eq_type[k]) == mujoco.mjtEq.mjEQ_CONNECT for k in range(m.neq))
    assert all(int(m.eq_objtype[k]) == mujoco.mjtObj.mjOBJ_SITE for k in range(m.neq))
    d = mujoco.MjData(m)
    out = np.empty((len(q), 4, 4))
    ja, jb = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for i, qi in enumerate(q):
        d.qpos[:] = 0.0
        d.qpos[act] = C @ qi + o
        for j, a in zip(free, qadr, strict=True):
            name = m.joint(j).name.removeprefix("joint_")
            slide = int(m.jnt_type[j]) == mujoco.mjtJoint.mjJNT_SLIDE  # a loop's pin: from 0
            d.qpos[a] = 0.0 if slide else start[name][i] - robot.link(name).theta
        for _ in range(30):
            mujoco.mj_kinematics(m, d)
            r = np.concatenate([d.site_xpos[b] - d.site_xpos[a] for a, b in eqs])
            if np.abs(r).max() < 1e-14:
                break
            mujoco.mj_comPos(m, d)
            rows = []
            for a, b in eqs:
                mujoco.mj_jacSite(m, d, jb, None, b)
                mujoco.mj_jacSite(m, d, ja, None, a)
                rows.append((jb - ja)[:, dadr])
            d.qpos[qadr] += np.linalg.lstsq(np.vstack(rows), -r, rcond=None)[0]
        assert np.abs(r).max() < 1e-13

        def site(name: str) -> np.ndarray:
            T = np.eye(4)
            T[:3, :3] = d.site(name).xmat.reshape(3, 3)
            T[:3, 3] = d.site(name).xpos
            return T

        out[i] = np.linalg.inv(site("tracker")) @ site("probe")
    return out


def test_mjcf_twin_closes_every_loop_as_calib_does(robot, tmp_path):
    """The exported twin has one connect equality per loop (three) and, its loops closed by
    MuJoCo's kinematics, puts the probe where the calibration predicts it, to 1e-9 m and
    1e-9 rad at 30 configurations; scene.xml loads beside it. With the path's loop links
    tilted (up to 1 mrad each) the twin carries the tilts (each loop's pin slides along its
    hinges' axis) and closes the loops spatially where the model closes them in the plane:
    1.9 um apart, second order in the tilts (bound 10 um; leaving the tilts out, as the twin
    did before the slides, is 0.1-1 mm)."""
    params = _calibration(robot, tmp_path, "parallelogram", tilts=False)
    out = tmp_path / "twin" / "pallet.xml"
    out.parent.mkdir()
    assert main(["export", str(params), "--format", "mjcf", "--out", str(out)]) == 0
    mujoco.MjModel.from_xml_path(str(out.with_name("scene.xml")))
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.neq == 3
    cal = load_calibration(str(params))
    q = random_configurations(robot, 30, np.random.default_rng(9))
    start = evaluate_double_loop(double_loop_structure(robot), q).passive  # a start only
    got = _closed_probe(m, robot, q, start)
    want = cal.predict(q)
    assert np.abs(got[:, :3, 3] - want[:, :3, 3]).max() < 1e-9
    assert np.abs(got[:, :3, :3] - want[:, :3, :3]).max() < 1e-9
    tilted = _calibration(robot, tmp_path, "parallelogram", tilts=True)
    assert main(["export", str(tilted), "--format", "mjcf", "--out", str(out)]) == 0
    head = " ".join(out.read_text().split("-->")[0].split())  # the header, unwrapped
    assert "Left out" not in head  # the path's tilts are in the twin (the pins' slides)
    cal = load_calibration(str(tilted))
    got = _closed_probe(mujoco.MjModel.from_xml_path(str(out)), robot, q, start)
    want = cal.predict(q)
    diff = float(np.abs(got[:, :3, 3] - want[:, :3, 3]).max())
    assert diff < TILT_ORDER_2, diff  # the spatial closure against the planar one
    stated = float(
        head.split("differs from the calibration's prediction by at most ")[1].split()[0]
    )
    assert stated < 1e3 * TILT_ORDER_2


def _rest_probe(m: mujoco.MjModel, robot, q: np.ndarray, start: dict[str, np.ndarray]):
    """Probe in tracker where MuJoCo's own dynamics come to rest at controller joints q: the
    springs' qpos_spring and the servos' ctrl at the commands (the joint map), every other
    hinge started at `start` (passive angles by link), then mj_step (gravity, the file's soft
    equalities, damping, integrator) for REST_STEPS; also the largest |qvel| at the end."""
    by_var = {lk.variable: lk.name for lk in robot.links if lk.variable is not None}
    C = np.array([robot.drive(v)[0] for v in robot.joints])
    o = np.array([robot.drive(v)[1] for v in robot.joints])
    act = [m.joint(f"joint_{by_var[v]}").id for v in robot.joints]
    d = mujoco.MjData(m)
    out, moving = np.empty((len(q), 4, 4)), 0.0
    for i, qi in enumerate(q):
        mujoco.mj_resetData(m, d)
        for j in range(m.njnt):
            name = m.joint(j).name.removeprefix("joint_")
            if j not in act and int(m.jnt_type[j]) != mujoco.mjtJoint.mjJNT_SLIDE:
                d.qpos[m.jnt_qposadr[j]] = start[name][i] - robot.link(name).theta
        for j, h in zip(act, C @ qi + o, strict=True):
            d.qpos[m.jnt_qposadr[j]] = h
            m.qpos_spring[m.jnt_qposadr[j]] = h  # only a spring's is read
        d.ctrl[:] = [d.qpos[m.jnt_qposadr[m.actuator_trnid[a, 0]]] for a in range(m.nu)]
        for _ in range(REST_STEPS):
            mujoco.mj_step(m, d)
        moving = max(moving, float(np.abs(d.qvel).max()))
        out[i] = np.linalg.inv(_site_pose(d, "tracker")) @ _site_pose(d, "probe")
    return out, moving


REST_STEPS = 300  # 0.6 s of the file's 2 ms steps: the springs (critically damped) are at rest


def _site_pose(d: mujoco.MjData, name: str) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = d.site(name).xmat.reshape(3, 3)
    T[:3, 3] = d.site(name).xpos
    return T


@pytest.mark.parametrize("model", ["parallelogram+gravity", "parallelogram+compliance"])
def test_mjcf_deflection_twin_comes_to_rest_where_the_model_predicts(robot, tmp_path, model):
    """The gravity and compliance forms exported as MJCF: gravity on, the links and probe
    weightless (MuJoCo's body masses), the deflected hinges springs, one point mass on each;
    let MuJoCo's own dynamics come to rest (mj_step) and the probe is where the calibration
    predicts it, to 2 |G| of the deflection's size (the prediction with the gains minus
    without, 0.54-0.57 mm here), at 4 configurations. The bound is the second-order term a
    linear spring leaves: the twin balances the weight at the deflected angle, the model takes
    it at the commanded one, so each joint differs by |G| of its deflection (|G| = 0.59 mrad
    here: bound 0.64-0.68 um, measured 0.18-0.19 um). Catches the mass on the wrong side or
    at the wrong phase (a sine's sign, the link's nominal theta left out), the gains' offsets
    (theta_2, theta_2p) dropped, a link's weight left in, an armature too light for MuJoCo's
    explicit spring (it diverges)."""
    params = _calibration(robot, tmp_path, model, tilts=False)
    out = tmp_path / "twin.xml"
    assert main(["export", str(params), "--format", "mjcf", "--out", str(out)]) == 0
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.opt.gravity[2] == pytest.approx(-9.81)
    extra = {m.body(b).name: float(m.body_mass[b]) for b in range(m.nbody)
             if m.body(b).name.startswith("deflection_mass_")}  # fmt: skip
    assert sorted(extra) == ["deflection_mass_2", "deflection_mass_2p"]
    moving = float(m.body_mass[m.body_weldid != 0].sum())  # bodies not welded to the world
    assert moving - sum(extra.values()) < 1e-4  # the rest weighs nothing
    assert sum(float(m.jnt_stiffness[j]) > 0 for j in range(m.njnt)) == 2
    cal = load_calibration(str(params))
    q = random_configurations(robot, 4, np.random.default_rng(9))
    start = evaluate_double_loop(double_loop_structure(robot), q).passive  # a start only
    got, moving = _rest_probe(m, robot, q, start)
    assert moving < 1e-6
    want = cal.predict(q)
    x0 = np.where([n.startswith("G") for n in cal.model.parameters], 0.0, cal.x)
    rigid = cal.model.evaluate(q, x0, base_T=cal.base_T, tool_T=cal.tool_T).poses
    size = float(np.linalg.norm(want[:, :3, 3] - rigid[:, :3, 3], axis=1).max())
    gain = max(abs(v) for k, v in cal.parameters.items() if k.startswith("G"))
    diff = float(np.linalg.norm(got[:, :3, 3] - want[:, :3, 3], axis=1).max())
    assert size > 3e-4
    assert diff < 2 * gain * size, (diff, gain * size)
    head = " ".join(out.read_text().split("-->")[0].split())
    assert "Gravity on:" in head and "deflection_mass_2 " in head
    stated = float(
        head.split("differs from the calibration's prediction by at most ")[1].split()[0]
    )
    assert stated < 1e3 * 2 * gain * size  # mm: the header's own statics agree


def test_urdf_refused_for_the_loops_and_written_for_the_serial_chain(robot, tmp_path, capsys):
    """A URDF has no closed loops: the double-loop model's export is a one-line refusal that
    names the loops and what to use instead, and writes nothing. The serial model's URDF (the
    equivalent 5-row chain, the coupled row by its joint map) puts the probe where the
    calibration predicts it, to 1e-9 m."""
    from tests import test_export as te

    params = _calibration(robot, tmp_path, "parallelogram", tilts=True)
    out = tmp_path / "r.urdf"
    capsys.readouterr()
    assert main(["export", str(params), "--format", "urdf", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "level_base, level_wrist" in err and "--format mjcf" in err and "\n" not in err
    assert not out.exists()
    serial = _calibration(robot, tmp_path, "serial", tilts=True)
    assert main(["export", str(serial), "--format", "urdf", "--out", str(out)]) == 0
    cal = load_calibration(str(serial))
    text = out.read_text()
    rules = {}
    for line in text.split("Joint map")[1].split("-->")[0].splitlines()[1:]:
        name, _, rhs = line.strip().partition(" = ")
        terms = rhs.split("(")[0].split()
        rules[name] = {t.split("*")[1]: float(t.split("*")[0]) for t in terms}
    q = random_configurations(robot, 20, np.random.default_rng(4))
    for qi, want in zip(q, cal.predict(q), strict=True):
        v = dict(zip(robot.joints, qi, strict=True))
        values = {n: sum(c * v[j] for j, c in r.items()) for n, r in rules.items()}
        got = np.linalg.inv(te._urdf_fk(out, values, "tracker")) @ te._urdf_fk(out, values, "probe")
        assert np.abs(got[:3, 3] - want[:3, 3]).max() < 1e-9


def test_table_lists_every_link_of_the_tree(robot, tmp_path):
    """The controller table has a row for each link of the loops' tree (the off-chain bracket,
    rods and triangle too) with nominal plus identified deviation, and names the loops."""
    params = _calibration(robot, tmp_path, "parallelogram", tilts=True)
    out = tmp_path / "table"
    assert main(["export", str(params), "--format", "table", "--out", str(out)]) == 0
    rows = {r["link"]: r for r in _rows(out.with_suffix(".csv"))}
    assert {"g", "r1", "t", "ta", "r2"} <= set(rows)
    cal = load_calibration(str(params))
    for link in ("r1", "g", "r2"):
        want = 1e3 * (robot.link(link).a + cal.parameters[f"a_{link}"])
        assert abs(float(rows[link]["a_mm"]) - want) < 1e-6
    assert "level_wrist: ta, 3, w, r2" in out.with_suffix(".md").read_text()


def test_registration_takes_the_undetermined_height_from_the_drawing(robot):
    """The level flange's singular translations: with a known tool position the split is the
    one that puts the tool there (the base's height moves instead), both with orientations
    and from positions alone; the targets' registration likewise for its gauge target."""
    from calib.fit.rigid import register
    from calib.fit.target_rows import Rows, register_targets
    from tests.conftest import tracker_frame

    s = double_loop_structure(robot)
    qq = random_configurations(robot, 30, np.random.default_rng(3))
    B0 = tracker_frame(np.random.default_rng(4))
    flange = evaluate_double_loop(s, qq).poses
    P = B0 @ flange @ default_tool_T()
    for rot in (P[:, :3, :3], None):
        has = None if rot is None else np.ones(len(qq), bool)
        B, T = register(flange, P[:, :3, 3], rot, has, tool_position=np.array([0.1, 0.0, 0.15]))
        assert abs(T[2, 3] - 0.15) < 1e-9 and abs(B[2, 3] - B0[2, 3]) < 1e-3
    n = len(qq)
    rows = Rows(
        q=qq, positions=P[:, :3, 3], rotations=np.tile(np.eye(3), (n, 1, 1)),
        has_orientation=np.zeros(n, bool), target=np.zeros(n, int), names=("smr1",),
        sigma=np.full((n, 6), 1e-5), labels=tuple(f"row {i}" for i in range(n)),
    )  # fmt: skip
    _, u = register_targets(flange, rows, known=(0, np.array([0.1, 0.0, 0.15])))
    assert abs(u[0, 2] - 0.15) < 1e-9


def test_the_committed_twin_is_generated_and_rests_at_home(robot):
    """mjcf/abb_irb460/abb_irb460.xml is what the builder writes now; its scene compiles and,
    from keyframe `home` (every loop closed to the file's 6 digits), steps 300 times without
    MuJoCo's warnings, the loops' equalities held to 0.1 mm and the probe within 0.2 mm of
    the testbed's exact statics at home (measured 0.06 mm: soft equalities under load)."""
    from tests.test_testbed_robots import stepped_from_home

    m, d = stepped_from_home(robot, 300)
    mujoco.mj_forward(m, d)
    assert m.neq == 3 and np.abs(d.efc_pos[: d.nefc]).max() < 1e-4
    twin = build_double_loop_twin(robot, {}, gravity=True)
    probe, _ = static_poses(twin, np.array([robot.home]))
    assert np.linalg.norm(d.site("probe_site").xpos - probe[0, :3, 3]) < 2e-4
