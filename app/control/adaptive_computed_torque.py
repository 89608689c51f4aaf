"""Adaptive computed torque with the structure of Fig. 10.16 (Craig, Hsu and Sastry)."""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from app.control.adaptive_base import AdaptationParams, AdaptiveController
from app.control.base import gain_vector, servo_law
from app.control.gains import PositiveGain, ServoGains
from app.arms.base import InputError, SingularMassMatrix

__all__ = ["AdaptiveComputedTorqueParams", "AdaptiveComputedTorque"]


class AdaptiveComputedTorqueParams(ServoGains, AdaptationParams):
    """Servo gains per unit mass (``kp``/``kv`` or ``k_cl``), the error filter Psi, the acceleration filter."""

    gamma: PositiveGain = Field(
        0.1, description="adaptation gain, diagonal of Gamma: one number or one per parameter, > 0; W = M-hat^-1 Y "
                         "weighs small inertias heavily, so per-parameter gains are usually needed (default 0.1)")
    psi: PositiveGain = Field(5.0, description="Psi, diagonal [1/s], > 0 and < kv: E1 = E_dot + Psi E; with 0 < psi < kv "
                                               "the error system seen by the update is strictly positive real")
    accel_filter_hz: float = Field(30.0, gt=0, allow_inf_nan=False,
                                   description="corner of the first-order filter that differentiates qd to estimate "
                                               "qdd [Hz], > 0; higher = less lag, more noise")


class AdaptiveComputedTorque(AdaptiveController):
    """Computed torque with adapted parameters: tau = M-hat tau' + V-hat + G-hat = Y(q, qd, tau') theta-hat.

    tau' = qdd_d + Kv E_dot + Kp E (eq. 10.15). With the true parameters
    theta the closed loop is Edd + Kv E_dot + Kp E = M-hat^-1 Y(q, qd, qdd) (theta - theta-hat)
    (eq. 10.25 in regressor form), so the update
    theta-hat_dot = Gamma W^T E1 with W = M-hat^-1 Y(q, qd, qdd) and the
    filtered servo error E1 = E_dot + Psi E drives the parameter error out.

    The acceleration. This law needs the regressor at the *measured* qdd,
    which the controller is not given (the simulator passes q and qd only).
    We estimate it by a first-order "dirty derivative" of the measured qd,
    qdd-hat = w_f s / (s + w_f) qd with w_f = 2 pi ``accel_filter_hz``,
    discretised exactly for a held input. The estimate lags the true qdd by
    about 1/w_f, so the update sees a regression error of roughly
    qddd / w_f: small for smooth paths and w_f well above the path's
    bandwidth, but it leaves a small residual tracking error (the Slotine-Li
    law avoids the issue). M-hat is rebuilt from theta-hat every tick; the
    projection of the estimate onto physically consistent parameters keeps it
    positive definite (should a model family without that guarantee lose it,
    the law stops with an error).

    Signals: ``theta_hat``, ``qdd_hat``, ``E1``, ``tau_servo`` = tau', ``tau_model`` = V-hat + G-hat.
    """

    name = "adaptive_computed_torque"
    description = ("Adaptive computed torque (Fig. 10.16, Craig-Hsu-Sastry): tau = M-hat tau' + V-hat + G-hat, "
                   "theta-hat_dot = Gamma (M-hat^-1 Y)^T (E_dot + Psi E)")
    Params = AdaptiveComputedTorqueParams

    def _setup(self) -> None:
        super()._setup()
        self.kp, self.kv = self.params.servo_gains(self.n)
        self.psi = gain_vector(self.params.psi, self.n, "psi")
        if np.any(self.psi >= self.kv):
            raise InputError(f"psi must be below kv on every joint (0 < psi < kv keeps the error system strictly "
                             f"positive real), got psi = {self.psi.tolist()}, kv = {self.kv.tolist()}")
        self._alpha = 1.0 - math.exp(-2 * math.pi * self.params.accel_filter_hz * self.dt)

    def reset(self) -> None:
        super().reset()
        self._qd_filtered: np.ndarray | None = None

    def compute(self, t: float, q: np.ndarray, qd: np.ndarray,
                q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray) -> np.ndarray:
        reg = self.regressor
        e, ed = q_d - q, qd_d - qd
        tau_p = servo_law(qdd_d, e, ed, self.kp, self.kv)
        # qdd-hat = w_f (qd - z), z the low-passed qd: the dirty derivative of qd.
        if self._qd_filtered is None:
            self._qd_filtered = qd.copy()
        qdd_hat = (qd - self._qd_filtered) * (self._alpha / self.dt)
        self._qd_filtered = self._qd_filtered + self._alpha * (qd - self._qd_filtered)
        theta = self.theta_hat
        tau = reg(q, qd, tau_p) @ theta                       # M-hat tau' + V-hat + G-hat (+ F-hat)
        m_hat = reg.mass_matrix(q, theta)
        try:
            chol = np.linalg.cholesky(m_hat)
        except np.linalg.LinAlgError:
            raise SingularMassMatrix(f"{self.name}: the adapted M-hat is not positive definite at t = {t:.6g} s, "
                                     f"q = {np.round(q, 6).tolist()}, theta_hat = {np.round(theta, 6).tolist()}; "
                                     "lower gamma or bound the estimate with theta_min", q, qd) from None
        w = np.linalg.solve(chol.T, np.linalg.solve(chol, reg(q, qd, qdd_hat)))   # M-hat^-1 Y(q, qd, qdd-hat)
        e1 = ed + self.psi * e
        self._signals = {"theta_hat": theta.copy(), "qdd_hat": qdd_hat, "E1": e1, "tau_servo": tau_p,
                         "tau_model": tau - m_hat @ tau_p}
        self._adapt(self.gamma * (w.T @ e1))
        return tau
