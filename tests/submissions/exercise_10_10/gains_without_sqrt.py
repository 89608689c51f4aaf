"""Wrong: kv = 2 k_CL = 40 instead of 2 sqrt(k_CL) (the square root forgotten): heavily overdamped."""


def alpha(x, xd):
    return 2.0


def beta(x, xd):
    return 5.0 * x * xd - 12.0


def gains():
    k_cl = 20.0
    return k_cl, 2.0 * k_cl
