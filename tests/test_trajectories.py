"""Tests of the desired joint trajectories (app.sim.trajectories).

Tolerances: float64 has eps = 2.2e-16. A central difference with step h has
truncation error h^2/6 max|f'''| and rounding error about eps max|f| / h;
each finite-difference test states its own bound from these two terms.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from pydantic import ValidationError
from scipy.interpolate import CubicSpline

from app.arms.base import InputError
from app.sim.trajectories import (
    TRAJECTORIES,
    CubicTrajectory,
    QuinticTrajectory,
    SampledTrajectory,
    SetpointTrajectory,
    SinusoidTrajectory,
    StepTrajectory,
    Trajectory,
    parse_trajectory,
    via_velocities,
)

EPS = np.finfo(float).eps

# -- one example of every type --------------------------------------------------

POINTS_3J = [[0.0, 0.5, -0.2], [0.8, 0.2, 0.3], [1.2, -0.4, 0.3], [0.4, 0.1, -0.5]]
DURATIONS = [1.0, 1.5, 0.8]

EXAMPLES: dict[str, dict] = {
    "setpoint": {"type": "setpoint", "q": [0.3, -0.5, 0.4]},
    "step": {"type": "step", "q_initial": [0.0, 0.0], "q_final": [0.5, -1.0], "time": 0.25},
    "cubic": {"type": "cubic", "points": POINTS_3J, "durations": DURATIONS},
    "cubic_given_v": {"type": "cubic", "points": [0.0, 1.0, 0.5], "durations": [1.0, 2.0],
                      "velocities": [0.2, -0.3, 0.1]},
    "quintic": {"type": "quintic", "points": POINTS_3J, "durations": DURATIONS},
    "quintic_given_va": {"type": "quintic", "points": [[0.0, 1.0], [1.0, 0.0], [0.5, 0.5]],
                         "durations": [1.0, 0.7],
                         "velocities": [[0.1, 0.0], [0.5, -0.4], [0.0, 0.2]],
                         "accelerations": [[0.0, 1.0], [-2.0, 0.5], [0.3, 0.0]]},
    "sinusoid": {"type": "sinusoid", "offset": [0.3, -0.5, 0.4], "amplitude": [0.5, 0.4, 0.3],
                 "frequency": 0.5},
    "sinusoid_per_joint": {"type": "sinusoid", "offset": [0.0, 1.0], "amplitude": [1.0, 0.2],
                           "frequency": [0.5, 2.0], "phase": [0.3, -1.0]},
    "sampled": {"type": "sampled", "t": [0.0, 0.4, 1.0, 1.3, 2.0],
                "q": [[0.0, 1.0], [0.3, 0.8], [0.1, 0.2], [0.5, 0.0], [0.4, 0.1]]},
    "sampled_scalar": {"type": "sampled", "t": [0.0, 1.0, 2.0, 3.0], "q": [0.0, 1.0, 0.0, -1.0],
                       "bc_type": "not-a-knot"},
}


def make(name: str) -> Trajectory:
    return parse_trajectory(EXAMPLES[name])


def knots_of(traj: Trajectory) -> np.ndarray:
    if isinstance(traj, (CubicTrajectory, QuinticTrajectory)):
        return traj.via_times
    if isinstance(traj, SampledTrajectory):
        return np.array(traj.t)
    if isinstance(traj, StepTrajectory):
        return np.array([traj.time])
    return np.array([])


def smooth_times(traj: Trajectory, n: int = 60, margin: float = 1e-3) -> np.ndarray:
    """Times inside [-0.5, end + 0.5] at least ``margin`` from any knot (where
    a cubic's acceleration or a held end's velocity may jump)."""
    end = traj.duration if traj.duration is not None else 3.0
    t = np.linspace(-0.5, end + 0.5, n) + 0.0123  # offset: avoid landing on knots
    k = knots_of(traj)
    if k.size:
        t = t[np.min(np.abs(t[:, None] - k[None, :]), axis=1) > margin]
    return t


# -- derivatives are consistent ---------------------------------------------------

@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_derivatives_match_central_differences(name: str) -> None:
    traj = make(name)
    h = 1e-5
    t = smooth_times(traj, margin=10 * h)
    q_p, qd_p, _ = traj.evaluate_many(t + h)
    q_m, qd_m, _ = traj.evaluate_many(t - h)
    _, qd, qdd = traj.evaluate_many(t)
    # Bound: truncation h^2/6 * max|third derivative of f| + rounding
    # 2 eps max|f| / h, with |q|, |qd| <= 5 in these examples. The largest
    # third derivatives are the per-joint sinusoid's: A w^3 = 0.2 (4 pi)^3 = 397
    # for q and A w^4 = 4987 for qd (the quintic segments reach ~100 and ~900,
    # the cubic and spline pieces <= 50 and 0); we bound them by 1e3 and 1e4.
    tol_v = h**2 / 6 * 1e3 + 2 * EPS * 5 / h  # 1.7e-8
    tol_a = h**2 / 6 * 1e4 + 2 * EPS * 5 / h  # 1.7e-7
    np.testing.assert_allclose((q_p - q_m) / (2 * h), qd, rtol=0, atol=tol_v)
    np.testing.assert_allclose((qd_p - qd_m) / (2 * h), qdd, rtol=0, atol=tol_a)


def test_sinusoid_values_are_analytic() -> None:
    traj = make("sinusoid_per_joint")
    t = 0.37
    w = 2 * np.pi * np.array([0.5, 2.0])
    arg = w * t + np.array([0.3, -1.0])
    q, qd, qdd = traj.evaluate(t)
    amp = np.array([1.0, 0.2])
    np.testing.assert_allclose(q, [0.0, 1.0] + amp * np.sin(arg), rtol=0, atol=1e-15)
    np.testing.assert_allclose(qd, amp * w * np.cos(arg), rtol=0, atol=1e-14)
    np.testing.assert_allclose(qdd, -amp * w**2 * np.sin(arg), rtol=0, atol=1e-13)
    # a scalar frequency is used on every joint
    s = make("sinusoid")
    assert s.dim == 3 and s.duration is None
    np.testing.assert_allclose(s.evaluate(0.5)[0], np.array([0.3, -0.5, 0.4]) + np.array([0.5, 0.4, 0.3]))


def test_setpoint_and_step() -> None:
    sp = make("setpoint")
    q, qd, qdd = sp.evaluate(12.0)
    assert q.tolist() == [0.3, -0.5, 0.4] and not qd.any() and not qdd.any()
    assert sp.duration == 0.0 and sp.dim == 3

    st = make("step")
    assert st.duration == 0.25 and st.dim == 2
    assert st.evaluate(0.2499)[0].tolist() == [0.0, 0.0]
    assert st.evaluate(0.25)[0].tolist() == [0.5, -1.0]  # q_final from t = time on
    q, qd, qdd = st.evaluate_many([0.0, 0.25, 9.0])
    assert q.tolist() == [[0.0, 0.0], [0.5, -1.0], [0.5, -1.0]]
    assert not qd.any() and not qdd.any()  # the step is not differentiated


# -- via points ----------------------------------------------------------------

def left_right(traj: Trajectory, tk: float):
    """Values just before (the largest float below tk: the previous segment's end) and at tk."""
    return traj.evaluate(np.nextafter(tk, -np.inf)), traj.evaluate(tk)


@pytest.mark.parametrize("name", ["cubic", "cubic_given_v", "quintic", "quintic_given_va"])
def test_passes_through_via_points_with_their_velocities(name: str) -> None:
    traj = make(name)
    spec = EXAMPLES[name]
    p = np.array(spec["points"], dtype=float).reshape(len(spec["points"]), -1)
    times = np.concatenate([[0.0], np.cumsum(spec["durations"])])
    np.testing.assert_allclose(traj.via_times, times, rtol=0, atol=1e-15)
    assert traj.duration == pytest.approx(times[-1], abs=1e-15)
    v = traj.point_velocities
    if "velocities" in spec:
        np.testing.assert_array_equal(v, np.array(spec["velocities"], dtype=float).reshape(p.shape))
    else:
        np.testing.assert_array_equal(v, via_velocities(p, np.diff(times)))
    a = None
    if isinstance(traj, QuinticTrajectory):
        a = np.array(spec.get("accelerations", np.zeros_like(p)), dtype=float).reshape(p.shape)
        np.testing.assert_array_equal(traj.point_accelerations, a)
    for k, tk in enumerate(times):
        q, qd, qdd = traj.evaluate(tk)
        # Horner evaluation of a segment at its end: a few roundings of terms
        # of size <= 30 (|a_j T^j| for these data), so 1e-13 absolute.
        np.testing.assert_allclose(q, p[k], rtol=0, atol=1e-13)
        np.testing.assert_allclose(qd, v[k], rtol=0, atol=1e-13)
        if a is not None:
            np.testing.assert_allclose(qdd, a[k], rtol=0, atol=1e-12)
    # hold outside [0, end]: first/last point, zero derivatives
    for t, k in ((-1.0, 0), (times[-1] + 1.0, -1)):
        q, qd, qdd = traj.evaluate(t)
        np.testing.assert_array_equal(q, p[k])
        assert not qd.any() and not qdd.any()


@pytest.mark.parametrize("name", ["cubic", "cubic_given_v", "quintic", "quintic_given_va"])
def test_continuity_at_interior_via_points(name: str) -> None:
    traj = make(name)
    jumps = []
    for tk in traj.via_times[1:-1]:
        (ql, qdl, qddl), (qr, qdr, qddr) = left_right(traj, tk)
        # The left value is the previous segment at s = T - ulp(T): it differs
        # from the end value by |derivative| * 4.4e-16 plus Horner rounding
        # (~1e-14 on these data), so 1e-12 is a safe bound for a continuous signal.
        np.testing.assert_allclose(ql, qr, rtol=0, atol=1e-12)
        np.testing.assert_allclose(qdl, qdr, rtol=0, atol=1e-11)
        if isinstance(traj, QuinticTrajectory):
            np.testing.assert_allclose(qddl, qddr, rtol=0, atol=1e-10)
        jumps.append(np.max(np.abs(qddl - qddr)))
    if isinstance(traj, CubicTrajectory):
        # cubic segments meet with matching velocities but, in general, a
        # corner in acceleration: the check above could see a jump
        assert max(jumps) > 0.1


def test_via_velocity_heuristic() -> None:
    # slopes 1, 2, -1, -1, 0 (durations 1): same sign -> mean, sign change -> 0,
    # a flat neighbour (slope 0) -> 0.
    traj = CubicTrajectory(points=[0.0, 1.0, 3.0, 2.0, 1.0, 1.0], durations=[1, 1, 1, 1, 1])
    np.testing.assert_allclose(traj.point_velocities[:, 0], [0.0, 1.5, 0.0, -1.0, 0.0, 0.0])
    # per joint, with unequal durations: slopes joint 0: 1/2, 1/0.5 = 2 -> 1.25;
    # joint 1: -1/2, +1/0.5 -> sign change -> 0
    traj = QuinticTrajectory(points=[[0, 0], [1, -1], [2, 0]], durations=[2.0, 0.5])
    np.testing.assert_allclose(traj.point_velocities, [[0, 0], [1.25, 0.0], [0, 0]])
    np.testing.assert_allclose(traj.evaluate(2.0)[1], [1.25, 0.0], rtol=0, atol=1e-14)
    # two points: zero velocity at both ends (rest-to-rest)
    two = CubicTrajectory(points=[0.0, 1.0], durations=[2.0])
    np.testing.assert_allclose(two.point_velocities, [[0.0], [0.0]])
    # ... which is the classic rest-to-rest cubic 3 (t/T)^2 - 2 (t/T)^3
    np.testing.assert_allclose(two.evaluate(0.5)[0], [3 / 16 - 2 / 64], rtol=1e-15)


def test_quintic_rest_to_rest_is_minimum_jerk_polynomial() -> None:
    # zero end velocities and accelerations: q = 10 x^3 - 15 x^4 + 6 x^5, x = t/T
    traj = QuinticTrajectory(points=[0.0, 2.0], durations=[4.0])
    x = 0.3
    q, qd, qdd = traj.evaluate(4.0 * x)
    assert q[0] == pytest.approx(2.0 * (10 * x**3 - 15 * x**4 + 6 * x**5), abs=1e-15)
    assert qd[0] == pytest.approx(2.0 / 4.0 * (30 * x**2 - 60 * x**3 + 30 * x**4), abs=1e-15)
    assert qdd[0] == pytest.approx(2.0 / 16.0 * (60 * x - 180 * x**2 + 120 * x**3), abs=1e-15)


# -- sampled spline ---------------------------------------------------------------

def test_sampled_spline_reproduces_a_smooth_function() -> None:
    # sin on [0, 2 pi] at 200 samples: h = 2 pi / 199 = 0.0316. sin'' vanishes
    # at both ends, so the natural end conditions are exact and the spline has
    # its interior accuracy everywhere. The error bounds of cubic spline
    # interpolation (Hall & Meyer 1976, max|f''''| = 1) are
    #   5/384 h^4 = 1.3e-8 (q),  h^3/24 = 1.3e-6 (qd),  3/8 h^2 = 3.7e-4 (qdd);
    # we allow twice each.
    t_s = np.linspace(0.0, 2 * np.pi, 200)
    h = t_s[1] - t_s[0]
    traj = SampledTrajectory(t=t_s.tolist(), q=np.sin(t_s).tolist())
    assert traj.dim == 1 and traj.duration == pytest.approx(2 * np.pi)
    t = np.linspace(0.0, 2 * np.pi, 5001)
    q, qd, qdd = traj.evaluate_many(t)
    err = [np.max(np.abs(q[:, 0] - np.sin(t))), np.max(np.abs(qd[:, 0] - np.cos(t))),
           np.max(np.abs(qdd[:, 0] + np.sin(t)))]
    bounds = [2 * 5 / 384 * h**4, 2 * h**3 / 24, 2 * 3 / 8 * h**2]
    assert all(e < b for e, b in zip(err, bounds)), (err, bounds)
    # our piecewise evaluation is scipy's spline (to rounding)
    ref = CubicSpline(t_s, np.sin(t_s), bc_type="natural")
    for nu, got in enumerate((q, qd, qdd)):
        np.testing.assert_allclose(got[:, 0], ref(t, nu), rtol=0, atol=1e-12)
    # samples are reproduced, and held outside the data with zero derivatives
    np.testing.assert_allclose(traj.evaluate_many(t_s)[0][:, 0], np.sin(t_s), rtol=0, atol=1e-15)
    q, qd, qdd = traj.evaluate(-1.0)
    assert q[0] == 0.0 and qd[0] == 0.0 and qdd[0] == 0.0
    assert traj.evaluate(10.0)[0][0] == pytest.approx(np.sin(2 * np.pi), abs=1e-15)


def test_sampled_clamped_has_zero_end_velocity() -> None:
    # cos has zero slope at 0 and 2 pi, so the clamped spline matches it there too;
    # same error bounds as above.
    t_s = np.linspace(0.0, 2 * np.pi, 200)
    h = t_s[1] - t_s[0]
    traj = SampledTrajectory(t=t_s, q=np.cos(t_s)[:, None], bc_type="clamped")
    q, qd, qdd = traj.evaluate_many([0.0, 1.0, 2 * np.pi])
    assert abs(qd[0, 0]) < 1e-15 and abs(qd[2, 0]) < 1e-15
    assert abs(qd[1, 0] + np.sin(1.0)) < 2 * h**3 / 24


# -- vectorised evaluation, serialisation --------------------------------------------

@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_evaluate_many_equals_evaluate(name: str) -> None:
    traj = make(name)
    end = traj.duration if traj.duration is not None else 3.0
    t = np.concatenate([np.linspace(-1.0, end + 1.0, 301), knots_of(traj), [0.0, end]])
    many = traj.evaluate_many(t)
    for arr in many:
        assert arr.shape == (len(t), traj.dim) and arr.dtype == float
    single = [traj.evaluate(float(x)) for x in t]
    for k in range(3):
        # the same float operations in both paths; 1e-14 relative to the scale
        np.testing.assert_allclose(np.array([s[k] for s in single]), many[k], rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_json_round_trip(name: str) -> None:
    traj = make(name)
    again = parse_trajectory(json.loads(traj.model_dump_json()))
    assert type(again) is type(traj) and again == traj and hash(again) == hash(traj)
    t = np.linspace(-0.5, 3.5, 41)
    for a, b in zip(traj.evaluate_many(t), again.evaluate_many(t)):
        np.testing.assert_array_equal(a, b)
    assert TRAJECTORIES[EXAMPLES[name]["type"]] is type(traj)


def test_scalar_vectors_for_one_joint() -> None:
    a = SetpointTrajectory(q=0.7)
    b = parse_trajectory({"type": "setpoint", "q": [0.7]})
    assert a == b and a.dim == 1 and a.evaluate(0.0)[0].tolist() == [0.7]
    c = parse_trajectory({"type": "step", "q_initial": 0, "q_final": 1, "time": 1})
    assert c.dim == 1 and c.evaluate(2.0)[0].tolist() == [1.0]


def test_registry_listing() -> None:
    assert sorted(TRAJECTORIES) == ["cubic", "quintic", "sampled", "setpoint", "sinusoid", "step"]
    for name, cls in TRAJECTORIES.items():
        assert cls.description and "\n" not in cls.description and cls.__doc__
        schema = cls.model_json_schema()
        assert schema["properties"]["type"]["const"] == name
        assert schema["additionalProperties"] is False


def test_frozen() -> None:
    traj = make("cubic")
    with pytest.raises(ValidationError):
        traj.durations = (2.0, 2.0, 2.0)  # type: ignore[misc]


# -- bad input --------------------------------------------------------------------

NAN, INF = float("nan"), float("inf")

BAD = [
    ({"type": "setpoint", "q": [0.0, NAN]}, "q"),
    ({"type": "sinusoid", "offset": [0.0], "amplitude": [INF], "frequency": 1.0}, "amplitude"),
    ({"type": "cubic", "points": [[0.0], [NAN]], "durations": [1.0]}, "points"),
    ({"type": "sampled", "t": [0.0, NAN], "q": [0.0, 1.0]}, "t"),
    ({"type": "step", "q_initial": [0.0, 1.0], "q_final": [1.0], "time": 0.0}, "q_initial and q_final"),
    ({"type": "sinusoid", "offset": [0.0, 1.0], "amplitude": [1.0], "frequency": 1.0}, "offset and amplitude"),
    ({"type": "sinusoid", "offset": [0.0, 1.0], "amplitude": [1.0, 1.0], "frequency": [1.0, 2.0, 3.0]},
     "frequency"),
    ({"type": "sinusoid", "offset": [0.0], "amplitude": [1.0], "frequency": -1.0}, "frequency"),
    ({"type": "cubic", "points": [[0.0, 1.0], [1.0]], "durations": [1.0]}, "points"),
    ({"type": "cubic", "points": [0.0, 1.0, 2.0], "durations": [1.0]}, "durations"),
    ({"type": "cubic", "points": [0.0, 1.0], "durations": [-1.0]}, "durations"),
    ({"type": "quintic", "points": [0.0, 1.0], "durations": [0.0]}, "durations"),
    ({"type": "cubic", "points": [0.0, 1.0], "durations": [1.0], "velocities": [0.0]}, "velocities"),
    ({"type": "cubic", "points": [[0.0, 1.0], [1.0, 1.0]], "durations": [1.0], "velocities": [0.0, 0.0]},
     "velocities"),
    ({"type": "quintic", "points": [0.0, 1.0], "durations": [1.0], "accelerations": [0.0, 0.0, 0.0]},
     "accelerations"),
    ({"type": "cubic", "points": [0.0], "durations": []}, "points"),
    ({"type": "sampled", "t": [0.0, 1.0, 1.0], "q": [0.0, 1.0, 2.0]}, "strictly increasing"),
    ({"type": "sampled", "t": [0.0, 2.0, 1.0], "q": [0.0, 1.0, 2.0]}, "strictly increasing"),
    ({"type": "sampled", "t": [0.0, 1.0], "q": [0.0, 1.0, 2.0]}, "t and q"),
    ({"type": "sampled", "t": [0.0, 1.0], "q": [0.0, 1.0], "bc_type": "periodic"}, "bc_type"),
    ({"type": "sampled", "t": list(range(10_001)), "q": [0.0] * 10_001}, "t"),
    ({"type": "step", "q_initial": [0.0], "q_final": [1.0], "time": -0.5}, "time"),
    ({"type": "setpoint", "q": [2e6]}, "q"),
    ({"type": "setpoint", "q": []}, "q"),
    ({"type": "setpoint", "q": [0.0], "gain": 1.0}, "gain"),
    ({"type": "spline", "q": [0.0]}, "type"),
    ({"q": [0.0]}, "type"),
]


@pytest.mark.parametrize("data, field", BAD, ids=[f"{d.get('type', 'no-type')}-{f}" for d, f in BAD])
def test_bad_input_names_the_field(data: dict, field: str) -> None:
    with pytest.raises(ValidationError) as info:
        parse_trajectory(data)
    assert field in str(info.value)


def test_too_many_via_points() -> None:
    with pytest.raises(ValidationError, match="points"):
        CubicTrajectory(points=[0.0] * 1001, durations=[1.0] * 1000)


def test_bad_times_at_evaluation() -> None:
    traj = make("cubic")
    with pytest.raises(InputError, match="t must"):
        traj.evaluate(math.nan)
    with pytest.raises(InputError, match="t must"):
        traj.evaluate_many([0.0, math.inf])
    with pytest.raises(InputError, match="t must"):
        make("sinusoid").evaluate_many(np.zeros((2, 2)))
