"""`--frame` (h4 compensate, evaluate, iso9283): one list of the frames and their meanings
(calib.use.frames), read by each command's help and refusal and by the library's transform
(calib.use.compensation.targets_in_tracker); each command checks the frame once, before it
reads anything, and data_in_tracker does not check it again."""

from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from calib.cli import common as cli_common
from calib.cli import main
from calib.data.dataset import Dataset
from calib.errors import CalibError
from calib.use.compensation import targets_in_tracker
from calib.use.frames import FRAMES

ROOT = Path(__file__).resolve().parent.parent
COMMANDS = {  # the command, its positional files (none exists: nothing may be read)
    "compensate": ("nope/PARAMS.json", "nope/TARGETS.csv", "--out", "nope/JOINTS.csv"),
    "evaluate": ("nope/PARAMS.json", "nope/DATA.csv"),
    "iso9283": ("nope/CYCLES.csv", "nope/PARAMS.json"),
}
REFUSAL = (
    "h4: error: --frame 'flange': not a target frame; give tracker (the measurement frame, the "
    "default) or base (the robot base frame of PARAMS.json's base_T)\n"
)  # as tests/test_compensation.py and test_iso9283.py read it, and docs/compensate.md says


def _flat(text: str) -> str:
    return " ".join(text.split())


def test_the_frames_are_the_documented_ones_in_every_commands_help(capsys):
    """docs/interfaces.md gives each of the three commands `[--frame tracker|base]`: those are
    the list's frames, in order, and each command's --help offers them (`{tracker,base}`)
    with each frame's meaning from the list. Catches a frame added to the list but not to the
    reference (or the reverse) and a command whose help is written apart from the list."""
    reference = (ROOT / "docs" / "interfaces.md").read_text()
    for command in COMMANDS:
        documented = re.findall(rf"h4 {command} [^`]*\[--frame ([a-z|]+)\]", reference)
        assert documented and {tuple(d.split("|")) for d in documented} == {tuple(FRAMES)}, (
            command,
            documented,
        )
        with pytest.raises(SystemExit) as stop:
            main([command, "--help"])
        assert stop.value.code == 0
        help_text = _flat(capsys.readouterr().out)
        assert "--frame {tracker,base}" in help_text, command
        for name, (meaning, _) in FRAMES.items():
            assert _flat(f"{name}, {meaning}") in help_text, (command, name)


@pytest.mark.parametrize("command", COMMANDS)
def test_each_command_refuses_another_frame_before_it_reads_anything(command, capsys):
    """An unknown --frame: exit 2 and the one refusal line naming each frame and what it is,
    although none of the files exists (the frame is checked first, by the command itself:
    data_in_tracker no longer checks it again). Catches a command whose own check is left
    out (its files' error instead, or the library's `target frame ...` after reading)."""
    assert main([command, *COMMANDS[command], "--frame", "flange"]) == 2
    assert capsys.readouterr().err == REFUSAL


def test_the_library_transforms_exactly_the_listed_frames():
    """targets_in_tracker: tracker as given, base as base_T times the pose (numpy here, by
    hand); a frame not in the list refused naming the list. Catches the library's frames
    drifting from the command line's."""
    rng = np.random.default_rng(3)
    base_T = np.eye(4)
    base_T[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    base_T[:3, 3] = [0.4, -1.2, 0.3]
    targets = np.tile(np.eye(4), (3, 1, 1))
    targets[:, :3, 3] = rng.normal(size=(3, 3))
    cal = SimpleNamespace(base_T=base_T)
    expected = {"tracker": targets, "base": np.einsum("ij,njk->nik", base_T, targets)}
    assert set(FRAMES) == set(expected)
    for name in FRAMES:
        np.testing.assert_allclose(targets_in_tracker(cal, targets, name), expected[name])
    with pytest.raises(CalibError, match=r"target frame 'flange': not one of tracker, base$"):
        targets_in_tracker(cal, targets, "flange")


def test_data_in_tracker_moves_the_poses_and_does_not_check_the_frame_again(monkeypatch):
    """The command has checked the frame (check_frame); data_in_tracker only moves the poses:
    positions by base_T, orientations by its rotation where a row has one, the identity kept
    where it has none (by hand). Catches the duplicate check coming back (the check made
    to fail here) and orientation-less rows given base_T's rotation."""

    def checked_again(frame: str) -> None:
        raise AssertionError(f"the frame {frame!r} checked again")

    monkeypatch.setattr(cli_common, "check_frame", checked_again)
    base_T = np.eye(4)
    base_T[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]  # 90 deg about z
    base_T[:3, 3] = [1.0, 2.0, 3.0]
    rotations = np.tile(np.eye(3), (2, 1, 1))
    data = Dataset(
        q=np.zeros((2, 6)),
        positions=np.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0]]),
        rotations=rotations,
        has_orientation=np.array([True, False]),
    )
    cal = SimpleNamespace(base_T=base_T)
    assert cli_common.data_in_tracker(cal, data, "tracker") is data
    moved = cli_common.data_in_tracker(cal, data, "base")
    np.testing.assert_allclose(moved.positions, [[1.0, 2.1, 3.0], [0.8, 2.0, 3.0]], atol=1e-15)
    np.testing.assert_allclose(moved.rotations[0], base_T[:3, :3])
    np.testing.assert_allclose(moved.rotations[1], np.eye(3))
