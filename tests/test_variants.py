"""Per-student variants (issue 15): the mechanism, and per exercise that a correct answer for one's own
numbers gets full marks while the same code under another student's numbers loses points, with feedback
naming the wrong coefficient.

The answers for a variant are templates under tests/variant_solutions/ whose ``{{name}}`` placeholders are
filled with the variant's numbers by the same :func:`app.grading.variants.substitute_text` that renders
the statements: one answer per exercise, right for whichever numbers it is given. A template whose first
line is :data:`ON_TOP` holds only the functions that depend on the numbers and is appended to the
reference solution (its later definitions win). The gradings run in the real sandbox (the default runner).
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest

from app.grading import grade, list_exercises, load_exercise
from app.grading.variants import (VariantSpec, pick_variant, substitute, substitute_text,
                                  variant_label)

ROOT = Path(__file__).resolve().parents[1]
TEMPLATES = ROOT / "tests" / "variant_solutions"
SECRET = b"k" * 32
#: Exercises whose answers depend on their numbers: each has a template answer here.
GRADED = sorted(p.stem for p in TEMPLATES.glob("*.py"))
#: First line of a template that completes the reference solution rather than replacing it.
ON_TOP = "# on top of the reference solution"
PARAMETRIC = [e for e in list_exercises() if load_exercise(e).variant_spec.parametric]


# -- the mechanism ---------------------------------------------------------------------------------
def test_substitution_is_one_mechanism_for_values_and_text() -> None:
    values = {"m": 2.5, "g0": -12.0, "k_cl": 16.0}
    doc = {"a": "{{m}}", "b": "{{ m }} + 0*x", "c": ["{{2*sqrt(k_cl)}}", 3], "d": {"e": "f = {{-g0:g}} N"},
           "f": "{{g0:+g}}", "g": 1.5}
    assert substitute(doc, values) == {"a": 2.5, "b": "2.5 + 0*x", "c": [8.0, 3], "d": {"e": "f = 12 N"},
                                       "f": "-12", "g": 1.5}
    assert substitute_text("$$f = {{m}}\\ddot x - {{-g0}}$$ and }} {x}", values) == "$$f = 2.5\\ddot x - 12$$ and }} {x}"
    with pytest.raises(ValueError, match="unknown name 'q'"):
        substitute("{{q}}", values)


def test_a_variant_spec_states_its_ranges_and_constraints() -> None:
    spec = VariantSpec.model_validate({"params": {"m": {"book": 2.0, "range": [1.0, 2.0], "step": 0.25},
                                                  "c": {"book": 1.0, "set": [1.0, -1.0]}},
                                       "constraints": ["c"]})
    assert spec.params["m"].choices() == [1.0, 1.25, 1.5, 1.75, 2.0]
    assert spec.book() == {"m": 2.0, "c": 1.0}
    with pytest.raises(ValueError, match="unknown parameter 'x'"):
        spec.resolve({"x": 1.0})
    with pytest.raises(ValueError, match="breaks the constraint"):
        spec.resolve({"c": -1.0})
    for sid in range(20):  # never a draw that breaks the constraint, never the book's numbers
        v = pick_variant(spec, SECRET, "hw1", "e", f"s{sid}")
        assert v["c"] == 1.0 and v["m"] != 2.0
    with pytest.raises(ValueError, match="range needs a step"):
        VariantSpec.model_validate({"params": {"m": {"book": 1.0, "range": [0.0, 1.0]}}})
    with pytest.raises(ValueError, match="book's numbers break"):
        VariantSpec.model_validate({"params": {"m": {"book": -1.0, "set": [1.0]}}, "constraints": ["m"]})


@pytest.mark.parametrize("exercise_id", PARAMETRIC)
def test_variants_are_deterministic_distinct_and_sane(exercise_id: str) -> None:
    ex = load_exercise(exercise_id)
    spec = ex.variant_spec
    one = pick_variant(spec, SECRET, "hw1", exercise_id, "s1")
    assert pick_variant(spec, SECRET, "hw1", exercise_id, "s1") == one  # the same on every call
    students = [pick_variant(spec, SECRET, "hw1", exercise_id, f"student{i:02d}") for i in range(30)]
    space = math.prod(len(p.choices()) for p in spec.params.values()) - 1  # (the book's is never drawn)
    # at least 90 % of 30 students get distinct numbers where the ranges allow it (a one-number variant
    # such as the programming exercise's payload has fewer values than students: then half of them at least)
    assert len({tuple(v.values()) for v in students}) >= min(27, space // 2)
    assert all(v != spec.book() and not spec.broken(v) for v in students)
    # each input matters: another secret, assignment or exercise gives other numbers (for most students)
    others = [pick_variant(spec, b"j" * 32, "hw1", exercise_id, f"student{i:02d}") for i in range(30)]
    assert sum(a != b for a, b in zip(students, others)) >= min(20, 30 * (space - 1) // (2 * space))
    assert pick_variant(spec, SECRET, "hw2", exercise_id, "s1") != one or \
        pick_variant(spec, SECRET, "hw3", exercise_id, "s1") != one
    # every variant loads: the plant, the checks and the statement built from the same numbers
    for v in students[:5]:
        mine = load_exercise(exercise_id, variant=v)
        assert mine.variant == v and not mine.is_book_variant
        assert "{{" not in mine.statement() and "{{" not in mine.starter()
        assert mine.max_score == ex.max_score


def test_the_book_variant_is_the_default_and_the_statement_follows_the_numbers() -> None:
    book = load_exercise("exercise_10_10")
    assert book.is_book_variant and book.meta.params == {"m": 2.0, "v_cross": 5.0, "g0": -12.0}
    assert "f = 5x\\dot x + 2\\ddot x - 12" in book.statement()
    mine = load_exercise("exercise_10_10", variant={"m": 3.5, "v_cross": 7.0, "g0": -9.0, "k_cl": 16.0})
    assert mine.meta.params == {"m": 3.5, "v_cross": 7.0, "g0": -9.0}
    assert "f = 7x\\dot x + 3.5\\ddot x - 9" in mine.statement() and "stiffness of 16" in mine.statement()
    hidden = [c for c in mine.checks if c.visibility == "hidden"]
    assert hidden and all(c.k_cl == 16.0 for c in mine.checks if hasattr(c, "k_cl"))
    assert [t.expr for t in mine.checks[0].terms] == ["3.5 + 0*x", "7*x*xd", "-9 + 0*x"]
    with pytest.raises(ValueError, match="unknown parameter 'mass'"):
        load_exercise("exercise_10_10", variant={"mass": 3.0})
    with pytest.raises(ValueError, match="breaks the constraint"):
        load_exercise("exercise_10_10", variant={"g0": 4.0})


def test_an_exercise_the_book_states_in_letters_is_given_to_a_student_in_numbers(tmp_path: Path) -> None:
    """10.17's letters answer every student's numbers, so a variant is the exercise for one system."""
    book = load_exercise("exercise_10_17")
    assert book.is_book_variant and book.files == book.folder
    assert [f.signature for f in book.functions][:2] == ["alpha(x, xd, a, b, c)", "beta(x, xd, a, b, c)"]
    v = {"a": 2.5, "b": -1.5, "c": 3.0, "k_cl": 25.0}
    mine = load_exercise("exercise_10_17", variant=v)
    assert mine.files == book.folder / "numbers" and mine.folder == book.folder and mine.id == book.id
    assert [f.signature for f in mine.functions] == ["alpha(x, xd)", "beta(x, xd)", "gains()", "valid(x, xd)"]
    assert mine.meta.params == {"a": 2.5, "b": -1.5, "c": 3.0} and mine.meta.param_args == []
    assert "f = 2.5\\,x^2\\dot x\\,\\ddot x -1.5\\,\\dot x^2 + 3\\sin x" in mine.statement()
    assert "k_{CL} = 25" in mine.statement() and "def alpha(x: float, xd: float)" in mine.starter()
    assert mine.max_score == book.max_score and mine.variant_info()["book"] is False
    # the letters answer does not answer the numbers version (its functions take other arguments)
    letters = grade(mine, book.solution_path().read_text())
    assert letters.score < letters.max_score / 2, letters.to_text()
    # a numbers folder may not declare variants of its own; a missing one is named
    folder = tmp_path / "exercise_10_17"
    shutil.copytree(book.folder, folder)
    (folder / "numbers" / "checks.toml").write_text("[variants]\n" + (folder / "numbers" / "checks.toml").read_text())
    with pytest.raises(ValueError, match="belongs to the exercise's own checks.toml"):
        load_exercise(folder, variant=v)
    shutil.rmtree(folder / "numbers")
    with pytest.raises(ValueError, match="numbers/checks.toml"):
        load_exercise(folder, variant=v)
    assert load_exercise(folder).is_book_variant  # the book's letters need no numbers folder


# -- per exercise: the right answer for one's own numbers, and the same code on someone else's --------
def _two_variants(exercise_id: str) -> tuple[dict[str, float], dict[str, float]]:
    spec = load_exercise(exercise_id).variant_spec
    a = pick_variant(spec, SECRET, "hw1", exercise_id, "alice")
    for i in range(100):  # another student whose numbers differ in every parameter (clear feedback)
        b = pick_variant(spec, SECRET, "hw1", exercise_id, f"bob{i}")
        if all(a[k] != b[k] for k in a):
            return a, b
    raise AssertionError(f"{exercise_id}: no second variant differing in every parameter")


def _numbers(v: dict[str, float]) -> set[str]:
    """The variant's numbers as feedback prints them."""
    return {f"{x:.6g}" for x in v.values()}


@pytest.mark.parametrize("exercise_id", GRADED)
def test_own_numbers_full_marks_other_numbers_lose_points(exercise_id: str) -> None:
    template = (TEMPLATES / f"{exercise_id}.py").read_text()
    if template.startswith(ON_TOP):
        template = load_exercise(exercise_id).solution_path().read_text() + "\n\n" + template
    mine, theirs = _two_variants(exercise_id)
    source = substitute_text(template, mine)
    own = grade(load_exercise(exercise_id, variant=mine), source)
    assert own.score == own.max_score, own.to_text()
    assert own.variant == mine
    other = grade(load_exercise(exercise_id, variant=theirs), source)
    assert other.score < other.max_score, other.to_text()
    # the feedback names a coefficient of the other student's system (a term or gain with their number)
    failed = " ".join(c.message for c in other.checks if not c.passed and c.visibility == "visible")
    assert any(n in failed for n in _numbers(theirs)), (variant_label(theirs), failed)
