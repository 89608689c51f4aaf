"""Similar-submission report: pairs of files that are near-identical once names and layout are normalised.

This is a help for the instructor, not a verdict. Short exercises with one
natural answer (a single formula) make independent correct solutions look
alike; a flagged pair says only "look at these two side by side". Pass the
exercise's starter file as ``starter`` so that the code every student was
given does not count as shared.

How two files are compared
--------------------------
1. Each file is parsed with :mod:`ast`, its docstrings and other bare
   string statements removed, and written back with :func:`ast.unparse`,
   which erases comments and layout (spaces, line breaks, redundant
   parentheses, quote style); then it is tokenized with :mod:`tokenize`,
   indentation and statement ends kept as structure tokens. Reformatting
   changes nothing. (A file with a syntax error is tokenized as it is,
   comments and docstrings still dropped.)
2. Identifiers the student chose are renamed canonically, in order of first
   appearance (``v0``, ``v1``, ...), so a consistent renaming of variables,
   parameters and helper functions changes nothing. Keywords, builtins and
   attribute names after a dot (``math.sin``) are kept. Number literals are
   compared by value (``2.0`` and ``2.`` are the same), strings as one token.
3. The similarity of two token sequences is :class:`difflib.SequenceMatcher`'s
   ratio 2 M / T (M tokens in matching blocks, T tokens in both), in [0, 1];
   1.0 means the same program up to names and layout.
"""

from __future__ import annotations

import ast
import builtins
import difflib
import io
import keyword
import re
import tokenize
from typing import Hashable, Mapping, TypeVar

__all__ = ["normalize", "similarity", "similarity_pairs"]

K = TypeVar("K", bound=Hashable)

_BUILTINS = frozenset(dir(builtins))
_SKIP = {tokenize.COMMENT, tokenize.NL, tokenize.ENCODING, tokenize.ENDMARKER, tokenize.TYPE_COMMENT}
_FALLBACK = re.compile(r"[A-Za-z_]\w*|\d+\.?\d*(?:[eE][-+]?\d+)?|\S")


def _number(text: str) -> str:
    try:
        return repr(ast.literal_eval(text.replace("_", "")))
    except (ValueError, SyntaxError):
        return text


def _raw_tokens(source: str) -> list[tokenize.TokenInfo]:
    return list(tokenize.generate_tokens(io.StringIO(source).readline))


class _DropDocstrings(ast.NodeTransformer):
    """Remove statements that are a bare string (docstrings, strings used as comments)."""

    def generic_visit(self, node: ast.AST) -> ast.AST:
        super().generic_visit(node)
        for field in ("body", "orelse", "finalbody"):
            stmts = getattr(node, field, None)
            if isinstance(stmts, list) and stmts and isinstance(stmts[0], ast.stmt):
                kept = [st for st in stmts if not (isinstance(st, ast.Expr) and isinstance(st.value, ast.Constant)
                                                   and isinstance(st.value.value, str))]
                setattr(node, field, kept or [ast.Pass()])
        return node


def _canonical_source(source: str) -> str:
    """The program as :func:`ast.unparse` writes it, without docstrings; the source itself if it does not parse.

    Unparsing erases the layout (spaces, line breaks, redundant parentheses,
    quote style, comments) before the tokens are compared.
    """
    try:
        tree = ast.parse(source)
    except (SyntaxError, ValueError, RecursionError):
        return source
    try:
        return ast.unparse(_DropDocstrings().visit(tree))
    except (RecursionError, ValueError):
        return source


def normalize(source: str) -> list[str]:
    """The file as a list of normalised tokens (see the module docstring).

    A file that does not tokenize (a syntax error) falls back to a plain
    split into words and symbols, still with canonical names.
    """
    source = _canonical_source(source)
    names: dict[str, str] = {}

    def canon(name: str) -> str:
        if keyword.iskeyword(name) or keyword.issoftkeyword(name) or name in _BUILTINS:
            return name
        if name not in names:
            names[name] = f"v{len(names)}"
        return names[name]

    try:
        toks = _raw_tokens(source)
    except (tokenize.TokenError, IndentationError, SyntaxError):
        out = []
        prev = ""
        for m in _FALLBACK.finditer(re.sub(r"#[^\n]*", "", source)):
            t = m.group()
            if t[0].isalpha() or t[0] == "_":
                t = t if prev == "." else canon(t)
            elif t[0].isdigit():
                t = _number(t)
            out.append(t)
            prev = m.group()
        return out
    out: list[str] = []
    line_start = True  # at the start of a logical line (a bare string there is a docstring)
    prev = ""
    i = 0
    while i < len(toks):
        tok = toks[i]
        kind = tok.type
        if kind in _SKIP:
            i += 1
            continue
        if kind == tokenize.STRING or kind == getattr(tokenize, "FSTRING_START", -1):
            # A statement made of a string alone (docstring, commented-out code in quotes): drop it.
            j = i
            if kind != tokenize.STRING:  # an f-string: skip to its end
                depth = 0
                while j < len(toks):
                    if toks[j].type == tokenize.FSTRING_START:
                        depth += 1
                    elif toks[j].type == tokenize.FSTRING_END:
                        depth -= 1
                        if depth == 0:
                            break
                    j += 1
            k = j + 1
            while k < len(toks) and toks[k].type in (tokenize.STRING, tokenize.NL, tokenize.COMMENT):
                k += 1  # implicitly concatenated strings
            if line_start and (k >= len(toks) or toks[k].type in (tokenize.NEWLINE, tokenize.ENDMARKER)):
                i = k + 1
                continue
            out.append("S")
            prev, line_start, i = "S", False, k
            continue
        if kind == tokenize.NAME:
            t = tok.string if prev == "." else canon(tok.string)
        elif kind == tokenize.NUMBER:
            t = _number(tok.string)
        elif kind == tokenize.NEWLINE:
            t = ";"
        elif kind == tokenize.INDENT:
            t = "{"
        elif kind == tokenize.DEDENT:
            t = "}"
        else:
            t = tok.string
        out.append(t)
        prev = tok.string
        line_start = kind in (tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT)
        i += 1
    # Drop the structure tokens a removed docstring leaves behind (an empty ";" run).
    cleaned: list[str] = []
    for t in out:
        if t == ";" and (not cleaned or cleaned[-1] in (";", "{")):
            continue
        cleaned.append(t)
    return cleaned


def _minus_starter(tokens: list[str], starter: list[str]) -> list[str]:
    """The tokens not inside blocks shared with the starter file (what the student wrote)."""
    if not starter:
        return tokens
    sm = difflib.SequenceMatcher(None, starter, tokens, autojunk=False)
    keep = [True] * len(tokens)
    for blk in sm.get_matching_blocks():
        if blk.size >= 8:  # a run long enough to be copied from the starter, not a coincidence
            for j in range(blk.b, blk.b + blk.size):
                keep[j] = False
    return [t for t, k in zip(tokens, keep) if k]


def similarity(a: str, b: str) -> float:
    """Similarity in [0, 1] of two source files after normalisation (1: same up to names and layout)."""
    ta, tb = normalize(a), normalize(b)
    if not ta and not tb:
        return 1.0
    return difflib.SequenceMatcher(None, ta, tb, autojunk=False).ratio()


def similarity_pairs(sources: Mapping[K, str], threshold: float = 0.9, *, starter: str | None = None,
                     min_tokens: int = 5) -> list[tuple[K, K, float]]:
    """Pairs of submissions (of one exercise) whose normalised code is at least ``threshold`` similar.

    Parameters
    ----------
    sources
        Key (a submission or student id) -> source text.
    threshold
        Lowest similarity reported, in (0, 1].
    starter
        The exercise's starter file: code shared with it is left out before comparing.
    min_tokens
        Files with fewer normalised tokens than this (after removing the starter) are
        skipped: an empty or untouched file is "similar" to every other one.

    Returns
    -------
    list of (key_a, key_b, similarity)
        Most similar first; ``key_a`` comes before ``key_b`` in ``sources``.

    Raises
    ------
    ValueError
        If ``threshold`` is not in (0, 1].
    """
    if not 0.0 < threshold <= 1.0:
        raise ValueError(f"threshold must be in (0, 1], got {threshold}")
    base = normalize(starter) if starter else []
    order = {k: i for i, k in enumerate(sources)}
    groups: dict[tuple[str, ...], list[K]] = {}  # identical normalised files are compared once
    for k in sources:
        toks = tuple(_minus_starter(normalize(sources[k]), base))
        if len(toks) >= min_tokens:
            groups.setdefault(toks, []).append(k)
    out: list[tuple[K, K, float]] = []

    def add(a: K, b: K, r: float) -> None:
        out.append((a, b, r) if order[a] < order[b] else (b, a, r))

    for members in groups.values():
        for i, a in enumerate(members):
            for b in members[i + 1:]:
                add(a, b, 1.0)
    uniq = list(groups)
    for i, ta in enumerate(uniq):
        sm = difflib.SequenceMatcher(None, autojunk=False)
        sm.set_seq2(ta)  # seq2 is the one SequenceMatcher indexes: reuse it for every partner
        for tb in uniq[i + 1:]:
            sm.set_seq1(tb)
            # Cheap upper bounds first (length, then multiset), the exact ratio only if they pass.
            if sm.real_quick_ratio() < threshold or sm.quick_ratio() < threshold:
                continue
            r = sm.ratio()
            if r >= threshold:
                for a in groups[ta]:
                    for b in groups[tb]:
                        add(a, b, round(r, 6))
    out.sort(key=lambda p: (-p[2], order[p[0]], order[p[1]]))
    return out
