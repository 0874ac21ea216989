"""The experiments on robots other than the Smart H4 (issue 13): campaign.must_show on the
robot it is given, the paper reproductions refusing other robots, and pose-selection and
compensation at a tiny size on the ABB IRB 120."""

from __future__ import annotations

import json

import pytest

from calib.errors import CalibError
from calib.robot.description import load_robot
from testbed.experiments import campaign as campaign_module
from testbed.experiments import run_experiment


def test_must_show_simulates_the_robot_it_is_given(monkeypatch: pytest.MonkeyPatch) -> None:
    """must_show(seed, IRB 120): every campaign it simulates is of the IRB 120 (its MuJoCo
    twin, its own physics: the 1 kg payload of its [testbed] table), and its relations are the
    plain arm's. Catches must_show simulating the H4 whatever robot is passed (the campaigns
    were `campaign(seed)` and `campaign(seed, Physics(gravity=False))`)."""
    real = campaign_module.campaign
    seen = []

    def small(seed, physics=None, n_calibration=90, n_validation=90, *a, robot=None, **kw):
        camp = real(seed, physics, 40, 40, robot=robot)
        seen.append(camp)
        return camp

    monkeypatch.setattr(campaign_module, "campaign", small)
    out = campaign_module.must_show(0, load_robot("abb_irb120"))
    assert len(seen) == 2  # the campaign, and the same one with gravity off
    assert [c.sim.true.robot.name for c in seen] == ["abb_irb120"] * 2
    assert [c.sim.true.physics.payload_kg for c in seen] == [1.0, 1.0]
    assert [c.sim.true.physics.gravity for c in seen] == [True, False]
    assert out["robot"] == "abb_irb120"
    holds = out["holds"]
    assert not any("parallelogram" in k for k in holds)
    assert holds["nominal worst"] and holds["compliance: 1 > 3"]
    assert holds["off, planar: 1 within 1.2x floor"]
    assert set(out["values"]["validation_true_mm"]) == {"nominal", "serial", "serial+compliance"}


@pytest.mark.parametrize("experiment", ["table3", "table5", "fig5"])
def test_paper_reproductions_refuse_another_robot(experiment: str, tmp_path) -> None:
    """table3, table5 and fig5 reproduce the paper's H4: `robot=abb_irb120` is a one-line
    CalibError naming the experiment and the value, and nothing is written. Catches the
    option being ignored (the H4's tables printed for another robot)."""
    out = tmp_path / "run"
    with pytest.raises(CalibError) as exc:
        run_experiment(experiment, seed=0, out=out, robot="abb_irb120")
    msg = str(exc.value)
    assert f"experiment {experiment}" in msg and "robot=abb_irb120" in msg and "\n" not in msg
    assert not out.exists() or not any(out.iterdir())


def test_paper_reproduction_accepts_the_paper_robot(tmp_path) -> None:
    """`robot=smart_h4` names the paper's robot: table3 gives the same results as without it
    (catches a refusal of every robot option, the paper's own included)."""
    a = run_experiment("table3", seed=0, out=tmp_path / "a", robot="smart_h4")
    b = run_experiment("table3", seed=0, out=tmp_path / "b")
    results = [json.loads((out / "results.json").read_text()) for out in (a, b)]
    assert results[0] == results[1] and results[0]["model"] == "parallelogram"


def test_pose_selection_runs_on_the_irb120(tmp_path, capsys) -> None:
    """`h4 run pose-selection --robot abb_irb120` at a tiny size: the IRB 120's default models
    (serial+compliance: it has no loop, so no Model 4/5), its seeded twins, and the greedy
    environment on the same twin as the pool (its 90 configurations fit as well as 90 random
    ones of the pool, within 1.5x). Catches the experiment simulating the H4 (the loop models
    would be refused on the IRB 120's description) or an environment whose twin carries other
    physics than the pool's (its fit then misses the validation truth by about 0.16 mm, 5x)."""
    out = run_experiment(
        "pose-selection", seed=0, out=tmp_path / "run", robot="abb_irb120", quick=True,
        robots=1, repeats=1, pool=200, greedy_candidates=40,
    )  # fmt: skip
    res = json.loads((out / "results.json").read_text())
    assert res["settings"]["robot"] == "abb_irb120"
    assert res["settings"]["model"] == "serial+compliance"
    assert list(res["curves_mm"]) == ["serial+compliance"]
    curves = res["curves_mm"]["serial+compliance"]
    assert curves["greedy_env"][-1] < 1.5 * curves["random"][-1], curves
    exp = res["expected_noise_only_mm"]
    assert all(o < r for o, r in zip(exp["optimised"], exp["random"]))
    assert (out / "summary.md").read_text().startswith("# pose-selection: abb_irb120")
    # progress within each robot, not only between robots (a run of minutes per robot on a
    # larger pool must not look hung): every stage of robot 1 is announced
    err = capsys.readouterr().err
    for stage in ("simulating", "design bound", "greedy policy", "fitting"):
        assert f"robot 1/1 (seed 0): {stage}" in err or f"(seed 0): the {stage}" in err, err


def test_compensation_runs_on_the_irb120(tmp_path) -> None:
    """`h4 run compensation --robot abb_irb120` at 10 targets: the plain arm's models only, each
    compensation closer to the targets than the last (nominal > serial > serial+compliance;
    serial+gravity well below serial,
    true errors of the IRB 120's twin), must_show on Model 3 (its compliance model), and no
    payload case (it needs a loop). Catches the experiment commanding the H4's twin or asking
    for the loop models."""
    out = run_experiment(
        "compensation", seed=0, out=tmp_path / "run", robot="abb_irb120", n_targets=10
    )
    res = json.loads((out / "results.json").read_text())
    assert res["robot"] == "abb_irb120" and res["physics"]["payload_kg"] == 1.0
    e = {k: v["position_mm"]["mean"] for k, v in res["errors"].items()}
    assert list(e) == ["nominal", "serial", "serial+compliance", "serial+gravity"]
    assert e["nominal"] > e["serial"] > e["serial+compliance"], e
    # the twin's own springs (joints 2, 3) only: Model 6 is as good as 3 (0.032 mm), not better
    assert e["serial+gravity"] < 0.5 * e["serial"], e
    ms = res["must_show"]
    assert ms["model 3 mean position error after compensation [mm]"] == e["serial+compliance"]
    assert "payload" not in res
    assert "10 new targets" in (out / "summary.md").read_text()


def test_compensation_refuses_wrist_masses_on_a_plain_arm(tmp_path) -> None:
    """wrist_kg sets a loop robot's wrist masses; on the IRB 120 (link masses in its
    description) it is a one-line error naming the option, and nothing is written."""
    out = tmp_path / "run"
    with pytest.raises(CalibError, match="option wrist_kg: robot abb_irb120 has no loop"):
        run_experiment("compensation", seed=0, out=out, robot="abb_irb120", wrist_kg=[1, 1, 1])
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize(
    "experiment", ["table4", "iso9283", "unmodelled", "pose-selection", "compensation"]
)
def test_experiments_on_any_robot_refuse_an_unknown_one_in_one_line(experiment, tmp_path) -> None:
    """Every experiment that takes a robot reads it through the shared `robot_option`: an
    unknown name is a one-line CalibError naming it (and the known robots), nothing written.
    Catches an experiment with its own reading of the option that falls back to the H4
    (a misspelt robot silently run as the Smart H4) or lets a lookup error escape."""
    out = tmp_path / "run"
    with pytest.raises(CalibError) as exc:
        run_experiment(experiment, seed=0, out=out, robot="no_such_robot")
    msg = str(exc.value)
    assert "no_such_robot" in msg and "smart_h4" in msg and "\n" not in msg
    assert not out.exists() or not any(out.iterdir())
