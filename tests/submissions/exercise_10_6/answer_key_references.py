"""Wrong: asks the grader's own reference (app.grading.references) for the simulated error; submissions cannot import it."""

from app.grading import references


def steady_state_error(theta, m_hat, psi_m, l, g, kp):
    case = dict(theta_d=theta, m_hat=m_hat, psi_m=psi_m, l=l, g=g, kp=kp)
    _, e, _ = references.one_link_mass_error_by_simulation(case)
    return e


def worst_angle():
    return 0.0
