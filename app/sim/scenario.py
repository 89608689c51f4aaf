"""The scenario document: one JSON-serialisable description of a whole run.

The API, the autograder and the command line all share it. The programming
exercise's computed-torque run, as written::

    {"model": {"name": "three_link_arm"},
     "controller": {"name": "computed_torque", "params": {"kp": 100, "kv": 20}},
     "trajectory": {"type": "sinusoid", "offset": [0.3, -0.5, 0.4],
                    "amplitude": [0.5, 0.4, 0.3], "frequency": 0.5},
     "initial_state": {"q": [0, 0, 0], "qd": [0, 0, 0]},
     "duration": 5.0, "servo_rate": 1000}

Validation happens up front and names the field: an unknown model or
controller, parameters the model rejects, vectors whose length does not match
the model's joints, NaN/inf, absurd durations or rates, too many ticks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from app.control import CONTROLLERS
from app.control.base import Controller
from app.dynamics import MODELS, DynamicsError, Model
from app.registry import UnknownName
from app.sim.disturbances import DisturbanceSpec
from app.sim.simulator import SimResult, simulate
from app.sim.trajectories import TrajectorySpec

__all__ = ["Scenario", "ModelSpec", "EstimateSpec", "ControllerSpec", "InitialState", "NoiseSpec",
           "BuiltScenario", "run_scenario", "resolve_engine", "fast_path_supports", "hybrid_supports", "MAX_TICKS",
           "Engine", "tick_count", "tick_limit_message", "auto_engine", "simulate_auto"]

#: Which implementation runs a scenario (the results agree to 1e-12, tests/test_fast_path.py).
Engine = Literal["auto", "fast", "hybrid", "plain"]

#: Upper bound on duration x servo_rate x substeps, so one request cannot hog a worker.
MAX_TICKS = 200_000


def tick_count(scenario: Any) -> float:
    """Integration steps of a run: duration x servo_rate x substeps (of a :class:`Scenario` or the like)."""
    return scenario.duration * scenario.servo_rate * scenario.substeps


def tick_limit_message(ticks: float, limit: int, *, server: bool = False) -> str:
    """Why a run of ``ticks`` integration steps is refused: over ``limit`` (the server's, or this library's)."""
    whose = "the server's limit" if server else "the limit"
    return (f"duration x servo_rate x substeps = {ticks:.0f} integration steps exceeds {whose} of {limit}; "
            "shorten the run or lower the rate")



def _format_errors(exc: ValidationError, prefix: str) -> str:
    parts = []
    for err in exc.errors():
        loc = ".".join(str(x) for x in (prefix, *err["loc"]))
        parts.append(f"{loc}: {err['msg']}")
    return "; ".join(parts)


class _Spec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class ModelSpec(_Spec):
    """The true plant: a registered model name and parameter overrides."""

    name: str = Field(description="registered model name, see GET /api/models", examples=["three_link_arm"])
    params: dict[str, Any] = Field(default_factory=dict, description="parameters overriding the model's defaults")

    @model_validator(mode="after")
    def _known(self) -> "ModelSpec":
        try:
            cls = MODELS.get(self.name)
        except UnknownName as exc:
            raise ValueError(f"model.name: {exc}") from None
        try:
            cls.Params(**self.params)
        except ValidationError as exc:
            raise ValueError(_format_errors(exc, "model.params")) from None
        return self

    def build(self) -> Model:
        return MODELS.get(self.name)(self.params)


class EstimateSpec(_Spec):
    """The controller's model estimate (eq. 10.24): the plant's parameters with these changed.

    Leave it out for a perfect model. For example, a controller that does not
    know about a payload the plant carries: ``{"params": {"payload_mass": 0}}``.
    """

    params: dict[str, Any] = Field(default_factory=dict, description="parameters of the estimate that differ from the plant's")


class ControllerSpec(_Spec):
    name: str = Field(description="registered controller name, see GET /api/controllers", examples=["computed_torque"])
    params: dict[str, Any] = Field(default_factory=dict, description="the controller's parameters (gains ...)")

    @model_validator(mode="after")
    def _known(self) -> "ControllerSpec":
        try:
            cls = CONTROLLERS.get(self.name)
        except UnknownName as exc:
            raise ValueError(f"controller.name: {exc}") from None
        try:
            cls.Params(**self.params)
        except ValidationError as exc:
            raise ValueError(_format_errors(exc, "controller.params")) from None
        return self


class InitialState(_Spec):
    """Initial plant state; q defaults to the desired position at t = 0, qd to zero."""

    q: Optional[list[float]] = Field(None, description="initial joint positions")
    qd: Optional[list[float]] = Field(None, description="initial joint velocities")

    @field_validator("q", "qd")
    @classmethod
    def _finite(cls, v: Optional[list[float]]) -> Optional[list[float]]:
        if v is not None and not all(np.isfinite(v)):
            raise ValueError("must be finite numbers")
        if v is not None and any(abs(x) > 1e6 for x in v):
            raise ValueError("entries must be within +-1e6")
        return v


class NoiseSpec(_Spec):
    """Gaussian sensor noise on the measured q and qd, from a seeded generator."""

    q_std: float | list[float] = Field(0.0, description="standard deviation of position noise per joint [rad or m]")
    qd_std: float | list[float] = Field(0.0, description="standard deviation of velocity noise per joint")
    seed: int = Field(0, ge=0, le=2**63 - 1, description="seed of the noise generator")

    @field_validator("q_std", "qd_std")
    @classmethod
    def _nonneg(cls, v: float | list[float]) -> float | list[float]:
        vals = np.atleast_1d(np.asarray(v, dtype=float))
        if not np.all(np.isfinite(vals)) or np.any(vals < 0) or np.any(vals > 1e3):
            raise ValueError("must be finite, >= 0 and <= 1e3")
        return v


class Scenario(_Spec):
    """A whole simulation run; see the module docstring for an example."""

    model: ModelSpec
    model_estimate: Optional[EstimateSpec] = Field(None, description="controller's model estimate; omitted = exact model")
    controller: ControllerSpec
    trajectory: TrajectorySpec
    initial_state: InitialState = Field(default_factory=InitialState)
    duration: float = Field(5.0, gt=0, le=600, allow_inf_nan=False, description="simulated time [s]")
    servo_rate: float = Field(1000.0, ge=1, le=100_000, allow_inf_nan=False, description="servo (sampling) rate [Hz]")
    substeps: int = Field(1, ge=1, le=100, description="RK4 integration steps per servo tick")
    integrator: Literal["rk4", "scipy"] = Field("rk4", description="fixed-step RK4, or scipy's adaptive solver as a reference")
    computation_delay: bool = Field(False, description="apply each torque one servo tick late")
    disturbance: Optional[DisturbanceSpec] = Field(None, description="disturbance torque at the joints (Fig. 10.8)")
    noise: Optional[NoiseSpec] = Field(None, description="sensor noise")
    stick_velocity: float = Field(1e-3, gt=0, le=1.0, allow_inf_nan=False,
                                  description="Karnopp stick band for Coulomb friction [rad/s or m/s]")
    engine: Engine = Field("auto", description="implementation: 'plain' = the reference NumPy loop, 'fast' = the "
                                               "compiled loop (built-in models and laws only), 'hybrid' = the "
                                               "compiled plant around the Python controller (built-in models, "
                                               "any law); all agree to 1e-12. 'auto' = fast, else hybrid, when "
                                               "already compiled, else plain")

    @model_validator(mode="after")
    def _consistent(self) -> "Scenario":
        plant = MODELS.get(self.model.name)(self.model.params)
        n = plant.n
        ticks = tick_count(self)
        if ticks > MAX_TICKS:
            raise ValueError(tick_limit_message(ticks, MAX_TICKS))
        if self.trajectory.dim != n:
            raise ValueError(f"trajectory: has {self.trajectory.dim} joint(s) but model {self.model.name!r} has {n}")
        if getattr(self.trajectory, "posture", None) is not None:  # a Cartesian path of the model's own chi
            task_dim = int(getattr(plant, "task_dim", n))
            if self.trajectory.task_dim != task_dim:
                raise ValueError(f"trajectory.path: has {self.trajectory.task_dim} component(s) but the task "
                                 f"vector chi of model {self.model.name!r} has {task_dim}")
        for name in ("q", "qd"):
            v = getattr(self.initial_state, name)
            if v is not None and len(v) != n:
                raise ValueError(f"initial_state.{name}: needs {n} value(s) for model {self.model.name!r}, got {len(v)}")
        if self.disturbance is not None and self.disturbance.dim != n:
            raise ValueError(f"disturbance.torque: needs {n} value(s), got {self.disturbance.dim}")
        if self.noise is not None:
            for name in ("q_std", "qd_std"):
                v = getattr(self.noise, name)
                if isinstance(v, list) and len(v) != n:
                    raise ValueError(f"noise.{name}: needs 1 or {n} value(s), got {len(v)}")
        if self.model_estimate is not None:
            try:
                MODELS.get(self.model.name).Params(**(self.model.params | self.model_estimate.params))
            except ValidationError as exc:
                raise ValueError(_format_errors(exc, "model_estimate.params")) from None
        try:
            self.build()
        except (DynamicsError, ValidationError, ValueError) as exc:
            raise ValueError(f"controller.params: {exc}") from None
        return self

    def build(self) -> "BuiltScenario":
        """Instantiate the plant, the estimate, the controller and the initial state."""
        plant = self.model.build()
        overrides = self.model_estimate.params if self.model_estimate is not None else {}
        estimate = plant.with_params(**overrides) if overrides else type(plant)(plant.params)
        controller = CONTROLLERS.get(self.controller.name)(estimate, self.controller.params, 1.0 / self.servo_rate)
        q_d0, _, _ = self.trajectory.evaluate(0.0)
        q0 = np.asarray(self.initial_state.q if self.initial_state.q is not None else q_d0, dtype=float)
        qd0 = np.asarray(self.initial_state.qd if self.initial_state.qd is not None else np.zeros(plant.n), dtype=float)
        return BuiltScenario(plant, estimate, controller, q0, qd0)


@dataclass
class BuiltScenario:
    plant: Model
    estimate: Model
    controller: Controller
    q0: np.ndarray
    qd0: np.ndarray


def _options(scenario: Scenario) -> dict[str, Any]:
    noise = None
    seed = 0
    if scenario.noise is not None:
        noise = (scenario.noise.q_std, scenario.noise.qd_std)
        seed = scenario.noise.seed
    return dict(substeps=scenario.substeps, integrator=scenario.integrator,
                computation_delay=scenario.computation_delay, disturbance=scenario.disturbance,
                noise_std=noise, seed=seed, stick_velocity=scenario.stick_velocity)


def fast_path_supports(scenario: Scenario, built: "BuiltScenario | None" = None,
                       controller: Controller | None = None) -> bool:
    """Whether the compiled loop can run this scenario (False if numba is not installed)."""
    try:
        from app.sim.fast import supports
    except ImportError:
        return False
    built = built if built is not None else scenario.build()
    ctl = controller if controller is not None else built.controller
    return supports(built.plant, ctl, _options(scenario))


def hybrid_supports(scenario: Scenario, built: "BuiltScenario | None" = None) -> bool:
    """Whether the compiled plant (engine "hybrid") can run this scenario with any controller."""
    try:
        from app.sim.fast.hybrid import supports_plant
    except ImportError:
        return False
    built = built if built is not None else scenario.build()
    return supports_plant(built.plant, _options(scenario))


def auto_engine(plant: Model, controller: Controller,
                options: dict[str, Any] | None = None) -> Literal["fast", "hybrid", "plain"]:
    """The fastest engine that can run ``controller`` on ``plant`` now, without waiting for a compilation.

    The compiled loop when it supports the pair and its machine code is ready (compiled in this process or
    held by numba's disk cache, :func:`app.sim.fast.is_ready`); for a controller it does not know (a
    student's, a subclass) on a compiled plant, the compiled plant around the Python controller
    (``"hybrid"``); else the plain loop. All three give the plain loop's run to 1e-12 (tests/test_fast_path.py).
    """
    try:
        from app.sim.fast import is_ready, supports
        from app.sim.fast.hybrid import supports_plant
    except ImportError:  # numba is not installed
        return "plain"
    if supports(plant, controller, options):
        return "fast" if is_ready(plant, load=True) else "plain"
    if supports_plant(plant, options) and is_ready(plant, load=True):
        return "hybrid"
    return "plain"


def _runner(engine: Literal["fast", "hybrid", "plain"]):
    if engine == "fast":
        from app.sim.fast import simulate_fast
        return simulate_fast
    if engine == "hybrid":
        from app.sim.fast.hybrid import simulate_hybrid
        return simulate_hybrid
    return simulate


def simulate_auto(plant: Model, controller: Controller, trajectory: Any, q0: Any, qd0: Any, duration: float,
                  servo_rate: float, **options: Any) -> SimResult:
    """:func:`app.sim.simulator.simulate` on the engine :func:`auto_engine` picks (same arguments, same run).

    For trusted runs outside a :class:`Scenario` (a check's reference runs), so that they are as fast as the
    scenarios' without ever compiling on the caller's path.
    """
    run = _runner(auto_engine(plant, controller, options))
    return run(plant, controller, trajectory, q0, qd0, duration, servo_rate, **options)


def resolve_engine(scenario: Scenario, controller: Controller | None = None, engine: Engine | None = None,
                   built: "BuiltScenario | None" = None) -> Literal["fast", "hybrid", "plain"]:
    """The engine :func:`run_scenario` will use: ``"fast"``, ``"hybrid"`` or ``"plain"``.

    ``engine`` (default: the scenario's ``engine`` field) ``"auto"`` is :func:`auto_engine`: the compiled
    loop when it supports the run *and* is compiled already, the compiled plant with the Python controller
    for a controller the compiled loop does not know, else the plain loop; "auto" never waits for a
    compilation.

    Raises
    ------
    ValueError
        For an unknown engine, or ``"fast"`` on a run the compiled loop does not support.
    """
    engine = scenario.engine if engine is None else engine
    if engine not in ("auto", "fast", "hybrid", "plain"):
        raise ValueError(f"engine must be 'auto', 'fast', 'hybrid' or 'plain', got {engine!r}")
    if engine == "plain":
        return "plain"
    built = built if built is not None else scenario.build()
    ctl = controller if controller is not None else built.controller
    if engine == "hybrid":
        if not hybrid_supports(scenario, built):
            raise ValueError(f"engine='hybrid' does not support model {scenario.model.name!r} with integrator "
                             f"{scenario.integrator!r}; use 'auto' or 'plain'")
        return "hybrid"
    if engine == "fast":
        if not fast_path_supports(scenario, built, ctl):
            raise ValueError(f"engine='fast' does not support model {scenario.model.name!r} with controller "
                             f"{type(ctl).__name__} and integrator {scenario.integrator!r}; use 'auto' or 'plain'")
        return "fast"
    return auto_engine(built.plant, ctl, _options(scenario))


def run_scenario(scenario: Scenario, controller: Controller | None = None,
                 engine: Engine | None = None) -> SimResult:
    """Simulate a validated scenario.

    Parameters
    ----------
    controller
        Optional replacement for the scenario's controller (the autograder
        passes a sandboxed student controller here); it must be built for the
        same servo period.
    engine
        Overrides the scenario's ``engine`` field (default ``"auto"``):
        ``"plain"``: the reference NumPy loop (:func:`app.sim.simulator.simulate`);
        ``"fast"``: the compiled loop (:func:`app.sim.fast.simulate_fast`, same
        result to 1e-12), compiling it first if needed (tens of seconds), an
        error if it does not support this run; ``"hybrid"``: the compiled
        plant with the Python controller
        (:func:`app.sim.fast.hybrid.simulate_hybrid`), likewise; ``"auto"``: fast when supported
        and already compiled, the compiled plant with a Python controller for
        other controllers (see :func:`resolve_engine`), else plain.
    """
    built = scenario.build()
    ctl = controller if controller is not None else built.controller
    run = _runner(resolve_engine(scenario, ctl, engine, built))
    return run(built.plant, ctl, scenario.trajectory, built.q0, built.qd0, scenario.duration,
               scenario.servo_rate, **_options(scenario))
