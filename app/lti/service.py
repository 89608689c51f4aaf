"""The LTI 1.3 tool as one object: :class:`LtiService` holds the registry, the keys, the login and launch checks,
deep linking and the score passback worker, built on the course's :class:`~app.course.context.CourseContext`.

``app/api/lti_routes.py`` makes one per app (``app.state.lti``) and starts and stops it with the app; the
routes only translate HTTP to these calls. :meth:`LtiService.start` registers score passback as a hook of
the course (:attr:`CourseContext.on_submission_recorded`), so the course package never imports this one.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Optional, Sequence
from urllib.parse import urlsplit

from sqlalchemy import delete

from app.course.auth import new_token, token_digest
from app.course.catalog import find_exercise
from app.course.context import CourseContext, CourseError, Principal
from app.lti import accounts, deep_linking, passback
from app.lti.claims import DEEP_LINKING_REQUEST, SCOPE_SCORE, claim, is_instructor
from app.lti.keys import ToolKeys
from app.lti.launch import CheckedLaunch, LaunchChecker, LaunchRejected, LoginRedirect, LoginStarter
from app.lti.pages import picker_page
from app.lti.platform_keys import PlatformKeys
from app.lti.registry import PlatformRegistry
from app.store.course_models import AssignmentRow
from app.store.lti_models import LtiDeepLinkRow, LtiPlatformRow

__all__ = ["LtiService", "LaunchOutcome", "DeepLinkAnswer", "DEEP_LINK_LIFETIME_S", "LtiInputError"]

log = logging.getLogger("app.lti")

#: How long the instructor has to pick in the deep-linking picker [s].
DEEP_LINK_LIFETIME_S = 1800.0
#: The scopes the tool asks the platform for (the LMS's registration form has a box for each).
TOOL_SCOPES = ("https://purl.imsglobal.org/spec/lti-ags/scope/lineitem",
               "https://purl.imsglobal.org/spec/lti-ags/scope/result.readonly", SCOPE_SCORE)


class LtiInputError(Exception):
    """A form field of the deep-linking picker that cannot be used; ``field`` names it (a 400 page)."""

    def __init__(self, field: str, reason: str):
        self.field, self.reason = field, reason
        super().__init__(f"{field}: {reason}")


@dataclass(frozen=True)
class LaunchOutcome:
    """What an accepted launch does: open the session ``cookie`` of ``principal``, then either redirect to
    ``location`` (a resource link) or show the deep-linking picker ``picker_html``."""

    principal: Principal
    cookie: str
    location: Optional[str] = None
    picker_html: Optional[str] = None


@dataclass(frozen=True)
class DeepLinkAnswer:
    """The signed deep-linking response and where the browser posts it (form field ``JWT``)."""

    return_url: str
    jwt: str
    items: tuple[dict[str, Any], ...]


class LtiService:
    """The LTI tool of one app (see the module docstring).

    Parameters
    ----------
    ctx
        The course's shared state (database, clock, settings, data folder); read at call time.
    platform_keys
        The cache of the platforms' key sets (default: a new one).
    """

    def __init__(self, ctx: CourseContext, platform_keys: Optional[PlatformKeys] = None):
        self.ctx = ctx
        self.registry = PlatformRegistry(ctx)
        self.platform_keys = platform_keys or PlatformKeys()
        self.login = LoginStarter(ctx, self.registry)
        self.checker = LaunchChecker(ctx, self.registry, self.platform_keys)
        #: The tool's key pair (its file is read, or made, at first use).
        self.keys = ToolKeys(ctx.data_dir(), clock=lambda: ctx.clock())
        self.tokens = passback.TokenClient(self.keys, clock=lambda: ctx.clock())
        self.worker = passback.PassbackWorker(ctx, self.tokens)
        self._hook: Optional[Callable[..., None]] = None

    # -- life cycle --------------------------------------------------------------------------------

    def start(self) -> None:
        """Make the tool's key pair if there is none yet, hear of recorded submissions (score passback) and start
        the passback worker."""
        self.keys.jwks()  # the first start generates the pair, so its JWKS URL can be pasted into the LMS at once
        if self._hook is None:
            self._hook = functools.partial(passback.submission_recorded, self.ctx)
            self.ctx.on_submission_recorded.append(self._hook)
        self.worker.start()

    def stop(self) -> None:
        """Stop the worker (a score being posted finishes first) and unregister the hook."""
        if self._hook is not None and self._hook in self.ctx.on_submission_recorded:
            self.ctx.on_submission_recorded.remove(self._hook)
        self._hook = None
        self.worker.stop()

    # -- what the instructor enters in the LMS ------------------------------------------------------
    @staticmethod
    def tool_config(base_url: str) -> dict[str, Any]:
        """The values to paste into the LMS's registration of the tool (``base_url`` ends with ``/``)."""
        return {"login_url": f"{base_url}lti/login", "launch_url": f"{base_url}lti/launch",
                "redirect_uris": [f"{base_url}lti/launch"], "jwks_url": f"{base_url}lti/jwks",
                "deep_linking_url": f"{base_url}lti/launch", "target_link_uri": base_url,
                "domain": urlsplit(base_url).netloc, "scopes": list(TOOL_SCOPES),
                "messages": ["LtiResourceLinkRequest", DEEP_LINKING_REQUEST],
                "placements": "course navigation or assignment links; deep linking from the editor's "
                              "'add content' (the same launch URL)"}

    def remove_platform(self, platform_id: str) -> None:
        """Remove a registration (404 if unknown) and forget its cached keys and tokens."""
        row = self.registry.remove(platform_id)
        self.platform_keys.forget(row.key_set_url)
        self.tokens.drop(row)

    # -- login and launch -----------------------------------------------------------------------------
    def begin_login(self, params: Mapping[str, str], base_url: str) -> LoginRedirect:
        """The OIDC login's redirect to the platform (:meth:`LoginStarter.start`); :class:`LaunchRejected`."""
        return self.login.start(params, f"{base_url}lti/launch")

    def launch(self, form: Mapping[str, str], cookies: Mapping[str, str], base_url: str) -> LaunchOutcome:
        """Check a launch and act on it: sign the user in, then the target's page or the deep-linking picker.

        Raises
        ------
        LaunchRejected
            A check failed (nothing was written), or a deep-linking request came from someone who is not an
            instructor in the LMS course.
        """
        launch = self.checker.check(form, cookies)
        if launch.message_type == DEEP_LINKING_REQUEST:
            return self._deep_link_request(launch, base_url)
        target = self._target(launch)
        principal, cookie, _ = accounts.sign_in(self.ctx, launch, target)
        kind, target_id = target
        location = f"/exercises/{target_id}" if kind == "exercise" else "/"
        return LaunchOutcome(principal, cookie, location=location)

    def _target(self, launch: CheckedLaunch) -> tuple[Optional[str], Optional[str]]:
        """What a resource link opens: its custom ``exercise`` / ``assignment`` (set by deep linking), else the
        exercise page its target link names; ``(None, None)``: the home page. Unknown ids are ignored."""
        custom = claim(launch.payload, "custom") or {}
        custom = custom if isinstance(custom, dict) else {}
        if isinstance(custom.get("exercise"), str) and self._exercise_exists(custom["exercise"]):
            return "exercise", custom["exercise"]
        if isinstance(custom.get("assignment"), str):
            with self.ctx.db()() as s:
                if s.get(AssignmentRow, custom["assignment"]) is not None:
                    return "assignment", custom["assignment"]
        for uri in (claim(launch.payload, "target_link_uri"), launch.target_link_uri):
            parts = urlsplit(uri).path.strip("/").split("/") if isinstance(uri, str) else []
            if len(parts) == 2 and parts[0] == "exercises" and self._exercise_exists(parts[1]):
                return "exercise", parts[1]
        return None, None

    @staticmethod
    def _exercise_exists(exercise_id: str) -> bool:
        try:
            find_exercise(exercise_id)
        except CourseError:
            return False
        return True

    # -- deep linking ------------------------------------------------------------------------------------
    def _deep_link_request(self, launch: CheckedLaunch, base_url: str) -> LaunchOutcome:
        if not is_instructor(claim(launch.payload, "roles", []) or []):
            raise LaunchRejected("only an instructor of the LMS course can add exercises to it (deep linking)")
        settings = claim(launch.payload, "deep_linking_settings") or {}
        settings = settings if isinstance(settings, dict) else {}
        return_url = settings.get("deep_link_return_url")
        if not isinstance(return_url, str) or urlsplit(return_url).scheme not in ("http", "https"):
            raise LaunchRejected("the deep-linking request has no deep_link_return_url to send the choice back to")
        accept = settings.get("accept_types")
        if isinstance(accept, list) and "ltiResourceLink" not in accept:
            raise LaunchRejected("the platform does not accept LTI resource links here (accept_types)")
        multiple = settings.get("accept_multiple") is not False
        token, now = new_token(), self.ctx.clock()
        principal, cookie, _ = accounts.sign_in(self.ctx, launch, (None, None))
        with self.ctx.db().begin() as s:
            s.add(LtiDeepLinkRow(id=token_digest(token), platform_id=launch.platform.id,
                                 deployment_id=claim(launch.payload, "deployment_id"), return_url=return_url,
                                 data=settings.get("data"), accept_multiple=multiple, created_at=now,
                                 expires_at=now + DEEP_LINK_LIFETIME_S))
        title = settings.get("title") if isinstance(settings.get("title"), str) else None
        html = picker_page(deep_linking.choices(self.ctx), token, "/lti/deep-link", multiple, title)
        return LaunchOutcome(principal, cookie, picker_html=html)

    def deep_link_response(self, token: str, picked: Sequence[str], base_url: str) -> DeepLinkAnswer:
        """Use up a picker's one-time ``token`` and sign the response for the ``picked`` choice keys.

        Raises
        ------
        LaunchRejected
            The token is unknown, used or expired (a 401 page).
        LtiInputError
            A choice that is not on offer, or several where the platform takes one.
        """
        now = self.ctx.clock()
        offered = {c.key: c for c in deep_linking.choices(self.ctx)}
        with self.ctx.db().begin() as s:
            row = s.get(LtiDeepLinkRow, token_digest(token or ""))
            if row is None or row.expires_at <= now:
                raise LaunchRejected("this choice was sent already, or the picker was open longer than "
                                     f"{DEEP_LINK_LIFETIME_S / 60:g} minutes: start again from the LMS")
            unknown = [k for k in picked if k not in offered]
            if unknown:  # (raised inside the transaction: the token stays usable)
                raise LtiInputError("item", f"no such exercise or assignment: {unknown[0]!r}")
            if not row.accept_multiple and len(picked) > 1:
                raise LtiInputError("item", "the platform takes one item here: choose one")
            platform = s.get(LtiPlatformRow, row.platform_id)
            s.execute(delete(LtiDeepLinkRow).where(LtiDeepLinkRow.id == row.id))
        items = tuple(deep_linking.content_item(offered[k], base_url) for k in dict.fromkeys(picked))
        message = f"added {len(items)} item(s) from the Nonlinear Control Lab" if items else "nothing was added"
        signed = deep_linking.response_jwt(self.keys, platform, row.deployment_id, items, data=row.data,
                                           message=message, now=now)
        return DeepLinkAnswer(row.return_url, signed, items)

    # -- passback ------------------------------------------------------------------------------------------
    def passback_rows(self, status: Optional[str] = None, limit: int = 200) -> list[dict[str, Any]]:
        """The passback queue, newest first (:func:`app.lti.passback.passback_rows`)."""
        return passback.passback_rows(self.ctx, status=status, limit=limit)

    def retry_passback(self, row_id: str) -> dict[str, Any]:
        """Try a failed score again now (:func:`app.lti.passback.retry_row`)."""
        return passback.retry_row(self.ctx, row_id)
