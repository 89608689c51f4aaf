"""Schema-driven fuzzing of the whole API (schemathesis): no input may produce a 500.

Schemathesis reads /openapi.json and, for every operation, gives a hypothesis
strategy of requests (``APIOperation.as_strategy``, its documented API for
plain ``@given`` tests), valid and invalid ones. This file does not use
schemathesis' pytest plugin (``schemathesis.pytest``), which reaches into
pytest's internals and broke with pytest 9.2: one ordinary pytest test per
operation and generation mode instead. The server's limits are set tight
(max_ticks 300, a 5 s run limit, at most 10 sweep runs) so that the generated
runs that are valid stay short; the example count per operation is bounded.
"""

from __future__ import annotations

import shutil
import tempfile

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis import GenerationMode
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (content_type_conformance, response_schema_conformance,
                                               status_code_conformance)

from app.main import create_app
from test_api_support import settings_for

_DIR = tempfile.mkdtemp(prefix="lab-fuzz-")
_APP = create_app(settings_for(_DIR, max_ticks=300, run_time_limit_s=5, max_sweep_runs=10, max_points=2000))
_PATHS = _APP.openapi()["paths"]
_OPERATIONS = [(path, method.upper()) for path, item in sorted(_PATHS.items())
               for method in sorted(item) if method in ("get", "post", "put", "patch", "delete")]


def _can_be_invalid(op: dict) -> bool:
    """Whether an invalid request exists: a body, a required query parameter, or a constrained parameter.
    A path parameter that is any string (an id) has no invalid value to generate."""
    if op.get("requestBody"):
        return True
    for prm in op.get("parameters", []):
        schema = {k: v for k, v in prm.get("schema", {}).items() if k not in ("title", "description")}
        if (prm["in"] != "path" and prm.get("required")) or schema != {"type": "string"}:
            return True
    return False


_CASES = [(p, m, mode) for p, m in _OPERATIONS for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE)
          if mode is GenerationMode.POSITIVE or _can_be_invalid(_PATHS[p][m.lower()])]
_CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]


@pytest.fixture(scope="module")
def api_schema():
    services = _APP.state.services
    services.start()  # the ASGI transport does not run the lifespan
    try:
        yield schemathesis.openapi.from_asgi("/openapi.json", _APP)
    finally:
        services.stop()
        shutil.rmtree(_DIR, ignore_errors=True)


def test_the_schema_lists_the_api():
    # a guard against fuzzing nothing: the operations are read from the app's own schema
    assert ("/api/simulations", "POST") in _OPERATIONS and ("/api/health", "GET") in _OPERATIONS
    assert len(_OPERATIONS) >= 20


@pytest.mark.parametrize("path,method,mode", _CASES, ids=[f"{m} {p} {mode.value}" for p, m, mode in _CASES])
def test_no_server_errors(api_schema, path, method, mode):
    operation = api_schema[path][method]

    # derandomize: the same examples on every run, so CI is reproducible (a new seed is a code change).
    @settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
    @given(case=operation.as_strategy(generation_mode=mode))
    def check(case):
        case.call_and_validate(checks=_CHECKS)

    check()


# -- positive cases: valid documents exercise the worker and the response assembly ----------------

from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from app.control import CONTROLLERS  # noqa: E402
from app.dynamics import MODELS  # noqa: E402
from test_api_support import client_for  # noqa: E402


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with client_for(settings_for(tmp_path_factory.mktemp("fuzz-client"), max_ticks=300, run_time_limit_s=5,
                                 max_sweep_runs=10)) as c:
        yield c


def _setpoint_doc(model_name: str, controller: str, params: dict | None = None) -> dict:
    model = MODELS.get(model_name)()
    q0 = [float(x) for x in model.default_state()]
    return {"model": {"name": model_name}, "controller": {"name": controller, "params": params or {}},
            "trajectory": {"type": "setpoint", "q": [x + 0.1 for x in q0]},
            "initial_state": {"q": q0}, "duration": 0.05, "servo_rate": 200}


def test_every_model_and_controller_pair(client):
    # 12 models x 14 laws with their default parameters: every answer is a 200 (any run status)
    # or a field-specific 422 (a law that does not apply to a model), never a server error.
    codes = {}
    for m in MODELS.names():
        for c in CONTROLLERS.names():
            r = client.post("/api/simulations", json=_setpoint_doc(m, c))
            assert r.status_code in (200, 422), (m, c, r.text)
            if r.status_code == 422:
                assert r.json()["message"].startswith("body"), r.text  # names where in the body
            else:
                body = r.json()
                assert body["status"] in ("ok", "diverged", "domain_error", "controller_error"), (m, c, body)
                assert bool(body["frames"]["positions"]) == bool(body["t"]), (m, c)  # none if stopped at t = 0
            codes[(m, c)] = r.status_code
    print(f"\n{sum(v == 200 for v in codes.values())} of {len(codes)} pairs ran; 422: "
          f"{sorted(k for k, v in codes.items() if v == 422)}")
    # The registries grow (Cartesian laws need an arm, ...): demand that every model runs under
    # some law and every law runs on some model, not a fixed fraction.
    ran = [k for k, v in codes.items() if v == 200]
    assert {m for m, _ in ran} == set(MODELS.names()) and {c for _, c in ran} == set(CONTROLLERS.names())


_number = st.one_of(st.floats(allow_nan=False, allow_infinity=False, width=32), st.integers(-10**6, 10**6))


@given(model=st.sampled_from(["one_link_arm", "two_link_arm", "three_link_arm", "mass_spring_block"]),
       controller=st.sampled_from(["computed_torque", "pd_gravity", "pid", "partitioned", "feedforward"]),
       kp=_number, kv=_number, offset=_number,
       rate=st.one_of(_number, st.floats(10, 1000)), duration=st.one_of(_number, st.floats(0.01, 0.5)))
@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
def test_random_gains_rates_and_durations(client, model, controller, kp, kv, rate, duration, offset):
    doc = _setpoint_doc(model, controller)
    gains = {"kp": kp, "kd" if controller == "pd_gravity" else "kv": kv}
    doc.update(controller={"name": controller, "params": gains}, servo_rate=rate, duration=duration)
    doc["trajectory"]["q"] = [offset] * len(doc["trajectory"]["q"])
    r = client.post("/api/simulations", json=doc)
    assert r.status_code in (200, 422), r.text
    sweep = client.post("/api/sweeps", json={"base": _setpoint_doc(model, controller),
                                             "grid": {"controller.params.kp": [kp, 10], "duration": [duration]}})
    assert sweep.status_code in (202, 422), sweep.text
