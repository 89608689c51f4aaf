"""LTI 1.3 endpoints: the instructor's platform registrations and passback status, and the tool's launch flow.

Instructor only (``/api/instructor/lti/...``, in the OpenAPI schema): register, list and remove platforms, the
tool's values to paste into the LMS, rotating the tool's key, the score passback queue and retrying a score.

The platform's and the browser's side (``/lti/...``, not in the schema, like the pages): ``GET /lti/jwks``,
``GET|POST /lti/login`` (OIDC third-party-initiated login), ``POST /lti/launch`` (resource-link and
deep-linking launches) and ``POST /lti/deep-link`` (the picker's choice). A refused login or launch is an
HTML 401 page naming the reason, and nothing is written. The work is :class:`app.lti.service.LtiService`'s;
these functions only translate HTTP.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Optional
from urllib.parse import urlsplit

from fastapi import APIRouter, Depends, FastAPI, Path, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

from app.api.auth_routes import set_session_cookies
from app.api.course_schemas import COURSE_ERRORS
from app.api.deps import CourseDep, instructor_principal
from app.course.service import CourseService
from app.lti.launch import LaunchRejected, LoginRedirect, state_cookie_name
from app.lti.pages import autopost_csp, autopost_page, page_csp, problem_page, refusal_page
from app.lti.service import LaunchOutcome, LtiInputError, LtiService

__all__ = ["instructor_router", "tool_router", "install_lti", "PlatformIn"]

instructor_router = APIRouter(prefix="/api/instructor/lti", tags=["lti"],
                              dependencies=[Depends(instructor_principal)], responses=COURSE_ERRORS)
tool_router = APIRouter(prefix="/lti", include_in_schema=False)


def lti_service(request: Request) -> LtiService:
    """The app's LTI tool (made by :func:`install_lti`)."""
    return request.app.state.lti


LtiDep = Annotated[LtiService, Depends(lti_service)]
#: ``lti_passback.status`` (:data:`app.store.lti_models.PASSBACK_STATUSES`).
PassbackStatus = Literal["pending", "sent", "failed", "superseded"]


def _base_url(request: Request) -> str:
    """This server's address as the browser and the platform reach it, ending with ``/`` (uvicorn applies the
    trusted proxies' X-Forwarded-Proto)."""
    return str(request.base_url)


# -- the instructor's side ------------------------------------------------------------------------------------

def _url(value: str, field: str) -> str:
    parts = urlsplit(value)
    if parts.scheme not in ("http", "https") or not parts.netloc:
        raise ValueError(f"not an http(s) URL with a host ({field} is an address such as "
                         "https://lms.example.edu/...)")
    return value


class PlatformIn(BaseModel):
    """An LMS registration of the tool: what the LMS shows after the tool was added to it."""

    model_config = ConfigDict(extra="forbid", str_strip_whitespace=True)

    issuer: str = Field(min_length=1, max_length=255, description="the platform's issuer (`iss` of its tokens)",
                        examples=["https://canvas.instructure.com"])
    client_id: str = Field(min_length=1, max_length=255, description="the client id the platform gave the tool",
                           examples=["10000000000042"])
    deployment_id: str = Field(min_length=1, max_length=255, description="the deployment of the tool",
                               examples=["1:abc"])
    auth_login_url: str = Field(min_length=1, max_length=2000, description="the platform's OIDC authorization "
                                "endpoint", examples=["https://sso.canvaslms.com/api/lti/authorize_redirect"])
    auth_token_url: str = Field(min_length=1, max_length=2000, description="the platform's OAuth 2 token endpoint",
                                examples=["https://sso.canvaslms.com/login/oauth2/token"])
    key_set_url: str = Field(min_length=1, max_length=2000, description="the platform's JSON Web Key Set",
                             examples=["https://sso.canvaslms.com/api/lti/security/jwks"])

    @field_validator("auth_login_url", "auth_token_url", "key_set_url")
    @classmethod
    def _is_url(cls, v: str, info: ValidationInfo) -> str:
        return _url(v, info.field_name)


class PlatformOut(BaseModel):
    id: str
    issuer: str
    client_id: str
    deployment_id: str
    auth_login_url: str
    auth_token_url: str
    key_set_url: str
    created_at: str


@instructor_router.post("/platforms", status_code=201, response_model=PlatformOut,
                        summary="Register an LMS (LTI 1.3 platform)",
                        responses={409: {"description": "this issuer, client id and deployment are registered"}})
def add_platform(body: PlatformIn, lti: LtiDep) -> dict[str, Any]:
    """One registration per deployment of the tool in the LMS."""
    return lti.registry.add(body.model_dump())


@instructor_router.get("/platforms", response_model=list[PlatformOut], summary="The registered LMS platforms")
def list_platforms(lti: LtiDep) -> list[dict[str, Any]]:
    return lti.registry.list()


@instructor_router.delete("/platforms/{platform_id}", status_code=204, summary="Remove an LMS registration")
def remove_platform(platform_id: str, lti: LtiDep) -> Response:
    """Its launches stop working; the students it made keep their submissions."""
    lti.remove_platform(platform_id)
    return Response(status_code=204)


@instructor_router.get("/tool", summary="The tool's values to paste into the LMS")
def tool_config(request: Request, lti: LtiDep) -> dict[str, Any]:
    """Login (OIDC initiation) URL, launch / redirect URL, JWKS URL, deep-linking URL, scopes; the key id."""
    return {**lti.tool_config(_base_url(request)), "key_id": lti.keys.signing_key()[0]}


@instructor_router.post("/keys/rotate", summary="Make a new tool key (the old one stays published a week)")
def rotate_key(lti: LtiDep) -> dict[str, Any]:
    return lti.keys.rotate()


@instructor_router.get("/passback", summary="Score passback to the LMS: every score queued, sent or failed")
def passback(lti: LtiDep, status: Optional[PassbackStatus] = Query(None, description="only this status"),
             limit: int = Query(200, ge=1, le=1000)) -> list[dict[str, Any]]:
    """Newest first: status, tries, last error, next try, the score given."""
    return lti.passback_rows(status, limit)


@instructor_router.post("/passback/{passback_id}/retry", summary="Send a failed score again now")
def retry_passback(lti: LtiDep, passback_id: str = Path(max_length=32)) -> dict[str, Any]:
    """A failed score is queued again with its tries counted from zero (other states are left as they are)."""
    return lti.retry_passback(passback_id)


# -- the platform's and the browser's side --------------------------------------------------------------------

def _page(html: str, status: int, course: CourseService, csp: Optional[str] = None) -> HTMLResponse:
    return HTMLResponse(html, status_code=status, headers={
        "Content-Security-Policy": csp or page_csp(course.settings.frame_ancestors), "Cache-Control": "no-store"})


def _refused(exc: LaunchRejected, course: CourseService) -> HTMLResponse:
    return _page(refusal_page(exc.reason), 401, course)


async def _fields(request: Request) -> dict[str, Any]:
    """The query's fields, then (a POST) the form's: single values, or lists for repeated names."""
    out: dict[str, Any] = dict(request.query_params)
    if request.method == "POST":
        form = await request.form()
        for k in form:
            values = [v for v in form.getlist(k) if isinstance(v, str)]
            out[k] = values if len(values) > 1 else (values[0] if values else "")
        await form.close()
    return out


@tool_router.get("/jwks")
def jwks(lti: LtiDep) -> JSONResponse:
    """The tool's public keys (the current one, and a rotated one for a week)."""
    return JSONResponse(lti.keys.jwks(), headers={"Cache-Control": "public, max-age=3600"})


@tool_router.api_route("/login", methods=["GET", "POST"])
async def login(request: Request, lti: LtiDep, course: CourseDep) -> Response:
    """OIDC third-party-initiated login: to the platform's authorization endpoint with a fresh state and nonce."""
    fields = {k: v for k, v in (await _fields(request)).items() if isinstance(v, str)}
    try:
        go: LoginRedirect = await run_in_threadpool(lti.begin_login, fields, _base_url(request))
    except LaunchRejected as exc:
        return _refused(exc, course)
    resp = RedirectResponse(go.url, status_code=302)
    # The platform posts the launch back cross-site: over https the cookie must be SameSite=None (and Secure);
    # over plain http (a development machine) it has no SameSite attribute, which browsers still send on a
    # cross-site POST shortly after it was set.
    https = request.url.scheme == "https"
    resp.set_cookie(go.cookie_name, go.state, max_age=go.max_age, httponly=True, secure=https,
                    samesite="none" if https else None, path="/lti/")
    return resp


@tool_router.post("/launch")
async def launch(request: Request, lti: LtiDep, course: CourseDep) -> Response:
    """A resource-link launch (signed in, then to the exercise) or a deep-linking one (the picker)."""
    form = {k: v for k, v in (await _fields(request)).items() if isinstance(v, str)}
    try:
        done: LaunchOutcome = await run_in_threadpool(lti.launch, form, request.cookies, _base_url(request))
    except LaunchRejected as exc:
        return _refused(exc, course)
    if done.picker_html is not None:
        resp: Response = _page(done.picker_html, 200, course)
    else:
        resp = RedirectResponse(done.location or "/", status_code=303)
    # LMSs often show the tool in a frame of their page: the session must work there too
    set_session_cookies(request, resp, course, done.principal, done.cookie, framed=True)
    resp.delete_cookie(state_cookie_name(form.get("state", "")), path="/lti/")
    return resp


@tool_router.post("/deep-link")
async def deep_link(request: Request, lti: LtiDep, course: CourseDep) -> Response:
    """The picker's choice: a page that posts the signed LtiDeepLinkingResponse to the platform."""
    fields = await _fields(request)
    picked = fields.get("item", [])
    picked = [p for p in ([picked] if isinstance(picked, str) else picked) if p]
    token = fields.get("token")
    try:
        answer = await run_in_threadpool(lti.deep_link_response, token if isinstance(token, str) else "", picked,
                                         _base_url(request))
    except LaunchRejected as exc:
        return _refused(exc, course)
    except LtiInputError as exc:
        return _page(problem_page("The choice could not be used", f"{exc.field}: {exc.reason}",
                                  "Go back, change the choice and send it again."), 400, course)
    html, nonce = autopost_page(answer.return_url, {"JWT": answer.jwt})
    return _page(html, 200, course, autopost_csp(answer.return_url, nonce, course.settings.frame_ancestors))


def install_lti(app: FastAPI, course: CourseService) -> LtiService:
    """Add the LTI endpoints to the app; the returned service is started and stopped in the app's lifespan
    (after and before the course).

    Parameters
    ----------
    app
        The application.
    course
        Its course service (``install_course``), whose context the tool shares.
    """
    service = LtiService(course.context)
    app.state.lti = service
    app.include_router(instructor_router)
    app.include_router(tool_router)
    return service
