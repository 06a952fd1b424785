"""No product function over 80 lines: a long function is split into named steps."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("fjr_control", "fjr_plant_sim")
MAX_LINES = 80


def function_lengths(path: Path) -> dict[str, int]:
    """Qualified name -> lines from the ``def`` (or its first decorator) to the last line of its body."""
    tree = ast.parse(path.read_text(), filename=str(path))
    lengths: dict[str, int] = {}

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = f"{prefix}{child.name}"
                first = min([child.lineno, *(d.lineno for d in child.decorator_list)])
                lengths[name] = (child.end_lineno or child.lineno) - first + 1
                visit(child, f"{name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")

    visit(tree, "")
    return lengths


def long_functions() -> dict[str, int]:
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            relative = path.relative_to(ROOT).as_posix()
            for name, length in function_lengths(path).items():
                if length > MAX_LINES:
                    out[f"{relative}:{name}"] = length
    return out


def test_no_product_function_is_over_80_lines():
    new = long_functions()
    assert not new, f"functions over {MAX_LINES} lines (split them into named steps): {new}"


def test_the_length_counts_a_function_s_decorators_and_body(tmp_path):
    path = tmp_path / "m.py"
    body = "\n".join(f"        x{k} = {k}" for k in range(MAX_LINES))
    path.write_text(f"class A:\n    @staticmethod\n    def f():\n{body}\n\n\ndef g():\n    return 1\n")
    lengths = function_lengths(path)
    assert lengths == {"A.f": MAX_LINES + 2, "g": 2}
