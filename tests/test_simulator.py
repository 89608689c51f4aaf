"""The sampled-data simulator: integration accuracy, friction, options, failures, the document and the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from app.control import get_controller
from app.control.open_loop import OpenLoop
from app.dynamics import get_model
from app.sim.disturbances import PulseDisturbance
from app.sim.scenario import Scenario, run_scenario
from app.sim.simulator import simulate
from app.sim.trajectories import parse_trajectory

ROOT = Path(__file__).resolve().parents[1]
EXERCISE_DOC = {
    "model": {"name": "three_link_arm"},
    "controller": {"name": "computed_torque", "params": {"kp": 100, "kv": 20}},
    "trajectory": {"type": "sinusoid", "offset": [0.3, -0.5, 0.4], "amplitude": [0.5, 0.4, 0.3], "frequency": 0.5},
    "initial_state": {"q": [0, 0, 0], "qd": [0, 0, 0]},
    "duration": 5.0, "servo_rate": 1000,
}


def hold(q):
    return parse_trajectory({"type": "setpoint", "q": list(map(float, np.atleast_1d(q)))})


def test_rk4_agrees_with_adaptive_reference():
    """Fixed-step RK4 (4 substeps at 1 kHz) against DOP853 at rtol 1e-11 on a smooth closed loop.

    RK4's global error scales as h^4; with h = 0.25 ms and accelerations of a
    few hundred rad/s^2 it is ~1e-10 rad, so 1e-8 is a safe bound.
    """
    arm = get_model("two_link_arm")
    traj = parse_trajectory({"type": "sinusoid", "offset": [0.2, 0.4], "amplitude": [0.6, 0.3], "frequency": 0.7})
    kw = dict(duration=0.5, servo_rate=1000)
    runs = []
    for integ, sub in (("rk4", 4), ("scipy", 1)):
        ctl = get_controller("pid", arm, {"kp": 200.0, "kv": 30.0}, dt=1e-3)
        runs.append(simulate(arm, ctl, traj, [0.0, 0.0], [0.0, 0.0], substeps=sub, integrator=integ, **kw))
    assert np.abs(runs[0].q - runs[1].q).max() < 1e-8


def test_same_seed_bit_identical_and_noise_reaches_the_controller_only():
    doc = dict(EXERCISE_DOC, duration=0.5, noise={"q_std": 1e-3, "qd_std": 1e-2, "seed": 7})
    a = run_scenario(Scenario.model_validate(doc))
    b = run_scenario(Scenario.model_validate(doc))
    assert np.array_equal(a.q, b.q) and np.array_equal(a.tau, b.tau)
    c = run_scenario(Scenario.model_validate(dict(doc, noise={"q_std": 1e-3, "qd_std": 1e-2, "seed": 8})))
    assert not np.array_equal(a.tau, c.tau)
    clean = run_scenario(Scenario.model_validate(dict(EXERCISE_DOC, duration=0.5)))
    # the plant state itself is noise-free (smooth), only the torques jitter
    assert np.abs(np.diff(a.qd, 2, axis=0)).max() < 1e-2
    assert np.abs(a.tau - clean.tau).max() > 1.0


def test_coulomb_friction_block_sticks_where_the_spring_cannot_move_it():
    """Free block m xdd + k x + b_c sgn(xd) = 0 released at x0 = 1.1 (k = 10, b_c = 2, m = 1).

    Each half swing is a harmonic half-cycle about +-b_c/k = 0.2 and shrinks the
    amplitude by 2 b_c / k = 0.4: turning points -0.7, 0.3, then 0.1, where the
    spring force 1 N is below b_c = 2 N and the block sticks for good, at
    t = 3 pi sqrt(m/k) = 2.98 s. The reversal clamp costs O(a h) = 1e-2 x 1e-3 m
    per reversal, so positions are checked to 2e-3 and the stop time to 2 ms.
    """
    block = get_model("mass_spring_block", {"m": 1.0, "b": 0.0, "k": 10.0, "b_c": 2.0})
    ctl = get_controller("open_loop", block, {}, dt=1e-3)
    res = simulate(block, ctl, hold(0.0), [1.1], [0.0], 5.0, 1000)
    x, v = res.q[:, 0], res.qd[:, 0]
    turning = [x[k] for k in range(1, len(x) - 1) if v[k - 1] != 0 and (v[k] == 0 or v[k] * v[k - 1] < 0)]
    assert turning[0] == pytest.approx(-0.7, abs=2e-3)
    assert turning[1] == pytest.approx(0.3, abs=2e-3)
    assert x[-1] == pytest.approx(0.1, abs=2e-3)
    stopped = np.flatnonzero(np.abs(v) > 1e-3)[-1] * 1e-3
    assert stopped == pytest.approx(3 * np.pi / np.sqrt(10.0), abs=2e-3)
    # no chatter: after the stop the block does not move at all
    assert np.all(v[int(3.0 / 1e-3) + 5:] == 0.0)


def test_coulomb_friction_dissipates_exactly_its_work():
    """Energy lost = b_c x (distance slid) for the free Coulomb block (work-energy theorem).

    Measured: the balance holds to 1e-6 relative at 1 kHz (the velocity resets
    remove only O((a h)^2) kinetic energy); we require 1e-4.
    """
    block = get_model("mass_spring_block", {"m": 1.0, "b": 0.0, "k": 10.0, "b_c": 2.0})
    res = simulate(block, get_controller("open_loop", block, {}, dt=1e-3), hold(0.0), [1.1], [0.0], 3.5, 1000)
    e = np.array([block.total_energy(q, qd) for q, qd in zip(res.q, res.qd)])
    slid = np.sum(np.abs(np.diff(res.q[:, 0])))
    assert e[0] - e[-1] == pytest.approx(2.0 * slid, rel=1e-4)


def test_stiction_holds_a_one_link_arm_against_small_torques():
    """Coulomb level c = 2 N m at the joint: a 1.5 N m net torque cannot start the arm; 2.5 N m can."""
    arm = get_model("one_link_arm", {"c": 2.0, "g": 0.0})
    for torque, moves in ((1.5, False), (2.5, True)):
        res = simulate(arm, get_controller("open_loop", arm, {"torque": torque}, dt=1e-3), hold(0.0), [0.0], [0.0],
                       0.5, 1000)
        assert (abs(res.q[-1, 0]) > 1e-3) == moves
        if moves:  # net 0.5 N m on m l^2 = 1: q = 0.25 t^2 within the reversal-free slide
            assert res.q[-1, 0] == pytest.approx(0.25 * 0.5**2, rel=1e-2)


def test_computation_delay_applies_each_torque_one_tick_late():
    arm = get_model("two_link_arm")
    base = dict(plant=arm, trajectory=hold([0.3, 0.2]), q0=[0.0, 0.0], qd0=[0.0, 0.0], duration=0.2, servo_rate=500)
    a = simulate(controller=get_controller("computed_torque", arm, {}, dt=2e-3), **base)
    b = simulate(controller=get_controller("computed_torque", arm, {}, dt=2e-3), computation_delay=True, **base)
    assert np.array_equal(b.tau[0], np.zeros(2))
    assert np.array_equal(b.tau[1], a.tau[0])  # same state at tick 0, torque arrives at tick 1
    assert np.abs(b.error).max() > np.abs(a.error).max()



def _same_metrics(a: dict, b: dict, tol: float = 1e-12) -> None:
    """Same keys; numbers (and per-joint lists, None included) equal to ``tol`` relative to their size."""
    assert a.keys() == b.keys()
    for key, x in b.items():
        y = a[key]
        xs, ys = (v if isinstance(v, list) else [v] for v in (x, y))
        assert [v is None for v in xs] == [v is None for v in ys], key
        for u, v in zip(xs, ys):
            if u is not None:
                assert v == pytest.approx(u, rel=tol, abs=tol), key


class _Ramp(OpenLoop):
    """tau = 10 t on every joint: the largest torque would be the one computed at the last tick."""

    name = "ramp_for_tests"

    def compute(self, t, q, qd, q_d, qd_d, qdd_d):
        self._signals = {"tau_servo": np.zeros(self.n), "tau_model": np.full(self.n, 10.0 * t)}
        return np.full(self.n, 10.0 * t)


def test_no_torque_is_applied_at_the_last_tick_nor_enters_the_torque_metrics():
    """The last tick (t = duration) starts no interval: its command is never applied (issue 14, item 8).

    ``tau`` keeps one row per tick (a zero-order-hold plot ends flat); the last
    row repeats the torque held over [t_N-1, t_N], the controller's output at
    t_N survives only in its signals, and the peak torque is that of the applied rows.
    """
    from app.sim.fast.hybrid import simulate_hybrid
    from app.sim.metrics import error_metrics

    arm = get_model("one_link_arm", {"g": 0.0})
    for delay in (False, True):
        runs = [sim(arm, _Ramp(arm, {}, dt=1e-2), hold(0.0), [0.0], [0.0], 1.0, 100, computation_delay=delay)
                for sim in (simulate, simulate_hybrid)]
        for res in runs:
            assert res.ok and len(res.t) == len(res.tau) == 101 and res.final_tick_held
            assert np.array_equal(res.tau[-1], res.tau[-2])  # held, not the command 10 t_N
            assert res.signals["tau_model"][-1, 0] == pytest.approx(10.0)  # the law still ran at t_N
            applied = res.tau_applied
            assert len(applied) == 100
            last = 10.0 * (0.98 if delay else 0.99)  # the torque held over the last interval
            assert applied[-1, 0] == pytest.approx(last)
            m = res.metrics()
            assert m == error_metrics(res.t, res.error, res.tau[:-1])
            assert m["max_abs_torque"] == pytest.approx([last]) and m["samples"] == 101
            # every applied torque acted: integrating the held torques reproduces the recorded motion
            qd = np.concatenate([[0.0], np.cumsum(applied[:, 0] * 1e-2)])  # m l^2 = 1, no gravity or friction
            assert np.allclose(res.qd[:, 0], qd, atol=1e-12)
            assert np.allclose(res.qdd[:, 0], res.tau[:, 0])  # qdd[k] is the acceleration under tau[k]
        assert np.allclose(runs[1].tau, runs[0].tau, atol=1e-12, rtol=0)
        _same_metrics(runs[1].metrics(), runs[0].metrics())
    # a run that stops early applied every torque it recorded
    bad = simulate(arm, get_controller("pid", arm, {"kp": 1e6, "kv": 1e3}, dt=1e-2), hold(0.5), [0.0], [0.0],
                   10.0, 100)
    assert bad.status == "diverged" and not bad.final_tick_held and len(bad.tau_applied) == len(bad.t)


def test_compiled_loop_holds_the_last_torque_like_the_plain_loop():
    """The numba loop (app.sim.fast) and the plain loop agree on the held last row and on the metrics."""
    from app.sim.fast import simulate_fast

    arm = get_model("two_link_arm")
    traj = parse_trajectory({"type": "sinusoid", "offset": [0.2, 0.4], "amplitude": [0.6, 0.3], "frequency": 0.7})
    for delay in (False, True):
        ctl = get_controller("computed_torque", arm, {"kp": 100.0, "kv": 20.0}, dt=2e-3)
        plain = simulate(arm, ctl, traj, [0.0, 0.0], [0.0, 0.0], 0.4, 500, computation_delay=delay)
        fast = simulate_fast(arm, ctl, traj, [0.0, 0.0], [0.0, 0.0], 0.4, 500, computation_delay=delay)
        for res in (plain, fast):
            assert res.ok and res.final_tick_held and len(res.tau) == len(res.t) == 201
            assert np.array_equal(res.tau[-1], res.tau[-2])
            assert not np.allclose(res.signals["tau_model"][-1], res.tau[-1])  # the law's output at t_N
        assert np.max(np.abs(fast.tau - plain.tau)) <= 1e-12 * max(1.0, np.abs(plain.tau).max())
        assert np.max(np.abs(fast.qdd - plain.qdd)) <= 1e-12 * max(1.0, np.abs(plain.qdd).max())
        _same_metrics(fast.metrics(), plain.metrics())
        assert plain.metrics()["max_abs_torque"] == np.abs(plain.tau[:-1]).max(axis=0).tolist()

def test_pulse_disturbance_is_rejected_critically_damped():
    """A 50 ms push on joint 1 under computed torque: the error returns to zero without ringing."""
    arm = get_model("three_link_arm")
    ctl = get_controller("computed_torque", arm, {}, dt=1e-3)
    q_d = [0.3, -0.5, 0.4]
    res = simulate(arm, ctl, hold(q_d), q_d, np.zeros(3), 2.0, 1000,
                   disturbance=PulseDisturbance(torque=[20.0, 0.0, 0.0], start=0.5, width=0.05))
    e1 = res.error[:, 0]
    assert np.abs(e1).max() > 1e-3
    assert np.abs(res.error[-1]).max() < 1e-5
    after = e1[res.t > 0.56]
    assert np.all(after <= 1e-9) or np.all(after >= -1e-9)  # one sign: no zero crossing once released


def test_divergence_is_reported_with_time_and_reason():
    """A huge-gain PD at a slow servo rate is unstable as a sampled-data loop."""
    arm = get_model("one_link_arm", {"g": 0.0})
    ctl = get_controller("pid", arm, {"kp": 1e6, "kv": 1e3}, dt=1e-2)
    res = simulate(arm, ctl, hold(0.5), [0.0], [0.0], 10.0, 100)
    assert res.status == "diverged"
    assert "t = " in res.message and res.t_stop is not None and res.t_stop < 10.0
    assert np.all(np.isfinite(res.q))  # what was recorded before the stop is clean


def test_domain_error_is_reported_not_raised():
    """Exercise 10.1's plant needs theta >= 0; pushing it below stops the run with the reason."""
    plant = get_model("exercise_10_1")
    ctl = get_controller("open_loop", plant, {"torque": -50.0}, dt=1e-3)
    res = simulate(plant, ctl, hold(0.5), [0.1], [0.0], 1.0, 1000)
    assert res.status == "domain_error"
    assert "theta >= 0" in res.message and "t = " in res.message


def test_bad_controller_output_is_reported():
    from app.control.base import Controller, ControllerParams

    class Broken(Controller):
        name = "broken"
        Params = ControllerParams

        def compute(self, t, q, qd, q_d, qd_d, qdd_d):
            return np.array([np.nan, 0.0]) if t > 0.01 else np.zeros(2)

    arm = get_model("two_link_arm")
    res = simulate(arm, Broken(arm), hold([0, 0]), [0, 0], [0, 0], 1.0, 1000)
    assert res.status == "controller_error" and "finite" in res.message


def test_unforced_frictionless_arm_conserves_energy_in_the_simulator():
    """Relative energy drift |E - E0| / |E0| over 5 s at 1 ms RK4, three-link arm: measured
    2.1e-8; we require < 1e-7, a 5x margin that still catches a coarser step (500 Hz: 3.2e-7)
    or a wrong velocity term (V 1% too large: 6e-2)."""
    arm = get_model("three_link_arm")
    res = simulate(arm, get_controller("open_loop", arm, {}, dt=1e-3), hold([0, 0, 0]),
                   [0.3, -0.2, 0.5], [1.0, -1.5, 2.0], 5.0, 1000)
    e = np.array([arm.total_energy(q, qd) for q, qd in zip(res.q, res.qd)])
    assert np.abs(e - e[0]).max() / abs(e[0]) < 1e-7


# --- the scenario document --------------------------------------------------------------

def test_the_issue_document_runs_as_written():
    res = run_scenario(Scenario.model_validate(EXERCISE_DOC))
    assert res.ok and len(res.t) == 5001
    m = res.metrics()
    # starting 0.3-0.5 rad off the path, computed torque locks on within ~0.6 s and then tracks
    assert max(m["settling_time"]) < 1.0
    assert np.abs(res.error[-500:]).max() < 1e-3


@pytest.mark.parametrize("change, field", [
    ({"model": {"name": "four_link_arm"}}, "model.name"),
    ({"model": {"name": "three_link_arm", "params": {"m1": -1}}}, "model.params.m1"),
    ({"controller": {"name": "nope"}}, "controller.name"),
    ({"controller": {"name": "computed_torque", "params": {"kp": [1, 2]}}}, "controller.params"),
    ({"controller": {"name": "computed_torque", "params": {"kp": -5}}}, "controller.params.kp"),
    ({"trajectory": {"type": "sinusoid", "offset": [0, 0], "amplitude": [1, 1], "frequency": 1}}, "trajectory"),
    ({"initial_state": {"q": [0, 0]}}, "initial_state.q"),
    ({"duration": -1}, "duration"),
    ({"duration": 600, "servo_rate": 100000}, "integration steps"),
    ({"servo_rate": 0}, "servo_rate"),
    ({"disturbance": {"type": "constant", "torque": [1]}}, "disturbance.torque"),
    ({"model_estimate": {"params": {"m3": 0}}}, "model_estimate.params.m3"),
    ({"colour": "red"}, "colour"),
])
def test_bad_documents_name_the_field(change, field):
    with pytest.raises(ValidationError) as info:
        Scenario.model_validate({**EXERCISE_DOC, **change})
    assert field in str(info.value)


def test_nan_is_rejected():
    with pytest.raises(ValidationError, match="initial_state"):
        Scenario.model_validate({**EXERCISE_DOC, "initial_state": {"q": [float("nan"), 0, 0]}})


def test_model_estimate_mismatch_changes_the_run():
    """A payload the controller does not know about spoils computed torque's tracking."""
    exact = run_scenario(Scenario.model_validate({**EXERCISE_DOC, "model": {"name": "three_link_arm",
                                                                            "params": {"payload_mass": 2.0}}}))
    blind = run_scenario(Scenario.model_validate({**EXERCISE_DOC,
                                                  "model": {"name": "three_link_arm", "params": {"payload_mass": 2.0}},
                                                  "model_estimate": {"params": {"payload_mass": 0.0}}}))
    late = slice(-2000, None)
    assert np.abs(blind.error[late]).max() > 10 * np.abs(exact.error[late]).max()


def test_cli_runs_the_exact_document(tmp_path):
    scen = tmp_path / "scenario.json"
    scen.write_text(json.dumps(EXERCISE_DOC))
    out = tmp_path / "result.json"
    proc = subprocess.run([sys.executable, "-m", "app", "simulate", str(scen), "--out", str(out)],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    for key in ("t", "q", "qd", "tau", "error", "metrics"):
        assert key in data
    assert len(data["t"]) == 5001 and len(data["q"][0]) == 3
    assert data["status"] == "ok"


def test_cli_reports_a_bad_document_by_field(tmp_path):
    scen = tmp_path / "bad.json"
    scen.write_text(json.dumps({**EXERCISE_DOC, "duration": "long"}))
    proc = subprocess.run([sys.executable, "-m", "app", "simulate", str(scen)], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)
    assert proc.returncode == 2
    assert "duration" in proc.stderr and "Traceback" not in proc.stderr
