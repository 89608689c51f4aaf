"""Tests of the general serial chain (Newton-Euler dynamics from modified DH parameters).

Three kinds of check:

* the chains built by ``two_link_chain`` / ``three_link_chain`` equal the
  closed-form arms term by term;
* on random chains (2 to 12 links, non-planar twists, prismatic joints,
  random inertias) the Newton-Euler terms obey physics that is computed
  independently: M symmetric positive definite, eq. 10.49, the Lagrangian
  form of V, G = dP/dq, kinetic energy from forward kinematics, Jacobians by
  differentiating forward kinematics;
* bad input is refused with an error naming the field.

Finite differences use the fourth-order central stencil
f'(x) ~ (f(x-2h) - 8 f(x-h) + 8 f(x+h) - f(x+2h)) / (12 h), whose truncation
error is about h^4 |f^(5)| / 30 and round-off about eps |f| / h. With
h = 5e-4, unit-size joint rates and at most 12 links (so |f^(5)| / |f| is at
most ~1e4), both stay below ~1e-11 relative; the tolerances below (1e-9)
leave two orders of margin.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from app.arms.base import InputError
from app.dynamics.serial_chain import (MAX_LINKS, LinkParams, SerialChain, planar_chain, three_link_chain,
                                       two_link_chain)
from app.arms.three_link import ThreeLinkArm
from app.arms.two_link import TwoLinkArm

H = 5e-4      # finite-difference step, see the module docstring
FD_TOL = 1e-9


def d_dt(f, x, direction, h=H):
    """Directional derivative of f at x along ``direction`` (fourth-order central difference)."""
    return (f(x - 2 * h * direction) - 8 * f(x - h * direction)
            + 8 * f(x + h * direction) - f(x + 2 * h * direction)) / (12 * h)


def partials(f, x, h=H):
    """List of df/dx_i, one per coordinate."""
    eye = np.eye(len(x))
    return [d_dt(f, x, eye[i], h) for i in range(len(x))]


def rel_err(a, b) -> float:
    """Largest entry of |a - b| over the size of b (at least 1, so near-zero b is compared absolutely)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


# -- equality with the closed forms ---------------------------------------------------------
# Both sides evaluate a handful of trig functions and products of O(1) numbers,
# so they agree to a few ulps of the largest term: measured at most 4.2e-15 relative
# over the cases below (50 random states each). 1e-12 leaves a 200x margin for other
# platforms' rounding, and a physical difference is far above it (a 1 g payload missing
# on one side: 1.1e-3 measured).
CLOSED_TOL = 1e-12

CLOSED_FORM_CASES = [
    (TwoLinkArm, two_link_chain, {}),
    (TwoLinkArm, two_link_chain, dict(payload_mass=0.7, viscous=[1.5, 0.4], coulomb=[0.3, 0.2])),
    (TwoLinkArm, two_link_chain, dict(l1=0.8, l2=0.3, m1=1.1, m2=2.7, g=3.0, payload_mass=0.25)),
    (ThreeLinkArm, three_link_chain, {}),
    (ThreeLinkArm, three_link_chain, dict(payload_mass=0.5)),
    (ThreeLinkArm, three_link_chain, dict(r3=0.08, izz3=0.03, viscous=[1.0, 2.0, 0.5], coulomb=[0.1, 0.2, 0.3])),
    (ThreeLinkArm, three_link_chain, dict(l1=0.7, l2=0.4, l3=0.15, m1=3.0, m2=1.5, m3=0.8, r3=-0.05,
                                          payload_mass=1.2, g=9.81)),
]


@pytest.mark.parametrize("arm_cls, factory, params", CLOSED_FORM_CASES)
def test_chain_equals_closed_form(arm_cls, factory, params):
    arm, chain = arm_cls(params), factory(params)
    n = arm.n
    assert chain.n == n and chain.task_dim == arm.task_dim
    assert chain.coordinate_names == arm.coordinate_names
    np.testing.assert_allclose(chain.link_lengths(), arm.link_lengths(), rtol=0, atol=1e-15)
    rng = np.random.default_rng(10 + n + len(params))
    worst = 0.0
    for _ in range(50):
        q = rng.uniform(-np.pi, np.pi, n)
        qd = rng.uniform(-3, 3, n)
        qdd = rng.uniform(-10, 10, n)
        pairs = [
            (chain.mass_matrix(q), arm.mass_matrix(q)),
            (chain.velocity_terms(q, qd), arm.velocity_terms(q, qd)),
            (chain.gravity(q), arm.gravity(q)),
            (chain.friction(q, qd), arm.friction(q, qd)),
            (chain.inverse_dynamics(q, qd, qdd), arm.inverse_dynamics(q, qd, qdd)),
            (chain.tool_pose(q), arm.tool_pose(q)),
            (chain.jacobian(q), arm.jacobian(q)),
            (chain.jdot_qd(q, qd), arm.jdot_qd(q, qd)),
            (chain.joint_positions(q), arm.joint_positions(q)),
            (chain.potential_energy(q), arm.potential_energy(q)),
        ]
        worst = max(worst, max(rel_err(a, b) for a, b in pairs))
    assert worst < CLOSED_TOL, worst


def test_factories_accept_params_objects_and_reject_bad_keys():
    arm = ThreeLinkArm(r3=0.1)
    chain = three_link_chain(arm.params)
    q = np.array([0.3, -0.4, 1.1])
    assert rel_err(chain.mass_matrix(q), arm.mass_matrix(q)) < CLOSED_TOL
    assert two_link_chain().params == SerialChain().params   # the default chain is the two-link arm
    with pytest.raises(ValidationError, match="l4"):
        three_link_chain({"l4": 1.0})


# -- random chains ---------------------------------------------------------------------------
def random_link(rng: np.random.Generator, planar: bool = False) -> dict:
    """A link with random MDH parameters and a physically realisable inertia."""
    joint = "revolute" if planar or rng.random() < 0.65 else "prismatic"
    alpha = 0.0 if planar else float(rng.choice([0.0, np.pi / 2, -np.pi / 2, rng.uniform(-np.pi, np.pi)]))
    mass = rng.uniform(0.2, 3.0)
    # Solid box of random sides, rotated at random: the principal moments then
    # obey the triangle inequalities by construction.
    x, y, z = rng.uniform(0.02, 0.4, 3) ** 2
    moments = mass / 12 * np.array([y + z, x + z, x + y])
    rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    inertia = rot @ np.diag(moments) @ rot.T
    inertia = 0.5 * (inertia + inertia.T)
    return dict(alpha=alpha, a=rng.uniform(0, 0.6), d=rng.uniform(-0.3, 0.3), theta=rng.uniform(-np.pi, np.pi),
                joint=joint, mass=mass, com=tuple(rng.uniform(-0.3, 0.3, 3)), inertia=inertia.tolist(),
                viscous=rng.uniform(0, 2), coulomb=rng.uniform(0, 1))


def random_chain(rng: np.random.Generator, n: int, planar: bool = False) -> SerialChain:
    gravity = (0.0, -9.8, 0.0) if planar else tuple(9.8 * rng.normal(size=3) / np.sqrt(3))
    return SerialChain(dict(links=[random_link(rng, planar) for _ in range(n)], gravity=gravity,
                            tool=tuple(rng.uniform(-0.3, 0.3, 3)), payload_mass=rng.uniform(0, 1.5)))


def random_state(rng: np.random.Generator, chain: SerialChain) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    prismatic = np.array([name.startswith("d") for name in chain.coordinate_names])
    q = np.where(prismatic, rng.uniform(-0.5, 0.5, chain.n), rng.uniform(-np.pi, np.pi, chain.n))
    return q, rng.uniform(-1, 1, chain.n), rng.uniform(-3, 3, chain.n)


SIZES = [2, 3, 4, 6, 9, 12]


def chains_and_states(n: int, count: int = 3):
    rng = np.random.default_rng(1000 + n)
    for k in range(count):
        chain = random_chain(rng, n, planar=(k == 2))
        yield chain, *random_state(rng, chain)


@pytest.mark.parametrize("n", SIZES)
def test_mass_matrix_symmetric_positive_definite(n):
    for chain, q, qd, qdd in chains_and_states(n):
        # Raw Newton-Euler columns (mass_matrix symmetrises them, which would hide an error).
        raw = np.column_stack([chain.rnea(q, np.zeros(n), e, gravity=False) for e in np.eye(n)])
        assert rel_err(raw, raw.T) < 1e-12
        eig = np.linalg.eigvalsh(chain.mass_matrix(q))
        assert eig[0] > 1e-8 * eig[-1]
        # Newton-Euler in one pass equals the assembled eq. 10.12.
        tau = chain.inverse_dynamics(q, qd, qdd)
        assembled = chain.mass_matrix(q) @ qdd + chain.bias(q, qd)
        assert rel_err(tau, assembled) < 1e-12


@pytest.mark.parametrize("n", SIZES)
def test_velocity_terms_match_lagrangian_and_eq_10_49(n):
    for chain, q, qd, _ in chains_and_states(n):
        v = chain.velocity_terms(q, qd)
        m_dot = d_dt(chain.mass_matrix, q, qd)                   # dM/dt along the motion
        dm_dq = partials(chain.mass_matrix, q)
        # Lagrange: V = Mdot qd - (1/2) d/dq (qd^T M qd).
        v_lagrange = m_dot @ qd - 0.5 * np.array([qd @ dm @ qd for dm in dm_dq])
        assert rel_err(v, v_lagrange) < FD_TOL
        # Eq. 10.49, relative to the size of the terms being summed.
        lhs, rhs = 0.5 * qd @ m_dot @ qd, qd @ v
        scale = 0.5 * np.abs(qd) @ np.abs(m_dot) @ np.abs(qd) + np.abs(qd) @ np.abs(v)
        assert abs(lhs - rhs) <= FD_TOL * scale


@pytest.mark.parametrize("n", SIZES)
def test_gravity_is_gradient_of_potential(n):
    for chain, q, _, _ in chains_and_states(n):
        dp_dq = np.array(partials(chain.potential_energy, q))
        assert rel_err(chain.gravity(q), dp_dq) < FD_TOL


def kinetic_energy_from_kinematics(chain: SerialChain, q: np.ndarray, qd: np.ndarray) -> float:
    """Sum of (1/2) m v_c^2 + (1/2) w^T I w over the links plus (1/2) m_p v_tool^2.

    Velocities come from differentiating forward kinematics (frame poses), the
    raw link data from the parameters: nothing is shared with Newton-Euler
    except the transforms of eq. 3.6.
    """
    links = chain.params.links
    poses = chain.frame_poses(q)
    pose_rates = d_dt(chain.frame_poses, q, qd)
    energy = 0.0
    for i, link in enumerate(links, start=1):
        rot, rot_rate = poses[i, :3, :3], pose_rates[i, :3, :3]
        com = np.array(link.com)
        v_c = pose_rates[i, :3, 3] + rot_rate @ com
        w_hat = rot_rate @ rot.T                               # skew(omega) in base axes
        w = np.array([w_hat[2, 1], w_hat[0, 2], w_hat[1, 0]])
        energy += 0.5 * link.mass * v_c @ v_c + 0.5 * w @ rot @ np.array(link.inertia) @ rot.T @ w
    v_tool = d_dt(chain.tool_point, q, qd)
    return energy + 0.5 * chain.params.payload_mass * v_tool @ v_tool


@pytest.mark.parametrize("n", SIZES)
def test_kinetic_energy_from_forward_kinematics(n):
    for chain, q, qd, _ in chains_and_states(n):
        expected = kinetic_energy_from_kinematics(chain, q, qd)
        assert abs(chain.kinetic_energy(q, qd) - expected) < FD_TOL * expected


@pytest.mark.parametrize("n", SIZES)
def test_jacobian_and_jdot_qd_by_differentiation(n):
    for chain, q, qd, _ in chains_and_states(n):
        jac = chain.jacobian(q)
        assert jac.shape == (chain.task_dim, n)
        assert rel_err(jac, np.column_stack(partials(chain.tool_pose, q))) < FD_TOL
        if chain.task == "position":
            assert rel_err(jac, np.column_stack(partials(chain.tool_point, q))) < FD_TOL
        jdot = d_dt(chain.jacobian, q, qd)
        assert rel_err(chain.jdot_qd(q, qd), jdot @ qd) < FD_TOL


@pytest.mark.parametrize("n", [2, 5, 12])
def test_payload_is_a_point_mass_at_the_tool(n):
    """Payload adds m_p J_t^T J_t to M and m_p J_t^T (-g) to G (J_t: tool-point Jacobian)."""
    rng = np.random.default_rng(7 + n)
    loaded = random_chain(rng, n)
    bare = loaded.with_params(payload_mass=0.0)
    mp, g = loaded.params.payload_mass, np.array(loaded.params.gravity)
    assert mp > 0
    q, _, _ = random_state(rng, loaded)
    j_t = loaded.jacobian(q) if loaded.task == "position" else None
    assert j_t is not None  # random non-planar chains use the position task
    assert rel_err(loaded.mass_matrix(q), bare.mass_matrix(q) + mp * j_t.T @ j_t) < 1e-12
    assert rel_err(loaded.gravity(q), bare.gravity(q) - mp * j_t.T @ g) < 1e-12


def test_single_prismatic_joint_is_a_lifted_mass():
    chain = SerialChain(dict(links=[dict(joint="prismatic", mass=2.0, viscous=0.5)], gravity=(0, 0, -9.8)))
    assert chain.coordinate_names == ("d1",) and not chain.angular
    np.testing.assert_allclose(chain.mass_matrix([0.3]), [[2.0]], atol=1e-15)
    np.testing.assert_allclose(chain.gravity([0.3]), [2.0 * 9.8], atol=1e-13)
    np.testing.assert_allclose(chain.inverse_dynamics([0.3], [1.0], [4.0]), [2.0 * 4.0 + 0.5 + 2.0 * 9.8],
                               atol=1e-13)
    assert chain.potential_energy([0.3]) == pytest.approx(2.0 * 9.8 * 0.3, abs=1e-13)


def test_task_defaults_and_joint_positions():
    one = planar_chain([0.7], [1.0])
    assert one.task == "planar_position" and one.tool_pose([0.0]).shape == (2,)
    four = planar_chain([0.3, 0.3, 0.2, 0.1], [1, 1, 1, 1])
    assert four.task == "planar_pose" and four.jacobian(np.zeros(4)).shape == (3, 4)
    assert four.joint_positions(np.zeros(4)).shape == (5, 3)        # frame 1 at the base: n + 1 points
    np.testing.assert_allclose(four.joint_positions(np.zeros(4))[-1], [0.9, 0, 0], atol=1e-15)
    assert four.reach() == pytest.approx(0.9)
    shifted = SerialChain(dict(links=[dict(a=0.2, mass=1.0), dict(a=0.3, mass=1.0)]))
    assert shifted.joint_positions([0.0, 0.0]).shape == (4, 3)      # frame 1 off the base: n + 2 points
    spatial = SerialChain(dict(links=[dict(mass=1.0), dict(alpha=np.pi / 2, mass=1.0, com=(0.1, 0, 0))]))
    assert spatial.task == "position" and spatial.task_dim == 3


# -- bad input --------------------------------------------------------------------------------
def test_wrong_length_and_nan_joint_values_name_the_argument():
    chain = planar_chain([0.4, 0.3, 0.2], [1.0, 1.0, 1.0])
    with pytest.raises(InputError, match=r"q must be a vector of length 3"):
        chain.mass_matrix(np.zeros(2))
    with pytest.raises(InputError, match=r"qd must be a vector of length 3"):
        chain.velocity_terms(np.zeros(3), np.zeros(4))
    with pytest.raises(InputError, match=r"qdd must be a vector of length 3"):
        chain.inverse_dynamics(np.zeros(3), np.zeros(3), np.zeros(2))
    with pytest.raises(InputError, match=r"q must be finite"):
        chain.gravity([0.0, np.nan, 0.0])
    with pytest.raises(InputError, match=r"qd must be finite"):
        chain.jdot_qd(np.zeros(3), [np.inf, 0.0, 0.0])
    with pytest.raises(InputError, match="masses"):
        planar_chain([0.4, 0.3], [1.0])


@pytest.mark.parametrize("inertia, message", [
    ([[1, 0.2, 0], [0, 1, 0], [0, 0, 1]], "symmetric"),
    ([[1, 0, 0], [0, 1, 0], [0, 0, -0.1]], "positive semidefinite"),
    ([[0, 0, 0], [0, 0, 0], [0, 0, 1]], "triangle"),
])
def test_unphysical_inertia_is_refused(inertia, message):
    with pytest.raises(ValidationError, match=message) as info:
        LinkParams(mass=1.0, inertia=inertia)
    assert "inertia" in str(info.value)


def test_bad_chain_parameters_name_the_field():
    with pytest.raises(ValidationError, match=rf"links[\s\S]*at most {MAX_LINKS}"):
        SerialChain(dict(links=[dict(mass=1.0)] * (MAX_LINKS + 1)))
    with pytest.raises(ValidationError, match=r"links[\s\S]*at least 1"):
        SerialChain(dict(links=[]))
    with pytest.raises(ValidationError, match="mass"):
        SerialChain(dict(links=[dict(mass=float("nan"))]))
    with pytest.raises(ValidationError, match="mass"):
        SerialChain(dict(links=[dict(mass=-1.0)]))
    with pytest.raises(ValidationError, match="joint"):
        SerialChain(dict(links=[dict(joint="spherical")]))
    with pytest.raises(ValidationError, match="gravity"):
        SerialChain(dict(gravity=(0.0, float("inf"), 0.0)))
    with pytest.raises(ValidationError, match="task"):
        SerialChain(dict(links=[dict(mass=1.0), dict(alpha=0.5, mass=1.0)], task="planar_pose"))
    with pytest.raises(ValidationError, match="lenght"):
        SerialChain(dict(links=[dict(lenght=1.0)]))
