"""Issue 17: the unmodelled effects of the true robot (testbed.effects). With every effect off
nothing changes; each effect alone has the size it is documented to have, measured on the
testbed against the rigid robot, with oracles from outside the effects code (MuJoCo's own
fields and forces, hand formulas, calib's separately written exact kinematics)."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from calib.robot.kinematics import evaluate
from calib.robot.structure import parallelogram_structure
from testbed import effects as fx
from testbed.effects_field import FIELD, field_effects
from testbed.effects_statics import solve_equilibrium
from testbed.model import Physics
from testbed.model_build import build_true_robot, nominal_xml
from testbed.parameters import TestbedError, error_preset
from testbed.simulate import simulate
from testbed.workspace import sample_configurations

N = 60


@pytest.fixture(scope="module")
def field(robot):
    return field_effects(robot, np.random.default_rng(0))


@pytest.fixture(scope="module")
def q(robot):
    return sample_configurations(robot, N, np.random.default_rng(5))


def _solve(robot, effects, q, gravity=True, errors=None):
    errors = error_preset(robot, "realistic", 5) if errors is None else errors
    true = build_true_robot(robot, errors, Physics(gravity=gravity, effects=effects))
    return true, solve_equilibrium(true, q)


def test_effects_off_change_nothing(robot, q):
    """Catches an effect that is on by default or leaks into the rigid robot: the default
    Physics builds the committed nominal XML, its dict has no `effects` key, and the statics
    with an explicit Effects() give bit-identical poses to the plain solver."""
    assert not Physics().effects.any()
    assert "effects" not in Physics().to_dict()
    assert build_true_robot(robot, {}, Physics(effects=fx.Effects())).spec.to_xml() == (
        build_true_robot(robot, {}).spec.to_xml()
    )
    assert nominal_xml(robot).count("bend_") == 0
    a = simulate(n_poses=20, seed=3)
    b = simulate(n_poses=20, seed=3, physics=Physics(effects=fx.Effects()))
    assert np.array_equal(a.measurement.poses, b.measurement.poses)


def test_only_keeps_one_effect(field):
    """Catches `only` leaving another effect on (the experiment's per-effect rows would mix)."""
    for name in fx.EFFECT_NAMES:
        one = field.only(name)
        on = {
            "compliance": bool(one.compliance),
            "bending": bool(one.bending),
            "transmission": bool(one.transmission),
            "backlash": bool(one.backlash),
            "thermal": bool(one.thermal_strain),
        }
        assert [k for k, v in on.items() if v] == [name]


def test_transmission_error_is_the_documented_harmonic(robot, q, field):
    """Catches a wrong harmonic (order, phase, sign) or an error applied to the wrong joint:
    with gravity off the testbed's probe is calib's exact model at the joints shifted by
    A1 cos(q + phi1) + A2 cos(2 q + phi2) per joint, written out here (the H4's joint map is
    the identity), to 1e-9 m; and its size is tens of micro-radians."""
    eff = field.only("transmission")
    errors = error_preset(robot, "realistic", 5)
    true, eq = _solve(robot, eff, q, gravity=False, errors=errors)
    shift = np.zeros_like(q)
    for j, (_, a1, p1, a2, p2) in enumerate(eff.transmission):
        shift[:, j] = a1 * np.cos(q[:, j] + p1) + a2 * np.cos(2 * q[:, j] + p2)
    spatial = parallelogram_structure(robot, closure="spatial")
    ev = evaluate(spatial, q + shift, errors, tool_T=true.tool_T)
    assert np.abs(ev.poses[:, :3, 3] - eq.probe_T[:, :3, 3]).max() < 1e-9
    assert 20e-6 < np.abs(shift).max() <= 40e-6 + 1e-12


def test_backlash_follows_the_load_or_the_approach(robot, q, field):
    """Catches backlash on the wrong side: joint 1 (vertical axis, no gravity torque) sits b/2
    behind its approach direction, computed here from the sequence of commands; joint 2
    (loaded by gravity) sits b/2 towards its load, whose sign is that of its deflection."""
    eff = field.only("backlash")
    true, eq = _solve(robot, eff, q)
    b = dict(eff.backlash)["1"]
    prev = np.vstack([np.asarray(robot.home)[None, :], q[:-1]])
    d = np.sign(q[:, 0] - prev[:, 0])
    got = eq.qpos[:, true.qposadr("joint_1")] - q[:, 0]
    np.testing.assert_allclose(got, -0.5 * b * d, atol=1e-15)
    off2 = eq.offsets[:, 1]
    np.testing.assert_allclose(np.abs(off2), 0.5 * b)
    assert np.all(np.sign(off2) == np.sign(eq.deflection[:, 0]))


def test_joint_compliance_is_the_gravity_torque_over_the_stiffness(robot, q, field):
    """Catches a wrong stiffness or a compliant joint left out of the statics: at the
    equilibrium, each wrist joint's deflection is MuJoCo's gravity torque on it (mj_forward at
    the solved qpos) over its stiffness; the deflections are large enough to matter."""
    eff = field.only("compliance")
    true, eq = _solve(robot, eff, q)
    m = true.model
    d = mujoco.MjData(m)
    biggest = 0.0
    for link, k in eff.compliance[1:]:  # the wrist (joint 1 carries no gravity torque)
        jn = f"joint_{link}"
        dof = true.dofadr(jn)
        col = true.robot.joints.index(true.robot.link(link).variable)
        defl = eq.qpos[:, true.qposadr(jn)] - q[:, col]
        tau = np.empty(N)
        for i in range(N):
            d.qpos[:] = eq.qpos[i]
            mujoco.mj_forward(m, d)
            tau[i] = -d.qfrc_bias[dof]
        np.testing.assert_allclose(defl, tau / k, rtol=1e-6, atol=1e-12)
        assert m.jnt_stiffness[m.joint(jn).id] == k
        biggest = max(biggest, float(np.abs(defl).max()))
    assert biggest > 1e-4


def test_bending_hinges_have_the_beam_stiffness(robot, q, field):
    """Catches a wrong lumped stiffness or hinge place: the hinges sit at a third of each
    link's nominal length and have MuJoCo stiffness 4 EI / (3 L) with L from Table I (a_2 =
    1.05 m, d_4 = 1.1395 m), so that a tip force F deflects the tip F (2L/3)^2 / k = F L^3 /
    (3 EI), the cantilever's; the forearm's hinges (outside the loop) balance MuJoCo's gravity
    torque on them."""
    eff = field.only("bending")
    true, eq = _solve(robot, eff, q)
    m = true.model
    for (link, ei_a, ei_b), L in zip(eff.bending, (1.05, 1.1395), strict=True):
        for jn, ei in zip(fx.bend_joint_names(link), (ei_a, ei_b), strict=True):
            k = m.jnt_stiffness[m.joint(jn).id]
            assert k == pytest.approx(4 * ei / (3 * L), rel=1e-12)
            F = 1000.0
            assert F * (2 * L / 3) ** 2 / k == pytest.approx(F * L**3 / (3 * ei), rel=1e-12)
        body = m.body(f"bend_{link}")
        assert np.linalg.norm(m.body_pos[body.id]) == pytest.approx(L / 3, rel=1e-9)
    d = mujoco.MjData(m)
    for jn in fx.bend_joint_names("4"):
        k = m.jnt_stiffness[m.joint(jn).id]
        for i in range(0, N, 10):
            d.qpos[:] = eq.qpos[i]
            mujoco.mj_forward(m, d)
            theta = eq.qpos[i, true.qposadr(jn)]
            assert theta == pytest.approx(-d.qfrc_bias[true.dofadr(jn)] / k, rel=1e-6)


def test_thermal_growth_grows_every_length_with_time(robot, q, field):
    """Catches growth that ignores the time stamp or misses a link: with gravity off, pose i
    of N (time i T / N) is calib's exact model with every nominal a and d grown by
    strain * i / N (written out here from the description), to 1e-9 m; the first pose is the
    cold robot."""
    eff = field.only("thermal")
    errors = error_preset(robot, "realistic", 5)
    true, eq = _solve(robot, eff, q, gravity=False, errors=errors)
    spatial = parallelogram_structure(robot, closure="spatial")
    for i in (0, N // 2, N - 1):
        eps = eff.thermal_strain * i / N
        grown = dict(errors)
        for lk in robot.links:
            for kind, nominal in (("a", lk.a), ("d", lk.d)):
                if nominal:
                    grown[f"{kind}_{lk.name}"] = grown.get(f"{kind}_{lk.name}", 0.0) + eps * nominal
        ev = evaluate(spatial, q[i : i + 1], grown, tool_T=true.tool_T)
        assert np.abs(ev.poses[0, :3, 3] - eq.probe_T[i, :3, 3]).max() < 1e-9


# Documented sizes (mjcf/comau_smart_h4/README.md, "Unmodelled effects"): how far each effect
# alone moves the probe from the rigid robot's, over 200 configurations of seed 0 (median and
# max, mm), within 15%.
SIZES = {
    "compliance": (0.40, 0.81),
    "bending": (0.23, 0.32),
    "transmission": (0.047, 0.18),
    "backlash": (0.079, 0.12),
    "thermal": (0.046, 0.12),
}


@pytest.mark.parametrize("name", fx.EFFECT_NAMES)
def test_each_effect_alone_has_its_documented_size(robot, field, name):
    """Catches an effect whose size drifted from what the README states (a unit slip, a
    stiffness off by a factor): the probe's displacement from the rigid robot's over 200
    seeded configurations."""
    rigid = simulate(n_poses=200, seed=0)
    phys = dataclasses.replace(Physics(), effects=field.only(name))
    one = simulate(n_poses=200, seed=0, physics=phys)
    d = np.linalg.norm(one.measurement.true[:, :3, 3] - rigid.measurement.true[:, :3, 3], axis=1)
    med, mx = SIZES[name]
    assert np.median(d) * 1e3 == pytest.approx(med, rel=0.15)
    assert d.max() * 1e3 == pytest.approx(mx, rel=0.15)


def test_bad_effects_are_refused_by_name(robot):
    """Catches an effect on a link that cannot carry it silently ignored."""
    with pytest.raises(TestbedError, match="compliance: link '2'"):
        build_true_robot(robot, {}, Physics(effects=fx.Effects(compliance=(("2", 1e6),))))
    with pytest.raises(TestbedError, match="bending: link 'x'"):
        build_true_robot(robot, {}, Physics(effects=fx.Effects(bending=(("x", 1e6, 1e6),))))
    with pytest.raises(TestbedError, match="unknown effect"):
        fx.Effects().only("wind")
    assert math.isfinite(FIELD["thermal_strain"])


def test_unmodelled_experiment_rows(tmp_path):
    """Catches the experiment's rigid row carrying an effect (it must be table4's numbers) and
    an `all` row missing one: results.json's rigid row equals table4's study of the same seed,
    and every model's error under all effects exceeds its rigid error."""
    import json

    from testbed.experiments import run_experiment
    from testbed.experiments.campaign import campaign, study

    out = run_experiment("unmodelled", seed=0, out=tmp_path / "run")
    res = json.loads((out / "results.json").read_text())
    ref = {n: r.mean() for n, r in study(campaign(0)).items()}
    assert res["validation_true_mm"]["rigid"] == pytest.approx(ref, rel=1e-12)
    for n in res["models"]:
        assert res["validation_true_mm"]["all"][n] > res["validation_true_mm"]["rigid"][n]
    assert set(res["dominant_effect"].values()) <= set(fx.EFFECT_NAMES)
    _check_field_against_the_real_robot(res, (out / "summary.md").read_text())
    _check_recording(out / "recording.rrd", res)


def _check_field_against_the_real_robot(res, summary: str) -> None:
    """Catches a `field` size off by a unit (a stiffness in Nm/deg, a strain in percent),
    which moves the calibration residual by an order of magnitude, and a summary that drops
    the real robot's row: the paper's best model (4) leaves 0.38 mm on the real H4 (Table IV,
    printed in the paper, typed here by hand); on the testbed it leaves less than half of
    that on the rigid robot and, under `field`, between half and twice it."""
    real_h4_model4_mm = 0.38
    m4 = "parallelogram+compliance"
    assert res["paper_table4_residual_mm"][m4] == real_h4_model4_mm
    assert res["calibration_residual_mm"]["rigid"][m4] < 0.5 * real_h4_model4_mm
    assert 0.5 < res["calibration_residual_mm"]["all"][m4] / real_h4_model4_mm < 2.0
    assert "| **real robot** (the paper's Table IV) | 1.14 | 1.08 | 0.78 | 0.38 | — |" in summary


def _check_recording(path, res) -> None:
    """The recording holds every variant's error line of every model and added term (90
    validation configurations each), the colour panel and the summary, and no two lines of one
    plot share a colour (the added terms once all fell back to one yellow) or lack a colour
    name in the panel."""
    from collections import Counter

    from rerun.chunk import RrdReader

    from testbed.experiments.unmodelled import _color, _legend
    from testbed.recording import COLOR_NAMES, entity_name

    rows: Counter[str] = Counter()
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if "pose" in chunk.timeline_names:
            rows[chunk.entity_path] += chunk.num_rows
        else:
            rows[chunk.entity_path] += 0
    models, extra = res["models"], res["added_terms"]["models"]
    for v in res["variants"]:
        for n in (*models, *extra):
            assert rows[f"/error_mm/{v}/{entity_name(n)}"] == 90
    assert "/legend" in rows and "/summary" in rows
    for plot in (models, [models[-1], *extra]):
        colours = [_color(n) for n in plot]
        assert len(set(colours)) == len(colours)
        assert all(c in COLOR_NAMES for c in colours)
    legend = _legend(models, extra)
    assert all(n in legend for n in (*models, *extra))


def test_field_preset_switches_every_effect_on_and_records_the_campaign(tmp_path):
    """Catches the `field` preset leaving an effect off, or a campaign that does not record
    its time stamps and approach directions: simulate(preset="field") has all five effects,
    the realistic preset's errors, and DATA.truth.json carries time_s at the steady rate
    (duration / N) and an approach direction per row and joint."""
    import json

    from testbed.simulate import write_simulation

    sim = simulate(n_poses=12, seed=4, preset="field")
    eff = sim.true.physics.effects
    assert eff.compliance and eff.bending and eff.transmission and eff.backlash
    assert eff.thermal_strain > 0
    assert sim.true.errors == simulate(n_poses=12, seed=4).true.errors
    truth = json.loads(write_simulation(sim, tmp_path / "d.csv").read_text())
    np.testing.assert_allclose(np.diff(truth["time_s"]), eff.duration_s / 12)
    assert np.array(truth["approach"]).shape == (12, 6)
    assert set(np.unique(truth["approach"])) <= {-1, 1}
