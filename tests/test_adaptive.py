"""Adaptive control (Section 10.9): the linear-in-parameters regressors and the two adaptive laws."""

from __future__ import annotations

import numpy as np
import pytest

from app.control import CONTROLLERS, get_controller
from app.dynamics import InputError, get_model
from app.dynamics.regressors import coriolis_matrix, regressor_for, theta_from_model
from app.sim.fast.hybrid import simulate_hybrid
from app.sim.scenario import Scenario, run_scenario
from app.sim.simulator import simulate
from app.sim.trajectories import parse_trajectory

ARMS = [("one_link_arm", {"payload_mass": 0.3, "v": 0.2}),
        ("two_link_arm", {"payload_mass": 0.7, "viscous": [0.3, 0.1], "l1": 0.6, "g": 9.81}),
        ("three_link_arm", {"payload_mass": 0.4, "r3": 0.05, "viscous": [0.3, 0.1, 0.05]})]


@pytest.mark.parametrize("name,params", ARMS)
def test_regressor_reproduces_inverse_dynamics(name, params):
    """Y(q, qd, qdd) theta(model) = inverse_dynamics to 1e-10 at random states (with viscous
    friction in theta; without it, for a frictionless arm); the filtered form with qr = qd is
    the same Y, and M-hat from theta is the model's M."""
    model = get_model(name, params)
    rng = np.random.default_rng(1)
    for friction in (True, False):
        m = model if friction else model.with_params(**({"v": 0.0} if name == "one_link_arm" else
                                                         {"viscous": [0.0] * model.n}))
        reg = regressor_for(m, friction=friction)
        th = reg.theta()
        assert th.shape == (reg.n_params,) and len(reg.param_names) == reg.n_params
        for _ in range(20):
            q, qd, qdd = rng.uniform(-3, 3, m.n), rng.uniform(-2, 2, m.n), rng.uniform(-5, 5, m.n)
            tau = m.inverse_dynamics(q, qd, qdd)
            assert np.abs(reg(q, qd, qdd) @ th - tau).max() < 1e-10
            assert np.array_equal(reg.filtered(q, qd, qd, qdd), reg(q, qd, qdd))
            assert np.allclose(reg.mass_matrix(q, th), m.mass_matrix(q), rtol=0, atol=1e-13)


@pytest.mark.parametrize("name,params", ARMS[1:])
def test_christoffel_coriolis_matrix_makes_mdot_minus_2c_skew(name, params):
    """C(q, qd) qd = V (to rounding) and Mdot - 2C is skew-symmetric (eq. 10.49 in matrix form);
    Mdot by central differences along qd (error ~1e-10, we allow 1e-7)."""
    model = get_model(name, params)
    rng = np.random.default_rng(2)
    for _ in range(20):
        q, qd = rng.uniform(-3, 3, model.n), rng.uniform(-2, 2, model.n)
        c = coriolis_matrix(model, q, qd)
        assert np.abs(c @ qd - model.velocity_terms(q, qd)).max() < 1e-12
        h = 1e-6
        mdot = (model.mass_matrix(q + h * qd) - model.mass_matrix(q - h * qd)) / (2 * h)
        s = mdot - 2 * c
        assert np.abs(s + s.T).max() < 1e-7
        assert np.abs(s).max() > 1e-3          # not trivially zero


def test_payload_enters_the_documented_parameters():
    """A payload dm changes m2' (two-link: theta = [m1 + m2', m2']) and mu, s = ... + mp l3 and
    I = ... + mp l3^2 (three-link: theta = [m1 + mu, mu, s, I]) by exactly those amounts."""
    two = get_model("two_link_arm")
    d = theta_from_model(two.with_params(payload_mass=1.5)) - theta_from_model(two)
    assert np.allclose(d, [1.5, 1.5])
    three = get_model("three_link_arm")
    d = theta_from_model(three.with_params(payload_mass=2.0)) - theta_from_model(three)
    assert np.allclose(d, [2.0, 2.0, 2.0 * 0.2, 2.0 * 0.2**2])
    block = get_model("mass_spring_block")
    reg = regressor_for(block)                 # no closed form: scale factors on the model's own terms
    assert reg.param_names == ("scale_M", "scale_C", "scale_G") and np.array_equal(reg.theta(), np.ones(3))
    x, v, a = np.array([0.3]), np.array([0.5]), np.array([2.0])
    assert reg(x, v, a) @ reg.theta() == pytest.approx(block.inverse_dynamics(x, v, a) - block.friction(x, v))
    with pytest.raises(InputError, match="geometry"):
        regressor_for(three).theta(three.with_params(l1=0.6))


# -- the adaptive laws on the three-link arm ------------------------------------------------------

PLANT = get_model("three_link_arm", {"payload_mass": 2.0})
ESTIMATE = PLANT.with_params(payload_mass=1.0)          # the payload mass is 50% wrong
#: Three incommensurate frequencies: persistently exciting for the four parameters.
PATH = parse_trajectory({"type": "sinusoid", "offset": [0.3, -0.5, 0.4], "amplitude": [0.6, 0.5, 0.4],
                         "frequency": [0.37, 0.53, 0.71]})
LAWS = {"computed_torque": {"kp": 100.0, "kv": 20.0},
        "slotine_li": {"lam": 10.0, "kd": 20.0, "gamma": 1.0},
        # gamma is relative (Gamma = diag(gamma sigma^2)); 3x the default to converge within the 8 s
        "adaptive_computed_torque": {"kp": 100.0, "kv": 20.0, "psi": 5.0, "gamma": 0.3}}


@pytest.fixture(scope="module")
def runs():
    q0, qd0, _ = PATH.evaluate(0.0)
    out = {}
    for name, params in LAWS.items():
        ctl = get_controller(name, ESTIMATE, params, dt=1 / 500)
        res = simulate(PLANT, ctl, PATH, q0, qd0, 8.0, 500)
        assert res.ok, res.message
        out[name] = res
    return out


def test_adaptive_laws_track_far_better_than_computed_torque_with_the_wrong_model(runs):
    """With the payload estimated at half its 2 kg, fixed computed torque keeps an error of
    ~0.15 rad (eq. 10.25); after adapting (last 20% of an 8 s run on a persistently exciting
    path) both adaptive laws track at least 10x better -- measured 0.84 mrad (Slotine-Li) and
    0.88 mrad (adaptive computed torque, whose filtered-qd acceleration estimate leaves a small
    residual) against 149 mrad."""
    k = int(0.8 * len(runs["computed_torque"].t))
    err = {name: np.abs(res.error[k:]).max() for name, res in runs.items()}
    assert err["computed_torque"] > 0.03
    for name in ("slotine_li", "adaptive_computed_torque"):
        assert err[name] < err["computed_torque"] / 10, err


def test_parameter_estimates_are_recorded_and_converge(runs):
    """theta_hat is a signal (one row per tick) that starts at the estimate's parameters and ends
    near the plant's (the path is persistently exciting): measured within 0.8% for the masses
    and s, 11% (Slotine-Li) and 0.5% (adaptive computed torque) for the least excited inertia I,
    the error norm shrinking 68x and 30x; we allow 15% per parameter and a 5x shrink."""
    true, start = theta_from_model(PLANT), theta_from_model(ESTIMATE)
    for name in ("slotine_li", "adaptive_computed_torque"):
        th = runs[name].signals["theta_hat"]
        assert th.shape == (len(runs[name].t), 4)
        assert np.array_equal(th[0], start)
        assert np.all(np.abs(th[-1] - true) < 0.15 * np.abs(true))
        assert np.linalg.norm(th[-1] - true) < np.linalg.norm(start - true) / 5


def test_slotine_li_lyapunov_function_never_increases():
    """V = 1/2 s^T M s + 1/2 theta~^T Gamma^-1 theta~ along a 500 Hz run from an offset start.
    In continuous time Vdot = -s^T K_D s; sampled, each tick's change departs from that by
    the hold's O(dt) effect (measured at most 11% of the largest one-tick drop at 500 Hz, 7%
    at 1 kHz), but V still fell at every tick. We require no rise above 1e-9 V(0), the total
    drop to equal the integral of s^T K_D s within 5%, and V to fall by more than 95%."""
    gamma, kd = 1.0, 20.0
    ctl = get_controller("slotine_li", ESTIMATE, {"lam": 10.0, "kd": kd, "gamma": gamma}, dt=1 / 500)
    q0, qd0, _ = PATH.evaluate(0.0)
    res = simulate(PLANT, ctl, PATH, q0 + np.array([0.05, -0.05, 0.05]), qd0, 3.0, 500)
    assert res.ok, res.message
    s = res.signals["s"]
    assert np.allclose(s, res.error_dot + 10.0 * res.error, atol=1e-12)
    tt = res.signals["theta_hat"] - theta_from_model(PLANT)
    v = (np.array([0.5 * sk @ PLANT.mass_matrix(q) @ sk for sk, q in zip(s, res.q)])
         + 0.5 * np.sum(tt * tt, axis=1) / gamma)
    assert np.max(np.diff(v)) <= 1e-9 * v[0]
    diss = kd * np.sum(s * s, axis=1)
    integral = np.sum(0.5 * (diss[1:] + diss[:-1])) / 500
    assert v[0] - v[-1] == pytest.approx(integral, rel=0.05)
    assert v[-1] < 0.05 * v[0]


def test_adaptive_laws_refuse_bad_parameters_and_keep_the_estimate_physical():
    """psi must stay below kv (strict positive realness) and gamma must fit the parameter count.
    On an arm whose true parameters lie close to the edge of the physical set, an update with
    the former uniform gain (Gamma = 0.05 in theta's units) and no margin pushes the estimate
    across I mu = s^2, where M-hat would stop being positive definite; the bare projection
    (margin 0) keeps every estimate physically consistent (m1 + mu > mu > 0, I mu > s^2), so
    M-hat stays invertible and the whole 3 s run completes (status "ok", every tick), while the
    same run without the projection stops at t = 0.01 s on a singular M-hat."""
    with pytest.raises(InputError, match="psi must be below kv"):
        get_controller("adaptive_computed_torque", ESTIMATE, {"psi": 25.0})
    with pytest.raises(InputError, match="one per parameter m1_plus_mu, mu, s3, I3"):
        get_controller("slotine_li", ESTIMATE, {"gamma": [1.0, 2.0]})
    # Why this arm, path and gain. m2 and m3 small and link 3 nearly a point mass put the true
    # theta = [6.7, 2.1, 0.4, 0.081] close to the edge (I mu - s^2 = 0.0101; the estimate with half
    # the payload: 0.0051), so a gentle update (Gamma 0.05 at 1 kHz) already reaches it: measured
    # active on 50 of 3001 ticks from the 6th on. On the edge link 3 is a point mass, and M-hat is
    # singular only where it lines up with link 2 (q3 = 0 or pi); the path keeps q3 in [0.8, 1.6],
    # so M-hat stays well conditioned there (smallest eigenvalue measured 0.023, the plant's own
    # 0.024). With the law's defaults (relative gains, margin 0.25) the estimate stops at a quarter
    # of the model's centroidal inertia instead (measured): see
    # test_projection_margin_keeps_m_hat_uniformly_positive_definite.
    plant = get_model("three_link_arm", {"m2": 0.05, "m3": 0.05, "izz3": 1e-3, "payload_mass": 2.0})
    estimate = plant.with_params(payload_mass=1.0)
    path = parse_trajectory({"type": "sinusoid", "offset": [0.3, -0.5, 1.2], "amplitude": [0.6, 0.5, 0.4],
                             "frequency": [0.37, 0.53, 0.71]})
    q0, qd0, _ = path.evaluate(0.0)
    uniform = {"gamma": (0.05 / regressor_for(estimate).scale() ** 2).tolist(), "margin": 0.0}   # Gamma = 0.05
    ctl = get_controller("adaptive_computed_torque", estimate, uniform, dt=1 / 1000)
    assert np.allclose(ctl.gamma, 0.05, rtol=1e-12)
    res = simulate(plant, ctl, path, q0, qd0, 3.0, 1000)
    assert res.status == "ok", res.message
    th = res.signals["theta_hat"]
    assert th.shape == (3001, 4)                                     # the whole run, every tick
    assert np.all(th[:, 0] > th[:, 1]) and np.all(th[:, 1] > 0) and np.all(th[:, 3] * th[:, 1] > th[:, 2] ** 2)
    assert np.sum(th[:, 3] * th[:, 1] < 1.001 * th[:, 2] ** 2) >= 10   # the projection was active (measured 50)
    # M-hat positive definite at every tick, and not merely so: within 2x of the plant's smallest eigenvalue
    eig = min(np.linalg.eigvalsh(ctl.regressor.mass_matrix(q, t))[0] for q, t in zip(res.q, th))
    assert eig > 0.5 * min(np.linalg.eigvalsh(plant.mass_matrix(q))[0] for q in res.q)
    # the counterfactual: the same run with the projection switched off loses M-hat's definiteness
    bare = get_controller("adaptive_computed_torque", estimate, uniform, dt=1 / 1000)
    bare.regressor.project = lambda theta, margin=0.0: np.array(theta, dtype=float)
    res = simulate(plant, bare, path, q0, qd0, 3.0, 1000)
    assert res.status == "controller_error" and "not positive definite" in res.message, res.message
    assert set(CONTROLLERS.names()) >= {"slotine_li", "adaptive_computed_torque"}


# -- adaptive computed torque with its defaults: an unknown 1 kg payload on the three-link arm -----

class SumOfSines:
    """q_d = offset + sum_k a_k sin(2 pi f_k t + phi_k) per joint (rows: joints, columns: terms)."""

    def __init__(self, offset: list[float], amplitude: list[list[float]], frequency: list[list[float]],
                 phase: list[list[float]]):
        self.offset, self.amplitude = np.array(offset), np.array(amplitude)
        self.omega, self.phase = 2 * np.pi * np.array(frequency), np.array(phase)

    def evaluate_many(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        arg = self.omega * np.asarray(t, dtype=float).reshape(-1, 1, 1) + self.phase
        a, w = self.amplitude, self.omega
        return (self.offset + (a * np.sin(arg)).sum(-1), (a * w * np.cos(arg)).sum(-1),
                (-a * w * w * np.sin(arg)).sum(-1))

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return tuple(x[0] for x in self.evaluate_many(np.array([t])))


PAYLOAD = get_model("three_link_arm", {"payload_mass": 1.0})
NO_PAYLOAD = PAYLOAD.with_params(payload_mass=0.0)               # the controller's model: no payload
#: Two sinusoids per joint at six incommensurate frequencies (0.31 - 1.31 Hz): persistently exciting.
PE_PATH = SumOfSines([0.3, -0.5, 0.4], [[0.4, 0.2], [0.35, 0.2], [0.3, 0.2]],
                     [[0.31, 0.83], [0.43, 1.07], [0.59, 1.31]], [[0.0, 1.0], [0.5, 2.0], [1.0, 0.3]])


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x)))


def test_adaptive_computed_torque_defaults_learn_an_unknown_payload():
    """Issue 14 (item 7). With the defaults, from q = q_d(0) at rest (a scenario's default start),
    30 s at 500 Hz on a persistently exciting path: the RMS tracking error of the last 3 s is 10x
    below that of the first 3 s (measured 55x: 0.29 mrad) and 10x below fixed computed torque with
    the payload-less model (measured 364x), and all four parameters -- the payload changes each --
    end within 5% (measured -0.13, +0.04, -0.93, -0.38%). The former law, with its uniform gain
    0.1, ended 7-16% off here, and the former tests' gains [10, 10, 0.2, 0.01] lost M-hat's
    definiteness at 8 ms. (About 10 s of CPU: the plant compiled, the law in Python.)"""
    q0, dt, k = PE_PATH.evaluate(0.0)[0], 1 / 500, 3 * 500
    ctl = get_controller("adaptive_computed_torque", NO_PAYLOAD, dt=dt)
    res = simulate_hybrid(PAYLOAD, ctl, PE_PATH, q0, np.zeros(3), 30.0, 500)
    assert res.status == "ok" and len(res.t) == 15001, res.message
    fixed = simulate_hybrid(PAYLOAD, get_controller("computed_torque", NO_PAYLOAD, dt=dt), PE_PATH, q0,
                            np.zeros(3), 30.0, 500)
    late = _rms(res.error[-k:])
    assert late < _rms(res.error[:k]) / 10 and late < _rms(fixed.error[-k:]) / 10, (late, _rms(res.error[:k]))
    true = theta_from_model(PAYLOAD)
    assert np.all(np.abs(res.signals["theta_hat"][-1] - true) < 0.05 * true), res.signals["theta_hat"][-1] / true


def test_adaptive_computed_torque_defaults_hold_at_a_finer_servo_period():
    """The scenario document a user writes -- the law by name with no parameters, the payload
    unknown to the model, the default start q = q_d(0) at rest, one sinusoid per joint -- runs to
    the end at 500 Hz and at 2 kHz: both 5 s runs track 5x better in the last second than in the
    first (measured 10.5x and 17x) and shrink the parameter error (norm measured /3.8 and /24),
    the finer period doing better, not worse. The former law diverged at 0.038 s at 500 Hz and at
    2 kHz ran s and I to 16x and 75x their true values."""
    doc = {"model": {"name": "three_link_arm", "params": {"payload_mass": 1.0}},
           "model_estimate": {"params": {"payload_mass": 0.0}},
           "controller": {"name": "adaptive_computed_torque"},
           "trajectory": {"type": "sinusoid", "offset": [0.3, -0.5, 0.4], "amplitude": [0.6, 0.5, 0.4],
                          "frequency": [0.37, 0.53, 0.71]},
           "duration": 5.0}
    true, start = theta_from_model(PAYLOAD), theta_from_model(NO_PAYLOAD)
    shrink = {}
    for rate in (500, 2000):
        res = run_scenario(Scenario.model_validate({**doc, "servo_rate": rate}))
        assert res.status == "ok" and len(res.t) == 5 * rate + 1, res.message
        assert _rms(res.error[-rate:]) < _rms(res.error[:rate]) / 5, rate
        shrink[rate] = np.linalg.norm(start - true) / np.linalg.norm(res.signals["theta_hat"][-1] - true)
    assert shrink[500] > 2 and shrink[2000] > shrink[500], shrink


def test_projection_margin_keeps_m_hat_uniformly_positive_definite():
    """regressor.project(theta, margin) keeps the masses and link 3's centroidal inertia at least
    ``margin``, its inertia at most 1 / margin, times the model's: however wild the estimate,
    M-hat(q) then stays positive definite with a bounded inverse (book arm, margin 0.25: smallest
    eigenvalue >= 0.25 x the model's, also under an adversarial search; we require 0.2x), while
    estimates inside (the arm with its payload) pass unchanged. The scale of s, zero on the book's
    arm, is its consistency bound sqrt(mu I). A gain 30x the default, from rest, drives the
    estimate onto these bounds (measured on 139 ticks) yet the 4 s run completes with M-hat's
    smallest eigenvalue >= 0.0235 along it; with margin 0 it diverges at 6 ms."""
    reg = regressor_for(NO_PAYLOAD)
    assert np.allclose(reg.scale(), [7.9, 3.3, np.sqrt(3.3 * 0.1), 0.1])
    inside = theta_from_model(PAYLOAD)
    assert np.array_equal(reg.project(inside, 0.25), inside)
    rng = np.random.default_rng(4)
    qs = rng.uniform(-np.pi, np.pi, (40, 3))
    floor = min(np.linalg.eigvalsh(NO_PAYLOAD.mass_matrix(q))[0] for q in qs)          # 0.075
    for _ in range(200):
        th = reg.project(reg.theta() * np.exp(rng.uniform(-4, 4, 4)) * rng.choice([-1.0, 1.0], 4), 0.25)
        assert 0.25 * 3.3 <= th[1] <= 3.3 / 0.25 and th[0] - th[1] >= 0.25 * 4.6 * (1 - 1e-9)
        assert th[3] <= 0.1 / 0.25 and th[3] - th[2] ** 2 / th[1] >= 0.25 * 0.1 * (1 - 1e-9)
        assert min(np.linalg.eigvalsh(reg.mass_matrix(q, th))[0] for q in qs) > 0.2 * floor
    q0 = PE_PATH.evaluate(0.0)[0]
    eig = {}
    for margin, status in ((0.25, "ok"), (0.0, "diverged")):
        ctl = get_controller("adaptive_computed_torque", NO_PAYLOAD, {"gamma": 3.0, "margin": margin}, dt=1 / 500)
        res = simulate_hybrid(PAYLOAD, ctl, PE_PATH, q0, np.zeros(3), 4.0, 500)
        assert res.status == status, res.message
        eig[margin] = min(np.linalg.eigvalsh(reg.mass_matrix(q, t))[0] for q, t in zip(res.q, res.signals["theta_hat"]))
    assert eig[0.25] > 0.2 * floor and eig[0.0] < 1e-3 * floor, eig      # margin 0: M-hat all but singular


def test_scenario_runs_an_adaptive_controller():
    """A document with a model estimate that gets the payload wrong runs the Slotine-Li law through
    Scenario + run_scenario; the estimate starts at the document's model_estimate and moves
    toward the plant's parameters."""
    doc = {"model": {"name": "two_link_arm", "params": {"payload_mass": 1.0}},
           "model_estimate": {"params": {"payload_mass": 0.5}},
           "controller": {"name": "slotine_li", "params": {"lam": 10, "kd": 10, "gamma": 2.0}},
           "trajectory": {"type": "sinusoid", "offset": [0.3, -0.8], "amplitude": [0.6, 0.5], "frequency": [0.4, 0.6]},
           "duration": 3.0, "servo_rate": 500}
    sc = Scenario.model_validate(doc)
    res = run_scenario(sc)
    assert res.ok, res.message
    th = res.signals["theta_hat"]
    plant = sc.model.build()
    true, start = theta_from_model(plant), theta_from_model(plant.with_params(payload_mass=0.5))
    assert np.array_equal(th[0], start)
    assert np.linalg.norm(th[-1] - true) < 0.5 * np.linalg.norm(start - true)
