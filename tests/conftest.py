from __future__ import annotations

import contextlib
import csv
import io
import math
import os
import signal
import subprocess
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

# One BLAS thread for the whole run and the `h4` subprocesses it starts (they inherit the
# environment): the matrices here are small, and with several processes on a 2-core machine
# multi-threaded BLAS spins (a test of 1.7 s took 90 s under a load of 7). Set before numpy
# loads its BLAS; threadpoolctl below covers a BLAS that was loaded earlier anyway.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np
import pytest
import threadpoolctl

from calib.fit.calibration import Calibration
from calib.fit.models import make_model
from calib.robot.description import Robot, load_robot
from calib.robot.sampling import random_configurations
from calib.robot.transforms import matrix_from_rotvec, transform_from_rt

threadpoolctl.threadpool_limits(1, user_api="blas")

# Every evaluation in the suite takes the numpy path, as a command on a small file and a Dask
# worker do (calib.robot.chain_batch.compiled); the compiled kernels are tested as such
# (the `compiled_path` fixture below, tests/test_fast_path.py, tests/test_kernels.py).


@pytest.fixture
def compiled_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """Evaluations on the compiled kernels for one test (calib.robot.chain_batch.use_kernels
    would turn them on for the rest of the process)."""
    import calib.robot.kernels  # noqa: F401
    from calib.robot import chain_batch

    monkeypatch.setattr(chain_batch, "compiled", lambda: True)


@pytest.fixture(scope="session")
def robot() -> Robot:
    return load_robot()


# Experiment runs that several test files read (each is tens of seconds): run once per test
# process. Their tests only read the run folder. Under pytest-xdist the files that share one
# are kept on one worker (XDIST_GROUPS below), so it runs once in the whole suite.
@pytest.fixture(scope="session")
def table4_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`h4 run table4` of seed 0 on the Smart H4 (test_experiments, test_recording)."""
    from testbed.experiments import run_experiment

    return run_experiment("table4", seed=0, out=tmp_path_factory.mktemp("t4") / "run")


@pytest.fixture(scope="session")
def compensation_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`h4 run compensation` of seed 0, as published (test_experiment_compensation,
    test_recording)."""
    from testbed.experiments import run_experiment

    return run_experiment("compensation", seed=0, out=tmp_path_factory.mktemp("cmp") / "run")


@pytest.fixture(scope="session")
def iso9283_seed2_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, dict]:
    """`h4 run iso9283` of seed 2 on the Smart H4 (the seed whose AP factors sit furthest
    below table4's, README): the run folder, and the results and recording arrays
    `iso9283.run` returned to it (test_iso9283's oracles, test_recording)."""
    from testbed.experiments import iso9283, run_experiment

    kept = []
    real = iso9283.run

    def keep(*args: Any, **kwargs: Any) -> tuple[dict, dict]:
        kept.append(real(*args, **kwargs))
        return kept[-1]

    patch = pytest.MonkeyPatch()
    patch.setattr(iso9283, "run", keep)
    try:
        out = run_experiment("iso9283", seed=2, out=tmp_path_factory.mktemp("iso") / "run")
    finally:
        patch.undo()
    [(results, arrays)] = kept
    return out, results, arrays


# pytest-xdist (`make pytest`: -n 2 --dist loadgroup --no-loadscope-reorder): a test file is
# one unit of work, run on one worker, so its module fixtures are made once; files that read
# one session fixture above are one unit, so it is made once. A long test of such a file that
# reads none of them is a unit of its own (OWN_UNIT), so that the two workers can share the
# group's work. The longest units start first (LONG_FIRST: xdist keeps this order only with
# --no-loadscope-reorder; by default it starts the units with the most tests first), so that
# neither worker is left with a long one at the end.
XDIST_GROUPS = {
    "test_experiments.py": "experiment runs",
    "test_recording.py": "experiment runs",
    "test_experiment_compensation.py": "experiment runs",
    "test_iso9283.py": "experiment runs",
    # the files that run the compiled kernels (the `compiled_path` fixture): on one worker, so
    # that from an empty numba cache (a fresh clone, CI, a `make mutate` copy) the kernels are
    # compiled once, not by both workers at once (about 8 s of CPU each)
    "test_fast_path.py": "compiled kernels",
    "test_fused.py": "compiled kernels",
    "test_kernels.py": "compiled kernels",
    "test_scale_fit.py": "compiled kernels",
    "test_chunk_glue.py": "compiled kernels",
}
OWN_UNIT = {  # (test file, test name) -> its unit: a run of its own, no session fixture
    (
        "test_iso9283.py",
        "test_experiment_on_the_irb120_recovers_the_simulated_repeatability",
    ): "iso9283 on the IRB 120",
}
LONG_FIRST = (  # the longest units of the profile of 2026-12-23 (pytest --durations=0)
    "test_real_campaigns.py",
    "experiment runs",
    "iso9283 on the IRB 120",
    "test_testbed_effects.py",
    "test_env.py",
    "test_residual.py",
    "test_real_fanuc.py",  # the FANUC walkthrough's leave-one-out runs, moved from below
    # the sweep files, moved from above test_env.py: their sweeps not about the process run
    # in it (tests/test_sweep.py's `h4_here`), about 25 s each since 2026-12-24, from 60 and 50
    "test_sweep.py",
    "test_sweep_trust.py",
    "test_crossvalidate.py",
    "test_chunked_fit.py",
    "test_view.py",
)


def pytest_configure(config: pytest.Config) -> None:
    """Refuse to run beside an h4.toml: every in-process `h4` command of the suite would read
    its robot, model and noise (calib.cli.campaign), and tests would fail or pass for it."""
    from calib.cli.campaign import CONFIG_NAME

    here = Path.cwd() / CONFIG_NAME
    if here.exists():
        raise pytest.UsageError(
            f"{here}: a campaign's settings, which the tests' h4 commands would read; "
            "run pytest from another folder or move the file"
        )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    def group(item: pytest.Item) -> str:
        name = item.path.name
        own = OWN_UNIT.get((name, getattr(item, "originalname", item.name)))
        return own or XDIST_GROUPS.get(name, name)

    rank = {name: i for i, name in enumerate(LONG_FIRST)}
    items.sort(key=lambda item: rank.get(group(item), len(rank)))  # stable: file order kept
    for item in items:
        item.add_marker(pytest.mark.xdist_group(group(item)))


def h4_in_process(*args: object, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """`h4 ARGS` run in this process (testbed.cli.main, the installed `h4`'s commands), as a
    subprocess.run would report it: the exit status, stdout and stderr. Saves the process's
    start-up (1.3 s quiet, several seconds loaded) for a test that is about a command, not
    about the process (a Ctrl-C, an import-time guard, the `h4` script itself keep a
    subprocess)."""
    from testbed.cli import main

    return in_process(main, ["h4", *map(str, args)], cwd)


def in_process(
    main: Callable[[list[str]], int | None], argv: list[str], cwd: Path | None = None
) -> subprocess.CompletedProcess[str]:
    """`main(argv[1:])` (a command's main) in this process, in folder `cwd`, as a
    subprocess.run would report it: argparse's exit is its status (its message on stderr); an
    exception main lets escape is status 1 with its traceback on stderr, as the process would
    print it."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.chdir(cwd or os.getcwd()):
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                status = main(argv[1:]) or 0
            except SystemExit as exc:  # argparse's refusals, --help, --version
                if isinstance(exc.code, str):
                    print(exc.code, file=err)
                status = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
            except Exception:
                traceback.print_exc(file=err)
                status = 1
    return subprocess.CompletedProcess(argv, status, out.getvalue(), err.getvalue())


def in_child_process(
    main: Callable[[list[str]], int | None],
    argv: list[str],
    cwd: Path | None = None,
    timeout: float = 60.0,
) -> subprocess.CompletedProcess[str]:
    """in_process in a forked child (everything already imported: no start-up), killed after
    `timeout` s: a command that never returns (or eats the memory) fails the test, status -9
    and "timed out" on stderr, instead of hanging the suite."""
    import multiprocessing
    import warnings

    ctx = multiprocessing.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    with warnings.catch_warnings():  # fork() of a process with threads (pytest-xdist's)
        warnings.simplefilter("ignore", DeprecationWarning)
        child = ctx.Process(target=lambda: send.send(in_process(main, argv, cwd)), daemon=True)
        child.start()
    try:
        if recv.poll(timeout):
            return recv.recv()
        return subprocess.CompletedProcess(argv, -9, "", f"timed out after {timeout} s\n")
    finally:
        child.kill()
        child.join()
        recv.close()
        send.close()


def random_q(robot: Robot, n: int, seed: int) -> np.ndarray:
    return random_configurations(robot, n, np.random.default_rng(seed))


def tracker_frame(
    rng: np.random.Generator, distance: tuple[float, float] = (3.0, 5.0)
) -> np.ndarray:
    """A tracker-from-base transform: 3-5 m away, turned any way."""
    axis = rng.normal(size=3)
    R = matrix_from_rotvec(axis / np.linalg.norm(axis) * rng.uniform(0, np.pi))
    direction = rng.normal(size=3)
    t = direction / np.linalg.norm(direction) * rng.uniform(*distance)
    return transform_from_rt(R, t)


def probe_frame(rng: np.random.Generator) -> np.ndarray:
    """A flange-from-probe transform: an L-bracket of 10-20 cm, turned a little."""
    R = matrix_from_rotvec(rng.normal(scale=0.3, size=3))
    t = np.array([rng.uniform(0.05, 0.15), rng.uniform(-0.05, 0.05), rng.uniform(0.1, 0.2)])
    return transform_from_rt(R, t)


def noisy_campaign(
    robot: Robot, model_name: str, n: int = 90, seed: int = 0, q_seed: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A kinematic truth of `model_name`'s structure with errors of +-1e-3 on every candidate,
    a tracker 3-5 m away, a probe bracket, and tracker noise 0.05 mm / 0.01 deg:
    (q (n, 6), true poses, measured poses)."""
    import math

    from calib.fit.models import make_model
    from calib.robot.kinematics import evaluate

    rng = np.random.default_rng(seed)
    s = make_model(model_name, robot).structure
    errors = {k: rng.uniform(-1e-3, 1e-3) for k in s.candidates}
    base_T, tool_T = tracker_frame(rng), probe_frame(rng)
    q = random_q(robot, n, q_seed)
    true = evaluate(s, q, errors, base_T=base_T, tool_T=tool_T).poses
    noisy = true.copy()
    noisy[:, :3, 3] += rng.normal(scale=0.05e-3, size=(n, 3))
    noise = matrix_from_rotvec(rng.normal(scale=math.radians(0.01), size=(n, 3)))
    noisy[:, :3, :3] = noise @ true[:, :3, :3]
    return q, true, noisy


def kinematic_truth(
    robot: Robot, name: str = "parallelogram+compliance", seed: int = 0
) -> Calibration:
    """A kinematic truth as a Calibration: the model with deviations of +-1e-3 on every
    parameter (compliance gains of Model 4's size, 1e-3 rad), a tracker 3-5 m away turned any
    way, a probe bracket; no covariance."""
    model = make_model(name, robot)
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1e-3, 1e-3, len(model.parameters))
    return Calibration(
        model, x, np.zeros((len(x), len(x))), tracker_frame(rng), probe_frame(rng),
        0, True, (), 5e-5, 1.7e-4, 1.0, 0,
    )  # fmt: skip


def write_csv(path: Path, header: list[str], rows: list[list[str]]) -> None:
    """A dataset written as a user's tool would (one header line, then the rows)."""
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def simulated_irb120_smrs(out: Path, *args: str) -> tuple[list[str], list[list[str]]]:
    """`h4 simulate --robot abb_irb120 --targets 3` of 30 configurations, every target seen,
    no validation split (plus `args`): the header and the rows."""
    from testbed.cli import main

    common = ["--poses", "30", "--validation-fraction", "0", "--missing", "0", *args]
    cmd = ["simulate", "--robot", "abb_irb120", "--targets", "3", "--out", str(out), *common]
    assert main(cmd) == 0
    with out.open() as fh:
        r = list(csv.reader(fh))
    return r[0], r[1:]


def seven_joint_arm() -> Robot:
    """A 7-axis arm (KUKA LBR iiwa-like DH, no loop), written inline."""
    from calib.robot.description import robot_from_dict

    links = []
    for i, (d, alpha) in enumerate(
        [(0.34, -90), (0.0, 90), (0.4, 90), (0.0, -90), (0.4, -90), (0.0, 90), (0.126, 0)]
    ):
        links.append({"name": str(i + 1), "joint": "actuated", "d_m": d, "alpha_deg": alpha})
    data = {
        "robot": {"name": "seven", "chain": [str(i) for i in range(1, 8)]},
        "links": links,
        "tool_frame": {"alpha_6_deg": -90.0, "alpha_deg": 90.0},
        "limits": {f"q{i}": [-160.0, 160.0] for i in range(1, 8)},
    }
    return robot_from_dict(data, "seven.toml")


# Rotations about the fixed x, y, z axes, written out by hand: an oracle outside
# calib.robot.transforms.
def rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def as_from_a_terminal() -> None:
    """A `preexec_fn` for the tests that send Ctrl-C to an h4 process: SIGINT as a terminal's
    process has it (default action, not blocked), whatever the test process passes on (an
    ignored or blocked SIGINT is inherited, and Python then never raises KeyboardInterrupt)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_SETMASK, [])
