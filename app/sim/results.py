"""Turning a :class:`~app.sim.simulator.SimResult` into plain JSON-ready data."""

from __future__ import annotations

from typing import Any

import numpy as np

from app.sim.simulator import SimResult

__all__ = ["result_to_dict"]


def _rows(a: np.ndarray, idx: np.ndarray | slice) -> list:
    return np.asarray(a)[idx].tolist()


def result_to_dict(result: SimResult, max_points: int | None = None) -> dict[str, Any]:
    """The run's time series and metrics as lists of floats.

    Every series has one row per tick, ``tau`` included: ``tau[k]`` is held
    over [t_k, t_k+1), and the last row of a completed run repeats the
    torque held over the last interval (no torque starts at t = duration;
    see :class:`~app.sim.simulator.SimResult`), so a step or line plot of it
    ends flat. The torque metrics leave that row out.

    Parameters
    ----------
    max_points
        Decimate the series to at most this many samples (the first and last
        always kept); the metrics are always computed at the full rate.
    """
    n = len(result.t)
    if max_points is not None and n > max_points >= 2:
        idx = np.unique(np.linspace(0, n - 1, max_points).round().astype(int))
    else:
        idx = slice(None)
    return {
        "status": result.status,
        "message": result.message,
        "t_stop": result.t_stop,
        "servo_rate": result.servo_rate,
        "t": _rows(result.t, idx),
        "q": _rows(result.q, idx),
        "qd": _rows(result.qd, idx),
        "qdd": _rows(result.qdd, idx),
        "tau": _rows(result.tau, idx),
        "q_d": _rows(result.q_d, idx),
        "qd_d": _rows(result.qd_d, idx),
        "error": _rows(result.error, idx),
        "signals": {k: _rows(v, idx) for k, v in result.signals.items()},
        "metrics": result.metrics(),
    }
