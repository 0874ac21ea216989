"""testbed: the true robot in MuJoCo, a simulated laser tracker, experiments, and the gymnasium
environment `H4Calibration-v0` (registered by `import testbed`; MuJoCo loads only when it is
made).

`import testbed` does not import gymnasium (with numpy it is a third of a second, which every
`h4` command would pay: the `h4` plugin is testbed.cli, issue 29): the environment is
registered at once if gymnasium is already imported, and otherwise the moment it is, by a
finder on `sys.meta_path` that runs gymnasium's own import and then registers. Either order
of `import gymnasium` and `import testbed` gives `gymnasium.make("H4Calibration-v0")`.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import sys
from types import ModuleType

ENV_ID = "H4Calibration-v0"


def _register(gymnasium: ModuleType) -> None:
    # max_episode_steps: testbed.env.DEFAULT_BUDGET (not imported here, to keep MuJoCo unloaded)
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID, entry_point="testbed.env:H4CalibrationEnv", max_episode_steps=30
        )


class _RegisteringLoader(importlib.abc.Loader):
    """gymnasium's own loader, then the registration."""

    def __init__(self, loader: importlib.abc.Loader) -> None:
        self.loader = loader

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        return self.loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        self.loader.exec_module(module)
        _register(module)


class _GymnasiumFinder(importlib.abc.MetaPathFinder):
    """Finds gymnasium as the rest of sys.meta_path would, and wraps its loader (once)."""

    def find_spec(
        self, fullname: str, path: object = None, target: object = None
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname != "gymnasium":
            return None
        sys.meta_path.remove(self)  # one registration; and no recursion into this finder
        spec = importlib.machinery.PathFinder.find_spec(fullname)
        if spec is None or spec.loader is None:
            return spec
        spec.loader = _RegisteringLoader(spec.loader)
        return spec


if isinstance(sys.modules.get("gymnasium"), ModuleType):
    _register(sys.modules["gymnasium"])
elif not any(isinstance(f, _GymnasiumFinder) for f in sys.meta_path):
    sys.meta_path.insert(0, _GymnasiumFinder())
