"""Checks of a description's `[[loops]]` (the loops closed after `[parallelogram]`): each a
one-line DescriptionError naming the file, the loop's table and the key."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from calib.errors import DescriptionError

if TYPE_CHECKING:
    from calib.robot.description import Link, Parallelogram

ROLES = ("upper_arm", "crank", "coupler", "lever")
LOOP_KEYS = ("name", *ROLES, "singularity_margin_deg")


@dataclass(frozen=True)
class Loop:
    """A further planar loop (`[[loops]]`, closed after `[parallelogram]`, in order): the end
    of `lever` meets the end of `upper_arm`; `coupler` hangs from the end of `crank`, `lever`
    from the end of `coupler`; `upper_arm` and `crank` start on one axis (parallel to the
    first loop's), which earlier closures may be what puts them there
    (`calib.robot.double_loop`)."""

    name: str
    upper_arm: str
    crank: str
    coupler: str
    lever: str
    singularity_margin: float  # [rad]: |sin(psi_upper - psi_crank)| below sin(margin) refused


def loops_to_dict(loops: tuple[Loop, ...]) -> list[dict[str, Any]]:
    """The `[[loops]]` tables of `loops` (degrees at the edge)."""
    return [
        {"name": lp.name, **{r: getattr(lp, r) for r in ROLES},
         "singularity_margin_deg": math.degrees(lp.singularity_margin)}
        for lp in loops
    ]  # fmt: skip


def _error(where: str, table: str, key: str | None, text: str) -> DescriptionError:
    head = f"{where}: {table}" + (f" {key}" if key else "")
    return DescriptionError(f"{head}: {text}", path=where, table=table, key=key)


def check_loops(
    tables: Any,
    links: tuple[Link, ...],
    chain: tuple[str, ...],
    para: Parallelogram | None,
    where: str,
) -> tuple[Loop, ...]:
    """The `[[loops]]` of a description as Loop records, in closing order, or a one-line
    DescriptionError: a loop needs `[parallelogram]` before it; its four links are described,
    its coupler and lever passive and in no other loop; an off-chain crank or upper arm (other
    than the parallelogram's) names its `parent`; every passive link is closed by a loop."""
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise _error(where, "[[loops]]", None, "must be an array of tables [[loops]]")
    if para is None:
        raise _error(where, "[[loops]]", None, "further loops need a [parallelogram] first")
    by_name = {lk.name: lk for lk in links}
    closed = {para.coupler, para.lever}
    out: list[Loop] = []
    for i, t in enumerate(tables):
        table = f"[[loops]] {i} ({t.get('name', '?')})"
        unknown = sorted(set(t) - set(LOOP_KEYS))
        if unknown:
            raise _error(where, table, unknown[0], f"unknown key (keys: {', '.join(LOOP_KEYS)})")
        for key in ("name", *ROLES):
            if not isinstance(t.get(key), str) or not t[key]:
                raise _error(where, table, key, "missing (a link name)")
        for key in ROLES:
            if t[key] not in by_name:
                raise _error(where, table, key, f"link {t[key]!r} is not described in [[links]]")
        for key in ("coupler", "lever"):
            name = t[key]
            if by_name[name].joint != "passive":
                raise _error(where, table, key, f"link {name!r} must be passive")
            if name in closed:
                raise _error(where, table, key, f"link {name!r} is closed by another loop")
            closed.add(name)
        for key in ("upper_arm", "crank"):
            name = t[key]
            if by_name[name].joint == "passive":
                raise _error(where, table, key, f"link {name!r} must not be passive")
            off = name not in chain and name != para.upper_arm
            if off and by_name[name].parent is None:
                raise _error(
                    where, table, key, f"link {name!r} is off [robot] chain: give it a parent"
                )
        margin = t.get("singularity_margin_deg", 5.0)
        if isinstance(margin, bool) or not isinstance(margin, int | float) or not 0 <= margin < 90:
            raise _error(
                where, table, "singularity_margin_deg", f"must be in [0, 90), got {margin!r}"
            )
        out.append(Loop(str(t["name"]), t["upper_arm"], t["crank"], t["coupler"], t["lever"],
                        math.radians(margin)))  # fmt: skip
    for lk in links:
        if lk.joint == "passive" and lk.name not in closed:
            raise _error(where, "[[links]]", repr(lk.name), "a passive link no loop closes")
        if lk.parent is not None:
            if lk.name in chain:
                raise _error(
                    where, "[[links]]", f"{lk.name!r} parent", "a chain link has its place"
                )
            if lk.parent not in by_name:
                raise _error(where, "[[links]]", f"{lk.name!r} parent",
                             f"link {lk.parent!r} is not described")  # fmt: skip
    return tuple(out)
