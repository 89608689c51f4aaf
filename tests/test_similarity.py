"""The similar-submission report: copies hidden by renaming and reformatting are flagged,
independent solutions are not, and comments, docstrings and the starter file do not count."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.course.similarity import normalize, similarity, similarity_pairs

ROOT = Path(__file__).resolve().parents[1]
SOL_10_10 = (ROOT / "solutions" / "exercise_10_10.py").read_text()
STARTER_10_10 = (ROOT / "exercises" / "exercise_10_10" / "starter.py").read_text()

# The reference solution of 10.10 with every name changed, comments and a docstring added,
# other quotes, spacing, line breaks inside brackets and number spellings (2. for 2.0).
DISGUISED = '''
"""My own work, honestly."""
import math

def alpha(position, velocity):
    # the mass multiplies the servo's output
    return 2.

def beta(position,velocity):
    """Everything else in the equation of motion."""
    return (5.0*position*velocity
            -12.0)

def gains():
    return 20.0 , 2.0*math.sqrt( 20.0 )   # critically damped
'''

# An independent, correct solution written differently.
INDEPENDENT = '''import numpy as np

K_CL = 20.0


def alpha(x, xd):
    mass = 2.0
    return mass


def beta(x, xd):
    nonlinear = 5.0 * x * xd
    constant_force = -12.0
    return nonlinear + constant_force


def gains():
    kp = K_CL
    kv = 2.0 * np.sqrt(kp)
    return kp, kv
'''

# A copy with one term changed (the kind of small edit a copier makes).
EDITED = SOL_10_10.replace("5.0 * x * xd - 12.0", "5.0 * x * xd - 11.0").replace("x, xd", "a, b")


def test_normalisation_ignores_names_comments_docstrings_and_layout():
    assert normalize(DISGUISED) == normalize(SOL_10_10)
    assert similarity(DISGUISED, SOL_10_10) == 1.0
    # Renaming is canonical, not a blanket "NAME": swapping which argument is used matters.
    swapped = SOL_10_10.replace("5.0 * x * xd", "5.0 * xd * xd")
    assert normalize(swapped) != normalize(SOL_10_10)
    # Attribute names and builtins are kept: math.sqrt is not math.cos.
    assert normalize("import math\ny = math.sqrt(abs(2))") != normalize("import math\ny = math.cos(abs(2))")
    assert normalize("a = 1\nb = a") == normalize("p = 1\nq = p") != normalize("p = 1\nq = 1")


def test_pairs_flag_the_disguised_copy_not_the_independent_solution():
    sources = {"alice": SOL_10_10, "bob": DISGUISED, "carol": INDEPENDENT, "dave": EDITED,
               "erin": (ROOT / "solutions" / "exercise_10_18.py").read_text()}
    pairs = similarity_pairs(sources, threshold=0.9)
    found = {(a, b): s for a, b, s in pairs}
    assert found[("alice", "bob")] == 1.0
    assert ("alice", "dave") in found and ("bob", "dave") in found and 0.9 <= found[("alice", "dave")] < 1.0
    assert not any("carol" in p or "erin" in p for p in found), found
    assert [s for _, _, s in pairs] == sorted((s for _, _, s in pairs), reverse=True)  # most similar first
    assert similarity(SOL_10_10, INDEPENDENT) < 0.75
    # A lower threshold lets the independent solution in, as a weaker similarity.
    low = {(a, b): s for a, b, s in similarity_pairs(sources, threshold=0.3)}
    assert ("alice", "carol") in low and low[("alice", "carol")] < found[("alice", "dave")]


def test_starter_code_and_untouched_files_do_not_count():
    # Two students who only handed back the starter file are not a "copy" of each other.
    sources = {"a": STARTER_10_10, "b": STARTER_10_10, "c": SOL_10_10}
    assert similarity_pairs(sources, threshold=0.9, starter=STARTER_10_10) == []
    assert ("a", "b", 1.0) in similarity_pairs(sources, threshold=0.9)  # without the starter they would be


def test_syntax_errors_and_bad_threshold():
    broken_a = "def alpha(x, xd:\n    return 2.0  # broken\n"
    broken_b = "def alpha(pos, vel:\n    return 2.0\n"
    assert normalize(broken_a) == normalize(broken_b)
    assert similarity_pairs({1: broken_a, 2: broken_b}, threshold=0.9) == [(1, 2, 1.0)]
    for bad in (0.0, 1.5, -1):
        with pytest.raises(ValueError, match="threshold must be in"):
            similarity_pairs({}, threshold=bad)
    assert similarity_pairs({}, 0.9) == [] and similarity("", "") == 1.0
