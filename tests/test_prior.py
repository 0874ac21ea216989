"""calib.fit.prior: which parameters get a prior, how wide (the description's sizes), and what the
summary says it held. Oracles: the sizes written here (2 mm, 0.2 deg, or a description's own),
hand-computed precisions, and a linear MAP in closed form (numpy)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calib.fit.models import make_model
from calib.fit.prior import Held, held, make_prior, prior_sizes
from calib.robot.description import load_robot


def test_prior_covers_the_chain_links_only_with_the_descriptions_sizes():
    """The IRB 120's serial model: d_1 and a_2 get precision 1 / (2 mm)^2, theta_2 and
    alpha_3 1 / (0.2 deg)^2; the base frame (a_0, alpha_0, beta_0, b_0), the tool frame
    (theta_7, d_7) and a target offset (smr2_x) none. Catches the sigma squared twice
    (precision 1 / sigma^4), lengths and angles swapped, or a prior on the registered base
    and tool frames (which may be metres and any angle from nominal)."""
    robot = load_robot("abb_irb120")
    names = (*make_model("serial", robot).parameters, "smr2_x")
    p = dict(zip(names, make_prior(robot, names).precision))
    assert p["d_1"] == pytest.approx(1 / 0.002**2) and p["a_2"] == pytest.approx(1 / 0.002**2)
    rad = math.radians(0.2)
    assert p["theta_2"] == pytest.approx(1 / rad**2) and p["alpha_3"] == pytest.approx(1 / rad**2)
    for free in ("a_0", "alpha_0", "beta_0", "b_0", "theta_7", "d_7", "smr2_x"):
        assert p[free] == 0.0, free


def test_the_description_overrides_the_sizes(tmp_path):
    """`[plausibility] prior_length_m = 0.005, prior_angle_deg = 0.5` in a description: d_1's
    precision 1 / (5 mm)^2, theta_2's 1 / (0.5 deg)^2, and PARAMS.json's description keeps
    them (robot_to_dict, read back). A non-positive size is refused naming the key."""
    from calib.errors import CalibError
    from calib.robot.description import robot_from_dict, robot_to_dict

    robot = load_robot("abb_irb120")
    text = open(robot.path).read()
    assert "[plausibility]" not in text or "prior_length_m" not in text
    own = tmp_path / "arm.toml"
    own.write_text(text + "\n[plausibility]\nprior_length_m = 0.005\nprior_angle_deg = 0.5\n")
    mine = load_robot(str(own))
    assert prior_sizes(mine) == pytest.approx((0.005, math.radians(0.5)))
    p = dict(zip(("d_1", "theta_2"), make_prior(mine, ("d_1", "theta_2")).precision))
    assert p["d_1"] == pytest.approx(1 / 0.005**2)
    assert p["theta_2"] == pytest.approx(1 / math.radians(0.5) ** 2)
    back = robot_from_dict(robot_to_dict(mine))
    assert prior_sizes(back) == pytest.approx(prior_sizes(mine))
    bad = tmp_path / "bad.toml"
    bad.write_text(text + "\n[plausibility]\nprior_length_m = -1\n")
    with pytest.raises(CalibError, match="prior_length_m"):
        load_robot(str(bad))


def test_held_reports_the_shift_the_prior_prevented():
    """Data that determine x1 well and x2 hardly (information diag(1e6, 1e-2)), a prior of
    precision 1 on both, MAP x = (1e6 / (1e6 + 1), 1e-2 / (1e-2 + 1)) for data optimum (1, 1):
    only x2 is reported held, its data std 10, posterior std 1/sqrt(1.01), and the shift to
    the data's optimum I_data^-1 (precision x) = x2 / 1e-2 = 1 - x2. Catches the held shift
    from the posterior instead of the data's information, or x1 listed although the prior
    barely touches it."""
    from calib.fit.gauss_newton import Prior

    info = np.diag([1e6, 1e-2])
    prior = Prior(np.array([1.0, 1.0]))
    x = np.array([1e6 / (1e6 + 1), 1e-2 / 1.01])
    cov = np.linalg.inv(info + np.diag(prior.precision))
    items = held(("d_1", "d_2"), x, prior, cov, info)
    assert [h.name for h in items] == ["d_2"]
    h = items[0]
    assert isinstance(h, Held)
    assert h.data_std == pytest.approx(10.0) and h.std == pytest.approx(1 / math.sqrt(1.01))
    assert h.shift == pytest.approx(1.0 - x[1])


def test_params_json_states_the_prior_sizes_in_their_units():
    """PARAMS.json's `prior` of the IRB 120 (the default sizes): length_sigma_m 0.002 and
    angle_sigma_deg 0.2 as written here, and the summary's section says N(0, 2 mm) and
    N(0, 0.2 deg). Catches the angle written in radians under the degree key."""
    from types import SimpleNamespace

    from calib.fit.prior import prior_report, report_markdown

    robot = load_robot("abb_irb120")
    names = ("d_1", "theta_2")
    normals = SimpleNamespace(A=np.eye(2), norms=np.ones(2))
    rep = prior_report(robot, names, np.zeros(2), make_prior(robot, names), normals,
                       np.eye(2), 1.0)  # fmt: skip
    assert rep["enabled"] and rep["held"] == {}
    assert rep["length_sigma_m"] == pytest.approx(0.002)
    assert rep["angle_sigma_deg"] == pytest.approx(0.2)
    text = report_markdown(rep)
    assert "N(0, 2 mm)" in text and "N(0, 0.2 deg)" in text
