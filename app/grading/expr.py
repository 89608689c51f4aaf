"""Small trusted helpers: a safe arithmetic-expression evaluator and term diagnosis.

checks.toml files describe model terms as short formulas (``"3*thd**2"``)
so that feedback can name the term a student got wrong. These formulas are
written by instructors, but we still evaluate them with a whitelist over the
AST (numbers, names, + - * / **, unary minus and a few numpy functions)
instead of ``eval``.
"""

from __future__ import annotations

import ast
from typing import Mapping, Sequence

import numpy as np

__all__ = ["evaluate", "diagnose_terms", "Term"]

_FUNCS = {"sin": np.sin, "cos": np.cos, "tan": np.tan, "sqrt": np.sqrt, "exp": np.exp, "abs": np.abs,
          "sign": np.sign, "log": np.log, "minimum": np.minimum, "maximum": np.maximum}
_BIN = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide, ast.Pow: np.power}
_CONST = {"pi": np.pi}


def evaluate(expr: str, variables: Mapping[str, float | np.ndarray]) -> np.ndarray:
    """Evaluate the arithmetic formula ``expr`` with numpy semantics.

    Raises
    ------
    ValueError
        On syntax outside the whitelist or an unknown name (the message names it).
    """

    def ev(node: ast.AST):
        if isinstance(node, ast.Expression):
            return ev(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            return float(node.value)
        if isinstance(node, ast.Name):
            if node.id in variables:
                return np.asarray(variables[node.id], dtype=float)
            if node.id in _CONST:
                return _CONST[node.id]
            raise ValueError(f"unknown name {node.id!r} in formula {expr!r}; known: {', '.join(sorted(variables))}")
        if isinstance(node, ast.BinOp) and type(node.op) in _BIN:
            return _BIN[type(node.op)](ev(node.left), ev(node.right))
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            v = ev(node.operand)
            return -v if isinstance(node.op, ast.USub) else v
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in _FUNCS
                and not node.keywords):
            return _FUNCS[node.func.id](*[ev(a) for a in node.args])
        raise ValueError(f"formula {expr!r}: {ast.dump(node)[:60]} is not allowed")

    try:
        tree = ast.parse(expr, mode="eval")
    except SyntaxError as exc:
        raise ValueError(f"formula {expr!r} is not valid: {exc.msg}") from None
    with np.errstate(all="ignore"):
        return np.asarray(ev(tree), dtype=float)


class Term:
    """A named term of a model formula, e.g. ``Term("3 thetadot^2", "3*thd**2")``."""

    def __init__(self, name: str, expr: str, in_model: bool = True):
        self.name, self.expr, self.in_model = name, expr, in_model


def diagnose_terms(diff: np.ndarray, basis: np.ndarray, terms: Sequence[Term], what: str,
                   scale: float) -> list[str] | None:
    """Explain ``diff`` (student minus truth at the samples) as a combination of terms.

    Fits ``diff ~ sum_k c_k basis[:, k]`` by least squares. If the fit
    explains the difference (residual below 1e-6 of ``scale``), each term with
    a non-zero coefficient is named: c = -1 a missing term, c = -2 a term with
    the wrong sign, c = +1 a term counted twice, other c a wrong coefficient;
    terms marked ``in_model=False`` are extra terms the model lacks.
    Returns None when no combination of the terms explains the difference.
    """
    if basis.size == 0:
        return None
    coef, *_ = np.linalg.lstsq(basis, diff, rcond=None)
    resid = diff - basis @ coef
    if not np.max(np.abs(resid)) <= 1e-6 * max(scale, 1e-12):
        return None
    notes = []
    for c, term in zip(coef, terms):
        if abs(c) < 1e-6:
            continue
        if not term.in_model:
            scaled = term.name if abs(c - 1) < 1e-4 else f"{c:.3g} x {term.name}"
            notes.append(f"{what} contains {scaled}, a term the model does not have")
        elif abs(c + 1) < 1e-4:
            notes.append(f"{what} misses the term {term.name}")
        elif abs(c + 2) < 1e-4:
            notes.append(f"{what} has the term {term.name} with the wrong sign")
        elif abs(c - 1) < 1e-4:
            notes.append(f"{what} counts the term {term.name} twice")
        else:
            notes.append(f"{what} has the term {term.name} multiplied by {1 + c:.4g} instead of 1")
    return notes
