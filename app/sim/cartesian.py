"""Cartesian paths for the tool point and their conversion to joint trajectories (Section 10.8).

A Cartesian path gives the task vector chi_d(t) -- (x, y) of the tool point
for the two-link arm, (x, y, phi) for the three-link arm -- with its first
two time derivatives. Two shapes are provided, each moved along by a smooth
time scaling s(t) from 0 to 1 (quintic or cycloidal, both with zero
velocity and acceleration at the ends):

* ``cartesian_line``: chi_d = start + s(t) (end - start): a straight line
  for the tool point and, for three components, a linear profile of phi;
* ``cartesian_circle``: the tool point on a circle, the angle advancing by
  s(t) times ``sweep`` (``time_scaling="linear"`` instead goes round at a
  constant rate for ever, a periodic path), with an optional linear phi.

Trajectory conversion (Fig. 10.10) turns chi_d into joint values:

* analytically by eq. 10.52: Theta_d = INVKIN(chi_d), Thetad_d = J^-1 chid_d,
  Thetadd_d = J^-1 (chidd_d - Jdot Thetad_d) (the same as the book's
  d/dt(J^-1) chid_d + J^-1 chidd_d);
* numerically from the inverse kinematics alone, by first and second
  differences of step h: *backward* (causal, what a controller running
  alongside the path can do; the first difference lags by h/2 and the second
  by h, and sensor-like noise on chi of std sigma is amplified to std
  ~ sqrt(2) sigma_q / h and sqrt(6) sigma_q / h^2) or *central* (non-causal,
  possible when the whole path is planned ahead; no lag, error O(h^2)).

The ``"cartesian"`` trajectory type wraps a path, the arm's link lengths, the
elbow choice and the conversion method into a joint trajectory that the
simulator, the joint-space laws and the scenario document accept; it also
offers ``task_evaluate_many``, from which the Cartesian laws read the path
itself. It carries its own link lengths (defaults: the three-link arm's
0.5, 0.5, 0.2 m; l3 only matters for a three-component path) because a
trajectory is validated without the model; :func:`cartesian_trajectory_for`
builds one with a model's own lengths, which is how a document should be made.

An arm this module has no inverse kinematics for -- a redundant one, whose
INVKIN has infinitely many solutions (the PUMA 560's tool point (x, y, z)
with six joints), or any serial chain -- takes the path with a joint
``posture`` instead: no trajectory conversion is made, the joint desired
values are the posture held (zero velocity and acceleration), and the path
is the model's task vector chi itself (its components those of the model's
``tool_pose``: (x, y, z) for task ``"position"``). Only the Cartesian laws
follow such a path (they read it, Fig. 10.14, and servo the posture in the
null space); a joint-space law holds the posture. The path should start at
the posture's tool point K(q_0) (:func:`posture_trajectory_for` builds it so).

This module does not import :mod:`app.sim.trajectories` (which lists the
``"cartesian"`` type in its union and so imports this one); the trajectory
class reproduces its interface: ``dim``, ``duration``, ``evaluate``,
``evaluate_many``.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, ClassVar, Literal, Optional, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, model_validator

from app.arms.base import Arm, DomainError, InputError
from app.arms.three_link import ThreeLinkArm
from app.arms.two_link import TwoLinkArm

__all__ = ["TimeScaling", "time_scaling", "CartesianPath", "CartesianLine", "CartesianCircle",
           "CartesianPathSpec", "CARTESIAN_PATHS", "parse_cartesian_path", "kinematic_arm",
           "inverse_kinematics_path", "convert_analytic", "convert_by_differences", "CartesianTrajectory",
           "cartesian_trajectory_for", "posture_trajectory_for"]

_BIG = 1e6
Finite = Annotated[float, Field(allow_inf_nan=False, ge=-_BIG, le=_BIG)]
TimeScaling = Literal["quintic", "cycloidal"]
Conversion = Literal["analytic", "backward_difference", "central_difference"]


def _times(t: Any) -> np.ndarray:
    arr = np.asarray(t, dtype=float)
    if arr.ndim > 1:
        raise InputError(f"t must be a scalar or a 1-D array of times, got shape {arr.shape}")
    arr = arr.reshape(-1)
    if not np.all(np.isfinite(arr)):
        raise InputError("t must hold finite times (no NaN or inf)")
    return arr


def time_scaling(kind: str, t: np.ndarray, duration: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s(t), sdot, sddot of a rest-to-rest time scaling over [0, duration], held outside.

    ``"quintic"``: s = 10 u^3 - 15 u^4 + 6 u^5, u = t / T (the quintic of
    Craig Sec. 7.3 with zero end velocities and accelerations);
    ``"cycloidal"``: s = u - sin(2 pi u) / (2 pi); ``"linear"``: s = t / T,
    unbounded (constant rate, for periodic paths).
    """
    T = float(duration)
    if kind == "linear":
        return t / T, np.full_like(t, 1.0 / T), np.zeros_like(t)
    u = np.clip(t / T, 0.0, 1.0)
    inside = (t > 0) & (t < T)
    if kind == "quintic":
        s = u**3 * (10 - 15 * u + 6 * u * u)
        sd = 30 * u * u * (1 - u) ** 2 / T
        sdd = 60 * u * (1 - u) * (1 - 2 * u) / T**2
    elif kind == "cycloidal":
        s = u - np.sin(2 * np.pi * u) / (2 * np.pi)
        sd = (1 - np.cos(2 * np.pi * u)) / T
        sdd = 2 * np.pi * np.sin(2 * np.pi * u) / T**2
    else:
        raise InputError(f"time_scaling must be 'quintic', 'cycloidal' or 'linear', got {kind!r}")
    return s, np.where(inside, sd, 0.0), np.where(inside, sdd, 0.0)


class _Frozen(BaseModel):
    """Frozen data with derived arrays in private attributes (compared by fields only)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other) and self.__dict__ == other.__dict__  # type: ignore[union-attr]

    def __hash__(self) -> int:
        return hash((type(self), tuple(self.__dict__.values())))


class CartesianPath(_Frozen):
    """Base of the Cartesian paths: ``evaluate_many(t) -> (chi, chid, chidd)``, each (len(t), dim).

    Each path has the fields ``duration`` [s] (of the motion; held at rest
    afterwards unless the time scaling is ``"linear"``) and ``time_scaling``.
    """

    type: str
    description: ClassVar[str] = ""

    @property
    def dim(self) -> int:
        """Number of task components: 2 (x, y) or 3 (x, y, phi)."""
        raise NotImplementedError

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """chi_d, chid_d, chidd_d at one time ``t`` [s]."""
        a, b, c = self.evaluate_many(np.array([float(t)]))
        return a[0], b[0], c[0]

    def evaluate_many(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError


class CartesianLine(CartesianPath):
    """A straight line for the tool point (and a linear phi profile), rest to rest."""

    description: ClassVar[str] = "Straight line of the tool point from start to end (phi linear), smooth time scaling."

    type: Literal["cartesian_line"] = "cartesian_line"
    start: tuple[Finite, ...] = Field(min_length=2, max_length=3,
                                      description="start (x, y) [m] or (x, y, phi) [m, m, rad]; with a "
                                                  "trajectory's 'posture', the model's chi, e.g. (x, y, z) [m]")
    end: tuple[Finite, ...] = Field(min_length=2, max_length=3, description="end point, same components as start")
    duration: float = Field(1.0, ge=1e-3, le=_BIG, allow_inf_nan=False, description="time to go from start to end [s]")
    time_scaling: TimeScaling = Field(
        "quintic", description="s(t): 'quintic' or 'cycloidal' (zero end velocity and acceleration)")

    _a: np.ndarray = PrivateAttr()
    _d: np.ndarray = PrivateAttr()

    @model_validator(mode="after")
    def _same_dim(self) -> "CartesianLine":
        if len(self.start) != len(self.end):
            raise ValueError(f"start and end must have the same components, got {len(self.start)} and {len(self.end)}")
        return self

    def model_post_init(self, context: Any) -> None:
        self._a = np.array(self.start, dtype=float)
        self._d = np.array(self.end, dtype=float) - self._a

    @property
    def dim(self) -> int:
        return len(self.start)

    def evaluate_many(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = _times(t)
        s, sd, sdd = time_scaling(self.time_scaling, t, self.duration)
        return self._a + s[:, None] * self._d, sd[:, None] * self._d, sdd[:, None] * self._d


class CartesianCircle(CartesianPath):
    """The tool point on a circle: angle start_angle + sweep s(t); optional linear phi."""

    description: ClassVar[str] = "Circle (or arc) of the tool point, smooth or constant-rate time scaling."

    type: Literal["cartesian_circle"] = "cartesian_circle"
    center: tuple[Finite, Finite] = Field(description="centre (x, y) [m]")
    radius: float = Field(gt=0, le=_BIG, allow_inf_nan=False, description="radius [m], > 0")
    start_angle: Finite = Field(0.0, description="angle of the start point about the centre, from +X0 [rad]")
    sweep: Finite = Field(2 * math.pi, description="angle swept over the duration [rad]; negative = clockwise")
    duration: float = Field(2.0, ge=1e-3, le=_BIG, allow_inf_nan=False, description="time for the sweep [s]")
    time_scaling: Literal["quintic", "cycloidal", "linear"] = Field(
        "quintic", description="'quintic'/'cycloidal': rest to rest over the duration; 'linear': constant rate, "
                               "repeating for ever (periodic; starts with a velocity step)")
    phi_start: Optional[Finite] = Field(None, description="tool orientation phi at the start [rad]; give it for the "
                                                          "three-link arm (makes chi = (x, y, phi))")
    phi_end: Optional[Finite] = Field(None, description="phi at the end of the sweep [rad] (default phi_start; "
                                                        "must equal it with 'linear')")

    @model_validator(mode="after")
    def _phi(self) -> "CartesianCircle":
        if self.phi_end is not None and self.phi_start is None:
            raise ValueError("phi_end needs phi_start")
        if self.sweep == 0:
            raise ValueError("sweep must not be 0")
        if self.time_scaling == "linear" and self.phi_end is not None and self.phi_end != self.phi_start:
            raise ValueError("with time_scaling 'linear' (periodic) phi must stay constant: omit phi_end")
        return self

    @property
    def dim(self) -> int:
        return 2 if self.phi_start is None else 3

    def evaluate_many(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = _times(t)
        s, sd, sdd = time_scaling(self.time_scaling, t, self.duration)
        ang = self.start_angle + self.sweep * s
        w, wd = self.sweep * sd, self.sweep * sdd
        c, sn = np.cos(ang), np.sin(ang)
        r, (cx, cy) = self.radius, self.center
        chi = np.column_stack([cx + r * c, cy + r * sn])
        chid = np.column_stack([-r * w * sn, r * w * c])
        chidd = np.column_stack([-r * wd * sn - r * w * w * c, r * wd * c - r * w * w * sn])
        if self.phi_start is not None:
            dphi = (self.phi_start if self.phi_end is None else self.phi_end) - self.phi_start
            chi = np.column_stack([chi, self.phi_start + dphi * np.clip(s, 0.0, 1.0)])
            chid = np.column_stack([chid, dphi * sd])
            chidd = np.column_stack([chidd, dphi * sdd])
        return chi, chid, chidd


#: The JSON form of a Cartesian path, selected by ``type``.
CartesianPathSpec = Annotated[Union[CartesianLine, CartesianCircle], Field(discriminator="type")]
CARTESIAN_PATHS: dict[str, type[CartesianPath]] = {"cartesian_line": CartesianLine, "cartesian_circle": CartesianCircle}


def parse_cartesian_path(data: Any) -> CartesianPath:
    """Validate a path description (dict) into its class; pydantic.ValidationError names the field."""
    if isinstance(data, CartesianPath):
        return data
    from pydantic import TypeAdapter
    return TypeAdapter(CartesianPathSpec).validate_python(data)


# -- conversion ------------------------------------------------------------------------------------

def kinematic_arm(dim: int, l1: float = 0.5, l2: float = 0.5, l3: float = 0.2) -> Arm:
    """The arm whose kinematics a path of ``dim`` components needs: two-link (2) or three-link (3)."""
    if dim == 2:
        return TwoLinkArm(l1=l1, l2=l2)
    if dim == 3:
        return ThreeLinkArm(l1=l1, l2=l2, l3=l3)
    raise InputError(f"a Cartesian path must have 2 (x, y) or 3 (x, y, phi) components, got {dim}")


def inverse_kinematics_path(arm: Arm, chi: np.ndarray, elbow: str = "up",
                            theta1_ref: Optional[float] = None) -> np.ndarray:
    """Theta_d = INVKIN(chi_d) row by row (eq. 10.52, first line), on one branch.

    theta1 is put within pi of ``theta1_ref`` (default: its value at the
    first row) so that a path crossing the -X0 axis does not jump by 2 pi;
    for the three-link arm theta3 follows, keeping phi. A path that winds
    around the base more than half a turn from its start still jumps.

    Raises
    ------
    DomainError
        If a point is out of reach (the message gives the row).
    """
    chi = np.atleast_2d(np.asarray(chi, dtype=float))
    out = np.empty((chi.shape[0], arm.n))
    for k, c in enumerate(chi):
        try:
            out[k] = arm.inverse_kinematics(c, elbow=elbow)
        except DomainError as exc:
            raise DomainError(f"inverse kinematics failed at sample {k} (chi = {np.round(c, 6).tolist()}): "
                              f"{exc}") from None
    ref = out[0, 0] if theta1_ref is None else theta1_ref
    shift = 2 * np.pi * np.round((ref - out[:, 0]) / (2 * np.pi))
    out[:, 0] += shift
    if arm.n == 3:
        out[:, 2] -= shift
    return out


def convert_analytic(arm: Arm, path: CartesianPath, t: Any, elbow: str = "up",
                     theta1_ref: Optional[float] = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint trajectory of a Cartesian path by eq. 10.52 at times ``t``.

    Theta_d = INVKIN(chi_d), Thetad_d = J^-1 chid_d, Thetadd_d = J^-1 (chidd_d - Jdot Thetad_d).

    Raises
    ------
    DomainError
        Out of reach, or J singular on the path (J^-1 does not exist there).
    """
    t = _times(t)
    chi, chid, chidd = path.evaluate_many(t)
    if theta1_ref is None:
        theta1_ref = float(inverse_kinematics_path(arm, path.evaluate(0.0)[0], elbow)[0, 0])
    q = inverse_kinematics_path(arm, chi, elbow, theta1_ref)
    qd, qdd = np.empty_like(q), np.empty_like(q)
    for k in range(t.size):
        j = arm.jacobian(q[k])
        if np.linalg.cond(j) > 1e12:
            raise DomainError(f"trajectory conversion (eq. 10.52): J is singular at t = {t[k]:.6g} s, "
                              f"q = {np.round(q[k], 6).tolist()}; J^-1 chid_d does not exist", q=q[k])
        qd[k] = np.linalg.solve(j, chid[k])
        qdd[k] = np.linalg.solve(j, chidd[k] - arm.jdot_qd(q[k], qd[k]))
    return q, qd, qdd


def convert_by_differences(arm: Arm, path: CartesianPath, t: Any, method: str = "backward", step: float = 1e-3,
                           elbow: str = "up", noise_std: Any = 0.0, seed: int = 0,
                           theta1_ref: Optional[float] = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint trajectory from the inverse kinematics alone, velocities and accelerations by differences.

    ``method="backward"`` (causal): qd(t) = (q(t) - q(t-h)) / h,
    qdd(t) = (q(t) - 2 q(t-h) + q(t-2h)) / h^2 -- they estimate qd(t - h/2)
    and qdd(t - h), i.e. lag the true values. ``"central"`` (non-causal):
    qd = (q(t+h) - q(t-h)) / 2h, qdd = (q(t+h) - 2 q(t) + q(t-h)) / h^2.

    Parameters
    ----------
    step
        h [s].
    noise_std
        Std of Gaussian noise added to each sample of chi (a number or one per
        component), like a sensor reading the path. With noise, ``t`` must be
        a uniform grid of spacing ``step``: each grid sample gets one noise
        draw (from ``numpy.random.default_rng(seed)``) shared by every
        difference that uses it. Without noise, any times are allowed (the
        path is sampled at t, t -+ h, t - 2h directly).

    Returns
    -------
    q, qd, qdd
        Arrays (len(t), n); q is the (noisy) inverse kinematics at t.
    """
    t = _times(t)
    h = float(step)
    if not (np.isfinite(h) and h > 0):
        raise InputError(f"step must be a finite positive time in s, got {step}")
    if method not in ("backward", "central"):
        raise InputError(f"method must be 'backward' or 'central', got {method!r}")
    if theta1_ref is None:
        theta1_ref = float(inverse_kinematics_path(arm, path.evaluate(0.0)[0], elbow)[0, 0])
    sigma = np.broadcast_to(np.asarray(noise_std, dtype=float), (path.dim,))
    if np.any(sigma < 0) or not np.all(np.isfinite(sigma)):
        raise InputError(f"noise_std must be finite and >= 0, got {np.asarray(noise_std).tolist()}")

    def ik(times: np.ndarray, noise: Optional[np.ndarray] = None) -> np.ndarray:
        chi = path.evaluate_many(times)[0]
        if noise is not None:
            chi = chi + noise
        return inverse_kinematics_path(arm, chi, elbow, theta1_ref)

    if np.any(sigma > 0):
        if t.size < 2 or not np.allclose(np.diff(t), h, rtol=1e-9, atol=1e-12 * max(1.0, abs(t[-1]))):
            raise InputError("with noise_std > 0, t must be a uniform grid whose spacing equals step")
        before, after = (2, 0) if method == "backward" else (1, 1)
        grid = t[0] + h * np.arange(-before, t.size + after)
        noise = np.random.default_rng(seed).standard_normal((grid.size, path.dim)) * sigma
        qg = ik(grid, noise)
        if method == "backward":
            q0, q1, q2 = qg[2:], qg[1:-1], qg[:-2]
            return q0, (q0 - q1) / h, (q0 - 2 * q1 + q2) / (h * h)
        qm, q0, qp = qg[:-2], qg[1:-1], qg[2:]
        return q0, (qp - qm) / (2 * h), (qp - 2 * q0 + qm) / (h * h)
    q0 = ik(t)
    if method == "backward":
        q1, q2 = ik(t - h), ik(t - 2 * h)
        return q0, (q0 - q1) / h, (q0 - 2 * q1 + q2) / (h * h)
    qm, qp = ik(t - h), ik(t + h)
    return q0, (qp - qm) / (2 * h), (qp - 2 * q0 + qm) / (h * h)


class CartesianTrajectory(_Frozen):
    """A joint trajectory obtained from a Cartesian path by trajectory conversion (Fig. 10.10).

    JSON example (three-link arm, a quarter circle with phi turning)::

        {"type": "cartesian",
         "path": {"type": "cartesian_circle", "center": [0.6, 0.2], "radius": 0.15,
                  "sweep": 1.57, "duration": 2.0, "phi_start": 0.0, "phi_end": 0.5},
         "conversion": "analytic"}
    """

    description: ClassVar[str] = ("Cartesian path of the tool converted to joint values: inverse kinematics plus "
                                  "eq. 10.52 or numerical differences.")

    type: Literal["cartesian"] = "cartesian"
    path: CartesianPathSpec = Field(description="the Cartesian path: a 'cartesian_line' or a 'cartesian_circle'")
    l1: float = Field(0.5, gt=0, le=100, allow_inf_nan=False, description="length of link 1 [m]; match the model's")
    l2: float = Field(0.5, gt=0, le=100, allow_inf_nan=False, description="length of link 2 [m]; match the model's")
    l3: float = Field(0.2, gt=0, le=100, allow_inf_nan=False,
                      description="tool length of the three-link arm [m] (used only for an (x, y, phi) path); "
                                  "match the model's")
    elbow: Literal["up", "down"] = Field(
        "up", description="inverse-kinematics branch: 'up' (sin theta2 <= 0) or 'down'")
    conversion: Conversion = Field(
        "analytic", description="'analytic' (eq. 10.52), 'backward_difference' (causal, lags) or "
                                "'central_difference' (non-causal, needs the path ahead)")
    step: float = Field(1e-3, ge=1e-6, le=1.0, allow_inf_nan=False,
                        description="difference step h for the numerical conversions [s]")
    posture: Optional[tuple[Finite, ...]] = Field(
        None, min_length=1, max_length=100,
        description="for an arm without this module's inverse kinematics (a redundant one such as the PUMA "
                    "560's tool point, any serial chain): its joint posture [rad or m], held as the joint desired "
                    "values instead of a trajectory conversion (l1, l2, l3, elbow, conversion and step are then "
                    "unused); the path is then the model's task vector chi and should start at the posture's "
                    "tool point. Only the Cartesian laws follow the path; they servo this posture in the null "
                    "space")

    _arm: Arm = PrivateAttr()
    _theta1: float = PrivateAttr()
    _posture: Optional[np.ndarray] = PrivateAttr(None)

    def model_post_init(self, context: Any) -> None:
        if self.posture is not None:   # no conversion: nothing to check without the model
            self._posture = np.array(self.posture, dtype=float)
            return
        self._arm = kinematic_arm(self.path.dim, self.l1, self.l2, self.l3)
        # Reachability is checked up front on a fine sampling of the path (the ends included).
        span = float(self.path.duration)
        if self.path.time_scaling == "linear":  # periodic: one full turn of the circle
            span *= max(1.0, 2 * np.pi / abs(self.path.sweep))
        ts = np.linspace(0.0, span, 401)
        try:
            q0 = inverse_kinematics_path(self._arm, self.path.evaluate(0.0)[0], self.elbow)
            inverse_kinematics_path(self._arm, self.path.evaluate_many(ts)[0], self.elbow)
        except DomainError as exc:
            raise ValueError(f"path: not reachable by an arm with links {self._arm.link_lengths()} m: {exc}") from None
        self._theta1 = float(q0[0, 0])
        if self.conversion == "analytic":   # J^-1 must exist along the path (eq. 10.52)
            try:
                convert_analytic(self._arm, self.path, ts, self.elbow, self._theta1)
            except DomainError as exc:
                raise ValueError(f"path: {exc}; keep the path away from the workspace boundary or use a "
                                 "difference conversion") from None

    @property
    def dim(self) -> int:
        """Number of joints (= number of task components, or of the posture's entries)."""
        return self.path.dim if self._posture is None else int(self._posture.size)

    @property
    def task_dim(self) -> int:
        """Number of components of the path, chi."""
        return self.path.dim

    @property
    def duration(self) -> Optional[float]:
        return None if self.path.time_scaling == "linear" else float(self.path.duration)

    def arm(self) -> Arm:
        """The kinematic arm used for the conversion (unit masses: only its kinematics matter).

        Raises
        ------
        InputError
            With a ``posture``: no conversion is made, so there is no such arm.
        """
        if self._posture is not None:
            raise InputError("a 'cartesian' trajectory with a posture makes no trajectory conversion (no arm)")
        return self._arm

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_d, qd_d, qdd_d) at time ``t`` [s]."""
        try:
            x = float(t)
        except (TypeError, ValueError):
            raise InputError(f"t must be a finite number of seconds, got {t!r}") from None
        a, b, c = self.evaluate_many(np.array([x]))
        return a[0], b[0], c[0]

    def evaluate_many(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint values at times ``t`` by the chosen conversion, arrays (len(t), dim)."""
        t = _times(t)
        if self._posture is not None:
            z = np.zeros((t.size, self._posture.size))
            return z + self._posture, z, z.copy()
        if self.conversion == "analytic":
            return convert_analytic(self._arm, self.path, t, self.elbow, self._theta1)
        method = "backward" if self.conversion == "backward_difference" else "central"
        return convert_by_differences(self._arm, self.path, t, method, self.step, self.elbow,
                                      theta1_ref=self._theta1)

    def task_evaluate_many(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The Cartesian path itself, (chi_d, chid_d, chidd_d), for the Cartesian laws."""
        return self.path.evaluate_many(_times(t))


def cartesian_trajectory_for(model: Arm, path: Any, *, elbow: str = "up", conversion: str = "analytic",
                             step: float = 1e-3) -> CartesianTrajectory:
    """A ``"cartesian"`` trajectory using ``model``'s own link lengths (two- or three-link arm).

    Raises
    ------
    InputError
        If the model is not a two- or three-link arm or the path has the wrong number of components.
    """
    path = parse_cartesian_path(path)
    if isinstance(model, TwoLinkArm) and path.dim == 2:
        lengths = {"l1": model.params.l1, "l2": model.params.l2}
    elif isinstance(model, ThreeLinkArm) and path.dim == 3:
        lengths = {"l1": model.params.l1, "l2": model.params.l2, "l3": model.params.l3}
    else:
        raise InputError(f"a {path.dim}-component Cartesian path needs the "
                         f"{'two' if path.dim == 2 else 'three'}-link arm, got {getattr(model, 'name', model)!r}")
    return CartesianTrajectory(path=path, elbow=elbow, conversion=conversion, step=step, **lengths)


def posture_trajectory_for(model: Arm, posture: Any, path: dict[str, Any]) -> CartesianTrajectory:
    """A ``"cartesian"`` trajectory with a ``posture`` whose path starts at the posture's tool point.

    ``path`` is a path document without its start: a ``cartesian_line`` gets ``start`` = K(q_0) (and keeps
    its ``end``), a ``cartesian_circle`` gets the ``center`` that puts its start point (at ``start_angle``)
    there. ``model``'s task vector must have 2 or 3 components (a path's).

    Raises
    ------
    InputError
        If the posture does not fit the model, or its task vector has more than 3 components.
    """
    from app.arms.base import as_vector

    q0 = as_vector(posture, model.n, "posture")
    chi0 = [float(x) for x in model.tool_pose(q0)]
    if not 2 <= len(chi0) <= 3:
        raise InputError(f"a Cartesian path has 2 or 3 components, but {getattr(model, 'name', model)!r}'s "
                         f"task vector has {len(chi0)}")
    doc = dict(path)
    if doc.get("type") == "cartesian_circle":
        ang, r = float(doc.get("start_angle", 0.0)), float(doc["radius"])
        doc["center"] = [chi0[0] - r * math.cos(ang), chi0[1] - r * math.sin(ang)]
        if len(chi0) == 3:
            doc["phi_start"] = chi0[2]
    else:
        doc["start"] = chi0
    return CartesianTrajectory(path=parse_cartesian_path(doc), posture=tuple(float(x) for x in q0))
