"""The fair grading queue (issue 16, items 2 and 3): order, shares, limits, answers, estimates.

The queue itself (:class:`app.course.queue.GradingQueue`) is tested with plain callables and a manual
clock; the HTTP behaviour with a stub grader injected into the service, held by events the test
releases, so nothing depends on timing: a wrong order shows up as a wrong sequence, a missing share as
a request that cannot finish (bounded by generous timeouts that only a failure reaches). One test runs the
real sandbox: an anonymous submission that loops at import is stopped by the short anonymous limit.
"""

from __future__ import annotations

import re
import threading
import time
from collections import defaultdict
from typing import Any, Callable, Optional

import pytest
from fastapi.testclient import TestClient

import app.course.gradings as gradings_mod
import app.course.visibility as visibility_mod
from app.course.context import ANONYMOUS, Principal
from app.course.queue import PRIOR_S, GradingQueue, QueueRefused, anonymous_threads_for
from app.grading import Report, load_exercise
from app.grading.report import CheckResult
from test_api_support import ROOT, client_for, settings_for, wait_until

EX = "exercise_10_10"  # visible checks and a hidden one; counts and names are read from the exercise
_EXERCISE = load_exercise(EX)
CHECKS = [c.name for c in _EXERCISE.checks]
VISIBLE = [c.name for c in _EXERCISE.checks if c.visibility == "visible"]
HIDDEN = [c.name for c in _EXERCISE.checks if c.visibility == "hidden"]
MAX = _EXERCISE.max_score
ROSTER = "student_id,name,email\n" + "".join(f"s{i},Student {i},s{i}@example.org\n" for i in range(1, 6))


# -- the queue on its own ------------------------------------------------------------------------

class ManualClock:
    def __init__(self, t: float = 1000.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def _noop(progress: Callable[..., None]) -> str:
    return "ok"


def _held(gate: threading.Event, order: list[str], tag: str, clock: Optional[ManualClock] = None,
          takes: float = 0.0) -> Callable[..., str]:
    def work(progress: Callable[..., None]) -> str:
        order.append(tag)
        assert gate.wait(30), "the test never released the gate"
        if clock is not None:
            clock.t += takes
        return tag
    return work


def _submit(q: GradingQueue, key: str, work: Callable[..., Any], anonymous: bool = False, exercise: str = "x",
            kind: str = "submission", limit: float = 60.0) -> Any:
    return q.submit(kind=kind, exercise_id=exercise, key=key, anonymous=anonymous, time_limit_s=limit,
                    checks_total=3, work=work)


def test_anonymous_share_never_takes_every_thread():
    assert [anonymous_threads_for(n) for n in (1, 2, 3, 4, 5, 8)] == [1, 1, 2, 2, 3, 4]
    assert anonymous_threads_for(4, wanted=4) == 3 and anonymous_threads_for(4, wanted=1) == 1
    assert anonymous_threads_for(1, wanted=5) == 1  # one thread: anonymous runs must still run at all


def test_round_robin_across_students_then_anonymous():
    """One student with three queued items does not hold back two others; anonymous runs come last, even
    those queued before later signed-in work; the predicted positions are the actual order."""
    q = GradingQueue(1, per_key=3, anonymous_queue_max=5)
    q.start()
    gate, order = threading.Event(), []
    try:
        blocker = _submit(q, "student:z", _held(gate, order, "Z"))
        wait_until(lambda: blocker.state == "running", 30, "the blocker started")
        free = threading.Event()
        free.set()
        jobs = {}
        for tag, key, anon in [("N1", "client:n1", True), ("A1", "student:a", False), ("A2", "student:a", False),
                               ("A3", "student:a", False), ("N2", "client:n2", True), ("B1", "student:b", False),
                               ("C1", "student:c", False), ("B2", "student:b", False)]:
            jobs[tag] = _submit(q, key, _held(free, order, tag), anonymous=anon)
        expected = ["A1", "B1", "C1", "A2", "B2", "A3", "N1", "N2"]
        assert [q.status(jobs[t])["position"] for t in expected] == list(range(1, 9))
        assert jobs["B1"].position_at_submit == 2  # queued after A1..A3, it still comes second
        gate.set()
        wait_until(lambda: all(j.state == "done" for j in jobs.values()), 30, "every job ran")
        assert order == ["Z"] + expected
    finally:
        gate.set()
        q.shutdown()


def test_signed_in_work_gets_a_thread_while_anonymous_runs_hold_their_share():
    q = GradingQueue(2)
    q.start()
    gate, order = threading.Event(), []
    try:
        a1 = _submit(q, "client:1", _held(gate, order, "anon1"), anonymous=True)
        a2 = _submit(q, "client:2", _held(gate, order, "anon2"), anonymous=True)
        wait_until(lambda: a1.state == "running", 30, "the first anonymous run started")
        assert a2.state == "queued" and q.status(a2)["position"] == 1  # the anonymous share (1 of 2) is full
        s = _submit(q, "student:s1", _noop)
        assert s.future.result(30) == "ok"  # the second thread, although anonymous work waits
        assert a1.state == "running" and a2.state == "queued"
        assert s.position_at_submit == 0 and s.waited_s is not None
    finally:
        gate.set()
        q.shutdown()


def test_limits_refuse_with_the_reason_and_a_retry_time():
    q = GradingQueue(1, queue_max=2, anonymous_queue_max=1)
    q.start()
    gate, order = threading.Event(), []
    try:
        held = _submit(q, "student:s1", _held(gate, order, "s1"))
        wait_until(lambda: held.state == "running", 30, "the first grading started")
        with pytest.raises(QueueRefused) as e:
            _submit(q, "student:s1", _noop)
        assert e.value.status == 429 and "one grading at a time per student" in e.value.message
        assert f"/api/gradings/{held.id}" in e.value.message and e.value.retry_after >= 1
        _submit(q, "client:a", _noop, anonymous=True)
        with pytest.raises(QueueRefused) as e:
            _submit(q, "client:a", _noop, anonymous=True)
        assert e.value.status == 429 and "one anonymous run at a time per client address" in e.value.message
        assert "/api/gradings/" not in e.value.message  # another person behind the same address: no id
        with pytest.raises(QueueRefused) as e:
            _submit(q, "client:b", _noop, anonymous=True)
        assert e.value.status == 429 and "anonymous share of the graders is full" in e.value.message
        _submit(q, "student:s2", _noop)
        with pytest.raises(QueueRefused) as e:
            _submit(q, "student:s3", _noop)
        assert e.value.status == 503 and e.value.type == "queue_full" and "at most 2" in e.value.message
        assert e.value.retry_after >= 1
    finally:
        gate.set()
        q.shutdown()


def test_estimates_follow_the_moving_average_and_the_clock():
    clock = ManualClock()
    q = GradingQueue(1, clock=clock)
    q.start()
    order: list[str] = []
    try:
        free = threading.Event()
        free.set()
        first = _submit(q, "student:s0", _held(free, order, "first", clock, 4.0))
        first.future.result(30)
        assert q.expected_s("x", "submission", 60) == 4.0  # the first measurement
        assert q.expected_s("y", "submission", 60) == 4.0  # another exercise: the kind's average
        assert q.expected_s("y", "run", 60) == PRIOR_S  # nothing measured for runs yet
        gate = threading.Event()
        blocker = _submit(q, "student:s1", _held(gate, order, "blocker", clock, 10.0))
        wait_until(lambda: blocker.state == "running", 30, "the blocker started")
        j2, j3 = _submit(q, "student:s2", _noop), _submit(q, "student:s3", _noop)
        assert (j2.position_at_submit, j2.wait_estimate_at_submit) == (1, 4.0)
        assert (j3.position_at_submit, j3.wait_estimate_at_submit) == (2, 8.0)
        st = q.status(j3)
        assert st["state"] == "queued" and st["estimated_wait_s"] == 8.0 and st["estimated_left_s"] == 12.0
        clock.t += 3.0  # the blocker has run 3 of its expected 4 s
        assert q.status(j2)["estimated_wait_s"] == 1.0 and q.status(blocker)["estimated_left_s"] == 1.0
        clock.t += 6.0  # past its expected time: still "at least a second"
        assert q.status(j2)["estimated_wait_s"] == 1.0
        gate.set()
        wait_until(lambda: j3.state == "done", 30, "the queue drained")
        assert blocker.ran_s == 19.0  # 9 s of the test's clock while it waited, then its own 10 s
        # moving average: 4 -> 0.7 * 4 + 0.3 * 19 = 8.5 -> two gradings of 0 s each: 5.95, 4.165
        assert q.expected_s("x", "submission", 60) == pytest.approx(4.165)
    finally:
        q.shutdown()


def test_a_short_time_limit_caps_the_estimate():
    q = GradingQueue(1)
    assert q.expected_s("x", "run", 60) == PRIOR_S
    assert q.expected_s("x", "run", 2.0) == 3.0  # a 2 s run never takes the prior's 5 s (plus 1 s slack)


# -- through the API, with a stub grader ------------------------------------------------------------

class StubGrader:
    """Scores every selected check full; ``TAG=name`` in the source names the call, ``HOLD`` makes it wait
    until :meth:`release` (a busy submission held as long as the test wants), ``STEPS`` reports progress
    per check and waits at each until released."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, Optional[float], Optional[list[str]]]] = []
        self._gates: dict[str, threading.Event] = defaultdict(threading.Event)
        self._lock = threading.Lock()

    def gate(self, tag: str) -> threading.Event:
        with self._lock:
            return self._gates[tag]

    def release(self, tag: str) -> None:
        self.gate(tag).set()

    def release_all(self) -> None:
        with self._lock:
            for g in self._gates.values():
                g.set()

    def started(self, tag: str) -> bool:
        return any(c[0] == tag for c in self.calls)

    def order(self) -> list[str]:
        return [c[0] for c in self.calls]

    def __call__(self, ex: Any, source: str, only: Optional[list[str]], time_limit: Optional[float] = None,
                 progress: Optional[Callable[..., None]] = None) -> Report:
        m = re.search(r"TAG=(\w+)", source)
        tag = m.group(1) if m else "?"
        self.calls.append((tag, time_limit, only))
        checks = [c for c in ex.checks if only is None or c.name in only]
        if "HOLD" in source:
            assert self.gate(tag).wait(60), f"{tag} was never released"
        out = []
        for i, c in enumerate(checks):
            if "STEPS" in source and progress is not None:
                progress(i, len(checks), c.name)
                assert self.gate(f"{tag}:{i}").wait(60), f"{tag} check {i} was never released"
            out.append(CheckResult(c.name, c.type, float(c.points), float(c.points), True, "ok", c.visibility))
        if progress is not None:
            progress(len(checks), len(checks), None)
        return Report(ex.id, ex.meta.title, tuple(out), 0.01)


@pytest.fixture(scope="module")
def app_client(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fair_queue")
    with client_for(settings_for(tmp, workers=1, instructor_token=None)) as client:
        token = (tmp / "instructor_token").read_text().strip()
        r = client.post("/api/instructor/roster", content=ROSTER,
                        headers={"content-type": "text/csv", "Authorization": f"Bearer {token}"})
        assert r.status_code == 200, r.text
        codes = {s["student_id"]: s["code"] for s in r.json()["students"]}
        yield client, codes


class Lab:
    """One test's server: the service with a stub grader and a queue made from ``settings`` overrides."""

    def __init__(self, client: TestClient, codes: dict[str, str], **overrides: Any):
        self.app = client.app
        self.svc = client.app.state.course
        self._settings, self._grader, self._queue = self.svc.settings, self.svc.gradings.grader, self.svc.gradings.queue
        self.svc.settings = self._settings.model_copy(update=overrides)
        self.stub = StubGrader()
        self.svc.gradings.grader = self.stub
        self.svc.gradings.queue = self.svc.gradings.new_queue()
        self.svc.gradings.queue.start()
        self.codes = codes
        self._tokens: dict[str, str] = {}

    def close(self) -> None:
        self.stub.release_all()
        self.svc.gradings.queue.shutdown()
        self.svc.settings, self.svc.gradings.grader, self.svc.gradings.queue = self._settings, self._grader, self._queue

    def anonymous(self, address: str) -> TestClient:
        return TestClient(self.app, raise_server_exceptions=False, client=(address, 40000))

    def student(self, sid: str) -> TestClient:
        c = TestClient(self.app, raise_server_exceptions=False, client=("10.0.0.99", 40000))
        if sid not in self._tokens:
            r = c.post("/api/auth/login", json={"student_id": sid, "code": self.codes[sid]})
            assert r.status_code == 200, r.text
            c.headers["X-CSRF-Token"] = r.json()["csrf_token"]
            self._tokens[sid] = c.post("/api/auth/token").json()["token"]
        c.cookies.clear()
        c.headers.pop("X-CSRF-Token", None)
        c.headers["Authorization"] = f"Bearer {self._tokens[sid]}"
        return c


@pytest.fixture()
def lab(app_client):
    made: list[Lab] = []

    def make(**overrides: Any) -> Lab:
        made.append(Lab(*app_client, **overrides))
        return made[-1]

    yield make
    for lb in made:
        lb.close()


def _run(c: TestClient, tag: str, extra: str = "", wait: bool = True) -> Any:
    return c.post(f"/api/exercises/{EX}/run" + ("" if wait else "?wait=false"),
                  json={"source": f"# TAG={tag} {extra}\n"})


def _submit_http(c: TestClient, tag: str, extra: str = "", wait: bool = True) -> Any:
    return c.post(f"/api/exercises/{EX}/submissions" + ("" if wait else "?wait=false"),
                  json={"source": f"# TAG={tag} {extra}\n"})


def _in_thread(fn: Callable[[], Any]) -> tuple[threading.Thread, dict[str, Any]]:
    out: dict[str, Any] = {}
    t = threading.Thread(target=lambda: out.update(r=fn()), daemon=True)
    t.start()
    return t, out


def test_two_busy_anonymous_runs_do_not_delay_a_signed_in_submission(lab):
    """Today's measurement was 62 s: two anonymous busy loops held both threads. Now the anonymous share is
    one of the two threads, so the submission is graded at once, while both anonymous runs are still held."""
    lb = lab(grading_threads=2)
    t1, o1 = _in_thread(lambda: _run(lb.anonymous("192.0.2.1"), "anon1", "HOLD"))
    wait_until(lambda: lb.stub.started("anon1"), 30, "the first anonymous run started")
    t2, o2 = _in_thread(lambda: _run(lb.anonymous("192.0.2.2"), "anon2", "HOLD"))
    wait_until(lambda: lb.svc.gradings.queue.stats()["waiting_anonymous"] == 1, 30, "the second anonymous run queued")
    t3, o3 = _in_thread(lambda: _submit_http(lb.student("s1"), "sub"))
    t3.join(30)
    assert not t3.is_alive(), "the submission waited behind anonymous runs"
    assert o3["r"].status_code == 201, o3["r"].text
    assert o3["r"].json()["grading"]["position"] == 0 and o3["r"].json()["score"] == MAX
    assert t1.is_alive() and t2.is_alive() and not lb.stub.started("anon2")
    lb.stub.release("anon1")
    lb.stub.release("anon2")
    for t, o in ((t1, o1), (t2, o2)):
        t.join(30)
        assert o["r"].status_code == 200, o["r"].text


def test_one_thread_a_submission_waits_at_most_one_anonymous_grading(lab):
    lb = lab(grading_threads=1)
    t1, o1 = _in_thread(lambda: _run(lb.anonymous("192.0.2.1"), "anon1", "HOLD"))
    wait_until(lambda: lb.stub.started("anon1"), 30, "the first anonymous run started")
    r2 = _run(lb.anonymous("192.0.2.2"), "anon2", wait=False)
    assert r2.status_code == 202 and r2.json()["position"] == 1
    r3 = _submit_http(lb.student("s1"), "sub", wait=False)
    assert r3.status_code == 202, r3.text
    assert r3.json()["position"] == 1  # ahead of the anonymous run that came first
    assert lb.svc.gradings.grading(r2.json()["id"], ANONYMOUS)["position"] == 2
    lb.stub.release("anon1")
    t1.join(30)
    queue = lb.svc.gradings.queue
    wait_until(lambda: queue.stats()["running"] == 0 and queue.stats()["waiting_anonymous"] == 0,
               30, "the queue drained")
    assert lb.stub.order() == ["anon1", "sub", "anon2"]


def test_second_anonymous_run_from_the_same_client_gets_429(lab):
    lb = lab()
    first = _run(lb.anonymous("198.51.100.7"), "a", "HOLD", wait=False)
    assert first.status_code == 202, first.text
    r = _run(lb.anonymous("198.51.100.7"), "b")
    assert r.status_code == 429, r.text
    assert int(r.headers["Retry-After"]) >= 1
    body = r.json()
    assert "one anonymous run at a time per client address" in body["message"]
    assert body["detail"][0]["type"] == "rate_limited"
    assert _run(lb.anonymous("198.51.100.8"), "c", wait=False).status_code == 202  # another address may
    lb.stub.release("a")


def test_second_submit_of_a_student_in_flight_gets_429(lab):
    lb = lab(grading_threads=1)
    s1 = lb.student("s2")
    first = _submit_http(s1, "first", "HOLD", wait=False)
    assert first.status_code == 202, first.text
    gid = first.json()["id"]
    for attempt in (_submit_http(s1, "again"), _run(s1, "run")):  # a run counts too: one grading each
        assert attempt.status_code == 429, attempt.text
        assert "one grading at a time per student" in attempt.json()["message"]
        assert f"/api/gradings/{gid}" in attempt.json()["message"]
        assert int(attempt.headers["Retry-After"]) >= 1
    other = _submit_http(lb.student("s3"), "other", wait=False)
    assert other.status_code == 202  # another student is not affected
    lb.stub.release("first")
    wait_until(lambda: lb.svc.gradings.grading(gid, _student("s2"))["state"] == "done", 30,
               "the first submission graded")
    assert _submit_http(s1, "later").status_code == 201  # free again once the first has ended


def _student(sid: str) -> Any:
    return Principal("student", sid)


def test_queue_bound_gives_503_and_the_anonymous_share_429(lab):
    lb = lab(grading_threads=1, grading_queue_max=2, anonymous_queue_max=1)
    assert _submit_http(lb.student("s1"), "held", "HOLD", wait=False).status_code == 202
    wait_until(lambda: lb.stub.started("held"), 30, "the first grading started")
    assert _run(lb.anonymous("203.0.113.1"), "n1", wait=False).status_code == 202
    r = _run(lb.anonymous("203.0.113.2"), "n2")
    assert r.status_code == 429 and "anonymous share of the graders is full" in r.json()["message"], r.text
    assert "sign in" in r.json()["message"] and int(r.headers["Retry-After"]) >= 1
    assert _submit_http(lb.student("s2"), "s2", wait=False).status_code == 202
    r = _submit_http(lb.student("s3"), "s3")
    assert r.status_code == 503, r.text
    assert "grading queue is full" in r.json()["message"] and r.json()["detail"][0]["type"] == "queue_full"
    assert int(r.headers["Retry-After"]) >= 1
    lb.stub.release("held")


def test_position_estimate_and_status_while_waiting_then_the_result(lab):
    lb = lab(grading_threads=1)
    svc = lb.svc
    s1, s2 = lb.student("s1"), lb.student("s2")
    held = _submit_http(s1, "held", "HOLD", wait=False).json()
    assert held["state"] in ("queued", "running") and held["status_url"] == f"/api/gradings/{held['id']}"
    wait_until(lambda: lb.stub.started("held"), 30, "the first grading started")
    r = _submit_http(s2, "waits", "STEPS", wait=False)
    assert r.status_code == 202, r.text
    st = r.json()
    assert st["state"] == "queued" and st["position"] == 1 and st["queue_length"] == 1
    expected = svc.gradings.queue.expected_s(EX, "submission", load_exercise(EX).meta.time_limit)
    assert 0 < st["estimated_wait_s"] <= expected and st["estimated_left_s"] > st["estimated_wait_s"]
    assert st["result"] is None and st["error"] is None and st["kind"] == "submission"
    assert st["checks"] == len(CHECKS) and st["progress"] is None
    got = s2.get(st["status_url"])
    assert got.status_code == 200 and got.json()["position"] == 1
    # only its owner (and the instructor) may follow it
    assert s1.get(st["status_url"]).status_code == 404
    assert lb.anonymous("192.0.2.9").get(st["status_url"]).status_code == 404
    assert s2.get("/api/gradings/" + "0" * 32).status_code == 404
    assert s2.get("/api/gradings/not-an-id").status_code == 422
    lb.stub.release("held")
    # running: progress per check, hidden checks by number only
    assert HIDDEN, f"{EX} has no hidden check any more: pick another exercise for this test"
    shown = visibility_mod.display_names(list(_EXERCISE.checks), False)
    for i, name in enumerate(CHECKS):
        want = {"done": i, "total": len(CHECKS), "current": shown[name]}
        wait_until(lambda: s2.get(st["status_url"]).json()["progress"] == want, 30, f"progress at check {i}")
        now = s2.get(st["status_url"])
        assert now.json()["state"] == "running" and now.json()["position"] is None
        assert not any(h in now.text for h in HIDDEN)  # a hidden check's name would hint at its scenario
        if name in HIDDEN:
            assert shown[name].startswith("hidden check ")
        lb.stub.release(f"waits:{i}")
    done = wait_until(lambda: (lambda b: b if b["state"] == "done" else None)(s2.get(st["status_url"]).json()),
                      30, "the grading ended")
    sub = done["result"]
    assert sub["student_id"] == "s2" and sub["score"] == MAX and sub["report"]["checks"]
    assert sub["grading"]["position"] == 1 and sub["grading"]["waited_s"] >= 0
    assert s2.get(f"/api/submissions/{sub['id']}").status_code == 200  # recorded without anyone waiting


def test_synchronous_answers_tell_how_the_grading_waited(lab):
    lb = lab(grading_threads=1)
    r = _run(lb.anonymous("192.0.2.20"), "quick")
    assert r.status_code == 200, r.text
    g = r.json()["grading"]
    assert g["position"] == 0 and g["estimated_wait_s"] == 0.0 and g["anonymous"] is True
    assert _EXERCISE.meta.time_limit > 10.0
    assert g["time_limit_s"] == 10.0 and "anonymous runs get 10 s" in g["note"]
    assert [c["name"] for c in r.json()["checks"]] == VISIBLE  # the report as before, plus `grading`
    held = _submit_http(lb.student("s4"), "held", "HOLD", wait=False).json()
    wait_until(lambda: lb.stub.started("held"), 30, "the first grading started")
    t, o = _in_thread(lambda: _submit_http(lb.student("s5"), "queued"))
    wait_until(lambda: lb.svc.gradings.queue.stats()["waiting"] == 1, 30, "the second submission queued")
    lb.stub.release("held")
    t.join(30)
    assert o["r"].status_code == 201, o["r"].text
    g = o["r"].json()["grading"]
    assert g["position"] == 1 and g["estimated_wait_s"] > 0 and g["anonymous"] is False and g["note"] is None
    assert lb.svc.gradings.grading(held["id"], _student("s4"))["state"] == "done"


def test_the_anonymous_time_limit_is_what_the_grader_gets(lab, monkeypatch):
    lb = lab(anonymous_time_limit_s=3.5)
    assert _run(lb.anonymous("192.0.2.30"), "anon").status_code == 200
    assert _run(lb.student("s1"), "signed").status_code == 200
    assert _submit_http(lb.student("s1"), "sub").status_code == 201
    limits = {tag: limit for tag, limit, _ in lb.stub.calls}
    assert limits == {"anon": 3.5, "signed": None, "sub": None}  # None: the exercise's own limit
    # the default grader hands it on to app.grading.grade(..., time_limit=...)
    seen: list[Optional[float]] = []

    def fake_grade(ex: Any, source: str, only: Any = None, time_limit: Optional[float] = None,
                   progress: Any = None) -> Report:
        seen.append(time_limit)
        return Report(ex.id, ex.meta.title, ())

    monkeypatch.setattr(gradings_mod, "grade", fake_grade)
    lb.svc.gradings.grader = gradings_mod.default_grader
    assert _run(lb.anonymous("192.0.2.31"), "anon").status_code == 200
    assert _submit_http(lb.student("s2"), "sub").status_code == 201
    assert seen == [3.5, None]
    # an exercise whose own limit is shorter keeps it
    lb.svc.settings = lb.svc.settings.model_copy(update={"anonymous_time_limit_s": 500.0})
    assert _run(lb.anonymous("192.0.2.32"), "anon").json()["grading"]["time_limit_s"] == \
        load_exercise(EX).meta.time_limit


def test_a_legacy_three_argument_grader_still_works(lab):
    lb = lab()
    calls = []
    lb.svc.gradings.grader = lambda ex, source, only: calls.append(only) or Report(ex.id, ex.meta.title, ())
    assert _run(lb.anonymous("192.0.2.40"), "x").status_code == 200 and len(calls) == 1


def test_stopping_ends_waiting_gradings_with_503(lab):
    lb = lab(grading_threads=1)
    _submit_http(lb.student("s1"), "held", "HOLD", wait=False)
    wait_until(lambda: lb.stub.started("held"), 30, "the first grading started")
    t, o = _in_thread(lambda: _submit_http(lb.student("s2"), "waits"))
    wait_until(lambda: lb.svc.gradings.queue.stats()["waiting"] == 1, 30, "the second submission queued")
    lb.svc.gradings.queue.shutdown("the server is stopping; submit again when it is back")
    t.join(30)
    assert o["r"].status_code == 503 and "stopping" in o["r"].json()["message"], o["r"].text


# -- the real sandbox -------------------------------------------------------------------------------

def test_real_sandbox_anonymous_busy_loop_is_stopped_by_the_short_limit(tmp_path):
    with client_for(settings_for(tmp_path, workers=1, instructor_token=None, anonymous_time_limit_s=2.0)) as c:
        t0 = time.monotonic()
        r = c.post(f"/api/exercises/{EX}/run", json={"source": "while True:\n    pass\n"})
        took = time.monotonic() - t0
    assert r.status_code == 200, r.text
    body = r.json()
    assert took < 20, f"the run took {took:.1f} s"  # the exercise allows 60 s; 2 s plus the sandbox's start
    assert body["score"] == 0 and body["checks"]
    assert all("did not finish loading within 2 s" in ch["message"] for ch in body["checks"]), body["checks"]
    assert body["grading"]["time_limit_s"] == 2.0 and "anonymous runs get 2 s" in body["grading"]["note"]


def test_an_ended_grading_is_kept_for_a_while_then_forgotten():
    clock = ManualClock()
    q = GradingQueue(1, keep_s=600.0, clock=clock)
    q.start()
    try:
        job = _submit(q, "student:s1", _noop)
        assert job.future.result(30) == "ok"
        wait_until(lambda: job.state == "done", 30, "the job was marked done")
        clock.t += 599.0
        assert q.get(job.id) is job and q.status(job)["state"] == "done"
        clock.t += 2.0
        assert q.get(job.id) is None
    finally:
        q.shutdown()


def test_grade_reports_progress_check_by_check():
    """grade()'s progress hook: called as each check starts, then once at the end with all done."""
    from app.grading import grade

    seen: list[tuple[int, int, object]] = []
    source = (ROOT / "solutions" / "exercise_10_18.py").read_text()
    report = grade("exercise_10_18", source, progress=lambda done, total, name: seen.append((done, total, name)))
    names = [c.name for c in report.checks]
    assert [n for _, _, n in seen[:-1]] == names and seen[-1] == (len(names), len(names), None)
    assert all(total == len(names) and 0 <= done <= total for done, total, _ in seen)
