"""The module paths of before the layout by stage (issue 27), importable for one release.

`import calib.identify` or `from calib.compensation import compensate` still work, and give
the very module of the new path (`calib.identify is calib.fit.identify`), through one finder
on `sys.meta_path` that `calib/__init__.py` installs; no file is left at an old path. The
finder comes last, so it never hides a module that exists. New code uses the new paths (mypy
checks those only); docs/layout.md has this table with the reasons. To be removed in the
release after 0.1.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
from types import ModuleType

MOVED: dict[str, str] = {
    # calib.robot: what the robot is
    "calib.description": "calib.robot.description",
    "calib.describe": "calib.robot.describe",
    "calib.kinematics": "calib.robot.kinematics",
    "calib.four_bar": "calib.robot.four_bar",
    "calib.spatial_closure": "calib.robot.spatial_closure",
    "calib.gravity": "calib.robot.gravity",
    "calib.sampling": "calib.robot.sampling",
    "calib.transforms": "calib.robot.transforms",
    # calib.data: measurement files in, result files out
    "calib.dataset": "calib.data.dataset",
    "calib.outputs": "calib.data.outputs",
    # calib.fit: the identification and whether to believe it
    "calib.models": "calib.fit.models",
    "calib.identifiability": "calib.fit.identifiability",
    "calib.gauss_newton": "calib.fit.gauss_newton",
    "calib.normal_equations": "calib.fit.normal_equations",
    "calib.robust": "calib.fit.robust",
    "calib.identify": "calib.fit.identify",
    "calib.targets": "calib.fit.targets",
    "calib.plausibility": "calib.fit.plausibility",
    "calib.check": "calib.fit.check",
    "calib.fit_dataset": "calib.fit.fit_dataset",
    "calib.crossvalidation": "calib.fit.crossvalidation",
    "calib.evaluation": "calib.fit.evaluation",
    "calib.statistics": "calib.fit.statistics",
    # calib.design: what to measure
    "calib.selection": "calib.design.selection",
    "calib.target_selection": "calib.design.target_selection",
    # calib.use: using a calibration
    "calib.compensation": "calib.use.compensation",
    "calib.export": "calib.use.export",
    "calib.urdf": "calib.use.urdf",
    "calib.iso9283": "calib.use.iso9283",
    # calib.cli: the command line (phase 2)
    "calib.campaign": "calib.cli.campaign",
}


class _Alias(importlib.abc.Loader):
    """Loads an old name as the module of its new name (the same object, not a copy)."""

    def __init__(self, target: str) -> None:
        self.target = target
        self.own_spec: importlib.machinery.ModuleSpec | None = None

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        module = importlib.import_module(self.target)
        self.own_spec = module.__spec__
        return module

    def exec_module(self, module: ModuleType) -> None:
        # the import system has just set the module's __spec__ to the old name's: give it
        # back its own (its __name__, __file__ and __loader__ it keeps)
        module.__spec__ = self.own_spec


class _MovedFinder(importlib.abc.MetaPathFinder):
    def find_spec(
        self, fullname: str, path: object = None, target: object = None
    ) -> importlib.machinery.ModuleSpec | None:
        new = MOVED.get(fullname)
        if new is None:
            return None
        return importlib.machinery.ModuleSpec(fullname, _Alias(new))


def install() -> None:
    """Put the finder on sys.meta_path, last, once."""
    if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
        sys.meta_path.append(_MovedFinder())
