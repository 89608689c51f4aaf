"""The PUMA 560, the six-joint industrial arm of the book's earlier chapters, as a serial chain.

Kinematic and inertial parameters in Craig's modified Denavit-Hartenberg convention, as published by
B. Armstrong, O. Khatib and J. Burdick, "The explicit dynamic model and inertial parameters of the PUMA
560 arm", Proc. IEEE ICRA 1986, pp. 510-518, in the form P. Corke's Robotics Toolbox gives them
(``mdl_puma560akb``): link offsets and lengths in m, masses in kg, centres of mass in each link's own
frame, inertias about the centre of mass in link-frame axes (diagonal). Not included: the motors'
armature inertia and the gear ratios (this is the arm at the links), and joint friction.

Two choices of ours, neither of which changes a joint torque:

* The base frame is turned so that joint 1's axis is +Y0 (alpha_0 = -90 deg instead of 0) and gravity
  acts along -Y0, the convention of the other arms of the lab (their plane is x-y, "up" is +y); the
  3-D view shows +Y0 as up.
* Link 1 has only Izz = 0.35 kg m^2 in the source (it only ever turns about its own axis, so its other
  moments never enter the dynamics); Ixx = Iyy = 0.175 kg m^2 make it a physically possible body
  (principal moments obeying the triangle inequality, which the chain checks).
"""

from __future__ import annotations

import math

from typing import Any

from pydantic import Field, model_validator

from app.dynamics.serial_chain import LinkParams, SerialChain, SerialChainParams, Task, Vec3

__all__ = ["Puma560", "Puma560Params", "PUMA_560_LINKS"]

_HALF_PI = math.pi / 2

#: Armstrong, Khatib and Burdick (1986), modified DH; see the module docstring for link 1 and alpha_0.
PUMA_560_LINKS: tuple[LinkParams, ...] = (
    LinkParams(alpha=-_HALF_PI, a=0.0, d=0.0, mass=0.0, com=(0.0, 0.0, 0.0),
               inertia=((0.175, 0.0, 0.0), (0.0, 0.175, 0.0), (0.0, 0.0, 0.35))),
    LinkParams(alpha=-_HALF_PI, a=0.0, d=0.2435, mass=17.4, com=(0.068, 0.006, -0.016),
               inertia=((0.13, 0.0, 0.0), (0.0, 0.524, 0.0), (0.0, 0.0, 0.539))),
    LinkParams(alpha=0.0, a=0.4318, d=-0.0934, mass=4.8, com=(0.0, -0.070, 0.014),
               inertia=((0.066, 0.0, 0.0), (0.0, 0.0125, 0.0), (0.0, 0.0, 0.066))),
    LinkParams(alpha=_HALF_PI, a=-0.0203, d=0.4331, mass=0.82, com=(0.0, 0.0, -0.019),
               inertia=((1.8e-3, 0.0, 0.0), (0.0, 1.8e-3, 0.0), (0.0, 0.0, 1.3e-3))),
    LinkParams(alpha=-_HALF_PI, a=0.0, d=0.0, mass=0.34, com=(0.0, 0.0, 0.0),
               inertia=((0.3e-3, 0.0, 0.0), (0.0, 0.3e-3, 0.0), (0.0, 0.0, 0.4e-3))),
    LinkParams(alpha=_HALF_PI, a=0.0, d=0.0, mass=0.09, com=(0.0, 0.0, 0.032),
               inertia=((0.15e-3, 0.0, 0.0), (0.0, 0.15e-3, 0.0), (0.0, 0.0, 0.04e-3))),
)


class Puma560Params(SerialChainParams):
    """The PUMA 560's chain (defaults: Armstrong, Khatib and Burdick 1986); every field may be changed."""

    links: list[LinkParams] = Field(default_factory=lambda: list(PUMA_560_LINKS), min_length=1, max_length=12,
                                    description="the six links, base to wrist (modified DH, Armstrong et al. 1986)")
    gravity: Vec3 = Field((0.0, -9.81, 0.0), description="gravitational acceleration in base-frame coordinates "
                                                         "[m/s^2] (default: 9.81 along -Y0, joint 1's axis)")
    tool: Vec3 = Field((0.0, 0.0, 0.0), description="tool point in link 6's frame [m] (default: the wrist centre)")
    task: Task | None = Field("position", description="task-space vector chi: 'position' (x, y, z) of the tool point")

    @model_validator(mode="before")
    @classmethod
    def _default_tool(cls, data: Any) -> Any:  # the chain's own default (the two-link arm's tool) does not apply
        return data


class Puma560(SerialChain):
    """The PUMA 560 (six revolute joints): Newton-Euler dynamics of the published parameters (eq. 10.12)."""

    name = "puma_560"
    description = ("PUMA 560, six revolute joints, parameters of Armstrong, Khatib and Burdick (1986), "
                   "modified DH; Newton-Euler dynamics (Craig eqs. 6.45-6.53)")
    Params = Puma560Params
