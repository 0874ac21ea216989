"""The paper's calibration models: a structure plus the list of parameters it identifies.

| name                       | alias | structure     | parameters (base and tool on)   |
|----------------------------|-------|---------------|---------------------------------|
| `serial`                   | 1     | serial chain  | 30 (Sec. 5, Model 1)            |
| `parallelogram`            | 2     | exact closure | 34 (Table II)                   |
| `serial+compliance`        | 3     | serial chain  | 30 + G1, G2, G3                 |
| `parallelogram+compliance` | 4     | exact closure | 34 + G1, G2, G3 (Eq. 23-25)     |
| `parallelogram+gravity`    | 5     | exact closure | 34 + gravity (`calib.gravity`)  |

The aliases follow Table IV's numbering; Model 5 is beyond the paper: the deflections of the
loop's joints from a static gravity model of the whole arm (wrist and payload included), its
parameters (10 for the Smart H4: `K2_mx_2`, ..., `K2p_my_6`) chosen numerically as a minimal
identifiable set of the regressor (`calib.gravity.gravity_model`). Its structure also carries
G1-G3 and every gravity candidate, so completeness checks see them; it identifies neither.
The geometric parameter lists come from the robot description (`[models]` in its TOML), so
another robot brings its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from calib.description import Robot
from calib.errors import CalibError
from calib.gravity import gravity_model
from calib.kinematics import (
    Evaluation,
    Structure,
    evaluate,
    parallelogram_structure,
    serial_structure,
)

MODELS = (
    "serial",
    "parallelogram",
    "serial+compliance",
    "parallelogram+compliance",
    "parallelogram+gravity",
)
ALIASES = {str(i + 1): name for i, name in enumerate(MODELS)}
GAINS = ("G1", "G2", "G3")


def canonical_name(name: str) -> str:
    """`"4"` -> `"parallelogram+compliance"`; raises CalibError for an unknown name."""
    name = ALIASES.get(name.strip(), name.strip())
    if name not in MODELS:
        raise CalibError(
            f"unknown model {name!r} (models: {', '.join(MODELS)}; aliases 1-{len(MODELS)})"
        )
    return name


@dataclass(frozen=True)
class Model:
    """A calibration model: what it computes with and which parameters it identifies.

    Parameter values are deviations from the nominal description, SI (m, rad; G in rad).
    """

    name: str
    structure: Structure
    parameters: tuple[str, ...]

    @property
    def robot(self) -> Robot:
        return self.structure.robot

    def errors(self, x: npt.ArrayLike) -> dict[str, float]:
        x = np.asarray(x, dtype=float)
        if x.shape != (len(self.parameters),):
            raise CalibError(
                f"model {self.name}: expected {len(self.parameters)} parameter values, "
                f"got shape {x.shape}"
            )
        return dict(zip(self.parameters, x.tolist()))

    def evaluate(
        self,
        q: npt.ArrayLike,
        x: npt.ArrayLike,
        *,
        base_T: np.ndarray | None = None,
        tool_T: np.ndarray | None = None,
        jacobian: bool = False,
    ) -> Evaluation:
        """Probe poses (N, 4, 4) and, if asked, the Jacobian (N, 6, P) in parameter order."""
        return evaluate(
            self.structure,
            q,
            self.errors(x),
            base_T=base_T,
            tool_T=tool_T,
            jacobian=self.parameters if jacobian else None,
        )


def make_model(
    name: str,
    robot: Robot,
    *,
    base: bool = True,
    tool: bool = True,
    parameters: tuple[str, ...] | None = None,
    closure: str = "planar",
) -> Model:
    """Build a model by name or alias. base/tool: identify the base (a_0, b_0, alpha_0, beta_0)
    and the tool (frame 7: theta_7, d_7) parameters; without the tool frame the chain ends at
    Table I's flange. `parameters` overrides the description's list. closure: "planar" (the
    paper's) or "spatial" (the testbed's physical loop), for the parallelogram models."""
    name = canonical_name(name)
    kind = "parallelogram" if name.startswith("parallelogram") else "serial"
    compliance = name.endswith("+compliance")
    gravity = gravity_model(robot) if name.endswith("+gravity") else None
    if kind == "parallelogram":
        if closure not in ("planar", "spatial"):
            raise CalibError(f"unknown closure {closure!r} (closures: planar, spatial)")
        structure = parallelogram_structure(
            robot,
            base=base,
            tool=tool,
            compliance=compliance or gravity is not None,
            closure="spatial" if closure == "spatial" else "planar",
            gravity=gravity,
        )
    else:
        if closure != "planar":
            raise CalibError(f"model {name} has no loop, so no {closure!r} closure")
        structure = serial_structure(robot, base=base, tool=tool, compliance=compliance)
    if parameters is None:
        names = list(robot.parameter_list(kind))
        if not base:
            names = [n for n in names if not n.endswith("_0")]
        if not tool:
            names = [n for n in names if not n.endswith(f"_{robot.tool_link.name}")]
        if compliance:
            names += list(GAINS)
        if gravity is not None:
            names += list(gravity.selected)
        parameters = tuple(names)
    unknown = [n for n in parameters if n not in structure.index()]
    if unknown:
        raise CalibError(
            f"model {name}: unknown parameter {unknown[0]!r} "
            f"(parameters: {', '.join(structure.candidates)})"
        )
    if len(set(parameters)) != len(parameters):
        raise CalibError(f"model {name}: a parameter is listed twice")
    return Model(name, structure, tuple(parameters))
