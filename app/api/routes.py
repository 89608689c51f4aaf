"""The REST routes. Thin: validate the request into a model, call a service, return its result."""

from __future__ import annotations

from typing import Any, Literal, Optional

from fastapi import APIRouter, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import PlainTextResponse
from pydantic import ValidationError

from app.api import catalog
from app.api.errors import ApiError, clean_msg
from app.api.schemas import (ControllerItem, ErrorResponse, Health, JobResults, JobStatus, ModelItem,
                             SimulationRequest, SimulationResponse, SweepAccepted, TrajectoryItem, UrdfImport,
                             UrdfModel)
from app.arms.base import InputError
from app.dynamics.urdf import chain_from_urdf
from app.api.deps import current_principal
from app.api.service import JOB_TOKEN_HEADER, Services
from app.api.uploads import uploaded
from app.course.context import CourseError
from app.jobs.sweep import SweepRequest

__all__ = ["router"]

router = APIRouter(prefix="/api")

_422 = {422: {"model": ErrorResponse, "description": "invalid request; the message names the field"},
        413: {"model": ErrorResponse, "description": "request body over the server's size limit"}}
_404 = {404: {"model": ErrorResponse, "description": "no such job"}}


def _services(request: Request) -> Services:
    return request.app.state.services


@router.get("/health", response_model=Health, tags=["meta"], summary="Liveness, storage and grading",
            responses={503: {"model": Health, "description": "the database does not take writes"}})
def health(request: Request, response: Response) -> dict[str, Any]:
    """``database.writable`` is checked by a real write; ``grading`` says whether student code can be
    confined here (and at which level) or why not. 503 when the database cannot be written."""
    body = _services(request).health()
    course = getattr(request.app.state, "course", None)
    if course is not None:
        body["grading"] = course.context.grading_status()
        body["sign_in"] = course.sign_in.status()
        if not body["grading"]["available"] or not body["sign_in"]["available"]:
            body["status"] = "degraded"
    if not body["database"]["writable"]:
        response.status_code = 503
    return body


@router.get("/models", response_model=list[ModelItem], tags=["catalog"], summary="Plant models")
def list_models() -> list[dict[str, Any]]:
    """Every registered plant: degrees of freedom, coordinates, parameter schema with the book's defaults."""
    return catalog.models()


#: POST /api/models/urdf takes the URDF as JSON, as a multipart file upload or as the raw XML body.
_URDF_BODY = {"requestBody": {"required": True, "content": {
    "application/json": {"schema": UrdfImport.model_json_schema()},
    "multipart/form-data": {"schema": {"type": "object", "required": ["file"],
                                       "properties": {"file": {"type": "string", "format": "binary"}}}},
    "application/xml": {"schema": {"type": "string", "description": "the URDF document itself"}}}}}


async def _urdf_text(request: Request) -> str:
    """The URDF of a request: ``{"urdf": ...}`` (JSON), a multipart ``file`` field, or the body itself."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype == "application/json":
        try:
            return UrdfImport.model_validate_json(await request.body()).urdf
        except ValidationError as exc:
            raise ApiError(422, [(("body", *e["loc"]), clean_msg(e["msg"])) for e in exc.errors()]) from None
    data, _ = await uploaded(request)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ApiError(422, [(("body", "urdf"), "a URDF must be UTF-8 text (XML)")]) from None


@router.post("/models/urdf", response_model=UrdfModel, tags=["catalog"], responses=_422,
             summary="Read a URDF as a serial chain", openapi_extra=_URDF_BODY)
async def import_urdf(request: Request) -> dict[str, Any]:
    """Read the URDF of a serial arm (revolute, continuous, prismatic and fixed joints) into the
    parameters of a ``serial_chain``, with the same joint-space dynamics; put ``model`` into any
    scenario. The URDF comes as JSON ``{"urdf": "<robot ...>"}``, as a multipart file ``file`` or
    as the body itself (``application/xml``). One that is not XML, not a tree or not serial is a 422
    that says why."""
    text = await _urdf_text(request)
    try:
        arm = await run_in_threadpool(chain_from_urdf, text)
    except InputError as exc:
        raise ApiError(422, [(("body", "urdf"), str(exc).removeprefix("urdf: "))]) from None
    return {"name": arm.name, "n": len(arm.joint_names),
            "model": {"name": "serial_chain", "params": arm.params.model_dump(mode="json")},
            "joint_names": arm.joint_names, "link_names": arm.link_names, "base": arm.base.tolist(),
            "limits": arm.limits, "notes": arm.notes}


@router.get("/controllers", response_model=list[ControllerItem], tags=["catalog"], summary="Control laws")
def list_controllers() -> list[dict[str, Any]]:
    """Every registered control law with its parameter schema and defaults."""
    return catalog.controllers()


@router.get("/trajectories", response_model=list[TrajectoryItem], tags=["catalog"], summary="Trajectory types")
def list_trajectories() -> list[dict[str, Any]]:
    """Every desired-trajectory type (the `type` of a scenario's trajectory) with its JSON schema."""
    return catalog.trajectories()


@router.post("/simulations", response_model=SimulationResponse, tags=["simulations"], responses=_422,
             summary="Run one scenario")
async def create_simulation(
    body: SimulationRequest, request: Request,
    points: Optional[int] = Query(None, ge=2, le=1_000_000,
                                  description="decimate the series to this many samples (default 400)"),
    fields: Optional[str] = Query(
        None, examples=["series,metrics"],
        description="only these parts, comma-separated (default: everything): `series` (t, q, qd, qdd, tau, "
                    "q_d, qd_d, error, signals), `metrics`, `frames`, `overlays` (ideal_error, lyapunov), or any "
                    "of those fields by name; status, message, t_stop, servo_rate, points, engine and model are "
                    "always sent. An unknown name is a 422 that lists the allowed ones."),
) -> Response:
    """Simulate a scenario document in a worker process and return the decimated series,
    full-rate metrics, 3-D frames, the ideal error of eq. 10.17 (partitioned laws) and the
    Lyapunov function of eq. 10.47 (PD + gravity), or only the parts named by ``fields``.
    A run that diverges is a normal response with ``status: "diverged"`` and a message
    saying when and why."""
    return await _services(request).simulate(body, points, fields)


@router.post("/sweeps", status_code=202, response_model=SweepAccepted, tags=["sweeps"], responses=_422,
             summary="Start a parameter sweep")
def create_sweep(body: SweepRequest, request: Request) -> dict[str, Any]:
    """Expand ``grid`` (cartesian product of dotted paths) or ``variations`` (deep-merged
    partial documents) over ``base``, validate every run, and queue them as one job."""
    return _services(request).create_sweep(body)


def _job_tokens(request: Request) -> list[str]:
    raw = request.headers.get(JOB_TOKEN_HEADER, "")
    return [t.strip() for t in raw.split(",") if t.strip()][:100]


def _is_instructor(request: Request) -> bool:
    course = getattr(request.app.state, "course", None)
    if course is None:
        return False
    try:
        return current_principal(request).is_instructor
    except CourseError:
        return False


@router.get("/jobs", response_model=list[JobStatus], tags=["jobs"], summary="Recent jobs (yours, or all for the "
            "instructor)")
def list_jobs(request: Request, limit: int = Query(50, ge=1, le=1000)) -> list[dict[str, Any]]:
    """The jobs whose ``job_token`` (from ``POST /api/sweeps``) is sent in the X-Job-Token header (several
    separated by commas), newest first; every job, course grading jobs included, for the instructor."""
    return _services(request).list_jobs(limit, _job_tokens(request), _is_instructor(request))


@router.get("/jobs/{job_id}", response_model=JobStatus, tags=["jobs"], responses=_404, summary="Job progress")
def get_job(job_id: str, request: Request) -> dict[str, Any]:
    return _services(request).job_status(job_id)


@router.get("/jobs/{job_id}/results", response_model=JobResults, tags=["jobs"], summary="Per-run results",
            responses={**_404, 200: {"content": {"text/csv": {"schema": {"type": "string"}}},
                                     "description": "JSON, or CSV with ?format=csv (one row per run)"}})
def get_results(job_id: str, request: Request,
                format: Literal["json", "csv"] = Query("json", description="json or csv")) -> Any:
    svc = _services(request)
    if format == "csv":
        return PlainTextResponse(svc.job_results_csv(job_id), media_type="text/csv",
                                 headers={"Content-Disposition": f'attachment; filename="{job_id}.csv"'})
    return svc.job_results(job_id)


@router.delete("/jobs/{job_id}", response_model=JobStatus, tags=["jobs"],
               responses={**_404, 409: {"model": ErrorResponse, "description": "the job has already ended"},
                          403: {"model": ErrorResponse, "description": "neither the job's token nor the instructor"}},
               summary="Cancel a job (its starter, with X-Job-Token, or the instructor)")
def cancel_job(job_id: str, request: Request) -> dict[str, Any]:
    return _services(request).cancel_job(job_id, _job_tokens(request), _is_instructor(request))
