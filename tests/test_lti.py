"""LTI 1.3 (issue 20): registration, the tool's JWKS, OIDC login, launch and its rejections, deep linking and
score passback, against a platform on loopback that these tests run.

The platform (:class:`Platform`) is written here on PyJWT and cryptography, independent of ``app/lti``: its own
RSA key, a JWKS endpoint, an OAuth 2 token endpoint that verifies the tool's client assertion against the
tool's ``/lti/jwks``, and a line item's scores endpoint; a real HTTP server on 127.0.0.1 (port 0) in a thread.
Its authorization endpoint is played by the test: it reads the login redirect's parameters and posts the
id_token back, as a browser would. The grader is a fake scoring by a marker in the source (``SCORE = 0.5``).
Every test runs on SQLite and on the local PostgreSQL server (a fresh schema; skipped when it is not there,
a failure under CI=true).
"""

from __future__ import annotations

import contextlib
import json
import re
import stat
import threading
import time
import uuid
from datetime import datetime, timedelta, timezone
from html import unescape
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, Callable, Optional
from urllib.parse import parse_qs, urlsplit

import jwt
import pytest
import sqlalchemy
from cryptography.hazmat.primitives.asymmetric import rsa
from fastapi.testclient import TestClient
from jwt.algorithms import RSAAlgorithm

import app.store.migrate as migrate
from app.grading import Report, load_exercise
from app.grading.report import CheckResult
from app.store import Store
from app.store.course_models import SessionRow, StudentRow
from app.store.lti_models import LtiNonceRow, LtiPassbackRow, LtiUserRow
from test_api_support import client_for, fresh_schema, postgres_url_or_skip, settings_for, wait_until

EX = "exercise_10_10"
LTI = "https://purl.imsglobal.org/spec/lti/claim/"
DL = "https://purl.imsglobal.org/spec/lti-dl/claim/"
AGS = "https://purl.imsglobal.org/spec/lti-ags/claim/"
SCORE_SCOPE = "https://purl.imsglobal.org/spec/lti-ags/scope/score"
INSTRUCTOR = "http://purl.imsglobal.org/vocab/lis/v2/membership#Instructor"
LEARNER = "http://purl.imsglobal.org/vocab/lis/v2/membership#Learner"


def fake_grader(ex, source: str, only):
    """Every selected check gets SCORE x its points."""
    m = re.search(r"SCORE\s*=\s*([0-9.]+)", source)
    frac = float(m.group(1)) if m else 0.0
    out = [CheckResult(c.name, c.type, round(frac * c.points, 6), float(c.points), frac >= 1, "ok", c.visibility)
           for c in ex.checks if only is None or c.name in only]
    return Report(ex.id, ex.meta.title, tuple(out), 0.01)


# -- the platform ---------------------------------------------------------------------------------------------

def _new_key() -> tuple[Any, dict[str, Any]]:
    key = rsa.generate_private_key(public_exponent=65537, key_size=2048)
    kid = uuid.uuid4().hex[:12]
    return key, {**RSAAlgorithm.to_jwk(key.public_key(), as_dict=True), "kid": kid, "alg": "RS256", "use": "sig"}


class Platform:
    """An LTI 1.3 platform on loopback: JWKS, token and scores endpoints, and id_tokens signed with its key.

    ``scores_down``: how many score posts to answer 503 (the LMS is down); ``scores_refused``: answer every score
    post 400 (the LMS refuses it for good) while True; ``tool_jwks``: how the token endpoint gets the tool's
    public keys (the test sets it to a GET of ``/lti/jwks``).
    """

    def __init__(self, client_id: str = "tool-client-1", deployment_id: str = "dep-1"):
        self.key, self.jwk = _new_key()
        self.client_id, self.deployment_id = client_id, deployment_id
        self.token_requests: list[dict[str, Any]] = []
        self.assertions: list[dict[str, Any]] = []
        self.scores: list[dict[str, Any]] = []
        self.score_attempts: list[float] = []
        self.scores_down = 0
        self.scores_refused = False
        self.tokens: set[str] = set()
        self.tool_jwks: Callable[[], dict[str, Any]] = lambda: {"keys": []}
        self.errors: list[str] = []
        platform = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: Any) -> None:
                pass

            def _send(self, status: int, doc: Any) -> None:
                body = json.dumps(doc).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def do_GET(self) -> None:
                if self.path == "/jwks":
                    self._send(200, {"keys": [platform.jwk]})
                else:
                    self._send(404, {"error": "not found"})

            def do_POST(self) -> None:
                body = self.rfile.read(int(self.headers.get("Content-Length") or 0))
                try:
                    status, doc = platform.handle(self.path, dict(self.headers), body)
                except Exception as exc:  # noqa: BLE001 - the test reads platform.errors
                    platform.errors.append(f"{type(exc).__name__}: {exc}")
                    status, doc = 500, {"error": str(exc)}
                self._send(status, doc)

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.base = f"http://127.0.0.1:{self.server.server_address[1]}"
        self.issuer = self.base
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()

    @property
    def registration(self) -> dict[str, str]:
        return {"issuer": self.issuer, "client_id": self.client_id, "deployment_id": self.deployment_id,
                "auth_login_url": f"{self.base}/auth?platform=1", "auth_token_url": f"{self.base}/token",
                "key_set_url": f"{self.base}/jwks"}

    def lineitem(self, n: int) -> str:
        return f"{self.base}/lineitems/{n}/lineitem"

    # the platform's side of the token and score requests
    def handle(self, path: str, headers: dict[str, str], body: bytes) -> tuple[int, Any]:
        if path == "/token":
            form = {k: v[0] for k, v in parse_qs(body.decode()).items()}
            self.token_requests.append(form)
            assertion = form.get("client_assertion", "")
            kid = jwt.get_unverified_header(assertion).get("kid")
            keys = {k["kid"]: k for k in self.tool_jwks()["keys"]}
            claims = jwt.decode(assertion, jwt.PyJWK(keys[kid]).key, algorithms=["RS256"],
                                audience=f"{self.base}/token", issuer=self.client_id,
                                options={"require": ["exp", "iat", "jti", "sub"]})
            assert claims["sub"] == self.client_id
            self.assertions.append(claims)
            token = uuid.uuid4().hex
            self.tokens.add(token)
            return 200, {"access_token": token, "token_type": "Bearer", "expires_in": 3600, "scope": form["scope"]}
        if path.startswith("/lineitems/") and path.endswith("/scores"):
            self.score_attempts.append(time.monotonic())
            if self.scores_down > 0:
                self.scores_down -= 1
                return 503, {"error": "the LMS is down for maintenance"}
            if self.scores_refused:
                return 400, {"error": "the line item is closed"}
            auth = {k.lower(): v for k, v in headers.items()}
            if auth.get("authorization", "").removeprefix("Bearer ") not in self.tokens:
                return 401, {"error": "unknown access token"}
            self.scores.append({"path": path, "content_type": auth.get("content-type"), **json.loads(body)})
            return 200, {}
        return 404, {"error": "not found"}

    # the platform's authorization endpoint, as a test plays it
    def id_token(self, nonce: str, *, sub: str = "lms-user-1", roles: Optional[list[str]] = None,
                 message_type: str = "LtiResourceLinkRequest", key: Any = None, kid: Optional[str] = None,
                 exp_in: float = 300, iss: Optional[str] = None, aud: Any = None, deployment_id: Optional[str] = None,
                 **claims: Any) -> str:
        now = int(time.time())
        payload = {"iss": iss or self.issuer, "aud": aud or self.client_id, "sub": sub, "iat": now - 5,
                   "exp": int(now + exp_in), "nonce": nonce, "name": "Ada Lovelace", "given_name": "Ada",
                   "family_name": "Lovelace", "email": "ada@example.edu",
                   LTI + "message_type": message_type, LTI + "version": "1.3.0",
                   LTI + "deployment_id": deployment_id or self.deployment_id, LTI + "roles": roles or [LEARNER],
                   LTI + "context": {"id": "course-7", "title": "Robotics 101"}}
        payload.update(claims)
        return jwt.encode(payload, key or self.key, algorithm="RS256", headers={"kid": kid or self.jwk["kid"]})


@pytest.fixture(scope="module")
def platform():
    p = Platform()
    yield p
    p.close()


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def app_client(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp(f"lti_{request.param}")
    with contextlib.ExitStack() as stack:
        db: dict[str, str] = {}
        if request.param == "postgresql":
            url = postgres_url_or_skip()
            db = {"database_url": url, "database_schema": stack.enter_context(fresh_schema(url, "lab_lti"))}
        client = stack.enter_context(client_for(settings_for(tmp, workers=1, instructor_token=None, **db)))
        client.app.state.course.gradings.grader = fake_grader
        yield client, tmp


class Lab:
    """The app under test as the platform and a browser see it."""

    def __init__(self, client: TestClient, tmp, platform: Platform):
        self.app = client.app
        self.course = client.app.state.course
        self.lti = client.app.state.lti
        self.platform = platform
        self.token = (tmp / "instructor_token").read_text().strip()
        self.data_dir = tmp
        platform.tool_jwks = lambda: self.client().get("/lti/jwks").json()

    def client(self) -> TestClient:
        return TestClient(self.app, raise_server_exceptions=False, follow_redirects=False)

    def instructor(self) -> TestClient:
        c = self.client()
        c.headers["Authorization"] = f"Bearer {self.token}"
        return c

    def count(self, row: Any) -> int:
        with self.course.context.db()() as s:
            return s.scalar(sqlalchemy.select(sqlalchemy.func.count()).select_from(row))

    def counts(self) -> tuple[int, ...]:
        return tuple(self.count(r) for r in (SessionRow, StudentRow, LtiUserRow, LtiNonceRow))

    def login(self, browser: TestClient, **extra: str) -> dict[str, str]:
        """OIDC login from the platform: the redirect's query parameters (the browser keeps the state cookie)."""
        params = {"iss": self.platform.issuer, "login_hint": "hint-42", "target_link_uri": "http://testserver/",
                  "lti_message_hint": "msg-hint-7", **extra}
        r = browser.get("/lti/login", params=params)
        assert r.status_code == 302, r.text
        return {k: v[0] for k, v in parse_qs(urlsplit(r.headers["location"]).query).items()}

    def launch(self, browser: Optional[TestClient] = None, state: Optional[str] = None, **token_args: Any):
        """A whole launch: login, the platform's id_token for its nonce, the post to /lti/launch."""
        browser = browser or self.client()
        q = self.login(browser)
        form = {"id_token": self.platform.id_token(q["nonce"], **token_args), "state": state or q["state"]}
        return browser, browser.post("/lti/launch", data=form), form


@pytest.fixture(scope="module")
def lab(app_client, platform):
    client, tmp = app_client
    lab = Lab(client, tmp, platform)
    r = lab.instructor().post("/api/instructor/lti/platforms", json=platform.registration)
    assert r.status_code == 201, r.text
    return lab


def resource_link(n: int, exercise: str = EX, scopes: tuple[str, ...] = (SCORE_SCOPE,), platform=None,
                  **custom: str) -> dict[str, Any]:
    """The claims of a launch of resource link ``n`` placed by deep linking (custom ``exercise``)."""
    out: dict[str, Any] = {LTI + "resource_link": {"id": f"rl-{n}", "title": f"Link {n}"},
                           LTI + "custom": {"exercise": exercise, **custom},
                           LTI + "target_link_uri": f"http://testserver/exercises/{exercise}"}
    if platform is not None:
        out[AGS + "endpoint"] = {"scope": list(scopes), "lineitem": platform.lineitem(n),
                                 "lineitems": f"{platform.base}/lineitems"}
    return out


def signed_in(browser: TestClient) -> dict[str, Any]:
    return browser.get("/api/auth/me").json()


# -- registration ------------------------------------------------------------------------------------------------

def test_registration_crud_and_validation(lab, platform):
    inst = lab.instructor()
    listed = inst.get("/api/instructor/lti/platforms").json()
    assert [p["issuer"] for p in listed] == [platform.issuer]
    assert set(listed[0]) == {"id", "issuer", "client_id", "deployment_id", "auth_login_url", "auth_token_url",
                              "key_set_url", "created_at"}

    again = inst.post("/api/instructor/lti/platforms", json=platform.registration)
    assert again.status_code == 409 and "registered already" in again.json()["message"]

    other = {**platform.registration, "issuer": "https://lms.example.edu", "client_id": "c9"}
    for field, value, words in (("issuer", "", "at least 1 character"), ("key_set_url", "ftp://x/jwks", "http(s) URL"),
                                ("auth_login_url", "not a url", "http(s) URL"), ("client_id", "x" * 256, "at most 255")):
        r = inst.post("/api/instructor/lti/platforms", json={**other, field: value})
        assert r.status_code == 422, r.text
        body = r.json()
        assert body["detail"][0]["loc"] == ["body", field] and field in body["message"] and words in body["message"]
    missing = inst.post("/api/instructor/lti/platforms", json={k: v for k, v in other.items() if k != "auth_token_url"})
    assert missing.status_code == 422 and "auth_token_url" in missing.json()["message"]
    extra = inst.post("/api/instructor/lti/platforms", json={**other, "secret": "x"})
    assert extra.status_code == 422 and "secret" in extra.json()["message"]

    made = inst.post("/api/instructor/lti/platforms", json=other)
    assert made.status_code == 201
    pid = made.json()["id"]
    assert len(inst.get("/api/instructor/lti/platforms").json()) == 2
    assert inst.delete(f"/api/instructor/lti/platforms/{pid}").status_code == 204
    gone = inst.delete(f"/api/instructor/lti/platforms/{pid}")
    assert gone.status_code == 404 and gone.json()["detail"][0]["loc"] == ["path", "platform_id"]
    assert [p["issuer"] for p in inst.get("/api/instructor/lti/platforms").json()] == [platform.issuer]

    # instructor only; a cookie-authenticated change needs the CSRF token
    assert lab.client().get("/api/instructor/lti/platforms").status_code == 401
    assert lab.client().post("/api/instructor/lti/platforms", json=other).status_code == 401
    browser, r, _ = lab.launch(sub="crud-student", **resource_link(90))
    assert r.status_code == 303
    assert browser.get("/api/instructor/lti/platforms").status_code == 403
    assert browser.get("/api/instructor/lti/passback").status_code == 403


def test_tool_values_and_jwks(lab):
    tool = lab.instructor().get("/api/instructor/lti/tool").json()
    assert tool["login_url"] == "http://testserver/lti/login"
    assert tool["launch_url"] == "http://testserver/lti/launch" and tool["redirect_uris"] == [tool["launch_url"]]
    assert tool["jwks_url"] == "http://testserver/lti/jwks"
    assert tool["deep_linking_url"] == "http://testserver/lti/launch"
    assert SCORE_SCOPE in tool["scopes"]

    r = lab.client().get("/lti/jwks")
    assert r.status_code == 200 and "max-age" in r.headers["cache-control"]
    keys = r.json()["keys"]
    assert len(keys) == 1 and keys[0]["kid"] == tool["key_id"]
    assert {keys[0][k] for k in ("kty", "alg", "use")} == {"RSA", "RS256", "sig"}
    assert not {"d", "p", "q", "dp", "dq", "qi"} & set(keys[0])  # no private part
    key_file = lab.data_dir / "lti_tool_keys.json"
    assert stat.S_IMODE(key_file.stat().st_mode) == 0o600

    # rotation: a new current key, the old one still published (tokens signed with it are in flight)
    rotated = lab.instructor().post("/api/instructor/lti/keys/rotate").json()
    kids = [k["kid"] for k in lab.client().get("/lti/jwks").json()["keys"]]
    assert kids == [rotated["kid"], tool["key_id"]]
    assert lab.instructor().get("/api/instructor/lti/tool").json()["key_id"] == rotated["kid"]


# -- login and launch -------------------------------------------------------------------------------------------

def test_oidc_login_redirect(lab, platform):
    browser = lab.client()
    r = browser.get("/lti/login", params={"iss": platform.issuer, "login_hint": "hint-42",
                                          "target_link_uri": "http://testserver/exercises/" + EX,
                                          "lti_message_hint": "msg-hint-7", "client_id": platform.client_id,
                                          "lti_deployment_id": platform.deployment_id})
    assert r.status_code == 302
    url = urlsplit(r.headers["location"])
    assert f"{url.scheme}://{url.netloc}{url.path}" == f"{platform.base}/auth"
    q = {k: v[0] for k, v in parse_qs(url.query).items()}
    state, nonce = q.pop("state"), q.pop("nonce")
    assert q == {"platform": "1", "scope": "openid", "response_type": "id_token", "response_mode": "form_post",
                 "prompt": "none", "client_id": platform.client_id, "redirect_uri": "http://testserver/lti/launch",
                 "login_hint": "hint-42", "lti_message_hint": "msg-hint-7"}
    assert len(state) >= 32 and len(nonce) >= 32 and state != nonce
    cookie = r.headers["set-cookie"]
    assert state in cookie and "HttpOnly" in cookie and "Path=/lti/" in cookie

    # a fresh state and nonce every time; the platform may also post the login
    again = lab.login(lab.client())
    assert (again["state"], again["nonce"]) != (state, nonce)
    posted = lab.client().post("/lti/login", data={"iss": platform.issuer, "login_hint": "h",
                                                  "target_link_uri": "http://testserver/"})
    assert posted.status_code == 302 and "login_hint=h" in posted.headers["location"]

    for params, words in (({"iss": "https://nobody.example", "login_hint": "h"}, "unknown platform"),
                          ({"login_hint": "h"}, "no 'iss'"), ({"iss": platform.issuer}, "login_hint"),
                          ({"iss": platform.issuer, "login_hint": "h", "client_id": "other"}, "unknown platform")):
        bad = lab.client().get("/lti/login", params=params)
        assert bad.status_code == 401 and "text/html" in bad.headers["content-type"], params
        assert words in unescape(bad.text) and "set-cookie" not in bad.headers


def test_student_launch_signs_in_and_opens_the_exercise(lab, platform):
    before = lab.count(StudentRow)
    browser, r, _ = lab.launch(sub="student-A", **resource_link(1, platform=platform))
    assert r.status_code == 303 and r.headers["location"] == f"/exercises/{EX}"
    me = signed_in(browser)
    assert me["role"] == "student" and me["student_id"].startswith("lti-") and me["name"] == "Ada Lovelace"
    assert lab.count(StudentRow) == before + 1
    # the session works like a password sign-in: the page, the API, CSRF-checked posts
    assert browser.get(r.headers["location"]).status_code == 200
    assert browser.get(f"/api/exercises/{EX}/submissions").status_code == 200
    assert browser.post("/api/auth/token").status_code == 403  # no CSRF header
    browser.headers["X-CSRF-Token"] = me["csrf_token"]
    assert browser.post("/api/auth/token").status_code == 200

    # the next launch of the same LMS user is the same student, in a new session
    browser2, r2, _ = lab.launch(sub="student-A", **resource_link(1, platform=platform))
    assert r2.status_code == 303 and signed_in(browser2)["student_id"] == me["student_id"]
    assert lab.count(StudentRow) == before + 1
    # a link without a known exercise opens the home page
    _, home, _ = lab.launch(sub="student-A", **{LTI + "resource_link": {"id": "rl-home"}})
    assert home.status_code == 303 and home.headers["location"] == "/"


def test_instructor_role_gets_instructor_rights(lab):
    students = lab.count(StudentRow)
    browser, r, _ = lab.launch(sub="teacher-1", roles=[INSTRUCTOR], **resource_link(2))
    assert r.status_code == 303
    me = signed_in(browser)
    assert me["role"] == "instructor" and me["student_id"] is None
    assert browser.get("/api/instructor/roster").status_code == 200
    assert browser.get("/api/instructor/lti/platforms").status_code == 200
    assert lab.count(StudentRow) == students  # no student made for an instructor


@pytest.mark.parametrize("case", ["bad signature", "expired", "wrong audience", "unknown platform",
                                  "wrong deployment", "wrong state", "no state cookie", "wrong nonce"])
def test_rejected_launches_get_a_401_page_and_nothing_else(lab, platform, case):
    other_key, _ = _new_key()
    args: dict[str, Any] = {"sub": f"rejected-{case}", **resource_link(3)}
    words = {"bad signature": "bad signature", "expired": "expired", "wrong audience": "wrong audience",
             "unknown platform": "unknown platform", "wrong deployment": "unknown deployment",
             "wrong state": "unknown or expired state", "no state cookie": "state cookie",
             "wrong nonce": "nonce"}[case]
    before = lab.counts()
    browser = lab.client()
    q = lab.login(browser)
    nonce, state = q["nonce"], q["state"]
    if case == "bad signature":
        args["key"] = other_key  # signed by someone else, under the platform's key id
    elif case == "expired":
        args["exp_in"] = -600
    elif case == "wrong audience":
        args["aud"] = "someone-else"
    elif case == "unknown platform":
        args.update(iss="https://evil.example", key=other_key)
    elif case == "wrong deployment":
        args["deployment_id"] = "dep-unknown"
    elif case == "wrong state":
        state = "a-state-this-server-never-issued"
    elif case == "no state cookie":
        browser = lab.client()
    elif case == "wrong nonce":
        nonce = "another-nonce"
    r = browser.post("/lti/launch", data={"id_token": platform.id_token(nonce, **args), "state": state})
    assert r.status_code == 401 and r.headers["content-type"].startswith("text/html")
    assert words in unescape(r.text).lower(), r.text
    assert "lab_session" not in r.headers.get("set-cookie", "")
    assert "default-src 'none'" in r.headers["content-security-policy"]
    assert lab.counts() == before and signed_in(browser)["role"] == "anonymous"


def test_a_replayed_launch_is_refused(lab):
    browser, first, form = lab.launch(sub="replay-1", **resource_link(4))
    assert first.status_code == 303
    before = lab.counts()
    again = browser.post("/lti/launch", data=form)
    assert again.status_code == 401 and "replayed" in again.text
    # the same token with a new login's state: the nonce is used up all the same
    q = lab.login(browser)
    third = browser.post("/lti/launch", data={"id_token": form["id_token"], "state": q["state"]})
    assert third.status_code == 401 and "replayed" in third.text
    assert lab.counts() == before


# -- deep linking -------------------------------------------------------------------------------------------------

def _dl_settings(platform: Platform, multiple: bool = True) -> dict[str, Any]:
    return {DL + "deep_linking_settings": {"deep_link_return_url": f"{platform.base}/deep-link-return",
                                           "accept_types": ["ltiResourceLink"], "accept_multiple": multiple,
                                           "accept_presentation_document_targets": ["iframe", "window"],
                                           "data": "opaque-platform-data"}}


def _hidden(html: str, name: str) -> str:
    return unescape(re.search(rf'name="{name}" value="([^"]*)"', html).group(1))


def test_deep_linking(lab, platform):
    inst = lab.instructor()
    r = inst.post("/api/instructor/assignments", json={"id": "hw-lti", "title": "Homework LTI", "exercises": [EX],
                                                        "due_at": "2099-01-01T00:00:00Z"})
    assert r.status_code == 201, r.text

    browser, picker, _ = lab.launch(sub="teacher-dl", roles=[INSTRUCTOR], message_type="LtiDeepLinkingRequest",
                                    **_dl_settings(platform))
    assert picker.status_code == 200 and picker.headers["content-type"].startswith("text/html")
    assert f'value="exercise:{EX}"' in picker.text and 'value="assignment:hw-lti"' in picker.text
    assert 'type="checkbox"' in picker.text
    token = _hidden(picker.text, "token")

    back = lab.client().post("/lti/deep-link", data={"token": token, "item": [f"exercise:{EX}", "assignment:hw-lti"]})
    assert back.status_code == 200
    action = unescape(re.search(r'action="([^"]*)"', back.text).group(1))
    assert action == f"{platform.base}/deep-link-return"
    assert f"form-action {platform.base}" in back.headers["content-security-policy"]
    signed = _hidden(back.text, "JWT")

    # the platform verifies the response with the tool's published keys
    jwks = {k["kid"]: k for k in lab.client().get("/lti/jwks").json()["keys"]}
    key = jwt.PyJWK(jwks[jwt.get_unverified_header(signed)["kid"]]).key
    claims = jwt.decode(signed, key, algorithms=["RS256"], audience=platform.issuer, issuer=platform.client_id)
    assert claims[LTI + "message_type"] == "LtiDeepLinkingResponse" and claims[LTI + "version"] == "1.3.0"
    assert claims[LTI + "deployment_id"] == platform.deployment_id
    assert claims[DL + "data"] == "opaque-platform-data"
    items = claims[DL + "content_items"]
    max_score = load_exercise(EX).max_score
    assert [i["type"] for i in items] == ["ltiResourceLink", "ltiResourceLink"]
    assert items[0]["url"] == f"http://testserver/exercises/{EX}" and items[0]["custom"] == {"exercise": EX}
    assert items[0]["lineItem"]["scoreMaximum"] == max_score
    assert items[1]["custom"] == {"assignment": "hw-lti"} and items[1]["lineItem"]["scoreMaximum"] == max_score

    # the picker's token is used once
    reused = lab.client().post("/lti/deep-link", data={"token": token, "item": f"exercise:{EX}"})
    assert reused.status_code == 401
    # a choice that is not on offer, and several where the platform takes one, are 400 pages naming the field
    _, single, _ = lab.launch(sub="teacher-dl", roles=[INSTRUCTOR], message_type="LtiDeepLinkingRequest",
                              **_dl_settings(platform, multiple=False))
    assert 'type="radio"' in single.text
    one = _hidden(single.text, "token")
    bad = lab.client().post("/lti/deep-link", data={"token": one, "item": "exercise:nope"})
    assert bad.status_code == 400 and "item" in bad.text
    two = lab.client().post("/lti/deep-link", data={"token": one, "item": [f"exercise:{EX}", "assignment:hw-lti"]})
    assert two.status_code == 400 and "choose one" in two.text
    assert lab.client().post("/lti/deep-link", data={"token": one, "item": f"exercise:{EX}"}).status_code == 200

    # only an instructor of the LMS course may place content
    _, student, _ = lab.launch(sub="student-dl", message_type="LtiDeepLinkingRequest", **_dl_settings(platform))
    assert student.status_code == 401 and "instructor" in student.text
    inst.delete("/api/instructor/assignments/hw-lti")


# -- score passback ---------------------------------------------------------------------------------------------------

def _passback(lab: Lab, **query: str) -> list[dict[str, Any]]:
    r = lab.instructor().get("/api/instructor/lti/passback", params=query)
    assert r.status_code == 200, r.text
    return r.json()


def _submit(browser: TestClient, score: float) -> dict[str, Any]:
    r = browser.post(f"/api/exercises/{EX}/submissions", json={"source": f"SCORE = {score}\n"})
    assert r.status_code == 201, r.text
    return r.json()


def _student(lab: Lab, sub: str, link: int, scopes: tuple[str, ...] = (SCORE_SCOPE,)) -> TestClient:
    browser, r, _ = lab.launch(sub=sub, **resource_link(link, scopes=scopes, platform=lab.platform))
    assert r.status_code == 303
    browser.headers["X-CSRF-Token"] = signed_in(browser)["csrf_token"]
    return browser


def test_score_passback(lab, platform):
    max_score = load_exercise(EX).max_score
    browser = _student(lab, "passback-1", 10)
    n_scores, n_tokens = len(platform.scores), len(platform.token_requests)
    sub = _submit(browser, 0.5)
    wait_until(lambda: len(platform.scores) > n_scores, 20, "the score post")
    score = platform.scores[-1]
    assert score["path"] == "/lineitems/10/lineitem/scores"
    assert score["content_type"] == "application/vnd.ims.lis.v1.score+json"
    assert score["userId"] == "passback-1"
    assert score["scoreGiven"] == pytest.approx(0.5 * max_score) and score["scoreMaximum"] == max_score
    assert score["activityProgress"] == "Completed" and score["gradingProgress"] == "FullyGraded"
    assert abs(datetime.fromisoformat(score["timestamp"]).timestamp() - time.time()) < 60

    # the token request: client credentials with a JWT assertion that the platform verified against /lti/jwks
    assert len(platform.token_requests) == n_tokens + 1 and not platform.errors
    form = platform.token_requests[-1]
    assert form["grant_type"] == "client_credentials" and SCORE_SCOPE in form["scope"].split()
    assert form["client_assertion_type"] == "urn:ietf:params:oauth:client-assertion-type:jwt-bearer"
    assert platform.assertions[-1]["iss"] == platform.client_id

    rows = wait_until(lambda: [r for r in _passback(lab, status="sent") if r["submission_id"] == sub["id"]], 10,
                      "the sent row")
    assert rows[0]["student_id"] == signed_in(browser)["student_id"] and rows[0]["attempts"] == 1
    assert rows[0]["platform"] == platform.issuer and rows[0]["last_error"] is None

    # best counts (no assignment): a worse submission posts the best score again; the token is reused
    _submit(browser, 0.25)
    wait_until(lambda: len(platform.scores) > n_scores + 1, 20, "the second score post")
    assert platform.scores[-1]["scoreGiven"] == pytest.approx(0.5 * max_score)
    assert len(platform.token_requests) == n_tokens + 1

    # a student whose link was not granted the score scope queues nothing
    quiet = _student(lab, "passback-no-scope", 11, scopes=())
    queued = lab.count(LtiPassbackRow)
    _submit(quiet, 1.0)
    assert lab.count(LtiPassbackRow) == queued


def test_passback_applies_the_late_penalty_and_last_counts(lab, platform):
    max_score = load_exercise(EX).max_score
    due = datetime.now(timezone.utc) - timedelta(days=1, hours=12)  # two days late, counted
    r = lab.instructor().post("/api/instructor/assignments", json={
        "id": "hw-late", "title": "Late one", "exercises": [EX], "due_at": due.isoformat(), "counts": "last",
        "late_policy": {"per_day": 0.1, "max_days": 5}})
    assert r.status_code == 201, r.text
    try:
        browser = _student(lab, "passback-late", 12)
        n = len(platform.scores)
        _submit(browser, 1.0)
        wait_until(lambda: len(platform.scores) > n, 20, "the score post")
        assert platform.scores[-1]["scoreGiven"] == pytest.approx(max_score * (1 - 0.2))
        _submit(browser, 0.5)  # last counts, not best
        wait_until(lambda: len(platform.scores) > n + 1, 20, "the second score post")
        assert platform.scores[-1]["scoreGiven"] == pytest.approx(max_score * (0.5 - 0.2))
        book = lab.instructor().get("/api/instructor/gradebook").json()
        row = next(r for r in book["rows"] if r["student_id"] == signed_in(browser)["student_id"])
        assert row["hw-late:score"] == pytest.approx(platform.scores[-1]["scoreGiven"])
    finally:
        lab.instructor().delete("/api/instructor/assignments/hw-late")


def test_passback_retries_with_backoff_while_the_lms_is_down(lab, platform):
    worker = lab.lti.worker
    saved = worker.base_delay_s, worker.max_attempts
    worker.base_delay_s, worker.max_attempts = 0.2, 4
    try:
        browser = _student(lab, "passback-down", 13)
        platform.scores_down = 10 ** 6
        attempts_before = len(platform.score_attempts)
        sub = _submit(browser, 0.75)

        def row() -> dict[str, Any]:
            return next(r for r in _passback(lab) if r["submission_id"] == sub["id"])

        pending = wait_until(lambda: (lambda r: r if r["status"] == "pending" and r["attempts"] >= 1 else None)(row()),
                             20, "a failed first try")
        assert "503" in pending["last_error"] and pending["next_try_at"] is not None
        failed = wait_until(lambda: (lambda r: r if r["status"] == "failed" else None)(row()), 30, "giving up")
        assert failed["attempts"] == 4 and "the LMS is down" in failed["last_error"]
        tries = platform.score_attempts[attempts_before:]
        gaps = [b - a for a, b in zip(tries, tries[1:])]
        assert len(tries) == 4 and all(g >= 0.9 * d for g, d in zip(gaps, (0.2, 0.4, 0.8))), gaps
        assert _passback(lab, status="failed")[0]["id"] == failed["id"]

        # the LMS is back: the instructor retries, the score goes
        platform.scores_down = 0
        n = len(platform.scores)
        r = lab.instructor().post(f"/api/instructor/lti/passback/{failed['id']}/retry")
        assert r.status_code == 200 and r.json()["status"] in ("pending", "sent")
        wait_until(lambda: row()["status"] == "sent", 20, "the retried score")
        assert platform.scores[n:] and platform.scores[-1]["userId"] == "passback-down"
        assert lab.instructor().post("/api/instructor/lti/passback/nope/retry").status_code == 404
    finally:
        platform.scores_down = 0
        worker.base_delay_s, worker.max_attempts = saved


# -- the migration --------------------------------------------------------------------------------------------------

def test_migration_0002_upgrades_a_database_at_0001_in_place(backend):
    store = Store(*backend)
    try:
        assert migrate.upgrade(store, "0001").after == ("0001",)
        with store.engine.begin() as conn:
            conn.execute(sqlalchemy.insert(StudentRow.__table__), [
                {"student_id": "s1", "name": "Ada", "last_name": "Lovelace", "first_name": "Ada",
                 "email": "ada@example.org", "code_hash": "x", "created_at": 1.0}])
        names = set(sqlalchemy.inspect(store.engine).get_table_names(schema=store.schema))
        assert not {n for n in names if n.startswith("lti_")}
        done = migrate.upgrade(store)
        assert done.before == ("0001",) and done.after == migrate.head_revisions() and "0002" in migrate.known_revisions()
        names = set(sqlalchemy.inspect(store.engine).get_table_names(schema=store.schema))
        assert {"lti_platforms", "lti_states", "lti_nonces", "lti_users", "lti_contexts", "lti_launches",
                "lti_deep_links", "lti_passback"} <= names
        with store.engine.connect() as conn:
            assert conn.execute(sqlalchemy.select(StudentRow.__table__.c.name)).scalars().all() == ["Ada"]
        assert migrate.model_differences(store) == []
    finally:
        store.close()


def test_a_failing_submission_hook_loses_neither_the_submission_nor_the_passback(lab, platform):
    ctx = lab.course.context

    def broken(**_: Any) -> None:
        raise RuntimeError("another hook's table is gone")

    ctx.on_submission_recorded.insert(0, broken)
    try:
        browser = _student(lab, "hook-fails", 14)
        n = len(platform.scores)
        sub = _submit(browser, 1.0)
        assert sub["raw_score"] == load_exercise(EX).max_score
        wait_until(lambda: len(platform.scores) > n, 20, "the score post after the broken hook")
    finally:
        ctx.on_submission_recorded.remove(broken)


def test_a_launched_session_works_in_the_lms_frame_over_https():
    """In an LMS's frame the tool is a third party: over https a launch's session cookies are SameSite=None,
    Secure and Partitioned (CHIPS), else the browser would not send them from the frame; over plain http
    (refused by browsers as SameSite=None) and for a sign-in on the tool's own page they stay Lax."""
    from starlette.requests import Request
    from starlette.responses import Response

    from app.api.auth_routes import set_session_cookies
    from app.course.context import Principal

    class _Course:
        settings = type("S", (), {"session_lifetime_s": 3600.0})()

    def cookies(scheme: str, framed: bool) -> list[str]:
        req = Request({"type": "http", "scheme": scheme, "method": "POST", "path": "/lti/launch", "headers": [],
                       "server": ("lab.example.edu", 443), "query_string": b""})
        resp = Response()
        set_session_cookies(req, resp, _Course(), Principal("student", "s1", csrf_token="t"), "c", framed=framed)
        return [v.decode().lower() for k, v in resp.raw_headers if k == b"set-cookie"]

    for c in cookies("https", True):
        assert "samesite=none" in c and "secure" in c and "partitioned" in c, c
    for scheme, framed in (("http", True), ("https", False), ("http", False)):
        for c in cookies(scheme, framed):
            assert "samesite=lax" in c and "partitioned" not in c, (scheme, framed, c)
