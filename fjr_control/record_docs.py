"""doc/interfaces.md's record-layout tables, rendered from the layouts declared in fjr_control/wire.py.

One table per record topic (``wire.RECORD_LAYOUTS``), one row per field in record
order: name, unit, meaning, as ``Layout.of`` declares them. ``make interface-docs``
rewrites the page between the marker comments::

    python -m fjr_control.record_docs [--check] [doc/interfaces.md]

``--check`` changes nothing and exits 1 when the tables are out of date
(test/unit/test_record_docs.py fails then too). No rclpy here.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from fjr_control.generated_docs import GeneratedSection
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


SECTION = GeneratedSection(
    begin=BEGIN,
    end=END,
    render=render,
    page=DEFAULT_PAGE,
    what="record-layout tables",
    make_target="make interface-docs",
)
tables_in = SECTION.current
replace_tables = SECTION.replace
update_page = SECTION.update


def main(argv: Sequence[str] | None = None) -> int:
    return SECTION.main("fjr_control.record_docs", argv)


if __name__ == "__main__":
    sys.exit(main())
