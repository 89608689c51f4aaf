"""Summary metrics of a run's servo error E = q_d - q (eq. 10.16).

All values are plain Python numbers or lists (JSON-ready); a metric that is
undefined for a joint (e.g. overshoot when the initial error is zero) is None.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["error_metrics", "overshoot", "settling_time"]

_TINY = 1e-9


def overshoot(error: np.ndarray) -> list[float | None]:
    """Per joint: how far the error goes past zero, as a fraction of the initial error.

    For a step or an initial offset e0, a critically damped or overdamped
    response never changes sign, so the overshoot is 0; an underdamped one
    crosses zero and the largest excursion on the other side divided by
    |e0| is returned. None where |e0| is negligible.
    """
    e0 = error[0]
    out: list[float | None] = []
    for j in range(error.shape[1]):
        if abs(e0[j]) < _TINY:
            out.append(None)
            continue
        past = -error[:, j] * np.sign(e0[j])
        out.append(float(max(0.0, past.max()) / abs(e0[j])))
    return out


def settling_time(t: np.ndarray, error: np.ndarray, fraction: float = 0.02,
                  floor: float = 1e-6) -> list[float | None]:
    """Per joint: the first time after which |e| stays within ``fraction`` of its peak.

    The band is ``max(fraction * max|e|, floor)``; None if the error never
    settles within the run (it is outside the band at the last sample).
    """
    out: list[float | None] = []
    for j in range(error.shape[1]):
        e = np.abs(error[:, j])
        band = max(fraction * float(e.max()), floor)
        outside = np.flatnonzero(e > band)
        if outside.size == 0:
            out.append(0.0)
        elif outside[-1] == len(e) - 1:
            out.append(None)
        else:
            out.append(float(t[outside[-1] + 1]))
    return out


def error_metrics(t: np.ndarray, error: np.ndarray, tau: np.ndarray | None = None,
                  settle_fraction: float = 0.02, final_window: float = 0.05) -> dict[str, Any]:
    """RMS and maximum error, overshoot, settling time and steady-state error.

    Parameters
    ----------
    t, error
        Tick times and the error, shape (N, n).
    tau
        The torques actually applied (one row per interval, so without the
        held last row of a completed run: ``SimResult.tau_applied``), for the
        peak torque. Its length may be one less than ``t``.
    final_window
        The steady-state error is the mean error over this final fraction of
        the run (robust to sensor noise), per joint.
    """
    if len(t) == 0:
        return {"samples": 0}
    n_final = max(1, int(np.ceil(final_window * len(t))))
    rms = np.sqrt(np.mean(error**2, axis=0))
    out: dict[str, Any] = {
        "samples": int(len(t)),
        "rms_error": rms.tolist(),
        "rms_error_total": float(np.sqrt(np.mean(np.sum(error**2, axis=1)))),
        "max_abs_error": np.max(np.abs(error), axis=0).tolist(),
        "final_error": error[-1].tolist(),
        "steady_state_error": np.mean(error[-n_final:], axis=0).tolist(),
        "overshoot": overshoot(error),
        "settling_time": settling_time(t, error, settle_fraction),
    }
    if tau is not None and len(tau):
        out["max_abs_torque"] = np.max(np.abs(tau), axis=0).tolist()
    return out
