"""Small trusted helpers: a safe arithmetic-expression evaluator and term diagnosis.

checks.toml files describe model terms as short formulas (``"3*thd**2"``)
so that feedback can name the term a student got wrong. These formulas are
written by instructors, but we still evaluate them with a whitelist over the
AST (numbers, names, + - * / **, unary minus and a few numpy functions)
instead of ``eval``.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from typing import Mapping, Optional, Sequence

import numpy as np

__all__ = ["evaluate", "diagnose_terms", "fit_terms", "fit_factors", "TermFit", "Term"]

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
    """A named term of a model formula, e.g. ``Term("3 thetadot^2", "3*thd**2")``.

    ``in_model=False`` marks a plausible wrong term the model lacks; if it
    names a model term in ``variant_of`` it is a wrong *form* of that term
    (``sin(theta)`` not divided by m, say), which costs that one term's credit.
    """

    def __init__(self, name: str, expr: str, in_model: bool = True, variant_of: Optional[str] = None):
        self.name, self.expr, self.in_model, self.variant_of = name, expr, in_model, variant_of


@dataclass(frozen=True)
class TermFit:
    """How a student's formula differs from the model, term by term.

    Attributes
    ----------
    notes
        One sentence per term that is wrong, missing or extra.
    wrong
        Names of the model terms the student got wrong (a wrong form counts
        against the term it replaces; an extra term counts on its own).
    share
        Fraction of the model's terms that are right: the partial credit a
        teacher gives for a formula with some terms wrong.
    """

    notes: list[str]
    wrong: list[str]
    share: float


def fit_terms(diff: np.ndarray, basis: np.ndarray, terms: Sequence[Term], what: str,
              scale: float) -> TermFit | None:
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
    notes: list[str] = []
    wrong: list[str] = []
    for c, term in zip(coef, terms):
        if abs(c) < 1e-6:
            continue
        if not term.in_model:
            scaled = term.name if abs(c - 1) < 1e-4 else f"{c:.3g} x {term.name}"
            if term.variant_of is not None:
                notes.append(f"{what} has {scaled} where it should have {term.variant_of}")
            else:
                notes.append(f"{what} contains {scaled}, a term the model does not have")
            wrong.append(term.variant_of or term.name)
            continue
        if abs(c + 1) < 1e-4:
            if not any(t.variant_of == term.name and abs(k) >= 1e-6 for k, t in zip(coef, terms)):
                notes.append(f"{what} misses the term {term.name}")
        elif abs(c + 2) < 1e-4:
            notes.append(f"{what} has the term {term.name} with the wrong sign")
        elif abs(c - 1) < 1e-4:
            notes.append(f"{what} counts the term {term.name} twice")
        else:
            notes.append(f"{what} has the term {term.name} multiplied by {1 + c:.4g} instead of 1")
        wrong.append(term.name)
    wrong = list(dict.fromkeys(wrong))
    n_model = sum(1 for t in terms if t.in_model)
    share = max(0.0, (n_model - len(wrong)) / n_model) if n_model else 0.0
    return TermFit(notes, wrong, share)


def diagnose_terms(diff: np.ndarray, basis: np.ndarray, terms: Sequence[Term], what: str,
                   scale: float) -> list[str] | None:
    """The sentences of :func:`fit_terms`, or None when the terms do not explain ``diff``."""
    fit = fit_terms(diff, basis, terms, what, scale)
    return None if fit is None else fit.notes


def fit_factors(got: np.ndarray, truth: np.ndarray, factors: Sequence[Term], np_values: Sequence[np.ndarray],
                what: str) -> TermFit | None:
    """Explain a wrong product formula factor by factor: ``got / truth = k prod_j f_j ** c_j``.

    ``truth`` is the product of the model factors (``in_model``) at the probe
    states; ``np_values[j]`` is factor j there. The exponents come from a
    least-squares fit of ``log|got / truth|``; the fit explains the answer if
    its residual is below 1e-6 and the sign of ``got`` then follows. Each
    factor with a non-zero exponent is named (c = -1 missing, +1 twice, -2
    inverted, other c a wrong power; a wrong form ``variant_of`` a factor costs
    that factor); a constant multiplier k != 1 and a flipped sign count as one
    wrong factor each. Returns None when the factors do not explain the answer, or when the answer
    depends on none of them.
    """
    got, truth = np.asarray(got, dtype=float), np.asarray(truth, dtype=float)
    values = [np.broadcast_to(np.asarray(v, dtype=float), truth.shape) for v in np_values]
    usable = (np.abs(truth) > 1e-12) & (np.abs(got) > 1e-12) & np.all([np.abs(v) > 1e-12 for v in values], axis=0)
    if usable.sum() < len(factors) + 2 or np.any((np.abs(got) <= 1e-12) & (np.abs(truth) > 1e-12)):
        return None
    with np.errstate(all="ignore"):
        y = np.log(np.abs(got[usable] / truth[usable]))
        basis = np.column_stack([np.ones(int(usable.sum()))] + [np.log(np.abs(v[usable])) for v in values])
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    if not np.max(np.abs(y - basis @ coef)) <= 1e-6:
        return None
    powers = np.round(coef[1:])
    sign = np.sign(got[usable]) * np.sign(truth[usable]) * np.prod(
        [np.where(np.abs(c - p) < 1e-6 and p % 2, np.sign(v[usable]), 1.0) for c, p, v in zip(coef[1:], powers, values)],
        axis=0)
    if np.ptp(sign) != 0:
        return None
    notes: list[str] = []
    wrong: list[str] = []
    for c, term in zip(coef[1:], factors):
        if abs(c) < 1e-6:
            continue
        if not term.in_model:
            power = "" if abs(c - 1) < 1e-4 else f" to the power {c:.3g}"
            notes.append(f"{what} has {term.name}{power} where the answer has {term.variant_of}"
                         if term.variant_of else f"{what} has a factor {term.name}{power} the answer does not have")
            wrong.append(term.variant_of or term.name)
            continue
        if abs(c + 1) < 1e-4:
            if not any(t.variant_of == term.name and abs(k) >= 1e-6 for k, t in zip(coef[1:], factors)):
                notes.append(f"{what} misses the factor {term.name}")
        elif abs(c - 1) < 1e-4:
            notes.append(f"{what} has the factor {term.name} twice")
        elif abs(c + 2) < 1e-4:
            notes.append(f"{what} has the factor {term.name} upside down")
        else:
            notes.append(f"{what} has the factor {term.name} to the power {1 + c:.3g} instead of 1")
        wrong.append(term.name)
    wrong = list(dict.fromkeys(wrong))
    k = float(np.exp(coef[0]))
    if abs(k - 1.0) > 1e-4:
        notes.append(f"{what} is off by a constant factor of about {k:.3g}")
        wrong.append("a constant factor")
    if sign[0] < 0:
        notes.append(f"{what} has the wrong sign")
        wrong.append("the sign")
    n_model = sum(1 for t in factors if t.in_model)
    missing = sum(1 for c, t in zip(coef[1:], factors) if t.in_model and abs(c + 1) < 1e-4)
    if n_model and missing == n_model:
        return None  # the answer depends on none of the factors (a constant, say): naming each explains nothing
    share = max(0.0, (n_model - len(wrong)) / n_model) if n_model else 0.0
    return TermFit(notes, wrong, share)
