"""Shared parts of the adaptive laws of Section 10.9 (Fig. 10.16).

An adaptive law carries an estimate theta-hat of the lumped parameters of
:mod:`app.dynamics.regressors` (tau = Y theta; for models without a
closed-form regressor, scale factors on the model's own M, V, G), starts it from the
controller's model estimate (the scenario's ``model_estimate``), and updates
it once per servo tick by explicit Euler integration of its adaptation law,
keeping it physically consistent
(:meth:`app.dynamics.regressors.Regressor.project`: positive masses, a link
inertia no smaller than its first moment allows; a law may ask for a margin
from that boundary, ``_margin``) so that M-hat(q) is positive definite at
every q. The projection is inactive while the estimate stays inside, which
is when the laws' Lyapunov arguments apply unchanged.
The estimate in use at each tick is recorded as the signal ``theta_hat`` so
its convergence can be watched; :meth:`AdaptiveController.theta_names`
names its entries.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from pydantic import Field

from app.control.base import Controller, ControllerParams
from app.control.gains import PositiveGain
from app.arms.base import InputError
from app.dynamics.regressors import regressor_for

__all__ = ["AdaptationParams", "AdaptiveController"]


class AdaptationParams(ControllerParams):
    """Adaptation gain, friction adaptation and optional bounds on the estimate."""

    gamma: PositiveGain = Field(
        1.0, description="adaptation gain, diagonal of Gamma: one number or one per parameter, > 0 [units of "
                         "theta^2 per (N m rad s) -- a larger gain adapts faster but rings more]")
    friction: bool = Field(False, description="also adapt the joints' viscous friction coefficients")
    theta_min: Optional[list[float]] = Field(
        None, description="lower bounds on the estimate, one per parameter (projection by clipping); "
                          "e.g. small positive masses keep M-hat positive definite")
    theta_max: Optional[list[float]] = Field(None, description="upper bounds on the estimate, one per parameter")


class AdaptiveController(Controller):
    """Base of the adaptive laws: the regressor, theta-hat, the gain and the bounds."""

    def _setup(self) -> None:
        self.regressor = regressor_for(self.model, friction=self.params.friction)
        p = self.regressor.n_params
        gamma = np.asarray(self.params.gamma, dtype=float)
        if gamma.ndim == 0:
            gamma = np.full(p, float(gamma))
        if gamma.shape != (p,):
            raise InputError(f"gamma must be one number or {p} values (one per parameter "
                             f"{', '.join(self.regressor.param_names)}), got {gamma.size}")
        self.gamma = gamma
        self._margin = 0.0          # fraction of the model's masses / inertia the projection keeps (subclasses)
        self.theta0 = self.regressor.theta()
        self._lo = self._bound(self.params.theta_min, "theta_min", -np.inf)
        self._hi = self._bound(self.params.theta_max, "theta_max", np.inf)
        if np.any(self._lo > self._hi):
            raise InputError("theta_min must not exceed theta_max")

    def _bound(self, value: Optional[list[float]], name: str, default: float) -> np.ndarray:
        p = self.regressor.n_params
        if value is None:
            return np.full(p, default)
        if len(value) != p:
            names = ", ".join(self.regressor.param_names)
            raise InputError(f"{name} must have {p} values (one per parameter {names}), got {len(value)}")
        return np.array(value, dtype=float)

    def reset(self) -> None:
        super().reset()
        self.theta_hat = self.regressor.project(np.clip(self.theta0.copy(), self._lo, self._hi), self._margin)

    def theta_names(self) -> tuple[str, ...]:
        """Names of the entries of ``theta_hat`` (see :mod:`app.dynamics.regressors`)."""
        return self.regressor.param_names

    def _adapt(self, rate: np.ndarray) -> None:
        """theta-hat += dt * rate (explicit Euler at the servo rate), clipped to the bounds and projected
        into the physically consistent set of the regressor (so M-hat(q) stays positive definite)."""
        self.theta_hat = self.regressor.project(np.clip(self.theta_hat + self.dt * rate, self._lo, self._hi),
                                                self._margin)
