"""Wrong: gains() returns (kv, kp) instead of (kp, kv): kp = 6.32, kv = 10 (overdamped, too soft)."""
import math


def alpha(theta, thd):
    return 2.0


def beta(theta, thd):
    return 5.0 * theta * thd - 13.0 * thd**3 + 5.0


def gains():
    kp = 10.0
    kv = 2.0 * math.sqrt(kp)
    return kv, kp
