"""Ambiguous requests are refused with 400 before anything reads them: two Content-Type headers (the body
guard read the last, FastAPI the first, so a NaN body slipped past the guard), two Content-Length headers,
a Content-Length that disagrees with the body, or Content-Length with Transfer-Encoding."""

from __future__ import annotations

import asyncio
import json
from concurrent.futures import ThreadPoolExecutor

import pytest

from app.api.middleware import BodyGuard


async def _call(headers: list[tuple[bytes, bytes]], body: bytes) -> tuple[int, dict, bool]:
    reached = []

    async def app(scope, receive, send):
        reached.append(True)
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"{}"})

    sent: list[dict] = []

    async def receive():
        return {"type": "http.request", "body": body, "more_body": False}

    async def send(message):
        sent.append(message)

    scope = {"type": "http", "method": "POST", "path": "/api/simulations", "headers": headers}
    await BodyGuard(app, max_bytes=10_000)(scope, receive, send)
    status = sent[0]["status"]
    payload = json.loads(b"".join(m.get("body", b"") for m in sent if m["type"] == "http.response.body"))
    return status, payload, bool(reached)


def run(headers, body):
    # a thread of its own: the browser tests' Playwright may have left an event loop in this one
    with ThreadPoolExecutor(1) as pool:
        return pool.submit(asyncio.run, _call(headers, body)).result()


NAN = b'{"duration": NaN}'


@pytest.mark.parametrize("headers,body,where", [
    ([(b"content-type", b"application/json"), (b"content-type", b"text/plain")], NAN, "content-type"),
    ([(b"content-type", b"text/plain"), (b"Content-Type", b"application/json")], NAN, "content-type"),
    ([(b"content-length", b"17"), (b"content-length", b"17")], NAN, "content-length"),
    ([(b"content-type", b"application/json"), (b"content-length", b"5")], NAN, "content-length"),
    ([(b"content-type", b"application/json"), (b"content-length", b"17"), (b"transfer-encoding", b"chunked")],
     NAN, "content-length"),
])
def test_ambiguous_requests_get_400_and_never_reach_the_app(headers, body, where):
    status, payload, reached = run(headers, body)
    assert status == 400 and not reached, payload
    assert payload["detail"][0]["loc"] == ["header", where] and payload["detail"][0]["type"] == "ambiguous_request"


def test_a_plain_request_passes_and_nan_is_still_refused():
    ok = run([(b"content-type", b"application/json"), (b"content-length", b"2")], b"{}")
    assert ok[0] == 200 and ok[2]
    nan = run([(b"content-type", b"application/json"), (b"content-length", str(len(NAN)).encode())], NAN)
    assert nan[0] == 422 and not nan[2] and nan[1]["detail"][0]["loc"] == ["body", "duration"]
