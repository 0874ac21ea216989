"""Expand a ROS-Industrial robot macro (`*_macro.xacro`) into a plain kinematic URDF.

    git -C FANUC_EXPERIMENTAL show HEAD:fanuc_r2000ic_support/urdf/r2000ic165f_macro.xacro \
        > r2000ic165f_macro.xacro
    python scripts/expand_xacro.py r2000ic165f_macro.xacro --name fanuc_r2000ic165f \
        --out r2000ic165f.urdf

Enough of xacro for the ROS-I support packages' one-macro files, without ROS: the body of the
(only) `xacro:macro` is instantiated with `prefix` empty, each `${EXPR}` is evaluated as a
Python expression over `pi` and `radians` (what those files use), and every other `xacro:`
element (includes, material macros) is dropped with the links' visual and collision geometry
(`h4 describe` reads only links, joints, origins, axes and limits). Anything else (a macro
call, `xacro:if`, a property) is refused in one line naming the element: use the real xacro
(`pip install xacro`) for such files.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import xml.etree.ElementTree as ET

# the namespaces xacro itself accepts (ROS-I files use all three)
XACRO_NAMESPACES = (
    "http://wiki.ros.org/xacro",
    "http://ros.org/wiki/xacro",
    "http://www.ros.org/wiki/xacro",
)
KEEP = {"link", "joint", "parent", "child", "origin", "axis", "limit", "mimic"}
EXPR = re.compile(r"\$\{([^}]*)\}")


class XacroError(ValueError):
    """What this small expander cannot expand, with the element's tag."""

    def __init__(self, element: str, message: str) -> None:
        super().__init__(f"{element}: {message}")
        self.element = element


def substitute(text: str, prefix: str = "") -> str:
    """`text` with `${prefix}` replaced and every other `${EXPR}` evaluated (pi, radians)."""

    def value(match: re.Match[str]) -> str:
        expr = match.group(1).strip()
        if expr == "prefix":
            return prefix
        names = {"pi": math.pi, "radians": math.radians, "__builtins__": {}}
        try:
            return repr(float(eval(expr, names)))  # only pi and radians, no builtins
        except Exception as exc:
            raise XacroError("${" + expr + "}", f"cannot evaluate ({exc})") from None

    return EXPR.sub(value, text)


def expand(source: str, name: str) -> str:
    """The plain URDF text of the one macro in `source`."""
    root = ET.fromstring(source)
    macros = [el for el in root if _xacro_tag(el) == "macro"]
    if len(macros) != 1:
        raise XacroError("xacro:macro", f"expected exactly one, found {len(macros)}")
    robot = ET.Element("robot", {"name": name})
    for child in macros[0]:
        tag = _xacro_tag(child)
        if tag is not None:
            if tag in ("include",) or tag.startswith("material"):
                continue
            raise XacroError(f"xacro:{tag}", "not supported by this expander")
        if child.tag not in ("link", "joint"):
            raise XacroError(child.tag, "not a link or joint")
        robot.append(_kinematic(child))
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def _xacro_tag(element: ET.Element) -> str | None:
    """The local name of an element in one of xacro's namespaces (macro, include, ...), else
    None."""
    namespace, _, local = (
        element.tag[1:].partition("}") if element.tag.startswith("{") else ("", "", "")
    )
    return local if namespace in XACRO_NAMESPACES else None


def _kinematic(element: ET.Element) -> ET.Element:
    """A copy of a link or joint with only the kinematic sub-elements, expressions evaluated."""
    out = ET.Element(element.tag, {k: substitute(v) for k, v in element.attrib.items()})
    if element.tag == "joint":
        for sub in element:
            if sub.tag in KEEP:
                out.append(ET.Element(sub.tag, {k: substitute(v) for k, v in sub.attrib.items()}))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("macro", help="a *_macro.xacro file of one xacro:macro")
    ap.add_argument("--name", required=True, help="the robot name of the URDF")
    ap.add_argument("--out", required=True, help="the URDF to write (not the input)")
    args = ap.parse_args()
    if args.out == args.macro:
        print(f"expand_xacro: {args.out}: would replace its own input", file=sys.stderr)
        return 2
    try:
        with open(args.macro, encoding="utf-8") as f:
            text = expand(f.read(), args.name)
    except (OSError, ET.ParseError, XacroError) as exc:
        print(f"expand_xacro: {args.macro}: {exc}", file=sys.stderr)
        return 2
    with open(args.out, "w", encoding="utf-8") as f:
        f.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
