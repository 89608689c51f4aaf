"""Turning a :class:`~app.sim.simulator.SimResult` into plain JSON-ready data."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from app.sim.simulator import SimResult

__all__ = ["result_to_dict", "round_significant", "round_scalar"]

#: 10**0 .. 10**22: every power of ten that a double holds exactly.
_POW10 = np.array([float(f"1e{i}") for i in range(23)])


def round_scalar(x: Any, digits: int) -> Any:
    """A float to ``digits`` significant digits as ``float(f"{x:.{digits}g}")``; non-finite -> None; other types as given."""
    if isinstance(x, float):
        return float(f"{x:.{digits}g}") if math.isfinite(x) else None
    return x


def round_significant(a: Any, digits: int) -> np.ndarray:
    """Every element of ``a`` rounded to ``digits`` significant digits, as one array operation.

    The result equals ``float(f"{x:.{digits}g}")`` element by element (the
    correctly rounded decimal, ties to even), bit for bit, signed zeros
    included; non-finite elements become NaN. Each element is scaled by an
    exact power of ten to ``digits`` integer digits, rounded to an integer
    and scaled back by one correctly rounded division (or multiplication),
    which gives the double nearest to that decimal. The scaling itself
    rounds once (by under 1e-10 of a unit for 6 digits), so the rare
    elements where that could decide the digit (scaled value within 1e-6 of
    a half; wider above 9 digits), where the exponent could come out one
    off (log10 within 1e-9 of an integer), or beyond the exact powers of ten
    (below about 1e-17 or above 1e27 for 6 digits) are formatted one by one.
    """
    x = np.asarray(a, dtype=np.float64)
    out = x.copy()
    flat, src = out.reshape(-1), x.reshape(-1)
    finite = np.isfinite(src)
    if not finite.all():
        flat[~finite] = np.nan
    nonzero = finite & (src != 0.0)  # zeros (of either sign) stay as they are
    v = src[nonzero]
    if v.size == 0:
        return out
    lg = np.log10(np.abs(v))
    k = (digits - 1) - np.floor(lg).astype(np.int64)  # decimal places that leave `digits` integer digits
    exact = (np.abs(lg - np.rint(lg)) > 1e-9) & (np.abs(k) <= 22)
    kk = np.clip(k, -22, 22)
    p = _POW10[np.abs(kk)]
    up = kk >= 0
    y = np.empty_like(v)
    np.multiply(v, p, out=y, where=up)
    np.divide(v, p, out=y, where=~up)
    r = np.rint(y)
    res = np.empty_like(v)
    np.divide(r, p, out=res, where=up)
    np.multiply(r, p, out=res, where=~up)
    # |y| < 10**digits, so the product's rounding error is under 10**digits * 1.2e-16 (6e-11 for 6 digits)
    exact &= np.abs(np.abs(y - np.trunc(y)) - 0.5) > max(1e-6, 10.0**digits * 1e-15)
    slow = np.flatnonzero(~exact)
    if slow.size:
        res[slow] = [float(f"{x:.{digits}g}") for x in v[slow].tolist()]
    flat[nonzero] = res
    return out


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
