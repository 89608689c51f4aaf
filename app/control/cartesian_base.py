"""Shared parts of the Cartesian-based laws of Section 10.8 (Figs. 10.11-10.15).

The task vector chi is the arm's ``tool_pose``: (x, y) for the two-link arm,
(x, y, phi) for the three-link arm, (x, y, z) of the tool point for the PUMA
560. The laws are written for a square Jacobian (``task_dim == n``); with
more task components than joints (the one-link arm's (x, y)) "J^-1" is the
least-squares inverse (J^T J)^-1 J^T, so only the component of the
Cartesian error the arm can reach is controlled. Task-space gains have
``task_dim`` entries, joint-space gains ``n``.

Redundant arms (``task_dim < n``)
---------------------------------
With fewer task components than joints (the PUMA 560's tool point, a
three-link planar chain asked only for (x, y)) J is wide, J^-1 does not
exist and n - task_dim joint motions leave chi unchanged: the self-motions
of the null space of J. A law that resolves the redundancy uses the right
pseudo-inverse J^+ = J^T (J J^T)^-1 (minimum-norm, J J^+ = I; damped near a
singularity as below) in place of J^-1, and adds a *null-space posture
term* through the projector N = I - J^+ J (J N = 0, so it does not move the
tool) that servos the free motions toward a joint posture, so that they do
not drift (:class:`NullSpaceParams`). Which laws do so is a class attribute,
:attr:`CartesianController.redundancy_unsupported`: ``None`` for the laws
that resolve redundancy, else the reason the law refuses a redundant arm
(an :class:`InputError` naming it when the law is built). The square and
tall cases never take the redundant branch: they compute exactly what they
did before redundancy was supported.

Where the desired Cartesian path comes from
-------------------------------------------
The simulator hands every controller the *joint* desired values. A
Cartesian law therefore takes its desired task values in one of two ways:

* if the trajectory it is planned with has ``task_evaluate_many(times)``
  (the ``"cartesian"`` trajectory of :mod:`app.sim.cartesian` does), the
  Cartesian path chi_d, chid_d, chidd_d itself is tabulated by :meth:`plan`
  at the servo ticks and read back by tick time: the law of Fig. 10.14 that
  needs no trajectory conversion;
* otherwise they are mapped from the joint desired values by the model's
  kinematics: chi_d = K(q_d), chid_d = J(q_d) qd_d,
  chidd_d = J(q_d) qdd_d + Jdot(q_d, qd_d) qd_d, so that any joint
  trajectory can drive a Cartesian law (exactly the Cartesian path when the
  joint path is its conversion by eq. 10.52).

Singularities
-------------
Each tick records the manipulability w = sqrt(det(J J^T)) (= |det J|;
l1 l2 |sin theta2| for both planar arms, in m^2; for a wide J the product
of its singular values) as the signal ``manipulability``. Where a law
needs J^-1 (or J^+) and w < ``min_manipulability``
it either raises :class:`DomainError` naming the time and configuration
(the simulator reports ``controller_error`` with that message) or, with
``damping`` = lambda_max > 0, uses the damped least-squares inverse
J^T (J J^T + lambda^2 I)^-1 with lambda^2 = lambda_max^2 (1 - (w / w_min)^2),
which grows smoothly from 0 at the edge of the band to lambda_max^2 at the
singularity, so torques stay finite and continuous.
"""

from __future__ import annotations

import math
from typing import Annotated, ClassVar, Optional

import numpy as np
from pydantic import Field

from app.control.base import Controller, ControllerParams, DesiredTrajectory
from app.arms.base import Arm, DomainError, InputError, as_vector

__all__ = ["SingularityParams", "NullSpaceParams", "CartesianController", "JointKinematics", "manipulability",
           "damped_inverse", "TickClock"]

#: A finite joint value [rad or m], bounded like the trajectories' values.
_Finite = Annotated[float, Field(allow_inf_nan=False, ge=-1e6, le=1e6)]


class SingularityParams(ControllerParams):
    """How a Cartesian law treats configurations near a singularity of J."""

    min_manipulability: float = Field(
        1e-3, ge=0, allow_inf_nan=False,
        description="manipulability sqrt(det(J J^T)) below which J counts as near-singular "
                    "[task units; m^2 for the planar arms, where it is l1 l2 |sin theta2|], >= 0")
    damping: float = Field(
        0.0, ge=0, allow_inf_nan=False,
        description="largest damped-least-squares factor lambda used inside the near-singular band "
                    "[task units, m]; 0 = raise an error there instead")


class NullSpaceParams(ControllerParams):
    """Where a redundant arm's null-space term servos the free joint motions (task_dim < n; unused otherwise).

    The laws that resolve redundancy add their own null-space gains (``posture_kp``, ``posture_kv``, n
    entries or one number, in the law's units) to this field.
    """

    posture: Optional[list[_Finite]] = Field(
        None, min_length=1, max_length=100,
        description="joint posture q_0 [rad or m], n entries, toward which a redundant arm's null-space term "
                    "(task_dim < n) servos the joint motions the task leaves free, with qd_0 = qdd_0 = 0; "
                    "default (null): the joint desired values the law is handed at each tick (q_d, qd_d, "
                    "qdd_d), i.e. the planned joint path, or the posture held by a 'cartesian' trajectory "
                    "with 'posture' (the initial configuration)")


def manipulability(j: np.ndarray) -> float:
    """w = sqrt(det(J J^T)) (Yoshikawa's measure); |det J| for a square J, sqrt(det(J^T J)) for a tall one."""
    if j.shape[0] == j.shape[1]:
        return abs(float(np.linalg.det(j)))
    g = j @ j.T if j.shape[0] < j.shape[1] else j.T @ j
    return math.sqrt(max(0.0, float(np.linalg.det(g))))


def damped_inverse(j: np.ndarray, lam: float) -> np.ndarray:
    """The damped least-squares inverse: J^T (J J^T + lambda^2 I)^-1, or (J^T J + lambda^2 I)^-1 J^T for a
    tall J (more task components than joints); when lambda = 0, J^-1, the least-squares inverse of a tall J
    or the right pseudo-inverse J^+ = J^T (J J^T)^-1 of a wide one (a redundant arm)."""
    if j.shape[0] > j.shape[1]:
        return np.linalg.inv(j.T @ j + lam * lam * np.eye(j.shape[1])) @ j.T
    return j.T @ np.linalg.inv(j @ j.T + lam * lam * np.eye(j.shape[0]))


class TickClock:
    """Counts servo ticks and says when a background update at ``rate`` is due.

    The same absolute clock as :class:`app.control.dual_rate.DualRateComputedTorque`:
    with r = servo rate / update rate the m-th update happens at the first
    tick k >= m r, so a non-integer r alternates between floor(r)- and
    ceil(r)-tick holds and exactly ``rate`` updates per second are made.
    """

    def __init__(self, servo_dt: float, rate: float):
        servo_rate = 1.0 / servo_dt
        if rate > servo_rate * (1 + 1e-9):
            raise InputError(f"model_rate must be <= the servo rate 1/dt = {servo_rate:g} Hz, got {rate:g} Hz")
        self.ratio = max(1.0, servo_rate / rate)
        self.reset()

    def reset(self) -> None:
        self.tick = 0
        self.updates = 0
        self.next_tick = 0
        self.last_update = 0

    def due(self) -> bool:
        return self.tick >= self.next_tick

    def updated(self) -> None:
        """Record that the update due at this tick was made."""
        self.last_update = self.tick
        self.updates += 1
        # -1e-6 tick: rounding in m * r must not make an integer ratio slip one tick late
        self.next_tick = math.ceil(self.updates * self.ratio - 1e-6)

    def advance(self) -> None:
        self.tick += 1


class JointKinematics:
    """Kinematics of a model that has none: chi = q, J = I, Jdot qd = 0 (see :class:`CartesianController`)."""

    def __init__(self, n: int):
        self.n = self.task_dim = n
        self._eye = np.eye(n)

    def tool_pose(self, q: np.ndarray) -> np.ndarray:
        return np.array(q, dtype=float)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        return self._eye.copy()

    def jdot_qd(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return np.zeros(self.n)


class CartesianController(Controller):
    """Base of the Cartesian laws: desired task values, the task inverse, singularity handling.

    ``self.kin`` supplies chi = tool_pose(q), J and Jdot qd: the arm itself, or,
    for a model without kinematics (the block, the exercise systems), chi = q
    and J = I, with which every Cartesian law reduces to its joint-space
    counterpart (inverse- and transpose-Jacobian control to joint PD,
    Cartesian decoupling to computed torque).
    """

    #: ``None`` if the law resolves redundancy (task_dim < n: J^+ and a null-space posture term), else the
    #: reason it cannot, which the :class:`InputError` refusing a redundant arm gives. The default is a
    #: refusal, so that a law written for a square J (a subclass, a student's law) is never run on a wide one.
    redundancy_unsupported: ClassVar[Optional[str]] = (
        "the law is written for a Jacobian with at least one task component per joint (task_dim >= n) and has "
        "no null-space term for the joint motions the task leaves free")

    def _gains(self) -> None:
        """Hook: expand the law's gains (joint gains have n entries, task gains ``self.m``)."""

    def _setup(self) -> None:
        model = self.model
        self.kin = model if isinstance(model, Arm) else JointKinematics(model.n)
        self.m = int(self.kin.task_dim)
        #: task_dim < n: the law takes its redundant branch (J^+, null-space posture term)
        self.redundant = self.m < model.n
        if self.redundant and self.redundancy_unsupported is not None:
            raise InputError(
                f"{self.name} cannot control a redundant arm: model "
                f"{getattr(model, 'name', type(model).__name__)!r} has n = {model.n} joints but its task "
                f"vector chi has task_dim = {self.m} entries, leaving {model.n - self.m} joint motion(s) free; "
                f"{self.redundancy_unsupported}")
        self._posture: np.ndarray | None = None
        if isinstance(self.params, NullSpaceParams) and self.params.posture is not None:
            self._posture = as_vector(self.params.posture, model.n, "posture")
        self._gains()
        self._task_times: np.ndarray | None = None
        self._task_table: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def plan(self, trajectory: DesiredTrajectory, times: np.ndarray) -> None:
        """Tabulate the Cartesian path at the servo ticks if the trajectory provides it (see module doc)."""
        self._task_times, self._task_table = None, None
        if hasattr(trajectory, "task_evaluate_many"):
            times = np.asarray(times, dtype=float)
            chi, chid, chidd = (np.asarray(a, dtype=float) for a in trajectory.task_evaluate_many(times))
            if chi.shape != (times.size, self.m):
                raise InputError(f"{self.name}: the trajectory's Cartesian path has shape {chi.shape}, expected "
                                 f"({times.size}, {self.m})")
            self._task_times, self._task_table = times, (chi, chid, chidd)

    def desired_task(self, t: float, q_d: np.ndarray, qd_d: np.ndarray,
                     qdd_d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(chi_d, chid_d, chidd_d) at this tick: from the planned table, else by kinematics of q_d."""
        if self._task_table is not None:
            tol = 1e-6 * self.dt
            k = int(np.searchsorted(self._task_times, t - tol))
            if k < self._task_times.size and abs(self._task_times[k] - t) <= tol:
                return tuple(a[k] for a in self._task_table)  # type: ignore[return-value]
        k = self.kin
        j = k.jacobian(q_d)
        return k.tool_pose(q_d), j @ qd_d, j @ qdd_d + k.jdot_qd(q_d, qd_d)

    def task_inverse(self, t: float, q: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, float]:
        """J^-1 (or its damped least-squares form near a singularity) and the manipulability.

        For a tall J the least-squares inverse (J^T J)^-1 J^T, for a wide one (a redundant arm) the right
        pseudo-inverse J^+ = J^T (J J^T)^-1; both damped the same way near a singularity.

        Raises
        ------
        DomainError
            If w < min_manipulability and ``damping`` is 0.
        """
        w = manipulability(j)
        w_min = self.params.min_manipulability
        if w >= w_min and w > 0:
            return (np.linalg.inv(j) if j.shape[0] == j.shape[1] else damped_inverse(j, 0.0)), w
        lam_max = self.params.damping
        if lam_max <= 0:
            raise DomainError(
                f"{self.name}: near a singular configuration at t = {t:.6g} s, q = "
                f"{np.round(q, 6).tolist()}: manipulability {w:.3g} < min_manipulability {w_min:.3g}; "
                "give damping > 0 to use damped least squares there", q=q)
        ratio = w / w_min if w_min > 0 else 0.0
        return damped_inverse(j, lam_max * math.sqrt(max(0.0, 1.0 - ratio * ratio))), w

    def posture_reference(self, q_d: np.ndarray, qd_d: np.ndarray,
                          qdd_d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_0, qd_0, qdd_0) of the null-space term: the ``posture`` parameter at rest, else the joint desired values."""
        if self._posture is None:
            return q_d, qd_d, qdd_d
        zero = np.zeros(self.n)
        return self._posture, zero, zero

    def null_projector(self, j_inv: np.ndarray, j: np.ndarray) -> np.ndarray:
        """N = I - J^+ J, the projector onto the null space of J (J N = 0 when J^+ is undamped).

        ``j_inv`` is the (possibly damped) J^+ of :meth:`task_inverse`; near a singularity, where it is
        damped, J N is no longer exactly 0 and the null-space term leaks into the task a little.
        """
        return np.eye(self.n) - j_inv @ j
