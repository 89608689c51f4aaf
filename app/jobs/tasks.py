"""Tasks run in the worker processes: one simulation, as the API serves it or as a sweep stores it.

A task is a top-level function of one JSON-like payload (so it pickles and
can be named ``"app.jobs.tasks:simulation_task"``); everything here calls
into the simulation library, nothing does physics of its own.

The API's answer is built and encoded here, in the worker: the series are
decimated first, rounded as arrays (:func:`app.sim.results.round_significant`)
and written by orjson straight from the arrays, so the server's event loop
receives one ``bytes`` object and sends it as it is.
"""

from __future__ import annotations

import math
from typing import Any, Iterable

import numpy as np
import orjson

from app.analysis.error_dynamics import damping_regime, ideal_error_response
from app.analysis.lyapunov import (REGULATOR_LYAPUNOV, pd_gravity_vdot, regulator_energy, regulator_energy_rate,
                                    rest_energy)
from app.control.base import gain_vector
from app.control.gains import ServoGains
from app.arms.base import Arm, Model
from app.sim.results import round_scalar, round_significant
from app.sim.scenario import Scenario, run_scenario
from app.sim.simulator import SimResult

__all__ = ["simulation_task", "sweep_run_task", "simulation_response", "encode_response", "frames",
           "ideal_error_overlay", "lyapunov_overlay", "select_fields", "FRAME_RATE", "SIGNIFICANT_DIGITS",
           "HEADER_FIELDS", "SERIES_FIELDS", "SELECTABLE_FIELDS", "FIELD_GROUPS"]

#: Most animation frames per second of simulated time.
FRAME_RATE = 60.0
#: Significant digits of the time series in a response (metrics keep full precision).
SIGNIFICANT_DIGITS = 6

SIMULATION_TASK = "app.jobs.tasks:simulation_task"
SWEEP_RUN_TASK = "app.jobs.tasks:sweep_run_task"

#: Always in a response, whatever ``fields`` selects.
HEADER_FIELDS = ("status", "message", "t_stop", "servo_rate", "points", "engine", "model")
#: The decimated time series.
SERIES_FIELDS = ("t", "q", "qd", "qdd", "tau", "q_d", "qd_d", "error", "signals")
#: What ``fields`` may name one by one, in the response's order.
SELECTABLE_FIELDS = (*SERIES_FIELDS, "metrics", "frames", "ideal_error", "lyapunov")
#: Names that stand for several fields.
FIELD_GROUPS = {"series": SERIES_FIELDS, "overlays": ("ideal_error", "lyapunov")}


def select_fields(names: Iterable[str] | None) -> frozenset[str]:
    """The selectable fields that ``names`` (fields and groups) stand for; None = all of them.

    Raises ValueError naming the first unknown name.
    """
    if names is None:
        return frozenset(SELECTABLE_FIELDS)
    out: set[str] = set()
    for name in names:
        if name in FIELD_GROUPS:
            out.update(FIELD_GROUPS[name])
        elif name in SELECTABLE_FIELDS:
            out.add(name)
        else:
            raise ValueError(name)
    return frozenset(out)


def _rounded(x: Any, digits: int = SIGNIFICANT_DIGITS) -> Any:
    """Float arrays and floats to ``digits`` significant digits (non-finite: NaN in arrays, which
    :func:`encode_response` writes as null, None for a float), through dicts and lists; the rest as it is."""
    if isinstance(x, np.ndarray):
        if np.issubdtype(x.dtype, np.floating):
            return round_significant(x, digits)
        if x.dtype.kind in "biu":
            return np.ascontiguousarray(x)
        return _rounded(x.tolist(), digits)
    if isinstance(x, dict):
        return {k: _rounded(v, digits) for k, v in x.items()}
    if isinstance(x, list):
        return [_rounded(v, digits) for v in x]
    return round_scalar(x, digits)


def _finite(x: Any) -> Any:
    """Non-finite floats -> None, at full precision (JSON has no NaN)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, list):
        return [_finite(v) for v in x]
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    return x


def _decimation(n: int, max_points: int) -> np.ndarray:
    # The same indices as app.sim.results.result_to_dict keeps.
    if n > max_points >= 2:
        return np.unique(np.linspace(0, n - 1, max_points).round().astype(int))
    return np.arange(n)


def frames(plant: Model, result: SimResult, rate: float = FRAME_RATE) -> dict[str, Any]:
    """Frames for a 3-D view, at most ``rate`` per second of simulated time (arrays, not rounded).

    For an :class:`~app.arms.base.Arm`: the points of the drawn chain
    (base, joints, tool) per frame, from ``joint_positions_many`` (every
    frame in one array operation); for any other model: the coordinate
    values q per frame.
    """
    n = len(result.t)
    if n == 0:
        return {"kind": "arm" if isinstance(plant, Arm) else "coordinates", "fps": 0.0, "t": [], "positions": []}
    fps = min(rate, result.servo_rate)
    t_end = float(result.t[-1])
    tf = np.arange(0.0, t_end + 0.5 / result.servo_rate, 1.0 / fps)
    idx = np.unique(np.clip(np.rint(tf * result.servo_rate).astype(int), 0, n - 1))
    if isinstance(plant, Arm):
        kind = "arm"
        positions = plant.joint_positions_many(result.q[idx])
    else:
        kind = "coordinates"
        positions = result.q[idx]
    return {"kind": kind, "fps": fps, "t": result.t[idx], "positions": positions}


def ideal_error_overlay(scenario: Scenario, result: SimResult, idx: np.ndarray) -> dict[str, Any] | None:
    """The error of eq. 10.17 from the run's initial error, for laws with unit-mass servo gains.

    Only the partitioned family (computed torque and its variants, whose
    parameters are :class:`~app.control.gains.ServoGains`) makes the closed
    loop edd + Kv ed + Kp e = 0; other laws get None. So does a Cartesian
    law on an arm whose task vector has not one entry per joint (the PUMA
    560's tool point): its gains act on the task error (task_dim entries),
    and the joint error is a null-space posture error. Arrays, not rounded.
    """
    from app.control import CONTROLLERS
    from app.control.cartesian_base import CartesianController

    law = CONTROLLERS.get(scenario.controller.name)
    params_cls = law.Params
    if not issubclass(params_cls, ServoGains) or len(result.t) == 0:
        return None
    n = result.q.shape[1]
    if issubclass(law, CartesianController) and getattr(scenario.model.build(), "task_dim", n) != n:
        return None
    kp, kv = params_cls(**scenario.controller.params).servo_gains(n)
    t = result.t[idx] - result.t[0]
    e0, ed0 = result.q_d[0] - result.q[0], result.qd_d[0] - result.qd[0]  # row 0 of error, error_dot
    e, _ = ideal_error_response(t, e0, ed0, kp, kv)
    return {"kp": np.asarray(kp, dtype=float), "kv": np.asarray(kv, dtype=float),
            "regime": [damping_regime(float(p), float(v)) for p, v in zip(kp, kv)], "error": e}


def lyapunov_overlay(scenario: Scenario, plant: Model, result: SimResult, idx: np.ndarray) -> dict[str, Any] | None:
    """v(t) and vdot(t) along the run for the regulators of :data:`REGULATOR_LYAPUNOV` (arrays), and for a
    one-joint plant v over the state plane.

    Example 10.6's law (``pd_gravity``) keeps the book's vdot = -qd^T Kd qd (eq. 10.48); the exercise laws
    get vdot from the torques they applied (:func:`app.analysis.lyapunov.regulator_energy_rate`).
    """
    name = scenario.controller.name
    if name not in REGULATOR_LYAPUNOV or len(result.t) == 0:
        return None
    from app.control import CONTROLLERS

    potential = REGULATOR_LYAPUNOV[name]
    p = CONTROLLERS.get(name).Params(**scenario.controller.params)
    n = plant.n
    kp = gain_vector(p.kp, n, "kp")
    q, qd, q_d = result.q[idx], result.qd[idx], result.q_d[idx]
    try:
        rest = rest_energy(plant, q_d[-1], kp) if potential else None
        v = regulator_energy(plant, q, qd, q_d, kp, rest=rest)
        if name == "pd_gravity":
            vdot = pd_gravity_vdot(qd, gain_vector(p.kd, n, "kd", allow_zero=True))
        else:
            vdot = regulator_energy_rate(plant, q, qd, q_d, result.tau[idx], kp, potential=potential)
        plane = _lyapunov_plane(plant, result, idx, kp, rest) if n == 1 else None
    except (ValueError, np.linalg.LinAlgError):
        return None  # the plant left its domain at the end of the run
    # plane: None for several joints, as the answer's schema (app.api.schemas.Lyapunov) has it
    return {"v": v, "vdot": vdot, "plane": plane, "potential": potential}


#: Grid points per axis of the (e, e_dot) plane on which v is tabulated for a one-joint plant.
PLANE_POINTS = 41


def _lyapunov_plane(plant: Model, result: SimResult, idx: np.ndarray, kp: np.ndarray,
                    rest: float | None = None) -> dict[str, Any]:
    """v(e, e_dot) on a grid over the run's part of the state plane (one joint, set point held):
    v = 1/2 M(q_d - e) e_dot^2 + 1/2 kp e^2 (+ P(q_d - e) - rest), so that the page can draw its level
    sets under the run."""
    q_d = float(result.q_d[-1, 0])
    e = result.q_d[idx, 0] - result.q[idx, 0]
    ed = -result.qd[idx, 0]  # e_dot = qd_d - qd with the set point still
    span = lambda x: max(float(np.max(np.abs(x))) * 1.25, 1e-6)  # noqa: E731
    eg = np.linspace(-span(e), span(e), PLANE_POINTS)
    edg = np.linspace(-span(ed), span(ed), PLANE_POINTS)
    m = np.array([plant.mass_matrix(np.array([q_d - x]))[0, 0] for x in eg])
    v = 0.5 * m[None, :] * edg[:, None] ** 2 + 0.5 * float(kp[0]) * eg[None, :] ** 2  # rows: e_dot, columns: e
    if rest is not None:  # the potential energy, zero at the rest point, as along the run
        v = v + np.array([plant.potential_energy(np.array([q_d - x])) - rest for x in eg])[None, :]
    return {"e": eg, "e_dot": edg, "v": v}


def simulation_response(scenario: Scenario, result: SimResult, points: int,
                        fields: Iterable[str] | None = None, engine: str | None = None) -> dict[str, Any]:
    """The API's view of a run: decimated series, full-rate metrics, frames and overlays.

    ``fields`` (names of :data:`SELECTABLE_FIELDS` or :data:`FIELD_GROUPS`;
    None = all) says which parts to build; the header (:data:`HEADER_FIELDS`)
    is always there, and the keys come in the order of the API's
    ``SimulationResponse``. Series, frames and overlays are float arrays
    rounded to :data:`SIGNIFICANT_DIGITS` significant digits (NaN where not
    finite), the metrics plain numbers at full precision (None where not
    finite): :func:`encode_response` makes the JSON.
    """
    want = select_fields(fields)
    plant = scenario.model.build()
    idx = _decimation(len(result.t), points)
    body: dict[str, Any] = {
        "status": result.status, "message": result.message,
        "t_stop": round_scalar(result.t_stop, SIGNIFICANT_DIGITS),
        "servo_rate": round_scalar(result.servo_rate, SIGNIFICANT_DIGITS),
        "points": len(idx), "engine": engine,
        "model": {"name": plant.name, "n": plant.n, "coordinate_names": list(plant.coordinate_names),
                  "angular": plant.angular},
    }
    # decimate first: every series below is derived from the kept rows only
    rows = {"t": result.t, "q": result.q, "qd": result.qd, "qdd": result.qdd, "tau": result.tau,
            "q_d": result.q_d, "qd_d": result.qd_d}
    kept = {k: np.asarray(v)[idx] for k, v in rows.items() if k in want or (k in ("q", "q_d") and "error" in want)}
    for name in SELECTABLE_FIELDS:
        if name not in want:
            continue
        if name in rows:
            body[name] = _rounded(kept[name])
        elif name == "error":
            body[name] = _rounded(kept["q_d"] - kept["q"])
        elif name == "signals":
            body[name] = {k: _rounded(np.asarray(v)[idx]) for k, v in result.signals.items()}
        elif name == "metrics":
            body[name] = _finite(result.metrics())
        elif name == "frames":
            body[name] = _rounded(frames(plant, result))
        elif name == "ideal_error":
            body[name] = _rounded(ideal_error_overlay(scenario, result, idx))
        else:
            body[name] = _rounded(lyapunov_overlay(scenario, plant, result, idx))
    return body


def encode_response(body: dict[str, Any]) -> bytes:
    """JSON of a :func:`simulation_response` (arrays written by orjson as they are; NaN -> null)."""
    return orjson.dumps(body, option=orjson.OPT_SERIALIZE_NUMPY)


def simulation_task(payload: dict[str, Any]) -> bytes:
    """Worker task: ``{"scenario": document, "points": int, "fields": [names] or None, "engine": name}``
    -> the JSON bytes of :func:`simulation_response`, as the API sends them."""
    scenario = Scenario.model_validate(payload["scenario"])
    body = simulation_response(scenario, run_scenario(scenario), int(payload.get("points", 400)),
                               payload.get("fields"), payload.get("engine"))
    return encode_response(body)


def sweep_run_task(payload: dict[str, Any]) -> dict[str, Any]:
    """Worker task: ``{"scenario": document}`` -> status, message, t_stop and metrics of the run."""
    scenario = Scenario.model_validate(payload["scenario"])
    result = run_scenario(scenario)
    return {"status": result.status, "message": result.message,
            "t_stop": result.t_stop, "metrics": _finite(result.metrics())}
