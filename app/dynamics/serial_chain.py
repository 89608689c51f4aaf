"""A general serial chain described by modified Denavit-Hartenberg parameters.

Any open chain of 1 to 12 revolute or prismatic joints, its links given by
Craig's (modified) DH parameters (ch. 3) and rigid-body inertias, is a plant
of eq. 10.12::

    tau = M(q) qdd + V(q, qd) + G(q) + F(q, qd)

All the dynamic terms come from one algorithm, the iterative Newton-Euler
formulation of Craig ch. 6 (eqs. 6.45-6.53, called RNEA below):

* ``V(q, qd) = RNEA(q, qd, 0)`` with gravity off,
* ``G(q) = RNEA(q, 0, 0)`` with gravity on,
* ``M(q)`` column by column, ``M e_j = RNEA(q, 0, e_j)`` with gravity off.

The chain is therefore a drop-in replacement for the closed-form arms
(:func:`two_link_chain`, :func:`three_link_chain` build chains equal to
``TwoLinkArm`` and ``ThreeLinkArm``) and a way to try the chapter's
controllers on arms that have no closed form.

Frames follow Craig: frame i is attached to link i, Z_i is the axis of joint
i, and the parameters of link i are (alpha_{i-1}, a_{i-1}, d_i, theta_i),
measured from frame i-1 to frame i (eq. 3.6). Joint variable q_i is
theta_i (minus a fixed offset) for a revolute joint and d_i (minus a fixed
offset) for a prismatic one.
"""

from __future__ import annotations

from typing import Any, Literal, Mapping, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from app.arms.base import Arm, InputError, ModelParams, as_vector

__all__ = [
    "MAX_LINKS",
    "LinkParams",
    "VisualShape",
    "SerialChainParams",
    "SerialChain",
    "planar_chain",
    "two_link_chain",
    "three_link_chain",
]

#: Largest number of links a chain may have (the sizes the app is tested for).
MAX_LINKS = 12

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]
Task = Literal["planar_position", "planar_pose", "position"]

_Z = np.array([0.0, 0.0, 1.0])   # the joint axis, Z_i, in its own frame
_ZERO3 = np.zeros(3)
_EYE3 = np.eye(3)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors (np.cross is several times slower on tiny arrays)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _point_inertia(r: np.ndarray) -> np.ndarray:
    """Inertia tensor of a unit point mass at r about the origin: |r|^2 E - r r^T."""
    return float(r @ r) * _EYE3 - np.outer(r, r)


class LinkParams(BaseModel):
    """One link: its modified DH parameters (Craig eq. 3.6), inertia and joint friction."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    alpha: float = Field(0.0, description="link twist alpha_{i-1}: angle from Z_{i-1} to Z_i about X_{i-1} [rad]")
    a: float = Field(0.0, description="link length a_{i-1}: distance from Z_{i-1} to Z_i along X_{i-1} [m]")
    d: float = Field(0.0, description=(
        "link offset d_i: distance from X_{i-1} to X_i along Z_i [m]; for a prismatic joint, "
        "its value at q_i = 0 (d_i = q_i + d)"))
    theta: float = Field(0.0, description=(
        "joint-angle offset [rad]: theta_i = q_i + theta for a revolute joint, the fixed "
        "theta_i for a prismatic one"))
    joint: Literal["revolute", "prismatic"] = Field("revolute", description="type of joint i")
    mass: float = Field(0.0, ge=0, description="mass of link i [kg], >= 0")
    com: Vec3 = Field((0.0, 0.0, 0.0), description="centre of mass of link i in frame i [m]")
    inertia: Mat3 = Field(((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), description=(
        "inertia tensor of link i about its centre of mass, in frame-i axes [kg m^2]; symmetric, "
        "positive semidefinite, principal moments obeying the triangle inequalities"))
    viscous: float = Field(0.0, ge=0, description="viscous friction of joint i, >= 0 [N m s/rad or N s/m]")
    coulomb: float = Field(0.0, ge=0, description="Coulomb friction level of joint i, >= 0 [N m or N]")

    @field_validator("inertia")
    @classmethod
    def _physical_inertia(cls, v: Mat3) -> Mat3:
        inertia = np.array(v, dtype=float)
        scale = max(1.0, float(np.max(np.abs(inertia))))
        tol = 1e-12 * scale
        if np.max(np.abs(inertia - inertia.T)) > tol:
            raise ValueError(f"inertia must be a symmetric 3x3 tensor, got {inertia.tolist()}")
        moments = np.linalg.eigvalsh(inertia)           # principal moments, ascending
        if moments[0] < -tol:
            raise ValueError(f"inertia must be positive semidefinite, principal moments {moments.tolist()}")
        # Each principal moment is a sum of two second moments of the mass
        # distribution, so no one may exceed the sum of the other two.
        if moments[0] + moments[1] < moments[2] - tol:
            raise ValueError(
                "inertia principal moments must obey the triangle inequality I1 + I2 >= I3, "
                f"got {moments.tolist()}")
        return v


class VisualShape(BaseModel):
    """A shape drawn with a link in the 3-D view (a URDF's box, cylinder or sphere visual); no dynamics."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    link: int = Field(ge=0, le=MAX_LINKS, description="the frame it moves with: 0 = the base (frame 0), i = link i")
    shape: Literal["box", "cylinder", "sphere"] = Field(description="what is drawn")
    size: Vec3 = Field(description="box: its extents along x, y, z; cylinder: (radius, length along z, unused); "
                                   "sphere: (radius, unused, unused) [m], each > 0 where used")
    xyz: Vec3 = Field((0.0, 0.0, 0.0), description="the shape's centre in the link's frame [m]")
    rpy: Vec3 = Field((0.0, 0.0, 0.0), description="its orientation in the link's frame: URDF roll, pitch, yaw [rad]")
    color: Optional[tuple[float, float, float, float]] = Field(None, description="RGBA, each in [0, 1]; None: the "
                                                                                 "view's link colour")

    @model_validator(mode="after")
    def _positive_size(self) -> "VisualShape":
        used = {"box": 3, "cylinder": 2, "sphere": 1}[self.shape]
        if any(not x > 0 for x in self.size[:used]):
            raise ValueError(f"size: a {self.shape} needs {used} positive number(s) first, got {list(self.size)}")
        if self.color is not None and any(not 0 <= c <= 1 for c in self.color):
            raise ValueError(f"color: RGBA values must be in [0, 1], got {list(self.color)}")
        return self

    def transform(self) -> np.ndarray:
        """The shape's 4 x 4 placement in its link's frame (URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll))."""
        from scipy.spatial.transform import Rotation  # late: only the 3-D view needs it, not every chain's user

        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("xyz", self.rpy).as_matrix()   # lower case: fixed axes, as URDF's rpy
        T[:3, 3] = self.xyz
        return T


def _two_link_links() -> list[LinkParams]:
    # The default chain: Craig's Sec. 6.7 arm, point masses at the distal link ends.
    return [LinkParams(mass=2.0, com=(0.5, 0.0, 0.0)), LinkParams(a=0.5, mass=1.0, com=(0.5, 0.0, 0.0))]


class SerialChainParams(ModelParams):
    """Parameters of a serial chain.

    With ``links`` omitted the chain is the planar two-link arm of Craig
    Sec. 6.7 (l1 = l2 = 0.5 m, m1 = 2 kg, m2 = 1 kg at the distal ends), and
    then an omitted ``tool`` defaults to (0.5, 0, 0), the end of link 2.
    """

    model_config = ConfigDict(allow_inf_nan=False)

    links: list[LinkParams] = Field(
        default_factory=_two_link_links, min_length=1, max_length=MAX_LINKS,
        description=f"the links, base to tool, 1 to {MAX_LINKS} of them")
    gravity: Vec3 = Field((0.0, -9.8, 0.0), description=(
        "gravitational acceleration in base-frame coordinates [m/s^2] (default: 9.8 along -Y0)"))
    tool: Vec3 = Field((0.0, 0.0, 0.0), description="tool point in the last link's frame [m]")
    payload_mass: float = Field(0.0, ge=0, description="point payload at the tool point, >= 0 [kg]")
    task: Optional[Task] = Field(None, description=(
        "task-space vector chi: 'planar_position' (x, y), 'planar_pose' (x, y, phi) -- both only "
        "for planar chains -- or 'position' (x, y, z); None picks (x, y) for a planar chain of "
        "1 or 2 links, (x, y, phi) for a longer planar chain and (x, y, z) otherwise"))

    @model_validator(mode="before")
    @classmethod
    def _default_tool(cls, data: Any) -> Any:
        if isinstance(data, Mapping) and "links" not in data and "tool" not in data:
            data = {**data, "tool": (0.5, 0.0, 0.0)}
        return data

    visuals: list[VisualShape] = Field(default_factory=list, max_length=500, description=(
        "shapes drawn with the links in the 3-D view (a URDF's visuals); the links themselves are always drawn"))

    @model_validator(mode="after")
    def _visuals_on_links(self) -> "SerialChainParams":
        for k, v in enumerate(self.visuals):
            if v.link > len(self.links):
                raise ValueError(f"visuals[{k}].link: {v.link} names no frame; the chain has frames 0..{len(self.links)}")
        return self

    @model_validator(mode="after")
    def _task_fits_chain(self) -> "SerialChainParams":
        if self.task in ("planar_position", "planar_pose") and not _is_planar(self.links):
            raise ValueError(
                f"task {self.task!r} needs a planar chain (all joints revolute, all alpha = 0); "
                "use task='position'")
        return self

    def is_planar(self) -> bool:
        """True if every joint is revolute with all Z axes parallel (all alpha = 0)."""
        return _is_planar(self.links)


def _is_planar(links: list[LinkParams]) -> bool:
    return all(link.joint == "revolute" and link.alpha == 0.0 for link in links)


class SerialChain(Arm):
    """An open chain of revolute and prismatic joints from modified DH parameters.

    Dynamics by the iterative Newton-Euler algorithm (Craig eqs. 6.45-6.53)::

        V(q, qd) = RNEA(q, qd, 0), gravity off
        G(q)     = RNEA(q, 0, 0), gravity on (base accelerated by -gravity)
        M(q) e_j = RNEA(q, 0, e_j), gravity off (n passes, one per column)
        F(q, qd) = viscous * qd + coulomb * sgn(qd)

    The payload, a point mass at the tool point, is folded into the last
    link's mass, centre of mass and inertia (parallel axes) once in
    ``_setup``.

    The task vector chi (eq. 10.53) depends on ``params.task``: (x, y) or
    (x, y, phi) of the tool point for a planar chain, phi being the sum of
    the joint angles; (x, y, z) otherwise. ``task_dim``, ``coordinate_names``
    ("theta_i" or "d_i") and ``angular`` are therefore set per instance.
    """

    name = "serial_chain"
    description = ("Serial chain from modified DH parameters, dynamics by iterative Newton-Euler "
                   "(Craig eqs. 3.6, 6.45-6.53; eq. 10.12)")
    Params = SerialChainParams
    coordinate_names = ("theta1", "theta2")
    task_dim = 2

    @property
    def n(self) -> int:
        return self._n

    def _setup(self) -> None:
        p: SerialChainParams = self.params  # type: ignore[assignment]
        links = p.links
        n = self._n = len(links)
        self._revolute = [link.joint == "revolute" for link in links]
        self._a = [link.a for link in links]
        self._ca = [np.cos(link.alpha) for link in links]
        self._sa = [np.sin(link.alpha) for link in links]
        self._d0 = [link.d for link in links]
        self._theta0 = [link.theta for link in links]
        self._gravity = np.array(p.gravity, dtype=float)
        self._tool = np.array(p.tool, dtype=float)
        self._viscous = np.array([link.viscous for link in links])
        self._coulomb = np.array([link.coulomb for link in links])

        # Mass properties; index i-1 holds link i.
        self._mass = [float(link.mass) for link in links]
        self._com = [np.array(link.com, dtype=float) for link in links]
        self._inertia = [0.5 * (np.array(link.inertia) + np.array(link.inertia).T) for link in links]

        # Fold the payload into link n: combined mass and centre of mass, and
        # the inertia about the new centre by the parallel-axis theorem.
        mp = p.payload_mass
        if mp > 0.0:
            m, c, inertia = self._mass[-1], self._com[-1], self._inertia[-1]
            total = m + mp
            c_new = (m * c + mp * self._tool) / total
            self._inertia[-1] = (inertia + m * _point_inertia(c - c_new)
                                 + mp * _point_inertia(self._tool - c_new))
            self._mass[-1], self._com[-1] = total, c_new

        planar = p.is_planar()
        self.task: Task = p.task or ("planar_position" if planar and n <= 2 else
                                     "planar_pose" if planar else "position")
        self.task_dim = {"planar_position": 2, "planar_pose": 3, "position": 3}[self.task]  # type: ignore[misc]
        self.coordinate_names = tuple(  # type: ignore[misc]
            f"theta{i + 1}" if rev else f"d{i + 1}" for i, rev in enumerate(self._revolute))
        self.angular = all(self._revolute)  # type: ignore[misc]
        # Frame 1's origin is fixed at the base when a_0 = 0 and d_1 = 0 (revolute joint 1).
        self._frame1_at_base = self._revolute[0] and self._a[0] == 0.0 and self._d0[0] == 0.0

    # -- kinematics: link transforms (eq. 3.6) -------------------------------------
    def _link_geometry(self, i: int, qi: float) -> tuple[np.ndarray, np.ndarray]:
        """Rotation ^{i-1}_i R and origin ^{i-1}P_i of frame i in frame i-1 (eq. 3.6); i is 1-based."""
        k = i - 1
        if self._revolute[k]:
            theta, d = qi + self._theta0[k], self._d0[k]
        else:
            theta, d = self._theta0[k], qi + self._d0[k]
        ct, st, ca, sa = np.cos(theta), np.sin(theta), self._ca[k], self._sa[k]
        rotation = np.array([[ct, -st, 0.0],
                             [st * ca, ct * ca, -sa],
                             [st * sa, ct * sa, ca]])
        origin = np.array([self._a[k], -sa * d, ca * d])
        return rotation, origin

    def _geometry(self, q: np.ndarray) -> tuple[list, list]:
        """Lists R, P indexed by frame number 1..n (index 0 unused): R[i] = ^{i-1}_i R, P[i] = ^{i-1}P_i."""
        R: list = [None]
        P: list = [None]
        for i in range(1, self._n + 1):
            rotation, origin = self._link_geometry(i, q[i - 1])
            R.append(rotation)
            P.append(origin)
        return R, P

    def link_transforms(self, q: Any) -> list[np.ndarray]:
        """The n homogeneous transforms ^{i-1}_i T, i = 1..n (eq. 3.6), each 4 x 4."""
        q = as_vector(q, self._n, "q")
        out = []
        for i in range(1, self._n + 1):
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = self._link_geometry(i, q[i - 1])
            out.append(T)
        return out

    def frame_poses(self, q: Any) -> np.ndarray:
        """(n + 1) x 4 x 4 array of ^0_i T, i = 0..n (frame 0 is the base)."""
        transforms = self.link_transforms(q)
        poses = np.empty((self._n + 1, 4, 4))
        poses[0] = np.eye(4)
        for i, T in enumerate(transforms, start=1):
            poses[i] = poses[i - 1] @ T
        return poses

    def _base_frames(self, q: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Rotations ^0_i R and origins ^0P_i for i = 0..n."""
        R, P = self._geometry(q)
        rotations, origins = [_EYE3], [_ZERO3]
        for i in range(1, self._n + 1):
            origins.append(origins[-1] + rotations[-1] @ P[i])
            rotations.append(rotations[-1] @ R[i])
        return rotations, origins

    def com_positions(self, q: Any) -> np.ndarray:
        """n x 3 centres of mass in the base frame (link n's includes the payload)."""
        q = as_vector(q, self._n, "q")
        rotations, origins = self._base_frames(q)
        return np.array([origins[i] + rotations[i] @ self._com[i - 1] for i in range(1, self._n + 1)])

    def tool_point(self, q: Any) -> np.ndarray:
        """The tool point in the base frame, (x, y, z)."""
        q = as_vector(q, self._n, "q")
        rotations, origins = self._base_frames(q)
        return origins[-1] + rotations[-1] @ self._tool

    def joint_positions(self, q: Any) -> np.ndarray:
        """Points to draw, k x 3 in the base frame: the base, the origins of frames 1..n, the tool point.

        The origin of frame 1 is left out when it is fixed at the base
        (revolute joint 1 with a_0 = d_1 = 0, as in the planar arms), giving
        n + 1 points; otherwise there are n + 2.
        """
        q = as_vector(q, self._n, "q")
        return self._joint_positions_batch(q[None, :])[0]

    def _joint_positions_batch(self, q: np.ndarray) -> np.ndarray:
        """:meth:`joint_positions` of each row of q, (k, n) -> (k, points, 3): the frames of eq. 3.6
        composed over all rows at once (``joint_positions`` is this on one row, so both agree bit for bit)."""
        k = len(q)
        # the columns X, Y, Z of ^0_i R, each (k, 3); ^{i-1}_i R of eq. 3.6 mixes them column by column
        x, y, z = (np.broadcast_to(e, (k, 3)) for e in _EYE3)
        origin = np.zeros((k, 3))
        points = [origin]
        first = 2 if self._frame1_at_base else 1
        for i in range(self._n):
            if self._revolute[i]:
                theta, d = q[:, i] + self._theta0[i], np.full(k, self._d0[i])
            else:
                theta, d = np.full(k, self._theta0[i]), q[:, i] + self._d0[i]
            ct, st = np.cos(theta)[:, None], np.sin(theta)[:, None]
            ca, sa = self._ca[i], self._sa[i]
            # origin_i = origin_{i-1} + R_{i-1} (a, -sa d, ca d)
            origin = origin + (self._a[i] * x + (-sa * d)[:, None] * y + (ca * d)[:, None] * z)
            y_rot = ca * y + sa * z                      # R_{i-1} (0, ca, sa)
            x, y, z = ct * x + st * y_rot, ct * y_rot - st * x, ca * z - sa * y
            if i + 1 >= first:
                points.append(origin)
        t = self._tool
        points.append(origin + (t[0] * x + t[1] * y + t[2] * z))
        return np.stack(points, axis=1)

    def link_lengths(self) -> list[float]:
        """Distances between consecutive points of :meth:`joint_positions` at q = 0."""
        points = self.joint_positions(np.zeros(self._n))
        return [float(x) for x in np.linalg.norm(np.diff(points, axis=0), axis=1)]

    def tool_pose(self, q: Any) -> np.ndarray:
        """chi: (x, y), (x, y, phi) or (x, y, z) of the tool point, by ``self.task``.

        phi is the sum of the joint angles theta_i (offsets included), the
        angle of X_n from X0 in a planar chain, kept unwrapped so that its
        derivative is the last row of the Jacobian.
        """
        q = as_vector(q, self._n, "q")
        x = self.tool_point(q)
        if self.task == "position":
            return x
        if self.task == "planar_position":
            return x[:2]
        return np.array([x[0], x[1], float(np.sum(q)) + float(np.sum(self._theta0))])

    def jacobian(self, q: Any) -> np.ndarray:
        """Geometric Jacobian J(q) = d chi / d q, task_dim x n.

        Column i of the linear part is Z_i x (p_tool - p_i) for a revolute
        joint and Z_i for a prismatic one (all in base coordinates); the
        angular row of a planar pose is 1 per revolute joint.
        """
        q = as_vector(q, self._n, "q")
        rotations, origins = self._base_frames(q)
        tool = origins[-1] + rotations[-1] @ self._tool
        linear = np.empty((3, self._n))
        for i in range(1, self._n + 1):
            z = rotations[i][:, 2]
            linear[:, i - 1] = _cross(z, tool - origins[i]) if self._revolute[i - 1] else z
        if self.task == "position":
            return linear
        if self.task == "planar_position":
            return linear[:2]
        return np.vstack([linear[:2], np.ones((1, self._n))])

    def jdot_qd(self, q: Any, qd: Any) -> np.ndarray:
        """Jdot(q, qd) qd, the task acceleration with qdd = 0 (chi_dd = J qdd + Jdot qd).

        Computed exactly by the outward Newton-Euler recursion (eqs.
        6.45-6.47) with qdd = 0 and gravity off: the acceleration of the tool
        point, and for a planar pose the angular acceleration about Z0.
        """
        q, qd = as_vector(q, self._n, "q"), as_vector(qd, self._n, "qd")
        R, P = self._geometry(q)
        omega, omega_dot, v_dot = self._outward(R, P, qd, np.zeros(self._n), _ZERO3)
        n = self._n
        # Tool point as a point fixed in link n (the form of eq. 6.48).
        a_tool = (_cross(omega_dot[n], self._tool) + _cross(omega[n], _cross(omega[n], self._tool))
                  + v_dot[n])
        R0n = _EYE3
        for i in range(1, n + 1):
            R0n = R0n @ R[i]
        a_tool = R0n @ a_tool
        if self.task == "position":
            return a_tool
        if self.task == "planar_position":
            return a_tool[:2]
        return np.array([a_tool[0], a_tool[1], (R0n @ omega_dot[n])[2]])

    # -- dynamics: iterative Newton-Euler (eqs. 6.45-6.53) ---------------------------
    def _outward(self, R: list, P: list, qd: np.ndarray, qdd: np.ndarray,
                 v_dot_0: np.ndarray) -> tuple[list, list, list]:
        """Outward iterations, i: 0 -> n-1, for frames 1..n (eqs. 6.45-6.47).

        Returns omega, omega_dot, v_dot indexed by frame 0..n, each in its
        own frame's coordinates. Frame 0 is at rest except for v_dot_0.
        """
        omega, omega_dot, v_dot = [_ZERO3], [_ZERO3], [v_dot_0]
        for i in range(self._n):
            Rt = R[i + 1].T                              # ^{i+1}_i R
            w, wd = Rt @ omega[i], Rt @ omega_dot[i]     # omega_i, omega_dot_i seen in frame i+1
            # eq. 6.47: acceleration of origin i+1 as a point of link i
            vd = Rt @ (_cross(omega_dot[i], P[i + 1])
                       + _cross(omega[i], _cross(omega[i], P[i + 1])) + v_dot[i])
            if self._revolute[i]:
                omega.append(w + qd[i] * _Z)                                  # eq. 6.45
                omega_dot.append(wd + _cross(w, qd[i] * _Z) + qdd[i] * _Z)    # eq. 6.46
            else:
                # Prismatic joint (Sec. 6.5): no added rotation; the sliding adds
                # Coriolis 2 omega x d_dot Z and the joint acceleration d_dd Z.
                omega.append(w)
                omega_dot.append(wd)
                vd = vd + 2.0 * _cross(w, qd[i] * _Z) + qdd[i] * _Z
            v_dot.append(vd)
        return omega, omega_dot, v_dot

    def _rnea(self, R: list, P: list, qd: np.ndarray, qdd: np.ndarray, v_dot_0: np.ndarray) -> np.ndarray:
        """Joint forces/torques without friction, by eqs. 6.45-6.53, on precomputed geometry."""
        n = self._n
        omega, omega_dot, v_dot = self._outward(R, P, qd, qdd, v_dot_0)

        # Outward, per link: COM acceleration and the inertial force and moment.
        F, N = [None], [None]
        for i in range(1, n + 1):
            P_c, I_c, m = self._com[i - 1], self._inertia[i - 1], self._mass[i - 1]
            v_c_dot = (_cross(omega_dot[i], P_c) + _cross(omega[i], _cross(omega[i], P_c))
                       + v_dot[i])                                           # eq. 6.48
            F.append(m * v_c_dot)                                            # eq. 6.49
            N.append(I_c @ omega_dot[i] + _cross(omega[i], I_c @ omega[i]))  # eq. 6.50

        # Inward iterations, i: n -> 1. Beyond link n is free space: f_{n+1} = n_{n+1} = 0.
        tau = np.empty(n)
        f_next, n_next = _ZERO3, _ZERO3
        R_next, P_next = _EYE3, _ZERO3
        for i in range(n, 0, -1):
            Rf = R_next @ f_next                                             # ^i_{i+1}R f_{i+1}
            f = Rf + F[i]                                                    # eq. 6.51
            n_i = (N[i] + R_next @ n_next + _cross(self._com[i - 1], F[i])
                   + _cross(P_next, Rf))                                     # eq. 6.52
            tau[i - 1] = n_i[2] if self._revolute[i - 1] else f[2]           # eq. 6.53 (n . Z or f . Z)
            f_next, n_next, R_next, P_next = f, n_i, R[i], P[i]
        return tau

    def rnea(self, q: Any, qd: Any, qdd: Any, gravity: bool = True) -> np.ndarray:
        """M(q) qdd + V(q, qd) (+ G(q) if ``gravity``) by iterative Newton-Euler, no friction.

        Gravity enters, as in Craig, by giving the base the acceleration
        -gravity (eqs. 6.45-6.53 with ^0 v_dot_0 = -g).
        """
        q = as_vector(q, self._n, "q")
        qd, qdd = as_vector(qd, self._n, "qd"), as_vector(qdd, self._n, "qdd")
        R, P = self._geometry(q)
        return self._rnea(R, P, qd, qdd, -self._gravity if gravity else _ZERO3)

    def mass_matrix(self, q: np.ndarray, qd: np.ndarray | None = None) -> np.ndarray:
        """M(q): column j is RNEA(q, 0, e_j) with gravity off (n Newton-Euler passes)."""
        q = as_vector(q, self._n, "q")
        R, P = self._geometry(q)
        zero = np.zeros(self._n)
        eye = np.eye(self._n)
        m = np.column_stack([self._rnea(R, P, zero, eye[j], _ZERO3) for j in range(self._n)])
        return 0.5 * (m + m.T)   # symmetric in exact arithmetic; remove the round-off asymmetry

    def velocity_terms(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """V(q, qd) = RNEA(q, qd, 0) with gravity off."""
        q, qd = as_vector(q, self._n, "q"), as_vector(qd, self._n, "qd")
        R, P = self._geometry(q)
        return self._rnea(R, P, qd, np.zeros(self._n), _ZERO3)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """G(q) = RNEA(q, 0, 0) with the base accelerated by -gravity."""
        q = as_vector(q, self._n, "q")
        R, P = self._geometry(q)
        zero = np.zeros(self._n)
        return self._rnea(R, P, zero, zero, -self._gravity)

    def inverse_dynamics(self, q: Any, qd: Any, qdd: Any) -> np.ndarray:
        """tau of eq. 10.12 in one Newton-Euler pass plus friction (no mass matrix formed)."""
        q = self._state(q, qd)
        qd, qdd = as_vector(qd, self._n, "qd"), as_vector(qdd, self._n, "qdd")
        self.check_domain(q, qd)
        R, P = self._geometry(q)
        return self._rnea(R, P, qd, qdd, -self._gravity) + self.friction(q, qd)

    def smooth_friction(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Viscous friction, viscous_i * qd_i."""
        return self._viscous * as_vector(qd, self._n, "qd")

    def coulomb_level(self) -> np.ndarray:
        return self._coulomb.copy()

    def potential_energy(self, q: Any) -> float:
        """P = -sum_i m_i g . p_ci (payload included), so that G = dP/dq.

        Zero when every centre of mass lies on the plane through the base
        origin normal to gravity (for the planar arms: the arm horizontal).
        """
        return float(-sum(m * (self._gravity @ p) for m, p in zip(self._mass, self.com_positions(q))))


# -- factories -------------------------------------------------------------------
def _per_joint(values: Any, n: int, name: str, default: float = 0.0) -> np.ndarray:
    if values is None:
        return np.full(n, default)
    v = np.asarray(values, dtype=float)
    if v.ndim == 0:
        v = np.full(n, float(v))
    return as_vector(v, n, name)


def planar_chain(lengths: Any, masses: Any, *, com: Any = None, izz: Any = None, viscous: Any = None,
                 coulomb: Any = None, g: float = 9.8, payload_mass: float = 0.0,
                 task: Optional[Task] = None) -> SerialChain:
    """A planar chain of revolute joints with parallel Z axes, gravity g along -Y0.

    Joint angles are measured from X0 for joint 1 and from the previous link
    for the others; link i runs from joint i to joint i+1 along X_i, the last
    one to the tool point.

    Parameters
    ----------
    lengths
        l_1..l_n [m]; a_{i-1} = l_{i-1} and the tool point is (l_n, 0, 0) in frame n.
    masses
        m_1..m_n [kg].
    com
        Distance of each link's centre of mass from its joint along X_i [m];
        default l_i (a point mass at the distal end).
    izz
        Moment of inertia of each link about its centre of mass, axis Z_i
        [kg m^2]; default 0. The tensor is diag(izz/2, izz, izz), a body
        symmetric about X_i (only izz matters for planar motion).
    viscous, coulomb
        Joint friction, a number for all joints or one per joint; default 0.
    g
        Gravitational acceleration along -Y0 [m/s^2].
    payload_mass
        Point mass at the tool point [kg].
    task
        As in :class:`SerialChainParams`.

    Raises
    ------
    InputError
        If a per-link list has the wrong length or a non-finite entry.
    """
    lengths = np.atleast_1d(np.asarray(lengths, dtype=float))
    n = lengths.size
    lengths = as_vector(lengths, n, "lengths")
    masses = as_vector(np.atleast_1d(np.asarray(masses, dtype=float)), n, "masses")
    com_x = lengths if com is None else _per_joint(com, n, "com")
    izz_v, viscous_v, coulomb_v = (_per_joint(izz, n, "izz"), _per_joint(viscous, n, "viscous"),
                                   _per_joint(coulomb, n, "coulomb"))
    links = [
        dict(alpha=0.0, a=float(lengths[i - 1]) if i > 0 else 0.0, d=0.0, theta=0.0, joint="revolute",
             mass=float(masses[i]), com=(float(com_x[i]), 0.0, 0.0),
             inertia=((0.5 * izz_v[i], 0.0, 0.0), (0.0, izz_v[i], 0.0), (0.0, 0.0, izz_v[i])),
             viscous=float(viscous_v[i]), coulomb=float(coulomb_v[i]))
        for i in range(n)
    ]
    return SerialChain(dict(links=links, gravity=(0.0, -float(g), 0.0), tool=(float(lengths[-1]), 0.0, 0.0),
                            payload_mass=float(payload_mass), task=task))


def _closed_form_params(params: Any, params_cls: type[ModelParams]) -> ModelParams:
    """Validate a closed-form model's parameters (a dict or its Params) with that model's rules."""
    if params is None:
        return params_cls()
    if isinstance(params, ModelParams):
        params = params.model_dump()
    if not isinstance(params, Mapping):
        raise InputError(f"params must be a dict or {params_cls.__name__}, got {type(params).__name__}")
    return params_cls(**params)


def two_link_chain(params: Mapping[str, Any] | ModelParams | None = None) -> SerialChain:
    """The chain equal to ``TwoLinkArm(params)`` (Craig Sec. 6.7): point masses at the link ends."""
    from app.arms.two_link import TwoLinkParams  # same layer; imported late to keep modules independent

    p = _closed_form_params(params, TwoLinkParams)
    return planar_chain([p.l1, p.l2], [p.m1, p.m2], viscous=p.viscous, coulomb=p.coulomb, g=p.g,
                        payload_mass=p.payload_mass)


def three_link_chain(params: Mapping[str, Any] | ModelParams | None = None) -> SerialChain:
    """The chain equal to ``ThreeLinkArm(params)`` (programming exercise, Part 10).

    Links 1 and 2 are point masses at their distal ends; link 3 has its
    centre of mass r3 along X3 and inertia diag(izz3/2, izz3, izz3) about it
    (diag(0.05, 0.1, 0.1) with the default izz3); the tool point and payload
    are l3 along X3.
    """
    from app.arms.three_link import ThreeLinkParams  # same layer; imported late

    p = _closed_form_params(params, ThreeLinkParams)
    return planar_chain([p.l1, p.l2, p.l3], [p.m1, p.m2, p.m3], com=[p.l1, p.l2, p.r3], izz=[0.0, 0.0, p.izz3],
                        viscous=p.viscous, coulomb=p.coulomb, g=p.g, payload_mass=p.payload_mass)
