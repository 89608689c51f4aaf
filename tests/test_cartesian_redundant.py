"""Cartesian laws on redundant arms (task_dim < n, Section 10.8): the right pseudo-inverse
J^+ = J^T (J J^T)^-1 with a null-space posture servo through I - J^+ J, on the PUMA 560's tool point
(x, y, z: six joints, three free motions) and on a three-link planar chain asked only for (x, y).
"""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from app.analysis.error_dynamics import ideal_error_response
from app.control import get_controller
from app.control.cartesian_base import CartesianController, SingularityParams
from app.dynamics import InputError, get_model
from app.dynamics.serial_chain import planar_chain
from app.sim.cartesian import CartesianTrajectory, posture_trajectory_for
from app.sim.scenario import Scenario, fast_path_supports, hybrid_supports, resolve_engine, run_scenario, simulate_auto

from test_api_support import client_for, settings_for, wait_until

#: The PUMA 560 with a tool point 0.1 m out along Z6, so that the wrist joints 4 and 5 move it too (joint 6
#: turns about the axis through it: a pure null-space motion), at the posture of the playground's PUMA paths.
PUMA = get_model("puma_560", {"tool": [0.0, 0.0, 0.1]})
Q_PUMA = np.array([0.0, -0.6, 0.4, 0.0, 0.6, 0.0])
#: A three-link planar chain whose task is the tool point's (x, y) only: one free motion.
CHAIN = planar_chain([0.5, 0.4, 0.3], [2.0, 1.0, 0.5], izz=[0.02, 0.01, 0.005], task="planar_position")
Q_CHAIN = np.array([0.3, 0.9, -0.6])

#: (arm, posture, line from K(posture) by this displacement [m], start offset from the posture [rad])
CASES = {"puma_560": (PUMA, Q_PUMA, [-0.1, -0.1, 0.2], [0.03, -0.04, 0.05, 0.1, -0.08, 0.05]),
         "planar_chain": (CHAIN, Q_CHAIN, [-0.15, 0.1], [0.04, -0.05, 0.06])}
GAINS = {"kp": 100.0, "kv": 20.0}


def _line(arm, posture, delta, duration=1.0) -> CartesianTrajectory:
    chi0 = arm.tool_pose(posture)
    return posture_trajectory_for(arm, posture, {"type": "cartesian_line", "end": list(chi0 + np.array(delta)),
                                                 "duration": duration})


def _run(arm, traj, q0, params, rate, duration, qd0=None, law="cartesian_decoupling"):
    """A run on the fastest engine ready (the compiled plant around the Python law, else the plain loop:
    the same run to 1e-12, tests/test_fast_path.py)."""
    ctl = get_controller(law, arm, params, dt=1 / rate)
    res = simulate_auto(arm, ctl, traj, q0, np.zeros(arm.n) if qd0 is None else qd0, duration, rate)
    assert res.ok, res.message
    return res


def _task_error(arm, traj, res) -> tuple[np.ndarray, np.ndarray]:
    chi_d, chid_d, _ = traj.task_evaluate_many(res.t)
    chi = np.array([arm.tool_pose(q) for q in res.q])
    xd = np.array([arm.jacobian(q) @ v for q, v in zip(res.q, res.qd)])
    return chi_d - chi, chid_d - xd


def _null_space_norm(arm, q, dq) -> float:
    """|(I - J^+ J) dq|: the part of a joint displacement that does not move the tool, at q."""
    j = arm.jacobian(q)
    return float(np.linalg.norm(dq - np.linalg.pinv(j) @ (j @ dq)))


def _assert_sampling_effect(d1: np.ndarray, d2: np.ndarray, bound: float) -> None:
    """d1 (1 kHz), d2 (2 kHz, every other row on the same times) are a first-order sampling effect: below
    ``bound``, halving with the servo period (ratio 2 within 5%), and gone, to < 1e-6, from the Richardson
    extrapolation 2 d2 - d1 (what is left is second order)."""
    assert np.abs(d1).max() < bound
    assert np.abs(d1).max() / np.abs(d2).max() == pytest.approx(2.0, rel=0.05)
    assert np.abs(2 * d2[::2] - d1).max() < 1e-6


# -- the task's error dynamics -------------------------------------------------------------------------

@pytest.mark.parametrize("case", list(CASES))
def test_task_error_is_critically_damped_on_a_redundant_arm(case):
    """Exact model, a start 0.02-0.03 m off a moving line: E_x follows the critically damped response of
    E_x_dd + 20 E_x_dot + 100 E_x = 0 in every component, because J qdd* + Jdot qd = F' with J J^+ = I.

    The departure is the zero-order hold's first-order sampling effect: measured max |E_x - ideal| of
    4.0e-5 m (PUMA) and 6.8e-5 m (chain) at 1 kHz, halving at 2 kHz (ratio 2 within 5%); Richardson
    extrapolation 2 d(2 kHz) - d(1 kHz) removes it, leaving < 1e-6 m (measured < 1e-7) of second-order terms."""
    arm, posture, delta, dq = CASES[case]
    traj = _line(arm, posture, delta)
    diffs = []
    for rate in (1000, 2000):
        res = _run(arm, traj, posture + np.array(dq), GAINS, rate, 0.6)
        e, ed = _task_error(arm, traj, res)
        assert np.allclose(res.signals["task_error"], e, rtol=0, atol=1e-12)
        assert np.abs(e[0]).max() > 0.01
        diffs.append(e - ideal_error_response(res.t, e[0], ed[0], 100.0, 20.0)[0])
    _assert_sampling_effect(*diffs, 2e-4)


@pytest.mark.parametrize("case", list(CASES))
def test_the_null_space_term_does_not_move_the_tool(case):
    """At any state the tool acceleration the law commands through the exact model, J M^-1 (tau - V - G)
    + Jdot qd, is F' with or without the posture term (J (I - J^+ J) = 0: equal to 1e-9 of F', rounding of
    M^-1 and J^+). Along a run toward a posture 0.3 rad away (the term busy: |qdd_null| ~ 35 rad/s^2) the
    task error equals the one without the term up to the sampling effect only: their difference halves
    with the servo period (ratio 2 within 5%) and Richardson extrapolation leaves < 1e-6 m."""
    arm, posture, delta, dq = CASES[case]
    traj = _line(arm, posture, delta)
    far = list(posture + np.linspace(0.3, -0.3, arm.n))
    rng = np.random.default_rng(5)
    with_term = get_controller("cartesian_decoupling", arm, {**GAINS, "posture": far}, dt=1e-3)
    without = get_controller("cartesian_decoupling", arm, {**GAINS, "posture_kp": 0, "posture_kv": 0}, dt=1e-3)
    for ctl in (with_term, without):
        ctl.plan(traj, np.array([0.0, 0.3]))
    for _ in range(5):
        q, qd = posture + rng.normal(0, 0.1, arm.n), rng.normal(0, 0.5, arm.n)
        for ctl in (with_term, without):
            tau = ctl(0.3, q, qd, posture, np.zeros(arm.n), np.zeros(arm.n))
            qdd = np.linalg.solve(arm.mass_matrix(q), tau - arm.velocity_terms(q, qd) - arm.gravity(q))
            f_p = ctl.signals()["tau_servo"]
            assert np.allclose(arm.jacobian(q) @ qdd + arm.jdot_qd(q, qd), f_p, rtol=0, atol=1e-9 * np.abs(f_p).max())
        assert np.abs(with_term.signals()["qdd_null"]).max() > 1.0  # the term is acting
    diffs = []
    for rate in (1000, 2000):
        errors = []
        for params in ({"posture": far}, {"posture_kp": 0, "posture_kv": 0}):
            res = _run(arm, traj, posture + np.array(dq), {**GAINS, **params}, rate, 0.6)
            errors.append(_task_error(arm, traj, res)[0])
            if "posture" in params:
                assert np.abs(res.signals["qdd_null"]).max() > 10.0
        diffs.append(errors[0] - errors[1])
    _assert_sampling_effect(*diffs, 1e-4)


@pytest.mark.parametrize("case", list(CASES))
def test_without_the_null_space_term_the_posture_drifts(case):
    """The tool held still, the arm started at the posture with a 0.5 rad/s self-motion (a joint velocity
    in the null space of J, which the tool does not see). Without the posture term nothing acts on it
    (qdd* = J^+ (F' - Jdot qd) is the minimum-norm acceleration): after 2 s the joints are ~1 rad from the
    posture and still moving (measured |q - q_0| 1.0 rad, |qd| 0.5 rad/s). With the default term
    (100 / 20, critically damped) the self-motion dies out like exp(-10 t): within 1e-6 rad of the posture
    at rest (measured 2e-9). The tool stays put in both (< 1e-4 m, the sampling effect of the motion)."""
    arm, posture, _, _ = CASES[case]
    hold = _line(arm, posture, np.zeros(arm.task_dim))
    j = arm.jacobian(posture)
    v = np.ones(arm.n) - np.linalg.pinv(j) @ (j @ np.ones(arm.n))
    v *= 0.5 / np.linalg.norm(v)
    assert np.abs(j @ v).max() < 1e-12
    free = _run(arm, hold, posture, {**GAINS, "posture_kp": 0, "posture_kv": 0}, 1000, 2.0, qd0=v)
    held = _run(arm, hold, posture, GAINS, 1000, 2.0, qd0=v)
    for res in (free, held):
        assert np.abs(_task_error(arm, hold, res)[0]).max() < 1e-4
    assert np.linalg.norm(free.q[-1] - posture) > 0.7 and np.linalg.norm(free.qd[-1]) > 0.3
    assert _null_space_norm(arm, free.q[-1], free.q[-1] - posture) > 0.7
    assert np.linalg.norm(held.q[-1] - posture) < 1e-6 and np.linalg.norm(held.qd[-1]) < 1e-5
    assert np.allclose(held.signals["posture_error"], posture - held.q, rtol=0, atol=1e-15)


# -- the other laws ------------------------------------------------------------------------------------

def test_dual_rate_law_on_a_redundant_arm():
    """Dual-rate Cartesian decoupling holds M J^+, M, I - J^+ J, the quadratic form of V - M J^+ Jdot qd and
    G: at model_rate = servo rate its torques equal the single-rate law's to rounding (1e-12 relative; the
    quadratic form and M against one Newton-Euler pass); at 100 Hz against 500 Hz (the book's numbers) the
    chain still tracks its line to 1 mm (single rate: the sampling effect, < 0.1 mm) and its posture."""
    arm, posture, delta, dq = CASES["planar_chain"]
    traj = _line(arm, posture, delta)
    q0 = posture + np.array(dq)
    taus = []
    for law, extra in (("cartesian_decoupling", {}), ("dual_rate_cartesian_decoupling", {"model_rate": 500.0})):
        taus.append(_run(arm, traj, q0, GAINS | extra, 500, 0.6, law=law).tau)
    assert np.abs(taus[0] - taus[1]).max() <= 1e-12 * np.abs(taus[0]).max()
    res = _run(arm, traj, posture, GAINS | {"model_rate": 100.0}, 500, 1.5, law="dual_rate_cartesian_decoupling")
    assert np.allclose(np.unique(np.round(res.signals["model_age"][:, 0] * 500)), [0, 1, 2, 3, 4])
    assert np.abs(_task_error(arm, traj, res)[0]).max() < 1e-3
    assert _null_space_norm(arm, res.q[-1], posture - res.q[-1]) < 1e-2


def test_inverse_jacobian_law_holds_the_posture_of_a_redundant_arm():
    """The inverse-Jacobian law with J^+ regulates the chain's tool to a point 2 cm away; its PD acts on
    delta_theta = J^+ delta_x + (I - J^+ J)(q_0 - q), so the free motion, started 0.2 rad off in the
    null space, is pulled back to the posture. Near the posture the loop is the joint PD Kp = 100 N m/rad,
    Kv = 15 N m s/rad on M(q) (eq. 10.19): slowest poles -3.6 +- 5.9j 1/s, so after 3 s the errors are down
    by e^-10.8 ~ 2e-5 (measured: tool 1e-7 m, posture 5e-8 rad; we allow 1e-5 m and 1e-4 rad). With
    posture_kp = 0 only -Kv qd acts on the free motion: the offset stays (0.19 rad) while the tool still
    reaches its set point."""
    arm, posture, _, _ = CASES["planar_chain"]
    j = arm.jacobian(posture)
    null = np.eye(3) - np.linalg.pinv(j) @ j
    start = posture + 0.2 * null[:, 0] / np.linalg.norm(null[:, 0])
    target = _line(arm, posture, [0.02, -0.01])
    target = CartesianTrajectory(path={**target.path.model_dump(), "start": target.path.end}, posture=target.posture)
    params = {"kp": 100.0, "kv": 15.0}
    held = _run(arm, target, start, params, 1000, 3.0, law="inverse_jacobian")
    loose = _run(arm, target, start, params | {"posture_kp": 0.0}, 1000, 3.0, law="inverse_jacobian")
    for res in (held, loose):
        assert np.abs(_task_error(arm, target, res)[0][-1]).max() < 1e-5
        assert {"tau_null", "posture_error"} <= set(res.signals)
    assert _null_space_norm(arm, held.q[-1], posture - held.q[-1]) < 1e-4
    assert _null_space_norm(arm, loose.q[-1], posture - loose.q[-1]) > 0.1


class _SquareOnly(CartesianController):
    """A Cartesian law written for a square J (as a student's would be): the default policy refuses."""

    name = "square_only"
    Params = SingularityParams

    def compute(self, t, q, qd, q_d, qd_d, qdd_d):
        return self.kin.jacobian(q).T @ np.zeros(self.m)


@pytest.mark.parametrize("arm", [PUMA, CHAIN], ids=["puma_560", "planar_chain"])
def test_laws_that_do_not_resolve_redundancy_refuse_it_with_the_reason(arm):
    """The transpose-Jacobian law (no inverse of J, hence no null-space projector) and any law that keeps
    the base class's default refuse a redundant arm when built, naming n, task_dim and why; a scenario
    document gets the same message under controller.params."""
    free = arm.n - arm.task_dim
    with pytest.raises(InputError, match="transpose_jacobian cannot control a redundant arm") as exc:
        get_controller("transpose_jacobian", arm, {})
    assert f"n = {arm.n} joints" in str(exc.value) and f"task_dim = {arm.task_dim}" in str(exc.value)
    assert f"leaving {free} joint motion(s) free" in str(exc.value) and "no null-space projector" in str(exc.value)
    with pytest.raises(InputError, match="square_only cannot control a redundant arm.*at least one task component"):
        _SquareOnly(arm)
    _SquareOnly(get_model("two_link_arm"))  # a square J is fine
    for name in ("cartesian_decoupling", "dual_rate_cartesian_decoupling", "inverse_jacobian"):
        get_controller(name, arm, {})
    doc = {"model": {"name": "puma_560", "params": {"tool": [0.0, 0.0, 0.1]}}, "controller": {"name": "transpose_jacobian"},
           "trajectory": _line(PUMA, Q_PUMA, [0.0, 0.0, 0.1]).model_dump(), "duration": 0.1}
    with pytest.raises(ValidationError, match="controller.params: transpose_jacobian cannot control a redundant arm"):
        Scenario.model_validate(doc)


def test_null_space_parameters_are_validated_naming_the_field():
    """posture_kp, posture_kv take one number or n entries, >= 0; posture n entries; a scenario's path must
    have the model's task_dim components."""
    with pytest.raises(InputError, match="posture_kp must be a vector of length 6"):
        get_controller("cartesian_decoupling", PUMA, {"posture_kp": [1.0, 2.0, 3.0]})
    with pytest.raises(InputError, match="posture_kv must be a vector of length 3"):
        get_controller("inverse_jacobian", CHAIN, {"posture_kv": [1.0, 2.0]})
    with pytest.raises(InputError, match="posture must be a vector of length 6"):
        get_controller("dual_rate_cartesian_decoupling", PUMA, {"posture": [0.0] * 5})
    for name in ("cartesian_decoupling", "inverse_jacobian"):
        with pytest.raises(ValidationError, match="posture_kp") as exc:
            get_controller(name, CHAIN, {"posture_kp": -1.0})
        assert ">= 0" in str(exc.value)
    ctl = get_controller("cartesian_decoupling", PUMA, {"posture_kp": [1, 2, 3, 4, 5, 6], "posture_kv": 3})
    assert ctl.posture_kp.tolist() == [1, 2, 3, 4, 5, 6] and ctl.posture_kv.tolist() == [3.0] * 6
    ij = get_controller("inverse_jacobian", CHAIN, {"kp": 40.0, "kv": 4.0})
    assert ij.posture_kp.tolist() == [40.0] * 3 and ij.posture_kv.tolist() == [0.0] * 3  # joint_rate damps already
    ij = get_controller("inverse_jacobian", CHAIN, {"kp": 40.0, "kv": 4.0, "velocity_feedback": "error_rate"})
    assert ij.posture_kv.tolist() == [4.0] * 3
    doc = {"model": {"name": "puma_560"}, "controller": {"name": "cartesian_decoupling"}, "duration": 0.1,
           "trajectory": {"type": "cartesian", "posture": list(Q_PUMA),
                          "path": {"type": "cartesian_line", "start": [0.3, 0.7], "end": [0.3, 0.8]}}}
    with pytest.raises(ValidationError, match="trajectory.path: has 2 component.*'puma_560' has 3"):
        Scenario.model_validate(doc)


def test_square_arms_ignore_the_null_space_parameters():
    """A square J takes the law's old branch: posture parameters change no torque (bit for bit)."""
    arm = get_model("two_link_arm")
    args = (0.1, np.array([0.3, 1.1]), np.array([0.2, -0.1]), np.array([0.35, 1.0]), np.array([0.1, 0.0]),
            np.array([0.0, 0.5]))
    for name in ("cartesian_decoupling", "dual_rate_cartesian_decoupling", "inverse_jacobian"):
        plain = get_controller(name, arm, {})(*args)
        other = get_controller(name, arm, {"posture": [1.0, -1.0], "posture_kp": 7.0, "posture_kv": 3.0})(*args)
        assert np.array_equal(plain, other)


# -- the trajectory and the engines --------------------------------------------------------------------

def test_a_cartesian_trajectory_with_a_posture():
    """With a posture there is no trajectory conversion: the joint desired values are the posture at rest,
    the path is the model's chi (3 components for the PUMA's tool point, 6 joints); the document round-trips,
    and posture_trajectory_for starts a line or a circle at K(q_0)."""
    tr = _line(PUMA, Q_PUMA, [0.0, -0.1, 0.1])
    assert (tr.dim, tr.task_dim) == (6, 3)
    q, qd, qdd = tr.evaluate_many(np.array([0.0, 0.5, 3.0]))
    assert np.array_equal(q, np.tile(Q_PUMA, (3, 1))) and not qd.any() and not qdd.any()
    assert np.allclose(tr.task_evaluate_many([0.0])[0][0], PUMA.tool_pose(Q_PUMA), rtol=0, atol=1e-15)
    assert CartesianTrajectory.model_validate_json(tr.model_dump_json()) == tr
    with pytest.raises(InputError, match="no trajectory conversion"):
        tr.arm()
    circle = posture_trajectory_for(CHAIN, Q_CHAIN, {"type": "cartesian_circle", "radius": 0.05,
                                                     "start_angle": 1.0, "center": [0.0, 0.0]})
    assert np.allclose(circle.task_evaluate_many([0.0])[0][0], CHAIN.tool_pose(Q_CHAIN), rtol=0, atol=1e-15)


def test_engines_fall_back_to_the_compiled_plant_around_the_python_law():
    """The compiled loop knows no Cartesian law, so "fast" is refused and "auto" runs the compiled plant
    around the Python law ("hybrid"), which gives the plain loop's run to 1e-12 (relative)."""
    doc = {"model": {"name": "puma_560", "params": {"tool": [0.0, 0.0, 0.1]}},
           "controller": {"name": "cartesian_decoupling", "params": {"k_cl": 100}},
           "trajectory": _line(PUMA, Q_PUMA, [-0.1, -0.1, 0.2], 0.2).model_dump(),
           "initial_state": {"q": list(Q_PUMA + 0.02)}, "duration": 0.05}
    sc = Scenario.model_validate(doc)
    assert not fast_path_supports(sc) and hybrid_supports(sc)
    with pytest.raises(ValueError, match="engine='fast' does not support"):
        resolve_engine(sc, engine="fast")
    plain, hybrid = run_scenario(sc, engine="plain"), run_scenario(sc, engine="hybrid")
    assert plain.ok and hybrid.ok
    for a, b in ((plain.q, hybrid.q), (plain.tau, hybrid.tau), (plain.signals["task_error"], hybrid.signals["task_error"])):
        assert np.abs(a - b).max() <= 1e-12 * max(1.0, np.abs(a).max())


# -- the playground preset through the API --------------------------------------------------------------

@pytest.fixture(scope="module")
def client(tmp_path_factory):
    # a 5 s PUMA run takes ~3.5 s on the compiled plant; the plain loop (no warm-up yet, or no numba) ~1 min
    with client_for(settings_for(tmp_path_factory.mktemp("redundant"), run_time_limit_s=600)) as c:
        yield c


#: The PUMA's tool point (0.1 m out along Z6) on a 0.24 m straight line in 4 s, from its place at the posture
#: (start = K(posture) to 1e-6 m) 0.1 m back, 0.1 m down and 0.2 m sideways; the posture held in the null space.
TOOL_LINE = {"model": {"name": "puma_560", "params": {"tool": [0.0, 0.0, 0.1]}},
             "controller": {"name": "cartesian_decoupling", "params": {"k_cl": 100}},
             "trajectory": {"type": "cartesian", "posture": [0.0, -0.6, 0.4, 0.0, 0.6, 0.0],
                            "path": {"type": "cartesian_line", "start": [0.289383, 0.756353, -0.1501],
                                     "end": [0.189, 0.656, 0.05], "duration": 4.0}},
             "duration": 5.0, "servo_rate": 1000}


def _warm(client) -> None:
    warmer = getattr(client.app.state.services, "warmer", None)
    if warmer is not None:  # the compiled plant once the warm-up has loaded it, else the plain loop
        wait_until(lambda: warmer.state != "warming", timeout=900, what="the fast-path warm-up")


def test_the_puma_preset_servos_the_tool_on_the_image_of_its_joint_path(client):
    """The playground's preset "puma_560_cartesian" (a joint-space reference, which the forms can show): the
    tool follows K(q_d) (task error < 1e-3 m at the end, the issue's criterion) and the joints stay near the
    path, which is also the posture the null space holds."""
    _warm(client)
    preset = client.get("/api/presets").json()["puma_560_cartesian"]
    assert preset["title"] == "PUMA 560: Cartesian control of the tool point"
    doc = preset["scenario"]
    assert doc["trajectory"]["type"] == "sinusoid"
    r = client.post("/api/simulations", json=doc)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["status"] == "ok", body["message"]
    assert body["ideal_error"] is None
    assert np.abs(np.array(body["signals"]["task_error"][-1])).max() < 1e-3
    assert np.abs(np.array(body["error"][-1])).max() < 1e-2


def test_puma_tool_line_tracks_through_the_api(client):
    """POST /api/simulations with the tool line above: 5 s at 1 kHz, exact model. The tool
    ends on the line's end (< 1e-3 m, the issue's criterion; measured 3e-7 m) and stays on the line all the
    way (< 1e-4 m: it starts on it, K(posture) to 1e-6 m, and the sampling effect of the motion is ~1e-5 m);
    the posture error is bounded: its null-space part stays < 0.05 rad (measured 0.026; the range part is
    the joint motion the line needs, ~1 rad at joint 1). No joint-space ideal-error overlay: the law's
    gains act on the task error."""
    _warm(client)
    doc = TOOL_LINE
    arm = get_model(doc["model"]["name"], doc["model"]["params"])
    posture = np.array(doc["trajectory"]["posture"])
    path = doc["trajectory"]["path"]
    assert np.abs(np.array(path["start"]) - arm.tool_pose(posture)).max() < 1e-6
    r = client.post("/api/simulations", json=doc)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["status"] == "ok", body["message"]
    assert body["engine"] in ("hybrid", "plain") and body["ideal_error"] is None
    q, t = np.array(body["q"]), np.array(body["t"])
    assert t[-1] == pytest.approx(5.0)
    assert np.abs(arm.tool_pose(q[-1]) - np.array(path["end"])).max() < 1e-3
    assert np.abs(np.array(body["signals"]["task_error"])).max() < 1e-4
    posture_error = np.array(body["signals"]["posture_error"])
    assert np.allclose(posture_error, posture - q, rtol=0, atol=1e-5)  # 6 significant digits in the answer
    assert max(_null_space_norm(arm, a, e) for a, e in zip(q, posture_error)) < 0.05
    assert np.abs(posture_error).max() < 1.5
