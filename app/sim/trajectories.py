"""Desired joint trajectories: the time histories Theta_d, Theta_d-dot, Theta_d-ddot.

Every control law of the chapter is fed the desired position, velocity and
acceleration at each servo tick: the servo portion of eq. 10.15 (Section
10.4) needs all three, Theta_d-ddot being its feedforward term, and the
joint-based schemes are built on the assumption, restated at the opening of
Section 10.8, that these time histories are given. This module builds them
from a small JSON description, so that a scenario document can embed, e.g.::

    {"type": "sinusoid", "offset": [0.3, -0.5, 0.4],
     "amplitude": [0.5, 0.4, 0.3], "frequency": 0.5}

Each trajectory is a frozen pydantic model (pure data, JSON round-trippable);
the coefficients of its polynomials or spline are computed once after
validation and kept in private attributes, never per call. All the types
share the interface

* ``dim`` -- number of joints;
* ``evaluate(t) -> (q_d, qd_d, qdd_d)`` -- one time, three float vectors;
* ``evaluate_many(t) -> (Q, QD, QDD)`` -- vectorised, arrays of shape
  ``(len(t), dim)``, equal to :meth:`evaluate` row by row;
* ``duration`` -- the time after which the trajectory is constant (``None``
  for a periodic one).

A vector field may be written as a list, or as a plain number for a single
joint. The polynomial types (cubic, quintic) follow Craig, Introduction to
Robotics, Section 7.3 (cubic segments through via points, the via-velocity
heuristic, and higher-order polynomials); times are in seconds and joint
values in the joint's unit (rad or m).
"""

from __future__ import annotations

import bisect
import math
from typing import Annotated, Any, ClassVar, Literal, Optional, Union

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, PrivateAttr, TypeAdapter

from app.arms.base import InputError
from app.sim.cartesian import CartesianTrajectory

__all__ = [
    "Trajectory",
    "SetpointTrajectory",
    "StepTrajectory",
    "CubicTrajectory",
    "QuinticTrajectory",
    "SinusoidTrajectory",
    "SampledTrajectory",
    "TrajectorySpec",
    "TRAJECTORIES",
    "parse_trajectory",
    "via_velocities",
    "MAX_ABS_VALUE",
    "MAX_VIA_POINTS",
    "MAX_SAMPLES",
]

#: Bound on every joint value, velocity, acceleration and time (units of the field).
MAX_ABS_VALUE = 1e6
#: Most via points a cubic or quintic trajectory may have.
MAX_VIA_POINTS = 1000
#: Most samples a sampled trajectory may have.
MAX_SAMPLES = 10_000
#: Shortest segment of a cubic or quintic, s; shorter ones give coefficients ~ 1/T^5.
MIN_SEGMENT = 1e-6
#: Most joints a trajectory may have.
MAX_JOINTS = 1000
#: Highest sinusoid frequency, Hz (ten times a 1 kHz servo rate: already aliased).
MAX_FREQUENCY = 1e4

# -- field types ---------------------------------------------------------------

#: A finite number bounded by MAX_ABS_VALUE (JSON has no NaN; we refuse it too).
Finite = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_ABS_VALUE, le=MAX_ABS_VALUE)]


def _scalar_to_tuple(v: Any) -> Any:
    # A plain number stands for a one-element vector; store one form only so
    # that equality and the JSON round trip do not depend on how it was written.
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return (v,)
    if isinstance(v, np.generic) and not isinstance(v, np.bool_):
        return (v.item(),)
    if isinstance(v, np.ndarray):
        return tuple(v.reshape(-1).tolist()) if v.ndim <= 1 else v.tolist()
    return v


#: A joint vector: a list of finite numbers, or one number for a single joint.
Vector = Annotated[
    Annotated[tuple[Finite, ...], Field(min_length=1, max_length=MAX_JOINTS)],
    BeforeValidator(_scalar_to_tuple, json_schema_input_type=Union[
        Finite, Annotated[list[Finite], Field(min_length=1, max_length=MAX_JOINTS)]]),
]

#: A list of joint vectors (via points, samples).
VectorList = Annotated[
    tuple[Vector, ...],
    BeforeValidator(lambda v: v.tolist() if isinstance(v, np.ndarray) else v),
]


def _matrix(rows: tuple[tuple[float, ...], ...], name: str, dim: int | None = None) -> np.ndarray:
    """Stack vectors of one length into a (len(rows), dim) array; ValueError names the field."""
    lengths = sorted({len(r) for r in rows})
    if len(lengths) != 1:
        raise ValueError(f"every vector of {name} must have the same length (the number of joints), "
                         f"got lengths {lengths}")
    if dim is not None and lengths[0] != dim:
        raise ValueError(f"the vectors of {name} have length {lengths[0]} but the trajectory has "
                         f"{dim} joints")
    return np.array(rows, dtype=float).reshape(len(rows), lengths[0])


def _same_dim(**vectors: tuple[float, ...]) -> int:
    """The common length of the named vectors; ValueError naming them if they differ."""
    lengths = {k: len(v) for k, v in vectors.items()}
    if len(set(lengths.values())) != 1:
        listing = ", ".join(f"{k} has {n}" for k, n in lengths.items())
        raise ValueError(f"{' and '.join(lengths)} must have the same length (the number of joints): {listing}")
    return next(iter(lengths.values()))


def _times(t: Any) -> np.ndarray:
    """``t`` as a finite 1-D float array (for evaluate_many)."""
    arr = np.asarray(t, dtype=float)
    if arr.ndim > 1:
        raise InputError(f"t must be a scalar or a 1-D array of times, got shape {arr.shape}")
    arr = arr.reshape(-1)
    if not np.all(np.isfinite(arr)):
        raise InputError("t must hold finite times (no NaN or inf)")
    return arr


def _time(t: Any) -> float:
    """``t`` as a finite float (for evaluate)."""
    try:
        x = float(t)
    except (TypeError, ValueError):
        raise InputError(f"t must be a finite number of seconds, got {t!r}") from None
    if not math.isfinite(x):
        raise InputError(f"t must be a finite number of seconds, got {x}")
    return x


def via_velocities(points: np.ndarray, durations: np.ndarray) -> np.ndarray:
    """Default velocities at the via points (Craig, Sec. 7.3 heuristic).

    Zero at the first and last point. At an interior point, per joint: the
    average of the slopes of the straight lines joining it to its neighbours
    when the two slopes have the same sign, else zero (the path turns back
    there, or is flat on one side, so the joint should pause).

    Parameters
    ----------
    points
        (m + 1, dim) via points.
    durations
        (m,) segment durations, > 0.
    """
    slopes = np.diff(points, axis=0) / durations[:, None]
    v = np.zeros_like(points)
    left, right = slopes[:-1], slopes[1:]
    same_sign = left * right > 0
    v[1:-1] = np.where(same_sign, 0.5 * (left + right), 0.0)
    return v


class _Piecewise:
    """A held piecewise polynomial: segment i is sum_k c[i, k] (t - knots[i])^k.

    Constant at the first/last value (zero derivatives) outside
    [knots[0], knots[-1]]; segment i covers [knots[i], knots[i+1]), the last
    one includes its end so the end velocity is the one the user gave.
    """

    def __init__(self, knots: np.ndarray, coef: np.ndarray, first: np.ndarray, last: np.ndarray):
        # coef: (m, order + 1, dim), ascending powers in the local time s.
        m, k1, dim = coef.shape
        powers = np.arange(1, k1, dtype=float)[None, :, None]
        c1 = np.zeros_like(coef)
        c1[:, :-1] = coef[:, 1:] * powers
        c2 = np.zeros_like(coef)
        c2[:, :-1] = c1[:, 1:] * powers
        # Position, velocity and acceleration side by side, so one Horner pass
        # gives all three. The zero-padded top coefficients leave the results
        # bit-identical to separate passes (0 * s + a == a exactly).
        self.coef = np.ascontiguousarray(np.concatenate([coef, c1, c2], axis=2))
        if not np.all(np.isfinite(self.coef)):
            raise ValueError("the trajectory's coefficients overflow; lengthen the durations or "
                             "shrink the values")
        self.knots = knots
        self.knot_list = knots.tolist()  # bisect on a list is faster than on an array
        self.first, self.last = first, last
        self.dim = dim

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if t < self.knot_list[0]:
            return self.first.copy(), np.zeros(self.dim), np.zeros(self.dim)
        if t > self.knot_list[-1]:
            return self.last.copy(), np.zeros(self.dim), np.zeros(self.dim)
        i = min(bisect.bisect_right(self.knot_list, t) - 1, len(self.knot_list) - 2)
        s = t - self.knot_list[i]
        # Horner over the rows of segment i: the scalar twin of evaluate_many
        # (same operations in the same order, so the two agree bit for bit).
        c = self.coef[i]
        out = c[-1] * s + c[-2]
        for row in c[-3::-1]:
            out = out * s + row
        n = self.dim
        return out[:n], out[n:2 * n], out[2 * n:]

    def evaluate_many(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        i = np.clip(np.searchsorted(self.knots, t, side="right") - 1, 0, len(self.knots) - 2)
        s = (t - self.knots[i])[:, None]
        c = self.coef[i]  # (N, order + 1, 3 dim)
        out = c[:, -1] * s + c[:, -2]
        for j in range(c.shape[1] - 3, -1, -1):
            out = out * s + c[:, j]
        n = self.dim
        q, qd, qdd = out[:, :n], out[:, n:2 * n], out[:, 2 * n:]
        before, after = t < self.knots[0], t > self.knots[-1]
        q[before], q[after] = self.first, self.last
        for d in (qd, qdd):
            d[before | after] = 0.0
        return q, qd, qdd


# -- the trajectory types ------------------------------------------------------


class Trajectory(BaseModel):
    """Base of the desired-trajectory types: frozen data plus precomputed coefficients.

    Equality compares the fields only (the private coefficients are derived
    from them), so a JSON round trip gives an equal trajectory.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    type: str
    description: ClassVar[str] = ""

    _dim: int = PrivateAttr(0)

    def __eq__(self, other: object) -> bool:
        # pydantic would also compare the private numpy coefficients, which
        # has no truth value; they are functions of the fields anyway.
        return type(self) is type(other) and self.__dict__ == other.__dict__  # type: ignore[union-attr]

    def __hash__(self) -> int:
        return hash((type(self), tuple(self.__dict__.values())))

    @property
    def dim(self) -> int:
        """Number of joints."""
        return self._dim

    @property
    def duration(self) -> Optional[float]:
        """Time (s) after which the trajectory is constant; None if periodic."""
        raise NotImplementedError

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired (q_d, qd_d, qdd_d) at time ``t`` (s), each a float vector of length ``dim``.

        Raises
        ------
        InputError
            If ``t`` is not a finite number.
        """
        q, qd, qdd = self._eval_many(np.array([_time(t)]))
        return q[0], qd[0], qdd[0]

    def evaluate_many(self, t: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised :meth:`evaluate`: three arrays of shape ``(len(t), dim)``.

        Raises
        ------
        InputError
            If ``t`` is not a finite scalar or 1-D array.
        """
        return self._eval_many(_times(t))

    def _eval_many(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError


class SetpointTrajectory(Trajectory):
    """A constant goal q: zero desired velocity and acceleration.

    The regulation task of the PD-plus-gravity law of Section 10.7
    (eqs. 10.44-10.45), which moves the arm to a goal point and holds it.
    """

    description: ClassVar[str] = "Constant setpoint q_d = q, zero velocity and acceleration."

    type: Literal["setpoint"] = "setpoint"
    q: Vector = Field(description="Desired joint position (rad or m per joint).")

    _q: np.ndarray = PrivateAttr()

    def model_post_init(self, context: Any) -> None:
        self._q = np.array(self.q, dtype=float)
        self._dim = len(self.q)

    @property
    def duration(self) -> float:
        return 0.0

    def _eval_many(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        z = np.zeros((len(t), self._dim))
        return z + self._q, z, z.copy()


class StepTrajectory(Trajectory):
    """A step from ``q_initial`` to ``q_final`` at t = ``time``.

    q_d = q_initial for t < time and q_final for t >= time. A step is not
    differentiable: its true derivative is an impulse at the jump. We return
    zero velocity and acceleration everywhere, so a law with feedforward
    (eq. 10.15) sees only the position error; this is the classic step
    response test of a servo.
    """

    description: ClassVar[str] = "Step from q_initial to q_final at t = time; derivatives taken as zero."

    type: Literal["step"] = "step"
    q_initial: Vector = Field(description="Position before the step (rad or m per joint).")
    q_final: Vector = Field(description="Position from the step on (rad or m per joint).")
    time: float = Field(0.0, ge=0.0, le=MAX_ABS_VALUE, allow_inf_nan=False,
                        description="Step time, s, in [0, 1e6]; q_d = q_final for t >= time.")

    _q0: np.ndarray = PrivateAttr()
    _q1: np.ndarray = PrivateAttr()

    def model_post_init(self, context: Any) -> None:
        self._dim = _same_dim(q_initial=self.q_initial, q_final=self.q_final)
        self._q0 = np.array(self.q_initial, dtype=float)
        self._q1 = np.array(self.q_final, dtype=float)

    @property
    def duration(self) -> float:
        return self.time

    def _eval_many(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q = np.where((t >= self.time)[:, None], self._q1, self._q0)
        z = np.zeros((len(t), self._dim))
        return q, z, z.copy()


class _ViaPointTrajectory(Trajectory):
    """Shared fields and checks of the cubic and quintic via-point trajectories."""

    points: VectorList = Field(
        min_length=2, max_length=MAX_VIA_POINTS,
        description="Via points, start to goal, each a joint vector (rad or m); 2 to 1000 points. "
                    "The first is reached at t = 0.")
    durations: tuple[Annotated[float, Field(ge=MIN_SEGMENT, le=MAX_ABS_VALUE, allow_inf_nan=False)], ...] = Field(
        max_length=MAX_VIA_POINTS - 1,
        description="Duration of each segment, s, in [1e-6, 1e6]; one fewer than the points.")
    velocities: Optional[VectorList] = Field(
        None, max_length=MAX_VIA_POINTS,
        description="Joint velocities at the points (rad/s or m/s), one vector per point. Default: "
                    "zero at the ends; at an interior point the average of the neighbouring slopes "
                    "if they have the same sign, else zero (Craig Sec. 7.3).")

    _pw: _Piecewise = PrivateAttr()

    def _prepare(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Check the lengths; return knots, segment lengths, points and velocities."""
        p = _matrix(self.points, "points")
        if len(self.durations) != len(p) - 1:
            raise ValueError(f"durations must have one entry per segment: {len(p)} points need "
                             f"{len(p) - 1} durations, got {len(self.durations)}")
        knots = np.concatenate([[0.0], np.cumsum(self.durations)])
        # Segment lengths as the knots hold them, so that at t = knots[i + 1]
        # the local time equals the length used in the coefficients.
        h = np.diff(knots)
        if self.velocities is None:
            v = via_velocities(p, h)
        else:
            if len(self.velocities) != len(p):
                raise ValueError(f"velocities must have one vector per point: {len(p)} points, "
                                 f"got {len(self.velocities)} velocities")
            v = _matrix(self.velocities, "velocities", p.shape[1])
        self._dim = p.shape[1]
        return knots, h, p, v

    @property
    def duration(self) -> float:
        return float(self._pw.knots[-1])

    def _eval_many(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self._pw.evaluate_many(t)

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        # Scalar fast path (one call per servo tick); same float operations
        # as the vectorised path, so the two agree to rounding.
        return self._pw.evaluate(_time(t))

    @property
    def via_times(self) -> np.ndarray:
        """Times (s) at which the via points are reached."""
        return self._pw.knots.copy()

    @property
    def point_velocities(self) -> np.ndarray:
        """Velocities at the via points, given or derived, shape (points, dim)."""
        return self._v.copy()  # type: ignore[attr-defined]


class CubicTrajectory(_ViaPointTrajectory):
    """Cubic segments through via points (Craig, Sec. 7.3).

    Between via points i and i+1 (duration T, h = p1 - p0, end velocities
    v0, v1) the segment is a0 + a1 s + a2 s^2 + a3 s^3 with

        a0 = p0, a1 = v0, a2 = 3 h / T^2 - (2 v0 + v1) / T,
        a3 = -2 h / T^3 + (v0 + v1) / T^2,

    so position and velocity are continuous at the via points, the
    acceleration in general is not. Before t = 0 the first point is held,
    after the last segment the last point (zero velocity).
    """

    description: ClassVar[str] = "Cubic segments through via points (Craig Sec. 7.3), optional via velocities."

    type: Literal["cubic"] = "cubic"

    _v: np.ndarray = PrivateAttr()

    def model_post_init(self, context: Any) -> None:
        knots, T, p, v = self._prepare()
        T = T[:, None]
        h, v0, v1 = p[1:] - p[:-1], v[:-1], v[1:]
        coef = np.stack([p[:-1], v0,
                         3 * h / T**2 - (2 * v0 + v1) / T,
                         -2 * h / T**3 + (v0 + v1) / T**2], axis=1)
        self._v = v
        self._pw = _Piecewise(knots, coef, p[0], p[-1])


class QuinticTrajectory(_ViaPointTrajectory):
    """Quintic segments through via points with given velocities and accelerations (Craig, Sec. 7.3).

    Each segment matches position, velocity and acceleration at both ends
    (six conditions, six coefficients), so the desired acceleration -- the
    feedforward term of eq. 10.15 -- is continuous at the via points. With
    s the time in the segment, T its duration, h = p1 - p0:

        a0 = p0, a1 = v0, a2 = A0 / 2,
        a3 = (20 h - (8 v1 + 12 v0) T - (3 A0 - A1) T^2) / (2 T^3),
        a4 = (-30 h + (14 v1 + 16 v0) T + (3 A0 - 2 A1) T^2) / (2 T^4),
        a5 = (12 h - 6 (v1 + v0) T + (A1 - A0) T^2) / (2 T^5).
    """

    description: ClassVar[str] = ("Quintic segments through via points (Craig Sec. 7.3): continuous "
                                   "position, velocity and acceleration.")

    type: Literal["quintic"] = "quintic"
    accelerations: Optional[VectorList] = Field(
        None, max_length=MAX_VIA_POINTS,
        description="Joint accelerations at the points (rad/s^2 or m/s^2), one vector per point; "
                    "default zero.")

    _v: np.ndarray = PrivateAttr()
    _a: np.ndarray = PrivateAttr()

    def model_post_init(self, context: Any) -> None:
        knots, T, p, v = self._prepare()
        if self.accelerations is None:
            a = np.zeros_like(p)
        else:
            if len(self.accelerations) != len(p):
                raise ValueError(f"accelerations must have one vector per point: {len(p)} points, "
                                 f"got {len(self.accelerations)} accelerations")
            a = _matrix(self.accelerations, "accelerations", p.shape[1])
        T = T[:, None]
        h, v0, v1, a0, a1 = p[1:] - p[:-1], v[:-1], v[1:], a[:-1], a[1:]
        coef = np.stack([
            p[:-1], v0, a0 / 2,
            (20 * h - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T**2) / (2 * T**3),
            (-30 * h + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T**2) / (2 * T**4),
            (12 * h - 6 * (v1 + v0) * T + (a1 - a0) * T**2) / (2 * T**5),
        ], axis=1)
        self._v, self._a = v, a
        self._pw = _Piecewise(knots, coef, p[0], p[-1])

    @property
    def point_accelerations(self) -> np.ndarray:
        """Accelerations at the via points, given or zero, shape (points, dim)."""
        return self._a.copy()


_Hz = Annotated[float, Field(ge=0.0, le=MAX_FREQUENCY, allow_inf_nan=False)]


class SinusoidTrajectory(Trajectory):
    """q_d = offset + amplitude sin(2 pi frequency t + phase), per joint.

    Derivatives are analytic: qd_d = amplitude w cos(.), qdd_d = -amplitude
    w^2 sin(.), w = 2 pi frequency. ``frequency`` and ``phase`` may be one
    number for all joints or one per joint.
    """

    description: ClassVar[str] = "Sinusoid offset + amplitude sin(2 pi f t + phase) per joint."

    type: Literal["sinusoid"] = "sinusoid"
    offset: Vector = Field(description="Centre of the oscillation (rad or m per joint).")
    amplitude: Vector = Field(description="Amplitude (rad or m per joint), |value| <= 1e6.")
    frequency: Annotated[
        Annotated[tuple[_Hz, ...], Field(min_length=1, max_length=MAX_JOINTS)],
        BeforeValidator(_scalar_to_tuple, json_schema_input_type=Union[
            _Hz, Annotated[list[_Hz], Field(min_length=1, max_length=MAX_JOINTS)]]),
    ] = Field(description="Frequency, Hz, in [0, 1e4]: one number for all joints or one per joint.")
    phase: Vector = Field((0.0,), description="Phase, rad: one number for all joints or one per joint. Default 0.")

    _c: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] = PrivateAttr()

    def model_post_init(self, context: Any) -> None:
        n = _same_dim(offset=self.offset, amplitude=self.amplitude)
        for name in ("frequency", "phase"):
            if len(getattr(self, name)) not in (1, n):
                raise ValueError(f"{name} must be one number or one per joint ({n}), "
                                 f"got {len(getattr(self, name))} values")
        w = 2 * np.pi * np.broadcast_to(np.array(self.frequency), (n,))
        phi = np.broadcast_to(np.array(self.phase), (n,)).astype(float)
        amp = np.array(self.amplitude)
        self._dim = n
        self._c = (np.array(self.offset), w, phi, amp)

    @property
    def duration(self) -> Optional[float]:
        # A sinusoid with no motion on any joint is a setpoint; otherwise periodic.
        _, w, _, amp = self._c
        return 0.0 if np.all(w * amp == 0) else None

    def _eval_many(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        off, w, phi, amp = self._c
        arg = w * t[:, None] + phi
        s, c = np.sin(arg), np.cos(arg)
        return off + amp * s, amp * w * c, -amp * w**2 * s


class SampledTrajectory(Trajectory):
    """User samples (t, q) interpolated by a C2 cubic spline (scipy CubicSpline).

    The spline passes through every sample and has continuous position,
    velocity and acceleration; its derivatives give qd_d and qdd_d. Outside
    [t[0], t[-1]] the end sample is held with zero derivatives, so the
    velocity jumps there unless ``bc_type="clamped"`` (zero end slopes).
    ``"natural"`` sets zero end accelerations; ``"not-a-knot"`` makes the
    first two and last two pieces one cubic each.
    """

    description: ClassVar[str] = "Samples (t, q) through a C2 cubic spline; held outside the data range."

    type: Literal["sampled"] = "sampled"
    t: tuple[Finite, ...] = Field(min_length=2, max_length=MAX_SAMPLES,
                                  description="Sample times, s, strictly increasing; 2 to 10 000 samples.")
    q: VectorList = Field(min_length=2, max_length=MAX_SAMPLES,
                          description="Joint vector (rad or m) at each sample time.")
    bc_type: Literal["natural", "not-a-knot", "clamped"] = Field(
        "natural", description="Spline end conditions: natural (zero end acceleration), "
                               "not-a-knot, or clamped (zero end velocity).")

    _pw: _Piecewise = PrivateAttr()

    def model_post_init(self, context: Any) -> None:
        q = _matrix(self.q, "q")
        if len(q) != len(self.t):
            raise ValueError(f"t and q must have the same number of samples, got {len(self.t)} "
                             f"times and {len(q)} vectors")
        t = np.array(self.t, dtype=float)
        gaps = np.diff(t)
        if np.any(gaps <= 0):
            k = int(np.argmax(gaps <= 0))
            raise ValueError(f"t must be strictly increasing, but t[{k + 1}] = {t[k + 1]} "
                             f"<= t[{k}] = {t[k]}")
        from scipy.interpolate import CubicSpline  # here: scipy.interpolate costs 0.4 s at every CLI start

        spline = CubicSpline(t, q, axis=0, bc_type=self.bc_type)
        # CubicSpline.c[k, i] multiplies (t - t_i)^(3 - k): reverse to ascending powers.
        coef = np.transpose(spline.c[::-1], (1, 0, 2))
        self._dim = q.shape[1]
        self._pw = _Piecewise(t, coef, q[0], q[-1])

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def _eval_many(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self._pw.evaluate_many(t)

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self._pw.evaluate(_time(t))


#: The JSON form of a trajectory, selected by its ``type`` field. ``"cartesian"`` is a
#: Cartesian path converted to joint values (:mod:`app.sim.cartesian`, Section 10.8).
TrajectorySpec = Annotated[
    Union[SetpointTrajectory, StepTrajectory, CubicTrajectory, QuinticTrajectory,
          SinusoidTrajectory, SampledTrajectory, CartesianTrajectory],
    Field(discriminator="type"),
]

#: type name -> class, for an API listing (``cls.model_json_schema()``, ``cls.description``).
TRAJECTORIES: dict[str, type[Trajectory]] = {
    cls.model_fields["type"].default: cls
    for cls in (SetpointTrajectory, StepTrajectory, CubicTrajectory, QuinticTrajectory,
                SinusoidTrajectory, SampledTrajectory)
}

_ADAPTER: TypeAdapter = TypeAdapter(TrajectorySpec)


def parse_trajectory(data: Any) -> Trajectory:
    """Validate a trajectory description (a dict, as decoded from JSON) into its class.

    Raises
    ------
    pydantic.ValidationError
        On an unknown ``type`` or a bad field; the message names the field.
    """
    if isinstance(data, Trajectory):
        return data
    return _ADAPTER.validate_python(data)
