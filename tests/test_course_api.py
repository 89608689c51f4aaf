"""Course operations over HTTP: roster, sign-in, sessions, CSRF, rate limits, access rules, deadlines, gradebook.

Every test runs against SQLite and the real PostgreSQL server (127.0.0.1:5432, database
``test``, a fresh schema per module; skipped when unreachable, a failure under CI=true).
The grader is replaced by a fake that scores by a marker in the source (``SCORE = 0.5``):
what is tested here is the course logic, not the grading (tests/test_exercise_api.py runs
the real sandboxed grader). Deadlines use an injected clock, never sleeps.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import stat
from pathlib import Path

import pytest
import sqlalchemy
from fastapi.testclient import TestClient

import app.course.catalog as catalog_mod
from app.grading import Report, load_exercise
from app.grading.report import CheckResult
from app.store.course_models import (ApiTokenRow, AssignmentRow, CourseJobRow, SessionRow, StudentRow,
                                     SubmissionRow)
from test_api_support import ROOT, client_for, fresh_schema, postgres_url_or_skip, settings_for

EX = "exercise_10_10"  # 12 points: 4 + 2 + 4 visible, 2 hidden
EX2 = "exercise_10_1"  # 14 points
GAINS = "gains are critically damped with stiffness 20"
HIDDEN = "closed loop on another trajectory"
SECRET = "SECRET-HIDDEN-PARAM-4711"
T0 = 1_900_000_000.0  # the injected "now" (2030)
DAY = 86_400.0
ROSTER = ("student_id,name,email\n"
          "s1,Ada Lovelace,ada@example.org\n"
          "s2,\"Turing, Alan\",alan@example.org\n"
          "s3,Emmy Noether,emmy@example.org\n")


class Clock:
    def __init__(self, now: float):
        self.now = now

    def __call__(self) -> float:
        return self.now


def fake_grader(ex, source: str, only):
    """Every selected check gets SCORE x its points; hidden ones carry a secret in message and details."""
    m = re.search(r"SCORE\s*=\s*([0-9.]+)", source)
    frac = float(m.group(1)) if m else 0.0
    out = []
    for c in ex.checks:
        if only is not None and c.name not in only:
            continue
        secret = c.visibility != "visible"
        msg = (f"{SECRET}: deviation 0.7 on the sinusoid" if secret
               else f"deviation {frac} (line 3)" if frac < 1 else "ok")
        out.append(CheckResult(c.name, c.type, round(frac * c.points, 6), float(c.points), frac >= 1, msg,
                               c.visibility, plot={"t": [0, 1], "series": {SECRET if secret else "e": [0, 1]}},
                               details={"param": SECRET} if secret else {"tol": 0.01}))
    return Report(ex.id, ex.meta.title, tuple(out), 0.01)


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def app_client(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp(f"course_{request.param}")
    common = dict(workers=1, instructor_token=None, login_max_failures_per_client=12)
    if request.param == "sqlite":
        with client_for(settings_for(tmp, **common)) as client:
            yield client, tmp
        return
    url = postgres_url_or_skip()
    with fresh_schema(url, "lab_course") as schema:
        with client_for(settings_for(tmp, database_url=url, database_schema=schema, data_dir=str(tmp), **common)) as client:
            yield client, tmp


class Course:
    """One test's view: the app, its service, the clock, the instructor and a roster."""

    def __init__(self, client: TestClient, tmp: Path):
        self.app = client.app
        self.svc = client.app.state.course
        self.clock = Clock(T0)
        self.svc.clock = self.clock
        self.svc.gradings.grader = fake_grader
        self.svc.sign_in.pair_limiter.clear()
        self.svc.sign_in.client_limiter.clear()
        self.svc.sign_in.id_delay.clear()
        self.token = (tmp / "instructor_token").read_text().strip()
        self.responses: list[str] = []  # every body a student or anonymous caller received

    def client(self) -> TestClient:
        return TestClient(self.app, raise_server_exceptions=False)

    def instructor(self) -> TestClient:
        c = self.client()
        c.headers["Authorization"] = f"Bearer {self.token}"
        return c

    def student(self, sid: str, code: str, bearer: bool = True) -> TestClient:
        """A signed-in student's client: the session cookie and CSRF header, plus (``bearer``) an API
        token, which outlives the session when a test moves the clock by days."""
        c = self.client()
        r = c.post("/api/auth/login", json={"student_id": sid, "code": code})
        assert r.status_code == 200, r.text
        c.headers["X-CSRF-Token"] = r.json()["csrf_token"]
        if bearer:
            c.headers["Authorization"] = "Bearer " + c.post("/api/auth/token").json()["token"]
        return c

    def seen(self, r):
        self.responses.append(r.text)
        return r


@pytest.fixture
def course(app_client) -> Course:
    client, tmp = app_client
    svc = client.app.state.course
    with svc.context.session.begin() as s:  # a clean course per test (the app is shared by the module)
        for table in (SubmissionRow, SessionRow, ApiTokenRow, AssignmentRow, StudentRow, CourseJobRow):
            s.execute(sqlalchemy.delete(table))
    c = Course(client, tmp)
    yield c
    svc.clock = __import__("time").time


@pytest.fixture
def roster(course):
    r = course.instructor().post("/api/instructor/roster", content=ROSTER, headers={"content-type": "text/csv"})
    assert r.status_code == 200, r.text
    return {s["student_id"]: s["code"] for s in r.json()["students"]}


def _assignment(course, **over):
    body = {"id": "hw1", "title": "Homework 1", "exercises": [EX, EX2], "due_at": "2030-03-18T00:00:00Z",
            "late_policy": {"per_day": 0.1, "max_days": 3}, "submission_limit": None, "counts": "best"}
    body.update(over)
    r = course.instructor().post("/api/instructor/assignments", json=body)
    assert r.status_code == 201, r.text
    return r.json()


def _due(a) -> float:
    from datetime import datetime

    return datetime.fromisoformat(a["due_at"].replace("Z", "+00:00")).timestamp()


def _submit(course, c, ex, score, at):
    course.clock.now = at
    r = course.seen(c.post(f"/api/exercises/{ex}/submissions", json={"source": f"SCORE = {score}\n"}))
    assert r.status_code == 201, r.text
    return r.json()


# -- roster and identity ---------------------------------------------------------------------
def test_roster_import_codes_hashed_and_update(course, roster):
    assert set(roster) == {"s1", "s2", "s3"} and len(set(roster.values())) == 3
    inst = course.instructor()
    students = {s["student_id"]: s for s in inst.get("/api/instructor/roster").json()}
    assert students["s2"]["last_name"] == "Turing" and students["s2"]["first_name"] == "Alan"
    assert students["s1"]["last_name"] == "Lovelace" and "code" not in students["s1"]
    with course.svc.context.session() as s:  # stored hashed, never in clear
        for row in s.scalars(sqlalchemy.select(StudentRow)):
            assert row.code_hash.startswith("scrypt$") and roster[row.student_id] not in row.code_hash
    # re-import: updated, codes kept (none returned); last/first columns accepted
    csv_type = {"content-type": "text/csv"}
    r = inst.post("/api/instructor/roster", content="student_id,last_name,first_name,email\ns1,Byron,Ada,ab@x.org\n",
                  headers=csv_type)
    assert r.json()["updated"] == 1 and "code" not in r.json()["students"][0]
    assert course.client().post("/api/auth/login", json={"student_id": "s1", "code": roster["s1"]}).status_code == 200
    # new codes end the old sessions and tokens
    old = course.student("s3", roster["s3"])
    r = inst.post("/api/instructor/roster?reset_codes=true", content="student_id,name,email\ns3,Emmy Noether,e@x.org\n",
                  headers=csv_type)
    new_code = r.json()["students"][0]["code"]
    assert new_code != roster["s3"] and old.get("/api/auth/me").status_code == 401  # its bearer token is gone
    old.headers.pop("Authorization")
    assert old.get("/api/auth/me").json()["role"] == "anonymous"
    assert course.client().post("/api/auth/login", json={"student_id": "s3", "code": roster["s3"]}).status_code == 401
    assert course.client().post("/api/auth/login", json={"student_id": "s3", "code": new_code}).status_code == 200
    # multipart upload; bad rows are named
    r = inst.post("/api/instructor/roster", files={"file": ("r.csv", b"student_id,name,email\ns4,X Y,x@y.org\n")})
    assert r.status_code == 200 and r.json()["created"] == 1
    r = inst.post("/api/instructor/roster", content="student_id,name,email\n../x,A,a@b.c\ns5,B,not-an-email\n",
                  headers=csv_type)
    assert r.status_code == 422 and "line 2, student_id" in r.json()["message"] and "line 3, email" in r.json()["message"]
    assert inst.post("/api/instructor/roster", content="name,email\nA,a@b.c\n", headers=csv_type).status_code == 422


def test_sign_in_session_cookie_and_logout(course, roster):
    c = course.client()
    assert c.get("/api/auth/me").json()["role"] == "anonymous"
    r = c.post("/api/auth/login", json={"student_id": "s1", "code": roster["s1"]})
    assert r.status_code == 200 and r.json()["role"] == "student" and r.json()["name"] == "Ada Lovelace"
    cookies = r.headers.get_list("set-cookie")
    session = next(h for h in cookies if h.startswith("lab_session="))
    csrf = next(h for h in cookies if h.startswith("lab_csrf="))
    assert "httponly" in session.lower() and "samesite=lax" in session.lower()
    assert "httponly" not in csrf.lower()
    assert c.get("/api/auth/me").json() == r.json()
    old = c.cookies.get("lab_session")
    # the session lives in the database, hashed
    with course.svc.context.session() as s:
        ids = list(s.scalars(sqlalchemy.select(SessionRow.id)))
    assert old not in ids and len(ids) == 1
    # logout needs the CSRF token (cookie-authenticated, state-changing)
    assert c.post("/api/auth/logout").status_code == 403
    assert c.post("/api/auth/logout", headers={"X-CSRF-Token": r.json()["csrf_token"]}).status_code == 200
    replay = course.client()
    replay.cookies.set("lab_session", old)
    assert replay.get("/api/auth/me").json()["role"] == "anonymous"
    # wrong codes, unknown ids, instructor token
    assert c.post("/api/auth/login", json={"student_id": "s1", "code": "wrong"}).status_code == 401
    assert c.post("/api/auth/login", json={"student_id": "nobody", "code": "x"}).status_code == 401
    assert c.post("/api/auth/login", json={"student_id": "s1"}).status_code == 422
    r = c.post("/api/auth/login", json={"instructor_token": course.token})
    assert r.status_code == 200 and r.json()["role"] == "instructor"


def test_session_expires(course, roster):
    c = course.student("s1", roster["s1"], bearer=False)
    assert c.get("/api/auth/me").json()["role"] == "student"
    course.clock.now = T0 + course.svc.settings.session_lifetime_s + 1
    assert c.get("/api/auth/me").json()["role"] == "anonymous"


def test_csrf_required_for_cookie_requests_bearer_exempt(course, roster):
    c = course.student("s1", roster["s1"], bearer=False)
    good = c.headers.pop("X-CSRF-Token")
    body = {"source": "SCORE = 1\n"}
    r = c.post(f"/api/exercises/{EX}/submissions", json=body)
    assert r.status_code == 403 and "X-CSRF-Token" in r.json()["message"]
    assert c.post(f"/api/exercises/{EX}/submissions", json=body, headers={"X-CSRF-Token": "forged"}).status_code == 403
    assert c.post(f"/api/exercises/{EX}/submissions", json=body, headers={"X-CSRF-Token": good}).status_code == 201
    # reads need no token
    assert c.get(f"/api/exercises/{EX}/submissions").status_code == 200
    # a bearer token: no CSRF needed
    token = c.post("/api/auth/token", headers={"X-CSRF-Token": good}).json()["token"]
    script = course.client()
    script.headers["Authorization"] = f"Bearer {token}"
    r = script.post(f"/api/exercises/{EX}/submissions", json=body)
    assert r.status_code == 201 and r.json()["student_id"] == "s1"
    # a bad bearer token is refused, not treated as anonymous
    bad = course.client()
    bad.headers["Authorization"] = "Bearer nope"
    assert bad.get("/api/auth/me").status_code == 401
    # the instructor signed in by cookie needs the token too
    i = course.client()
    csrf = i.post("/api/auth/login", json={"instructor_token": course.token}).json()["csrf_token"]
    assert i.post("/api/instructor/assignments", json={"id": "a", "title": "A", "exercises": [EX],
                                                       "due_at": "2030-01-01T00:00:00Z"}).status_code == 403
    assert i.post("/api/instructor/assignments", headers={"X-CSRF-Token": csrf},
                  json={"id": "a", "title": "A", "exercises": [EX], "due_at": "2030-01-01T00:00:00Z"}).status_code == 201


def test_sign_in_limits_cannot_be_turned_against_a_user(course, roster):
    """Failures count per (id, address) and per address; per id alone they only add a short, growing
    delay. So an attacker who fails five times for s1 locks out only themselves; s1 signs in from their own
    address after at most a short wait, and the instructor is never locked out by someone else."""
    now = [1000.0]
    limits = course.svc.sign_in
    limits.id_delay.clock = limits.pair_limiter.clock = limits.client_limiter.clock = lambda: now[0]
    attacker, student = course.client(), TestClient(course.app, client=("127.0.0.2", 40000))
    limit = course.svc.settings.login_max_failures
    for _ in range(limit):
        assert attacker.post("/api/auth/login", json={"student_id": "s1", "code": "guess"}).status_code == 401
    r = attacker.post("/api/auth/login", json={"student_id": "s1", "code": roster["s1"]})  # the attacker's pair
    assert r.status_code == 429 and int(r.headers["Retry-After"]) > 0 and "too many" in r.json()["message"]
    # the student, elsewhere: the per-id delay after `limit` failures is 1 s, then the right code works
    r = student.post("/api/auth/login", json={"student_id": "s1", "code": roster["s1"]})
    assert r.status_code == 429 and int(r.headers["Retry-After"]) <= 1, r.headers
    now[0] += 1.0
    assert student.post("/api/auth/login", json={"student_id": "s1", "code": roster["s1"]}).status_code == 200
    # the delay grows with the failures but stays short: 12 guesses from many addresses, each after the
    # previous delay (attempts during a delay are refused unread, so they do not count) -> at most 60 s
    for i in range(12):
        now[0] += 61
        r = TestClient(course.app, client=(f"127.0.1.{i}", 1)).post("/api/auth/login",
                                                                    json={"student_id": "s2", "code": "guess"})
        assert r.status_code == 401, r.text
    wait = int(student.post("/api/auth/login", json={"student_id": "s2", "code": roster["s2"]}).headers["Retry-After"])
    assert 30 <= wait <= 60, wait
    now[0] += 60
    assert student.post("/api/auth/login", json={"student_id": "s2", "code": roster["s2"]}).status_code == 200
    # the instructor: an attacker's wrong tokens block only the attacker's address
    for _ in range(limit):
        assert attacker.post("/api/auth/login", json={"instructor_token": "guess" * 5}).status_code == 401
    assert attacker.post("/api/auth/login", json={"instructor_token": "guess" * 5}).status_code == 429
    assert student.post("/api/auth/login", json={"instructor_token": course.token}).status_code == 200
    # per client address: one address guessing many ids is stopped
    per_client = course.svc.settings.login_max_failures_per_client
    for i in range(per_client):
        attacker.post("/api/auth/login", json={"student_id": f"x{i}", "code": "guess"})
    assert attacker.post("/api/auth/login", json={"student_id": "s3", "code": roster["s3"]}).status_code == 429


# -- access rules ----------------------------------------------------------------------------
def test_access_rules_positive_and_negative(course, roster):
    s1, s2 = course.student("s1", roster["s1"], bearer=False), course.student("s2", roster["s2"], bearer=False)
    anon, inst = course.client(), course.instructor()
    _assignment(course)
    sub = _submit(course, s1, EX, 0.5, T0)
    sid = sub["id"]
    assert sub["student_id"] == "s1" and sub["score"] == 6.0 and sub["max_score"] == 12.0

    # anonymous: can read exercises and run, cannot submit or read submissions
    assert course.seen(anon.get("/api/exercises")).status_code == 200
    assert course.seen(anon.post(f"/api/exercises/{EX}/run", json={"source": "SCORE = 1"})).status_code == 200
    assert course.seen(anon.post(f"/api/exercises/{EX}/submissions", json={"source": "x"})).status_code == 401
    assert course.seen(anon.get(f"/api/submissions/{sid}")).status_code == 401
    assert course.seen(anon.get(f"/api/exercises/{EX}/submissions")).status_code == 401
    # the owner sees it; another student gets 404 (same as a missing id), also by bearer token
    assert course.seen(s1.get(f"/api/submissions/{sid}")).status_code == 200
    assert course.seen(s2.get(f"/api/submissions/{sid}")).status_code == 404
    assert course.seen(s2.get("/api/submissions/does-not-exist")).status_code == 404
    tok = s2.post("/api/auth/token").json()["token"]
    s2b = course.client()
    s2b.headers["Authorization"] = f"Bearer {tok}"
    assert course.seen(s2b.get(f"/api/submissions/{sid}")).status_code == 404
    assert course.seen(s2.get(f"/api/exercises/{EX}/submissions")).json() == []
    assert [x["id"] for x in course.seen(s1.get(f"/api/exercises/{EX}/submissions")).json()] == [sid]
    # the exercise list carries only the caller's own status
    items = {i["id"]: i for sec in course.seen(s2.get("/api/exercises")).json()["sections"] for i in sec["items"]}
    assert items[EX]["status"] is None
    items = {i["id"]: i for sec in course.seen(s1.get("/api/exercises")).json()["sections"] for i in sec["items"]}
    assert items[EX]["status"] == {"attempts": 1, "best_score": 6.0, "last_score": 6.0}
    # instructor endpoints: 401 anonymous, 403 student (cookie or bearer), 200 instructor
    gets = ["/api/instructor/roster", "/api/instructor/gradebook", "/api/instructor/gradebook.csv",
            "/api/instructor/students/s1/submissions", f"/api/instructor/submissions/{sid}",
            f"/api/instructor/submissions/{sid}/export?format=gradescope",
            f"/api/instructor/submissions/{sid}/export?format=prairielearn", "/api/instructor/assignments",
            f"/api/instructor/similarity?exercise={EX}", "/api/instructor/batches/x"]
    posts = [("post", "/api/instructor/roster"), ("post", "/api/instructor/assignments"),
             ("patch", "/api/instructor/assignments/hw1"), ("delete", "/api/instructor/assignments/hw1"),
             ("post", "/api/instructor/batches"), ("delete", "/api/instructor/batches/x"),
             ("post", f"/api/instructor/exercises/{EX}/regrade")]
    for url in gets:
        assert course.seen(anon.get(url)).status_code == 401, url
        assert course.seen(s1.get(url)).status_code == 403, url
        assert course.seen(s2b.get(url)).status_code == 403, url
    for method, url in posts:
        assert course.seen(getattr(anon, method)(url)).status_code == 401, url
        assert course.seen(getattr(s1, method)(url)).status_code == 403, url
    for url in gets[:-2]:
        assert inst.get(url).status_code == 200, url
    assert inst.get(f"/api/instructor/students/s1/submissions").json()[0]["report"]["checks"][3]["name"] == HIDDEN
    # the instructor cannot submit as a student
    assert inst.post(f"/api/exercises/{EX}/submissions", json={"source": "x"}).status_code == 403
    # nothing a student or anonymous caller received holds hidden data, checks.toml or solutions
    solution = (ROOT / "solutions" / f"{EX}.py").read_text().splitlines()[0]
    for page in ["/solutions/exercise_10_10.py", f"/exercises/{EX}/checks.toml", "/static/../solutions/exercise_10_10.py",
                 f"/api/exercises/..%2F..%2Fsolutions%2F{EX}", f"/api/exercises/{EX}/checks.toml"]:
        course.seen(anon.get(page))
    for text in course.responses:
        for secret in (SECRET, HIDDEN, "sinusoid", "tol_abs", "k_cl", solution):
            assert secret not in text, (secret, text[:300])


def test_grading_jobs_are_instructor_only_in_the_job_api(course, roster):
    store = course.svc.store
    job_id = store.create_job("grading", "app.x:y", [({"student_id": "s1"}, {"source": SECRET})])
    s1 = course.student("s1", roster["s1"])
    for url in (f"/api/jobs/{job_id}", f"/api/jobs/{job_id}/results"):
        assert s1.get(url).status_code == 403 and course.client().get(url).status_code == 401
        assert course.instructor().get(url).status_code == 200
    store.delete_job(job_id)


# -- deadlines, penalties, limits, best/last, visibility ---------------------------------------
def test_late_penalty_with_cap(course, roster):
    a = _assignment(course)
    due = _due(a)
    s1 = course.student("s1", roster["s1"])
    cases = [(due - 10, False, 0, 0.0), (due, False, 0, 0.0), (due + 1, True, 1, 1.2), (due + DAY, True, 1, 1.2),
             (due + DAY + 1, True, 2, 2.4), (due + 10 * DAY, True, 3, 3.6)]  # capped at max_days = 3
    for at, late, days, penalty in cases:
        sub = _submit(course, s1, EX, 1.0, at)
        assert (sub["late"], sub["days_late"], sub["penalty"]) == (late, days, penalty), at - due
        assert sub["score"] == pytest.approx(12.0 - penalty) and sub["raw_score"] == 12.0
    # the penalty never exceeds the raw score
    sub = _submit(course, s1, EX, 0.2, due + 10 * DAY)
    assert sub["penalty"] == pytest.approx(2.4) and sub["score"] == 0.0
    # moving the due date re-evaluates (penalties are computed when read)
    inst = course.instructor()
    assert inst.patch("/api/instructor/assignments/hw1", json={"due_at": "2031-01-01T00:00:00Z"}).status_code == 200
    assert all(not s["late"] for s in s1.get(f"/api/exercises/{EX}/submissions").json())


def test_submission_limit(course, roster):
    _assignment(course, submission_limit=2)
    s1, s2 = course.student("s1", roster["s1"]), course.student("s2", roster["s2"])
    assert s1.get(f"/api/exercises/{EX}").json()["assignment"]["submissions_left"] == 2
    _submit(course, s1, EX, 0.1, T0)
    assert s1.get(f"/api/exercises/{EX}").json()["assignment"]["submissions_left"] == 1
    _submit(course, s1, EX, 0.2, T0 + 1)
    r = s1.post(f"/api/exercises/{EX}/submissions", json={"source": "SCORE = 1"})
    assert r.status_code == 409 and "submission limit of 2" in r.json()["message"]
    assert s1.get(f"/api/exercises/{EX}").json()["assignment"]["submissions_left"] == 0
    _submit(course, s1, EX2, 0.5, T0 + 2)  # per exercise
    _submit(course, s2, EX, 0.5, T0 + 3)  # per student
    # running is not limited
    assert s1.post(f"/api/exercises/{EX}/run", json={"source": "SCORE = 1"}).status_code == 200


def test_best_versus_last(course, roster):
    a = _assignment(course, exercises=[EX])
    due = _due(a)
    s1 = course.student("s1", roster["s1"])
    _submit(course, s1, EX, 0.5, due - 100)      # 6 on time
    _submit(course, s1, EX, 1.0, due + 1.5 * DAY)  # 12 - 2.4 = 9.6 late: the best
    _submit(course, s1, EX, 0.25, due + 3.5 * DAY)  # 3 - 3 (penalty capped by the score) = 0: the last
    inst = course.instructor()

    def cells():
        row = next(r for r in inst.get("/api/instructor/gradebook").json()["rows"] if r["student_id"] == "s1")
        return [row[f"hw1:{k}"] for k in ("raw_score", "late_submission_penalty", "score", "max_score")]

    assert cells() == [12.0, 2.4, 9.6, 12.0]
    assert inst.patch("/api/instructor/assignments/hw1", json={"counts": "last"}).json()["counts"] == "last"
    assert cells() == [3.0, 3.0, 0.0, 12.0]


def test_after_due_date_checks_become_visible(course, roster, monkeypatch):
    real = catalog_mod.load_exercise

    def load(eid, root=None):
        ex = real(eid, root)
        if ex.id == EX:
            ex.checks = [c.model_copy(update={"visibility": "after_due_date"}) if c.name == GAINS else c
                         for c in ex.checks]
        return ex

    monkeypatch.setattr(catalog_mod, "load_exercise", load)
    a = _assignment(course, exercises=[EX])
    due = _due(a)
    s1 = course.student("s1", roster["s1"])
    course.clock.now = due - 60
    d = course.seen(s1.get(f"/api/exercises/{EX}")).json()
    assert GAINS not in [c["name"] for c in d["checks"]] and d["hidden"] == {"count": 2, "points": 4.0}
    run = course.seen(s1.post(f"/api/exercises/{EX}/run", json={"source": "SCORE = 0.5"})).json()
    assert len(run["checks"]) == 2 and GAINS not in json.dumps(run)  # visible checks only
    sub = _submit(course, s1, EX, 0.5, due - 60)
    assert GAINS not in json.dumps(sub) and SECRET not in json.dumps(sub)
    assert sum(1 for c in sub["report"]["checks"] if c["type"] == "hidden") == 2
    for text in course.responses:
        assert SECRET not in text and GAINS not in text
    # after the due date: listed, run, and shown in the same stored submission
    course.clock.now = due + 1
    d = s1.get(f"/api/exercises/{EX}").json()
    assert GAINS in [c["name"] for c in d["checks"]] and d["hidden"] == {"count": 1, "points": 2.0}
    run = s1.post(f"/api/exercises/{EX}/run", json={"source": "SCORE = 0.5"}).json()
    assert GAINS in [c["name"] for c in run["checks"]]
    again = s1.get(f"/api/submissions/{sub['id']}").json()
    gains = next(c for c in again["report"]["checks"] if c["name"] == GAINS)
    assert gains["details"] == {"param": SECRET} and gains["points"] == 1.0
    assert HIDDEN not in json.dumps(again)  # the hidden one stays hidden


def test_error_line_in_student_report(course, roster):
    s1 = course.student("s1", roster["s1"])
    sub = _submit(course, s1, EX, 0.5, T0)
    lines = {c["name"]: c["error_line"] for c in sub["report"]["checks"]}
    assert lines[GAINS] == 3 and all(v is None for k, v in lines.items() if k.startswith("hidden"))


# -- gradebook and exports -------------------------------------------------------------------
def test_gradebook_csv_cell_by_cell(course, roster):
    hw1 = _assignment(course)  # EX, EX2; best; 0.1/day, max 3 days
    hw2 = _assignment(course, id="hw2", title="Homework 2", exercises=["exercise_10_2"],
                      due_at="2030-03-25T00:00:00Z", counts="last", late_policy={"per_day": 0.25, "max_days": None})
    d1, d2 = _due(hw1), _due(hw2)
    s1, s2 = course.student("s1", roster["s1"]), course.student("s2", roster["s2"])
    _submit(course, s1, EX, 0.5, d1 - 100)
    _submit(course, s1, EX, 1.0, d1 + 0.5 * DAY)
    _submit(course, s1, EX2, 0.75, d1 - 50)
    _submit(course, s1, "exercise_10_2", 1.0, d2 - 10)
    _submit(course, s1, "exercise_10_2", 0.5, d2 + 2.5 * DAY)
    _submit(course, s2, EX2, 0.25, d1 + 5 * DAY)
    _submit(course, s2, "exercise_10_2", 1.0, d2 - 1)
    inst = course.instructor()
    text = inst.get("/api/instructor/gradebook.csv").text
    rows = {r["student_id"]: r for r in csv.DictReader(io.StringIO(text))}
    header = next(csv.reader(io.StringIO(text)))
    assert header[:4] == ["student_id", "last_name", "first_name", "email"]
    assert header[4:8] == [f"hw1:{k}" for k in ("raw_score", "late_submission_penalty", "score", "max_score")]
    assert header[-1] == "total" and set(rows) == {"s1", "s2", "s3"}

    # expected values from the individual reports, with the policy re-derived here
    policy = {"hw1": (hw1, "best", 0.1, 3), "hw2": (hw2, "last", 0.25, None)}
    for sid in ("s1", "s2", "s3"):
        subs = inst.get(f"/api/instructor/students/{sid}/submissions").json()
        row = rows[sid]
        st = {"s1": ("Lovelace", "Ada"), "s2": ("Turing", "Alan"), "s3": ("Noether", "Emmy")}[sid]
        assert (row["last_name"], row["first_name"]) == st
        total = 0.0
        for aid, (a, counts, per_day, max_days) in policy.items():
            due = _due(a)
            raw = pen = mx = 0.0
            handed_in = False
            for ex in a["exercises"]:
                mine = [x for x in subs if x["exercise_id"] == ex]
                scored = []
                for x in mine:
                    report_score = sum(c["points"] for c in x["report"]["checks"])
                    report_max = sum(c["max_points"] for c in x["report"]["checks"])
                    assert x["raw_score"] == pytest.approx(report_score) and x["max_score"] == report_max
                    from datetime import datetime

                    at = datetime.fromisoformat(x["submitted_at"].replace("Z", "+00:00")).timestamp()
                    days = max(0, math.ceil((at - due) / DAY))
                    days = days if max_days is None else min(days, max_days)
                    p = min(report_score, per_day * days * report_max)
                    assert x["penalty"] == pytest.approx(p)
                    scored.append((at, report_score, p, report_max))
                if not scored:  # nothing handed in: a blank cell (as Gradescope and PrairieLearn), not 0
                    mx += load_exercise(ex).max_score
                    assert row[ex] == "", (sid, ex, row[ex])
                    continue
                handed_in = True
                pick = max(scored) if counts == "last" else max(scored, key=lambda t: (t[1] - t[2], -t[0]))
                raw, pen, mx = raw + pick[1], pen + pick[2], mx + pick[3]
                row_ex = max(0.0, pick[1] - pick[2])
                assert float(row[ex]) == pytest.approx(row_ex), (sid, ex)
                total += row_ex
            if not handed_in:
                assert [row[f"{aid}:{k}"] for k in ("raw_score", "late_submission_penalty", "score")] == [""] * 3
            else:
                assert float(row[f"{aid}:raw_score"]) == pytest.approx(raw), (sid, aid)
                assert float(row[f"{aid}:late_submission_penalty"]) == pytest.approx(pen), (sid, aid)
                assert float(row[f"{aid}:score"]) == pytest.approx(max(0.0, raw - pen)), (sid, aid)
            assert float(row[f"{aid}:max_score"]) == pytest.approx(mx), (sid, aid)
        assert float(row["total"]) == pytest.approx(total)
    # spot values: s1 hw1 = EX late half a day (12 - 1.2 = 10.8 > 6) + EX2 0.75 x 14 = 10.5 on time
    assert (float(rows["s1"]["hw1:raw_score"]), float(rows["s1"]["hw1:score"])) == (22.5, pytest.approx(21.3))
    # one assignment: exactly the import columns
    one = inst.get("/api/instructor/gradebook.csv?assignment=hw2")
    assert one.headers["content-type"].startswith("text/csv")
    lines = list(csv.reader(io.StringIO(one.text)))
    assert lines[0] == ["student_id", "last_name", "first_name", "email", "raw_score", "late_submission_penalty",
                        "score", "max_score"]
    s1row = next(r for r in lines[1:] if r[0] == "s1")
    assert s1row[4:] == ["7.0", "7.0", "0.0", "14.0"]  # last counts: 7 raw, 3 days x 0.25 x 14 capped at 7
    assert inst.get("/api/instructor/gradebook.csv?assignment=nope").status_code == 404
    # s3 handed in nothing: blank scores in the assignment's file too, its max_score kept
    s3row = next(r for r in lines[1:] if r[0] == "s3")
    assert s3row[4:] == ["", "", "", "14.0"]
    assert float(rows["s3"]["total"]) == 0.0
    # the page's headers: readable, with points
    labels = inst.get("/api/instructor/gradebook").json()["labels"]
    assert labels[EX] == f"Ex. {load_exercise(EX).meta.number} ({load_exercise(EX).max_score:g} pts)"
    assert labels["hw2:score"] == "Homework 2 – score (14 pts)" and labels["total"] == "Total"
    assert labels["hw1:late_submission_penalty"].endswith("late penalty")


def test_exports_and_instructor_views(course, roster):
    s1 = course.student("s1", roster["s1"])
    sub = _submit(course, s1, EX, 0.5, T0)
    inst = course.instructor()
    gs = inst.get(f"/api/instructor/submissions/{sub['id']}/export?format=gradescope").json()
    assert gs["score"] == 6.0 and gs["max_score"] == 12.0 and len(gs["tests"]) == 4
    # hidden checks and the total wait for the due date (Gradescope shows a total while any test with
    # points is merely "hidden"); their messages never leave the server
    assert {t["visibility"] for t in gs["tests"]} == {"visible", "after_due_date"}
    assert gs["visibility"] == "after_due_date" and SECRET not in json.dumps(gs)
    pl = inst.get(f"/api/instructor/submissions/{sub['id']}/export?format=prairielearn").json()
    assert pl["score"] == pytest.approx(0.5) and pl["gradable"] is True
    assert SECRET not in json.dumps(pl)  # PrairieLearn shows its results to students
    assert inst.get(f"/api/instructor/submissions/{sub['id']}/export?format=csv").status_code == 422
    full = inst.get(f"/api/submissions/{sub['id']}").json()
    assert SECRET in json.dumps(full) and full["source"] == "SCORE = 0.5\n"
    assert inst.get("/api/instructor/students/nobody/submissions").status_code == 404


def test_assignment_validation(course):
    inst = course.instructor()
    base = {"id": "hw9", "title": "T", "exercises": [EX], "due_at": "2030-01-01T00:00:00"}
    r = inst.post("/api/instructor/assignments", json={**base, "exercises": ["nope"]})
    assert r.status_code == 422 and "body.exercises" in r.json()["message"]
    r = inst.post("/api/instructor/assignments", json={**base, "late_policy": {"per_day": 2}})
    assert r.status_code == 422 and "late_policy.per_day" in r.json()["message"]
    assert inst.post("/api/instructor/assignments", json={**base, "counts": "worst"}).status_code == 422
    assert inst.post("/api/instructor/assignments", json=base).status_code == 201
    assert inst.post("/api/instructor/assignments", json=base).status_code == 409
    a = inst.get("/api/instructor/assignments").json()[0]
    assert a["due_at"] == "2030-01-01T00:00:00Z"  # a naive time is UTC
    assert inst.patch("/api/instructor/assignments/hw9", json={"submission_limit": 3}).json()["submission_limit"] == 3
    assert inst.patch("/api/instructor/assignments/none", json={"title": "x"}).status_code == 404
    assert inst.delete("/api/instructor/assignments/hw9").status_code == 204
    assert inst.delete("/api/instructor/assignments/hw9").status_code == 404


# -- the instructor credential -----------------------------------------------------------------
def test_instructor_token_generated_when_unset(tmp_path, capfd):
    from app.course.auth import instructor_token

    tok, path, new = instructor_token(None, tmp_path / "a")
    assert new and path.read_text().strip() == tok and len(tok) >= 32
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert instructor_token(None, tmp_path / "a") == (tok, path, False)  # kept across restarts
    other, _, _ = instructor_token(None, tmp_path / "b")
    assert other != tok  # random: no built-in default
    assert instructor_token("configured-token-123456", tmp_path / "c") == ("configured-token-123456", None, False)
    assert not (tmp_path / "c").exists()


def test_instructor_token_from_settings_and_startup_message(tmp_path, capfd):
    settings = settings_for(tmp_path, workers=1, instructor_token="my-own-instructor-secret")
    with client_for(settings) as c:
        err = capfd.readouterr().err
        assert "LAB_INSTRUCTOR_TOKEN" in err and "my-own-instructor-secret" not in err
        assert not (tmp_path / "instructor_token").exists()
        assert c.get("/api/instructor/roster", headers={"Authorization": "Bearer my-own-instructor-secret"}
                     ).status_code == 200
        assert c.get("/api/instructor/roster", headers={"Authorization": "Bearer my-own-instructor-secreT"}
                     ).status_code == 401


def test_rate_limit_window_slides():
    from app.course.auth import RateLimiter

    now = [0.0]
    lim = RateLimiter(3, 60.0, clock=lambda: now[0])
    for t in (0.0, 10.0, 20.0):
        now[0] = t
        assert lim.retry_after("k") == 0.0
        lim.fail("k")
    assert lim.retry_after("k") == pytest.approx(40.0) and lim.retry_after("other") == 0.0
    now[0] = 60.5  # the first failure left the window
    assert lim.retry_after("k") == 0.0
    lim.fail("k")
    assert lim.retry_after("k") == pytest.approx(9.5)


def test_reports_are_stored_compressed_and_read_back_unchanged(tmp_path):
    """A report (mostly plot data) is kept zlib-compressed: a class's database stays a fraction of its JSON size."""
    from app.store import Store

    store = Store(f"sqlite:///{tmp_path}/c.db")
    store.create_all()
    t = [i / 199 for i in range(200)]
    report = {"score": 1.0, "max_score": 2.0, "checks": [{"name": f"c{k}", "plot": {"t": t, "series": {
        "your error": [math.exp(-5 * x) * (1 + 0.001 * k) for x in t]}}} for k in range(8)]}
    row = SubmissionRow(id="s-1", exercise_id="exercise_10_10", student_id="a", submitted_at=0.0, graded_at=0.0,
                        score=1.0, max_score=2.0, source="x = 1\n", report=report)
    with store._session() as s:
        s.add(row)
        s.commit()
    with store.engine.connect() as conn:
        raw = conn.execute(sqlalchemy.text("select report from submissions")).scalar_one()
    assert len(raw) < len(json.dumps(report)) / 2
    with store._session() as s:
        assert s.get(SubmissionRow, "s-1").report == report
    store.close()
