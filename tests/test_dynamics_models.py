"""Physics checks of every registered plant model (eq. 10.12 and its properties).

Most tests iterate over the registry, so a newly registered model is covered
automatically; the few per-model facts (which model is *meant* to violate a
property, how to sample a velocity-dependent domain) are listed explicitly.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.dynamics import (MODELS, Arm, DomainError, InputError, Model, SingularMassMatrix, ThreeLinkArm,
                          TwoLinkArm)
from app.dynamics.block import EXAMPLE_10_1, EXAMPLE_10_2, MassSpringBlock

ALL_NAMES = MODELS.names()
ARM_NAMES = [name for name, cls in MODELS if issubclass(cls, Arm)]
IK_NAMES = [name for name, cls in MODELS if hasattr(cls, "inverse_kinematics")]
#: Models whose "mass matrix" is non-symmetric on purpose (Exercise 10.5 asks whether it can be real).
NON_SYMMETRIC = {"exercise_10_5"}
N_SAMPLES = 10


def sample_state(model: Model, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random (q, qd) inside the model's domain.

    Exercise 10.17's domain depends on the velocity (a x^2 xd > 0), which
    check_domain does not express, so it is sampled directly; every other
    model is sampled around its default state and rejected by check_domain.
    """
    n = model.n
    if model.name == "exercise_10_17":
        return rng.uniform(0.5, 2.0, 1) * rng.choice([-1, 1]), rng.uniform(0.3, 2.0, 1)
    for _ in range(200):
        q = model.default_state() + rng.uniform(-np.pi, np.pi, n)
        qd = rng.uniform(-2.0, 2.0, n)
        try:
            model.check_domain(q, qd)
        except DomainError:
            continue
        return q, qd
    raise AssertionError(f"could not sample a state inside the domain of {model.name}")


def model_variants(names: list[str]) -> list[tuple[str, dict]]:
    """Default parameters for every name, plus general (payload, COM offset, friction) arm variants."""
    cases = [(name, {}) for name in names]
    if "two_link_arm" in names:
        cases.append(("two_link_arm", {"payload_mass": 0.7, "viscous": [0.3, 0.1], "coulomb": [0.2, 0.1]}))
    if "three_link_arm" in names:
        cases.append(("three_link_arm", {"r3": 0.05, "payload_mass": 0.5,
                                         "viscous": [0.3, 0.2, 0.1], "coulomb": [0.2, 0.1, 0.05]}))
    return cases


def build(name: str, overrides: dict) -> Model:
    return MODELS.get(name)(overrides)


def case_id(case: tuple[str, dict]) -> str:
    return case[0] + ("+" + "+".join(case[1]) if case[1] else "")


ALL_CASES = model_variants(ALL_NAMES)
ARM_CASES = model_variants(ARM_NAMES)


def derivative(f, h: float = 1e-3):
    """d/dt f(t) at t = 0 by the five-point central stencil.

    Truncation error ~ h^4 |f^(5)| / 30 and round-off ~ 1.5 eps |f| / h; for the
    mass matrices here (|M| ~ 5, rates |qd| <= 2 so |f^(5)| ~ 5 * 2^5) both are
    ~1e-12 at h = 1e-3, a thousand times below the 1e-9 tolerances that use it.
    """
    return (f(-2 * h) - 8 * f(-h) + 8 * f(h) - f(2 * h)) / (12 * h)


def mdot_along(model: Model, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Mdot = dM(q + t qd)/dt, the time derivative of M along the motion."""
    return derivative(lambda t: model.mass_matrix(q + t * qd, qd))


# -- mass matrix -------------------------------------------------------------------------
@pytest.mark.parametrize("case", ALL_CASES, ids=case_id)
def test_mass_matrix_symmetric_positive_definite(case):
    model = build(*case)
    rng = np.random.default_rng(1)
    for _ in range(N_SAMPLES):
        q, qd = sample_state(model, rng)
        m = model.mass_matrix(q, qd)
        assert m.shape == (model.n, model.n)
        if model.name in NON_SYMMETRIC:
            # The point of Exercise 10.5: no kinetic energy produces this matrix.
            assert np.max(np.abs(m - m.T)) > 0.1
            continue
        np.testing.assert_allclose(m, m.T, rtol=0, atol=1e-14 * np.max(np.abs(m)))
        assert np.min(np.linalg.eigvalsh(m)) > 0


# -- eq. 10.49 ------------------------------------------------------------------------------
@pytest.mark.parametrize("case", ARM_CASES, ids=case_id)
def test_skew_identity_10_49_holds_for_arms(case):
    """(1/2) qd^T Mdot qd = qd^T V for a rigid-body V (eq. 10.49)."""
    model = build(*case)
    rng = np.random.default_rng(2)
    for _ in range(N_SAMPLES):
        q, qd = sample_state(model, rng)
        lhs = 0.5 * qd @ mdot_along(model, q, qd) @ qd
        rhs = qd @ model.velocity_terms(q, qd)
        assert abs(lhs - rhs) < 1e-9  # finite-difference error of Mdot ~ 1e-12 (see derivative)


def test_skew_identity_fails_for_a_non_rigid_body_v():
    """Evidence the identity test can fail: Exercise 10.2's V = 5 th thd - 13 thd^3 is not a rigid-body term."""
    model = MODELS.get("exercise_10_2")()
    q, qd = np.array([0.7]), np.array([1.3])
    lhs = 0.5 * qd @ mdot_along(model, q, qd) @ qd  # M = 2 is constant, so this is 0
    rhs = qd @ model.velocity_terms(q, qd)
    assert abs(lhs) < 1e-12
    assert abs(lhs - rhs) > 1.0


# -- inverse / forward dynamics -----------------------------------------------------------
@pytest.mark.parametrize("case", ALL_CASES, ids=case_id)
def test_inverse_forward_round_trip(case):
    model = build(*case)
    rng = np.random.default_rng(3)
    for _ in range(N_SAMPLES):
        q, qd = sample_state(model, rng)
        qdd = rng.uniform(-3, 3, model.n)
        tau = model.inverse_dynamics(q, qd, qdd)
        # M is well conditioned here (cond < 1e3), so solving returns qdd to ~1e-13.
        np.testing.assert_allclose(model.forward_dynamics(q, qd, tau), qdd, rtol=0, atol=1e-10)


#: The systems posed by the exercises (app.dynamics.exercise_systems) are not derived from a
#: mechanism, so no power balance holds for them; each is checked against the book's equation,
#: evaluated by hand at one state with the default parameters: name -> (q, qd, qdd, tau).
BOOK_VALUES = {
    # (2 sqrt(th) + 1) thdd + 3 thd^2 - sin(th) at th = 0.81: (2 * 0.9 + 1) * 2 + 3 * 0.25 - sin(0.81)
    "exercise_10_1": ([0.81], [-0.5], [2.0], [5.6 + 0.75 - math.sin(0.81)]),
    # 5 th thd + 2 thdd - 13 thd^3 + 5: 5 * 0.4 * 0.5 - 2 - 13 * 0.125 + 5
    "exercise_10_2": ([0.4], [0.5], [-1.0], [2.375]),
    # m1 l1^2 thdd1 + m1 l1 l2 thd1 thd2 = 0.5 - 6; m2 l2^2 (thdd1 + thdd2) + v2 thd2 = 2 - 1.5 (unit m, l; v2 = 0.5)
    "exercise_10_5": ([0.3, -0.2], [2.0, -3.0], [0.5, 1.5], [-5.5, 0.5]),
    # 5 x xd + 2 xdd - 12: -15 + 6 - 12
    "exercise_10_10": ([1.5], [-2.0], [3.0], [-21.0]),
    # a x^2 xd xdd + b xd^2 + c sin(x), a = b = c = 1: 4 * 0.5 * (-1) + 0.25 + sin(2)
    "exercise_10_17": ([2.0], [0.5], [-1.0], [-1.75 + math.sin(2.0)]),
    # m thdd + b thd^2 + c thd, m = b = c = 1: 0.5 + 4 - 2
    "exercise_10_18": ([0.1], [-2.0], [0.5], [2.5]),
}


@pytest.mark.parametrize("name", sorted(BOOK_VALUES))
def test_posed_systems_are_the_books_equations(name):
    q, qd, qdd, tau = BOOK_VALUES[name]
    np.testing.assert_allclose(MODELS.get(name)().inverse_dynamics(q, qd, qdd), tau, rtol=0, atol=1e-12)


@pytest.mark.parametrize("case", [c for c in ALL_CASES if c[0] not in BOOK_VALUES], ids=case_id)
def test_inverse_dynamics_balances_power(case):
    """qd . tau = dE/dt + qd . F along the motion (E = kinetic + potential, F the friction): the power put
    in is what the energy gains plus what friction takes, which a missing, doubled or mis-signed term
    of eq. 10.12 breaks. dE/dt by the five-point stencil of E(q + t qd, qd + t qdd): measured at most
    4e-11 off (powers up to 60 W); a newly registered model that is not a rigid body fails here
    until it is listed in BOOK_VALUES."""
    model = build(*case)
    rng = np.random.default_rng(3)
    for _ in range(N_SAMPLES):
        q, qd = sample_state(model, rng)
        qdd = rng.uniform(-3, 3, model.n)
        tau = model.inverse_dynamics(q, qd, qdd)
        de_dt = derivative(lambda t: model.total_energy(q + t * qd, qd + t * qdd))
        assert abs(qd @ tau - de_dt - qd @ model.friction(q, qd)) < 1e-9


@pytest.mark.parametrize("case", ARM_CASES, ids=case_id)
def test_configuration_space_terms_reconstruct_v(case):
    model = build(*case)
    rng = np.random.default_rng(4)
    n = model.n
    for _ in range(N_SAMPLES):
        q, qd = sample_state(model, rng)
        b, c = model.configuration_space_terms(q)
        products = np.array([qd[i] * qd[j] for i in range(n) for j in range(i + 1, n)])
        v = (b @ products if products.size else 0.0) + c @ qd**2
        # V is exactly quadratic in qd, so only round-off (~1e-15 per term) separates them.
        np.testing.assert_allclose(v, model.velocity_terms(q, qd), rtol=0, atol=1e-12)


# -- kinematics ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", ARM_NAMES)
def test_jacobian_matches_finite_differences(name):
    model = MODELS.get(name)()
    rng = np.random.default_rng(5)
    h = 1e-6  # central differences: truncation ~ h^2 |chi'''| ~ 1e-12, round-off ~ eps/h ~ 1e-10
    for _ in range(N_SAMPLES):
        q, _ = sample_state(model, rng)
        jac = model.jacobian(q)
        assert jac.shape == (model.task_dim, model.n)
        fd = np.column_stack([(model.tool_pose(q + h * e) - model.tool_pose(q - h * e)) / (2 * h)
                              for e in np.eye(model.n)])
        np.testing.assert_allclose(jac, fd, rtol=0, atol=1e-7)


@pytest.mark.parametrize("name", ARM_NAMES)
def test_jdot_qd_matches_finite_differences(name):
    model = MODELS.get(name)()
    rng = np.random.default_rng(6)
    h = 1e-6  # same error budget as the Jacobian test, times |qd| <= 2
    for _ in range(N_SAMPLES):
        q, qd = sample_state(model, rng)
        fd = (model.jacobian(q + h * qd) - model.jacobian(q - h * qd)) @ qd / (2 * h)
        np.testing.assert_allclose(model.jdot_qd(q, qd), fd, rtol=0, atol=1e-7)


@pytest.mark.parametrize("name", ARM_NAMES)
def test_joint_positions_are_n_plus_1_points_ending_at_the_tool(name):
    model = MODELS.get(name)()
    q, _ = sample_state(model, np.random.default_rng(7))
    pts = model.joint_positions(q)
    assert pts.shape == (model.n + 1, 3)
    np.testing.assert_allclose(pts[0], 0.0)
    np.testing.assert_allclose(pts[-1, :2], model.tool_pose(q)[:2], atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(np.diff(pts, axis=0), axis=1), model.link_lengths(), atol=1e-14)


@pytest.mark.parametrize("name", IK_NAMES)
def test_inverse_kinematics_round_trip_both_elbows(name):
    model = MODELS.get(name)()
    rng = np.random.default_rng(8)
    for _ in range(N_SAMPLES):
        q = rng.uniform(-np.pi, np.pi, model.n)
        q[1] = rng.choice([-1, 1]) * rng.uniform(0.2, 2.8)  # away from the stretched/folded singularity
        chi = model.tool_pose(q)
        sols = {}
        for elbow, sign in (("up", -1), ("down", 1)):
            sol = model.inverse_kinematics(chi, elbow=elbow)
            np.testing.assert_allclose(model.tool_pose(sol), chi, rtol=0, atol=1e-12)
            assert np.sign(np.sin(sol[1])) == sign
            sols[elbow] = sol
        # the configuration we started from is one of the two (angles modulo 2 pi)
        match = [np.allclose(np.angle(np.exp(1j * (s - q))), 0, atol=1e-9) for s in sols.values()]
        assert any(match)


@pytest.mark.parametrize("name", IK_NAMES)
def test_inverse_kinematics_rejects_bad_targets(name):
    model = MODELS.get(name)()
    far = np.zeros(model.task_dim)
    far[0] = 10.0
    with pytest.raises(DomainError, match="out of reach"):
        model.inverse_kinematics(far)
    with pytest.raises(InputError, match="elbow"):
        model.inverse_kinematics(model.tool_pose(model.default_state() + 0.3), elbow="sideways")


# -- gravity and energy -----------------------------------------------------------------
@pytest.mark.parametrize("case", ALL_CASES, ids=case_id)
def test_gravity_is_the_gradient_of_the_potential(case):
    model = build(*case)
    rng = np.random.default_rng(9)
    h = 1e-6  # central differences of P ~ 10 J: truncation ~ 1e-11, round-off ~ eps P / h ~ 2e-9
    for _ in range(N_SAMPLES):
        q, _ = sample_state(model, rng)
        grad = np.array([(model.potential_energy(q + h * e) - model.potential_energy(q - h * e)) / (2 * h)
                         for e in np.eye(model.n)])
        np.testing.assert_allclose(model.gravity(q), grad, rtol=0, atol=1e-7)


def rk4(model: Model, q: np.ndarray, qd: np.ndarray, dt: float, steps: int):
    """Fixed-step RK4 of the unforced plant; yields the state after every step."""
    n = model.n
    tau = np.zeros(n)

    def f(x):
        return np.concatenate([x[n:], model.forward_dynamics(x[:n], x[n:], tau)])

    x = np.concatenate([q, qd])
    for _ in range(steps):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        yield x[:n], x[n:]


CONSERVATIVE_CASES = [c for c in ARM_CASES if "viscous" not in c[1]] + [
    ("three_link_arm", {"r3": 0.05, "payload_mass": 0.5}),
    ("mass_spring_block", {"b": 0.0, "b_c": 0.0, "q_cubic": 2.0}),
    ("two_mass_system", {"b1": 0.0, "b2": 0.0}),
]


#: Simulated seconds per model (default 5 s). The Newton-Euler serial chain costs ~1 ms
#: per forward_dynamics call, 20 s for a 5 s run; 1 s of it still exercises its V and G
#: over a large swing, and its default is the two-link arm that runs the full 5 s here.
#: The PUMA 560 (six joints, ~2.5 ms a call here) gets 0.2 s: its full 5 s (measured: drift
#: well inside the bound) runs on the compiled loop in tests/test_fast_path.py.
ENERGY_SECONDS = {"serial_chain": 1.0, "puma_560": 0.2}


@pytest.mark.parametrize("case", CONSERVATIVE_CASES, ids=case_id)
def test_unforced_frictionless_plant_conserves_energy(case):
    model = build(*case)
    rng = np.random.default_rng(10)
    q0, qd0 = sample_state(model, rng)
    e0 = model.total_energy(q0, qd0)
    drift, ke_max = 0.0, model.kinetic_energy(q0, qd0)
    steps = round(ENERGY_SECONDS.get(model.name, 5.0) / 1e-3)
    for q, qd in rk4(model, q0, qd0, dt=1e-3, steps=steps):
        drift = max(drift, abs(model.total_energy(q, qd) - e0))
        ke_max = max(ke_max, model.kinetic_energy(q, qd))
    # Drift is measured against the largest kinetic energy reached (the energy the motion
    # actually exchanges); the potential's zero is arbitrary so |E0| would be a poor scale.
    # RK4's error at dt = 1 ms and joint rates ~10 rad/s is ~(w dt)^4 ~ 1e-8 per unit time.
    # Measured: at most 7.3e-9 (three-link arm with r3 and a payload; two-link 2.7e-9, the
    # one-link arm, block and two-mass system 1e-11 or less); 1e-7 leaves a 14x margin.
    assert drift / ke_max < 1e-7


# -- the three-link closed form against an independent Lagrangian --------------------------
def planar_bodies(model: Model) -> list[tuple[int, float, float, float]]:
    """(link index, COM distance along that link from its joint, mass, Izz about the COM)."""
    p = model.params
    if model.name == "one_link_arm":
        return [(0, p.l, p.m + p.payload_mass, 0.0)]
    if model.name == "two_link_arm":
        return [(0, p.l1, p.m1, 0.0), (1, p.l2, p.m2 + p.payload_mass, 0.0)]
    if model.name == "three_link_arm":
        return [(0, p.l1, p.m1, 0.0), (1, p.l2, p.m2, 0.0), (2, p.r3, p.m3, p.izz3),
                (2, p.l3, p.payload_mass, 0.0)]
    raise KeyError(model.name)


def lagrangian_terms(model: Model, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """M = sum m Jv^T Jv + Izz Jw^T Jw and G = sum m g Jv_y, from each body's COM Jacobian.

    Column k of a planar COM Jacobian is z x (p_com - p_joint_k) for the joints
    at or before the body's link; the angular-velocity Jacobian is 1 there.
    """
    lengths = model.link_lengths()
    angles = np.cumsum(q)
    joints = [np.zeros(2)]
    for i in range(model.n - 1):
        joints.append(joints[-1] + lengths[i] * np.array([np.cos(angles[i]), np.sin(angles[i])]))
    m_total, g_total = np.zeros((model.n, model.n)), np.zeros(model.n)
    for link, d, mass, izz in planar_bodies(model):
        com = joints[link] + d * np.array([np.cos(angles[link]), np.sin(angles[link])])
        jv, jw = np.zeros((2, model.n)), np.zeros(model.n)
        for k in range(link + 1):
            r = com - joints[k]
            jv[:, k] = [-r[1], r[0]]
            jw[k] = 1.0
        m_total += mass * jv.T @ jv + izz * np.outer(jw, jw)
        g_total += mass * model.params.g * jv[1]
    return m_total, g_total


#: The closed-form arms (the general serial chain is checked against them in its own tests).
LAGRANGE_CASES = [c for c in ARM_CASES if c[0] in ("one_link_arm", "two_link_arm", "three_link_arm")] + [
    ("three_link_arm", {"r3": -0.08, "payload_mass": 2.0})]


@pytest.mark.parametrize("case", LAGRANGE_CASES, ids=case_id)
def test_closed_form_matches_independent_lagrangian(case):
    model = build(*case)
    rng = np.random.default_rng(11)
    for _ in range(N_SAMPLES):
        q, qd = sample_state(model, rng)
        m_ref, g_ref = lagrangian_terms(model, q)
        np.testing.assert_allclose(model.mass_matrix(q), m_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(model.gravity(q), g_ref, rtol=0, atol=1e-12)
        # V = Mdot qd - (1/2) d(qd^T M qd)/dq (Lagrange's equations) with derivatives of
        # the *reference* M by the five-point stencil (error ~1e-12, see derivative).
        mdot = derivative(lambda t: lagrangian_terms(model, q + t * qd)[0])
        dT = np.array([derivative(lambda t: qd @ lagrangian_terms(model, q + t * e)[0] @ qd) for e in np.eye(model.n)])
        np.testing.assert_allclose(model.velocity_terms(q, qd), mdot @ qd - 0.5 * dT, rtol=0, atol=1e-10)


# -- payloads -----------------------------------------------------------------------------
def test_two_link_payload_is_added_to_m2():
    loaded, heavier = TwoLinkArm(payload_mass=0.7), TwoLinkArm(m2=1.7)
    rng = np.random.default_rng(12)
    for _ in range(N_SAMPLES):
        q, qd = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-2, 2, 2)
        np.testing.assert_allclose(loaded.mass_matrix(q), heavier.mass_matrix(q), rtol=1e-15)
        np.testing.assert_allclose(loaded.gravity(q), heavier.gravity(q), rtol=1e-15)
        np.testing.assert_allclose(loaded.velocity_terms(q, qd), heavier.velocity_terms(q, qd), rtol=1e-15)
    assert not np.allclose(loaded.mass_matrix(q), TwoLinkArm().mass_matrix(q))


def test_three_link_payload_by_parallel_axes():
    """Straight arm (q = 0) along X0: everything lies on one line, so by hand
    M_ij = sum_k m_k (x_k - x_i)(x_k - x_j) + izz3 over the masses k moved by both
    joints i and j (the parallel-axis theorem for the locked outer sub-chain; x_i is
    the position of joint i) and G_i = g sum_k m_k (x_k - x_i) over the masses moved by joint i."""
    mp, r3 = 0.8, 0.05
    arm = ThreeLinkArm(payload_mass=mp, r3=r3)
    p = arm.params
    joints = np.array([0.0, p.l1, p.l1 + p.l2])
    # (link carrying the mass, position along X0, mass)
    masses = [(0, p.l1, p.m1), (1, p.l1 + p.l2, p.m2), (2, p.l1 + p.l2 + r3, p.m3), (2, p.l1 + p.l2 + p.l3, mp)]
    m_hand = np.array([[sum(m * (x - joints[i]) * (x - joints[j]) for k, x, m in masses if k >= max(i, j))
                        + p.izz3 for j in range(3)] for i in range(3)])
    g_hand = np.array([p.g * sum(m * (x - joints[i]) for k, x, m in masses if k >= i) for i in range(3)])
    np.testing.assert_allclose(arm.mass_matrix(np.zeros(3)), m_hand, rtol=1e-14)
    np.testing.assert_allclose(arm.gravity(np.zeros(3)), g_hand, rtol=1e-14)
    # M33 is the inertia of body 3 about joint 3 in every configuration
    q = np.array([0.3, -1.1, 2.0])
    assert arm.mass_matrix(q)[2, 2] == pytest.approx(p.izz3 + p.m3 * r3**2 + mp * p.l3**2, rel=1e-15)
    # the payload changes M and G against the unloaded arm
    bare = ThreeLinkArm(r3=r3)
    assert arm.mass_matrix(q)[2, 2] - bare.mass_matrix(q)[2, 2] == pytest.approx(mp * p.l3**2, rel=1e-12)
    assert arm.gravity(q)[2] - bare.gravity(q)[2] == pytest.approx(mp * p.g * p.l3 * np.cos(q.sum()), rel=1e-12)


# -- domains and bad input -------------------------------------------------------------------
def test_exercise_10_1_refuses_negative_theta():
    model = MODELS.get("exercise_10_1")()
    for call in (lambda: model.forward_dynamics([-0.1], [0.0], [0.0]),
                 lambda: model.inverse_dynamics([-0.1], [0.0], [0.0]),
                 lambda: model.mass_matrix(np.array([-0.1]))):
        with pytest.raises(DomainError, match=r"requires theta >= 0, got theta = -0\.1"):
            call()
    assert model.mass_matrix(np.array([0.0]))[0, 0] == 1.0  # theta = 0 is inside


@pytest.mark.parametrize("q, qd", [([0.0], [1.0]), ([1.0], [0.0])], ids=["x=0", "xd=0"])
def test_exercise_10_17_is_singular_where_a_x2_xd_vanishes(q, qd):
    model = MODELS.get("exercise_10_17")()
    with pytest.raises(SingularMassMatrix, match=r"q = \[.*\], qd = \[.*\]") as err:
        model.forward_dynamics(q, qd, [1.0])
    np.testing.assert_array_equal(err.value.q, q)
    np.testing.assert_array_equal(err.value.qd, qd)
    with pytest.raises(InputError, match="qd"):
        model.mass_matrix(np.array(q))
    # inside the domain it accelerates: x = 1, xd = 1 gives M = 1
    assert model.forward_dynamics([1.0], [1.0], [1.0 * 2.0 + 1.0 + np.sin(1.0)])[0] == pytest.approx(2.0)


@pytest.mark.parametrize("name", ALL_NAMES)
def test_bad_vectors_raise_input_error_naming_the_argument(name):
    model = MODELS.get(name)()
    q, qd = sample_state(model, np.random.default_rng(13))
    n = model.n
    bad_len, with_nan = np.zeros(n + 1), np.full(n, np.nan)
    calls = {
        "q": [lambda: model.inverse_dynamics(bad_len, qd, qd), lambda: model.forward_dynamics(with_nan, qd, qd),
              lambda: model.potential_energy(bad_len), lambda: model.kinetic_energy(with_nan, qd)],
        "qd": [lambda: model.inverse_dynamics(q, bad_len, qd), lambda: model.forward_dynamics(q, with_nan, qd)],
        "qdd": [lambda: model.inverse_dynamics(q, qd, with_nan)],
        "tau": [lambda: model.forward_dynamics(q, qd, bad_len)],
    }
    if isinstance(model, Arm):
        calls["q"] += [lambda: model.tool_pose(bad_len), lambda: model.jacobian(with_nan),
                       lambda: model.joint_positions(bad_len)]
        calls["qd"] += [lambda: model.jdot_qd(q, with_nan)]
    if hasattr(model, "inverse_kinematics"):
        calls["chi"] = [lambda: model.inverse_kinematics(np.zeros(model.task_dim + 1))]
    for arg, fns in calls.items():
        for fn in fns:
            with pytest.raises(InputError, match=rf"^{arg} must be"):
                fn()


@pytest.mark.parametrize("name", ["two_link_arm", "three_link_arm"])
def test_per_joint_lists_are_length_checked(name):
    cls = MODELS.get(name)
    n = cls().n
    with pytest.raises(ValueError, match=rf"viscous must have {n} entries"):
        cls(viscous=[0.1] * (n + 1))
    with pytest.raises(ValueError, match=r"coulomb entries must be finite and >= 0"):
        cls(coulomb=[-0.1] * n)


# -- parameters ------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ALL_NAMES)
def test_with_params_gives_a_changed_estimate_and_leaves_the_plant(name):
    plant = MODELS.get(name)()
    field = next(k for k, v in plant.params.model_dump().items() if isinstance(v, float))
    before = plant.params.model_dump()
    old = before[field]
    new = 1.5 * old if old else 0.5
    estimate = plant.with_params(**{field: new})
    assert type(estimate) is type(plant) and estimate is not plant
    assert getattr(estimate.params, field) == new
    assert plant.params.model_dump() == before
    q, qd = sample_state(plant, np.random.default_rng(14))
    terms = lambda m: np.concatenate([m.mass_matrix(q, qd).ravel(), m.gravity(q), m.velocity_terms(q, qd)])
    assert not np.allclose(terms(estimate), terms(plant))


def test_block_examples_are_the_books_equations():
    """Eq. 10.1 (cubic spring, no linear spring) and eq. 10.4 (Coulomb friction, no viscous)."""
    ex1, ex2 = MassSpringBlock(EXAMPLE_10_1), MassSpringBlock(EXAMPLE_10_2)
    x, xd, xdd = 0.7, -0.4, 1.1
    p1, p2 = ex1.params, ex2.params
    assert ex1.inverse_dynamics([x], [xd], [xdd])[0] == pytest.approx(p1.m * xdd + p1.b * xd + p1.q_cubic * x**3)
    assert ex2.inverse_dynamics([x], [xd], [xdd])[0] == pytest.approx(p2.m * xdd + p2.b_c * np.sign(xd) + p2.k * x)
    assert p1.k == 0 and p1.q_cubic > 0 and p2.b == 0 and p2.b_c > 0
