"""requirements.lock is what a fresh clone installs (Makefile): it must pin every dependency that
pyproject.toml names, at a version inside pyproject's range, and the environment the tests run
in must be the locked one (a Makefile that installed from pyproject's open ranges would fail)."""

from __future__ import annotations

import re
import tomllib
from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parent.parent


def _locked() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "requirements.lock").read_text().splitlines():
        m = re.match(r"^([A-Za-z0-9._-]+)==([^\s;\\]+)", line)
        if m:
            pins[canonicalize_name(m.group(1))] = m.group(2)
    return pins


def _named() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = list(project["dependencies"])
    for extra in project["optional-dependencies"].values():
        reqs += extra
    return [Requirement(r) for r in reqs]


def test_lock_pins_every_dependency_of_pyproject_within_its_range():
    pins = _locked()
    named = _named()
    assert len(named) > 10  # runtime, test, docs and dev tools
    for req in named:
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} is named in pyproject.toml but not pinned in the lock"
        assert req.specifier.contains(pins[name], prereleases=True), (
            f"{req.name}=={pins[name]} in the lock is outside pyproject's {req.specifier}"
        )


def test_the_environment_is_the_locked_one():
    """Every locked package is installed at exactly its locked version."""
    pins = _locked()
    assert {"numpy", "scipy", "mujoco", "mypy", "ruff", "pip"} <= set(pins)
    wrong = {}
    for name, version in pins.items():
        try:
            have = metadata.version(name)
        except metadata.PackageNotFoundError:
            have = "missing"
        if have != version:
            wrong[name] = (version, have)
    assert not wrong, f"installed versions differ from requirements.lock: {wrong}"


def test_lock_names_no_index_or_local_path():
    """The lock must resolve on any machine: no index URL, find-links folder or file path."""
    text = (ROOT / "requirements.lock").read_text()
    assert "--index-url" not in text and "--find-links" not in text
    assert "file://" not in text and "@ /" not in text
