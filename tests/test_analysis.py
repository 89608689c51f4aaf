"""Analysis tools: quasi-static poles (eq. 10.19) with robust and scheduled gains, rest-error
predictions, torque sensitivity (Exercises 10.8, 10.9) with the dual-rate question, and the
physical plausibility of a model (Exercise 10.5).
"""

from __future__ import annotations

import numpy as np
import pytest

from app.analysis.plausibility import check_plausibility
from app.analysis.poles import (configuration_grid, nominal_gains, pole_map, quasi_static_poles, robust_fixed_gains,
                                scheduled_gains)
from app.analysis.sensitivity import (average_joint_speed, computed_torque_sensitivity, predicted_model_rate,
                                      sinusoid_for_speed, slowest_model_rate)
from app.analysis.steady_state import (cartesian_decoupling_rest_error, computed_torque_rest_error,
                                       feedforward_rest_error, pd_gravity_rest_error, transpose_jacobian_rest_error)
from app.control import get_controller
from app.dynamics import get_model
from app.sim.disturbances import ConstantDisturbance
from app.sim.simulator import simulate
from app.sim.trajectories import parse_trajectory


def setpoint(q):
    return parse_trajectory({"type": "setpoint", "q": [float(a) for a in q]})


# -- quasi-static poles --------------------------------------------------------------------------------

ARM2 = get_model("two_link_arm", {"g": 0.0})
GRID2 = configuration_grid(ARM2, 13, joints=[1])


def test_computed_torque_damping_is_one_only_with_the_right_mass_matrix():
    """Computed torque, kp = 100, kv = 2 sqrt(kp) = 20, is critically damped at every configuration
    (eq. 10.18) because alpha = M-hat cancels the arm's M. Written as torque gains M-hat(q) kp,
    M-hat(q) kv acting on the arm itself (the fixed-gain law of eq. 10.19), an estimate with every
    mass and inertia scaled by c (M-hat = c M, the arms being linear in them) leaves
    Edd + c kv Ed + c kp E = 0: zeta = sqrt(c), wn = sqrt(c kp). By hand: c = 1 gives 1 and 10 rad/s;
    c = 0.64 gives 0.8 and 8 rad/s, poles -6.4 +- 4.8j; c = 1.44 gives modal zeta 1.2 (real poles
    -12 (1.2 +- sqrt(0.44)), per-pole damping 1). Scheduled gains Kp(q) = M(q) kp0 give the
    computed-torque poles (checked with distinct poles, kv = 25, where eigenvalues are well
    conditioned: to 1e-9), fixed PD does not."""
    for arm in (ARM2, get_model("three_link_arm")):
        grid = configuration_grid(arm, 7, joints=range(1, arm.n))
        masses = {k: v for k, v in arm.params.model_dump().items() if k in ("m1", "m2", "m3", "izz3")}
        for c in (1.0, 0.64, 1.44):
            estimate = arm.with_params(**{k: c * v for k, v in masses.items()})
            for q in grid:
                m_hat = estimate.mass_matrix(q)
                rep = quasi_static_poles(arm, q, 100.0 * m_hat, 20.0 * m_hat, "fixed")
                assert np.abs(rep.modal_damping - np.sqrt(c)).max() < 1e-9, (c, q, rep.modal_damping)
                assert np.abs(rep.modal_frequency - 10 * np.sqrt(c)).max() < 1e-9
                if c < 1:
                    assert np.abs(rep.poles.real + 6.4).max() < 1e-9
                    assert np.allclose(np.sort(rep.poles.imag), np.repeat([-4.8, 4.8], arm.n), rtol=0, atol=1e-9)
                    assert np.abs(rep.damping - 0.8).max() < 1e-9
                elif c > 1:
                    expected = -12 * (1.2 + np.array([1, -1]) * np.sqrt(0.44))
                    assert np.allclose(np.sort(rep.poles.real), np.repeat(np.sort(expected), arm.n), rtol=0, atol=1e-9)
                    assert np.abs(rep.poles.imag).max() < 1e-9
                else:  # a repeated real pole -10, defective: eigvals splits it by ~sqrt(eps) (measured 3.2e-7)
                    assert np.abs(rep.poles + 10).max() < 1e-5 and np.abs(rep.damping - 1).max() < 1e-9
        ct = pole_map(arm, grid, 100.0, 25.0, "computed_torque").poles
        sch = pole_map(arm, grid, 100.0, 25.0, "scheduled").poles
        assert np.abs(ct - sch).max() < 1e-9
        kp_q, kv_q = scheduled_gains(arm, grid[3], 100.0, 25.0)
        assert np.allclose(np.sort(quasi_static_poles(arm, grid[3], kp_q, kv_q, "fixed").poles.real),
                           np.sort(ct[3].real), atol=1e-9)
        fixed = pole_map(arm, grid, 100.0, 20.0, "fixed")
        lo, hi = fixed.modal_damping_range
        assert hi - lo > 0.3


def _fit_residual(t, e, poles):
    """Least-squares fit of each joint's response to the real modes of the given poles."""
    cols = []
    for lam in poles:
        if lam.imag > 1e-9:
            cols += [np.exp(lam.real * t) * np.cos(lam.imag * t), np.exp(lam.real * t) * np.sin(lam.imag * t)]
        elif abs(lam.imag) <= 1e-9:
            cols.append(np.exp(lam.real * t))
    basis = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(basis, e, rcond=None)
    return np.abs(basis @ coef - e).max()


def test_fixed_pd_poles_vary_and_predict_the_simulated_small_step_response():
    """Fixed-gain PD (PID with ki = 0; kp = 100 N m/rad, kv = 20 N m s/rad) on the g = 0 two-link
    arm. Its quasi-static poles (eq. 10.19) differ between theta2 = 0.3 and 2.6 rad (least
    damping ratio 0.78 vs 1.0 -- all poles real -- measured), and each simulated 1 mrad step
    is a combination of exactly its own configuration's modes: fitting the response with those exponentials leaves
    < 0.5% of the step (measured 0.05%: the 1 kHz hold and O(1e-3) nonlinearity), with the other
    configuration's poles > 2% (measured 4%; free coefficients absorb part of the mismatch)."""
    configs = [np.array([0.0, 0.3]), np.array([0.0, 2.6])]
    reps = [quasi_static_poles(ARM2, q, 100.0, 20.0) for q in configs]
    assert abs(reps[0].damping.min() - reps[1].damping.min()) > 0.15
    for i, q_star in enumerate(configs):
        ctl = get_controller("pid", ARM2, {"kp": 100.0, "kv": 20.0, "ki": 0.0}, dt=1e-3)
        res = simulate(ARM2, ctl, setpoint(q_star), q_star - 1e-3, np.zeros(2), 1.5, 1000)
        e = res.error / 1e-3
        own = _fit_residual(res.t, e, reps[i].poles)
        other = _fit_residual(res.t, e, reps[1 - i].poles)
        assert own < 0.005 and other > 0.02, (own, other)


def test_robust_fixed_gains_keep_the_damping_in_a_band():
    """With Kv = c Kp each mode of eq. 10.19 decouples exactly (modal coupling ~1e-15): the exact
    poles at every grid configuration are the roots of s^2 + c w_i^2 s + w_i^2 with zeta_i = c w_i / 2
    inside the reported band, whose worst deviation from 1 is (rho - 1)/(rho + 1), smaller than
    that of the naive design tuned at one pose (0.52 vs 1.33 measured); the slowest mode has w = wn_min."""
    design = robust_fixed_gains(ARM2, GRID2, wn_min=10.0)
    lo, hi = design.damping_range
    assert lo < 1 < hi and design.worst_deviation == pytest.approx(1 - lo)
    rho = design.frequency_range[1] / design.frequency_range[0]
    assert design.worst_deviation == pytest.approx((rho - 1) / (rho + 1), rel=1e-12)
    pm = pole_map(ARM2, GRID2, design.kp, design.kv)
    assert pm.modal_frequency.min() == pytest.approx(10.0, rel=1e-9)
    assert lo - 1e-9 <= pm.modal_damping.min() and pm.modal_damping.max() <= hi + 1e-9
    c = design.kv[0] / design.kp[0]
    for q, poles, w in zip(GRID2, pm.poles, pm.modal_frequency):
        assert quasi_static_poles(ARM2, q, design.kp, design.kv).modal_coupling < 1e-9
        roots = np.concatenate([np.roots([1.0, c * wi * wi, wi * wi]) for wi in w])
        assert np.abs(np.sort_complex(roots) - np.sort_complex(poles)).max() < 1e-6 * np.abs(poles).max()
    kp_n, kv_n = nominal_gains(ARM2, [0.0, 0.0], 10.0)
    naive = pole_map(ARM2, GRID2, kp_n, kv_n).modal_damping
    assert np.abs(naive - 1).max() > design.worst_deviation + 0.3


# -- rest errors ------------------------------------------------------------------------------------

def _rest(arm_plant, name, params, q_d, duration=4.0, disturbance=None, estimate=None, q0=None):
    est = estimate if estimate is not None else arm_plant
    ctl = get_controller(name, est, params, dt=2e-3)
    res = simulate(arm_plant, ctl, setpoint(q_d), q_d if q0 is None else q0, np.zeros(arm_plant.n), duration, 500,
                   disturbance=disturbance)
    assert res.ok, res.message
    assert np.abs(res.qd[-1]).max() < 1e-5    # at rest
    return res


PLANT = get_model("two_link_arm", {"payload_mass": 1.0, "viscous": [0.5, 0.3]})
WRONG = PLANT.with_params(payload_mass=0.0)
QD = np.array([0.5, -0.7])
TAU_D = np.array([2.0, -1.5])


def test_computed_torque_rest_error_with_a_wrong_payload_and_a_disturbance():
    """M-hat Kp E = G - G-hat - tau_d (eq. 10.25 at rest): the rest state is static, so the run
    matches the prediction to 1e-6 rad (4 s = 40 time constants)."""
    kp = np.array([100.0, 80.0])
    res = _rest(PLANT, "computed_torque", {"kp": kp.tolist(), "kv": (2 * np.sqrt(kp)).tolist()}, QD,
                disturbance=ConstantDisturbance(torque=TAU_D.tolist()), estimate=WRONG)
    pred = computed_torque_rest_error(PLANT, WRONG, QD, kp, TAU_D)
    assert np.abs(pred).max() > 0.01
    assert np.abs(res.error[-1] - pred).max() < 1e-6


def test_pd_gravity_and_feedforward_rest_errors():
    """PD + gravity with G-hat ignoring the payload: Kp E = G(q) - G-hat(q). Feedforward holding a
    set point evaluates its model at q_d, so with an exact model a disturbance gives
    Kp E = G(q) - G(q_d) - tau_d: not -Kp^-1 tau_d, because gravity changes as the arm sags."""
    kp = np.array([200.0, 120.0])
    res = _rest(PLANT, "pd_gravity", {"kp": kp.tolist(), "kd": [30.0, 15.0]}, QD, estimate=WRONG)
    pred = pd_gravity_rest_error(PLANT, WRONG, QD, kp)
    assert np.abs(pred).max() > 0.01 and np.abs(res.error[-1] - pred).max() < 1e-6
    res = _rest(PLANT, "feedforward", {"kp": kp.tolist(), "kv": [30.0, 15.0]}, QD,
                disturbance=ConstantDisturbance(torque=TAU_D.tolist()))
    pred = feedforward_rest_error(PLANT, PLANT, QD, kp, TAU_D)
    assert np.abs(res.error[-1] - pred).max() < 1e-6
    assert np.abs(pred - (-TAU_D / kp)).max() > 1e-4      # resolved: the run matches pred to 1e-6


def test_cartesian_rest_errors():
    """Transpose-Jacobian without gravity compensation rests where J^T Kp e_x = G; Cartesian
    decoupling with the payload unknown rests at e_x = Kp^-1 J M-hat^-1 (G - G-hat) (the task-space
    eq. 10.25). Both predictions match the runs to 1e-6 m."""
    q_d = np.array([0.4, 1.3])
    chi_d = PLANT.tool_pose(q_d)
    res = _rest(PLANT, "transpose_jacobian", {"kp": 2000.0, "kv": 200.0, "gravity_compensation": False}, q_d)
    e_pred, q_rest = transpose_jacobian_rest_error(PLANT, chi_d, 2000.0, q_guess=q_d)
    e_sim = chi_d - PLANT.tool_pose(res.q[-1])
    assert np.abs(e_pred).max() > 1e-3 and np.abs(e_sim - e_pred).max() < 1e-6
    assert np.abs(res.q[-1] - q_rest).max() < 1e-5
    res = _rest(PLANT, "cartesian_decoupling", {"kp": 100.0, "kv": 20.0}, q_d, estimate=WRONG)
    e_pred, _ = cartesian_decoupling_rest_error(PLANT, WRONG, chi_d, 100.0, q_guess=q_d)
    e_sim = chi_d - PLANT.tool_pose(res.q[-1])
    assert np.abs(e_pred).max() > 1e-3 and np.abs(e_sim - e_pred).max() < 1e-6


# -- sensitivity and the dual-rate question -----------------------------------------------------------

@pytest.mark.parametrize("form", ["joint", "cartesian"])
def test_torque_sensitivity_closed_form_matches_central_differences(form):
    """Exercises 10.8/10.9: the closed-form d tau / d Theta of the two-link arm (with a payload)
    equals central differences (step 1e-6: error ~1e-9 relative) at random states."""
    arm = get_model("two_link_arm", {"payload_mass": 0.7, "l1": 0.6})
    rng = np.random.default_rng(4)
    for _ in range(5):
        q = rng.uniform(-3, 3, 2)
        q[1] = np.sign(q[1]) * max(abs(q[1]), 0.3)     # away from the singular theta2 = 0
        qd, acc = rng.uniform(-2, 2, 2), rng.uniform(-5, 5, 2)
        s = computed_torque_sensitivity(arm, q, qd, acc, form)
        s_fd = computed_torque_sensitivity(arm, q, qd, acc, form, method="central")
        assert np.abs(s - s_fd).max() < 1e-7 * np.abs(s).max()


def test_cartesian_sensitivity_grows_near_a_singularity():
    """The Cartesian form carries J^-1 twice (through u and its derivative), so near theta2 = 0 its
    sensitivity grows like 1/sin^2(theta2) -- from 0.05 to 0.02 rad by (0.05/0.02)^2 = 6.25 within
    10% -- while the joint form stays bounded: Fig. 10.15's model must be refreshed faster near
    singular poses, Fig. 10.7's need not."""
    arm = get_model("two_link_arm")
    qd, acc = np.array([0.5, -0.5]), np.array([1.0, 1.0])
    norms = {th2: [np.abs(computed_torque_sensitivity(arm, np.array([0.3, th2]), qd, acc, f)).max()
                   for f in ("joint", "cartesian")] for th2 in (1.5, 0.05, 0.02)}
    assert norms[0.02][0] < 2 * norms[1.5][0]
    assert norms[0.02][1] / norms[0.05][1] == pytest.approx(6.25, rel=0.1)
    assert norms[0.02][1] > 100 * norms[1.5][1]


def test_dual_rate_update_rate_grows_with_speed_and_follows_the_sensitivity_rule():
    """The slowest model rate (bisection over the hold, 500 Hz servo, two-link arm, sinusoids of
    average joint speed 1 and 2 rad/s) that keeps the dual-rate tracking error within 3 mrad of
    the single-rate one grows with speed. The rule rate = 1 / (dt + 2 tol / D),
    D = max |M^-1 (d tau/d Theta) qd| / kp, predicts it: we measured prediction/simulation
    deviation ratios 1.15 (1 rad/s) and 1.5 (2 rad/s) and allow a factor 2. The rule assumes
    the loop passes the hold's mean torque error as at DC, but at 2 rad/s the path is at
    0.9 Hz where the error equation's gain is 0.75 (w_n = 10 rad/s), and it uses the worst
    instant of D. Comparing deviations at the found hold avoids the integer rounding of the
    hold length."""
    arm = get_model("two_link_arm")
    tol, rate = 3e-3, 500.0
    found = []
    for speed in (1.0, 2.0):
        traj = sinusoid_for_speed([0.3, -0.8], [0.6, 0.5], speed)
        dur = 1.0 / traj.frequency[0]
        assert average_joint_speed(traj, dur) == pytest.approx(speed, rel=1e-3)
        res = slowest_model_rate(arm, traj, tol, duration=dur, servo_rate=rate, max_hold=16)
        assert res.deviation <= tol < res.evaluated[res.hold_ticks + 1]
        pred_rate = predicted_model_rate(arm, traj, tol, duration=dur, servo_rate=rate)
        d = 2 * tol / (1 / pred_rate - 1 / rate)               # the rule's D
        pred_dev = d * (res.hold_ticks - 1) / rate / 2
        assert 0.5 < pred_dev / res.deviation < 2.0
        found.append(res.rate)
    assert found[1] > 1.5 * found[0]


# -- physical plausibility (Exercise 10.5) ------------------------------------------------------------

def test_exercise_10_5_is_not_a_physical_system():
    """Its 'mass matrix' [[m1 l1^2, 0], [m2 l2^2, m2 l2^2]] is not symmetric; its velocity term
    m1 l1 l2 thd1 thd2 does work with a constant M (eq. 10.49 fails) and a run creates energy."""
    rep = check_plausibility(get_model("exercise_10_5"))
    assert not rep.plausible
    assert {"symmetric M", "energy identity (eq. 10.49)", "passivity"} <= set(rep.failed)
    assert "M[1,0] = 1 but M[0,1] = 0" in rep["symmetric M"].message
    assert rep["positive definite M"].passed and rep["dissipative friction"].passed
    assert rep.to_dict()["plausible"] is False


@pytest.mark.parametrize("name,params", [("two_link_arm", {"payload_mass": 0.5, "viscous": [0.3, 0.1]}),
                                         ("three_link_arm", {"r3": 0.05, "payload_mass": 0.4})])
def test_rigid_body_arms_are_plausible(name, params):
    """The Lagrangian arms pass every test: the identity residuals are ~1e-10 (differencing) and the
    RK4 work balance closes to ~1e-8 of the energies."""
    rep = check_plausibility(get_model(name, params))
    assert rep.plausible, rep.summary()
    assert all(c.passed for c in rep.checks)
