"""The compiled loop (app.sim.fast) against the plain reference loop (app.sim.simulator).

Every supported (model, controller) pair and every simulator option must give
the plain loop's run: same status, same stop tick and message, and q, qd, tau
equal to 1e-12. The results are not bitwise equal only because the small
linear solves and matrix-vector products sum in another order (LDL^T and
straight loops here, LAPACK/BLAS with fused multiply-adds in NumPy): a few
ulps per evaluation (measured: <= 2e-16 in q, <= 1e-13 in tau for the
programming exercise), which a stable closed loop does not amplify. 1e-12 is
a thousand times that and still far below anything visible.

The compiled code is cached on disk by numba, so only the first run after an
edit of app/sim/fast/kernels.py pays the compilation (one loop per model).
"""

from __future__ import annotations

import numpy as np
import pytest

from app.control import get_controller
from app.control.computed_torque import ComputedTorque
from app.dynamics import get_model
from app.dynamics.block import EXAMPLE_10_2
from app.dynamics.serial_chain import SerialChain
from app.sim.disturbances import ConstantDisturbance, PulseDisturbance, SinusoidDisturbance, StepDisturbance
from app.sim.fast import FastPathUnsupported, simulate_fast, supports
from app.sim.scenario import Scenario, run_scenario
from app.sim.simulator import simulate
from app.sim.trajectories import parse_trajectory

TOL = 1e-12  # see the module docstring

MODELS = ["one_link_arm", "two_link_arm", "three_link_arm", "mass_spring_block", "two_mass_system",
          "exercise_10_1", "exercise_10_2", "exercise_10_5", "exercise_10_10", "exercise_10_17", "exercise_10_18"]
CONTROLLERS = [
    ("computed_torque", {}), ("partitioned", {"k_cl": 64.0}), ("pid", {"ki": 5.0}), ("pid_gravity", {"ki": 2.0}),
    ("pd_gravity", {}), ("feedforward", {}), ("feedforward", {"table": True}), ("exercise_10_11", {}),
    ("exercise_10_12", {}), ("exercise_10_13", {}), ("exercise_10_14", {}), ("exercise_10_15", {}),
    ("open_loop", {"torque": 0.5}), ("approximate_decoupling", {}),
    ("approximate_decoupling", {"simplification": ["diagonal_mass", "no_friction"]}),
    ("dual_rate_computed_torque", {"model_rate": 60.0}),
]
# Offsets keep Exercise 10.1 (theta >= 0) and 10.17 (x > 0) inside their domains at the start.
OFFSET = {1: [0.6], 2: [0.3, -0.4], 3: [0.3, -0.5, 0.4]}
AMPLITUDE = {1: [0.2], 2: [0.3, 0.2], 3: [0.5, 0.4, 0.3]}


def sine(n: int, frequency: float = 0.5):
    return parse_trajectory({"type": "sinusoid", "offset": OFFSET[n], "amplitude": AMPLITUDE[n],
                             "frequency": frequency})


def assert_same(fast, plain, relative: bool = False):
    """Same status, stop tick and message; states, torques and signals within TOL.

    ``relative``: compare q, qd, tau relative to their size (for a run that blows up to
    1e6, where one ulp is already 1e-10).
    """
    assert fast.status == plain.status, (fast.message, plain.message)
    assert fast.message == plain.message
    assert fast.t_stop == plain.t_stop
    assert len(fast.t) == len(plain.t)
    for name in ("q", "qd", "tau"):
        a, b = getattr(fast, name), getattr(plain, name)
        assert a.shape == b.shape, name
        s = max(1.0, np.max(np.abs(b), initial=0.0)) if relative else 1.0
        assert np.max(np.abs(a - b), initial=0.0) <= TOL * s, (name, np.max(np.abs(a - b)))
    # qdd and the signals are M^-1 (...) and model torques: relative to their size
    scale = max(1.0, np.max(np.abs(plain.qdd), initial=0.0))
    assert np.max(np.abs(fast.qdd - plain.qdd), initial=0.0) <= TOL * scale
    assert set(fast.signals) == set(plain.signals)
    for key, val in plain.signals.items():
        assert fast.signals[key].shape == val.shape, key
        s = max(1.0, np.max(np.abs(val), initial=0.0))
        assert np.max(np.abs(fast.signals[key] - val), initial=0.0) <= TOL * s, key


def both(plant, controller, trajectory, q0, qd0, duration, rate, relative=False, **options):
    assert supports(plant, controller, options)
    fast = simulate_fast(plant, controller, trajectory, q0, qd0, duration, rate, **options)
    plain = simulate(plant, controller, trajectory, q0, qd0, duration, rate, **options)
    assert_same(fast, plain, relative)
    return fast, plain


@pytest.mark.parametrize("model", MODELS)
def test_every_controller_matches_the_plain_loop(model):
    """0.12 s at 1 kHz (120 ticks) per law, from an initial error, for every built-in law."""
    plant = get_model(model)
    n = plant.n
    traj = sine(n)
    q0 = traj.evaluate(0.0)[0] + 0.05
    qd0 = np.full(n, 0.1)  # > 0 so that Exercise 10.17's inertia a x^2 xd starts positive
    statuses = set()
    for name, params in CONTROLLERS:
        estimate = plant.with_params()
        ctl = get_controller(name, estimate, params, dt=1e-3)
        fast, _ = both(plant, ctl, traj, q0, qd0, 0.12, 1000.0)
        statuses.add(fast.status)
    assert "ok" in statuses or model == "exercise_10_17"


def test_programming_exercise_task_matches_to_1e_12():
    """The benchmark task itself (three-link arm, computed torque, 1 kHz), first 2 s of the 5 s."""
    arm = get_model("three_link_arm")
    ctl = get_controller("computed_torque", arm, {"kp": 100, "kv": 20}, dt=1e-3)
    fast, plain = both(arm, ctl, sine(3), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 2.0, 1000.0)
    assert fast.ok and len(fast.t) == 2001
    # the tracking error has decayed (computed torque, eq. 10.17): same physics, not just same numbers
    assert np.abs(fast.error[-1]).max() < 1e-3


def test_estimate_mismatch_payload():
    arm = get_model("three_link_arm", {"payload_mass": 0.5})
    ctl = get_controller("computed_torque", arm.with_params(payload_mass=0.0), {}, dt=1e-3)
    both(arm, ctl, sine(3), [0.3, -0.5, 0.4], [0, 0, 0], 1.0, 1000.0)


@pytest.mark.parametrize("options", [
    {"substeps": 4},
    {"computation_delay": True},
    {"noise_std": (1e-3, [1e-2, 2e-2, 0.0]), "seed": 7},
    {"disturbance": ConstantDisturbance(torque=[1.0, -2.0, 0.5])},
    {"disturbance": StepDisturbance(torque=[1.0, 0.0, 0.5], start=0.1234)},
    {"disturbance": PulseDisturbance(torque=[5.0, 5.0, 5.0], start=0.2, width=0.05)},
    {"disturbance": SinusoidDisturbance(torque=[1.0, 2.0, 3.0], frequency=3.0)},
    {"disturbance": lambda t: np.array([np.cos(t), 0.0, t]), "substeps": 2},
    {"substeps": 3, "computation_delay": True, "noise_std": (1e-4, 1e-3), "seed": 3,
     "disturbance": StepDisturbance(torque=[1.0, 1.0, 1.0], start=0.25)},
], ids=["substeps", "delay", "noise", "constant", "step", "pulse", "sinusoid", "callable", "combined"])
def test_options_match(options):
    arm = get_model("three_link_arm")
    for name, params in [("computed_torque", {}), ("pid_gravity", {"ki": 1.0})]:
        ctl = get_controller(name, arm, params, dt=1e-3)
        both(arm, ctl, sine(3), [0.35, -0.45, 0.4], [0, 0, 0], 0.3, 1000.0, **options)


def test_coulomb_friction_sticking_block():
    """Example 10.2's block: released from rest, it slides and sticks short of x = 0 (stiction)."""
    block = get_model("mass_spring_block", EXAMPLE_10_2)
    ctl = get_controller("open_loop", block, {"torque": 0.0}, dt=1e-3)
    hold = parse_trajectory({"type": "setpoint", "q": [0.0]})
    fast, _ = both(block, ctl, hold, [1.2], [0.0], 4.0, 1000.0)
    assert fast.qd[-1, 0] == 0.0 and abs(fast.q[-1, 0]) <= 0.5 + 1e-9  # stuck inside the band |k x| <= b_c


def test_coulomb_friction_sticking_arms():
    """Coulomb joints that stick and slip (Karnopp with stuck / free joint partitions)."""
    arm = get_model("three_link_arm", {"coulomb": [2.0, 1.0, 0.3], "viscous": [0.1, 0.1, 0.1]})
    hold = parse_trajectory({"type": "setpoint", "q": [0.2, -0.3, 0.1]})
    ctl = get_controller("pid", arm, {"kp": 20.0, "kv": 5.0}, dt=1e-3)
    fast, _ = both(arm, ctl, hold, [0.25, -0.3, 0.12], [0, 0, 0], 0.6, 1000.0)
    assert np.any(fast.qd == 0.0)  # some joint was held by stiction
    one = get_model("one_link_arm", {"c": 2.0, "v": 0.1})
    ctl = get_controller("pd_gravity", one, {"kp": 5.0, "kd": 1.0}, dt=1e-3)
    fast, _ = both(one, ctl, parse_trajectory({"type": "setpoint", "q": [0.3]}), [0.0], [0.0], 0.6, 1000.0,
                   substeps=2)
    assert np.any(fast.qd[1:] == 0.0)
    two = get_model("two_link_arm", {"coulomb": [1.0, 0.5]})
    ctl = get_controller("pid_gravity", two, {"kp": 10.0, "kv": 2.0, "tau_limit": 20.0, "ki": 3.0,
                                              "integral_limit": 0.05}, dt=1e-3)
    both(two, ctl, parse_trajectory({"type": "setpoint", "q": [0.2, 0.3]}), [0.0, 0.0], [0.0, 0.0], 0.6, 1000.0)


def test_diverging_run_stops_at_the_same_tick():
    arm = get_model("two_link_arm")
    ctl = get_controller("pid", arm, {"kp": 1e6, "kv": 0.0}, dt=1e-2)
    fast, _ = both(arm, ctl, sine(2), [0.3, -0.4], [0, 0], 5.0, 100.0, relative=True)
    assert fast.status == "diverged" and len(fast.t) < 501


def test_domain_errors_match():
    """Exercise 10.1 needs theta >= 0: the plant leaves the domain, or the controller's M-hat does."""
    ex = get_model("exercise_10_1")
    down = parse_trajectory({"type": "sinusoid", "offset": [0.1], "amplitude": [0.5], "frequency": 1.0})
    ctl = get_controller("computed_torque", ex, {}, dt=1e-3)
    fast, _ = both(ex, ctl, down, [0.1], [0.0], 1.0, 1000.0)
    assert fast.status in ("domain_error", "controller_error")
    ctl = get_controller("pd_gravity", ex, {"kp": 50.0}, dt=1e-3)  # no M-hat: the plant fails
    fast, _ = both(ex, ctl, parse_trajectory({"type": "setpoint", "q": [-0.5]}), [0.1], [0.0], 1.0, 1000.0)
    assert fast.status == "domain_error"
    # Exercise 10.17: inertia a x^2 xd vanishes at xd = 0 -> SingularMassMatrix at the first tick
    ex17 = get_model("exercise_10_17")
    ctl = get_controller("pd_gravity", ex17, {}, dt=1e-3)
    fast, _ = both(ex17, ctl, parse_trajectory({"type": "setpoint", "q": [1.0]}), [1.0], [0.0], 0.1, 1000.0)
    assert fast.status == "domain_error" and len(fast.t) == 0


def test_feedforward_table_leaving_the_domain_raises_like_plain():
    ex = get_model("exercise_10_1")
    ctl = get_controller("feedforward", ex, {"table": True}, dt=1e-3)
    down = parse_trajectory({"type": "sinusoid", "offset": [0.1], "amplitude": [0.5], "frequency": 1.0})
    with pytest.raises(Exception) as plain_err:
        simulate(ex, ctl, down, [0.1], [0.0], 1.0, 1000.0)
    with pytest.raises(type(plain_err.value)):
        simulate_fast(ex, ctl, down, [0.1], [0.0], 1.0, 1000.0)


def test_unsupported_combinations_use_the_plain_loop():
    arm = get_model("three_link_arm")
    ctl = get_controller("computed_torque", arm, {})
    assert supports(arm, ctl, {"substeps": 2})
    assert not supports(arm, ctl, {"integrator": "scipy"})

    class StudentLaw(ComputedTorque):  # a subclass may change anything: plain loop only
        name = "student"

    assert not supports(arm, StudentLaw(arm, {}))
    with pytest.raises(FastPathUnsupported):
        simulate_fast(arm, StudentLaw(arm, {}), sine(3), np.zeros(3), np.zeros(3), 0.1, 1000.0)


# -- serial chains (code 11): any chain of modified DH links, the PUMA 560 ---------------------------------
def _random_chain(rng: np.random.Generator, n: int) -> SerialChain:
    """A 3-D chain with twisted axes, offsets, every fourth joint prismatic, full inertia tensors, a payload."""
    links = []
    for k in range(n):
        rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        inertia = rot @ np.diag(rng.uniform(0.05, 0.1, 3)) @ rot.T  # principal moments within 2x: physical
        links.append({"alpha": float(rng.uniform(-2, 2)), "a": float(rng.uniform(-0.5, 0.5)),
                      "d": float(rng.uniform(-0.3, 0.3)), "theta": float(rng.uniform(-1, 1)),
                      "joint": "prismatic" if k % 4 == 3 else "revolute", "mass": float(rng.uniform(0.5, 3)),
                      "com": tuple(rng.uniform(-0.2, 0.2, 3).tolist()),
                      "inertia": tuple(tuple(r) for r in inertia.tolist()), "viscous": float(rng.uniform(0, 1))})
    return SerialChain({"links": links, "gravity": (0.0, -9.81, 0.0), "payload_mass": 0.7, "tool": (0.1, 0.0, 0.05)})


@pytest.mark.parametrize("n", [1, 2, 3, 6, 12])
def test_compiled_chain_terms_equal_the_newton_euler_of_the_plain_chain(n):
    """M (composite rigid bodies), V, G, V + G in one pass and the viscous friction of the compiled chain against
    SerialChain's NumPy Newton-Euler (eqs. 6.45-6.53; M a pass per column), at random states of random chains
    with prismatic joints and a payload: other sums of the same terms, so a few ulps (measured <= 6e-16
    relative); 1e-12 relative to the largest entry."""
    from app.sim.fast.kernels import _chain_plant, terms
    from app.sim.fast.models import pack_model

    rng = np.random.default_rng(n)
    chain = _random_chain(rng, n)
    p, _ = pack_model(chain)
    M, V, G, S = np.empty((n, n)), np.empty(n), np.empty(n), np.empty(n)
    M2, B = np.empty((n, n)), np.empty(n)
    for _ in range(10):
        q, qd = rng.uniform(-2, 2, n), rng.uniform(-2, 2, n)
        assert terms(11, p, q, qd, M, V, G, S) == 0
        bias = chain.velocity_terms(q, qd) + chain.gravity(q)
        _chain_plant(p, q, qd, M2, B, S)  # M and V + G in one pass: what the plant and computed torque use
        for got, want in ((M, chain.mass_matrix(q)), (V, chain.velocity_terms(q, qd)), (G, chain.gravity(q)),
                          (S, chain.smooth_friction(q, qd)), (M2, chain.mass_matrix(q)), (B, bias)):
            assert np.max(np.abs(got - want)) <= 1e-12 * max(1.0, np.max(np.abs(want)))
        assert np.array_equal(M, M.T)  # the composite-rigid-body M is symmetric by construction


def test_chains_run_every_compiled_law_like_the_plain_loop():
    """The default serial chain (the two-link arm as a chain) with every built-in law, and the PUMA 560 with
    the laws of its presets, on the compiled loop against the plain one."""
    chain = get_model("serial_chain")
    traj = sine(2)
    q0, qd0 = traj.evaluate(0.0)[0] + 0.05, np.full(2, 0.1)
    for name, params in CONTROLLERS:
        both(chain, get_controller(name, chain.with_params(), params, dt=1e-3), traj, q0, qd0, 0.12, 1000.0)
    puma = get_model("puma_560", {"payload_mass": 2.0})
    path = parse_trajectory({"type": "sinusoid", "offset": [0.0, -0.6, 0.4, 0.0, 0.6, 0.0],
                             "amplitude": [0.6, 0.3, 0.3, 0.6, 0.3, 0.6], "frequency": 0.3})
    q0 = path.evaluate(0.0)[0] + 0.02
    for name, params, estimate in (("computed_torque", {}, {"payload_mass": 0.0}), ("computed_torque", {}, {}),
                                   ("pid", {"kp": 400, "kv": 40}, {}), ("pd_gravity", {}, {})):
        ctl = get_controller(name, puma.with_params(**estimate), params, dt=1e-3)
        both(puma, ctl, path, q0, np.zeros(6), 0.05, 1000.0, relative=True)


def test_puma_560_conserves_energy_and_tracks_with_a_perfect_model():
    """Unforced and frictionless, the PUMA 560's energy is constant (RK4 at 1 ms: drift ~(w dt)^4 of the
    kinetic energy exchanged; bound 1e-7 as for the other arms, tests/test_dynamics_models.py); under computed
    torque with the exact model the error of eq. 10.17 dies out (5 s at 1 kHz, final error < 1e-3 rad: the
    issue's criterion; measured ~2e-4 rad)."""
    puma = get_model("puma_560")
    q0, qd0 = np.array([0.3, -0.8, 0.5, 0.4, 0.9, -0.2]), np.array([1.0, -0.5, 0.8, 2.0, -1.5, 3.0])
    free = simulate_fast(puma, get_controller("open_loop", puma, {"torque": 0.0}),
                         parse_trajectory({"type": "setpoint", "q": [0.0] * 6}), q0, qd0, 5.0, 1000.0)
    assert free.status == "ok"
    energy = np.array([puma.total_energy(q, qd) for q, qd in zip(free.q[::10], free.qd[::10])])
    kinetic = max(puma.kinetic_energy(q, qd) for q, qd in zip(free.q[::10], free.qd[::10]))
    assert np.max(np.abs(energy - energy[0])) / kinetic < 1e-7
    path = parse_trajectory({"type": "sinusoid", "offset": [0.0, -0.6, 0.4, 0.0, 0.6, 0.0],
                             "amplitude": [0.6, 0.3, 0.3, 0.6, 0.3, 0.6], "frequency": 0.3})
    run = simulate_fast(puma, get_controller("computed_torque", puma.with_params(), {"kp": 100, "kv": 20}, dt=1e-3),
                        path, path.evaluate(0.0)[0], np.zeros(6), 5.0, 1000.0)
    assert run.ok and np.abs(run.error[-1]).max() < 1e-3


@pytest.mark.parametrize("estimate", [{}, {"payload_mass": 0.5}], ids=["perfect model", "payload missing"])
def test_a_chains_first_rk4_stage_reusing_the_laws_terms_changes_no_bit(estimate):
    """With a perfect model and exact measurements, the compiled loop hands the law's M(q) and V + G to the
    tick's first RK4 stage instead of evaluating them again. Zero sensor noise takes the path that evaluates
    them afresh (noise_std given) on the same numbers: every sample must be equal to the last bit."""
    puma = get_model("puma_560", {"payload_mass": 0.5})
    path = parse_trajectory({"type": "sinusoid", "offset": [0.1, -0.6, 0.4, 0.2, 0.6, 0.3],
                             "amplitude": [0.6, 0.3, 0.3, 0.6, 0.3, 0.6], "frequency": 0.3})
    law = lambda: get_controller("computed_torque", puma.with_params(**estimate), {"kp": 100, "kv": 20}, dt=1e-3)
    q0 = path.evaluate(0.0)[0] + 0.03
    reused = simulate_fast(puma, law(), path, q0, np.full(6, 0.2), 1.0, 1000.0)
    fresh = simulate_fast(puma, law(), path, q0, np.full(6, 0.2), 1.0, 1000.0, noise_std=(0.0, 0.0), seed=1)
    assert reused.ok and fresh.ok
    for name in ("q", "qd", "qdd", "tau"):
        assert np.array_equal(getattr(reused, name), getattr(fresh, name)), name


def test_run_scenario_engines_agree():
    doc = {"model": {"name": "three_link_arm"},
           "controller": {"name": "computed_torque", "params": {"kp": 100, "kv": 20}},
           "trajectory": {"type": "sinusoid", "offset": [0.3, -0.5, 0.4], "amplitude": [0.5, 0.4, 0.3],
                          "frequency": 0.5},
           "initial_state": {"q": [0, 0, 0], "qd": [0, 0, 0]}, "duration": 1.0, "servo_rate": 1000,
           "noise": {"q_std": 1e-4, "qd_std": 1e-3, "seed": 5}}
    sc = Scenario.model_validate(doc)
    assert_same(run_scenario(sc, engine="fast"), run_scenario(sc, engine="plain"))
    assert_same(run_scenario(sc, engine="auto"), run_scenario(sc, engine="plain"))
    scipy_doc = Scenario.model_validate({**doc, "integrator": "scipy", "duration": 0.01})
    with pytest.raises(ValueError, match="engine='fast'"):
        run_scenario(scipy_doc, engine="fast")
    assert run_scenario(scipy_doc, engine="auto").ok  # auto falls back to the plain loop
    with pytest.raises(ValueError, match="engine"):
        run_scenario(sc, engine="turbo")


def test_readiness_check_matches_the_compiled_signature():
    """is_ready() looks the loop up by the argument types simulate_fast really passes."""
    from app.sim.fast.engine import _signature, is_ready
    from app.sim.fast.kernels import RUNNERS

    arm = get_model("three_link_arm")
    ctl = get_controller("computed_torque", arm, {}, dt=1e-3)
    simulate_fast(arm, ctl, sine(3), [0.3, -0.5, 0.4], [0, 0, 0], 0.01, 1000.0)
    assert _signature() in RUNNERS[2].overloads
    assert is_ready(arm) and is_ready(arm, load=True)
    from app.arms.two_link import TwoLinkArm

    class Custom(TwoLinkArm):  # a subclass may override a term: no kernel, never "ready"
        name = "custom_two_link"

    assert not is_ready(Custom(), load=True)


# -- the server: engine "auto" never waits for a compilation ------------------------------------

def _api():
    from test_api_support import client_for, exercise, settings_for

    return client_for, exercise, settings_for


def _series_close(a: dict, b: dict) -> None:
    # the response rounds series to 6 significant digits (app.jobs.tasks.SIGNIFICANT_DIGITS)
    for key in ("q", "qd", "tau"):
        x, y = np.array(a[key], dtype=float), np.array(b[key], dtype=float)
        assert x.shape == y.shape and np.allclose(x, y, rtol=2e-6, atol=1e-9), key


def test_server_runs_plain_until_the_warm_up_has_finished(tmp_path, monkeypatch):
    """A request arriving while the warm-up still runs is served by the plain loop, at once."""
    import sys

    from app.api.service import FastPathWarmer

    client_for, exercise, settings_for = _api()
    # a warm-up that never finishes: the server must neither wait for it at start nor per request
    monkeypatch.setattr(FastPathWarmer, "command", [sys.executable, "-c", "import time; time.sleep(600)"])
    with client_for(settings_for(tmp_path, workers=1)) as c:
        warmer = c.app.state.services.warmer
        plain = c.post("/api/simulations", json=exercise(duration=0.3)).json()
        assert warmer.state == "warming" and not warmer.ready_models
        assert c.get("/api/health").json()["fast_path"] == {"state": "warming", "models": [], "seconds": None}
        assert plain["status"] == "ok" and plain["engine"] == "plain"
        # asked for explicitly, the compiled loop runs anyway (loaded from numba's cache in the worker)
        fast = c.post("/api/simulations", json=exercise(duration=0.3, engine="fast")).json()
        assert fast["status"] == "ok" and fast["engine"] == "fast"
        _series_close(fast, plain)
        r = c.post("/api/simulations", json=exercise(duration=0.3, engine="fast", integrator="scipy"))
        assert r.status_code == 422 and "engine" in r.text
        proc = warmer._proc
    assert warmer.state == "unavailable" and (proc is None or proc.poll() is not None)  # child killed on stop


def test_the_warm_up_covers_every_plant_the_grader_simulates():
    """A graded exercise's plant with a compiled loop must be warmed at start: the grader's runs take the
    hybrid loop only once its kernel is in numba's disk cache (left out, a fresh server grades on the plain
    loop, several times slower)."""
    from app.dynamics import get_model
    from app.grading.exercise import list_exercises, load_exercise
    from app.sim.fast.engine import WARM_UP_MODELS
    from app.sim.fast.models import model_code

    graded = {load_exercise(e).meta.model for e in list_exercises()}
    compiled = {m for m in graded if model_code(get_model(m, {})) is not None}
    assert compiled and compiled <= set(WARM_UP_MODELS), sorted(compiled - set(WARM_UP_MODELS))
    assert WARM_UP_MODELS[:3] == ("one_link_arm", "two_link_arm", "three_link_arm")  # the playground's first


def test_server_uses_the_compiled_loop_once_warm(tmp_path, monkeypatch):
    import sys
    import time

    from app.api.service import FastPathWarmer

    client_for, exercise, settings_for = _api()
    monkeypatch.setattr(FastPathWarmer, "command", [sys.executable, "-m", "app.api.warm", "three_link_arm"])
    with client_for(settings_for(tmp_path, workers=1)) as c:
        warmer = c.app.state.services.warmer
        deadline = time.monotonic() + 900  # a cold cache compiles the loop first (seconds to minutes)
        while warmer.state == "warming" and time.monotonic() < deadline:
            time.sleep(0.1)
        assert warmer.state == "ready" and warmer.ready_models == {"three_link_arm"}
        health = c.get("/api/health").json()["fast_path"]
        assert health["state"] == "ready" and health["models"] == ["three_link_arm"] and health["seconds"] > 0
        fast = c.post("/api/simulations", json=exercise(duration=1.0)).json()
        plain = c.post("/api/simulations", json=exercise(duration=1.0, engine="plain")).json()
        assert fast["engine"] == "fast" and plain["engine"] == "plain"
        _series_close(fast, plain)
        assert set(fast["metrics"]) == set(plain["metrics"])
        for key, val in plain["metrics"].items():  # full precision, computed from q, qd, tau at every tick
            assert np.allclose(np.array(fast["metrics"][key], dtype=float), np.array(val, dtype=float),
                               rtol=1e-9, atol=1e-12), key
        # a law without a kernel runs in Python around the compiled plant
        hyb = c.post("/api/simulations", json=exercise(duration=0.5, controller={"name": "slotine_li"})).json()
        ref = c.post("/api/simulations", json=exercise(duration=0.5, controller={"name": "slotine_li"},
                                                        engine="plain")).json()
        assert hyb["status"] == "ok" and hyb["engine"] == "hybrid"
        _series_close(hyb, ref)
        # a model outside the warm set stays on the plain loop
        chain = c.post("/api/simulations", json={
            "model": {"name": "two_link_arm"}, "controller": {"name": "computed_torque"},
            "trajectory": {"type": "setpoint", "q": [0.1, 0.2]}, "duration": 0.1}).json()
        assert chain["status"] == "ok" and chain["engine"] == "plain"


# -- compiled plant, Python controller (app.sim.fast.hybrid) ----------------------------------

class PythonComputedTorque(ComputedTorque):
    """A law the kernels do not know (a subclass), as a student's controller is: Python every tick."""

    name = "python_computed_torque"


@pytest.mark.parametrize("options", [
    {},
    {"substeps": 3, "computation_delay": True, "noise_std": (1e-4, 1e-3), "seed": 3,
     "disturbance": StepDisturbance(torque=[1.0, 1.0, 1.0], start=0.25)},
    {"disturbance": lambda t: np.array([np.cos(t), 0.0, t]), "substeps": 2},
], ids=["plain-options", "combined", "callable-disturbance"])
def test_hybrid_matches_the_plain_loop(options):
    from app.sim.fast.hybrid import simulate_hybrid

    arm = get_model("three_link_arm", {"payload_mass": 0.4})
    ctl = PythonComputedTorque(arm.with_params(payload_mass=0.0), {"kp": 100.0, "kv": 20.0}, 1e-3)
    assert not supports(arm, ctl, options)
    args = (arm, ctl, sine(3), [0.35, -0.45, 0.4], [0, 0, 0], 0.4, 1000.0)
    assert_same(simulate_hybrid(*args, **options), simulate(*args, **options))


def test_hybrid_coulomb_divergence_and_domain_errors_match():
    from app.sim.fast.hybrid import simulate_hybrid

    block = get_model("mass_spring_block", EXAMPLE_10_2)  # slides, then sticks (Karnopp)
    ol = get_controller("open_loop", block, {"torque": 0.0}, dt=1e-3)

    class Hold(type(ol)):
        name = "hold"

    hold = parse_trajectory({"type": "setpoint", "q": [0.0]})
    fast = simulate_hybrid(block, Hold(block, {"torque": 0.0}, 1e-3), hold, [1.2], [0.0], 4.0, 1000.0)
    assert_same(fast, simulate(block, ol, hold, [1.2], [0.0], 4.0, 1000.0))
    assert fast.qd[-1, 0] == 0.0

    arm = get_model("two_link_arm")
    big = PythonComputedTorque(arm, {"kp": 1e6, "kv": 0.0}, 1e-2)  # unstable at 100 Hz: diverges
    a = simulate_hybrid(arm, big, sine(2), [0.3, -0.4], [0, 0], 5.0, 100.0)
    assert_same(a, simulate(arm, big, sine(2), [0.3, -0.4], [0, 0], 5.0, 100.0), relative=True)
    assert a.status == "diverged"

    ex = get_model("exercise_10_1")  # theta >= 0: the plant leaves its domain
    pd = get_controller("pd_gravity", ex, {"kp": 50.0}, dt=1e-3)

    class PD(type(pd)):
        name = "pd"

    down = parse_trajectory({"type": "setpoint", "q": [-0.5]})
    a = simulate_hybrid(ex, PD(ex, {"kp": 50.0}, 1e-3), down, [0.1], [0.0], 1.0, 1000.0)
    assert_same(a, simulate(ex, pd, down, [0.1], [0.0], 1.0, 1000.0))
    assert a.status == "domain_error"


def test_run_scenario_auto_uses_the_hybrid_for_other_controllers():
    from app.sim.scenario import resolve_engine

    doc = {"model": {"name": "three_link_arm"}, "controller": {"name": "computed_torque"},
           "trajectory": {"type": "setpoint", "q": [0.3, -0.5, 0.4]}, "initial_state": {"q": [0.1, -0.3, 0.6]},
           "duration": 0.3, "servo_rate": 1000}
    sc = Scenario.model_validate(doc)
    run_scenario(sc, engine="fast")  # compiled (or loaded) in this process
    built = sc.build()
    ctl = PythonComputedTorque(built.estimate, {}, 1e-3)
    assert resolve_engine(sc, ctl) == "hybrid"
    assert resolve_engine(sc, ctl, engine="plain") == "plain"
    assert_same(run_scenario(sc, controller=ctl), run_scenario(sc, controller=ctl, engine="plain"))
    # a serial chain is compiled too (code 11): once its loop is ready, "auto" takes it
    chain = Scenario.model_validate({**doc, "model": {"name": "serial_chain"},
                                     "trajectory": {"type": "setpoint", "q": [0.0, 0.0]}, "initial_state": {}})
    run_scenario(chain, engine="fast")
    assert resolve_engine(chain) == "fast"


@pytest.mark.parametrize("law", ["slotine_li", "transpose_jacobian", "adaptive_computed_torque"])
def test_hybrid_runs_the_registered_laws_without_kernels(law):
    """The laws the kernels do not know, through run_scenario(engine="hybrid"), against the plain loop.

    The adaptive law is itself sensitive to the last bit: the plain loop started 1e-16 rad away ends
    1e-9 rad away after a second (its parameter update switches on a threshold). For it, the hybrid
    engine must stay within that spread of the plain loop, which is all any implementation can do.
    """
    doc = {"model": {"name": "three_link_arm"}, "controller": {"name": law},
           "trajectory": {"type": "sinusoid", "offset": [0.3, -0.5, 0.4], "amplitude": [0.5, 0.4, 0.3],
                          "frequency": 0.5},
           "initial_state": {"q": [0, 0, 0], "qd": [0, 0, 0]}, "duration": 1.0, "servo_rate": 1000}
    sc = Scenario.model_validate(doc)
    hybrid, plain = run_scenario(sc, engine="hybrid"), run_scenario(sc, engine="plain")
    if law != "adaptive_computed_torque":
        assert_same(hybrid, plain)
        return
    nudged = run_scenario(Scenario.model_validate({**doc, "initial_state": {"q": [0, 0, 1e-16], "qd": [0, 0, 0]}}),
                          engine="plain")
    spread = np.abs(nudged.q - plain.q).max()
    assert hybrid.status == plain.status and len(hybrid.t) == len(plain.t)
    assert np.abs(hybrid.q - plain.q).max() <= max(10 * spread, TOL)
