"""Request-body guard: a size limit (413), unambiguous framing (400) and strict JSON (no NaN/Infinity,
bounded nesting).

Python's :func:`json.loads`, which FastAPI uses, accepts the non-standard
tokens ``NaN``, ``Infinity`` and ``-Infinity`` and turns ``1e999`` into
``inf``. JSON has no such numbers, and a non-finite value must never reach
the simulator, so this ASGI middleware rejects them with a 422 naming where
in the body they are, before the application sees the request.
"""

from __future__ import annotations

import json
import math
from typing import Any

from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

__all__ = ["BodyGuard", "SecurityHeaders", "find_non_finite", "MAX_DEPTH", "content_security_policy"]

#: Deepest nesting of arrays/objects accepted in a body.
MAX_DEPTH = 64


class _NonFinite:
    __slots__ = ("token",)

    def __init__(self, token: str):
        self.token = token


def _parse_float(s: str) -> Any:
    x = float(s)
    return x if math.isfinite(x) else _NonFinite(s)


def find_non_finite(doc: Any, max_depth: int = MAX_DEPTH) -> tuple[list[Any], str] | None:
    """Path and problem of the first non-finite number or over-deep nesting in a parsed body, else None."""
    stack: list[tuple[Any, list[Any]]] = [(doc, [])]
    while stack:
        node, path = stack.pop()
        if isinstance(node, _NonFinite):
            return path, (f"{node.token} is not a valid JSON number; only finite numbers are allowed")
        if isinstance(node, (dict, list)):
            if len(path) >= max_depth:
                return path, f"nested deeper than {max_depth} levels"
            items = node.items() if isinstance(node, dict) else enumerate(node)
            stack.extend((v, path + [k]) for k, v in items)
    return None


def _error(status: int, loc: list[Any], msg: str, type_: str) -> JSONResponse:
    where = ".".join(str(x) for x in loc)
    return JSONResponse(status_code=status, content={"message": f"{where}: {msg}",
                                                      "detail": [{"loc": loc, "msg": msg, "type": type_}]})


class BodyGuard:
    """ASGI middleware: buffer the body up to ``max_bytes`` and check it before the app runs."""

    def __init__(self, app: ASGIApp, max_bytes: int):
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        raw = [(k.lower(), v) for k, v in scope.get("headers", [])]
        # An ambiguous request is refused, never passed around the guard: with two Content-Type headers
        # this guard and FastAPI used to read different ones (the last and the first).
        for name in (b"content-type", b"content-length"):
            n = sum(1 for k, _ in raw if k == name)
            if n > 1:
                await _error(400, ["header", name.decode()], f"sent {n} times; send it once",
                             "ambiguous_request")(scope, receive, send)
                return
        headers = dict(raw)
        if b"content-length" in headers and b"transfer-encoding" in headers:
            await _error(400, ["header", "content-length"], "sent together with Transfer-Encoding; send one",
                         "ambiguous_request")(scope, receive, send)
            return
        too_big = _error(413, ["body"], f"the request body exceeds the limit of {self.max_bytes} bytes",
                         "request_too_large")
        length = headers.get(b"content-length")
        if length is not None:
            try:
                if int(length) > self.max_bytes:
                    await too_big(scope, receive, send)
                    return
            except ValueError:
                await _error(400, ["header", "content-length"], "not a number", "bad_request")(scope, receive, send)
                return
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":  # the client went away
                return
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_bytes:
                await too_big(scope, receive, send)
                return
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        if length is not None and int(length) != len(body):
            await _error(400, ["header", "content-length"], f"says {int(length)} bytes but the body has {len(body)}",
                         "ambiguous_request")(scope, receive, send)
            return
        ctype = headers.get(b"content-type", b"").decode("latin-1").lower()
        if body.strip() and ("json" in ctype or not ctype):
            try:
                doc = json.loads(body, parse_constant=_NonFinite, parse_float=_parse_float)
            except RecursionError:
                await _error(422, ["body"], f"nested too deeply (at most {MAX_DEPTH} levels)",
                             "json_invalid")(scope, receive, send)
                return
            except (ValueError, UnicodeDecodeError) as exc:
                await _error(422, ["body"], f"invalid JSON: {exc}", "json_invalid")(scope, receive, send)
                return
            bad = find_non_finite(doc)
            if bad is not None:
                path, msg = bad
                await _error(422, ["body", *path], msg, "finite_number")(scope, receive, send)
                return

        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


#: Pages that carry their own inline start-up script (Swagger UI, ReDoc from fastapi-offline) or are a
#: download meant to be opened from disk (the exported animation): no page CSP for them.
_NO_PAGE_CSP = ("/docs", "/redoc", "/api/viz/export")


def content_security_policy(frame_ancestors: str = "'none'") -> str:
    """The pages' policy: scripts only from this server (no inline script, no eval), styles from here and
    inline style attributes (the pages set sizes and colours on elements), images also as data:/blob: URLs
    (plot and 3-D exports), requests only to this server; framing only by ``frame_ancestors``."""
    return "; ".join([
        "default-src 'self'", "script-src 'self'", "style-src 'self' 'unsafe-inline'",
        "img-src 'self' data: blob:", "font-src 'self' data:", "connect-src 'self'", "worker-src 'self' blob:",
        "object-src 'none'", "base-uri 'self'", "form-action 'self'", f"frame-ancestors {frame_ancestors}"])


class SecurityHeaders:
    """ASGI middleware: ``X-Content-Type-Options: nosniff`` and a referrer policy on every answer, and the
    Content-Security-Policy of :func:`content_security_policy` on the HTML pages."""

    def __init__(self, app: ASGIApp, frame_ancestors: str = "'none'"):
        self.app = app
        self.csp = content_security_policy(frame_ancestors).encode()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path = scope.get("path", "")
        page_csp = not path.startswith(_NO_PAGE_CSP)

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                names = {k.lower() for k, _ in headers}
                extra = [(b"x-content-type-options", b"nosniff"), (b"referrer-policy", b"same-origin")]
                ctype = next((v for k, v in headers if k.lower() == b"content-type"), b"")
                if page_csp and ctype.startswith(b"text/html"):
                    extra.append((b"content-security-policy", self.csp))
                headers += [(k, v) for k, v in extra if k not in names]
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, send_with_headers)
