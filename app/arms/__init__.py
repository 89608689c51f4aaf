"""The arms of the chapter as a public package: the only project code a student's file can import.

Inside the grader's sandbox this folder is mounted as the top-level package ``lab``::

    from lab import TwoLinkArm
    arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
    arm.mass_matrix(q), arm.velocity_terms(q, qd), arm.gravity(q), arm.jacobian(q), arm.tool_pose(q)

It holds the one-, two- and three-link arms (eq. 10.12 in closed form, with forward kinematics and
Jacobians) and the model interface they share, and nothing else: the exercises' own plants, the
trusted references, the grader and the solutions live elsewhere in ``app/`` and are not mounted.
So the modules here import only each other, relatively (they must work under either name), plus
numpy and pydantic. The server uses the same classes as ``app.arms`` / ``app.dynamics``.
"""

from .base import (Arm, DomainError, DynamicsError, InputError, Model, ModelParams, RunawayMotion, SingularMassMatrix,
                   as_vector)
from .one_link import OneLinkArm
from .three_link import ThreeLinkArm
from .two_link import TwoLinkArm

__all__ = ["Arm", "DomainError", "DynamicsError", "InputError", "Model", "ModelParams", "RunawayMotion",
           "SingularMassMatrix", "as_vector", "OneLinkArm", "TwoLinkArm", "ThreeLinkArm"]
