"""Wrong: uses the small-angle approximation cos(theta) ~ 1 - theta^2/2, good only near theta = 0."""


def steady_state_error(theta, m, l, g, kp):
    return m * l * g * (1.0 - theta**2 / 2.0) / kp
