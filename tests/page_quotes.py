"""What a documentation page quotes of a command's output, and whether the command printed it.

A page's shell block (```` ``` ```` with no language, or sh/bash/console) shows a command and,
under it, what it prints: lines starting with `#` (the comment sign and the spaces after it
dropped), or lines without it that are not commands (a table printed as it is). The quote is
the command's output verbatim, with `...` where lines or parts of a line are left out; a quote
may wrap a long output line over several page lines. `quoted_in` checks it: the quote's
whitespace runs match any whitespace run (a wrapped line, the output's indentation), the
fragments between `...` must appear in the command's stderr then stdout, in order, each
number exactly as printed. One exception: a number in scientific notation below 1e-9 (a
round-off residual such as `1.12e-12 mm`) matches any printed number below 1e-9, since its
digits are the platform's rounding, not a result.

Used by tests/test_real_fanuc.py (docs/real-data/fanuc-boby-klimchik.md), whose commands need
data the repository does not hold; tests/test_docs.py runs the pages it can run itself.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from tests.test_docs import EXIT, _blocks

NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")
TINY = 1e-9  # quoted numbers below this (in scientific notation) are round-off
COMMAND_WORDS = ("h4", "python", "git", "cp", "mkdir", "cd")


@dataclass
class Quoted:
    """A command of a page, the status it states (`# exit N`, else 0) and what it quotes."""

    line: int
    text: str
    status: int
    quote: list[str] = field(default_factory=list)
    block: int = 0  # index of the block on the page

    @property
    def argv(self) -> list[str]:
        import shlex

        return shlex.split(self.text.split("#", 1)[0])


def quoted_commands(page: Path) -> list[Quoted]:
    """The commands of `page`'s shell blocks, in order, each with the output lines it quotes."""
    out: list[Quoted] = []
    for b, (first, lang, lines, _marked) in enumerate(_blocks(page)):
        if lang not in {"", "sh", "bash", "shell", "console"}:
            continue
        for k, raw in enumerate(lines):
            text = raw.strip()
            if not text:
                continue
            if text.split(" ", 1)[0] in COMMAND_WORDS:
                m = EXIT.search(text)
                out.append(Quoted(first + k, text, int(m.group(1)) if m else 0, block=b))
            elif out and out[-1].block == b:
                out[-1].quote.append(re.sub(r"^#\s?", "", text))
    return out


def _pattern(fragment: str) -> tuple[re.Pattern[str], list[int]]:
    """The regex of one fragment: literal text, whitespace runs as `\\s+`, tiny numbers as any
    number (their group indices are returned, to be checked below TINY)."""
    parts, tiny, pos, groups = [], [], 0, 0
    for m in NUMBER.finditer(fragment):
        v = m.group()
        if "e" in v and abs(float(v)) < TINY:
            parts.append(re.escape(fragment[pos : m.start()]))
            parts.append(f"({NUMBER.pattern})")
            groups += 1
            tiny.append(groups)
            pos = m.end()
    parts.append(re.escape(fragment[pos:]))
    text = "".join(parts).replace("\\ ", r"\s+")  # an escaped space: any whitespace run
    # a number is quoted whole: 0.27 is not the start of 0.272, nor 1.05 the end of 11.05
    head = r"(?<![\d.])" if fragment[:1].isdigit() else ""
    tail = r"(?![\d])" if fragment[-1:].isdigit() else ""
    return re.compile(head + text + tail), tiny


def quoted_in(quote: list[str], printed: str) -> str | None:
    """None if every fragment of `quote` appears in `printed`, in order; else the first
    fragment that does not (with where the search was)."""
    joined = " ".join(quote)
    pos = 0
    for fragment in (f.strip() for f in joined.split("...")):
        if not fragment:
            continue
        pattern, tiny = _pattern(" ".join(fragment.split()))
        for m in pattern.finditer(printed, pos):
            if all(abs(float(m.group(g))) < TINY for g in tiny):
                pos = m.end()
                break
        else:
            return f"{fragment!r} not printed (after {printed[pos : pos + 160]!r})"
    return None
