"""A page section generated from the code: the text between two marker comments.

The parameter tables (``parameter_docs``) and the record-layout tables
(``record_docs``) are both written this way: the renderer gives the body, this
module finds the markers, compares, rewrites, and runs the small command line
(``--check`` changes nothing and exits 1 when the page is out of date). No rclpy here.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from fjr_control.core.errors import FjrError


@dataclass(frozen=True)
class GeneratedSection:
    """The section between ``begin`` and ``end`` of ``page``, rendered by ``render``."""

    begin: str
    end: str
    render: Callable[[], str]
    page: Path
    what: str  # "parameter tables": for the messages
    make_target: str  # the command that rewrites it

    def _span(self, text: str) -> tuple[int, int]:
        start, end = text.find(self.begin), text.find(self.end)
        if start < 0 or end < 0 or end < start:
            raise FjrError(f"the page needs the markers {self.begin} and {self.end}, in that order")
        return start + len(self.begin), end

    def current(self, text: str) -> str:
        """What stands between the markers now (without the newlines next to them)."""
        start, end = self._span(text)
        return text[start:end].strip("\n")

    def replace(self, text: str, body: str) -> str:
        """``text`` with everything between the markers replaced by ``body``; FjrError without both markers."""
        start, end = self._span(text)
        return text[:start] + "\n" + body + "\n" + text[end:]

    def update(self, path: Path, *, check: bool = False) -> bool:
        """Rewrite the section in ``path`` (unless ``check``); True if it was out of date."""
        text = path.read_text()
        body = self.render()
        stale = self.current(text) != body
        if stale and not check:
            path.write_text(self.replace(text, body))
        return stale

    def main(self, prog: str, argv: Sequence[str] | None = None) -> int:
        """The command line of ``python -m <prog>``: exit 0 done, 1 out of date (``--check``), 2 error."""
        parser = argparse.ArgumentParser(prog=f"python -m {prog}", description=f"Rewrite the {self.what} of a page.")
        parser.add_argument("page", type=Path, nargs="?", default=self.page)
        parser.add_argument("--check", action="store_true", help="change nothing; exit 1 if the page is out of date")
        args = parser.parse_args(argv)
        name = prog.rsplit(".", 1)[-1]
        try:
            stale = self.update(args.page, check=args.check)
        except (OSError, FjrError) as exc:
            print(f"{name}: error: {exc}", file=sys.stderr)
            return 2
        if args.check and stale:
            print(f"{args.page}: the {self.what} are out of date; run `{self.make_target}`", file=sys.stderr)
            return 1
        print(f"{args.page}: {self.what} {'rewritten' if stale else 'already up to date'}")
        return 0
