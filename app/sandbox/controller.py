"""A :class:`~app.control.base.Controller` whose law is a student's ``control`` function.

The simulator calls it once per servo tick exactly like a built-in law; each
call goes through the sandbox (:class:`~app.sandbox.runner.SandboxRunner`),
and the torque that comes back is checked (length n, finite) before the
simulator sees it. Any failure of the student's code raises a
:class:`~app.sandbox.errors.SubmissionError`, which stops the run; the grader
turns it into a failing check.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
from pydantic import Field

from app.control.base import Controller, ControllerParams
from app.arms.base import InputError, Model
from app.sandbox.limits import Limits
from app.sandbox.runner import SandboxRunner

__all__ = ["SandboxedController", "SandboxedControllerParams"]


class SandboxedControllerParams(ControllerParams):
    function: str = Field("control", pattern=r"^[A-Za-z_][A-Za-z0-9_]{0,99}$",
                          description="name of the submission's function called each tick with "
                                      "(t, q, qd, q_d, qd_d, qdd_d) and returning the joint torque [N m]")


class SandboxedController(Controller):
    """The student's ``control(t, q, qd, q_d, qd_d, qdd_d) -> tau`` run in the sandbox.

    Parameters
    ----------
    model
        The controller's model estimate; only its ``n`` (number of joints) is
        used: the student's code gets nothing but the call arguments.
    params
        :class:`SandboxedControllerParams` (which function to call).
    dt
        Servo period [s].
    runner
        A running :class:`SandboxRunner` for the submission (shared with the
        grader's other calls, e.g. ``gains()``); the controller does not close it.
    source, limits
        Alternatively the submission's source: the controller then starts and
        owns its runner (close it with :meth:`close` or ``with``).
    """

    name = "sandboxed"
    description = "A submitted control(t, q, qd, q_d, qd_d, qdd_d) run in a confined process (app.sandbox)"
    Params = SandboxedControllerParams
    copies_state = True  # the state reaches the worker as bytes
    checks_torque = True  # the runner checks the answer: float64, finite, shape (n,)

    def __init__(self, model: Model, params: SandboxedControllerParams | Mapping[str, Any] | None = None,
                 dt: float = 1e-3, *, runner: SandboxRunner | None = None, source: str | None = None,
                 limits: Limits | None = None):
        if (runner is None) == (source is None):
            raise InputError("SandboxedController needs exactly one of runner= or source=")
        self._owns_runner = runner is None
        self.runner = runner if runner is not None else SandboxRunner(source, limits)  # type: ignore[arg-type]
        super().__init__(model, params, dt)

    def compute(self, t: float, q: np.ndarray, qd: np.ndarray,
                q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray) -> np.ndarray:
        # The runner validates the answer: float64, finite, shape (n,).
        return self.runner.call(self.params.function, float(t), q, qd, q_d, qd_d, qdd_d,  # type: ignore[attr-defined]
                                expect_shape=(self.n,))

    def close(self) -> None:
        """Stop the worker if this controller started it."""
        if self._owns_runner:
            self.runner.close()

    def __enter__(self) -> "SandboxedController":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
