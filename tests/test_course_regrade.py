"""Regrading after an exercise's checks changed (the real grader, over HTTP).

Two students submit exercise 10.10; then the instructor changes its checks.toml (one check is
worth more points, another gets a tolerance the submissions cannot meet) and regrades. What
app/course/batch_jobs.py promises (``regrade`` and ``_record_job``): every stored submission is
graded again by the *current* checks and its row is rewritten in place -- same id, same source
and submission time, the new report, score and maximum, marked ``regraded`` -- never duplicated.

The exercise folder is a copy in a temporary directory (``app.grading.exercise.EXERCISES_DIR``
points there). The regrade job runs in the worker pool, so the pool forks its workers from this
process (which has the changed folder) instead of starting them from a fresh fork server.
"""

from __future__ import annotations

import functools
import shutil
import time

import sqlalchemy
from sqlalchemy.orm import Session

import app.api.service as api_service
import app.grading.exercise as exercise_mod
from app.grading import grade, load_exercise
from app.jobs import LocalProcessPool
from app.store.course_models import SubmissionRow
from test_api_support import ROOT, client_for, settings_for, wait_status

EX = "exercise_10_10"  # 12 points: 4 + 2 + 4 visible, 2 hidden
GAINS = "gains are critically damped with stiffness 20"
DAMPED = "closed loop is critically damped (simulated)"
TOKEN = "instructor-secret-for-regrade-tests"


def _wait(client, url, headers, timeout=180.0):
    return wait_status(client, url, headers, timeout=timeout, poll=0.2)


def _change_checks(folder) -> None:
    """GAINS: 2 -> 5 points; DAMPED: a tolerance of 1e-9 m, far below the 1 kHz hold's 1e-3 m."""
    path = folder / "checks.toml"
    text = path.read_text()
    # the file as written: the name and k_cl are placeholders of the exercise's variants (issue 15)
    gains = GAINS.replace("20", "{{k_cl}}")
    edits = [(f'name = "{gains}"\ntype = "gains_critical"\npoints = 2\n',
              f'name = "{gains}"\ntype = "gains_critical"\npoints = 5\n'),
             (f'name = "{DAMPED}"\ntype = "critically_damped_response"\npoints = 4\nk_cl = "{{{{k_cl}}}}"\n'
              'tol_abs = 2e-3\ntol_rel = 0.01\n',
              f'name = "{DAMPED}"\ntype = "critically_damped_response"\npoints = 4\nk_cl = "{{{{k_cl}}}}"\n'
              'tol_abs = 1e-9\ntol_rel = 0.0\n')]
    for old, new in edits:
        assert text.count(old) == 1, f"{path} no longer reads as this test expects: {old!r}"
        text = text.replace(old, new)
    path.write_text(text)


def test_regrade_after_the_checks_changed_rewrites_the_stored_submissions(tmp_path, monkeypatch):
    exercises = tmp_path / "exercises"
    shutil.copytree(ROOT / "exercises" / EX, exercises / EX)
    monkeypatch.setattr(exercise_mod, "EXERCISES_DIR", exercises)
    monkeypatch.setattr(api_service, "LocalProcessPool", functools.partial(LocalProcessPool, start_method="fork"))
    sources = {"s1": (ROOT / "solutions" / f"{EX}.py").read_text(),
               "s2": (ROOT / "tests" / "submissions" / EX / "missing_coupling.py").read_text()}
    inst = {"Authorization": f"Bearer {TOKEN}"}

    with client_for(settings_for(tmp_path, workers=1, instructor_token=TOKEN)) as c:
        r = c.post("/api/instructor/roster", headers={**inst, "content-type": "text/csv"},
                   content="student_id,name,email\ns1,A One,a@x.org\ns2,B Two,b@x.org\n")
        assert r.status_code == 200, r.text
        codes = {s["student_id"]: s["code"] for s in r.json()["students"]}
        before = {}
        for sid, source in sources.items():
            login = c.post("/api/auth/login", json={"student_id": sid, "code": codes[sid]})
            assert login.status_code == 200, login.text
            csrf = {"X-CSRF-Token": login.json()["csrf_token"]}
            r = c.post(f"/api/exercises/{EX}/submissions", json={"source": source}, headers=csrf)
            assert r.status_code == 201, r.text
            c.post("/api/auth/logout", headers=csrf)
            (before[sid],) = c.get(f"/api/instructor/students/{sid}/submissions", headers=inst).json()
        assert before["s1"]["raw_score"] == 12.0 and before["s1"]["max_score"] == 12.0
        assert before["s2"]["raw_score"] < 12.0 and before["s2"]["max_score"] == 12.0

        _change_checks(exercises / EX)
        changed = load_exercise(EX)
        assert changed.folder == exercises / EX and changed.max_score == 15.0
        # Changing the checks alone changes no recorded score.
        for sid in sources:
            (now,) = c.get(f"/api/instructor/students/{sid}/submissions", headers=inst).json()
            assert (now["raw_score"], now["max_score"]) == (before[sid]["raw_score"], 12.0)

        r = c.post(f"/api/instructor/exercises/{EX}/regrade", headers=inst)
        assert r.status_code == 202 and r.json()["total"] == 2, r.text
        status = _wait(c, f"/api/instructor/batches/{r.json()['job_id']}", inst)
        assert status["status"] == "done" and status["failed"] == 0 and status["recorded"] == 2, status

        after = {}
        for sid, source in sources.items():
            (after[sid],) = c.get(f"/api/instructor/students/{sid}/submissions", headers=inst).json()  # in place
            a, b = after[sid], before[sid]
            assert (a["id"], a["submitted_at"], a["source"], a["origin"]) == (b["id"], b["submitted_at"], source,
                                                                              "web")
            # the new checks decide: the same score as grading the source now, by the changed exercise
            fresh = grade(changed, source)
            assert (a["raw_score"], a["max_score"]) == (fresh.score, 15.0)
            checks = {x["name"]: x for x in a["report"]["checks"]}
            assert checks[GAINS]["max_points"] == 5.0
            assert not checks[DAMPED]["passed"] and checks[DAMPED]["points"] == 0.0
            assert "tolerance 1e-09" in checks[DAMPED]["message"]
        # the solution: 4 (model) + 5 (gains, now worth 5) + 0 (the tolerance nobody meets) + 2 (hidden)
        assert after["s1"]["raw_score"] == 11.0
        assert after["s2"]["raw_score"] != before["s2"]["raw_score"]
        rows = {row["student_id"]: row for row in c.get("/api/instructor/gradebook", headers=inst).json()["rows"]}
        assert rows["s1"][EX] == 11.0 and rows["s2"][EX] == after["s2"]["raw_score"]

    engine = sqlalchemy.create_engine(f"sqlite:///{tmp_path}/lab.db")
    try:
        with Session(engine) as s:
            stored = s.scalars(sqlalchemy.select(SubmissionRow).where(SubmissionRow.exercise_id == EX)).all()
            assert sorted(row.student_id for row in stored) == ["s1", "s2"]  # replaced, not added
            assert all(row.regraded and row.graded_at >= row.submitted_at for row in stored)
            assert {row.student_id: row.score for row in stored} == {sid: after[sid]["raw_score"] for sid in after}
    finally:
        engine.dispose()
