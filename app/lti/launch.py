"""OIDC third-party-initiated login and the launch: what ``/lti/login`` and ``/lti/launch`` do.

**Login.** The platform sends ``iss``, ``login_hint``, ``target_link_uri`` and maybe ``lti_message_hint``,
``client_id`` and ``lti_deployment_id``. The tool finds the registration, stores a fresh ``state`` (its
SHA-256) with a fresh ``nonce``, and sends the browser to the platform's authorization endpoint; the state
also goes into a cookie, so the launch must come back in the browser that started the login.

**Launch.** The platform posts ``id_token`` and ``state`` back. :meth:`LaunchChecker.check` accepts the
token only if, in this order: it names a registered issuer; its audience (``aud``; ``azp`` when ``aud``
lists several) is that issuer's client id; its RS256 signature verifies with a key of the platform's JWKS;
it has not expired and was not issued in the future (60 s leeway); its deployment id is registered; it is an
LTI 1.3.0 resource-link or deep-linking request; its nonce was never used; the state is one this server
issued, for that platform, not expired, with that nonce, and the browser's state cookie matches. Every
refusal is a :class:`LaunchRejected` naming the reason, raised before anything is written. Only then are the
state and the nonce used up (one transaction, so two posts of one token cannot both pass).
"""

from __future__ import annotations

import hmac
from dataclasses import dataclass
from typing import Any, Mapping, Optional
from urllib.parse import parse_qsl, urlencode, urlsplit, urlunsplit

import jwt
from sqlalchemy import delete
from sqlalchemy.exc import IntegrityError

from app.course.auth import new_token, token_digest
from app.course.context import CourseContext
from app.lti.claims import CLAIM, LTI_VERSION, MESSAGE_TYPES, claim
from app.lti.keys import ALGORITHM
from app.lti.platform_keys import KeySetError, PlatformKeys
from app.lti.registry import PlatformRegistry
from app.store.lti_models import LtiDeepLinkRow, LtiNonceRow, LtiPlatformRow, LtiStateRow

__all__ = ["LaunchRejected", "LoginRedirect", "CheckedLaunch", "LoginStarter", "LaunchChecker", "state_cookie_name",
           "STATE_LIFETIME_S", "LEEWAY_S"]

#: How long a login may take from ``/lti/login`` to ``/lti/launch`` [s].
STATE_LIFETIME_S = 600.0
#: Clock skew tolerated on ``exp`` and ``iat`` [s].
LEEWAY_S = 60.0
#: A used nonce is kept this long after its token's expiry [s].
_NONCE_MARGIN_S = 3600.0


class LaunchRejected(Exception):
    """A login or launch the tool refuses; ``reason`` is the sentence the 401 page shows.

    Parameters
    ----------
    reason
        What was wrong, in one sentence for the person who clicked the link (and their instructor).
    """

    def __init__(self, reason: str):
        self.reason = reason
        super().__init__(reason)


def state_cookie_name(state: str) -> str:
    """The cookie that binds a login's ``state`` to the browser (one per login, so two tabs do not clash)."""
    return "lab_lti_state_" + token_digest(state)[:16]


@dataclass(frozen=True)
class LoginRedirect:
    """Where ``/lti/login`` sends the browser, and the state cookie it sets."""

    url: str
    state: str
    cookie_name: str
    max_age: int


@dataclass(frozen=True)
class CheckedLaunch:
    """A launch that passed every check (the state and nonce are used up): the registration and the claims."""

    platform: LtiPlatformRow
    payload: dict[str, Any]
    message_type: str
    target_link_uri: Optional[str]


def _with_query(url: str, params: Mapping[str, str]) -> str:
    """``url`` with ``params`` added to its query (those already there are kept)."""
    parts = urlsplit(url)
    query = parse_qsl(parts.query, keep_blank_values=True) + list(params.items())
    return urlunsplit((parts.scheme, parts.netloc, parts.path, urlencode(query), parts.fragment))


def _purge(s: Any, now: float) -> None:
    """Drop expired login states, used nonces past their keeping time and unused deep-linking requests."""
    s.execute(delete(LtiStateRow).where(LtiStateRow.expires_at <= now))
    s.execute(delete(LtiNonceRow).where(LtiNonceRow.expires_at <= now))
    s.execute(delete(LtiDeepLinkRow).where(LtiDeepLinkRow.expires_at <= now))


class LoginStarter:
    """``/lti/login``: find the registration, store a state and a nonce, redirect to the platform.

    Parameters
    ----------
    ctx
        The course's shared state (database, clock).
    registry
        The platform registrations.
    """

    def __init__(self, ctx: CourseContext, registry: PlatformRegistry):
        self.ctx, self.registry = ctx, registry

    def start(self, params: Mapping[str, str], redirect_uri: str) -> LoginRedirect:
        """The redirect to the platform's authorization endpoint for a login request's ``params``.

        Parameters
        ----------
        params
            The login request's query or form fields.
        redirect_uri
            The tool's launch URL (``<base>/lti/launch``), as registered in the platform.

        Raises
        ------
        LaunchRejected
            A required field is missing, or no registration matches.
        """
        iss, hint = params.get("iss") or "", params.get("login_hint") or ""
        if not iss:
            raise LaunchRejected("the login request has no 'iss' (the platform's issuer)")
        if not hint:
            raise LaunchRejected("the login request has no 'login_hint'")
        client_id = params.get("client_id") or None
        deployment = params.get("lti_deployment_id") or None
        rows = self.registry.by_issuer(iss, client_id)
        if deployment is not None:
            rows = [r for r in rows if r.deployment_id == deployment]
        if not rows:
            what = f"issuer {iss!r}" + (f", client_id {client_id!r}" if client_id else "") + (
                f", deployment {deployment!r}" if deployment else "")
            raise LaunchRejected(f"unknown platform: no LTI registration for {what}; the instructor registers it "
                                 "under /api/instructor/lti/platforms")
        if len({r.client_id for r in rows}) > 1:
            raise LaunchRejected(f"issuer {iss!r} has several client ids registered here and the login request "
                                 "names none (client_id)")
        platform = rows[0]
        state, nonce = new_token(), new_token()
        now = self.ctx.clock()
        with self.ctx.db().begin() as s:
            _purge(s, now)
            s.add(LtiStateRow(id=token_digest(state), nonce=nonce, platform_id=platform.id,
                              target_link_uri=params.get("target_link_uri") or None, created_at=now,
                              expires_at=now + STATE_LIFETIME_S))
        query = {"scope": "openid", "response_type": "id_token", "response_mode": "form_post", "prompt": "none",
                 "client_id": platform.client_id, "redirect_uri": redirect_uri, "login_hint": hint,
                 "state": state, "nonce": nonce}
        if params.get("lti_message_hint"):
            query["lti_message_hint"] = params["lti_message_hint"]
        return LoginRedirect(_with_query(platform.auth_login_url, query), state, state_cookie_name(state),
                             int(STATE_LIFETIME_S))


class LaunchChecker:
    """``/lti/launch``: every check of the module docstring, then the state and nonce used up.

    Parameters
    ----------
    ctx
        The course's shared state (database, clock).
    registry
        The platform registrations.
    keys
        The cache of the platforms' key sets.
    """

    def __init__(self, ctx: CourseContext, registry: PlatformRegistry, keys: PlatformKeys):
        self.ctx, self.registry, self.keys = ctx, registry, keys

    def check(self, form: Mapping[str, str], cookies: Mapping[str, str]) -> CheckedLaunch:
        """Check a launch post (``id_token``, ``state``) and the browser's cookies.

        Raises
        ------
        LaunchRejected
            The first check that failed, by name; nothing was written.
        """
        if form.get("error"):
            raise LaunchRejected(f"the platform refused the login: {form.get('error')}"
                                 + (f" ({form['error_description']})" if form.get("error_description") else ""))
        token, state = form.get("id_token") or "", form.get("state") or ""
        if not token:
            raise LaunchRejected("the launch has no id_token")
        if not state:
            raise LaunchRejected("missing state: the launch carries no state from a login started here")
        try:
            header = jwt.get_unverified_header(token)
            unverified = jwt.decode(token, options={"verify_signature": False})
        except jwt.PyJWTError:
            raise LaunchRejected("the id_token is not a well-formed JWT") from None
        iss = unverified.get("iss")
        if not isinstance(iss, str) or not iss:
            raise LaunchRejected("the id_token has no issuer (iss)")
        rows = self.registry.by_issuer(iss)
        if not rows:
            raise LaunchRejected(f"unknown platform: issuer {iss!r} is not registered here")
        client_id = self._client_id(unverified)
        rows = [r for r in rows if r.client_id == client_id]
        if not rows:
            raise LaunchRejected(f"wrong audience: the id_token is for client {client_id!r}, which is not a client_id "
                                 f"registered for issuer {iss!r}")
        deployment = unverified.get(CLAIM["deployment_id"])
        platform = next((r for r in rows if r.deployment_id == deployment), rows[0])
        payload = self._verify(token, header, platform, client_id)
        deployment = claim(payload, "deployment_id")
        platform = next((r for r in rows if r.deployment_id == deployment), None)
        if platform is None:
            raise LaunchRejected(f"unknown deployment: {deployment!r} is not registered for issuer {iss!r} and "
                                 f"client {client_id!r}")
        if claim(payload, "version") != LTI_VERSION:
            raise LaunchRejected(f"unsupported LTI version {claim(payload, 'version')!r} (expected {LTI_VERSION})")
        message_type = claim(payload, "message_type")
        if message_type not in MESSAGE_TYPES:
            raise LaunchRejected(f"unsupported message type {message_type!r} (expected one of "
                                 f"{', '.join(MESSAGE_TYPES)})")
        nonce = payload["nonce"]
        if not isinstance(nonce, str) or not nonce:
            raise LaunchRejected("the id_token has no nonce")
        now = self.ctx.clock()
        digest = token_digest(state)
        with self.ctx.db()() as s:
            if s.get(LtiNonceRow, (iss, nonce[:255])) is not None:
                raise LaunchRejected("replayed launch: this id_token's nonce was used already")
            row = s.get(LtiStateRow, digest)
            row_platform = s.get(LtiPlatformRow, row.platform_id) if row is not None else None
        if row is None or row.expires_at <= now or row_platform is None:
            raise LaunchRejected("unknown or expired state: the login was not started here, took longer than "
                                 f"{STATE_LIFETIME_S / 60:g} minutes, or was used already")
        if (row_platform.issuer, row_platform.client_id) != (iss, client_id):
            raise LaunchRejected("the state belongs to a login with another platform")
        if not hmac.compare_digest(row.nonce.encode(), nonce.encode()):
            raise LaunchRejected("the id_token's nonce is not the one sent with this login")
        sent = cookies.get(state_cookie_name(state)) or ""
        if not sent or not hmac.compare_digest(sent.encode(), state.encode()):
            raise LaunchRejected("the state cookie is missing or does not match: the launch did not come back to the "
                                 "browser that started the login (open the tool in a new window; over plain http "
                                 "browsers drop the cookie on the way back)")
        try:
            with self.ctx.db().begin() as s:
                gone = s.execute(delete(LtiStateRow).where(LtiStateRow.id == digest)).rowcount
                if gone != 1:
                    raise LaunchRejected("replayed launch: this login's state was used already")
                s.add(LtiNonceRow(issuer=iss, nonce=nonce[:255],
                                  expires_at=max(float(payload["exp"]), now) + _NONCE_MARGIN_S))
        except IntegrityError:
            raise LaunchRejected("replayed launch: this id_token's nonce was used already") from None
        return CheckedLaunch(platform, payload, message_type, row.target_link_uri)

    @staticmethod
    def _client_id(unverified: dict[str, Any]) -> str:
        aud, azp = unverified.get("aud"), unverified.get("azp")
        if isinstance(aud, list):
            if len(aud) == 1 and azp is None:
                return str(aud[0])
            if not isinstance(azp, str) or azp not in aud:
                raise LaunchRejected("wrong audience: the id_token has several audiences and no authorized party "
                                     "(azp) among them")
            return azp
        if not isinstance(aud, str) or not aud:
            raise LaunchRejected("wrong audience: the id_token has no audience (aud)")
        if azp is not None and azp != aud:
            raise LaunchRejected(f"wrong audience: the authorized party (azp) {azp!r} is not the audience {aud!r}")
        return aud

    def _verify(self, token: str, header: dict[str, Any], platform: LtiPlatformRow, client_id: str) -> dict[str, Any]:
        if header.get("alg") != ALGORITHM:
            raise LaunchRejected(f"the id_token is signed with {header.get('alg')!r}; LTI 1.3 requires {ALGORITHM}")
        try:
            key = self.keys.key_for(platform.key_set_url, header.get("kid"))
        except KeySetError as exc:
            raise LaunchRejected(f"the signature cannot be checked: {exc}") from None
        try:
            return jwt.decode(token, key.key, algorithms=[ALGORITHM], audience=client_id, issuer=platform.issuer,
                              leeway=LEEWAY_S, options={"require": ["exp", "iat", "iss", "aud", "sub", "nonce"]})
        except jwt.ExpiredSignatureError:
            raise LaunchRejected("the id_token has expired (exp is in the past)") from None
        except jwt.ImmatureSignatureError:
            raise LaunchRejected("the id_token was issued in the future (iat): check the platform's clock") from None
        except jwt.InvalidSignatureError:
            raise LaunchRejected("bad signature: the id_token was not signed by the platform's key") from None
        except jwt.InvalidAudienceError:
            raise LaunchRejected(f"wrong audience: the id_token is not for client {client_id!r}") from None
        except jwt.MissingRequiredClaimError as exc:
            raise LaunchRejected(f"the id_token lacks the {exc.claim!r} claim") from None
        except jwt.InvalidIssuerError:
            raise LaunchRejected("the id_token's issuer does not match the registration") from None
        except jwt.PyJWTError as exc:
            raise LaunchRejected(f"the id_token is not valid: {exc}") from None

