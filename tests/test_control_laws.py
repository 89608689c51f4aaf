"""Algebraic tests of the joint-space control laws (app.control), no simulator.

Each law is checked at random states against the book's formula or its
closed-loop property. Tolerances: the torques are sums of O(1..1e3) terms
computed in double precision, so rounding is ~1e-13 absolute; 1e-10 (scaled
by the size of the terms where they can be large) leaves a wide margin while
still catching any missing or extra term, which would be O(0.01) or more.
Where two code paths do the same arithmetic (table vs. on-line feedforward,
dual rate at full rate vs. computed torque) the bound is 1e-12.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
import pytest
from pydantic import Field, ValidationError

from app.control import CONTROLLERS, get_controller
from app.control.base import ControllerParams
from app.dynamics import MODELS, DomainError, InputError, Model, ModelParams, OneLinkArm
from app.registry import UnknownName


# -- a small synthetic n-DOF plant ---------------------------------------------------------
class ChainParams(ModelParams):
    n: int = Field(2, ge=1, le=4, description="number of joints")
    v: float = Field(0.3, ge=0, description="viscous friction [N m s/rad]")
    c: float = Field(0.2, ge=0, description="Coulomb friction [N m]")


class TestChain(Model):
    """An arbitrary but well-posed plant: M = A A^T + I (positive definite, fully
    coupled), V quadratic in qd with q-dependent coefficients (so that the
    configuration-space form B[qd qd] + C[qd^2] is exact), gravity-like G and
    viscous + Coulomb friction. Independent of the other helpers' arm models."""

    __test__ = False  # not a pytest class
    name: ClassVar[str] = "test_chain"
    Params = ChainParams

    @property
    def n(self) -> int:
        return self.params.n

    def _setup(self) -> None:
        n = self.params.n
        self._i = np.arange(n)[:, None]
        self._j = np.arange(n)[None, :]
        self._k = np.arange(n)

    def mass_matrix(self, q, qd=None):
        a = 0.5 * np.sin(q[:, None] + self._j) + 0.3 * np.cos(q[None, :] * (self._i + 1))
        return a @ a.T + np.eye(self.n)

    def velocity_terms(self, q, qd):
        # V_i = sum_jk gamma_ijk(q) qd_j qd_k with gamma = 0.2 sin(q_i + j) cos(q_k) + 0.05 (i - j + k)
        i, j, k = np.ix_(self._k, self._k, self._k)
        gamma = 0.2 * np.sin(q[i] + j) * np.cos(q[k]) + 0.05 * (i - j + k)
        return np.einsum("ijk,j,k->i", gamma, qd, qd)

    def gravity(self, q):
        return 9.8 * np.cos(np.cumsum(q)) * (self.n - self._k)

    def smooth_friction(self, q, qd):
        return self.params.v * qd

    def coulomb_level(self):
        return np.full(self.n, self.params.c)


def chain(n: int) -> TestChain:
    return TestChain(n=n)


def registry_model(name: str) -> Model:
    """The registered model ``name``; a missing registration (e.g. a rename) fails the test, never skips it."""
    assert name in MODELS, f"model {name!r} is not registered (registered: {', '.join(MODELS.names())})"
    return MODELS.get(name)()


# Models for the algebraic tests: our own chains plus the project's arms.
MODEL_FACTORIES = {
    "one_link": lambda: OneLinkArm(v=0.5, c=0.3),
    "chain2": lambda: chain(2),
    "chain3": lambda: chain(3),
    "two_link_arm": lambda: registry_model("two_link_arm"),
    "three_link_arm": lambda: registry_model("three_link_arm"),
}

RNG = np.random.default_rng(20240610)


def random_state(model: Model, rng: np.random.Generator = RNG) -> tuple[np.ndarray, ...]:
    """(q, qd, q_d, qd_d, qdd_d) near the model's default state (inside its domain)."""
    n, q0 = model.n, model.default_state()
    for _ in range(100):
        q, q_d = q0 + rng.uniform(0.0, 1.0, n), q0 + rng.uniform(0.0, 1.0, n)
        qd, qd_d, qdd_d = (rng.uniform(-2.0, 2.0, n) for _ in range(3))
        try:
            model.check_domain(q, qd)
            model.check_domain(q_d, qd_d)
            model.solve_mass(q, qd, np.ones(n))  # some exercise systems have M(q, qd) <= 0 in places
            model.solve_mass(q_d, qd_d, np.ones(n))
        except DomainError:  # includes SingularMassMatrix
            continue
        return q, qd, q_d, qd_d, qdd_d
    raise AssertionError(f"no state inside the domain of {model.name}")


def closed_loop_residual(model: Model, tau: np.ndarray, q, qd, q_d, qd_d, qdd_d, kp, kv) -> np.ndarray:
    """Edd + Kv E_dot + Kp E with qdd = M^-1 (tau - V - G - F) of the plant ``model``."""
    qdd = model.forward_dynamics(q, qd, tau)
    return (qdd_d - qdd) + kv * (qd_d - qd) + kp * (q_d - q)


# -- partitioned / computed torque -------------------------------------------------------
@pytest.mark.parametrize("law", ["partitioned", "computed_torque"])
@pytest.mark.parametrize("model_name", list(MODEL_FACTORIES))
def test_exact_model_gives_the_linear_error_equation_10_17(law, model_name):
    model = MODEL_FACTORIES[model_name]()
    kp = RNG.uniform(10, 400, model.n)
    kv = RNG.uniform(1, 40, model.n)
    ctrl = get_controller(law, model, {"kp": kp.tolist(), "kv": kv.tolist()}, dt=1e-3)
    for _ in range(20):
        state = random_state(model)
        tau = ctrl(0.0, *state)
        r = closed_loop_residual(model, tau, *state, kp, kv)
        # the residual is rounding of terms up to ~1e3 (Kp E with E ~ 1): 1e-10 is generous
        assert np.max(np.abs(r)) < 1e-10, r


@pytest.mark.parametrize("name", sorted(n for n in MODELS.names()))
def test_partitioned_linearises_every_registered_plant(name):
    """The partitioned law is the one the 1-DOF exercise systems use (eqs. 10.2-10.10)."""
    model = MODELS.get(name)()
    ctrl = get_controller("partitioned", model, {"k_cl": 10.0})
    kp, kv = np.full(model.n, 10.0), np.full(model.n, 2 * math.sqrt(10.0))
    for _ in range(10):
        state = random_state(model)
        r = closed_loop_residual(model, ctrl(0.0, *state), *state, kp, kv)
        assert np.max(np.abs(r)) < 1e-10, (name, r)


def test_k_cl_gives_critically_damped_gains():
    ctrl = get_controller("partitioned", chain(2), {"k_cl": [16.0, 9.0]})
    np.testing.assert_array_equal(ctrl.kp, [16.0, 9.0])
    np.testing.assert_array_equal(ctrl.kv, [8.0, 6.0])  # kv = 2 sqrt(k_CL), eq. 10.18
    scalar = get_controller("computed_torque", chain(3), {"k_cl": 25})
    np.testing.assert_array_equal(scalar.kv, [10.0] * 3)
    default = get_controller("computed_torque", chain(2))
    np.testing.assert_array_equal(default.kp, [100.0, 100.0])
    np.testing.assert_array_equal(default.kv, [20.0, 20.0])
    assert default.kv[0] == 2 * math.sqrt(default.kp[0])  # the defaults are critically damped


def test_computed_torque_is_the_partitioned_law():
    model = chain(3)
    a, b = get_controller("partitioned", model), get_controller("computed_torque", model)
    state = random_state(model)
    np.testing.assert_array_equal(a(0.0, *state), b(0.0, *state))
    assert set(b.signals()) == {"tau_servo", "tau_model"}
    alpha, beta = b.alpha_beta(state[0], state[1])
    np.testing.assert_allclose(b.signals()["tau_model"], beta, rtol=0, atol=0)


# -- feedforward -----------------------------------------------------------------------------
class SineTrajectory:
    """q_d = a sin(w t) + b per joint; only ``evaluate`` (the Protocol)."""

    def __init__(self, n: int):
        self.a, self.w, self.b = np.linspace(0.5, 1.0, n), np.linspace(1.0, 3.0, n), np.linspace(0.1, 0.4, n)

    def evaluate(self, t: float):
        s, c = np.sin(self.w * t), np.cos(self.w * t)
        return self.a * s + self.b, self.a * self.w * c, -self.a * self.w**2 * s


class SineTrajectoryMany(SineTrajectory):
    def evaluate_many(self, t):
        rows = [self.evaluate(tk) for tk in t]
        return tuple(np.array([r[i] for r in rows]) for i in range(3))


@pytest.mark.parametrize("model_name", ["one_link", "chain2", "chain3"])
def test_feedforward_on_the_path_is_the_inverse_dynamics(model_name):
    model = MODEL_FACTORIES[model_name]()
    ctrl = get_controller("feedforward", model)
    for _ in range(10):
        _, _, q_d, qd_d, qdd_d = random_state(model)
        tau = ctrl(0.0, q_d, qd_d, q_d, qd_d, qdd_d)
        expected = (model.mass_matrix(q_d) @ qdd_d + model.velocity_terms(q_d, qd_d) + model.gravity(q_d)
                    + model.friction(q_d, qd_d))
        np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-12)


def test_feedforward_servo_is_plain_torque_and_gives_eq_10_19():
    model = chain(2)
    kp, kv = np.array([100.0, 50.0]), np.array([20.0, 5.0])
    ctrl = get_controller("feedforward", model, {"kp": kp.tolist(), "kv": kv.tolist()})
    q, qd, q_d, qd_d, qdd_d = random_state(model)
    tau = ctrl(0.0, q, qd, q_d, qd_d, qdd_d)
    e, e_dot = q_d - q, qd_d - qd
    # the servo portion is Kp E + Kv E_dot in torque units, no mass scaling
    np.testing.assert_allclose(tau - model.inverse_dynamics(q_d, qd_d, qdd_d), kp * e + kv * e_dot, atol=1e-12)
    # Closed loop: Edd + M^-1 (Kv E_dot + Kp E) = M^-1 [(M(q) - M(q_d)) qdd_d + b(q, qd) - b(q_d, qd_d)],
    # which is eq. 10.19 once the book's footnote assumption M(q_d) = M(q), ... makes the right side 0.
    m = model.mass_matrix(q)
    edd = qdd_d - model.forward_dynamics(q, qd, tau)
    lhs = edd + np.linalg.solve(m, kv * e_dot + kp * e)
    rhs = np.linalg.solve(m, (m - model.mass_matrix(q_d)) @ qdd_d + model.bias(q, qd) - model.bias(q_d, qd_d))
    np.testing.assert_allclose(lhs, rhs, atol=1e-10)


@pytest.mark.parametrize("traj_cls", [SineTrajectory, SineTrajectoryMany])
def test_feedforward_table_gives_identical_torques(traj_cls):
    model, dt = chain(3), 1 / 250
    traj, times = traj_cls(3), np.arange(101) * dt
    online = get_controller("feedforward", model, {}, dt)
    table = get_controller("feedforward", model, {"table": True}, dt)
    table.plan(traj, times)
    table.reset()  # the table belongs to the trajectory and survives reset
    rng = np.random.default_rng(1)
    for t in times:
        q_d, qd_d, qdd_d = traj.evaluate(t)
        q, qd = q_d + rng.normal(0, 0.05, 3), qd_d + rng.normal(0, 0.1, 3)
        a, b = online(t, q, qd, q_d, qd_d, qdd_d), table(t, q, qd, q_d, qd_d, qdd_d)
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
        assert table.signals().keys() == online.signals().keys()
    with pytest.raises(RuntimeError, match="not one of the planned tick times"):
        table(0.5 * dt, q, qd, q_d, qd_d, qdd_d)


def test_feedforward_table_without_plan_is_refused():
    ctrl = get_controller("feedforward", chain(2), {"table": True})
    z = np.zeros(2)
    with pytest.raises(RuntimeError, match=r"plan\(trajectory, times\)"):
        ctrl(0.0, z, z, z, z, z)


# -- dual-rate computed torque --------------------------------------------------------------
def _run_ticks(ctrl, model, n_ticks, seed=3):
    """Call the controller once per tick at drifting random states; return states, torques, ages."""
    rng = np.random.default_rng(seed)
    out = []
    q, qd, q_d, qd_d, qdd_d = random_state(model, rng)
    for k in range(n_ticks):
        q, qd = q + rng.normal(0, 0.05, model.n), qd + rng.normal(0, 0.2, model.n)
        state = (q.copy(), qd.copy(), q_d, qd_d, qdd_d)
        tau = ctrl(k * ctrl.dt, *state)
        out.append((state, tau, float(ctrl.signals()["model_age"][0])))
    return out


def test_dual_rate_updates_on_an_absolute_60_hz_clock_and_holds_in_between():
    model, dt = chain(3), 1 / 250
    dual = get_controller("dual_rate_computed_torque", model, {"model_rate": 60.0}, dt)
    ct = get_controller("computed_torque", model, {}, dt)
    ticks = _run_ticks(dual, model, 250)
    # m-th update at the first tick k >= m * 250/60: 0, 5, 9, 13, 17, 21, 25, 30, ...
    expected = [math.ceil(m * 250 / 60 - 1e-9) for m in range(60)]
    updates = [k for k, (_, _, age) in enumerate(ticks) if age == 0.0]
    assert updates == expected and len(updates) == 60  # exactly 60 updates in 1 s
    last = None
    for k, (state, tau, age) in enumerate(ticks):
        q, qd, q_d, qd_d, qdd_d = state
        ref = ct(k * dt, *state)
        if k in updates:
            np.testing.assert_allclose(tau, ref, rtol=1e-12, atol=1e-12)  # fresh model = computed torque
            last = q
        else:
            # held M, B, C, G from the last update; current qd and friction
            b, c = model.configuration_space_terms(last)
            iu, ju = np.triu_indices(3, 1)
            tau_p = qdd_d + dual.kv * (qd_d - qd) + dual.kp * (q_d - q)
            held = (model.mass_matrix(last) @ tau_p + b @ (qd[iu] * qd[ju]) + c @ qd**2
                    + model.gravity(last) + model.friction(q, qd))
            np.testing.assert_allclose(tau, held, rtol=1e-12, atol=1e-10)
            assert np.max(np.abs(tau - ref)) > 1e-3  # the hold is visible: q moved by ~0.05 rad per tick
            assert age == pytest.approx((k - max(u for u in updates if u <= k)) * dt, abs=1e-15)


def test_dual_rate_at_servo_rate_equals_computed_torque():
    model, dt = chain(3), 1 / 250
    dual = get_controller("dual_rate_computed_torque", model, {"model_rate": 250.0, "k_cl": 49}, dt)
    ct = get_controller("computed_torque", model, {"k_cl": 49}, dt)
    for k, (state, tau, age) in enumerate(_run_ticks(dual, model, 50)):
        np.testing.assert_allclose(tau, ct(k * dt, *state), rtol=1e-12, atol=1e-12)
        assert age == 0.0


def test_dual_rate_integer_ratio_does_not_slip_and_reset_clears_the_hold():
    model, dt = chain(2), 0.004
    dual = get_controller("dual_rate_computed_torque", model, {"model_rate": 62.5}, dt)  # r = 4 in floats
    ages = [a for _, _, a in _run_ticks(dual, model, 41)]
    assert [k for k, a in enumerate(ages) if a == 0.0] == list(range(0, 41, 4))
    # after reset the first tick recomputes the model at the new state
    dual.reset()
    ct = get_controller("computed_torque", model, {}, dt)
    state = random_state(model)
    np.testing.assert_allclose(dual(0.0, *state), ct(0.0, *state), rtol=1e-12, atol=1e-12)


def test_dual_rate_rejects_a_model_rate_above_the_servo_rate():
    with pytest.raises(InputError, match="model_rate"):
        get_controller("dual_rate_computed_torque", chain(2), {"model_rate": 300.0}, 1 / 250)
    with pytest.raises(ValidationError, match="model_rate"):
        get_controller("dual_rate_computed_torque", chain(2), {"model_rate": 0.0}, 1 / 250)


# -- PID ------------------------------------------------------------------------------------------
def test_pid_integrates_by_the_rectangle_rule():
    model, dt = chain(2), 0.01
    kp, kv, ki = np.array([100.0, 80.0]), np.array([20.0, 10.0]), np.array([50.0, 5.0])
    ctrl = get_controller("pid", model, {"kp": kp.tolist(), "kv": kv.tolist(), "ki": ki.tolist()}, dt)
    rng = np.random.default_rng(7)
    integral = np.zeros(2)
    for k in range(5):
        q, qd, q_d, qd_d, qdd_d = (rng.normal(0, 1, 2) for _ in range(5))
        tau = ctrl(k * dt, q, qd, q_d, qd_d, qdd_d)
        integral += (q_d - q) * dt  # I_k = I_{k-1} + E_k dt, current sample included
        np.testing.assert_allclose(ctrl.signals()["integral"], integral, atol=1e-14)
        np.testing.assert_allclose(tau, qdd_d + kv * (qd_d - qd) + kp * (q_d - q) + ki * integral, atol=1e-12)
    ctrl.reset()
    z = np.zeros(2)
    ctrl(0.0, z, z, z, z, z)
    np.testing.assert_array_equal(ctrl.signals()["integral"], z)  # reset cleared the integrator


def test_pid_without_qdd_d_and_pid_gravity_adds_g():
    model = chain(3)
    state = random_state(model)
    pid = get_controller("pid", model, {"ki": 2.0})
    no_ff = get_controller("pid", model, {"ki": 2.0, "use_qdd_d": False})
    grav = get_controller("pid_gravity", model, {"ki": 2.0})
    a, b, c = pid(0.0, *state), no_ff(0.0, *state), grav(0.0, *state)
    np.testing.assert_allclose(a - b, state[4], atol=1e-12)  # only qdd_d differs
    np.testing.assert_allclose(c - a, model.gravity(state[0]), atol=1e-12)  # eq. 10.28 = 10.27 + G-hat
    np.testing.assert_allclose(grav.signals()["tau_model"], model.gravity(state[0]), atol=0)


def test_pid_integral_limit_clamps_the_integrator():
    ctrl = get_controller("pid", chain(2), {"ki": 10.0, "integral_limit": [0.05, 0.2]}, 0.01)
    z, e = np.zeros(2), np.array([1.0, -1.0])
    for k in range(30):
        tau = ctrl(k * 0.01, z, z, e, z, z)
    # unclamped it would be 30 * 0.01 = 0.3 on both joints
    np.testing.assert_allclose(ctrl.signals()["integral"], [0.05, -0.2], atol=1e-15)
    np.testing.assert_allclose(tau, 100.0 * e + 10.0 * np.array([0.05, -0.2]), atol=1e-12)


def test_pid_tau_limit_saturates_and_stops_integrating():
    ctrl = get_controller("pid", chain(2), {"kp": 100.0, "ki": 10.0, "tau_limit": 50.0}, 0.01)
    z = np.zeros(2)
    big, small = np.array([1.0, 0.1]), np.array([-0.2, 0.1])  # joint 0 saturates (100 > 50), joint 1 does not
    for k in range(10):
        tau = ctrl(k * 0.01, z, z, big, z, z)
    assert tau[0] == 50.0  # clipped to the limit
    # joint 0 froze at 0 (it saturated at the first tick); joint 1 integrated 10 ticks of 0.1
    np.testing.assert_allclose(ctrl.signals()["integral"], [0.0, 0.01], atol=1e-15)
    tau = ctrl(0.1, z, z, small, z, z)  # error reversed: integrating unwinds, allowed
    np.testing.assert_allclose(ctrl.signals()["integral"], [-0.002, 0.011], atol=1e-15)
    np.testing.assert_allclose(tau, 100 * small + 10 * np.array([-0.002, 0.011]), atol=1e-12)


# -- approximate decoupling ------------------------------------------------------------------------
@pytest.mark.parametrize("simplification, dropped", [
    ("inertia_gravity", {"V"}), ("diagonal_mass", {"offdiag"}), ("no_friction", {"F"}),
    (["inertia_gravity", "no_friction"], {"V", "F"}), (["diagonal_mass", "no_friction"], {"offdiag", "F"}),
])
def test_approximate_decoupling_drops_exactly_its_terms(simplification, dropped):
    model = chain(3)
    ctrl = get_controller("approximate_decoupling", model, {"simplification": simplification})
    for _ in range(5):
        q, qd, q_d, qd_d, qdd_d = random_state(model)
        tau = ctrl(0.0, q, qd, q_d, qd_d, qdd_d)
        m = model.mass_matrix(q)
        alpha = np.diag(np.diag(m)) if "offdiag" in dropped else m
        tau_p = qdd_d + 20.0 * (qd_d - qd) + 100.0 * (q_d - q)
        expected = (alpha @ tau_p + model.gravity(q) + (0 if "V" in dropped else model.velocity_terms(q, qd))
                    + (0 if "F" in dropped else model.friction(q, qd)))
        np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-10)
        # and the dropped terms are really there in this plant (so the test can fail)
        assert np.min(np.abs(model.velocity_terms(q, qd))) > 1e-6
        assert np.min(np.abs(m[~np.eye(3, dtype=bool)])) > 1e-6 and np.min(np.abs(model.friction(q, qd))) > 1e-6


# -- regulators of Section 10.7 ----------------------------------------------------------------------
@pytest.mark.parametrize("law, formula", [
    ("pd_gravity", lambda m, q, qd, e, kp, kv: kp * e - kv * qd + m.gravity(q)),
    ("exercise_10_11", lambda m, q, qd, e, kp, kv: kp * e - m.mass_matrix(q) @ (kv * qd) + m.gravity(q)),
    ("exercise_10_12", lambda m, q, qd, e, kp, kv: kp * e - m.mass_matrix(q) @ (kv * qd) + m.gravity(q)),
    ("exercise_10_13", lambda m, q, qd, e, kp, kv: m.mass_matrix(q) @ (kp * e - kv * qd) + m.gravity(q)),
    ("exercise_10_14", lambda m, q, qd, e, kp, kv: m.mass_matrix(q) @ (kp * e - kv * qd) + m.gravity(q)),
    ("exercise_10_15", lambda m, q, qd, e, kp, kv: kp * e - kv * qd),
])
def test_regulators_match_their_formulas(law, formula):
    model = chain(3)
    kp, kv = np.array([30.0, 40.0, 50.0]), np.array([3.0, 4.0, 5.0])
    gains = {"kp": kp.tolist(), ("kd" if law == "pd_gravity" else "kv"): kv.tolist()}
    ctrl = get_controller(law, model, gains)
    for _ in range(5):
        q, qd, q_d, qd_d, qdd_d = random_state(model)
        tau = ctrl(0.0, q, qd, q_d, qd_d, qdd_d)  # qd_d and qdd_d must be ignored
        np.testing.assert_allclose(tau, formula(model, q, qd, q_d - q, kp, kv), rtol=1e-12, atol=1e-10)
        np.testing.assert_array_equal(tau, ctrl(0.0, q, qd, q_d, qd_d + 1.0, qdd_d + 1.0))


def test_pd_gravity_holds_the_arm_at_the_set_point():
    model = chain(2)
    ctrl = get_controller("pd_gravity", model)
    q = np.array([0.3, -0.4])
    tau = ctrl(0.0, q, np.zeros(2), q, np.zeros(2), np.zeros(2))
    np.testing.assert_allclose(tau, model.gravity(q), atol=1e-12)  # equilibrium of eq. 10.46 at E = 0


# -- every law: construction, output, signals, descriptions, bad input ---------------------------------
@pytest.mark.parametrize("law", CONTROLLERS.names())
@pytest.mark.parametrize("model_name", ["one_link", "two_link_arm", "three_link_arm", "chain2", "chain3"])
def test_every_law_builds_from_defaults_and_returns_a_finite_torque(law, model_name):
    model = MODEL_FACTORIES[model_name]()
    ctrl = get_controller(law, model, None, 1 / 500)
    keys = None
    for k in range(3):
        tau = ctrl(k / 500, *random_state(model))
        assert isinstance(tau, np.ndarray) and tau.shape == (model.n,) and np.all(np.isfinite(tau))
        sig = ctrl.signals()
        assert keys is None or set(sig) == keys  # the same keys every tick
        keys = set(sig)
        assert all(np.all(np.isfinite(v)) for v in sig.values())


@pytest.mark.parametrize("law", CONTROLLERS.names())
def test_every_law_has_a_one_line_description_with_a_reference(law):
    cls = CONTROLLERS.get(law)
    assert cls.name == law and issubclass(cls.Params, ControllerParams)
    assert "\n" not in cls.description and len(cls.description) < 160
    assert any(word in cls.description for word in ("eq", "Fig.", "Section", "Exercise"))
    assert cls.__doc__ and any(ch.isdigit() for ch in cls.__doc__)


LAWS_WITH_KP = [n for n in CONTROLLERS.names() if "kp" in CONTROLLERS.get(n).Params.model_fields]


@pytest.mark.parametrize("law", LAWS_WITH_KP)
def test_negative_or_wrong_length_kp_is_refused_naming_the_field(law):
    with pytest.raises(ValidationError, match="kp"):
        get_controller(law, chain(2), {"kp": -1.0})
    with pytest.raises(ValidationError, match="kp"):
        get_controller(law, chain(2), {"kp": [10.0, float("nan")]})
    with pytest.raises(InputError, match="kp must be a vector of length 2"):
        get_controller(law, chain(2), {"kp": [10.0, 10.0, 10.0]})
    with pytest.raises(ValidationError, match="extra|kq"):
        get_controller(law, chain(2), {"kq": 1.0})


@pytest.mark.parametrize("law", ["partitioned", "computed_torque", "dual_rate_computed_torque", "approximate_decoupling"])
def test_k_cl_and_kp_together_are_refused(law):
    with pytest.raises(ValidationError, match="either k_cl or kp/kv.*kp"):
        get_controller(law, chain(2), {"kp": 100.0, "k_cl": 100.0})
    with pytest.raises(ValidationError, match="k_cl"):
        get_controller(law, chain(2), {"kv": 10.0, "k_cl": 100.0})
    with pytest.raises(ValidationError, match="k_cl"):
        get_controller(law, chain(2), {"k_cl": 0.0})


def test_other_bad_params_name_their_field():
    with pytest.raises(ValidationError, match="simplification"):
        get_controller("approximate_decoupling", chain(2), {"simplification": "no_gravity"})
    with pytest.raises(ValidationError, match="simplification"):
        get_controller("approximate_decoupling", chain(2), {"simplification": ["no_friction", "bogus"]})
    with pytest.raises(ValidationError, match="simplification"):
        get_controller("approximate_decoupling", chain(2), {"simplification": []})
    with pytest.raises(ValidationError, match="ki"):
        get_controller("pid", chain(2), {"ki": -0.1})
    with pytest.raises(ValidationError, match="integral_limit"):
        get_controller("pid", chain(2), {"integral_limit": 0.0})
    with pytest.raises(InputError, match="tau_limit"):
        get_controller("pid_gravity", chain(2), {"tau_limit": [1.0, 2.0, 3.0]})
    with pytest.raises(ValidationError, match="kd"):
        get_controller("pd_gravity", chain(2), {"kd": -1.0})
    with pytest.raises(InputError, match="dt"):
        get_controller("pid", chain(2), {}, dt=0.0)
    with pytest.raises(UnknownName, match="computed_torque"):
        get_controller("computed_torq", chain(2))
