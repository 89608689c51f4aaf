"""Batched calls (several functions, one round trip) and spare workers started ahead of demand.

Both are speed measures (issue 16); what is tested here is that they change nothing else: a batch
answers exactly what separate calls answer, fails as they fail (naming the function), and a forged
batch answer is a protocol violation; a spare is confined before it gets its source, serves one
submission, is skipped when it died while waiting, and grading with spares gives the same reports.
"""

from __future__ import annotations

import os
import signal
import textwrap
import time

import numpy as np
import pytest
from sandbox_forgery import FIND_SHARED_MEMORY

from app.sandbox import (BadReturnValue, Limits, MissingFunction, SandboxRunner, SandboxSessionRunner,
                         SubmissionCrashed, SubmissionError)
from app.sandbox.protocol import area_sizes
from app.sandbox.spares import SparePool

FAST = Limits(call_timeout_s=2.0, startup_timeout_s=30.0, memory_mb=512, cpu_s=20)

SOURCE = textwrap.dedent("""
    import numpy as np

    def alpha(q, qd):
        return np.array([[2.0 + q]])

    def beta(q, qd):
        return 5.0 * q * qd - 12.0

    def matrix(q, qd):
        return np.arange(6.0).reshape(2, 3) * q

    def vector(q, qd):
        return [q, qd, q + qd]

    def raises(q, qd):
        return 1.0 / 0.0

    def nan(q, qd):
        return float("nan")

    def text(q, qd):
        return "1.0"
""")


@pytest.fixture(scope="module")
def runner():
    r = SandboxRunner(SOURCE, FAST)
    r.start()
    yield r
    r.close()


def test_a_batch_answers_what_separate_calls_answer(runner):
    names = ["alpha", "beta", "matrix", "vector"]
    for q, qd in [(0.3, -1.2), (-2.0, 0.5), (0.0, 0.0)]:
        batch = runner.call_many(names, q, qd)
        alone = [runner.call(n, q, qd) for n in names]
        for b, a in zip(batch, alone):
            assert b.shape == a.shape and b.dtype == np.float64
            np.testing.assert_array_equal(b, a)
    twice = runner.call_many(["beta", "beta"], 0.5, 2.0)  # a function may appear twice: called twice
    assert [float(x) for x in twice] == [-7.0, -7.0]
    a, b = runner.call_many(["alpha", "beta"], 0.5, 2.0, expect_shapes=[(1, 1), (1,)])
    assert a.shape == (1, 1) and b.shape == (1,)
    assert a[0, 0] == 2.5 and b[0] == 5.0 * 0.5 * 2.0 - 12.0


@pytest.mark.parametrize("bad, error, words", [
    ("raises", SubmissionError, "ZeroDivisionError"),
    ("nan", BadReturnValue, "non-finite"),
    ("text", BadReturnValue, "str"),
    ("nowhere", MissingFunction, "does not define"),
])
def test_a_failing_function_in_a_batch_fails_as_it_would_alone_and_is_named(runner, bad, error, words):
    with pytest.raises(error, match=words) as alone:
        runner.call(bad, 1.0, 2.0)
    for names in (["alpha", bad], [bad, "beta"]):
        with pytest.raises(error, match=words) as batch:
            runner.call_many(names, 1.0, 2.0)
        assert batch.value.function == bad
        assert str(batch.value) == str(alone.value)
    assert runner.call_many(["alpha", "beta"], 1.0, 2.0)[1][()] == -2.0  # the worker goes on


def test_a_wrong_shape_in_a_batch_names_the_function(runner):
    with pytest.raises(BadReturnValue, match=r"beta\(\) returned an array of shape \(\), expected shape \(2,\)"):
        runner.call_many(["alpha", "beta"], 1.0, 2.0, expect_shapes=[(1, 1), (2,)])


def test_bad_batches_are_refused_before_anything_is_sent(runner):
    for names in ([], ["alpha", "not a name"], ["alpha", "beta,vector"], [f"f{i}" for i in range(17)]):
        with pytest.raises(ValueError):
            runner.call_many(names, 1.0, 2.0)
    with pytest.raises(ValueError, match="one entry per name"):
        runner.call_many(["alpha", "beta"], 1.0, 2.0, expect_shapes=[(1, 1)])


FORGE = FIND_SHARED_MEMORY + '''
def first(q):
    return q

def forge(q):
    """Write a forged batch answer straight into the shared memory, then hang."""
    mm = _shared()
    seq = struct.unpack_from("<I", mm, 0)[0]
    off = 4096 + {REQ}
    kind = int(q)
    if kind == 0:   # three answers for a batch of two
        struct.pack_into("<IBBH", mm, off, 64, 13, 3, 0)
    elif kind == 1:  # a shape of 1000 values and the data of one
        struct.pack_into("<IBBH10I", mm, off, 48, 13, 2, 0, 1, 1000, 0, 0, 0, 1, 1, 0, 0, 0)
    else:           # five dimensions
        struct.pack_into("<IBBH10I", mm, off, 56, 13, 2, 0, 5, 1, 1, 1, 1, 0, 0, 0, 0, 0)
    struct.pack_into("<I", mm, 64, seq)
    time.sleep(100)
'''


@pytest.mark.parametrize("kind", [0, 1, 2])
def test_forged_batch_answers_are_protocol_violations(kind):
    req = area_sizes(FAST.max_source_bytes, FAST.max_result_values)[0]
    r = SandboxRunner(FORGE.replace("{REQ}", str(req)), FAST)
    try:
        r.start()
        with pytest.raises(SubmissionCrashed, match="broke the sandbox protocol"):
            r.call_many(["first", "forge"], float(kind), timeout=0.5)
        assert not r.alive
    finally:
        r.close()


# ---------------------------------------------------------------------------
# spares
# ---------------------------------------------------------------------------
def _wait_ready(pool: SparePool, n: int, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while len(pool._ready) < n:
        assert time.monotonic() < end, "the pool did not fill"
        time.sleep(0.05)


def _pid(r: SandboxRunner) -> int:
    return r._sp.proc.pid


@pytest.fixture
def pool():
    """A pool of one spare, booted; closed (its spares killed) afterwards."""
    p = SparePool(FAST, size=1)
    try:
        p.warm()
        _wait_ready(p, 1)
        yield p
    finally:
        p.close()


def test_a_spare_is_confined_before_its_source_and_serves_one_submission(pool):
    spare = pool._ready[0]
    assert spare.booted and spare.functions == () and spare.source == ""
    if os.geteuid() == 0:  # it already runs as an unprivileged sandbox uid
        assert spare.uid is not None and spare.uid >= 1000
    first = pool.take("def f():\n    return 1.0\n")
    assert first is spare
    first.start()
    assert first.functions == ("f",) and float(first.call("f")[()]) == 1.0
    assert not first.booted  # it holds a submission now: never a spare again
    _wait_ready(pool, 1)  # a replacement was started
    second = pool.take("def f():\n    return 2.0\n")
    second.start()
    assert _pid(second) != _pid(first) and float(second.call("f")[()]) == 2.0
    assert float(first.call("f")[()]) == 1.0  # the two never share a process
    first.close()
    second.close()
    assert pool.started >= 2 and pool.taken == 2


def test_a_spare_that_died_while_it_waited_is_never_handed_out(pool):
    dead = pool._ready[0]
    os.killpg(_pid(dead), signal.SIGKILL)
    dead._sp.proc.wait(10)
    r = pool.take("def f():\n    return 3.0\n")
    assert r is None or r is not dead
    if r is None:  # no live spare yet: the session starts its own worker, as without a pool
        r = SandboxRunner("def f():\n    return 3.0\n", FAST)
    r.start()
    assert float(r.call("f")[()]) == 3.0
    r.close()


def test_a_spare_takes_the_start_up_limit_of_its_submission_and_no_other_limit(pool):
    with pytest.raises(ValueError, match="only in startup_timeout_s"):
        pool._ready[0].attach("x = 1", FAST.model_copy(update={"memory_mb": 4096}))
    r = pool.take("import time\ntime.sleep(30)\n", FAST.model_copy(update={"startup_timeout_s": 0.5}))
    assert r is not None
    with pytest.raises(SubmissionError, match="did not finish loading within 0.5 s"):  # not its 30 s
        r.start()
    r.close()


def test_a_session_runner_with_spares_loads_and_fails_as_one_without():
    with_spares = SandboxSessionRunner(FAST, spares=1)
    without = SandboxSessionRunner(FAST)
    with_spares.warm()
    for source, expect in [("def f():\n    return 4.0\n", 4.0), ("def f(:\n", SubmissionError),
                           ("raise RuntimeError('at import')\n", SubmissionError)]:
        outcomes = []
        for runner in (with_spares, without):
            try:
                r = runner.start(source)
            except SubmissionError as exc:
                outcomes.append((type(exc), str(exc)))
                continue
            outcomes.append(float(r.call("f")[()]))
            r.close()
        assert outcomes[0] == outcomes[1], outcomes
        if expect is SubmissionError:
            assert outcomes[0][0] is SubmissionError
        else:
            assert outcomes[0] == expect


class _OneCallAtATime:
    """A runner whose sessions make one round trip per function, as before batches existed, and cannot be
    renewed (every group of checks gets a worker started for it, as before renewal existed)."""

    def __init__(self, inner):
        self.inner = inner
        self.starts = 0

    def start(self, source, timeout=None):
        self.starts += 1
        session = self.inner.start(source, timeout)
        session.renew = None  # (the grader falls back to a new session)

        def call_many(names, *args, expect_shapes=None, timeout=None):
            shapes = expect_shapes or [None] * len(names)
            return [session.call(n, *args, expect_shape=s, timeout=timeout) for n, s in zip(names, shapes)]

        session.call_many = call_many
        return session


class _Counting:
    """Counts the sessions a runner starts."""

    def __init__(self, inner):
        self.inner = inner
        self.starts = 0

    def start(self, source, timeout=None):
        self.starts += 1
        return self.inner.start(source, timeout)


@pytest.mark.parametrize("exercise, old, new", [
    ("exercise_10_10", "5.0 * x * xd", "4.0 * x * xd"),
    ("exercise_10_17", "missing_sine.py", None),
    ("programming_exercise", "ignores_payload.py", None),
])
def test_grading_with_spares_and_batches_gives_the_reports_it_gave_without(exercise, old, new):
    """The same scores and messages, check by check, for a right and a wrong answer, with spares, batched
    calls and renewed workers and with none of them; with renewal a grading starts one worker per lane."""
    from pathlib import Path

    from app.grading import grade
    from app.grading.runner import SandboxAdapter

    root = Path(__file__).resolve().parents[1]
    right = (root / "solutions" / f"{exercise}.py").read_text()
    if new is not None:
        wrong = right.replace(old, new)
    else:  # a wrong answer of the corpus
        wrong = (root / "tests" / "submissions" / exercise / old).read_text()
    assert wrong != right
    fast, plain = _Counting(SandboxAdapter(spares=2)), _OneCallAtATime(SandboxAdapter(spares=0))
    one_lane = _Counting(fast.inner)
    fast.inner.warm()
    scores = []
    for source in (right, wrong):
        a, b = grade(exercise, source, fast, workers=2), grade(exercise, source, plain, workers=2)
        c1 = grade(exercise, source, one_lane, workers=1)  # every group on one worker, renewed in turn
        assert [(c.name, c.points, c.passed, c.message) for c in a.checks] == \
            [(c.name, c.points, c.passed, c.message) for c in b.checks] == \
            [(c.name, c.points, c.passed, c.message) for c in c1.checks]
        scores.append(a.score)
    assert scores[0] == a.max_score > scores[1]
    from app.grading.exercise import load_exercise
    from app.grading.grade import SIMULATING

    simulating = sum(c.type in SIMULATING for c in load_exercise(exercise).checks)
    assert plain.starts == 2 * max(1, simulating)  # one worker per group of checks, as before
    assert fast.starts == 2 * min(2, max(1, simulating))  # one per lane: the other groups renew it
    assert one_lane.starts == 2


def test_a_grading_takes_fewer_lanes_while_others_share_the_cores():
    """Alone, a grading gets LAB_GRADING_LANES lanes (each a sandboxed worker); gradings side by side share
    the cores, at least one lane each, never more than the setting."""
    from app.grading.grade import auto_lanes

    assert auto_lanes(1, 2, 2) == 2 and auto_lanes(2, 2, 2) == 1 and auto_lanes(5, 2, 2) == 1
    assert auto_lanes(2, 8, 2) == 2 and auto_lanes(1, 8, 4) == 4 and auto_lanes(3, 8, 4) == 2
    assert auto_lanes(1, 1, 2) == 1 and auto_lanes(0, 2, 2) == 2


def test_a_batch_item_is_graded_in_one_lane(monkeypatch):
    """Batch and regrade items run side by side in the worker processes, so each takes one sandboxed worker."""
    from app.course import batch

    seen = {}

    def fake_grade(exercise, source, runner=None, **kw):
        seen.update(kw)
        from app.grading.report import Report
        return Report(exercise.id, exercise.meta.title, ())

    import importlib

    monkeypatch.setattr(importlib.import_module("app.grading.grade"), "grade", fake_grade)
    out = batch.grade_entry_task({"entry": {"exercise_id": "exercise_10_10", "source": "x = 1\n"}})
    assert seen.get("workers") == 1 and out["status"] == batch.GRADED


def test_a_file_that_imports_lab_gets_a_spare_with_lab_loaded_and_the_same_answers():
    """The student package is loaded before the file arrives only for a file that imports it; either way
    the file sees the same module."""
    from app.sandbox.runner import wanted_preload
    from app.sandbox.spares import shared_pool

    uses = "import numpy as np\nfrom lab import ThreeLinkArm\n\ndef n():\n    return float(ThreeLinkArm().n)\n"
    assert wanted_preload(uses) == ("lab",)
    assert wanted_preload("import numpy\nimport labrador\nfrom .lab import x\n") == ()
    assert wanted_preload("def broken(:\n") == ()
    runner = SandboxSessionRunner(FAST, spares=1)
    runner.warm()
    pool = shared_pool(FAST, None, 1, ("lab",))
    _wait_ready(pool, 1)
    spare = pool._ready[0]
    r = runner.start(uses)
    try:
        assert r is spare and r.preload == ("lab",)
        assert float(r.call("n")[()]) == 3.0
    finally:
        r.close()
    cold = SandboxRunner(uses, FAST)  # no preload: the file's own import
    try:
        cold.start()
        assert float(cold.call("n")[()]) == 3.0
    finally:
        cold.close()
    with pytest.raises(Exception, match="cannot preload"):
        SandboxRunner("", FAST, preload=("os",))


def test_no_spare_is_used_once_confinement_no_longer_resolves(monkeypatch):
    """Spares booted while bubblewrap worked are not handed out after it stopped working: the start fails
    as it would without spares (the grader then answers GradingUnavailable and records nothing)."""
    from app.sandbox import SandboxError
    from app.sandbox import runner as runner_mod
    from app.sandbox.spares import shared_pool

    runner = SandboxSessionRunner(FAST, spares=1)
    runner.warm()
    pool = shared_pool(FAST, None, 1, ())
    _wait_ready(pool, 1)

    def gone(level):
        raise SandboxError("bwrap is not on PATH")

    monkeypatch.setattr(runner_mod, "resolve_level", gone)
    taken = pool.taken
    with pytest.raises(SandboxError, match="bwrap is not on PATH"):
        runner.start("def f():\n    return 1.0\n")
    assert pool.taken == taken
