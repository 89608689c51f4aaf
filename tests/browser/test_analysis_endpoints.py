"""The playground's analysis endpoints (no browser needed): the damping map and the estimate names.

``POST /api/viz/damping`` maps the quasi-static damping ratio of eq. 10.19 over the workspace;
``POST /api/viz/estimates`` names an adaptive law's theta-hat entries.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.main import create_app
from app.sim.scenario import ModelSpec


@pytest.fixture(scope="module")
def client() -> TestClient:
    # no lifespan: these endpoints need neither the store nor the worker pool
    return TestClient(create_app())


def _map(client, model, controller, **extra):
    r = client.post("/api/viz/damping", json={"model": model, "controller": controller, **extra})
    assert r.status_code == 200, r.text
    return r.json()


def test_omitted_gains_are_the_laws_own_defaults(client):
    # computed torque with kp, kv left out runs with 100 / 20 (eq. 10.18's critical pair); the map must say
    # what that run does -- critically damped everywhere, zeta = 1 -- not refuse the request
    out = _map(client, {"name": "two_link_arm"}, {"name": "computed_torque", "params": {}}, points=5)
    assert out["available"] and np.allclose(out["zeta_range"], [1.0, 1.0], atol=1e-9)
    given = _map(client, {"name": "two_link_arm"}, {"name": "computed_torque", "params": {"kp": 100, "kv": 20}},
                 points=5)
    assert given["z"] == out["z"]


def test_fixed_gains_on_a_mass_damping_is_kv_over_2_sqrt_kp_m(client):
    # Exercise 10.10's block has mass m = 2 kg: PD gains act on it directly, m xdd + kv xd + kp x = 0,
    # so zeta = kv / (2 sqrt(kp m)) at every position (M does not depend on x)
    out = _map(client, {"name": "exercise_10_10"}, {"name": "pid", "params": {"kp": 100, "kv": 20}}, points=5)
    assert out["available"] and out["law"] == "fixed" and out["y"] is None
    expected = 20 / (2 * math.sqrt(100 * 2.0))
    assert np.allclose(out["z"], expected, rtol=1e-9, atol=0)
    assert len(out["x"]["values"]) == 5 and out["x"]["unit"] == "m"


def test_computed_torque_damping_is_uniform_and_fixed_pid_is_not(client):
    # eq. 10.18: behind alpha = M(q) the unit-mass loop has zeta = kv / (2 sqrt(kp)) everywhere
    ct = _map(client, {"name": "three_link_arm"}, {"name": "computed_torque", "params": {"kp": 100, "kv": 20}}, points=7)
    z = np.array(ct["z"])
    assert z.shape == (7, 7) and np.allclose(z, 1.0, atol=1e-9)
    assert ct["x"]["name"] == "theta3" and ct["y"]["name"] == "theta2"
    # eq. 10.19: the same gains as torque gains on the arm; the poles move with M(q), and near the
    # stretched-out arm (largest inertia) the slowest pole is the least damped
    pid = _map(client, {"name": "three_link_arm"}, {"name": "pid", "params": {"kp": 100, "kv": 20}}, points=7)
    z = np.array(pid["z"])
    assert z.max() - z.min() > 0.1
    mid = len(pid["x"]["values"]) // 2  # theta2 = theta3 = 0: stretched out
    assert z[mid, mid] == pytest.approx(z.min(), abs=1e-9)
    lo, hi = pid["zeta_range"]
    assert 0 < lo < hi <= 1.0 + 1e-12


def test_fixed_gain_map_matches_the_mass_matrix_at_a_grid_point(client):
    # independent check at one configuration: eigenvalues of [[0, I], [-M^-1 Kp, -M^-1 Kv]]
    out = _map(client, {"name": "two_link_arm"}, {"name": "pd_gravity", "params": {"kp": 50, "kd": 10}}, points=5)
    arm = ModelSpec(name="two_link_arm").build()
    i, j = 1, 3  # row: theta1 value, column: theta2 value
    q = np.array([out["y"]["values"][i], out["x"]["values"][j]])
    m = arm.mass_matrix(q)
    a = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.linalg.solve(m, 50 * np.eye(2)), -np.linalg.solve(m, 10 * np.eye(2))]])
    lam = np.linalg.eigvals(a)
    assert out["z"][i][j] == pytest.approx(float(np.min(-lam.real / np.abs(lam))), rel=1e-9)


def test_damping_map_errors(client):
    r = client.post("/api/viz/damping", json={"model": {"name": "two_link_arm"}, "controller": {"name": "pid", "params": {"kp": -1}}})
    assert r.status_code == 422 and "controller.params.kp" in r.json()["message"]
    r = client.post("/api/viz/damping", json={"model": {"name": "two_link_arm"}, "controller": {"name": "pid"}, "joints": [0, 4]})
    assert r.status_code == 422 and "joints" in r.json()["message"]
    r = client.post("/api/viz/damping", json={"model": {"name": "two_link_arm"}, "controller": {"name": "nope"}})
    assert r.status_code == 422 and "controller.name" in r.json()["message"]
    r = client.post("/api/viz/damping", json={"model": {"name": "two_link_arm"}, "controller": {"name": "pid"}, "points": 1000})
    assert r.status_code == 422 and "points" in r.json()["message"]
    # a law the map does not cover, and a plant whose M(q) is undefined on part of the grid: said, not failed
    out = _map(client, {"name": "two_link_arm"}, {"name": "slotine_li"})
    assert out["available"] is False and "slotine_li" in out["message"]
    out = _map(client, {"name": "exercise_10_1"}, {"name": "pid"})
    assert out["available"] is False and "theta >= 0" in out["message"]


def test_estimate_names(client):
    doc = {"model": {"name": "two_link_arm"}, "controller": {"name": "adaptive_computed_torque"},
           "trajectory": {"type": "setpoint", "q": [0.1, 0.2]}, "duration": 1}
    r = client.post("/api/viz/estimates", json=doc)
    assert r.status_code == 200 and r.json()["names"] == ["m1_plus_m2", "m2"]
    r = client.post("/api/viz/estimates", json={**doc, "controller": {"name": "pid"}})
    assert r.json()["names"] == []
    r = client.post("/api/viz/estimates", json={**doc, "model": {"name": "nope"}})
    assert r.status_code == 422 and "unknown model" in r.json()["message"]
