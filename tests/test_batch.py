"""Batch grading: zip/folder parsing, grading jobs on the local pool (SQLite and PostgreSQL),
progress, the gradebook CSV against individual grade() reports, restart mid-batch, cancellation, regrade.

The batch is made of files of exercise 10.18 (cheap: about 0.1-0.4 s per file) --
the reference solution, the three wrong files of tests/submissions/, and a few
more kinds (partly right, syntax error, raising, a renamed copy) -- so a class
of 60 grades in seconds with two workers.
"""

from __future__ import annotations

import csv
import io
import json
import time
import zipfile
from pathlib import Path

import pytest

from app.course.batch import (GRADED, BatchEntry, BatchError, batch_progress, batch_results, entries_from_job,
                              gradebook_rows, parse_zip, regrade, report_from_dict, scan_dir, submit_batch, wait)
from app.grading import grade
from app.jobs import JobExecutor, LocalJobExecutor, LocalProcessPool
from app.store import Store

ROOT = Path(__file__).resolve().parents[1]
EX = "exercise_10_18"
SOLUTION = (ROOT / "solutions" / f"{EX}.py").read_text()
WRONG = sorted((ROOT / "tests" / "submissions" / EX).glob("*.py"))

# Right at the visible states (|thd| <= 3), wrong beyond them: the hidden check catches it.
PARTLY = SOLUTION.replace("    e, edot = theta_d - theta, thd_d - thd\n",
                          "    if abs(thd) > 3.0:\n        return 0.0\n    e, edot = theta_d - theta, thd_d - thd\n")
RENAMED = '''import math
def closed_loop_thdd(q, qd, q_ref, qd_ref, qdd_ref, mass, visc, coul, k1, k2):
    # the same as everyone's, with other names
    return qdd_ref + k2*(qd_ref - qd) + k1*(q_ref - q) + (math.sin(q) - visc*qd**2 - coul*qd)/mass
'''
SYNTAX = "def closed_loop_thdd(theta, thd:\n    return 0\n"
RAISES = "def closed_loop_thdd(*args):\n    raise RuntimeError('not done yet')\n"
KINDS = [SOLUTION, *(p.read_text() for p in WRONG), PARTLY, SYNTAX, RAISES, RENAMED]


def make_entries(n: int = 60) -> list[BatchEntry]:
    """``n`` students, the kinds of file in turn (correct and wrong mixed)."""
    return [BatchEntry(f"s{i:03d}", EX, f"s{i:03d}/{EX}.py", KINDS[i % len(KINDS)]) for i in range(n)]


def comparable(report: dict) -> dict:
    """A report dict without its timings (the only part that differs between two gradings)."""
    d = json.loads(json.dumps(report))
    d.pop("execution_time", None)
    for c in d["checks"]:
        c.pop("elapsed", None)
    return d


@pytest.fixture(scope="module")
def expected() -> dict[str, dict]:
    """source -> grade() report of that source, graded in this process's own way (grading is deterministic)."""
    out = {src: comparable(grade(EX, src).to_dict()) for src in KINDS}
    scores = sorted({r["score"] for r in out.values()})
    # full marks, partial credit and zero all occur
    assert scores[0] == 0.0 and scores[-1] == 8.0 and any(0.0 < x < 8.0 for x in scores), scores
    return out


def _store(url: str, schema: str | None = None) -> Store:
    s = Store(url, schema)
    s.create_all()
    return s


# -- grading jobs --------------------------------------------------------------------
def _check_gradebook(text: str, entries: list[BatchEntry], names: dict, expected: dict) -> None:
    """Every cell of a gradebook CSV against the grade() report of each student's file."""
    rows = list(csv.DictReader(io.StringIO(text)))
    assert list(rows[0]) == ["student_id", "last_name", "first_name", "email", "raw_score",
                             "late_submission_penalty", "score", "max_score"]
    assert [r["student_id"] for r in rows] == ["s999"] + [e.student_id for e in entries]  # roster order
    assert rows[0] == {"student_id": "s999", "last_name": "Absent", "first_name": "Ann",
                       "email": "ann@uni.example", "raw_score": "", "late_submission_penalty": "", "score": "",
                       "max_score": "8.0"}
    for e, row in zip(entries, rows[1:]):
        rep = expected[e.source]
        last, first, email = names[e.student_id]
        assert row == {"student_id": e.student_id, "last_name": last, "first_name": first, "email": email,
                       "raw_score": str(float(rep["score"])), "late_submission_penalty": "0.0",
                       "score": str(float(rep["score"])), "max_score": str(float(rep["max_score"]))}, e.student_id


def _roster(entries: list[BatchEntry]) -> dict:
    return {e.student_id: (f"Last{e.student_id}", f"First {e.student_id[1:]}", f"{e.student_id}@uni.example")
            for e in entries}


def test_batch_in_parallel_with_progress_and_gradebook(backend, expected):
    """60 files on SQLite; on PostgreSQL a smaller class (the same code path, less time)."""
    from app.grading.export import write_gradebook

    n = 60 if backend[1] is None else 16
    store = _store(*backend)
    pool = LocalProcessPool(2)
    executor = LocalJobExecutor(store, pool)
    assert isinstance(executor, JobExecutor)
    executor.start()
    entries = make_entries(n)
    try:
        job_id = submit_batch(executor, entries, label=f"class of {n}")
        seen, busy = [], 0
        deadline = time.monotonic() + 240
        while True:
            p = batch_progress(executor, job_id)
            seen.append(p)
            busy = max(busy, len(pool.running()))
            if p["status"] in ("done", "failed", "cancelled"):
                break
            assert time.monotonic() < deadline, p
            time.sleep(0.02)
    finally:
        executor.shutdown()
        pool.shutdown()
    done = [p["done"] for p in seen]
    assert seen[-1]["status"] == "done" and seen[-1]["total"] == n and seen[-1]["failed"] == 0
    assert done == sorted(done) and done[-1] == n
    assert any(0 < d < n for d in done), "progress was never seen between start and end"
    assert any(p["remaining_s"] is not None and p["remaining_s"] > 0 for p in seen if 0 < p["done"] < n)
    assert busy == 2, "the two workers never graded at the same time"

    job = store.get_job(job_id)
    assert job.kind == "grading" and job.spec["label"] == f"class of {n}" and job.spec["exercises"] == [EX]
    results = batch_results(store, job_id)
    assert len(results) == n
    for e, (entry, report, status, message) in zip(entries, results):
        assert status == GRADED, (entry["filename"], message)
        assert (entry["student_id"], entry["exercise_id"], entry["source"]) == (e.student_id, EX, e.source)
        assert comparable(report) == expected[e.source], e.student_id
        assert message == f"{report['score']:g} / {report['max_score']:g}"
    store.close()

    names = _roster(entries)
    roster = {"s999": {"student_id": "s999", "last_name": "Absent", "first_name": "Ann", "email": "ann@uni.example"}}
    roster.update({sid: {"student_id": sid, "last_name": a, "first_name": b, "email": c}
                   for sid, (a, b, c) in names.items()})
    _check_gradebook(write_gradebook(gradebook_rows(results, 8.0, roster)), entries, names, expected)


def test_grade_batch_cli_gradebook_cell_by_cell(tmp_path, expected, capsys):
    from app.cli import main

    entries = make_entries(12)
    subs = tmp_path / "class"
    for e in entries:  # <student_id>/<exercise_id>.py
        (subs / e.student_id).mkdir(parents=True)
        (subs / e.student_id / f"{EX}.py").write_text(e.source)
    names = _roster(entries)
    roster = tmp_path / "roster.csv"
    with roster.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["student_id", "last_name", "first_name", "email"])
        w.writerow(["s999", "Absent", "Ann", "ann@uni.example"])  # on the roster, no file
        for sid, (last, first, email) in names.items():
            w.writerow([sid, last, first, email])
    out, results = tmp_path / "grades.csv", tmp_path / "results"
    rc = main(["grade-batch", EX, str(subs), "--out", str(out), "--roster", str(roster), "--workers", "2",
               "--results-dir", str(results)])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "12/12 runs" in err and "12 graded" in err and "1 on the roster without a graded file" in err
    _check_gradebook(out.read_text(), entries, names, expected)
    for e in entries:
        rep = expected[e.source]
        gs = json.loads((results / "gradescope" / f"{e.student_id}__{EX}.json").read_text())
        assert gs["score"] == rep["score"] and [t["score"] for t in gs["tests"]] == [c["points"] for c in rep["checks"]]
        pl = json.loads((results / "prairielearn" / f"{e.student_id}__{EX}.json").read_text())
        assert pl["score"] == pytest.approx(rep["score"] / rep["max_score"])


def test_grade_batch_cli_bad_input(tmp_path, capsys):
    from app.cli import main

    assert main(["grade-batch", "no_such_exercise", str(tmp_path)]) == 2
    assert "unknown exercise 'no_such_exercise'" in capsys.readouterr().err
    (tmp_path / "notes.txt").write_text("x")
    (tmp_path / "s1.py").write_text("x = 1")
    assert main(["grade-batch", EX, str(tmp_path)]) == 2
    assert "notes.txt: only .py files are accepted" in capsys.readouterr().err


def test_restart_in_the_middle_of_a_batch(tmp_path, expected):
    url = f"sqlite:///{tmp_path}/lab.db"
    entries = make_entries(16)
    store = _store(url)
    pool = LocalProcessPool(2)
    executor = LocalJobExecutor(store, pool)
    executor.start()
    job_id = submit_batch(executor, entries)
    deadline = time.monotonic() + 120
    while executor.progress(job_id).done < 4:
        assert time.monotonic() < deadline
        time.sleep(0.02)
    executor.shutdown()  # the server stops mid-batch
    pool.shutdown()
    job = store.get_job(job_id)
    assert job.status == "interrupted" and 4 <= job.done < 16, job
    before = {it.idx: it for it in store.items(job_id) if it.finished}
    assert all(it.status == GRADED for it in before.values())
    assert {it.status for it in store.items(job_id) if not it.finished} == {"pending"}
    store.close()

    store2 = _store(url)  # a new process on the same database
    pool2 = LocalProcessPool(2)
    executor2 = LocalJobExecutor(store2, pool2)
    executor2.start()
    try:
        assert executor2.resume() == [job_id]
        final = wait(executor2, job_id, timeout=240, poll=0.05)
    finally:
        executor2.shutdown()
        pool2.shutdown()
    assert final.status == "done" and final.done == 16 and final.failed == 0
    items = store2.items(job_id)
    assert len(items) == 16 and all(it.status == GRADED for it in items)
    for idx, old in before.items():  # graded before the restart: kept, not graded again
        new = items[idx]
        assert (new.attempts, new.finished_at, new.metrics) == (old.attempts, old.finished_at, old.metrics)
        assert old.attempts == 1
    for e, (_, report, status, _) in zip(entries, batch_results(store2, job_id)):
        assert comparable(report) == expected[e.source]
    store2.close()


def test_cancel_a_batch_and_regrade(tmp_path, expected):
    store = _store(f"sqlite:///{tmp_path}/lab.db")
    pool = LocalProcessPool(2)
    executor = LocalJobExecutor(store, pool)
    executor.start()
    try:
        job_id = submit_batch(executor, make_entries(24))
        deadline = time.monotonic() + 120
        while executor.progress(job_id).done < 2:
            assert time.monotonic() < deadline
            time.sleep(0.02)
        assert executor.cancel(job_id)
        assert not executor.cancel(job_id)  # already ended
        p = executor.progress(job_id)
        assert p.status == "cancelled" and p.done < 24
        snapshot = [(it.status, it.finished_at) for it in store.items(job_id)]
        time.sleep(1.0)  # items that were running when it was cancelled must not be recorded afterwards
        assert [(it.status, it.finished_at) for it in store.items(job_id)] == snapshot
        results = batch_results(store, job_id)
        assert {s for _, _, s, _ in results} == {GRADED, "cancelled"}
        graded = [(e, r) for e, r, s, _ in results if s == GRADED]
        assert 2 <= len(graded) < 24
        assert all(r is None for _, r, s, _ in results if s == "cancelled")

        # Regrade three of the batch's files, two of them twice (a regrade may hold several per student).
        again = entries_from_job(store, job_id)[:3]
        again += again[:2]
        rid = regrade(executor, again, label="checks changed")
        final = wait(executor, rid, timeout=120, poll=0.05)
        assert final.status == "done" and final.total == 5
        assert store.get_job(rid).spec["purpose"] == "regrade"
        for e, (entry, report, status, _) in zip(again, batch_results(store, rid)):
            assert status == GRADED and comparable(report) == expected[e.source]
            assert report_from_dict(report).score == report["score"]
    finally:
        executor.shutdown()
        pool.shutdown()
    with pytest.raises(BatchError, match="empty"):
        submit_batch(executor, [])
    with pytest.raises(BatchError, match="unknown exercise"):
        submit_batch(executor, [BatchEntry("s1", "exercise_99", "x.py", "")])
    with pytest.raises(LookupError, match="no grading job"):
        batch_results(store, "nope")
    store.close()


# -- parsing zips and folders -----------------------------------------------------------
def _zip(files: dict[str, bytes | str], compression: int = zipfile.ZIP_DEFLATED) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression) as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return buf.getvalue()


KNOWN = ["exercise_10_10", "exercise_10_18"]


def test_zip_naming_conventions():
    data = _zip({"s1/exercise_10_18.py": "a = 1", "exercise_10_10/s2.py": "b = 2", "s3__exercise_10_18.py": "c",
                 "__MACOSX/s1/._exercise_10_18.py": b"\x00junk", "s4/.DS_Store": b"\x00", "folder/": ""})
    got = parse_zip(data, known=KNOWN)
    assert [(e.student_id, e.exercise_id, e.filename, e.source) for e in got] == [
        ("s1", "exercise_10_18", "s1/exercise_10_18.py", "a = 1"),
        ("s2", "exercise_10_10", "exercise_10_10/s2.py", "b = 2"),
        ("s3", "exercise_10_18", "s3__exercise_10_18.py", "c")]
    # Flat <student_id>.py files for a given exercise, inside the folder the zip was made of.
    got = parse_zip(_zip({"class/jo.smith.py": "x", "class/ann@uni.py": "y"}), EX, known=KNOWN)
    assert [(e.student_id, e.exercise_id) for e in got] == [("jo.smith", EX), ("ann@uni", EX)]
    # A wrapper folder around per-student folders; a coding cookie is honoured.
    latin = "# -*- coding: latin-1 -*-\nname = 'Jos\xe9'\n".encode("latin-1")
    got = parse_zip(_zip({"upload/s1/exercise_10_18.py": latin}), known=KNOWN)
    assert got[0].student_id == "s1" and "José" in got[0].source
    assert parse_zip(_zip({"s1.py": "\ufeffx = 1".encode()}), EX, known=KNOWN)[0].source == "x = 1"  # BOM


def test_zip_rejects_bad_entries_listing_every_problem():
    data = _zip({"../evil.py": "x", "/etc/abs.py": "x", "s1/exercise_10_18.py": "ok", "notes.txt": "x",
                 "s2/exercise_10_99.py": "x", "bad id!/exercise_10_18.py": "x", "s1__exercise_10_18.py": "dup",
                 "a/b/c/d.py": "x", "exercise_10_10/exercise_10_18.py": "x", "s5.py": "x",
                 "s6/exercise_10_18.py": b"\xff\xfe\x00bad", "s7/old/exercise_10_18.py": "x"})
    with pytest.raises(BatchError) as info:
        parse_zip(data, known=KNOWN)
    msg, problems = str(info.value), info.value.problems
    assert isinstance(info.value, ValueError) and "nothing was graded" in msg
    expect = ["../evil.py: unsafe path", "/etc/abs.py: unsafe path", "notes.txt: only .py files",
              "s2/exercise_10_99.py: neither 's2' nor 'exercise_10_99' is a known exercise id",
              "bad id!/exercise_10_18.py: student id 'bad id!' is not a valid id",
              "s1__exercise_10_18.py: student 's1' already has a file for 'exercise_10_18' (s1/exercise_10_18.py)",
              "a/b/c/d.py: nested too deep", "exercise_10_10/exercise_10_18.py: both parts are exercise ids",
              "s5.py: the file name names no exercise", "s6/exercise_10_18.py: not readable as Python source",
              "s7/old/exercise_10_18.py: nested too deep"]  # only a folder around everything may be dropped
    for e in expect:
        assert any(p.startswith(e) for p in problems), (e, problems)
    assert len(problems) == len(expect)
    with pytest.raises(BatchError, match="is for exercise 'exercise_10_10', but this batch is for"):
        parse_zip(_zip({"s1/exercise_10_10.py": "x"}), EX, known=KNOWN)
    with pytest.raises(BatchError, match="unknown exercise 'exercise_10_99'"):
        parse_zip(_zip({"s1.py": "x"}), "exercise_10_99", known=KNOWN)
    with pytest.raises(BatchError, match="unknown exercise 'exercise_10_77'"):
        parse_zip(_zip({"s1__exercise_10_77.py": "x"}), known=KNOWN)


def test_zip_size_limits_and_bombs():
    big = "x = 1\n" + "# " + "abc def " * 30_000  # 240 kB of plausible text
    with pytest.raises(BatchError, match=r"s1\.py: 240\d+ bytes; a submission may have at most 200000"):
        parse_zip(_zip({"s1.py": big}), EX, known=KNOWN)
    bomb = "0" * 150_000  # 150 kB that deflates to a few hundred bytes
    with pytest.raises(BatchError, match=r"s1\.py: compressed \d+:1, .*zip bomb"):
        parse_zip(_zip({"s1.py": bomb}), EX, known=KNOWN)
    many = {f"s{i}.py": "x" for i in range(30)}
    with pytest.raises(BatchError, match="holds 30 entries; at most 10"):
        parse_zip(_zip(many), EX, known=KNOWN, max_entries=10)
    with pytest.raises(BatchError, match="expands to more than 100 bytes"):
        parse_zip(_zip({f"s{i}.py": "z = 1 + 2\n" * 3 for i in range(10)}), EX, known=KNOWN, max_total_bytes=100)
    with pytest.raises(BatchError, match="not a zip archive"):
        parse_zip(b"PK\x03\x04 certainly not a zip", EX, known=KNOWN)
    with pytest.raises(BatchError, match="holds no submissions"):
        parse_zip(_zip({"__MACOSX/x.py": "x", ".hidden.py": "x"}), EX, known=KNOWN)


def test_zip_lying_header_is_capped(monkeypatch):
    """An entry whose header claims 10 bytes but inflates to 300 kB is rejected, never inflated in full.

    (zipfile stops at the declared size and then fails the CRC check; the
    reader's own cap at the size limit is the second line of defence.)"""
    payload = ("q = 3  # " + "padding text " * 25_000 + "\n").encode()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("s1.py", payload)
    real = zipfile.ZipFile.infolist

    def lying(self):
        infos = real(self)
        for i in infos:
            i.file_size = 10  # what a crafted central directory would say
        return infos

    monkeypatch.setattr(zipfile.ZipFile, "infolist", lying)
    with pytest.raises(BatchError, match=r"s1\.py: (cannot be read \(Bad CRC|larger than 200000 bytes once expanded)"):
        parse_zip(buf.getvalue(), EX, known=KNOWN)


def test_scan_dir(tmp_path):
    (tmp_path / "s1").mkdir()
    (tmp_path / "s1" / f"{EX}.py").write_text("a = 1")
    (tmp_path / "s2.py").write_text("b = 2")
    (tmp_path / ".git").mkdir()
    (tmp_path / ".git" / "x.py").write_text("ignored")
    got = scan_dir(tmp_path, EX, known=KNOWN)
    assert [(e.student_id, e.exercise_id, e.filename) for e in got] == [("s2", EX, "s2.py"), ("s1", EX, f"s1/{EX}.py")]
    assert all(e.submitted_at and abs(e.submitted_at - time.time()) < 600 for e in got)
    (tmp_path / "s3.py").symlink_to("/etc/hostname")
    with pytest.raises(BatchError, match="s3.py: symbolic links are not followed"):
        scan_dir(tmp_path, EX, known=KNOWN)
    with pytest.raises(BatchError, match="is not a folder"):
        scan_dir(tmp_path / "missing", EX, known=KNOWN)


def test_gradebook_rows_need_one_exercise_and_report_from_dict_round_trips(expected):
    rep = expected[SOLUTION]
    results = [({"student_id": "s1", "exercise_id": EX}, rep, GRADED, ""),
               ({"student_id": "s2", "exercise_id": "exercise_10_10"}, rep, GRADED, "")]
    with pytest.raises(ValueError, match="one exercise"):
        gradebook_rows(results, 8.0)
    rows = gradebook_rows(results[:1] + [({"student_id": "s0", "exercise_id": EX}, None, "failed", "boom")], 8.0)
    assert [(r["student_id"], r["raw_score"], r["max_score"]) for r in rows] == [("s0", "", 8.0), ("s1", 8.0, 8.0)]
    back = report_from_dict(rep)
    assert comparable(back.to_dict()) == rep and back.for_student().checks[1].message == "passed (hidden test)"
