"""The single- and two-degree-of-freedom systems posed in the chapter's exercises.

Each is written in the form of eq. 10.12, tau = M qdd + V + G + F, so the
same controllers and simulator apply. Where an exercise gives numbers they
are the parameter defaults; where it gives letters (Exercises 10.5, 10.17,
10.18) the letters are parameters with default 1 (0.5 for v2).

These equations are posed, not derived from a mechanism: several have a
"V" that is not a rigid-body velocity term (eq. 10.49 fails for them), and
Exercise 10.5 has a non-symmetric "mass matrix".
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from pydantic import Field

from app.arms.base import DomainError, InputError, Model, ModelParams, SingularMassMatrix, as_vector

__all__ = [
    "Exercise10_1", "Exercise10_2", "Exercise10_5", "Exercise10_10", "Exercise10_17", "Exercise10_18",
    "EXERCISE_SYSTEMS",
]


class _ExerciseSystem(Model):
    """Shared boilerplate: fixed size, no friction unless overridden.

    As in every model the terms take validated arrays (inverse_dynamics and
    forward_dynamics check them); the energy functions validate their input.
    """

    dof: ClassVar[int] = 1
    coordinate_names = ("theta",)

    @property
    def n(self) -> int:
        return self.dof

    def _q(self, q: Any) -> np.ndarray:
        return as_vector(q, self.dof, "q")


# -- Exercise 10.1 ------------------------------------------------------------------
class Exercise10_1Params(ModelParams):
    m_sqrt: float = Field(2.0, ge=0, description="coefficient of sqrt(theta) in the inertia [kg m^2/rad^0.5]")
    m0: float = Field(1.0, gt=0, description="constant part of the inertia [kg m^2]")
    v_sq: float = Field(3.0, description="coefficient of thd^2 [N m s^2/rad^2]")
    g_sin: float = Field(1.0, description="G = -g_sin sin(theta) [N m]")


class Exercise10_1(_ExerciseSystem):
    """tau = (2 sqrt(theta) + 1) thdd + 3 thd^2 - sin(theta) (Exercise 10.1).

    M = 2 sqrt(theta) + 1, V = 3 thd^2, G = -sin(theta). The square root
    restricts the model to theta >= 0.
    """

    name = "exercise_10_1"
    description = "Exercise 10.1: tau = (2 sqrt(th) + 1) thdd + 3 thd^2 - sin(th), theta >= 0"
    Params = Exercise10_1Params

    def check_domain(self, q: np.ndarray, qd: np.ndarray) -> None:
        if q[0] < 0:
            raise DomainError(f"{self.name} requires theta >= 0, got theta = {q[0]:.6g} "
                              "(its inertia contains sqrt(theta))", q, qd)

    def default_state(self) -> np.ndarray:
        return np.array([0.5])

    def mass_matrix(self, q: np.ndarray, qd: np.ndarray | None = None) -> np.ndarray:
        self.check_domain(q, qd)  # sqrt of a negative angle: refuse rather than return NaN
        p = self.params
        return np.array([[p.m_sqrt * np.sqrt(q[0]) + p.m0]])

    def velocity_terms(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self.params.v_sq * qd ** 2

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return -self.params.g_sin * np.sin(q)

    def potential_energy(self, q: Any) -> float:
        return float(self.params.g_sin * np.cos(self._q(q)[0]))


# -- Exercise 10.2 ------------------------------------------------------------------
class Exercise10_2Params(ModelParams):
    m: float = Field(2.0, gt=0, description="inertia [kg m^2]")
    v_cross: float = Field(5.0, description="coefficient of theta thd [N m s/rad^2]")
    v_cube: float = Field(-13.0, description="coefficient of thd^3 [N m s^3/rad^3]")
    g0: float = Field(5.0, description="constant torque term G [N m]")


class Exercise10_2(_ExerciseSystem):
    """tau = 5 theta thd + 2 thdd - 13 thd^3 + 5 (Exercise 10.2).

    M = 2, V = 5 theta thd - 13 thd^3, G = 5 (a constant load).
    """

    name = "exercise_10_2"
    description = "Exercise 10.2: tau = 5 th thd + 2 thdd - 13 thd^3 + 5"
    Params = Exercise10_2Params

    def mass_matrix(self, q: np.ndarray, qd: np.ndarray | None = None) -> np.ndarray:
        return np.array([[self.params.m]])

    def velocity_terms(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        p = self.params
        return p.v_cross * q * qd + p.v_cube * qd**3

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return np.array([self.params.g0])

    def potential_energy(self, q: Any) -> float:
        return float(self.params.g0 * self._q(q)[0])


# -- Exercise 10.5 ------------------------------------------------------------------
class Exercise10_5Params(ModelParams):
    m1: float = Field(1.0, gt=0, description="m1 [kg]")
    l1: float = Field(1.0, gt=0, description="l1 [m]")
    m2: float = Field(1.0, gt=0, description="m2 [kg]")
    l2: float = Field(1.0, gt=0, description="l2 [m]")
    v2: float = Field(0.5, ge=0, description="viscous friction at joint 2 [N m s/rad]")


class Exercise10_5(_ExerciseSystem):
    """The two-joint system of Exercise 10.5::

        tau1 = m1 l1^2 thdd1 + m1 l1 l2 thd1 thd2
        tau2 = m2 l2^2 (thdd1 + thdd2) + v2 thd2

    Its "mass matrix" ``[[m1 l1^2, 0], [m2 l2^2, m2 l2^2]]`` is not
    symmetric, which no kinetic energy can produce: these equations cannot
    describe a real mechanism (the question the exercise asks). The matrix
    is returned as it is; forward dynamics still works while its symmetric
    part is positive definite (true for the defaults).
    """

    name = "exercise_10_5"
    description = "Exercise 10.5: a two-joint system with a non-symmetric mass matrix"
    Params = Exercise10_5Params
    dof = 2
    coordinate_names = ("theta1", "theta2")

    def mass_matrix(self, q: np.ndarray, qd: np.ndarray | None = None) -> np.ndarray:
        p = self.params
        a, b = p.m1 * p.l1**2, p.m2 * p.l2**2
        return np.array([[a, 0.0], [b, b]])

    def velocity_terms(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        p = self.params
        return np.array([p.m1 * p.l1 * p.l2 * qd[0] * qd[1], 0.0])

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return np.zeros(2)

    def smooth_friction(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return np.array([0.0, self.params.v2 * qd[1]])

    def potential_energy(self, q: Any) -> float:
        self._q(q)
        return 0.0


# -- Exercise 10.10 -----------------------------------------------------------------
class Exercise10_10Params(ModelParams):
    m: float = Field(2.0, gt=0, description="mass [kg]")
    v_cross: float = Field(5.0, description="coefficient of x xd [N s/m^2]")
    g0: float = Field(-12.0, description="constant force term G [N]")


class Exercise10_10(_ExerciseSystem):
    """f = 5 x xd + 2 xdd - 12 (Exercise 10.10): M = 2, V = 5 x xd, G = -12."""

    name = "exercise_10_10"
    description = "Exercise 10.10: f = 5 x xd + 2 xdd - 12"
    Params = Exercise10_10Params
    coordinate_names = ("x",)
    angular = False

    def mass_matrix(self, q: np.ndarray, qd: np.ndarray | None = None) -> np.ndarray:
        return np.array([[self.params.m]])

    def velocity_terms(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self.params.v_cross * q * qd

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return np.array([self.params.g0])

    def potential_energy(self, q: Any) -> float:
        return float(self.params.g0 * self._q(q)[0])


# -- Exercise 10.17 -----------------------------------------------------------------
class Exercise10_17Params(ModelParams):
    a: float = Field(1.0, description="a: coefficient of the velocity-dependent inertia a x^2 xd [kg s/m^3]")
    b: float = Field(1.0, description="b: coefficient of xd^2 [kg/m]")
    c: float = Field(1.0, description="c: amplitude of the c sin(x) term [N]")


class Exercise10_17(_ExerciseSystem):
    """f = a x^2 xd xdd + b xd^2 + c sin(x) (Exercise 10.17; the book gives only letters).

    The "inertia" M = a x^2 xd depends on the velocity, so :meth:`mass_matrix`
    needs ``qd``. It vanishes at x = 0 and at xd = 0 (and is negative for
    a xd < 0), where no force can accelerate the plant: forward dynamics
    raises :class:`SingularMassMatrix` there. A linearising design is valid
    only where a x^2 xd > 0, e.g. x = 1 with xd > 0 for a > 0.
    V = b xd^2, G = c sin(x).
    """

    name = "exercise_10_17"
    description = "Exercise 10.17: f = a x^2 xd xdd + b xd^2 + c sin(x), inertia depends on velocity"
    Params = Exercise10_17Params
    coordinate_names = ("x",)
    angular = False

    def default_state(self) -> np.ndarray:
        return np.array([1.0])  # with xd > 0 (for a > 0) the inertia is positive

    def mass_matrix(self, q: np.ndarray, qd: np.ndarray | None = None) -> np.ndarray:
        if qd is None:
            raise InputError(f"{self.name}: the inertia a x^2 xd depends on the velocity; qd is required")
        x, xd = q[0], qd[0]
        return np.array([[self.params.a * x**2 * xd]])

    def solve_mass(self, q: np.ndarray, qd: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        try:
            return super().solve_mass(q, qd, rhs)
        except SingularMassMatrix as err:
            raise SingularMassMatrix(f"{err} (a x^2 xd must be > 0: it vanishes at x = 0 and at xd = 0)",
                                     q, qd) from None

    def velocity_terms(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self.params.b * qd ** 2

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return self.params.c * np.sin(q)

    def potential_energy(self, q: Any) -> float:
        return float(-self.params.c * np.cos(self._q(q)[0]))


# -- Exercise 10.18 -----------------------------------------------------------------
class Exercise10_18Params(ModelParams):
    m: float = Field(1.0, gt=0, description="m: inertia [kg m^2]")
    b: float = Field(1.0, description="b: coefficient of thd^2 [N m s^2/rad^2]")
    c: float = Field(1.0, ge=0, description="c: viscous friction coefficient [N m s/rad]")


class Exercise10_18(_ExerciseSystem):
    """tau = m thdd + b thd^2 + c thd (Exercise 10.18; letters in the book).

    V = b thd^2, smooth friction c thd, G = 0.
    """

    name = "exercise_10_18"
    description = "Exercise 10.18: tau = m thdd + b thd^2 + c thd"
    Params = Exercise10_18Params

    def mass_matrix(self, q: np.ndarray, qd: np.ndarray | None = None) -> np.ndarray:
        return np.array([[self.params.m]])

    def velocity_terms(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self.params.b * qd ** 2

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return np.zeros(1)

    def smooth_friction(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self.params.c * qd

    def potential_energy(self, q: Any) -> float:
        self._q(q)
        return 0.0


#: All exercise systems, for registration.
EXERCISE_SYSTEMS: tuple[type[Model], ...] = (
    Exercise10_1, Exercise10_2, Exercise10_5, Exercise10_10, Exercise10_17, Exercise10_18,
)
