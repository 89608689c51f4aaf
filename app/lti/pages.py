"""The few HTML pages of the LTI flow: a refusal, the deep-linking picker, the self-posting form that carries a
deep-linking response back to the platform.

Small, self-contained pages (no script or style from elsewhere); every value is HTML-escaped. The self-posting
page runs one inline script, allowed by the nonce of its own Content-Security-Policy (:func:`autopost_csp`).
"""

from __future__ import annotations

import secrets
from html import escape
from typing import Iterable, Optional
from urllib.parse import urlsplit

from app.lti.deep_linking import Choice

__all__ = ["refusal_page", "problem_page", "picker_page", "autopost_page", "autopost_csp", "page_csp"]

_STYLE = ("body{font:16px/1.5 system-ui,sans-serif;max-width:46rem;margin:2rem auto;padding:0 1rem;color:#222}"
          "h1{font-size:1.4rem}.reason{background:#fdecea;border-left:4px solid #c62828;padding:.75rem 1rem}"
          "fieldset{border:1px solid #ccc;margin:1rem 0}label{display:block;padding:.15rem 0}"
          "button{font-size:1rem;padding:.4rem 1rem}small{color:#555}")


def _doc(title: str, body: str, head: str = "") -> str:
    return (f'<!doctype html><html lang="en"><head><meta charset="utf-8"><title>{escape(title)}</title>'
            f'<meta name="viewport" content="width=device-width, initial-scale=1"><style>{_STYLE}</style>{head}'
            f"</head><body>{body}</body></html>")


def page_csp(frame_ancestors: str) -> str:
    """The policy of the refusal and picker pages: nothing loads from anywhere, forms post only here."""
    return ("default-src 'none'; style-src 'unsafe-inline'; form-action 'self'; base-uri 'none'; "
            f"frame-ancestors {frame_ancestors}")


def refusal_page(reason: str) -> str:
    """The 401 page of a refused login or launch, naming the reason."""
    return problem_page("The launch from your course was refused", reason,
                        "Nothing was recorded and you are not signed in. Go back to your course and open the link "
                        "again; if it keeps failing, send this page's text to your instructor.")


def problem_page(heading: str, reason: str, advice: str = "") -> str:
    """A page saying what went wrong (``reason``, highlighted) and what to do (``advice``)."""
    body = f'<h1>{escape(heading)}</h1><p class="reason">{escape(reason)}</p>'
    if advice:
        body += f"<p>{escape(advice)}</p>"
    return _doc(heading, body)


def picker_page(items: Iterable[Choice], token: str, action: str, multiple: bool, title: Optional[str] = None) -> str:
    """The deep-linking picker: exercises and assignments to place in the LMS course.

    Parameters
    ----------
    items
        What can be chosen.
    token
        The one-time token of the pending request (a hidden field).
    action
        Where the form posts (``/lti/deep-link``).
    multiple
        Whether the platform accepts several items (checkboxes) or one (radio buttons).
    title
        The platform's title for the request, if any.
    """
    kind = "checkbox" if multiple else "radio"
    groups: dict[str, list[str]] = {"exercise": [], "assignment": []}
    for c in items:
        extra = f" <small>({len(c.exercises)} exercises)</small>" if c.kind == "assignment" else ""
        groups[c.kind].append(f'<label><input type="{kind}" name="item" value="{escape(c.key)}"> {escape(c.title)} '
                              f"<small>{c.score_maximum:g} points</small>{extra}</label>")
    sets = "".join(f"<fieldset><legend>{legend}</legend>{''.join(groups[k]) or '<p>none yet</p>'}</fieldset>"
                   for k, legend in (("exercise", "Exercises"), ("assignment", "Assignments")))
    body = (f"<h1>{escape(title or 'Add exercises to your course')}</h1>"
            "<p>Each choice becomes a link in the course with its own gradebook column; students who open it are "
            "signed in here, and their counted score (best or last, late penalty applied) goes back to that "
            "column.</p>"
            f'<form method="post" action="{escape(action)}"><input type="hidden" name="token" value="{escape(token)}">'
            f'{sets}<button type="submit">Add to the course</button></form>')
    return _doc("Choose exercises", body)


def autopost_csp(return_url: str, nonce: str, frame_ancestors: str) -> str:
    """The self-posting page's policy: its one inline script (by ``nonce``) and a form to the platform only."""
    p = urlsplit(return_url)
    origin = f"{p.scheme}://{p.netloc}"
    return (f"default-src 'none'; script-src 'nonce-{nonce}'; style-src 'unsafe-inline'; form-action {origin}; "
            f"base-uri 'none'; frame-ancestors {frame_ancestors}")


def autopost_page(return_url: str, fields: dict[str, str]) -> tuple[str, str]:
    """A page that posts ``fields`` to ``return_url`` at once (a button does it without JavaScript):
    ``(html, script nonce)``."""
    nonce = secrets.token_urlsafe(16)
    inputs = "".join(f'<input type="hidden" name="{escape(k)}" value="{escape(v)}">' for k, v in fields.items())
    body = (f'<form id="post" method="post" action="{escape(return_url)}">{inputs}'
            '<p>Returning to your course...</p><noscript><button type="submit">Continue</button></noscript></form>'
            f'<script nonce="{nonce}">document.getElementById("post").submit();</script>')
    return _doc("Returning to your course", body), nonce
