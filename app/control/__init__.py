"""Joint-space control laws of the chapter, behind one interface (see :mod:`app.control.base`).

Every law is ``tau = controller(t, q, qd, q_d, qd_d, qdd_d)`` with
E = q_d - q (eq. 10.16). Most are instances of the partitioned form
tau = alpha tau' + beta (eq. 10.13); their ``tau_servo`` signal is tau' and
``tau_model`` is beta.
"""

from __future__ import annotations

from typing import Any, Mapping

from app.control.adaptive_computed_torque import AdaptiveComputedTorque
from app.control.adaptive_slotine_li import SlotineLi
from app.control.approximate_decoupling import ApproximateDecoupling
from app.control.base import Controller, ControllerParams, Gain, critically_damped_gains, gain_vector, servo_law
from app.control.cartesian_decoupling import CartesianDecoupling, DualRateCartesianDecoupling
from app.control.cartesian_jacobian import InverseJacobian, TransposeJacobian
from app.control.computed_torque import ComputedTorque
from app.control.dual_rate import DualRateComputedTorque
from app.control.exercise_10_11 import Exercise10_11, Exercise10_12
from app.control.exercise_10_13 import Exercise10_13, Exercise10_14
from app.control.exercise_10_15 import Exercise10_15
from app.control.feedforward import Feedforward
from app.control.partitioned import PartitionedController
from app.control.pd_gravity import PDGravity
from app.control.open_loop import OpenLoop
from app.control.pid import PID, PIDGravity
from app.arms.base import Model
from app.registry import Registry

CONTROLLERS: Registry[Controller] = Registry("controller", "nonlinear_control_lab.controllers")
for _cls in (PartitionedController, ComputedTorque, Feedforward, DualRateComputedTorque, PID, PIDGravity,
             ApproximateDecoupling, PDGravity, Exercise10_11, Exercise10_12, Exercise10_13, Exercise10_14,
             Exercise10_15, OpenLoop, InverseJacobian, TransposeJacobian, CartesianDecoupling,
             DualRateCartesianDecoupling, AdaptiveComputedTorque, SlotineLi):
    CONTROLLERS.register(_cls)
del _cls


def get_controller(name: str, model: Model, params: ControllerParams | Mapping[str, Any] | None = None,
                   dt: float = 1e-3) -> Controller:
    """Build the registered controller ``name`` for the model estimate ``model``.

    Parameters
    ----------
    name
        Registry key, e.g. ``"computed_torque"``; an unknown name raises
        :class:`app.registry.UnknownName` listing the allowed ones.
    model
        The controller's model estimate (M-hat, V-hat, G-hat, F-hat).
    params
        The law's parameters (a mapping is validated into its ``Params``);
        ``None`` means the defaults.
    dt
        Servo period [s].
    """
    return CONTROLLERS.get(name)(model, params, dt)


__all__ = ["CONTROLLERS", "get_controller", "Controller", "ControllerParams", "Gain", "gain_vector",
           "servo_law", "critically_damped_gains", "PartitionedController", "ComputedTorque", "Feedforward",
           "DualRateComputedTorque", "PID", "PIDGravity", "ApproximateDecoupling", "PDGravity",
           "Exercise10_11", "Exercise10_12", "Exercise10_13", "Exercise10_14", "Exercise10_15",
           "InverseJacobian", "TransposeJacobian", "CartesianDecoupling", "DualRateCartesianDecoupling",
           "AdaptiveComputedTorque", "SlotineLi"]
