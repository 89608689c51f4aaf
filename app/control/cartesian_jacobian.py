"""The intuitive Cartesian schemes: inverse-Jacobian (Fig. 10.12) and transpose-Jacobian (Fig. 10.13).

Both form the Cartesian error delta_x = chi_d - chi(q) inside the servo loop
(Fig. 10.11). Neither makes the error dynamics the same everywhere: near a
pose they reduce to fixed-gain joint PD loops whose poles move with the
configuration (eq. 10.19), the inverse-Jacobian law with stiffness Kp, the
transpose-Jacobian law with J^T Kp J.

Redundant arms (task_dim < n, :mod:`app.control.cartesian_base`): the
inverse-Jacobian law maps the error with the right pseudo-inverse J^+ and
completes the joint error in the null space, delta_theta = J^+ delta_x +
(I - J^+ J)(q_0 - q), so that its joint PD also holds the free joint motions
at a posture. The transpose-Jacobian law refuses them: its point is to need
no inverse of J, and without one it has no null-space projector, so the
free motions would get neither stiffness nor (with ``task_rate``) damping.
"""

from __future__ import annotations

from typing import Literal, Optional

import numpy as np
from pydantic import Field

from app.control.cartesian_base import CartesianController, NullSpaceParams, SingularityParams, manipulability
from app.control.gains import NonNegativeGain, PositiveGain
from app.control.base import gain_vector

__all__ = ["InverseJacobianParams", "InverseJacobian", "TransposeJacobianParams", "TransposeJacobian"]


class InverseJacobianParams(SingularityParams, NullSpaceParams):
    """Joint-space gains of the inverse-Jacobian law (torque per radian of delta_theta)."""

    kp: PositiveGain = Field(100.0, description="position gain on delta_theta = J^-1 delta_x, diagonal [N m/rad], > 0")
    kv: NonNegativeGain = Field(20.0, description="velocity gain, diagonal [N m s/rad], >= 0")
    velocity_feedback: Literal["joint_rate", "error_rate"] = Field(
        "joint_rate", description="'joint_rate': -Kv qd (damping on the joint rates); 'error_rate': "
                                  "Kv J^-1 (chid_d - J qd) (damping on the Cartesian rate error, for tracking)")
    gravity_compensation: bool = Field(True, description="add the model's gravity torque G-hat(q); false gives "
                                                             "the bare scheme of the figure, which sags under gravity")
    posture_kp: Optional[NonNegativeGain] = Field(
        None, description="null-space position gain [N m/rad], n entries or one number, >= 0, on "
                          "(I - J^+ J)(q_0 - q) (redundant arms only, task_dim < n); default (null): kp, so that "
                          "the PD acts on delta_theta = J^+ delta_x + (I - J^+ J)(q_0 - q) as a whole")
    posture_kv: Optional[NonNegativeGain] = Field(
        None, description="null-space velocity gain [N m s/rad], n entries or one number, >= 0, on "
                          "(I - J^+ J)(qd_0 - qd) (redundant arms only); default (null): kv with 'error_rate', 0 "
                          "with 'joint_rate' (whose -Kv qd damps the free joint motions already)")


class InverseJacobian(CartesianController):
    """tau = Kp J^-1(q) delta_x - Kv qd [+ G-hat(q)] (Fig. 10.12, with velocity feedback added).

    The Cartesian error is mapped to a joint error delta_theta = J^-1 delta_x,
    valid for small errors, and a joint PD acts on it. J^-1 needs care near
    singular configurations (see :mod:`app.control.cartesian_base`).

    A redundant arm (task_dim < n) adds the null-space posture PD
    Kp0 (I - J^+ J)(q_0 - q) [+ Kv0 (I - J^+ J)(qd_0 - qd)], with J^+ for
    J^-1; q_0 is the ``posture`` parameter, else the joint desired values the
    law is handed. At rest the PD torque is Kp J^+ delta_x + Kp0 (I - J^+ J)
    (q_0 - q), two vectors in complementary subspaces (row space and null
    space of J) when the gains are one number each, so it vanishes only with
    delta_x = 0 and the posture held in the null space.

    Signals: ``manipulability``, ``task_error`` (delta_x), ``tau_servo`` (the PD
    torque), ``tau_model`` (G-hat or zeros); for a redundant arm also
    ``tau_null`` (the null-space part of ``tau_servo``) and ``posture_error`` (q_0 - q).
    """

    name = "inverse_jacobian"
    description = ("Inverse-Jacobian Cartesian control (Fig. 10.12): tau = Kp J^-1 (chi_d - chi) - Kv qd [+ G-hat]; "
                   "redundant arms: J^+ and a null-space posture PD")
    Params = InverseJacobianParams
    redundancy_unsupported = None

    def _gains(self) -> None:
        p = self.params
        self.kp = gain_vector(p.kp, self.n, "kp")
        self.kv = gain_vector(p.kv, self.n, "kv", allow_zero=True)
        self.posture_kp = self.kp if p.posture_kp is None else \
            gain_vector(p.posture_kp, self.n, "posture_kp", allow_zero=True)
        kv0 = (self.kv if p.velocity_feedback == "error_rate" else 0.0) if p.posture_kv is None else p.posture_kv
        self.posture_kv = gain_vector(kv0, self.n, "posture_kv", allow_zero=True)

    def compute(self, t: float, q: np.ndarray, qd: np.ndarray,
                q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray) -> np.ndarray:
        m, k = self.model, self.kin
        chi_d, chid_d, _ = self.desired_task(t, q_d, qd_d, qdd_d)
        j = k.jacobian(q)
        j_inv, w = self.task_inverse(t, q, j)
        dx = chi_d - k.tool_pose(q)
        if self.params.velocity_feedback == "joint_rate":
            damping = -self.kv * qd
        else:
            damping = self.kv * (j_inv @ (chid_d - j @ qd))
        tau_servo = self.kp * (j_inv @ dx) + damping
        g = m.gravity(q) if self.params.gravity_compensation else np.zeros(self.n)
        self._signals = {"manipulability": np.array([w]), "task_error": dx, "tau_servo": tau_servo, "tau_model": g}
        if self.redundant:
            q0, qd0, _ = self.posture_reference(q_d, qd_d, qdd_d)
            null = self.null_projector(j_inv, j)
            tau_null = self.posture_kp * (null @ (q0 - q)) + self.posture_kv * (null @ (qd0 - qd))
            tau_servo = tau_servo + tau_null
            self._signals.update(tau_servo=tau_servo, tau_null=tau_null, posture_error=q0 - q)
        return tau_servo + g


class TransposeJacobianParams(SingularityParams):
    """Cartesian gains of the transpose-Jacobian law (force per metre; moment per radian for phi)."""

    kp: PositiveGain = Field(300.0, description="Cartesian stiffness, diagonal of K_p [N/m; N m/rad for phi], > 0")
    kv: NonNegativeGain = Field(20.0,
                                description="Cartesian damping, diagonal of K_v [N s/m; N m s/rad for phi], >= 0")
    velocity_feedback: Literal["task_rate", "error_rate"] = Field(
        "task_rate", description="'task_rate': -Kv J qd (damping on the tool velocity; the stable regulator of "
                                 "Exercise 10.16); 'error_rate': Kv (chid_d - J qd) (for tracking)")
    gravity_compensation: bool = Field(True, description="add the model's gravity torque G-hat(q); false gives "
                                                             "the bare scheme of the figure, which sags under gravity")


class TransposeJacobian(CartesianController):
    """tau = J^T(q) (Kp delta_x - Kv J qd) [+ G-hat(q)] (Fig. 10.13, with velocity feedback added).

    The Cartesian error pulls the tool like a spring (a fictitious force
    Kp delta_x mapped to joint torques by J^T, the static force relation).
    No inverse is needed, so the law has no trouble at singularities (it
    simply cannot push along a singular direction); ``min_manipulability``
    and ``damping`` are unused except for the recorded signal. With gravity
    compensation it regulates to a set point with the Lyapunov function
    1/2 qd^T M qd + 1/2 delta_x^T Kp delta_x (Exercise 10.16). It refuses a
    redundant arm (module docstring).

    Signals: ``manipulability``, ``task_error``, ``force`` (the Cartesian
    force), ``tau_model`` (G-hat or zeros).
    """

    name = "transpose_jacobian"
    description = "Transpose-Jacobian Cartesian control (Fig. 10.13): tau = J^T (Kp (chi_d - chi) - Kv J qd) [+ G-hat]"
    Params = TransposeJacobianParams
    redundancy_unsupported = (
        "the transpose-Jacobian law uses no inverse of J (Fig. 10.13), so it has no null-space projector "
        "I - J^+ J: the free joint motions would get neither stiffness nor (with task_rate) damping and drift; "
        "use inverse_jacobian or cartesian_decoupling, which resolve the redundancy with J^+ and a posture term")

    def _gains(self) -> None:
        self.kp = gain_vector(self.params.kp, self.m, "kp")
        self.kv = gain_vector(self.params.kv, self.m, "kv", allow_zero=True)

    def compute(self, t: float, q: np.ndarray, qd: np.ndarray,
                q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray) -> np.ndarray:
        m, k = self.model, self.kin
        chi_d, chid_d, _ = self.desired_task(t, q_d, qd_d, qdd_d)
        j = k.jacobian(q)
        dx = chi_d - k.tool_pose(q)
        xdot = j @ qd
        rate = -xdot if self.params.velocity_feedback == "task_rate" else chid_d - xdot
        force = self.kp * dx + self.kv * rate
        g = m.gravity(q) if self.params.gravity_compensation else np.zeros(self.n)
        self._signals = {"manipulability": np.array([manipulability(j)]), "task_error": dx, "force": force,
                         "tau_model": g}
        return j.T @ force + g
