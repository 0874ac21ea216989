"""Calibrated parameters out: the identified robot as a description file, and a summary table.

`calibrated_robot` folds the identified deviations into the link values of the description
(the result is a new nominal: the same model at zero geometric error predicts like the
calibration). What a robot description cannot hold is kept beside it, in a `[calibration]`
table of the same TOML file, which `load_robot` ignores: the measurement-from-base frame (with
the identified base parameters folded in), the flange-from-probe frame, the compliance or gravity
gains, and the model's parameter list. `load_calibrated_robot` reads both back as a Calibration.

`robot_toml` writes TOML by hand (tomllib only reads): tables, arrays of tables, strings, numbers
(repr, so they read back to the same double), booleans and arrays of those.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from calib.errors import CalibError
from calib.fit.calibration import Calibration, TargetOffset
from calib.fit.identifiability import POOR_INFLATION, poorly_determined_from_covariance
from calib.fit.models import make_model
from calib.robot.description import KINDS, Link, Robot, robot_from_dict, robot_to_dict
from calib.robot.transforms import rotvec_from_matrix


def calibrated_robot(cal: Calibration) -> tuple[Robot, np.ndarray, dict[str, float]]:
    """The description with the identified deviations folded in, the base frame with the base
    parameters folded in (4x4), and the parameters a description cannot hold: compliance or
    gravity gains, and the joint-offset deviations of the joints they deflect (the deflection
    terms are referenced to the nominal offsets, so folding those would change them)."""
    robot = cal.model.robot
    s = cal.model.structure
    links = {lk.name: lk for lk in robot.links}
    tool_link = robot.tool_link
    tool_alpha = robot.tool_alpha_last
    gains: dict[str, float] = {}
    last = robot.chain[-1]
    p = robot.parallelogram

    def shifted(lk: Link, kind: str, v: float) -> Link:
        values = {k: lk.value(k) for k in KINDS}
        values[kind] += v
        return replace(lk, **values)  # type: ignore[arg-type]

    def add(name: str, kind: str, v: float) -> None:
        nonlocal tool_link
        if name == tool_link.name:
            tool_link = shifted(tool_link, kind, v)
        else:
            links[name] = shifted(links[name], kind, v)

    # the deflection terms are referenced to the nominal offsets of the joints they deflect
    # (G1 cos(q2 + theta_2 nominal)): those offsets stay nominal, their deviations kept apart
    deflected = {t.link for t in s.compliance} | set(s.gravity.links if s.gravity else ())
    sides = _serial_loop_sides(robot) if s.kind == "serial" else {}
    p_upper = None if p is None else p.upper_arm
    for name, v in cal.parameters.items():
        kind, _, link = name.rpartition("_")
        if link == "0" or kind not in KINDS or (kind == "theta" and link in deflected):
            if link != "0":
                gains[name] = v
            continue
        if link == last and kind == "alpha" and s.tool:
            tool_alpha += v  # with the tool frame, the last link's alpha is tool_alpha_last
        elif link in sides and (kind == "a" or (kind == "theta" and link != p_upper)):
            for other, k in sides[link][kind]:  # keep the loops the serial model assumes
                add(other, k, v)
        elif p is not None and s.kind == "serial" and link == p.upper_arm and kind == "theta":
            # the serial model's virtual joint angle carries -theta_upper: keep it unchanged
            add(link, kind, v)
            forearm = robot.chain[robot.chain.index(p.lever) + 1]
            add(forearm, kind, v)
        elif (
            p is not None
            and s.kind == "serial"
            and link == robot.chain[robot.chain.index(p.lever) + 1]
        ):
            add(link, kind, v)  # the virtual joint 3 is built from the forearm link
        else:
            add(link, kind, v)
    for _, upper, turned in _serial_turns(robot, s, cal.parameters) if sides else ():
        add(upper, "theta", turned)  # a levelled coupler: the serial chain turns it along
    new = replace(
        robot,
        links=tuple(links[lk.name] for lk in robot.links),
        tool_link=tool_link,
        tool_alpha_last=tool_alpha,
        title=f"{robot.title}, calibrated ({cal.model.name})",
    )
    base = cal.model.evaluate(np.array([robot.home]), cal.x, base_T=cal.base_T).frames["0"][0]
    return new, np.array(base), gains


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float | np.floating | np.integer):
        f = float(v)
        if isinstance(v, int | np.integer):
            return str(int(v))
        if math.isnan(f):
            return "nan"
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        text = repr(f)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise CalibError(f"cannot write {type(v).__name__} to TOML")


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else _toml_value(k)


def robot_toml(tables: dict[str, Any], header: str = "") -> str:
    """TOML text of top-level tables (dicts) and arrays of tables (lists of dicts)."""
    out = [("# " + line).rstrip() for line in header.splitlines()]

    def table(name: str, body: dict[str, Any], array: bool = False) -> None:
        out.append("")
        out.append(f"[[{name}]]" if array else f"[{name}]")
        subs = []
        for k, v in body.items():
            if isinstance(v, dict):
                subs.append((k, v))
            else:
                out.append(f"{_key(k)} = {_toml_value(v)}")
        for k, v in subs:
            table(f"{name}.{_key(k)}", v)

    for name, body in tables.items():
        if isinstance(body, list) and body and all(isinstance(b, dict) for b in body):
            for b in body:
                table(name, b, array=True)
        elif isinstance(body, dict):
            table(name, body)
        else:
            raise CalibError(f"top-level TOML entry {name!r} must be a table")
    return "\n".join(out) + "\n"


def _serial_loop_sides(robot: Robot) -> dict[str, dict[str, list[tuple[str, str]]]]:
    """Where a serial model's deviation of a loop link goes in the description of a robot with
    `[[loops]]` (its serial model is the chain of parallelograms, `calib.robot.double_loop.
    equivalent_serial_structure`): a length to the link and to every opposite side (upper arm
    and coupler, crank and lever), so the loops stay parallelograms; an angle offset of a
    coupler (a passive link: the closure sets its angle) to its loop's upper arm, which the
    coupler stays parallel to. Empty for other robots (their serial chain reads no loop)."""
    if not robot.has_double_loop:
        return {}
    loops: tuple[Any, ...] = (robot.loop, *robot.extra_loops)
    out: dict[str, dict[str, list[tuple[str, str]]]] = {}
    for lp in loops:
        for a, b in ((lp.upper_arm, lp.coupler), (lp.crank, lp.lever)):
            for x, y in ((a, b), (b, a)):
                entry = out.setdefault(x, {"a": [(x, "a")], "theta": [(x, "theta")]})
                entry["a"].append((y, "a"))
        out[lp.coupler]["theta"] = [(lp.upper_arm, "theta")]
    return out


def _serial_turns(
    robot: Robot, s: Any, parameters: dict[str, float]
) -> list[tuple[str, str, float]]:
    """(coupler, its loop's upper arm, angle [rad]) for each `[[loops]]` coupler on a serial
    model's chain: the serial chain places it relative to the links before it, whose angle
    offsets turn it along; the description's loop keeps it parallel to its upper arm, which
    must turn by their sum to match (the arm plane's links after link 1)."""
    names = [cl.name for cl in s.chain]
    first = names.index(robot.chain[0]) + 1
    out = []
    for lp in robot.extra_loops:
        if lp.coupler in names:
            before = names[first : names.index(lp.coupler)]
            turn = sum(parameters.get(f"theta_{n}", 0.0) for n in before)
            out.append((lp.coupler, lp.upper_arm, turn))
    return out


def calibrated_robot_toml(cal: Calibration, source: str = "") -> tuple[str, float]:
    """The TOML text of the calibrated robot and how far (m) its predictions, read back, are
    from the calibration's at 100 configurations."""
    robot, base_T, gains = calibrated_robot(cal)
    tables = robot_to_dict(robot)
    s = cal.model.structure
    tables["calibration"] = {
        "model": cal.model.name,
        "closure": s.closure_kind,
        "base": s.base,
        "tool": s.tool,
        "parameters": list(cal.model.parameters),
        "dropped": [n for n, _ in cal.dropped],
        "deviations": gains,
        "base_T": [list(map(float, row)) for row in base_T],
        "tool_T": [list(map(float, row)) for row in cal.tool_T],
        "source": source,
    }
    header = (
        f"{robot.title}: the description of `{robot.path or robot.name}` with the deviations\n"
        f"identified by model {cal.model.name} folded into its link values"
        f"{' (' + source + ')' if source else ''}.\n"
        "Usable as a new nominal: `load_robot(this file)` reads the [robot], [[links]],\n"
        "[parallelogram], [tool_frame], [limits], [home] and [models] tables as usual.\n"
        "A robot description has no base frame, no probe frame and no joint compliance, so\n"
        "[calibration] keeps them (SI, metres and radians; load_robot ignores it): base_T is the\n"
        "measurement-from-base frame with the identified base parameters folded in, tool_T the\n"
        "flange-from-probe frame, deviations the compliance (or gravity) gains and the offset\n"
        "deviations of the joints they deflect (the deflections are referenced to the nominal\n"
        "offsets, so those stay nominal above), parameters the model's list (dropped: left at\n"
        "nominal, not identifiable from the data).\n"
        "calib.use.export.load_calibrated_robot(this file) reads both back as a Calibration, "
        "which\n"
        "predicts like the calibration to rounding (checked when this file was written)."
    ) + (f"\n{CORRECTION_NOT_EXPORTED}" if cal.correction is not None else "")
    text = robot_toml(tables, header)
    back = calibration_from_toml(text, "written description")
    q = _check_configurations(cal.model.robot)
    diff = np.abs(back.predict(q)[:, :3, 3] - cal.predict_parametric(q)[:, :3, 3]).max()
    return text, float(diff)


CORRECTION_NOT_EXPORTED = (
    "NOT INCLUDED: the learned residual correction (+residual) of the calibration. It is a\n"
    "table of joint-space kernel weights, not a link value, and cannot be written to a robot\n"
    "controller or a description: this file predicts like the model's parameters alone.\n"
    "Only h4 evaluate / crossvalidate / compensate apply the correction (from PARAMS.json)."
)


def _check_configurations(robot: Robot, n: int = 100) -> np.ndarray:
    from calib.robot.sampling import random_configurations

    return random_configurations(robot, n, np.random.default_rng(0))


def calibration_from_toml(text: str, where: str = "robot description") -> Calibration:
    """A Calibration from a calibrated robot description (`calibrated_robot_toml`)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CalibError(f"{where}: not valid TOML: {exc}") from None
    robot = robot_from_dict(data, where)
    c = data.get("calibration")
    if not isinstance(c, dict):
        raise CalibError(f"{where}: no [calibration] table (not a calibrated description)")
    try:
        model = make_model(
            c["model"], robot, base=bool(c["base"]), tool=bool(c["tool"]),
            parameters=tuple(c["parameters"]), closure=str(c.get("closure", "planar")),
        )  # fmt: skip
        gains = {str(k): float(v) for k, v in c.get("deviations", {}).items()}
        x = np.array([gains.get(n, 0.0) for n in model.parameters])
        base_T = np.array(c["base_T"], dtype=float)
        tool_T = np.array(c["tool_T"], dtype=float)
    except KeyError as exc:
        raise CalibError(f"{where}: [calibration] has no {exc.args[0]!r}") from None
    if base_T.shape != (4, 4) or tool_T.shape != (4, 4):
        raise CalibError(f"{where}: [calibration] base_T and tool_T must be 4x4")
    return Calibration(
        model=model,
        x=x,
        cov=np.zeros((len(x), len(x))),
        base_T=base_T,
        tool_T=tool_T,
        iterations=0,
        converged=True,
        history=(),
        sigma_pos=0.05e-3,
        sigma_rot=math.radians(0.01),
        variance_factor=1.0,
        n_poses=0,
    )


def load_calibrated_robot(path: str | Path) -> Calibration:
    path = Path(path)
    if not path.is_file():
        raise CalibError(f"{path}: no such file")
    return calibration_from_toml(path.read_text(), str(path))


def _unit(name: str) -> tuple[float, str]:
    """Scale and unit for showing a parameter in human units: mm for lengths, degrees else."""
    kind = name.rpartition("_")[0]
    if kind in ("a", "b", "d"):
        return 1e3, "mm"
    return math.degrees(1.0), "deg"


def _poorly_determined(cal: Calibration) -> list[tuple[str, float, tuple[str, ...]]]:
    """The combinations the data alone determine poorly: PARAMS.json's coverage (the data's
    own covariance, without the prior), else from the calibration's covariance."""
    entry = (cal.extra.get("coverage") or {}).get("poorly_determined")
    if entry is not None:
        return [(p["parameter"], p["inflation"], tuple(p["with"])) for p in entry]
    return list(poorly_determined_from_covariance(cal.cov, tuple(cal.parameters)))


def summary_markdown(cal: Calibration, title: str = "") -> str:
    """The parameter table (nominal, identified deviation, std in mm / degrees), the dropped
    parameters and the rejected poses, as markdown."""
    lines = [f"# {title or 'Calibration: ' + cal.model.name}", ""]
    status = "converged" if cal.converged else "did NOT converge"
    last = cal.history[-1] if cal.history else None
    # reflectors only: no orientation was measured, and an "rms orientation 0" would say it fit
    reflectors = bool(cal.targets) and not any(t.orientation for t in cal.targets)
    rows = f"{cal.n_poses} poses"
    if cal.targets:
        rows = f"{cal.n_poses} rows ({len(cal.targets)} targets)"
    residual = ""
    if last:
        residual = f"; residual mean {last.mean_position * 1e3:.4f} mm" + (
            ", no orientation measured"
            if reflectors
            else f", rms orientation {math.degrees(last.rms_orientation):.5f} deg"
        )
    lines.append(
        f"Model `{cal.model.name}` ({len(cal.x)} parameters) on {rows}, {status} in "
        f"{cal.iterations} iterations{residual}"
        f"; a-posteriori variance factor {cal.variance_factor:.3g}."
    )
    if cal.correction is not None:
        lines += ["", correction_markdown(cal.correction)]
    lines += [
        "",
        "Deviations from the nominal description; std from the covariance (scaled by the",
        "variance factor). Lengths in mm, angles in degrees, compliance gains in degrees.",
        "",
        "| parameter | nominal | identified deviation | std | unit |",
        "|---|---:|---:|---:|---|",
    ]
    std = cal.std
    for name, v in cal.parameters.items():
        k, unit = _unit(name)
        nominal = cal.model.structure.nominal_value(name) * k
        lines.append(f"| `{name}` | {nominal:.4f} | {v * k:+.4f} | {std[name] * k:.4f} | {unit} |")
    poor = _poorly_determined(cal)
    if poor:
        lines += [
            "",
            f"Poorly determined by the data (std over {POOR_INFLATION:g}x what the parameter "
            "would have alone; the parameters it moves with): their values are held by the "
            "others being right (and by the prior, where on), not by the data.",
            "",
        ]
        lines += [f"- `{n}`: {f:.3g}x" + (f", with {', '.join(w)}" if w else "")
                  for n, f, w in poor]  # fmt: skip
    if cal.dropped:
        lines += ["", "Dropped (left at nominal: the data cannot identify them):", ""]
        lines += [f"- `{n}`: {why}" for n, why in cal.dropped]
    if cal.robust is not None:
        rej = cal.robust.rejected
        lines += [
            "",
            f"Outlier rejection: {len(rej)} pose(s) rejected"
            + (":" if rej else " (threshold from the measurement std).")
            + "",
        ]
        if rej:
            lines += [
                "",
                "| row | pose_id | position residual [mm] | orientation residual [deg] |",
                "|---|---|---:|---:|",
            ]
            for r in rej:
                o = "" if r.orientation_deg is None else f"{r.orientation_deg:.4f}"
                lines.append(
                    f"| {r.row if r.row is not None else r.index} | {r.pose_id or ''} | "
                    f"{r.position_mm:.3f} | {o} |"
                )
    else:
        lines += ["", "Outlier rejection: off."]
    return "\n".join(lines) + "\n"


def correction_markdown(c: Any) -> str:
    """The summary's paragraph on a learned residual correction."""
    if not c.active:
        return (
            "Residual correction (`+residual`): **none**. The inner leave-one-configuration-out "
            "found no length scale and regularisation that lowers the held-out error: "
            "predictions are the model's alone."
        )
    return (
        f"Residual correction (`+residual`): kernel ridge regression in joint space, length "
        f"scale {c.length:g} rad, regularisation {c.rho:.3g}, from {len(c.centres)} "
        "configurations (chosen by leave-one-configuration-out inside the calibration rows); "
        "zero beyond 3 length scales from every calibration configuration. "
        "It **cannot be written to a controller** (exports carry the parameters alone)."
    )


def targets_markdown(targets: tuple[TargetOffset, ...] | list[TargetOffset]) -> str:
    """The measured targets as a markdown table: each offset [mm] in the probe frame with its
    std, and each extra 6-DoF probe's rotation in the probe frame as a rotation vector [deg]
    with its std about the probe frame's axes [deg]; "" for no targets."""
    if not targets:
        return ""

    def mm(v: np.ndarray) -> str:
        return ", ".join(f"{1e3 * c:.4f}" for c in v)

    def deg(v: np.ndarray) -> str:
        return ", ".join(f"{math.degrees(c):.5f}" for c in v)

    lines = [
        "| target | offset x, y, z [mm] (probe frame) | std [mm] "
        "| rotation vector x, y, z [deg] (probe frame) | rotation std [deg] |",
        "|---|---|---|---|---|",
    ]
    for t in targets:
        if t.rotation is not None:
            std = np.zeros(3) if t.rotation_std is None else t.rotation_std
            rotation = f"{deg(rotvec_from_matrix(t.rotation))} | {deg(std)}"
        elif t.orientation:
            rotation = "the probe frame | "
        else:
            rotation = "(a reflector: position only) | "
        lines.append(f"| {t.name} | {mm(t.offset)} | {mm(t.std)} | {rotation} |")
    return "\n".join(lines) + "\n"


def link_of(robot: Robot, name: str) -> Link:
    return robot.link(name)


# ---------------------------------------------------------------------------------------------
# Controller table and URDF (issue 15): the calibrated description in other programs' terms.

TABLE_COLUMNS = (
    "link",
    "joint",
    "zero_offset_deg",
    "zero_offset_std_deg",
    "d_mm",
    "d_std_mm",
    "a_mm",
    "a_std_mm",
    "alpha_deg",
    "alpha_std_deg",
    "beta_deg",
    "beta_std_deg",
)
_TABLE_KINDS = (("theta", math.degrees(1.0)), ("d", 1e3), ("a", 1e3), ("alpha", math.degrees(1.0)),
                ("beta", math.degrees(1.0)))  # fmt: skip


def parameter_table(cal: Calibration) -> list[dict[str, str]]:
    """Per link of the calibrated description (`calibrated_robot`): its joint variable, zero
    offset (theta), lengths d, a [mm] and twists alpha, beta [deg], each with the std of the
    identified deviation (empty: not identified, the nominal value). The loop's upper arm after
    the chain's first link, the links off the chain (a palletizer's loops) after the chain's
    links; the tool frame last (link `tool`)."""
    robot, _, _ = calibrated_robot(cal)
    std = cal.std
    links = list(robot.chain_links(tool=True))
    if robot.parallelogram is not None:
        links.insert(1, robot.link(robot.parallelogram.upper_arm))
    listed = {lk.name for lk in links}  # with [[loops]]: the loops' other links before the tool
    links[-1:-1] = [lk for lk in robot.links if lk.name not in listed]
    rows = []
    for lk in links:
        name = "tool" if lk.name == robot.tool_link.name else lk.name
        row = {"link": name, "joint": lk.variable or lk.joint}
        for (kind, k), col in zip(_TABLE_KINDS, TABLE_COLUMNS[2::2], strict=True):
            row[col] = f"{lk.value(kind) * k:.6f}"
            s = std.get(f"{kind}_{lk.name}")
            row[col.replace("_deg", "_std_deg").replace("_mm", "_std_mm")] = (
                "" if s is None else f"{s * k:.6f}"
            )
        rows.append(row)
    return rows


def parameter_table_csv(cal: Calibration) -> str:
    rows = parameter_table(cal)
    return "\n".join([",".join(TABLE_COLUMNS), *(",".join(r[c] for c in TABLE_COLUMNS)
                                                 for r in rows)]) + "\n"  # fmt: skip


def parameter_table_markdown(cal: Calibration) -> str:
    """The same table in Markdown, with the base and probe frames and what is not a link."""
    robot, base, gains = calibrated_robot(cal)
    lines = [
        f"# {robot.title}: parameters for the controller",
        "",
        "Per link T = Rz(zero offset + joint) Tz(d) Tx(a) Rx(alpha) Ry(beta); values are the "
        "nominal description plus the identified deviation; std of the deviation (empty: not "
        "identified).",
        "",
        "| " + " | ".join(TABLE_COLUMNS) + " |",
        "|" + "---|" * len(TABLE_COLUMNS),
    ]
    lines += ["| " + " | ".join(r[c] for c in TABLE_COLUMNS) + " |" for r in parameter_table(cal)]
    lines += _loops_lines(robot)
    lines += ["", "| frame | x [mm] | y [mm] | z [mm] | roll [deg] | pitch [deg] | yaw [deg] |",
              "|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, T in (("measurement from base", base), ("flange from probe", cal.tool_T)):
        from calib.robot.transforms import rpy_from_matrix

        rpy = np.degrees(rpy_from_matrix(T[:3, :3]))
        xyz = 1e3 * T[:3, 3]
        lines.append(f"| {name} | " + " | ".join(f"{v:.6f}" for v in [*xyz, *rpy]) + " |")
    if gains:
        lines += ["", "Not link values: the compliance or gravity gains, and the deviations of "
                  "the deflected joints' zero offsets (the deflection is referenced to the "
                  "nominal offset in the table: the joint's zero offset is the table's plus "
                  "its deviation here):", ""]  # fmt: skip
        lines += [f"- `{n}` = {_gain_text(n, v)}" for n, v in gains.items()]
    return "\n".join(lines) + "\n"


def _gain_text(name: str, value: float) -> str:
    """A gain or offset deviation of the table's list in degrees: every one is an angle [rad]
    but a gravity gain of a mass at a frame's origin (`K{joint}_m_{frame}`), rad per metre."""
    per_metre = name.startswith("K") and name.split("_")[1:2] == ["m"]
    return f"{math.degrees(value):.6g} deg" + ("/m" if per_metre else "")


def _loops_lines(robot: Robot) -> list[str]:
    """The table's note on a robot with `[[loops]]`: its loops, so the links read as one tree."""
    if not robot.has_double_loop:
        return []
    loops: list[tuple[str, Any]] = [("parallelogram", robot.loop)]
    loops += [(lp.name, lp) for lp in robot.extra_loops]
    text = "; ".join(
        f"{n}: {lp.upper_arm}, {lp.crank}, {lp.coupler}, {lp.lever}" for n, lp in loops
    )
    note = "A passive link's angle is its loop's closure (its zero offset is not used)."
    return ["", f"Loops (upper arm, crank, coupler, lever; closed in this order): {text}. {note}"]


# ---------------------------------------------------------------------------------------------
# The serial model as what it is: a plain chain whose joints are the model's chain angles.


@dataclass(frozen=True)
class ChainJoint:
    """A joint of an exported serial chain: `joint_<link>` turns link `link` by
    `coeffs . q` [rad], q the controller's joints (the joint map's offset and the link's theta
    are in the link's constant part)."""

    link: str
    coeffs: tuple[float, ...]

    @property
    def name(self) -> str:
        return f"joint_{self.link}"

    def value(self, q: np.ndarray) -> np.ndarray:
        """(N,) joint value [rad] at controller joints q (N, n)."""
        return np.atleast_2d(q) @ np.asarray(self.coeffs)

    def rule(self, joints: tuple[str, ...]) -> str:
        """`+1*q2p -1*q2`: the value as terms coefficient*joint (repr digits), the joint map
        written where a reader (or a test) can take it back."""
        return " ".join(f"{c:+.17g}*{j}" for c, j in zip(self.coeffs, joints, strict=True) if c)

    def single(self) -> tuple[int, float] | None:
        """(controller joint index, coefficient) when the value is one joint times a factor."""
        nz = [(i, c) for i, c in enumerate(self.coeffs) if c]
        return nz[0] if len(nz) == 1 else None


@dataclass(frozen=True)
class SerialChain:
    """A calibration's serial model as a plain chain (`serial_chain`): `robot` a description
    without a loop whose joint variables are the chain joints' names (identity maps), `joints`
    how the controller's joints drive them, `base` the measurement-from-base frame and `gains`
    what a description cannot hold (as `calibrated_robot`)."""

    robot: Robot
    joints: tuple[ChainJoint, ...]
    base: np.ndarray
    gains: dict[str, float]
    controller: tuple[str, ...]  # the controller's joint names (the rules' variables)

    def values(self, q: np.ndarray) -> np.ndarray:
        """(N, len(joints)) chain joint values [rad] at controller joints q (N, n)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        return q @ np.array([j.coeffs for j in self.joints]).T


def serial_chain(cal: Calibration) -> SerialChain:
    """The calibrated serial model's chain (`calib.robot.structure.serial_structure` of the
    calibrated description): for a loop robot the upper arm then the model's virtual joint
    (driven by a combination of the controller's joints, e.g. crank minus upper arm), for a
    plain arm its own chain with the joint map folded in. Each actuated link keeps its name
    and gets the variable `joint_<link>`; the joint map's offset goes into its theta. Limits:
    the range of the joint's combination over the controller's limits (interval arithmetic)."""
    from calib.robot.double_loop import equivalent_serial_structure
    from calib.robot.structure import serial_structure

    if cal.model.structure.kind != "serial":
        raise CalibError(f"model {cal.model.name} is not a serial model")
    robot, base, gains = calibrated_robot(cal)
    chain_of = equivalent_serial_structure if robot.has_double_loop else serial_structure
    s = chain_of(robot, base=False, tool=True)
    *body, tool = s.chain
    lo, hi = robot.lower, robot.upper
    links, joints, limits = [], [], []
    for cl in body:
        lk = robot.link(cl.name)  # the chain's own values (the last link: its own alpha)
        alpha = lk.alpha if cl is body[-1] else cl.link.alpha
        if cl.source != "actuated":
            links.append(replace(cl.link, alpha=alpha))
            continue
        j = ChainJoint(cl.name, tuple(float(c) for c in cl.coeffs))
        joints.append(j)
        c = np.asarray(j.coeffs)
        limits.append(
            (float(np.minimum(c * lo, c * hi).sum()), float(np.maximum(c * lo, c * hi).sum()))
        )
        links.append(
            replace(cl.link, theta=cl.link.theta + cl.offset, alpha=alpha, variable=j.name)
        )
    names = tuple(j.name for j in joints)
    home = tuple(float(v) for v in np.array([j.coeffs for j in joints]) @ np.asarray(robot.home))
    chain_robot = replace(
        robot,
        joints=names,
        links=tuple(links),
        chain=tuple(lk.name for lk in links),
        parallelogram=None,
        extra_loops=(),
        tool_link=tool.link,
        tool_alpha_last=body[-1].link.alpha,
        limits=tuple(limits),
        home=home,
        model_parameters=(),
        joint_map=(),
        testbed_json="",
        title=f"{robot.title} (serial chain of model {cal.model.name})",
    )
    return SerialChain(chain_robot, tuple(joints), base, gains, robot.joints)


def joint_map_lines(chain: SerialChain, note: dict[str, str] | None = None) -> list[str]:
    """Header lines stating the joint map: `joint_<link> = +1*q2p -1*q2` per chain joint, a
    note after the joints `note` names."""
    note = note or {}
    return [
        f"    {j.name} = {j.rule(chain.controller)}"
        + (f"   ({note[j.name]})" if j.name in note else "")
        for j in chain.joints
    ]
