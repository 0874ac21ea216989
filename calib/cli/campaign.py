"""A campaign folder that remembers its robot, and a command line whose help guides.

`h4 init --robot R [--model M] [--noise-mm S] [--noise-deg S]` writes `h4.toml` in the current
folder; every `h4` command run there (or given `--config FILE`) takes its `--robot`, `--model`,
`--noise-mm` and `--noise-deg` from it where the command line gives none. A flag given on the
command line wins. Each command that reads a robot says on stderr which one it used and why.

The mechanics are kept out of `calib.cli` (which only calls `install` on the parser it built
and `settle` on what the parser returned): each option a setting may fill gets a `Default`
sentinel as its default, so that after parsing an option the user gave is told from one left
at its default without re-reading argv; `settle` then puts the setting's value (or the
option's own default) in its place and records where each value came from.

`install` also makes every subcommand's help show its defaults (`GuidingFormatter`) and adds
the workflow and the exit statuses to `h4 --help`.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from calib.errors import CalibError

CONFIG_NAME = "h4.toml"
SETTINGS: dict[str, type] = {"robot": str, "model": str, "noise_mm": float, "noise_deg": float}
# Commands whose options a setting does not fill: the experiments (their --robot picks a
# testbed robot, not the campaign's), init itself, and options that only check a PARAMS.json
# against a value (compensate --model: a campaign may hold calibrations of several models).
NOT_FILLED = {"run": None, "sweep": None, "init": None, "describe": None, "view": None}
CHECK_ONLY = {("compensate", "model")}

WORKFLOW = """\
a calibration campaign, in order (h4 COMMAND --help for each):
  h4 init --robot R       this folder's robot, model and noise (h4.toml), used by every command
  h4 select CANDIDATES    which configurations to measure, from reachable ones
  h4 simulate             or measure: the tracker's CSV, one row per configuration (or per SMR)
  h4 check DATA.csv       what the file holds and identifies, every mistake with its row
  h4 calibrate DATA.csv   the fit: PARAMS.json, PARAMS.robot.toml, PARAMS.summary.md
  h4 evaluate, crossvalidate   how well it predicts configurations it was not fitted on
  h4 export, compensate, iso9283   use it: MJCF/URDF/table, corrected joints, ISO 9283
research on the MuJoCo testbed: h4 run --list, h4 sweep, h4 view

exit statuses:
  0    done, nothing to doubt
  2    refused: bad input, one line on stderr naming the file, row, column or key; nothing written
  3    done but doubtful: outputs written, each doubt a 'h4: warning: doubtful: ...' line
  130  interrupted

documentation: docs/ (make docs builds the site into site/), README.md"""


class Default:
    """An option's default, marked so that `settle` knows the user did not give the option.

    It prints as the value it stands for (the help's "(default: ...)"); `value` is the option's
    own default, `setting` the campaign's value when an h4.toml gives one (shown in the help)."""

    def __init__(
        self, value: Any, setting: Any = None, source: str = "", required: bool = False
    ) -> None:
        self.value = value
        self.setting = setting
        self.source = source
        self.required = required  # the option was required: settle refuses it left unset

    def __str__(self) -> str:
        if self.setting is not None:
            return f"{self.setting}, from {self.source}"
        return str(self.value)

    __repr__ = __str__


@dataclass
class Campaign:
    """The settings of an h4.toml (`path` None: there is none) and, after `settle`, where each
    filled option's value came from (dest -> 'flag', 'config' or 'default')."""

    path: Path | None = None
    values: dict[str, Any] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)

    def where(self) -> str:
        if self.path is None:
            return ""
        if self.path.resolve().parent == Path.cwd().resolve():
            return f"{CONFIG_NAME} in this folder"
        return str(self.path)


def read_settings(path: Path) -> dict[str, Any]:
    """The settings of an h4.toml, each checked for its type; an unknown key or a value of the
    wrong type is one line naming the file and the key."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise CalibError(f"{path}: {exc.strerror or exc}", path=str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise CalibError(f"{path}: not valid TOML: {exc}", path=str(path)) from None
    out: dict[str, Any] = {}
    for key, value in data.items():
        kind = SETTINGS.get(key)
        if kind is None:
            raise CalibError(
                f"{path}: unknown key {key!r} (an h4.toml holds {', '.join(SETTINGS)})",
                path=str(path), column=key,
            )  # fmt: skip
        if kind is float:
            number = isinstance(value, int | float) and not isinstance(value, bool)
            if not number or not math.isfinite(value) or value <= 0:
                raise CalibError(
                    f"{path}: {key} = {value!r} is not a positive number",
                    path=str(path), column=key,
                )  # fmt: skip
            value = float(value)
        elif not isinstance(value, str) or not value.strip():
            raise CalibError(f"{path}: {key} = {value!r} is not a name", path=str(path), column=key)
        out[key] = value
    return out


def find_campaign(argv: Sequence[str]) -> Campaign:
    """The campaign of a command line: `--config FILE` (`--config=FILE`) if given, else the
    h4.toml of the current folder if there is one (a missing --config file is an error)."""
    if list(argv[:1]) == ["init"]:
        return Campaign()  # init writes the settings (its --config is the file to write)
    given: str | None = None
    for i, arg in enumerate(argv):
        if arg == "--":
            break
        if arg == "--config" and i + 1 < len(argv):
            given = argv[i + 1]
        elif arg.startswith("--config="):
            given = arg.split("=", 1)[1]
    if given is not None:
        path = Path(given)
        if not path.is_file():
            raise CalibError(f"--config {given}: no such file", path=given)
    else:
        path = Path(CONFIG_NAME)
        if not path.is_file():
            return Campaign()
    return Campaign(path, read_settings(path))


class GuidingFormatter(argparse.HelpFormatter):
    """Help that states every option's default: '(default: X)' unless the help text already
    says what happens without the option (a 'default' in it) or there is nothing to state
    (a switch, an option whose absence the help explains)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if not action.option_strings or "%(default)" in text or "default" in text.lower():
            return text
        value = action.default.value if isinstance(action.default, Default) else action.default
        shown = action.default.setting if isinstance(action.default, Default) else None
        empty = isinstance(value, list | tuple) and not value  # an append option given no value
        if (value is None and shown is None) or value is False or value is argparse.SUPPRESS:
            return text
        if empty:
            return text
        return text + " (default: %(default)s)"


class _TopFormatter(argparse.RawDescriptionHelpFormatter):
    """`h4 --help`: the epilog (workflow, exit statuses) kept as written."""


def subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """The subcommand parsers of `parser` by name (aliases included once)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


class CampaignParser(argparse.ArgumentParser):
    """`h4`'s top-level parser: after parsing, `settle` fills the options left at their
    defaults from the campaign (`install` sets `campaign`; the subcommands' parsers, of the same
    class, have none and leave the namespace alone)."""

    campaign: Campaign | None = None

    def parse_known_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> tuple[argparse.Namespace, list[str]]:
        parsed, rest = super().parse_known_args(args, namespace)
        if self.campaign is not None:
            settle(parsed, self.campaign)
        return parsed, rest


def install(parser: argparse.ArgumentParser, campaign: Campaign) -> None:
    """Give every subcommand the guiding formatter and `--config`, mark the options a setting
    may fill (`Default`), and add the workflow and exit statuses to the top-level help."""
    if isinstance(parser, CampaignParser):
        parser.campaign = campaign
    parser.formatter_class = _TopFormatter
    parser.epilog = WORKFLOW + (f"\n\n{parser.epilog}" if parser.epilog else "")
    for name, sub in subcommands(parser).items():
        sub.formatter_class = GuidingFormatter
        if name in NOT_FILLED:
            continue
        marked = False
        for action in sub._actions:
            if action.dest in SETTINGS and (name, action.dest) not in CHECK_ONLY:
                setting = campaign.values.get(action.dest)
                action.default = Default(
                    action.default, setting, campaign.where(), required=action.required
                )
                action.required = False  # a setting may give it: settle checks it is given
                marked = True
        if marked and not any(a.dest == "config" for a in sub._actions):
            sub.add_argument(
                "--config",
                metavar="FILE",
                help=f"campaign settings (robot, model, noise; written by h4 init) "
                f"(default: ./{CONFIG_NAME} if there is one)",
            )


def settle(args: argparse.Namespace, campaign: Campaign) -> None:
    """Replace each `Default` left in `args` by the campaign's setting, else by the option's
    own default, recording where each came from; a required option neither given nor set is
    an error naming the setting that would give it; then say which robot is used and why."""
    command = getattr(args, "command", "")
    for dest in list(vars(args)):
        value = getattr(args, dest)
        if not isinstance(value, Default):
            if dest in SETTINGS:
                campaign.sources[dest] = "flag"
            continue
        if dest in campaign.values:
            setattr(args, dest, campaign.values[dest])
            campaign.sources[dest] = "config"
        elif value.required:
            flag = "--" + dest.replace("_", "-")
            raise CalibError(
                f"h4 {command}: {flag} is required (give it, or set {dest} in the campaign's "
                f"{CONFIG_NAME}: h4 init ... {flag} VALUE)"
            )
        else:
            setattr(args, dest, value.value)
            campaign.sources[dest] = "default"
    _say_robot(args, campaign)


def _say_robot(args: argparse.Namespace, campaign: Campaign) -> None:
    """One line on stderr when the robot comes from an h4.toml (before the command runs)."""
    if campaign.sources.get("robot") == "config":
        print(
            f"h4: robot {args.robot} (from {campaign.where()}; --robot overrides it)",
            file=sys.stderr,
        )


def say_default_robot(args: argparse.Namespace | None, campaign: Campaign | None) -> None:
    """After a command that ran on the default robot (no --robot, no h4.toml), one line on
    stderr saying so (after, so that a refusal stays one line)."""
    robot = getattr(args, "robot", None)
    if campaign is not None and campaign.sources.get("robot") == "default" and robot:
        print(
            f"h4: robot {robot} (the default: no --robot given and no {CONFIG_NAME} here; "
            "h4 init --robot NAME sets a campaign's robot)",
            file=sys.stderr,
        )


def write_settings(path: Path, values: dict[str, Any], force: bool) -> None:
    """Write an h4.toml (refusing to replace one unless `force`)."""
    if path.exists() and not force:
        raise CalibError(f"{path}: exists (h4 init --force replaces it)", path=str(path))
    lines = [
        "# h4 campaign settings: every h4 command run in this folder reads them",
        "# (a flag given on the command line overrides them; h4 init wrote this file)",
    ]
    for key, value in values.items():
        lines.append(f"{key} = {value!r}" if isinstance(value, float) else f'{key} = "{value}"')
    from calib.data.outputs import write_group

    write_group({path: "\n".join(lines) + "\n"})


def _init(args: argparse.Namespace) -> int:
    from calib.fit.models import canonical_name, make_model
    from calib.robot.description import load_robot

    robot = load_robot(args.robot)
    values: dict[str, Any] = {"robot": args.robot}
    if args.model is not None:
        make_model(args.model, robot)  # refuses a model the robot cannot take, by name
        values["model"] = canonical_name(args.model)
    for key in ("noise_mm", "noise_deg"):
        value = getattr(args, key)
        if value is not None:
            if not (math.isfinite(value) and value > 0):
                raise CalibError(f"--{key.replace('_', '-')} {value}: must be positive")
            values[key] = float(value)
    path = Path(args.config or CONFIG_NAME)
    write_settings(path, values, args.force)
    said = ", ".join(
        f"robot {v} ({robot.title})" if k == "robot" and robot.title != v else f"{k} {v}"
        for k, v in values.items()
    )
    print(f"wrote {path}: {said}; every h4 command in this folder now uses them")
    print(
        "next: measure (or h4 simulate --out data.csv), then h4 check data.csv, "
        "h4 calibrate data.csv --out params.json, h4 evaluate params.json data.csv"
    )
    return 0


def add_init(sub: Any) -> None:
    """`h4 init`: write a campaign folder's h4.toml."""
    p = sub.add_parser(
        "init",
        help="make this folder a campaign: h4.toml remembers the robot, model and noise",
        description="Write h4.toml in the current folder: every h4 command run there takes its "
        "--robot, --model, --noise-mm and --noise-deg from it (a flag overrides it).",
    )
    p.add_argument(
        "--robot", required=True, help="robot description: a name in calib/robots/ or a TOML"
    )
    p.add_argument("--model", help="model to fit (default: none set; give --model on each fit)")
    p.add_argument("--noise-mm", type=float, help="the tracker's position std (default: 0.05)")
    p.add_argument("--noise-deg", type=float, help="the tracker's orientation std (default: 0.01)")
    p.add_argument("--config", metavar="FILE", help=f"file to write (default: ./{CONFIG_NAME})")
    p.add_argument("--force", action="store_true", help="replace an existing file")
    p.set_defaults(func=_init)


# --- which robot a file's joint columns belong to -------------------------------------------


def _header(path: Path) -> list[str] | None:
    try:
        with path.open(encoding="utf-8-sig", newline="") as fh:
            return [c.strip() for c in next(csv.reader(fh), [])]
    except (OSError, UnicodeDecodeError, csv.Error):
        return None


def shipped_robots() -> dict[str, tuple[str, ...]]:
    """The joint names (without unit) of each robot in calib/robots/."""
    from calib.robot.description import load_robot

    out = {}
    for toml in sorted((Path(__file__).parent.parent / "robots").glob("*.toml")):
        try:
            out[toml.stem] = tuple(c.rsplit("_", 1)[0] for c in load_robot(toml.stem).joint_columns)
        except CalibError:
            continue
    return out


def misfits(path: str | Path, names: Sequence[str]) -> list[tuple[str, float]]:
    """The nominal misfit [mm] (after registering base and tool, as h4 check states it: the
    median, or a probe's mean position error) of each robot `names` on the file, smallest
    first; robots the file cannot be read as are left out."""
    import numpy as np

    from calib.fit.check import check_dataset
    from calib.robot.description import load_robot

    out = []
    for name in names:
        try:
            holds = check_dataset(str(path), load_robot(name), None).holds
        except (CalibError, ValueError, np.linalg.LinAlgError):
            continue
        value = holds.get("nominal_misfit_mm", {}).get("median")
        if value is None:  # a 6-DoF probe's file: the mean position error of the same fit
            value = holds.get("nominal_misfit", {}).get("position_mm", {}).get("mean")
        if value is not None and math.isfinite(value):
            out.append((name, float(value)))
    return sorted(out, key=lambda nv: nv[1])


def joint_hint(path: str | Path, robot: str | None) -> str | None:
    """When a CSV lacks the joint columns of `robot`: which shipped robots' joints it has (the
    --robot to pass), or that none has them; None when the file cannot be read or does have
    `robot`'s joints."""
    header = _header(Path(path))
    if header is None:
        return None
    names = {c.rsplit("_", 1)[0] for c in header if c.endswith(("_deg", "_rad"))}
    robots = shipped_robots()
    own = set(robots.get(robot or "", ()))
    if own and own <= names:
        return None
    fits = [name for name, joints in robots.items() if set(joints) <= names and name != robot]
    if not fits and len(own & names) >= len(own) / 2:
        return None  # most of the robot's joints are there: a column is missing, not a robot
    if fits:
        ranked = misfits(path, fits)
        if ranked:
            best, mm = ranked[0]
            nxt = f"; next {ranked[1][0]}, {ranked[1][1]:.4g} mm" if len(ranked) > 1 else ""
            return (
                f"its joint columns are those of {', '.join(fits)}, and the measurements fit "
                f"{best} best ({mm:.4g} mm after registration{nxt}): pass --robot {best} "
                f"(or h4 init --robot {best} once in the campaign folder)"
            )
        return (
            f"its joint columns are those of {', '.join(fits)}: pass --robot NAME "
            f"(or h4 init --robot NAME once in the campaign folder)"
        )
    return (
        "its joint columns fit no shipped robot: pass --robot my_arm.toml with a description "
        "of yours (docs/own-robot.md)"
    )


def explained(exc: CalibError, args: argparse.Namespace | None) -> str:
    """The one-line message of `exc`, with the --robot to pass when a data file lacks the
    robot's joint columns."""
    text = str(exc)
    if exc.column is None or not exc.column.endswith(("_deg", "_rad")) or exc.path is None:
        return text
    hint = joint_hint(exc.path, getattr(args, "robot", None))
    return f"{text}; {hint}" if hint else text


def hint_check(report: Any, path: str, robot: Any, name: str | None) -> None:
    """`h4 check`: after the robot's joint columns found missing, a finding naming the --robot
    to pass (calib.fit.check.Report, its findings calib.fit.target_files.Finding)."""
    from calib.fit.target_files import Finding

    joints = set(robot.joint_columns)
    if any(f.row is None and f.column in joints for f in report.findings):
        hint = joint_hint(path, name)
        if hint:
            report.findings.append(Finding(None, None, hint))
