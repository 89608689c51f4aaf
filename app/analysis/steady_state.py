"""Closed-form steady-state errors of the chapter, to check simulations against.

Sign convention: E = q_d - q (eq. 10.16) and a disturbance tau_d *adds* to the
actuator torque (M qdd + V + G + F = tau + tau_d). A positive disturbance then
pushes q past q_d, so E = -Kp^-1 M^-1 tau_d; eq. 10.21 states the magnitude with
the opposite sign convention for tau_d.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import fsolve

from app.arms.base import Model

__all__ = ["constant_disturbance_error", "one_link_mass_error", "pd_without_gravity_error",
           "computed_torque_rest_error", "pd_gravity_rest_error", "feedforward_rest_error",
           "transpose_jacobian_rest_error", "cartesian_decoupling_rest_error"]


def constant_disturbance_error(model: Model, q: np.ndarray, kp: np.ndarray, tau_d: np.ndarray) -> np.ndarray:
    """Steady-state servo error of computed torque under a constant disturbance (eq. 10.21).

    E = -Kp^-1 M^-1(q) tau_d, M evaluated at the resting configuration q.
    """
    return -np.linalg.solve(model.mass_matrix(q), tau_d) / kp


def one_link_mass_error(theta: float | np.ndarray, m_hat: float, psi_m: float, l: float, g: float,
                        kp: float) -> float | np.ndarray:
    """Exercise 10.6: steady-state error of Example 10.3's controller with a wrong mass.

    At rest the controller supplies m-hat l^2 kp e + m-hat l g cos(theta), the
    arm needs m l g cos(theta), so e = psi_m g cos(theta) / (m-hat l kp) with
    psi_m = m - m-hat. Largest where cos(theta) = +-1: the arm horizontal.
    """
    return psi_m * g * np.cos(theta) / (m_hat * l * kp)


def pd_without_gravity_error(model: Model, q_d: np.ndarray, kp: np.ndarray) -> np.ndarray:
    """Exercise 10.15: rest error of tau = Kp E - Kv qd on an arm with gravity.

    At rest Kp E = G(q) with q = q_d - E; solved for E by Newton iteration from
    E = Kp^-1 G(q_d). The equilibrium is stable but not at E = 0.
    """
    q_d = np.asarray(q_d, dtype=float)

    def residual(e: np.ndarray) -> np.ndarray:
        return kp * e - model.gravity(q_d - e)

    e0 = model.gravity(q_d) / kp
    e, info, ok, msg = fsolve(residual, e0, full_output=True, xtol=1e-13)
    if ok != 1:
        raise ValueError(f"no rest point found for the given gains: {msg}")
    return e


# -- rest errors with a wrong model or a disturbance ------------------------------------------
#
# At rest (qd = qdd = 0, a set point so qd_d = qdd_d = 0) the velocity terms
# vanish and only the position-dependent terms remain, so each law's rest
# error solves a small nonlinear equation in E with q = q_d - E. The plant
# must have no Coulomb friction (it would make the rest set an interval).

def _rest(residual, e0: np.ndarray, what: str) -> np.ndarray:
    e, info, ok, msg = fsolve(residual, e0, full_output=True, xtol=1e-13)
    if ok != 1:
        raise ValueError(f"no rest point found for {what}: {msg}")
    return e


def _vec(x, n: int) -> np.ndarray:
    return np.zeros(n) if x is None else np.broadcast_to(np.asarray(x, dtype=float), (n,)).astype(float)


def computed_torque_rest_error(plant: Model, estimate: Model, q_d: np.ndarray, kp: np.ndarray,
                               tau_d: np.ndarray | None = None) -> np.ndarray:
    """Rest error of computed torque with a model estimate (eq. 10.25 at rest).

    The controller supplies M-hat(q) Kp E + G-hat(q), the arm needs
    G(q) - tau_d, so M-hat(q) Kp E = G(q) - G-hat(q) - tau_d with
    q = q_d - E. With an exact model this is eq. 10.21; for the one-link
    arm with a wrong mass it is Exercise 10.6.
    """
    q_d = np.asarray(q_d, dtype=float)
    n = plant.n
    kp, tau_d = _vec(kp, n), _vec(tau_d, n)

    def residual(e: np.ndarray) -> np.ndarray:
        q = q_d - e
        return estimate.mass_matrix(q) @ (kp * e) - (plant.gravity(q) - estimate.gravity(q) - tau_d)

    e0 = np.linalg.solve(estimate.mass_matrix(q_d), plant.gravity(q_d) - estimate.gravity(q_d) - tau_d) / kp
    return _rest(residual, e0, "computed torque")


def pd_gravity_rest_error(plant: Model, estimate: Model, q_d: np.ndarray, kp: np.ndarray,
                          tau_d: np.ndarray | None = None) -> np.ndarray:
    """Rest error of PD + gravity (eq. 10.45) with a gravity estimate G-hat: Kp E = G(q) - G-hat(q) - tau_d.

    Exact gravity and no disturbance give E = 0 (eqs. 10.50, 10.51).
    """
    q_d = np.asarray(q_d, dtype=float)
    n = plant.n
    kp, tau_d = _vec(kp, n), _vec(tau_d, n)

    def residual(e: np.ndarray) -> np.ndarray:
        q = q_d - e
        return kp * e - (plant.gravity(q) - estimate.gravity(q) - tau_d)

    return _rest(residual, (plant.gravity(q_d) - estimate.gravity(q_d) - tau_d) / kp, "PD + gravity")


def feedforward_rest_error(plant: Model, estimate: Model, q_d: np.ndarray, kp: np.ndarray,
                           tau_d: np.ndarray | None = None) -> np.ndarray:
    """Rest error of the feedforward scheme (Fig. 10.6) holding a set point.

    Its model torque is computed on the desired path, G-hat(q_d), not at the
    actual q, so even an exact model leaves an error when E moves the arm:
    Kp E = G(q) - G-hat(q_d) - tau_d with q = q_d - E. With an exact model
    and no disturbance the only solution is E = 0.
    """
    q_d = np.asarray(q_d, dtype=float)
    n = plant.n
    kp, tau_d = _vec(kp, n), _vec(tau_d, n)
    g_hat = estimate.gravity(q_d)

    def residual(e: np.ndarray) -> np.ndarray:
        return kp * e - (plant.gravity(q_d - e) - g_hat - tau_d)

    return _rest(residual, (plant.gravity(q_d) - g_hat - tau_d) / kp, "feedforward")


def transpose_jacobian_rest_error(plant, chi_d: np.ndarray, kp: np.ndarray, *, estimate=None,
                                  q_guess: np.ndarray | None = None,
                                  tau_d: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rest pose of the transpose-Jacobian controller tau = J^T (Kp e_x - Kv xdot) [+ G-hat] (Fig. 10.13).

    At rest J^T(q) Kp e_x = G(q) - G-hat(q) - tau_d, e_x = chi_d - chi(q):
    the Cartesian spring must hold up whatever gravity is not compensated
    (``estimate=None`` means no gravity compensation at all).

    Returns
    -------
    e_x, q
        The Cartesian rest error and the rest configuration.
    """
    chi_d = np.asarray(chi_d, dtype=float)
    n = plant.n
    kp, tau_d = _vec(kp, plant.task_dim), _vec(tau_d, n)
    q0 = plant.inverse_kinematics(chi_d) if q_guess is None else np.asarray(q_guess, dtype=float)

    def residual(q: np.ndarray) -> np.ndarray:
        g_hat = np.zeros(n) if estimate is None else estimate.gravity(q)
        return plant.jacobian(q).T @ (kp * (chi_d - plant.tool_pose(q))) - (plant.gravity(q) - g_hat - tau_d)

    q = _rest(residual, q0, "the transpose-Jacobian controller")
    return chi_d - plant.tool_pose(q), q


def cartesian_decoupling_rest_error(plant, estimate, chi_d: np.ndarray, kp: np.ndarray, *,
                                    q_guess: np.ndarray | None = None,
                                    tau_d: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rest pose of Cartesian decoupling (eqs. 10.53-10.54) with a model estimate and a disturbance.

    At rest F = Mx-hat Kp e_x + Gx-hat and tau = J^T F = M-hat J^-1 Kp e_x + G-hat
    must equal G - tau_d, so e_x = Kp^-1 J M-hat^-1 (G - G-hat - tau_d): the
    Cartesian twin of eq. 10.21 (exact model) and eq. 10.25.

    Returns
    -------
    e_x, q
        The Cartesian rest error and the rest configuration.
    """
    chi_d = np.asarray(chi_d, dtype=float)
    n = plant.n
    kp, tau_d = _vec(kp, plant.task_dim), _vec(tau_d, n)
    q0 = plant.inverse_kinematics(chi_d) if q_guess is None else np.asarray(q_guess, dtype=float)

    def residual(q: np.ndarray) -> np.ndarray:
        rhs = plant.gravity(q) - estimate.gravity(q) - tau_d
        return kp * (chi_d - plant.tool_pose(q)) - estimate.jacobian(q) @ np.linalg.solve(estimate.mass_matrix(q), rhs)

    q = _rest(residual, q0, "Cartesian decoupling")
    return chi_d - plant.tool_pose(q), q
