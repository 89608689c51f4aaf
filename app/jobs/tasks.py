"""Tasks run in the worker processes: one simulation, as the API serves it or as a sweep stores it.

A task is a top-level function of one JSON-like payload (so it pickles and
can be named ``"app.jobs.tasks:simulation_task"``); everything here calls
into the simulation library, nothing does physics of its own.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from app.analysis.error_dynamics import damping_regime, ideal_error_response
from app.analysis.lyapunov import pd_gravity_lyapunov, pd_gravity_vdot
from app.control.base import gain_vector
from app.control.gains import ServoGains
from app.arms.base import Arm, Model
from app.sim.results import result_to_dict
from app.sim.scenario import Scenario, run_scenario
from app.sim.simulator import SimResult

__all__ = ["simulation_task", "sweep_run_task", "simulation_response", "frames", "ideal_error_overlay",
           "lyapunov_overlay", "FRAME_RATE", "SIGNIFICANT_DIGITS"]

#: Most animation frames per second of simulated time.
FRAME_RATE = 60.0
#: Significant digits of the time series in a response (metrics keep full precision).
SIGNIFICANT_DIGITS = 6

SIMULATION_TASK = "app.jobs.tasks:simulation_task"
SWEEP_RUN_TASK = "app.jobs.tasks:sweep_run_task"


def _round(x: Any, digits: int = SIGNIFICANT_DIGITS) -> Any:
    """Round floats to ``digits`` significant digits (JSON size); non-finite -> None."""
    if isinstance(x, float):
        if not math.isfinite(x):
            return None
        return float(f"{x:.{digits}g}")
    if isinstance(x, list):
        return [_round(v, digits) for v in x]
    if isinstance(x, dict):
        return {k: _round(v, digits) for k, v in x.items()}
    return x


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
    """Frames for a 3-D view, at most ``rate`` per second of simulated time.

    For an :class:`~app.arms.base.Arm`: the points of the drawn chain
    (base, joints, tool) from ``joint_positions`` per frame; for any other
    model: the coordinate values q per frame.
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
        positions = [np.asarray(plant.joint_positions(result.q[i])).tolist() for i in idx]
    else:
        kind = "coordinates"
        positions = result.q[idx].tolist()
    return {"kind": kind, "fps": fps, "t": result.t[idx].tolist(), "positions": positions}


def ideal_error_overlay(scenario: Scenario, result: SimResult, idx: np.ndarray) -> dict[str, Any] | None:
    """The error of eq. 10.17 from the run's initial error, for laws with unit-mass servo gains.

    Only the partitioned family (computed torque and its variants, whose
    parameters are :class:`~app.control.gains.ServoGains`) makes the closed
    loop edd + Kv ed + Kp e = 0; other laws get None.
    """
    from app.control import CONTROLLERS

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


def lyapunov_overlay(scenario: Scenario, plant: Model, result: SimResult, idx: np.ndarray) -> dict[str, Any] | None:
    """v(t) of eq. 10.47 and vdot of eq. 10.48 along the run, for the PD + gravity regulator."""
    if scenario.controller.name != "pd_gravity" or len(result.t) == 0:
        return None
    from app.control import CONTROLLERS

    p = CONTROLLERS.get("pd_gravity").Params(**scenario.controller.params)
    n = plant.n
    kp, kd = gain_vector(p.kp, n, "kp"), gain_vector(p.kd, n, "kd", allow_zero=True)
    try:
        v = pd_gravity_lyapunov(plant, result.q[idx], result.qd[idx], result.q_d[idx], kp)
    except (ValueError, np.linalg.LinAlgError):
        return None  # the plant left its domain at the end of the run
    return {"v": v.tolist(), "vdot": pd_gravity_vdot(result.qd[idx], kd).tolist()}


def simulation_response(scenario: Scenario, result: SimResult, points: int) -> dict[str, Any]:
    """The API's view of a run: decimated series, full-rate metrics, frames and overlays."""
    plant = scenario.model.build()
    idx = _decimation(len(result.t), points)
    data = result_to_dict(result, max_points=points)
    metrics = _finite(data.pop("metrics"))
    data = _round(data)
    data["metrics"] = metrics
    data["points"] = len(data["t"])
    data["model"] = {"name": plant.name, "n": plant.n, "coordinate_names": list(plant.coordinate_names),
                     "angular": plant.angular}
    data["frames"] = _round(frames(plant, result))
    data["ideal_error"] = _round(ideal_error_overlay(scenario, result, idx))
    data["lyapunov"] = _round(lyapunov_overlay(scenario, plant, result, idx))
    return data


def simulation_task(payload: dict[str, Any]) -> dict[str, Any]:
    """Worker task: ``{"scenario": document, "points": int}`` -> :func:`simulation_response`."""
    scenario = Scenario.model_validate(payload["scenario"])
    return simulation_response(scenario, run_scenario(scenario), int(payload.get("points", 400)))


def sweep_run_task(payload: dict[str, Any]) -> dict[str, Any]:
    """Worker task: ``{"scenario": document}`` -> status, message, t_stop and metrics of the run."""
    scenario = Scenario.model_validate(payload["scenario"])
    result = run_scenario(scenario)
    return {"status": result.status, "message": result.message,
            "t_stop": result.t_stop, "metrics": _finite(result.metrics())}
