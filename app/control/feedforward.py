"""Feedforward nonlinear control: the model outside the servo loop (Fig. 10.6)."""

from __future__ import annotations

import numpy as np
from pydantic import Field

from app.control.base import Controller, ControllerParams, DesiredTrajectory, gain_vector
from app.control.gains import NonNegativeGain, PositiveGain
from app.arms.base import InputError

__all__ = ["FeedforwardParams", "Feedforward"]


class FeedforwardParams(ControllerParams):
    """Gains of the inner servo loop; they act on the arm directly (no alpha = M-hat)."""

    kp: PositiveGain = Field(100.0, description="position gain, diagonal of K_p [N m/rad], > 0 (torque per radian, no mass scaling)")
    kv: NonNegativeGain = Field(20.0, description="velocity gain, diagonal of K_v [N m s/rad], >= 0 (no mass scaling)")
    table: bool = Field(False, description="read the model torques from a table precomputed by plan() along the desired path")


class Feedforward(Controller):
    """tau = M-hat(q_d) qdd_d + V-hat(q_d, qd_d) + G-hat(q_d) + F-hat(q_d, qd_d) + Kv E_dot + Kp E (Fig. 10.6).

    The model is evaluated on the desired path only, so it is not in the
    servo loop and can be computed ahead of time: with ``table=True``,
    :meth:`plan` fills a table of model torques at every servo tick and
    :meth:`compute` reads it out by tick index (found from ``t``), which gives
    the same torques as evaluating the model on line. Because the gains are
    not multiplied by M, the error equation is approximately
    Edd + M^-1 Kv E_dot + M^-1 Kp E = 0 (eq. 10.19): the closed-loop poles move
    with the configuration. The table survives :meth:`reset` (it belongs to
    the trajectory, not to the run).

    Signals: ``tau_model`` = the path torque, ``tau_servo`` = Kv E_dot + Kp E.
    """

    name = "feedforward"
    description = "Feedforward (Fig. 10.6): tau = inverse dynamics along the desired path + Kv E_dot + Kp E; error eq. 10.19"
    Params = FeedforwardParams

    def _setup(self) -> None:
        self.kp = gain_vector(self.params.kp, self.n, "kp")
        self.kv = gain_vector(self.params.kv, self.n, "kv", allow_zero=True)
        self._times: np.ndarray | None = None
        self._table: np.ndarray | None = None

    def plan(self, trajectory: DesiredTrajectory, times: np.ndarray) -> None:
        """Precompute the model torques at the servo tick ``times`` (with ``table=True``; else a no-op)."""
        if not self.params.table:
            return
        times = np.asarray(times, dtype=float)
        if times.ndim != 1 or times.size == 0 or not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
            raise InputError("times must be a non-empty, finite, strictly increasing 1-D array of tick times")
        if hasattr(trajectory, "evaluate_many"):  # the vectorised form the simulator also uses
            path = zip(*(np.asarray(a, dtype=float).reshape(times.size, self.n) for a in trajectory.evaluate_many(times)))
        else:
            path = (trajectory.evaluate(t) for t in times)
        self._times = times
        self._table = np.array([self.model_torque(*row) for row in path])

    def model_torque(self, q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray) -> np.ndarray:
        """The model-based portion: the inverse dynamics of the estimate along the path (eq. 10.12)."""
        return self.model.inverse_dynamics(q_d, qd_d, qdd_d)

    def _lookup(self, t: float) -> np.ndarray:
        if self._table is None:
            raise RuntimeError("feedforward with table=True needs plan(trajectory, times) before compute()")
        tol = 1e-6 * self.dt  # tick times computed two ways differ by rounding only
        k = int(np.searchsorted(self._times, t - tol))
        if k >= self._times.size or abs(self._times[k] - t) > tol:
            raise RuntimeError(f"feedforward table: t = {t!r} is not one of the planned tick times "
                               f"[{self._times[0]!r} .. {self._times[-1]!r}]")
        return self._table[k]

    def compute(self, t: float, q: np.ndarray, qd: np.ndarray,
                q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray) -> np.ndarray:
        tau_model = self._lookup(t) if self.params.table else self.model_torque(q_d, qd_d, qdd_d)
        tau_servo = self.kv * (qd_d - qd) + self.kp * (q_d - q)
        self._signals = {"tau_model": tau_model, "tau_servo": tau_servo}
        return tau_model + tau_servo
