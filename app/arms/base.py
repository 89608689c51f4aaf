"""The plant-model interface shared by every system of the chapter.

Every plant obeys the rigid-body equation with friction (Craig, eq. 10.12)::

    tau = M(q) qdd + V(q, qd) + G(q) + F(q, qd)

Parameters are kept apart from algorithms. (Pinocchio keeps a robot's
constant parameters in ``Model``, per-call work buffers in ``Data`` and its
algorithms as free functions; here the algorithms are methods and there are no
buffers to keep, so only the first separation applies.) A model has

* ``Params`` -- a frozen pydantic model of plain numbers (masses, lengths,
  friction coefficients, payload). It is data: JSON-serialisable, validated,
  and never holds functions.
* the model class -- the algorithms (M, V, G, F, kinematics), which read only
  ``self.params``.

A controller's *model estimate* (M-hat, V-hat, G-hat, F-hat of eq. 10.24) is
therefore the same class built from other parameters::

    plant = OneLinkArm()
    estimate = plant.with_params(m=0.8 * plant.params.m)

and a payload on the last link is just another parameter change.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar, Mapping

import numpy as np
from pydantic import BaseModel, ConfigDict

__all__ = [
    "DynamicsError",
    "InputError",
    "DomainError",
    "SingularMassMatrix",
    "RunawayMotion",
    "ModelParams",
    "Model",
    "Arm",
    "as_vector",
]


class DynamicsError(ValueError):
    """Base class of the errors raised by plant models."""


class InputError(DynamicsError):
    """A vector of the wrong length, or one holding NaN or inf."""


class DomainError(DynamicsError):
    """A model used outside the region where its equations are defined."""

    def __init__(self, message: str, q: np.ndarray | None = None, qd: np.ndarray | None = None):
        super().__init__(message)
        self.q = None if q is None else np.array(q, dtype=float)
        self.qd = None if qd is None else np.array(qd, dtype=float)


class SingularMassMatrix(DomainError):
    """M(q) is singular or not positive definite, so the plant cannot be accelerated."""


class RunawayMotion(DomainError):
    """The state grew so large (an unstable closed loop) that the plant's forces overflow."""


def as_vector(x: Any, n: int, name: str) -> np.ndarray:
    """Return ``x`` as a finite float vector of length ``n``.

    Parameters
    ----------
    x
        A scalar (only when ``n == 1``), a sequence or an array.
    n
        Required length.
    name
        Name used in the error message (``"q"``, ``"tau"`` ...).

    Raises
    ------
    InputError
        If the length is wrong or an entry is NaN or infinite.
    """
    v = np.asarray(x, dtype=float)
    if v.ndim == 0 and n == 1:
        v = v.reshape(1)
    if v.shape != (n,):
        raise InputError(f"{name} must be a vector of length {n}, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise InputError(f"{name} must be finite, got {v.tolist()}")
    return v


class ModelParams(BaseModel):
    """Base of every model's parameter set: frozen plain data, unknown keys rejected."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class Model(ABC):
    """A plant ``tau = M(q) qdd + V(q, qd) + G(q) + F(q, qd)`` (eq. 10.12).

    Subclasses set the class attributes ``name`` (registry key),
    ``description`` (one line with the book's equation numbers) and
    ``Params`` (a :class:`ModelParams` subclass whose defaults are the book's
    values), and implement :meth:`mass_matrix`, :meth:`velocity_terms` and
    :meth:`gravity`; friction defaults to none.

    Friction is split into a smooth part (viscous and the like) and a Coulomb
    part ``c * sgn(qd)`` so that the simulator can treat the discontinuity
    (stiction) explicitly; ``friction`` returns their sum.
    """

    name: ClassVar[str]
    description: ClassVar[str] = ""
    Params: ClassVar[type[ModelParams]]
    #: Names of the generalised coordinates, for plots ("theta1", "x1" ...).
    coordinate_names: ClassVar[tuple[str, ...]] = ()
    #: Whether the coordinates are angles (rad) or lengths (m); for units.
    angular: ClassVar[bool] = True

    def __init__(self, params: ModelParams | Mapping[str, Any] | None = None, **overrides: Any):
        if params is None:
            params = self.Params(**overrides)
        elif isinstance(params, ModelParams):
            if not isinstance(params, self.Params):
                raise TypeError(f"{type(self).__name__} needs {self.Params.__name__}, got {type(params).__name__}")
            if overrides:
                params = params.model_copy(update=overrides)
                params = self.Params.model_validate(params.model_dump())
        else:
            params = self.Params(**{**dict(params), **overrides})
        self.params = params
        self._setup()

    def _setup(self) -> None:
        """Hook for subclasses to cache derived constants from ``self.params``."""

    # -- identity -------------------------------------------------------------
    @property
    @abstractmethod
    def n(self) -> int:
        """Number of degrees of freedom."""

    def with_params(self, **changes: Any) -> "Model":
        """The same model with some parameters changed (e.g. a model estimate)."""
        return type(self)(self.params.model_dump() | changes)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params!r})"

    # -- the terms of eq. 10.12 -----------------------------------------------
    @abstractmethod
    def mass_matrix(self, q: np.ndarray, qd: np.ndarray | None = None) -> np.ndarray:
        """M(q), n x n. ``qd`` is ignored except by models whose inertia depends on it."""

    @abstractmethod
    def velocity_terms(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """V(q, qd): centrifugal and Coriolis terms, n-vector."""

    @abstractmethod
    def gravity(self, q: np.ndarray) -> np.ndarray:
        """G(q), n-vector."""

    def smooth_friction(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The continuous part of F(q, qd) (viscous friction and the like)."""
        return np.zeros(self.n)

    def coulomb_level(self) -> np.ndarray:
        """Coulomb friction magnitudes c_i >= 0; the term is c_i sgn(qd_i)."""
        return np.zeros(self.n)

    def friction(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """F(q, qd) = smooth part + c sgn(qd) (the friction term of eq. 10.12)."""
        return self.smooth_friction(q, qd) + self.coulomb_level() * np.sign(qd)

    def check_domain(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Raise :class:`DomainError` if (q, qd) lies outside the model's domain."""

    # -- derived algorithms ----------------------------------------------------
    def bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """V + G + F: everything in eq. 10.12 except the inertial term."""
        return self.velocity_terms(q, qd) + self.gravity(q) + self.friction(q, qd)

    def inverse_dynamics(self, q: Any, qd: Any, qdd: Any) -> np.ndarray:
        """tau = M(q) qdd + V(q, qd) + G(q) + F(q, qd) (eq. 10.12)."""
        q, qd, qdd = self._state(q, qd), as_vector(qd, self.n, "qd"), as_vector(qdd, self.n, "qdd")
        self.check_domain(q, qd)
        return self.mass_matrix(q, qd) @ qdd + self.bias(q, qd)

    def forward_dynamics(self, q: Any, qd: Any, tau: Any, friction: np.ndarray | None = None) -> np.ndarray:
        """qdd = M(q)^-1 (tau - V - G - F), eq. 10.12 solved for the acceleration.

        Parameters
        ----------
        friction
            If given, used instead of :meth:`friction` (the simulator passes
            its stick-slip friction here).

        Raises
        ------
        SingularMassMatrix
            If M is singular or its symmetric part is not positive definite at
            (q, qd); the message names the configuration.
        """
        q, qd = self._state(q, qd), as_vector(qd, self.n, "qd")
        tau = as_vector(tau, self.n, "tau")
        self.check_domain(q, qd)
        f = self.friction(q, qd) if friction is None else friction
        rhs = tau - self.velocity_terms(q, qd) - self.gravity(q) - f
        return self.solve_mass(q, qd, rhs)

    def solve_mass(self, q: np.ndarray, qd: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """M(q)^-1 rhs, refusing a singular or non-positive-definite M."""
        m = self.mass_matrix(q, qd)
        if self.n == 1:
            force = float(np.max(np.abs(rhs)))
            if np.isfinite(m[0, 0]) and m[0, 0] > 0 and force > 1e12 * m[0, 0]:
                # Not a fault of M: the state has run away (an unstable loop), so the forces overflow.
                raise RunawayMotion(f"{self.name}: the motion ran away (velocity qd = {float(qd[0]):.3g}), so "
                                    "the forces overflow; the closed loop is unstable", q, qd)
            if not m[0, 0] > 1e-12 * max(1.0, abs(float(np.max(np.abs(rhs))))) or not np.isfinite(m[0, 0]):
                raise SingularMassMatrix(
                    f"{self.name}: mass M = {m[0, 0]:.6g} is not positive at q = {q.tolist()}, qd = {qd.tolist()}",
                    q, qd)
            return rhs / m[0, 0]
        try:
            np.linalg.cholesky(0.5 * (m + m.T))
        except np.linalg.LinAlgError:
            raise SingularMassMatrix(
                f"{self.name}: M(q) is not positive definite at q = {q.tolist()}, qd = {qd.tolist()}", q, qd
            ) from None
        return np.linalg.solve(m, rhs)

    def configuration_space_terms(self, q: Any) -> tuple[np.ndarray, np.ndarray]:
        """B(q) and C(q) of the configuration-space form V = B(q)[qd qd] + C(q)[qd^2].

        B is n x n(n-1)/2 (coefficients of the products qd_i qd_j, i < j, in
        lexicographic order) and C is n x n (coefficients of qd_j^2). They are
        read off V, which for a rigid body is a quadratic form in qd, by
        evaluating it at unit velocities: C[:, j] = V(q, e_j) and
        B[:, (i, j)] = V(q, e_i + e_j) - V(q, e_i) - V(q, e_j).
        This is the form the dual-rate scheme of Fig. 10.7 updates slowly.
        """
        q = self._state(q, np.zeros(self.n))
        n, eye = self.n, np.eye(self.n)
        c = np.column_stack([self.velocity_terms(q, eye[j]) for j in range(n)])
        cols = []
        for i in range(n):
            for j in range(i + 1, n):
                cols.append(self.velocity_terms(q, eye[i] + eye[j]) - c[:, i] - c[:, j])
        b = np.column_stack(cols) if cols else np.zeros((n, 0))
        return b, c

    # -- energy (for the conservation and Lyapunov tests) ---------------------
    def kinetic_energy(self, q: Any, qd: Any) -> float:
        """(1/2) qd^T M(q) qd."""
        q, qd = self._state(q, qd), as_vector(qd, self.n, "qd")
        return 0.5 * float(qd @ self.mass_matrix(q, qd) @ qd)

    def potential_energy(self, q: Any) -> float:
        """Potential energy with G = dP/dq; models with a potential override this."""
        raise NotImplementedError(f"{self.name} does not define a potential energy")

    def total_energy(self, q: Any, qd: Any) -> float:
        """Kinetic plus potential energy (eq. 10.30 for the block)."""
        return self.kinetic_energy(q, qd) + self.potential_energy(q)

    # -- helpers ---------------------------------------------------------------
    def _state(self, q: Any, qd: Any) -> np.ndarray:
        return as_vector(q, self.n, "q")

    def default_state(self) -> np.ndarray:
        """A configuration inside the model's domain, for defaults and tests."""
        return np.zeros(self.n)


class Arm(Model):
    """A manipulator: a model with forward kinematics and a Jacobian.

    Planar arms express the tool pose as (x, y) for two joints and
    (x, y, phi) for three, phi being the tool orientation in the plane.
    """

    #: Dimension of the task-space vector chi of eq. 10.53.
    task_dim: ClassVar[int]

    @abstractmethod
    def joint_positions(self, q: Any) -> np.ndarray:
        """Points to draw, base to tool point, shape (k, 3): the base, each joint origin away from the base, and the tool point (n + 1 points for the planar arms)."""

    def joint_positions_many(self, q: Any) -> np.ndarray:
        """:meth:`joint_positions` for every row of ``q`` (shape (k, n)) at once: shape (k, points, 3).

        Equal, bit for bit, to stacking ``joint_positions(q[i])``. A class
        that defines ``_joint_positions_batch(q)`` next to its
        ``joint_positions`` (the closed-form arms: the same formulas over
        arrays) gets that; any other arm, or a subclass that overrides
        ``joint_positions`` alone, the row-by-row loop.
        """
        rows = np.asarray(q, dtype=float)
        if rows.ndim != 2 or rows.shape[1] != self.n:
            raise InputError(f"q must be a k x {self.n} array, got shape {rows.shape}")
        owner = next(c for c in type(self).__mro__ if "joint_positions" in c.__dict__)
        batch = owner.__dict__.get("_joint_positions_batch")
        if batch is not None and np.isfinite(rows).all():  # a non-finite row: the loop raises joint_positions' error
            return batch(self, rows)
        if len(rows) == 0:
            return np.zeros((0, len(self.joint_positions(self.default_state())), 3))
        return np.array([self.joint_positions(r) for r in rows])

    @abstractmethod
    def tool_pose(self, q: Any) -> np.ndarray:
        """The task-space vector chi (tool position, and orientation for 3 joints)."""

    @abstractmethod
    def jacobian(self, q: Any) -> np.ndarray:
        """J(q) = d chi / d q, task_dim x n."""

    @abstractmethod
    def jdot_qd(self, q: Any, qd: Any) -> np.ndarray:
        """The term Jdot(q, qd) qd (so that chi_dd = J qdd + Jdot qd)."""

    def reach(self) -> float:
        """Distance from the base to the farthest tool point; for drawing."""
        return float(sum(self.link_lengths()))

    @abstractmethod
    def link_lengths(self) -> list[float]:
        """Lengths of the drawn links, base to tool."""
