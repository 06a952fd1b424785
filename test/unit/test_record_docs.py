"""doc/interfaces.md's record-layout tables are the ones wire.py's layouts generate, with every field's unit."""

from pathlib import Path

import pytest

from fjr_control.core.errors import FjrError
from fjr_control.record_docs import BEGIN, END, HEADER, main, render, tables_in, update_page
from fjr_control.wire import CONTROL_MODE_CODES, CONTROLLER_STATE_LAYOUT, RECORD_LAYOUTS, Field, Layout

PAGE = Path(__file__).resolve().parents[2] / "doc" / "interfaces.md"


def rows(text):
    """(topic, layout name) -> [cells of each row], parsed from the rendered markdown."""
    tables, key = {}, None
    for line in text.splitlines():
        if line.startswith("`") and "layout name" in line:
            topic, name = line.split("`")[1], line.split("`")[3]
            key = (topic, name)
            tables[key] = []
        elif line.startswith("| `"):
            cells = line[2:-2].replace("\\|", "\0").split(" | ")
            assert len(cells) == len(HEADER), line
            tables[key].append([c.replace("\0", "|") for c in cells])
    return tables


def test_the_page_holds_the_generated_tables():
    assert tables_in(PAGE.read_text()) == render(), (
        "doc/interfaces.md's record-layout tables differ from fjr_control/wire.py's layouts: run `make interface-docs`"
    )


def test_every_field_of_every_record_topic_has_one_row_with_a_unit_and_a_meaning():
    tables = rows(render())
    assert set(tables) == {(topic, layout.name) for topic, layout in RECORD_LAYOUTS.items()}
    for (topic, _), table in tables.items():
        layout = RECORD_LAYOUTS[topic]
        assert [cells[0].strip("`") for cells in table] == list(layout.fields)  # record order
        for cells, field in zip(table, layout.described, strict=True):
            assert cells[1] == field.unit and field.unit, (topic, field.name)
            assert cells[2] == field.meaning and field.meaning, (topic, field.name)


def test_the_mode_meaning_is_made_from_the_mode_codes():
    mode = CONTROLLER_STATE_LAYOUT.described[CONTROLLER_STATE_LAYOUT.fields.index("mode")]
    for name, code in CONTROL_MODE_CODES.items():
        assert f"{code:g} `{name}`" in mode.meaning


def test_a_layout_declares_one_unit_and_meaning_per_field_or_none():
    layout = Layout.of("x", Field("a", "rad", "an angle"), Field("b", "1", "a count"))
    assert layout.fields == ("a", "b") and layout.unit("b") == "1" and layout.label == "x:a,b"
    assert Layout("x", ("a",)).unit("a") == ""  # read back from a label: no units known
    with pytest.raises(KeyError):
        layout.unit("c")
    with pytest.raises(ValueError, match="1 units for 2 fields"):
        Layout("x", ("a", "b"), ("rad",))


def test_update_rewrites_only_between_the_markers_and_check_changes_nothing(tmp_path, capsys):
    page = tmp_path / "interfaces.md"
    before, after = "# title\n\ntext\n\n", "\n\nmore\n"
    page.write_text(f"{before}{BEGIN}\nstale\n{END}{after}")
    assert main(["--check", str(page)]) == 1
    assert "make interface-docs" in capsys.readouterr().err
    assert "stale" in page.read_text()
    assert update_page(page) is True
    text = page.read_text()
    assert text.startswith(before + BEGIN) and text.endswith(END + after) and tables_in(text) == render()
    assert main(["--check", str(page)]) == 0
    page.write_text("no markers\n")
    with pytest.raises(FjrError, match="markers"):
        update_page(page)
    assert main([str(page)]) == 2
