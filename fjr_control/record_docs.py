"""doc/interfaces.md's record-layout tables, rendered from the layouts declared in fjr_control/wire.py.

One table per record topic (``wire.RECORD_LAYOUTS``), one row per field in record
order: name, unit, meaning, as ``Layout.of`` declares them. ``make interface-docs``
rewrites the page between the marker comments::

    python -m fjr_control.record_docs [--check] [doc/interfaces.md]

``--check`` changes nothing and exits 1 when the tables are out of date
(test/unit/test_record_docs.py fails then too). No rclpy here.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from fjr_control.core.errors import FjrError
from fjr_control.wire import RECORD_LAYOUTS, Layout

BEGIN = "<!-- record-layouts:begin -->"
END = "<!-- record-layouts:end -->"
HEADER = ("field", "unit", "meaning")
DEFAULT_PAGE = Path("doc/interfaces.md")


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def render_layout(topic: str, layout: Layout) -> str:
    """The table of one record topic, under a line naming the topic and its layout name."""
    lines = [
        f"`{topic}`, layout name `{layout.name}`, {len(layout.fields)} fields:",
        "",
        "| " + " | ".join(HEADER) + " |",
        "|" + "---|" * len(HEADER),
    ]
    lines += [f"| `{f.name}` | {_cell(f.unit)} | {_cell(f.meaning)} |" for f in layout.described]
    return "\n".join(lines)


def render(layouts: Mapping[str, Layout] = RECORD_LAYOUTS) -> str:
    """Every record topic's table: what goes between the page's markers."""
    return "\n\n".join(render_layout(topic, layout) for topic, layout in layouts.items())


def _span(text: str) -> tuple[int, int]:
    start, end = text.find(BEGIN), text.find(END)
    if start < 0 or end < 0 or end < start:
        raise FjrError(f"the page needs the markers {BEGIN} and {END}, in that order")
    return start + len(BEGIN), end


def tables_in(text: str) -> str:
    """What stands between the markers now (without the newlines next to them)."""
    start, end = _span(text)
    return text[start:end].strip("\n")


def replace_tables(text: str, body: str) -> str:
    """``text`` with everything between the markers replaced by ``body``; FjrError without both markers."""
    start, end = _span(text)
    return text[:start] + "\n" + body + "\n" + text[end:]


def update_page(path: Path, *, check: bool = False) -> bool:
    """Rewrite the tables in ``path`` (unless ``check``); True if they were out of date."""
    text = path.read_text()
    stale = tables_in(text) != render()
    if stale and not check:
        path.write_text(replace_tables(text, render()))
    return stale


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m fjr_control.record_docs", description="Rewrite the record-layout tables of the interfaces page."
    )
    parser.add_argument("page", type=Path, nargs="?", default=DEFAULT_PAGE)
    parser.add_argument("--check", action="store_true", help="change nothing; exit 1 if the tables are out of date")
    args = parser.parse_args(argv)
    try:
        stale = update_page(args.page, check=args.check)
    except (OSError, FjrError) as exc:
        print(f"record_docs: error: {exc}", file=sys.stderr)
        return 2
    if args.check and stale:
        print(f"{args.page}: the record-layout tables are out of date; run `make interface-docs`", file=sys.stderr)
        return 1
    print(f"{args.page}: record-layout tables {'rewritten' if stale else 'already up to date'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
