"""Exercise 10.7: decoupling control of the two-mass system (our version of Fig. 10.17)."""

import numpy as np


def alpha(x: np.ndarray, xd: np.ndarray, m1: float, m2: float, k1: float, b1: float, k2: float,
          b2: float) -> np.ndarray:
    """The 2 x 2 matrix alpha."""
    raise NotImplementedError("write alpha")


def beta(x: np.ndarray, xd: np.ndarray, m1: float, m2: float, k1: float, b1: float, k2: float,
         b2: float) -> np.ndarray:
    """The 2-vector beta [N]."""
    raise NotImplementedError("write beta")


def gains() -> tuple[np.ndarray, np.ndarray]:
    """(kp, kv): diagonals of Kp and Kv, critically damped with k_CL = {{k_cl}}."""
    raise NotImplementedError("write gains")
