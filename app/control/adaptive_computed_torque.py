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
    """Servo gains per unit mass (``kp``/``kv`` or ``k_cl``), the error filter Psi, the acceleration filter,
    the relative adaptation gain and the margin of the projection."""

    gamma: PositiveGain = Field(
        0.1, description="relative adaptation gain [s^2/rad^2], one number or one per parameter, > 0: "
                         "Gamma = diag(gamma sigma^2), sigma the parameters' magnitudes in the model estimate, so "
                         "every parameter adapts at the same relative rate on any plant (default 0.1)")
    psi: PositiveGain = Field(5.0, description="Psi, diagonal [1/s], > 0 and < kv: E1 = E_dot + Psi E; with 0 < psi < kv "
                                               "the error system seen by the update is strictly positive real")
    accel_filter_hz: float = Field(30.0, gt=0, allow_inf_nan=False,
                                   description="corner of the first-order filter that differentiates qd to estimate "
                                               "qdd [Hz], > 0; higher = less lag, more noise")
    margin: float = Field(0.25, ge=0, lt=1, allow_inf_nan=False,
                          description="the estimate's masses and inertias are kept between margin and 1 / margin "
                                      "times the model estimate's, so M-hat stays positive definite with a bounded "
                                      "inverse; 0 = physical consistency only (default 0.25)")


class AdaptiveComputedTorque(AdaptiveController):
    """Computed torque with adapted parameters: tau = M-hat tau' + V-hat + G-hat = Y(q, qd, tau') theta-hat.

    tau' = qdd_d + Kv E_dot + Kp E (eq. 10.15). With the true parameters
    theta the closed loop is Edd + Kv E_dot + Kp E = M-hat^-1 Y(q, qd, qdd) (theta - theta-hat)
    (eq. 10.25 in regressor form), so the update theta-hat_dot = Gamma W^T E1,
    W = M-hat^-1 Y(q, qd, qdd), with the filtered servo error E1 = E_dot + Psi E
    (strictly positive real for 0 < psi < kv) drives the parameter error out
    [20, 21] -- a proof that needs M-hat^-1 bounded.

    Why the bare law diverged (three-link arm, unknown 1 kg payload).
    (1) Gain scale. Parameter p's loop gain is Gamma_p |W_p|^2, and |W_p| ~
    (the acceleration it accounts for) / theta_p: one Gamma for parameters
    from 7.9 kg to 0.1 kg m^2 gave the s and I loops 60-250x the masses'
    (path means 6, 19, 1070, 1630 s^-2 at Gamma = 0.1; peaks 9100). So fast
    a loop outruns the 500 Hz update (it diverges with the true qdd too) and
    at finer periods the qdd estimate's lag turns its ringing into drift;
    either way theta-hat slid to the consistency boundary I mu = s^2, where
    M-hat^-1, so W, blow up. Hence Gamma = diag(gamma sigma^2), sigma =
    ``regressor.scale()`` the estimate's parameter magnitudes: relative
    errors adapt alike and gamma means the same on any plant. (2) Start-up
    transients: a servo error from the initial state drives theta-hat before
    any parameter error does (V = x^T P x + theta~^T Gamma^-1 theta~ bounds,
    not prevents, the excursion; the former tests' gains, 0.9 relative on
    mu, took mu to 0 in 8 ms from rest). The projection keeps the masses and
    link 3's centroidal inertia >= ``margin``, its inertia <= 1 / ``margin``,
    times the model's (:meth:`~app.dynamics.regressors.Regressor.project`), so
    M-hat^-1 stays bounded, as the proof assumes.

    The acceleration: not measured, it is the dirty derivative of qd,
    qdd-hat = w_f s / (s + w_f) qd, w_f = 2 pi ``accel_filter_hz``, discretised
    exactly for a held input. Its lag ~1/w_f biases the regression by about
    qddd / w_f: a small residual (the Slotine-Li law needs no qdd).

    Signals: ``theta_hat``, ``qdd_hat``, ``E1``, ``tau_servo`` = tau', ``tau_model`` = V-hat + G-hat.
    """

    name = "adaptive_computed_torque"
    description = ("Adaptive computed torque (Fig. 10.16, Craig-Hsu-Sastry): tau = M-hat tau' + V-hat + G-hat, "
                   "theta-hat_dot = Gamma (M-hat^-1 Y)^T (E_dot + Psi E)")
    Params = AdaptiveComputedTorqueParams

    def _setup(self) -> None:
        super()._setup()
        self.gamma = self.gamma * self.regressor.scale() ** 2      # Gamma = diag(gamma sigma^2), in theta's units
        self._margin = self.params.margin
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
                                     "lower gamma or raise margin", q, qd) from None
        w = np.linalg.solve(chol.T, np.linalg.solve(chol, reg(q, qd, qdd_hat)))   # M-hat^-1 Y(q, qd, qdd-hat)
        e1 = ed + self.psi * e
        self._signals = {"theta_hat": theta.copy(), "qdd_hat": qdd_hat, "E1": e1, "tau_servo": tau_p,
                         "tau_model": tau - m_hat @ tau_p}
        self._adapt(self.gamma * (w.T @ e1))
        return tau
