"""Gain fields shared by the control laws' parameter models.

The servo law of eq. 10.15 works on a unit mass, so in the laws that put
alpha = M-hat in front of it (computed torque and its variants) the gains are
"per unit mass": Kp in 1/s^2 and Kv in 1/s, and one closed-loop stiffness
k_CL fixes both for critical damping (kp = k_CL, kv = 2 sqrt(k_CL), eq. 10.18).
The error-driven laws (PID, PD + gravity, feedforward) multiply errors by the
gains directly, so there the gains are torques per radian (per metre for
prismatic coordinates) and per radian per second.
"""

from __future__ import annotations

from typing import Annotated, Optional

import numpy as np
from pydantic import AfterValidator, Field, model_validator

from app.control.base import ControllerParams, Gain, critically_damped_gains, gain_vector

__all__ = ["PositiveGain", "NonNegativeGain", "ServoGains", "check_gain"]


def check_gain(value: Gain, allow_zero: bool) -> Gain:
    """Pydantic after-validator: every entry finite and > 0 (or >= 0)."""
    v = np.atleast_1d(np.asarray(value, dtype=float))
    if v.size == 0 or not np.all(np.isfinite(v)):
        raise ValueError(f"must be a finite number or a non-empty list of finite numbers, got {value!r}")
    if np.any(v < 0) or (not allow_zero and np.any(v == 0)):
        raise ValueError(f"must be {'>= 0' if allow_zero else '> 0'} on every joint, got {value!r}")
    return value


#: A gain that must be > 0 on every joint (a stiffness such as Kp).
PositiveGain = Annotated[Gain, AfterValidator(lambda v: check_gain(v, allow_zero=False))]
#: A gain that may be 0 on some joints (damping or integral gains: zero is
#: allowed so that an undamped or purely PD loop can be shown).
NonNegativeGain = Annotated[Gain, AfterValidator(lambda v: check_gain(v, allow_zero=True))]

_DEFAULT_KP = 100.0
_DEFAULT_KV = 20.0  # 2 sqrt(100): critically damped with the default kp (eq. 10.18)


class ServoGains(ControllerParams):
    """Gains of the unit-mass servo law tau' = qdd_d + Kv E_dot + Kp E (eq. 10.15).

    Give either ``kp``/``kv`` (each defaults to the critically damped pair
    100 / 20 when omitted) or ``k_cl`` alone, never both ways.
    """

    kp: Optional[PositiveGain] = Field(
        None, description="position gain, diagonal of K_p [1/s^2], > 0; default 100 (unused with k_cl)")
    kv: Optional[NonNegativeGain] = Field(
        None, description="velocity gain, diagonal of K_v [1/s], >= 0; default 20 (unused with k_cl)")
    k_cl: Optional[PositiveGain] = Field(
        None, title="k_CL", description="closed-loop stiffness k_CL [1/s^2], > 0: sets kp = k_CL, kv = 2 sqrt(k_CL) "
                          "(critical damping, eq. 10.18); give it instead of kp and kv")

    @model_validator(mode="after")
    def _one_way_of_giving_gains(self) -> "ServoGains":
        if self.k_cl is not None and (self.kp is not None or self.kv is not None):
            given = [name for name in ("kp", "kv") if getattr(self, name) is not None]
            raise ValueError(f"give either k_cl or kp/kv, not both: k_cl was given together with {', '.join(given)}")
        return self

    def servo_gains(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The diagonals of K_p and K_v for ``n`` joints."""
        if self.k_cl is not None:
            return critically_damped_gains(gain_vector(self.k_cl, n, "k_cl"))
        kp = gain_vector(_DEFAULT_KP if self.kp is None else self.kp, n, "kp")
        kv = gain_vector(_DEFAULT_KV if self.kv is None else self.kv, n, "kv", allow_zero=True)
        return kp, kv
