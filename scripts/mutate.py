"""Mutation check: plausible mistakes a user would meet, each of which the suite must catch.

`make mutate` (or `python scripts/mutate.py`) copies the repository (tracked and untracked,
not ignored files: the working tree as it is, never modified) into a scratch folder per
mutation, applies the mutation there (exact text replaced by other text, then any command it
needs, such as regenerating the MJCF), runs the tests listed for it, and reports:

- KILLED: the tests failed, as they must;
- SURVIVED: the tests passed on the mutated code: a gap in the suite;
- STALE: the text to replace is no longer in the file (or not exactly once): the code moved
  on and the mutation must be rewritten to it;
- ERROR: the tests could not run (a collection error, a timeout, a failing command).

Anything but KILLED for every mutation makes the run fail (exit status 1). First, unless
--no-baseline, the tests of the selected mutations run once on an unmutated copy: they must
pass there, or a KILLED would mean nothing.

Each mutation runs only the test files that concern it, so the whole list takes a few minutes.
Usage: python scripts/mutate.py [--list | --stale] [-k SUBSTRING[,SUBSTRING...]] [-j JOBS]
[--no-baseline]
[--keep]; --stale only checks, in a second, that every mutation still applies to the code.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TIMEOUT = 900  # [s] per mutation's test run


@dataclass(frozen=True)
class Edit:
    """Replace `old` (which must occur exactly once in `path`) by `new`."""

    path: str
    old: str
    new: str


@dataclass(frozen=True)
class Mutation:
    name: str
    mistake: str  # what a user would meet
    edits: tuple[Edit, ...]
    tests: tuple[str, ...]  # pytest arguments: files, node ids, -k expressions
    after: tuple[tuple[str, ...], ...] = field(default=())  # commands; "{python}" is replaced


PY = "{python}"
GLUE = "tests/test_chunk_glue.py"
PASS = "tests/test_pass_evaluator.py"
IO = "tests/test_palletizer_io.py"
R4 = "tests/test_review4.py"  # review 4's tests, run first
R5 = "tests/test_review5.py"  # review 5's tests, run first
R6 = "tests/test_review6.py"  # review 6's tests, run first
R7 = "tests/test_review7.py"  # review 7's tests, run first
R8 = "tests/test_review8.py"  # review 8's tests, run first
R9 = "tests/test_review9.py"  # review 9's tests, run first
ROBUST_T = ("tests/test_robust.py", "tests/test_rejection_scale.py")
IDENT_T = ("tests/test_identifiability.py", "tests/test_robots.py")
TARGETS_T = ("tests/test_targets.py", "tests/test_targets_probes.py")
DESC_T = ("tests/test_description_trust.py", "tests/test_robots.py", "tests/test_robots_user.py")
FITDS_T = ("tests/test_fit_defaults.py", "tests/test_fit_options.py")
CV_T = ("tests/test_crossvalidate.py",)
BOUND_T = ("tests/test_design_bound.py",)
CLI_IDENT_T = (
    "tests/test_identifiability.py",
    "tests/test_targets.py::test_identifiability_counts_the_target_offsets",
)
ISO_T = ("tests/test_iso9283.py", "-m", "not slow")
TABLE4_T = ("tests/test_review6.py",)
POSE_T = (
    "tests/test_env.py::test_k_to_reach_interpolates_and_needs_to_stay_below",
    "tests/test_first_hour.py::test_pose_selection_means_skip_empty_columns_without_a_warning",
)
PALLET_T = ("tests/test_palletizer_experiments.py",)
COMP_T = ("tests/test_experiment_compensation.py", "tests/test_palletizer_experiments.py")
OUT_T = ("tests/test_atomic_groups.py", "tests/test_cli_trust.py")
TARGETS_EXPERIMENT = (
    "tests/test_targets.py::test_experiment_targets_three_smrs_reach_the_probe_within_1_3x"
)
UNMODELLED_EXPERIMENT = "tests/test_testbed_effects.py::test_unmodelled_experiment_rows"
URDF_TESTS = ("tests/test_export.py", "tests/test_export_twins.py", "-k", "urdf")
RESIDUAL_EXPORT = (  # review 7: the exports of a +residual calibration say what they leave out
    "tests/test_residual.py::test_a_corrected_urdf_says_so_and_stays_xml",
    "tests/test_residual.py::test_a_corrected_toml_export_keeps_the_note_in_comments",
    "tests/test_residual.py::test_exports_say_the_correction_is_not_in_them",
)
EQ_TESTS = ("tests/test_testbed_gravity.py", "tests/test_testbed_closure.py")
ENV_TESTS = ("tests/test_env_robots.py", "tests/test_env.py")
EXPORT_TESTS = ("tests/test_export.py", "tests/test_export_twins.py")
WORKSPACE_TESTS = ("tests/test_testbed_simulate.py", "tests/test_testbed_closure.py")
PROVENANCE_TESTS = ("tests/test_cli.py", "-m", "not slow")
PREFERENCE_TESTS = ("tests/test_robots.py", "tests/test_identifiability.py")
# the tests of the issue-25 mutations in testbed/effects*.py, calib/fit/check.py and
# calib/robot/describe.py
# (the new tests first: pytest -x stops at the first failure, so a kill is quick)
EFFECTS_TESTS = (
    "tests/test_effects_meaning.py",
    "tests/test_testbed_effects.py",
    "tests/test_testbed_effects_serial.py",
)
CHECK_TESTS = (
    "tests/test_check_findings.py",
    "tests/test_cli_split.py",
    "tests/test_targets.py",
    "tests/test_targets_probes.py",
    "tests/test_ur10e.py",
    "tests/test_real_fanuc.py",
)
# the sweep's forked workers, read on the workers (issue 29)
WORKERS_TEST = (
    "tests/test_sweep_workers.py::test_local_workers_start_forked_with_the_experiment_imported"
)
# the interrupted-sweep test times a signal against the tasks: on a loaded machine it can
# fail unmutated, so the sweep mutations are judged without it
SWEEP_TESTS = ("tests/test_sweep_meaning.py", "tests/test_sweep.py", "-k", "not interrupted")
DESCRIBE_TESTS = ("tests/test_describe_meaning.py", "tests/test_describe.py", "-m", "not slow")
# review 10's mutations: the existing tests of each module (and tests/test_review10.py first
# where they let a mutation survive)
R10 = "tests/test_review10.py"
TRANS_T = ("tests/test_frame_properties.py", "tests/test_kinematics.py")
FOURBAR_T = ("tests/test_oracles.py", "tests/test_spatial_branch.py")
GRAV_T = ("tests/test_gravity_model.py", "tests/test_serial_gravity.py")
CRIT_T = ("tests/test_selection.py", "tests/test_design_bound.py")
TSEL_T = ("tests/test_targets.py",)
STRUCT_T = ("tests/test_model_options.py", "tests/test_oracles.py")
COMP_UNIT_T = ("tests/test_compensation_refusals.py", "tests/test_compensation.py")
DL_T = ("tests/test_palletizer.py",)
CV_UNIT_T = ("tests/test_crossvalidate.py",)
DISPATCH_T = ("tests/test_cli_mistakes.py",)
DESCRIBE_T = DESCRIBE_TESTS
JOURNAL_T = ("tests/test_atomic_groups.py",)
IDENT_UNIT_T = ("tests/test_identify.py", "tests/test_fit_setup.py")

MUTATIONS: tuple[Mutation, ...] = (
    # --- the nine of issue 12 -----------------------------------------------------------------
    Mutation(
        "covariance-without-variance-factor",
        "PARAMS.json's std and summary.md ignore how well the model fits (issue 12, item 1)",
        (
            Edit(
                "calib/fit/gauss_newton.py",
                "    cov = variance_factor * _inverse(A, chol) / np.outer(norms, norms)",
                "    cov = _inverse(A, chol) / np.outer(norms, norms)",
            ),
        ),
        ("tests/test_reported_std.py",),
    ),
    Mutation(
        "export-serial-forearm-theta",
        "Model 1's exported description loses the forearm's share of theta_2 (item 2)",
        (Edit("calib/use/export.py", "            add(forearm, kind, v)", "            pass"),),
        (
            "tests/test_export_every_model.py",
            "tests/test_compensation.py::test_calibrated_description_is_a_new_nominal",
        ),
    ),
    Mutation(
        "compensation-accepts-singular-configurations",
        "joints at a singular arm configuration go to the robot (item 3)",
        (Edit("calib/use/joint_solve.py", "MAX_CONDITION = 1e7 ", "MAX_CONDITION = 1e300 "),),
        (
            "tests/test_compensation_refusals.py::"
            "test_a_target_where_the_position_jacobian_is_singular_is_refused",
        ),
    ),
    Mutation(
        "equilibrium-cross-product-swapped",
        "the testbed's equilibrium takes b x a for a x b in the closure's Jacobian",
        (
            Edit(
                "testbed/equilibrium.py",
                "    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]",
                "    out[:, 0] = a[:, 2] * b[:, 1] - a[:, 1] * b[:, 2]",
            ),
        ),
        ("tests/test_testbed_closure.py",),
    ),
    Mutation(
        "compensation-ignores-loop-angle-limits",
        "JOINTS.csv gets joints outside the loop's limits (item 4)",
        (
            Edit(
                "calib/use/joint_solve.py",
                "    if not glo - 1e-9 <= gamma <= ghi + 1e-9:",
                "    if False:",
            ),
        ),
        ("tests/test_compensation_refusals.py",),
    ),
    Mutation(
        "joint-jacobian-without-deflection-derivative",
        "compensation's Newton uses a Jacobian without d(deflection)/dq (item 5)",
        (
            Edit(
                "calib/use/joint_solve.py",
                "dC[:, li, :] += ((dd[0::2] - dd[1::2]) / (2 * h)).T",
                "dC[:, li, :] += 0.0 * ((dd[0::2] - dd[1::2]) / (2 * h)).T",
            ),
        ),
        ("tests/test_compensation_refusals.py",),
    ),
    Mutation(
        "joint-jacobian-deflection-copies-misread",
        "the displaced copies of q read back as joint-major where they are copy-major: each "
        "joint's deflection derivative taken from another joint's copies",
        (
            Edit(
                "calib/use/joint_solve.py",
                "dd = np.asarray(d[cl.name]).reshape(2 * nj, n)",
                "dd = np.asarray(d[cl.name]).reshape(n, 2 * nj).T",
            ),
        ),
        ("tests/test_compensation_refusals.py",),
    ),
    Mutation(
        "joint-jacobian-refusal-names-a-copy",
        "a closure refused at a displaced copy of q names the copy's row of the batch, not the "
        "pose: the joint solve drops another pose or fails with an IndexError",
        (
            Edit(
                "calib/use/joint_solve.py",
                "raise exc.shifted(-(exc.pose - exc.pose % n)) from None",
                "raise exc",
            ),
        ),
        ("tests/test_compensation_refusals.py",),
    ),
    Mutation(
        "joint-solve-trial-refused-with-its-jacobian",
        "a trial step whose Jacobian the closure refuses (at a displaced copy) is refused as a "
        "step, though its poses close: the solve stalls where it used to step",
        (
            Edit(
                "calib/use/joint_solve.py",
                "    rest = np.flatnonzero(~has_J)",
                "    rest = np.flatnonzero(~has_J & False)",
            ),
        ),
        ("tests/test_compensation_refusals.py",),
    ),
    Mutation(
        "joint-solve-held-jacobian-kept-after-a-step",
        "an accepted step evaluated without its Jacobian keeps the start's poses and Jacobian "
        "as held: the next iteration judges the old joints",
        (
            Edit(
                "calib/use/joint_solve.py",
                "        st.held[acc] = False",
                "        st.held[acc] = st.held[acc]",
            ),
        ),
        ("tests/test_compensation_refusals.py",),
    ),
    Mutation(
        "joint-solve-held-poses-of-the-start",
        "an accepted trial's Jacobian held with the poses of the joints it left: the next "
        "iteration's residual and errors are the old ones",
        (
            Edit(
                "calib/use/joint_solve.py",
                "_hold(st, rows[took], tp[took], tJ[took])",
                "_hold(st, rows[took], st.held_poses[rows[took]], tJ[took])",
            ),
        ),
        ("tests/test_compensation_refusals.py", "tests/test_compensation.py"),
    ),
    # --- compensation (issue 23, and issue 25 items 4-6) --------------------------------------
    Mutation(
        "compensation-largest-jump-unwrapped",
        "a 179 -> -179 deg move reported as 358 deg (issue 25, item 4)",
        (
            Edit(
                "calib/use/compensation.py",
                "    return float(np.max(np.abs(wrap_angle(np.diff(q[k], axis=0)))))",
                "    return float(np.max(np.abs(np.diff(q[k], axis=0))))",
            ),
        ),
        (
            "tests/test_compensation.py::"
            "test_h4_compensate_program_across_180_reports_the_true_largest_jump",
        ),
    ),
    Mutation(
        "seed-joints-base-rotation-untransposed",
        "last-resort seeds point the waist wrong under a rotated base (issue 25, item 5)",
        (
            Edit(
                "calib/use/compensation.py",
                "    p = targets[:, :3, 3] @ inv[:3, :3].T + inv[:3, 3]",
                "    p = targets[:, :3, 3] @ inv[:3, :3] + inv[:3, 3]",
            ),
        ),
        ("tests/test_compensation_starts.py",),
    ),
    Mutation(
        "compensation-position-tol-loose",
        "solutions 1000x less exact than documented (issue 25, item 6)",
        (
            Edit(
                "calib/use/joint_solve.py",
                "POSITION_TOL = 1e-10  # [m]",
                "POSITION_TOL = 1e-7  # [m]",
            ),
            Edit(
                "tests/test_compensation_starts.py",
                "    assert POSITION_TOL == 1e-10\n",
                "",
            ),
        ),
        ("tests/test_compensation_starts.py::test_the_position_is_exact_to_position_tol",),
    ),
    Mutation(
        "compensation-only-from-the-nominal-solution",
        "a target the nominal solve misses is skipped though the given joints reach it (#23)",
        (
            Edit(
                "calib/use/compensation.py",
                "    def open_rows() -> np.ndarray:\n        return np.flatnonzero(",
                "    def open_rows() -> np.ndarray:\n        return np.flatnonzero(False & ",
            ),
        ),
        (
            "tests/test_compensation_oracle.py::"
            "test_every_target_scipy_reaches_is_compensated_model_2",
            "tests/test_compensation.py::test_bad_targets_are_named_and_the_others_solved",
        ),
    ),
    Mutation(
        "compensation-one-stall-called-out-of-reach",
        "a target one start fails to reach is said to be out of reach (issue 23)",
        (
            Edit(
                "calib/use/compensation.py",
                "        len(attempts) >= 2\n        and all(a.stalled",
                "        len(attempts) >= 1\n        and all(a.stalled",
            ),
        ),
        ("tests/test_compensation_starts.py",),
    ),
    Mutation(
        "compensate-program-mode-by-itself",
        "every campaign file whose pose_id counts up is treated as a program (issue 23)",
        (
            Edit(
                "calib/cli/compensate.py",
                "    program = bool(args.program)\n",
                '    program = bool(args.program) or _ordered(targets.extra.get("pose_id"))\n',
            ),
        ),
        ("tests/test_compensation.py::test_h4_compensate_program_reports_jumps_and_gaps",),
    ),
    Mutation(
        "detmax-never-exchanges",
        "`h4 select` returns the greedy set, DETMAX never improves it (item 6)",
        (
            Edit(
                "calib/design/selection.py",
                "        if new > best + tolerance * max(abs(best), 1.0) and",
                "        if False and new > best + tolerance * max(abs(best), 1.0) and",
            ),
            # as the docstring says: the reported greedy score without the ridge
            Edit(
                "calib/design/selection.py",
                "    greedy_score = best\n",
                "    greedy_score = score(cands, design.chosen, criterion)\n",
            ),
        ),
        ("tests/test_search_beats_greedy.py",),
    ),
    Mutation(
        "greedy-policy-picks-at-random",
        "the gymnasium GreedyPolicy takes a random candidate (item 7)",
        (
            Edit(
                "testbed/env.py",
                "        return e.action_of_q(q[int(np.argmax(e.expected_rewards_at(q)))])",
                "        return e.action_of_q(q[int(self.rng.integers(len(q)))])",
            ),
        ),
        ("tests/test_search_beats_greedy.py",),
    ),
    Mutation(
        "spatial-closure-without-branch-guard",
        "the spatial closure may converge on the other assembly of the loop (item 8)",
        (
            Edit(
                "calib/robot/four_bar.py",
                "    bad = ~(res < tol) | (np.abs(th[:, 0] - th_cp) > 0.2)",
                "    bad = ~(res < tol)",
            ),
        ),
        ("tests/test_spatial_branch.py",),
    ),
    Mutation(
        "table1-alpha4-with-xml-regenerated",
        "Table I's alpha_4 -60 -> -61 deg, MJCF regenerated as the docs say (item 9)",
        (Edit("calib/robots/smart_h4.toml", "alpha_deg = -60.0", "alpha_deg = -61.0"),),
        ("tests/test_oracles.py",),
        after=((PY, "-m", "testbed.model"),),
    ),
    # --- more found while writing the tests ---------------------------------------------------
    Mutation(
        "lm-accepts-a-costlier-step",
        "the fit's Levenberg-Marquardt takes a step that raised the cost (issue 13: the one loop)",
        (
            Edit(
                "calib/fit/gauss_newton.py",
                "        if trial is not None and trial.rho > 0.0:",
                "        if trial is not None and trial.rho > -10.0:",
            ),
        ),
        ("tests/test_fit_options.py", "tests/test_solver.py"),
    ),
    Mutation(
        "variance-factor-over-rows",
        "the a-posteriori variance factor divides by the rows, not the degrees of freedom",
        (
            Edit(
                "calib/fit/gauss_newton.py",
                "    dof = max(rows - len(norms), 1)",
                "    dof = max(rows, 1)",
            ),
        ),
        ("tests/test_reported_std.py",),
    ),
    Mutation(
        "std-is-a-variance",
        "PARAMS.json's std without the square root",
        (
            Edit(
                "calib/fit/calibration.py",
                "np.sqrt(np.diag(self.cov)).tolist()",
                "np.diag(self.cov).tolist()",
            ),
        ),
        ("tests/test_reported_std.py",),
    ),
    Mutation(
        "summary-std-in-si",
        "summary.md prints the std in m and rad under a mm / deg heading",
        (Edit("calib/use/export.py", "{std[name] * k:.4f}", "{std[name]:.4f}"),),
        ("tests/test_reported_std.py",),
    ),
    Mutation(
        "eq7-beta-before-alpha",
        "Eq. 7 with Rot(y, beta) before Rot(x, alpha), in calib and so in the testbed",
        (
            Edit(
                "calib/robot/transforms.py",
                "M = rot_x(alpha) @ rot_y(beta)",
                "M = rot_y(beta) @ rot_x(alpha)",
            ),
        ),
        ("tests/test_oracles.py",),
    ),
    Mutation(
        "testbed-base-a-b-swapped",
        "the testbed's base offsets a_0 and b_0 exchanged (its truth is then not Eq. 21)",
        (
            Edit(
                "testbed/model.py",
                'B[:3, 3] = [e.get("a_0", 0.0), e.get("b_0", 0.0), 0.0]',
                'B[:3, 3] = [e.get("b_0", 0.0), e.get("a_0", 0.0), 0.0]',
            ),
        ),
        ("tests/test_oracles.py",),
    ),
    Mutation(
        "compliance-g1-of-the-wrong-angle",
        "Model 4's G1 term as the sine of theta_2 (measured from the other axis)",
        (
            Edit(
                "calib/robot/structure.py",
                'ComplianceTerm("G1", upper.name, "cos", cu, ou),\n'
                '            ComplianceTerm("G2", crank.name',
                'ComplianceTerm("G1", upper.name, "sin", cu, ou),\n'
                '            ComplianceTerm("G2", crank.name',
            ),
        ),
        ("tests/test_oracles.py",),
    ),
    Mutation(
        "closure-other-branch",
        "the planar four-bar on the crossed assembly instead of the parallelogram",
        (
            Edit(
                "calib/robot/four_bar.py",
                "    branch = -np.sign(np.sin(gamma))",
                "    branch = np.sign(np.sin(gamma))",
            ),
        ),
        ("tests/test_oracles.py",),
    ),
    Mutation(
        "compensation-ignores-joint-limits",
        "JOINTS.csv gets a joint beyond its limit",
        (
            Edit(
                "calib/use/joint_solve.py",
                "        if not lo - 1e-9 <= q[j] <= hi + 1e-9:",
                "        if False:",
            ),
        ),
        ("tests/test_compensation.py::test_bad_targets_are_named_and_the_others_solved",),
    ),
    Mutation(
        "o1-without-row-normalisation",
        "the observability index O1 not divided by sqrt(rows)",
        (
            Edit(
                "calib/fit/identifiability.py",
                "np.exp(np.mean(np.log(np.maximum(s, 1e-300)))) / math.sqrt(m))",
                "np.exp(np.mean(np.log(np.maximum(s, 1e-300)))))",
            ),
        ),
        ("tests/test_identifiability.py::test_condition_number_is_moderate",),
    ),
    Mutation(
        "per-row-sigma-ignored",
        "the fit weights every row by the campaign's median sigma instead of its own (issue 14)",
        (
            Edit(
                "calib/fit/targets.py",
                "    w = 1.0 / rows.sigma\n",
                "    w = 1.0 / np.median(rows.sigma, axis=0)\n",
            ),
        ),
        ("tests/test_targets.py",),
    ),
    Mutation(
        "variance-factor-never-doubtful",
        "a fit whose residuals are far above the stated noise is presented as good (issue 10)",
        (
            Edit(
                "calib/fit/plausibility.py",
                "    if cal.variance_factor > max_variance_factor:",
                "    if False and cal.variance_factor > max_variance_factor:",
            ),
        ),
        ("tests/test_cli_mistakes.py",),
    ),
    Mutation(
        "output-group-without-restore",
        "a failed group write leaves a half-replaced output instead of restoring it (issue 10)",
        (
            Edit(
                "calib/data/outputs.py",
                "                os.replace(backups.pop(path), path)",
                "                backups.pop(path)",
            ),
        ),
        ("tests/test_cli_mistakes.py", "tests/test_export.py"),
    ),
    Mutation(
        "joint-rule-without-turns",
        "joint values a whole turn outside their limits are refused, not taken inside (issue 10)",
        (
            Edit(
                "calib/fit/plausibility.py",
                "    return np.where(inside, q, q + k * TURN), ok",
                "    return q, inside",
            ),
        ),
        ("tests/test_cli_mistakes.py",),
    ),
    Mutation(
        "units-check-off",
        "positions in metres or inches under x_mm columns are fitted instead of refused (issue 10)",
        (
            Edit(
                "calib/fit/plausibility.py",
                "    if SCALE_RANGE[0] <= ratio <= SCALE_RANGE[1]:\n        return ratio",
                "    if True:\n        return ratio",
            ),
        ),
        ("tests/test_cli_mistakes.py", "tests/test_targets.py"),
    ),
    Mutation(
        "calibration-payload-ignored",
        "h4 compensate --payload-kg starts from no payload instead of the one PARAMS.json records",
        (
            Edit(
                "calib/cli/compensate.py",
                "    return recorded, True\n",
                "    return Payload(0.0), True\n",
            ),
        ),
        ("tests/test_payload_sources.py",),
    ),
    Mutation(
        "stiffness-of-the-wrong-joint",
        "each loop joint takes the description's stiffness of the other one",
        (
            Edit(
                "calib/cli/compensate.py",
                "    described = {j: k for j, k in robot.joint_stiffness().items() if j in joints}",
                "    k_ = robot.joint_stiffness()\n"
                "    described = dict(zip(joints, reversed([k_[j] for j in joints if j in k_])))",
            ),
        ),
        ("tests/test_payload_sources.py",),
    ),
    Mutation(
        "stiffness-override-not-applied",
        "--joint-stiffness loses to the robot description's stiffness",
        (
            Edit(
                "calib/cli/compensate.py",
                "    stiffness = {**described, **given}",
                "    stiffness = {**given, **described}",
            ),
        ),
        ("tests/test_payload_sources.py",),
    ),
    Mutation(
        "probe-rotation-jacobian-negated",
        "a further 6-DoF probe's rotation column with the wrong sign (exp(-d) for exp(d))",
        (
            Edit(
                "calib/fit/targets.py",
                "            J[sel, :3, col] = Jl[sel, :, c]",
                "            J[sel, :3, col] = -Jl[sel, :, c]",
            ),
        ),
        ("tests/test_targets_probes.py",),
    ),
    Mutation(
        "joint-map-coupling-negated",
        "a joint map's coupling coefficient subtracted instead of added (FANUC's J2/J3)",
        (
            Edit(
                "calib/robot/description.py",
                "            c[self.joint_index(joint)] += k",
                "            c[self.joint_index(joint)] -= k",
            ),
        ),
        ("tests/test_robots_user.py", "tests/test_robots.py"),
    ),
    Mutation(
        "convention-check-never-fires",
        "the wrong-joint-map check compares against a misfit no dataset reaches",
        (
            Edit(
                "calib/fit/plausibility.py",
                "CONVENTION_MISFIT = 0.025  #",
                "CONVENTION_MISFIT = 25.0  #",
            ),
        ),
        ("tests/test_robots_user.py",),
    ),
    # --- h4 describe ----------------------------------------------------------------------------
    Mutation(
        "describe-axis-unsigned",
        "a URDF axis along -y or -z taken as +y / +z: the chain angles turn the wrong way",
        (
            Edit(
                "calib/robot/describe.py",
                "F[:3, :3] @ j.axis) for F, j in zip(frames",
                "F[:3, :3] @ np.abs(j.axis)) for F, j in zip(frames",
            ),
        ),
        ("tests/test_describe.py", "-m", "not slow"),
    ),
    Mutation(
        "describe-hayati-beta-negated",
        "nearly parallel axes described with beta of the wrong sign",
        (
            Edit(
                "calib/robot/describe.py",
                "        beta = math.asin(max(-1.0, min(1.0, float(v[0]))))",
                "        beta = -math.asin(max(-1.0, min(1.0, float(v[0]))))",
            ),
        ),
        ("tests/test_describe.py", "-m", "not slow"),
    ),
    Mutation(
        "describe-check-never-fails",
        "h4 describe --check passes a description that misses the URDF",
        (
            Edit(
                "calib/robot/describe.py",
                "TOLERANCE_M = 1e-9  #",
                "TOLERANCE_M = 1e9  #",
            ),
        ),
        ("tests/test_describe.py", "-m", "not slow"),
    ),
    # --- found on real data (docs/real-data/) -------------------------------------------------
    Mutation(
        "convention-check-one-offset-for-a-nest",
        "a forgotten FANUC J2/J3 coupling on a 3-SMR campaign passes and fits to garbage",
        (
            Edit(
                "calib/fit/plausibility.py",
                "check_joint_convention(model, data.q, flange, data.positions, where, names)",
                "check_joint_convention(model, data.q, flange, data.positions, where, None)",
            ),
        ),
        ("tests/test_real_fanuc.py",),
    ),
    Mutation(
        "serial-compliance-forearm-always-summed",
        "Model 3's forearm term follows theta_2 + theta_3 on a chain whose elbow axis is reversed",
        (
            Edit(
                "calib/robot/structure.py",
                "        turn = _axis_direction(s_cl.link)",
                "        turn = 1.0",
            ),
        ),
        ("tests/test_real_fanuc.py",),
    ),
    Mutation(
        "angle-convention-never-named",
        "quaternions made from roll-pitch-yaw by the wrong convention are fitted, not refused",
        (
            Edit(
                "calib/fit/plausibility.py",
                '    if fit <= ROTATION_MISFIT_DEG:\n        misfit[f"{made} -> {meant}"] = fit',
                '    if False:\n        misfit[f"{made} -> {meant}"] = fit',
            ),
        ),
        ("tests/test_ur10e.py",),
    ),
    Mutation(
        "identifiability-at-the-flange",
        "h4 identifiability analyses a measured file at identity frames, not at its probe",
        (
            Edit(
                "calib/cli/identifiability.py",
                "                    base_T=base_T, tool_T=tool_T,",
                "",
            ),
        ),
        ("tests/test_ur10e.py", "tests/test_cli.py"),
    ),
    Mutation(
        "expected-std-without-column-scale",
        "h4 identifiability's least-determined stds are those of the scaled columns",
        (
            Edit(
                "calib/fit/identifiability.py",
                "np.sqrt(np.sum((Vt / s[:, None]) ** 2, axis=0)) / norms",
                "np.sqrt(np.sum((Vt / s[:, None]) ** 2, axis=0))",
            ),
        ),
        ("tests/test_real_fanuc.py",),
    ),
    # --- h4 crossvalidate ----------------------------------------------------------------------
    Mutation(
        "crossvalidate-baseline-on-every-row",
        "the nominal baseline registered on the held-out rows too: it looks better than it is",
        (
            Edit(
                "calib/fit/crossvalidation.py",
                "nominal = registered_nominal_dataset(model, train, options)",
                "nominal = registered_nominal_dataset(model, data, options)",
            ),
        ),
        ("tests/test_crossvalidate.py",),
    ),
    Mutation(
        "crossvalidate-default-fit-options",
        "h4 crossvalidate fits with the default noise, not calibrate's --noise-mm/--noise-deg",
        (
            Edit(
                "calib/fit/crossvalidation.py",
                "cal, found = calibrate_dataset(model, train, replace(options, start=start), "
                "bounds)",
                "cal, found = calibrate_dataset(model, train, replace(FitOptions(), start=start), "
                "bounds)",
            ),
        ),
        ("tests/test_crossvalidate.py",),
    ),
    Mutation(
        "crossvalidate-folds-by-row",
        "the SMR rows of one configuration dealt into different folds",
        (
            Edit(
                "calib/fit/crossvalidation.py",
                "    return fold_of_configuration[of_row]",
                "    return np.arange(len(of_row)) % n_folds",
            ),
        ),
        ("tests/test_crossvalidate.py",),
    ),
    Mutation(
        "crossvalidate-unseen-target-predicted",
        "a held-out target no training row measured is not refused",
        (
            Edit(
                "calib/fit/crossvalidation.py",
                "        seen = set(names[folds != f].tolist())",
                "        seen = set(names.tolist())",
            ),
        ),
        ("tests/test_crossvalidate.py",),
    ),
    Mutation(
        "error-rpy-in-the-probe-frame",
        "h4 evaluate's error_rpy_deg turns the error into the probe's frame, not the tracker's",
        (
            Edit(
                "calib/fit/evaluation.py",
                "    erpy = np.abs(rpy_from_matrix(dR))",
                "    erpy = np.abs(rpy_from_matrix(np.swapaxes(predicted[has_rot, :3, :3], -1, -2)"
                " @ rotations[has_rot]))",
            ),
        ),
        ("tests/test_evaluation_orientation.py",),
    ),
    # --- model choice and serial+gravity (issue 31, items 2 and 3) ----------------------------
    Mutation(
        "serial-gravity-torque-sign",
        "serial+gravity deflects every joint against gravity (the torque's sign flipped)",
        (
            Edit(
                "calib/robot/gravity.py",
                "            Y[:, j] = -(_cross(z, F[:, :3, 3] - P[:, :3, 3]) @ upv)",
                "            Y[:, j] = _cross(z, F[:, :3, 3] - P[:, :3, 3]) @ upv",
            ),
            Edit(
                "calib/robot/gravity.py",
                '            Y[:, j] = -np.einsum("ni,ni->n", '
                'F[:, :3, "xyz".index(c.component[1])],',
                '            Y[:, j] = np.einsum("ni,ni->n", '
                'F[:, :3, "xyz".index(c.component[1])],',
            ),
        ),
        ("tests/test_serial_gravity.py::test_torques_are_mujocos_gravity_forces",),
    ),
    Mutation(
        "serial-gravity-lever-from-the-base",
        "serial+gravity measures a mass's lever from the base's origin, not the joint's axis",
        (
            Edit(
                "calib/robot/gravity.py",
                "            Y[:, j] = -(_cross(z, F[:, :3, 3] - P[:, :3, 3]) @ upv)",
                "            Y[:, j] = -(_cross(z, F[:, :3, 3]) @ upv)",
            ),
        ),
        ("tests/test_serial_gravity.py::test_torques_are_mujocos_gravity_forces",),
    ),
    Mutation(
        "serial-gravity-bodies-before-the-joint",
        "serial+gravity counts the masses before a joint in its torque",
        (
            Edit(
                "calib/robot/gravity.py",
                "        if order.index(c.frame) < order.index(c.joint):",
                "        if order.index(c.frame) < order.index(c.joint) - 1:",
            ),
        ),
        ("tests/test_serial_gravity.py::test_torques_are_mujocos_gravity_forces",),
    ),
    Mutation(
        "serial-gravity-wrist-left-out",
        "serial+gravity deflects the shoulder and elbow only (the wrist's joints stay rigid)",
        (
            Edit(
                "calib/robot/gravity.py",
                '    return _selected_model(robot, frames, frames, "serial")',
                '    return _selected_model(robot, frames, frames[:3], "serial")',
            ),
        ),
        (
            "tests/test_serial_gravity.py::test_recovers_the_twins_statics_from_exact_data",
            "tests/test_serial_gravity.py::test_parameter_list_is_complete_and_minimal",
        ),
    ),
    Mutation(
        "model-choice-largest-error",
        "h4 crossvalidate --model A,B names the model with the largest held-out error",
        (
            Edit(
                "calib/fit/model_choice.py",
                "    best = min(ok, key=lambda s: s.held_out_mean_mm)",
                "    best = max(ok, key=lambda s: s.held_out_mean_mm)",
            ),
        ),
        ("tests/test_model_choice.py",),
    ),
    Mutation(
        "model-choice-richest-within-the-band",
        "the one-standard-error rule takes the model with the most parameters in its band",
        (
            Edit(
                "calib/fit/model_choice.py",
                "    chosen = min(within, key=lambda s: s.parameters)",
                "    chosen = max(within, key=lambda s: s.parameters)",
            ),
        ),
        ("tests/test_model_choice.py::test_one_standard_error_rule_by_hand",),
    ),
    Mutation(
        "model-choice-folds-differ",
        "h4 crossvalidate --model A,B draws other folds for each model",
        (
            Edit(
                "calib/fit/model_choice.py",
                "        cv = crossvalidate(m, data, options, bounds, k=k, seed=seed, "
                "in_order=in_order,\n"
                "                           progress=each, notes=notes, folds=folds)",
                "        cv = crossvalidate(m, data, options, bounds, k=k, "
                "seed=seed + len(results),\n"
                "                           in_order=in_order, progress=each, notes=notes)",
            ),
        ),
        ("tests/test_model_choice.py::test_every_model_is_cross_validated_on_the_same_folds",),
    ),
    Mutation(
        "payload-change-on-the-wrong-frame",
        "h4 compensate --payload-kg hangs the new payload on the frame before the flange",
        (
            Edit(
                "calib/use/payload.py",
                "    frame = gm.frames[-1]",
                "    frame = gm.frames[-2]",
            ),
        ),
        ("tests/test_serial_gravity.py::test_payload_change_moves_the_flange_terms_exactly",),
    ),
    Mutation(
        "residual-no-decay-far-away",
        "the learned residual correction extrapolates far from the calibration (issue 31, 4)",
        (
            Edit(
                "calib/fit/residual.py",
                "    return 0.5 * (1.0 + np.cos(math.pi * t))",
                "    return np.ones_like(d)",
            ),
        ),
        (
            "tests/test_residual.py::"
            "test_far_from_the_calibration_configurations_the_correction_is_zero_and_says_so",
        ),
    ),
    Mutation(
        "residual-sign-flipped",
        "the correction is applied against the residuals it learned (issue 31, item 4)",
        (
            Edit(
                "calib/fit/residual.py",
                "    out[:, :3, 3] += f[:, 3:]",
                "    out[:, :3, 3] -= f[:, 3:]",
            ),
        ),
        (
            "tests/test_residual.py::"
            "test_the_correction_beats_the_model_alone_on_new_rows_and_stops_far_away",
        ),
    ),
    Mutation(
        "compensate-ignores-residual",
        "h4 compensate solves the model alone for a +residual calibration (item 4)",
        (
            Edit(
                "calib/use/compensation.py",
                "    if cal.correction is not None and cal.correction.active:",
                "    if False:",
            ),
        ),
        (
            "tests/test_residual.py::test_compensate_with_the_correction_lands_nearer_the_true_joints",
        ),
    ),
    Mutation(
        "residual-trained-on-held-out-rows",
        "crossvalidate's folds learn the correction from the rows they hold out (item 4)",
        (
            Edit(
                "calib/fit/crossvalidation.py",
                "        cal, found = calibrate_dataset(model, train, replace(options, "
                "start=start), bounds)\n",
                "        cal, found = calibrate_dataset(model, train, replace(options, "
                "start=start), bounds)\n"
                "        from calib.fit.fit_dataset import with_correction\n"
                "        if cal.correction is not None:\n"
                "            cal = with_correction(cal, data, options)\n",
            ),
        ),
        (
            "tests/test_residual.py::test_each_fold_learns_its_correction_from_its_training_rows_only",
        ),
    ),
    Mutation(
        "residual-never-chooses-none",
        "the inner cross-validation always takes a correction, learning the noise (item 4)",
        (
            Edit(
                "calib/fit/residual.py",
                "    k = min(range(len(tried)), key=lambda i: tried[i].score)",
                "    k = min(range(1, len(tried)), key=lambda i: tried[i].score)",
            ),
            Edit("calib/fit/residual.py", "MIN_GAIN = 0.02 ", "MIN_GAIN = -1.0 "),
            Edit(
                "calib/fit/residual.py",
                "    if not robust and none.score - best.score <= gain_standard_error(",
                "    if False and none.score - best.score <= gain_standard_error(",
            ),
        ),
        ("tests/test_residual.py::test_pure_noise_chooses_no_correction",),
    ),
    Mutation(
        "rejection-local-neighbourhood-too-small",
        "the local neighbour scores (beyond 500 configurations) from 4 neighbours: a blunder's "
        "score and the rejected set no longer those of the dense form",
        (Edit("calib/fit/residual_scores.py", "NEIGHBOURS = 48\n", "NEIGHBOURS = 4\n"),),
        ("tests/test_rejection_scale.py::test_local_agrees_with_dense_on_a_medium_case",),
    ),
    Mutation(
        "rejection-local-wrong-neighbour-index",
        "the local form's held-out configuration taken as its neighbourhood's second member: "
        "each score lands on the wrong configuration",
        (
            Edit(
                "calib/fit/residual_scores.py",
                "                    out_m.extend(m[:, 0] for m in ms)",
                "                    out_m.extend(m[:, 1] for m in ms)",
            ),
        ),
        ("tests/test_rejection_scale.py",),
    ),
    Mutation(
        "rejection-local-stale-neighbourhoods",
        "the neighbourhoods kept from the last campaign scored (a cache keyed without the "
        "configurations): another campaign's neighbours",
        (
            Edit(
                "calib/fit/residual_scores.py",
                "        key = (w.centres.tobytes(), (self.meas >= 0).tobytes(), neighbours)",
                "        key = (b'', b'', neighbours)",
            ),
        ),
        ("tests/test_rejection_scale.py",),
    ),
    Mutation(
        "rejection-local-always",
        "the local form below the threshold too: small campaigns' rejection (FANUC's 36 "
        "configurations) no longer today's",
        (
            Edit(
                "calib/fit/residual_scores.py",
                "        local = len(w.centres) > EXACT_UP_TO",
                "        local = len(w.centres) > 10",
            ),
        ),
        ("tests/test_rejection_scale.py::test_the_dense_form_is_kept_up_to_the_threshold",),
    ),
    Mutation(
        "residual-gain-within-its-scatter",
        "a correction whose inner gain is within one standard error is chosen, and predicts a "
        "held-out configuration worse than the model alone (issue 31, item 4; real FANUC data)",
        (
            Edit(
                "calib/fit/residual.py",
                "    if not robust and none.score - best.score <= gain_standard_error(",
                "    if False and none.score - best.score <= gain_standard_error(",
            ),
        ),
        (
            "tests/test_residual.py::test_real_fanuc_a_gain_within_its_scatter_chooses_no_correction",
        ),
    ),
    Mutation(
        "residual-not-checked-on-load",
        "an edited PARAMS.json correction is used as it is (item 4)",
        (
            Edit(
                "calib/fit/residual.py",
                "    if cal.weights.shape != stored.shape or np.abs(cal.weights - stored).max() > "
                "LOAD_RTOL * scale:",
                "    if cal.weights.shape != stored.shape:",
            ),
        ),
        (
            "tests/test_residual.py::"
            "test_params_json_reproduces_the_predictions_and_refuses_a_tampered_correction",
        ),
    ),
    Mutation(
        "rejection-by-misfit-only",
        "rows the model merely fits badly (a sweep's end) are rejected as blunders (item 5)",
        (
            Edit(
                "calib/fit/identify.py",
                '    rejection: str = "neighbours"',
                '    rejection: str = "misfit"',
            ),
        ),
        (
            "tests/test_residual.py::"
            "test_a_blunder_among_neighbours_is_rejected_and_a_sweeps_bent_end_is_kept",
        ),
    ),
    Mutation(
        "rejection-by-neighbours-only",
        "a row that breaks a trend but fits as well as the rest is rejected (item 5: a "
        "blunder's neighbours rejected with it)",
        (
            Edit(
                "calib/fit/robust.py",
                "    return np.minimum(ratio(s2_neighbours, 1e-12), ratio(s2_misfit, 1.0)) * q",
                "    return ratio(s2_neighbours, 1e-12) * q",
            ),
        ),
        (
            "tests/test_residual.py::"
            "test_a_blunder_among_neighbours_is_rejected_and_a_sweeps_bent_end_is_kept",
        ),
    ),
    Mutation(
        "guard-off",
        "an option that extrapolates wildly at a held-out configuration passes (item 6)",
        (Edit("calib/fit/guard.py", "GUARD_FACTOR = 2.0", "GUARD_FACTOR = 1e9"),),
        (
            "tests/test_residual.py::"
            "test_an_option_that_extrapolates_at_a_held_out_configuration_is_flagged",
        ),
    ),
    Mutation(
        "guard-blind-to-parametric-options",
        "the guard sees +residual only, not what +transmission adds (item 6)",
        (
            Edit(
                "calib/fit/guard.py",
                "            out[name] = np.linalg.norm(full - other.predict_parametric(q)"
                "[:, :3, 3], axis=1)",
                "            out[name] = np.zeros(len(q))",
            ),
        ),
        (
            "tests/test_residual.py::"
            "test_an_option_that_extrapolates_at_a_held_out_configuration_is_flagged",
        ),
    ),
    # --- issue 25: the round-3 survivors (items 1-3, 7-15; 4-6 are compensation's) -------------
    Mutation(
        "iso9283-orientation-not-wrapped",
        "a tool pointing down: APa -168 deg, RPa 548 deg instead of a few thousandths (item 1)",
        (
            Edit(
                "calib/use/iso9283.py",
                "        d = _wrap(rpy_from_matrix(attained[:, :3, :3]) - c)",
                "        d = rpy_from_matrix(attained[:, :3, :3]) - c",
            ),
        ),
        ("tests/test_angle_seams.py", "tests/test_iso9283.py", "-m", "not slow"),
    ),
    Mutation(
        "iso9283-orientation-if-any-row-has-one",
        "APa/RPa computed from identity placeholders of rows without orientation (item 2)",
        (
            Edit(
                "calib/use/iso9283.py",
                "bool(np.all(data.has_orientation[idx]))",
                "bool(np.any(data.has_orientation[idx]))",
            ),
        ),
        ("tests/test_angle_seams.py",),
    ),
    Mutation(
        "evaluate-rpy-differences-not-wrapped",
        "Table IV's roll/pitch/yaw columns show ~360 deg near roll +-180 (item 3)",
        (
            Edit(
                "calib/fit/evaluation.py",
                "    drpy = np.abs((rpy_m - rpy_p + np.pi) % (2 * np.pi) - np.pi)",
                "    drpy = np.abs(rpy_m - rpy_p)",
            ),
        ),
        ("tests/test_angle_seams.py", "tests/test_evaluation_orientation.py"),
    ),
    Mutation(
        "robust-position-only-scored-with-six-rows",
        "a position-only pose's rejection threshold moves from 7.7 to 8.3 sigma (item 7)",
        (
            Edit(
                "calib/fit/robust.py",
                "    k = np.where(has_orientation, 6, 3)",
                "    k = np.where(has_orientation, 6, 6)",
            ),
        ),
        ("tests/test_known_truths.py", "tests/test_robust.py"),
    ),
    Mutation(
        "transmission-phase-without-harmonic",
        "predictions unchanged, the reported TE gains of a joint with an offset mean another "
        "phase (item 8)",
        (
            Edit(
                "calib/robot/structure.py",
                "            o = h * cl.offset",
                "            o = cl.offset",
            ),
        ),
        ("tests/test_known_truths.py", "tests/test_model_options.py"),
    ),
    Mutation(
        "serial-compliance-phase-without-nominal-theta3",
        "Model 3's G2/G3 gains of another angle than the forearm's absolute one (item 9)",
        (
            Edit(
                "calib/robot/structure.py",
                "        oe = os_ + turn * (e_cl.link.theta + e_cl.offset)",
                "        oe = os_ + turn * e_cl.offset",
            ),
        ),
        ("tests/test_known_truths.py",),
    ),
    Mutation(
        "loop-as-serial-offsets-reversed",
        "a loop robot with a joint-map offset gets Model 1's virtual joint 2 (oc - ou) off "
        "(item 10)",
        (
            Edit(
                "calib/robot/structure.py",
                "forearm.theta + (oc - ou),",
                "forearm.theta + (ou - oc),",
            ),
        ),
        ("tests/test_known_truths.py",),
    ),
    Mutation(
        "limit-margin-widens-the-limits",
        "library users get configurations beyond the joint limits (item 11)",
        (
            Edit(
                "calib/design/criteria.py",
                "        lo = robot.lower + self.limit_margin\n"
                "        hi = robot.upper - self.limit_margin\n",
                "        lo = robot.lower - self.limit_margin\n"
                "        hi = robot.upper + self.limit_margin\n",
            ),
        ),
        ("tests/test_known_truths.py", "tests/test_selection.py"),
    ),
    Mutation(
        "env-observation-joints-in-0-1",
        "the observation's joints scaled to [0, 1], not the documented [-1, 1] (item 12)",
        (
            Edit(
                "testbed/env.py",
                "q_norm = 2.0 * (self.last_q - self.lower) / (self.upper - self.lower) - 1.0",
                "q_norm = (self.last_q - self.lower) / (self.upper - self.lower)",
            ),
        ),
        ("tests/test_env.py",),
    ),
    Mutation(
        "env-expected-reward-is-the-new-score",
        "the greedy policy's expected reward is the new score, not the reward (item 13)",
        (
            Edit(
                "testbed/env.py",
                "score_additions(self.criterion, self.M, self.rows, W, B) - self.score",
                "score_additions(self.criterion, self.M, self.rows, W, B)",
            ),
        ),
        ("tests/test_env.py",),
    ),
    Mutation(
        "summary-residual-in-metres",
        'summary.md says "residual mean 0.0000 mm" (item 14)',
        (
            Edit(
                "calib/use/export.py",
                "residual mean {last.mean_position * 1e3:.4f} mm",
                "residual mean {last.mean_position:.4f} mm",
            ),
        ),
        ("tests/test_known_truths.py",),
    ),
    Mutation(
        "crossvalidate-pooled-max-is-a-mean",
        "the worst calibration residual understated: the mean of the folds' maxima (item 15)",
        (
            Edit(
                "calib/fit/crossvalidation.py",
                '"max": float(max(r["max"] for r in residuals)) if residuals else None,',
                '"max": float(np.mean([r["max"] for r in residuals])) if residuals else None,',
            ),
        ),
        ("tests/test_crossvalidate.py", "-k", "fold_equals"),
    ),
    Mutation(
        "identify-default-tolerance-loose",
        "identify() stops a step early: its default tolerance 1e-10 loosened to 1e-6",
        (
            Edit(
                "calib/fit/identify.py",
                "    tolerance: float = 1e-10,\n    labels:",
                "    tolerance: float = 1e-6,\n    labels:",
            ),
        ),
        ("tests/test_fit_defaults.py",),
    ),
    Mutation(
        "fit-options-default-tolerance-loose",
        "h4 calibrate's default fit (FitOptions) stops a step early: tolerance 1e-6",
        (
            Edit(
                "calib/fit/identify.py",
                "    tolerance: float = 1e-10\n    robust: bool = True",
                "    tolerance: float = 1e-6\n    robust: bool = True",
            ),
        ),
        ("tests/test_fit_defaults.py",),
    ),
    Mutation(
        "position-only-rows-counted-six",
        "a position-only fit's variance factor and std over 6 rows per pose (too small)",
        (
            Edit(
                "calib/fit/identify.py",
                "    rows = 3 * n + 3 * int(np.sum(data.has_orientation))",
                "    rows = 6 * n",
            ),
        ),
        ("tests/test_fit_defaults.py",),
    ),
    # --- end of issue 25's round-3 block ---------------------------------------------------------
    # --- issue 25: new places (testbed/effects.py, testbed/sweep.py, calib/fit/check.py,
    # calib/robot/describe.py), mutations written for this round --------------------------------
    Mutation(
        "effects-still-joint-forgets-its-approach",
        "backlash of a joint that did not move sits mid-band: its last move's sign forgotten",
        (
            Edit(
                "testbed/effects.py",
                "        last = np.where(d[i] != 0, d[i], last)",
                "        last = d[i]",
            ),
        ),
        EFFECTS_TESTS,
    ),
    Mutation(
        "effects-backlash-ahead-of-the-approach",
        "an unloaded gear's output sits ahead of its approach direction, not behind it",
        (
            Edit(
                "testbed/effects.py",
                "np.where(loaded, np.sign(load[:, j]), -approach[:, j])",
                "np.where(loaded, np.sign(load[:, j]), approach[:, j])",
            ),
        ),
        EFFECTS_TESTS,
    ),
    Mutation(
        "effects-second-harmonic-phase-doubled",
        "the transmission error's second harmonic at 2 (theta + phi2), not 2 theta + phi2",
        (
            Edit(
                "testbed/effects.py",
                "a2 * np.cos(2 * th + p2)",
                "a2 * np.cos(2 * (th + p2))",
            ),
        ),
        EFFECTS_TESTS,
    ),
    Mutation(
        "effects-thermal-growth-of-a-only",
        "thermal growth lengthens the links' a but not their d",
        (
            Edit(
                "testbed/effects.py",
                '        for kind in ("a", "d"):',
                '        for kind in ("a",):',
            ),
        ),
        EFFECTS_TESTS,
    ),
    Mutation(
        "effects-bend-stiffness-of-the-whole-cantilever",
        "the bending hinge gets the cantilever's 3 EI / L instead of 4 EI / (3 L) at L / 3",
        (
            Edit(
                "testbed/effects.py",
                "    return 4.0 * EI / (3.0 * length)",
                "    return 3.0 * EI / length",
            ),
        ),
        EFFECTS_TESTS,
    ),
    Mutation(
        "effects-only-thermal-switches-it-off",
        "Effects.only('thermal') switches thermal growth off too (the field name differs)",
        (
            Edit(
                "testbed/effects.py",
                '        keep = {"thermal": "thermal_strain"}.get(name, name)',
                "        keep = name",
            ),
        ),
        EFFECTS_TESTS,
    ),
    Mutation(
        "effects-spring-load-sign-reversed",
        "a spring joint's gear load with the wrong sign: its backlash taken to the other side",
        (
            Edit(
                "testbed/effects_statics.py",
                "            out[:, j] = k * (eq.qpos[:, true.qposadr(jn)] - v[:, j])",
                "            out[:, j] = k * (v[:, j] - eq.qpos[:, true.qposadr(jn)])",
            ),
        ),
        EFFECTS_TESTS,
    ),
    Mutation(
        "sweep-run-with-a-missing-file-is-complete",
        "a resumed sweep skips a run folder that lacks one of its files",
        (
            Edit(
                "testbed/sweep.py",
                "    if not all((run / f).is_file() for f in RUN_FILES):",
                "    if not any((run / f).is_file() for f in RUN_FILES):",
            ),
        ),
        SWEEP_TESTS,
    ),
    Mutation(
        "sweep-resume-ignores-the-options",
        "a resumed sweep reuses a run of other options as this task's",
        (
            Edit(
                "testbed/sweep.py",
                '        and config.get("options") == spec.task_options(task)\n',
                "",
            ),
        ),
        SWEEP_TESTS,
    ),
    Mutation(
        "sweep-summary-reports-constants",
        "summary.md fills with metrics that are the same in every task (the inputs)",
        (
            Edit(
                "testbed/sweep_report.py",
                "        if spec.metrics or len(values) > 1:",
                "        if True:",
            ),
        ),
        SWEEP_TESTS,
    ),
    Mutation(
        "sweep-time-left-minutes-not-modulo",
        "the progress line's time left over an hour shows the total minutes (1 h 125 min)",
        (Edit("testbed/sweep.py", "{s % 3600 // 60:02d} min", "{s // 60:02d} min"),),
        SWEEP_TESTS,
    ),
    Mutation(
        "sweep-dashboard-by-default",
        "the local cluster serves Dask's dashboard unless --no-dashboard (its 1 s of start-up "
        "back in every sweep)",
        (Edit("testbed/sweep.py", "dashboard=args.dashboard", "dashboard=not args.no_dashboard"),),
        ("tests/test_sweep.py", "-k", "failing_seed"),
    ),
    Mutation(
        "entry-no-interrupt-guard",
        "h4's entry point does not install the guard: a Ctrl-C landing in a weakref callback is "
        "'Exception ignored' and the command goes on",
        (Edit("calib/entry.py", "        guard_interrupts()\n", ""),),
        ("tests/test_cli_trust.py", "-k", "swallows"),
    ),
    Mutation(
        "entry-guard-eats-every-unraisable",
        "the guard's hook drops every unraisable exception, not only KeyboardInterrupt",
        (Edit("calib/entry.py", "        previous(unraisable)\n", "        return\n"),),
        ("tests/test_cli_trust.py", "-k", "swallows"),
    ),
    Mutation(
        "entry-guard-interrupts-inside-the-hook",
        "the guard raises the interrupt from inside its hook (threading.Timer, whose start waits)",
        (
            Edit(
                "calib/entry.py",
                "            _thread.start_new_thread(_thread.interrupt_main, ())\n",
                "            import threading\n\n"
                "            threading.Timer(0.0, _thread.interrupt_main).start()\n",
            ),
        ),
        ("tests/test_cli_trust.py", "-k", "swallows"),
    ),
    Mutation(
        "sweep-dashboard-with-scheduler-accepted",
        "--dashboard with --scheduler is passed on quietly (the remote cluster's own dashboard "
        "is what the user sees)",
        (
            Edit(
                "testbed/sweep.py",
                'for flag in ("dashboard", "no_dashboard"):',
                'for flag in ("no_dashboard",):',
            ),
        ),
        ("tests/test_sweep_workers.py", "-k", "bad_start_method"),
    ),
    Mutation(
        "sweep-headline-metrics-are-the-maxima",
        "summary.md's default metrics are the models' maximum errors, not their means",
        (
            Edit(
                "testbed/sweep_report.py",
                '(len(parts) == 3 and parts[-1] == "mean")',
                '(len(parts) == 3 and parts[-1] == "max")',
            ),
        ),
        SWEEP_TESTS,
    ),
    Mutation(
        "check-wrist-singularity-of-joint-4",
        "h4 check warns about the wrist singularity at joint 4's angle instead of joint 5's",
        (
            Edit(
                "calib/fit/check.py",
                "        wrist = chain_angle(robot, actuated[-2], data.q)",
                "        wrist = chain_angle(robot, actuated[-3], data.q)",
            ),
        ),
        CHECK_TESTS,
    ),
    Mutation(
        "check-wrist-singularity-at-90",
        "h4 check warns at a wrist bent 90 deg and says nothing of a straight one",
        (
            Edit(
                "calib/fit/check.py",
                "np.abs(np.sin(wrist)) < math.sin(math.radians(WRIST_MARGIN_DEG))",
                "np.abs(np.cos(wrist)) < math.sin(math.radians(WRIST_MARGIN_DEG))",
            ),
        ),
        CHECK_TESTS,
    ),
    Mutation(
        "check-same-configuration-called-measured-twice",
        "h4 check calls the SMR rows of one configuration 'measured twice'",
        (
            Edit(
                "calib/fit/check.py",
                "    for i in np.flatnonzero(keys != keys[f]):",
                "    for i in np.flatnonzero(np.arange(len(f)) != f):",
            ),
        ),
        CHECK_TESTS,
    ),
    Mutation(
        "check-identifiability-counts-six-rows",
        "h4 check counts six measurement rows for a position-only row",
        (
            Edit(
                "calib/fit/check.py",
                "    n_rows = 3 * len(rows) + 3 * int(rows.has_orientation.sum())",
                "    n_rows = 6 * len(rows)",
            ),
        ),
        CHECK_TESTS,
    ),
    Mutation(
        "check-configurations-are-rows",
        "h4 check's holds count every row as a configuration",
        (
            Edit(
                "calib/fit/check.py",
                '    h["configurations"] = int(configuration_ids(data).max()) + 1',
                '    h["configurations"] = len(data)',
            ),
        ),
        CHECK_TESTS,
    ),
    Mutation(
        "check-misfit-never-noted",
        "h4 check is silent when the nominal robot misses by centimetres (another robot?)",
        (
            Edit(
                "calib/fit/check.py",
                "    if misfit <= CONVENTION_MISFIT:\n        return []",
                "    if True:\n        return []",
            ),
        ),
        CHECK_TESTS,
    ),
    Mutation(
        "describe-last-turn-ignores-alpha-sign",
        "h4 describe folds the tip's turn into the last theta with the wrong sign when alpha "
        "is 180 deg",
        (
            Edit(
                "calib/robot/describe.py",
                "        theta = math.remainder(last.theta + s * phi, 2 * math.pi)",
                "        theta = math.remainder(last.theta + phi, 2 * math.pi)",
            ),
        ),
        DESCRIBE_TESTS,
    ),
    Mutation(
        "describe-check-axis-one-way",
        "h4 describe --check fails a joint whose joint map turns it about -z",
        (
            Edit(
                "calib/robot/describe.py",
                "np.cross(z, axis))), abs(float(z @ axis)))",
                "np.cross(z, axis))), float(z @ axis))",
            ),
        ),
        DESCRIBE_TESTS,
    ),
    Mutation(
        "describe-check-offsets-added",
        "h4 describe --check sets the controller joints with the joint map's offsets added",
        (
            Edit(
                "calib/robot/describe.py",
                "(chain_angles - np.array(offsets)).T",
                "(chain_angles + np.array(offsets)).T",
            ),
        ),
        DESCRIBE_TESTS,
    ),
    Mutation(
        "describe-urdf-joints-constant-in-radians",
        "--urdf-joints 'q5 - 90' subtracts 90 rad, not 90 deg",
        (
            Edit(
                "calib/robot/describe.py",
                "                b[k] += math.radians(coef)",
                "                b[k] += coef",
            ),
        ),
        DESCRIBE_TESTS,
    ),
    Mutation(
        "describe-check-angle-formula",
        "h4 describe --check reports rotation angles from the wrong chord formula",
        (
            Edit(
                "calib/robot/describe.py",
                "float(np.linalg.norm(R - np.eye(3))) / 8**0.5))",
                "float(np.linalg.norm(R - np.eye(3))) / 2**0.5))",
            ),
        ),
        DESCRIBE_TESTS,
    ),
    Mutation(
        "describe-check-turn-without-spread",
        "h4 describe --check calls a flange turned by varying amounts a constant turn",
        (
            Edit(
                "calib/robot/describe.py",
                "rot >= TOLERANCE_M and spread < TOLERANCE_M:",
                "rot >= TOLERANCE_M:",
            ),
        ),
        DESCRIBE_TESTS,
    ),
    # --- end of issue 25's new-places block ------------------------------------------------------
    # --- the first hour (issue 26) ---------------------------------------------------------------
    Mutation(
        "campaign-settings-ignored",
        "h4.toml is written by h4 init but no command reads it: --robot on every command again",
        (
            Edit(
                "calib/cli/campaign.py", "        if dest in campaign.values:", "        if False:"
            ),
        ),
        ("tests/test_first_hour.py::test_a_campaign_gives_robot_and_model_once",),
    ),
    Mutation(
        "campaign-settings-over-flags",
        "a setting of h4.toml wins over the flag the user typed",
        (
            Edit(
                "calib/cli/campaign.py",
                "        if not isinstance(value, Default):\n            if dest in SETTINGS:",
                "        if not isinstance(value, Default) and dest not in campaign.values:\n"
                "            if dest in SETTINGS:",
            ),
        ),
        ("tests/test_first_hour.py::test_a_campaign_gives_robot_and_model_once",),
    ),
    Mutation(
        "no-robot-hint",
        "a q1..q6 file checked as the Smart H4 says only 'missing column q2p_deg' (issue 26)",
        (Edit("calib/cli/campaign.py", "    if fits:", "    if fits and False:"),),
        ("tests/test_first_hour.py::test_another_robots_joint_columns_name_the_robot",),
    ),
    Mutation(
        "help-hides-defaults",
        "h4 COMMAND --help leaves out the defaults (--validation-fraction 0.25 silent again)",
        (
            Edit(
                "calib/cli/campaign.py",
                '        return text + " (default: %(default)s)"',
                "        return text",
            ),
        ),
        ("tests/test_first_hour.py::test_every_option_is_described_and_states_its_default",),
    ),
    Mutation(
        "own-twin-into-the-repository",
        "python -m testbed.model my_arm.toml writes into the repository's mjcf/ (issue 26)",
        (
            Edit(
                "testbed/model_build.py",
                "            if args.out is None and not _shipped(robot):",
                "            if False:",
            ),
        ),
        ("tests/test_first_hour.py::test_testbed_model_of_your_own_description",),
    ),
    # --- trust round 3 (issue 24) -------------------------------------------------------------
    Mutation(
        "sweep-into-any-folder",
        "h4 sweep writes over an h4 run folder's summary.md and recording.rrd (issue 24 #1)",
        (
            Edit(
                "testbed/sweep_spec.py",
                '    if not names or "sweep.json" in names or names == ["runs"]:',
                "    if True:",
            ),
        ),
        ("tests/test_sweep_trust.py",),
    ),
    Mutation(
        "count-rows-not-configurations",
        "seven configurations measured eight times over pass as 56 (issue 24 #2)",
        (
            Edit(
                "calib/fit/fit_dataset.py",
                "configurations=configurations, bounds=bounds)",
                "bounds=bounds)",
            ),
        ),
        ("tests/test_repeated_configurations.py",),
    ),
    Mutation(
        "params-true-is-one",
        "a hand-edited PARAMS.json's `true` is read as 1.0 (issue 24 #5)",
        (
            Edit(
                "calib/fit/params_check.py",
                "    if isinstance(value, bool) or not isinstance(value, int | float):",
                "    if not isinstance(value, int | float):",
            ),
        ),
        ("tests/test_params_load.py",),
    ),
    Mutation(
        "params-any-deviation",
        "a PARAMS.json parameter of 1e308 evaluates to exit 0 and null statistics (issue 24 #5)",
        (Edit("calib/fit/params_check.py", "        if abs(v) > bound:", "        if False:"),),
        ("tests/test_params_load.py",),
    ),
    Mutation(
        "singular-joint-map-accepted",
        "a singular [joint_map] loads, and compensate later says out of reach (issue 24 #4)",
        (
            Edit(
                "calib/robot/description_checks.py",
                "    if s[-1] > s[0] / MAX_JOINT_MAP_CONDITION:",
                "    if True:",
            ),
        ),
        ("tests/test_description_trust.py",),
    ),
    Mutation(
        "urdf-cycle-walked",
        "h4 describe on a URDF with a cycle loops forever (issue 24 #6)",
        (Edit("calib/robot/describe.py", "    _check_acyclic(parent_of, p)\n", ""),),
        ("tests/test_description_trust.py",),
    ),
    Mutation(
        "sweep-slug-collides",
        "two grid points that sanitise alike share one folder and Dask key (issue 24 #3)",
        (Edit("testbed/sweep_spec.py", "    if slug != text:\n", "    if False:\n"),),
        ("tests/test_sweep_trust.py",),
    ),
    Mutation(
        "sweep-dashboard-on-all-interfaces",
        "h4 sweep's dashboard is reachable from other machines on 0.0.0.0:8787 (issue 24 #8)",
        (
            Edit(
                "testbed/sweep.py",
                '            dashboard_address=f"{LOOPBACK}:8787" if dashboard else None,',
                '            dashboard_address=":8787" if dashboard else None,',
            ),
        ),
        ("tests/test_sweep_trust.py::test_a_local_sweep_listens_on_loopback_only",),
    ),
    Mutation(
        "robot-name-a-path",
        "a robot named ../../x makes python -m testbed.model write outside mjcf/ (issue 24 #10)",
        (
            Edit(
                "calib/robot/description.py",
                '    robot_name(head["name"], where)\n',
                "",
            ),
        ),
        ("tests/test_description_trust.py",),
    ),
    Mutation(
        "parser-outside-try",
        "a Ctrl-C while h4 imports its plugins prints a traceback (issue 24 #12)",
        (
            Edit(
                "calib/cli/dispatch.py",
                "    try:  # the parser too: building it imports the plugins, which a Ctrl-C may "
                "interrupt\n        settings = campaign.find_campaign(sys.argv[1:] if argv is None "
                "else argv)\n        parser = build_parser(installed_plugins() if plugins is None "
                "else plugins, settings)\n        args = parser.parse_args(argv)\n",
                "    settings = campaign.find_campaign(sys.argv[1:] if argv is None else argv)\n"
                "    parser = build_parser(installed_plugins() if plugins is None else plugins, "
                "settings)\n    args = parser.parse_args(argv)\n    try:\n",
            ),
        ),
        ("tests/test_cli_trust.py", "-k", "ctrl_c_while"),
    ),
    Mutation(
        "sweep-interrupt-logs-tracebacks",
        "a Ctrl-C on a sweep prints its workers' nanny tracebacks (issue 24 #12)",
        (Edit("testbed/sweep.py", "            _quiet_shutdown()\n", ""),),
        ("tests/test_cli_trust.py", "-k", "ctrl_c_on_a_sweep or interrupted_cluster"),
    ),
    # --- issue 29: the sweep's workers forked from a process that has the testbed imported
    Mutation(
        "sweep-workers-spawned",
        "each worker of a local sweep imports the testbed again (10 s a worker at load 7)",
        (
            Edit(
                "testbed/sweep.py",
                "    method = start_method or sweep_worker.start_method()\n",
                '    method = start_method or "spawn"\n',
            ),
        ),
        (WORKERS_TEST,),
    ),
    Mutation(
        "sweep-start-method-while-starting-only",
        "a worker the nanny restarts after a crash is spawned and imports the testbed again",
        (
            Edit(
                "testbed/sweep.py",
                "        with cluster as local:\n            yield local\n",
                "    with cluster as local:\n        yield local\n",
            ),
        ),
        (WORKERS_TEST,),
    ),
    Mutation(
        "sweep-forked-workers-keep-blas-threads",
        "two forked workers on two cores run two BLAS threads each (oversubscribed)",
        (
            Edit(
                "testbed/sweep_worker.py",
                "    threadpool_limits(limits=1)  # kept: the limit holds until restored\n",
                "",
            ),
        ),
        (WORKERS_TEST,),
    ),
    Mutation(
        "sweep-workers-profile-their-tasks",
        "each local worker samples its task's stack every 10 ms (3.5 % of a core a worker)",
        (
            Edit(
                "testbed/sweep.py",
                'WORKER_CONFIG = {"distributed.worker.profile.enabled": False}\n',
                'WORKER_CONFIG = {"distributed.worker.profile.enabled": True}\n',
            ),
        ),
        (WORKERS_TEST,),
    ),
    # --- issue 29's loose ends: a run frees its rerun streams (tests/test_run_threads.py)
    Mutation(
        "run-keeps-its-recording-stream",
        "each experiment run leaves its rerun stream's 2 threads alive (38 in a sweep worker)",
        (
            Edit(
                "testbed/experiments/runner.py",
                "        release_recordings()  # its threads and its blueprint's",
                "        pass  # its threads and its blueprint's",
            ),
        ),
        ("tests/test_run_threads.py",),
    ),
    Mutation(
        "run-keeps-its-blueprint-stream",
        "each blueprint an experiment sends leaves a stream of 2 threads alive (rerun's cycle)",
        (
            Edit(
                "testbed/recording.py",
                "        finally:\n            stream.disconnect()\n",
                "        finally:\n            pass\n",
            ),
        ),
        ("tests/test_run_threads.py",),
    ),
    Mutation(
        "forked-worker-runs-fail-on-release",
        "every run of a sweep worker forked from a process that had recorded fails: rerun "
        "cannot flush the streams the worker inherited",
        (
            Edit(
                "testbed/recording.py",
                '        if "fork" not in str(exc).lower():\n            raise\n',
                "        raise\n",
            ),
        ),
        ("tests/test_run_threads.py",),
    ),
    Mutation(
        "local-cluster-start-unbounded",
        "a sweep whose worker hangs at its start waits for ever (the stall of issue 29's tests)",
        (
            Edit(
                "calib/fit/fold_workers.py",
                "            cluster.wait_for_workers(n_workers, timeout)\n",
                "            cluster.wait_for_workers(n_workers, None)\n",
            ),
        ),
        (
            "tests/test_sweep_workers.py::test_workers_that_hang_at_their_start_are_one_line_within_the_bound",
        ),
    ),
    Mutation(
        "hung-worker-left-to-dask",
        "the refused cluster never closes: Dask's close waits for the hung worker to be running",
        (
            Edit(
                "calib/fit/fold_workers.py", "            _kill_hung_workers(cluster, before)\n", ""
            ),
        ),
        (
            "tests/test_sweep_workers.py::test_workers_that_hang_at_their_start_are_one_line_within_the_bound",
        ),
    ),
    Mutation(
        "evaluate-frame-unchecked",
        "h4 evaluate --frame flange reads the files first and fails with the library's words "
        "(data_in_tracker no longer checks the frame a second time)",
        (Edit("calib/cli/evaluate.py", "    check_frame(args.frame)\n", ""),),
        ("tests/test_frames.py",),
    ),
    Mutation(
        "full-disk-names-no-file",
        "a full disk says `h4: error: : No space left on device` (issue 24 #13)",
        (Edit("calib/data/outputs.py", "    if exc.filename is not None:\n", "    if True:\n"),),
        ("tests/test_cli_trust.py::test_a_full_disk_names_the_file",),
    ),
    Mutation(
        "link-of-1e300-m",
        "a robot of 1e300 m links gives MuJoCo ValueErrors (issue 24 #12)",
        (
            Edit(
                "calib/robot/description.py",
                '    if key.endswith("_m") and abs(value) > MAX_LENGTH_M:',
                "    if False:",
            ),
        ),
        ("tests/test_cli_trust.py::test_absurd_link_lengths_are_one_line",),
    ),
    Mutation(
        "stale-temporaries-of-todo-only",
        "a killed worker's .seed-1.* folder stays once its task completes (issue 24 #13)",
        (
            Edit(
                "testbed/sweep.py",
                '_remove_stale_temporaries(spec, tasks), "a killed run")',
                '0, "a killed run")',
            ),
        ),
        ("tests/test_sweep_trust.py::test_a_killed_workers_temporary_folder_is_removed_and_said",),
    ),
    Mutation(
        "viewer-outlives-h4",
        "after a SIGKILL of h4 view its rerun server keeps running with no parent (issue 24 #7)",
        (
            Edit(
                "testbed/view.py",
                "preexec_fn=_die_with_parent if on_linux else None",
                "preexec_fn=None",
            ),
        ),
        ("tests/test_view_lifetime.py",),
    ),
    Mutation(
        "group-without-journal",
        "SIGKILL between a group's renames leaves files of two fits side by side (issue 24 #11)",
        (
            Edit(
                "calib/data/group_journal.py",
                "            notes.append(_finish(journal))",
                "            pass",
            ),
        ),
        ("tests/test_atomic_groups.py",),
    ),
    Mutation(
        "group-without-lock",
        "two h4 calibrate on one --out leave files of both fits (issue 24 #11)",
        (
            Edit(
                "calib/data/group_journal.py",
                "            fcntl.flock(handle, fcntl.LOCK_EX)",
                "            pass",
            ),
        ),
        ("tests/test_atomic_groups.py",),
    ),
    Mutation(
        "tls-without-its-configuration",
        "h4 sweep --scheduler tls://... without Dask's TLS keys tries to connect and fails "
        "deep in Dask (issue 24 #9); the earlier mutation, Security() replaced by None, was "
        "equivalent: Client(security=None) builds the same Security from dask's configuration",
        (
            Edit(
                "testbed/sweep.py",
                "    missing = [k for k in TLS_KEYS if not dask.config.get(k, None)]",
                "    missing: list[str] = []",
            ),
        ),
        ("tests/test_sweep_trust.py", "-k", "bad_scheduler"),
    ),
    Mutation(
        "tls-without-its-configuration-on-a-tls-scheduler",
        "the same, seen by the sweep on a running TLS scheduler (its refusal without the keys "
        "runs in the test process since 2026-12-24: this keeps it checked there)",
        (
            Edit(
                "testbed/sweep.py",
                "    missing = [k for k in TLS_KEYS if not dask.config.get(k, None)]",
                "    missing: list[str] = []",
            ),
        ),
        ("tests/test_sweep_trust.py", "-k", "tls_scheduler"),
    ),
    Mutation(
        "any-scheduler-scheme",
        "--scheduler inproc://x or ucx://... gives a traceback (issue 24 #9, #12)",
        (
            Edit(
                "testbed/sweep.py",
                "    if not sep or scheme not in SCHEDULER_SCHEMES:",
                "    if not sep:",
            ),
        ),
        ("tests/test_sweep_trust.py",),
    ),
    # --- issue 31: the solver, the prior, the covered ranges --------------------------------
    Mutation(
        "lm-gain-ratio-ignored",
        "the damping falls by a fixed 10x after every accepted step, whatever the gain ratio",
        (
            Edit(
                "calib/fit/gauss_newton.py",
                "            mu *= max(1.0 / 3.0, 1.0 - (2.0 * trial.rho - 1.0) ** 3)",
                "            mu /= 10.0",
            ),
        ),
        ("tests/test_solver.py",),
    ),
    Mutation(
        "lm-step-criterion-wrong-units",
        "the step criterion compares the column-scaled step with the std in the parameters' units",
        (
            Edit(
                "calib/fit/gauss_newton.py",
                "        if np.all(np.abs(step) <= STEP_FRACTION * std):",
                "        if np.all(np.abs(step) <= STEP_FRACTION * std / system.norms):",
            ),
        ),
        ("tests/test_solver.py",),
    ),
    Mutation(
        "lm-damping-floor-at-weak-eigenvalues",
        "the damping never falls below 1e-12 of the scaled diagonal, the size of a narrow "
        "campaign's weakest eigenvalues (each step closes half the gap there: 40 iterations)",
        (Edit("calib/fit/gauss_newton.py", "MIN_DAMPING = 1e-16", "MIN_DAMPING = 1e-12"),),
        ("tests/test_narrow_valley.py",),
    ),
    Mutation(
        "lm-no-geodesic-acceleration",
        "the steps are straight damped Gauss-Newton steps (no geodesic acceleration): they "
        "creep along a narrow campaign's curved valley",
        (
            Edit(
                "calib/fit/gauss_newton.py",
                "        if a is not None and np.linalg.norm(a) <= ACCELERATION_RATIO * "
                "np.linalg.norm(v):",
                "        if False:",
            ),
        ),
        ("tests/test_narrow_valley.py",),
    ),
    Mutation(
        "lm-no-step-criterion",
        "convergence judged by the cost's gain alone (the fit creeps along a flat valley)",
        (
            Edit(
                "calib/fit/gauss_newton.py",
                "        if np.all(np.abs(step) <= STEP_FRACTION * std):",
                "        if False:",
            ),
        ),
        ("tests/test_solver.py",),
    ),
    Mutation(
        "prior-sigma-squared-twice",
        "the prior's precision is 1 / sigma^4 (the sigma squared twice)",
        (Edit("calib/fit/prior.py", "1.0 / sigma**2, 0.0)", "1.0 / sigma**4, 0.0)"),),
        ("tests/test_prior.py",),
    ),
    Mutation(
        "prior-pulls-away-from-nominal",
        "the prior's gradient has the wrong sign (it pushes the deviations away from nominal)",
        (
            Edit(
                "calib/fit/gauss_newton.py",
                "    g = g - prior.precision * x / norms",
                "    g = g + prior.precision * x / norms",
            ),
        ),
        ("tests/test_solver.py",),
    ),
    Mutation(
        "prior-on-the-base-frame",
        "the prior also holds the base frame (registered on the data, any size)",
        (
            Edit(
                "calib/fit/prior.py",
                "    if link not in set(robot.all_link_names(tool=False)):\n"
                "        return math.inf",
                "    if False:\n        return math.inf",
            ),
        ),
        ("tests/test_prior.py",),
    ),
    Mutation(
        "coverage-in-radians",
        "PARAMS.json's covered joint ranges written in radians under *_deg names",
        (
            Edit(
                "calib/fit/coverage.py",
                "    lo, hi = np.degrees(q.min(axis=0)), np.degrees(q.max(axis=0))",
                "    lo, hi = q.min(axis=0), q.max(axis=0)",
            ),
        ),
        ("tests/test_real_campaigns.py::test_evaluate_warns_for_rows_outside_the_covered_ranges",),
    ),
    # --- issue 30: verifying a calibration later (calib/fit/registration.py) ------------------
    Mutation(
        "register-on-the-validation-rows",
        "h4 evaluate --register fits the frames on the rows it scores (a split file's "
        "validation rows), so the statistics are lowered by the degrees of freedom absorbed",
        (
            Edit(
                "calib/fit/registration.py",
                '    fit_rows = data.split("calibration") if has_split else data',
                '    fit_rows = data.split(split or "validation") if has_split else data',
            ),
        ),
        ("tests/test_sessions.py",),
    ),
    Mutation(
        "register-with-the-nominal-robot",
        "h4 evaluate --register drops the calibrated parameters: it judges the nominal robot",
        (
            Edit(
                "calib/fit/registration.py",
                "    P = cal.model.evaluate(q, cal.x).poses",
                "    P = cal.model.evaluate(q, 0 * cal.x).poses",
            ),
        ),
        ("tests/test_sessions.py",),
    ),
    Mutation(
        "register-refits-the-robot",
        "h4 evaluate --register refits the robot's parameters on the verification file too, "
        "so a calibration gone wrong reads as a good one",
        (
            Edit(
                "calib/fit/registration.py",
                "    reg = register_dataset(cal, fit_rows, frames)\n    errors",
                "    from calib.fit.fit_dataset import identify_dataset\n\n"
                "    cal = replace(cal, x=identify_dataset(cal.model, fit_rows).x)\n"
                "    reg = register_dataset(cal, fit_rows, frames)\n    errors",
            ),
        ),
        ("tests/test_sessions.py",),
    ),
    Mutation(
        "new-set-up-threshold-in-millimetres",
        "the refusal of a file of another set-up compares metres with 10 (mm meant): a probe "
        "mounted again 30 mm off is scored as a robot error of 30 mm instead of refused",
        (Edit("calib/fit/registration.py", "REFUSE_MISFIT = 0.01", "REFUSE_MISFIT = 10.0"),),
        ("tests/test_sessions.py",),
    ),
    Mutation(
        "iso9283-register-on-the-cycles",
        "h4 iso9283 --register fits the frames on the cycles themselves: the AP is absorbed",
        (
            Edit(
                "calib/use/iso9283.py",
                "    reg = register_dataset(cal, fit_rows, frames)",
                "    reg = register_dataset(cal, cycles, frames)",
            ),
        ),
        ("tests/test_sessions.py::test_iso9283_register_reproduces_the_ap_of_the_truth",),
    ),
    Mutation(
        "crossvalidate-register-in-sample",
        "h4 crossvalidate --register registers each half on the rows it scores",
        (
            Edit(
                "calib/fit/registration.py",
                "        reg = register_dataset(cal, data.subset(~scored), frames)",
                "        reg = register_dataset(cal, data.subset(scored), frames)",
            ),
        ),
        ("tests/test_sessions.py",),
    ),
    Mutation(
        "register-without-outlier-rejection",
        "h4 evaluate --register lets a tracker blunder move the frames (the real FANUC file's "
        "configuration c12, 2 mm off, shifts them)",
        (
            Edit(
                "calib/fit/registration.py",
                "    for _ in range(MAX_ROUNDS):",
                "    for _ in range(0):",
            ),
        ),
        ("tests/test_sessions.py", "tests/test_sessions_real.py"),
    ),
    Mutation(
        "session-2-same-tracker",
        "h4 simulate --session 2 leaves the tracker where session 1 had it",
        (
            Edit(
                "testbed/simulate.py",
                "        rng_tracker, rng_q, rng_noise, rng_points, rng_probes, rng_mount = later",
                "        _, rng_q, rng_noise, rng_points, rng_probes, rng_mount = later",
            ),
        ),
        ("tests/test_sessions.py::test_session_2_is_another_set_up_of_the_same_robot",),
    ),
    # --- mutants2 (issue 25, "places no one has looked yet"): the effects' statics and
    # field preset, coverage, the prior's report, model choice, the guard, h4 check ----------
    Mutation(
        "effects-backlash-drops-the-transmission-error",
        "with backlash on (the field preset) the transmission error is lost: the second solve "
        "takes the backlash offsets alone",
        (
            Edit(
                "testbed/effects_statics.py",
                "    offsets = offsets + backlash_offsets(eff",
                "    offsets = 0.0 * offsets + backlash_offsets(eff",
            ),
        ),
        EFFECTS_TESTS,
    ),
    Mutation(
        "effects-thermal-without-warm-up",
        "thermal growth at its end-of-campaign size from the first pose: no drift over time",
        (
            Edit(
                "testbed/effects_statics.py",
                "strains = eff.thermal_strain * t / eff.duration_s",
                "strains = eff.thermal_strain + 0.0 * t",
            ),
        ),
        EFFECTS_TESTS,
    ),
    Mutation(
        "effects-thermal-replaces-the-length-errors",
        "a warm robot forgets its links' own a and d errors: the growth replaces them",
        (
            Edit(
                "testbed/effects.py",
                "out[key] = out.get(key, 0.0) + strain * nominal",
                "out[key] = strain * nominal",
            ),
        ),
        EFFECTS_TESTS,
    ),
    Mutation(
        "effects-bend-hinge-at-mid-link",
        "the bending hinges at half the link with the stiffness meant for a third: the tip "
        "deflects 3/16 instead of 1/3 of F L^3 / EI",
        (Edit("testbed/effects.py", "BEND_AT = 1.0 / 3.0 ", "BEND_AT = 0.5 "),),
        EFFECTS_TESTS,
    ),
    Mutation(
        "effects-backlash-load-one-sided",
        "a gear loaded negatively (beyond the threshold) is treated as unloaded: its backlash "
        "follows the approach instead of the load",
        (
            Edit(
                "testbed/effects.py",
                "loaded = np.abs(load[:, j]) > effects.backlash_torque_Nm",
                "loaded = load[:, j] > effects.backlash_torque_Nm",
            ),
        ),
        EFFECTS_TESTS,
    ),
    Mutation(
        "effects-field-forearm-tube-of-the-upper-arm",
        "a plain arm's field preset bends the forearm with the upper arm's (thicker) tube",
        (
            Edit(
                "testbed/effects_field.py",
                "tube_EI(2.0 * serial_link_radius(robot, forearm))",
                "tube_EI(2.0 * serial_link_radius(robot, upper))",
            ),
        ),
        ("tests/test_testbed_effects_serial.py",),
    ),
    Mutation(
        "effects-field-tube-wall-counted-once",
        "the field preset's tube has an inner diameter of D (1 - wall), one wall too few",
        (
            Edit(
                "testbed/effects_field.py",
                'D * (1.0 - 2.0 * FIELD["tube_wall_per_diameter"])',
                'D * (1.0 - FIELD["tube_wall_per_diameter"])',
            ),
        ),
        ("tests/test_testbed_effects_serial.py",),
    ),
    Mutation(
        "effects-first-approach-not-from-home",
        "the campaign's first pose is taken as reached without a move: its backlash sits "
        "behind +1 whatever the move from home was",
        (
            Edit(
                "testbed/effects.py",
                "prev = np.vstack([np.asarray(robot.home)[None, :], q[:-1]])",
                "prev = np.vstack([q[:1], q[:-1]])",
            ),
        ),
        EFFECTS_TESTS,
    ),
    Mutation(
        "coverage-only-the-last-joint",
        "h4 evaluate / compensate warn only for rows outside the last joint's covered range",
        (
            Edit(
                "calib/fit/coverage.py",
                "        out |= (q[:, j] < lo",
                "        out = (q[:, j] < lo",
            ),
        ),
        ("tests/test_coverage.py",),
    ),
    Mutation(
        "prior-angle-sigma-in-radians",
        "PARAMS.json's prior angle_sigma_deg written in radians (0.0035 for 0.2 deg)",
        (
            Edit(
                "calib/fit/prior.py",
                '"angle_sigma_deg": math.degrees(angle),',
                '"angle_sigma_deg": angle,',
            ),
        ),
        ("tests/test_prior.py",),
    ),
    Mutation(
        "prior-lengths-get-the-angle-sigma",
        "the prior holds the link lengths by the angle's sigma read as metres (3.5 mm, not 2)",
        (
            Edit(
                "calib/fit/prior.py",
                "    if kind in LENGTH_KINDS:\n        return length",
                "    if kind in LENGTH_KINDS:\n        return angle",
            ),
        ),
        ("tests/test_prior.py",),
    ),
    Mutation(
        "model-choice-standard-deviation-for-error",
        "the one-standard-error rule's band is the folds' standard deviation, not the error of "
        "their mean: a model sqrt(K) times too far behind is still called as good",
        (
            Edit(
                "calib/fit/model_choice.py",
                "se = float(means.std(ddof=1) / math.sqrt(len(means)))",
                "se = float(means.std(ddof=1))",
            ),
        ),
        ("tests/test_model_choice.py",),
    ),
    Mutation(
        "model-choice-failed-folds-chosen",
        "h4 crossvalidate --model A,B chooses a model one of whose folds failed to fit",
        (
            Edit(
                "calib/fit/model_choice.py",
                "ok = [s for s in scores if not s.failed_folds and s.held_out_mean_mm is not None]",
                "ok = [s for s in scores if s.held_out_mean_mm is not None]",
            ),
        ),
        ("tests/test_model_choice.py",),
    ),
    Mutation(
        "guard-plain-model-keeps-joints",
        "the guard's fit without +gravity keeps +joints (which needs gravity): that fit "
        "fails, so gravity's extrapolation goes unguarded",
        (Edit("calib/fit/guard.py", '        kept = [o for o in kept if o != "joints"]\n', ""),),
        ("tests/test_residual.py::test_the_guards_plain_fits_drop_what_needs_the_option",),
    ),
    Mutation(
        "guard-without-noise-floor",
        "the guard flags options whose corrections are at the noise (no 5 sigma floor)",
        (
            Edit(
                "calib/fit/guard.py",
                "limit = GUARD_FACTOR * supported + GUARD_FLOOR_SIGMA * sigma",
                "limit = GUARD_FACTOR * supported",
            ),
        ),
        (
            "tests/test_residual.py::test_guard_limit_is_twice_the_supported_correction_plus_five_sigma",
        ),
    ),
    Mutation(
        "check-identifiability-of-every-split",
        "h4 check --model analyses the validation rows too: more rows than the fit will use",
        (
            Edit(
                "calib/fit/check.py",
                '    fit = data.split("calibration") if "split" in data.extra else data',
                "    fit = data",
            ),
        ),
        CHECK_TESTS,
    ),
    Mutation(
        "check-limit-finding-names-the-index",
        "h4 check names a joint beyond its limit by the row's index, not its line in the file",
        (
            Edit(
                "calib/fit/check.py",
                "                    data.line(i), c,",
                "                    int(i), c,",
            ),
        ),
        CHECK_TESTS,
    ),
    Mutation(
        "register-weighs-placeholder-orientations",
        "h4 evaluate --register on a position-only (SMR) file fits the frames to the identity "
        "rotations that stand in for its missing orientations",
        (Edit("calib/fit/registration.py", "    w[~has_rot, :3] = 0.0\n", ""),),
        ("tests/test_sessions.py",),
    ),
    Mutation(
        "cross-register-halves-by-row",
        "h4 crossvalidate --register deals rows, not configurations, into its two halves: a "
        "configuration's other SMRs register the frames its rows are scored in",
        (
            Edit(
                "calib/fit/registration.py",
                "    half = np.array([index[k] % 2 for k in keys])",
                "    half = np.arange(len(keys)) % 2",
            ),
        ),
        ("tests/test_sessions.py::test_cross_registered_keeps_a_configurations_smrs_together",),
    ),
    Mutation(
        "residual-lever-turned-the-wrong-way",
        "+residual moves an SMR off its probe by lever x dtheta, not dtheta x lever: a learned "
        "turn of the tool pushes the reflectors the wrong way",
        (
            Edit(
                "calib/fit/residual.py",
                "    A[:, 3:, :3] = -skew(lever)",
                "    A[:, 3:, :3] = skew(lever)",
            ),
        ),
        ("tests/test_residual_pieces.py",),
    ),
    Mutation(
        "residual-chord-of-the-sum",
        "+residual's kernel distance from cos(qa + qb): configurations far apart look alike",
        (
            Edit(
                "calib/fit/residual.py",
                "np.cos(qa) @ np.cos(qb).T + np.sin(qa) @ np.sin(qb).T",
                "np.cos(qa) @ np.cos(qb).T - np.sin(qa) @ np.sin(qb).T",
            ),
        ),
        (
            "tests/test_residual_pieces.py",
            "tests/test_residual.py::test_a_smooth_field_added_to_exact_data_is_learned_back",
        ),
    ),
    Mutation(
        "residual-nearest-is-itself",
        "+residual's leave-one-out counts a configuration as its own nearest neighbour: the "
        "taper of a lone configuration is never applied in the inner cross-validation",
        (
            Edit(
                "calib/fit/residual.py", "        np.fill_diagonal(d2, np.inf)\n", "        pass\n"
            ),
        ),
        ("tests/test_residual_pieces.py",),
    ),
    # --- the chunked fit at the smaller sizes of tests/test_chunked_fit.py (issue 25's speed)
    Mutation(
        "chunked-normals-without-the-last-chunk",
        "a campaign fitted by chunks (h4 calibrate on a large file) ignores its last poses",
        (
            Edit(
                "calib/fit/normal_equations.py",
                "            N += Jwt @ Jwt.T\n",
                "            N += Jwt @ Jwt.T if sl.stop < n else 0.0\n",
            ),
        ),
        ("tests/test_chunked_fit.py",),
    ),
    Mutation(
        "chunked-singular-pose-at-the-chunks-index",
        "a singular pose of a large campaign is named by its index in its chunk",
        (
            Edit(
                "calib/fit/normal_equations.py",
                "    return exc.shifted(start)\n",
                "    return exc\n",
            ),
        ),
        ("tests/test_chunked_fit.py",),
    ),
    # issue 28: the palletizer's loops (tests/test_palletizer.py)
    Mutation(
        "double-loop-derivative-misses-upper-arm",
        "the double loop's Jacobian forgets that a loop's upper arm turns its passive angles "
        "(Gauss-Newton on a palletizer stalls or crawls)",
        (
            Edit(
                "calib/robot/double_loop.py",
                'D = d["phi_u"][:, k, None] * dpu + d["phi_c"][:, k, None] * dpc',
                'D = d["phi_c"][:, k, None] * dpc + 0.0 * dpu',
            ),
        ),
        ("tests/test_palletizer.py::test_jacobian_is_the_derivative_of_the_model",),
    ),
    Mutation(
        "double-loop-swaps-crank-and-upper-arm-lengths",
        "a loop closes with its crank's and upper arm's lengths exchanged (the levelled plate "
        "tilts with the arm: the twin's probe is mm away)",
        (
            Edit(
                "calib/robot/double_loop.py",
                'pu, pc, lengths["upper_arm"], lengths["crank"], lengths["coupler"],',
                'pu, pc, lengths["crank"], lengths["upper_arm"], lengths["coupler"],',
            ),
        ),
        ("tests/test_palletizer.py", "-k", "twin_probe or flange_stays"),
    ),
    Mutation(
        "equivalent-chain-coupled-row-sign",
        "the 5-row chain turns the wrist plate with the forearm instead of back (the serial "
        "model of a palletizer tilts its flange)",
        (
            Edit(
                "calib/robot/double_loop.py",
                "coeffs = tuple(round(float(c), 12) for c in sol[:-1])",
                "coeffs = tuple(round(-float(c), 12) for c in sol[:-1])",
            ),
        ),
        ("tests/test_palletizer.py", "-k", "equivalent_serial"),
    ),
    Mutation(
        "joint-solve-loop-angle-as-joint-difference",
        "compensation takes the loop angle for q_upper - q_crank, not through the joint map (a "
        "palletizer's is 90 deg + ax2 - ax3: most of its reachable targets refused)",
        (
            Edit(
                "calib/use/joint_solve.py",
                "    gamma = float(gamma_of(robot, q)[0])\n",
                "    gamma = float(q[robot.joint_index(robot.link(p.upper_arm).variable or '')]\n"
                "                  - q[robot.joint_index(robot.link(p.crank).variable or '')])\n",
            ),
        ),
        ("tests/test_palletizer_compensation.py", "-k", "every_target"),
    ),
    Mutation(
        "experiments-fit-a-level-flange-without-the-probe-offset",
        "the experiments fit a palletizer without the probe's offset (the registration puts the "
        "probe at the flange's height: compensation and ISO 9283 several times worse)",
        (
            Edit(
                "testbed/experiments/twins.py",
                "    return np.asarray(tool_T, float) if robot.extra_loops else None\n",
                "    return None\n",
            ),
        ),
        ("tests/test_palletizer_experiments.py", "-k", "compensation_experiment"),
    ),
    Mutation(
        "loops-twin-commanded-without-gravity",
        "the experiments command a palletizer's twin through its kinematics alone (no statics: "
        "the compensated joints are judged on a robot that does not sag)",
        (
            Edit(
                "testbed/double_loop_model.py",
                "        probe, _ = static_poses(self.twin, np.atleast_2d(q), qpos_out=out)\n",
                "        probe, _ = closed_poses(self.twin, np.atleast_2d(q))\n"
                "        out.append(np.zeros((len(probe), self.twin.model.nq)))\n",
            ),
        ),
        ("tests/test_palletizer_experiments.py", "-k", "twins_statics"),
    ),
    Mutation(
        "experiment-works-before-refusing-loops",
        "an experiment that cannot take a [[loops]] robot starts simulating and fails later "
        "with a parameter error instead of saying so in one line",
        (
            Edit(
                "testbed/experiments/runner.py",
                "    if robot.extra_loops and not loops:\n",
                "    if False:\n",
            ),
        ),
        ("tests/test_palletizer_experiments.py", "-k", "refuses_before"),
    ),
    Mutation(
        "twin-leaves-a-loop-open",
        "the palletizer's twin closes only its first loops (the wrist plate hangs free)",
        (
            Edit(
                "testbed/double_loop_model.py",
                "    for lp in s.loops:\n        held = ",
                "    for lp in s.loops[:-1]:\n        held = ",
            ),
        ),
        ("tests/test_palletizer.py", "-k", "twin_probe"),
    ),
    Mutation(
        "twin-statics-without-gravity",
        "the palletizer twin's statics forgets the weight (no deflection: the gravity form "
        "is never tested against anything)",
        (
            Edit(
                "testbed/double_loop_model.py",
                "f = -bias[fd] - K * (d.qpos[fq] - x_cmd) + C.T @ lam",
                "f = -0.0 * bias[fd] - K * (d.qpos[fq] - x_cmd) + C.T @ lam",
            ),
        ),
        ("tests/test_palletizer.py", "-k", "statics"),
    ),
    Mutation(
        "gravity-form-without-g4",
        "Model 5 of a palletizer lacks the sin term of the lower arm (the paper's Model 4 again)",
        (
            Edit(
                "calib/robot/double_loop.py",
                'if gain == "G4" and gains < 4:',
                'if gain == "G4":',
            ),
        ),
        ("tests/test_palletizer.py", "-k", "gains"),
    ),
    Mutation(
        "loops-share-a-passive-link",
        "a description whose two loops close the same passive link loads (one loop's angle "
        "overwrites the other's)",
        (
            Edit(
                "calib/robot/loop_checks.py",
                "            if name in closed:",
                "            if False:",
            ),
        ),
        ("tests/test_palletizer.py", "-k", "bad_loops"),
    ),
    # issue 28: data in and out for a [[loops]] robot (tests/test_palletizer_io.py)
    Mutation(
        "pallet-simulate-ignores-gravity",
        "h4 simulate --robot abb_irb460 closes the loops kinematically with gravity on (no "
        "deflection in the data: the compliance and gravity forms are never exercised)",
        (Edit("testbed/double_loop_sim.py", "    if true.physics.gravity:\n", "    if False:\n"),),
        (IO, "-k", "with_gravity"),
    ),
    Mutation(
        "pallet-error-names-chain-only",
        "a palletizer's error set names only the flange's path (the loops' rods and bracket "
        "refused, their errors never simulated)",
        (
            Edit(
                "testbed/parameters.py",
                "    if robot.has_double_loop:\n        from calib.robot"
                ".double_loop import double_loop_structure\n\n        return",
                "    if False:\n        from calib.robot.double_loop import double_loop_structure"
                "\n\n        return",
            ),
        ),
        (IO, "-k", "generic_path"),
    ),
    Mutation(
        "registration-ignores-known-tool-height",
        "--tool-mm is taken but the registration splits a level flange's height as before "
        "(the probe at the flange: 0.1 mm left on a palletizer)",
        (
            Edit(
                "calib/fit/rigid.py",
                "if tool_position is None else np.asarray(tool_position, float)",
                "if True else np.asarray(tool_position, float)",
            ),
        ),
        (IO, "-k", "level_flange or undetermined_height"),
    ),
    Mutation(
        "target-registration-ignores-known-offset",
        "with SMRs, --tool-mm does not reach the targets' registration (the first target's "
        "height on a level flange stays the minimum-norm split)",
        (
            Edit(
                "calib/fit/target_rows.py",
                "    if known is not None:  # move along",
                "    if False:  # move along",
            ),
        ),
        (IO, "-k", "undetermined_height"),
    ),
    Mutation(
        "pallet-mjcf-tracker-not-inverted",
        "the palletizer's MJCF twin puts its tracker site at the measurement-from-base frame "
        "instead of its inverse",
        (
            Edit(
                "testbed/export_double_loop.py",
                "    tracker = invert_transforms(base)",
                "    tracker = base",
            ),
        ),
        (IO, "-k", "mjcf_twin"),
    ),
    Mutation(
        "pallet-mjcf-drops-loop-lengths",
        "the palletizer's MJCF twin leaves out the identified loop lengths with the tilts",
        (
            Edit(
                "testbed/export_double_loop.py",
                "values = {k: base.value(k) for k in OUT_OF_PLANE}",
                'values = {k: base.value(k) for k in (*OUT_OF_PLANE, "a")}',
            ),
        ),
        (IO, "-k", "mjcf_twin"),
    ),
    Mutation(
        "pallet-urdf-not-refused",
        "a palletizer's double-loop calibration is written as a URDF that holds none of its loops",
        (
            Edit(
                "calib/use/urdf.py",
                'if robot.has_double_loop and cal.model.structure.kind != "serial":',
                "if False:",
            ),
        ),
        (IO, "-k", "urdf_refused"),
    ),
    Mutation(
        "pallet-serial-fold-breaks-parallelograms",
        "a palletizer's serial model folds a side's length into one side of its parallelogram "
        "only (the written description's wrist plate no longer stays level)",
        (Edit("calib/use/export.py", '                entry["a"].append((y, "a"))\n', ""),),
        (IO, "-k", "urdf_refused"),
    ),
    Mutation(
        "pallet-serial-fold-forgets-levelled-turn",
        "a palletizer's serial model's joint offsets before the wrist plate are folded without "
        "turning the levelled plate along (the description's plate keeps its old heading)",
        (Edit("calib/use/export.py", '        add(upper, "theta", turned)', "        pass"),),
        (IO, "-k", "urdf_refused"),
    ),
    Mutation(
        "pallet-table-without-off-chain-links",
        "the controller table of a palletizer leaves out its loops' rods, bracket and triangle",
        (
            Edit(
                "calib/use/export.py",
                "links[-1:-1] = [lk for lk in robot.links if lk.name not in listed]",
                "links[-1:-1] = []",
            ),
        ),
        (IO, "-k", "table_lists"),
    ),
    Mutation(
        "registration-solves-a-singular-split",
        "registering a palletizer's frames raises LinAlgError (the level flange makes the "
        "translations' normal matrix singular)",
        (Edit("calib/fit/rigid.py", "    if np.linalg.cond(N) > 1e12:", "    if False:"),),
        ("tests/test_palletizer.py", "-k", "registration"),
    ),
    # (issue 29, kernelsplit: the compiled chain, four-bar, screws and combine of
    # calib/robot/kernels.py were retired; their mutations are rewritten to the code that now
    # does that work, the numpy chain and Jacobian or the one pass of kernels_pose.py)
    Mutation(
        "chain-batch-wrong-column",
        "the batched chain (the frames of a spatial loop and of Evaluation.frames) turns each "
        "frame's x axis by its own x instead of its y (issue 29)",
        (
            Edit(
                "calib/robot/chain_batch.py",
                "    np.add(work[0, 0], work[1, 1], out=Gr_i[0])  # x' = c x + s y",
                "    np.add(work[0, 0], work[1, 0], out=Gr_i[0])  # x' = c x + s y",
            ),
        ),
        ("tests/test_fast_path.py::test_batched_chain_equals_a_product_of_dh_matrices",),
    ),
    Mutation(
        "chain-batch-a-for-d",
        "the compiled chain (the one pass's link matrices) moves each origin by d along x' and "
        "a along z (issue 29)",
        (
            Edit(
                "calib/robot/kernels.py",
                "    CT[3, 0], CT[3, 2], CT[3, 3] = a, d, 1.0",
                "    CT[3, 0], CT[3, 2], CT[3, 3] = d, a, 1.0",
            ),
        ),
        ("tests/test_fused.py", "-k", "one_pass"),
    ),
    Mutation(
        "chain-batch-upper-arm-after-crank",
        "the loop's upper arm hangs off the frame after the crank, not before it (issue 29)",
        (
            Edit(
                "calib/robot/kinematics.py",
                "        chain_batch.step(G[k], cos[L], sin[L], CT[L], np.empty_like(G[0]), ua,",
                "        chain_batch.step(G[k + 1], cos[L], sin[L], CT[L], np.empty_like(G[0]),"
                " ua,",
            ),
        ),
        ("tests/test_fast_path.py::test_evaluation_equals_the_saved_one",),
    ),
    Mutation(
        "small-fits-load-numba",
        "every fit loads numba and the compiled kernels, small ones too: a command on a small "
        "file pays about 0.5 s of CPU for them (issue 29)",
        (
            Edit(
                "calib/robot/chain_batch.py",
                "    if poses >= COMPILED_MIN_POSES:",
                "    if poses < COMPILED_MIN_POSES:",
            ),
        ),
        ("tests/test_kernels.py", "-k", "large_fit"),
    ),
    Mutation(
        "closure-kernel-lever-derivative",
        "the compiled four-bar's (the one pass's) lever angle derivative by the upper arm's "
        "angle is psi4's, not psi4 - psi3's: the Jacobian's columns through it are wrong "
        "(issue 29)",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "        fac[0, t], fac[1, t] = d3, -a_u * s3u / q4 - d3",
                "        fac[0, t], fac[1, t] = d3, -a_u * s3u / q4",
            ),
        ),
        ("tests/test_fused.py", "-k", "one_pass"),
    ),
    Mutation(
        "screw-kernel-beta-about-the-origin-before",
        "the chain's screws (a spatial loop's Jacobian, the numpy path's) turn beta about the "
        "origin before the link, not after it (issue 29)",
        (
            Edit(
                "calib/robot/jacobian.py", "    lever[2] = lever[1]\n", "    lever[2] = lever[0]\n"
            ),
        ),
        ("tests/test_kernels.py", "-k", "screws"),
    ),
    Mutation(
        "jacobian-terms-closure-factor-swapped",
        "the Jacobian's closure share pairs the coupler's screw with the lever's derivative "
        "(issue 29)",
        (
            Edit(
                "calib/robot/jacobian.py",
                "        return [(j, theta + slot[cz.coupler], d, f), "
                "(j, theta + slot[cz.lever], d + 1, f)]",
                "        return [(j, theta + slot[cz.coupler], d + 1, f), "
                "(j, theta + slot[cz.lever], d, f)]",
            ),
        ),
        ("tests/test_fast_path.py::test_evaluation_equals_the_saved_one",),
    ),
    Mutation(
        "fit-residuals-no-quaternion",
        "the compiled residuals keep the skew part's rotation vector beyond 3 rad, where it "
        "is rounding (issue 29)",
        (
            Edit(
                "calib/fit/rigid.py",
                "    if kernels.pose_residuals(predicted, positions, rotations, out):",
                "    if False:",
            ),
        ),
        ("tests/test_kernels.py", "-k", "residuals"),
    ),
    Mutation(
        "base-kernel-d-along-the-first-z",
        "the compiled base frame moves d0 along the measurement frame's z, not the turned one "
        "(issue 29)",
        (
            Edit(
                "calib/robot/kernels.py",
                "        B[r, 3] = o + zb * e[5]",
                "        B[r, 3] = o + z0 * e[5]",
            ),
        ),
        ("tests/test_kernels.py", "-k", "base_frame"),
    ),
    Mutation(
        "parameter-major-gradient-misread",
        "the normal equations' gradient pairs the Jacobian's rows with the wrong residuals "
        "(issue 29)",
        (
            Edit(
                "calib/fit/gauss_newton.py",
                "            return Jwt @ rw.T.reshape(-1)",
                "            return Jwt @ rw.reshape(-1)",
            ),
        ),
        ("tests/test_fast_path.py::test_fit_equals_the_saved_one",),
    ),
    Mutation(
        "chunked-gradient-misread",
        "the chunked normal equations pair the Jacobian's rows with the wrong residuals (issue 29)",
        (
            Edit(
                "calib/fit/normal_equations.py",
                "            b += Jwt @ (r[sl] * self.row_w[sl]).T.reshape(-1)",
                "            b += Jwt @ (r[sl] * self.row_w[sl]).reshape(-1)",
            ),
        ),
        ("tests/test_fast_path.py::test_fit_equals_the_saved_one",),
    ),
    Mutation(
        "fold-workers-out-of-order",
        "h4 crossvalidate --workers reports the folds in another order than the serial run "
        "(issue 29)",
        (
            Edit(
                "calib/fit/fold_workers.py",
                "        for f in futures:",
                "        for f in reversed(futures):",
            ),
        ),
        ("tests/test_crossvalidate.py::test_folds_on_dask_workers_equal_the_serial_run",),
    ),
    # --- issue 24 finding 14: evaluate and check by chunks of rows -------------------------
    Mutation(
        "chunk-boundary-drops-a-row",
        "a big file's evaluation silently leaves out the last row of every chunk",
        (
            Edit(
                "calib/data/dataset.py",
                "        block = list(itertools.islice(records, size))\n        if not block:\n"
                "            break\n        seen = True",
                "        block = list(itertools.islice(records, size))[: max(size - 1, 1)]\n"
                "        if not block:\n            break\n        seen = True",
            ),
        ),
        ("tests/test_chunked_evaluate.py",),
    ),
    Mutation(
        "orientation-errors-of-each-chunk-at-the-start",
        "h4 evaluate's orientation statistics mix the rows of the last chunk with memory never "
        "written (each chunk's errors stored from the first row on)",
        (
            Edit(
                "calib/fit/evaluation.py",
                "        rot = slice(done, done + len(part.angle))",
                "        rot = slice(0, len(part.angle))",
            ),
        ),
        ("tests/test_chunked_evaluate.py",),
    ),
    Mutation(
        "check-misfit-of-the-last-chunk",
        "h4 check's nominal misfit is that of the last chunk of rows, not of the file",
        (
            Edit(
                "calib/fit/evaluation.py",
                "    if len(parts) == 1:\n        return parts[0]\n    return PoseErrors(",
                "    if len(parts) >= 1:\n        return parts[-1]\n    return PoseErrors(",
            ),
        ),
        ("tests/test_chunked_evaluate.py",),
    ),
    Mutation(
        "joint-limit-row-within-its-chunk",
        "a joint outside its limits in a big file is named by its row within a chunk",
        (
            Edit(
                "calib/fit/plausibility.py",
                "        part = joints_into_limits(robot, data.q[sl], where, lines[sl], radians)",
                "        part = joints_into_limits(robot, data.q[sl], where, None, radians)",
            ),
        ),
        ("tests/test_chunked_evaluate.py",),
    ),
    # issue 29: warm starts (calib/fit/warm_start.py)
    Mutation(
        "rejection-refit-from-nominal",
        "each refit of the outlier rejection starts again from the nominal robot (slower)",
        (
            Edit(
                "calib/fit/identify.py",
                "start = replace(options, base_T=c.base_T, tool_T=c.tool_T, x0=c.x)",
                "start = replace(options, base_T=c.base_T, tool_T=c.tool_T)",
            ),
        ),
        ("tests/test_warm_start.py",),
    ),
    Mutation(
        "rejection-refit-of-targets-from-nominal",
        "each refit of a file of targets' rejection starts again from the registered nominal",
        (
            Edit(
                "calib/fit/targets.py",
                "new = _fit(replace(f.problem, rows=rows.subset(kept)), f.x, options, drop)",
                "new = _fit(replace(f.problem, rows=rows.subset(kept)), f.problem.start(), "
                "options, drop)",
            ),
        ),
        ("tests/test_warm_start.py",),
    ),
    Mutation(
        "crossvalidate-folds-cold",
        "every cross-validation fold starts from the nominal robot, not the fit of every row",
        (
            Edit(
                "calib/fit/crossvalidation.py",
                "start = full_start(model, data, options) if warm else None",
                "start = None",
            ),
        ),
        ("tests/test_warm_start.py",),
    ),
    Mutation(
        "warm-start-frames-registered-at-the-start",
        "a warm-started fit registers its frames at the start vector: with the prior another "
        "problem, the folds' held-out errors move",
        (
            Edit(
                "calib/fit/identify.py",
                "        if options.base_T is None or options.tool_T is None:  # registered as "
                "from nominal",
                "        if False:",
            ),
        ),
        ("tests/test_warm_start.py",),
    ),
    Mutation(
        "guard-plain-fits-cold",
        "a fold's fits without each option (the guard) start from the nominal robot",
        (
            Edit(
                "calib/fit/crossvalidation.py",
                "guard = _guard(cal, model, train, test, options, bounds, own)",
                "guard = _guard(cal, model, train, test, options, bounds, None)",
            ),
        ),
        ("tests/test_warm_start.py",),
    ),
    Mutation(
        "without-rejection-refit-cold",
        "a fold's fit without rejection starts from the nominal robot",
        (
            Edit(
                "calib/fit/crossvalidation.py",
                "without_rejection=_without_rejection(cal, model, train, test, options, bounds, "
                "own),",
                "without_rejection=_without_rejection(cal, model, train, test, options, bounds),",
            ),
        ),
        ("tests/test_warm_start.py",),
    ),
    Mutation(
        "warm-start-dropped-not-named",
        "a fold fitted without the full fit's unidentifiable parameters does not name them",
        (
            Edit(
                "calib/fit/identify.py",
                "        if dropped:\n            cal = replace(cal, dropped=",
                "        if False:\n            cal = replace(cal, dropped=",
            ),
        ),
        ("tests/test_warm_start.py",),
    ),
    Mutation(
        "local-blocks-held-out-block-last",
        "the local scores of SMR rows hold out another configuration than the one scored",
        (
            Edit(
                "calib/fit/residual_scores.py",
                "        self.nb = _self_first(nb)",
                "        self.nb = _self_first(nb)[:, ::-1]",
            ),
        ),
        ("tests/test_rejection_scale.py",),
    ),
    Mutation(
        "local-blocks-never-by-default",
        "SMR campaigns beyond EXACT_UP_TO configurations keep the cubic dense scores",
        (
            Edit(
                "calib/fit/residual_scores.py",
                "        local = len(w.centres) > EXACT_UP_TO",
                "        local = one_row and len(w.centres) > EXACT_UP_TO",
            ),
        ),
        ("tests/test_rejection_scale.py",),
    ),
    # --- review 3 (independent review of code added on 2026-12-22/23) ---------------------------
    Mutation(
        "table-nul-byte-row-off-by-one",
        "a NUL byte is named one row before the row that holds it",
        (
            Edit(
                "calib/data/table.py",
                "                line = newlines + _line_breaks(block, nul, after_cr) + 1",
                "                line = newlines + _line_breaks(block, nul, after_cr)",
            ),
        ),
        ("tests/test_review3.py", "tests/test_dataset_fuzz.py", "tests/test_cli_mistakes.py"),
    ),
    Mutation(
        "table-newlines-of-the-first-block-only",
        "a bad byte past the first MiB of a big file is named by its row within its block",
        (
            Edit(
                "calib/data/table.py",
                "            newlines += _line_breaks(block, len(block), after_cr)\n",
                "",
            ),
        ),
        ("tests/test_review3.py", "tests/test_dataset_fuzz.py", "tests/test_cli_mistakes.py"),
    ),
    Mutation(
        "table-lone-cr-no-line-break",
        "an encoding error in a CR-only file (Excel for Mac) is named row 1 (a real bug of "
        "review 3)",
        (
            Edit(
                "calib/data/table.py",
                '    n = part.count(b"\\n") + part.count(b"\\r") - part.count(b"\\r\\n")',
                '    n = part.count(b"\\n")',
            ),
        ),
        ("tests/test_review3.py", "tests/test_dataset_fuzz.py"),
    ),
    Mutation(
        "table-crlf-across-blocks-counted-twice",
        "a CR LF split across two blocks of a big file counts as two line breaks",
        (
            Edit(
                "calib/data/table.py",
                '    return n - 1 if after_cr and part.startswith(b"\\n") else n',
                "    return n",
            ),
        ),
        ("tests/test_review3.py", "tests/test_dataset_fuzz.py"),
    ),
    Mutation(
        "table-duplicate-column-numbered-from-0",
        "a duplicated header column is named by 0-based column numbers",
        (
            Edit(
                "calib/data/table.py",
                "appears twice in the header (columns {seen[h] + 1} and",
                "appears twice in the header (columns {seen[h]} and",
            ),
        ),
        ("tests/test_review3.py", "tests/test_dataset_fuzz.py", "tests/test_cli_mistakes.py"),
    ),
    Mutation(
        "first-seen-ids-not-inverted",
        "configurations numbered by the argsort of their first rows, not by their order",
        (
            Edit(
                "calib/data/table.py",
                '    rank[np.argsort(first, kind="stable")] = np.arange(len(first))',
                '    rank = np.argsort(first, kind="stable")',
            ),
        ),
        (
            "tests/test_review3.py",
            "tests/test_check_findings.py",
            "tests/test_repeated_configurations.py",
        ),
    ),
    Mutation(
        "spans-drop-a-last-single-row",
        "a file of k * chunk + 1 rows loses its last row in chunked work",
        (
            Edit(
                "calib/data/table.py",
                "    for start in range(0, n, step):",
                "    for start in range(0, n - 1, step):",
            ),
        ),
        ("tests/test_review3.py", "tests/test_chunked_evaluate.py"),
    ),
    Mutation(
        "rows-per-chunk-zero-accepted",
        "H4_ROWS_PER_CHUNK=0 gives a traceback (range step 0) instead of a one-line error",
        (Edit("calib/data/table.py", "    if value < 1:\n", "    if value < 0:\n"),),
        ("tests/test_review3.py", "tests/test_chunked_evaluate.py"),
    ),
    Mutation(
        "iso9283-cube-live-candidates-misindexed",
        "the ISO cube's side-by-side bisections give a dropped candidate's answer to another "
        "(the live candidates taken as the first ones): a smaller cube, or one off centre",
        (
            Edit(
                "testbed/experiments/iso9283.py",
                "        k = np.flatnonzero(live)\n",
                "        k = np.arange(int(live.sum()))\n",
            ),
        ),
        ("tests/test_iso9283.py", "-m", "not slow"),
    ),
    Mutation(
        "iso9283-cube-bisection-bounds-swapped",
        "the ISO cube's bisection moves the upper bound where the cube is reachable",
        (
            Edit(
                "testbed/experiments/iso9283.py",
                "        lo[k[ok]] = mid[ok]\n        hi[k[~ok]] = mid[~ok]\n",
                "        lo[k[~ok]] = mid[~ok]\n        hi[k[ok]] = mid[ok]\n",
            ),
        ),
        ("tests/test_iso9283.py", "-m", "not slow"),
    ),
    Mutation(
        "iso9283-cubes-rows-mixed",
        "the ISO cube's reachability of several cubes in one compensate reads the rows the "
        "wrong way: each answer mixes the cubes' points",
        (
            Edit(
                "testbed/experiments/iso9283.py",
                "    return np.asarray(comp.ok.reshape(len(edges), n).all(axis=1))\n",
                "    return np.asarray(comp.ok.reshape(n, len(edges)).all(axis=0))\n",
            ),
        ),
        ("tests/test_iso9283.py", "-m", "not slow"),
    ),
    Mutation(
        "iso9283-moved-joints-unchecked",
        "h4 iso9283 takes the command pose of a pose's first cycle while other cycles were "
        "commanded to other joints",
        (
            Edit(
                "calib/use/iso9283.py",
                "        if moved.size:\n",
                "        if False:\n",
            ),
        ),
        ("tests/test_review3.py", "tests/test_iso9283.py", "-m", "not slow"),
    ),
    Mutation(
        "iso9283-duplicate-cycle-overwrites",
        "a pose measured twice in one cycle: the second row silently replaces the first",
        (Edit("calib/use/iso9283.py", "        if c in by_pose[pid]:\n", "        if False:\n"),),
        ("tests/test_review3.py", "tests/test_iso9283.py", "-m", "not slow"),
    ),
    Mutation(
        "iso9283-unknown-pose-id-unchecked",
        "a pose_id other than P1-P5 gives a KeyError traceback",
        (Edit("calib/use/iso9283.py", "        if pid not in by_pose:\n", "        if False:\n"),),
        ("tests/test_review3.py", "tests/test_iso9283.py", "-m", "not slow"),
    ),
    Mutation(
        "iso9283-one-cycle-names-no-file",
        "h4 iso9283 on one cycle per pose: a refusal that names no file (a real bug of review 3)",
        (
            Edit(
                "calib/use/iso9283.py",
                "        if len(idx) < 2:  # pose_figures' refusal",
                "        if False:  # pose_figures' refusal",
            ),
        ),
        ("tests/test_review3.py", "tests/test_iso9283.py", "-m", "not slow"),
    ),
    Mutation(
        "iso9283-cycle-not-a-number-unchecked",
        "a cycle cell that is not a whole number gives a ValueError traceback",
        (
            Edit(
                "calib/use/iso9283.py",
                "        except ValueError:\n            raise CalibError(\n"
                '                f"{where}: row {line}, column cycle:',
                "        except KeyError:\n            raise CalibError(\n"
                '                f"{where}: row {line}, column cycle:',
            ),
        ),
        ("tests/test_review3.py", "tests/test_iso9283.py", "-m", "not slow"),
    ),
    Mutation(
        "params-reflection-accepted",
        "a PARAMS.json whose base_T is a mirror image (det -1) is loaded",
        (
            Edit(
                "calib/fit/params_check.py",
                "atol=1e-6) or np.linalg.det(R) < 0:",
                "atol=1e-6):",
            ),
        ),
        ("tests/test_review3.py", "tests/test_params_load.py"),
    ),
    Mutation(
        "params-last-row-unchecked",
        "a PARAMS.json frame whose last row is not 0 0 0 1 is loaded",
        (
            Edit(
                "calib/fit/params_check.py",
                "    if not np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0]):",
                "    if False:",
            ),
        ),
        ("tests/test_review3.py", "tests/test_params_load.py"),
    ),
    Mutation(
        "params-zero-sigma-accepted",
        "a PARAMS.json with sigma_position_m 0 is loaded (a division by zero later)",
        (
            Edit(
                "calib/fit/params_check.py",
                "    if v < 0 or (v == 0 and not zero):",
                "    if v < 0:",
            ),
        ),
        ("tests/test_review3.py", "tests/test_params_load.py"),
    ),
    Mutation(
        "params-gain-bounded-as-an-angle",
        "a compliance gain of 5 rad of deflection (an edited file) is loaded",
        (
            Edit(
                "calib/fit/params_check.py",
                '        else:\n            bound, unit = MAX_OTHER, "rad of joint deflection"',
                '        else:\n            bound, unit = MAX_ANGLE, "rad of joint deflection"',
            ),
        ),
        ("tests/test_review3.py", "tests/test_params_load.py"),
    ),
    Mutation(
        "cli-noise-deg-taken-as-radians",
        "h4 calibrate --noise-deg 0.01 weights orientation rows by 0.01 rad",
        (
            Edit(
                "calib/cli/common.py",
                '        sigma_rot=math.radians(_positive(args.noise_deg, "--noise-deg")),',
                '        sigma_rot=_positive(args.noise_deg, "--noise-deg"),',
            ),
        ),
        ("tests/test_review3.py", "tests/test_fit_options.py", "tests/test_cli.py"),
    ),
    Mutation(
        "cli-max-deviation-mm-taken-as-metres",
        "h4 calibrate --max-deviation-mm 5 allows 5 m link deviations",
        (
            Edit(
                "calib/cli/common.py",
                '        _positive(args.max_deviation_mm, "--max-deviation-mm") * 1e-3,',
                '        _positive(args.max_deviation_mm, "--max-deviation-mm"),',
            ),
        ),
        ("tests/test_review3.py", "tests/test_cli.py"),
    ),
    Mutation(
        "cli-max-deviation-deg-taken-as-radians",
        "h4 calibrate --max-deviation-deg 1 allows 1 rad angle deviations",
        (
            Edit(
                "calib/cli/common.py",
                '        math.radians(_positive(args.max_deviation_deg, "--max-deviation-deg")),',
                '        _positive(args.max_deviation_deg, "--max-deviation-deg"),',
            ),
        ),
        ("tests/test_review3.py", "tests/test_cli.py"),
    ),
    Mutation(
        "selection-validation-woodbury-sign",
        "the validation criterion's look-ahead adds the Woodbury correction instead of "
        "subtracting it",
        (
            Edit(
                "calib/design/criteria.py",
                "        t = np.maximum(float(np.trace(C)) - sign * dt, 1e-300)",
                "        t = np.maximum(float(np.trace(C)) + sign * dt, 1e-300)",
            ),
        ),
        ("tests/test_selection.py",),
    ),
    Mutation(
        "selection-o1-diagonal-not-updated",
        "O1's look-ahead divides by the diagonal of the information before the candidate",
        (
            Edit(
                "calib/design/criteria.py",
                '    diag = np.diag(M)[None, :] + sign * np.einsum("nrp,nrp->np", B, B)  # O1',
                "    diag = np.diag(M)[None, :] + 0 * B[:, 0, :]  # O1",
            ),
        ),
        ("tests/test_selection.py",),
    ),
    Mutation(
        "selection-o1-rows-not-updated",
        "O1's look-ahead counts the rows before the candidate",
        (
            Edit(
                "calib/design/criteria.py",
                "    rows2 = rows + int(sign) * (",
                "    rows2 = rows + 0 * (",
            ),
        ),
        ("tests/test_selection.py",),
    ),
    Mutation(
        "selection-gamma-margin-widens",
        "design's gamma_margin widens the loop-angle limits instead of shrinking them",
        (
            Edit(
                "calib/design/criteria.py",
                "(g < glo + self.gamma_margin - 1e-12) | (\n"
                "                g > ghi - self.gamma_margin + 1e-12",
                "(g < glo - self.gamma_margin - 1e-12) | (\n"
                "                g > ghi + self.gamma_margin + 1e-12",
            ),
        ),
        ("tests/test_review3.py", "tests/test_selection.py"),
    ),
    Mutation(
        "statistics-t-with-n-degrees-of-freedom",
        "a seed study's confidence interval uses n degrees of freedom, not n - 1",
        (
            Edit(
                "calib/fit/statistics.py",
                "stats.t.ppf(0.5 + level / 2, n - 1)",
                "stats.t.ppf(0.5 + level / 2, n)",
            ),
        ),
        ("tests/test_statistics.py",),
    ),
    Mutation(
        "statistics-pairwise-ties-counted",
        "a tie between two models counts as a win for both",
        (
            Edit(
                "calib/fit/statistics.py",
                "sum(1 for row in rows if row[a] < row[b])",
                "sum(1 for row in rows if row[a] <= row[b])",
            ),
        ),
        ("tests/test_statistics.py",),
    ),
    Mutation(
        "weights-position-rows-dropped-for-no-orientation",
        "rows of a pose without orientation: its position rows dropped instead of its "
        "orientation rows",
        (
            Edit(
                "calib/fit/weights.py",
                "        keep[~np.asarray(has_orientation), :3] = False",
                "        keep[~np.asarray(has_orientation), 3:] = False",
            ),
        ),
        ("tests/test_position_only.py", "tests/test_identifiability.py"),
    ),
    Mutation(
        "table-header-refused-before-malformed-csv",
        "a file with a bad header and malformed CSV further down is refused for its header, "
        "not as the whole-file read refused it (malformed CSV first)",
        (Edit("calib/data/table.py", "    for _ in records:\n        pass\n", ""),),
        ("tests/test_review3.py", "tests/test_chunked_evaluate.py", "tests/test_dataset_fuzz.py"),
    ),
    Mutation(
        "table-row-of-blanks-kept",
        "a row of spaces (a spreadsheet's empty line) is read as a row of empty cells",
        (
            Edit(
                "calib/data/table.py",
                "                    if any(c.strip() for c in row):",
                "                    if row:",
            ),
        ),
        ("tests/test_review3.py", "tests/test_dataset_fuzz.py", "tests/test_cli_mistakes.py"),
    ),
    Mutation(
        "few-measurements-counts-rejected-rows",
        "the too-few-measurements doubt counts the rows the rejection removed",
        (
            Edit(
                "calib/fit/plausibility.py",
                "    rows, distinct = _distinct_rows(keep, has_rot, configurations)",
                "    rows, distinct = _distinct_rows(np.ones(n, bool), has_rot, configurations)",
            ),
        ),
        ("tests/test_review3.py", "tests/test_repeated_configurations.py"),
    ),
    Mutation(
        "few-measurements-orientation-of-rejected-rows",
        "a configuration counts 3 orientation residuals when only a rejected row had one",
        (
            Edit(
                "calib/fit/plausibility.py",
                "    rotated = set(c[keep & has_rot].tolist())",
                "    rotated = set(c[has_rot].tolist())",
            ),
        ),
        ("tests/test_review3.py", "tests/test_repeated_configurations.py"),
    ),
    Mutation(
        "implausible-angle-against-the-length-bound",
        "an angle deviation is compared with the length bound (metres read as radians)",
        (
            Edit(
                "calib/fit/plausibility.py",
                '        elif kind in ("theta", "alpha", "beta") and abs(value) > bounds[1]:',
                '        elif kind in ("theta", "alpha", "beta") and abs(value) > bounds[0]:',
            ),
        ),
        ("tests/test_review3.py", "tests/test_check_findings.py"),
    ),
    Mutation(
        "distinct-configurations-ignore-the-target",
        "rows of one configuration measuring different targets counted as one configuration",
        (
            Edit(
                "calib/fit/plausibility.py",
                "    if targets is not None:\n        columns.append(row_ids(",
                "    if False:\n        columns.append(row_ids(",
            ),
        ),
        ("tests/test_review3.py", "tests/test_repeated_configurations.py", "tests/test_targets.py"),
    ),
    Mutation(
        "loop-singularity-margin-default-zero",
        "a [[loops]] table without singularity_margin_deg gets no margin (not the 5 deg default)",
        (
            Edit(
                "calib/robot/loop_checks.py",
                'margin = t.get("singularity_margin_deg", 5.0)',
                'margin = t.get("singularity_margin_deg", 0.0)',
            ),
        ),
        ("tests/test_review3.py", "tests/test_palletizer.py"),
    ),
    Mutation(
        "loops-to-dict-margin-in-radians",
        "PARAMS.json's description writes a loop's singularity_margin_deg in radians",
        (
            Edit(
                "calib/robot/loop_checks.py",
                '"singularity_margin_deg": math.degrees(lp.singularity_margin)}',
                '"singularity_margin_deg": lp.singularity_margin}',
            ),
        ),
        ("tests/test_review3.py", "tests/test_palletizer.py"),
    ),
    Mutation(
        "loop-off-chain-link-without-parent",
        "a loop's crank off the chain without a parent is accepted (placed at the origin)",
        (
            Edit(
                "calib/robot/loop_checks.py",
                "            if off and by_name[name].parent is None:",
                "            if False:",
            ),
        ),
        ("tests/test_review3.py", "tests/test_palletizer.py"),
    ),
    Mutation(
        "prior-report-information-unscaled",
        "PARAMS.json's prior report takes the column-scaled normal matrix as the data's "
        "information (std from the data alone in scaled units)",
        (
            Edit(
                "calib/fit/prior.py",
                "    information = normals.A * np.outer(normals.norms, normals.norms) / vf",
                "    information = normals.A / vf",
            ),
        ),
        ("tests/test_review3.py", "tests/test_prior.py"),
    ),
    Mutation(
        "design-bound-not-per-configuration",
        "the design bound's least variance of k configurations is that of one",
        (
            Edit(
                "calib/design/bound.py",
                "        return self.lower_bound / k",
                "        return self.lower_bound",
            ),
        ),
        ("tests/test_review3.py", "tests/test_design_bound.py"),
    ),
    Mutation(
        "design-bound-min-configurations-inverted",
        "the fewest configurations for a target variance is target / bound",
        (
            Edit(
                "calib/design/bound.py",
                "        return self.lower_bound / target_variance",
                "        return target_variance / self.lower_bound",
            ),
        ),
        ("tests/test_review3.py", "tests/test_design_bound.py"),
    ),
    Mutation(
        "coverage-rows-of-a-chunk-from-0",
        "h4 evaluate's outside-the-covered-ranges warning names rows of a big file by their "
        "place within their chunk",
        (
            Edit(
                "calib/fit/coverage.py",
                "        sl.start + np.flatnonzero(outside(ranges, columns, q[sl])) for sl in",
                "        np.flatnonzero(outside(ranges, columns, q[sl])) for sl in",
            ),
        ),
        ("tests/test_review3.py", "tests/test_coverage.py", "tests/test_chunked_evaluate.py"),
    ),
    Mutation(
        "coverage-reversed-range-accepted",
        "a PARAMS.json whose covered range is [highest, lowest] is loaded (every row outside)",
        (Edit("calib/fit/coverage.py", "        if not ok or r[0] > r[1]:", "        if not ok:"),),
        ("tests/test_review3.py", "tests/test_coverage.py", "tests/test_params_load.py"),
    ),
    Mutation(
        "prior-summary-angles-in-mm",
        "summary.md's table of what the prior held shows angles as millimetres",
        (
            Edit(
                "calib/fit/prior.py",
                '    kind = name.rpartition("_")[0]',
                '    kind = name.rpartition("_")[2]',
            ),
        ),
        ("tests/test_review3.py", "tests/test_prior.py"),
    ),
    Mutation(
        "double-loop-joint-offset-subtracted",
        "a palletizer's joint map offset subtracted from the chain angle",
        (
            Edit(
                "calib/robot/double_loop.py",
                "                angle = q @ np.asarray(tl.coeffs) + tl.offset + angle",
                "                angle = q @ np.asarray(tl.coeffs) - tl.offset + angle",
            ),
        ),
        ("tests/test_review3.py", "tests/test_palletizer.py"),
    ),
    Mutation(
        "double-loop-compliance-derivative-negated",
        "the palletizer's Jacobian by a compliance gain has the wrong sign",
        (
            Edit(
                "calib/robot/double_loop.py",
                "                self.dtheta[t.link][:, s.index()[t.gain]] += f",
                "                self.dtheta[t.link][:, s.index()[t.gain]] -= f",
            ),
        ),
        ("tests/test_review3.py", "tests/test_palletizer.py"),
    ),
    Mutation(
        "palletizer-gravity-model-without-g4",
        "the palletizer's parallelogram+gravity model lacks the levelled arm's G4",
        (
            Edit(
                "calib/fit/double_loop_models.py",
                '"gravity": ("G1", "G2", "G3", "G4")}',
                '"gravity": ("G1", "G2", "G3")}',
            ),
        ),
        ("tests/test_review3.py", "tests/test_palletizer.py"),
    ),
    Mutation(
        "campaign-config-equals-form-ignored",
        "h4 ... --config=FILE silently uses ./h4.toml (or nothing) instead of FILE",
        (
            Edit(
                "calib/cli/campaign.py",
                '        elif arg.startswith("--config="):',
                '        elif arg.startswith("--config=") and False:',
            ),
        ),
        ("tests/test_review3.py", "tests/test_first_hour.py"),
    ),
    Mutation(
        "campaign-setting-true-is-a-number",
        "an h4.toml's noise_mm = true is read as 1 mm",
        (
            Edit(
                "calib/cli/campaign.py",
                "            number = isinstance(value, int | float)"
                " and not isinstance(value, bool)",
                "            number = isinstance(value, int | float)",
            ),
        ),
        ("tests/test_review3.py", "tests/test_first_hour.py"),
    ),
    Mutation(
        "sigma-deg-taken-as-radians",
        "a target file's sigma_deg column weights orientation rows by that many radians",
        (
            Edit(
                "calib/fit/target_files.py",
                "                sigma[i, :3] = math.radians(float(cell))",
                "                sigma[i, :3] = float(cell)",
            ),
        ),
        ("tests/test_review3.py", "tests/test_targets.py", "tests/test_targets_probes.py"),
    ),
    Mutation(
        "sigma-axes-taken-as-metres",
        "a target file's sigma_x_mm,sigma_y_mm,sigma_z_mm read as metres",
        (
            Edit(
                "calib/fit/target_files.py",
                "        sigma[:, 3:] = 1e-3 * np.array([[float(ex[c][i]) for c in SIGMA_AXES]",
                "        sigma[:, 3:] = np.array([[float(ex[c][i]) for c in SIGMA_AXES]",
            ),
        ),
        ("tests/test_review3.py", "tests/test_targets.py", "tests/test_targets_probes.py"),
    ),
    Mutation(
        "sigma-axes-partial-accepted",
        "a file with sigma_x_mm and sigma_y_mm but no sigma_z_mm gives a KeyError traceback",
        (Edit("calib/fit/target_files.py", "    if axes and len(axes) != 3:", "    if False:"),),
        ("tests/test_review3.py", "tests/test_targets.py", "tests/test_targets_probes.py"),
    ),
    Mutation(
        "sigma-both-forms-accepted",
        "a file with sigma_mm and sigma_x_mm.. silently uses sigma_mm",
        (
            Edit(
                "calib/fit/target_files.py", "    if SIGMA_COLUMN in ex and axes:", "    if False:"
            ),
        ),
        ("tests/test_review3.py", "tests/test_targets.py", "tests/test_targets_probes.py"),
    ),
    Mutation(
        "sigma-deg-blank-on-an-oriented-row",
        "a blank sigma_deg cell on a row with an orientation silently takes the default",
        (
            Edit(
                "calib/fit/target_files.py",
                "            if c == SIGMA_ROT_COLUMN and not text"
                " and not data.has_orientation[i]:",
                "            if c == SIGMA_ROT_COLUMN and not text:",
            ),
        ),
        ("tests/test_review3.py", "tests/test_targets.py", "tests/test_targets_probes.py"),
    ),
    Mutation(
        "configuration-keys-without-pose-id",
        "rows of the same joints under two pose_ids counted as one configuration",
        (
            Edit(
                "calib/fit/target_files.py",
                '    if "pose_id" in data.extra:\n        return [f"{p.strip()}|{j}"',
                '    if False:\n        return [f"{p.strip()}|{j}"',
            ),
        ),
        ("tests/test_review3.py", "tests/test_targets.py", "tests/test_repeated_configurations.py"),
    ),
    Mutation(
        "evaluate-split-without-column-silent",
        "--split on a file without a split column scores every row without saying so",
        (
            Edit(
                "calib/cli/evaluate.py",
                '    if args.split and "split" not in data.extra:',
                "    if False:",
            ),
        ),
        ("tests/test_cli_split.py", "-k", "split_on_a_file"),
    ),
    Mutation(
        "not-converged-prior-hint-with-the-prior-on",
        "a fit stopped short with the prior on is told to turn on the prior it already has",
        (
            Edit(
                "calib/fit/coverage.py",
                '    if not (cal.extra.get("prior") or {}).get("enabled", True):',
                "    if True:",
            ),
        ),
        ("tests/test_coverage.py", "-k", "stops_short"),
    ),
    # --- review 4: the paths no mutation had looked at (tests/test_review4.py) -------------
    Mutation(
        "tool-quat-read-as-xyzw",
        "--tool-quat QW,QX,QY,QZ read as QX,QY,QZ,QW (scipy's order): the probe frame turned "
        "about another axis",
        (
            Edit(
                "calib/cli/common.py",
                "    T[:3, :3] = matrix_from_quat(qv / np.linalg.norm(qv))",
                "    T[:3, :3] = matrix_from_quat(np.roll(qv, -1) / np.linalg.norm(qv))",
            ),
        ),
        (
            R4,
            "tests/test_palletizer_io.py",
        ),
    ),
    Mutation(
        "tool-quat-drops-the-position",
        "with --tool-quat the probe frame's origin is the flange's: --tool-mm is lost",
        (Edit("calib/cli/common.py", "    T[:3, 3] = position\n    return T", "    return T"),),
        (
            R4,
            "tests/test_palletizer_io.py",
        ),
    ),
    Mutation(
        "tool-mm-taken-as-metres",
        "--tool-mm 0,0,-150 taken as 150 m below the flange",
        (
            Edit(
                "calib/cli/common.py",
                "position = None if tool_mm is None else 1e-3 * np.array(",
                "position = None if tool_mm is None else np.array(",
            ),
        ),
        (
            R4,
            "tests/test_palletizer_io.py",
        ),
    ),
    Mutation(
        "tool-mm-with-no-tool-accepted",
        "h4 calibrate --no-tool --tool-mm X fits with a tool it was told not to have",
        (
            Edit(
                "calib/cli/common.py",
                "    if tool_mm is not None and args.no_tool:",
                "    if False:",
            ),
        ),
        (
            R4,
            "tests/test_palletizer_io.py",
        ),
    ),
    Mutation(
        "campaign-zero-noise-accepted",
        "an h4.toml's noise_mm = 0 is taken (a division by zero in the weights later)",
        (
            Edit(
                "calib/cli/campaign.py",
                "if not number or not math.isfinite(value) or value <= 0:",
                "if not number or not math.isfinite(value) or value < 0:",
            ),
        ),
        (
            R4,
            "tests/test_first_hour.py",
            "tests/test_review3.py",
        ),
    ),
    Mutation(
        "campaign-unknown-key-read-as-a-name",
        "an h4.toml's misspelt key (noise_m = 0.05) is read without a word, and never used",
        (
            Edit(
                "calib/cli/campaign.py",
                "        kind = SETTINGS.get(key)\n",
                "        kind = SETTINGS.get(key, str)\n",
            ),
        ),
        (
            R4,
            "tests/test_first_hour.py",
            "tests/test_review3.py",
        ),
    ),
    Mutation(
        "campaign-fills-compensate-model",
        "h4 compensate in a campaign folder checks PARAMS.json against h4.toml's model, "
        "refusing a calibration of another model",
        (
            Edit(
                "calib/cli/campaign.py",
                'CHECK_ONLY = {("compensate", "model")}',
                "CHECK_ONLY: set[tuple[str, str]] = set()",
            ),
        ),
        (
            R4,
            "tests/test_first_hour.py",
            "tests/test_review3.py",
        ),
    ),
    Mutation(
        "campaign-fills-run-robot",
        "h4 run in a campaign folder takes h4.toml's robot for the testbed's",
        (
            Edit(
                "calib/cli/campaign.py",
                'NOT_FILLED = {"run": None, "sweep": None,',
                'NOT_FILLED = {"sweep": None,',
            ),
        ),
        (
            R4,
            "tests/test_first_hour.py",
            "tests/test_review3.py",
        ),
    ),
    Mutation(
        "campaign-config-as-last-argument-crashes",
        "h4 check data.csv --config (its FILE forgotten) gives an IndexError traceback",
        (
            Edit(
                "calib/cli/campaign.py",
                '        if arg == "--config" and i + 1 < len(argv):',
                '        if arg == "--config" and i < len(argv):',
            ),
        ),
        (
            R4,
            "tests/test_first_hour.py",
            "tests/test_review3.py",
        ),
    ),
    Mutation(
        "init-zero-noise-written",
        "h4 init --noise-mm 0 writes an h4.toml every later command refuses",
        (
            Edit(
                "calib/cli/campaign.py",
                "            if not (math.isfinite(value) and value > 0):",
                "            if not math.isfinite(value):",
            ),
        ),
        (
            R4,
            "tests/test_first_hour.py",
            "tests/test_review3.py",
        ),
    ),
    Mutation(
        "init-writes-noise-as-text",
        'h4 init writes noise_mm = "0.05" (quoted): every later command refuses its own h4.toml',
        (
            Edit(
                "calib/cli/campaign.py",
                'lines.append(f"{key} = {value!r}" if isinstance(value, float) else f\'{key} = '
                '"{value}"\')',
                "lines.append(f'{key} = \"{value}\"')",
            ),
        ),
        (
            R4,
            "tests/test_first_hour.py",
            "tests/test_review3.py",
        ),
    ),
    Mutation(
        "coverage-and-0-more",
        "h4 evaluate's coverage warning with exactly five rows outside ends 'and 0 more'",
        (
            Edit(
                "calib/fit/coverage.py",
                "if bad.size > MAX_NAMED_ROWS else",
                "if bad.size >= MAX_NAMED_ROWS else",
            ),
        ),
        (
            R4,
            "tests/test_coverage.py",
        ),
    ),
    Mutation(
        "coverage-tolerance-inward",
        "the calibration's own extreme rows are warned about as outside the ranges it covered",
        (
            Edit(
                "calib/fit/coverage.py",
                "(q[:, j] < lo - RANGE_TOLERANCE_DEG) | (q[:, j] > hi + RANGE_TOLERANCE_DEG)",
                "(q[:, j] < lo + RANGE_TOLERANCE_DEG) | (q[:, j] > hi - RANGE_TOLERANCE_DEG)",
            ),
        ),
        (
            R4,
            "tests/test_coverage.py",
        ),
    ),
    Mutation(
        "not-converged-names-the-best-determined",
        "a fit stopped short names the last (least poorly determined) parameters as the worst",
        (
            Edit(
                "calib/fit/coverage.py",
                'worst = ", ".join(p["parameter"] for p in poor[:3])',
                'worst = ", ".join(p["parameter"] for p in poor[-3:])',
            ),
        ),
        (
            R4,
            "tests/test_coverage.py",
        ),
    ),
    Mutation(
        "coverage-range-of-three-accepted",
        "a PARAMS.json covered range [a, b, c] is loaded (a ValueError traceback when a file "
        "is evaluated)",
        (Edit("calib/fit/coverage.py", "            and len(r) == 2\n", ""),),
        (
            R4,
            "tests/test_coverage.py",
            "tests/test_params_load.py",
        ),
    ),
    Mutation(
        "loop-margin-of-90-accepted",
        "a [[loops]] singularity_margin_deg = 90 loads: every configuration is then refused as "
        "singular",
        (
            Edit(
                "calib/robot/loop_checks.py",
                "or not 0 <= margin < 90:",
                "or not 0 <= margin <= 90:",
            ),
        ),
        (
            R4,
            "tests/test_palletizer.py",
            "-k",
            "loops or passive or description",
        ),
    ),
    Mutation(
        "loop-margin-true-is-one-degree",
        "a [[loops]] singularity_margin_deg = true loads as 1 deg",
        (
            Edit(
                "calib/robot/loop_checks.py",
                "if isinstance(margin, bool) or not isinstance(margin, int | float)",
                "if not isinstance(margin, int | float)",
            ),
        ),
        (
            R4,
            "tests/test_palletizer.py",
            "-k",
            "loops or passive or description",
        ),
    ),
    Mutation(
        "loop-passive-crank-accepted",
        "a loop whose crank is a passive link loads (its angle would be both closed and driven)",
        (
            Edit(
                "calib/robot/loop_checks.py",
                '            if by_name[name].joint == "passive":\n                raise '
                '_error(where, table, key, f"link {name!r} must not be passive")\n',
                "",
            ),
        ),
        (
            R4,
            "tests/test_palletizer.py",
            "-k",
            "loops or passive or description",
        ),
    ),
    Mutation(
        "loop-chain-link-with-a-parent-accepted",
        "a [robot] chain link given a parent loads: the parent is silently ignored",
        (
            Edit(
                "calib/robot/loop_checks.py",
                "            if lk.name in chain:\n                raise _error(",
                "            if False:\n                raise _error(",
            ),
        ),
        (
            R4,
            "tests/test_palletizer.py",
            "-k",
            "loops or passive or description",
        ),
    ),
    Mutation(
        "loop-parent-undescribed-accepted",
        "an off-chain link whose parent is misspelt loads (a KeyError when the twin is built)",
        (
            Edit(
                "calib/robot/loop_checks.py",
                "            if lk.parent not in by_name:",
                "            if False:",
            ),
        ),
        (
            R4,
            "tests/test_palletizer.py",
            "-k",
            "loops or passive or description",
        ),
    ),
    Mutation(
        "link-matrices-beta-negated",
        "the batched chain turns beta the other way (Ry(-beta)): nearly parallel axes' links "
        "(Hayati) bend the wrong way",
        (
            Edit(
                "calib/robot/chain_batch.py",
                "CT[:, 0, 0], CT[:, 0, 1], CT[:, 0, 2] = cb, sa * sb, -ca * sb",
                "CT[:, 0, 0], CT[:, 0, 1], CT[:, 0, 2] = cb, -sa * sb, ca * sb",
            ),
            Edit(
                "calib/robot/chain_batch.py",
                "CT[:, 2, 0], CT[:, 2, 1], CT[:, 2, 2] = sb, -sa * cb, ca * cb",
                "CT[:, 2, 0], CT[:, 2, 1], CT[:, 2, 2] = -sb, -sa * cb, ca * cb",
            ),
        ),
        (
            R4,
            "tests/test_fast_path.py",
        ),
    ),
    Mutation(
        "kernels-threshold-exclusive",
        "a fit of exactly COMPILED_MIN_POSES poses stays on numpy (documented: that many or more)",
        (
            Edit(
                "calib/robot/chain_batch.py",
                "    if poses >= COMPILED_MIN_POSES:",
                "    if poses > COMPILED_MIN_POSES:",
            ),
        ),
        (
            R4,
            "tests/test_kernels.py",
            "tests/test_fast_path.py",
        ),
    ),
    Mutation(
        "kernels-compile-note-when-cached",
        "every fit on the kernels says it is compiling (10-30 s) when the cache already holds "
        "them, and is silent when it does compile",
        (
            Edit(
                "calib/robot/chain_batch.py",
                'if not _KERNELS["on"] and not kernels_cached(kernels):',
                'if not _KERNELS["on"] and kernels_cached(kernels):',
            ),
        ),
        (
            R4,
            "tests/test_kernels.py",
            "tests/test_fast_path.py",
        ),
    ),
    Mutation(
        "chain-poses-tool-on-the-left",
        "the batched chain's probe is tool @ flange instead of flange @ tool",
        (
            Edit(
                "calib/robot/chain_batch.py",
                "    cols = (tool_T.T @ G_last.reshape(4, 3 * n)).reshape(4, 3, n)",
                "    cols = (tool_T @ G_last.reshape(4, 3 * n)).reshape(4, 3, n)",
            ),
        ),
        (
            R4,
            "tests/test_fast_path.py",
        ),
    ),
    Mutation(
        "sweep-fork-on-every-platform",
        "h4 sweep forks its workers on macOS too (unsafe there: crashes in the Objective-C "
        "runtime)",
        (
            Edit(
                "testbed/sweep_worker.py",
                '        return "fork" if sys.platform.startswith("linux") else "spawn"',
                '        return "fork"',
            ),
        ),
        (
            R4,
            "tests/test_sweep_workers.py",
        ),
    ),
    Mutation(
        "sweep-start-method-unchecked",
        "H4_SWEEP_START_METHOD=forkserver (or a typo) reaches Dask, which fails deep inside",
        (
            Edit(
                "testbed/sweep_worker.py",
                "    if chosen not in START_METHODS:\n",
                "    if False:\n",
            ),
        ),
        (
            R4,
            "tests/test_sweep_workers.py",
        ),
    ),
    Mutation(
        "warm-start-names-dropped-of-other-models",
        "a fold's refit without an option names as dropped the full fit's parameters it does "
        "not even have",
        (
            Edit(
                "calib/fit/warm_start.py",
                "    dropped = tuple((n, r) for n, r in s.dropped if n in model.parameters)",
                "    dropped = tuple(s.dropped)",
            ),
        ),
        (
            R4,
            "tests/test_warm_start.py",
        ),
    ),
    Mutation(
        "warm-start-rotation-in-the-probe-frame",
        "a further probe's start rotation d from R0^T R (probe frame) where the fit's is R = "
        "exp(d) R0",
        (
            Edit(
                "calib/fit/warm_start.py",
                "            d = rotvec_from_matrix(R @ problem.R0[t].T)",
                "            d = rotvec_from_matrix(problem.R0[t].T @ R)",
            ),
        ),
        (
            R4,
            "tests/test_warm_start.py",
        ),
    ),
    Mutation(
        "warm-start-unlisted-at-zero",
        "a fit warm-started from a start without one of its parameters starts that one at 0 "
        "instead of the problem's own start",
        (
            Edit(
                "calib/fit/warm_start.py",
                "    x = np.array([values.get(n, float(v)) for n, v in zip(problem.names, x0)])",
                "    x = np.array([values.get(n, 0.0) for n in problem.names])",
            ),
        ),
        (
            R4,
            "tests/test_warm_start.py",
        ),
    ),
    Mutation(
        "self-first-keeps-the-tie-order",
        "a configuration measured twice (distance 0) can be its twin's first neighbour: held "
        "out is the wrong configuration",
        (
            Edit(
                "calib/fit/residual_scores.py",
                "        others = row[row != i][: nb.shape[1] - 1]",
                "        others = row[1:]",
            ),
        ),
        (
            R4,
            "tests/test_rejection_scale.py",
        ),
    ),
    Mutation(
        "neighbourhood-nearest-is-itself",
        "each configuration's nearest other is at distance 0 (itself): the taper never leaves "
        "the calibration",
        (
            Edit(
                "calib/fit/residual_scores.py",
                "    nearest = d[:, 1] if n_cfg > 1 else np.full(n_cfg, np.inf)",
                "    nearest = d[:, 0] if n_cfg > 1 else np.full(n_cfg, np.inf)",
            ),
        ),
        (
            R4,
            "tests/test_rejection_scale.py",
        ),
    ),
    Mutation(
        "local-blocks-sized-by-the-smallest-block",
        "the local systems of configurations of several rows hold more than LOCAL_MEASUREMENTS "
        "measurements (sized by the smallest block)",
        (
            Edit(
                "calib/fit/residual_scores.py",
                "LOCAL_MEASUREMENTS // int(self.sizes.max())",
                "LOCAL_MEASUREMENTS // int(self.sizes.min())",
            ),
        ),
        (
            R4,
            "tests/test_rejection_scale.py",
        ),
    ),
    Mutation(
        "local-blocks-nearest-is-itself",
        "the block form's distance to the nearest other configuration is 0 (itself): the taper "
        "never applied",
        (
            Edit(
                "calib/fit/residual_scores.py",
                "        self.nearest = d[:, 1] if k > 1 else np.full(n_cfg, np.inf)",
                "        self.nearest = d[:, 0] if k > 1 else np.full(n_cfg, np.inf)",
            ),
        ),
        (
            R4,
            "tests/test_rejection_scale.py",
        ),
    ),
    Mutation(
        "fit-tool-of-every-robot",
        "the experiments give every robot's fit the adapter's drawing, not only a levelled "
        "flange's",
        (
            Edit(
                "testbed/experiments/twins.py",
                "    return np.asarray(tool_T, float) if robot.extra_loops else None",
                "    return np.asarray(tool_T, float) if robot.extra_loops is not None else None",
            ),
        ),
        (
            R4,
            "tests/test_palletizer_experiments.py",
        ),
    ),
    Mutation(
        "mjcf-left-out-units-swapped",
        "the palletizer twin's header states a left-out d in deg and the angles in mm",
        (
            Edit(
                "testbed/export_double_loop.py",
                '                    unit = ("mm", 1e3) if k == "d" else ("deg", '
                "math.degrees(1.0))",
                '                    unit = ("deg", math.degrees(1.0)) if k == "d" else ("mm", '
                "1e3)",
            ),
        ),
        (
            R4,
            "tests/test_palletizer_io.py",
            "-k",
            "mjcf",
        ),
    ),
    Mutation(
        "mjcf-loop-tilts-kept",
        "the palletizer twin keeps its loop links' identified tilts (over-constrained loops) "
        "and says nothing is left out",
        (
            Edit(
                "testbed/export_double_loop.py",
                "            values = {k: base.value(k) for k in OUT_OF_PLANE}",
                "            values = {k: lk.value(k) for k in OUT_OF_PLANE}",
            ),
        ),
        (
            R4,
            "tests/test_palletizer_io.py",
            "-k",
            "mjcf",
        ),
    ),
    Mutation(
        "in-plane-check-refuses-zero-errors",
        "h4 simulate of a palletizer refuses an error set that lists a loop link's d at 0",
        (
            Edit(
                "testbed/double_loop_sim.py",
                "        if link in loop and kind in OUT_OF_PLANE and v != 0.0:",
                "        if link in loop and kind in OUT_OF_PLANE:",
            ),
        ),
        (
            R4,
            "tests/test_palletizer_io.py",
        ),
    ),
    Mutation(
        "double-loop-options-ignored",
        "h4 calibrate --model parallelogram+transmission on a palletizer fits the plain double "
        "loop and calls it +transmission",
        (
            Edit(
                "calib/fit/models.py",
                '    if options or base_name == "serial+gravity":',
                '    if base_name == "serial+gravity":',
            ),
        ),
        (
            R4,
            "tests/test_palletizer.py",
        ),
    ),
    Mutation(
        "link-name-with-underscore-accepted",
        "a link named link_3 loads: its parameter a_link_3 is read back as kind a_link of link "
        "3 (a real bug of review 4)",
        (
            Edit(
                "calib/robot/description_checks.py",
                '    if name and "_" not in name and name != "0":',
                '    if name and name != "0":',
            ),
        ),
        (
            R4,
            "tests/test_palletizer.py",
            "-k",
            "loops or passive or description",
        ),
    ),
    Mutation(
        "link-name-zero-accepted",
        "a link named 0 loads: its a_0 is the base frame's offset",
        (
            Edit(
                "calib/robot/description_checks.py",
                '    if name and "_" not in name and name != "0":',
                '    if name and "_" not in name:',
            ),
        ),
        (
            R4,
            "tests/test_palletizer.py",
            "-k",
            "loops or passive or description",
        ),
    ),
    Mutation(
        "kernels-cache-unknowable-called-empty",
        "with a numba whose cache folder cannot be read, every large fit says it is compiling "
        "(10-30 s)",
        (
            Edit(
                "calib/robot/chain_batch.py",
                "    except AttributeError:\n        return True",
                "    except AttributeError:\n        return False",
            ),
        ),
        (
            R4,
            "tests/test_kernels.py",
        ),
    ),
    Mutation(
        "tool-quat-zero-accepted",
        "--tool-quat 0,0,0,0 gives a NaN probe frame and NaN results instead of a one-line refusal",
        (Edit("calib/cli/common.py", " or np.linalg.norm(qv) < 1e-9:", ":"),),
        (
            R4,
            "tests/test_palletizer_io.py",
        ),
    ),
    Mutation(
        "tool-quat-nan-accepted",
        "--tool-quat nan,0,0,1 gives a NaN probe frame and NaN results instead of a one-line "
        "refusal",
        (
            Edit(
                "calib/cli/common.py",
                "if qv.shape != (4,) or not np.all(np.isfinite(qv)) or",
                "if qv.shape != (4,) or",
            ),
        ),
        (
            R4,
            "tests/test_palletizer_io.py",
        ),
    ),
    Mutation(
        "summary-base-b-in-degrees",
        "summary.md shows the base offset b_0 in degrees (the unit rule knows a and d only)",
        (
            Edit(
                "calib/use/export.py",
                '    if kind in ("a", "b", "d"):',
                '    if kind in ("a", "d"):',
            ),
        ),
        (
            R4,
            "tests/test_export.py",
            "tests/test_reported_std.py",
        ),
    ),
    Mutation(
        "targets-table-rotation-transposed",
        "summary.md's table of targets states a further probe's rotation the other way (probe "
        "in target)",
        (
            Edit(
                "calib/use/export.py",
                '            rotation = f"{deg(rotvec_from_matrix(t.rotation))} | {deg(std)}"',
                '            rotation = f"{deg(rotvec_from_matrix(t.rotation.T))} | {deg(std)}"',
            ),
        ),
        (
            R4,
            "tests/test_export.py",
            "tests/test_targets_probes.py",
        ),
    ),
    Mutation(
        "controller-table-frames-in-radians",
        "the controller table's base and probe frames give roll, pitch, yaw in radians under [deg]",
        (
            Edit(
                "calib/use/export.py",
                "        rpy = np.degrees(rpy_from_matrix(T[:3, :3]))",
                "        rpy = rpy_from_matrix(T[:3, :3])",
            ),
        ),
        (
            R4,
            "tests/test_export.py",
            "tests/test_palletizer_io.py",
            "-k",
            "table",
        ),
    ),
    Mutation(
        "controller-table-probe-from-flange",
        "the controller table's 'flange from probe' row is the probe-from-flange frame (its "
        "inverse)",
        (
            Edit(
                "calib/use/export.py",
                '("flange from probe", cal.tool_T)',
                '("flange from probe", np.linalg.inv(cal.tool_T))',
            ),
        ),
        (
            R4,
            "tests/test_export.py",
            "tests/test_palletizer_io.py",
            "-k",
            "table",
        ),
    ),
    Mutation(
        "controller-table-std-in-si",
        "the controller table's std columns in m and rad under *_std_mm / *_std_deg",
        (
            Edit(
                "calib/use/export.py",
                '                "" if s is None else f"{s * k:.6f}"',
                '                "" if s is None else f"{s:.6f}"',
            ),
        ),
        (
            R4,
            "tests/test_export.py",
            "tests/test_palletizer_io.py",
            "-k",
            "table",
        ),
    ),
    Mutation(
        "pallet-deflection-mass-no-phase",
        "the palletizer's deflection twin places each point mass as if the deflected link's "
        "angle were its hinge value (the link's nominal theta left out of the phase)",
        (
            Edit(
                "testbed/export_double_loop.py",
                "    return t.offset - robot.drive(lk.variable)[1]",
                "    return 0.0",
            ),
        ),
        (IO, "-k", "deflection_twin"),
    ),
    Mutation(
        "pallet-deflection-mass-sine-sign",
        "the palletizer's deflection twin turns a sine term's moment the wrong way",
        (
            Edit(
                "testbed/export_double_loop.py",
                "a, b = a + g * math.sin(phi), b + g * math.cos(phi)",
                "a, b = a + g * math.sin(phi), b - g * math.cos(phi)",
            ),
        ),
        (IO, "-k", "deflection_twin"),
    ),
    Mutation(
        "pallet-deflection-links-keep-weight",
        "the palletizer's deflection twin keeps its links' and probe's weight beside the masses",
        (
            Edit(
                "testbed/export_double_loop.py",
                "            body.mass = WEIGHTLESS_KG\n",
                "            pass\n",
            ),
        ),
        (IO, "-k", "deflection_twin"),
    ),
    Mutation(
        "pallet-deflection-offsets-dropped",
        "the palletizer's deflection twin leaves out the deflected joints' offset deviations",
        (
            Edit(
                "testbed/export_double_loop.py",
                "        robot, offsets, gravity=True,",
                "        robot, {}, gravity=True,",
            ),
        ),
        (IO, "-k", "deflection_twin"),
    ),
    Mutation(
        "pallet-deflection-no-armature",
        "the palletizer's deflection twin keeps the spring hinges' armature of 1 (MuJoCo's "
        "explicit spring then diverges where the deflection mass is light)",
        (
            Edit(
                "testbed/export_double_loop.py",
                "js.armature = k * (SPRING_STEPS * m0.opt.timestep / (2 * math.pi)) ** 2",
                "js.armature = 1.0",
            ),
        ),
        (IO, "-k", "deflection_twin"),
    ),
    Mutation(
        "pallet-payload-force-sign",
        "a palletizer's payload change deflects its joints upward (the generalized force's sign)",
        (
            Edit(
                "calib/use/payload.py",
                "        force -= sign * p.mass_kg",
                "        force += sign * p.mass_kg",
            ),
        ),
        ("tests/test_palletizer_compensation.py", "-k", "payload"),
    ),
    Mutation(
        "pallet-payload-height-axis",
        "a palletizer's payload force is taken along the base's y instead of its vertical",
        (Edit("calib/use/payload.py", "J.jacobian[:, 5, :]", "J.jacobian[:, 4, :]"),),
        ("tests/test_palletizer_compensation.py", "-k", "payload"),
    ),
    Mutation(
        "pallet-payload-calibration-kept",
        "a palletizer's payload change adds the new payload without taking off the one it was "
        "calibrated with",
        (
            Edit(
                "calib/use/payload.py",
                "for p, sign in ((payload, 1.0), (calibrated_with, -1.0)):",
                "for p, sign in ((payload, 1.0),):",
            ),
        ),
        ("tests/test_palletizer_compensation.py", "-k", "payload"),
    ),
    Mutation(
        "pallet-payload-case-light-twin",
        "the compensation experiment's payload case commands a [[loops]] twin without the tool",
        (
            Edit(
                "testbed/experiments/compensation.py",
                "tool_T=camp.tool_T, payload_kg=PAYLOAD_TOOL_KG)",
                "tool_T=camp.tool_T)",
            ),
        ),
        ("tests/test_palletizer_experiments.py", "-k", "payload_case"),
    ),
    Mutation(
        "pallet-payload-case-no-errors",
        "the compensation experiment's payload case builds the heavy [[loops]] twin without "
        "the campaign's errors",
        (
            Edit(
                "testbed/experiments/compensation.py",
                "heavy = build_double_loop_twin(camp.robot, camp.errors,",
                "heavy = build_double_loop_twin(camp.robot, {},",
            ),
        ),
        ("tests/test_palletizer_experiments.py", "-k", "payload_case"),
    ),
    Mutation(
        "pallet-committed-twin-springref-zero",
        "the committed palletizer twin's springs turn about 0 instead of the home command (the "
        "file's arm swings away from home in MuJoCo)",
        (
            Edit(
                "testbed/double_loop_model.py",
                "        spec.joint(j).springref = float(qpos[m.jnt_qposadr[m.joint(j).id]])",
                "        spec.joint(j).springref = 0.0",
            ),
        ),
        (IO, "-k", "committed"),
        after=((PY, "-m", "testbed.model", "abb_irb460"),),
    ),
    Mutation(
        "pallet-export-drops-path-tilts",
        "the palletizer's MJCF twin leaves out the flange path's loop tilts again (as before the "
        "pins' slides: 0.1-1 mm at the probe)",
        (
            Edit(
                "testbed/export_double_loop.py",
                "    loop = set(loop_links(robot)) - set(robot.chain)",
                "    loop = set(loop_links(robot))",
            ),
        ),
        (IO, "-k", "closes_every_loop"),
    ),
    Mutation(
        "pallet-export-no-slides",
        "the palletizer's rigid MJCF twin closes its loops on hinges alone, over-constrained by "
        "the path's tilts",
        (
            Edit(
                "testbed/export_double_loop.py",
                "gravity=False, tool_T=cal.tool_T, slides=True)",
                "gravity=False, tool_T=cal.tool_T, slides=False)",
            ),
        ),
        (IO, "-k", "closes_every_loop"),
    ),
    # --- J^T u without the Jacobian (issue 29, branch tgrad): the one pass's mode TIMES and
    # the chunked fit's gradients of residuals from elsewhere
    Mutation(
        "times-moment-sign",
        "a large fit's gradients take the moments of the screws against the position residuals "
        "with the wrong sign along x",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "            + cols[3, t] * u[3, k] + cols[4, t] * u[4, k]",
                "            - cols[3, t] * u[3, k] + cols[4, t] * u[4, k]",
            ),
        ),
        ("tests/test_fused.py", "-k", "times"),
    ),
    Mutation(
        "times-rows-paired-wrongly",
        "a large fit's gradients pair the screws' axes with the position residuals",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "cols[0, t] * u[0, k] + cols[1, t] * u[1, k] + cols[2, t] * u[2, k]",
                "cols[0, t] * u[3, k] + cols[1, t] * u[4, k] + cols[2, t] * u[5, k]",
            ),
        ),
        ("tests/test_fused.py", "-k", "times"),
    ),
    Mutation(
        "times-term-factor-dropped",
        "a large fit's gradients leave out each term's second factor (a compliance gain's "
        "torque, the loop's derivative)",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "                G[j, t] += fac[f1, t] * fac[f2, t] * dots[s, t]\n",
                "                G[j, t] += fac[f1, t] * dots[s, t]\n",
            ),
        ),
        ("tests/test_fused.py", "-k", "times"),
    ),
    Mutation(
        "times-last-pose-of-a-tile-skipped",
        "a large fit's gradients leave out the last pose of every tile of 32",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "            for t in range(m):\n                G[j, t] +=",
                "            for t in range(m - 1):\n                G[j, t] +=",
            ),
        ),
        ("tests/test_fused.py", "-k", "times"),
    ),
    Mutation(
        "times-pose-slots-of-the-last-tile",
        "a large fit's gradients sum the tiles' pose slots only as far as the last, short tile's",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "        for t in range(W):  # (a narrower tile only leaves out zeros: the"
                " same sums)\n            total += G[j, t]\n",
                "        for t in range(n % W or W):\n            total += G[j, t]\n",
            ),
        ),
        ("tests/test_fused.py", "-k", "times"),
    ),
    Mutation(
        "times-u-of-another-pose",
        "a large fit's gradients pair each pose's screws with the next pose's residuals",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "        k = k0 + t\n        dots[s, t] = (",
                "        k = min(k0 + t + 1, u.shape[1] - 1)\n        dots[s, t] = (",
            ),
        ),
        ("tests/test_fused.py", "-k", "times"),
    ),
    Mutation(
        "screws-used-mask-misses-the-first-term",
        "the one pass skips the screw of the table's first term as if no term used it (the "
        "base's a_0 column from memory never written)",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "        used[terms[e, 1]] = True\n",
                "        used[terms[e, 1]] = used[terms[e, 1]] or e > 0\n",
            ),
        ),
        ("tests/test_fused.py", "-k", "times or one_pass_equals"),
    ),
    Mutation(
        "times-numpy-rows-paired-wrongly",
        "J^T u off the one pass (a spatial loop, a palletizer, the numpy path) pairs the "
        "Jacobian's rows with u read pose-major",
        (
            Edit(
                "calib/robot/kinematics.py",
                "    g = Jt.reshape(Jt.shape[0], -1) @ np.asarray(u, dtype=float).reshape(-1)\n",
                "    g = Jt.reshape(Jt.shape[0], -1) @ np.asarray(u, dtype=float).T.reshape(-1)\n",
            ),
        ),
        ("tests/test_fused.py", "tests/test_scale_fit.py", "-k", "times or transpose"),
    ),
    Mutation(
        "chunked-gradient-unweighted",
        "the chunked fit's gradients of residuals from elsewhere leave out the rows' weights",
        (
            Edit(
                "calib/fit/normal_equations.py",
                "            u = (rw[sl] * self.row_w[sl]).T\n",
                "            u = rw[sl].T\n",
            ),
        ),
        ("tests/test_scale_fit.py", "-k", "transpose"),
    ),
    Mutation(
        "chunked-gradient-restriction-not-taken",
        "the chunked fit's gradient of a restricted linearization (parameters dropped as "
        "unidentifiable) takes the first columns instead of the kept ones",
        (
            Edit(
                "calib/fit/normal_equations.py",
                "        return b if lin.cols is None else b[lin.cols]\n",
                "        return b if lin.cols is None else b[: len(lin.cols)]\n",
            ),
        ),
        ("tests/test_scale_fit.py", "-k", "transpose"),
    ),
    Mutation(
        "chunked-gradient-last-chunk-dropped",
        "the chunked fit's gradients of residuals from elsewhere leave out the last chunk",
        (
            Edit(
                "calib/fit/normal_equations.py",
                "            assert times is not None\n            b += times\n",
                "            assert times is not None\n"
                "            b += times if sl.stop < self.q.shape[0] else 0.0\n",
            ),
        ),
        ("tests/test_scale_fit.py", "-k", "transpose"),
    ),
    Mutation(
        "turned-cosine-sign",
        "the commanded angle's cosine turned by the theta error the wrong way",
        (
            Edit(
                "calib/robot/kinematics.py",
                "cos[rows] = C * ct - S * st",
                "cos[rows] = C * ct + S * st",
            ),
        ),
        ("tests/test_scale_fit.py", "tests/test_fast_path.py", "-k", "turned or fit_equals"),
    ),
    Mutation(
        "deflected-link-turned",
        "a link with a compliance deflection turned by its theta error alone",
        (
            Edit(
                "calib/robot/kinematics.py",
                "deflected = {t.link for t in structure.compliance}",
                "deflected: set[str] = set()",
            ),
        ),
        ("tests/test_scale_fit.py", "tests/test_fast_path.py", "-k", "turned or fit_equals"),
    ),
    Mutation(
        "closure-difference-sine-sign",
        "the four-bar's (the one pass's) sin(psi4 - phi_c) made with the wrong sign of the "
        "difference formula",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "s0, c0 = s4 * cc - c4 * sc, c4 * cc + s4 * sc",
                "s0, c0 = s4 * cc + c4 * sc, c4 * cc + s4 * sc",
            ),
        ),
        ("tests/test_fused.py", "-k", "one_pass"),
    ),
    Mutation(
        "closure-coupler-branch-sine",
        "the coupler's cosine and sine taken on the other branch of the four-bar (the one pass)",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "sinb = branch * math.sqrt((1.0 - cosb) * (1.0 + cosb))",
                "sinb = -branch * math.sqrt((1.0 - cosb) * (1.0 + cosb))",
            ),
        ),
        ("tests/test_fused.py", "-k", "one_pass"),
    ),
    Mutation(
        "sweep-worker-interrupt-not-silenced",
        "a Ctrl-C on a loaded sweep prints a worker's heartbeat traceback before h4: interrupted",
        (Edit("testbed/sweep_worker.py", "    quiet_on_interrupt()\n", ""),),
        (WORKERS_TEST,),
    ),
    Mutation(
        "sweep-worker-interrupt-swallowed",
        "a worker's Ctrl-C silences its loggers but no longer interrupts it",
        (Edit("testbed/sweep_worker.py", "        if callable(before):\n", "        if False:\n"),),
        (
            "tests/test_sweep_workers.py::test_a_workers_ctrl_c_silences_its_dask_loggers_then_interrupts_as_before",
        ),
    ),
    Mutation(
        "describe-truncated-pi-read-exactly",
        "a ROS-I URDF's rpy of 3.1415926 gives a 30 nm link and a zero offset no data determine",
        (
            Edit(
                "calib/robot/describe.py",
                "RIGHT_ANGLE_SNAP_RAD = 1e-5\n",
                "RIGHT_ANGLE_SNAP_RAD = 0.0\n",
            ),
        ),
        ("tests/test_first_hour.py::test_describe_reads_a_truncated_pi_as_pi",),
    ),
    Mutation(
        "expand-xacro-one-namespace",
        "expand_xacro.py finds no macro in ROS-I's motoman files (xmlns ros.org/wiki/xacro)",
        (
            Edit(
                "scripts/expand_xacro.py",
                '"http://ros.org/wiki/xacro",',
                "",
            ),
        ),
        ("tests/test_first_hour.py::test_expand_xacro_reads_each_namespace_xacro_accepts",),
    ),
    Mutation(
        "twin-sub-micrometre-link-capsule",
        "h4 simulate of a described robot with a 30 nm link ends in MuJoCo's traceback",
        (Edit("testbed/model_build.py", "MIN_ROD_M = 1e-6\n", "MIN_ROD_M = 1e-9\n"),),
        ("tests/test_first_hour.py::test_twin_of_a_description_with_a_sub_micrometre_link",),
    ),
    Mutation(
        "level-flange-note-not-in-crossvalidate",
        "h4 crossvalidate of a palletizer without --tool-mm fits several times worse, silently",
        (
            Edit(
                "calib/cli/crossvalidate.py",
                "    level_flange_note(args, robot)\n",
                "",
            ),
        ),
        ("tests/test_first_hour.py::test_a_level_flange_asks_for_the_probe_offset",),
    ),
    Mutation(
        "simulate-joints-split-counted-from-the-draw",
        "h4 simulate --joints prints its drawn split while writing the joints file's",
        (
            Edit(
                "testbed/simulate.py",
                '        sim = replace(sim, split=[c.strip() for c in kept["split"]])\n',
                "",
            ),
        ),
        ("tests/test_first_hour.py::test_simulate_says_whose_split_it_wrote",),
    ),
    Mutation(
        "missing-column-near-miss-among-expected",
        "a missing q3_deg is blamed on the file's q6_deg (an expected column) as a misspelling",
        (
            Edit(
                "calib/data/dataset.py",
                "    skip = set(known) | set(POSE_COLUMNS)\n",
                "    skip = set()\n",
            ),
        ),
        ("tests/test_first_hour.py::test_a_misspelt_column_is_named_beside_the_missing_one",),
    ),
    Mutation(
        "decimal-comma-hint-on-every-long-row",
        "a row with one genuinely extra cell is told it has decimal commas",
        (
            Edit(
                "calib/data/dataset.py",
                '    if whole >= 2 * extra and not any("." in c for c in row):\n',
                "    if True:\n",
            ),
        ),
        ("tests/test_first_hour.py::test_a_row_of_decimal_commas_says_so",),
    ),
    Mutation(
        "joint-terms-chain-trig-for-double-loop",
        "h4 calibrate of a palletizer fails: the chain's cached cosines asked of a double loop",
        (
            Edit(
                "calib/robot/kinematics.py",
                "    if isinstance(structure, Structure):  # a double loop's",
                "    if True:  # a double loop's",
            ),
        ),
        ("tests/test_docs.py", "-k", "palletizers"),
    ),
    # --- the FANUC walkthrough's page against its commands (real data on this machine) -----
    Mutation(
        "fanuc-page-residual-drifts",
        "the FANUC walkthrough quotes a calibration residual the command no longer prints",
        (
            Edit(
                "docs/real-data/fanuc-boby-klimchik.md",
                "#  iterations; mean position residual 0.2065 mm; ...",
                "#  iterations; mean position residual 0.2066 mm; ...",
            ),
        ),
        ("tests/test_real_fanuc.py::test_the_walkthrough_prints_what_its_page_quotes",),
    ),
    Mutation(
        "fanuc-page-exit-status-dropped",
        "the FANUC walkthrough shows h4 check refusing the uncoupled description with exit 0",
        (
            Edit(
                "docs/real-data/fanuc-boby-klimchik.md",
                "h4 check fanuc.csv --robot as_described.toml  # exit 2\n",
                "h4 check fanuc.csv --robot as_described.toml\n",
            ),
        ),
        ("tests/test_real_fanuc.py::test_the_walkthrough_prints_what_its_page_quotes",),
    ),
    Mutation(
        "ur10e-page-evaluation-drifts",
        "the UR10e walkthrough quotes the plain fit's in-sample error under a command that runs "
        "with the default prior",
        (
            Edit(
                "docs/real-data/ur10-figaroh.md",
                "  position error [mm]:    mean 2.6460  std 1.2002  max 5.7831\n",
                "  position error [mm]:    mean 2.6434  std 1.1903  max 5.7784\n",
            ),
        ),
        ("tests/test_ur10e.py::test_the_walkthrough_prints_what_its_page_quotes",),
    ),
    Mutation(
        "page-quote-prefix-match",
        "a quoted 0.27 mm passes on a printed 0.272 mm (the page's numbers checked as prefixes)",
        (
            Edit("tests/page_quotes.py", 'tail = r"(?![\\d])" if', 'tail = r"" if'),
            Edit("tests/page_quotes.py", 'head = r"(?<![\\d.])" if', 'head = r"" if'),
        ),
        ("tests/test_real_fanuc.py::test_a_quote_matches_only_what_was_printed",),
    ),
    # --- compensate: the turns a position leaves free (a 4-axis palletizer's heading) -------
    Mutation(
        "compensate-position-only-rows-lose-the-nominal-orientation",
        "a palletizer's position-only target turned to whatever heading the file's identity "
        "rotation gives, not the nominal solution's",
        (
            Edit(
                "calib/use/compensation.py",
                "            Tc[k, :3, :3] = _eval(cal.model, q, zero, cal.base_T, cal.tool_T)"
                ".poses[:, :3, :3]\n",
                "            pass\n",
            ),
        ),
        (
            "tests/test_palletizer_compensation.py::test_position_only_targets_say_which_turn_they_keep",
        ),
    ),
    Mutation(
        "compensate-free-turn-line-claims-kept",
        "h4 compensate --position-only says the heading was kept while it was left free",
        (
            Edit(
                "calib/cli/compensate.py",
                '    if position_only:\n        return (\n            f"{len(rows)} targets solved',
                '    if False:\n        return (\n            f"{len(rows)} targets solved',
            ),
        ),
        (
            "tests/test_palletizer_compensation.py::test_position_only_targets_say_which_turn_they_keep",
        ),
    ),
    # --- --frame base for iso9283's and evaluate's poses (one reader, calib.cli.common) ----
    Mutation(
        "iso9283-frame-flag-ignored",
        "h4 iso9283 --frame base reads the cycles as tracker-frame ones",
        (
            Edit(
                "calib/cli/iso9283.py",
                "read_dataset(args.data, cal.model.robot.joint_columns), args.frame)",
                'read_dataset(args.data, cal.model.robot.joint_columns), "tracker")',
            ),
        ),
        ("tests/test_iso9283.py::test_h4_iso9283_and_evaluate_read_poses_in_the_robot_base_frame",),
    ),
    Mutation(
        "evaluate-frame-flag-ignored",
        "h4 evaluate --frame base reads the measurements as tracker-frame ones",
        (
            Edit(
                "calib/cli/evaluate.py",
                "    data = data_in_tracker(cal, data, args.frame)\n",
                '    data = data_in_tracker(cal, data, "tracker")\n',
            ),
        ),
        ("tests/test_iso9283.py::test_h4_iso9283_and_evaluate_read_poses_in_the_robot_base_frame",),
    ),
    Mutation(
        "frame-base-dataset-orientation-not-rotated",
        "base-frame measurements moved by base_T in position, their orientations left as given",
        (
            Edit(
                "calib/cli/common.py",
                "    R = T[:, :3, :3].copy()\n",
                "    R = data.rotations.copy()\n",
            ),
        ),
        ("tests/test_iso9283.py::test_h4_iso9283_and_evaluate_read_poses_in_the_robot_base_frame",),
    ),
    # --- compensate --frame base (targets in PARAMS.json's base frame) ------------------------
    Mutation(
        "compensate-frame-base-inverted",
        "a base-frame target moved by the inverse of base_T (base from tracker)",
        (
            Edit(
                "calib/use/compensation.py",
                "else cal.base_T @ T\n",
                "else np.linalg.inv(cal.base_T) @ T\n",
            ),
        ),
        ("tests/test_compensation.py::test_h4_compensate_frame_base_is_base_T_times_the_target",),
    ),
    Mutation(
        "compensate-frame-base-orientation-not-rotated",
        "a base-frame target's position moved by base_T but its orientation left as given",
        (
            Edit(
                "calib/use/compensation.py",
                "else cal.base_T @ T\n",
                "else np.concatenate([T[:, :, :3], (cal.base_T @ T)[:, :, 3:]], axis=2)\n",
            ),
        ),
        ("tests/test_compensation.py::test_h4_compensate_frame_base_is_base_T_times_the_target",),
    ),
    Mutation(
        "compensate-frame-flag-ignored",
        "h4 compensate --frame base reads the targets as tracker-frame ones",
        (
            Edit(
                "calib/cli/compensate.py",
                "targets_in_tracker(cal, targets.poses, args.frame)",
                'targets_in_tracker(cal, targets.poses, "tracker")',
            ),
        ),
        ("tests/test_compensation.py::test_h4_compensate_frame_base_is_base_T_times_the_target",),
    ),
    Mutation(
        "palletizer-must-show-floor-of-another-model",
        "table4 on a palletizer reports its gravity form against the rigid double loop's floor",
        (
            Edit(
                "testbed/experiments/palletizer.py",
                '        "gravity_form_over_floor": vt[g] / floor[g],\n',
                '        "gravity_form_over_floor": vt[g] / floor["parallelogram"],\n',
            ),
        ),
        (
            "tests/test_palletizer_experiments.py::test_table4_on_the_palletizer_meets_the_issues_must_show",
        ),
    ),
    Mutation(
        "double-loop-compliance-gain-not-applied",
        "a palletizer's compliance form fits gains that move none of its joints",
        (
            Edit(
                "calib/robot/double_loop.py",
                "            self.theta[t.link] = self.theta[t.link] + e.get(t.gain, 0.0) * f\n",
                "            self.theta[t.link] = self.theta[t.link] + 0.0 * f\n",
            ),
        ),
        (
            "tests/test_palletizer_experiments.py::test_table4_on_the_palletizer_meets_the_issues_must_show",
        ),
    ),
    Mutation(
        "tool-frame-along-the-flange-accepted",
        "a [tool_frame] with alpha_6_deg = 0 loads: the serial model is one tool direction "
        "short of a campaign measuring orientation (the HUST campaign: 1.37 against 0.10 mm)",
        (
            Edit(
                "calib/robot/description_checks.py",
                "    if abs(np.sin(alpha_6)) >= MIN_TOOL_TURN_SIN:\n",
                "    if True:\n",
            ),
        ),
        ("tests/test_real_hust.py",),
    ),
    Mutation(
        "nominal-baseline-at-the-fits-start",
        "the nominal misfit and crossvalidate's baseline at register()'s closed-form frames "
        "(rotations from orientations alone), not the best ones: the nominal robot shown worse",
        (
            Edit(
                "calib/fit/rigid.py",
                "    if not m.any() or len(m) > REFINE_ROWS:\n        return B0, T0\n",
                "    if True:\n        return B0, T0\n",
            ),
        ),
        (
            "tests/test_real_hust.py::test_the_nominal_misfit_is_at_the_best_frames",
            "tests/test_crossvalidate.py::test_a_fold_equals_calibrate_and_evaluate_by_hand",
        ),
    ),
    Mutation(
        "refine-jacobian-sign",
        "refine's central differences taken the wrong way round: every Gauss-Newton step uphill, "
        "refused, and the nominal misfit left at register()'s closed-form frames",
        (
            Edit(
                "calib/fit/gauss_newton.py",
                "(residual(x + dx) - residual(x - dx))",
                "(residual(x - dx) - residual(x + dx))",
            ),
        ),
        (
            "tests/test_refine.py",
            "tests/test_real_hust.py::test_the_nominal_misfit_is_at_the_best_frames",
        ),
    ),
    Mutation(
        "tool-link-name-unchecked",
        "a description with a link named 7 loads, its parameters shared with the tool frame's",
        (
            Edit(
                "calib/robot/description_checks.py", "    if name not in names:\n", "    if True:\n"
            ),
        ),
        ("tests/test_review4.py", "-k", "tool_frame"),
    ),
    Mutation(
        "joint-terms-factors-reversed",
        "a fit's compliance factors matched to the wrong gains (evaluate alone is right)",
        (
            Edit(
                "calib/robot/kinematics.py",
                "    factors = _compliance_factors(structure, q, basis)\n",
                "    factors = _compliance_factors(structure, q, basis)[::-1]\n",
            ),
        ),
        ("tests/test_kinematics.py::test_joint_terms_give_the_evaluation_without_them",),
    ),
    Mutation(
        "weighted-jacobian-row-weights-of-another-row",
        "the chunked fit's Jacobian (a spatial loop's, the numpy path's) weighted by the first "
        "row's weight (a rotation's) everywhere",
        (Edit("calib/robot/jacobian.py", "        Jt *= w\n", "        Jt *= w[:1]\n"),),
        ("tests/test_scale_fit.py", "-k", "written_into_memory"),
    ),
    Mutation(
        "weighted-jacobian-added-to-the-memory",
        "a chunk's Jacobian (a spatial loop's, the numpy path's) summed onto the previous "
        "chunk's in the reused memory",
        (Edit("calib/robot/jacobian.py", "    Jt[...] = 0.0\n", ""),),
        ("tests/test_scale_fit.py", "-k", "written_into_memory"),
    ),
    Mutation(
        "one-pass-folded-loop-not-refused",
        "a pose within the margin of folding the parallelogram flat is evaluated by a large "
        "fit's one pass instead of refused with its pose named (issue 29, kernelsplit)",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "    if abs(sg) < min_sin:\n        return 1\n",
                "    if False:\n        return 1\n",
            ),
        ),
        ("tests/test_kernels.py", "-k", "folded"),
    ),
    Mutation(
        "one-pass-turned-rotation-sign",
        "the one-pass evaluation turns the commanded angles' sines by minus the theta error "
        "(issue 29, evalfast)",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "                trig[2 * i + 1, t] = s * ct + c * st",
                "                trig[2 * i + 1, t] = s * ct - c * st",
            ),
        ),
        ("tests/test_fused.py", "-k", "one_pass"),
    ),
    Mutation(
        "one-pass-coupler-cosine-of-psi3",
        "the one-pass evaluation turns the coupler by psi3, not psi3 - phi_c (issue 29)",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "    cp_c, cp_s = c3 * cc + s3 * sc, s3 * cc - c3 * sc",
                "    cp_c, cp_s = c3, s3",
            ),
        ),
        ("tests/test_fused.py", "-k", "one_pass"),
    ),
    Mutation(
        "one-pass-short-tile-dropped",
        "the one-pass evaluation leaves the poses of a chunk's last, short tile unwritten "
        "(issue 29)",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "    for k0 in range(0, n, TILE):",
                "    for k0 in range(0, n - TILE + 1, TILE):",
            ),
        ),
        ("tests/test_fused.py", "-k", "one_pass"),
    ),
    Mutation(
        "one-pass-weights-of-the-first-row",
        "the one-pass evaluation weights every row of the Jacobian by the rotation's x weight "
        "(issue 29)",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "                Jt[6 * j + r, k0 + t] = acc[r, t] * w[r, k0 + t]",
                "                Jt[6 * j + r, k0 + t] = acc[r, t] * w[0, k0 + t]",
            ),
        ),
        ("tests/test_fused.py", "-k", "one_pass"),
    ),
    Mutation(
        "one-pass-beta-about-the-origin-before",
        "the one-pass evaluation turns beta about the origin before the link (issue 29)",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "            ia, io = g + 3, g + 9",
                "            ia, io = g + 3, f + 9",
            ),
        ),
        ("tests/test_fused.py", "-k", "one_pass"),
    ),
    Mutation(
        "registration-terms-of-another-chunk",
        "a chunked fit's linearizations take the joint terms of the registration's first chunk "
        "for every chunk (issue 29)",
        (
            Edit(
                "calib/fit/normal_equations.py",
                "            if sl.start not in terms:\n"
                "                terms[sl.start] = (qs, joint_terms(model.structure, qs))\n"
                "            qs, jt = terms[sl.start]\n",
                "            if sl.start not in terms:\n"
                "                terms[sl.start] = (qs, joint_terms(model.structure, q[:size]))\n"
                "            qs, jt = terms[sl.start]\n",
            ),
        ),
        ("tests/test_fast_path.py", "-k", "fit_equals and 5000"),
    ),
    Mutation(
        "double-loop-weights-dropped",
        "a palletizer's chunked fit sums its unweighted Jacobians (the options dropped for a "
        "structure that evaluates itself)",
        (
            Edit(
                "calib/robot/kinematics.py",
                "        return _with_times(_written(ev, out, row_weights), times)",
                "        return _with_times(ev, times)",
            ),
        ),
        ("tests/test_scale_fit.py", "-k", "double_loop"),
    ),
    # --- review 5: the modules no mutation had looked at (tests/test_review5.py) -------------
    Mutation(
        "dataset-rad-columns-read-as-degrees",
        "a dataset with q1_rad..q6_rad columns is read as degrees: every joint 57x too small",
        (
            Edit(
                "calib/data/dataset.py",
                "    if u.joint != 1.0:\n        np.radians(q, out=q)",
                "    if True:\n        np.radians(q, out=q)",
            ),
        ),
        (R5, "tests/test_targets.py", "tests/test_cli_mistakes.py"),
    ),
    Mutation(
        "dataset-metre-columns-read-as-mm",
        "a dataset with x_m,y_m,z_m columns is read as millimetres: positions 1000x too small",
        (
            Edit(
                "calib/data/dataset.py",
                "    if u.position != 1.0:\n        pos *= 1e-3",
                "    if True:\n        pos *= 1e-3",
            ),
        ),
        (R5, "tests/test_targets.py", "tests/test_cli_mistakes.py"),
    ),
    Mutation(
        "dataset-quaternion-norm-unchecked",
        "a row whose quaternion has norm 1.2 (a typo in one cell) is normalised silently",
        (
            Edit(
                "calib/data/dataset.py",
                "                if abs(norm - 1.0) > 1e-3:\n"
                "                    raise CalibError(\n"
                '                        f"{path}: row {line}: quaternion',
                "                if abs(norm - 1.0) > 0.5:\n"
                "                    raise CalibError(\n"
                '                        f"{path}: row {line}: quaternion',
            ),
        ),
        (R5, "tests/test_dataset_fuzz.py", "tests/test_cli_mistakes.py"),
    ),
    Mutation(
        "dataset-units-flag-against-the-header-accepted",
        "--units m on a file whose columns say x_mm: read as the header says, the flag ignored",
        (
            Edit(
                "calib/data/dataset.py",
                "    elif units is not None and units != unit:",
                "    elif False:",
            ),
        ),
        (R5, "tests/test_targets.py", "tests/test_cli_mistakes.py"),
    ),
    Mutation(
        "dataset-split-cells-not-stripped",
        'a split cell " calibration" (a space after the comma) passes the check and is dropped',
        (
            Edit(
                "calib/data/dataset.py",
                '        mask = np.array([s.strip() == name for s in self.extra["split"]])',
                '        mask = np.array([s == name for s in self.extra["split"]])',
            ),
        ),
        (R5, "tests/test_cli_split.py", "tests/test_dataset_fuzz.py"),
    ),
    Mutation(
        "targets-positions-read-as-metres",
        "h4 compensate reads a targets file's x_mm,y_mm,z_mm as metres",
        (
            Edit(
                "calib/data/dataset.py",
                "            p = [u.position * _number(row[col[c]], ",
                "            p = [_number(row[col[c]], ",
            ),
        ),
        (R5, "tests/test_compensation.py"),
    ),
    Mutation(
        "iso9283-rp-orientation-population-std",
        "RPa, RPb, RPc from the population std (n instead of n - 1)",
        (
            Edit(
                "calib/use/iso9283.py",
                "        rp_abc = 3.0 * d.std(axis=0, ddof=1)",
                "        rp_abc = 3.0 * d.std(axis=0)",
            ),
        ),
        (R5, "tests/test_iso9283.py", "tests/test_angle_seams.py", "-m", "not slow"),
    ),
    Mutation(
        "iso9283-apy-of-z",
        "h4 iso9283 --json's APy_mm is the z component of the AP vector",
        (
            Edit(
                "calib/use/iso9283.py",
                '            "APy_mm": 1e3 * float(self.AP_xyz[1]),',
                '            "APy_mm": 1e3 * float(self.AP_xyz[2]),',
            ),
        ),
        (R5, "tests/test_iso9283.py", "tests/test_angle_seams.py", "-m", "not slow"),
    ),
    Mutation(
        "iso9283-cube-plane-a-face",
        "the ISO cube's plane C1-C2-C6-C5 (an off-by-one in the upper face): a face, not the "
        "diagonal plane through the centre",
        (
            Edit(
                "calib/use/iso9283.py",
                "    plane = corners[[0, 1, 6, 7]]",
                "    plane = corners[[0, 1, 5, 4]]",
            ),
        ),
        (R5, "tests/test_iso9283.py", "-m", "not slow"),
    ),
    Mutation(
        "iso9283-draws-noise-not-averaged-by-sqrt",
        "mean_ap_draws averages the barycentre's noise by n, not sqrt(n): the AP scatter too small",
        (
            Edit(
                "calib/use/iso9283.py",
                "    noise = rng.normal(0.0, sigma / np.sqrt(cycles), (draws, *bias.shape))",
                "    noise = rng.normal(0.0, sigma / cycles, (draws, *bias.shape))",
            ),
        ),
        (R5, "tests/test_iso9283.py", "-m", "not slow"),
    ),
    Mutation(
        "iso9283-table-ap-and-rp-swapped",
        "h4 iso9283's Markdown table prints RP under AP and AP under RP",
        (
            Edit(
                "calib/use/iso9283.py",
                "            f\"| {pid} | {f.n} | {d['AP_mm']:.4f} | {d['RP_mm']:.4f} | ",
                "            f\"| {pid} | {f.n} | {d['RP_mm']:.4f} | {d['AP_mm']:.4f} | ",
            ),
        ),
        (R5, "tests/test_iso9283.py", "tests/test_sessions.py", "-m", "not slow"),
    ),
    Mutation(
        "calibrate-payload-com-taken-as-metres",
        "h4 calibrate --payload-com-mm 0,0,50 records a centre of mass 50 m from the probe",
        (
            Edit(
                "calib/cli/calibrate.py",
                "    com_m = (1e-3 * com[0], 1e-3 * com[1], 1e-3 * com[2])",
                "    com_m = (com[0], com[1], com[2])",
            ),
        ),
        (R5, "tests/test_payload_sources.py"),
    ),
    Mutation(
        "calibrate-payload-com-y-and-z-swapped",
        "h4 calibrate --payload-com-mm X,Y,Z records (X, Z, Y)",
        (
            Edit(
                "calib/cli/calibrate.py",
                "    com_m = (1e-3 * com[0], 1e-3 * com[1], 1e-3 * com[2])",
                "    com_m = (1e-3 * com[0], 1e-3 * com[2], 1e-3 * com[1])",
            ),
        ),
        (R5, "tests/test_payload_sources.py"),
    ),
    Mutation(
        "compensate-payload-com-y-and-z-swapped",
        "h4 compensate --payload-com-mm X,Y,Z puts the payload's centre of mass at (X, Z, Y)",
        (
            Edit(
                "calib/cli/compensate.py",
                "        Payload(args.payload_kg, (1e-3 * com[0], 1e-3 * com[1], 1e-3 * com[2])),",
                "        Payload(args.payload_kg, (1e-3 * com[0], 1e-3 * com[2], 1e-3 * com[1])),",
            ),
        ),
        (R5, "tests/test_payload_sources.py", "tests/test_compensation.py"),
    ),
    Mutation(
        "calibrate-side-files-keep-the-json-suffix",
        "h4 calibrate --out PARAMS.json writes PARAMS.json.robot.toml and PARAMS.json.summary.md",
        (
            Edit(
                "calib/cli/calibrate.py",
                '    return p.with_name(p.stem + suffix) if p.suffix == ".json" else '
                "p.with_name(p.name + suffix)",
                "    return p.with_name(p.name + suffix)",
            ),
        ),
        (R5, "tests/test_cli.py"),
    ),
    Mutation(
        "compensate-nominal-columns-in-radians",
        "h4 compensate's *_nominal_deg columns hold radians",
        (
            Edit(
                "calib/cli/compensate.py",
                '        lines[k + 1] += "," + ",".join(repr(math.degrees(v)) for v in '
                "result.q_nominal[i])",
                '        lines[k + 1] += "," + ",".join(repr(v) for v in result.q_nominal[i])',
            ),
        ),
        (R5, "tests/test_payload_sources.py", "tests/test_compensation.py"),
    ),
    Mutation(
        "compensate-target-row-off-by-one",
        "h4 compensate's target_row column names the line before the target's",
        (
            Edit(
                "calib/cli/compensate.py",
                '    extra["target_row"] = [int(targets.rows[i]) for i in idx]',
                '    extra["target_row"] = [int(targets.rows[i]) - 1 for i in idx]',
            ),
        ),
        (R5, "tests/test_compensation.py"),
    ),
    Mutation(
        "compensate-program-note-on-repeated-ids",
        "h4 compensate calls p1, p1, p2 an ordered program (the note on --program)",
        (
            Edit(
                "calib/cli/compensate.py",
                "    return all(b > a for a, b in itertools.pairwise(nums))",
                "    return all(b >= a for a, b in itertools.pairwise(nums))",
            ),
        ),
        (R5, "tests/test_compensation.py"),
    ),
    Mutation(
        "select-representative-written-in-radians",
        "h4 select writes a joint the joint rule moved inside its limits in radians under *_deg",
        (
            Edit(
                "calib/cli/select.py",
                "                cells[c] = repr(q[i, j] if rad[j] else math.degrees(q[i, j]))",
                "                cells[c] = repr(q[i, j])",
            ),
        ),
        (R5, "tests/test_selection.py", "tests/test_cli_mistakes.py"),
    ),
    Mutation(
        "select-k-zero-accepted",
        "h4 select --k 0 writes a file of no rows instead of a one-line refusal",
        (Edit("calib/cli/select.py", "    if args.k < 1:", "    if args.k < 0:"),),
        (R5, "tests/test_selection.py", "tests/test_cli_mistakes.py"),
    ),
    Mutation(
        "check-unusable-exits-zero",
        "h4 check on a file it calls not usable exits 0: a script goes on to calibrate",
        (Edit("calib/cli/check.py", "    return 0 if report.usable else 2", "    return 0"),),
        (R5, *CHECK_TESTS[:2]),
    ),
    Mutation(
        "describe-check-mismatch-exits-zero",
        "h4 describe --check of a description that disagrees with its URDF exits 0",
        (
            Edit(
                "calib/cli/describe.py",
                "        print(msg, file=sys.stderr)\n        return 2",
                "        print(msg, file=sys.stderr)\n        return 0",
            ),
        ),
        (R5, *DESCRIBE_TESTS),
    ),
    Mutation(
        "serial-chain-limits-of-a-negative-coefficient",
        "the exported serial chain's virtual joint (q2p - q2) gets the limits lo2p - lo2, "
        "hi2p - hi2: the interval arithmetic forgets the sign",
        (
            Edit(
                "calib/use/export.py",
                "            (float(np.minimum(c * lo, c * hi).sum()), float(np.maximum(c * lo, "
                "c * hi).sum()))",
                "            (float((c * lo).sum()), float((c * hi).sum()))",
            ),
        ),
        (R5, "tests/test_export.py", "tests/test_export_every_model.py"),
    ),
    Mutation(
        "within-limits-exclusive",
        "a configuration exactly at a joint limit is refused as outside it",
        (
            Edit(
                "calib/robot/sampling.py",
                "    ok = np.all((q >= robot.lower) & (q <= robot.upper), axis=1)",
                "    ok = np.all((q > robot.lower) & (q < robot.upper), axis=1)",
            ),
        ),
        (R5, "tests/test_palletizer_compensation.py", "tests/test_selection.py"),
    ),
    Mutation(
        "within-limits-loop-angle-inclusive",
        "a configuration exactly at a loop-angle limit (the parallelogram's flat fold) passes",
        (
            Edit(
                "calib/robot/sampling.py",
                "        ok &= (g > robot.gamma_limits[0]) & (g < robot.gamma_limits[1])",
                "        ok &= (g >= robot.gamma_limits[0]) & (g <= robot.gamma_limits[1])",
            ),
        ),
        (R5, "tests/test_palletizer_compensation.py", "tests/test_selection.py"),
    ),
    Mutation(
        "tracker-ppm-taken-as-mm-per-metre",
        "h4 simulate --noise-ppm 5 gives 5 mm per metre of range, not 5 um",
        (
            Edit(
                "testbed/tracker.py",
                "at its frame's origin\n    sigma = 1e-3 * tracker.noise_mm + 1e-6 * noise_ppm",
                "at its frame's origin\n    sigma = 1e-3 * tracker.noise_mm + 1e-3 * noise_ppm",
            ),
        ),
        (R5, "tests/test_targets.py", "tests/test_testbed_tracker.py"),
    ),
    Mutation(
        "tracker-range-from-the-robot-base",
        "the distance-dependent noise uses the range from the robot's base, not the tracker",
        (
            Edit(
                "testbed/tracker.py",
                "    dist = np.linalg.norm(true, axis=1)  # the tracker sits at its frame's origin",
                "    dist = np.linalg.norm(true - tracker.base_T[:3, 3], axis=1)",
            ),
        ),
        (R5, "tests/test_targets.py", "tests/test_testbed_tracker.py"),
    ),
    Mutation(
        "tracker-nest-offsets-rotated-back",
        "the reflectors of the nest placed with the probe's rotation transposed",
        (
            Edit(
                "testbed/tracker.py",
                '    true = np.einsum("nij,nj->ni", true_T[config, :3, :3], offsets[target])',
                '    true = np.einsum("nji,nj->ni", true_T[config, :3, :3], offsets[target])',
            ),
        ),
        (R5, "tests/test_targets.py", "tests/test_testbed_tracker.py"),
    ),
    Mutation(
        "tracker-a-configuration-may-see-no-reflector",
        "with --missing-fraction a configuration can lose every reflector (a row-less config)",
        (
            Edit(
                "testbed/tracker.py",
                "    seen[np.arange(n), rng.integers(0, k, n)] = True\n",
                "",
            ),
        ),
        (R5, "tests/test_targets.py", "tests/test_testbed_tracker.py"),
    ),
    Mutation(
        "tracker-merged-target-indices-collide",
        "reflectors and probes merged into one campaign: the first probe gets the last "
        "reflector's target index",
        (
            Edit(
                "testbed/tracker.py",
                "    shift = first_targets\n",
                "    shift = first_targets - 1\n",
            ),
        ),
        (R5, "tests/test_targets_probes.py", "tests/test_testbed_tracker.py"),
    ),
    Mutation(
        "env-truncated-one-step-late",
        "the gym episode runs budget + 1 steps before truncation",
        (
            Edit(
                "testbed/env.py",
                "        truncated = self.steps >= self.budget",
                "        truncated = self.steps > self.budget",
            ),
        ),
        (R5, "tests/test_env.py"),
    ),
    Mutation(
        "env-measured-fraction-over-the-budget",
        "observation 13 (the fraction of the steps that measured) divides by the budget",
        (
            Edit(
                "testbed/env.py",
                "            n / self.steps if self.steps else 0.0,",
                "            n / self.budget,",
            ),
        ),
        (R5,),  # test_env.py does not catch it, and takes minutes
    ),
    Mutation(
        "env-eigenvalues-smallest-first",
        "observation 15.. lists the information matrix's eigenvalues smallest first",
        (
            Edit(
                "testbed/env.py",
                "        ev = np.linalg.eigvalsh(self.M)[::-1]",
                "        ev = np.linalg.eigvalsh(self.M)",
            ),
        ),
        (R5,),  # test_env.py does not catch it, and takes minutes
    ),
    Mutation(
        "target-candidates-sigmas-swapped",
        "a target campaign's candidates take the position sigma from the orientation columns",
        (
            Edit(
                "calib/design/target_selection.py",
                "        sigma_pos=float(np.median(rows.sigma[:, 3:])),\n"
                "        sigma_rot=float(np.median(rows.sigma[:, :3])),",
                "        sigma_pos=float(np.median(rows.sigma[:, :3])),\n"
                "        sigma_rot=float(np.median(rows.sigma[:, 3:])),",
            ),
        ),
        (R5, "tests/test_targets.py", "tests/test_selection.py"),
    ),
    Mutation(
        "target-candidates-every-row-six-residuals",
        "a reflector's row counted as six residuals in the candidates' row counts",
        (
            Edit(
                "calib/design/target_selection.py",
                "        counts[c] += int(measured[i].sum())",
                "        counts[c] += measured.shape[1]",
            ),
        ),
        (R5, "tests/test_targets.py", "tests/test_selection.py"),
    ),
    Mutation(
        "recording-base-b-not-a-length",
        "the recordings' parameter bars show the base's b_* deviations in SI with the gains",
        (
            Edit(
                "testbed/recording.py",
                '    kind = name.split("_")[0]\n    if kind in ("a", "b", "d"):',
                '    kind = name.split("_")[0]\n    if kind in ("a", "d"):',
            ),
        ),
        (R5,),  # test_recording.py does not catch it, and takes minutes
    ),
    Mutation(
        "recording-compliance-in-mrad",
        "the recordings' compliance bars labelled urad but scaled to mrad",
        (
            Edit(
                "testbed/recording.py",
                '    "compliance": (1e6, "µrad"),',
                '    "compliance": (1e3, "µrad"),',
            ),
        ),
        (R5,),  # test_recording.py does not catch it, and takes minutes
    ),
    Mutation(
        "recording-magnification-rounds-up",
        "error arrows magnified by the decade above: 10x longer than the 0.1 m they aim at",
        (
            Edit(
                "testbed/recording.py",
                "    k = 10 ** np.floor(np.log10(raw))",
                "    k = 10 ** np.ceil(np.log10(raw))",
            ),
        ),
        (R5,),  # test_recording.py does not catch it, and takes minutes
    ),
    Mutation(
        "recording-histogram-counts-not-fractions",
        "the error histograms' heights are counts: two models of different row counts compare "
        "unequally",
        (
            Edit(
                "testbed/recording.py",
                "                counts / max(len(v), 1),",
                "                counts,",
            ),
        ),
        (R5, "tests/test_recording.py"),
    ),
    Mutation(
        "recording-convergence-residual-in-metres",
        "the convergence series' log10 mean position residual is of metres, not millimetres",
        (
            Edit(
                "testbed/recording.py",
                "            np.log10(np.maximum([h.mean_position * 1e3 for h in history], "
                "1e-300)),",
                "            np.log10(np.maximum([h.mean_position for h in history], 1e-300)),",
            ),
        ),
        (R5,),  # test_recording.py does not catch it, and takes minutes
    ),
    Mutation(
        "tracker-merge-shift-from-the-targets-seen",
        "h4 simulate --probes 2 --targets 2 --missing 0.8: a probe never seen shifts the "
        "reflectors' indices onto the probes' names (review 5's real bug)",
        (
            Edit(
                "testbed/tracker.py",
                "    shift = first_targets\n",
                "    shift = int(first.target.max()) + 1 if len(first.target) else 0\n",
            ),
        ),
        (R5, "tests/test_targets_probes.py"),
    ),
    Mutation(
        "targets-rad-program-read-as-degrees",
        "h4 compensate on targets whose program joints are *_rad: read as degrees",
        (
            Edit(
                "calib/data/dataset.py",
                "                q = [math.radians(v) if u.joint != 1.0 else v for v in values]",
                "                q = [math.radians(v) for v in values]",
            ),
        ),
        (R5, "tests/test_compensation.py"),
    ),
    Mutation(
        "targets-units-not-resolved",
        "h4 compensate refuses x_m,y_m,z_m targets and echoes *_rad program columns beside the "
        "*_deg ones (a JOINTS.csv h4's reader calls mixed units: review 5's real bug)",
        (
            Edit(
                "calib/data/dataset.py",
                "    header = _canonical_header(header, u)\n"
                "    missing = [c for c in POSITION_COLUMNS if c not in header]",
                "    missing = [c for c in POSITION_COLUMNS if c not in header]",
            ),
        ),
        (R5, "tests/test_compensation.py"),
    ),
    # the converter's tests call its main in-process (tests/test_real_fanuc.py's _convert):
    # they must still read what the script writes
    Mutation(
        "fanuc-converter-smrs-reversed",
        "the FANUC converter labels N1 as smr3 and N3 as smr1: every target's rows swapped",
        (
            Edit(
                "scripts/convert_boby_klimchik.py",
                'out.append([f"c{k:02d}", f"smr{smr + 1}", *xyz, *joints])',
                'out.append([f"c{k:02d}", f"smr{N_SMR - smr}", *xyz, *joints])',
            ),
        ),
        (
            "tests/test_real_fanuc.py::"
            "test_converter_writes_one_row_per_smr_with_the_controller_joints",
        ),
    ),
    # --- review 6: the modules no mutation had named (tests/test_review6.py) ------------------
    # testbed/equilibrium.py
    Mutation(
        "equilibrium-upper-limit-unchecked",
        "h4 simulate --joints with a joint above its upper limit: simulated, not refused",
        (
            Edit(
                "testbed/equilibrium.py",
                "    bad = (q < lo - tol) | (q > hi + tol)\n",
                "    bad = q < lo - tol\n",
            ),
        ),
        (R6, *EQ_TESTS),
    ),
    Mutation(
        "equilibrium-singularity-margin-as-degrees",
        "a configuration 1 deg from the parallelogram's singularity simulated (a margin already "
        "in radians converted again)",
        (
            Edit(
                "testbed/equilibrium.py",
                "    near = np.abs(np.sin(gamma)) < math.sin(p.singularity_margin)",
                "    near = np.abs(np.sin(gamma)) < math.sin(math.radians(p.singularity_margin))",
            ),
        ),
        (R6, *EQ_TESTS),
    ),
    Mutation(
        "equilibrium-limit-message-in-radians",
        "the refusal of a joint outside its limits states its value in radians labelled deg",
        (
            Edit(
                "testbed/equilibrium.py",
                "{robot.joints[j]} = {math.degrees(q[i, j]):.4f} deg is outside",
                "{robot.joints[j]} = {q[i, j]:.4f} deg is outside",
            ),
        ),
        (R6, *EQ_TESTS),
    ),
    Mutation(
        "equilibrium-upper-arm-jacobian-sign",
        "the closure Jacobian's upper-arm column with the wrong sign (the pin is on the upper arm)",
        (
            Edit(
                "testbed/equilibrium.py",
                "            J[:, :, 0] = -_cross(",
                "            J[:, :, 0] = _cross(",
            ),
        ),
        (R6, *EQ_TESTS),
    ),
    Mutation(
        "equilibrium-slide-jacobian-sign",
        "the closure Jacobian's pin-slide column with the wrong sign",
        (
            Edit(
                "testbed/equilibrium.py",
                "            J[:, :, 4] = -xaxis[:, j[SLIDE_JOINT]]",
                "            J[:, :, 4] = xaxis[:, j[SLIDE_JOINT]]",
            ),
        ),
        (R6, *EQ_TESTS),
    ),
    Mutation(
        "equilibrium-deflection-sign",
        "Equilibrium.deflection is commanded minus actual: the compliance form's truth flipped",
        (
            Edit(
                "testbed/equilibrium.py",
                "            deflection=x[:, :2] - x_cmd[:, :2],",
                "            deflection=x_cmd[:, :2] - x[:, :2],",
            ),
        ),
        (R6, *EQ_TESTS),
    ),
    Mutation(
        "equilibrium-serial-step-sign",
        "a plain arm's Newton steps away from its springs' balance",
        (
            Edit(
                "testbed/equilibrium.py",
                "            x = x + f / K\n",
                "            x = x - f / K\n",
            ),
        ),
        (R6, "tests/test_testbed_robots.py"),
    ),
    Mutation(
        "equilibrium-refusal-miscounts-the-others",
        "'did not converge at pose 3; 2 more poses too' when only one other pose failed",
        (
            Edit(
                "testbed/equilibrium.py",
                '            + (f"; {int(bad.sum()) - 1} more poses too"',
                '            + (f"; {int(bad.sum())} more poses too"',
            ),
        ),
        (R6, *EQ_TESTS),
    ),
    Mutation(
        "equilibrium-concatenate-first-iterations",
        "the thermal robots' joined equilibrium reports the first part's Newton steps, not the "
        "most",
        (
            Edit(
                "testbed/equilibrium.py",
                "            out[f.name] = max(e.iterations for _, e in parts)",
                "            out[f.name] = first.iterations",
            ),
        ),
        (R6, "tests/test_testbed_effects.py"),
    ),
    Mutation(
        "equilibrium-offsets-ignored",
        "the effects' transmission errors and backlash never reach the hinges",
        (
            Edit(
                "testbed/equilibrium.py",
                "            v = v + offsets\n",
                "            v = v + 0.0 * offsets\n",
            ),
        ),
        (R6, "tests/test_testbed_effects.py"),
    ),
    Mutation(
        "equilibrium-bending-hinge-pin-sign",
        "a bending hinge under the pin moves the closure as if it moved frame 4'",
        (
            Edit(
                "testbed/equilibrium.py",
                "[[float(b in a4), -float(b in ap)] for b in bodies]",
                "[[float(b in a4), float(b in ap)] for b in bodies]",
            ),
        ),
        (R6, "tests/test_testbed_effects.py"),
    ),
    # testbed/actions.py
    Mutation(
        "actions-gamma-range-from-the-crank-lower-limit",
        "the env's loop-angle range from the crank's lower limit: actions outside the joint box",
        (
            Edit(
                "testbed/actions.py",
                "        a = max(glo, su[0] - hi[ic] + off) + EDGE",
                "        a = max(glo, su[0] - lo[ic] + off) + EDGE",
            ),
        ),
        (R6, *ENV_TESTS),
    ),
    Mutation(
        "actions-crank-coupling-ignored",
        "the action map's ranges ignore the IRB 4400's coupling (its q3 is the crank relative to "
        "the upper arm): loop angles and cranks beyond their limits (review 6's real bug: the "
        "map took the loop angle as q2 - q3 and action_of_q did not invert q_of_action)",
        (
            Edit(
                "testbed/actions.py",
                "        return iu, ic, ou + up.theta - oc - cr.theta, cu[iu] - cc[iu]",
                "        return iu, ic, ou + up.theta - oc - cr.theta, 1.0",
            ),
        ),
        (R6, *ENV_TESTS),
    ),
    Mutation(
        "actions-loop-offset-sign",
        "the action map's loop-angle offset (the theta offsets and the joint map's) with its sign "
        "flipped: the IRB 4400 has no loop angle left",
        (
            Edit(
                "testbed/actions.py",
                "        return iu, ic, ou + up.theta - oc - cr.theta, cu[iu] - cc[iu]",
                "        return iu, ic, oc + cr.theta - ou - up.theta, cu[iu] - cc[iu]",
            ),
        ),
        (R6, *ENV_TESTS),
    ),
    Mutation(
        "actions-of-q-crank-uncoupled",
        "action_of_q sets the IRB 4400's crank as if uncoupled: its base warp read at another "
        "configuration, the action of a greedy policy's choice commands another base angle",
        (
            Edit(
                "testbed/actions.py",
                "            crank_for_gamma(self.robot, q, gamma)\n"
                "        u = (q - lo) / (hi - lo)",
                "            q[:, ic] = q[:, iu] - gamma\n        u = (q - lo) / (hi - lo)",
            ),
        ),
        (R6, *ENV_TESTS),
    ),
    Mutation(
        "actions-not-clipped",
        "an action of 3 (outside the Box) commands a configuration beyond the joint limits",
        (
            Edit(
                "testbed/actions.py",
                "        u = 0.5 * (np.clip(self._rows(action), -1.0, 1.0) + 1.0)",
                "        u = 0.5 * (self._rows(action) + 1.0)",
            ),
        ),
        (R6, *ENV_TESTS),
    ),
    Mutation(
        "actions-cdf-density-on-either-end",
        "a warp cell counted as seen when only one of its ends is seen",
        (
            Edit(
                "testbed/actions.py",
                "np.where(ok[:, 1:] & ok[:, :-1], 1.0, self.floor)",
                "np.where(ok[:, 1:] | ok[:, :-1], 1.0, self.floor)",
            ),
        ),
        (R6, *ENV_TESTS),
    ),
    Mutation(
        "actions-line-of-sight-turned-the-wrong-way",
        "the base warp turns the tracker by Rz(rel) instead of Rz(-rel): the seen sector mirrored",
        (
            Edit(
                "testbed/actions.py",
                "                c * t[0] + s * t[1] - p[:, :1],\n"
                "                -s * t[0] + c * t[1] - p[:, 1:2],",
                "                c * t[0] - s * t[1] - p[:, :1],\n"
                "                s * t[0] + c * t[1] - p[:, 1:2],",
            ),
        ),
        (R6, *ENV_TESTS),
    ),
    Mutation(
        "actions-facing-angle-as-radians",
        "the action map's facing angle of 60 taken as radians: every direction counts as seen",
        (
            Edit(
                "testbed/actions.py",
                "        ok = cosang > math.cos(math.radians(self.facing_deg))",
                "        ok = cosang > math.cos(self.facing_deg)",
            ),
        ),
        (R6, *ENV_TESTS),
    ),
    Mutation(
        "actions-min-height-on-y",
        "the action map's minimum height compared with the probe's y",
        (
            Edit(
                "testbed/actions.py",
                "            ok &= (p[:, 2] > self.min_height)[:, None]",
                "            ok &= (p[:, 1] > self.min_height)[:, None]",
            ),
        ),
        (R6, *ENV_TESTS),
    ),
    Mutation(
        "actions-floor-zero-accepted",
        "ActionMap(floor=0): accepted, and every unseen interval gets no action (NaN where none "
        "is seen)",
        (
            Edit(
                "testbed/actions.py",
                "        if not 0 < self.floor <= 1:",
                "        if not 0 <= self.floor <= 1:",
            ),
        ),
        (R6, *ENV_TESTS),
    ),
    Mutation(
        "actions-width-unchecked",
        "ActionMap.q_of_action on 5 values of a 6-joint robot: a numpy broadcast error or a "
        "silent wrong map, not a one-line CalibError",
        (
            Edit(
                "testbed/actions.py",
                "        if a.ndim != 2 or a.shape[1] != n:",
                "        if a.ndim != 2:",
            ),
        ),
        (R6, *ENV_TESTS),
    ),
    # calib/provenance.py
    Mutation(
        "provenance-dirty-inverted",
        "PARAMS.json's git_commit says -dirty on a clean checkout and not on a modified one",
        (
            Edit(
                "calib/provenance.py",
                '("-dirty" if status.stdout.strip() else "")',
                '("" if status.stdout.strip() else "-dirty")',
            ),
        ),
        (R6, *PROVENANCE_TESTS),
    ),
    Mutation(
        "provenance-untracked-files-make-dirty",
        "a run folder or a scratch file (untracked) makes every result's commit -dirty",
        (
            Edit(
                "calib/provenance.py",
                '"--porcelain", "--untracked-files=no"],',
                '"--porcelain"],',
            ),
        ),
        (R6, *PROVENANCE_TESTS),
    ),
    Mutation(
        "provenance-no-commit-is-a-commit",
        "a repository without a commit yet records git_commit 'HEAD'",
        (
            Edit(
                "calib/provenance.py",
                "        if head.returncode != 0 or not head.stdout.strip():",
                "        if not head.stdout.strip():",
            ),
        ),
        (R6, *PROVENANCE_TESTS),
    ),
    Mutation(
        "provenance-mujoco-version-missing",
        "config.json of a run does not say which MuJoCo simulated it",
        (
            Edit(
                "calib/provenance.py",
                'LIBRARIES = ("numpy", "scipy", "mujoco", "rerun-sdk", "gymnasium")',
                'LIBRARIES = ("numpy", "scipy", "rerun-sdk", "gymnasium")',
            ),
        ),
        (R6, *PROVENANCE_TESTS),
    ),
    # testbed/export_mjcf.py
    Mutation(
        "mjcf-tracker-site-not-inverted",
        "h4 export --format mjcf: site tracker at base_T instead of its inverse",
        (
            Edit(
                "testbed/export_mjcf.py",
                "    tracker = invert_transforms(twin.base)",
                "    tracker = twin.base",
            ),
        ),
        (R6, *EXPORT_TESTS),
    ),
    Mutation(
        "mjcf-sites-at-six-digits",
        "the twin's sites (probe, tracker) written at MuJoCo's 6 significant digits: "
        "micrometres off",
        (
            Edit(
                "testbed/export_mjcf.py",
                '    for tag, get in (("body", spec.body), ("site", spec.site)):',
                '    for tag, get in (("body", spec.body),):',
            ),
        ),
        (R6, *EXPORT_TESTS),
    ),
    Mutation(
        "mjcf-twin-difference-mean",
        "the twin's header states the mean difference as 'at most'",
        (
            Edit(
                "testbed/export_mjcf.py",
                "    pos = float(np.linalg.norm(got[:, :3, 3] - want[:, :3, 3], axis=1).max())",
                "    pos = float(np.linalg.norm(got[:, :3, 3] - want[:, :3, 3], axis=1).mean())",
            ),
        ),
        (R6, *EXPORT_TESTS),
    ),
    Mutation(
        "mjcf-deflection-size-keeps-the-wrong-terms",
        "the header's deflection size zeroes the geometry instead of the deflection terms",
        (
            Edit(
                "testbed/export_mjcf.py",
                "np.where([name in terms for name in cal.model.parameters], 0.0, cal.x)",
                "np.where([name in terms for name in cal.model.parameters], cal.x, 0.0)",
            ),
        ),
        (R6, *EXPORT_TESTS),
    ),
    Mutation(
        "mjcf-scene-may-replace-the-twin",
        "h4 export --format mjcf --out scene.xml: the scene overwrites the twin just written",
        (
            Edit(
                "testbed/export_mjcf.py",
                '    )\n    scene_path = out.with_name("scene.xml")\n'
                "    if scene_path.resolve() == out.resolve():\n"
                '        raise CalibError(f"{out}: the twin cannot be called scene.xml (the scene '
                'goes there)")\n'
                "    return {out: header + full_precision_xml(spec), scene_path: scene}",
                '    )\n    scene_path = out.with_name("scene.xml")\n'
                "    return {out: header + full_precision_xml(spec), scene_path: scene}",
            ),
        ),
        (R6, *EXPORT_TESTS),
    ),
    Mutation(
        "mjcf-chain-angles-without-theta",
        "the compliance twin's gravity form fitted on the joint variables, not the chain angles",
        (
            Edit(
                "testbed/export_mjcf.py",
                "        out.append(q @ np.array(c) + o + robot.link(name).theta)",
                "        out.append(q @ np.array(c) + o)",
            ),
        ),
        (R6, *EXPORT_TESTS),
    ),
    Mutation(
        "mjcf-negative-g1-accepted",
        "a compliance twin for G1 < 0: a negative stiffness, no refusal",
        (
            Edit(
                "testbed/export_mjcf.py",
                "    if not k_u > 0:\n",
                "    if math.isnan(k_u):\n",
            ),
        ),
        (R6, *EXPORT_TESTS),
    ),
    Mutation(
        "mjcf-frame-in-body-offset-from-d",
        "Model 5's twin places its masses with the d error as the frame's angle offset",
        (
            Edit(
                "testbed/export_mjcf.py",
                '    e = errors.get(f"theta_{link}", 0.0)',
                '    e = errors.get(f"d_{link}", 0.0)',
            ),
        ),
        (R6, *EXPORT_TESTS, "tests/test_serial_gravity.py"),
    ),
    # testbed/workspace.py
    Mutation(
        "workspace-height-on-y",
        "random calibration configurations keep the probe's y, not its height, above 0.3 m",
        (
            Edit(
                "testbed/workspace.py",
                "        ok = T[:, 2, 3] > min_height",
                "        ok = T[:, 1, 3] > min_height",
            ),
        ),
        (R6, *WORKSPACE_TESTS),
    ),
    Mutation(
        "workspace-facing-as-radians",
        "h4 simulate's configurations face the tracker within 60 rad: anywhere",
        (
            Edit(
                "testbed/workspace.py",
                '"ni,ni->n", T[:, :3, 2], los) > math.cos(math.radians(facing_deg))',
                '"ni,ni->n", T[:, :3, 2], los) > math.cos(facing_deg)',
            ),
        ),
        (R6, *WORKSPACE_TESTS),
    ),
    Mutation(
        "workspace-margin-widens-the-limits",
        "the limit margin added outside the limits: configurations beyond the joint limits",
        (
            Edit(
                "testbed/workspace.py",
                "    lo = robot.lower + math.radians(limit_margin_deg)",
                "    lo = robot.lower - math.radians(limit_margin_deg)",
            ),
        ),
        (R6, *WORKSPACE_TESTS),
    ),
    Mutation(
        "workspace-crank-upper-limit-unchecked",
        "the crank drawn from the loop angle may pass its upper limit",
        (
            Edit(
                "testbed/workspace.py",
                "            ok &= (q[:, ic] >= lo[ic]) & (q[:, ic] <= hi[ic])",
                "            ok &= q[:, ic] >= lo[ic]",
            ),
        ),
        (R6, *WORKSPACE_TESTS),
    ),
    # testbed/experiments/
    Mutation(
        "pose-selection-k-interpolated-from-the-wrong-end",
        "pose-selection's K to reach a level interpolated from the larger K's end",
        (
            Edit(
                "testbed/experiments/pose_selection.py",
                "            return float(k0 + (k1 - k0) * (c0 - level) / (c0 - c1))",
                "            return float(k0 + (k1 - k0) * (c1 - level) / (c1 - c0))",
            ),
        ),
        (R6, "tests/test_env.py::test_k_to_reach_interpolates_and_needs_to_stay_below"),
    ),
    Mutation(
        "pose-selection-empty-column-mean-zero",
        "a K where every fit failed shows a mean error of 0 mm (the best), not NaN",
        (
            Edit(
                "testbed/experiments/pose_selection.py",
                "    return [float(t / k) if k else math.nan for t, k in zip(total, n)]",
                "    return [float(t / max(k, 1)) for t, k in zip(total, n)]",
            ),
        ),
        (
            R6,
            "tests/test_first_hour.py::test_pose_selection_means_skip_empty_columns_without_a_warning",
        ),
    ),
    Mutation(
        "campaign-rotation-sigma-in-degrees",
        "Table IV's fits weight orientation by 0.01 rad instead of 0.01 deg",
        (
            Edit(
                "testbed/experiments/campaign.py",
                "    return camp.sim.tracker.noise_mm * 1e-3 or 1e-6, math.radians(\n"
                "        camp.sim.tracker.noise_deg\n"
                "    ) or 1e-6",
                "    return camp.sim.tracker.noise_mm * 1e-3 or 1e-6, (\n"
                "        camp.sim.tracker.noise_deg\n"
                "    ) or 1e-6",
            ),
        ),
        (R6, "tests/test_experiments.py"),
    ),
    Mutation(
        "campaign-ratio-to-floor-inverted",
        "results.json's ratio_to_floor is floor / error",
        (
            Edit(
                "testbed/experiments/campaign.py",
                '    return {n: m.mean() / m.mean("floor") for n, m in res.items()',
                '    return {n: m.mean("floor") / m.mean() for n, m in res.items()',
            ),
        ),
        (R6, "tests/test_serial_gravity.py", "tests/test_experiments.py"),
    ),
    Mutation(
        "campaign-compliance-beats-rigid-reversed",
        "another robot's table4 says compliance beats rigid where it does not",
        (
            Edit(
                "testbed/experiments/campaign.py",
                '            out[rigid] = res[f"{rigid}+compliance"].mean() < res[rigid].mean()',
                '            out[rigid] = res[f"{rigid}+compliance"].mean() > res[rigid].mean()',
            ),
        ),
        (R6, "tests/test_serial_gravity.py", "tests/test_experiments.py"),
    ),
    Mutation(
        "campaign-compliance-form-in-mrad",
        "Table IV's summary gives the true deflections in mrad labelled urad",
        (
            Edit(
                "testbed/experiments/campaign.py",
                '        out[f"{key}_rms_urad"] = float(np.sqrt(np.mean(d[:, col] ** 2)) * 1e6)',
                '        out[f"{key}_rms_urad"] = float(np.sqrt(np.mean(d[:, col] ** 2)) * 1e3)',
            ),
        ),
        (R6, "tests/test_experiments.py"),
    ),
    Mutation(
        "campaign-compliance-basis-without-offset",
        "the compliance form's bases cos/sin of the joint variable, not of the chain angle",
        (
            Edit(
                "testbed/experiments/campaign.py",
                "        arg = q @ np.asarray(term.coeffs) + term.offset",
                "        arg = q @ np.asarray(term.coeffs)",
            ),
        ),
        (R6, "tests/test_experiments.py"),
    ),
    Mutation(
        "table4-row-pitch-and-yaw-swapped",
        "Table IV's pitch columns hold the yaw errors",
        (
            Edit(
                "testbed/experiments/table4.py",
                '    for k in ("roll", "pitch", "yaw"):\n'
                '        row += [r[k]["mean"], r[k]["std"]]',
                '    for k in ("roll", "yaw", "pitch"):\n'
                '        row += [r[k]["mean"], r[k]["std"]]',
            ),
        ),
        (R6, "tests/test_experiments.py"),
    ),
    Mutation(
        "table5-beta-as-a-length",
        "Table V's beta deviations (angles) scaled to mm",
        (
            Edit(
                "testbed/experiments/table4.py",
                'return (1e3, "mm") if name.split("_")[0] in ("a", "d", "b") else',
                'return (1e3, "mm") if name.split("_")[0] in ("a", "d", "b", "beta") else',
            ),
        ),
        (R6, "tests/test_experiments.py"),
    ),
    Mutation(
        "table3-difference-reversed",
        "Table III's difference column is paper minus identified",
        (
            Edit(
                "testbed/experiments/paper_sim.py",
                '                "difference": value * 1e3 - paper.TABLE3_IDENTIFIED[name],',
                '                "difference": paper.TABLE3_IDENTIFIED[name] - value * 1e3,',
            ),
        ),
        (R6, "tests/test_identify.py"),
    ),
    Mutation(
        "table3-std-in-metres",
        "Table III's std column in metres beside millimetre values",
        (
            Edit(
                "testbed/experiments/paper_sim.py",
                '                "std": math.sqrt(cal.cov[i, i]) * 1e3\n',
                '                "std": math.sqrt(cal.cov[i, i])\n',
            ),
        ),
        (R6, "tests/test_identify.py"),
    ),
    Mutation(
        "sessions-later-over-own-inverted",
        "h4 run sessions: later_over_own is own / later (a new set-up looks better)",
        (
            Edit(
                "testbed/experiments/sessions.py",
                '        entry["later_over_own"] = '
                'entry["later"]["position_mm_true"]["mean"] / own',
                '        entry["later_over_own"] = '
                'own / entry["later"]["position_mm_true"]["mean"]',
            ),
        ),
        (R6,),  # no other test runs the sessions experiment's helpers,
    ),
    Mutation(
        "sessions-calibration-on-the-validation-rows",
        "h4 run sessions fits on the held-out rows and validates on the calibration rows",
        (
            Edit(
                "testbed/experiments/sessions.py",
                "    return rows(~val), rows(val), m.true[val]",
                "    return rows(val), rows(~val), m.true[val]",
            ),
        ),
        (R6,),  # no other test runs the sessions experiment's helpers,
    ),
    # calib/fit/preference.py and calib/robot/spatial_closure.py
    Mutation(
        "preference-parallel-axes-keep-d",
        "a link with parallel axes prefers d over beta: the minimal set keeps an unidentifiable d",
        (
            Edit(
                "calib/fit/preference.py",
                '        kinds = ["theta", "a", "alpha", "beta"] if parallel else '
                '["theta", "d", "a", "alpha"]',
                '        kinds = ["theta", "d", "a", "alpha"]',
            ),
        ),
        (R6, *PREFERENCE_TESTS),
    ),
    Mutation(
        "spatial-closure-without-deflection",
        "the spatial closure ignores the compliance deflections of the upper arm and crank",
        (
            Edit(
                "calib/robot/spatial_closure.py",
                "        return a + deflection.get(cl.name, 0.0)",
                "        return a",
            ),
        ),
        (R6, "tests/test_testbed_closure.py", "tests/test_spatial_branch.py"),
    ),
    Mutation(
        "target-offsets-block-in-base-columns",
        "each target's offset block written over the base translation's columns: the SMR "
        "registration solves for the wrong unknowns",
        (
            Edit(
                "calib/fit/target_rows.py",
                "A.reshape(n, 3, 1 + T, 3)[np.arange(n), :, 1 + np.asarray(target), :] = R_B @ RF",
                "A.reshape(n, 3, 1 + T, 3)[np.arange(n), :, np.asarray(target), :] = R_B @ RF",
            ),
        ),
        ("tests/test_targets.py",),
    ),
    Mutation(
        "stalled-hint-before-the-search",
        "a target stalled with its nearest point beyond a joint limit is reported as merely "
        "stalled: the hint taken of the program's joints, inside the limits",
        (
            Edit(
                "calib/use/joint_solve.py",
                "            why = _outside_limits(st.model, q[i])\n            if why:\n"
                "                reasons[i] += ",
                "            why = _outside_limits(st.model, st.ref[i])\n            if why:\n"
                "                reasons[i] += ",
            ),
        ),
        ("tests/test_compensation_refusals.py",),
    ),
    # --- one matrix's quaternion in Python floats (a twin's build, one body at a time) ------
    Mutation(
        "quat-one-matrix-branch-term",
        "a twin body's frame turned by about pi about z written with another orientation: one "
        "term of a Shepperd branch mistyped in the one-matrix path",
        (
            Edit(
                "calib/robot/transforms.py",
                "        q = (m02 - m20, m01 + m10, diag[2], m12 + m21)",
                "        q = (m02 - m20, m01 + m10, diag[2], m12 - m21)",
            ),
        ),
        ("tests/test_frame_properties.py",),
    ),
    Mutation(
        "quat-one-matrix-sign",
        "one matrix's quaternion with w <= 0 where the batch's has w >= 0",
        (
            Edit(
                "calib/robot/transforms.py",
                "    return out * (-1.0 if out[0] < 0 else 1.0)",
                "    return out * (-1.0 if out[0] > 0 else 1.0)",
            ),
        ),
        ("tests/test_frame_properties.py",),
    ),
    # --- branch scale5: the fit's set-up at scale (issue 29) ---
    Mutation(
        "register-shortcut-with-rotations-missing",
        "the registration sums every pose's rotation, the identity of poses measured without "
        "one included, once any pose has one (the all-rotations shortcut taken too often)",
        (
            Edit(
                "calib/fit/rigid.py",
                "(RF, rotations) if m.all() else (RF[m], rotations[m])",
                "(RF, rotations) if m.any() else (RF[m], rotations[m])",
            ),
        ),
        ("tests/test_fit_setup.py", "-k", "registration"),
    ),
    Mutation(
        "register-flange-rotation-sum-transposed",
        "the translations' sum of the flange rotations taken transposed (the 4 x 4 poses' "
        "sum read by column)",
        (
            Edit(
                "calib/fit/rigid.py",
                "    RF_sum = flange.sum(axis=0)[:3, :3]\n",
                "    RF_sum = flange.sum(axis=0)[:3, :3].T\n",
            ),
        ),
        ("tests/test_fit_setup.py", "-k", "registration"),
    ),
    Mutation(
        "joint-terms-fixed-by-offset",
        "the joint terms take every link without an offset for a fixed one: its cosine that of "
        "the first pose at every pose",
        (
            Edit(
                "calib/robot/kinematics.py",
                "        fixed = {cl.name for cl in driven if not cl.coeffs}\n",
                "        fixed = {cl.name for cl in driven if not cl.offset}\n",
            ),
        ),
        ("tests/test_fit_setup.py", "-k", "commanded"),
    ),
    # --- branch regsum: the chunked fit's registration from sums per chunk (issue 29) ---
    Mutation(
        "register-sums-chunk-count-of-the-last",
        "the registration's sums count only the last chunk's poses (the translations' normal "
        "matrix and the means of a campaign by chunks wrong)",
        (Edit("calib/fit/rigid.py", "        self.n += k\n", "        self.n = k\n"),),
        ("tests/test_registration_sums.py",),
    ),
    Mutation(
        "register-sums-first-chunk-skipped",
        "the chunked fit's registration leaves the first chunk's poses out of its sums",
        (
            Edit(
                "calib/fit/normal_equations.py",
                "        sums.add(poses, positions[sl], rotations[sl], has_orientation[sl])",
                "        if sl.start:\n"
                "            sums.add(poses, positions[sl], rotations[sl], has_orientation[sl])",
            ),
        ),
        ("tests/test_registration_sums.py", "-k", "chunked_fit"),
    ),
    Mutation(
        "register-sums-rotations-of-unoriented-rows",
        "the registration's sums take every pose's rotation once a chunk has one (the "
        "placeholder rotations of poses measured without one averaged in)",
        (
            Edit(
                "calib/fit/rigid.py",
                "Fm, RM = (F, rotations) if m.all() else (F[m], rotations[m])",
                "Fm, RM = (F, rotations) if m.any() else (F[m], rotations[m])",
            ),
        ),
        ("tests/test_registration_sums.py",),
    ),
    Mutation(
        "register-sums-kabsch-uncentred",
        "Kabsch from the sums without its means' term (the cross-covariance about the first "
        "chunk's mean position, not the campaign's means)",
        (
            Edit(
                "calib/fit/rigid.py",
                "project_to_rotation(cross.T - np.outer(self.positions, src) / n)",
                "project_to_rotation(cross.T)",
            ),
        ),
        ("tests/test_registration_sums.py",),
    ),
    Mutation(
        "register-sums-kabsch-transposed",
        "Kabsch from the sums takes the cross-covariance transposed (the base turned the "
        "other way)",
        (
            Edit(
                "calib/fit/rigid.py",
                "project_to_rotation(cross.T - np.outer(self.positions, src) / n)",
                "project_to_rotation(cross - np.outer(src, self.positions) / n)",
            ),
        ),
        ("tests/test_registration_sums.py",),
    ),
    Mutation(
        "register-sums-shift-dropped-in-translations",
        "the translations from the sums leave out the shift's share of sum RF_i^T R_B^T p_i "
        "(the probe offset off by the flange rotations' mean times the tracker's metres)",
        (
            Edit(
                "calib/fit/rigid.py",
                " + SR.T @ (R_B.T @ c0) - self.flange_turned",
                " - self.flange_turned",
            ),
        ),
        ("tests/test_registration_sums.py",),
    ),
    Mutation(
        "register-sums-base-rotation-transposed",
        "the translations from the sums contract sum RF_i p_i^T with the base rotation "
        "transposed (the wrong axis of the 27 sums)",
        (
            Edit(
                "calib/fit/rigid.py",
                'np.einsum("bac,cb->a", D, R_B)',
                'np.einsum("bac,bc->a", D, R_B)',
            ),
        ),
        ("tests/test_registration_sums.py",),
    ),
    Mutation(
        "register-sums-flange-term-wrong-column",
        "sum_i RF_i^T pF_i taken with the poses' first column for their position",
        (
            Edit(
                "calib/fit/rigid.py",
                "        self.flange_turned += rows[:, :3].T @ rows[:, 3]",
                "        self.flange_turned += rows[:, :3].T @ rows[:, 0]",
            ),
        ),
        ("tests/test_registration_sums.py",),
    ),
    Mutation(
        "register-sums-probe-offset-left-out-of-kabsch",
        "positions alone: Kabsch from the sums ignores the probe offset found (the flange's "
        "own positions registered at every round)",
        (
            Edit(
                "calib/fit/rigid.py",
                '        cross = self.cross[_POS] + np.einsum("bac,a->bc", D, t_T)\n',
                "        cross = self.cross[_POS]\n",
            ),
        ),
        ("tests/test_registration_sums.py",),
    ),
    Mutation(
        "progress-orientation-rms-of-the-wrong-columns",
        "the iterations' orientation rms takes the position residuals' columns (the history's "
        "statistics a fit reports and its recordings plot)",
        (
            Edit(
                "calib/fit/gauss_newton.py",
                "rr = np.ascontiguousarray(r[:, :3]) if self.all_rot",
                "rr = np.ascontiguousarray(r[:, 3:]) if self.all_rot",
            ),
        ),
        ("tests/test_fit_setup.py", "-k", "progress"),
    ),
    # --- review 7: modules no mutation reached (errors, blas, export CLI, testbed CLI,
    # simulate options, the table4 and palletizer recordings) ----------------------------------
    Mutation(
        "r7-error-row-dropped",
        "a CalibError forgets the row it names: a caller acting on .row finds None",
        (Edit("calib/errors.py", "        self.row = row\n", "        self.row = None\n"),),
        (R7, "tests/test_errors.py", "tests/test_review3.py"),
    ),
    Mutation(
        "r7-error-column-dropped",
        "a CalibError forgets the column it names",
        (
            Edit(
                "calib/errors.py", "        self.column = column\n", "        self.column = None\n"
            ),
        ),
        (R7, "tests/test_errors.py", "tests/test_cli_mistakes.py", "-k", "column or joint"),
    ),
    Mutation(
        "r7-singular-named-loses-path",
        "a singular configuration renamed by its file's row forgets the file's path",
        (
            Edit(
                "calib/errors.py",
                "            path=self.path if path is None else path,\n",
                "            path=path,\n",
            ),
        ),
        (R7, "tests/test_errors.py"),
    ),
    Mutation(
        "r7-singular-named-loses-detail",
        "a singular configuration renamed by its row says the row but not what is wrong",
        (
            Edit(
                "calib/errors.py",
                '            f"{label}: {self.detail}",',
                '            f"{label}",',
            ),
        ),
        (R7, "tests/test_errors.py"),
    ),
    Mutation(
        "r7-singular-shifted-off-by-one",
        "a chunk's singular pose named one pose early in the whole batch",
        (
            Edit(
                "calib/errors.py",
                "at_pose(self.pose + start, self.detail)",
                "at_pose(self.pose + start - 1, self.detail)",
            ),
        ),
        (R7, "tests/test_errors.py", "tests/test_oracles.py"),
    ),
    Mutation(
        "r7-singular-detail-is-the-message",
        "a singular configuration's detail repeats 'pose N: ', so its renamed message names the "
        "pose twice (the batch index beside the file row)",
        (
            Edit(
                "calib/errors.py",
                "        self.detail = message if detail is None else detail\n",
                "        self.detail = message\n",
            ),
        ),
        (R7, "tests/test_errors.py"),
    ),
    Mutation(
        "r7-joint-limit-column-without-unit",
        "a joint-limit error names column q2 instead of the file's q2_deg",
        (Edit("calib/errors.py", 'column=f"{joint}_deg")', "column=joint)"),),
        (R7, "tests/test_cli_mistakes.py", "-k", "radians or representative"),
    ),
    Mutation(
        "r7-overlap-path-is-the-input",
        "an output overlapping an input reports the input as its path",
        (
            Edit(
                "calib/errors.py",
                "        super().__init__(message, path=output)\n",
                "        super().__init__(message, path=other)\n",
            ),
        ),
        (R7, "tests/test_cli_mistakes.py", "-k", "plan_outputs or refused or overlap"),
    ),
    Mutation(
        "r7-description-error-key-is-table",
        "a description error's key attribute holds the table's name",
        (Edit("calib/errors.py", "        self.key = key\n", "        self.key = table\n"),),
        (R7, "tests/test_review4.py"),
    ),
    Mutation(
        "r7-input-format-detail-lost",
        "a file-format error's detail (encoding, separator, ...) is None",
        (
            Edit(
                "calib/errors.py", "        self.detail = detail\n", "        self.detail = None\n"
            ),
        ),
        (R7, "tests/test_cli_mistakes.py", "tests/test_dataset_fuzz.py"),
    ),
    Mutation(
        "r7-folded-row-without-its-line",
        "a folded parallelogram's refusal names the file's row in its text but carries no row",
        (
            Edit(
                "calib/fit/plausibility.py",
                "            row=None if lines is None else int(lines[i]),\n",
                "            row=None,\n",
            ),
        ),
        (R7,),
    ),
    Mutation(
        "r7-evaluate-singular-without-path",
        "h4 evaluate's singular row names its file in the text only, not as the error's path",
        (
            Edit(
                "calib/cli/evaluate.py",
                ", path=str(data.path), row=data.line(exc.pose)",
                "",
            ),
        ),
        (R7,),
    ),
    Mutation(
        "r7-blas-limit-never-set",
        "one_blas_thread leaves BLAS multi-threaded (the 3x-30x slow-down it exists for)",
        (Edit("calib/blas.py", "            lib.set_num_threads(1)\n", "            pass\n"),),
        (R7,),
    ),
    Mutation(
        "r7-blas-limit-not-restored",
        "one_blas_thread leaves BLAS at one thread after the block (a user's numpy slowed)",
        (
            Edit(
                "calib/blas.py",
                "                lib.set_num_threads(k)\n",
                "                pass\n",
            ),
        ),
        (R7,),
    ),
    Mutation(
        "r7-blas-wrong-api",
        "one_blas_thread controls the OpenMP libraries instead of the BLAS ones",
        (Edit("calib/blas.py", 'lib.user_api == "blas"', 'lib.user_api == "openmp"'),),
        (R7,),
    ),
    Mutation(
        "r7-blas-decorator-no-block",
        "single_blas_thread calls the function without the one-thread block",
        (
            Edit(
                "calib/blas.py",
                "        with one_blas_thread():\n            return func(*args, **kwargs)\n",
                "        return func(*args, **kwargs)\n",
            ),
        ),
        (R7,),
    ),
    Mutation(
        "r7-export-table-csv-without-suffix",
        "h4 export --format table writes its CSV to --out as given (FILE, not FILE.csv)",
        (Edit("calib/cli/export.py", '{"table": out.with_suffix(".csv"),', '{"table": out,'),),
        (R7, "tests/test_export.py", "-k", "table"),
    ),
    Mutation(
        "r7-export-correction-warning-on-stdout",
        "the warning that +residual is not exported goes to stdout, among the written files",
        (
            Edit(
                "calib/cli/export.py",
                "a controller: {args.format} has the model's parameters alone\",\n"
                "            file=sys.stderr,",
                "a controller: {args.format} has the model's parameters alone\",\n"
                "            file=sys.stdout,",
            ),
        ),
        (*RESIDUAL_EXPORT, "tests/test_export.py"),
    ),
    Mutation(
        "r7-export-xml-note-before-declaration",
        "the URDF's 'correction not exported' comment goes before <?xml ...?>: not XML",
        (
            Edit(
                "calib/cli/export.py",
                '            return head + "\\n" + note + rest\n',
                "            return note + text\n",
            ),
        ),
        (*RESIDUAL_EXPORT, "tests/test_export.py"),
    ),
    Mutation(
        "r7-export-toml-note-not-comment",
        "the exported TOML's note is not commented out: the file no longer parses",
        (Edit("calib/cli/export.py", '"".join(f"# {line}\\n"', '"".join(f"{line}\\n"'),),
        (*RESIDUAL_EXPORT, "tests/test_export.py"),
    ),
    Mutation(
        "r7-export-md-note-dropped",
        "the table's Markdown does not say that the residual correction is left out",
        (
            Edit(
                "calib/cli/export.py",
                '        return text.rstrip() + "\\n\\n" '
                '+ CORRECTION_NOT_EXPORTED.replace("\\n", " ")'
                ' + "\\n"\n',
                "        return text\n",
            ),
        ),
        (*RESIDUAL_EXPORT, "tests/test_export.py"),
    ),
    Mutation(
        "r7-export-robot-check-skipped",
        "h4 export --robot X exports another robot's PARAMS.json without a word",
        (Edit("calib/cli/export.py", "    _check_robot(args, cal)\n", ""),),
        (R7, "tests/test_export.py", "tests/test_cli.py", "-m", "not slow"),
    ),
    Mutation(
        "r7-export-params-not-an-input",
        "h4 export --out PARAMS.json overwrites its own input",
        (Edit("calib/cli/export.py", '{"parameters": args.params, "robot', '{"robot'),),
        (R7, "tests/test_cli_mistakes.py", "-k", "export"),
    ),
    Mutation(
        "r7-export-writes-without-plan",
        "h4 export writes its files one by one (a failing second leaves a half-written export)",
        (
            Edit(
                "calib/cli/export.py",
                "    plan.write(texts)  # all or none\n",
                "    for role, t in texts.items():\n        Path(plan[role]).write_text(t)\n",
            ),
        ),
        (R7, "tests/test_export.py", "-k", "all_or_none or bad_exports"),
    ),
    Mutation(
        "r7-cli-option-value-not-json",
        "h4 run --option robots=2 passes the text '2', not the number",
        (
            Edit(
                "testbed/cli.py",
                "            out[key.strip()] = json.loads(text)\n",
                "            out[key.strip()] = text\n",
            ),
        ),
        (R7, "tests/test_cli.py", "-m", "not slow"),
    ),
    Mutation(
        "r7-cli-option-without-equals-accepted",
        "h4 run --option robots (no =VALUE) is taken as robots=''",
        (
            Edit(
                "testbed/cli.py",
                "        if not sep or not key.strip():",
                "        if not key.strip():",
            ),
        ),
        (R7, "tests/test_cli.py", "tests/test_cli_mistakes.py", "-m", "not slow"),
    ),
    Mutation(
        "r7-cli-option-key-not-stripped",
        "h4 run --option ' robots = 2' gives the key ' robots '",
        (
            Edit(
                "testbed/cli.py",
                "            out[key.strip()] = json.loads(text)\n",
                "            out[key] = json.loads(text)\n",
            ),
        ),
        (R7, "tests/test_cli.py", "-m", "not slow"),
    ),
    Mutation(
        "r7-cli-quick-ignored",
        "h4 run --quick runs the full experiment",
        (Edit("testbed/cli.py", '        options["quick"] = True\n', "        pass\n"),),
        (R7, "tests/test_cli.py", "-m", "not slow"),
    ),
    Mutation(
        "r7-cli-run-robot-ignored",
        "h4 run --robot abb_irb120 runs on the Smart H4",
        (Edit("testbed/cli.py", '        options["robot"] = args.robot\n', "        pass\n"),),
        (R7, "tests/test_cli.py", "-m", "not slow"),
    ),
    Mutation(
        "r7-cli-mjcf-scene-beside-name",
        "h4 export --format mjcf writes the scene as TWIN.scene.xml, not scene.xml beside it",
        (Edit("testbed/cli.py", 'out.with_name("scene.xml")', 'out.with_suffix(".scene.xml")'),),
        (R7, "tests/test_export.py", "-k", "all_or_none or scene"),
    ),
    Mutation(
        "r7-cli-view-ports-swapped",
        "h4 view --web-viewer serves the page on the gRPC port and the recording on the page's",
        (
            Edit(
                "testbed/cli.py",
                "web_port=args.web_port, grpc_port=args.grpc_port)",
                "web_port=args.grpc_port, grpc_port=args.web_port)",
            ),
        ),
        (R7, "tests/test_view.py"),
    ),
    Mutation(
        "r7-cli-list-without-paper-only",
        "h4 run --list does not say which experiments are the paper's Smart H4 only",
        (
            Edit(
                "testbed/cli.py", '" (the paper\'s Smart H4 only)" if exp.paper_only else ""', '""'
            ),
        ),
        (R7, "tests/test_first_hour.py", "tests/test_cli.py", "-m", "not slow"),
    ),
    Mutation(
        "r7-cli-list-without-options",
        "h4 run --list does not list an experiment's options",
        (
            Edit(
                "testbed/cli.py",
                '            opts = f" [options: {\', \'.join(listed)}]" if listed else ""',
                '            opts = ""',
            ),
        ),
        (R7, "tests/test_first_hour.py", "tests/test_cli.py", "-m", "not slow"),
    ),
    Mutation(
        "r7-simulate-validation-fraction-default",
        "h4 simulate holds out a fifth of the configurations, not the quarter documented",
        (Edit("testbed/simulate_options.py", "        default=0.25,\n", "        default=0.2,\n"),),
        (R7, "tests/test_testbed_simulate.py", "tests/test_cli.py", "-m", "not slow"),
    ),
    Mutation(
        "r7-simulate-poses-default",
        "h4 simulate measures 100 configurations by default, not the 90 documented",
        (Edit("testbed/simulate_options.py", "        default=90,\n", "        default=100,\n"),),
        (R7, "tests/test_testbed_simulate.py", "tests/test_cli.py", "-m", "not slow"),
    ),
    Mutation(
        "r7-simulate-noise-default",
        "h4 simulate's default position noise is 0.5 mm (a unit slip), not 0.05 mm",
        (
            Edit(
                "testbed/simulate_options.py",
                '"--noise-mm", type=float, default=0.05,',
                '"--noise-mm", type=float, default=0.5,',
            ),
        ),
        (R7, "tests/test_testbed_simulate.py", "tests/test_cli.py", "-m", "not slow"),
    ),
    Mutation(
        "r7-simulate-poses-and-joints-together",
        "h4 simulate --poses 5 --joints J.csv is accepted (--poses silently ignored)",
        (
            Edit(
                "testbed/simulate_options.py",
                "    src = parser.add_mutually_exclusive_group()\n",
                "    src = parser\n",
            ),
        ),
        (R7, "tests/test_testbed_simulate.py", "tests/test_cli.py", "-m", "not slow"),
    ),
    Mutation(
        "r7-simulate-session-mount-unit",
        "a later session's probe re-mounted by 0.3 mm, not 3 mm (a unit slip)",
        (Edit("testbed/simulate_options.py", "SESSION_MOUNT_MM = 3.0", "SESSION_MOUNT_MM = 0.3"),),
        (R7, "tests/test_sessions.py", "-k", "another_set_up"),
    ),
    Mutation(
        "r7-simulate-missing-default",
        "h4 simulate --targets hides no reflector by default (the 10% documented)",
        (Edit("testbed/simulate_options.py", "        default=0.1,\n", "        default=0.0,\n"),),
        (R7, "tests/test_targets.py"),
    ),
    Mutation(
        "r7-table4-measured-in-tracker-frame",
        "table4's recording draws the measured probes in the tracker's frame, metres from the "
        "true ones in the base frame",
        (
            Edit(
                "testbed/experiments/table4_recording.py",
                "    measured = (base_from_tracker @ camp.measured)[:, :3, 3]\n",
                "    measured = camp.measured[:, :3, 3]\n",
            ),
        ),
        ("tests/test_recording.py",),
    ),
    Mutation(
        "r7-table4-fig8-in-metres",
        "table4's Fig. 8 plots the per-pose error in metres under its [mm] title",
        (
            Edit(
                "testbed/experiments/table4_recording.py",
                'f"pose_error_mm/{ent}", err * 1e3,',
                'f"pose_error_mm/{ent}", err,',
            ),
        ),
        ("tests/test_recording.py", "tests/test_experiments.py"),
    ),
    Mutation(
        "r7-table4-fig8-against-truth",
        "table4's Fig. 8, titled 'against the measurements', plots the error against the truth",
        (
            Edit(
                "testbed/experiments/table4_recording.py",
                "            camp.measured[:, :3, 3] - r.calibration.predict(camp.q)[:, :3, 3], "
                "axis=1",
                "            camp.true[:, :3, 3] - r.calibration.predict(camp.q)[:, :3, 3], axis=1",
            ),
        ),
        ("tests/test_recording.py", "tests/test_experiments.py"),
    ),
    Mutation(
        "r7-table4-arrows-reversed",
        "table4's error arrows point from the prediction back to the truth",
        (
            Edit(
                "testbed/experiments/table4_recording.py",
                'rec, f"error_vectors/{ent}", true, preds[name] - true, color, scale=scale',
                'rec, f"error_vectors/{ent}", true, true - preds[name], color, scale=scale',
            ),
        ),
        ("tests/test_recording.py",),
    ),
    Mutation(
        "r7-table4-beam-one-pose-late",
        "table4's tracker beam at pose i goes to pose i+1's probe",
        (
            Edit(
                "testbed/experiments/table4_recording.py",
                '        rec.set_time("pose", sequence=i)\n        rec.log(path, rr.LineStrips3D',
                '        rec.set_time("pose", sequence=i + 1)\n'
                "        rec.log(path, rr.LineStrips3D",
            ),
        ),
        ("tests/test_recording.py",),
    ),
    Mutation(
        "r7-table4-measured-true-colours-swapped",
        "table4's measured probes drawn in the true probes' colour (legend says otherwise)",
        (
            Edit(
                "testbed/experiments/table4_recording.py",
                '    log_points(rec, "probe/measured", measured, MEASURED_COLOR, 0.012)\n'
                '    log_points(rec, "probe/true", true, TRUE_COLOR, 0.006)\n',
                '    log_points(rec, "probe/measured", measured, TRUE_COLOR, 0.012)\n'
                '    log_points(rec, "probe/true", true, MEASURED_COLOR, 0.006)\n',
            ),
        ),
        ("tests/test_recording.py",),
    ),
    Mutation(
        "r7-table4-distribution-of-calibration-rows",
        "table4's error distribution, titled held-out, is of the calibration poses",
        (
            Edit(
                "testbed/experiments/table4_recording.py",
                "    tv = camp.true[camp.val][:, :3, 3]\n",
                "    tv = camp.true[camp.cal][:, :3, 3]\n",
            ),
            Edit(
                "testbed/experiments/table4_recording.py",
                "r.calibration.predict(camp.q[camp.val])",
                "r.calibration.predict(camp.q[camp.cal])",
            ),
        ),
        ("tests/test_recording.py",),
    ),
    Mutation(
        "r7-table4-fig8-caption-off-by-one",
        "table4's Fig. 8 caption numbers the validation poses from n_cal + 1",
        (
            Edit(
                "testbed/experiments/table4_recording.py",
                'f"(calibration 0-{n_cal - 1}, validation {n_cal}-{n_poses - 1}; "',
                'f"(calibration 0-{n_cal}, validation {n_cal + 1}-{n_poses}; "',
            ),
        ),
        ("tests/test_recording.py",),
    ),
    Mutation(
        "r7-table4-convergence-titles-swapped",
        "table4's Gauss-Newton charts titled each other's series (cost shown as mm)",
        (
            Edit(
                "testbed/experiments/table4_recording.py",
                '                ("log10_mean_position_mm", "log10 mean position residual [mm]"),\n'
                '                ("log10_cost", "log10 cost"),\n',
                '                ("log10_mean_position_mm", "log10 cost"),\n'
                '                ("log10_cost", "log10 mean position residual [mm]"),\n',
            ),
        ),
        ("tests/test_recording.py",),
    ),
    Mutation(
        "r7-table4-legend-scale-cm",
        "table4's legend says 1 mm of error is scale cm on screen (a factor 10 wrong)",
        (
            Edit(
                "testbed/experiments/table4_recording.py",
                "1 mm of error is {scale * 0.1:g} cm on screen",
                "1 mm of error is {scale:g} cm on screen",
            ),
        ),
        ("tests/test_recording.py",),
    ),
    Mutation(
        "r7-palletizer-plane-turned-the-wrong-way",
        "the palletizer's recording turns the arm by +heading: its plane is not the x-z plane",
        (
            Edit(
                "testbed/experiments/palletizer_recording.py",
                "back[:, 1, 1] = c, sn, -sn, c",
                "back[:, 1, 1] = c, -sn, sn, c",
            ),
        ),
        (R7,),
    ),
    Mutation(
        "r7-palletizer-loop-without-lever",
        "the palletizer's loop polygons skip the lever: the coupler's end joined to the arm "
        "(a polygon left open at its end is no mistake here: each loop's pivot is the upper "
        "arm's start, so that one draws the same)",
        (
            Edit(
                "testbed/experiments/palletizer_recording.py",
                "o(lp.coupler), o(lp.lever), start_u,",
                "o(lp.coupler), start_u,",
            ),
        ),
        (R7,),
    ),
    Mutation(
        "r7-palletizer-bars-with-nominal",
        "the palletizer's held-out bars include the nominal, which the text beside them omits",
        (
            Edit(
                "testbed/experiments/palletizer_recording.py",
                '    models = [n for n in res if n != "nominal"]\n',
                "    models = list(res)\n",
            ),
        ),
        (R7,),
    ),
    Mutation(
        "r7-palletizer-bars-noisy",
        "the palletizer's bars, titled noise-free, are the noisy held-out errors",
        (
            Edit(
                "testbed/experiments/palletizer_recording.py",
                'held = [float(res[n]["validation_true"]["position_mm"]["mean"])',
                'held = [float(res[n]["validation"]["position_mm"]["mean"])',
            ),
        ),
        (R7,),
    ),
    Mutation(
        "r7-palletizer-loop-colours-swapped",
        "the palletizer's legend calls the first loop blue while it is drawn green",
        (
            Edit(
                "testbed/experiments/palletizer_recording.py",
                "LOOP_RGB = ((40, 110, 230), (40, 170, 90),",
                "LOOP_RGB = ((40, 170, 90), (40, 110, 230),",
            ),
        ),
        (R7,),
    ),
    Mutation(
        "r7-palletizer-flange-is-the-wrist",
        "the palletizer's flange positions are those of the link before the flange",
        (
            Edit(
                "testbed/experiments/palletizer_recording.py",
                "    flange = ev.frames[s.chain[-1].name][:, :3, 3]\n",
                "    flange = ev.frames[s.chain[-2].name][:, :3, 3]\n",
            ),
        ),
        (R7,),
    ),
    # --- review 8: modules no mutation named (unmodelled, targets experiments, paper,
    # use/frames) and the files with the fewest mutations per line ------------------------
    Mutation(
        "r8-unmodelled-alone-is-all",
        "unmodelled's row of an effect alone has every effect of `field` on",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                "        out[name] = full.only(name)\n",
                "        out[name] = full\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-unmodelled-effects-seed-dropped",
        "unmodelled's `field` effects (transmission phases) are seed 0's whatever the seed",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                "field_effects(robot, np.random.default_rng(seed).spawn(5)[4])",
                "field_effects(robot, np.random.default_rng(0).spawn(5)[4])",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-unmodelled-dominant-is-least",
        "unmodelled names the effect that adds least as the dominant one",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                "    return max(EFFECT_NAMES, key=lambda e: rows[e][model].mean() - base)",
                "    return min(EFFECT_NAMES, key=lambda e: rows[e][model].mean() - base)",
            ),
        ),
        (R8, UNMODELLED_EXPERIMENT),
    ),
    Mutation(
        "r8-unmodelled-paper-row-on-other-robots",
        "unmodelled sets the Smart H4's measured residuals beside another robot's models",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                "    if robot.name != load_robot().name:\n",
                "    if robot.name == load_robot().name:\n",
            ),
        ),
        (R8, UNMODELLED_EXPERIMENT),
    ),
    Mutation(
        "r8-unmodelled-paper-std-for-mean",
        "unmodelled's real-robot row is Table IV's standard deviation, not its mean",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                "paper.TABLE4[n][0] for n in names",
                "paper.TABLE4[n][1] for n in names",
            ),
        ),
        (R8, UNMODELLED_EXPERIMENT),
    ),
    Mutation(
        "r8-unmodelled-results-without-nominal",
        "unmodelled's results.json drops the nominal row its tables are read against",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                '    out = _tables(seed, _pick(rows, ("nominal", *names)), names)\n',
                "    out = _tables(seed, _pick(rows, names), names)\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-unmodelled-ratio-inverted",
        "unmodelled's results.json ratio_to_floor is floor over error",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                '{n: r.mean() / r.mean("floor") for n, r in res.items() if r.floor is not None}',
                '{n: r.mean("floor") / r.mean() for n, r in res.items() if r.floor is not None}',
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-unmodelled-floor-is-the-error",
        "unmodelled's results.json noise_floor_mm repeats the validation error",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                '{n: r.mean("floor") for n, r in res.items() if r.floor is not None}',
                "{n: r.mean() for n, r in res.items() if r.floor is not None}",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-unmodelled-calibration-residual-is-validation",
        "unmodelled's calibration residual (what a user sees) is the held-out noisy error",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                '{n: r.on_calibration["position_mm"]["mean"] for n, r in res.items()}',
                '{n: r.validation["position_mm"]["mean"] for n, r in res.items()}',
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-unmodelled-summary-ratio-inverted",
        "unmodelled's summary prints floor over error as the (x floor) factor",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                "({res[n].mean() / res[n].mean('floor'):.2f}×)",
                "({res[n].mean('floor') / res[n].mean():.2f}×)",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-unmodelled-summary-adds-sign",
        "unmodelled's summary gives each effect's increase over the rigid robot with its sign "
        "reversed",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                "{rows[e][n].mean() - base:+.4f}",
                "{base - rows[e][n].mean():+.4f}",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-unmodelled-summary-added-terms-first-model",
        "unmodelled's added-terms table heads its first column with the last model but fills "
        "it with the first",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                "            for r in (res[n] for n in (names[-1], *extra))\n",
                "            for r in (res[n] for n in (names[0], *extra))\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-unmodelled-recording-in-metres",
        "unmodelled's error lines, titled [mm], are in metres",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                "            err = np.linalg.norm(pred[:, :3, 3] - tv[:, :3, 3], axis=1) * 1e3\n",
                "            err = np.linalg.norm(pred[:, :3, 3] - tv[:, :3, 3], axis=1)\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-unmodelled-recording-against-rigid-truth",
        "unmodelled's error lines of every effect are against the rigid campaign's truth",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                "        tv = camp.true[camp.val]\n",
                "        tv = first.true[first.val]\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-unmodelled-recording-calibration-rows",
        "unmodelled's error lines, titled held-out, are at the calibration configurations",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                "            pred = res[n].calibration.predict(camp.q[camp.val])\n",
                "            pred = res[n].calibration.predict(camp.q[camp.cal])\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-unmodelled-joint-angles-in-radians",
        "unmodelled's joint-angle plots, named _deg, are in radians",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                "    qv = np.degrees(first.q[first.val])\n",
                "    qv = first.q[first.val]\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-unmodelled-base-model-shortest",
        "unmodelled's lower plot sets the added terms beside `parallelogram`, not the model "
        "they are options of (`parallelogram+gravity`)",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                "    return max(bases, key=len) if bases else names[-1]\n",
                "    return min(bases, key=len) if bases else names[-1]\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-unmodelled-opens-on-the-rigid-tab",
        "unmodelled's recording opens on the first tab (rigid), not on `all`",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                "active_tab=len(tabs) - 1)",
                "active_tab=0)",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-unmodelled-added-terms-swapped",
        "unmodelled adds the loop's terms to a plain arm (and transmission alone to a loop)",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                "    return ADDED_TERMS if robot.has_loop else SERIAL_ADDED_TERMS\n",
                "    return SERIAL_ADDED_TERMS if robot.has_loop else ADDED_TERMS\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-unmodelled-campaign-seed-dropped",
        "unmodelled simulates seed 0's campaign whatever --seed says",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                "        camp = campaign(ctx.seed, dataclasses.replace(",
                "        camp = campaign(0, dataclasses.replace(",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-unmodelled-campaign-robot-dropped",
        "unmodelled simulates the Smart H4 whatever --robot says (its models those of the robot)",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                "physics_for(robot), effects=eff), robot=robot)",
                "physics_for(robot), effects=eff))",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-unmodelled-results-seed-zero",
        "unmodelled's results.json says seed 0 whatever the seed",
        (
            Edit(
                "testbed/experiments/unmodelled.py",
                "    ctx.results = _results(ctx.seed, rows, names, extra)\n",
                "    ctx.results = _results(0, rows, names, extra)\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-targets-probe-without-orientation",
        "h4 run targets' 6-DoF probe campaign drops the measured orientations",
        (
            Edit(
                "testbed/experiments/targets.py",
                '            np.ones(len(idx), dtype=bool), {"pose_id"',
                '            np.zeros(len(idx), dtype=bool), {"pose_id"',
            ),
        ),
        (R8, TARGETS_EXPERIMENT),
    ),
    Mutation(
        "r8-targets-sigma-in-metres",
        "h4 run targets writes each point's sigma in metres under sigma_mm",
        (
            Edit(
                "testbed/experiments/targets.py",
                '"sigma_mm": [repr(float(1e3 * s)) for s in pm.sigma[keep]],',
                '"sigma_mm": [repr(float(s)) for s in pm.sigma[keep]],',
            ),
        ),
        (R8, TARGETS_EXPERIMENT),
    ),
    Mutation(
        "r8-targets-points-fitted-on-validation",
        "h4 run targets fits the reflector campaigns on the held-out configurations",
        (
            Edit(
                "testbed/experiments/targets.py",
                "    keep = cal[pm.config]\n",
                "    keep = ~cal[pm.config]\n",
            ),
        ),
        (R8, TARGETS_EXPERIMENT),
    ),
    Mutation(
        "r8-targets-quarter-held-out",
        "h4 run targets holds out a quarter of the configurations, its summary says half",
        (
            Edit(
                "testbed/experiments/targets.py",
                "validation_fraction=0.5, noise_ppm=noise_ppm)",
                "validation_fraction=0.25, noise_ppm=noise_ppm)",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-targets-noise-ppm-not-passed",
        "h4 run targets' noise_ppm option reaches results.json but not the simulation",
        (
            Edit(
                "testbed/experiments/targets.py",
                "validation_fraction=0.5, noise_ppm=noise_ppm)",
                "validation_fraction=0.5, noise_ppm=0.0)",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-targets-seed-not-passed",
        "h4 run targets simulates seed 0 whatever the seed",
        (
            Edit(
                "testbed/experiments/targets.py",
                "    kw = dict(n_poses=n_poses, seed=seed,",
                "    kw = dict(n_poses=n_poses, seed=0,",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-targets-n-poses-option-ignored",
        "h4 run targets --option n_poses=... runs the default 120",
        (
            Edit(
                "testbed/experiments/targets.py",
                '        int(ctx.options.get("n_poses", N_POSES)),\n',
                "        N_POSES,\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-targets-one-smr-orientation-kept",
        "h4 run targets reports an orientation error for the one SMR, which cannot see it",
        (
            Edit(
                "testbed/experiments/targets.py",
                '            if campaign == "smr1":\n',
                '            if campaign == "smr0":\n',
            ),
        ),
        (R8, TARGETS_EXPERIMENT),
    ),
    Mutation(
        "r8-targets-ratio-inverted",
        "h4 run targets' smr3_over_probe is probe over three SMRs",
        (
            Edit(
                "testbed/experiments/targets.py",
                '        n: out["campaigns"]["smr3"][n]["validation_true"]["position_mm"]["mean"]\n'
                '        / out["campaigns"]["probe6dof"]',
                '        n: out["campaigns"]["probe6dof"][n]["validation_true"]["position_mm"]'
                '["mean"]\n'
                '        / out["campaigns"]["smr3"]',
            ),
        ),
        (R8, TARGETS_EXPERIMENT),
    ),
    Mutation(
        "r8-targets-points-in-tracker-frame",
        "h4 run targets draws the measured points, said in the base frame, by base_T (the "
        "tracker-from-base transform) instead of its inverse",
        (
            Edit(
                "testbed/experiments/targets.py",
                "    base_inv = np.linalg.inv(first.tracker.base_T)\n",
                "    base_inv = first.tracker.base_T\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-targets-points-rotation-untransposed",
        "h4 run targets turns the measured points by the inverse rotation's transpose",
        (
            Edit(
                "testbed/experiments/targets.py",
                "pm.points[pm.target == t] @ base_inv[:3, :3].T + base_inv[:3, 3]",
                "pm.points[pm.target == t] @ base_inv[:3, :3] + base_inv[:3, 3]",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-targets-robot-drawn-elsewhere",
        "h4 run targets draws the robot at the second configuration; its legend says the first",
        (
            Edit(
                "testbed/experiments/targets.py",
                "first.equilibrium.qpos[0])",
                "first.equilibrium.qpos[1])",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-targets-robot-drawn-unposed",
        "h4 run targets draws the robot's geoms without their kinematics (all at the origin)",
        (
            Edit(
                "testbed/experiments/targets.py",
                "    mujoco.mj_kinematics(model, data)\n",
                "",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-targets-model-key-from-zero",
        "h4 run targets' legend numbers the models from 0, its bars from 1",
        (
            Edit(
                "testbed/experiments/targets.py",
                'return ", ".join(f"{k} {name(m)}" for k, m in enumerate(models, 1))',
                'return ", ".join(f"{k} {name(m)}" for k, m in enumerate(models))',
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-frames-default-base",
        "h4 compensate, evaluate and iso9283 read poses in the base frame unless told",
        (Edit("calib/use/frames.py", 'DEFAULT_FRAME = "tracker"', 'DEFAULT_FRAME = "base"'),),
        (R8, "tests/test_frames.py"),
    ),
    Mutation(
        "r8-frames-help-is-the-short-text",
        "--frame's help gives the refusal's short text, not what each frame means",
        (
            Edit(
                "calib/use/frames.py",
                "    return FRAMES[name][0]\n",
                "    return FRAMES[name][1]\n",
            ),
        ),
        (R8, "tests/test_frames.py"),
    ),
    Mutation(
        "r8-frames-offered-without-or",
        "the --frame refusal lists the frames as one comma-run, not `tracker (...) or base (...)`",
        (
            Edit(
                "calib/use/frames.py",
                '    return " or ".join(f"{name} ({short})"',
                '    return ", ".join(f"{name} ({short})"',
            ),
        ),
        (R8, "tests/test_frames.py"),
    ),
    Mutation(
        "r8-paper-table3-input-sign",
        "paper.TABLE3_INPUT loses d_1's sign (the paper has -4)",
        (Edit("testbed/paper.py", '"theta_1": -1, "d_1": -4,', '"theta_1": -1, "d_1": 4,'),),
        (R8,),
    ),
    Mutation(
        "r8-paper-table3-identified-sign-corrected",
        "paper.TABLE3_IDENTIFIED 'corrects' the paper's +2.0089 of a_2p to the input's sign",
        (Edit("testbed/paper.py", '"a_2p": 2.0089,', '"a_2p": -2.0089,'),),
        (R8,),
    ),
    Mutation(
        "r8-paper-table3-digit-slip",
        "paper.TABLE3_IDENTIFIED has theta_2 2.9950 for the paper's 2.9905",
        (Edit("testbed/paper.py", '"theta_2": 2.9905,', '"theta_2": 2.9950,'),),
        (R8,),
    ),
    Mutation(
        "r8-paper-table4-mean-std-swapped",
        "paper.TABLE4's Model 1 row has its position mean and std swapped",
        (
            Edit(
                "testbed/paper.py",
                '"serial": (1.14, 0.60,',
                '"serial": (0.60, 1.14,',
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-paper-table4-models-1-2-swapped",
        "paper.TABLE4 gives Model 2's row to serial and Model 1's to parallelogram",
        (
            Edit(
                "testbed/paper.py",
                '    "serial": (1.14, 0.60, 0.015, 0.013, 0.026, 0.020, 0.021, 0.016),\n'
                '    "parallelogram": (1.08, 0.38, 0.015, 0.011, 0.020, 0.014, 0.020, 0.015),\n',
                '    "serial": (1.08, 0.38, 0.015, 0.011, 0.020, 0.014, 0.020, 0.015),\n'
                '    "parallelogram": (1.14, 0.60, 0.015, 0.013, 0.026, 0.020, 0.021, 0.016),\n',
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-paper-table4-orientation-column-shifted",
        "paper.TABLE4's nominal row has its roll mean and std swapped",
        (Edit("testbed/paper.py", "(5.03, 0.66, 2.380, 1.283,", "(5.03, 0.66, 1.283, 2.380,"),),
        (R8,),
    ),
    Mutation(
        "r8-paper-table5-std-decade",
        "paper.TABLE5's a_2p std is a tenth of the paper's 0.37",
        (Edit("testbed/paper.py", '"a_2p": (-1.52, 0.37),', '"a_2p": (-1.52, 0.037),'),),
        (R8,),
    ),
    Mutation(
        "r8-paper-table5-sign",
        "paper.TABLE5's d_3 loses its sign (the paper has -0.98)",
        (Edit("testbed/paper.py", '"d_3": (-0.98, 0.25),', '"d_3": (0.98, 0.25),'),),
        (R8,),
    ),
    Mutation(
        "r8-paper-iterations-of-fig5",
        "paper.TABLE3_ITERATIONS is Fig. 5's five, not Table III's 7",
        (Edit("testbed/paper.py", "TABLE3_ITERATIONS = 7 ", "TABLE3_ITERATIONS = 5 "),),
        (R8,),
    ),
    Mutation(
        "r8-paper-residual-in-metres",
        "paper.TABLE3_RESIDUAL_MM is the paper's 3.4e-5 mm read as metres (3.4e-2 mm)",
        (Edit("testbed/paper.py", "TABLE3_RESIDUAL_MM = 3.4e-5 ", "TABLE3_RESIDUAL_MM = 3.4e-2 "),),
        (R8,),
    ),
    Mutation(
        "r8-paper-marie-iterations",
        "paper.FIG5_ITERATIONS gives Marie et al. Table III's 450 (Model 2), not the 400 of the "
        "text",
        (Edit("testbed/paper.py", '"marie_et_al": 400}', '"marie_et_al": 450}'),),
        (R8,),
    ),
    Mutation(
        "r8-models-repeated-option-accepted",
        "`--model 4+transmission+transmission` is accepted as Model 4 with transmission",
        (
            Edit(
                "calib/fit/models.py",
                "    if bad or len(set(opts)) != len(opts):\n",
                "    if bad:\n",
            ),
        ),
        (R8, "tests/test_model_options.py"),
    ),
    Mutation(
        "r8-models-options-in-given-order",
        "`4+residual+transmission` and `4+transmission+residual` are two names of one model",
        (
            Edit(
                "calib/fit/models.py",
                "    return base, tuple(o for o in OPTIONS if o in opts)\n",
                "    return base, tuple(opts)\n",
            ),
        ),
        (R8, "tests/test_model_options.py"),
    ),
    Mutation(
        "r8-models-not-applicable-loses-model",
        "a ModelNotApplicableError's .model is the robot's name",
        (
            Edit(
                "calib/fit/models.py",
                "        self.model = model\n",
                "        self.model = robot\n",
            ),
        ),
        (R8, "tests/test_review4.py", "tests/test_serial_gravity.py"),
    ),
    Mutation(
        "r8-models-plain-arm-offered-every-model",
        "a plain arm is offered the loop's models (models_for returns them all)",
        (
            Edit(
                "calib/fit/models.py",
                '    return tuple(m for m in MODELS if m.startswith("serial"))\n',
                "    return MODELS\n",
            ),
        ),
        (R8, "tests/test_robots.py", "tests/test_serial_gravity.py"),
    ),
    Mutation(
        "r8-models-wrong-number-of-values-truncated",
        "a model given fewer values than parameters pairs them silently (zip truncates)",
        (
            Edit(
                "calib/fit/models.py",
                "        if x.shape != (len(self.parameters),):\n",
                "        if x.ndim != 1:\n",
            ),
        ),
        (R8, "tests/test_kinematics.py"),
    ),
    Mutation(
        "r8-models-gravity-structure-without-gains",
        "Model 5's structure drops G1-G3, so its completeness checks do not see them",
        (
            Edit(
                "calib/fit/models.py",
                "            compliance=compliance or gravity is not None,\n",
                "            compliance=compliance,\n",
            ),
        ),
        (R8, "tests/test_gravity_model.py"),
    ),
    Mutation(
        "r8-models-unknown-closure-planar",
        "a parallelogram model with closure 'spherical' is built silently with the planar one",
        (
            Edit(
                "calib/fit/models.py",
                '        if closure not in ("planar", "spatial"):\n',
                "        if False:\n",
            ),
        ),
        (R8, "tests/test_kinematics.py"),
    ),
    Mutation(
        "r8-models-serial-closure-accepted",
        "a serial model with closure 'spatial' is built silently (it has no loop to close)",
        (
            Edit(
                "calib/fit/models.py",
                '        if closure != "planar":\n',
                "        if False:\n",
            ),
        ),
        (R8, "tests/test_kinematics.py"),
    ),
    Mutation(
        "r8-models-parameter-twice-accepted",
        "a parameters list naming d_1 twice builds a model with two columns of d_1",
        (
            Edit(
                "calib/fit/models.py",
                "    if len(set(parameters)) != len(parameters):\n",
                "    if False:\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-models-base-off-drops-link-1",
        "--no-base drops link 1's parameters rather than the base's (_0)",
        (
            Edit(
                "calib/fit/models.py",
                '        names = [n for n in names if not n.endswith("_0")]\n',
                '        names = [n for n in names if not n.endswith("_1")]\n',
            ),
        ),
        (R8, "tests/test_identifiability.py"),
    ),
    Mutation(
        "r8-models-tool-off-keeps-tool",
        "a model without the tool frame still identifies the tool link's theta and d",
        (
            Edit(
                "calib/fit/models.py",
                "    if not tool:\n        names = [n for n in names",
                "    if False:\n        names = [n for n in names",
            ),
        ),
        (R8, "tests/test_identifiability.py"),
    ),
    Mutation(
        "r8-models-list-of-the-other-structure",
        "parameter_list gives the description's first [models] list whatever the structure",
        (
            Edit(
                "calib/fit/models.py",
                "        if name == structure:\n            return names\n",
                "        return names\n",
            ),
        ),
        (R8, "tests/test_robots.py"),
    ),
    Mutation(
        "r8-models-derive-keeps-everything",
        "the derived list keeps every candidate with a non-zero column (no rank test)",
        (
            Edit(
                "calib/fit/models.py",
                "        if r > DERIVE_TOL:\n",
                "        if r > 0.0:\n",
            ),
        ),
        (R8, "tests/test_robots.py"),
    ),
    Mutation(
        "r8-calibration-target-rotation-transposed",
        "a second 6-DoF probe's frame is turned by the transpose of its rotation",
        (
            Edit(
                "calib/fit/calibration.py",
                "        T[:3, :3], T[:3, 3] = R, self.offset\n",
                "        T[:3, :3], T[:3, 3] = R.T, self.offset\n",
            ),
        ),
        (R8, "tests/test_targets_probes.py"),
    ),
    Mutation(
        "r8-calibration-target-offset-in-tracker-frame",
        "a target's pose is its offset applied before the probe pose (in the tracker frame)",
        (
            Edit(
                "calib/fit/calibration.py",
                "        return poses @ np.array([known[t] for t in target]).reshape(-1, 4, 4)\n",
                "        return np.array([known[t] for t in target]).reshape(-1, 4, 4) @ poses\n",
            ),
        ),
        (R8, "tests/test_targets_probes.py", "tests/test_targets.py"),
    ),
    Mutation(
        "r8-calibration-unknown-target-traceback",
        "a target the calibration does not know is a KeyError traceback, not a one-line error",
        (
            Edit(
                "calib/fit/calibration.py",
                "        missing = [t for t in target if t not in known]\n",
                "        missing: list[str] = []\n",
            ),
        ),
        (R8, "tests/test_targets.py"),
    ),
    Mutation(
        "r8-calibration-position-cov-of-rotation-rows",
        "the predicted position covariance is built from the Jacobian's rotation rows",
        (
            Edit(
                "calib/fit/calibration.py",
                "        Jp = ev.jacobian[:, 3:, :]\n",
                "        Jp = ev.jacobian[:, :3, :]\n",
            ),
        ),
        (R8, "tests/test_identify.py", "tests/test_fit_options.py"),
    ),
    Mutation(
        "r8-calibration-base-tool-flags-swapped",
        "PARAMS.json writes the tool flag as base and the base flag as tool",
        (
            Edit(
                "calib/fit/calibration.py",
                '            "base": self.model.structure.base,\n'
                '            "tool": self.model.structure.tool,\n',
                '            "base": self.model.structure.tool,\n'
                '            "tool": self.model.structure.base,\n',
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-calibration-robot-mismatch-accepted",
        "a PARAMS.json naming one robot with another's description is read as the description's",
        (
            Edit(
                "calib/fit/calibration.py",
                '    if "robot" in data and data["robot"] != robot.name:\n',
                "    if False:\n",
            ),
        ),
        (R8, "tests/test_compensation.py", "-k", "robot"),
    ),
    Mutation(
        "r8-calibration-closure-default-spatial",
        "a PARAMS.json without closure is read with the spatial closure (PARAMS.json's default "
        "is the paper's planar one)",
        (
            Edit(
                "calib/fit/calibration.py",
                '            closure=str(data.get("closure", "planar")),\n',
                '            closure=str(data.get("closure", "spatial")),\n',
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-calibration-payload-forgotten",
        "a PARAMS.json's payload is not read back (compensation then assumes none)",
        (
            Edit(
                "calib/fit/calibration.py",
                '        **({"payload": data["payload"]} if data.get("payload") is not None '
                "else {}),\n",
                "",
            ),
        ),
        (R8, "tests/test_payload_sources.py"),
    ),
    Mutation(
        "r8-calibration-sigmas-defaults-swapped",
        "a PARAMS.json without sigmas is read with the orientation sigma as the position one",
        (
            Edit(
                "calib/fit/calibration.py",
                '"sigma_pos": pc.positive(get("sigma_position_m", SIGMA_POS),',
                '"sigma_pos": pc.positive(get("sigma_position_m", SIGMA_ROT),',
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-calibration-target-rotation-unchecked",
        "a PARAMS.json target's rotation that is no rotation (a scale) is used as read",
        (
            Edit(
                "calib/fit/calibration.py",
                "        if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6) or (\n",
                "        if False and (\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-calibration-target-mirror-accepted",
        "a PARAMS.json target's mirrored frame (det -1) is used as its rotation (review 8 found "
        "it accepted)",
        (
            Edit(
                "calib/fit/calibration.py",
                "        if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6) or (\n"
                "            np.linalg.det(rotation) < 0\n"
                "        ):\n",
                "        if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6):\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-calibration-target-offset-unbounded",
        "a PARAMS.json target 1.5 km from the probe is read as written",
        (
            Edit(
                "calib/fit/calibration.py",
                "    if np.abs(offset).max() > pc.MAX_TRANSLATION:\n",
                "    if False:\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-calibration-target-is-a-probe-by-default",
        "a PARAMS.json target without `orientation` is read as a 6-DoF probe",
        (
            Edit(
                "calib/fit/calibration.py",
                'pc.flag(t.get("orientation", False), f"{key}.orientation", where),',
                'pc.flag(t.get("orientation", True), f"{key}.orientation", where),',
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-calibration-dropped-parameters-called-missing",
        "a PARAMS.json whose dropped parameters have no value is refused as incomplete",
        (
            Edit(
                "calib/fit/calibration.py",
                "    missing = [n for n in full if n not in model.parameters and n not in gone]\n",
                "    missing = [n for n in full if n not in model.parameters]\n",
            ),
        ),
        (R8, "tests/test_position_only.py"),
    ),
    Mutation(
        "r8-calibration-incomplete-without-column",
        "an incomplete PARAMS.json's error does not name the missing parameter as its column",
        (
            Edit(
                "calib/fit/calibration.py",
                "            column=missing[0],\n        )\n",
                "        )\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-calibration-load-names-no-path",
        "a malformed PARAMS.json's error names `PARAMS.json`, not the file the user gave",
        (
            Edit(
                "calib/fit/calibration.py",
                "    return calibration_from_dict(data, path)\n",
                "    return calibration_from_dict(data)\n",
            ),
        ),
        (R8, "tests/test_params_load.py"),
    ),
    Mutation(
        "r8-urdf-chain-limits-swapped",
        "a plain arm's URDF gives each joint the controller's upper limit as its lower one",
        (
            Edit(
                "calib/use/urdf.py",
                "                lim = (float(ctrl.lower[i]), float(ctrl.upper[i]))\n",
                "                lim = (float(ctrl.upper[i]), float(ctrl.lower[i]))\n",
            ),
        ),
        (R8, *URDF_TESTS),
    ),
    Mutation(
        "r8-urdf-loop-limits-dropped",
        "a loop robot's URDF gives its actuated joints +-2 pi instead of the description's limits",
        (
            Edit(
                "calib/use/urdf.py",
                "                             None, lims[lk.variable]))  # fmt: skip\n",
                "                             None, None))  # fmt: skip\n",
            ),
        ),
        (R8, *URDF_TESTS),
    ),
    Mutation(
        "r8-urdf-axis-sign-dropped",
        "a joint the controller turns the other way (sign -1) gets the axis 0 0 1 in the URDF",
        (
            Edit(
                "calib/use/urdf.py",
                "        tail = f'<axis xyz=\"0 0 {j.sign:g}\"/>'\n",
                "        tail = '<axis xyz=\"0 0 1\"/>'\n",
            ),
        ),
        (R8, *URDF_TESTS),
    ),
    Mutation(
        "r8-urdf-error-deg-in-rad",
        "a loop robot's URDF header states its orientation error in rad under _deg",
        (
            Edit(
                "calib/use/urdf.py",
                '            f"  approximation_error_deg = {math.degrees(rot):.9g}",\n',
                '            f"  approximation_error_deg = {rot:.9g}",\n',
            ),
        ),
        (R8, *URDF_TESTS),
    ),
    Mutation(
        "r8-urdf-error-on-other-configurations",
        "the URDF header's approximation error is measured at a seed other than the one it states",
        (
            Edit(
                "calib/use/urdf.py",
                "np.random.default_rng(SAMPLE_SEED))\n    values = urdf_joint_values",
                "np.random.default_rng(SAMPLE_SEED + 1))\n    values = urdf_joint_values",
            ),
        ),
        (R8, *URDF_TESTS),
    ),
    Mutation(
        "r8-urdf-coupler-mimic-sign",
        "the URDF's coupler follows the lever joint with multiplier +1 (it turns against it)",
        (
            Edit(
                "calib/use/urdf.py",
                '(f"joint_{p.lever}", -1.0, hinge_cp + v_ref)',
                '(f"joint_{p.lever}", 1.0, hinge_cp + v_ref)',
            ),
        ),
        (R8, *URDF_TESTS),
    ),
    Mutation(
        "r8-selection-negative-fixed-index",
        "fixed configuration -1 is taken as the last candidate (numpy's negative index)",
        (
            Edit(
                "calib/design/selection.py",
                "        if not 0 <= i < cands.q.shape[0]:\n",
                "        if not i < cands.q.shape[0]:\n",
            ),
        ),
        (R8, "tests/test_selection.py"),
    ),
    Mutation(
        "r8-selection-k-true-is-one",
        "select(cands, True) is read as k = 1 (a bool is an int)",
        (
            Edit(
                "calib/design/selection.py",
                "    if not isinstance(k, (int, np.integer)) or isinstance(k, bool):\n",
                "    if not isinstance(k, (int, np.integer)):\n",
            ),
        ),
        (R8, "tests/test_selection.py"),
    ),
    Mutation(
        "r8-selection-fixed-equal-to-k-refused",
        "k fixed configurations with k asked are refused (nothing left to choose is no error)",
        (
            Edit(
                "calib/design/selection.py",
                "    if len(fixed_idx) > k:\n",
                "    if len(fixed_idx) >= k:\n",
            ),
        ),
        (R8, "tests/test_selection.py", "tests/test_selection_pinned.py"),
    ),
    Mutation(
        "r8-selection-fixed-repeated-accepted",
        "a fixed configuration listed twice is counted twice towards k",
        (
            Edit(
                "calib/design/selection.py",
                "    if len(set(fixed_idx)) != len(fixed_idx):\n",
                "    if False:\n",
            ),
        ),
        (R8, "tests/test_selection.py"),
    ),
    Mutation(
        "r8-selection-n-candidates-is-feasible",
        "a Selection's n_candidates counts only the feasible candidates",
        (
            Edit(
                "calib/design/selection.py",
                "        n_candidates=int(cands.q.shape[0]),\n",
                "        n_candidates=int(cands.feasible.sum()),\n",
            ),
        ),
        (R8, "tests/test_selection.py"),
    ),
    Mutation(
        "r8-selection-position-only-ignored",
        "select_configurations(orientation=False) scores the candidates with orientations",
        (
            Edit(
                "calib/design/selection.py",
                "        orientation=orientation,\n        validation_q=validation_q,\n",
                "        orientation=True,\n        validation_q=validation_q,\n",
            ),
        ),
        (R8, "tests/test_selection.py"),
    ),
    Mutation(
        "r8-selection-sigma-not-passed",
        "select_configurations weighs the rows with the default sigmas whatever it is given",
        (
            Edit(
                "calib/design/selection.py",
                "        sigma_pos=sigma_pos,\n        sigma_rot=sigma_rot,\n        orientation=",
                "        sigma_pos=SIGMA_POS,\n        sigma_rot=sigma_rot,\n        orientation=",
            ),
        ),
        (R8, "tests/test_selection.py"),
    ),
    Mutation(
        "r8-selection-fixed-not-passed",
        "select_configurations drops its fixed configurations",
        (
            Edit(
                "calib/design/selection.py",
                "    return select(cands, k, criterion, fixed=fixed, max_depth=max_depth)\n",
                "    return select(cands, k, criterion, max_depth=max_depth)\n",
            ),
        ),
        (R8, "tests/test_selection.py"),
    ),
    Mutation(
        "r8-selection-validation-poses-not-passed",
        "select_configurations' validation criterion ignores the validation configurations given",
        (
            Edit(
                "calib/design/selection.py",
                "        validation_q=validation_q,\n    )\n",
                "        validation_q=None,\n    )\n",
            ),
        ),
        (R8, "tests/test_selection.py"),
    ),
    Mutation(
        "r8-testbed-base-d-along-world-z",
        "the testbed's base moves d_0 along the world z, not the base's own z (Eq. 21)",
        (
            Edit(
                "testbed/model.py",
                '    B[:3, 3] += R[:, 2] * e.get("d_0", 0.0)\n',
                '    B[2, 3] += e.get("d_0", 0.0)\n',
            ),
        ),
        (R8, "tests/test_oracles.py"),
    ),
    Mutation(
        "r8-testbed-base-rotation-order",
        "the testbed's base turns about y before x (Eq. 21 has Rot(x) Rot(y) Rot(z))",
        (
            Edit(
                "testbed/model.py",
                '    R = rot_x(e.get("alpha_0", 0.0)) @ rot_y(e.get("beta_0", 0.0)) @ rot_z(',
                '    R = rot_y(e.get("beta_0", 0.0)) @ rot_x(e.get("alpha_0", 0.0)) @ rot_z(',
            ),
        ),
        (R8, "tests/test_oracles.py"),
    ),
    Mutation(
        "r8-testbed-joint-map-offset-dropped",
        "the testbed's hinges ignore the joint map's offsets (the KUKA's q2, q3 by 90 deg)",
        (
            Edit(
                "testbed/model.py",
                "    return np.atleast_2d(q) @ C.T + o\n",
                "    return np.atleast_2d(q) @ C.T\n",
            ),
        ),
        (R8, "tests/test_testbed_robots.py", "-k", "not calibrate and not table4"),
    ),
    Mutation(
        "r8-testbed-overrides-lose-to-the-table",
        "physics_for(robot, payload_kg=...) keeps the description's [testbed] payload",
        (
            Edit(
                "testbed/model.py",
                "    kw.update(overrides)\n",
                "    kw = {**overrides, **kw}\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-testbed-negative-mass-accepted",
        "a [testbed] link_kg of -3 kg is built as a negative mass",
        (
            Edit(
                "testbed/model.py",
                "not isinstance(v, int | float) or not math.isfinite(v) or v < 0:",
                "not isinstance(v, int | float) or not math.isfinite(v):",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-testbed-spring-on-any-link",
        "a [testbed] spring_stiffness on a wrist link (which carries no spring) is accepted",
        (
            Edit(
                "testbed/model.py",
                '    if key == "spring_stiffness":\n        p = robot.parallelogram\n',
                "    if False:\n        p = robot.parallelogram\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-testbed-plain-arm-masses-partial",
        "a plain arm's [testbed] link_kg without link 4 leaves it at no mass, without a word",
        (
            Edit(
                "testbed/model.py",
                '    if key == "link_kg" and not robot.has_loop and missing:',
                "    if False:",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-testbed-tool-twist-in-radians",
        "the testbed's probe bracket twists by 5 rad (the 5 deg taken as radians)",
        (
            Edit(
                "testbed/model.py",
                "    T[:3, :3] = rot_y(math.pi / 2) @ rot_z(math.radians(5.0))\n",
                "    T[:3, :3] = rot_y(math.pi / 2) @ rot_z(5.0)\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-testbed-springs-also-held",
        "the testbed holds its spring joints by servos too, so gravity bends nothing",
        (
            Edit(
                "testbed/model.py",
                "    held = tuple(j for j in actuated if j not in springs)\n",
                "    held = actuated\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-testbed-rod-inertia-about-its-end",
        "the testbed's rods get the inertia about their end (L^2/3), not about their centre",
        (
            Edit(
                "testbed/model_build.py",
                "    i_perp = mass * (3 * radius**2 + L**2) / 12.0\n",
                "    i_perp = mass * (3 * radius**2 + 4 * L**2) / 12.0\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-testbed-box-inertia-of-full-sides",
        "the testbed's boxes take the half-sides for the full ones in m/12 (a quarter of it)",
        (
            Edit(
                "testbed/model_build.py",
                "    Ii = mass / 3.0 * np.diag(",
                "    Ii = mass / 12.0 * np.diag(",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-testbed-parallel-axis-sign",
        "the testbed merges masses with the parallel-axis term's outer product added",
        (
            Edit(
                "testbed/model_build.py",
                "        II += Ii + mi * (r @ r * np.eye(3) - np.outer(r, r))\n",
                "        II += Ii + mi * (r @ r * np.eye(3) + np.outer(r, r))\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-testbed-gravity-upwards",
        "the testbed's gravity points up",
        (
            Edit(
                "testbed/model_build.py",
                "    s.option.gravity = [0.0, 0.0, -9.81 if physics.gravity else 0.0]\n",
                "    s.option.gravity = [0.0, 0.0, 9.81 if physics.gravity else 0.0]\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-testbed-joints-without-range",
        "the testbed's joints have no range (MuJoCo's joints unlimited)",
        (
            Edit(
                "testbed/model_build.py",
                "        if identity:\n            s.joint(jn).range = [lo, hi]\n",
                "",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-testbed-base-servo-as-soft-as-the-wrist",
        "the testbed holds joint 1 with the wrist's servo (ten times softer)",
        (
            Edit(
                "testbed/model_build.py",
                "            cls = held if jn == lay.actuated[0] else held_wrist\n",
                "            cls = held_wrist\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-simulate-validation-rows-first",
        "h4 simulate's split puts the validation rows first (the campaigns read calibration first)",
        (
            Edit(
                "testbed/simulate.py",
                '    split = ["calibration"] * (n - n_val) + ["validation"] * n_val\n',
                '    split = ["validation"] * n_val + ["calibration"] * (n - n_val)\n',
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-simulate-validation-count-floored",
        "h4 simulate holds out 2 of 9 configurations at 0.3 (floored, not the nearest 3)",
        (
            Edit(
                "testbed/simulate.py",
                "    n_val = round(validation_fraction * n)\n",
                "    n_val = int(validation_fraction * n)\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-simulate-everything-held-out",
        "h4 simulate accepts a validation fraction of 1 (nothing left to calibrate on)",
        (
            Edit(
                "testbed/simulate.py",
                "    if not 0.0 <= validation_fraction < 1.0:\n",
                "    if not 0.0 <= validation_fraction <= 1.0:\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-simulate-session-without-the-seed",
        "a later session's set-up is the same for every seed (its streams seeded by the session "
        "alone)",
        (
            Edit(
                "testbed/simulate.py",
                "        later = np.random.default_rng([seed, session]).spawn(6)\n",
                "        later = np.random.default_rng(session).spawn(6)\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-simulate-session-mount-in-metres",
        "a later session moves the probe by SESSION_MOUNT_MM metres",
        (
            Edit(
                "testbed/simulate.py",
                "    mount[:3, 3] = 1e-3 * SESSION_MOUNT_MM * u / np.linalg.norm(u)\n",
                "    mount[:3, 3] = SESSION_MOUNT_MM * u / np.linalg.norm(u)\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-simulate-session-mount-deg-as-rad",
        "a later session turns the probe by SESSION_MOUNT_DEG radians",
        (
            Edit(
                "testbed/simulate.py",
                "matrix_from_rotvec(math.radians(SESSION_MOUNT_DEG) * w / np.linalg.norm(w))",
                "matrix_from_rotvec(SESSION_MOUNT_DEG * w / np.linalg.norm(w))",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-simulate-session-strain-one-sided",
        "a later session's day only ever grows the robot (strain in [0, S], not [-S, S])",
        (
            Edit(
                "testbed/simulate.py",
                "    strain = float(rng.uniform(-SESSION_DAY_STRAIN, SESSION_DAY_STRAIN))\n",
                "    strain = float(rng.uniform(0.0, SESSION_DAY_STRAIN))\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-simulate-field-replaces-given-effects",
        "h4 simulate --preset field throws away the effects the caller gave and draws field's",
        (
            Edit(
                "testbed/simulate.py",
                '    if preset == "field" and not physics.effects.any():\n',
                '    if preset == "field":\n',
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-simulate-points-truth-split-per-configuration",
        "a reflector campaign's truth lists one split per configuration, its rows one per point",
        (
            Edit(
                "testbed/simulate.py",
                '            "split": [sim.split[i] for i in pm.config],\n            "outlier"',
                '            "split": sim.split,\n            "outlier"',
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-parameters-bool-error-accepted",
        'h4 simulate --errors with {"d_1": true} simulates a 1 m error (review 8 found it so)',
        (
            Edit(
                "testbed/parameters.py",
                "        if isinstance(value, bool | np.bool_) or not isinstance(\n",
                "        if not isinstance(\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-parameters-string-error-parsed",
        'h4 simulate --errors with {"d_1": "0.001"} parses the text (review 8 found it so)',
        (
            Edit(
                "testbed/parameters.py",
                "        if isinstance(value, bool | np.bool_) or not isinstance(\n"
                "            value, int | float | np.integer | np.floating\n"
                "        ):\n",
                "        if isinstance(value, bool | np.bool_):\n",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-parameters-nan-error-accepted",
        "an error set with a NaN builds a true robot of NaN",
        (
            Edit(
                "testbed/parameters.py",
                "        if not math.isfinite(v):\n",
                "        if False:\n",
            ),
        ),
        (R8, "tests/test_testbed_simulate.py"),
    ),
    Mutation(
        "r8-parameters-unknown-name-accepted",
        "an error set naming `a_9` is accepted and the error silently goes nowhere",
        (
            Edit(
                "testbed/parameters.py",
                "        if name not in valid:\n",
                "        if False:\n",
            ),
        ),
        (R8, "tests/test_testbed_simulate.py"),
    ),
    Mutation(
        "r8-parameters-paper-passive-theta",
        "the paper preset puts errors on the thetas of passive links (the closure sets them)",
        (
            Edit(
                "testbed/parameters.py",
                '        names += [f"{k}_{link}" for k in KINDS if not (k == "theta" and link in '
                "passive)]\n",
                '        names += [f"{k}_{link}" for k in KINDS]\n',
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-parameters-paper-one-sided",
        "the paper preset draws its errors in [0, 4e-3] instead of +-4e-3",
        (
            Edit(
                "testbed/parameters.py",
                "rng.uniform(-magnitude, magnitude, len(names))",
                "rng.uniform(0.0, magnitude, len(names))",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-parameters-paper-tool-errors",
        "the paper preset puts errors on the tool frame 7 (Table III has none)",
        (
            Edit(
                "testbed/parameters.py",
                "    for link in robot.all_link_names(tool=False):\n        names += [",
                "    for link in robot.all_link_names(tool=True):\n        names += [",
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-parameters-realistic-theta-0-kept",
        "the realistic preset keeps a theta_0, which folds into theta_1 (the truth not unique)",
        (Edit("testbed/parameters.py", '    out["theta_0"] = 0.0\n', ""),),
        (R8,),
    ),
    Mutation(
        "r8-parameters-loop-as-other-links",
        "the realistic preset gives the loop's links the 0.3 mm of other links, not Table V's 1 mm",
        (
            Edit(
                "testbed/parameters.py",
                '                sig = s["loop_length"] if linear else s["loop_angle"]\n',
                '                sig = s["length"] if linear else s["angle"]\n',
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-parameters-offsets-as-twists",
        "the realistic preset's joint zero offsets get the twists' 0.02 deg, not 0.03 deg",
        (
            Edit(
                "testbed/parameters.py",
                '            elif kind == "theta":\n                sig = s["offset"]\n',
                '            elif kind == "theta":\n                sig = s["angle"]\n',
            ),
        ),
        (R8,),
    ),
    Mutation(
        "r8-parameters-planar-keeps-beta",
        "planar_loop_only keeps the loop links' beta (out of the plane the closure describes)",
        (
            Edit(
                "testbed/parameters.py",
                'OUT_OF_PLANE = ("d", "alpha", "beta")',
                'OUT_OF_PLANE = ("d", "alpha")',
            ),
        ),
        (R8,),
    ),
    # issue 29, branch chunkglue: the one pass's parameter share kept per vector, the chunk's
    # factors stacked once, the direct angles written into one array
    Mutation(
        "fixed-share-kept-by-names-alone",
        "a fit's chunks evaluated at every parameter vector with the link values, loop lengths, "
        "base errors and theta rotations of the first one (the kept share looked up by the "
        "parameters' names, not their values)",
        (
            Edit(
                "calib/robot/fused.py",
                "            key = (tuple(e), np.fromiter(e.values(), float, len(e)).tobytes())\n",
                "            key = (tuple(e), b'')\n",
            ),
        ),
        (GLUE, "-k", "own_parameters"),
    ),
    Mutation(
        "fixed-share-kept-without-bound",
        "a process that fits many times keeps every parameter vector's share it ever evaluated",
        (
            Edit(
                "calib/robot/fused.py",
                "                self.kept.clear()\n",
                "                pass\n",
            ),
        ),
        (GLUE, "-k", "own_parameters"),
    ),
    Mutation(
        "direct-angle-deflection-dropped",
        "the compiled pass turns a compliant link by its commanded angle and theta error without "
        "its deflection",
        (
            Edit(
                "calib/robot/kinematics.py",
                "        np.add(A[j], deflection.get(name, 0.0), out=A[j])\n",
                "        np.add(A[j], 0.0, out=A[j])\n",
            ),
        ),
        ("tests/test_fused.py", "-k", "one_pass_equals"),
    ),
    Mutation(
        "direct-angle-theta-error-dropped",
        "the compiled pass leaves a compliant link's theta error out of its angle",
        (
            Edit(
                "calib/robot/kinematics.py",
                "        np.add(angle, e.get(theta_key, 0.0), out=A[j])\n",
                "        np.add(angle, 0.0, out=A[j])\n",
            ),
        ),
        ("tests/test_fused.py", "-k", "one_pass_equals"),
    ),
    Mutation(
        "stacked-factors-reversed",
        "the compiled pass's Jacobian takes the chunk's stacked compliance factors in reverse "
        "order (each gain's column with another term's factor)",
        (
            Edit(
                "calib/robot/fused.py",
                "        return terms.basis\n",
                "        return terms.basis[::-1]\n",
            ),
        ),
        ("tests/test_fused.py", "-k", "one_pass_equals"),
    ),
    Mutation(
        "gain-factor-of-its-first-term",
        "where two compliance terms share a gain, the Jacobian's table reads the first term's "
        "factor (the compiled pass's stacked factors then differ from the numpy path's rows)",
        (
            Edit(
                "calib/robot/jacobian.py",
                "    rows_of_gain = {t.gain: i for i, t in enumerate(structure.compliance)}",
                "    rows_of_gain = {t.gain: i for i, t in "
                "[*enumerate(structure.compliance)][::-1]}",
            ),
        ),
        (GLUE, "-k", "sharing_a_gain"),
    ),
    # --- review 9: the library modules with the fewest mutations per line (robust,
    # identifiability, targets, target_rows, description, fit_dataset, crossvalidate, bound,
    # cli/identifiability, outputs) -------------------------------------------------------
    Mutation(
        "r9-robust-pose-score-axes-swapped",
        "a pose's score takes its rotation residual for its position residual (and back)",
        (
            Edit(
                "calib/fit/robust.py",
                "    rp, rr = residuals[:, 3:], residuals[:, :3]",
                "    rp, rr = residuals[:, :3], residuals[:, 3:]",
            ),
        ),
        ROBUST_T,
    ),
    Mutation(
        "r9-robust-pose-score-rotation-by-sigma-pos",
        "a pose's rotation residual is scored in units of the position sigma",
        (
            Edit(
                "calib/fit/robust.py",
                '    rot = np.einsum("ij,ij->i", rr, rr) / sigma_rot**2',
                '    rot = np.einsum("ij,ij->i", rr, rr) / sigma_pos**2',
            ),
        ),
        ROBUST_T,
    ),
    Mutation(
        "r9-robust-pose-score-rotation-of-position-only-pose",
        "a position-only pose's (meaningless) rotation residual adds to its score",
        (
            Edit(
                "calib/fit/robust.py",
                "    s2 = pos + np.where(has_orientation, rot, 0.0)",
                "    s2 = pos + rot",
            ),
        ),
        ROBUST_T,
    ),
    Mutation(
        "r9-robust-chi2-lower-tail",
        "the rejection threshold is the chi2 quantile of the lower tail alpha (nearly 0)",
        (
            Edit(
                "calib/fit/robust.py",
                "    return float(scipy.special.chdtri(k, upper_tail))",
                "    return float(scipy.special.chdtri(k, 1.0 - upper_tail))",
            ),
        ),
        ROBUST_T,
    ),
    Mutation(
        "r9-robust-median-even-upper",
        "the median of an even number of scores is the upper middle one",
        (
            Edit(
                "calib/fit/robust.py",
                "    return 0.5 * float(part[m - 1] + part[m])",
                "    return float(part[m])",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-robust-dof-correction-dropped",
        "the variance factor ignores the degrees of freedom the fit absorbed",
        (
            Edit(
                "calib/fit/robust.py",
                "    z = s2[keep] / med_of[kk_keep] / dof",
                "    z = s2[keep] / med_of[kk_keep]",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-robust-variance-factor-below-one",
        "a fit better than the stated noise lowers the threshold below the chi2 quantile",
        (
            Edit(
                "calib/fit/robust.py",
                "    v = max(1.0, _median(z)) if z.size else 1.0",
                "    v = _median(z) if z.size else 1.0",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-robust-scale-from-rejected-too",
        "the rejected poses' scores set the variance factor too (a blunder inflates it)",
        (
            Edit(
                "calib/fit/robust.py",
                "    kk_keep = k[keep]\n",
                "    kk_keep = k\n",
            ),
            Edit(
                "calib/fit/robust.py",
                "    z = s2[keep] / med_of[kk_keep] / dof",
                "    z = s2 / med_of[kk_keep] / dof",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-robust-report-score-without-variance-factor",
        "a rejected pose's score is against the bare chi2 quantile, not the threshold used",
        (
            Edit(
                "calib/fit/robust.py",
                "                score=float(math.sqrt(self.s2[i] / (thr[int(k[i])] * v))),",
                "                score=float(math.sqrt(self.s2[i] / thr[int(k[i])])),",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-robust-report-position-of-rotation",
        "a rejected pose's position residual [mm] is its rotation residual's norm",
        (
            Edit(
                "calib/fit/robust.py",
                "                position_mm=float(np.linalg.norm(r[i, 3:]) * 1e3),",
                "                position_mm=float(np.linalg.norm(r[i, :3]) * 1e3),",
            ),
        ),
        ROBUST_T,
    ),
    Mutation(
        "r9-robust-report-orientation-in-radians",
        "a rejected pose's orientation residual, labelled degrees, is in radians",
        (
            Edit(
                "calib/fit/robust.py",
                "orientation_deg=float(np.linalg.norm(r[i, :3]) * math.degrees(1.0))",
                "orientation_deg=float(np.linalg.norm(r[i, :3]))",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-robust-threshold-sigma-without-variance-factor",
        "PARAMS.json's threshold_sigma is the bare chi2 quantile's, not the threshold used",
        (
            Edit(
                "calib/fit/robust.py",
                "                str(k): math.sqrt(t * self.variance_factor) for k, t in",
                "                str(k): math.sqrt(t) for k, t in",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-robust-cycle-keeps-the-intersection",
        "when the rejected sets cycle, only the rows every set kept are kept",
        (
            Edit(
                "calib/fit/robust.py",
                "            keep = np.logical_or.reduce(seen[cycle[0] :])",
                "            keep = np.logical_and.reduce(seen[cycle[0] :])",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-robust-too-few-rows-once-per-parameter",
        "rejection may leave as few measurement rows as parameters (no redundancy left)",
        (
            Edit(
                "calib/fit/robust.py",
                "        if int(np.sum(k[~out])) < 2 * len(fit.x):",
                "        if int(np.sum(k[~out])) < len(fit.x):",
            ),
        ),
        ROBUST_T,
    ),
    Mutation(
        "r9-robust-one-refit-too-many",
        "the rejection runs one refit more than max_rounds",
        (
            Edit(
                "calib/fit/robust.py",
                "        if stable or rounds >= max_rounds:",
                "        if stable or rounds > max_rounds:",
            ),
        ),
        ROBUST_T,
    ),
    Mutation(
        "r9-robust-blunder-needs-either-score",
        "a row is rejected when either its neighbour or its misfit score is high (not both)",
        (
            Edit(
                "calib/fit/robust.py",
                "    return np.minimum(ratio(s2_neighbours, 1e-12), ratio(s2_misfit, 1.0)) * q",
                "    return np.maximum(ratio(s2_neighbours, 1e-12), ratio(s2_misfit, 1.0)) * q",
            ),
        ),
        ROBUST_T,
    ),
    Mutation(
        "r9-robust-blunder-misfit-scale-below-one",
        "the misfit score's variance factor may fall below 1 (a good fit rejects its noise)",
        (
            Edit(
                "calib/fit/robust.py",
                "ratio(s2_misfit, 1.0)) * q",
                "ratio(s2_misfit, 1e-12)) * q",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-robust-blunder-median-of-alpha",
        "the blunder scores' scale divides by the alpha quantile where the median belongs",
        (
            Edit(
                "calib/fit/robust.py",
                "    med = np.array([chi2_quantile(int(kk), 0.5) for kk in k])",
                "    med = np.array([chi2_quantile(int(kk), alpha) for kk in k])",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-ident-zero-column-exact-only",
        "a parameter whose column is 1e-12 of the others' is not named as having no effect",
        (
            Edit(
                "calib/fit/identifiability.py",
                "    zero = norms <= RANK_RTOL * scale",
                "    zero = norms <= 0.0",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-ident-condition-inverted",
        "the condition number is the smallest over the largest singular value",
        (
            Edit(
                "calib/fit/identifiability.py",
                "    condition = float(s[0] / s[-1]) if rank == n and n else math.inf",
                "    condition = float(s[-1] / s[0]) if rank == n and n else math.inf",
            ),
        ),
        IDENT_T,
    ),
    Mutation(
        "r9-ident-rank-tolerance-coarse",
        "a singular value 1e-7 of the largest counts as zero (a well-posed set rank deficient)",
        (Edit("calib/fit/identifiability.py", "RANK_RTOL = 1e-9", "RANK_RTOL = 1e-6"),),
        (R9,),
    ),
    Mutation(
        "r9-ident-unscaled-condition-is-weighted",
        "h4 identifiability's unscaled condition number (the paper's) is the weighted one",
        (
            Edit(
                "calib/fit/identifiability.py",
                "    raw = weighted_matrix(ev.jacobian, 1.0, 1.0, has_orientation)",
                "    raw = Jw",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-ident-expected-std-times-s",
        "the expected std multiplies by the singular values instead of dividing",
        (
            Edit(
                "calib/fit/identifiability.py",
                "np.sqrt(np.sum((Vt / s[:, None]) ** 2, axis=0)) / norms",
                "np.sqrt(np.sum((Vt * s[:, None]) ** 2, axis=0)) / norms",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-ident-O1-arithmetic-mean",
        "the observability index O1 takes the arithmetic mean of the singular values",
        (
            Edit(
                "calib/fit/identifiability.py",
                "O1 = float(np.exp(np.mean(np.log(np.maximum(s, 1e-300)))) / math.sqrt(m)) if n",
                "O1 = float(np.mean(s) / math.sqrt(m)) if n",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-ident-dependent-partners-large-only",
        "a dependent parameter's partners are only those with a coefficient over 0.5",
        (
            Edit(
                "calib/fit/identifiability.py",
                "np.flatnonzero(np.abs(coef) > 1e-6))",
                "np.flatnonzero(np.abs(coef) > 0.5))",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-ident-zero-column-also-dependent",
        "a parameter with no effect is listed as dependent (on nothing) too",
        (
            Edit(
                "calib/fit/identifiability.py",
                "            if zero[k]:\n                continue\n",
                "",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-ident-least-determined-lengths-in-m",
        "h4 identifiability's least determined lengths, labelled mm, are in metres",
        (
            Edit(
                "calib/fit/identifiability.py",
                "            lengths.append((v * 1e3, name))",
                "            lengths.append((v, name))",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-ident-least-determined-angles-in-rad",
        "h4 identifiability's least determined angles, labelled deg, are in radians",
        (
            Edit(
                "calib/fit/identifiability.py",
                "        else:\n            angles.append((math.degrees(v), name))",
                "        else:\n            angles.append((v, name))",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-ident-least-determined-b-is-an-angle",
        "the base's b offset (a length) is listed among the angles",
        (
            Edit(
                "calib/fit/identifiability.py",
                '        elif kind in ("a", "b", "d") or last in ("x", "y", "z"):',
                '        elif kind in ("a", "d") or last in ("x", "y", "z"):',
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-ident-least-determined-probe-rotation-in-mm",
        "h4 identifiability prints a 6-DoF probe b's rotation std (b_rx, rad) times 1e3 as mm "
        "(review 9's bug, fixed)",
        (
            Edit(
                "calib/fit/identifiability.py",
                '        if last in ("rx", "ry", "rz"):',
                "        if False:",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-ident-least-determined-best-determined",
        "h4 identifiability lists the best determined parameters as the least determined",
        (
            Edit(
                "calib/fit/identifiability.py",
                "    top = [sorted(g, reverse=True)[:k] for g in (lengths, angles)]",
                "    top = [sorted(g)[:k] for g in (lengths, angles)]",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-ident-partner-negative-correlation-missed",
        "a poorly determined parameter's partner with correlation -0.99 is not named",
        (
            Edit(
                "calib/fit/identifiability.py",
                "if abs(corr[k, j]) > PARTNER_CORRELATION",
                "if corr[k, j] > PARTNER_CORRELATION",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-ident-partner-is-itself",
        "a poorly determined parameter names itself as its first partner",
        (
            Edit(
                "calib/fit/identifiability.py",
                'others = [j for j in np.argsort(-np.abs(corr[k]), kind="stable") if j != k]',
                'others = [j for j in np.argsort(-np.abs(corr[k]), kind="stable")]',
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-ident-inflation-from-covariance-is-one",
        "the data's poorly determined parameters from a covariance use 1 / C_kk for (C^-1)_kk",
        (
            Edit(
                "calib/fit/identifiability.py",
                "    return _inflated(C, np.diag(A), parameters, limit)",
                "    return _inflated(C, 1.0 / np.diag(C), parameters, limit)",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-ident-minimal-always",
        "a parameter list with dependent parameters is called minimal",
        (
            Edit(
                "calib/fit/identifiability.py",
                "        minimal=base.rank == len(parameters),",
                "        minimal=True,",
            ),
        ),
        IDENT_T,
    ),
    Mutation(
        "r9-ident-clearly-full-rank-limit-not-squared",
        "the cheap rank test compares A's condition (a square) with the Jacobian's limit",
        (
            Edit(
                "calib/fit/identifiability.py",
                "    limit = max_condition**2\n",
                "    limit = max_condition\n",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-ident-clearly-full-rank-eigen-ratio-inverted",
        "the cheap rank test's eigenvalue check divides the smallest by the largest",
        (
            Edit(
                "calib/fit/identifiability.py",
                "    return bool(ev[0] > 0 and ev[-1] / ev[0] < limit)",
                "    return bool(ev[0] > 0 and ev[0] / ev[-1] < limit)",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-targets-lever-cross-reversed",
        "the Jacobian moved to a target takes R o x w for w x R o (the lever's sign)",
        (
            Edit(
                "calib/fit/targets.py",
                "    Jt[:, 3:, :] += np.cross(J[:, :3, :], ro[:, :, None], axis=1)",
                "    Jt[:, 3:, :] += np.cross(ro[:, :, None], J[:, :3, :], axis=1)",
            ),
        ),
        TARGETS_T,
    ),
    Mutation(
        "r9-targets-n-rows-counts-orientation-of-smrs",
        "the a-posteriori variance factor counts 6 rows for an SMR's 3 measured coordinates",
        (
            Edit(
                "calib/fit/targets.py",
                "        return int(np.count_nonzero(self.weights))",
                "        return int(self.weights.size)",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-targets-too-few-rows-counts-orientation",
        "the too-few-rows check counts 6 coordinates for every SMR row",
        (
            Edit(
                "calib/fit/targets.py",
                "    n_meas = 3 * len(rows) + 3 * int(rows.has_orientation.sum())",
                "    n_meas = 6 * len(rows)",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-targets-sigma-pos-of-rotation",
        "PARAMS.json's sigma_pos of a targets fit is the rotation sigma",
        (
            Edit(
                "calib/fit/targets.py",
                "    sig_pos = float(np.median(rows.sigma[:, 3:]))",
                "    sig_pos = float(np.median(rows.sigma[:, :3]))",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-targets-registered-nominal-sigma-swapped",
        "the registered nominal baseline's sigma_pos is the rotation sigma",
        (
            Edit(
                "calib/fit/targets.py",
                "        sigma_pos=float(np.median(rows.sigma[:, 3:])),",
                "        sigma_pos=float(np.median(rows.sigma[:, :3])),",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-targets-drop-default-inverted",
        "SMR rows without orientation refuse (rather than drop) what they cannot identify",
        (
            Edit(
                "calib/fit/targets.py",
                "  not bool(np.all(rows.has_orientation))\n        if options.drop_unidentifiable",
                "  bool(np.all(rows.has_orientation))\n        if options.drop_unidentifiable",
            ),
        ),
        TARGETS_T,
    ),
    Mutation(
        "r9-targets-right-jacobian",
        "a further 6-DoF probe's rotation rate uses the right Jacobian of SO(3) for the left",
        (
            Edit(
                "calib/fit/targets.py",
                "    return np.eye(3) + a * S + b * (S @ S)",
                "    return np.eye(3) - a * S + b * (S @ S)",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-targets-drop-tool-rotations-first",
        "SMR fits drop the tool's rotations before the other dependent parameters",
        (
            Edit(
                "calib/fit/targets.py",
                "    return [n for n in names if n not in rot] + [n for n in names if n in rot]",
                "    return [n for n in names if n in rot] + [n for n in names if n not in rot]",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-targets-rejected-row-label-first",
        "every rejected row of a targets fit is named as the first row",
        (
            Edit(
                "calib/fit/targets.py",
                "    return done.fit, done.report(options.alpha, lambda i: rows.labels[i])",
                "    return done.fit, done.report(options.alpha, lambda i: rows.labels[0])",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-targets-misfit-score-unweighted",
        "the misfit rejection scores a row's residual in metres, not in its own sigmas",
        (
            Edit(
                "calib/fit/targets.py",
                "            return r, np.sum((r * W) ** 2, axis=1), k",
                "            return r, np.sum(r**2, axis=1), k",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-targets-x0-accepted",
        "a targets fit silently ignores the x0 it was given",
        (
            Edit(
                "calib/fit/targets.py",
                '    if options.x0 is not None:\n        raise CalibError("x0 does',
                '    if False:\n        raise CalibError("x0 does',
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-targets-fit-jacobian-refuses-smrs",
        "fit_jacobian of SMR rows refuses the parameters they cannot identify by default",
        (
            Edit(
                "calib/fit/targets.py",
                "if not (not bool(np.all(rows.has_orientation)) if drop is None else drop):",
                "if not (False if drop is None else drop):",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-targets-weighted-divides",
        "FitJacobian.weighted divides by the weights (multiplies by sigma)",
        (
            Edit(
                "calib/fit/targets.py",
                "        return self.jacobian * self.weights[:, :, None]",
                "        return self.jacobian / self.weights[:, :, None]",
            ),
        ),
        TARGETS_T,
    ),
    Mutation(
        "r9-targets-identifiability-counts-rotation-rows",
        "h4 identifiability of SMR rows counts their unmeasured rotation rows (O1 too small)",
        (
            Edit(
                "calib/fit/targets.py",
                "    return problem.names, J, W, Jw[np.any(Jw != 0, axis=1)]",
                "    return problem.names, J, W, Jw",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-rows-three-sigmas-are-rotation",
        "a (N, 3) sigma (positions only) is taken as the rotation sigmas",
        (
            Edit(
                "calib/fit/target_rows.py",
                "        if sig.shape == (n, 3):\n            s[:, 3:] = sig",
                "        if sig.shape == (n, 3):\n            s[:, :3] = sig",
            ),
        ),
        TARGETS_T,
    ),
    Mutation(
        "r9-rows-default-sigmas-swapped",
        "make_rows' default sigmas put the position sigma on the rotation axes",
        (
            Edit(
                "calib/fit/target_rows.py",
                "    s[:, :3] = sigma_rot\n    s[:, 3:] = sigma_pos\n",
                "    s[:, :3] = sigma_pos\n    s[:, 3:] = sigma_rot\n",
            ),
        ),
        TARGETS_T,
    ),
    Mutation(
        "r9-rows-zero-sigma-accepted",
        "a row with sigma 0 (infinite weight) is accepted",
        (
            Edit(
                "calib/fit/target_rows.py",
                "    if not np.all((s > 0) & np.isfinite(s)):",
                "    if not np.all((s >= 0) & np.isfinite(s)):",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-rows-bad-sigma-names-first-row",
        "a bad sigma is reported on the first row, not the row that has it",
        (
            Edit(
                "calib/fit/target_rows.py",
                "f\"{labels[bad] if labels else f'row {bad}'}: sigma must be positive\"",
                "f\"{labels[0] if labels else f'row {bad}'}: sigma must be positive\"",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-rows-targets-in-file-order",
        "targets are indexed in the order they first appear, not by sorted name (the gauge's)",
        (
            Edit(
                "calib/fit/target_rows.py",
                "    names = tuple(sorted(set(names_per_row)))",
                "    names = tuple(dict.fromkeys(names_per_row))",
            ),
        ),
        TARGETS_T,
    ),
    Mutation(
        "r9-rows-position-only-have-orientation",
        "rows made without rotations claim a measured orientation (identity)",
        (
            Edit(
                "calib/fit/target_rows.py",
                "        np.full(n, rotations is not None)",
                "        np.full(n, True)",
            ),
        ),
        TARGETS_T,
    ),
    Mutation(
        "r9-rows-subset-keeps-first-labels",
        "a subset of rows keeps the first labels (rejections named by the wrong rows)",
        (
            Edit(
                "calib/fit/target_rows.py",
                "            labels=tuple(self.labels[i] for i in idx),",
                "            labels=self.labels[: len(idx)],",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-gauge-collinear-third-kept",
        "with every further SMR collinear with the first two, the third still fixes the frame",
        (
            Edit(
                "calib/fit/target_rows.py",
                "            else:\n                third = -1\n",
                "            else:\n                third = 2\n",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-gauge-second-smr-free-along-y",
        "the nest's second SMR is free along y instead of along x (the frame's x axis)",
        (
            Edit(
                "calib/fit/target_rows.py",
                "NEST_FIXED = ((True, True, True), (False, True, True), (False, False, True))",
                "NEST_FIXED = ((True, True, True), (True, False, True), (False, False, True))",
            ),
        ),
        TARGETS_T,
    ),
    Mutation(
        "r9-gauge-frame-probe-turns",
        "the gauge's own 6-DoF probe gets a free rotation too (the frame is not fixed)",
        (
            Edit(
                "calib/fit/target_rows.py",
                "        turns[six[1:]] = True",
                "        turns[six] = True",
            ),
        ),
        TARGETS_T,
    ),
    Mutation(
        "r9-nest-frame-left-handed",
        "the nest frame's y axis is z x x reversed (a left-handed frame)",
        (
            Edit(
                "calib/fit/target_rows.py",
                "            R = np.column_stack([ex, np.cross(ez, ex), ez])",
                "            R = np.column_stack([ex, np.cross(ex, ez), ez])",
            ),
        ),
        TARGETS_T,
    ),
    Mutation(
        "r9-nest-frame-y-away-from-third",
        "the nest frame's y axis points away from the third SMR",
        (
            Edit(
                "calib/fit/target_rows.py",
                "                ez = np.cross(ex, u[gauge.frame[2]] - origin)",
                "                ez = np.cross(u[gauge.frame[2]] - origin, ex)",
            ),
        ),
        TARGETS_T,
    ),
    Mutation(
        "r9-nest-offsets-rotated-back",
        "the offsets in the nest frame are rotated by R for R^T",
        (
            Edit(
                "calib/fit/target_rows.py",
                "    o = (u - origin) @ R\n",
                "    o = (u - origin) @ R.T\n",
            ),
        ),
        TARGETS_T,
    ),
    Mutation(
        "r9-register-base-rotation-transposed",
        "the registration's right-hand side rotates the flange positions by R_B^T",
        (
            Edit(
                "calib/fit/target_rows.py",
                "    b = (P - pF @ R_B.T).reshape(-1)",
                "    b = (P - pF @ R_B).reshape(-1)",
            ),
        ),
        TARGETS_T,
    ),
    Mutation(
        "r9-desc-drive-sign-ignored",
        "a joint map's sign = -1 is ignored: the joint turns its link the wrong way",
        (
            Edit(
                "calib/robot/description.py",
                "        c[self.joint_index(variable)] += m.sign",
                "        c[self.joint_index(variable)] += 1.0",
            ),
        ),
        DESC_T,
    ),
    Mutation(
        "r9-desc-drive-offset-dropped",
        "a joint map's offset_deg (KUKA's A2 zero) is dropped from the drive",
        (
            Edit(
                "calib/robot/description.py",
                "        return tuple(c), m.offset",
                "        return tuple(c), 0.0",
            ),
        ),
        DESC_T,
    ),
    Mutation(
        "r9-desc-tool-alpha-last-ignored",
        "with the tool frame, the last link keeps its own alpha (not [tool_frame] alpha_6_deg)",
        (
            Edit(
                "calib/robot/description.py",
                "            links[-1] = replace(links[-1], alpha=self.tool_alpha_last)",
                "            pass",
            ),
        ),
        DESC_T,
    ),
    Mutation(
        "r9-desc-upper-arm-after-crank",
        "all_link_names puts the upper arm after the crank",
        (
            Edit(
                "calib/robot/description.py",
                "            names.insert(names.index(self.parallelogram.crank), "
                "self.parallelogram.upper_arm)",
                "            names.insert(names.index(self.parallelogram.crank) + 1, "
                "self.parallelogram.upper_arm)",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-desc-stiffness-on-fixed-link",
        "a stiffness on a fixed link (no joint) is accepted",
        (
            Edit(
                "calib/robot/description.py",
                '    if joint == "fixed":\n        raise _err(where, f"{key} on a fixed link',
                '    if False:\n        raise _err(where, f"{key} on a fixed link',
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-desc-stiffness-zero-accepted",
        "a joint stiffness of 0 Nm/rad is accepted",
        (
            Edit(
                "calib/robot/description.py",
                "not isinstance(v, int | float) or not (math.isfinite(v) and v > 0):\n"
                '        raise _err(where, f"{key} must be a positive number [Nm/rad]',
                "not isinstance(v, int | float) or not (math.isfinite(v) and v >= 0):\n"
                '        raise _err(where, f"{key} must be a positive number [Nm/rad]',
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-desc-stiffness-blank-source",
        "a stiffness whose source is blank is accepted",
        (
            Edit(
                "calib/robot/description.py",
                "    if not isinstance(text, str) or not text.strip():",
                "    if not isinstance(text, str):",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-desc-source-without-stiffness",
        "a stiffness_source without its stiffness is silently ignored",
        (
            Edit(
                "calib/robot/description.py",
                "        if source in table:\n            raise",
                "        if False:\n            raise",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-desc-duplicate-link-accepted",
        "a link described twice is accepted (the second silently wins)",
        (
            Edit(
                "calib/robot/description.py",
                "    dup = [n for n in names if names.count(n) > 1]",
                "    dup = [n for n in names if names.count(n) > 2]",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-desc-empty-limit-accepted",
        "a joint limit [a, a] (no range) is accepted",
        (
            Edit(
                "calib/robot/description.py",
                "    if not lo < hi:\n",
                "    if lo > hi:\n",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-desc-home-count-unchecked",
        "a home with fewer values than joints is accepted",
        (
            Edit(
                "calib/robot/description.py",
                "    if len(home_deg) != len(joints):\n",
                "    if False:\n",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-desc-home-in-degrees",
        "the home configuration is kept in degrees",
        (
            Edit(
                "calib/robot/description.py",
                "    home = tuple(math.radians(v) for v in home_deg)",
                "    home = tuple(float(v) for v in home_deg)",
            ),
        ),
        DESC_T,
    ),
    Mutation(
        "r9-desc-joint-drives-two-links",
        "a joint that drives two links is accepted",
        (
            Edit(
                "calib/robot/description.py",
                "        if driven.count(j) != 1:",
                "        if driven.count(j) < 1:",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-desc-passive-without-loop",
        "a passive link on a chain without a [parallelogram] is accepted",
        (
            Edit(
                "calib/robot/description.py",
                '    if para is None and any(by_name[n].joint == "passive" for n in chain):',
                "    if False:",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-desc-limits-unknown-joint",
        "a [limits] entry for a joint the robot lacks (a typo) is ignored",
        (
            Edit(
                "calib/robot/description.py",
                '    unknown = sorted(set(limits) - set(joints) - {"gamma"})',
                "    unknown: list[str] = []",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-desc-plausibility-zero-accepted",
        "a [plausibility] bound of 0 is accepted (every fit doubtful)",
        (
            Edit(
                "calib/robot/description.py",
                "            or not (math.isfinite(v) and v > 0)\n        ):\n"
                '            raise Where(where, "plausibility", key)',
                "            or not (math.isfinite(v) and v >= 0)\n        ):\n"
                '            raise Where(where, "plausibility", key)',
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-desc-plausibility-angle-in-degrees",
        "the [plausibility] angle bounds are kept in degrees",
        (
            Edit(
                "calib/robot/description.py",
                '        out.append(math.radians(v) if key.endswith("_deg") else float(v))',
                "        out.append(float(v))",
            ),
        ),
        DESC_T,
    ),
    Mutation(
        "r9-desc-prior-length-default",
        "the MAP prior's default link length sigma is 2 cm, not the documented 2 mm",
        (
            Edit(
                "calib/robot/description.py",
                '(("prior_length_m", 2e-3), ("prior_angle_deg", 0.2))',
                '(("prior_length_m", 2e-2), ("prior_angle_deg", 0.2))',
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-desc-to-dict-joint-offset-in-radians",
        "PARAMS.json's description writes a joint map's offset_deg in radians",
        (
            Edit(
                "calib/robot/description.py",
                '                "offset_deg": math.degrees(m.offset),',
                '                "offset_deg": m.offset,',
            ),
        ),
        DESC_T,
    ),
    Mutation(
        "r9-desc-to-dict-tool-alpha-in-radians",
        "PARAMS.json's description writes [tool_frame] alpha_6_deg in radians",
        (
            Edit(
                "calib/robot/description.py",
                '            "alpha_6_deg": math.degrees(robot.tool_alpha_last),',
                '            "alpha_6_deg": robot.tool_alpha_last,',
            ),
        ),
        DESC_T,
    ),
    Mutation(
        "r9-desc-to-dict-angle-bound-in-radians",
        "PARAMS.json's description writes max_angle_deviation_deg in radians",
        (
            Edit(
                "calib/robot/description.py",
                '            "max_angle_deviation_deg": math.degrees(robot.deviation_bounds[1]),',
                '            "max_angle_deviation_deg": robot.deviation_bounds[1],',
            ),
        ),
        DESC_T,
    ),
    Mutation(
        "r9-desc-to-dict-gamma-in-radians",
        "PARAMS.json's description writes the loop's gamma limits in radians",
        (
            Edit(
                "calib/robot/description.py",
                '        limits["gamma"] = [math.degrees(v) for v in robot.gamma_limits]',
                '        limits["gamma"] = list(robot.gamma_limits)',
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-desc-to-dict-stiffness-dropped",
        "PARAMS.json's description loses the joints' stiffnesses",
        (
            Edit(
                "calib/robot/description.py",
                "            t.update(stiffness_nm_per_rad=lk.stiffness, "
                "stiffness_source=lk.stiffness_source)",
                "            pass",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-desc-joint-map-any-sign",
        "a joint map sign of 2 (a scale, not a sign) is accepted",
        (
            Edit(
                "calib/robot/description.py",
                "        if sign not in (1, -1):\n",
                "        if sign == 0:\n",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-desc-joint-map-coupling-unknown-joint",
        "a coupling on a joint the robot lacks is accepted",
        (
            Edit(
                "calib/robot/description.py",
                "            if other not in joints:\n",
                "            if False:\n",
            ),
        ),
        DESC_T,
    ),
    Mutation(
        "r9-desc-where-key-not-nested",
        "an error inside a keyed table names the inner key alone (not key.inner)",
        (
            Edit(
                "calib/robot/description.py",
                "        return Where(self.path, self.table, key if self.key is None else "
                'f"{self.key}.{key}")',
                "        return Where(self.path, self.table, key)",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-fitds-correction-learns-rejected-rows",
        "the +residual correction is learned on the rows the robust fit rejected too",
        (
            Edit(
                "calib/fit/fit_dataset.py",
                "        keep[[r.index for r in cal.robust.rejected]] = False",
                "        pass",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-fitds-correction-weights-unmeasured-rotation",
        "the correction weights a position-only row's (unmeasured) rotation residual",
        (
            Edit(
                "calib/fit/fit_dataset.py",
                "    w = 1.0 / sigma\n    w[~d.has_orientation, :3] = 0.0\n",
                "    w = 1.0 / sigma\n",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-fitds-correction-sigmas-swapped",
        "the correction weights positions by the rotation sigma and rotations by the position's",
        (
            Edit(
                "calib/fit/fit_dataset.py",
                "[options.sigma_rot] * 3 + [options.sigma_pos] * 3",
                "[options.sigma_pos] * 3 + [options.sigma_rot] * 3",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-fitds-correction-lever-reversed",
        "the correction's lever arms point from the target to the probe",
        (
            Edit(
                "calib/fit/fit_dataset.py",
                "    return Rows(d.q, y, w, target[:, :3, 3] - probe[:, :3, 3])",
                "    return Rows(d.q, y, w, probe[:, :3, 3] - target[:, :3, 3])",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-fitds-rejected-row-is-its-index",
        "a rejected row is reported at its 0-based index, not its line in the file",
        (
            Edit(
                "calib/fit/fit_dataset.py",
                "            row=None if data.rows is None else int(data.rows[r.index]),",
                "            row=None if data.rows is None else int(r.index),",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-fitds-rejected-pose-id-of-next-row",
        "a rejected row's pose_id is the next row's",
        (
            Edit(
                "calib/fit/fit_dataset.py",
                "            pose_id=None if ids is None else ids[r.index],",
                "            pose_id=None if ids is None else ids[(r.index + 1) % len(ids)],",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-fitds-baseline-ignores-targets",
        "the registered nominal baseline of a targets file registers one probe",
        (
            Edit(
                "calib/fit/fit_dataset.py",
                "    if has_target_columns(data):\n        rows = rows_from_dataset(",
                "    if False:\n        rows = rows_from_dataset(",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-cv-workers-zero-accepted",
        "h4 crossvalidate --workers 0 is accepted",
        (
            Edit(
                "calib/cli/crossvalidate.py",
                "    if workers is not None and workers < 1:",
                "    if workers is not None and workers < 0:",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-cv-empty-model-name",
        "h4 crossvalidate --model serial, (an empty name) is not refused by name",
        (
            Edit(
                "calib/cli/crossvalidate.py",
                "    if not all(names):\n",
                "    if False:\n",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-cv-register-with-several-models",
        "h4 crossvalidate --register with several models runs without the registration",
        (
            Edit(
                "calib/cli/crossvalidate.py",
                "    if _register_frames(args):\n        raise",
                "    if False:\n        raise",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-cv-progress-baseline-is-held-out",
        "the fold progress line's nominal mean is the calibration's held-out mean",
        (
            Edit(
                "calib/cli/crossvalidate.py",
                '        f"{result.baseline.mean_mm:.4f} mm{ratio})"',
                '        f"{result.held_out.mean_mm:.4f} mm{ratio})"',
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-cv-progress-failed-fold-silent",
        "a failed fold's progress line does not say it failed",
        (
            Edit(
                "calib/cli/crossvalidate.py",
                '        print(f"{head}: FAILED: {result.error}", file=sys.stderr, flush=True)\n'
                "        return\n",
                "        return\n",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-cv-split-ignored",
        "h4 crossvalidate --split calibration cross-validates every row",
        (
            Edit(
                "calib/cli/crossvalidate.py",
                "    if args.split:\n        return data.split(args.split), ()",
                "    if False:\n        return data.split(args.split), ()",
            ),
        ),
        CV_T,
    ),
    Mutation(
        "r9-cv-failed-folds-exit-zero",
        "h4 crossvalidate exits 0 when some fold failed",
        (
            Edit(
                "calib/cli/crossvalidate.py",
                '    warnings += [f"fold {f.fold} failed: {f.error}" for f in cv.failed]\n',
                "",
            ),
        ),
        CV_T,
    ),
    Mutation(
        "r9-bound-frank-wolfe-bound",
        "the design bound certifies the weaker Frank-Wolfe bound 2 phi - max d",
        (
            Edit(
                "calib/design/bound.py",
                "    lower = phi * phi / dmax  #",
                "    lower = 2 * phi - dmax  #",
            ),
        ),
        BOUND_T,
    ),
    Mutation(
        "r9-bound-gap-inverted",
        "the design bound's gap is lower / value instead of 1 - lower / value",
        (
            Edit(
                "calib/design/bound.py",
                "        gap=1.0 - lower / phi,",
                "        gap=lower / phi,",
            ),
        ),
        BOUND_T,
    ),
    Mutation(
        "r9-bound-weight-not-symmetrised",
        "an asymmetric weight W is checked on its lower triangle (refused though W+W^T is PSD)",
        (Edit("calib/design/bound.py", "    Wm = 0.5 * (Wm + Wm.T)\n", ""),),
        (R9,),
    ),
    Mutation(
        "r9-bound-indefinite-weight-accepted",
        "a weight W that is not positive semidefinite is accepted",
        (
            Edit(
                "calib/design/bound.py",
                "    if evw[0] < -1e-10 * max(abs(evw[-1]), 1e-300):",
                "    if False:",
            ),
        ),
        BOUND_T,
    ),
    Mutation(
        "r9-bound-rank-deficient-accepted",
        "candidates that identify only some parameters are not refused",
        (
            Edit(
                "calib/design/bound.py",
                "    if N == 0 or ev[0] <= 1e-12 * max(ev[-1], 1e-300):",
                "    if N == 0 or ev[0] < 0:",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-bound-tolerance-unchecked",
        "a design bound tolerance of 0 (never reached) is accepted",
        (Edit("calib/design/bound.py", "    if not (0 < tolerance < 1):", "    if False:"),),
        (R9,),
    ),
    Mutation(
        "r9-bound-multiplicative-update-inverted",
        "the multiplicative update moves weight away from the informative candidates",
        (
            Edit(
                "calib/design/bound.py",
                "        wa = wa * (da / pa)\n",
                "        wa = wa * (pa / da)\n",
            ),
        ),
        BOUND_T,
    ),
    Mutation(
        "r9-bound-min-configurations-of-zero",
        "min_configurations of a zero variance target returns inf instead of refusing",
        (
            Edit(
                "calib/design/bound.py",
                "        if not (math.isfinite(target_variance) and target_variance > 0):",
                "        if not math.isfinite(target_variance) or target_variance < 0:",
            ),
        ),
        BOUND_T,
    ),
    Mutation(
        "r9-bound-rms-is-variance",
        "the RMS bound is the variance bound (no square root)",
        (
            Edit(
                "calib/design/bound.py",
                "        return math.sqrt(self.variance_bound(k))",
                "        return self.variance_bound(k)",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-bound-support-indexes-feasible",
        "the design's support is indexed among the feasible candidates, not all of them",
        (
            Edit(
                "calib/design/bound.py",
                "    return dataclasses.replace(b, weights=w, support=feasible[b.support])",
                "    return dataclasses.replace(b, weights=w, support=b.support)",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-cli-ident-metre-dataset-as-candidates",
        "h4 identifiability takes a dataset in metres (x_m columns) for candidate joints",
        (
            Edit(
                "calib/cli/identifiability.py",
                '    if any(c in header for c in ("x_mm", "x_m", "x")):',
                '    if any(c in header for c in ("x_mm",)):',
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-cli-ident-validation-rows-counted",
        "h4 identifiability analyses the validation rows too",
        (
            Edit(
                "calib/cli/identifiability.py",
                '.split("calibration")\n',
                "\n",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-cli-ident-candidates-position-only",
        "h4 identifiability analyses candidate configurations as position-only poses",
        (
            Edit(
                "calib/cli/identifiability.py",
                "        full = np.ones(n, dtype=bool)",
                "        full = np.zeros(n, dtype=bool)",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-cli-ident-offsets-text-counts-model",
        "h4 identifiability's text says target offsets where there are none",
        (
            Edit(
                "calib/cli/identifiability.py",
                "    offsets = len(names) - len(model.parameters)",
                "    offsets = len(names)",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-outputs-folder-accepted",
        "an output that is an existing folder is not refused before the work",
        (Edit("calib/data/outputs.py", "        if out.is_dir():\n", "        if False:\n"),),
        (R9,),
    ),
    Mutation(
        "r9-outputs-finite-json-tuples",
        "finite_json fails (NaN not allowed) on a tuple holding a NaN",
        (
            Edit(
                "calib/data/outputs.py",
                "    if isinstance(obj, list | tuple):",
                "    if isinstance(obj, list):",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-outputs-backups-left-behind",
        "replacing an existing output leaves a .bak file beside it",
        (
            Edit(
                "calib/data/outputs.py",
                "    for backup in backups.values():\n        backup.unlink(missing_ok=True)\n",
                "",
            ),
        ),
        OUT_T,
    ),
    Mutation(
        "r9-outputs-private-mode",
        "outputs are written readable by their owner only (mkstemp's 0600)",
        (Edit("calib/data/outputs.py", "        os.chmod(tmp, 0o644)\n", ""),),
        (R9,),
    ),
    Mutation(
        "r9-outputs-hard-link-not-same",
        "an output that is a hard link to an input is not refused",
        (
            Edit(
                "calib/data/outputs.py",
                "        return a.exists() and b.exists() and os.path.samefile(a, b)",
                "        return False",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-outputs-two-outputs-same-file",
        "two outputs naming the same file are not refused",
        (
            Edit(
                "calib/data/outputs.py",
                "        for other_role, other in seen:\n            if _same(out, other):",
                "        for other_role, other in seen:\n            if False:",
            ),
        ),
        (R9,),
    ),
    # --- review 9: the experiments' helpers (iso9283, table4, pose_selection, palletizer,
    # compensation) ----------------------------------------------------------------------
    Mutation(
        "r9-iso-factor-scatter-ratio-inverted",
        "iso9283's AP factor draws are model over nominal (a factor below 1 for a good model)",
        (
            Edit(
                "testbed/experiments/iso9283.py",
                '        ratio = ap["nominal"] / ap[n]\n',
                '        ratio = ap[n] / ap["nominal"]\n',
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-iso-noise-free-factor-inverted",
        "iso9283's noise-free AP factor is the model's AP over the nominal's",
        (
            Edit(
                "testbed/experiments/iso9283.py",
                '            "noise_free_factor": nf0 / float(np.linalg.norm(b, axis=1).mean()),',
                '            "noise_free_factor": float(np.linalg.norm(b, axis=1).mean()) / nf0,',
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-iso-factor-band-low-is-high",
        "iso9283's factor band has its low end at the upper percentile",
        (
            Edit(
                "testbed/experiments/iso9283.py",
                '            "low": float(np.percentile(ratio, 50 - FACTOR_BAND / 2)),',
                '            "low": float(np.percentile(ratio, 50 + FACTOR_BAND / 2)),',
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-iso-cycles-scatter-split-over-axes",
        "iso9283's simulated scatter is sigma / sqrt(3) per axis (sigma taken as the total)",
        (
            Edit(
                "testbed/experiments/iso9283.py",
                "        T[:, :3, 3] += rng.normal(0.0, sigma, (len(reached), 3))",
                "        T[:, :3, 3] += rng.normal(0.0, sigma / np.sqrt(3), (len(reached), 3))",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-iso-cycles-without-the-tracker",
        "iso9283's measured cycles skip the tracker (its frame and its noise)",
        (
            Edit(
                "testbed/experiments/iso9283.py",
                "        out[:, c] = tracker.measure(T, rng).poses",
                "        out[:, c] = T",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-iso-must-show-rp-of-the-worst",
        "iso9283's RP check takes the worst model's RP for the mean",
        (
            Edit(
                "testbed/experiments/iso9283.py",
                '            np.mean(list(out["mean_RP_mm"].values())) / repeatability_mm',
                '            np.max(list(out["mean_RP_mm"].values())) / repeatability_mm',
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-iso-must-show-z-without-std",
        "iso9283's z of the AP factor is not divided by the scatter's std",
        (
            Edit(
                "testbed/experiments/iso9283.py",
                '"z": (ap0 / out["mean_AP_mm"][n] - s["noise_free_factor"]) / s["std"],',
                '"z": (ap0 / out["mean_AP_mm"][n] - s["noise_free_factor"]),',
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-iso-must-show-at-least-inverted",
        "iso9283 says the AP factor is at least table4's when it is at most",
        (
            Edit(
                "testbed/experiments/iso9283.py",
                '                "at_least": bool(ap0 / out["mean_AP_mm"][n] >= f),',
                '                "at_least": bool(ap0 / out["mean_AP_mm"][n] <= f),',
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-table4-row-mean-and-std-swapped",
        "Table IV's position columns are std then mean",
        (
            Edit(
                "testbed/experiments/table4.py",
                '    row = [p["mean"], p["std"]]',
                '    row = [p["std"], p["mean"]]',
            ),
        ),
        TABLE4_T,
    ),
    Mutation(
        "r9-table5-std-in-si",
        "Table V's identified std is in metres and radians under a mm / deg unit",
        (
            Edit(
                "testbed/experiments/table4.py",
                '                "std": cal.std[name] * scale if have else None,',
                '                "std": cal.std[name] if have else None,',
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-table5-true-in-si",
        "Table V's true value is in metres and radians under a mm / deg unit",
        (
            Edit(
                "testbed/experiments/table4.py",
                '                "true": ref[name] * scale if have and name in ref else None,',
                '                "true": ref[name] if have and name in ref else None,',
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-pose-k-to-reach-first-crossing",
        "pose_selection's K to reach a level is the first crossing even if the curve rises again",
        (
            Edit(
                "testbed/experiments/pose_selection.py",
                "        if ok[i:].all():\n",
                "        if ok[i]:\n",
            ),
        ),
        POSE_T,
    ),
    Mutation(
        "r9-pose-nanmean-counts-infinities",
        "pose_selection's NaN-aware mean lets an infinite error in",
        (
            Edit(
                "testbed/experiments/pose_selection.py",
                "    ok = np.isfinite(a)\n    n = ok.sum(axis=0)",
                "    ok = ~np.isnan(a)\n    n = ok.sum(axis=0)",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-pose-needed-ratio-inverted",
        "pose_selection's summary gives 90 / K for K / 90",
        (
            Edit(
                "testbed/experiments/pose_selection.py",
                '    return f"{method} {k:.0f} ({k / REFERENCE_K:.2f} x 90)"',
                '    return f"{method} {k:.0f} ({REFERENCE_K / k:.2f} x 90)"',
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-palletizer-must-show-ratio-inverted",
        "the palletizer's must-show gives the double loop's error over the serial chain's",
        (
            Edit(
                "testbed/experiments/palletizer.py",
                '        "serial_over_double_loop": vt["serial"] / vt["parallelogram"],',
                '        "serial_over_double_loop": vt["parallelogram"] / vt["serial"],',
            ),
        ),
        PALLET_T,
    ),
    Mutation(
        "r9-palletizer-floor-ratio-inverted",
        "the palletizer's gravity form over its floor is the floor over the form",
        (
            Edit(
                "testbed/experiments/palletizer.py",
                '        "gravity_form_over_floor": vt[g] / floor[g],',
                '        "gravity_form_over_floor": floor[g] / vt[g],',
            ),
        ),
        PALLET_T,
    ),
    Mutation(
        "r9-compensation-negative-mass",
        "the compensation experiment accepts a negative payload_kg",
        (
            Edit(
                "testbed/experiments/compensation.py",
                "    if not (math.isfinite(m) and m >= 0):",
                "    if not math.isfinite(m):",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-compensation-four-wrist-masses",
        "the compensation experiment takes the first three of four wrist_kg masses",
        (
            Edit(
                "testbed/experiments/compensation.py",
                "        if not isinstance(parts, list | tuple) or len(parts) != 3:",
                "        if not isinstance(parts, list | tuple) or len(parts) < 3:",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-compensation-wrist-on-a-plain-arm",
        "wrist_kg on a robot without a loop is silently ignored",
        (
            Edit(
                "testbed/experiments/compensation.py",
                "        if not robot.has_loop:\n",
                "        if False:\n",
            ),
        ),
        (R9,),
    ),
    Mutation(
        "r9-compensation-payload-on-a-palletizer",
        "payload_kg on a robot with [[loops]] is silently ignored",
        (
            Edit(
                "testbed/experiments/compensation.py",
                "    if robot.extra_loops and given:\n",
                "    if False:\n",
            ),
        ),
        (R9,),
    ),
    # branch perpass: a pass's evaluator (Model.pass_evaluator, kinematics.Evaluator) makes
    # what no pose changes once per pass of ChunkedNormals over its chunks
    Mutation(
        "pass-evaluator-share-whatever-the-terms",
        "an evaluator that evaluated a chunk with joint terms evaluates one without them with "
        "the compiled pass's inputs made for the terms' turned rows (or the other way round)",
        (
            Edit(
                "calib/robot/kinematics.py",
                "        got = self._prepared.get(turned)\n",
                "        got = next(iter(self._prepared.values()), None)\n",
            ),
        ),
        (PASS, "-k", "with_joint_terms_and_without"),
    ),
    Mutation(
        "pass-evaluator-made-per-chunk",
        "the residual pass makes its evaluator at every chunk: the per-call glue the evaluator "
        "is for comes back (about 25 us a chunk), with the same numbers",
        (
            Edit(
                "calib/fit/normal_equations.py",
                "        evaluate = self._evaluator(model, x, False)\n"
                "        for sl in _spans(self.q.shape[0], self.size):\n",
                "        for sl in _spans(self.q.shape[0], self.size):\n"
                "            evaluate = self._evaluator(model, x, False)\n",
            ),
        ),
        (PASS, "-k", "one_evaluator"),
    ),
    Mutation(
        "pass-evaluator-gravity-regressor-not-asked",
        "a pass's evaluator at a vector without gravity errors (a fit's nominal start) leaves "
        "out the gravity regressor that the Jacobian's gravity columns need",
        (
            Edit(
                "calib/robot/kinematics.py",
                "        self.need_gravity = jacobian is not None and not "
                "gcols.keys().isdisjoint(jacobian)\n",
                "        self.need_gravity = False\n",
            ),
        ),
        (PASS, "-k", "own_evaluation"),
    ),
    Mutation(
        "constant-row-not-turned",
        "a link at a constant commanded angle (the Smart H4's links 3 and 7) evaluated on the "
        "compiled pass without its theta error (theta_7 of the tool frame ignored)",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "            tc, ts = c * ct - s * st, s * ct + c * st\n",
                "            tc, ts = c, s\n",
            ),
        ),
        ("tests/test_fused.py", "-k", "one_pass_equals"),
    ),
    Mutation(
        "constant-row-of-every-turned-link",
        "every turned link's cosine taken of its first pose on the compiled pass, the varying "
        "ones too (every pose's link 2 at the first pose's angle)",
        (
            Edit(
                "calib/robot/fused.py",
                "rows.append((TURNED if driven[name][0].coeffs else CONSTANT, turned_at[i]))",
                "rows.append((CONSTANT, turned_at[i]))",
            ),
        ),
        ("tests/test_fused.py", "-k", "one_pass_equals"),
    ),
    Mutation(
        "loop-angles-atan2-arguments-swapped",
        "the passive angles read of the compiled pass taken as atan2(cos, sin): pi/2 less "
        "each angle",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "        out[0, k] = math.atan2(trig[1, k], trig[0, k])\n",
                "        out[0, k] = math.atan2(trig[0, k], trig[1, k])\n",
            ),
        ),
        ("tests/test_loop_angles.py",),
    ),
    Mutation(
        "loop-angles-lever-of-the-coupler",
        "the kernel writing the coupler's cosine and sine in the lever's rows too",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "passive[2, k], passive[3, k] = cp_c, cp_s, l_c, l_s",
                "passive[2, k], passive[3, k] = cp_c, cp_s, cp_c, cp_s",
            ),
        ),
        ("tests/test_loop_angles.py",),
    ),
    Mutation(
        "loop-angles-taken-at-every-evaluation",
        "the passive angles taken in `fused.run` at every evaluation, read or not (the atan2 "
        "back in every pass of a fit)",
        (
            Edit(
                "calib/robot/fused.py",
                "    return Deferred(names, angles)\n",
                "    return Deferred(names, lambda got=angles(): got)\n",
            ),
        ),
        ("tests/test_loop_angles.py",),
    ),
    Mutation(
        "loop-angles-taken-at-every-read",
        "the passive angles taken anew at every read of `Evaluation.passive`",
        (
            Edit(
                "calib/robot/fused.py",
                "        if self._got is None:\n            self._got = self._make()\n",
                "        if True:\n            self._got = self._make()\n",
            ),
        ),
        ("tests/test_loop_angles.py",),
    ),
    Mutation(
        "loop-length-square-of-another",
        "the four-bar's diagonal on the compiled pass summed as Dx^2 + Dx Dy (a length of "
        "another loop)",
        (
            Edit(
                "calib/robot/kernels_pose.py",
                "    Ln = math.sqrt(Dx * Dx + Dy * Dy)",
                "    Ln = math.sqrt(Dx * Dx + Dy * Dx)",
            ),
        ),
        ("tests/test_fused.py", "-k", "one_pass_equals"),
    ),
    Mutation(
        "registration-final-step-dropped",
        "the registration's Gauss-Newton stopped where the cost's rounding stopped it, no "
        "final step",
        (
            Edit(
                "calib/fit/registration.py",
                "    return x + step if float(np.abs(step).max()) <= FINAL_STEP else x\n",
                "    return x\n",
            ),
        ),
        ("tests/test_registration_final_step.py",),
    ),
    Mutation(
        "registration-final-step-only-when-halving-fails",
        "the final step taken only where no halved step lowers the cost, not after a step "
        "that gained nothing",
        (
            Edit(
                "calib/fit/registration.py",
                "            return _final_step(x, _step(problem, x, r)[0]), True, rank\n",
                "            return x, True, rank\n",
            ),
        ),
        ("tests/test_registration_final_step.py",),
    ),
    Mutation(
        "registration-final-step-backwards",
        "the registration's final step taken backwards",
        (
            Edit(
                "calib/fit/registration.py",
                "    return x + step if float(np.abs(step).max()) <= FINAL_STEP else x\n",
                "    return x - step if float(np.abs(step).max()) <= FINAL_STEP else x\n",
            ),
        ),
        ("tests/test_registration_final_step.py",),
    ),
    Mutation(
        "registration-final-step-unbounded",
        "the registration's final step taken whatever its size (a step the cost's test "
        "rejected, far from rounding level)",
        (
            Edit(
                "calib/fit/registration.py",
                "    return x + step if float(np.abs(step).max()) <= FINAL_STEP else x\n",
                "    return x + step\n",
            ),
        ),
        ("tests/test_registration_final_step.py",),
    ),
    Mutation(
        "refine-final-step-dropped",
        "small_least_squares without its last rounding-level step: damped steps dithering at "
        "the cost's rounding for more iterations, ending where the rounding's draw left them",
        (
            Edit(
                "calib/fit/gauss_newton.py",
                "        if np.max(np.abs(step)) <= SMALL_FINAL:\n",
                "        if False:\n",
            ),
        ),
        ("tests/test_refine.py",),
    ),
    Mutation(
        "refine-final-step-any-size",
        "small_least_squares taking its first Gauss-Newton step untested and stopping there",
        (
            Edit(
                "calib/fit/gauss_newton.py",
                "        if np.max(np.abs(step)) <= SMALL_FINAL:\n",
                "        if np.max(np.abs(step)) <= 1e9:\n",
            ),
        ),
        ("tests/test_refine.py",),
    ),
    Mutation(
        "refine-tool-rotation-on-the-wrong-side",
        "refine's predicted orientation with the tool's rotation not transposed (RT^T as RT)",
        (
            Edit(
                "calib/fit/rigid.py",
                "        M = np.matmul((Rm.reshape(-1, 3) @ RT.T).reshape(-1, 3, 3), RFm_t)\n",
                "        M = np.matmul((Rm.reshape(-1, 3) @ RT).reshape(-1, 3, 3), RFm_t)\n",
            ),
        ),
        ("tests/test_refine.py",),
    ),
    Mutation(
        "refine-base-rotation-not-transposed",
        "refine's predicted orientation with the base's rotation applied untransposed",
        (
            Edit(
                "calib/fit/rigid.py",
                "        dR = rotvec_from_matrix((M.reshape(-1, 3) @ RB.T).reshape(-1, 3, 3))\n",
                "        dR = rotvec_from_matrix((M.reshape(-1, 3) @ RB).reshape(-1, 3, 3))\n",
            ),
        ),
        ("tests/test_refine.py",),
    ),
    Mutation(
        "refine-on-every-blas-thread",
        "refine's thin products on as many BLAS threads as the machine has",
        (
            Edit(
                "calib/fit/rigid.py",
                "    with one_blas_thread():  # thin products",
                "    if True:  # thin products",
            ),
        ),
        ("tests/test_refine.py",),
    ),
    Mutation(
        "dataset-cell-underscore-read-fast",
        "a cell such as 1_000 read as 1000 by the parser's fast way (float() takes it)",
        (
            Edit(
                "calib/data/dataset.py",
                '    if text.isascii() and "_" not in text:\n',
                "    if text.isascii():\n",
            ),
        ),
        ("tests/test_dataset_fuzz.py", "tests/test_cli_mistakes.py", "tests/test_review5.py"),
    ),
    Mutation(
        "dataset-cell-infinity-read-fast",
        "a cell inf or nan read as a number by the parser's fast way",
        (
            Edit(
                "calib/data/dataset.py",
                "        if math.isfinite(value):\n            return value\n",
                "        if value == value or True:\n            return value\n",
            ),
        ),
        ("tests/test_dataset_fuzz.py", "tests/test_cli_mistakes.py", "tests/test_review5.py"),
    ),
    Mutation(
        "dataset-cell-message-names-the-bare-column",
        "a bad cell's message naming the column without its unit (x, not x_mm, as the file has it)",
        (
            Edit(
                "calib/data/dataset.py",
                "    numbers = [(col[c], u.names.get(c, c)) for c in",
                "    numbers = [(col[c], c) for c in",
            ),
        ),
        (
            "tests/test_dataset_fuzz.py",
            "tests/test_cli_mistakes.py",
            "tests/test_review5.py",
            "tests/test_chunked_evaluate.py",
            "tests/test_dataset_parse.py",
        ),
    ),
    Mutation(
        "dataset-quaternion-rows-shifted",
        "each row's orientation given to the row before it",
        (
            Edit(
                "calib/data/dataset.py",
                "                turned.append(k)\n",
                "                turned.append(k - 1)\n",
            ),
        ),
        (
            "tests/test_dataset_fuzz.py",
            "tests/test_cli_mistakes.py",
            "tests/test_review5.py",
            "tests/test_chunked_evaluate.py",
        ),
    ),
    # --- review 10: the modules with the fewest mutations per line --------------------------
    Mutation(
        "r10-dh-a-along-sin",
        "Eq. 7's x offset of a link put along sin(theta) (a * s for a * c)",
        (
            Edit(
                "calib/robot/transforms.py",
                "    T[..., 0, 3] = a * c[..., 0]\n"
                "    T[..., 1, 3] = a * s[..., 0]\n"
                "    T[..., 2, 3] = d\n"
                "    T[..., 3, 3] = 1.0\n"
                "    return T\n"
                "\n"
                "\n"
                "def dh_transforms_batch(",
                "    T[..., 0, 3] = a * s[..., 0]\n"
                "    T[..., 1, 3] = a * s[..., 0]\n"
                "    T[..., 2, 3] = d\n"
                "    T[..., 3, 3] = 1.0\n"
                "    return T\n"
                "\n"
                "\n"
                "def dh_transforms_batch(",
            ),
        ),
        TRANS_T,
    ),
    Mutation(
        "r10-dh-batch-d-from-a",
        "the batched Eq. 7 reads each link's d from its a (k[1] for k[0])",
        (
            Edit(
                "calib/robot/transforms.py",
                "    d = np.array([k[0] for k in constants])[:, None]",
                "    d = np.array([k[1] for k in constants])[:, None]",
            ),
        ),
        TRANS_T,
    ),
    Mutation(
        "r10-rot-y-transposed",
        "Rot(y) written transposed (the sine's signs exchanged)",
        (
            Edit(
                "calib/robot/transforms.py",
                "    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])",
                "    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])",
            ),
        ),
        TRANS_T,
    ),
    Mutation(
        "r10-invert-without-transpose",
        "the inverse transform keeps R instead of R^T",
        (
            Edit(
                "calib/robot/transforms.py",
                "    R = np.swapaxes(T[..., :3, :3], -1, -2)\n    return transform_from_rt(",
                "    R = T[..., :3, :3]\n    return transform_from_rt(",
            ),
        ),
        (R10, *TRANS_T),
    ),
    Mutation(
        "r10-log-near-pi-never",
        "the log map never switches to the quaternion near pi (skew part only)",
        (
            Edit(
                "calib/robot/transforms.py",
                "    far = theta > 3.0",
                "    far = theta > np.pi",
            ),
        ),
        TRANS_T,
    ),
    Mutation(
        "r10-exp-full-angle",
        "the exp map's quaternion from the full angle, not its half",
        (
            Edit(
                "calib/robot/transforms.py",
                "    half = 0.5 * angle",
                "    half = angle",
            ),
        ),
        TRANS_T,
    ),
    Mutation(
        "r10-quat-batch-argmin",
        "Shepperd's method picks the worst-conditioned candidate (argmin)",
        (
            Edit(
                "calib/robot/transforms.py",
                "    best = np.argmax(diag, axis=-1)",
                "    best = np.argmin(diag, axis=-1)",
            ),
        ),
        TRANS_T,
    ),
    Mutation(
        "r10-quat-batch-z-candidate-sign",
        "the batched z candidate's last cross term subtracted",
        (
            Edit(
                "calib/robot/transforms.py",
                "R[..., 1, 2] + R[..., 2, 1], 1 - m00 - m11 + m22], -1),",
                "R[..., 1, 2] - R[..., 2, 1], 1 - m00 - m11 + m22], -1),",
            ),
        ),
        TRANS_T,
    ),
    Mutation(
        "r10-quat-one-x-candidate-sign",
        "the one-matrix x candidate's y term m01 - m10",
        (
            Edit(
                "calib/robot/transforms.py",
                "        q = (m21 - m12, diag[1], m01 + m10, m02 + m20)",
                "        q = (m21 - m12, diag[1], m01 - m10, m02 + m20)",
            ),
        ),
        TRANS_T,
    ),
    Mutation(
        "r10-matrix-from-quat-unnormalised",
        "a quaternion not normalised before its matrix",
        (
            Edit(
                "calib/robot/transforms.py",
                "    qa = qa / np.linalg.norm(qa, axis=-1, keepdims=True)\n    w, x, y, z",
                "    w, x, y, z",
            ),
        ),
        (R10, *TRANS_T),
    ),
    Mutation(
        "r10-rotvec-from-quat-half-angle",
        "the quaternion's rotation vector at half its angle",
        (
            Edit(
                "calib/robot/transforms.py",
                "    angle = 2 * np.arctan2(s, q[..., 0])",
                "    angle = np.arctan2(s, q[..., 0])",
            ),
        ),
        TRANS_T,
    ),
    Mutation(
        "r10-rotvec-from-quat-no-sign-rule",
        "a quaternion with w < 0 gives a rotation vector beyond pi",
        (
            Edit(
                "calib/robot/transforms.py",
                "    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)\n    v = q[..., 1:]",
                "    v = q[..., 1:]",
            ),
        ),
        (R10, *TRANS_T),
    ),
    Mutation(
        "r10-matrix-from-rpy-r01-sign",
        "Rz Ry Rx's R[0, 1] with + sy cr",
        (
            Edit(
                "calib/robot/transforms.py",
                "    R[..., 0, 1] = cy * sp * sr - sy * cr",
                "    R[..., 0, 1] = cy * sp * sr + sy * cr",
            ),
        ),
        TRANS_T,
    ),
    Mutation(
        "r10-project-flips-largest-axis",
        "the nearest rotation of a reflection flips the largest singular axis",
        (
            Edit(
                "calib/robot/transforms.py",
                "        U[:, 2] = -U[:, 2]",
                "        U[:, 0] = -U[:, 0]",
            ),
        ),
        (R10, *TRANS_T),
    ),
    Mutation(
        "r10-kabsch-translation-swapped",
        "Kabsch's translation c_src - R c_dst",
        (
            Edit(
                "calib/robot/transforms.py",
                "    T[:3, 3] = cd - R @ cs",
                "    T[:3, 3] = cs - R @ cd",
            ),
        ),
        TRANS_T,
    ),
    Mutation(
        "r10-kabsch-covariance-transposed",
        "Kabsch's cross-covariance transposed (R^T returned)",
        (
            Edit(
                "calib/robot/transforms.py",
                "    R = project_to_rotation((dst - cd).T @ (src - cs))",
                "    R = project_to_rotation((src - cs).T @ (dst - cd))",
            ),
        ),
        TRANS_T,
    ),
    Mutation(
        "r10-closure-fold-check-without-abs",
        "the fold check tests sin(gamma) < margin (no abs): every pose on the other side refused",
        (
            Edit(
                "calib/robot/four_bar.py",
                "    bad = np.flatnonzero(np.abs(np.sin(gamma)) < max(math.sin(margin), 1e-9))",
                "    bad = np.flatnonzero(np.sin(gamma) < max(math.sin(margin), 1e-9))",
            ),
        ),
        FOURBAR_T,
    ),
    Mutation(
        "r10-closure-cosine-rule-sign",
        "the four-bar's cosine rule with + a_l^2",
        (
            Edit(
                "calib/robot/four_bar.py",
                "    cosb = (L**2 + a_cp**2 - a_l**2) / (2 * L * a_cp)",
                "    cosb = (L**2 + a_cp**2 + a_l**2) / (2 * L * a_cp)",
            ),
        ),
        FOURBAR_T,
    ),
    Mutation(
        "r10-closure-lever-unwrapped-order",
        "the lever angle psi3 - psi4 (the wrong way round)",
        (
            Edit(
                "calib/robot/four_bar.py",
                "    th_l = _wrap(psi4 - psi3)",
                "    th_l = _wrap(psi3 - psi4)",
            ),
        ),
        FOURBAR_T,
    ),
    Mutation(
        "r10-closure-coupler-from-upper-arm",
        "the coupler's angle measured from the upper arm, not the crank",
        (
            Edit(
                "calib/robot/four_bar.py",
                "    th_cp = psi3 - phi_c\n",
                "    th_cp = psi3 - phi_u\n",
            ),
        ),
        FOURBAR_T,
    ),
    Mutation(
        "r10-closure-derivative-a-u-sign",
        "the closure's d psi3 / d a_u with the wrong sign",
        (
            Edit(
                "calib/robot/four_bar.py",
                "        d3[3], d3[4], d3[5] = -C[4], -1.0, C[2]",
                "        d3[3], d3[4], d3[5] = -C[4], -1.0, -C[2]",
            ),
        ),
        FOURBAR_T,
    ),
    Mutation(
        "r10-closure-derivative-coupler-minus-one",
        "the coupler's d/d phi_c without the -1 of theta = psi3 - phi_c",
        (
            Edit(
                "calib/robot/four_bar.py",
                "        out[0, :, 0] -= 1.0\n",
                "        out[0, :, 0] -= 0.0\n",
            ),
        ),
        (R10, *FOURBAR_T),
    ),
    Mutation(
        "r10-spatial-slide-from-frame2p",
        "the spatial slide measured from the crank's frame origin, not frame 2's",
        (
            Edit(
                "calib/robot/four_bar.py",
                '    slide = np.einsum("ni,ni->n", z2, rel)',
                '    slide = np.einsum("ni,ni->n", z2, o4 - F2p[:, :3, 3])',
            ),
        ),
        (R10, *FOURBAR_T),
    ),
    Mutation(
        "r10-spatial-closure-no-convergence-check",
        "a spatial closure that did not converge is returned as if it had",
        (
            Edit(
                "calib/robot/four_bar.py",
                "    bad = ~(res < tol) | (np.abs(th[:, 0] - th_cp) > 0.2)",
                "    bad = np.abs(th[:, 0] - th_cp) > 0.2",
            ),
        ),
        (R10, *FOURBAR_T),
    ),
    Mutation(
        "r10-spatial-passive-beta-from-alpha",
        "the spatial closure reads each loop link's beta error from its alpha's name",
        (
            Edit(
                "calib/robot/spatial_closure.py",
                '            lk.beta + e.get(f"beta_{n}", 0.0),',
                '            lk.beta + e.get(f"alpha_{n}", 0.0),',
            ),
        ),
        (R10, *FOURBAR_T),
    ),
    Mutation(
        "r10-spatial-passive-theta-error-dropped",
        "the spatial closure's input angles without the theta errors",
        (
            Edit(
                "calib/robot/spatial_closure.py",
                '        a = cl.link.theta + q @ np.asarray(cl.coeffs) + e.get(f"theta_{cl.n'
                'ame}", 0.0)',
                "        a = cl.link.theta + q @ np.asarray(cl.coeffs)",
            ),
        ),
        (R10, *FOURBAR_T),
    ),
    Mutation(
        "r10-gravity-parameters-without-g",
        "parameters_from_bodies forgets the factor g (mass moments over stiffness)",
        (
            Edit(
                "calib/robot/gravity.py",
                "        out[c.name] = g * v / k",
                "        out[c.name] = v / k",
            ),
        ),
        GRAV_T,
    ),
    Mutation(
        "r10-gravity-moment-without-mass",
        "a body's first mass moment taken as its centre (mass dropped)",
        (
            Edit(
                "calib/robot/gravity.py",
                "            (mass * np.asarray(r, dtype=float) for mass, r in bodies.get(c."
                "frame, ())),",
                "            (np.asarray(r, dtype=float) for mass, r in bodies.get(c.frame, ())),",
            ),
        ),
        GRAV_T,
    ),
    Mutation(
        "r10-gravity-reduce-off-by-one",
        "reduce pairs the kept names with the constant and the kept rows but the last",
        (
            Edit(
                "calib/robot/gravity.py",
                "            out.update(zip(kept, b[1:].tolist()))",
                "            out.update(zip(kept, b[:-1].tolist()))",
            ),
        ),
        GRAV_T,
    ),
    Mutation(
        "r10-gravity-select-no-constant",
        "the minimal set's Gram-Schmidt does not start from the constant",
        (
            Edit(
                "calib/robot/gravity.py",
                "    Q = [np.full(n, 1.0 / np.sqrt(n))]",
                "    Q = [np.zeros(n)]",
            ),
        ),
        (R10, *GRAV_T),
    ),
    Mutation(
        "r10-gravity-select-tiny-columns-kept",
        "a column of rounding size (norm ~1e-12 of the largest) is kept",
        (
            Edit(
                "calib/robot/gravity.py",
                "        if norm <= rtol * scale:\n            continue",
                "        if norm <= 0.0:\n            continue",
            ),
        ),
        GRAV_T,
    ),
    Mutation(
        "r10-gravity-loop-mass-sign",
        "Model 5's mass column -(up . v) without its minus",
        (
            Edit(
                "calib/robot/gravity.py",
                "            -(v @ upv),\n",
                "            (v @ upv),\n",
            ),
        ),
        GRAV_T,
    ),
    Mutation(
        "r10-gravity-body-frames-crank-dropped",
        "the crank's own frame left out of Model 5's body frames",
        (
            Edit(
                "calib/robot/gravity.py",
                "    after = chain[chain.index(p.crank) :]",
                "    after = chain[chain.index(p.crank) + 1 :]",
            ),
        ),
        GRAV_T,
    ),
    Mutation(
        "r10-gravity-no-torque-threshold-dropped",
        "a joint gravity gives no torque gets parameters from rounding",
        (
            Edit(
                "calib/robot/gravity.py",
                "        if float(np.linalg.norm(Y[:, idx], axis=0).max()) <= 1e-9 * overall:",
                "        if float(np.linalg.norm(Y[:, idx], axis=0).max()) <= 0.0:",
            ),
        ),
        (R10, *GRAV_T),
    ),
    Mutation(
        "r10-facing-angle-in-radians",
        "facing()'s cone half-angle taken as radians (60 'deg' is 60 rad)",
        (
            Edit(
                "calib/design/criteria.py",
                "    cos_max = math.cos(math.radians(max_angle_deg))",
                "    cos_max = math.cos(max_angle_deg)",
            ),
        ),
        (R10, *CRIT_T),
    ),
    Mutation(
        "r10-facing-line-of-sight-reversed",
        "facing()'s line of sight from the tracker to the probe",
        (
            Edit(
                "calib/design/criteria.py",
                "        los = target[None, :] - probe_T[:, :3, 3]",
                "        los = probe_T[:, :3, 3] - target[None, :]",
            ),
        ),
        (R10, *CRIT_T),
    ),
    Mutation(
        "r10-singularity-margin-without-abs",
        "the singularity margin tests sin(gamma), not |sin(gamma)|",
        (
            Edit(
                "calib/design/criteria.py",
                '            out["singularity margin"] = np.abs(np.sin(g)) < math.sin(margin)',
                '            out["singularity margin"] = np.sin(g) < math.sin(margin)',
            ),
        ),
        (R10, *CRIT_T),
    ),
    Mutation(
        "r10-singularity-margin-override-ignored",
        "Constraints(singularity_margin=...) ignored: always the description's",
        (
            Edit(
                "calib/design/criteria.py",
                "                if self.singularity_margin is None\n",
                "                if True\n",
            ),
        ),
        (R10, *CRIT_T),
    ),
    Mutation(
        "r10-visibility-shape-unchecked",
        "a visibility mask of the wrong length is broadcast instead of refused",
        (
            Edit(
                "calib/design/criteria.py",
                "            if vis.shape != (q.shape[0],):",
                "            if vis.ndim != 1:",
            ),
        ),
        (R10, *CRIT_T),
    ),
    Mutation(
        "r10-candidates-need-floor",
        "the fewest candidates needed as P // r (one too few)",
        (
            Edit(
                "calib/design/criteria.py",
                "    need = math.ceil(P / r)",
                "    need = P // r",
            ),
        ),
        CRIT_T,
    ),
    Mutation(
        "r10-candidates-scale-by-n",
        "the column scales divided by n, not sqrt(n) (not an RMS per pose)",
        (
            Edit(
                "calib/design/criteria.py",
                "    scale = np.linalg.norm(Bf, axis=0) / math.sqrt(n_ok)",
                "    scale = np.linalg.norm(Bf, axis=0) / n_ok",
            ),
        ),
        (R10, *CRIT_T),
    ),
    Mutation(
        "r10-validation-weight-rotation-rows",
        "the validation weight from the rotation rows",
        (
            Edit(
                "calib/design/criteria.py",
                "    Jp = Jv[:, 3:, :] / scale",
                "    Jp = Jv[:, :3, :] / scale",
            ),
        ),
        CRIT_T,
    ),
    Mutation(
        "r10-weights-sigmas-swapped",
        "the rotation rows weighted by 1/sigma_pos, the position rows by 1/sigma_rot",
        (
            Edit(
                "calib/design/criteria.py",
                "    w = np.array([1 / sigma_rot] * 3 + [1 / sigma_pos] * 3)",
                "    w = np.array([1 / sigma_pos] * 3 + [1 / sigma_rot] * 3)",
            ),
        ),
        CRIT_T,
    ),
    Mutation(
        "r10-score-o1-rows-sign",
        "O1's -0.5 log(rows) added",
        (
            Edit(
                "calib/design/criteria.py",
                "        return (ld - float(np.sum(np.log(np.diag(M))))) / (2 * P) - 0.5 * m"
                "ath.log(rows)",
                "        return (ld - float(np.sum(np.log(np.diag(M))))) / (2 * P) + 0.5 * m"
                "ath.log(rows)",
            ),
        ),
        CRIT_T,
    ),
    Mutation(
        "r10-score-o5-full-log",
        "O5 as lambda_min / lambda_max, not lambda_min / sqrt(lambda_max)",
        (
            Edit(
                "calib/design/criteria.py",
                "        return float(math.log(ev[0]) - 0.5 * math.log(ev[-1]))",
                "        return float(math.log(ev[0]) - math.log(ev[-1]))",
            ),
        ),
        CRIT_T,
    ),
    Mutation(
        "r10-score-singular-rtol-dropped",
        "a nearly singular information matrix scored as if regular",
        (
            Edit(
                "calib/design/criteria.py",
                "    if ev[0] <= singular_rtol * max(ev[-1], 1e-300) or ev[0] <= 0:",
                "    if ev[0] <= 0:",
            ),
        ),
        (R10, *CRIT_T),
    ),
    Mutation(
        "r10-additions-d-half-logdet",
        "the look-ahead D's log det of M as sum log diag L (half)",
        (
            Edit(
                "calib/design/criteria.py",
                "    ld0 = 2.0 * float(np.sum(np.log(np.diag(L))))",
                "    ld0 = float(np.sum(np.log(np.diag(L))))",
            ),
        ),
        CRIT_T,
    ),
    Mutation(
        "r10-group-configurations-last-dropped",
        "group_configurations leaves out the last configuration's rows",
        (
            Edit(
                "calib/design/target_selection.py",
                "    return config, tuple(np.flatnonzero(config == c) for c in range(len(first)))",
                "    return config, tuple(np.flatnonzero(config == c) for c in range(len(fir"
                "st) - 1))",
            ),
        ),
        (R10, *TSEL_T),
    ),
    Mutation(
        "r10-configurations-gap-accepted",
        "configuration indices with a gap (0, 2) accepted",
        (
            Edit(
                "calib/design/target_selection.py",
                "    if any(m.size == 0 for m in members):",
                "    if all(m.size == 0 for m in members):",
            ),
        ),
        (R10, *TSEL_T),
    ),
    Mutation(
        "r10-configurations-q-first-rows",
        "each configuration's joints from the first C rows, not its own first row",
        (
            Edit(
                "calib/design/target_selection.py",
                "    q = rows.q[[m[0] for m in members]]",
                "    q = rows.q[:C]",
            ),
        ),
        (R10, *TSEL_T),
    ),
    Mutation(
        "r10-target-scale-by-n",
        "a target campaign's column scales divided by n, not sqrt(n)",
        (
            Edit(
                "calib/design/target_selection.py",
                "    scale = np.linalg.norm(blocks[feasible].reshape(-1, P), axis=0) / math."
                "sqrt(n_ok)",
                "    scale = np.linalg.norm(blocks[feasible].reshape(-1, P), axis=0) / n_ok",
            ),
        ),
        (R10, *TSEL_T),
    ),
    Mutation(
        "r10-target-header-sigma-axes-missed",
        "a candidates file with per-axis sigma columns only is not taken as a target campaign",
        (
            Edit(
                "calib/design/target_selection.py",
                "    return bool({TARGET_COLUMN, SIGMA_COLUMN, SIGMA_ROT_COLUMN, *SIGMA_AXES"
                "} & set(header))",
                "    return bool({TARGET_COLUMN, SIGMA_COLUMN, SIGMA_ROT_COLUMN} & set(header))",
            ),
        ),
        (R10, *TSEL_T),
    ),
    Mutation(
        "r10-file-selection-q-swapped",
        "select_from_file's q_read and q (joint rule) exchanged",
        (
            Edit(
                "calib/design/target_selection.py",
                "    return FileSelection(sel, tc.rows_of(sel), data.q, q)",
                "    return FileSelection(sel, tc.rows_of(sel), q, data.q)",
            ),
        ),
        (R10, *TSEL_T),
    ),
    Mutation(
        "r10-transmission-last-harmonic-dropped",
        "the transmission terms stop one harmonic short",
        (
            Edit(
                "calib/robot/structure.py",
                "        for h in range(1, harmonics + 1):",
                "        for h in range(1, harmonics):",
            ),
        ),
        STRUCT_T,
    ),
    Mutation(
        "r10-transmission-harmonic-not-multiplied",
        "the h-th transmission harmonic at the joint's own angle, not h times it",
        (
            Edit(
                "calib/robot/structure.py",
                "            c = tuple(h * x for x in cl.coeffs)",
                "            c = tuple(cl.coeffs)",
            ),
        ),
        STRUCT_T,
    ),
    Mutation(
        "r10-transmission-offset-not-multiplied",
        "the h-th transmission harmonic's phase without h times the joint map's offset",
        (
            Edit(
                "calib/robot/structure.py",
                "            o = h * cl.offset",
                "            o = cl.offset",
            ),
        ),
        (R10, *STRUCT_T),
    ),
    Mutation(
        "r10-axis-direction-ignores-beta",
        "the next axis's direction from alpha alone (beta = 180 deg missed)",
        (
            Edit(
                "calib/robot/structure.py",
                "    return 1.0 if math.cos(link.alpha) * math.cos(link.beta) >= 0.0 else -1.0",
                "    return 1.0 if math.cos(link.alpha) >= 0.0 else -1.0",
            ),
        ),
        (R10, *STRUCT_T),
    ),
    Mutation(
        "r10-weight-carrying-first-two",
        "the shoulder and elbow taken as the first two actuated links (the waist as shoulder)",
        (
            Edit(
                "calib/robot/structure.py",
                "    return actuated[1], actuated[2]",
                "    return actuated[0], actuated[1]",
            ),
        ),
        (f"{R10}::test_weight_carrying_links_are_the_second_and_third_actuated", *STRUCT_T),
    ),
    Mutation(
        "r10-virtual-joint-coeffs-reversed",
        "the serial model's virtual joint as upper - crank",
        (
            Edit(
                "calib/robot/structure.py",
                "    vc = tuple(c - u for c, u in zip(crank_cl.coeffs, upper_cl.coeffs))",
                "    vc = tuple(u - c for c, u in zip(crank_cl.coeffs, upper_cl.coeffs))",
            ),
        ),
        STRUCT_T,
    ),
    Mutation(
        "r10-virtual-joint-offsets-reversed",
        "the virtual joint's theta with the joint map's offsets the wrong way",
        (
            Edit(
                "calib/robot/structure.py",
                "        theta=math.pi + crank.theta - upper.theta + forearm.theta + (oc - ou),",
                "        theta=math.pi + crank.theta - upper.theta + forearm.theta + (ou - oc),",
            ),
        ),
        (R10, *STRUCT_T),
    ),
    Mutation(
        "r10-serial-g3-cos",
        "the serial elbow's G3 term as cos (a copy of G2)",
        (
            Edit(
                "calib/robot/structure.py",
                '            ComplianceTerm("G3", elbow, "sin", ce, oe),',
                '            ComplianceTerm("G3", elbow, "cos", ce, oe),',
            ),
        ),
        (R10, *STRUCT_T),
    ),
    Mutation(
        "r10-upper-arm-after-crank",
        "the upper arm's parameters listed after the crank's",
        (
            Edit(
                "calib/robot/structure.py",
                "            links.insert([c.name for c in links].index(self.closure.crank),"
                " self.closure.upper_arm)",
                "            links.insert([c.name for c in links].index(self.closure.crank) "
                "+ 1, self.closure.upper_arm)",
            ),
        ),
        (R10, *STRUCT_T),
    ),
    Mutation(
        "r10-nominal-value-base-refused",
        "nominal_value of a base parameter (a_0) raises instead of 0",
        (
            Edit(
                "calib/robot/structure.py",
                '        if not kind or link == "0" or name.startswith("G")',
                '        if not kind or name.startswith("G")',
            ),
        ),
        (R10, *STRUCT_T),
    ),
    Mutation(
        "r10-transmission-upper-arm-missed",
        "the parallelogram's transmission terms leave out the upper arm",
        (
            Edit(
                "calib/robot/structure.py",
                "        terms += transmission_terms((upper_cl, *chain), transmission)",
                "        terms += transmission_terms(tuple(chain), transmission)",
            ),
        ),
        (R10, *STRUCT_T),
    ),
    Mutation(
        "r10-seed-waist-atan2-swapped",
        "the seed's waist angle atan2(x, y)",
        (
            Edit(
                "calib/use/compensation.py",
                "    q[:, i1] = np.arctan2(p[:, 1], p[:, 0])",
                "    q[:, i1] = np.arctan2(p[:, 0], p[:, 1])",
            ),
        ),
        (R10, *COMP_UNIT_T),
    ),
    Mutation(
        "r10-target-frame-unchecked",
        "an unknown target frame (a typo) taken as the base frame",
        (
            Edit(
                "calib/use/compensation.py",
                '    if frame not in FRAMES:\n        raise CalibError(f"target frame',
                '    if False:\n        raise CalibError(f"target frame',
            ),
        ),
        (R10, *COMP_UNIT_T),
    ),
    Mutation(
        "r10-largest-jump-over-unsolved",
        "the largest jump counts the unsolved points' joints",
        (
            Edit(
                "calib/use/compensation.py",
                "    return float(np.max(np.abs(wrap_angle(np.diff(q[k], axis=0)))))",
                "    return float(np.max(np.abs(wrap_angle(np.diff(q, axis=0)))))",
            ),
        ),
        COMP_UNIT_T,
    ),
    Mutation(
        "r10-program-gaps-adjacent-counted",
        "program_gaps reports an empty gap between neighbouring solved points",
        (
            Edit(
                "calib/use/compensation.py",
                "for a, b in itertools.pairwise(k.tolist()) if b - a > 1]",
                "for a, b in itertools.pairwise(k.tolist()) if b - a >= 1]",
            ),
        ),
        (R10, *COMP_UNIT_T),
    ),
    Mutation(
        "r10-corrections-unwrapped",
        "Compensation.corrections not wrapped to (-pi, pi]",
        (
            Edit(
                "calib/use/compensation.py",
                "        return wrap_angle(self.q - self.q_nominal)",
                "        return self.q - self.q_nominal",
            ),
        ),
        (R10, *COMP_UNIT_T),
    ),
    Mutation(
        "r10-failure-beyond-not-first",
        "a target beyond the reach sphere reported by its first start's reason",
        (
            Edit(
                "calib/use/compensation.py",
                "    if beyond:\n        return beyond[0].reason",
                "    if beyond and beyond[0] is attempts[0]:\n        return beyond[0].reason",
            ),
        ),
        (R10, *COMP_UNIT_T),
    ),
    Mutation(
        "r10-failure-any-stalled-out-of-reach",
        "out of reach when any start (not every one) stalled at the same distance",
        (
            Edit(
                "calib/use/compensation.py",
                "        and all(a.stalled for a in attempts)",
                "        and any(a.stalled for a in attempts)",
            ),
        ),
        (R10, *COMP_UNIT_T),
    ),
    Mutation(
        "r10-merge-force-ignored",
        "_merge ignores `force`: a re-solve's unsolved rows never replace",
        (
            Edit(
                "calib/use/compensation.py",
                "        if b.ok[k] or (force is not None and force[k]):",
                "        if b.ok[k]:",
            ),
        ),
        (R10, *COMP_UNIT_T),
    ),
    Mutation(
        "r10-pool-distance-cross-term-halved",
        "the pool's squared distance with -a.b (not -2 a.b): not nearest",
        (
            Edit(
                "calib/use/compensation.py",
                "np.sum(b**2, axis=1)[None, :] - 2.0 * (a @ b.T)",
                "np.sum(b**2, axis=1)[None, :] - (a @ b.T)",
            ),
        ),
        COMP_UNIT_T,
    ),
    Mutation(
        "r10-dl-beta-screw-about-x",
        "the double-loop Jacobian's beta column about x of the link's frame",
        (
            Edit(
                "calib/robot/double_loop.py",
                '        Jall[:, :, ix[k["beta"]]] += _screw(Fi[:, :3, 1], Fi[:, :3, 3], p)',
                '        Jall[:, :, ix[k["beta"]]] += _screw(Fi[:, :3, 0], Fi[:, :3, 3], p)',
            ),
        ),
        DL_T,
    ),
    Mutation(
        "r10-dl-x-axis-sign",
        "the double-loop Jacobian's x axis after Rz(theta) with - sin",
        (
            Edit(
                "calib/robot/double_loop.py",
                "        xp = Fp[:, :3, 0] * np.cos(th) + Fp[:, :3, 1] * np.sin(th)",
                "        xp = Fp[:, :3, 0] * np.cos(th) - Fp[:, :3, 1] * np.sin(th)",
            ),
        ),
        DL_T,
    ),
    Mutation(
        "r10-dl-alpha-screw-point",
        "the double-loop alpha column turns about the frame before, not the link's end",
        (
            Edit(
                "calib/robot/double_loop.py",
                '        Jall[:, :, ix[k["alpha"]]] += _screw(xp, Fi[:, :3, 3], p)',
                '        Jall[:, :, ix[k["alpha"]]] += _screw(xp, o, p)',
            ),
        ),
        DL_T,
    ),
    Mutation(
        "r10-dl-screw-cross-reversed",
        "the double-loop screw's moment (p - point) x axis",
        (
            Edit(
                "calib/robot/double_loop.py",
                "        out[:, 3:] = np.cross(axis, p - point)",
                "        out[:, 3:] = np.cross(p - point, axis)",
            ),
        ),
        DL_T,
    ),
    Mutation(
        "r10-dl-length-derivative-sign",
        "the closures' length derivatives subtracted",
        (
            Edit(
                "calib/robot/double_loop.py",
                '                D[:, ix[s.keys[getattr(lp, role)]["a"]]] += d[key][:, k]',
                '                D[:, ix[s.keys[getattr(lp, role)]["a"]]] -= d[key][:, k]',
            ),
        ),
        DL_T,
    ),
    Mutation(
        "r10-dl-base-nominal-refused",
        "the double-loop nominal_value of a_0 raises",
        (
            Edit(
                "calib/robot/double_loop.py",
                '        if link == "0" or any(t.gain == name for t in self.compliance):',
                "        if any(t.gain == name for t in self.compliance):",
            ),
        ),
        (R10, *DL_T),
    ),
    Mutation(
        "r10-dl-compliance-count-unchecked",
        "compliance=2 accepted as if 3",
        (
            Edit(
                "calib/robot/double_loop.py",
                "    if compliance not in (0, 3, 4):",
                "    if compliance < 0:",
            ),
        ),
        (R10, *DL_T),
    ),
    Mutation(
        "r10-dl-unknown-error-accepted",
        "an unknown error name to the double-loop evaluation ignored",
        (
            Edit(
                "calib/robot/double_loop.py",
                "    unknown = [k for k in e if k not in s.index()]",
                "    unknown: list[str] = []",
            ),
        ),
        (R10, *DL_T),
    ),
    Mutation(
        "r10-dl-upper-arm-parent-crank",
        "the upper arm hangs from the crank instead of the crank's parent",
        (
            Edit(
                "calib/robot/double_loop.py",
                "    out[p.upper_arm] = out[p.crank]",
                "    out[p.upper_arm] = p.crank",
            ),
        ),
        DL_T,
    ),
    Mutation(
        "r10-dl-lever-parent-crank",
        "a levelling loop's lever hangs from its crank, not its coupler",
        (
            Edit(
                "calib/robot/double_loop.py",
                "        out.setdefault(lp.lever, lp.coupler)",
                "        out.setdefault(lp.lever, lp.crank)",
            ),
        ),
        DL_T,
    ),
    Mutation(
        "r10-dl-linear-passive-unchecked",
        "a passive link that is not linear in the joints accepted",
        (
            Edit(
                "calib/robot/double_loop.py",
                "    if np.abs(wrapped).max() > 1e-9:",
                "    if np.abs(wrapped).max() > 1e9:",
            ),
        ),
        (R10, *DL_T),
    ),
    Mutation(
        "r10-folds-one-accepted",
        "--folds 1 accepted (every row held out, nothing to train on)",
        (
            Edit(
                "calib/fit/crossvalidation.py",
                "    if k is not None and k < 2:",
                "    if k is not None and k < 1:",
            ),
        ),
        CV_UNIT_T,
    ),
    Mutation(
        "r10-folds-dealt-by-permutation-value",
        "configurations dealt by their shuffled number, not their place in the shuffle",
        (
            Edit(
                "calib/fit/crossvalidation.py",
                "    fold_of_configuration[order] = np.arange(n) % n_folds",
                "    fold_of_configuration[:] = order % n_folds",
            ),
        ),
        (R10, *CV_UNIT_T),
    ),
    Mutation(
        "r10-leave-one-out-shuffled",
        "leave-one-out's folds shuffled (not in file order)",
        (
            Edit(
                "calib/fit/crossvalidation.py",
                "    shuffle = not in_order and k is not None",
                "    shuffle = not in_order",
            ),
        ),
        CV_UNIT_T,
    ),
    Mutation(
        "r10-negative-seed-accepted",
        "--seed -1 accepted where it is not used (in order, leave-one-out)",
        (
            Edit(
                "calib/fit/crossvalidation.py",
                '    if seed < 0:\n        raise CalibError(f"--seed',
                "    if seed < 0 and k is not None and not in_order:\n"
                '        raise CalibError(f"--seed',
            ),
        ),
        (R10, *CV_UNIT_T),
    ),
    Mutation(
        "r10-unseen-target-fold-zero-based",
        "UnseenTargetError's fold 0-based",
        (
            Edit(
                "calib/fit/crossvalidation.py",
                "                target=str(names[i]), fold=int(f) + 1, path=data.path,",
                "                target=str(names[i]), fold=int(f), path=data.path,",
            ),
        ),
        CV_UNIT_T,
    ),
    Mutation(
        "r10-rejection-effect-rows-of-every-fold",
        "the rejection effect's mean over the rows of every fold, not the rejecting ones",
        (
            Edit(
                "calib/fit/crossvalidation.py",
                "    rows = sum(f.held_out_rows for f in folds)",
                "    rows = sum(f.held_out_rows for f in cv.fitted)",
            ),
        ),
        (R10, *CV_UNIT_T),
    ),
    Mutation(
        "r10-pooled-std-ddof",
        "the pooled std with ddof=1",
        (
            Edit(
                "calib/fit/crossvalidation.py",
                '    return {"mean": float(v.mean()), "std": float(v.std()), "max": float(v.'
                "max())}",
                '    return {"mean": float(v.mean()), "std": float(v.std(ddof=1)), "max": fl'
                "oat(v.max())}",
            ),
        ),
        (R10, *CV_UNIT_T),
    ),
    Mutation(
        "r10-pooled-ratio-inverted",
        "the pooled ratio baseline over calibration",
        (
            Edit(
                "calib/fit/crossvalidation.py",
                '        out["ratio"] = None if cal is None or not nom else cal / nom',
                '        out["ratio"] = None if cal is None or not nom else nom / cal',
            ),
        ),
        CV_UNIT_T,
    ),
    Mutation(
        "r10-fold-ratio-zero-baseline",
        "a fold's ratio over a zero baseline divides by zero",
        (
            Edit(
                "calib/fit/crossvalidation.py",
                "        if self.held_out is None or self.baseline is None or self.baseline."
                "mean_mm == 0:",
                "        if self.held_out is None or self.baseline is None:",
            ),
        ),
        (R10, *CV_UNIT_T),
    ),
    Mutation(
        "r10-dispatch-oserror-status-1",
        "a missing file ends with status 1, not 2",
        (
            Edit(
                "calib/cli/dispatch.py",
                '        print(f"h4: error: {where}{exc.strerror or exc}", file=sys.stderr)'
                "\n"
                "        return 2",
                '        print(f"h4: error: {where}{exc.strerror or exc}", file=sys.stderr)'
                "\n"
                "        return 1",
            ),
        ),
        DISPATCH_T,
    ),
    Mutation(
        "r10-dispatch-interrupt-status",
        "Ctrl-C ends with status 1, not 130",
        (
            Edit(
                "calib/cli/dispatch.py",
                "        return 130",
                "        return 1",
            ),
        ),
        (R10, *DISPATCH_T),
    ),
    Mutation(
        "r10-dispatch-status-dropped",
        "a command's own exit status dropped (always 0)",
        (
            Edit(
                "calib/cli/dispatch.py",
                "    return int(status or 0)",
                "    return 0",
            ),
        ),
        DISPATCH_T,
    ),
    Mutation(
        "r10-dispatch-missing-plugins-unsaid",
        "a plugin that cannot be imported is not named in the help",
        (
            Edit(
                "calib/cli/dispatch.py",
                "    if missing:\n        parser.epilog =",
                "    if not missing:\n        parser.epilog =",
            ),
        ),
        (R10, *DISPATCH_T),
    ),
    Mutation(
        "r10-dispatch-calib-error-status",
        "a CalibError ends with status 1",
        (
            Edit(
                "calib/cli/dispatch.py",
                '        print(f"h4: error: {campaign.explained(exc, args)}", file=sys.stder'
                "r)\n"
                "        return 2",
                '        print(f"h4: error: {campaign.explained(exc, args)}", file=sys.stder'
                "r)\n"
                "        return 1",
            ),
        ),
        DISPATCH_T,
    ),
    Mutation(
        "r10-describe-check-with-out-accepted",
        "`h4 describe --check` accepts --out (which it never writes)",
        (
            Edit(
                "calib/cli/describe.py",
                "        if len(args.files) != 2 or args.out:",
                "        if len(args.files) != 2:",
            ),
        ),
        (R10, *DESCRIBE_T),
    ),
    Mutation(
        "r10-describe-two-urdfs-accepted",
        "`h4 describe A.urdf B.urdf --out` describes A and ignores B",
        (
            Edit(
                "calib/cli/describe.py",
                "    if len(args.files) != 1 or not args.out:",
                "    if not args.out:",
            ),
        ),
        (R10, *DESCRIBE_T),
    ),
    Mutation(
        "r10-describe-name-with-suffix",
        "the description's robot name from --out's file name with its .toml",
        (
            Edit(
                "calib/cli/describe.py",
                '    name = robot_name(args.name or Path(args.out).stem, "--name")',
                '    name = robot_name(args.name or Path(args.out).name, "--name")',
            ),
        ),
        (R10, *DESCRIBE_T),
    ),
    Mutation(
        "r10-describe-check-position-in-um",
        "`h4 describe --check`'s flange position printed in um as mm",
        (
            Edit(
                "calib/cli/describe.py",
                "random joints: flange position {res.position * 1e3:.3g} mm",
                "random joints: flange position {res.position * 1e6:.3g} mm",
            ),
        ),
        (R10, *DESCRIBE_T),
    ),
    Mutation(
        "r10-describe-flange-turn-refused",
        "a description whose flange frame is only turned (another convention) refused",
        (
            Edit(
                "calib/cli/describe.py",
                "        if res.first_bad is None and res.constant_flange_turn is not None:",
                "        if False:",
            ),
        ),
        DESCRIBE_T,
    ),
    Mutation(
        "r10-iso-frame-line-in-tracker",
        "`h4 iso9283` says the frame line for tracker poses and not for base poses",
        (
            Edit(
                "calib/cli/iso9283.py",
                '        frame_line(args.frame, args.data, args.params, "poses") if args.fra'
                'me != "tracker" else ""',
                '        frame_line(args.frame, args.data, args.params, "poses") if args.fra'
                'me == "tracker" else ""',
            ),
        ),
        ISO_T,
    ),
    Mutation(
        "r10-iso-same-set-up-unchecked",
        "`h4 iso9283` of cycles from another set-up not refused",
        (
            Edit(
                "calib/cli/iso9283.py",
                "        check_same_set_up(cal, data)\n",
                "        pass\n",
            ),
        ),
        ISO_T,
    ),
    Mutation(
        "r10-iso-json-notes-on-stdout",
        "`h4 iso9283 --json` prints its notes into the JSON on stdout",
        (
            Edit(
                "calib/cli/iso9283.py",
                '                print(f"h4: {line}", file=sys.stderr)',
                '                print(f"h4: {line}")',
            ),
        ),
        ISO_T,
    ),
    Mutation(
        "r10-iso-misfit-in-m",
        "`h4 iso9283 --register`'s misfit printed in m as mm",
        (
            Edit(
                "calib/cli/iso9283.py",
                "median misfit {1e3 * reg.misfit_after:.3f} mm",
                "median misfit {reg.misfit_after:.3f} mm",
            ),
        ),
        (R10, *ISO_T),
    ),
    Mutation(
        "r10-journal-backups-left",
        "a killed write's backup files are not cleaned",
        (
            Edit(
                "calib/data/group_journal.py",
                '            for suffix in ("tmp", "bak")',
                '            for suffix in ("tmp",)',
            ),
        ),
        (R10, *JOURNAL_T),
    ),
    Mutation(
        "r10-journal-rename-reversed",
        "finishing a journal renames the target onto the temporary",
        (
            Edit(
                "calib/data/group_journal.py",
                "            os.replace(tmp, target)",
                "            os.replace(target, tmp)",
            ),
        ),
        JOURNAL_T,
    ),
    Mutation(
        "r10-journal-backup-kept",
        "finishing a journal leaves the backups",
        (
            Edit(
                "calib/data/group_journal.py",
                '        if e.get("backup"):',
                "        if False:",
            ),
        ),
        (R10, *JOURNAL_T),
    ),
    Mutation(
        "r10-journal-kept",
        "a finished journal is left behind (finished again by every later run)",
        (
            Edit(
                "calib/data/group_journal.py",
                "    journal.unlink(missing_ok=True)\n    targets =",
                "    targets =",
            ),
        ),
        JOURNAL_T,
    ),
    Mutation(
        "r10-journal-keyerror-uncaught",
        "a journal without 'renames' crashes the next command",
        (
            Edit(
                "calib/data/group_journal.py",
                "    except (OSError, ValueError, KeyError, TypeError):",
                "    except (OSError, ValueError, TypeError):",
            ),
        ),
        (R10, *JOURNAL_T),
    ),
    Mutation(
        "r10-fitoptions-sigma-or",
        "FitOptions accepts sigma_rot = 0 when sigma_pos is positive",
        (
            Edit(
                "calib/fit/identify.py",
                "        if not (self.sigma_pos > 0 and self.sigma_rot > 0):",
                "        if not (self.sigma_pos > 0 or self.sigma_rot > 0):",
            ),
        ),
        (R10, *IDENT_UNIT_T),
    ),
    Mutation(
        "r10-fitoptions-rejection-unchecked",
        "an unknown rejection name accepted by FitOptions",
        (
            Edit(
                "calib/fit/identify.py",
                "        if self.rejection not in REJECTIONS:",
                "        if not self.rejection:",
            ),
        ),
        (R10, *IDENT_UNIT_T),
    ),
    Mutation(
        "r10-inputs-exact-rows-refused",
        "as many measurement rows as parameters refused",
        (
            Edit(
                "calib/fit/identify.py",
                "    if rows < len(model.parameters):",
                "    if rows <= len(model.parameters):",
            ),
        ),
        (R10, *IDENT_UNIT_T),
    ),
    Mutation(
        "r10-measurements-positions-with-orientation",
        "positions-only measurements marked as having orientation",
        (
            Edit(
                "calib/fit/identify.py",
                "        np.full(n, rotations is not None)",
                "        np.full(n, True)",
            ),
        ),
        (R10, *IDENT_UNIT_T),
    ),
    Mutation(
        "r10-tool-rotations-beta-missed",
        "the tool's beta rotations not moved last",
        (
            Edit(
                "calib/fit/identify.py",
                '        n for n in model.parameters if n.rpartition("_")[0] in ("theta", "a'
                'lpha", "beta")',
                '        n for n in model.parameters if n.rpartition("_")[0] in ("theta", "alpha")',
            ),
        ),
        (R10, *IDENT_UNIT_T),
    ),
    Mutation(
        "r10-tool-rotations-order-ignored",
        "identifiable_subset tries the tool's rotations in model order",
        (
            Edit(
                "calib/fit/identify.py",
                "    order = [n for n in names if n not in rotational] + rotational",
                "    order = list(names)",
            ),
        ),
        (R10, *IDENT_UNIT_T),
    ),
    Mutation(
        "r10-independent-rank-cap-off-by-one",
        "the rank cap keeps one parameter too many",
        (
            Edit(
                "calib/fit/identify.py",
                "        if rest > rtol and (rank is None or len(kept) < rank):",
                "        if rest > rtol and (rank is None or len(kept) <= rank):",
            ),
        ),
        (R10, *IDENT_UNIT_T),
    ),
    Mutation(
        "r10-independent-partners-smallest-first",
        "a dropped parameter's partners listed smallest share first",
        (
            Edit(
                "calib/fit/identify.py",
                "        partners = [kept[i] for i in np.argsort(-np.abs(coef)) if abs(coef["
                "i]) > 1e-3][:4]",
                "        partners = [kept[i] for i in np.argsort(np.abs(coef)) if abs(coef[i"
                "]) > 1e-3][:4]",
            ),
        ),
        (R10, *IDENT_UNIT_T),
    ),
    Mutation(
        "r10-independent-keep-in-trial-order",
        "the kept parameters in trial order, not model order",
        (
            Edit(
                "calib/fit/identify.py",
                "    keep = tuple(n for n in names if n in kept)",
                "    keep = tuple(kept)",
            ),
        ),
        (R10, *IDENT_UNIT_T),
    ),
)


def repository_files(root: Path) -> list[str]:
    out = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=root, capture_output=True, check=True,
    ).stdout.decode()  # fmt: skip
    return [f for f in out.split("\0") if f and (root / f).is_file()]


def scratch_copy(files: list[str], into: Path) -> None:
    for f in files:
        dst = into / f
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, dst)


def environment(copy: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(copy)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def run_tests(copy: Path, tests: tuple[str, ...]) -> tuple[int, str]:
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests]
    try:
        p = subprocess.run(
            cmd, cwd=copy, env=environment(copy), capture_output=True, text=True, timeout=TIMEOUT
        )
    except subprocess.TimeoutExpired:
        return -1, f"timeout after {TIMEOUT} s"
    return p.returncode, p.stdout + p.stderr


def first_failure(output: str) -> str:
    for line in output.splitlines():
        if line.startswith(("FAILED ", "ERROR ")):
            return line.split(" - ")[0]
    return ""


@dataclass
class Outcome:
    mutation: Mutation
    status: str  # KILLED, SURVIVED, STALE, ERROR
    seconds: float
    detail: str = ""


def edited(m: Mutation, root: Path) -> tuple[dict[str, str], str]:
    """The mutated text of each file the mutation edits under `root`, and "" or why the
    mutation is stale (its text not exactly once in the file). Nothing is written."""
    texts: dict[str, str] = {}
    for e in m.edits:
        path = root / e.path
        if not path.is_file():
            return {}, f"{e.path}: no such file"
        text = texts.get(e.path, path.read_text())
        count = text.count(e.old)
        if count != 1:
            return {}, f"{e.path}: the text to replace occurs {count} times: {e.old.strip()!r}"
        texts[e.path] = text.replace(e.old, e.new)
    return texts, ""


def stale_reason(m: Mutation) -> str:
    """Why the mutation no longer applies to the working tree ("" if it does)."""
    return edited(m, ROOT)[1]


def apply(m: Mutation, copy: Path) -> str:
    """Apply the edits to the copy; "" or why the mutation is stale."""
    texts, why = edited(m, copy)
    for p, text in texts.items():
        (copy / p).write_text(text)
    return why


def check(m: Mutation, files: list[str], keep: bool) -> Outcome:
    t0 = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix=f"mutate-{m.name}-"))
    try:
        scratch_copy(files, tmp)
        stale = apply(m, tmp)
        if stale:
            return Outcome(m, "STALE", time.perf_counter() - t0, stale)
        for cmd in m.after:
            argv = [sys.executable if a == PY else a for a in cmd]
            p = subprocess.run(argv, cwd=tmp, env=environment(tmp), capture_output=True, text=True)
            if p.returncode != 0:
                tail = (p.stdout + p.stderr).strip().splitlines()[-1:]
                return Outcome(m, "ERROR", time.perf_counter() - t0, f"{' '.join(cmd)}: {tail}")
        rc, out = run_tests(tmp, m.tests)
        dt = time.perf_counter() - t0
        if rc == 0:
            return Outcome(m, "SURVIVED", dt, "the tests pass on the mutated code")
        if rc == 1:
            return Outcome(m, "KILLED", dt, first_failure(out))
        last = out.strip().splitlines()[-1] if out.strip() else ""
        return Outcome(m, "ERROR", dt, f"pytest exit status {rc}: {last}")
    finally:
        if keep:
            print(f"  kept {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


def split_options(tests: tuple[str, ...]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """A mutation's pytest arguments as (test files and node ids, options): `-m EXPR`,
    `-k EXPR` and any other `-x VALUE` pair are options."""
    paths: list[str] = []
    options: list[str] = []
    i = 0
    while i < len(tests):
        if tests[i].startswith("-"):
            options += tests[i : i + 2]
            i += 2
        else:
            paths.append(tests[i])
            i += 1
    return tuple(paths), tuple(options)


def baseline_groups(selected: list[Mutation]) -> list[tuple[str, ...]]:
    """The baseline's pytest runs: one per distinct set of options (a `-k` or `-m` of one
    mutation must not narrow the others' tests), each with the union of its tests."""
    groups: dict[tuple[str, ...], list[str]] = {}
    for m in selected:
        paths, options = split_options(m.tests)
        group = groups.setdefault(options, [])
        group += [p for p in paths if p not in group]
    return [(*paths, *options) for options, paths in groups.items()]


def baseline(selected: list[Mutation], files: list[str]) -> tuple[int, str, float]:
    t0 = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix="mutate-baseline-"))
    rc, out = 0, ""
    try:
        scratch_copy(files, tmp)
        for tests in baseline_groups(selected):
            rc, out = run_tests(tmp, tests)
            if rc != 0:
                break
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return rc, out, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--list", action="store_true", help="list the mutations and exit")
    ap.add_argument(
        "--stale", action="store_true", help="only check that every mutation still applies"
    )
    ap.add_argument(
        "-k",
        dest="select",
        default="",
        help="only mutations whose name has this (or one of these, comma-separated)",
    )
    ap.add_argument("-j", dest="jobs", type=int, default=1, help="mutations run in parallel")
    ap.add_argument("--no-baseline", action="store_true", help="skip the unmutated run")
    ap.add_argument("--keep", action="store_true", help="keep the scratch copies")
    args = ap.parse_args(argv)
    wanted = [w for w in args.select.split(",") if w] or [""]
    selected = [m for m in MUTATIONS if any(w in m.name for w in wanted)]
    if args.list:
        for m in selected:
            print(f"{m.name}: {m.mistake}\n    tests: {' '.join(m.tests)}")
        return 0
    if not selected:
        print(f"mutate: no mutation matches {args.select!r}", file=sys.stderr)
        return 2
    files = repository_files(ROOT)
    if args.stale:
        stale = [(m, why) for m in selected if (why := stale_reason(m))]
        for m, why in stale:
            print(f"STALE    {m.name}: {why}")
        print(f"mutate: {len(selected) - len(stale)} of {len(selected)} mutations apply")
        return 1 if stale else 0
    print(f"mutate: {len(selected)} mutations, each in a scratch copy of {ROOT}", flush=True)
    if not args.no_baseline:
        rc, out, dt = baseline(selected, files)
        if rc != 0:
            print(f"baseline: the tests fail on the unmutated code ({dt:.0f} s):")
            print(out[-3000:])
            return 1
        print(f"baseline: the tests pass on the unmutated code ({dt:.0f} s)", flush=True)
    outcomes: list[Outcome] = []
    width = max(len(m.name) for m in selected)

    def report(i: int, o: Outcome) -> None:
        print(f"[{i + 1:2d}/{len(selected)}] {o.status:<8} {o.mutation.name:<{width}} "
              f"{o.seconds:5.1f} s  {o.detail}", flush=True)  # fmt: skip

    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        futures = [pool.submit(check, m, files, args.keep) for m in selected]
        for i, f in enumerate(futures):
            o = f.result()
            outcomes.append(o)
            report(i, o)
    counts = {
        s: sum(o.status == s for o in outcomes) for s in ("KILLED", "SURVIVED", "STALE", "ERROR")
    }
    print("mutate: " + ", ".join(f"{v} {k.lower()}" for k, v in counts.items()))
    return 0 if counts["KILLED"] == len(outcomes) else 1


if __name__ == "__main__":
    sys.exit(main())
