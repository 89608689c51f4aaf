"""The planar two-link arm of Craig, Section 6.7 (the arm of Exercises 10.3, 10.4 and 10.8)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic import Field, field_validator

from .base import Arm, DomainError, InputError, ModelParams, as_vector

__all__ = ["TwoLinkParams", "TwoLinkArm", "check_joint_list", "two_link_ik"]


def check_joint_list(v: list[float], name: str, n: int) -> list[float]:
    """Require ``v`` to hold ``n`` finite non-negative numbers (one per joint); for validators."""
    if len(v) != n:
        raise ValueError(f"{name} must have {n} entries (one per joint), got {len(v)}")
    if any(not np.isfinite(x) or x < 0 for x in v):
        raise ValueError(f"{name} entries must be finite and >= 0, got {v}")
    return [float(x) for x in v]


def two_link_ik(x: float, y: float, l1: float, l2: float, elbow: str) -> tuple[float, float]:
    """Joint angles (theta1, theta2) that put the end of link 2 at (x, y).

    ``elbow="up"`` picks sin(theta2) <= 0: the elbow lies to the left of the
    directed line from the base to the target (above it for a target to the
    right of the base); ``"down"`` picks sin(theta2) >= 0.

    Raises
    ------
    InputError
        If ``elbow`` is not "up" or "down".
    DomainError
        If the target is farther than l1 + l2 or nearer than |l1 - l2|.
    """
    if elbow not in ("up", "down"):
        raise InputError(f"elbow must be 'up' or 'down', got {elbow!r}")
    r2 = x * x + y * y
    c2 = (r2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    # Round-off at the edge of the workspace (fully stretched or folded) is not "out of reach".
    if abs(c2) > 1.0 + 1e-12:
        r = np.sqrt(r2)
        raise DomainError(
            f"target ({x:.6g}, {y:.6g}) at distance {r:.6g} m is out of reach: "
            f"the arm reaches distances in [{abs(l1 - l2):.6g}, {l1 + l2:.6g}] m"
        )
    c2 = min(1.0, max(-1.0, c2))
    s2 = np.sqrt(1.0 - c2 * c2) * (-1.0 if elbow == "up" else 1.0)
    th2 = float(np.arctan2(s2, c2))
    th1 = float(np.arctan2(y, x) - np.arctan2(l2 * s2, l1 + l2 * c2))
    th1 = float(np.arctan2(np.sin(th1), np.cos(th1)))  # wrap into (-pi, pi]
    return th1, th2


class TwoLinkParams(ModelParams):
    l1: float = Field(0.5, gt=0, description="length of link 1 [m]")
    l2: float = Field(0.5, gt=0, description="length of link 2 [m]")
    m1: float = Field(2.0, gt=0, description="point mass at the distal end of link 1 [kg]")
    m2: float = Field(1.0, gt=0, description="point mass at the distal end of link 2 [kg]")
    g: float = Field(9.8, ge=0, description="gravitational acceleration, along -Y0 [m/s^2]")
    viscous: list[float] = Field(default_factory=lambda: [0.0, 0.0],
                                 description="viscous friction per joint, 2 entries >= 0 [N m s/rad]")
    coulomb: list[float] = Field(default_factory=lambda: [0.0, 0.0],
                                 description="Coulomb friction level per joint, 2 entries >= 0 [N m]")
    payload_mass: float = Field(0.0, ge=0, description="point payload at the tip; adds to m2 [kg]")

    @field_validator("viscous", "coulomb")
    @classmethod
    def _one_per_joint(cls, v: list[float], info) -> list[float]:
        return check_joint_list(v, info.field_name, 2)


class TwoLinkArm(Arm):
    """Two revolute joints in a vertical plane, point masses at the link ends (Craig, Sec. 6.7).

    theta1 is measured from X0, theta2 relative to link 1, and gravity acts
    along -Y0. With ``c2 = cos(theta2)``, ``s2 = sin(theta2)``,
    ``c12 = cos(theta1 + theta2)`` the terms of eq. 10.12 are::

        M = [[l2^2 m2 + 2 l1 l2 m2 c2 + l1^2 (m1 + m2),  l2^2 m2 + l1 l2 m2 c2],
             [l2^2 m2 + l1 l2 m2 c2,                      l2^2 m2             ]]
        V = [-m2 l1 l2 s2 thd2^2 - 2 m2 l1 l2 s2 thd1 thd2,  m2 l1 l2 s2 thd1^2]
        G = [m2 l2 g c12 + (m1 + m2) l1 g c1,  m2 l2 g c12]

    They follow from the Lagrangian with kinetic energy
    (1/2) m1 |v_elbow|^2 + (1/2) m2 |v_tip|^2 and potential
    m1 g l1 s1 + m2 g (l1 s1 + l2 s12). A payload at the tip adds to m2.
    """

    name = "two_link_arm"
    description = "Planar two-link arm with point masses at the link ends (Craig Sec. 6.7; eq. 10.12)"
    Params = TwoLinkParams
    coordinate_names = ("theta1", "theta2")
    task_dim = 2

    @property
    def n(self) -> int:
        return 2

    def _setup(self) -> None:
        p = self.params
        self._m2 = p.m2 + p.payload_mass
        self._h = self._m2 * p.l1 * p.l2          # coefficient of the cos/sin(theta2) coupling
        self._a22 = self._m2 * p.l2**2
        self._a11 = (p.m1 + self._m2) * p.l1**2
        self._viscous = np.array(p.viscous)
        self._coulomb = np.array(p.coulomb)

    # -- the terms of eq. 10.12 -----------------------------------------------------
    # Like every model's terms these take validated arrays (the public entry points
    # inverse_dynamics / forward_dynamics check them) and use math on scalars: they
    # run several times per simulation step.
    def mass_matrix(self, q: np.ndarray, qd: np.ndarray | None = None) -> np.ndarray:
        hc = self._h * math.cos(q[1])
        m12 = self._a22 + hc
        return np.array([[self._a22 + 2.0 * hc + self._a11, m12], [m12, self._a22]])

    def velocity_terms(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        hs = self._h * math.sin(q[1])
        return np.array([-hs * qd[1] * (qd[1] + 2.0 * qd[0]), hs * qd[0] ** 2])

    def gravity(self, q: np.ndarray) -> np.ndarray:
        p = self.params
        g2 = self._m2 * p.l2 * p.g * math.cos(q[0] + q[1])
        return np.array([g2 + (p.m1 + self._m2) * p.l1 * p.g * math.cos(q[0]), g2])

    def smooth_friction(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self._viscous * qd

    def coulomb_level(self) -> np.ndarray:
        return self._coulomb.copy()

    def potential_energy(self, q: Any) -> float:
        """m1 g y_elbow + (m2 + payload) g y_tip, zero with the arm horizontal."""
        q = as_vector(q, 2, "q")
        p = self.params
        y1 = p.l1 * np.sin(q[0])
        y2 = y1 + p.l2 * np.sin(q[0] + q[1])
        return float(p.g * (p.m1 * y1 + self._m2 * y2))

    # -- kinematics ---------------------------------------------------------------
    def joint_positions(self, q: Any) -> np.ndarray:
        """(n + 1) x 3 points: base, elbow (joint 2) and tip, which is the tool point."""
        q = as_vector(q, 2, "q")
        p = self.params
        elbow = p.l1 * np.array([np.cos(q[0]), np.sin(q[0])])
        tip = elbow + p.l2 * np.array([np.cos(q[0] + q[1]), np.sin(q[0] + q[1])])
        return np.array([[0.0, 0.0, 0.0], [*elbow, 0.0], [*tip, 0.0]])

    def _joint_positions_batch(self, q: np.ndarray) -> np.ndarray:
        """:meth:`joint_positions` of each row of q, (k, 2) -> (k, 3, 3), by the same operations."""
        p = self.params
        out = np.zeros((len(q), 3, 3))
        out[:, 1, 0] = p.l1 * np.cos(q[:, 0])
        out[:, 1, 1] = p.l1 * np.sin(q[:, 0])
        out[:, 2, 0] = out[:, 1, 0] + p.l2 * np.cos(q[:, 0] + q[:, 1])
        out[:, 2, 1] = out[:, 1, 1] + p.l2 * np.sin(q[:, 0] + q[:, 1])
        return out

    def tool_pose(self, q: Any) -> np.ndarray:
        """chi = (x, y) of the tip."""
        return self.joint_positions(q)[-1, :2]

    def jacobian(self, q: Any) -> np.ndarray:
        q = as_vector(q, 2, "q")
        p = self.params
        s1, c1 = np.sin(q[0]), np.cos(q[0])
        s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
        return np.array([[-p.l1 * s1 - p.l2 * s12, -p.l2 * s12],
                         [p.l1 * c1 + p.l2 * c12, p.l2 * c12]])

    def jdot_qd(self, q: Any, qd: Any) -> np.ndarray:
        q, qd = as_vector(q, 2, "q"), as_vector(qd, 2, "qd")
        p = self.params
        w1, w12 = qd[0], qd[0] + qd[1]
        # Centripetal acceleration of each link end, pointing back along the link.
        a1 = p.l1 * w1**2 * np.array([np.cos(q[0]), np.sin(q[0])])
        a2 = p.l2 * w12**2 * np.array([np.cos(q[0] + q[1]), np.sin(q[0] + q[1])])
        return -(a1 + a2)

    def inverse_kinematics(self, chi: Any, elbow: str = "up") -> np.ndarray:
        """Joint angles putting the tip at chi = (x, y); see :func:`two_link_ik` for ``elbow``.

        Raises
        ------
        DomainError
            If chi is out of reach.
        """
        chi = as_vector(chi, 2, "chi")
        p = self.params
        return np.array(two_link_ik(chi[0], chi[1], p.l1, p.l2, elbow))

    def link_lengths(self) -> list[float]:
        return [self.params.l1, self.params.l2]
