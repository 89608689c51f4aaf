# on top of the reference solution
# Exercise 10.9 answered for the tolerance that fills the placeholder (tests/test_variants.py).
_rate_for = update_rate


def update_rate(speed):
    return _rate_for(speed, {{tol}})
