"""The parameter tables of doc/parameters.md, rendered from the parameter specs (no rclpy here).

Each node's table has one row per spec: name, type, default, unit, range or
choices, read-only, description. Only these attributes of a spec are read:
``name``, ``default`` (which fixes the type), ``unit``, ``low``/``high``,
``choices``, ``full_description`` and ``read_only``, and ``rules`` where a
spec has it (texts of rules that tie it to other parameters, such as
``> m_hat_floor``, shown after its range), so the renderer does not depend on
where the specs live. The description column is the text of the parameter's
descriptor (what ``ros2 param describe`` prints), without the unit and range
suffix that the other columns already show.

``make doc-parameters`` rewrites the page between the marker comments::

    python -m fjr_control.parameter_docs [--check] [doc/parameters.md]

``--check`` changes nothing and exits 1 when the tables are out of date.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from fjr_control.core.errors import FjrError
from fjr_control.generated_docs import GeneratedSection
from fjr_control.parameters import CONTROLLER_SPECS, RECORDER_SPECS, SIM_SPECS

BEGIN = "<!-- parameters:begin -->"
END = "<!-- parameters:end -->"
DEFAULT_PAGE = Path("doc/parameters.md")
MAKE_TARGET = "make doc-parameters"
HEADER = ("name", "type", "default", "unit", "range", "read-only", "description")


@dataclass(frozen=True)
class NodeTable:
    """One node's parameters: its specs (each with its own read-only flag)."""

    node: str
    specs: tuple[Any, ...]
    read_only: frozenset[str] = frozenset()


def node_tables() -> tuple[NodeTable, ...]:
    """The three nodes' tables, in the page's order."""
    return (
        NodeTable("fjr_controller", CONTROLLER_SPECS),
        NodeTable("fjr_plant_sim", SIM_SPECS),
        NodeTable("fjr_recorder", RECORDER_SPECS),
    )


def type_name(default: Any) -> str:
    """The ROS parameter type of a default value (bool before int: bool is an int in Python)."""
    if isinstance(default, bool):
        return "bool"
    if isinstance(default, int):
        return "integer"
    if isinstance(default, float):
        return "double"
    if isinstance(default, str):
        return "string"
    if isinstance(default, (list, tuple)) and default and all(isinstance(v, float) for v in default):
        return f"double[{len(default)}]"  # the spec's check refuses any other length
    if isinstance(default, (list, tuple)) and all(isinstance(v, str) for v in default):
        return "string[]"
    raise FjrError(f"no ROS parameter type for the default {default!r}")


def _yaml_scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        # Quoted where YAML would read something else: '' and 'true' (velocity_source) are strings.
        return value if value and yaml.safe_load(value) == value else f"'{value}'"
    return repr(value)  # floats keep their decimal point: -p lambda:=700 is refused, 700.0 is not


def default_text(default: Any) -> str:
    """The default as it is written in a parameter YAML file."""
    if isinstance(default, (list, tuple)):
        return "[" + ", ".join(_yaml_scalar(v) for v in default) + "]"
    return _yaml_scalar(default)


def range_text(spec: Any) -> str:
    """``one of: a, b``, ``> 0``, ``>= 0, <= 0.95`` or empty, as the descriptor states it."""
    if spec.choices:
        return "one of: " + ", ".join(spec.choices)
    if spec.low is None:
        return ""
    text = f"{'>' if getattr(spec, 'low_open', False) else '>='} {spec.low:g}"
    if spec.high is not None:
        text += f", <= {spec.high:g}"
    return text


def rules_text(spec: Any) -> str:
    """The spec's rules across parameters (``rules``, if it has any), joined: ``> m_hat_floor``."""
    return "; ".join(str(rule) for rule in getattr(spec, "rules", ()) or ())


def range_cell(spec: Any) -> str:
    """The range column: the spec's own bounds, then its rules across parameters."""
    return "; ".join(text for text in (range_text(spec), rules_text(spec)) if text)


def description_text(spec: Any) -> str:
    """The descriptor's text without the `` [unit]`` and `` (range)`` suffixes the other columns show."""
    text = str(spec.full_description)
    suffix = f" ({range_text(spec)})" if range_text(spec) else ""
    if suffix and text.endswith(suffix):
        text = text[: -len(suffix)]
    if spec.unit and text.endswith(f" [{spec.unit}]"):
        text = text[: -len(f" [{spec.unit}]")]
    return text


def _cell(text: str) -> str:
    """Text safe in a table cell: a bar would end the cell, <date> would vanish as an HTML tag."""
    return re.sub(r"<(?=[A-Za-z/!])", "&lt;", text.replace("|", "\\|"))


def _code(text: str) -> str:
    return f"`{text}`" if text else ""


def render_row(spec: Any, *, read_only: bool = False) -> str:
    cells = (
        _code(spec.name),
        type_name(spec.default),
        _code(default_text(spec.default)),
        _cell(spec.unit),
        _cell(range_cell(spec)),
        "yes" if read_only or spec.read_only else "",
        _cell(description_text(spec)),
    )
    return "| " + " | ".join(cells) + " |"


def render_table(specs: Iterable[Any], *, read_only: Iterable[str] = ()) -> str:
    """A markdown table with one row per spec; names in ``read_only`` are marked read-only too."""
    frozen = set(read_only)
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    lines += [render_row(spec, read_only=spec.name in frozen) for spec in specs]
    return "\n".join(lines)


def render(tables: Sequence[NodeTable] | None = None) -> str:
    """Every node's table under its node name: what goes between the page's markers."""
    blocks = []
    for table in node_tables() if tables is None else tables:
        blocks.append(f"`{table.node}`:\n\n{render_table(table.specs, read_only=table.read_only)}")
    return "\n\n".join(blocks)


SECTION = GeneratedSection(
    begin=BEGIN, end=END, render=render, page=DEFAULT_PAGE, what="parameter tables", make_target=MAKE_TARGET
)
tables_in = SECTION.current
replace_between_markers = SECTION.replace
update_page = SECTION.update


def main(argv: Sequence[str] | None = None) -> int:
    return SECTION.main("fjr_control.parameter_docs", argv)


if __name__ == "__main__":
    sys.exit(main())
