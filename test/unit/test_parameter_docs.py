"""doc/parameters.md's tables are the ones the specs generate, and the generator says what the specs say."""

import dataclasses
from pathlib import Path

import pytest
import yaml

from fjr_control.core.errors import FjrError
from fjr_control.parameter_docs import (
    BEGIN,
    END,
    HEADER,
    MAKE_TARGET,
    default_text,
    main,
    node_tables,
    range_text,
    render,
    render_table,
    tables_in,
    update_page,
)
from fjr_control.parameters import CONTROLLER_SPECS, RECORDER_SPECS, SIM_RECONFIGURABLE, SIM_SPECS

PAGE = Path(__file__).resolve().parents[2] / "doc" / "parameters.md"


def split_row(line):
    """The cells of a markdown table row; an escaped bar stays inside its cell."""
    assert line.startswith("| ") and line.endswith(" |"), line
    cells = line[2:-2].replace("\\|", "\0").split(" | ")
    return [cell.replace("\0", "|") for cell in cells]


def rows_by_node(text):
    """node name -> {parameter name: cells}, parsed from rendered markdown."""
    tables = {}
    node = None
    for line in text.splitlines():
        if line.startswith("`") and line.endswith("`:"):
            node = line[1:-2]
            tables[node] = {}
        elif line.startswith("| `"):
            cells = split_row(line)
            assert len(cells) == len(HEADER), line
            tables[node][cells[0].strip("`")] = dict(zip(HEADER, cells, strict=True))
    return tables


def test_the_pages_tables_are_the_generated_ones():
    assert tables_in(PAGE.read_text()) == render(), (
        f"doc/parameters.md's tables differ from the parameter specs: run `{MAKE_TARGET}`"
    )


def test_every_parameter_of_every_node_has_one_row_with_its_default_and_read_only_flag():
    tables = rows_by_node(render())
    expected = {"fjr_controller": CONTROLLER_SPECS, "fjr_plant_sim": SIM_SPECS, "fjr_recorder": RECORDER_SPECS}
    assert set(tables) == set(expected)
    for node, specs in expected.items():
        assert list(tables[node]) == [spec.name for spec in specs], node
        for spec in specs:
            row = tables[node][spec.name]
            assert row["default"] == f"`{default_text(spec.default)}`"
            assert row["unit"] == spec.unit
            read_only = spec.read_only or (node == "fjr_plant_sim" and spec.name not in SIM_RECONFIGURABLE)
            assert row["read-only"] == ("yes" if read_only else ""), (node, spec.name)
    assert tables["fjr_plant_sim"]["command_timeout"]["read-only"] == ""  # the one the sim lets change


def test_types_are_the_ros_parameter_types_of_the_defaults():
    rows = rows_by_node(render())
    assert rows["fjr_controller"]["lambda"]["type"] == "double"
    assert rows["fjr_controller"]["basis_count"]["type"] == "integer"
    assert rows["fjr_controller"]["model_feedforward"]["type"] == "bool"
    assert rows["fjr_controller"]["basis_type"]["type"] == "string"
    assert rows["fjr_plant_sim"]["initial_state"]["type"] == "double[4]"
    assert rows["fjr_recorder"]["topics"]["type"] == "string[]"


def test_defaults_read_back_as_yaml_give_the_spec_defaults():
    # What the table shows must be what a parameter file needs: 700.0 (not 700), 'true' as a string.
    for table in node_tables():
        for spec in table.specs:
            value = yaml.safe_load(default_text(spec.default))
            assert value == spec.default and type(value) is type(spec.default), spec.name


def test_the_range_column_is_what_the_descriptor_states():
    for table in node_tables():
        for spec in table.specs:
            text = range_text(spec)
            if text:
                assert f"({text})" in spec.full_description, spec.name
            else:
                assert spec.low is None and not spec.choices, spec.name
    rows = rows_by_node(render())
    assert rows["fjr_controller"]["lambda"]["range"] == "> 0"  # open bound
    assert rows["fjr_controller"]["gamma_f"]["range"] == ">= 0"
    assert rows["fjr_plant_sim"]["load_periodic_amplitude"]["range"] == ">= 0, <= 0.95"


def test_a_bar_in_a_description_stays_inside_its_cell():
    line = next(line for line in render().splitlines() if line.startswith("| `adaptation_dead_zone`"))
    assert "|s|" in split_row(line)[-1]
    assert line.replace("\\|", "").count("|") == len(HEADER) + 1


def test_rules_across_parameters_follow_the_range_where_a_spec_names_them():
    # A spec that names its rules (an attribute ``rules``) gets them after its own bounds; one without, only those.
    @dataclasses.dataclass(frozen=True)
    class RuledSpec:
        name: str
        default: float
        unit: str
        low: float | None
        high: float | None
        choices: tuple[str, ...]
        full_description: str
        read_only: bool
        low_open: bool = True
        rules: tuple[str, ...] = ()

    ceiling = RuledSpec(
        "m_hat_ceiling", 10.0, "1", 0.0, None, (), "upper bound [1] (> 0)", False, rules=("> m_hat_floor",)
    )
    cells = split_row(render_table([ceiling]).splitlines()[2])
    assert cells[4] == "> 0; > m_hat_floor"
    assert cells[6] == "upper bound"
    unruled = split_row(render_table([dataclasses.replace(ceiling, rules=())]).splitlines()[2])
    assert unruled[4] == "> 0"
    choices = dataclasses.replace(ceiling, low=None, choices=("a", "b"), full_description="x (one of: a, b)")
    assert split_row(render_table([choices]).splitlines()[2])[4] == "one of: a, b; > m_hat_floor"


def test_render_table_marks_the_given_names_read_only():
    lines = render_table(CONTROLLER_SPECS[:2], read_only=[CONTROLLER_SPECS[1].name]).splitlines()
    assert len(lines) == 4
    assert split_row(lines[2])[5] == "" and split_row(lines[3])[5] == "yes"


def test_update_rewrites_only_between_the_markers(tmp_path):
    page = tmp_path / "parameters.md"
    before, after = "# title\n\nintro\n\n", "\n\nmore text\n"
    page.write_text(f"{before}{BEGIN}\nstale table\n{END}{after}")
    assert update_page(page, check=True) is True
    assert "stale table" in page.read_text()  # --check changes nothing
    assert update_page(page) is True
    text = page.read_text()
    assert text.startswith(before + BEGIN) and text.endswith(END + after)
    assert tables_in(text) == render()
    assert update_page(page) is False  # up to date now
    assert page.read_text() == text


def test_main_check_exit_status_names_the_make_target(tmp_path, capsys):
    page = tmp_path / "parameters.md"
    page.write_text(f"{BEGIN}\nold\n{END}\n")
    assert main(["--check", str(page)]) == 1
    assert "make doc-parameters" in capsys.readouterr().err
    assert main([str(page)]) == 0
    assert main(["--check", str(page)]) == 0


def test_a_page_without_markers_is_refused(tmp_path):
    page = tmp_path / "parameters.md"
    page.write_text("no markers here\n")
    with pytest.raises(FjrError, match="markers"):
        update_page(page)
    assert main([str(page)]) == 2
    assert page.read_text() == "no markers here\n"
