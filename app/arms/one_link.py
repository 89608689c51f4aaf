"""The one-link arm (inverted pendulum) of Example 10.3."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import Field

from .base import Arm, ModelParams, as_vector


class OneLinkParams(ModelParams):
    m: float = Field(1.0, gt=0, description="point mass at the distal end of the link [kg]")
    l: float = Field(1.0, gt=0, description="link length [m]")
    v: float = Field(0.0, ge=0, description="viscous friction coefficient [N m s/rad]")
    c: float = Field(0.0, ge=0, description="Coulomb friction level [N m]")
    g: float = Field(9.8, ge=0, description="gravitational acceleration [m/s^2]")
    payload_mass: float = Field(0.0, ge=0, description="point payload at the link tip [kg]")


class OneLinkArm(Arm):
    """One rotational joint, mass m at distance l (Example 10.3, eq. 10.6)::

        tau = m l^2 thdd + v thd + c sgn(thd) + m l g cos(th)

    theta is measured from the horizontal, so gravity torque is largest at
    theta = 0 and pi. A payload adds to the tip mass.
    """

    name = "one_link_arm"
    description = "One-link arm with viscous and Coulomb friction and gravity (Example 10.3, eq. 10.6)"
    Params = OneLinkParams
    coordinate_names = ("theta",)
    task_dim = 2

    @property
    def n(self) -> int:
        return 1

    def _setup(self) -> None:
        p = self.params
        self._m = p.m + p.payload_mass

    def mass_matrix(self, q: np.ndarray, qd: np.ndarray | None = None) -> np.ndarray:
        return np.array([[self._m * self.params.l**2]])

    def velocity_terms(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return np.zeros(1)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        p = self.params
        return np.array([self._m * p.l * p.g * np.cos(q[0])])

    def smooth_friction(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self.params.v * qd

    def coulomb_level(self) -> np.ndarray:
        return np.array([self.params.c])

    def potential_energy(self, q: Any) -> float:
        q = as_vector(q, 1, "q")
        p = self.params
        return float(self._m * p.g * p.l * np.sin(q[0]))

    # -- kinematics ---------------------------------------------------------------
    def joint_positions(self, q: Any) -> np.ndarray:
        q = as_vector(q, 1, "q")
        l = self.params.l
        return np.array([[0.0, 0.0, 0.0], [l * np.cos(q[0]), l * np.sin(q[0]), 0.0]])

    def _joint_positions_batch(self, q: np.ndarray) -> np.ndarray:
        """:meth:`joint_positions` of each row of q, (k, 1) -> (k, 2, 3), by the same operations."""
        l = self.params.l
        out = np.zeros((len(q), 2, 3))
        out[:, 1, 0] = l * np.cos(q[:, 0])
        out[:, 1, 1] = l * np.sin(q[:, 0])
        return out

    def tool_pose(self, q: Any) -> np.ndarray:
        return self.joint_positions(q)[-1, :2]

    def jacobian(self, q: Any) -> np.ndarray:
        q = as_vector(q, 1, "q")
        l = self.params.l
        return np.array([[-l * np.sin(q[0])], [l * np.cos(q[0])]])

    def jdot_qd(self, q: Any, qd: Any) -> np.ndarray:
        q, qd = as_vector(q, 1, "q"), as_vector(qd, 1, "qd")
        l = self.params.l
        return -l * qd[0] ** 2 * np.array([np.cos(q[0]), np.sin(q[0])])

    def link_lengths(self) -> list[float]:
        return [self.params.l]
