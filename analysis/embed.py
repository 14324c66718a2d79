"""Keep a hand-written page's tables equal to the analysis's: `python -m analysis.embed PAGE`.

A page such as docs/results.md carries blocks

    <!-- embed: results/stats.md -->
    ... (replaced) ...
    <!-- end embed -->

whose body is the named file (a path relative to the page): its text verbatim, but for its own
top-level title (the page has its headings) and its relative links and images, which are
rebased to point from the page to the same files. `make results` refreshes the blocks after
the analysis; `--check` only says which blocks are stale (exit 1), so a test can keep the prose
page from drifting from its data.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path

LINK = re.compile(r"(\]\()(?P<target>[^)\s]+)(\))")
BLOCK = re.compile(r"(<!-- embed: (?P<src>[^ ]+) -->\n)(?P<body>.*?)(<!-- end embed -->)",
                   re.DOTALL)


class EmbedError(ValueError):
    """A block names a file that does not exist, or a block is not closed."""


def embedded(src: Path, page: Path) -> str:
    """The text `src` shows inside `page`: without its `# title`, links rebased to the page."""
    lines = src.read_text().splitlines()
    if lines and lines[0].startswith("# "):
        lines = lines[1:]
        while lines and not lines[0].strip():
            lines = lines[1:]
    where = os.path.relpath(src.parent, page.parent)

    def rebase(match: re.Match[str]) -> str:
        target = match["target"]
        if re.match(r"^([a-z][a-z0-9+.-]*:|/|#)", target) or where == ".":
            return match.group(0)
        return match.group(1) + Path(where, target).as_posix() + match.group(3)

    return "\n".join(LINK.sub(rebase, line) for line in lines) + "\n"


def refresh(page: Path) -> tuple[str, list[str]]:
    """(the page with every block's body replaced by its file, the sources that changed)."""
    text = page.read_text()
    if text.count("<!-- embed: ") != len(BLOCK.findall(text)):
        raise EmbedError(f"{page}: an '<!-- embed: FILE -->' block without '<!-- end embed -->'")
    changed: list[str] = []

    def body(match: re.Match[str]) -> str:
        src = page.parent / match["src"]
        if not src.is_file():
            raise EmbedError(f"{page}: embedded file {match['src']} does not exist ({src})")
        new = embedded(src, page)
        if new != match["body"]:
            changed.append(match["src"])
        return match.group(1) + new + match.group(4)

    return BLOCK.sub(body, text), changed


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m analysis.embed", description=__doc__.split("\n")[0])
    p.add_argument("pages", nargs="+", type=Path)
    p.add_argument("--check", action="store_true",
                   help="change nothing; exit 1 if a block is stale")
    args = p.parse_args(argv)
    stale = False
    for page in args.pages:
        try:
            text, changed = refresh(page)
        except (EmbedError, OSError) as err:
            print(f"analysis.embed: {err}", file=sys.stderr)
            return 2
        if changed and args.check:
            stale = True
            print(f"analysis.embed: {page}: stale blocks: {', '.join(changed)} "
                  "(make results refreshes them)", file=sys.stderr)
        elif changed:
            page.write_text(text)
            print(f"analysis.embed: {page}: refreshed {', '.join(changed)}")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
