"""Programming exercise (Part 10): complete-model decoupling control of the three-link arm.

The grader calls configure() (sometimes), gains() once, and control() at every 1 kHz servo tick.
"""

import numpy as np

from lab import ThreeLinkArm

arm = ThreeLinkArm()  # nominal parameters; configure() may add a payload


def configure(payload_mass: float) -> float:
    """The arm now carries a point payload of payload_mass [kg] at its tool point; return the mass stored."""
    global arm
    raise NotImplementedError("build the model with the payload")


def gains() -> tuple[np.ndarray, np.ndarray]:
    """(kp, kv): the diagonals of Kp and Kv, 3 numbers each."""
    raise NotImplementedError("write gains()")


def control(t: float, q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, qd_d: np.ndarray,
            qdd_d: np.ndarray) -> np.ndarray:
    """The joint torques [N m] at time t from the measured state and the desired trajectory."""
    raise NotImplementedError("write control()")
