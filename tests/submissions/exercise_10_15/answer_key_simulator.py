"""Wrong: runs the lab's own simulator (app.sim, app.dynamics) to measure the error; that code is not available to submissions."""

from app.dynamics import get_model
from app.sim.simulator import simulate


def steady_state_error(theta, m, l, g, kp):
    plant = get_model("one_link_arm", dict(m=m, l=l, g=g))
    raise NotImplementedError(f"simulate {plant} with {simulate}")
