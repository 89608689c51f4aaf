"""REST API: catalog endpoints, POST /api/simulations, bad input, limits, concurrency, the CLI server."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import httpx
import numpy as np
import pytest

from app.dynamics import MODELS
from app.jobs.tasks import SIMULATION_TASK
from app.main import create_app
from app.sim.scenario import Scenario, run_scenario
from test_api_support import (EXERCISE, ROOT, client_for, exercise, free_port, live_server, settings_for,
                              wait_until)


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    # max_ticks below the library's limit so that the limit test below has something to hit.
    settings = settings_for(tmp_path_factory.mktemp("api"), max_ticks=50_000, max_points=5000,
                            max_request_bytes=200_000, max_sweep_runs=50)
    with client_for(settings) as c:
        yield c


# -- catalog -------------------------------------------------------------------------------

def test_health(client):
    r = client.get("/api/health")
    assert r.status_code == 200
    body = r.json()
    assert body["status"] == "ok" and body["workers"] == 2
    assert body["database"] == {"backend": "sqlite", "writable": True, "reason": None}
    # the suite runs where bubblewrap works (.ci/run installs it): grading says so, with its level
    assert body["grading"]["available"] is True and body["grading"]["level"] == "bubblewrap", body["grading"]


def test_models_list_every_registered_model_with_schema_and_defaults(client):
    items = {m["name"]: m for m in client.get("/api/models").json()}
    assert set(items) == set(MODELS.names())
    arm = items["three_link_arm"]
    assert arm["n"] == 3 and arm["arm"] is True and arm["angular"] is True
    assert arm["coordinate_names"] == ["theta1", "theta2", "theta3"]
    assert "payload_mass" in arm["params_schema"]["properties"]
    # The schema carries the defaults, and they agree with the defaults listed separately.
    for name, prop in arm["params_schema"]["properties"].items():
        if "default" in prop:
            assert arm["defaults"][name] == prop["default"]
    block = items["mass_spring_block"]
    assert block["arm"] is False and block["angular"] is False and block["coordinate_names"] == ["x"]
    assert all("\n" not in m["description"] and m["description"] for m in items.values())


def test_controllers_and_trajectories(client):
    ctrl = {c["name"]: c for c in client.get("/api/controllers").json()}
    assert ctrl["computed_torque"]["ideal_error"] is True and ctrl["computed_torque"]["lyapunov"] is False
    assert ctrl["pd_gravity"]["lyapunov"] is True and ctrl["pd_gravity"]["ideal_error"] is False
    assert ctrl["pd_gravity"]["defaults"] == {"kp": 100.0, "kd": 20.0}
    assert "k_cl" in ctrl["partitioned"]["params_schema"]["properties"]
    traj = {t["name"]: t for t in client.get("/api/trajectories").json()}
    assert set(traj) == {"setpoint", "step", "cubic", "quintic", "sinusoid", "sampled"}
    assert set(traj["sinusoid"]["params_schema"]["required"]) >= {"offset", "amplitude", "frequency"}


def test_openapi_documents_every_endpoint_with_examples(client):
    spec = client.get("/openapi.json").json()
    paths = spec["paths"]
    for path, method in [("/api/health", "get"), ("/api/models", "get"), ("/api/controllers", "get"),
                         ("/api/trajectories", "get"), ("/api/simulations", "post"), ("/api/sweeps", "post"),
                         ("/api/jobs", "get"), ("/api/jobs/{job_id}", "get"), ("/api/jobs/{job_id}", "delete"),
                         ("/api/jobs/{job_id}/results", "get")]:
        assert method in paths[path], (path, method)
    schemas = spec["components"]["schemas"]
    assert schemas["SimulationRequest"]["examples"][0] == EXERCISE
    assert "grid" in schemas["SweepRequest"]["examples"][0]
    assert client.get("/docs").status_code == 200


def test_large_answers_are_gzipped_for_clients_that_ask(client):
    """plotly's 4.8 MB bundle and a simulation's JSON travel compressed (a classroom's Wi-Fi is shared)."""
    r = client.get("/vendor/plotly.js", headers={"accept-encoding": "gzip"})
    assert r.status_code == 200 and r.headers["content-encoding"] == "gzip"
    assert r.num_bytes_downloaded < 0.4 * len(r.content)  # content is decompressed; the wire carried less
    r = client.get("/vendor/plotly.js", headers={"accept-encoding": "identity"})
    assert "content-encoding" not in r.headers


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_api_docs_pages_load_nothing_from_the_internet(client, page):
    """Swagger UI and ReDoc come from the installed fastapi-offline package: an offline classroom can read them."""
    import re

    html = client.get(page).text
    refs = re.findall(r'(?:src|href)=["\']([^"\']+)', html) + re.findall(r"url: *['\"]([^'\"]+)", html)
    assert refs and not re.search(r"https?://", html), refs
    for ref in refs:
        r = client.get(ref)
        assert r.status_code == 200, ref
        if ref.endswith(".js"):  # the bundles themselves name no outside address to load (ReDoc's logo did)
            assert b"cdn.redoc.ly/redoc/logo-mini.svg" not in r.content, ref


# -- simulations -------------------------------------------------------------------------------

def test_programming_exercise_response(client):
    t0 = time.perf_counter()
    r = client.post("/api/simulations", json=EXERCISE)
    latency = time.perf_counter() - t0
    assert r.status_code == 200, r.text
    size = len(r.content)
    print(f"\nprogramming exercise: {size / 1000:.0f} KB in {latency:.2f} s")
    assert size < 300_000
    body = r.json()
    assert body["status"] == "ok" and body["points"] == 400 and len(body["t"]) == 400
    assert np.shape(body["q"]) == (400, 3) and set(body["signals"]) == {"tau_servo", "tau_model"}
    # Metrics are full rate: the same as the library's own run (deterministic, same code, same numbers).
    direct = run_scenario(Scenario.model_validate(EXERCISE)).metrics()
    assert body["metrics"]["samples"] == 5001 == direct["samples"]
    assert body["metrics"]["rms_error"] == pytest.approx(direct["rms_error"], rel=1e-12)
    # Frames: 60 per simulated second over 5 s, each the 4 drawn points (base, 3 joints' ends) in 3-D.
    frames = body["frames"]
    assert frames["kind"] == "arm" and frames["fps"] == 60 and len(frames["t"]) == 301
    assert np.shape(frames["positions"]) == (301, 4, 3)
    arm = MODELS.get("three_link_arm")()
    assert np.allclose(frames["positions"][0], arm.joint_positions(np.zeros(3)), atol=1e-6)
    # Ideal error (eq. 10.17): with a perfect model the simulated error follows it. The 1 kHz
    # zero-order hold delays the servo by dt/2 on average, an error of order (dt/2)|e_dot| with
    # |e_dot(0)| ~ 1.6 rad/s, i.e. ~1e-3 rad; 3e-3 rad allows a few times that (|e0| is 0.3-0.5 rad).
    ideal = body["ideal_error"]
    assert ideal["regime"] == ["critically_damped"] * 3 and ideal["kp"] == [100.0] * 3
    assert np.allclose(ideal["error"][0], [0.3, -0.5, 0.4])
    assert np.max(np.abs(np.array(body["error"]) - np.array(ideal["error"]))) < 3e-3
    assert body["lyapunov"] is None


def test_points_from_query_and_body(client):
    short = exercise(duration=0.5)
    assert len(client.post("/api/simulations?points=50", json=short).json()["t"]) == 50
    assert len(client.post("/api/simulations?points=50", json={**short, "points": 20}).json()["t"]) == 20


def test_pd_gravity_lyapunov_decreases(client):
    # Example 10.6 / eqs. 10.47-10.48: with exact gravity compensation v never increases along
    # the run, and vdot = -qd^T Kd qd <= 0. Sampling at 1 kHz adds a tiny energy error, so we
    # allow increases of 1e-6 relative to v(0) between stored samples.
    doc = {"model": {"name": "two_link_arm"}, "controller": {"name": "pd_gravity", "params": {"kp": 50, "kd": 10}},
           "trajectory": {"type": "setpoint", "q": [0.5, -0.3]}, "initial_state": {"q": [0, 0]},
           "duration": 2.0, "servo_rate": 1000}
    body = client.post("/api/simulations", json=doc).json()
    v = np.array(body["lyapunov"]["v"])
    assert v[0] == pytest.approx(0.5 * 50 * (0.5**2 + 0.3**2), rel=1e-5)
    assert np.all(np.diff(v) <= 1e-6 * v[0])
    assert v[-1] < 0.01 * v[0]
    assert np.all(np.array(body["lyapunov"]["vdot"]) <= 0)
    assert body["ideal_error"] is None


def test_pd_gravity_lyapunov_plane_of_a_one_joint_arm(client):
    # One joint: v (eq. 10.47) is also tabulated over the (e, e_dot) plane so the page can draw its level
    # sets. The set point is held, so e = q_d - q, e_dot = -qd, and the grid's v must be the run's own v at
    # the run's states: v(0) is on the e axis (qd = 0), exact; along the run bilinear interpolation of a
    # function quadratic in each axis on a 41 x 41 grid is off by at most h^2/8 * |d2v| per axis, a few per
    # cent of v(0) on this span, so 5e-2 v(0) bounds it.
    doc = {"model": {"name": "one_link_arm"}, "controller": {"name": "pd_gravity", "params": {"kp": 40, "kd": 4}},
           "trajectory": {"type": "setpoint", "q": [0.8]}, "initial_state": {"q": [0.0]},
           "duration": 3.0, "servo_rate": 1000}
    body = client.post("/api/simulations", json=doc).json()
    plane = body["lyapunov"]["plane"]
    e, ed, v = np.array(plane["e"]), np.array(plane["e_dot"]), np.array(plane["v"])
    assert e.shape == ed.shape == (41,) and v.shape == (41, 41)
    assert np.all(np.diff(e) > 0) and np.all(np.diff(ed) > 0) and np.all(v >= 0)
    assert v[20, 20] == pytest.approx(0.0, abs=1e-12)  # the minimum at the origin (e = e_dot = 0)
    # the run stays inside the tabulated window
    err = np.array(body["error"])[:, 0]
    assert e[0] < err.min() and err.max() < e[-1]
    from scipy.interpolate import RegularGridInterpolator
    v_at = RegularGridInterpolator((ed, e), v)
    run_v = np.array(body["lyapunov"]["v"])
    q, qd = np.array(body["q"])[:, 0], np.array(body["qd"])[:, 0]
    along = v_at(np.column_stack([-qd, 0.8 - q]))
    assert run_v[0] == pytest.approx(0.5 * 40 * 0.8**2, rel=1e-6)
    assert along[0] == pytest.approx(run_v[0], rel=1e-9)
    assert np.max(np.abs(along - run_v)) < 5e-2 * run_v[0]
    # two joints: no plane (the state space is four-dimensional)
    two = {**doc, "model": {"name": "two_link_arm"}, "trajectory": {"type": "setpoint", "q": [0.5, -0.3]},
           "initial_state": {"q": [0, 0]}, "duration": 0.5}
    assert client.post("/api/simulations", json=two).json()["lyapunov"].get("plane") is None


@pytest.mark.parametrize("law", ["exercise_10_11", "exercise_10_12", "exercise_10_15"])
def test_the_lyapunov_exercises_laws_carry_their_v_and_its_level_sets(client, law):
    """Exercises 10.11 and 10.12: v of eq. 10.47; 10.15 (no gravity model): v plus the potential energy, zero
    where the arm rests short of the goal. Along each run v never increases, its rate (from the applied
    torques, eq. 10.49) integrates to v's change, and for one joint the grid holds v at the run's states.

    Tolerances: vdot is exact at each tick's start (the held torque begins to act then), but within a tick the
    state moves on under the held torque, so a sum over the ticks is off by O(omega dt) of v's change: omega
    ~ 8 rad/s, dt = 1 ms, about 0.4 % (measured 0.1-0.4 %), so 1 % of v(0). The one-link arm has no friction by
    default, so v's only sink is the law's damping.
    """
    assert {c["name"]: c for c in client.get("/api/controllers").json()}[law]["lyapunov"] is True
    doc = {"model": {"name": "one_link_arm"}, "controller": {"name": law, "params": {"kp": 60, "kv": 8}},
           "trajectory": {"type": "setpoint", "q": [0.8]}, "initial_state": {"q": [0.0]},
           "duration": 3.0, "servo_rate": 1000, "points": 3001}  # every tick
    if law == "exercise_10_12":
        # With a wrong mass the estimate's gravity is wrong too (one parameter here), which 10.12 excludes:
        # v may then rise, and its rate, taken from the torques actually applied, must still say so.
        wrong = client.post("/api/simulations", json={**doc, "model_estimate": {"params": {"m": 1.6}}}).json()
        tw, vw, vdw = (np.array(x) for x in (wrong["t"], wrong["lyapunov"]["v"], wrong["lyapunov"]["vdot"]))
        assert vdw.max() > 0.01 * vw[0]  # the extra gravity torque pumps energy in at times
        sum_w = np.concatenate([[0.0], np.cumsum(0.5 * (vdw[1:] + vdw[:-1]) * np.diff(tw))])
        assert np.max(np.abs(vw - vw[0] - sum_w)) < 1e-2 * vw[0]
    body = client.post("/api/simulations", json=doc).json()
    assert body["status"] == "ok", body["message"]
    assert body["lyapunov"]["potential"] is (law == "exercise_10_15")  # the page names v from this
    t, v, vdot = (np.array(x) for x in (body["t"], body["lyapunov"]["v"], body["lyapunov"]["vdot"]))
    assert len(t) == 3001 and np.all(vdot <= 1e-9 * v[0]) and np.all(np.diff(v) <= 1e-6 * v[0])
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (vdot[1:] + vdot[:-1]) * np.diff(t))])
    assert np.max(np.abs(v - v[0] - integral)) < 1e-2 * v[0]
    assert v[-1] < 0.01 * v[0] and np.min(v) > -1e-9 * v[0]   # least, about 0, at rest
    e_end = np.array(body["error"])[-1, 0]
    if law == "exercise_10_15":  # at rest kp e = m l g cos(theta), m = l = 1, g = 9.8 (the 10.15 answer)
        assert e_end == pytest.approx(9.8 * np.cos(0.8 - e_end) / 60, rel=1e-4)
    else:
        assert abs(e_end) < 1e-4
    plane = body["lyapunov"]["plane"]
    e, ed, grid = np.array(plane["e"]), np.array(plane["e_dot"]), np.array(plane["v"])
    assert grid.shape == (41, 41) and grid.min() > -1e-9 * v[0] and ed[20] == 0.0
    assert abs(e[grid[20].argmin()] - e_end) <= e[1] - e[0]  # v is least where the run ends
    from scipy.interpolate import RegularGridInterpolator
    q, qd = np.array(body["q"])[:, 0], np.array(body["qd"])[:, 0]
    along = RegularGridInterpolator((ed, e), grid)(np.column_stack([-qd, 0.8 - q]))
    assert along[0] == pytest.approx(v[0], rel=1e-9)


def test_non_arm_frames_are_coordinates(client):
    doc = {"model": {"name": "mass_spring_block"}, "controller": {"name": "partitioned", "params": {"k_cl": 16}},
           "trajectory": {"type": "step", "q_initial": [0], "q_final": [0.1]}, "duration": 1.0, "servo_rate": 200}
    body = client.post("/api/simulations", json=doc).json()
    assert body["frames"]["kind"] == "coordinates" and np.shape(body["frames"]["positions"]) == (61, 1)
    assert body["model"] == {"name": "mass_spring_block", "n": 1, "coordinate_names": ["x"], "angular": False}


def test_diverged_run_is_a_normal_response(client):
    doc = {"model": {"name": "one_link_arm"}, "controller": {"name": "open_loop", "params": {"torque": 1e5}},
           "trajectory": {"type": "setpoint", "q": [0.5]}, "duration": 5.0, "servo_rate": 100}
    r = client.post("/api/simulations", json=doc)
    assert r.status_code == 200
    body = r.json()
    assert body["status"] == "diverged" and "t = " in body["message"] and 0 < body["t_stop"] < 5


# -- bad input -------------------------------------------------------------------------------

def _sim(**changes):
    return ("/api/simulations", exercise(**changes))


BAD_REQUESTS = [
    ("unknown model", *_sim(model={"name": "four_link_arm"}), "model.name", "allowed"),
    ("unknown controller", *_sim(controller={"name": "magic"}), "controller.name", "computed_torque"),
    ("unknown model parameter", *_sim(model={"name": "three_link_arm", "params": {"mass": 1}}), "model.params.mass", ""),
    ("negative gain", *_sim(controller={"name": "computed_torque", "params": {"kp": -1}}), "controller.params.kp", "> 0"),
    ("k_cl with kp", *_sim(controller={"name": "computed_torque", "params": {"kp": 1, "k_cl": 4}}), "controller", "k_cl"),
    ("unknown trajectory type", *_sim(trajectory={"type": "spiral"}), "body.trajectory", "sinusoid"),
    ("trajectory of the wrong length",
     *_sim(trajectory={"type": "setpoint", "q": [0, 0]}), "trajectory", "3"),
    ("initial q of the wrong length", *_sim(initial_state={"q": [0, 0]}), "initial_state.q", "3 value"),
    ("negative duration", *_sim(duration=-1), "body.duration", "greater than 0"),
    ("absurd duration", *_sim(duration=1e9), "body.duration", "less than or equal to 600"),
    ("zero servo rate", *_sim(servo_rate=0), "body.servo_rate", "greater than or equal to 1"),
    ("absurd servo rate", *_sim(servo_rate=1e9), "body.servo_rate", "100000"),
    ("too many ticks for the server", *_sim(duration=60, servo_rate=1000), "body.duration", "limit of 50000"),
    ("too many ticks for the library", *_sim(duration=300, servo_rate=1000), "body", "200000"),
    ("extra field", *_sim(colour="red"), "body.colour", "Extra inputs"),
    ("points too few", *_sim(points=1), "body.points", "greater than or equal to 2"),
    ("points over the server's limit", *_sim(points=6000), "body.points", "at most 5000"),
    ("string for a number", *_sim(duration="long"), "body.duration", "number"),
    ("missing trajectory", "/api/simulations", {"model": {"name": "one_link_arm"}, "controller": {"name": "pid"}},
     "body.trajectory", "required"),
    ("not an object", "/api/simulations", [1, 2, 3], "body", ""),
    ("negative noise", *_sim(noise={"q_std": -1}), "noise.q_std", ">= 0"),
    ("disturbance of the wrong length",
     *_sim(disturbance={"type": "constant", "torque": [1]}), "disturbance.torque", "3 value"),
    ("sweep with grid and variations", "/api/sweeps",
     {"base": exercise(duration=0.1), "grid": {"duration": [0.1]}, "variations": [{}]}, "body", "exactly one"),
    ("sweep with neither", "/api/sweeps", {"base": exercise(duration=0.1)}, "body", "exactly one"),
    ("sweep grid path outside the scenario", "/api/sweeps",
     {"base": exercise(duration=0.1), "grid": {"gains.kp": [1, 2]}}, "body.grid.gains.kp", "unknown scenario field"),
    ("sweep grid with an invalid run", "/api/sweeps",
     {"base": exercise(duration=0.1), "grid": {"controller.params.kp": [10, 20, -5]}},
     "body.runs.2.controller", "kp"),
    ("sweep variation with an invalid run", "/api/sweeps",
     {"base": exercise(duration=0.1), "variations": [{}, {"servo_rate": -3}]}, "body.runs.1.servo_rate", ""),
    ("sweep over max_sweep_runs", "/api/sweeps",
     {"base": exercise(duration=0.1), "grid": {"controller.params.kp": list(range(1, 11)),
                                              "servo_rate": list(range(100, 110))}}, "body.grid", "at most 50"),
    ("sweep with an empty grid axis", "/api/sweeps",
     {"base": exercise(duration=0.1), "grid": {"servo_rate": []}}, "grid.servo_rate", "at least one"),
    ("sweep with an invalid base", "/api/sweeps", {"base": exercise(duration=0), "grid": {"servo_rate": [100]}},
     "body.base.duration", "greater than 0"),
]


@pytest.mark.parametrize("case,path,body,field,allowed", BAD_REQUESTS, ids=[b[0] for b in BAD_REQUESTS])
def test_bad_input_is_a_422_naming_the_field(client, case, path, body, field, allowed):
    r = client.post(path, json=body)
    assert r.status_code == 422, r.text
    message = r.json()["message"]
    assert field in message and allowed in message, message
    assert r.json()["detail"], "details for programs too"


RAW_BAD_BODIES = [
    ("NaN token", json.dumps(exercise()).replace('"duration": 5.0', '"duration": NaN'), "body.duration", "NaN"),
    ("Infinity in a list", json.dumps(exercise()).replace("[0.3, -0.5, 0.4]", "[0.3, Infinity, 0.4]"),
     "body.trajectory.offset.1", "Infinity"),
    ("-Infinity", json.dumps(exercise()).replace('"servo_rate": 1000', '"servo_rate": -Infinity'),
     "body.servo_rate", "-Infinity"),
    ("overflowing literal", json.dumps(exercise()).replace('"duration": 5.0', '"duration": 1e999'),
     "body.duration", "1e999"),
    ("not JSON", "{model: three_link_arm}", "body", "invalid JSON"),
    ("empty object", "{}", "body.model", "required"),
    ("deep nesting", '{"model": {"name": "one_link_arm", "params": ' + "[" * 100 + "]" * 100 + "}}",
     "body", "nested"),
    ("enormous integer", '{"duration": 1' + "0" * 5000 + "}", "body", "invalid JSON"),
]


@pytest.mark.parametrize("case,raw,field,allowed", RAW_BAD_BODIES, ids=[b[0] for b in RAW_BAD_BODIES])
def test_non_json_numbers_are_rejected(client, case, raw, field, allowed):
    assert raw != json.dumps(exercise()), "the replacement must have changed the document"
    r = client.post("/api/simulations", content=raw, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    message = r.json()["message"]
    assert field in message and allowed in message, message


def test_request_size_limit(client):
    big = exercise(model={"name": "x" * 250_000})
    r = client.post("/api/simulations", json=big)
    assert r.status_code == 413 and "200000 bytes" in r.json()["message"]


def test_unknown_job_is_404(client):
    for method, path in [("get", "/api/jobs/nope"), ("get", "/api/jobs/nope/results"), ("delete", "/api/jobs/nope")]:
        r = getattr(client, method)(path)
        assert r.status_code == 404 and "nope" in r.json()["message"]
    assert client.get("/api/jobs/x/results?format=xml").status_code == 422


def test_simulation_time_limit(tmp_path):
    # engine "plain": the reference loop takes seconds for this run (20 000 ticks of Python at >= 50 us each,
    # even with the compiled plant warm; the compiled loop ~50 ms, under any limit): far over 0.3 s
    with client_for(settings_for(tmp_path, run_time_limit_s=0.3)) as c:
        r = c.post("/api/simulations", json=exercise(duration=20.0, engine="plain"))
        assert r.status_code == 200
        body = r.json()
        assert body["status"] == "failed" and "time limit" in body["message"] and body["t"] == []
        # The pool replaced the killed worker: a short run afterwards works.
        assert c.post("/api/simulations", json=exercise(duration=0.05)).json()["status"] == "ok"


# -- concurrency and the real server -----------------------------------------------------------

def test_health_answers_while_a_long_simulation_runs(tmp_path):
    """While one worker is busy with a long run (observed on the pool, not assumed after a sleep),
    /api/health answers and a short run completes on the other worker; the long run is still
    running after both, so neither waited for it. (How fast they answer is bench/'s business.)"""
    settings = settings_for(tmp_path)
    app = create_app(settings)
    with live_server(settings, app=app) as url, httpx.Client(base_url=url, timeout=60) as http:
        http.post("/api/simulations", json=exercise(duration=0.05))  # warm the workers
        pool = app.state.services.pool
        submit = pool.submit

        def tagging_submit(task, payload, **kw):  # mark the long run, so that pool.running() names it
            if task == SIMULATION_TASK and payload["scenario"].get("duration") == 8.0:
                kw["tag"] = "long run"
            return submit(task, payload, **kw)

        pool.submit = tagging_submit

        def long_is_running() -> bool:
            return "long run" in pool.running().values()

        long_result: dict = {}

        def long_run() -> None:
            # engine "plain": seconds of work on one worker (the compiled loop would finish at once)
            long_result["body"] = http.post("/api/simulations", json=exercise(duration=8.0, engine="plain")).json()

        thread = threading.Thread(target=long_run)
        thread.start()
        wait_until(long_is_running, timeout=60, what="the long run starting on a worker")
        for _ in range(5):
            assert http.get("/api/health").status_code == 200
        # A short simulation on the second worker is not queued behind the long one.
        assert http.post("/api/simulations", json=exercise(duration=0.2, engine="plain")).json()["status"] == "ok"
        assert long_is_running() and thread.is_alive(), "the long run ended first: the test proved nothing"
        thread.join(120)
        assert not thread.is_alive() and long_result["body"]["status"] == "ok"
        assert not long_is_running()


def test_cli_serves_with_no_subcommand(tmp_path):
    port = free_port()
    env = {**os.environ, "LAB_PORT": str(port), "LAB_DATABASE_URL": f"sqlite:///{tmp_path}/cli.db",
           "LAB_WORKERS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "app"], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                r = httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=1)
                break
            except httpx.TransportError:
                assert proc.poll() is None, proc.stderr.read().decode()
                assert time.monotonic() < deadline, "server did not come up"
                time.sleep(0.1)
        assert r.json()["status"] == "ok" and r.json()["workers"] == 1
        assert (tmp_path / "cli.db").exists()
    finally:
        proc.terminate()
        proc.wait(20)


def test_unknown_urls_a_page_for_people_json_for_the_api(client):
    # a browser (Accept: text/html) gets a page with the way back; the API's paths and a client that
    # asks for JSON get the API's body; both are 404
    page = client.get("/no/such/page", headers={"accept": "text/html,application/xhtml+xml,*/*;q=0.8"})
    assert page.status_code == 404 and page.headers["content-type"].startswith("text/html")
    assert "Page not found" in page.text and 'href="/playground"' in page.text
    for path in ("/api/no-such-endpoint", "/api/exercises/x/y/z"):
        r = client.get(path, headers={"accept": "text/html"})
        assert r.status_code == 404 and r.headers["content-type"].startswith("application/json"), path
        assert set(r.json()) >= {"message", "detail"}
    r = client.get("/no/such/page", headers={"accept": "application/json"})
    assert r.status_code == 404 and r.json()["message"]
    # an error raised by an endpoint keeps its own message
    r = client.get("/api/jobs/nope")
    assert r.status_code == 404 and "nope" in r.json()["message"]
