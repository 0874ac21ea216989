"""The models of a robot with loops beyond the parallelogram (a palletizer, issue 28).

| name                       | structure                                   | parameters          |
|----------------------------|---------------------------------------------|---------------------|
| `serial`                   | the equivalent 5-row chain (coupled row)    | derived             |
| `parallelogram`            | every loop closed exactly in the plane      | derived             |
| `serial+compliance`        | the chain, G1-G3 as for the Smart H4        | derived + 3         |
| `parallelogram+compliance` | the loops, the paper's G1-G3 (Eq. 22)       | derived + 3         |
| `parallelogram+gravity`    | the loops, G1-G4: a levelled arm's statics  | derived + 4         |

`parallelogram` keeps its name (and alias 2) so that every experiment and command that takes
the loop model by name takes the palletizer's double loop. The parameter lists are derived
from the Jacobian of every candidate at random configurations (`calib.fit.models`'
`derive_from_jacobian`, the paper's naming preferred), since a flange that the loops keep
horizontal leaves directions no 4-axis pose set can see (docs/palletizers.md).
"""

from __future__ import annotations

from calib.fit.preference import preference_order
from calib.robot.description import Robot
from calib.robot.double_loop import DoubleLoopStructure, double_loop_structure

GAINS_BY_MODEL = {"compliance": ("G1", "G2", "G3"), "gravity": ("G1", "G2", "G3", "G4")}


def structure_for(
    base_name: str, robot: Robot, *, base: bool = True, tool: bool = True
) -> DoubleLoopStructure:
    """The double-loop structure of model `base_name` (one of the parallelogram models)."""
    gains = len(GAINS_BY_MODEL.get(base_name.partition("+")[2], ()))
    return double_loop_structure(robot, base=base, tool=tool, compliance=gains)


def preference(s: DoubleLoopStructure) -> list[str]:
    """Every candidate, the paper's naming first: per link theta, d, a, alpha (beta for d
    where the link's axes are parallel); no theta for a passive link; only the length of a
    loop's lever (rigid with what follows it, whose link carries its tilts); the base's a, b,
    alpha, beta; the tool frame's theta, d."""
    return preference_order(
        s.all_links(),
        s.keys,
        first=[f"{k}_0" for k in ("a", "b", "alpha", "beta")] if s.base else [],
        tool=s.robot.tool_link.name if s.tool else None,
        levers={lp.lever for lp in s.loops},
        candidates=s.candidates,
        index=s.index(),
    )
