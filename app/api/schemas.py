"""Request and response models of the REST API (they make the OpenAPI schema at /docs)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal, Optional

from pydantic import BaseModel, ConfigDict, Field

from app.dynamics.urdf import MAX_URDF_BYTES
from app.sim.scenario import Scenario

__all__ = ["Health", "ModelItem", "ControllerItem", "TrajectoryItem", "SimulationRequest", "SimulationResponse",
           "SweepAccepted", "UrdfImport", "UrdfModel", "JobStatus", "RunResult", "JobResults", "ErrorResponse", "PROGRAMMING_EXERCISE"]


def _exercise() -> dict[str, Any]:
    path = Path(__file__).resolve().parents[2] / "exercises" / "programming_exercise" / "scenario.json"
    try:
        return json.loads(path.read_text())
    except OSError:  # installed without the exercises folder
        return {"model": {"name": "three_link_arm"},
                "controller": {"name": "computed_torque", "params": {"kp": 100, "kv": 20}},
                "trajectory": {"type": "sinusoid", "offset": [0.3, -0.5, 0.4], "amplitude": [0.5, 0.4, 0.3],
                               "frequency": 0.5},
                "initial_state": {"q": [0, 0, 0], "qd": [0, 0, 0]}, "duration": 5.0, "servo_rate": 1000}


#: The programming exercise's computed-torque run, the example of POST /api/simulations.
PROGRAMMING_EXERCISE = _exercise()


class ErrorResponse(BaseModel):
    """Every error: a readable message naming the field(s), and FastAPI-style details."""

    message: str = Field(examples=["body.duration: Input should be less than or equal to 600"])
    detail: list[dict[str, Any]] = Field(default_factory=list)


class DatabaseHealth(BaseModel):
    backend: str = Field(description="database backend in use (sqlite, postgresql)")
    writable: bool = Field(description="a write to the database succeeded just now")
    reason: Optional[str] = Field(None, description="why not: the path or host and the cause")


class GradingHealth(BaseModel):
    available: bool = Field(description="student code can be run (and so graded) now")
    level: Optional[str] = Field(None, description="confinement in use: bubblewrap, rlimits (or none when "
                                                   "LAB_GRADER_RUNNER=unconfined); null when unavailable")
    required: str = Field(description="the LAB_SANDBOX_LEVEL setting (or unconfined)")
    reason: str = Field(description="one sentence: what runs, or why nothing may")


class FastPathHealth(BaseModel):
    state: Literal["idle", "warming", "ready", "unavailable"] = Field(
        description="the compiled loops: warming (compiling or loading them in the background; simulations and "
                    "gradings run on the plain loop meanwhile, slower but equal to 1e-12), ready, or unavailable")
    models: list[str] = Field(default_factory=list, description="models whose compiled loop is in use")
    seconds: Optional[float] = Field(None, description="how long the warm-up took [s]")


class SignInHealth(BaseModel):
    shared: bool = Field(description="the sign-in limits are counted in a Redis shared by every server process")
    available: bool = Field(description="that store answers (always true for memory://); while it does not, "
                                        "sign-in answers 503")
    reason: str = Field(description="one sentence: where the limits are counted, or why sign-in is refused")


class Health(BaseModel):
    status: Literal["ok", "degraded"] = Field(
        "ok", description="degraded: the database does not take writes (the answer is then a 503), grading "
                          "is unavailable, or the shared store of the sign-in limits does not answer")
    version: str
    database: DatabaseHealth
    grading: Optional[GradingHealth] = None
    sign_in: Optional[SignInHealth] = None
    workers: int = Field(description="simulation worker processes")
    jobs_active: int = Field(description="jobs queued or running in this server")
    fast_path: Optional[FastPathHealth] = None


class ModelItem(BaseModel):
    name: str = Field(examples=["three_link_arm"])
    description: str
    n: Optional[int] = Field(description="degrees of freedom with the default parameters")
    coordinate_names: list[str]
    angular: bool = Field(description="coordinates are angles [rad] (else lengths [m])")
    arm: bool = Field(description="has kinematics: frames are joint positions in 3-D")
    params_schema: dict[str, Any] = Field(description="JSON schema of the parameters, defaults included")
    defaults: dict[str, Any]


class ControllerItem(BaseModel):
    name: str = Field(examples=["computed_torque"])
    description: str
    params_schema: dict[str, Any] = Field(description="JSON schema of the parameters, defaults included")
    defaults: dict[str, Any]
    ideal_error: bool = Field(description="simulations include the ideal error response of eq. 10.17")
    lyapunov: bool = Field(description="simulations include the Lyapunov function of eq. 10.47")


class TrajectoryItem(BaseModel):
    name: str = Field(description="the value of the trajectory's `type` field", examples=["sinusoid"])
    description: str
    params_schema: dict[str, Any] = Field(description="JSON schema of this trajectory type")


class UrdfImport(BaseModel):
    """A URDF document to read as a serial chain."""

    model_config = ConfigDict(extra="forbid")

    urdf: str = Field(min_length=1, max_length=MAX_URDF_BYTES,
                      description=f"the URDF (XML text) of a serial arm, at most {MAX_URDF_BYTES} bytes")


class UrdfModel(BaseModel):
    """A URDF read as a ``serial_chain``: ``model`` goes into a scenario as it is."""

    name: str = Field(description="the robot's name in the URDF")
    n: int = Field(description="number of moving joints")
    model: dict[str, Any] = Field(description='the scenario\'s model: {"name": "serial_chain", "params": ...} '
                                              "(modified DH, Craig eq. 3.6; the task: the tool point's x, y, z, or for a "
                                              "planar arm x, y (and phi) as for the book's arms)")
    joint_names: list[str] = Field(description="the URDF's moving joints, base to tool (joint i is entry i-1)")
    link_names: list[list[str]] = Field(description="for each chain link, the URDF links that make it up")
    base: list[list[float]] = Field(description="frame 0 in the URDF root link's frame (4 x 4): +Y0 is the "
                                                "URDF's up, the origin on joint 1's axis")
    limits: list[dict[str, Optional[float]]] = Field(description="each joint's URDF limits (not enforced)")
    notes: list[str] = Field(description="what the conversion decided (tool point, merged links, what is not modelled)")


class SimulationRequest(Scenario):
    """A scenario document (see GET /api/models, /api/controllers, /api/trajectories) plus ``points``."""

    model_config = ConfigDict(json_schema_extra={"examples": [PROGRAMMING_EXERCISE]})

    points: Optional[int] = Field(None, ge=2, le=1_000_000,
                                  description="decimate the time series to at most this many samples "
                                              "(default 400; metrics are always full rate); "
                                              "overrides the `points` query parameter")


Series = list[list[Optional[float]]]


class ModelInfo(BaseModel):
    name: str
    n: int
    coordinate_names: list[str]
    angular: bool


class Frames(BaseModel):
    """Animation frames, at most 60 per second of simulated time."""

    kind: Literal["arm", "coordinates"] = Field(
        description="arm: positions[k] is the list of [x, y, z] points base..tool; coordinates: positions[k] = q")
    fps: float
    t: list[Optional[float]]
    positions: list[Any]


class IdealError(BaseModel):
    """The error of eq. 10.17, e'' + kv e' + kp e = 0, from the run's initial error, at the series' times."""

    kp: list[float]
    kv: list[float]
    regime: list[Literal["underdamped", "critically_damped", "overdamped"]]
    error: Series


class LyapunovPlane(BaseModel):
    """v(e, e_dot) on a grid of the (e, e_dot) plane, for drawing its level sets (one joint): eq. 10.47, plus the
    potential energy for Exercise 10.15's law without a gravity model."""

    e: list[float] = Field(description="grid of the position error [rad or m]")
    e_dot: list[float] = Field(description="grid of the velocity error [rad/s or m/s]")
    v: list[list[float]] = Field(description="v at each (e_dot row, e column) [J]")


class Lyapunov(BaseModel):
    """v = 1/2 qd^T M qd + 1/2 E^T Kp E (eq. 10.47) and its rate at the series' times, for the regulators with
    a known Lyapunov function: Example 10.6's (vdot = -qd^T Kd qd, eq. 10.48) and the laws of Exercises 10.11
    and 10.12 (vdot from the applied torques), and 10.15's (v plus the potential energy, zero at the rest point)."""

    v: list[Optional[float]]
    vdot: list[Optional[float]]
    plane: Optional[LyapunovPlane] = Field(None, description="one-joint plants: v tabulated over the state plane")
    potential: bool = Field(False, description="v includes the potential energy (a law without a gravity model, "
                                               "Exercise 10.15): zero where the arm rests, not at E = 0")


class SimulationResponse(BaseModel):
    """A run: decimated time series, full-rate metrics, frames for a 3-D view and overlays.

    With ``?fields=`` only the parts named there follow the header (status .. model); the others are
    left out of the answer rather than sent empty."""

    status: Literal["ok", "diverged", "domain_error", "controller_error", "failed"] = Field(
        description="failed = the server could not finish the run (time limit, worker crash)")
    message: str = Field(description="when and why a run stopped early")
    t_stop: Optional[float] = None
    servo_rate: float
    points: int = Field(description="samples in each series")
    engine: Optional[Literal["fast", "hybrid", "plain"]] = Field(
        None, description="which implementation ran: the compiled loop, the compiled plant around the Python "
                          "controller, or the plain reference loop")
    model: Optional[ModelInfo] = None
    t: list[Optional[float]] = Field(default_factory=list)
    q: Series = Field(default_factory=list)
    qd: Series = Field(default_factory=list)
    qdd: Series = Field(default_factory=list)
    tau: Series = Field(default_factory=list)
    q_d: Series = Field(default_factory=list)
    qd_d: Series = Field(default_factory=list)
    error: Series = Field(default_factory=list)
    signals: dict[str, Series] = Field(default_factory=dict)
    metrics: dict[str, Any] = Field(default_factory=dict, description="computed at the full servo rate")
    frames: Optional[Frames] = None
    ideal_error: Optional[IdealError] = None
    lyapunov: Optional[Lyapunov] = None


class SweepAccepted(BaseModel):
    job_id: str
    status: str
    total: int = Field(description="number of runs")
    job_token: str = Field(description="shown only now: send it as X-Job-Token to list (GET /api/jobs) or "
                                       "cancel (DELETE /api/jobs/{id}) this job; the id alone reads its progress")
    status_url: str
    results_url: str


class JobStatus(BaseModel):
    id: str
    kind: str
    status: Literal["queued", "running", "done", "cancelled", "interrupted", "failed"]
    done: int = Field(description="finished runs (any outcome)")
    failed: int = Field(description="runs the server could not finish (time limit, crash, error)")
    total: int
    elapsed_s: float
    remaining_s: Optional[float] = Field(description="estimate from the mean time per finished run; null if unknown")
    created_at: float = Field(description="POSIX time")
    started_at: Optional[float]
    finished_at: Optional[float]
    error: Optional[str]


class RunResult(BaseModel):
    index: int
    params: dict[str, Any] = Field(description="the swept values (dotted path -> value)")
    status: str = Field(description="pending, running, ok, diverged, domain_error, controller_error, failed, cancelled")
    message: str
    t_stop: Optional[float]
    metrics: Optional[dict[str, Any]]


class JobResults(BaseModel):
    job_id: str
    status: str
    total: int
    done: int
    runs: list[RunResult]
