"""Review 7: tests for the mutations of scripts/mutate.py's `r7-` block that survived the suite,
in modules no mutation had reached: calib/errors.py (the data an error carries), calib/blas.py
(one BLAS thread inside, the previous count after), testbed/cli.py (`--option`, `--quick`,
`--robot`, `h4 run --list`), testbed/simulate_options.py (the defaults a user is told) and the
palletizer's recording (read back from the .rrd with rerun's own reader). Oracles: the file
written in the test, threadpoolctl's own report, the help text and docs/interfaces.md, the
twin's geometry (a palletizer's links lie in one vertical plane through axis 1)."""

from __future__ import annotations

import json
import re
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import threadpoolctl

from calib.errors import CalibError, InputFormatError, OutputOverlapError
from tests.conftest import h4_in_process

REPO = Path(__file__).resolve().parents[1]

# ------------------------------------------------------------------------------- calib/errors


def _folded_dataset(tmp_path: Path, fold: bool = True) -> Path:
    """A Smart H4 dataset of 4 rows whose third row has the parallelogram folded flat, with
    pose_ids; the rows' poses are the nominal robot's (the fold is what is wrong)."""
    from calib.data.dataset import dataset_csv
    from calib.robot.description import load_robot
    from calib.robot.sampling import crank_for_gamma

    robot = load_robot("smart_h4")
    q = np.tile(np.array(robot.home), (4, 1)) + np.linspace(0, 0.1, 4)[:, None] * [1, 0, 0, 0, 0, 0]
    poses = np.tile(np.eye(4), (4, 1, 1))
    poses[:, :3, 3] = [1.0, 0.0, 1.0]
    if fold:
        crank_for_gamma(robot, q[2:3], 0.0)
    ids = ["a", "b", "c", "d"]
    path = tmp_path / "D.csv"
    path.write_text(dataset_csv(q, poses, {"pose_id": ids}, columns=robot.joint_columns))
    return path


def _params(tmp_path: Path, model_name: str = "parallelogram") -> Path:
    """A PARAMS.json of the nominal Smart H4 (every deviation zero, frames the identity)."""
    from calib.fit.calibration import Calibration
    from calib.fit.models import make_model
    from calib.robot.description import load_robot

    model = make_model(model_name, load_robot("smart_h4"))
    p = len(model.parameters)
    cal = Calibration(model, np.zeros(p), np.eye(p) * 1e-10, np.eye(4), np.eye(4), 1, True, (),
                      5e-5, 1.7e-4, 1.0, 4)  # fmt: skip
    path = tmp_path / "P.json"
    path.write_text(cal.to_json())
    return path


def _raised(argv: list[str]) -> BaseException:
    """What `h4 ARGV`'s command raises (main would print it as one line)."""
    from calib.cli.dispatch import build_parser

    args = build_parser().parse_args(argv)
    with pytest.raises(CalibError) as info:
        args.func(args)
    return info.value


@pytest.mark.parametrize("command", ["evaluate", "identifiability", "evaluate-kinematics"])
def test_a_folded_row_carries_its_file_row_and_pose(tmp_path, monkeypatch, command):
    """`h4 evaluate P.json D.csv` and `h4 identifiability D.csv` of a dataset whose third row
    is folded flat (found by the file's checks, or by the kinematics): the error names the
    file and its line (row 4: the header is line 1), and carries them as attributes (path,
    row, pose), as calib/errors.py promises, so that a caller does not parse them back out of
    the text. Catches a refusal built as text alone (it was: check_loop's error had no pose,
    no path, no row; evaluate's renamed one no path, no row) and `named` dropping the path.
    Oracle: the file written here, the line of its folded row."""
    from calib.errors import SingularConfigurationError

    data = _folded_dataset(tmp_path, fold=command != "evaluate-kinematics")
    if command == "evaluate-kinematics":  # found by the kinematics, past the file's checks
        from calib.fit import evaluation

        def singular(*args: Any, **kwargs: Any) -> None:
            raise SingularConfigurationError.at_pose(2, "folding flat (by the kinematics)")

        monkeypatch.setattr(evaluation, "predicted_errors", singular)
    if command.startswith("evaluate"):
        exc = _raised(["evaluate", str(_params(tmp_path)), str(data)])
    else:
        exc = _raised(["identifiability", str(data), "--model", "parallelogram"])
    assert isinstance(exc, SingularConfigurationError)
    assert str(exc).startswith(f"{data}: row 4"), str(exc)
    assert "folding flat" in exc.detail and not exc.detail.startswith(str(data))
    assert (exc.path, exc.row, exc.pose) == (str(data), 4, 2), vars(exc)


def test_named_keeps_the_file_and_row_it_had():
    """A chunk's error renamed by its row keeps the path, row and column it carried; given
    ones replace them. Catches `named` dropping any."""
    from calib.errors import SingularConfigurationError

    exc = SingularConfigurationError("pose 1: d", pose=1, detail="d", path="F.csv", row=3,
                                     column="q3_deg")  # fmt: skip
    again = exc.named("F.csv: row 3")
    assert str(again) == "F.csv: row 3: d"
    assert (again.path, again.row, again.column, again.pose) == ("F.csv", 3, "q3_deg", 1)
    other = exc.named("G.csv: row 9", path="G.csv", row=9)
    assert (other.path, other.row, other.detail) == ("G.csv", 9, "d")


def test_an_overlap_error_carries_the_output_as_its_path(tmp_path):
    """plan_outputs refusing an output that is an input spelt another way: the error's path
    is the output as given (what the user typed for it), `other` the input. Catches the two
    swapped. Oracle: the spellings passed here."""
    from calib.data.outputs import plan_outputs

    (tmp_path / "sub").mkdir()
    inp = tmp_path / "P.json"
    inp.write_text("{}")
    out = tmp_path / "sub" / ".." / "P.json"
    with pytest.raises(OutputOverlapError) as info:
        plan_outputs({"parameters": inp}, {"urdf": out})
    exc = info.value
    assert exc.path == str(out) == exc.output and exc.other == str(inp), vars(exc)
    assert (exc.output_role, exc.other_role) == ("urdf", "parameters")


@pytest.mark.parametrize(
    ("content", "detail"),
    [
        (b"x_mm;y_mm;z_mm\n1;2;3\n", "separator"),
        (b"q1_deg,x_mm,x_mm\n1,2,3\n", "duplicate column"),
        ("q1_deg,x_mm\n1,2\xe9\n".encode("latin-1"), "encoding"),
    ],
    ids=["separator", "duplicate", "encoding"],
)
def test_an_input_format_error_carries_what_is_wrong(tmp_path, content, detail):
    """A dataset with `;` separators, a header with a column twice, a Latin-1 byte: the
    InputFormatError's `detail` names which (the attribute a caller acts on), its path the
    file. Catches the detail lost. Oracle: the bytes written here."""
    from calib.data.dataset import read_dataset

    path = tmp_path / "D.csv"
    path.write_bytes(content)
    with pytest.raises(InputFormatError) as info:
        read_dataset(str(path))
    assert info.value.detail == detail and info.value.path == str(path), vars(info.value)


# --------------------------------------------------------------------------------- calib/blas


def _blas_threads() -> set[int]:
    """threadpoolctl's own report of the loaded BLAS libraries' thread counts."""
    return {
        lib["num_threads"] for lib in threadpoolctl.threadpool_info() if lib["user_api"] == "blas"
    }


def test_one_blas_thread_inside_and_the_previous_count_after():
    """With BLAS at two threads (as a user's numpy may be), `one_blas_thread` runs its block
    on one and gives the two back afterwards; `single_blas_thread` does the same around a
    function. Catches the limit never set (or set on the OpenMP libraries), the count not
    restored, the decorator without the block. Oracle: threadpoolctl's threadpool_info."""
    from calib.blas import one_blas_thread, single_blas_thread

    assert _blas_threads(), "no BLAS library loaded"
    with threadpoolctl.threadpool_limits(2, user_api="blas"):
        assert _blas_threads() == {2}
        with one_blas_thread():
            inside = _blas_threads()
        assert inside == {1}
        assert _blas_threads() == {2}  # restored
        seen = single_blas_thread(_blas_threads)()
        assert seen == {1} and _blas_threads() == {2}


# ------------------------------------------------------------------------------ testbed/cli.py


@pytest.fixture
def run_calls(monkeypatch: pytest.MonkeyPatch) -> list[dict[str, Any]]:
    """`h4 run`'s calls of run_experiment, recorded instead of run."""
    import testbed.experiments

    calls: list[dict[str, Any]] = []

    def record(name: str, **kwargs: Any) -> Path:
        calls.append({"name": name, **kwargs})
        return Path(kwargs["out"] or "runs/x")

    monkeypatch.setattr(testbed.experiments, "run_experiment", record)
    return calls


def test_run_passes_options_as_json_values_with_their_keys_stripped(run_calls, tmp_path):
    """`h4 run E --option robots=2 --option ' label = [1, 2]' --option what=abc --quick
    --robot abb_irb120`: the experiment gets robots 2 (a number), label [1, 2], what 'abc'
    (not JSON: the text), quick True and the robot. Catches values left as text, keys with
    their spaces, --quick or --robot dropped. Oracle: the command line written here."""
    r = h4_in_process("run", "table3", "--out", tmp_path / "r", "--seed", "4",
                      "--option", "robots=2", "--option", " label = [1, 2]",
                      "--option", "what=abc", "--quick", "--robot", "abb_irb120")  # fmt: skip
    assert r.returncode == 0, r.stderr
    [call] = run_calls
    assert call == {
        "name": "table3",
        "seed": 4,
        "out": str(tmp_path / "r"),
        "robots": 2,
        "label": [1, 2],
        "what": "abc",
        "quick": True,
        "robot": "abb_irb120",
    }
    assert type(call["robots"]) is int


def test_run_without_quick_or_robot_passes_neither(run_calls, tmp_path):
    """No --quick, no --robot: neither key reaches the experiment (its own defaults hold)."""
    assert h4_in_process("run", "table3", "--out", tmp_path / "r").returncode == 0
    [call] = run_calls
    assert "quick" not in call and "robot" not in call


@pytest.mark.parametrize("pair", ["robots", "=2", " =2"])
def test_an_option_without_key_or_value_is_one_line(run_calls, pair):
    """`--option robots` (no =VALUE), `--option =2`: exit 2, one line naming the pair and the
    form expected; nothing run. Catches a bare key taken as an empty value."""
    r = h4_in_process("run", "table3", "--option", pair)
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and repr(pair) in lines[0] and "KEY=VALUE" in lines[0], r.stderr
    assert run_calls == []


def test_run_list_names_each_experiments_options_and_the_paper_only_ones():
    """`h4 run --list`: a line per experiment, with its options and, for those that run the
    paper's Smart H4 only, that word. Catches either left out of the list. Oracle: the
    registry's declared options and paper_only flags (what the experiments accept)."""
    from testbed.experiments import EXPERIMENTS

    r = h4_in_process("run", "--list")
    assert r.returncode == 0, r.stderr
    lines = {ln.split()[0]: ln for ln in r.stdout.splitlines() if ln.strip()}
    assert set(lines) == set(EXPERIMENTS)
    assert any(e.paper_only for e in EXPERIMENTS.values())
    assert any(e.listed_options() for e in EXPERIMENTS.values())
    for name, exp in EXPERIMENTS.items():
        assert ("(the paper's Smart H4 only)" in lines[name]) == exp.paper_only, lines[name]
        for opt in exp.listed_options():
            assert opt in lines[name].split("[options: ", 1)[1], (name, opt)


# ------------------------------------------------------------------ testbed/simulate_options


def _simulate_parser() -> Any:
    import argparse

    from testbed import simulate_options

    p = argparse.ArgumentParser(prog="h4 simulate", exit_on_error=False)
    simulate_options.add_arguments(p)
    return p


def test_simulate_defaults_are_the_documented_ones():
    """`h4 simulate --out D.csv`: 90 configurations (its --help says so), reflectors' noise
    5 um per m and 10 % of the points out of sight (docs/interfaces.md says so), noise 0.05 mm
    and 0.01 deg (docs/calibrate.md's weights for simulated data). Catches a default changed
    without its documentation. Oracle: the help text and the docs, read here."""
    p = _simulate_parser()
    args = p.parse_args(["--out", "D.csv"])
    helps = {a.dest: a.help for a in p._actions}
    m = re.search(r"\(default (\d+)\)", helps["poses"])
    assert m and args.poses == int(m.group(1)) == 90
    interfaces = (REPO / "docs/interfaces.md").read_text()
    said = (
        r"U um per metre of distance, default 5\),\s+a fraction F of\s+"
        r"the points out of sight \(default 0\.1\)"
    )
    assert re.search(said, interfaces)
    assert (args.noise_ppm, args.missing) == (5.0, 0.1)
    assert "`--noise-mm 0.05 --noise-deg 0.01`" in (REPO / "docs/calibrate.md").read_text()
    assert (args.noise_mm, args.noise_deg) == (0.05, 0.01)


def test_simulate_takes_poses_or_joints_not_both(tmp_path):
    """--poses with --joints: refused by argparse (one of them would be ignored), exit 2."""
    r = h4_in_process("simulate", "--out", tmp_path / "D.csv", "--poses", "5",
                      "--joints", tmp_path / "J.csv")  # fmt: skip
    assert r.returncode == 2 and "not allowed with argument" in r.stderr, r.stderr
    assert not (tmp_path / "D.csv").exists()


@pytest.fixture(scope="module")
def simulated(tmp_path_factory) -> tuple[list[dict[str, str]], dict[str, Any]]:
    """`h4 simulate --poses 16 --no-gravity` with its defaults otherwise: the rows, the truth."""
    import csv

    out = tmp_path_factory.mktemp("sim") / "D.csv"
    r = h4_in_process("simulate", "--out", out, "--poses", "16", "--no-gravity")
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(out.open()))
    return rows, json.loads(out.with_suffix(".truth.json").read_text())


def test_simulate_holds_out_a_quarter_with_the_stated_noise(simulated):
    """The default split: a quarter of 16 configurations are split=validation (the share
    the option's help names for h4 evaluate --split validation); the default position noise
    is 0.05 mm per axis (the measured minus the true positions, in the tracker frame, have a
    standard deviation near it: 48 samples, so within 40 %). Catches a default of 0.2 or a
    noise in the wrong unit. Oracle: the file on disk and its truth.json."""
    rows, truth = simulated
    assert len(rows) == 16
    assert sum(r["split"] == "validation" for r in rows) == 4
    measured = np.array([[float(r[c]) for c in ("x_mm", "y_mm", "z_mm")] for r in rows])
    true = np.array(truth["true_poses"])[:, :3, 3] * 1e3
    sd = np.std(measured - true)
    assert 0.6 * 0.05 < sd < 1.4 * 0.05, sd


# ------------------------------------------------------- the palletizer's recording (table4)


def _palletizer_recording(folder: Path, with_errors: bool) -> tuple[Path, Any, dict[str, Any]]:
    """record_palletizer of 5 configurations of the IRB 460 (nominal, or with its seeded true
    errors) and made-up held-out errors per model, written to a .rrd: the file, the campaign,
    the results."""
    from calib.robot.description import load_robot
    from calib.robot.sampling import random_configurations
    from testbed.experiments.palletizer import MODELS, true_errors
    from testbed.experiments.palletizer_recording import record_palletizer
    from testbed.experiments.runner import RunContext
    from testbed.recording import RunRecording, release_recordings

    robot = load_robot("abb_irb460")
    rng = np.random.default_rng(3)
    errors = true_errors(robot, rng)
    if not with_errors:  # the robot as designed: every link and loop in one plane
        errors = dict.fromkeys(errors, 0.0)
    camp = SimpleNamespace(q=random_configurations(robot, 5, rng), errors=errors)
    res: dict[str, Any] = {"nominal": {"validation_true": {"position_mm": {"mean": 9.0}},
                                       "validation": {"position_mm": {"mean": 9.5}}}}  # fmt: skip
    for k, name in enumerate(MODELS):
        res[name] = {
            "validation_true": {"position_mm": {"mean": 0.1 * (k + 1)}},
            "validation": {"position_mm": {"mean": 0.1 * (k + 1) + 0.05}},
        }
    path = folder / "recording.rrd"
    rec = RunRecording("h4_review7_palletizer")  # as run_experiment's: its blueprint freed too
    rec.save(str(path))
    ctx = RunContext(name="table4", seed=0, out=folder, rec=rec, summary=["# s"])
    record_palletizer(ctx, robot, camp, res)
    rec.flush()
    rec.disconnect()
    del ctx, rec
    release_recordings()  # no rerun threads left to the tests after (test_run_threads)
    return path, camp, res


@pytest.fixture(scope="module")
def palletizer_rrd(tmp_path_factory) -> tuple[Path, Any, dict[str, Any]]:
    """The nominal IRB 460's recording (_palletizer_recording)."""
    return _palletizer_recording(tmp_path_factory.mktemp("pal"), with_errors=False)


def _rows(path: Path) -> dict[str, list[dict[str, Any]]]:
    """entity path -> its rows (component column -> value; `pose` where on that timeline)."""
    from rerun.chunk import RrdReader

    out: dict[str, list[dict[str, Any]]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if ":" in n or n == "pose"]
        for i in range(batch.num_rows):
            out.setdefault(chunk.entity_path, []).append(
                {n: batch.column(n)[i].as_py() for n in names}
            )
    return out


def _strip(row: dict[str, Any]) -> np.ndarray:
    return np.asarray(row["LineStrips3D:strips"][0], dtype=float)


def test_palletizer_recording_shows_each_pose_in_the_arm_plane_with_closed_loops(palletizer_rrd):
    """Per pose: the flange's path and each loop's polygon turned back by axis 1, so every
    point of a pose lies in the x-z plane through the base (y equal to a constant of the
    robot: a palletizer's links and loops are in one vertical plane through axis 1), each
    polygon closed (its last point its first), the flange positions those of the path's end.
    Catches the turn by +heading (the plane then turns with axis 1), a polygon left open,
    the flange of another link. Oracle: the twin's geometry, not the recording's code."""
    path, camp, _ = palletizer_rrd
    rows = _rows(path)
    flange = np.asarray(rows["/robot/flange_positions"][0]["Points3D:positions"], dtype=float)
    loop_paths = [p for p in rows if p.startswith("/robot/loops/")]
    import tomllib

    toml = tomllib.loads((REPO / "calib/robots/abb_irb460.toml").read_text())
    loops = ["parallelogram"] * ("parallelogram" in toml) + [lp["name"] for lp in toml["loops"]]
    assert sorted(loop_paths) == sorted(f"/robot/loops/{n}" for n in loops) and len(loops) == 3
    ys = []
    for i in range(len(camp.q)):
        [pth] = [r for r in rows["/robot/path"] if r["pose"] == i]
        strip = _strip(pth)
        ys.append(strip[:, 1])
        np.testing.assert_allclose(strip[-1], flange[i], atol=1e-6)
        for lp in loop_paths:
            [poly] = [r for r in rows[lp] if r["pose"] == i]
            pts = _strip(poly)
            np.testing.assert_allclose(pts[0], pts[-1], atol=1e-9)
            ys.append(pts[:, 1])
    ys = np.concatenate(ys)
    headings = np.degrees(camp.q[:, 0])
    assert np.ptp(headings) > 20  # axis 1 turns between the poses: a turn would show
    assert np.ptp(ys) < 1e-6, np.ptp(ys)  # float32 of metres


def test_palletizer_flange_positions_are_the_flanges_with_the_errors(tmp_path):
    """With the true errors (the flange frame is then 0.07 mm from the link before it, which
    the nominal robot has at the same point): the flange positions are the ends of the
    flange's path, pose by pose, and each loop's polygon is its 6 points (pivot, the ends of
    crank, coupler and lever, the upper arm's start, the pivot), its 4 joints apart. Catches
    the flange of the link before, a loop drawn without its lever. Oracle: the path drawn
    from the base's frame through every link (loop_polygons' docstring for the points)."""
    path, camp, _ = _palletizer_recording(tmp_path, with_errors=True)
    rows = _rows(path)
    flange = np.asarray(rows["/robot/flange_positions"][0]["Points3D:positions"], dtype=float)
    for i in range(len(camp.q)):
        [pth] = [r for r in rows["/robot/path"] if r["pose"] == i]
        np.testing.assert_allclose(_strip(pth)[-1], flange[i], atol=1e-6)
        for lp in [p for p in rows if p.startswith("/robot/loops/")]:
            [poly] = [r for r in rows[lp] if r["pose"] == i]
            pts = _strip(poly)
            assert pts.shape == (6, 3), (lp, pts.shape)
            sides = np.linalg.norm(np.diff(pts[:4], axis=0), axis=1)
            assert (sides > 0.01).all(), (lp, sides)


def test_palletizer_recording_bars_are_the_noise_free_held_out_errors(palletizer_rrd):
    """The held-out bars: one per calibrated model (not the nominal), the noise-free means,
    in the order the text beside them names. Catches the nominal among the bars, the noisy
    errors under a noise-free title. Oracle: the results given to the recording."""
    path, _, res = palletizer_rrd
    rows = _rows(path)
    bars = np.asarray(rows["/held_out_mm"][0]["BarChart:values"][0]["buffer"], dtype=float)
    models = [n for n in res if n != "nominal"]
    want = [res[n]["validation_true"]["position_mm"]["mean"] for n in models]
    np.testing.assert_allclose(bars, want)
    text = rows["/held_out_models"][0]["TextDocument:text"][0]
    assert re.findall(r"(\S+) \d\.\d{3}", text.split(": ", 1)[1]) == models, text


def test_palletizer_legend_names_each_loops_colour(palletizer_rrd):
    """The legend's colour word for each loop is the colour it is drawn in (its hue in that
    word's range). Catches the colours and the words out of step. Oracle: the RGB the viewer
    draws, read back."""
    path, _, _ = palletizer_rrd
    rows = _rows(path)
    legend = rows["/robot/legend"][0]["TextDocument:text"][0]
    import colorsys

    hues = {"yellow": (40, 70), "green": (90, 160), "blue": (190, 250), "purple": (260, 320)}
    named = re.findall(r"(blue|green|purple|yellow): loop ([^,\s]+)", legend)
    assert len(named) == 3, legend
    for word, name in named:
        rgba = int(rows[f"/robot/loops/{name}"][0]["LineStrips3D:colors"][0])
        rgb = [((rgba >> s) & 255) / 255 for s in (24, 16, 8)]
        hue = 360 * colorsys.rgb_to_hsv(*rgb)[0]
        assert hues[word][0] <= hue <= hues[word][1], (word, name, rgb, hue)
