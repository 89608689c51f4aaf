"""The two-mass system of Exercise 10.7 (its Fig. 10.17 is not reproduced; we define it here)."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import Field

from app.arms.base import Model, ModelParams, as_vector

__all__ = ["TwoMassParams", "TwoMassSystem"]


class TwoMassParams(ModelParams):
    m1: float = Field(1.0, gt=0, description="mass 1, next to the wall [kg]")
    m2: float = Field(0.5, gt=0, description="mass 2, the outer mass [kg]")
    k1: float = Field(10.0, ge=0, description="stiffness of the spring from the wall to mass 1 [N/m]")
    b1: float = Field(1.0, ge=0, description="damping from the wall to mass 1 [N s/m]")
    k2: float = Field(5.0, ge=0, description="stiffness of the spring between the masses [N/m]")
    b2: float = Field(0.5, ge=0, description="damping between the masses [N s/m]")


class TwoMassSystem(Model):
    """Two masses on a line, wall - (k1, b1) - m1 - (k2, b2) - m2 (Exercise 10.7).

    The book's figure is not available, so this is our definition: x1 and x2
    are the displacements of the masses from their rest positions and an
    actuator pushes on each mass (f1, f2). In the form of eq. 10.12::

        M = diag(m1, m2),  V = 0,
        G(q) = K q,   K = [[k1 + k2, -k2], [-k2, k2]]   (the springs, a potential force)
        F(qd) = B qd, B = [[b1 + b2, -b2], [-b2, b2]]   (the dampers, smooth friction)

    The defaults (m1 = 1, m2 = 0.5 kg, k1 = 10, k2 = 5 N/m, b1 = 1,
    b2 = 0.5 N s/m) are our choice: lightly damped, with open-loop
    natural frequencies sqrt(5) = 2.24 and sqrt(20) = 4.47 rad/s.
    """

    name = "two_mass_system"
    description = "Two masses coupled by springs and dampers (our version of Fig. 10.17, Exercise 10.7)"
    Params = TwoMassParams
    coordinate_names = ("x1", "x2")
    angular = False

    @property
    def n(self) -> int:
        return 2

    def _setup(self) -> None:
        p = self.params
        self._M = np.diag([p.m1, p.m2])
        self._K = np.array([[p.k1 + p.k2, -p.k2], [-p.k2, p.k2]])
        self._B = np.array([[p.b1 + p.b2, -p.b2], [-p.b2, p.b2]])

    def mass_matrix(self, q: np.ndarray, qd: np.ndarray | None = None) -> np.ndarray:
        return self._M.copy()

    def velocity_terms(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return np.zeros(2)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        # The springs play the role of G: a position-only force with a potential.
        return self._K @ q

    def smooth_friction(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self._B @ qd

    def stiffness_matrix(self) -> np.ndarray:
        """K, so that G(q) = K q."""
        return self._K.copy()

    def damping_matrix(self) -> np.ndarray:
        """B, so that F(qd) = B qd."""
        return self._B.copy()

    def potential_energy(self, q: Any) -> float:
        """(1/2) k1 x1^2 + (1/2) k2 (x2 - x1)^2 = (1/2) q^T K q."""
        q = as_vector(q, 2, "q")
        p = self.params
        return float(0.5 * p.k1 * q[0] ** 2 + 0.5 * p.k2 * (q[1] - q[0]) ** 2)
