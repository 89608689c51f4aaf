"""Sweeps and jobs through the API: completion, CSV, restart, resumption, worker crash, cancel, time limit."""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import time

from app.store import Store
from test_api_support import ROOT, client_for, exercise, settings_for, wait_job, wait_until

# A short run (0.3 s simulated at 500 Hz: ~0.05 s of work) keeps the sweeps fast.
BASE = exercise(duration=0.3, servo_rate=500)
BASE_CL = exercise(duration=0.3, servo_rate=500, controller={"name": "computed_torque"})
GRID = {"controller.params.k_cl": [25.0, 100.0, 400.0], "model.params.payload_mass": [0.0, 0.5, 1.0, 2.0]}


def _csv_value(text: str):
    if text == "":
        return None
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def test_sweep_of_12_runs_json_and_csv(tmp_path):
    with client_for(settings_for(tmp_path)) as c:
        r = c.post("/api/sweeps", json={"base": BASE_CL, "grid": GRID})
        assert r.status_code == 202, r.text
        accepted = r.json()
        assert accepted["total"] == 12 and accepted["status"] == "queued"
        status = wait_job(c, accepted["job_id"])
        assert status["status"] == "done" and status["done"] == status["total"] == 12 and status["failed"] == 0
        assert status["elapsed_s"] > 0 and status["remaining_s"] == 0
        results = c.get(accepted["results_url"]).json()
        runs = results["runs"]
        assert [run["index"] for run in runs] == list(range(12))
        assert all(run["status"] == "ok" for run in runs)
        # Cartesian product in row-major order of the grid's keys.
        assert runs[5]["params"] == {"controller.params.k_cl": 100.0, "model.params.payload_mass": 0.5}
        # Physics: with a perfect model the error is the critically damped response of eq. 10.18
        # whatever the payload, and a stiffer k_CL (double pole at -sqrt(k_CL)) removes the initial
        # error faster, so the RMS error over the run falls as k_CL rises, for every payload.
        for p in range(4):
            rms = [runs[k * 4 + p]["metrics"]["rms_error_total"] for k in range(3)]
            assert rms[0] > rms[1] > rms[2], rms

        text = c.get(accepted["results_url"], params={"format": "csv"})
        assert text.headers["content-type"].startswith("text/csv")
        rows = list(csv.DictReader(io.StringIO(text.text)))
        assert len(rows) == 12
        assert {"rms_error_0", "rms_error_2", "rms_error_total", "settling_time_1"} <= set(rows[0])
        for row, run in zip(rows, runs):
            assert int(row["index"]) == run["index"] and row["status"] == run["status"]
            for path, value in run["params"].items():
                assert _csv_value(row[path]) == value
            for name, value in run["metrics"].items():
                values = value if isinstance(value, list) else [value]
                keys = [f"{name}_{j}" for j in range(len(values))] if isinstance(value, list) else [name]
                for key, v in zip(keys, values):
                    assert _csv_value(row[key]) == v, key  # floats round-trip exactly (repr)

        listed = c.get("/api/jobs", headers={"X-Job-Token": accepted["job_token"]}).json()
        assert [j["id"] for j in listed] == [accepted["job_id"]]


def test_variations_deep_merge(tmp_path):
    with client_for(settings_for(tmp_path)) as c:
        variations = [{}, {"controller": {"params": {"kp": 400, "kv": 40}}}, {"servo_rate": 100},
                      {"model_estimate": {"params": {"payload_mass": 1.0}}, "model": {"params": {"payload_mass": 0}}}]
        r = c.post("/api/sweeps", json={"base": BASE, "variations": variations})
        assert r.status_code == 202, r.text
        job_id = r.json()["job_id"]
        wait_job(c, job_id)
        runs = c.get(f"/api/jobs/{job_id}/results").json()["runs"]
        assert runs[1]["params"] == {"controller.params.kp": 400, "controller.params.kv": 40}
        assert runs[2]["metrics"]["samples"] == 31  # 0.3 s at 100 Hz
        assert all(run["status"] == "ok" for run in runs)
        # The merge kept the base's kp/kv where the variation said nothing, so run 0 is the base itself.
        assert runs[0]["metrics"]["samples"] == 151


def test_finished_job_survives_a_restart(tmp_path):
    settings = settings_for(tmp_path)
    with client_for(settings) as c:
        job_id = c.post("/api/sweeps", json={"base": BASE, "grid": {"servo_rate": [200, 400]}}).json()["job_id"]
        wait_job(c, job_id)
        before = c.get(f"/api/jobs/{job_id}/results").json()
        before_csv = c.get(f"/api/jobs/{job_id}/results?format=csv").text
    with client_for(settings) as c:  # a new app on the same database file
        assert c.get(f"/api/jobs/{job_id}").json()["status"] == "done"
        assert c.get(f"/api/jobs/{job_id}/results").json() == before
        assert c.get(f"/api/jobs/{job_id}/results?format=csv").text == before_csv


def test_job_interrupted_by_a_shutdown_is_resumed(tmp_path):
    settings = settings_for(tmp_path, workers=1)
    slow = exercise(duration=1.0, engine="plain")  # ~0.4 s of work each (the compiled loop: ~1 ms)
    with client_for(settings) as c:
        job_id = c.post("/api/sweeps", json={"base": slow, "grid": {"controller.params.kp": [50, 60, 70, 80, 90, 100]}}
                        ).json()["job_id"]
        deadline = time.monotonic() + 30
        while c.get(f"/api/jobs/{job_id}").json()["done"] < 2:
            assert time.monotonic() < deadline
            time.sleep(0.05)
    stopped_at = time.time()
    store = Store(settings.database_url)
    job = store.get_job(job_id)
    assert job.status == "interrupted" and 2 <= job.done < 6
    kept = {it.idx: it for it in store.items(job_id) if it.finished}
    store.close()
    with client_for(settings) as c:
        status = wait_job(c, job_id)
        assert status["status"] == "done" and status["done"] == 6 and status["failed"] == 0
        runs = c.get(f"/api/jobs/{job_id}/results").json()["runs"]
        assert all(run["status"] == "ok" for run in runs)
    store = Store(settings.database_url)
    for it in store.items(job_id):
        if it.idx in kept:  # finished before the shutdown: kept, not run again
            assert it.attempts == 1 and it.finished_at == kept[it.idx].finished_at < stopped_at
        else:
            assert it.finished_at > stopped_at
    store.close()


def test_job_left_running_by_a_crash_is_resumed(tmp_path):
    # What a killed server leaves behind: a job 'running', one item 'running', some finished.
    settings = settings_for(tmp_path)
    store = Store(settings.database_url)
    store.create_all()
    items = [({"i": i}, {"scenario": BASE}) for i in range(5)]
    job_id = store.create_job("sweep", "app.jobs.tasks:sweep_run_task", items)
    store.set_status(job_id, "running")
    store.claim_items(job_id, 3)
    store.finish_item(job_id, 0, "ok", metrics={"marker": "finished before the crash"})
    store.finish_item(job_id, 1, "diverged", "marker", metrics={"marker": "finished before the crash"})
    store.close()  # item 2 stays 'running', 3 and 4 'pending'
    with client_for(settings) as c:
        status = wait_job(c, job_id)
        assert status["status"] == "done" and status["done"] == 5
        runs = c.get(f"/api/jobs/{job_id}/results").json()["runs"]
    assert runs[0]["metrics"] == {"marker": "finished before the crash"} and runs[1]["status"] == "diverged"
    assert [run["status"] for run in runs[2:]] == ["ok"] * 3
    assert all(run["metrics"]["samples"] == 151 for run in runs[2:])


def test_killed_worker_fails_only_its_run(tmp_path):
    with client_for(settings_for(tmp_path)) as c:
        pool = c.app.state.services.pool
        slow = exercise(duration=1.5, engine="plain")  # ~0.6 s each: time to find and kill the worker mid-run
        job_id = c.post("/api/sweeps", json={"base": slow, "grid": {"controller.params.kp": [60, 70, 80, 90, 100, 110]}}
                        ).json()["job_id"]
        deadline = time.monotonic() + 30
        while not pool.running():
            assert time.monotonic() < deadline
            time.sleep(0.01)
        pid, (running_job, victim) = next(iter(pool.running().items()))
        assert running_job == job_id
        os.kill(pid, signal.SIGKILL)
        status = wait_job(c, job_id)
        assert status["status"] == "done" and status["done"] == 6 and status["failed"] == 1
        runs = c.get(f"/api/jobs/{job_id}/results").json()["runs"]
        failed = [run for run in runs if run["status"] != "ok"]
        # The run that failed is the one the killed worker had (its pid is in the reason); that is
        # `victim` unless the worker moved on to its next run in the instant before the kill.
        assert len(failed) == 1 and failed[0]["status"] == "failed"
        assert f"worker process {pid} died (killed by signal SIGKILL)" in failed[0]["message"]
        assert failed[0]["index"] == victim or failed[0]["index"] > victim
        assert pid not in pool.worker_pids()


def test_cancel(tmp_path):
    with client_for(settings_for(tmp_path, workers=1)) as c:
        pool, executor = c.app.state.services.pool, c.app.state.services.executor
        accepted = c.post("/api/sweeps", json={"base": exercise(duration=1.0, engine="plain"),
                                               "grid": {"controller.params.kp": list(range(50, 70))}}).json()
        job_id, mine = accepted["job_id"], {"X-Job-Token": accepted["job_token"]}
        wait_job(c, job_id, until=("running",))
        r = c.delete(f"/api/jobs/{job_id}", headers=mine)
        assert r.status_code == 200 and r.json()["status"] == "cancelled"
        assert c.delete(f"/api/jobs/{job_id}", headers=mine).status_code == 409

        def nothing_of_the_job_left() -> bool:  # neither tracked by the runner nor queued or running in the pool
            tags = [tag for tag in pool.running().values() if isinstance(tag, tuple)]
            return job_id not in executor.in_flight() and all(tag[0] != job_id for tag in tags)

        wait_until(nothing_of_the_job_left, timeout=30, what="the cancellation reaching the runner and the pool")
        runs = c.get(f"/api/jobs/{job_id}/results").json()["runs"]
        assert sum(run["status"] == "cancelled" for run in runs) >= 15
        assert {run["status"] for run in runs} <= {"ok", "cancelled"}
        # The pool is free again at once: the running item's worker was stopped.
        assert c.post("/api/simulations", json=exercise(duration=0.05)).json()["status"] == "ok"


def test_run_time_limit_in_a_sweep(tmp_path):
    with client_for(settings_for(tmp_path, run_time_limit_s=0.5)) as c:
        # engine "plain": the 4 s run must outlast the limit (and a fresh worker's first compiled run
        # would spend the limit loading numba)
        variations = [{"duration": 0.1}, {"duration": 20.0}, {"duration": 0.1}]  # plain: ~0.2 ms per tick
        job_id = c.post("/api/sweeps", json={"base": {**BASE, "engine": "plain"}, "variations": variations}
                        ).json()["job_id"]
        status = wait_job(c, job_id)
        runs = c.get(f"/api/jobs/{job_id}/results").json()["runs"]
        assert [run["status"] for run in runs] == ["ok", "failed", "ok"]
        assert "time limit" in runs[1]["message"] and status["failed"] == 1


def test_progress_estimate(tmp_path):
    with client_for(settings_for(tmp_path, workers=1)) as c:
        job_id = c.post("/api/sweeps", json={"base": exercise(duration=0.5, engine="plain"),
                                             "grid": {"controller.params.kp": [50, 60, 70, 80, 90]}}).json()["job_id"]
        # Right after the POST nothing has finished (a run is ~0.2 s of work): no estimate yet.
        snaps = [c.get(f"/api/jobs/{job_id}").json()]
        assert snaps[0]["done"] == 0 and snaps[0]["remaining_s"] is None, snaps[0]
        deadline = time.monotonic() + 60
        while snaps[-1]["status"] != "done":
            assert time.monotonic() < deadline and snaps[-1]["status"] in ("queued", "running"), snaps[-1]
            time.sleep(0.02)
            snaps.append(c.get(f"/api/jobs/{job_id}").json())
        assert all(s["remaining_s"] is None for s in snaps if s["done"] == 0)
        partial = [s for s in snaps if s["status"] == "running" and 1 <= s["done"] < 5]
        assert all(s["remaining_s"] > 0 for s in partial), partial      # an estimate once a run has finished
        # it shrinks as runs finish: just after the first finish it is ~4 runs' time, just before the last ~1
        first, last = partial[0], partial[-1]
        assert last["done"] > first["done"] and last["remaining_s"] < first["remaining_s"], (first, last)
        assert snaps[-1]["done"] == 5 and snaps[-1]["remaining_s"] == 0   # and nothing is left at the end


def test_cli_sweep_writes_csv(tmp_path):
    sweep = tmp_path / "sweep.json"
    sweep.write_text(json.dumps({"base": BASE_CL, "grid": {"controller.params.k_cl": [25, 100],
                                                           "servo_rate": [250, 500]}}))
    out = tmp_path / "results.csv"
    proc = subprocess.run([sys.executable, "-m", "app", "sweep", str(sweep), "--out", str(out), "--workers", "2"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "4/4 runs" in proc.stderr and "4 ok" in proc.stderr
    rows = list(csv.DictReader(out.open()))
    assert [r["servo_rate"] for r in rows] == ["250", "500", "250", "500"]
    assert [r["samples"] for r in rows] == ["76", "151", "76", "151"]

    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"base": BASE_CL, "grid": {"controller.params.k_cl": [25, -1]}}))
    proc = subprocess.run([sys.executable, "-m", "app", "sweep", str(bad)], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and "runs.1.controller" in proc.stderr


def test_jobs_are_scoped_to_whoever_started_them(tmp_path):
    """GET /api/jobs lists only the caller's jobs (their X-Job-Token), DELETE needs the job's token; the
    instructor sees and cancels everything. The id alone still reads a sweep's progress (shareable)."""
    from pathlib import Path

    slow = {"base": exercise(duration=1.0, engine="plain"), "grid": {"controller.params.kp": list(range(50, 60))}}
    with client_for(settings_for(tmp_path, workers=1)) as c:
        a = c.post("/api/sweeps", json=slow).json()
        b = c.post("/api/sweeps", json=slow).json()
        assert a["job_token"] != b["job_token"] and len(a["job_token"]) >= 32
        assert c.get("/api/jobs").json() == []  # anonymous, no token: nothing, not everyone's jobs
        assert [j["id"] for j in c.get("/api/jobs", headers={"X-Job-Token": a["job_token"]}).json()] == [a["job_id"]]
        both = c.get("/api/jobs", headers={"X-Job-Token": f"{a['job_token']}, {b['job_token']}"}).json()
        assert {j["id"] for j in both} == {a["job_id"], b["job_id"]}
        assert c.get("/api/jobs", headers={"X-Job-Token": "guess"}).json() == []
        # cancelling: not without the token, not with another job's
        for headers in ({}, {"X-Job-Token": b["job_token"]}, {"X-Job-Token": "guess"}):
            r = c.delete(f"/api/jobs/{a['job_id']}", headers=headers)
            assert r.status_code == 403 and "X-Job-Token" in r.json()["message"], r.text
        assert c.get(f"/api/jobs/{a['job_id']}").status_code == 200  # the id still reads progress
        assert c.delete("/api/jobs/nope", headers={"X-Job-Token": a["job_token"]}).status_code == 404
        # the instructor sees both and cancels b without its token
        token = Path(c.app.state.course.instructor_token_file).read_text().strip()
        inst = {"Authorization": f"Bearer {token}"}
        assert {j["id"] for j in c.get("/api/jobs", headers=inst).json()} >= {a["job_id"], b["job_id"]}
        assert c.delete(f"/api/jobs/{b['job_id']}", headers=inst).status_code == 200
        assert c.delete(f"/api/jobs/{a['job_id']}", headers={"X-Job-Token": a["job_token"]}).status_code == 200
