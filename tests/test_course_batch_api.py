"""Batch grading, regrading and the similarity report over the instructor API (the real grader).

Three submissions of exercise 10.10 in a zip (``<student_id>/<exercise_id>.py``): the
reference solution, a copy of it with renamed variables, and a wrong one. The finished
batch is recorded as submissions (origin "batch") exactly once however often it is polled.
"""

from __future__ import annotations

import io
import time
import zipfile


from test_api_support import ROOT, client_for, settings_for, wait_status

EX = "exercise_10_10"


def _zip(files: dict[str, str]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, text in files.items():
            z.writestr(name, text)
    return buf.getvalue()


def _wait(client, url, headers, timeout=180.0):
    return wait_status(client, url, headers, timeout=timeout, poll=0.2)


def test_batch_upload_recorded_once_regrade_and_similarity(tmp_path):
    solution = (ROOT / "solutions" / f"{EX}.py").read_text()
    # the same code with other names, spacing and comments: near-identical after normalisation
    renamed = ('"""my own work"""\nimport math\n\n\ndef alpha(pos, vel):\n    return 2.0  # mass\n\n\n'
               'def beta(pos, vel):\n    return 5.0*pos*vel - 12.0\n\n\ndef gains():\n'
               '    return 20.0, 2.0*math.sqrt(20.0)\n')
    wrong = (ROOT / "tests" / "submissions" / EX / "missing_coupling.py").read_text()
    with client_for(settings_for(tmp_path, workers=2, instructor_token="instructor-secret-for-tests")) as c:
        inst = {"Authorization": "Bearer instructor-secret-for-tests"}
        r = c.post("/api/instructor/roster", headers={**inst, "content-type": "text/csv"},
                   content="student_id,name,email\ns1,A One,a@x.org\ns2,B Two,b@x.org\ns3,C Three,c@x.org\n")
        codes = {s["student_id"]: s["code"] for s in r.json()["students"]}
        data = _zip({f"s1/{EX}.py": solution, f"s2/{EX}.py": renamed, f"s3/{EX}.py": wrong})
        r = c.post("/api/instructor/batches", headers=inst, files={"file": ("class.zip", data, "application/zip")})
        assert r.status_code == 202, r.text
        job_id = r.json()["job_id"]
        assert r.json()["total"] == 3

        # a student can reach neither the batch nor its job in the generic job API
        login = c.post("/api/auth/login", json={"student_id": "s3", "code": codes["s3"]}).json()
        assert c.get(f"/api/instructor/batches/{job_id}").status_code == 403
        assert c.get(f"/api/jobs/{job_id}/results").status_code == 403
        c.post("/api/auth/logout", headers={"X-CSRF-Token": login["csrf_token"]})

        status = _wait(c, f"/api/instructor/batches/{job_id}", inst)
        assert status["status"] == "done" and status["done"] == 3 and status["failed"] == 0
        scores = {x["student_id"]: x["score"] for x in status["results"]}
        assert scores["s1"] == 12.0 and scores["s2"] == 12.0 and scores["s3"] < 8.0
        assert status["recorded"] == 3
        again = c.get(f"/api/instructor/batches/{job_id}", headers=inst).json()
        assert again["recorded"] == 0  # idempotent: nothing new to record
        subs = {sid: c.get(f"/api/instructor/students/{sid}/submissions", headers=inst).json() for sid in codes}
        assert all(len(v) == 1 and v[0]["origin"] == "batch" for v in subs.values())
        assert subs["s3"][0]["score"] == scores["s3"]
        rows = {r["student_id"]: r for r in c.get("/api/instructor/gradebook", headers=inst).json()["rows"]}
        assert rows["s1"][EX] == 12.0 and rows["s3"][EX] == scores["s3"]

        sim = c.get(f"/api/instructor/similarity?exercise={EX}", headers=inst).json()
        pair = next(p for p in sim["pairs"] if {p["a"]["student_id"], p["b"]["student_id"]} == {"s1", "s2"})
        assert pair["similarity"] >= 0.9 and sim["compared"] == 3
        assert {pair["a"]["submission_id"], pair["b"]["submission_id"]} == {subs["s1"][0]["id"], subs["s2"][0]["id"]}

        r = c.post(f"/api/instructor/exercises/{EX}/regrade", headers=inst)
        assert r.status_code == 202 and r.json()["total"] == 3
        status = _wait(c, f"/api/instructor/batches/{r.json()['job_id']}", inst)
        assert status["status"] == "done" and status["recorded"] == 3
        after = {sid: c.get(f"/api/instructor/students/{sid}/submissions", headers=inst).json() for sid in codes}
        assert all(len(v) == 1 for v in after.values())  # updated in place, not duplicated
        assert {sid: v[0]["score"] for sid, v in after.items()} == scores  # deterministic grading

        bad = c.post("/api/instructor/batches", headers=inst, files={"file": ("x.zip", b"not a zip")})
        assert bad.status_code == 422
        assert c.get("/api/instructor/batches/nope", headers=inst).status_code == 404
