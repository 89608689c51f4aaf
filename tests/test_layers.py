"""The layering of docs/architecture.md, checked on the source: each package imports only earlier ones.

The order itself is stated once, in docs/architecture.md ("## Layers"); RANK below is its enforced copy, and
test_architecture_states_rank fails when the two disagree.
A violation (say the simulator importing the grader) would let a numerical layer depend on files, the
database or student code; this test names the import that breaks the order.
"""

from __future__ import annotations

import ast
from pathlib import Path

APP = Path(__file__).resolve().parents[1] / "app"

#: Rank of each top-level part of app/: a module may import parts of a lower rank only.
RANK = {"registry": 0, "spreadsheet": 0, "arms": 0.5, "dynamics": 1, "control": 2, "sim": 3, "analysis": 4, "sandbox": 5, "grading": 6,
        "settings": 4.5, "store": 7, "jobs": 8, "course": 9, "lti": 9.5, "viz": 10, "api": 11, "main": 12, "cli": 13,
        "__main__": 14}
#: The numerical layers: no printing (output belongs to the layers that talk to people).
PURE = {"arms", "dynamics", "control", "sim", "analysis"}


def _part(path: Path) -> str:
    rel = path.relative_to(APP)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def _imports(tree: ast.AST) -> list[tuple[int, str]]:
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("app."):
            out.append((node.lineno, node.module.split(".")[1]))
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name.split(".")[1]) for a in node.names if a.name.startswith("app.")]
    return out


def test_every_part_has_a_rank():
    parts = {_part(p) for p in APP.rglob("*.py")} - {"__init__"}
    assert parts <= set(RANK), f"give these parts a rank in RANK: {sorted(parts - set(RANK))}"


def test_packages_import_only_earlier_layers():
    bad = []
    for path in sorted(APP.rglob("*.py")):
        part = _part(path)
        if part == "__init__":
            continue
        for line, target in _imports(ast.parse(path.read_text())):
            if target != part and RANK.get(target, 99) >= RANK[part]:
                bad.append(f"{path.relative_to(APP.parent)}:{line} ({part}) imports app.{target}")
    assert not bad, "imports against the layer order:\n" + "\n".join(bad)


def test_numerical_layers_do_not_print():
    bad = []
    for path in sorted(APP.rglob("*.py")):
        if _part(path) not in PURE:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "print":
                bad.append(f"{path.relative_to(APP.parent)}:{node.lineno}")
    assert not bad, "print() in a numerical layer:\n" + "\n".join(bad)


def test_architecture_states_rank():
    """docs/architecture.md states the order once, as one indented line ``a -> b -> ...`` under "## Layers";
    it must name every part of RANK once, in increasing rank (parts written ``a / b`` would share a rank)."""
    text = (APP.parent / "docs" / "architecture.md").read_text()
    section = text.split("\n## Layers\n", 1)[1].split("\n## ", 1)[0]
    lines = [ln.strip() for ln in section.splitlines() if ln.startswith("    ") and "->" in ln]
    assert len(lines) == 1, f"docs/architecture.md '## Layers' should state the order in one indented line: {lines}"
    groups = [[name.strip() for name in step.split("/")] for step in lines[0].split("->")]
    stated = [name for group in groups for name in group]
    assert sorted(stated) == sorted(RANK), (
        f"the documented order and RANK name different parts: only documented {sorted(set(stated) - set(RANK))}, "
        f"only in RANK {sorted(set(RANK) - set(stated))}, documented twice "
        f"{sorted({n for n in stated if stated.count(n) > 1})}")
    for group in groups:
        assert len({RANK[n] for n in group}) == 1, f"{' / '.join(group)} share a step but not a rank in RANK"
    for before, after in zip(groups, groups[1:]):
        assert RANK[before[0]] < RANK[after[0]], (
            f"docs/architecture.md puts {' / '.join(before)} before {' / '.join(after)}, RANK the other way "
            f"({RANK[before[0]]} vs {RANK[after[0]]})")


def test_the_student_package_imports_nothing_else_of_the_project():
    # app/arms is mounted alone (as `lab`) in the sandbox: an absolute import of app.* would fail there,
    # and anything it pulled in would be within a student's reach.
    bad = []
    for path in sorted((APP / "arms").rglob("*.py")):
        tree = ast.parse(path.read_text())
        bad += [f"{path.relative_to(APP.parent)}:{line} imports app.{t}" for line, t in _imports(tree)]
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").split(".")[0] == "app":
                bad.append(f"{path.relative_to(APP.parent)}:{node.lineno} imports {node.module}")
    assert not bad, "\n".join(sorted(set(bad)))
