"""The options of `h4 simulate` (testbed.simulate runs it), apart so that building `h4`'s parser
imports neither MuJoCo nor numpy (issue 29): the error presets' names, the later session's
mounting offsets and `add_arguments`.
"""

from __future__ import annotations

import argparse

PRESETS = ("realistic", "paper", "field")  # testbed.parameters.error_preset's names

# A later session (`h4 simulate --session 2`): the probe mounted again, moved by SESSION_MOUNT_MM
# and turned by SESSION_MOUNT_DEG (random directions; testbed.simulate applies them)
SESSION_MOUNT_MM = 3.0
SESSION_MOUNT_DEG = 0.5


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `h4 simulate` (interfaces.md, plus a few)."""
    parser.add_argument("--out", required=True, help="the dataset CSV to write (DATA.csv)")
    src = parser.add_mutually_exclusive_group()
    src.add_argument(
        "--poses",
        type=int,
        default=90,
        help="random configurations to measure: a row of the CSV each (with --targets, a row "
        "per reflector seen) (default 90)",
    )
    src.add_argument(
        "--joints",
        help="CSV with the robot's *_deg joint columns instead (its other columns, e.g. "
        "pose_id, are kept in the output)",
    )
    parser.add_argument(
        "--cycles",
        type=int,
        help="with --joints: command its rows again in each of N cycles (a cycle column "
        "1..N), e.g. an ISO 9283 test (h4 iso9283) (default: each row once)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of every random choice")
    parser.add_argument("--errors", help="JSON of true parameter errors (SI), else --preset")
    parser.add_argument(
        "--preset", choices=PRESETS, default="realistic", help="seeded error preset"
    )
    parser.add_argument("--no-gravity", action="store_true", help="no gravity, no deflection")
    parser.add_argument("--noise-mm", type=float, default=0.05, help="position noise, 1 sigma")
    parser.add_argument("--noise-deg", type=float, default=0.01, help="orientation noise")
    parser.add_argument("--outliers", type=float, default=0.0, help="fraction of outliers")
    parser.add_argument(
        "--payload-kg", type=float, help="probe and bracket mass (default: the robot's [testbed])"
    )
    parser.add_argument(
        "--robot",
        default="smart_h4",
        help="robot description: a name in calib/robots/ (smart_h4, abb_irb120, ...) or a TOML",
    )
    parser.add_argument(
        "--validation-fraction",
        type=float,
        default=0.25,
        help="share of the configurations marked split=validation: held out of h4 calibrate, "
        "for h4 evaluate --split validation (0: every configuration is fitted)",
    )
    parser.add_argument(
        "--targets",
        type=int,
        default=0,
        help="reflectors (SMRs) on a nest instead of the 6-DoF probe: 1 to 4, a row per point",
    )
    parser.add_argument(
        "--noise-ppm",
        type=float,
        default=5.0,
        help="with --targets: noise growing with distance, um per m (added to --noise-mm)",
    )
    parser.add_argument(
        "--missing",
        type=float,
        default=0.1,
        help="with --targets: fraction of points out of the tracker's sight",
    )
    parser.add_argument(
        "--probes",
        type=int,
        default=0,
        help="6-DoF probes measured beside the --targets reflectors (1 or 2; probe1 is the "
        "probe frame, probe2 a frame of its own on the bracket)",
    )
    parser.add_argument(
        "--session",
        type=int,
        default=1,
        help="1: the calibration's set-up; 2 and up: a later one of the same robot (same "
        f"--seed): the tracker elsewhere, the probe mounted again ({SESSION_MOUNT_MM:g} mm, "
        f"{SESSION_MOUNT_DEG:g} deg), another day's thermal growth, other configurations",
    )
