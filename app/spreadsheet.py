"""CSV cells that a spreadsheet will not run as formulas (CSV injection, OWASP's rule).

Every CSV the app writes passes its cells through :func:`safe_cell`: text that starts with ``=``,
``+``, ``-``, ``@``, a tab or a carriage return gets a leading apostrophe, so Excel, LibreOffice and
Google Sheets show it as text instead of evaluating it (a roster name such as
``=HYPERLINK("http://.../?leak="&A1;"click")`` would otherwise run in the instructor's gradebook).
Numbers stay numbers: ints and floats, and text that is a plain number (``-1.5``), are left alone.
"""

from __future__ import annotations

import csv
import io
import re
from typing import Any, Iterable, Sequence

__all__ = ["FORMULA_PREFIXES", "safe_cell", "safe_row", "write_csv"]

#: What makes a spreadsheet read a cell as a formula (or shift it into one).
FORMULA_PREFIXES = ("=", "+", "-", "@", "\t", "\r")
#: A plain decimal number, nothing around it (float() would also take "\t5" and "inf").
_NUMBER = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?\Z")


def safe_cell(value: Any) -> Any:
    """``value``, with an apostrophe in front when it is text a spreadsheet would evaluate."""
    if not isinstance(value, str) or not value.startswith(FORMULA_PREFIXES) or _NUMBER.match(value):
        return value  # not text, harmless text, or a number written as text ("-1.5", "+3")
    return "'" + value


def safe_row(row: Iterable[Any]) -> list[Any]:
    """Every cell of ``row`` through :func:`safe_cell`."""
    return [safe_cell(v) for v in row]


def write_csv(header: Sequence[Any], rows: Iterable[Iterable[Any]]) -> str:
    """CSV text (``\\n`` line ends) of ``header`` and ``rows``, every cell made safe."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(safe_row(header))
    for r in rows:
        w.writerow(safe_row(r))
    return buf.getvalue()
