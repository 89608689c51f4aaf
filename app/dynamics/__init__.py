"""Plant models: every system of the chapter behind one interface (eq. 10.12).

The arms (and the interface) live in :mod:`app.arms`, the public package student code may import;
the exercises' own systems (answer keys of the alpha/beta exercises) and the general chain stay here.
"""

from app.arms import (Arm, DomainError, DynamicsError, InputError, Model, ModelParams, OneLinkArm,
                      SingularMassMatrix, ThreeLinkArm, TwoLinkArm, as_vector)
from app.dynamics.block import MassSpringBlock
from app.dynamics.exercise_systems import (Exercise10_1, Exercise10_2, Exercise10_5, Exercise10_10,
                                           Exercise10_17, Exercise10_18)
from app.dynamics.puma560 import Puma560
from app.dynamics.serial_chain import SerialChain
from app.dynamics.two_mass import TwoMassSystem
from app.registry import Registry

MODELS: Registry[Model] = Registry("model", "nonlinear_control_lab.models")
MODELS.register(OneLinkArm)
MODELS.register(MassSpringBlock)
MODELS.register(TwoLinkArm)
MODELS.register(ThreeLinkArm)
MODELS.register(TwoMassSystem)
MODELS.register(Exercise10_1)
MODELS.register(Exercise10_2)
MODELS.register(Exercise10_5)
MODELS.register(Exercise10_10)
MODELS.register(Exercise10_17)
MODELS.register(Exercise10_18)
MODELS.register(SerialChain)
MODELS.register(Puma560)


def get_model(name: str, params: dict | None = None) -> Model:
    """Build the registered model ``name`` with ``params`` (defaults: the book's values)."""
    return MODELS.get(name)(params or {})


__all__ = ["Arm", "DomainError", "DynamicsError", "InputError", "Model", "ModelParams",
           "SingularMassMatrix", "as_vector", "OneLinkArm", "MassSpringBlock", "TwoLinkArm", "ThreeLinkArm",
           "TwoMassSystem", "Exercise10_1", "Exercise10_2", "Exercise10_5", "Exercise10_10", "Exercise10_17",
           "Exercise10_18", "SerialChain", "Puma560", "MODELS", "get_model"]
