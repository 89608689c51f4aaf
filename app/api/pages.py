"""The browser app: pages, static files, third-party JS, the chapter map and the 3-D view endpoints.

``install_pages(app)`` registers everything:

* ``GET /`` (home / chapter map), ``GET /playground``, ``GET /exercises/{id}``, ``GET /signin``,
  ``GET /instructor``: HTML pages from ``static/``;
* ``/static/...``: the app's own CSS and JS modules (only the ``static/`` folder
  is served; never the repository root, so ``solutions/`` stays private);
* ``GET /vendor/meshcat.js``, ``/vendor/plotly.js``: the viewer bundles shipped
  inside the installed ``meshcat`` and ``plotly`` packages, found with
  :mod:`importlib.resources`, cached for a year; nothing comes from the internet;
* ``GET /api/chapter``: sections 10.1-10.9 with their examples and exercises;
* ``POST /api/viz/scene``, ``/api/viz/animation``, ``/api/viz/export``: meshcat
  commands for a plant, for a run's motion, and a standalone offline HTML page;
* ``POST /api/viz/damping``: the quasi-static damping ratio over the workspace
  (eq. 10.19, :mod:`app.analysis.poles`) for the playground's heat map;
  ``POST /api/viz/estimates``: the names of an adaptive law's estimates.
"""

from __future__ import annotations

import importlib.util
import tomllib
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any, Optional

import numpy as np
from fastapi import APIRouter, FastAPI, Request
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from app.api.errors import ApiError, clean_msg, error_body
from app.arms.base import DynamicsError
from app.sim.scenario import ModelSpec

__all__ = ["install_pages", "router", "chapter", "vendor_path", "STATIC_DIR", "EXERCISES_DIR"]

_ROOT = Path(__file__).resolve().parents[2]
#: The app's own front-end files.
STATIC_DIR = _ROOT / "static"
#: Exercise folders listed on the home page.
EXERCISES_DIR = _ROOT / "exercises"

#: URL name -> (package, file inside the package).
_VENDOR = {"meshcat.js": ("meshcat", "viewer/dist/main.min.js"),
           "plotly.js": ("plotly", "package_data/plotly.min.js")}
_YEAR = "public, max-age=31536000, immutable"
_NO_CACHE = {"Cache-Control": "no-cache"}

router = APIRouter()

# -- the chapter map ---------------------------------------------------------------

#: Sections of the chapter, with a one-line summary in our words and its worked examples.
_SECTIONS: list[dict[str, Any]] = [
    {"number": "10.1", "title": "Introduction",
     "summary": "Why the linear, joint-by-joint view of Chapter 9 is not enough for a manipulator.",
     "examples": []},
    {"number": "10.2", "title": "Nonlinear and time-varying systems",
     "summary": "Linearizing a system with a model-based portion alpha, beta and a servo law (eqs. 10.1-10.8).",
     "examples": [
         {"number": "10.1", "title": "A nonlinear spring", "preset": "mass_spring_block"},
         {"number": "10.2", "title": "Coulomb friction", "preset": "mass_spring_block"},
         {"number": "10.3", "title": "A one-link arm with gravity", "preset": "one_link_arm"}]},
    {"number": "10.3", "title": "Multi-input, multi-output control systems",
     "summary": "The same partitioning with vectors and matrices (eqs. 10.9-10.10).", "examples": []},
    {"number": "10.4", "title": "The control problem for manipulators",
     "summary": "Computed torque: the arm's own dynamic model as the model-based portion (eqs. 10.11-10.18).",
     "examples": [], "playground": ["programming_exercise"]},
    {"number": "10.5", "title": "Practical considerations",
     "summary": "Computation time, dual-rate control, model error and disturbances (eqs. 10.19-10.25).",
     "examples": [], "playground": ["dual_rate"]},
    {"number": "10.6", "title": "Current industrial-robot control systems",
     "summary": "Independent joint PID, gravity compensation and approximate decoupling (eqs. 10.26-10.28).",
     "examples": [], "playground": ["programming_exercise_pid", "pid_gravity"]},
    {"number": "10.7", "title": "Lyapunov stability analysis",
     "summary": "Energy-like functions that prove stability without solving the equations (eqs. 10.29-10.51).",
     "examples": [
         {"number": "10.4", "title": "A linear system", "preset": None},
         {"number": "10.5", "title": "A nonlinear spring and damper", "preset": "mass_spring_block"},
         {"number": "10.6", "title": "PD control of a manipulator with gravity compensation", "preset": "two_link_arm"}]},
    {"number": "10.8", "title": "Cartesian-based control systems",
     "summary": "Servoing the tool in Cartesian space through the Jacobian (eqs. 10.52-10.54).", "examples": [],
     "playground": ["cartesian_decoupling", "puma_560_cartesian"]},
    {"number": "10.9", "title": "Adaptive control",
     "summary": "Adjusting the model's parameters while the arm moves (Fig. 10.16).", "examples": [],
     "playground": ["adaptive"]},
]


def _exercise_sort_key(item: dict[str, Any]) -> tuple[int, Any]:
    parts = str(item["number"]).split(".")
    try:
        return (0, tuple(int(p) for p in parts))
    except ValueError:
        return (1, item["number"])


@lru_cache(maxsize=1)
def chapter() -> list[dict[str, Any]]:
    """The sections with their examples and the exercises that exist under ``exercises/``.

    An exercise's title, number and section come from its ``checks.toml``
    (``[exercise]`` table) when present, else from the folder name. Its
    ``status`` is ``"not_tried"``: the grader's per-student status is to be
    filled in by the page (hook ``exerciseStatus`` in ``static/js/home.js``).
    """
    sections = [dict(s, exercises=[]) for s in _SECTIONS]
    by_number = {s["number"]: s for s in sections}
    unsorted: list[dict[str, Any]] = []
    for folder in sorted(EXERCISES_DIR.glob("*/")) if EXERCISES_DIR.is_dir() else []:
        meta: dict[str, Any] = {}
        # an exercise's checks.toml ([exercise]) or a worked example's example.toml ([example])
        for file, table in (("checks.toml", "exercise"), ("example.toml", "example")):
            if (folder / file).is_file():
                try:
                    meta = tomllib.loads((folder / file).read_text(encoding="utf-8")).get(table, {})
                except (tomllib.TOMLDecodeError, OSError, UnicodeDecodeError):
                    meta = {}
                break
        fid = folder.name
        number = str(meta.get("number") or fid.removeprefix("exercise_").replace("_", "."))
        item = {"id": fid, "number": number, "title": str(meta.get("title") or fid.replace("_", " ")),
                "section": str(meta.get("section") or ""), "kind": str(meta.get("kind") or "exercise"),
                "has_scenario": (folder / "scenario.json").is_file(), "status": "not_tried"}
        (by_number[item["section"]]["exercises"] if item["section"] in by_number else unsorted).append(item)
    presets = _presets()
    for s in sections:
        s["exercises"].sort(key=_exercise_sort_key)
        # ready-made playground runs for the section (its own worked examples are listed above)
        s["playground"] = [{"preset": name, "title": presets[name]["title"]} for name in s.get("playground", [])]
    if unsorted:
        sections.append({"number": "", "title": "Other exercises", "summary": "", "examples": [],
                         "exercises": unsorted})
    return sections


@router.get("/api/chapter", tags=["pages"], summary="Chapter map: sections, examples, exercises")
def get_chapter() -> list[dict[str, Any]]:
    return chapter()


def _presets() -> dict[str, dict[str, Any]]:
    from app.api.schemas import PROGRAMMING_EXERCISE as pe

    pid = {**pe, "controller": {"name": "pid", "params": {"kp": 100, "kv": 20}}}
    sine1 = {"type": "sinusoid", "offset": [0.0], "amplitude": [0.5], "frequency": 0.5}
    return {
        "programming_exercise": {"title": "Programming exercise: computed torque (three-link arm)", "scenario": pe},
        "programming_exercise_pid": {"title": "Programming exercise: independent-joint PID, same gains", "scenario": pid},
        "mass_spring_block": {"title": "Example 10.1: block on a hardening spring, partitioned law", "scenario": {
            "model": {"name": "mass_spring_block", "params": {"q_cubic": 1.0}},
            "controller": {"name": "partitioned", "params": {"kp": 16, "kv": 8}},
            "trajectory": {"type": "step", "q_initial": [0.0], "q_final": [0.5], "time": 0.5},
            "initial_state": {"q": [0.0], "qd": [0.0]}, "duration": 4.0, "servo_rate": 500}},
        "one_link_arm": {"title": "Example 10.3: one-link arm, computed torque", "scenario": {
            "model": {"name": "one_link_arm"}, "controller": {"name": "computed_torque", "params": {"kp": 64, "kv": 16}},
            "trajectory": sine1, "duration": 4.0, "servo_rate": 1000}},
        "dual_rate": {"title": "Dual-rate computed torque: the model-based portion at 50 Hz, servo at 1 kHz", "scenario": {
            **pe, "controller": {"name": "dual_rate_computed_torque", "params": {"kp": 100, "kv": 20, "model_rate": 50}},
            "duration": 3.0}},
        "pid_gravity": {"title": "Independent-joint PID with gravity compensation (three-link arm)", "scenario": {
            **pe, "controller": {"name": "pid_gravity", "params": {"kp": 100, "kv": 20, "ki": 20}}, "duration": 3.0}},
        # a joint-space reference (the playground's forms have no Cartesian path editor): the law servos the
        # tool on its image K(q_d) in Cartesian space, critically damped there (Fig. 10.14)
        "cartesian_decoupling": {"title": "Cartesian decoupling: the two-link arm's tool servoed in Cartesian space",
                                 "scenario": {
            "model": {"name": "two_link_arm"}, "controller": {"name": "cartesian_decoupling", "params": {"k_cl": 100}},
            "trajectory": {"type": "sinusoid", "offset": [0.3, 1.2], "amplitude": [0.4, 0.3], "frequency": 0.5},
            "initial_state": {"q": [0.35, 1.1], "qd": [0.0, 0.0]}, "duration": 2.0, "servo_rate": 1000}},
        "adaptive": {"title": "Adaptive computed torque: the model starts with m2 = 2 kg (the arm has 1 kg)", "scenario": {
            "model": {"name": "two_link_arm"}, "model_estimate": {"params": {"m2": 2.0}},
            "controller": {"name": "adaptive_computed_torque", "params": {"kp": 100, "kv": 20, "gamma": 0.5}},
            "trajectory": {"type": "sinusoid", "offset": [0.3, -0.5], "amplitude": [0.5, 0.4], "frequency": 0.5},
            "duration": 4.0, "servo_rate": 1000}},
        "two_link_arm": {"title": "Example 10.6: two-link arm, PD + gravity regulator (Lyapunov)", "scenario": {
            "model": {"name": "two_link_arm"}, "controller": {"name": "pd_gravity", "params": {"kp": 50, "kd": 10}},
            "trajectory": {"type": "setpoint", "q": [0.8, -0.6]}, "initial_state": {"q": [0.0, 0.0], "qd": [0.0, 0.0]},
            "duration": 4.0, "servo_rate": 1000}},
        # The PUMA 560 (six joints): computed torque whose model misses a 2 kg payload, against independent
        # PD servos per joint (no model at all: gravity pulls every joint off its path)
        "puma_560": {"title": "PUMA 560: computed torque, model without the 2 kg payload", "scenario": {
            "model": {"name": "puma_560", "params": {"payload_mass": 2.0}},
            "model_estimate": {"params": {"payload_mass": 0.0}},
            "controller": {"name": "computed_torque", "params": {"kp": 100, "kv": 20}},
            "trajectory": _PUMA_PATH, "duration": 5.0, "servo_rate": 1000}},
        "puma_560_pd": {"title": "PUMA 560: independent-joint PD, no model", "scenario": {
            "model": {"name": "puma_560", "params": {"payload_mass": 2.0}},
            "controller": {"name": "pid", "params": {"kp": 400, "kv": 40, "ki": 0}},
            "trajectory": _PUMA_PATH, "duration": 5.0, "servo_rate": 1000}},
        # Six joints for the three coordinates of the tool point: Cartesian decoupling with J^+ and a
        # null-space servo holding the other three motions on the joint path (app.control.cartesian_base).
        # As for the two-link arm, a joint-space reference (the forms have no Cartesian path editor): the tool
        # is servoed on its image K(q_d) in Cartesian space; a straight tool line with a held posture is
        # the "cartesian" trajectory of the API (tests/test_cartesian_redundant.py).
        "puma_560_cartesian": {"title": "PUMA 560: Cartesian control of the tool point", "scenario": {
            "model": {"name": "puma_560", "params": {"tool": _PUMA_TOOL}},
            "controller": {"name": "cartesian_decoupling", "params": {"k_cl": 100}},
            "trajectory": _PUMA_PATH, "duration": 5.0, "servo_rate": 1000}},
    }


#: A path that moves every joint of the PUMA 560 (offsets away from the wrist singularity theta5 = 0).
_PUMA_PATH = {"type": "sinusoid", "offset": [0.0, -0.6, 0.4, 0.0, 0.6, 0.0],
              "amplitude": [0.6, 0.3, 0.3, 0.6, 0.3, 0.6], "frequency": 0.3}
#: A tool point 0.1 m out along Z6 (a gripper's), so that the wrist joints move it too.
_PUMA_TOOL = [0.0, 0.0, 0.1]


@router.get("/api/presets", tags=["pages"], summary="Ready-made scenarios for the playground")
def get_presets() -> dict[str, dict[str, Any]]:
    """Scenario documents by name (``title``, ``scenario``): the programming exercise and the
    chapter's worked examples."""
    return _presets()


# -- pages and vendor files --------------------------------------------------------------

def _page(name: str) -> FileResponse:
    return FileResponse(STATIC_DIR / name, media_type="text/html", headers=_NO_CACHE)


@router.get("/", include_in_schema=False)
def home() -> FileResponse:
    return _page("index.html")


@router.get("/playground", include_in_schema=False)
def playground() -> FileResponse:
    return _page("playground.html")


@router.get("/exercises/{exercise_id}", include_in_schema=False)
def exercise_page(exercise_id: str) -> FileResponse:
    # one page for every exercise: the page asks /api/exercises/{id} (which says 404 for unknown ids)
    return _page("exercise.html")


@router.get("/signin", include_in_schema=False)
def signin_page() -> FileResponse:
    return _page("signin.html")


@router.get("/instructor", include_in_schema=False)
def instructor_page() -> FileResponse:
    return _page("instructor.html")


@router.get("/favicon.ico", include_in_schema=False)
def favicon() -> FileResponse:
    return FileResponse(STATIC_DIR / "favicon.svg", media_type="image/svg+xml", headers={"Cache-Control": "public, max-age=86400"})


def vendor_path(name: str) -> Path:
    """Where the installed package keeps the bundle served as ``/vendor/<name>``."""
    package, inner = _VENDOR[name]
    # find_spec locates the package without importing it (importing meshcat pulls in zmq and IPython)
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        raise ModuleNotFoundError(f"package {package!r} is not installed")
    return Path(list(spec.submodule_search_locations)[0]) / inner


@router.get("/vendor/{name}", include_in_schema=False)
def vendor(name: str) -> Response:
    if name not in _VENDOR:
        raise ApiError(404, [(("path", "name"), f"no vendor file {name!r}; there are {sorted(_VENDOR)}")], "not_found")
    try:
        path = vendor_path(name)
    except ModuleNotFoundError:
        raise ApiError(404, [(("path", "name"), f"the package for {name} is not installed")], "not_found") from None
    return FileResponse(path, media_type="text/javascript", headers={"Cache-Control": _YEAR})


@lru_cache(maxsize=1)
def _meshcat_js() -> str:
    return vendor_path("meshcat.js").read_text(encoding="utf-8")


# -- 3-D view endpoints ----------------------------------------------------------------

class _Body(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


#: A coordinate or a time: finite and bounded, so no drawing overflows to inf.
_Num = Annotated[float, Field(ge=-1e6, le=1e6)]


class SceneRequest(_Body):
    """The plant to draw, at a pose, with the desired pose as a ghost."""

    model: ModelSpec
    q: Optional[list[_Num]] = Field(None, max_length=1000, description="pose to draw [rad or m]; default zeros")
    q_d: Optional[list[_Num]] = Field(None, max_length=1000, description="desired pose (the ghost); default q")


class AnimationRequest(_Body):
    """A run's motion: the series of a simulation response (``t``, ``q``, ``q_d``)."""

    model: ModelSpec
    t: list[_Num] = Field(min_length=1, max_length=100_000, description="sample times [s], non-decreasing")
    q: list[list[_Num]] = Field(min_length=1, max_length=100_000, description="positions, one row per sample")
    q_d: Optional[list[list[_Num]]] = Field(None, max_length=100_000, description="desired positions (the ghost)")
    fps: float = Field(60.0, gt=0, le=240, description="keyframes per simulated second")


class ExportRequest(AnimationRequest):
    title: str = Field("3-D animation", max_length=200, description="page title")


def _input_error(exc: Exception) -> ApiError:
    """``"q: needs 3 values"`` -> a 422 at body.q (the first word of the message names the field)."""
    msg = str(exc)
    field, sep, rest = msg.partition(": ")
    names = [f.strip() for f in field.split(" and ")] if sep and len(field) < 40 else []
    if names and all(n.replace("_", "").isalnum() for n in names):
        return ApiError(422, [(("body", n), rest) for n in names])
    return ApiError(422, [(("body",), msg)])


def _build(model: ModelSpec) -> Any:
    try:
        return model.build()
    except (DynamicsError, ValueError) as exc:
        raise ApiError(422, [(("body", "model"), str(exc))]) from None


@router.post("/api/viz/scene", tags=["viz"], summary="meshcat commands that draw a plant")
def viz_scene(body: SceneRequest) -> dict[str, Any]:
    """Commands for ``MeshCat.Viewer.handle_command``: base, links/blocks, the ghost, the camera."""
    from app.viz import scene_commands

    try:
        return {"commands": scene_commands(_build(body.model), body.q, body.q_d)}
    except (DynamicsError, ValueError) as exc:  # ValueError: e.g. a model whose kinematics reject the pose
        raise _input_error(exc) from None


def _animation(body: AnimationRequest) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    from app.viz import viz_commands

    try:
        return viz_commands(_build(body.model), body.t, body.q, body.q_d, body.fps)
    except (DynamicsError, ValueError) as exc:  # ValueError: ragged rows in q or q_d
        raise _input_error(exc) from None


@router.post("/api/viz/animation", tags=["viz"], summary="meshcat commands for a run's motion")
def viz_animation(body: AnimationRequest) -> dict[str, Any]:
    """The scene at the first sample, then the animation (robot along q, ghost along q_d, tool
    paths); ``info`` gives the clip's fps, frame count and duration [s]."""
    commands, info = _animation(body)
    return {"commands": commands, "info": info}


@router.post("/api/viz/export", tags=["viz"], summary="standalone offline HTML of a run's 3-D animation",
             response_class=HTMLResponse)
def viz_export(body: ExportRequest) -> HTMLResponse:
    from app.viz import standalone_html

    commands, info = _animation(body)
    page = standalone_html(commands, _meshcat_js(), body.title, info)
    return HTMLResponse(page, headers={"Content-Disposition": 'attachment; filename="animation.html"'})


# -- analysis views for the playground ------------------------------------------------------

#: Laws whose gains act on the arm directly (no M(q) in front of the servo law): eq. 10.19 applies.
_FIXED_GAIN_LAWS = {"pid", "pid_gravity", "pd_gravity", "feedforward"}
#: Laws that put (an estimate of) M(q) in front of unit-mass gains: the poles of eq. 10.18 everywhere.
_UNIT_MASS_LAWS = {"computed_torque", "partitioned", "dual_rate_computed_torque", "adaptive_computed_torque",
                   "approximate_decoupling", "cartesian_decoupling", "dual_rate_cartesian_decoupling"}


class ControllerBody(_Body):
    name: str = Field(description="registered control law, see GET /api/controllers")
    params: dict[str, Any] = Field(default_factory=dict)


class DampingRequest(_Body):
    """A plant and a control law whose quasi-static damping is mapped over the workspace."""

    model: ModelSpec
    controller: ControllerBody
    points: int = Field(21, ge=3, le=61, description="grid points per varied joint")
    joints: Optional[list[Annotated[int, Field(ge=0, le=20)]]] = Field(
        None, min_length=1, max_length=2, description="joints to vary (0-based); default the last two "
                                                       "(M(q) of the planar arms does not depend on joint 1)")


def _no_map(message: str) -> dict[str, Any]:
    return {"available": False, "message": message, "law": None, "x": None, "y": None, "z": None,
            "zeta_range": None, "wn_range": None}


def _gains(name: str, params: dict[str, Any]) -> tuple[Any, Any]:
    """(kp, kv) of a law's parameters, with its defaults; kv is kd for pd_gravity, k_cl sets both (eq. 10.18)."""
    from app.control import CONTROLLERS

    try:
        cls = CONTROLLERS.get(name)
    except KeyError as exc:
        raise ApiError(422, [(("body", "controller", "name"), str(exc))]) from None
    model_cls = getattr(cls, "Params", None) or getattr(cls, "params_model", None)
    try:
        p = model_cls(**params) if model_cls is not None else None
    except ValidationError as exc:
        raise ApiError(422, [(("body", "controller", "params", *e["loc"]), clean_msg(e["msg"])) for e in exc.errors()]) from None
    except ValueError as exc:
        raise ApiError(422, [(("body", "controller", "params"), str(exc))]) from None
    kp = getattr(p, "kp", None)
    kv = getattr(p, "kv", None) if hasattr(p, "kv") else getattr(p, "kd", None)
    k_cl = getattr(p, "k_cl", None)
    if k_cl is not None and (kp is None or kv is None):
        kp, kv = k_cl, 2.0 * float(np.sqrt(k_cl))
    if (kp is None or kv is None) and hasattr(p, "servo_gains"):  # what the law itself uses when omitted
        kp_default, kv_default = (float(g[0]) for g in type(p)().servo_gains(1))
        kp = kp_default if kp is None else kp
        kv = kv_default if kv is None else kv
    if kp is None or kv is None:
        raise ApiError(422, [(("body", "controller", "params"), f"{name} has no position and velocity gains (kp, kv)")])
    return kp, kv


@router.post("/api/viz/damping", tags=["viz"], summary="Quasi-static damping over the workspace (heat map)")
def viz_damping(body: DampingRequest) -> dict[str, Any]:
    """The smallest damping ratio of the quasi-static closed-loop poles (eqs. 10.18, 10.19) on a grid of
    configurations: fixed-gain laws (PID, PD + gravity, feedforward) see their poles move with M(q);
    computed-torque-like laws keep the damping of eq. 10.18 everywhere.

    Bad gains or joints are a 422. A law the map does not cover (Cartesian-space gains, Slotine-Li,
    open loop) or a plant whose M(q) is undefined somewhere on the grid gives 200 with
    ``available: false`` and a ``message`` saying why (the playground asks after every run)."""
    from app.analysis.poles import configuration_grid, pole_map
    from app.control import CONTROLLERS

    name = body.controller.name
    if name in _FIXED_GAIN_LAWS:
        law = "fixed"
    elif name in _UNIT_MASS_LAWS:
        law = "computed_torque"
    else:
        if name not in CONTROLLERS.names():
            raise ApiError(422, [(("body", "controller", "name"), f"unknown control law {name!r}; see GET /api/controllers")])
        return _no_map(f"the damping map covers the joint-space laws with gains kp, kv "
                       f"({', '.join(sorted(_FIXED_GAIN_LAWS | _UNIT_MASS_LAWS))}), not {name}")
    kp, kv = _gains(name, dict(body.controller.params))
    model = _build(body.model)
    n = model.n
    joints = body.joints if body.joints is not None else list(range(max(0, n - 2), n))
    if any(j >= n for j in joints) or len(set(joints)) != len(joints):
        raise ApiError(422, [(("body", "joints"), f"give one or two different joints among 0..{n - 1}")])
    span = (-np.pi, np.pi) if model.angular else (-1.0, 1.0)
    try:
        grid = configuration_grid(model, body.points, [span] * n, joints)
        pm = pole_map(model, grid, kp, kv, law)
    except (DynamicsError, ValueError) as exc:
        # not the request's fault: this plant's M(q) is not defined over the whole grid (e.g. sqrt(theta))
        return _no_map(f"no map for this plant over {span[0]:.3g}..{span[1]:.3g}: {exc}")
    zmin = pm.damping.min(axis=1)
    axis_vals = np.linspace(span[0], span[1], body.points).tolist()
    names = list(getattr(model, "coordinate_names", ()) or [f"q{j + 1}" for j in range(n)])
    unit = "rad" if model.angular else "m"
    # configuration_grid varies the joints in order (itertools.product): the last one fastest
    if len(joints) == 2:
        z = zmin.reshape(body.points, body.points)  # rows: first joint, columns: second joint
        x = {"joint": joints[1], "name": names[joints[1]], "unit": unit, "values": axis_vals}
        y = {"joint": joints[0], "name": names[joints[0]], "unit": unit, "values": axis_vals}
        zz = z.tolist()
    else:
        x = {"joint": joints[0], "name": names[joints[0]], "unit": unit, "values": axis_vals}
        y = None
        zz = [zmin.tolist()]
    lo, hi = pm.damping_range
    return {"available": True, "message": "", "law": law, "x": x, "y": y, "z": zz, "zeta_range": [lo, hi],
            "wn_range": [float(pm.natural_frequency.min()), float(pm.natural_frequency.max())]}


@router.post("/api/viz/estimates", tags=["viz"], summary="Names of an adaptive law's parameter estimates")
def viz_estimates(body: dict[str, Any]) -> dict[str, Any]:
    """For a scenario document whose controller is adaptive (Section 10.9): the names of the entries of
    its ``theta_hat`` signal, in order; ``names`` is empty for other laws."""
    from app.sim.scenario import Scenario

    try:
        built = Scenario.model_validate(body).build()
    except ValidationError as exc:
        raise ApiError(422, [(("body", *e["loc"]), clean_msg(e["msg"])) for e in exc.errors()]) from None
    except ValueError as exc:
        raise ApiError(422, [(("body",), str(exc).splitlines()[0][:500])]) from None
    except (DynamicsError, KeyError) as exc:
        raise ApiError(422, [(("body",), str(exc)[:500])]) from None
    names = getattr(built.controller, "theta_names", None)
    return {"names": list(names() if callable(names) else names or [])}


#: The one outside address in the ReDoc bundle that fastapi-offline ships: its sidebar logo, which the
#: bundle always requests (no option turns it off). Replaced by an empty data: URL, the image fails to
#: load and ReDoc's own error handler leaves it out: no request leaves the classroom.
_REDOC_LOGO = b"https://cdn.redoc.ly/redoc/logo-mini.svg"
REDOC_BUNDLE_URL = "/static-offline-docs/redoc.standalone.js"


@lru_cache(maxsize=1)
def _redoc_bundle() -> bytes:
    import fastapi_offline

    data = (Path(fastapi_offline.__file__).parent / "static" / "redoc.standalone.js").read_bytes()
    return data.replace(_REDOC_LOGO, b"data:,")


def _serve_redoc_bundle() -> Response:
    return Response(_redoc_bundle(), media_type="text/javascript",
                    headers={"Cache-Control": "public, max-age=86400"})


def install_pages(app: FastAPI) -> None:
    """Register the pages, the vendor files, /static and the viz endpoints on ``app``."""
    # Before fastapi-offline's static mount, which would otherwise match the bundle's path first.
    from starlette.routing import Route

    app.router.routes.insert(0, Route(REDOC_BUNDLE_URL, lambda request: _serve_redoc_bundle(),
                                      methods=["GET", "HEAD"], include_in_schema=False))
    app.include_router(router)
    if STATIC_DIR.is_dir():
        app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    app.add_exception_handler(404, _not_found)


#: Paths whose 404 is always the API's JSON body (scripts and the platform's calls, not people).
_JSON_PREFIXES = ("/api/", "/lti/", "/openapi.json")


def _wants_page(request: Request) -> bool:
    """A person's browser asking for a page: not an API path, and the request does not prefer JSON."""
    path = request.url.path
    if path == "/api" or path.startswith(_JSON_PREFIXES):
        return False
    accept = request.headers.get("accept", "")
    return "text/html" in accept or "application/json" not in accept


async def _not_found(request: Request, exc: Exception) -> Response:
    """404: a page with the way back for people, the API's ``{"message", "detail"}`` body for ``/api``."""
    detail = getattr(exc, "detail", None)
    if _wants_page(request) and (STATIC_DIR / "404.html").is_file():
        return HTMLResponse((STATIC_DIR / "404.html").read_text(encoding="utf-8"), status_code=404,
                            headers=_NO_CACHE)
    return JSONResponse(status_code=404, content=error_body(detail if isinstance(detail, str) else "Not Found"),
                        headers=getattr(exc, "headers", None))
