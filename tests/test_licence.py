"""The repository is published under Apache-2.0: the licence text, the package metadata, every
MJCF folder's README and the citation file say so."""

from __future__ import annotations

import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def test_apache_licence_everywhere_it_must_be():
    """Catches a missing or truncated LICENSE, package metadata without the licence, an MJCF
    folder added without a licence line, and a citation file that lost the paper."""
    text = (REPO / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text
    assert "END OF TERMS AND CONDITIONS" in text and "APPENDIX: How to apply" in text
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert project["license"] == "Apache-2.0" and project["license-files"] == ["LICENSE"]
    folders = [p for p in (REPO / "mjcf").iterdir() if p.is_dir()]
    assert folders
    for folder in folders:
        readme = (folder / "README.md").read_text()
        assert "Licence: Apache-2.0" in readme, folder
    cff = (REPO / "CITATION.cff").read_text()
    assert "license: Apache-2.0" in cff
    assert "doi: 10.1017/S0263574711001184" in cff and "journal: Robotica" in cff
