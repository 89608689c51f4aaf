"""Per-student variants of an exercise: declared next to its checks, picked per student, substituted everywhere.

An exercise's ``checks.toml`` may hold a ``[variants]`` table::

    [variants]
    constraints = ["v_cross - m"]          # formulas that must be > 0 (as a check's ``where``)
    [variants.params]
    m       = { book = 2.0,   range = [1.0, 4.0], step = 0.5 }
    v_cross = { book = 5.0,   set = [3.0, 4.0, 6.0, 7.0] }
    g0      = { book = -12.0, range = [-20.0, -6.0], step = 1.0 }

``book`` is the book's number: the default variant, shown to signed-out visitors and outside an
assignment with variants. Every other string of ``checks.toml`` (the plant's ``params``, a check's
``k_cl``, ``terms``, ``cases``, ...) and the statement's Markdown may then say ``{{m}}`` or a formula
of the names, ``{{2*sqrt(k_cl)}}``, with an optional Python format spec, ``{{g0:+g}}``: one
mechanism (:func:`substitute`) for TOML values and statement text. A TOML string that is exactly one
placeholder becomes the number; a placeholder inside a longer string (a formula, a label) becomes its
text. So the plant, the visible and hidden checks, their reference answers and the statement are all
built from the same numbers, with no per-exercise code.

An exercise the book states in letters (10.17: ``f = a x^2 xd xdd + b xd^2 + c sin x``) is answered
by formulas in the letters, which a posted answer solves for everyone. Its ``[variants]`` then names a
subfolder, ``numbers = "numbers"``, holding the same exercise for one system: checks.toml (without its
own ``[variants]``), statement.md and starter.py with ``{{a}}`` where the book says a. A student's
variant is graded on that folder (functions of the state alone, the student's numbers inside them);
the book's numbers keep the letters version.

A student's variant is :func:`pick_variant`: HMAC-SHA256 of the course secret over (assignment,
exercise, student) seeds a numpy Generator that draws every parameter; draws that break a constraint,
or that equal the book's numbers (a posted book answer must not solve a variant), are drawn again.
Only the numbers leave the server: student code gets what its functions are called with, never the
secret.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import re
from typing import Any, Mapping, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.grading.expr import evaluate

__all__ = ["VariantParam", "VariantSpec", "substitute", "substitute_text", "pick_variant", "variant_label",
           "PLACEHOLDER"]

#: ``{{formula}}`` or ``{{formula:format-spec}}`` (a formula holds no colon or braces).
PLACEHOLDER = re.compile(r"\{\{\s*([^{}:]+?)\s*(?::([^{}]*))?\}\}")
_WHOLE = re.compile(r"^\s*" + PLACEHOLDER.pattern + r"\s*$")
#: Draws tried before giving up on the constraints (then the book's numbers are used).
_TRIES = 500


class _Spec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class VariantParam(_Spec):
    """One variant parameter: the book's value and either a grid ``range`` + ``step`` or a ``set``."""

    book: float = Field(description="the book's number (the default variant)")
    range: Optional[tuple[float, float]] = Field(None, description="[low, high], both included")
    step: Optional[float] = Field(None, gt=0, description="grid spacing within range (numbers a student can write)")
    set: Optional[list[float]] = Field(None, min_length=1, description="the values to choose from")
    description: str = ""

    @model_validator(mode="after")
    def _one_kind(self) -> "VariantParam":
        if (self.range is None) == (self.set is None):
            raise ValueError("give either range (with step) or set")
        if self.range is not None:
            lo, hi = self.range
            if not lo <= hi:
                raise ValueError(f"range [{lo}, {hi}]: low must not exceed high")
            if self.step is None:
                raise ValueError("range needs a step (the variants are numbers on a grid)")
        return self

    def choices(self) -> list[float]:
        """Every value this parameter can take (a range's grid points, rounded to kill 0.1 + 0.2 noise)."""
        if self.set is not None:
            return [float(v) for v in self.set]
        lo, hi = self.range  # type: ignore[misc]
        n = int(math.floor((hi - lo) / self.step + 1e-9))  # type: ignore[operator]
        return [round(lo + k * self.step, 10) for k in range(n + 1)]  # type: ignore[operator]


class VariantSpec(_Spec):
    """The ``[variants]`` table: parameters and the constraints every variant must meet."""

    params: dict[str, VariantParam] = Field(default_factory=dict)
    constraints: list[str] = Field(default_factory=list, description="formulas of the names that must be > 0")
    numbers: Optional[str] = Field(
        None, pattern=r"^[a-z][a-z0-9_]*$",
        description="a subfolder holding the exercise for a student's numbers, for an exercise the book states "
                    "in letters: its checks.toml, statement.md and starter.py replace the folder's for every "
                    "variant but the book's (whose letters stay general)")

    @model_validator(mode="after")
    def _book_is_valid(self) -> "VariantSpec":
        bad = self.broken(self.book())
        if bad:
            raise ValueError(f"the book's numbers break the constraint(s) {bad}")
        return self

    @property
    def parametric(self) -> bool:
        return bool(self.params)

    def book(self) -> dict[str, float]:
        """The default variant: the book's numbers."""
        return {k: float(p.book) for k, p in self.params.items()}

    def broken(self, values: Mapping[str, float]) -> list[str]:
        """The constraints ``values`` do not meet (formulas that are not > 0)."""
        return [c for c in self.constraints if not float(evaluate(c, values)) > 0]

    def resolve(self, values: Optional[Mapping[str, Any]]) -> dict[str, float]:
        """The full set of numbers for ``values`` (None: the book's): every name, checked.

        Raises
        ------
        ValueError
            An unknown name, a value that is not a finite number, or a broken constraint.
        """
        out = self.book()
        for k, v in (values or {}).items():
            if k not in self.params:
                raise ValueError(f"variant: unknown parameter {k!r}; this exercise has {sorted(self.params) or 'none'}")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"variant: {k} must be a finite number, got {v!r}")
            out[k] = float(v)
        bad = self.broken(out)
        if bad:
            raise ValueError(f"variant {variant_label(out)} breaks the constraint(s) {bad}")
        return out


def _fmt_number(v: float, spec: Optional[str]) -> str:
    if spec:
        return format(v, spec)
    return format(v, ".6g")


def _eval_placeholder(expr: str, values: Mapping[str, float]) -> float:
    out = np.asarray(evaluate(expr, values), dtype=float)
    if out.size != 1 or not np.isfinite(out).all():
        raise ValueError(f"placeholder {{{{{expr}}}}} is not one finite number for {variant_label(values)}")
    return float(out.reshape(-1)[0])


def substitute_text(text: str, values: Mapping[str, float]) -> str:
    """``text`` with every ``{{formula[:spec]}}`` replaced by its number (``:.6g`` unless a spec is given)."""
    return PLACEHOLDER.sub(lambda m: _fmt_number(_eval_placeholder(m.group(1), values), m.group(2)), text)


def substitute(obj: Any, values: Mapping[str, float]) -> Any:
    """A parsed TOML document with its placeholders filled in (see the module docstring).

    A string that is exactly one placeholder becomes the float; other strings get their placeholders
    replaced by text; tables and arrays are walked, other values kept.
    """
    if isinstance(obj, str):
        whole = _WHOLE.match(obj)
        if whole and whole.group(2) is None:
            return _eval_placeholder(whole.group(1), values)
        return substitute_text(obj, values)
    if isinstance(obj, dict):
        return {k: substitute(v, values) for k, v in obj.items()}
    if isinstance(obj, list):
        return [substitute(v, values) for v in obj]
    return obj


def variant_label(values: Mapping[str, float]) -> str:
    """``"m = 3, v_cross = 7"``: a variant as one line for people."""
    return ", ".join(f"{k} = {v:.6g}" for k, v in values.items())


def pick_variant(spec: VariantSpec, secret: bytes, assignment_id: str, exercise_id: str,
                 student_id: str) -> dict[str, float]:
    """The student's numbers: a pure, deterministic function of its arguments.

    The seed is HMAC-SHA256(secret, JSON [assignment, exercise, student]) (the JSON array keeps
    ``("a", "bc")`` apart from ``("ab", "c")``); it seeds a :class:`numpy.random.Generator` that draws
    each parameter uniformly from its choices, in the order declared, until the constraints hold
    and the draw is not the book's. Without a draw in :data:`_TRIES` (or without parameters) the
    book's numbers are returned.
    """
    book = spec.book()
    if not spec.params:
        return book
    msg = json.dumps([assignment_id, exercise_id, student_id]).encode()
    digest = hmac.new(secret, msg, hashlib.sha256).digest()
    rng = np.random.default_rng(int.from_bytes(digest, "big"))
    choices = {k: p.choices() for k, p in spec.params.items()}
    for _ in range(_TRIES):
        values = {k: float(c[int(rng.integers(len(c)))]) for k, c in choices.items()}
        if values != book and not spec.broken(values):
            return values
    return book
