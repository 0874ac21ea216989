"""Tracebacks and messages of trust round 3 (issue 24 #12, #13): each mistake is one line and
exit 2; a Ctrl-C is exit 130 and "h4: interrupted", while `h4` starts too; an OSError names
its file; a target is named as the user wrote it."""

from __future__ import annotations

import errno
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from calib.data.dataset import atomic_write_text, read_dataset, write_dataset
from calib.errors import CalibError
from calib.robot.description import load_robot
from testbed.cli import main
from tests.conftest import as_from_a_terminal, noisy_campaign

REPO = Path(__file__).resolve().parents[1]
ROBOTS = REPO / "calib" / "robots"
H4 = Path(sys.executable).with_name("h4")


def _scaled(tmp_path: Path, value: str) -> Path:
    """abb_irb120.toml with every link length (d_m, a_m) set to `value`."""
    text = (ROBOTS / "abb_irb120.toml").read_text()
    text = re.sub(r"^(d_m|a_m) = [-0-9.e]+", lambda m: f"{m.group(1)} = {value}", text, flags=re.M)
    path = tmp_path / "robot.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(("value", "message"), [("1e300", "no robot's link is longer than 100 m"),
                                                ("1e-12", "no robot is that small")])  # fmt: skip
def test_absurd_link_lengths_are_one_line(tmp_path, capsys, robot, value, message):
    """Lengths of 1e300 m gave MuJoCo ValueErrors in simulate, 1e-12 m a math domain error in
    calibrate's plausibility checks. Both commands: exit 2, one line naming the file."""
    path = _scaled(tmp_path, value)
    q, _, noisy = noisy_campaign(robot, "serial", n=10)
    data = tmp_path / "D.csv"
    write_dataset(data, q, noisy, {}, columns=load_robot(ROBOTS / "abb_irb120.toml").joint_columns)
    for args in (["simulate", "--robot", str(path), "--out", str(tmp_path / "S.csv")],
                 ["calibrate", str(data), "--model", "serial", "--robot", str(path),
                  "--out", str(tmp_path / "P.json")]):  # fmt: skip
        assert main(args) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(path) in err[0] and message in err[0], err
    assert not (tmp_path / "S.csv").exists() and not (tmp_path / "P.json").exists()


class _FullDisk:
    """A file object whose writes fail as a full disk's do: an OSError with no file name."""

    def __init__(self, fd: int, *args: object, **kwargs: object) -> None:
        os.close(fd)

    def __enter__(self) -> _FullDisk:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def write(self, text: str) -> int:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_a_full_disk_names_the_file(tmp_path, capsys, monkeypatch, robot):
    """Issue 24 #13: a full disk said `h4: error: : No space left on device`. Now the output
    is named, and nothing of it (nor a temporary file) is left. Catches the empty name."""
    q, _, noisy = noisy_campaign(robot, "parallelogram", n=40)
    data = tmp_path / "D.csv"
    write_dataset(data, q, noisy, {})
    monkeypatch.setattr(os, "fdopen", _FullDisk)
    out = tmp_path / "P.json"
    assert main(["calibrate", str(data), "--model", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"h4: error: {out}: No space left on device"] or (
        len(err) == 1 and err[0].endswith(": No space left on device") and str(tmp_path) in err[0]
    ), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["D.csv"]
    with pytest.raises(OSError) as info:
        atomic_write_text(tmp_path / "x.json", "{}")
    assert info.value.filename == str(tmp_path / "x.json")


def test_a_target_is_named_as_written(tmp_path):
    """Issue 24 #13: an unseen target was named `np.str_('smr9')`. Catches a numpy string's
    repr in the message."""
    from calib.fit import crossvalidation

    cols = list(load_robot("smart_h4").joint_columns)
    lines = [",".join(["pose_id", "target", *cols, "x_mm", "y_mm", "z_mm"])]
    for k in range(4):
        for t in ("smr1", "smr2") + (("smr9",) if k == 0 else ()):
            q = [str(5.0 * k + j) for j in range(len(cols))]
            lines.append(",".join([f"k{k}", t, *q, "1000", "0", "500"]))
    path = tmp_path / "D.csv"
    path.write_text("\n".join(lines) + "\n")
    data = read_dataset(path, tuple(cols))
    with pytest.raises(CalibError) as info:
        crossvalidation.check_targets(data, crossvalidation.assign_folds(data, None))
    assert "target 'smr9' is measured only" in str(info.value), info.value
    assert "np.str_" not in str(info.value)


def _maps_numpy(pid: int) -> bool:
    try:
        return "_multiarray_umath" in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


def _interrupted(args: list[str], delay: float) -> tuple[int, str]:
    """`h4 ARGS` interrupted `delay` s after it has loaded numpy: past Python's own start-up
    (which h4 cannot guard), inside h4's (calib.cli imports no numpy, test_no_numpy_before_main).
    Fails if h4 had already ended when the signal was sent: that run would test nothing."""
    proc = subprocess.Popen([str(H4), *args], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                            text=True, start_new_session=True,
                            preexec_fn=as_from_a_terminal)  # fmt: skip
    deadline = time.monotonic() + 60
    while not _maps_numpy(proc.pid) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    time.sleep(delay)
    ended_before = proc.poll() is not None
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group
    _, err = proc.communicate(timeout=120)
    assert not ended_before, (f"h4 {' '.join(args)} ended before the signal at {delay} s", err)
    return proc.returncode, err


def _long_check_file(tmp_path: Path, copies: int) -> Path:
    """rows50.csv repeated `copies` times under new pose ids: an `h4 check` that runs seconds
    past numpy, so the signal lands inside h4 on a fast machine too (50 rows ran ~0.5 s past
    numpy, and a CI run finished before the 0.2 s signal)."""
    header, *rows = (REPO / "tests" / "data" / "chunked" / "rows50.csv").read_text().splitlines()
    out = [header]
    for k in range(copies):
        for i, row in enumerate(rows):
            out.append(f"{k * len(rows) + i}," + row.split(",", 1)[1])
    path = tmp_path / "long.csv"
    path.write_text("\n".join(out) + "\n")
    return path


@pytest.mark.slow
def test_ctrl_c_while_h4_starts_is_one_line(tmp_path):
    """Issue 24 #12: a Ctrl-C while `h4` builds its parser and imports its plugins (outside
    main's try) printed a traceback. At several moments of the start-up, from the first
    import of numpy on (the plugins' imports and the parser's building follow): exit 130 and
    "h4: interrupted" alone. Catches the parser or the plugins built outside the try, and an
    `import calib.cli` heavy enough to be interrupted before main."""
    # 20,000 rows: `h4 check` runs ~2.5 s past numpy here (a missing file, as before the lazy
    # start-up, is refused before the signal lands)
    rows = _long_check_file(tmp_path, copies=400)
    for delay in (0.0, 0.05, 0.1, 0.2):
        code, err = _interrupted(["check", str(rows)], delay)
        assert "Traceback" not in err, err
        assert code == 130 and err.strip() == "h4: interrupted", (delay, code, err)


SWALLOWED = """
import sys, time, weakref
from calib.entry import guard_interrupts, main
if sys.argv[1] == "entry":  # h4's entry point installs the guard
    sys.argv = ["h4", "--version"]
    try:
        main()
    except SystemExit:  # --version's
        pass
else:
    guard_interrupts()
class Object:
    pass
kept = Object()
def callback(ref):
    raise KeyboardInterrupt if sys.argv[1] != "other" else ValueError("other")
ref = weakref.ref(kept, callback)
try:
    del kept  # the callback runs here: Python prints its exception and goes on
    t0 = time.monotonic()
    while time.monotonic() - t0 < 10:
        pass
    print("went on")
except KeyboardInterrupt:
    print("interrupted")
"""


@pytest.mark.parametrize(
    ("how", "expected"), [("guard", "interrupted"), ("entry", "interrupted"), ("other", "went on")]
)
def test_a_ctrl_c_python_swallows_is_raised_again(how, expected):
    """A Ctrl-C handled while a weakref callback runs (importlib's module locks have one, and
    the signal of test_ctrl_c_while_h4_starts_is_one_line once landed in it under load) was
    "Exception ignored" on stderr, and h4 went on to the end. With calib.entry's guard (which
    h4's entry point installs) it is raised again in the main thread: "interrupted" within
    the 10 s busy loop, nothing printed. Any other exception of a callback is reported as
    Python does and the program goes on. Catches the guard not installed by the entry point,
    an interrupt re-raised inside the hook (swallowed again), and a guard that eats every
    unraisable exception."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    res = subprocess.run([sys.executable, "-c", SWALLOWED, how], capture_output=True, text=True,
                         timeout=60, cwd=REPO, env=env, preexec_fn=as_from_a_terminal)  # fmt: skip
    assert res.stdout.splitlines()[-1:] == [expected], (res.stdout, res.stderr)
    if how == "other":
        assert "Exception ignored in" in res.stderr and "ValueError: other" in res.stderr
    else:
        assert "KeyboardInterrupt" not in res.stderr, res.stderr


@pytest.mark.parametrize("stage", ["find_campaign", "installed_plugins", "build_parser"])
def test_ctrl_c_while_the_parser_is_built_is_one_line(monkeypatch, capsys, stage):
    """Issue 24 #12, deterministic: a KeyboardInterrupt while main reads h4.toml, imports the
    plugins or builds the parser (since the lazy start-up of issue 29 these happen before
    numpy loads, earlier than test_ctrl_c_while_h4_starts_is_one_line can send its signal):
    exit 130 and "h4: interrupted" alone. Catches any of them moved outside main's try."""
    from calib.cli import dispatch

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    target = dispatch.campaign if stage == "find_campaign" else dispatch
    monkeypatch.setattr(target, stage, interrupted)
    try:
        code = dispatch.main(["check", "none.csv"])
    except KeyboardInterrupt:  # escaped main: the user would see a traceback
        pytest.fail(f"a Ctrl-C in {stage} escaped h4's main")
    assert code == 130
    assert capsys.readouterr().err == "h4: interrupted\n"


def test_the_entry_point_guards_its_import(monkeypatch, capsys):
    """calib.entry.main: a KeyboardInterrupt while importing calib.cli is exit 130, one line."""
    import builtins

    from calib import entry

    real = builtins.__import__

    def interrupted(name, *args, **kwargs):
        if name == "calib.cli":
            raise KeyboardInterrupt
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", interrupted)
    assert entry.main() == 130
    assert capsys.readouterr().err == "h4: interrupted\n"


@pytest.mark.slow
def test_an_interrupted_cluster_silences_dasks_loggers():
    """Issue 24 #12, deterministic (the nannies' tracebacks of the subprocess test below appear
    only when their close races the cancelled tasks, which a quiet machine may not show): a
    KeyboardInterrupt inside the local cluster's `connect` leaves distributed's, tornado's and
    asyncio's loggers above CRITICAL, so the closing cluster logs nothing. Catches the
    silencing left out, or done only on a clean exit."""
    import io
    import logging

    from testbed.sweep import connect

    names = ("distributed", "tornado", "asyncio")
    before = {n: logging.getLogger(n).level for n in names}
    try:
        with pytest.raises(KeyboardInterrupt), connect(None, 1, 30.0, io.StringIO()):
            raise KeyboardInterrupt
        assert all(logging.getLogger(n).level > logging.CRITICAL for n in names)
    finally:
        for n, level in before.items():
            logging.getLogger(n).setLevel(level)


@pytest.mark.slow
def test_ctrl_c_on_a_sweep_prints_no_worker_traceback(tmp_path):
    """Issue 24 #12: a Ctrl-C on a sweep printed two workers' tracebacks (their nannies
    closing under cancelled tasks) before "h4: interrupted". Sent once a task runs: exit
    130, the sweep's own lines only, "h4: interrupted" last."""
    from tests.test_sweep import PROBE

    out = tmp_path / "sweep"
    args = ["sweep", "sweep-probe", "--seeds", "0-9", "--option", "sleep_s=6",
            "--workers", "2", "--out", str(out)]  # fmt: skip
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-c", PROBE, *args], cwd=REPO, env=env,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=as_from_a_terminal)  # fmt: skip
    deadline = time.monotonic() + 240
    started = False
    while not started and proc.poll() is None and time.monotonic() < deadline:
        started = bool(list(out.glob("runs/default/.seed-*")))
        time.sleep(0.1)
    time.sleep(1.0)
    running = proc.poll() is None
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    # the precondition (as _interrupted's): the signal came while a task ran (6 s each)
    assert started and running, ("the sweep was not interrupted while a task ran", err)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "ERROR" not in err, err
    lines = err.strip().splitlines()
    assert lines[-1] == "h4: interrupted", err
    assert all(ln.startswith(("[sweep]", "h4:")) for ln in lines), err


def test_no_numpy_before_main():
    """`import calib.cli` (what the h4 script does before main) imports no numpy: a Ctrl-C
    there would be a traceback outside main's try."""
    code = "import sys, calib.cli; print('numpy' in sys.modules)"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.stdout.strip() == "False", res.stderr
    assert np is not None
