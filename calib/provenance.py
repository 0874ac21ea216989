"""Which code made a result, so that it can be reproduced later: the h4 version, the git commit
when run from a checkout, and the versions of Python and the numerical libraries.

PARAMS.json (`h4 calibrate`) and each run folder's config.json and results.json record them;
`h4 --version` prints them. Versions are read from the installed packages' metadata, so nothing
here imports MuJoCo.
"""

from __future__ import annotations

import platform
import subprocess
from importlib import metadata
from pathlib import Path

DISTRIBUTION = "h4-calib"
LIBRARIES = ("numpy", "scipy", "mujoco", "rerun-sdk", "gymnasium")
CHECKOUT = Path(__file__).resolve().parent.parent  # the repository, when installed editable


def h4_version() -> str:
    """The installed h4-calib version ("unknown" when the package is not installed)."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "unknown"


def git_commit(root: Path = CHECKOUT) -> str | None:
    """The commit of the checkout the code runs from, with "-dirty" when files differ from it;
    None outside a git checkout (an installed wheel)."""
    if not (root / ".git").exists():
        return None
    try:
        head = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
        )
        if head.returncode != 0 or not head.stdout.strip():
            return None
        status = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("-dirty" if status.stdout.strip() else "")


def versions() -> dict[str, str]:
    """h4-calib, Python and each library of LIBRARIES that is installed -> its version."""
    out = {DISTRIBUTION: h4_version(), "python": platform.python_version()}
    for pkg in LIBRARIES:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


def version_text() -> str:
    """What `h4 --version` prints: the version, the commit, the libraries."""
    commit = git_commit()
    where = f" (git {commit}, checkout {CHECKOUT})" if commit else ""
    libs = ", ".join(f"{k} {v}" for k, v in versions().items() if k != DISTRIBUTION)
    return f"h4 {h4_version()}{where}\n{libs}"
