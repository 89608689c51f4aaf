"""The spring-mass-damper block of Fig. 9.6 with the nonlinearities of Examples 10.1 and 10.2."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import Field

from app.arms.base import Model, ModelParams, as_vector

__all__ = ["MassSpringBlockParams", "MassSpringBlock", "EXAMPLE_10_1", "EXAMPLE_10_2"]


class MassSpringBlockParams(ModelParams):
    m: float = Field(1.0, gt=0, description="mass of the block [kg]")
    b: float = Field(1.0, ge=0, description="viscous friction coefficient [N s/m]")
    k: float = Field(1.0, ge=0, description="linear spring stiffness [N/m]")
    q_cubic: float = Field(0.0, ge=0, description="q of Example 10.1: cubic (hardening) spring f = q x^3 [N/m^3]")
    b_c: float = Field(0.0, ge=0, description="Coulomb friction level b_c of Example 10.2 [N]")


class MassSpringBlock(Model):
    """A block on a spring and damper, pushed by a force f (Fig. 9.6)::

        f = m xdd + b xd + k x + q x^3 + b_c sgn(xd)

    This one class covers eq. 10.1 (``k = 0``, ``q_cubic = q``: the nonlinear
    spring of Example 10.1) and eq. 10.4 (``b = 0``, ``b_c > 0``: the Coulomb
    friction of Example 10.2). In the terms of eq. 10.12 the spring force
    ``k x + q x^3`` is a position-only, conservative force and so plays the
    role of G(q); ``b xd`` is the smooth friction, ``b_c`` the Coulomb level,
    and there are no velocity terms (V = 0).
    """

    name = "mass_spring_block"
    description = "Mass-spring-damper block with cubic spring and Coulomb friction (Fig. 9.6, eqs. 10.1, 10.4)"
    Params = MassSpringBlockParams
    coordinate_names = ("x",)
    angular = False

    @property
    def n(self) -> int:
        return 1

    def mass_matrix(self, q: np.ndarray, qd: np.ndarray | None = None) -> np.ndarray:
        return np.array([[self.params.m]])

    def velocity_terms(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return np.zeros(1)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        # The spring force stands in for G: it depends on position only and has a potential.
        x = q[0]
        p = self.params
        return np.array([p.k * x + p.q_cubic * x**3])

    def smooth_friction(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self.params.b * qd

    def coulomb_level(self) -> np.ndarray:
        return np.array([self.params.b_c])

    def potential_energy(self, q: Any) -> float:
        """Spring energy (1/2) k x^2 + (1/4) q x^4 (the potential of eq. 10.30 plus the cubic term)."""
        x = as_vector(q, 1, "q")[0]
        p = self.params
        return float(0.5 * p.k * x**2 + 0.25 * p.q_cubic * x**4)


#: Example 10.1 (eq. 10.1): no linear spring, a cubic spring q = 2 N/m^3 and light
#: viscous damping. The values are ours (the book gives letters); q = 2 makes the
#: spring force equal to that of a 2 N/m linear spring at x = 1 m and far stiffer beyond.
EXAMPLE_10_1: dict[str, float] = {"m": 1.0, "b": 1.0, "k": 0.0, "q_cubic": 2.0, "b_c": 0.0}

#: Example 10.2 (eq. 10.4): linear spring k = 1 N/m, no viscous friction and a
#: Coulomb level b_c = 0.5 N (our choice: large enough that an uncompensated
#: controller visibly stalls short of the goal, small beside the spring force at 1 m).
EXAMPLE_10_2: dict[str, float] = {"m": 1.0, "b": 0.0, "k": 1.0, "q_cubic": 0.0, "b_c": 0.5}
