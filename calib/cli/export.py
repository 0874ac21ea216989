"""`h4 export`: a calibration as URDF or a correction table (plugins add formats, e.g. MJCF)."""

from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path
from typing import Any

from calib.cli.common import Exporter, _check_robot, _robot_input
from calib.errors import CalibError


def _export(args: argparse.Namespace, formats: dict[str, Exporter]) -> None:
    from calib.data.outputs import plan_outputs
    from calib.fit.calibration import load_calibration

    exporter = formats.get(args.format)
    if exporter is None:
        raise CalibError(
            f"--format {args.format} needs the MuJoCo testbed, which cannot be imported here"
        )
    plan = plan_outputs(
        {"parameters": args.params, "robot description": _robot_input(args.robot)},
        exporter.outputs(Path(args.out)),
    )
    cal = load_calibration(args.params)
    _check_robot(args, cal)
    corrected = cal.correction is not None
    if corrected:
        from dataclasses import replace

        cal = replace(cal, correction=None)
    texts = exporter.texts(cal, args.out, args.params)
    if corrected:
        texts = {role: _without_correction(role, t, plan[role]) for role, t in texts.items()}
    plan.write(texts)  # all or none
    written = ", ".join(str(plan[role]) for role in texts)
    print(f"{cal.model.name} of {cal.model.robot.name}: wrote {written}")
    if corrected:
        print(
            f"h4: warning: {args.params}'s residual correction (+residual) cannot be written to "
            f"a controller: {args.format} has the model's parameters alone",
            file=sys.stderr,
        )


def _without_correction(role: str, text: str, path: Path) -> str:
    """An export's text with the plain statement that the residual correction is not in it
    (markdown: a paragraph; XML: a comment after the declaration; TOML: comment lines)."""
    from calib.use.export import CORRECTION_NOT_EXPORTED

    if path.suffix == ".md":
        return text.rstrip() + "\n\n" + CORRECTION_NOT_EXPORTED.replace("\n", " ") + "\n"
    if path.suffix in (".urdf", ".xml"):
        note = "<!-- " + CORRECTION_NOT_EXPORTED.replace("--", "-") + " -->\n"
        if text.startswith("<?xml"):
            head, _, rest = text.partition("\n")
            return head + "\n" + note + rest
        return note + text
    if path.suffix == ".toml":
        return "".join(f"# {line}\n" for line in CORRECTION_NOT_EXPORTED.splitlines()) + text
    return text  # a CSV table: its .md says it


def _urdf_texts(cal: Any, out: str, source: str) -> dict[str, str]:
    from calib.use.urdf import urdf_text

    return {"urdf": urdf_text(cal, source=source)}


def _table_texts(cal: Any, out: str, source: str) -> dict[str, str]:
    from calib.use import export

    return {
        "table": export.parameter_table_csv(cal),
        "table text": export.parameter_table_markdown(cal),
    }


EXPORTERS = {
    "urdf": Exporter(lambda out: {"urdf": out}, _urdf_texts),
    "table": Exporter(
        lambda out: {"table": out.with_suffix(".csv"), "table text": out.with_suffix(".md")},
        _table_texts,
    ),
}


def _add_export(sub: Any, formats: dict[str, Exporter]) -> None:
    p = sub.add_parser("export", help="the calibrated robot as MJCF, URDF or a parameter table")
    p.add_argument("params", help="PARAMS.json of h4 calibrate")
    p.add_argument(
        "--format",
        required=True,
        choices=["mjcf", "urdf", "table"],
        help="mjcf: a MuJoCo twin (and scene.xml); urdf: a serial chain for ROS; table: the "
        "parameters per link as CSV and Markdown, for a controller (docs/export.md says which "
        "model goes where)",
    )
    p.add_argument("--out", required=True, help="file to write (table: FILE.csv and FILE.md)")
    p.add_argument("--robot", default=None, help="refuse a PARAMS.json of another robot")
    p.set_defaults(func=functools.partial(_export, formats=formats))
