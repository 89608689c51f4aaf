"""Per-student variants through the API (issue 15), with the real sandboxed grader.

In an assignment with ``"variants": true`` three students see statements of Exercise 10.10 of which at
least two differ, each stable on a second visit and after a new app instance on the same database and
data dir; the book's answer does not get full marks for all of them; submissions keep their numbers
(submission view, gradebook CSV, exports), a regrade grades against the same numbers, and the similarity
report flags the same code handed in for different numbers. Signed-out visitors, and everyone once the
assignment's variants are off, see the book's numbers.
"""

from __future__ import annotations

import base64
import csv
import io
import json
import zipfile

from app.course.variants import SECRET_FILE, variant_values
from app import cli
from app.grading.variants import substitute_text, variant_label
from app.store.course_models import AssignmentRow
from test_api_support import ROOT, client_for, settings_for, wait_status

EX = "exercise_10_10"
TOKEN = "instructor-secret-for-variant-tests"
INST = {"Authorization": f"Bearer {TOKEN}"}
#: f = 5 x xd + 2 xdd - 12 as the statement's MathML renders the book's numbers
BOOK = ("<mn>5</mn><mi>x</mi><mover><mi>x</mi><mo>&#x002D9;</mo></mover><mo>&#x0002B;</mo><mn>2</mn><mover>"
        "<mi>x</mi><mo>&#x000A8;</mo></mover><mo>&#x02212;</mo><mn>12</mn>")
STUDENTS = [f"s{i:02d}" for i in range(30)]


def _login(c, sid: str, code: str) -> dict[str, str]:
    r = c.post("/api/auth/login", json={"student_id": sid, "code": code})
    assert r.status_code == 200, r.text
    return {"X-CSRF-Token": r.json()["csrf_token"]}


def _detail(c, headers: dict[str, str] | None = None) -> dict:
    r = c.get(f"/api/exercises/{EX}", headers=headers or {})
    assert r.status_code == 200, r.text
    return r.json()


def test_students_get_their_own_numbers_everywhere(tmp_path, monkeypatch):
    settings = settings_for(tmp_path, workers=1, instructor_token=TOKEN)
    book_source = (ROOT / "solutions" / f"{EX}.py").read_text()
    roster = "student_id,name,email\n" + "".join(f"{s},Student {s},{s}@x.org\n" for s in STUDENTS)
    seen: dict[str, str] = {}
    with client_for(settings) as c:
        r = c.post("/api/instructor/roster", headers={**INST, "content-type": "text/csv"}, content=roster)
        assert r.status_code == 200, r.text
        codes = {s["student_id"]: s["code"] for s in r.json()["students"]}
        body = {"id": "hw1", "title": "Homework 1", "exercises": [EX], "due_at": "2040-01-01T00:00:00Z",
                "variants": True}
        bad = c.post("/api/instructor/assignments", headers=INST, json={**body, "variants": "yes"})
        assert bad.status_code == 422 and "variants" in bad.json()["message"], bad.text
        r = c.post("/api/instructor/assignments", headers=INST, json=body)
        assert r.status_code == 201 and r.json()["variants"] is True, r.text

        anonymous = _detail(c)
        assert BOOK in anonymous["statement_html"] and anonymous["variant"] is None

        subs = {}
        for sid in STUDENTS[:3]:
            csrf = _login(c, sid, codes[sid])
            first, second = _detail(c, csrf), _detail(c, csrf)
            assert first["statement_html"] == second["statement_html"]  # stable on a second visit
            v = first["variant"]
            assert v is not None and not v["book"] and set(v["values"]) == {"m", "v_cross", "g0", "k_cl"}
            assert first["statement_html"] != anonymous["statement_html"]
            seen[sid] = first["statement_html"]
            # "try my numbers": the playground's share link, on this student's plant
            link = first["playground_url"]
            assert link.startswith("/playground#s=")
            b64 = link.split("#s=", 1)[1]
            doc = json.loads(base64.urlsafe_b64decode(b64 + "=" * (-len(b64) % 4)))
            assert doc["model"] == {"name": EX, "params": {k: v["values"][k] for k in ("m", "v_cross", "g0")}}
            assert doc["controller"]["params"]["kp"] == v["values"]["k_cl"]
            # the visible checks run against the student's numbers too
            run = c.post(f"/api/exercises/{EX}/run", json={"source": book_source}, headers=csrf)
            assert run.status_code == 200, run.text
            r = c.post(f"/api/exercises/{EX}/submissions", json={"source": book_source}, headers=csrf)
            assert r.status_code == 201, r.text
            assert r.json()["variant"]["values"] == v["values"]
            subs[sid] = r.json()
            c.post("/api/auth/logout", headers=csrf)
        assert len(set(seen.values())) >= 2
        assert not all(s["raw_score"] == s["max_score"] for s in subs.values()), subs
        # the book's answer misses this student's coefficients, and the feedback names them
        worst = min(subs.values(), key=lambda s: s["raw_score"])
        messages = " ".join(ch["message"] for ch in worst["report"]["checks"] if not ch["passed"])
        assert any(f"{x:g}" in messages for x in worst["variant"]["values"].values()), messages

        # at least 90 % of 30 students get distinct numbers (the function the pages and graders use)
        svc = c.app.state.course
        with svc.context.session() as s:
            a = s.get(AssignmentRow, "hw1")
        numbers = [variant_values(svc.context, a, EX, sid) for sid in STUDENTS]
        assert len({tuple(sorted(n.items())) for n in numbers}) >= 27

        # the instructor sees each student's numbers: submission view, gradebook, exports
        sub = c.get(f"/api/submissions/{subs['s00']['id']}", headers=INST).json()
        assert sub["variant"]["values"] == subs["s00"]["variant"]["values"]
        book = c.get("/api/instructor/gradebook", headers=INST).json()
        assert f"{EX}:variant" in book["columns"]
        rows = {r["student_id"]: r for r in csv.DictReader(io.StringIO(
            c.get("/api/instructor/gradebook.csv", headers=INST).text))}
        assert rows["s00"][f"{EX}:variant"] == subs["s00"]["variant"]["label"]
        assert rows["s05"][f"{EX}:variant"] == ""  # nothing handed in
        export = f"/api/instructor/submissions/{subs['s00']['id']}/export?format="
        gs = c.get(export + "gradescope", headers=INST)
        assert gs.status_code == 200 and gs.json()["extra_data"]["variant"] == subs["s00"]["variant"]["values"]
        assert subs["s00"]["variant"]["label"] in gs.json()["output"]
        pl = c.get(export + "prairielearn", headers=INST)
        assert pl.status_code == 200 and pl.json()["variant"] == subs["s00"]["variant"]["values"]
        # the same code for different numbers is flagged
        sim = c.get(f"/api/instructor/similarity?exercise={EX}", headers=INST).json()
        assert sim["pairs"] and all(p["different_numbers"] for p in sim["pairs"])
        assert any(p["flag"] == "the same code handed in for different numbers" for p in sim["pairs"])

        # a regrade grades against the numbers stored with each submission
        r = c.post(f"/api/instructor/exercises/{EX}/regrade", headers=INST)
        assert r.status_code == 202, r.text
        status = wait_status(c, f"/api/instructor/batches/{r.json()['job_id']}", INST, timeout=300, poll=0.2)
        assert status["status"] == "done" and status["recorded"] == 3, status
        for sid, before in subs.items():
            after = c.get(f"/api/submissions/{before['id']}", headers=INST).json()
            assert (after["raw_score"], after["variant"]) == (before["raw_score"], before["variant"])
            assert after["report"]["variant"] == before["variant"]["values"]

        # a batch upload grades each file against its student's numbers (from the file's student id):
        # s03's own answer, written for s03's numbers, gets full marks; the same file as s04's does not
        own = substitute_text((ROOT / "tests" / "variant_solutions" / f"{EX}.py").read_text(),
                              variant_values(svc.context, a, EX, "s03"))
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as z:
            z.writestr(f"s03/{EX}.py", own)
            z.writestr(f"s04/{EX}.py", own)
        r = c.post("/api/instructor/batches", headers=INST, files={"file": ("class.zip", buf.getvalue(),
                                                                           "application/zip")})
        assert r.status_code == 202, r.text
        status = wait_status(c, f"/api/instructor/batches/{r.json()['job_id']}", INST, timeout=300, poll=0.2)
        assert status["status"] == "done" and status["recorded"] == 2, status
        s04_numbers = variant_values(svc.context, a, EX, "s04")
        for sid, full in (("s03", True), ("s04", False)):
            (got,) = c.get(f"/api/instructor/students/{sid}/submissions", headers=INST).json()
            assert got["origin"] == "batch"
            assert got["variant"]["values"] == variant_values(svc.context, a, EX, sid)
            assert (got["raw_score"] == got["max_score"]) is full, got["report"]

    # python -m app grade-batch with --assignment: the server's assignment and secret decide the numbers
    files = tmp_path / "class"
    (files / "s03").mkdir(parents=True)
    (files / "s04").mkdir()
    (files / "s03" / f"{EX}.py").write_text(own)
    (files / "s04" / f"{EX}.py").write_text(own)
    monkeypatch.setenv("LAB_DATABASE_URL", settings.database_url)
    monkeypatch.setenv("LAB_DATA_DIR", str(tmp_path))
    out = tmp_path / "grades.csv"
    assert cli.main(["grade-batch", EX, str(files), "--assignment", "hw2", "--out", str(out)]) == 2  # unknown
    assert cli.main(["grade-batch", EX, str(files), "--assignment", "hw1", "--out", str(out), "--workers", "1"]) == 0
    rows = {r["student_id"]: r for r in csv.DictReader(io.StringIO(out.read_text()))}
    assert rows["s03"]["raw_score"] == rows["s03"]["max_score"] == "12.0"
    assert float(rows["s04"]["raw_score"]) < 12.0  # s04's file is not right for s04's numbers
    assert rows["s04"]["variant"] == variant_label(s04_numbers)

    assert (tmp_path / SECRET_FILE).is_file() and (tmp_path / SECRET_FILE).stat().st_mode & 0o077 == 0
    # a new app instance on the same database and data dir: the same numbers
    with client_for(settings) as c:
        csrf = _login(c, "s01", codes["s01"])
        assert _detail(c, csrf)["statement_html"] == seen["s01"]
        # variants off: everyone sees the book's numbers (submissions keep theirs)
        r = c.patch("/api/instructor/assignments/hw1", headers=INST, json={"variants": False})
        assert r.status_code == 200 and r.json()["variants"] is False, r.text
        mine = _detail(c, csrf)
        assert BOOK in mine["statement_html"] and mine["variant"] is None
