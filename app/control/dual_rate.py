"""Dual-rate computed torque: slow model update, fast servo (Fig. 10.7)."""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from app.control.computed_torque import ComputedTorque
from app.control.gains import ServoGains
from app.arms.base import InputError

__all__ = ["DualRateParams", "DualRateComputedTorque"]


class DualRateParams(ServoGains):
    """Servo gains (``kp``/``kv`` or ``k_cl``) and the background model rate."""

    model_rate: float = Field(60.0, gt=0, allow_inf_nan=False,
                              description="rate of the background update of M, B, C, G [Hz], > 0 and <= the servo rate 1/dt")


class DualRateComputedTorque(ComputedTorque):
    """Computed torque with the dynamics in configuration-space form, updated slowly (Fig. 10.7).

    tau = M(q) tau' + B(q)[qd qd] + C(q)[qd^2] + G(q) + F-hat(q, qd), with
    tau' of eq. 10.15. M, B, C and G depend on position only, so a background
    process recomputes them at ``model_rate`` (the book's example: 60 Hz
    against a 250 Hz servo) and the servo uses the held values with the
    current qd in between. [qd qd] holds qd_i qd_j for i < j in lexicographic
    order, [qd^2] the squares. Friction depends on velocity, so it cannot be
    held like the configuration-space terms: it is evaluated at the servo rate.

    Timing is by tick counting (one compute() call per servo tick, tick 0
    first after reset), never by comparing float times. With
    r = servo rate / model rate, the m-th update happens at the first tick
    k >= m r, i.e. the background clock is absolute: for a non-integer r
    (250 / 60 = 4.17) the hold alternates between floor(r) and ceil(r) ticks
    so that on average exactly ``model_rate`` updates per second are made.

    Signals: ``tau_servo``, ``tau_model`` (the held-model beta) and
    ``model_age`` (seconds since the values in use were computed).
    """

    name = "dual_rate_computed_torque"
    description = "Dual-rate computed torque (Fig. 10.7): M, B, C, G of the configuration-space form updated at model_rate, servo at 1/dt"
    Params = DualRateParams

    def _setup(self) -> None:
        super()._setup()
        servo_rate = 1.0 / self.dt
        if self.params.model_rate > servo_rate * (1 + 1e-9):
            raise InputError(f"model_rate must be <= the servo rate 1/dt = {servo_rate:g} Hz, "
                             f"got {self.params.model_rate:g} Hz")
        self._ratio = max(1.0, servo_rate / self.params.model_rate)  # servo ticks per model update
        self._iu, self._ju = np.triu_indices(self.n, 1)  # pairs i < j, lexicographic as in B(q)

    def reset(self) -> None:
        super().reset()
        self._tick = 0
        self._updates = 0  # background updates done so far
        self._next_tick = 0  # tick of the next update; the first tick always updates
        self._last_tick = 0
        self._held: tuple[np.ndarray, ...] | None = None

    def _update_model(self, q: np.ndarray, qd: np.ndarray) -> None:
        b, c = self.model.configuration_space_terms(q)
        # qd is passed only for the interface; a manipulator's M depends on q alone
        self._held = (self.model.mass_matrix(q, qd), b, c, self.model.gravity(q))
        self._last_tick = self._tick
        self._updates += 1
        # -1e-6 tick: absorbs rounding in m * r so that an integer ratio never slips one tick late
        self._next_tick = math.ceil(self._updates * self._ratio - 1e-6)

    def alpha_beta(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m, b, c, g = self._held
        beta = b @ (qd[self._iu] * qd[self._ju]) + c @ (qd * qd) + g + self.model.friction(q, qd)
        return m, beta

    def compute(self, t: float, q: np.ndarray, qd: np.ndarray,
                q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray) -> np.ndarray:
        if self._tick >= self._next_tick:
            self._update_model(q, qd)
        tau = super().compute(t, q, qd, q_d, qd_d, qdd_d)
        self._signals["model_age"] = np.array([(self._tick - self._last_tick) * self.dt])
        self._tick += 1
        return tau
