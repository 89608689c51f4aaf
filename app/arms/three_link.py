"""The three-link planar arm of the book's programming exercise (Part 10)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic import Field, field_validator

from .base import Arm, ModelParams, as_vector
from .two_link import check_joint_list, two_link_ik

__all__ = ["ThreeLinkParams", "ThreeLinkArm"]


class ThreeLinkParams(ModelParams):
    l1: float = Field(0.5, gt=0, description="length of link 1 [m]")
    l2: float = Field(0.5, gt=0, description="length of link 2 [m]")
    l3: float = Field(0.2, gt=0, description=(
        "tool length from joint 3 to the tool point along X3 [m]; the book gives none, 0.2 m is our "
        "choice, used for kinematics, drawing and the payload position"))
    m1: float = Field(4.6, gt=0, description="point mass at the distal end of link 1 (at joint 2) [kg]")
    m2: float = Field(2.3, gt=0, description="point mass at the distal end of link 2 (at joint 3) [kg]")
    m3: float = Field(1.0, gt=0, description="mass of link 3 [kg]")
    izz3: float = Field(0.1, gt=0, description="moment of inertia of link 3 about its own centre of mass, "
                                                "axis normal to the plane [kg m^2]")
    r3: float = Field(0.0, description="offset of link 3's centre of mass from joint 3 along X3 [m] (book: 0)")
    g: float = Field(9.8, ge=0, description="gravitational acceleration, along -Y0 [m/s^2]")
    viscous: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0],
                                 description="viscous friction per joint, 3 entries >= 0 [N m s/rad]")
    coulomb: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0],
                                 description="Coulomb friction level per joint, 3 entries >= 0 [N m]")
    payload_mass: float = Field(0.0, ge=0, description="point payload at the tool point (l3 along X3) [kg]")

    @field_validator("viscous", "coulomb")
    @classmethod
    def _one_per_joint(cls, v: list[float], info) -> list[float]:
        return check_joint_list(v, info.field_name, 3)


class ThreeLinkArm(Arm):
    """Three revolute joints in a vertical plane (programming exercise, Part 10).

    Links 1 and 2 carry point masses m1, m2 at their distal ends (joints 2
    and 3). Link 3 and the payload form one rigid body pivoting at joint 3:
    mass ``mu3 = m3 + mp``, first moment ``s = m3 r3 + mp l3`` along X3 and
    inertia about joint 3 ``I = izz3 + m3 r3^2 + mp l3^2`` (parallel axes;
    izz3 is about link 3's own centre of mass). With ``mu = m2 + mu3`` (all
    mass at or beyond joint 3), the Lagrangian gives the terms of eq. 10.12::

        M33 = I
        M23 = I + s l2 c3
        M13 = I + s l2 c3 + s l1 c23
        M22 = I + mu l2^2 + 2 s l2 c3
        M12 = M22 + mu l1 l2 c2 + s l1 c23
        M11 = M22 + (m1 + mu) l1^2 + 2 mu l1 l2 c2 + 2 s l1 c23

    and, with ``h2 = l1 (mu l2 s2 + s s23)``, ``h3 = s (l1 s23 + l2 s3)``,
    ``k3 = s l2 s3``::

        V1 = -h2 thd2 (2 thd1 + thd2) - h3 thd3 (2 thd1 + 2 thd2 + thd3)
        V2 =  h2 thd1^2 - k3 thd3 (2 thd1 + 2 thd2 + thd3)
        V3 =  s l1 s23 thd1^2 + k3 (thd1 + thd2)^2
        G  =  g [(m1 + mu) l1 c1 + mu l2 c12 + s c123,  mu l2 c12 + s c123,  s c123]

    With the book's values (r3 = 0, no payload) s = 0: link 3 only adds its
    mass at joint 3 and its inertia izz3, and V3 = G3 = 0.
    """

    name = "three_link_arm"
    description = "Planar three-link arm of the programming exercise (Part 10; eq. 10.12)"
    Params = ThreeLinkParams
    coordinate_names = ("theta1", "theta2", "theta3")
    task_dim = 3

    @property
    def n(self) -> int:
        return 3

    def _setup(self) -> None:
        p = self.params
        mu3 = p.m3 + p.payload_mass
        self._s = p.m3 * p.r3 + p.payload_mass * p.l3          # first moment of body 3 about joint 3
        self._I = p.izz3 + p.m3 * p.r3**2 + p.payload_mass * p.l3**2
        self._mu = p.m2 + mu3                                     # mass carried at joint 3
        self._viscous = np.array(p.viscous)
        self._coulomb = np.array(p.coulomb)

    # -- the terms of eq. 10.12 (validated arrays in; see TwoLinkArm) ---------------
    def mass_matrix(self, q: np.ndarray, qd: np.ndarray | None = None) -> np.ndarray:
        p, s, inertia, mu = self.params, self._s, self._I, self._mu
        c2, c3, c23 = math.cos(q[1]), math.cos(q[2]), math.cos(q[1] + q[2])
        m33 = inertia
        m23 = inertia + s * p.l2 * c3
        m13 = m23 + s * p.l1 * c23
        m22 = inertia + mu * p.l2**2 + 2.0 * s * p.l2 * c3
        m12 = m22 + mu * p.l1 * p.l2 * c2 + s * p.l1 * c23
        m11 = m22 + (p.m1 + mu) * p.l1**2 + 2.0 * mu * p.l1 * p.l2 * c2 + 2.0 * s * p.l1 * c23
        return np.array([[m11, m12, m13], [m12, m22, m23], [m13, m23, m33]])

    def velocity_terms(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        p, s, mu = self.params, self._s, self._mu
        s2, s3, s23 = math.sin(q[1]), math.sin(q[2]), math.sin(q[1] + q[2])
        h2 = p.l1 * (mu * p.l2 * s2 + s * s23)
        h3 = s * (p.l1 * s23 + p.l2 * s3)
        k3 = s * p.l2 * s3
        d1, d2, d3 = float(qd[0]), float(qd[1]), float(qd[2])
        w3 = d3 * (2.0 * d1 + 2.0 * d2 + d3)
        return np.array([
            -h2 * d2 * (2.0 * d1 + d2) - h3 * w3,
            h2 * d1**2 - k3 * w3,
            s * p.l1 * s23 * d1**2 + k3 * (d1 + d2) ** 2,
        ])

    def gravity(self, q: np.ndarray) -> np.ndarray:
        p, s, mu = self.params, self._s, self._mu
        g3 = p.g * s * math.cos(q[0] + q[1] + q[2])
        g2 = p.g * mu * p.l2 * math.cos(q[0] + q[1]) + g3
        return np.array([g2 + p.g * (p.m1 + mu) * p.l1 * math.cos(q[0]), g2, g3])

    def smooth_friction(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self._viscous * qd

    def coulomb_level(self) -> np.ndarray:
        return self._coulomb.copy()

    def potential_energy(self, q: Any) -> float:
        """g times the sum of mass x height, zero with the arm horizontal."""
        q = as_vector(q, 3, "q")
        p = self.params
        y2 = p.l1 * np.sin(q[0])
        y3 = y2 + p.l2 * np.sin(q[0] + q[1])
        return float(p.g * (p.m1 * y2 + self._mu * y3 + self._s * np.sin(q.sum())))

    # -- kinematics ---------------------------------------------------------------
    def joint_positions(self, q: Any) -> np.ndarray:
        """(n + 1) x 3 points: base, joint 2, joint 3 and the tool point (l3 along X3)."""
        q = as_vector(q, 3, "q")
        angles = np.cumsum(q)
        lengths = np.array(self.link_lengths())
        steps = lengths[:, None] * np.column_stack([np.cos(angles), np.sin(angles)])
        pts = np.vstack([np.zeros(2), np.cumsum(steps, axis=0)])
        return np.column_stack([pts, np.zeros(4)])

    def _joint_positions_batch(self, q: np.ndarray) -> np.ndarray:
        """:meth:`joint_positions` of each row of q, (k, 3) -> (k, 4, 3), by the same operations."""
        angles = np.cumsum(q, axis=1)
        lengths = np.array(self.link_lengths())
        out = np.zeros((len(q), 4, 3))
        out[:, 1:, 0] = np.cumsum(lengths * np.cos(angles), axis=1)
        out[:, 1:, 1] = np.cumsum(lengths * np.sin(angles), axis=1)
        return out

    def tool_pose(self, q: Any) -> np.ndarray:
        """chi = (x, y, phi) of the tool point, phi = theta1 + theta2 + theta3."""
        q = as_vector(q, 3, "q")
        return np.array([*self.joint_positions(q)[-1, :2], q.sum()])

    def jacobian(self, q: Any) -> np.ndarray:
        q = as_vector(q, 3, "q")
        angles = np.cumsum(q)
        lengths = np.array(self.link_lengths())
        # Column j: motion of the tool when joint j turns alone, i.e. the sum over links j..3.
        dx = -lengths * np.sin(angles)
        dy = lengths * np.cos(angles)
        jx = np.cumsum(dx[::-1])[::-1]
        jy = np.cumsum(dy[::-1])[::-1]
        return np.vstack([jx, jy, np.ones(3)])

    def jdot_qd(self, q: Any, qd: Any) -> np.ndarray:
        q, qd = as_vector(q, 3, "q"), as_vector(qd, 3, "qd")
        angles, rates = np.cumsum(q), np.cumsum(qd)
        lengths = np.array(self.link_lengths())
        # Centripetal acceleration of each link, l_i w_i^2 back along the link; phi_dd has none.
        a = lengths * rates**2
        return np.array([-(a * np.cos(angles)).sum(), -(a * np.sin(angles)).sum(), 0.0])

    def inverse_kinematics(self, chi: Any, elbow: str = "up") -> np.ndarray:
        """Joint angles for chi = (x, y, phi).

        The wrist (joint 3) sits at the tool point minus l3 (cos phi, sin phi);
        theta1, theta2 place it by two-link inverse kinematics (``elbow`` as in
        :func:`app.arms.two_link.two_link_ik`) and theta3 = phi - theta1 -
        theta2, not wrapped, so that the returned pose has exactly this phi.

        Raises
        ------
        DomainError
            If the wrist point is out of reach of links 1 and 2.
        """
        chi = as_vector(chi, 3, "chi")
        p = self.params
        wx = chi[0] - p.l3 * np.cos(chi[2])
        wy = chi[1] - p.l3 * np.sin(chi[2])
        th1, th2 = two_link_ik(wx, wy, p.l1, p.l2, elbow)
        return np.array([th1, th2, chi[2] - th1 - th2])

    def link_lengths(self) -> list[float]:
        return [self.params.l1, self.params.l2, self.params.l3]
