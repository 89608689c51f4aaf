"""Trusted controllers that ask a student's session for their pieces at each servo tick.

They live on the grader's side: the simulator, the plant and the score are
trusted; only the numbers returned by the student's functions come from the
submission (through :class:`app.grading.runner.Session`).
"""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np

from app.control.base import Controller, ControllerParams, servo_law
from app.arms.base import Model
from app.grading.runner import Session, StudentTimeout

__all__ = ["StudentPartitioned", "StudentControlLaw"]


class _NoParams(ControllerParams):
    """The student's controllers take their gains from the student's own functions."""


class _StudentBase(Controller):
    Params = _NoParams
    copies_state = True  # the state goes to the student's process as bytes; nothing here writes to it

    def __init__(self, model: Model, session: Session, deadline: float, dt: float = 1e-3,
                 call_timeout: float = 2.0):
        self.session = session
        self.deadline = deadline
        self.call_timeout = call_timeout
        super().__init__(model, None, dt)

    def _time_left(self) -> float:
        """Timeout of the next call: the per-call limit, or what is left of the check if less."""
        left = min(self.call_timeout, self.deadline - time.monotonic())
        if left <= 0:
            raise StudentTimeout("the check's time limit ran out during the simulation (your functions are too "
                                 "slow, or loop)")
        return left


class StudentPartitioned(_StudentBase):
    """tau = alpha tau' + beta (eq. 10.13) with the student's alpha, beta and gains.

    The servo portion tau' = qdd_d + kv e_dot + kp e (eq. 10.15) is computed
    here with the gains the student's ``gains()`` returned; ``alpha`` and
    ``beta`` are called with the measured state (scalars for a one-joint
    system, vectors otherwise) followed by ``extra_args`` (the exercise's
    letter parameters, e.g. a, b, c of Exercise 10.17).
    """

    name = "student_partitioned"
    description = "Partitioned law built from a submission's alpha(), beta() and gains() (eq. 10.13)"

    def __init__(self, model: Model, session: Session, deadline: float, kp: np.ndarray, kv: np.ndarray,
                 extra_args: Sequence[float] = (), dt: float = 1e-3, call_timeout: float = 2.0):
        self.kp, self.kv = np.asarray(kp, dtype=float), np.asarray(kv, dtype=float)
        self.extra_args = [float(a) for a in extra_args]
        super().__init__(model, session, deadline, dt, call_timeout)

    def compute(self, t: float, q: np.ndarray, qd: np.ndarray,
                q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray) -> np.ndarray:
        n = self.n
        if n == 1:  # the same operations on floats, in the same order, without NumPy's cost per call
            x, xd = float(q[0]), float(qd[0])
            alpha, beta = self.session.call_many(["alpha", "beta"], x, xd, *self.extra_args,
                                                 expect_shapes=[(1, 1), (1,)], timeout=self._time_left())
            kp, kv, b = float(self.kp.reshape(-1)[0]), float(self.kv.reshape(-1)[0]), float(beta[0])
            tau_p = float(qdd_d[0]) + kv * (float(qd_d[0]) - xd) + kp * (float(q_d[0]) - x)  # eq. 10.15
            self._signals = {"tau_servo": tau_p, "tau_model": b}
            return np.array([float(alpha[0, 0]) * tau_p + b])  # eq. 10.13
        alpha, beta = self.session.call_many(["alpha", "beta"], q, qd, *self.extra_args,
                                             expect_shapes=[(n, n), (n,)], timeout=self._time_left())
        tau_p = servo_law(qdd_d, q_d - q, qd_d - qd, self.kp, self.kv)  # eq. 10.15
        self._signals = {"tau_servo": tau_p, "tau_model": beta}
        return alpha @ tau_p + beta  # eq. 10.13


class StudentControlLaw(_StudentBase):
    """The student's whole law: tau = control(t, q, qd, q_d, qd_d, qdd_d) (vectors of n)."""

    name = "student_control"
    description = "A submission's control(t, q, qd, q_d, qd_d, qdd_d)"
    checks_torque = True  # the session checks the answer: float64, finite, shape (n,)

    def compute(self, t: float, q: np.ndarray, qd: np.ndarray,
                q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray) -> np.ndarray:
        return self.session.call("control", t, q, qd, q_d, qd_d, qdd_d, expect_shape=(self.n,),
                                 timeout=self._time_left())
