"""The answer of POST /api/simulations: built with arrays, encoded by orjson, the same numbers as before.

The response builder was rewritten for speed (issue 22): rounding as one array operation, the 3-D
frames from the arms' batched kinematics, the series decimated before anything is derived from them,
the JSON written by orjson in the worker. ``_old_simulation_response`` below is a copy of the builder
it replaced (app/jobs/tasks.py before issue 22, with its helpers), kept as the reference: for the
programming exercise and other models the new answer must equal it value for value (each series,
frame and overlay value rounded to 6 significant digits, the metrics at full precision).
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest

from app.api.schemas import SimulationResponse
from app.arms.base import Arm, Model
from app.arms.three_link import ThreeLinkArm
from app.jobs.tasks import (FIELD_GROUPS, HEADER_FIELDS, SELECTABLE_FIELDS, encode_response, simulation_response,
                            simulation_task)
from app.sim.results import result_to_dict, round_significant
from app.sim.scenario import Scenario, run_scenario
from app.sim.simulator import SimResult
from test_api_support import EXERCISE, client_for, exercise, settings_for


# -- the reference: the builder before issue 22, verbatim but for names -----------------------------------

def _old_round(x: Any, digits: int = 6) -> Any:
    if isinstance(x, float):
        if not math.isfinite(x):
            return None
        return float(f"{x:.{digits}g}")
    if isinstance(x, list):
        return [_old_round(v, digits) for v in x]
    if isinstance(x, dict):
        return {k: _old_round(v, digits) for k, v in x.items()}
    return x


def _old_finite(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, list):
        return [_old_finite(v) for v in x]
    if isinstance(x, dict):
        return {k: _old_finite(v) for k, v in x.items()}
    return x


def _old_decimation(n: int, max_points: int) -> np.ndarray:
    if n > max_points >= 2:
        return np.unique(np.linspace(0, n - 1, max_points).round().astype(int))
    return np.arange(n)


def _old_frames(plant: Model, result: SimResult, rate: float = 60.0) -> dict[str, Any]:
    n = len(result.t)
    if n == 0:
        return {"kind": "arm" if isinstance(plant, Arm) else "coordinates", "fps": 0.0, "t": [], "positions": []}
    fps = min(rate, result.servo_rate)
    t_end = float(result.t[-1])
    tf = np.arange(0.0, t_end + 0.5 / result.servo_rate, 1.0 / fps)
    idx = np.unique(np.clip(np.rint(tf * result.servo_rate).astype(int), 0, n - 1))
    if isinstance(plant, Arm):
        kind = "arm"
        positions = [np.asarray(plant.joint_positions(result.q[i])).tolist() for i in idx]
    else:
        kind = "coordinates"
        positions = result.q[idx].tolist()
    return {"kind": kind, "fps": fps, "t": result.t[idx].tolist(), "positions": positions}


def _old_ideal_error_overlay(scenario: Scenario, result: SimResult, idx: np.ndarray) -> dict[str, Any] | None:
    from app.analysis.error_dynamics import damping_regime, ideal_error_response
    from app.control import CONTROLLERS
    from app.control.gains import ServoGains

    params_cls = CONTROLLERS.get(scenario.controller.name).Params
    if not issubclass(params_cls, ServoGains) or len(result.t) == 0:
        return None
    n = result.q.shape[1]
    kp, kv = params_cls(**scenario.controller.params).servo_gains(n)
    t = result.t[idx] - result.t[0]
    e, _ = ideal_error_response(t, result.error[0], result.error_dot[0], kp, kv)
    return {"kp": kp.tolist(), "kv": kv.tolist(),
            "regime": [damping_regime(float(p), float(v)) for p, v in zip(kp, kv)],
            "error": e.tolist()}


def _old_lyapunov_overlay(scenario: Scenario, plant: Model, result: SimResult, idx: np.ndarray):
    from app.analysis.lyapunov import pd_gravity_lyapunov, pd_gravity_vdot
    from app.control import CONTROLLERS
    from app.control.base import gain_vector

    if scenario.controller.name != "pd_gravity" or len(result.t) == 0:
        return None
    p = CONTROLLERS.get("pd_gravity").Params(**scenario.controller.params)
    n = plant.n
    kp, kd = gain_vector(p.kp, n, "kp"), gain_vector(p.kd, n, "kd", allow_zero=True)
    try:
        v = pd_gravity_lyapunov(plant, result.q[idx], result.qd[idx], result.q_d[idx], kp)
    except (ValueError, np.linalg.LinAlgError):
        return None
    return {"v": v.tolist(), "vdot": pd_gravity_vdot(result.qd[idx], kd).tolist()}


def _old_simulation_response(scenario: Scenario, result: SimResult, points: int) -> dict[str, Any]:
    plant = scenario.model.build()
    idx = _old_decimation(len(result.t), points)
    data = result_to_dict(result, max_points=points)
    metrics = _old_finite(data.pop("metrics"))
    data = _old_round(data)
    data["metrics"] = metrics
    data["points"] = len(data["t"])
    data["model"] = {"name": plant.name, "n": plant.n, "coordinate_names": list(plant.coordinate_names),
                     "angular": plant.angular}
    data["frames"] = _old_round(_old_frames(plant, result))
    data["ideal_error"] = _old_round(_old_ideal_error_overlay(scenario, result, idx))
    data["lyapunov"] = _old_round(_old_lyapunov_overlay(scenario, plant, result, idx))
    return data


def _old_answer(scenario: Scenario, result: SimResult, points: int, engine: str | None) -> dict[str, Any]:
    """What a client got before: the old body, with the service's engine, through the response model."""
    body = _old_simulation_response(scenario, result, points)
    body["engine"] = engine
    return json.loads(SimulationResponse.model_validate(body).model_dump_json())


# -- the scenarios ------------------------------------------------------------------------------------------

SCENARIOS = {
    # the programming exercise: three-link arm, computed torque (ideal-error overlay, two signals)
    "programming_exercise": (EXERCISE, 400),
    # PD + gravity on the two-link arm: the Lyapunov overlay, no ideal error
    "two_link_pd_gravity": ({"model": {"name": "two_link_arm"},
                             "controller": {"name": "pd_gravity", "params": {"kp": 50, "kd": 10}},
                             "trajectory": {"type": "setpoint", "q": [0.5, -0.3]}, "initial_state": {"q": [0, 0]},
                             "duration": 2.0, "servo_rate": 1000}, 400),
    # a model without kinematics: frames are coordinates; an underdamped partitioned law, 50 points
    "block_partitioned": ({"model": {"name": "mass_spring_block"},
                           "controller": {"name": "partitioned", "params": {"kp": 16, "kv": 2}},
                           "trajectory": {"type": "step", "q_initial": [0], "q_final": [0.1]},
                           "duration": 1.0, "servo_rate": 200}, 50),
    # adaptive computed torque on the two-link arm with a wrong m2: 2-D signals (theta_hat), fewer ticks than points
    "two_link_adaptive": ({"model": {"name": "two_link_arm"}, "model_estimate": {"params": {"m2": 1.5}},
                           "controller": {"name": "adaptive_computed_torque"},
                           "trajectory": {"type": "sinusoid", "offset": [0.2, -0.3], "amplitude": [0.3, 0.2],
                                          "frequency": 0.5},
                           "duration": 0.3, "servo_rate": 1000}, 1000),
    # a run that diverges: stops early, t_stop and message set
    "one_link_diverged": ({"model": {"name": "one_link_arm"},
                           "controller": {"name": "open_loop", "params": {"torque": 1e5}},
                           "trajectory": {"type": "setpoint", "q": [0.5]}, "duration": 5.0, "servo_rate": 100}, 400),
    # the general serial chain (plain loop; its frames go through joint_positions row by row)
    "serial_chain_pid": ({"model": {"name": "serial_chain"}, "controller": {"name": "pid"},
                          "trajectory": {"type": "setpoint", "q": [0.2, -0.1]},
                          "duration": 0.1, "servo_rate": 200}, 400),
}


@pytest.fixture(scope="module")
def runs() -> dict[str, tuple[Scenario, SimResult, int]]:
    out = {}
    for name, (doc, points) in SCENARIOS.items():
        # the plain loop everywhere: the same numbers in this process and in the server's workers
        scenario = Scenario.model_validate({**doc, "engine": "plain"})
        out[name] = (scenario, run_scenario(scenario), points)
    return out


def _new_answer(scenario: Scenario, result: SimResult, points: int, engine: str | None, fields=None) -> dict:
    return json.loads(encode_response(simulation_response(scenario, result, points, fields, engine)))


def _diff(a: Any, b: Any, path: str = "") -> list[str]:
    """Where two parsed answers differ (exact comparison: both hold 6-digit values or full-precision metrics)."""
    if isinstance(a, dict) and isinstance(b, dict):
        if list(a) != list(b):
            return [f"{path}: keys {list(a)} != {list(b)}"]
        return [d for k in a for d in _diff(a[k], b[k], f"{path}.{k}")]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: length {len(a)} != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _diff(x, y, f"{path}[{i}]")][:20]
    if a != b or type(a) is not type(b) and not (isinstance(a, (int, float)) and isinstance(b, (int, float))
                                                  and not isinstance(a, bool) and not isinstance(b, bool)):
        return [f"{path}: {a!r} != {b!r}"]
    return []


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_new_answer_equals_the_old_builders(runs, name):
    scenario, result, points = runs[name]
    old = _old_answer(scenario, result, points, "plain")
    new = _new_answer(scenario, result, points, "plain")
    assert _diff(new, old) == []
    # the scenario did exercise what it is here for
    assert len(new["t"]) == min(points, len(result.t)) and new["points"] == len(new["t"])
    if name == "programming_exercise":
        assert np.shape(new["frames"]["positions"]) == (301, 4, 3) and new["ideal_error"] is not None
        assert set(new["signals"]) == {"tau_servo", "tau_model"}
    if name == "two_link_pd_gravity":
        assert new["lyapunov"] is not None and new["ideal_error"] is None
    if name == "block_partitioned":
        assert new["frames"]["kind"] == "coordinates" and new["ideal_error"]["regime"] == ["underdamped"]
    if name == "two_link_adaptive":
        assert np.ndim(new["signals"]["theta_hat"]) == 2 and len(new["t"]) == 301
    if name == "one_link_diverged":
        assert new["status"] == "diverged" and 0 < new["t_stop"] < 5
    if name == "serial_chain_pid":
        assert new["frames"]["kind"] == "arm" and np.ndim(new["frames"]["positions"]) == 3


def test_every_value_is_rounded_to_6_significant_digits(runs):
    scenario, result, points = runs["programming_exercise"]
    new = _new_answer(scenario, result, points, "fast")

    def values(x):
        if isinstance(x, dict):
            for v in x.values():
                yield from values(v)
        elif isinstance(x, list):
            for v in x:
                yield from values(v)
        elif isinstance(x, float):
            yield x

    series = [v for k in (*SELECTABLE_FIELDS, "t_stop", "servo_rate") if k != "metrics" for v in values(new.get(k))]
    assert len(series) > 15_000
    assert all(v == float(f"{v:.6g}") for v in series)
    # the metrics keep full precision
    assert new["metrics"]["rms_error"] == result.metrics()["rms_error"]


def test_the_worker_task_sends_the_same_json(runs):
    scenario, result, points = runs["programming_exercise"]
    raw = simulation_task({"scenario": exercise(engine="plain"), "points": 400, "engine": "plain"})
    assert isinstance(raw, bytes) and len(raw) < 300_000
    assert _diff(json.loads(raw), _old_answer(scenario, result, points, "plain")) == []


# -- field selection in the builder -------------------------------------------------------------------------

@pytest.mark.parametrize("fields", [["series", "metrics"], ["metrics"], ["frames"], ["overlays"], ["t", "q", "error"],
                                    ["error", "signals", "lyapunov", "ideal_error"], list(SELECTABLE_FIELDS)])
def test_selected_fields_are_those_of_the_full_answer(runs, fields):
    scenario, result, points = runs["programming_exercise"]
    full = _new_answer(scenario, result, points, "fast")
    part = _new_answer(scenario, result, points, "fast", fields)
    chosen = {f for name in fields for f in FIELD_GROUPS.get(name, (name,))}
    assert list(part) == [k for k in full if k in HEADER_FIELDS or k in chosen]
    assert all(part[k] == full[k] for k in part)


# -- the pieces ---------------------------------------------------------------------------------------------

def test_round_significant_equals_python_formatting():
    rng = np.random.default_rng(7)
    spread = rng.normal(size=50_000) * 10.0 ** rng.integers(-30, 31, 50_000)
    edges = np.array([0.0, -0.0, 5e-324, 1e-310, 1.7e308, -1.7e308, 1e6, 999999.5, 999999.4999, 1234565.0, 123456.5,
                      0.1234565, 1e-22, 1e22, 1e23, 1e-17, 9.999995, 9.9999949, 2.5e-7, 1e27, 1e28, np.pi])
    grid = np.round(rng.normal(size=20_000) * 1000, 3)  # decimals that land on ties after rounding
    for digits in (1, 3, 6, 9, 12):
        for a in (spread, edges, grid, np.linspace(0.0, 5.0, 5001)):
            got = round_significant(a, digits)
            want = np.array([float(f"{x:.{digits}g}") for x in a])
            assert np.array_equal(got, want), (digits, a[got != want][:5])
            assert np.array_equal(np.signbit(got), np.signbit(want))
    odd = round_significant(np.array([[np.nan, np.inf], [-np.inf, 1.23456789]]), 6)
    assert np.isnan(odd[:, 0]).all() and np.isnan(odd[0, 1]) and odd[1, 1] == 1.23457
    assert round_significant(np.zeros((0, 3)), 6).shape == (0, 3)


@pytest.mark.parametrize("name", ["one_link_arm", "two_link_arm", "three_link_arm", "serial_chain", "puma_560"])
def test_batched_kinematics_equal_joint_positions_bit_for_bit(name):
    from app.dynamics import get_model

    arm = get_model(name)
    q = np.random.default_rng(3).normal(size=(500, arm.n)) * 3
    want = np.array([arm.joint_positions(r) for r in q])
    got = arm.joint_positions_many(q)
    assert got.shape == want.shape and np.array_equal(got, want) and np.array_equal(np.signbit(got), np.signbit(want))
    assert arm.joint_positions_many(np.zeros((0, arm.n))).shape == (0, *want.shape[1:])


def test_a_subclass_that_redraws_the_arm_keeps_its_own_joint_positions():
    class Shifted(ThreeLinkArm):
        def joint_positions(self, q):
            return super().joint_positions(q) + 1.0

    arm = Shifted()
    q = np.random.default_rng(4).normal(size=(20, 3))
    assert np.array_equal(arm.joint_positions_many(q), np.array([arm.joint_positions(r) for r in q]))


# -- the API: ?fields= ----------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with client_for(settings_for(tmp_path_factory.mktemp("fields"))) as c:
        yield c


def test_default_answer_has_every_field_as_before(client, runs):
    r = client.post("/api/simulations", json=exercise(engine="plain"))
    assert r.status_code == 200 and r.headers["content-type"] == "application/json"
    assert len(r.content) < 300_000
    scenario, result, points = runs["programming_exercise"]
    assert _diff(r.json(), _old_answer(scenario, result, points, "plain")) == []


def test_fields_series_and_metrics(client):
    r = client.post("/api/simulations?fields=series,metrics", json=exercise(duration=0.5))
    assert r.status_code == 200, r.text
    body = r.json()
    assert list(body) == [*HEADER_FIELDS, *FIELD_GROUPS["series"], "metrics"]
    assert body["status"] == "ok" and body["points"] == 400 and body["metrics"]["samples"] == 501
    r = client.post("/api/simulations?fields=q,frames", json={**exercise(duration=0.5), "points": 20})
    assert list(r.json()) == [*HEADER_FIELDS, "q", "frames"] and len(r.json()["q"]) == 20


def test_unknown_field_is_a_422_naming_it_and_listing_the_allowed(client):
    r = client.post("/api/simulations?fields=series,velocity", json=exercise(duration=0.1))
    assert r.status_code == 422
    msg = r.json()["message"]
    assert msg.startswith("query.fields: unknown field 'velocity'; allowed: series, overlays, t, q, "), msg
    assert all(name in msg for name in (*SELECTABLE_FIELDS, "series", "overlays"))
    assert r.json()["detail"][0]["loc"] == ["query", "fields"]
    r = client.post("/api/simulations?fields=", json=exercise(duration=0.1))
    assert r.status_code == 422 and "name at least one of" in r.json()["message"]


def test_a_failed_run_answers_with_the_selected_fields(tmp_path):
    with client_for(settings_for(tmp_path, run_time_limit_s=0.3, workers=1)) as c:
        r = c.post("/api/simulations?fields=metrics", json=exercise(duration=3.0, engine="plain"))
        body = r.json()
        assert r.status_code == 200 and body["status"] == "failed" and "time limit" in body["message"]
        assert list(body) == [*HEADER_FIELDS, "metrics"] and body["metrics"] == {} and body["model"] is None
        full = c.post("/api/simulations", json=exercise(duration=3.0, engine="plain")).json()
        assert list(full) == list(SimulationResponse.model_fields) and full["t"] == [] and full["frames"] is None
