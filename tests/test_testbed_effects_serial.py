"""Issue 17 on a plain arm (the ABB IRB 120, no loop): the `field` preset's all-joint compliance
and link bending go through the same builder and statics code as the loop robot's; with every
effect off nothing changes; each effect alone has the size mjcf/abb_irb120/README.md documents,
measured on the testbed against the rigid robot. Oracles: MuJoCo's own fields and gravity
forces, the description's numbers and the README's section rule written out by hand."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from calib.robot.description import load_robot
from testbed import effects as fx
from testbed.effects_field import field_effects
from testbed.effects_statics import solve_equilibrium
from testbed.model import physics_for
from testbed.model_build import build_true_robot
from testbed.parameters import TestbedError, error_preset
from testbed.simulate import simulate
from testbed.workspace import sample_configurations

N = 40


@pytest.fixture(scope="module")
def arm():
    return load_robot("abb_irb120")


@pytest.fixture(scope="module")
def field(arm):
    return field_effects(arm, np.random.default_rng(0))


@pytest.fixture(scope="module")
def q(arm):
    return sample_configurations(arm, N, np.random.default_rng(5))


def _solve(arm, effects, q):
    phys = dataclasses.replace(physics_for(arm), effects=effects)
    true = build_true_robot(arm, error_preset(arm, "realistic", 5), phys)
    return true, solve_equilibrium(true, q)


def _bias(true, qpos: np.ndarray) -> np.ndarray:
    """MuJoCo's gravity force on every dof at each solved qpos (mj_forward, qvel = 0)."""
    d = mujoco.MjData(true.model)
    out = np.empty((len(qpos), true.model.nv))
    for i, row in enumerate(qpos):
        d.qpos[:] = row
        mujoco.mj_forward(true.model, d)
        out[i] = d.qfrc_bias
    return out


def test_plain_arm_effects_off_change_nothing(arm):
    """Catches the serial builder or statics changing for a rigid arm (the new springs, beams
    or unknowns leaking in): an explicit Effects() builds the same MJCF as the default, has no
    bending body, and simulates bit-identical poses."""
    base = physics_for(arm)
    off = dataclasses.replace(base, effects=fx.Effects())
    rigid_xml = build_true_robot(arm, {}, base).spec.to_xml()
    assert build_true_robot(arm, {}, off).spec.to_xml() == rigid_xml
    assert "bend_" not in rigid_xml
    a = simulate(n_poses=15, seed=3, robot=arm)
    b = simulate(n_poses=15, seed=3, robot=arm, physics=off)
    assert np.array_equal(a.measurement.poses, b.measurement.poses)


def test_field_gives_a_plain_arm_every_effect(field):
    """Catches the preset leaving a plain arm with only the three effects it had: compliance
    at axes 1, 4, 5, 6 (the joints without the testbed's springs, 2 and 3) at 2x and 1/3 of
    the shoulder spring's 7e4 Nm/rad (abb_irb120.toml), bending of the upper arm (2) and the
    forearm (4), transmission and backlash at every axis."""
    assert dict(field.compliance) == pytest.approx(
        {"1": 1.4e5, "4": 7e4 / 3, "5": 7e4 / 3, "6": 7e4 / 3}, rel=1e-12
    )
    assert [b[0] for b in field.bending] == ["2", "4"]
    assert len(field.transmission) == len(field.backlash) == 6
    assert field.thermal_strain > 0


def test_plain_arm_compliance_is_the_gravity_torque_over_the_stiffness(arm, q, field):
    """Catches a compliant joint left out of the serial statics (held at its command), a wrong
    stiffness or a wrong reference: at the equilibrium each compliant joint's deflection from
    its command is MuJoCo's gravity torque on it over its stiffness, and the MuJoCo joint has
    that stiffness; axis 1 (vertical) carries no gravity torque, the wrist does."""
    eff = field.only("compliance")
    true, eq = _solve(arm, eff, q)
    m = true.model
    bias = _bias(true, eq.qpos)
    biggest = 0.0
    for link, k in eff.compliance:
        jn = f"joint_{link}"
        assert m.jnt_stiffness[m.joint(jn).id] == k
        col = arm.joints.index(arm.link(link).variable)
        defl = eq.qpos[:, true.qposadr(jn)] - q[:, col]
        np.testing.assert_allclose(defl, -bias[:, true.dofadr(jn)] / k, rtol=1e-6, atol=1e-13)
        if link != "1":
            biggest = max(biggest, float(np.abs(defl).max()))
    assert biggest > 1e-5


def test_plain_arm_bending_hinges_have_the_tube_stiffness(arm, q, field):
    """Catches a wrong section, length or hinge place: the README's rule written out by hand
    (a cast-aluminium tube, E = 70 GPa, of the twin's drawn diameter: 5 % of the reach
    0.29 + 0.27 + 0.07 + 0.302 + 0.072 m for the first link, tapering by 0.6 k / 5 along the
    7 links; wall a tenth of the diameter; hinges at L / 3 with k = 4 EI / (3 L), L = a_2 =
    0.27 m and d_4 = 0.302 m); and the hinges balance MuJoCo's gravity torque on them."""
    eff = field.only("bending")
    true, eq = _solve(arm, eff, q)
    m = true.model
    reach = 0.29 + 0.27 + 0.07 + 0.302 + 0.072
    for link, index, L in (("2", 1, 0.27), ("4", 3, 0.302)):
        D = 2 * 0.05 * reach * (1 - 0.6 * index / 5)
        EI = 70e9 * math.pi / 64 * (D**4 - (0.8 * D) ** 4)
        for jn in fx.bend_joint_names(link):
            assert m.jnt_stiffness[m.joint(jn).id] == pytest.approx(4 * EI / (3 * L), rel=1e-9)
        body = m.body(f"bend_{link}")
        assert np.linalg.norm(m.body_pos[body.id]) == pytest.approx(L / 3, rel=1e-9)
    bias = _bias(true, eq.qpos)
    for link, _, _ in eff.bending:
        for jn in fx.bend_joint_names(link):
            k = m.jnt_stiffness[m.joint(jn).id]
            theta = eq.qpos[:, true.qposadr(jn)]
            np.testing.assert_allclose(theta, -bias[:, true.dofadr(jn)] / k, rtol=1e-6, atol=1e-13)
    assert np.abs(eq.qpos[:, true.qposadr("bend_2_a")]).max() > 1e-6


# Documented sizes (mjcf/abb_irb120/README.md, "Unmodelled effects"): how far each effect alone
# moves the probe from the rigid robot's, over 200 configurations of seed 0 (median and max,
# mm), within 15%.
SIZES = {
    "compliance": (0.018, 0.029),
    "bending": (0.014, 0.045),
    "transmission": (0.017, 0.044),
    "backlash": (0.018, 0.035),
    "thermal": (0.0105, 0.026),
}


@pytest.mark.parametrize("name", fx.EFFECT_NAMES)
def test_each_effect_alone_has_its_documented_size_on_a_plain_arm(arm, field, name):
    """Catches an effect on the plain arm whose size drifted from the README's (a stiffness or
    section off by a factor, an effect silently not applied): the probe's displacement from the
    rigid robot's over 200 seeded configurations."""
    rigid = simulate(n_poses=200, seed=0, robot=arm)
    phys = dataclasses.replace(physics_for(arm), effects=field.only(name))
    one = simulate(n_poses=200, seed=0, robot=arm, physics=phys)
    d = np.linalg.norm(one.measurement.true[:, :3, 3] - rigid.measurement.true[:, :3, 3], axis=1)
    med, mx = SIZES[name]
    assert np.median(d) * 1e3 == pytest.approx(med, rel=0.15)
    assert d.max() * 1e3 == pytest.approx(mx, rel=0.15)


def test_plain_arm_refuses_effects_it_cannot_carry(arm):
    """Catches compliance on a joint that already has the testbed's spring, or bending of a
    link without a tube (axis 5's, a = d = 0), silently accepted."""
    phys = physics_for(arm)
    with pytest.raises(TestbedError, match="compliance: link '2'"):
        eff = fx.Effects(compliance=(("2", 1e5),))
        build_true_robot(arm, {}, dataclasses.replace(phys, effects=eff))
    with pytest.raises(TestbedError, match="bending: link '5'"):
        eff = fx.Effects(bending=(("5", 1e5, 1e5),))
        build_true_robot(arm, {}, dataclasses.replace(phys, effects=eff))
