"""The controller interface: one call per servo tick.

A controller is built from the controller's *model estimate* (a plant model
of :mod:`app.dynamics` with the parameters the controller believes: M-hat,
V-hat, G-hat, F-hat of eq. 10.24), its typed parameters and the servo period.
At each tick the simulator calls::

    tau = controller(t, q, qd, q_d, qd_d, qdd_d)

with the *measured* state and the desired trajectory at that tick, and holds
the returned torque until the next tick (Section 10.5).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar, Mapping, Protocol, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from app.arms.base import InputError, Model, as_vector

__all__ = [
    "ControllerParams",
    "Controller",
    "DesiredTrajectory",
    "Gain",
    "gain_vector",
    "critically_damped_gains",
    "servo_law",
]

#: A gain given as one number (the same on every joint) or a list (the
#: diagonal of K). Gains must be finite; sign rules are checked per law.
Gain = Union[float, list[float]]


class DesiredTrajectory(Protocol):
    """What a controller may ask of a trajectory before the run (see ``plan``)."""

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_d, qd_d, qdd_d) at time t."""
        ...


class ControllerParams(BaseModel):
    """Base of every controller's parameters: frozen, unknown keys rejected."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


def gain_vector(value: Gain, n: int, name: str, *, positive: bool = True, allow_zero: bool = False) -> np.ndarray:
    """Expand a scalar or list gain into the diagonal of an n x n gain matrix.

    Raises
    ------
    InputError
        On a wrong length, a non-finite entry or a sign that the law forbids.
    """
    v = np.asarray(value, dtype=float)
    if v.ndim == 0:
        v = np.full(n, float(v))
    v = as_vector(v, n, name)
    if positive:
        bad = v < 0 if allow_zero else v <= 0
        if np.any(bad):
            rule = ">= 0" if allow_zero else "> 0"
            raise InputError(f"{name} must be {rule} on every joint, got {v.tolist()}")
    return v


def critically_damped_gains(k_cl: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Servo gains for a unit mass with closed-loop stiffness k_CL, critically damped.

    The error equation edd + kv ed + kp e = 0 (eq. 10.18) has a double pole at
    -sqrt(k_CL) when kp = k_CL and kv = 2 sqrt(k_CL).
    """
    kp = np.asarray(k_cl, dtype=float)
    if np.any(kp <= 0) or not np.all(np.isfinite(kp)):
        raise InputError(f"k_CL must be finite and > 0, got {kp.tolist()}")
    return kp, 2.0 * np.sqrt(kp)


def servo_law(qdd_d: np.ndarray, e: np.ndarray, e_dot: np.ndarray, kp: np.ndarray, kv: np.ndarray) -> np.ndarray:
    """The servo portion tau' = qdd_d + Kv e_dot + Kp e (eqs. 10.10, 10.15), diagonal gains."""
    return qdd_d + kv * e_dot + kp * e


class Controller(ABC):
    """Base class of the control laws.

    Subclasses set ``name``, ``description`` (one line, with the book's
    equation numbers), ``Params`` and implement :meth:`compute`. Internal
    state (integrators, held model terms) is created in :meth:`reset`, which
    the constructor calls.

    Parameters
    ----------
    model
        The controller's model estimate (M-hat, ...). Error-driven laws that
        use no model still get it, for the number of joints.
    params
        A ``Params`` instance or a mapping validated into one.
    dt
        Servo period in seconds.
    """

    name: ClassVar[str]
    description: ClassVar[str] = ""
    Params: ClassVar[type[ControllerParams]]
    #: The law only sends the state elsewhere (to a sandboxed process) and never writes to the arrays it
    #: gets, so the simulator need not hand it copies.
    copies_state: ClassVar[bool] = False
    #: Its torque is checked already (float64, finite, n entries) by the time :meth:`compute` returns it.
    checks_torque: ClassVar[bool] = False

    def __init__(self, model: Model, params: ControllerParams | Mapping[str, Any] | None = None, dt: float = 1e-3):
        if params is None:
            params = self.Params()
        elif not isinstance(params, ControllerParams):
            params = self.Params(**dict(params))
        if not (np.isfinite(dt) and dt > 0):
            raise InputError(f"dt must be a finite positive servo period, got {dt}")
        self.model = model
        self.params = params
        self.n = model.n
        self.dt = float(dt)
        self._signals: dict[str, np.ndarray] = {}
        self._setup()
        self.reset()

    def _setup(self) -> None:
        """Hook: turn ``self.params`` into arrays (gains expanded to n)."""

    def reset(self) -> None:
        """Clear internal state before a run."""
        self._signals = {}

    def plan(self, trajectory: DesiredTrajectory, times: np.ndarray) -> None:
        """Called once before a run with the servo tick times; laws that
        precompute along the desired path (Fig. 10.6's torque table) use it."""

    @abstractmethod
    def compute(self, t: float, q: np.ndarray, qd: np.ndarray,
                q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray) -> np.ndarray:
        """The joint torque for this tick."""

    def __call__(self, t: float, q: np.ndarray, qd: np.ndarray,
                 q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray) -> np.ndarray:
        return self.compute(t, q, qd, q_d, qd_d, qdd_d)

    def signals(self) -> dict[str, np.ndarray]:
        """Internal signals of the last tick (e.g. ``tau_model``, ``tau_servo``),
        recorded by the simulator. Keys must be the same at every tick."""
        return self._signals
