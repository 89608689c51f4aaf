"""The ideal error response of eq. 10.18 (app.analysis.error_dynamics), used for the API's overlay."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from app.analysis.error_dynamics import damping_regime, ideal_error_response
from app.arms.base import InputError


def _reference(t, e0, ed0, kp, kv):
    # The same linear system through the matrix exponential of [[0, 1], [-kp, -kv]].
    a = np.array([[0.0, 1.0], [-kp, -kv]])
    return np.array([expm(a * ti) @ [e0, ed0] for ti in t])


@pytest.mark.parametrize("kp,kv,regime", [
    (100.0, 20.0, "critically_damped"),   # kv = 2 sqrt(kp): the book's choice (eq. 10.18, k_CL = 100)
    (100.0, 5.0, "underdamped"),
    (100.0, 0.0, "underdamped"),          # undamped: a pure oscillation at sqrt(kp)
    (100.0, 60.0, "overdamped"),
    (100.0, 20.0 + 1e-7, "overdamped"),   # within 1e-8 of critical: no cancellation in the formula
    (1e4, 1e3, "overdamped"),             # widely spread poles, exp(-(a - b) t) and exp(-(a + b) t)
])
def test_matches_the_matrix_exponential(kp, kv, regime):
    t = np.linspace(0.0, 2.0, 201)
    e, ed = ideal_error_response(t, [0.4], [-1.3], kp, kv)
    ref = _reference(t, 0.4, -1.3, kp, kv)
    # Both are closed forms in double precision; 1e-10 absolute is far above their rounding
    # (|e| <= ~0.5 here) and far below any modelling difference.
    assert np.allclose(e[:, 0], ref[:, 0], atol=1e-10, rtol=0)
    assert np.allclose(ed[:, 0], ref[:, 1], atol=1e-9 * max(1.0, np.sqrt(kp)), rtol=0)
    assert damping_regime(kp, kv) == regime or abs(kv - 2 * np.sqrt(kp)) < 1e-6


def test_initial_conditions_and_per_joint_gains():
    t = np.array([0.0, 0.1])
    e, ed = ideal_error_response(t, [0.3, -0.5, 0.4], [1.0, 0.0, -2.0], [100, 25, 400], [20, 10, 40])
    assert np.allclose(e[0], [0.3, -0.5, 0.4]) and np.allclose(ed[0], [1.0, 0.0, -2.0])
    # Critically damped joint 2 (kp = 25, kv = 10): e = (e0 + (ed0 + 5 e0) t) exp(-5 t).
    assert e[1, 1] == pytest.approx((-0.5 + (-2.5) * 0.1) * np.exp(-0.5), rel=1e-12)


def test_long_horizon_overdamped_does_not_overflow():
    t = np.array([0.0, 50.0, 500.0])
    e, ed = ideal_error_response(t, [1.0], [0.0], 1.0, 1e4)  # slow pole ~ -1e-4: cosh(b t) alone overflows
    assert np.all(np.isfinite(e)) and 0 < e[-1, 0] < 1


def test_rejects_bad_input():
    with pytest.raises(InputError, match="kp must be > 0"):
        ideal_error_response([0, 1], [1], [0], 0.0, 1.0)
    with pytest.raises(InputError, match="kv must be >= 0"):
        ideal_error_response([0, 1], [1], [0], 1.0, -1.0)
    with pytest.raises(InputError, match="ed0 must be"):
        ideal_error_response([0, 1], [1, 2], [0, 0, 0], 1.0, 1.0)
    with pytest.raises(InputError, match="finite"):
        ideal_error_response([0, np.nan], [1], [0], 1.0, 1.0)
