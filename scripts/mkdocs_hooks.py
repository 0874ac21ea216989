"""MkDocs hooks of the documentation site (mkdocs.yml `hooks:`).

`on_config`: every Markdown page of docs/ that mkdocs.yml's nav does not list is added to the
nav under "More pages", titled by its first heading, so a page another branch adds to docs/
is on the site as soon as it lands (and `mkdocs build --strict` does not fail on it); listing it
in the nav gives it its place.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

MORE = "More pages"


def listed(nav: Any) -> set[str]:
    """The page paths a nav (mkdocs.yml's list of titles and paths, nested) names."""
    out: set[str] = set()
    if isinstance(nav, str):
        out.add(nav)
    elif isinstance(nav, list):
        for item in nav:
            out |= listed(item)
    elif isinstance(nav, dict):
        for value in nav.values():
            out |= listed(value)
    return out


def title(path: Path) -> str:
    """A page's first Markdown heading, else its file name."""
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("# "):
            return line[2:].strip()
    return path.stem.replace("-", " ")


def missing_pages(docs: Path, nav: Any) -> list[dict[str, str]]:
    """{title: path} for each page of `docs` that `nav` leaves out, in path order."""
    named = listed(nav)
    pages = sorted(p.relative_to(docs).as_posix() for p in docs.rglob("*.md"))
    return [{title(docs / p): p} for p in pages if p not in named]


def on_config(config: Any) -> Any:
    nav = config.get("nav")
    if nav is None:  # mkdocs lists every page itself
        return config
    more = missing_pages(Path(config["docs_dir"]), nav)
    if more:
        config["nav"] = [*nav, {MORE: more}]
    return config
