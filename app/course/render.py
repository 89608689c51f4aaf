"""Exercise statements: Markdown with LaTeX math rendered to HTML + MathML on the server.

The statements (``exercises/<id>/statement.md``) are written in Markdown with
``$...$`` (inline) and ``$$...$$`` (display) LaTeX. markdown-it-py parses the
Markdown, its dollarmath plugin (mdit-py-plugins) finds the math and
latex2mathml turns each formula into a ``<math>`` element, so the browser
needs no math library and nothing is fetched at run time.

Raw HTML in a statement is escaped, except ``<svg>...</svg>`` blocks: the
exercise authors' diagrams (trusted repository content, never student input).
"""

from __future__ import annotations

import html
import re
import uuid
from functools import lru_cache

from latex2mathml.converter import convert
from markdown_it import MarkdownIt
from mdit_py_plugins.dollarmath import dollarmath_plugin

__all__ = ["render_statement", "latex_to_mathml"]

_SVG = re.compile(r"<svg\b.*?</svg>", re.DOTALL | re.IGNORECASE)


def latex_to_mathml(latex: str, display: bool = False) -> str:
    """One LaTeX formula as a MathML ``<math>`` element.

    A formula latex2mathml cannot parse is shown as its escaped source in
    ``<code class="math-error">`` rather than failing the whole statement.
    """
    try:
        return convert(latex, display="block" if display else "inline")
    except Exception:  # noqa: BLE001 - the library raises many types for bad LaTeX
        return f'<code class="math-error">{html.escape(latex)}</code>'


def _math(content: str, options: dict) -> str:
    return latex_to_mathml(content, bool(options.get("display_mode")))


@lru_cache(maxsize=1)
def _parser() -> MarkdownIt:
    # html=False: raw HTML is escaped (the SVG diagrams are put back afterwards).
    md = MarkdownIt("commonmark", {"html": False}).enable("table")
    dollarmath_plugin(md, renderer=_math, allow_digits=False, double_inline=True)
    return md


def render_statement(markdown: str) -> str:
    """Render a statement's Markdown to HTML with MathML formulas.

    Parameters
    ----------
    markdown
        The statement: CommonMark + tables, ``$...$`` and ``$$...$$`` LaTeX,
        optionally inline ``<svg>`` diagrams.

    Returns
    -------
    str
        HTML; every formula a ``<math>`` element (``display="block"`` for ``$$``).
    """
    svgs: dict[str, str] = {}

    def stash(m: re.Match[str]) -> str:
        key = f"SVGBLOCK{uuid.uuid4().hex}"
        svgs[key] = m.group(0)
        return f"\n\n{key}\n\n"

    text = _SVG.sub(stash, markdown)
    out = _parser().render(text)
    for key, svg in svgs.items():
        out = out.replace(f"<p>{key}</p>", f'<figure class="diagram">{svg}</figure>').replace(key, "")
    return out
