"""Cartesian decoupling (Fig. 10.14, eqs. 10.53-10.54) and its dual-rate form (Fig. 10.15).

The arm's dynamics written in task space are

    F = Mx(q) chidd + Vx(q, qd) + Gx(q)                              (eq. 10.53)

with Mx = J^-T M J^-1, Vx = J^-T (V - M J^-1 Jdot qd), Gx = J^-T G (friction
F-hat goes with Vx: J^-T F-hat). Computed torque in task space chooses the
fictitious tool force F = Mx F' + Vx + Gx with the servo law
F' = chidd_d + Kv E_x_dot + Kp E_x and applies it through
tau = J^T F (eq. 10.54). With an exact model the Cartesian error obeys
E_x_dd + Kv E_x_dot + Kp E_x = 0 at every configuration.

A redundant arm (task_dim < n, :mod:`app.control.cartesian_base`) has no
J^-1, and tau = J^T F could not act on the n - task_dim self-motions. The
law is then written as the computed torque of a resolved joint acceleration
(eq. 10.52's Thetadd = J^-1 (chidd - Jdot Thetad) with the right
pseudo-inverse J^+ = J^T (J J^T)^-1, completed in the null space)::

    qdd* = J^+ (F' - Jdot qd) + (I - J^+ J) qdd_0,
    qdd_0 = qdd_0d + Kv0 (qd_0 - qd) + Kp0 (q_0 - q)                  (eq. 10.15 on the posture)
    tau = M qdd* + V + G + F                                          (eq. 10.12)

Because J J^+ = I and J (I - J^+ J) = 0, the exact model gives the tool
chidd = J qdd + Jdot qd = F', the same E_x_dd + Kv E_x_dot + Kp E_x = 0
whatever the posture term does, while the posture term (gains
``posture_kp``, ``posture_kv``, per unit mass like Kp, Kv) servos the free
motions toward the posture q_0 (``posture``, default the joint desired
values the law is handed) instead of letting them drift.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from app.control.base import gain_vector, servo_law
from app.control.cartesian_base import (CartesianController, NullSpaceParams, SingularityParams, TickClock,
                                        manipulability)
from app.control.gains import NonNegativeGain, ServoGains

__all__ = ["CartesianDecouplingParams", "CartesianDecoupling", "DualRateCartesianParams",
           "DualRateCartesianDecoupling", "PostureServoGains", "cartesian_terms"]


def cartesian_terms(model, q: np.ndarray, qd: np.ndarray, j_inv: np.ndarray,
                    kinematics=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mx, Vx (including friction) and Gx of eq. 10.53 at (q, qd), given J^-1 (or its damped form).

    ``kinematics`` supplies Jdot qd (default: the model, an arm).
    """
    kin = model if kinematics is None else kinematics
    m = model.mass_matrix(q)
    mx = j_inv.T @ m @ j_inv
    v = model.velocity_terms(q, qd) + model.friction(q, qd) - m @ (j_inv @ kin.jdot_qd(q, qd))
    return mx, j_inv.T @ v, j_inv.T @ model.gravity(q)


class PostureServoGains(NullSpaceParams):
    """Gains per unit mass of a redundant arm's null-space posture servo qdd_0 (task_dim < n; unused otherwise)."""

    posture_kp: NonNegativeGain = Field(
        100.0, description="null-space position gain Kp0 [1/s^2], n entries or one number, >= 0: qdd_0 = qdd_0d "
                           "+ Kv0 (qd_0 - qd) + Kp0 (q_0 - q), applied through I - J^+ J (redundant arms only, "
                           "task_dim < n); posture_kp = posture_kv = 0 switches the posture term off")
    posture_kv: NonNegativeGain = Field(
        20.0, description="null-space velocity gain Kv0 [1/s], n entries or one number, >= 0 (redundant arms "
                          "only); the defaults 100 / 20 are critically damped like the task's (eq. 10.18)")


class CartesianDecouplingParams(ServoGains, SingularityParams, PostureServoGains):
    """Task-space servo gains per unit mass (``kp``/``kv`` [1/s^2, 1/s] or ``k_cl``), the singularity policy
    and, for a redundant arm, the null-space posture servo."""


class CartesianDecoupling(CartesianController):
    """tau = J^T (Mx F' + Vx + Gx), F' = chidd_d + Kv E_x_dot + Kp E_x (eqs. 10.53-10.54, Fig. 10.14).

    E_x = chi_d - chi(q), E_x_dot = chid_d - J qd. J^-1 is needed for the
    task-space terms; near a singular configuration the law raises an error
    or uses damped least squares (see :mod:`app.control.cartesian_base`).

    A redundant arm (task_dim < n) gets tau = M qdd* + V + G + F with
    qdd* = J^+ (F' - Jdot qd) + (I - J^+ J) qdd_0 (module docstring); the
    posture q_0 is the ``posture`` parameter, else the joint desired values
    the law is handed (q_d, qd_d, qdd_d at each tick).

    Signals: ``manipulability``, ``task_error`` (E_x), ``tau_servo`` (F', an
    acceleration), ``force`` (F); for a redundant arm ``qdd_null``
    ((I - J^+ J) qdd_0) and ``posture_error`` (q_0 - q) instead of ``force``.
    """

    name = "cartesian_decoupling"
    description = ("Cartesian decoupling (Fig. 10.14, eqs. 10.53-10.54): tau = J^T (Mx F' + Vx + Gx), "
                   "F' = chidd_d + Kv E_x_dot + Kp E_x; redundant arms: J^+, null-space posture")
    Params = CartesianDecouplingParams
    redundancy_unsupported = None

    def _gains(self) -> None:
        self.kp, self.kv = self.params.servo_gains(self.m)   # task-space gains, one per component of chi
        self.posture_kp = gain_vector(self.params.posture_kp, self.n, "posture_kp", allow_zero=True)
        self.posture_kv = gain_vector(self.params.posture_kv, self.n, "posture_kv", allow_zero=True)

    def null_space_acceleration(self, q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, qd_d: np.ndarray,
                                qdd_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The posture servo qdd_0 = qdd_0d + Kv0 (qd_0 - qd) + Kp0 (q_0 - q) (eq. 10.15) and q_0 - q."""
        q0, qd0, qdd0 = self.posture_reference(q_d, qd_d, qdd_d)
        e0 = q0 - q
        return servo_law(qdd0, e0, qd0 - qd, self.posture_kp, self.posture_kv), e0

    def servo(self, t: float, q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, qd_d: np.ndarray,
              qdd_d: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The task-space servo law F' and the error E_x (the fast part, kinematics at the servo rate)."""
        chi_d, chid_d, chidd_d = self.desired_task(t, q_d, qd_d, qdd_d)
        e = chi_d - self.kin.tool_pose(q)
        return servo_law(chidd_d, e, chid_d - j @ qd, self.kp, self.kv), e

    def compute(self, t: float, q: np.ndarray, qd: np.ndarray,
                q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray) -> np.ndarray:
        j = self.kin.jacobian(q)
        j_inv, w = self.task_inverse(t, q, j)
        f_p, e = self.servo(t, q, qd, q_d, qd_d, qdd_d, j)
        if self.redundant:
            qdd_0, e0 = self.null_space_acceleration(q, qd, q_d, qd_d, qdd_d)
            qdd_null = self.null_projector(j_inv, j) @ qdd_0
            u = j_inv @ (f_p - self.kin.jdot_qd(q, qd)) + qdd_null   # qdd*: the resolved joint acceleration
            self._signals = {"manipulability": np.array([w]), "task_error": e, "tau_servo": f_p,
                             "qdd_null": qdd_null, "posture_error": e0}
            return self.model.inverse_dynamics(q, qd, u)               # M qdd* + V + G + F (eq. 10.12)
        mx, vx, gx = cartesian_terms(self.model, q, qd, j_inv, self.kin)
        force = mx @ f_p + vx + gx
        self._signals = {"manipulability": np.array([w]), "task_error": e, "tau_servo": f_p, "force": force}
        return j.T @ force


class DualRateCartesianParams(CartesianDecouplingParams):
    """Cartesian decoupling gains plus the rate of the background model update."""

    model_rate: float = Field(100.0, gt=0, allow_inf_nan=False,
                              description="rate of the background update of Mx, Bx, Cx, Gx and J^-1 [Hz], "
                                          "> 0 and <= the servo rate 1/dt (book: about 100 Hz against a 500 Hz servo)")


class DualRateCartesianDecoupling(CartesianDecoupling):
    """Cartesian decoupling with the configuration-dependent terms updated slowly (Fig. 10.15).

    Vx is quadratic in qd, so like the joint-space form of Fig. 10.7 it is
    written Vx = Bx(q)[qd qd] + Cx(q)[qd^2]. A background process recomputes
    Mx(q), Bx(q), Cx(q), Gx(q) and J^-1(q) (used to map friction) at
    ``model_rate``; the servo, at 1/dt, evaluates the kinematics chi(q),
    J(q), the error, F' and tau = J^T(q) F with the held terms and the
    current qd. Timing uses the absolute tick clock of the joint-space
    dual-rate law. At ``model_rate`` equal to the servo rate the law is the
    single-rate one (to rounding).

    For a redundant arm the held terms are those of tau = M qdd* + V + G + F
    as functions of q alone: M J^+, M, I - J^+ J, the quadratic form
    B[qd qd] + C[qd^2] of V - M J^+ Jdot qd, and G; the servo evaluates
    chi(q), J(q), F' and the posture servo qdd_0 at 1/dt. Between updates
    the held projector belongs to the held J, so the posture term may move
    the tool by O(the configuration change since the update).

    Signals: those of :class:`CartesianDecoupling` plus ``model_age`` [s].
    """

    name = "dual_rate_cartesian_decoupling"
    description = ("Dual-rate Cartesian decoupling (Fig. 10.15): Mx, Bx, Cx, Gx at model_rate, kinematics "
                   "and servo at 1/dt; redundant arms: J^+, null-space posture")
    Params = DualRateCartesianParams
    redundancy_unsupported = None

    def _setup(self) -> None:
        super()._setup()
        self._clock = TickClock(self.dt, self.params.model_rate)
        self._iu, self._ju = np.triu_indices(self.n, 1)

    def reset(self) -> None:
        super().reset()
        self._clock.reset()
        self._held: tuple[np.ndarray, ...] | None = None

    def _quadratic_form(self, h) -> tuple[np.ndarray, np.ndarray]:
        """B, C with h(v) = B[v v] + C[v^2] for a function h quadratic in v (Fig. 10.7's split of V)."""
        n, eye = self.n, np.eye(self.n)
        c = np.column_stack([h(eye[k]) for k in range(n)])
        b = np.column_stack([h(eye[i] + eye[k]) - c[:, i] - c[:, k] for i, k in zip(self._iu, self._ju)]) \
            if n > 1 else np.zeros((c.shape[0], 0))
        return b, c

    def _update_redundant(self, t: float, q: np.ndarray, j: np.ndarray) -> None:
        """Hold M J^+, the quadratic form of V - M J^+ Jdot qd, G, M and I - J^+ J (redundant arm)."""
        j_inv, _ = self.task_inverse(t, q, j)
        m = self.model.mass_matrix(q)
        mj = m @ j_inv

        def h(v: np.ndarray) -> np.ndarray:  # velocity terms only: friction stays at the servo rate
            return self.model.velocity_terms(q, v) - mj @ self.kin.jdot_qd(q, v)

        b, c = self._quadratic_form(h)
        self._held = (mj, b, c, self.model.gravity(q), m, self.null_projector(j_inv, j))
        self._clock.updated()

    def _update_model(self, t: float, q: np.ndarray, j: np.ndarray) -> None:
        if self.redundant:
            self._update_redundant(t, q, j)
            return
        j_inv, _ = self.task_inverse(t, q, j)
        m = self.model.mass_matrix(q)
        mx = j_inv.T @ m @ j_inv

        def vx(v: np.ndarray) -> np.ndarray:  # velocity terms only: friction stays at the servo rate
            return j_inv.T @ (self.model.velocity_terms(q, v) - m @ (j_inv @ self.kin.jdot_qd(q, v)))

        b, c = self._quadratic_form(vx)
        self._held = (mx, b, c, j_inv.T @ self.model.gravity(q), j_inv)
        self._clock.updated()

    def compute(self, t: float, q: np.ndarray, qd: np.ndarray,
                q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray) -> np.ndarray:
        j = self.kin.jacobian(q)
        if self._clock.due():
            self._update_model(t, q, j)
        f_p, e = self.servo(t, q, qd, q_d, qd_d, qdd_d, j)
        if self.redundant:
            return self._redundant_torque(q, qd, q_d, qd_d, qdd_d, j, f_p, e)
        mx, b, c, gx, j_inv = self._held
        vx = b @ (qd[self._iu] * qd[self._ju]) + c @ (qd * qd) + j_inv.T @ self.model.friction(q, qd)
        force = mx @ f_p + vx + gx
        self._signals = {"manipulability": np.array([manipulability(j)]), "task_error": e, "tau_servo": f_p,
                         "force": force,
                         "model_age": np.array([(self._clock.tick - self._clock.last_update) * self.dt])}
        self._clock.advance()
        return j.T @ force

    def _redundant_torque(self, q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, qd_d: np.ndarray,
                          qdd_d: np.ndarray, j: np.ndarray, f_p: np.ndarray, e: np.ndarray) -> np.ndarray:
        """tau = (M J^+) F' + B[qd qd] + C[qd^2] + M N qdd_0 + G + F with the held terms (redundant arm)."""
        mj, b, c, g, m, null = self._held
        qdd_0, e0 = self.null_space_acceleration(q, qd, q_d, qd_d, qdd_d)
        qdd_null = null @ qdd_0
        tau = (mj @ f_p + b @ (qd[self._iu] * qd[self._ju]) + c @ (qd * qd) + m @ qdd_null + g
               + self.model.friction(q, qd))
        self._signals = {"manipulability": np.array([manipulability(j)]), "task_error": e, "tau_servo": f_p,
                         "qdd_null": qdd_null, "posture_error": e0,
                         "model_age": np.array([(self._clock.tick - self._clock.last_update) * self.dt])}
        self._clock.advance()
        return tau
