"""The names LTI 1.3 and its services use: claim URIs, message types, roles, scopes, media types.

Only constants and two small readers of the roles claim; nothing here talks to a platform.
"""

from __future__ import annotations

from typing import Any, Iterable

__all__ = ["LTI_VERSION", "RESOURCE_LINK_REQUEST", "DEEP_LINKING_REQUEST", "DEEP_LINKING_RESPONSE",
           "MESSAGE_TYPES", "CLAIM", "SCOPE_SCORE", "SCORE_MEDIA_TYPE", "CLIENT_ASSERTION_TYPE",
           "INSTRUCTOR_ROLES", "is_instructor", "claim"]

LTI_VERSION = "1.3.0"
RESOURCE_LINK_REQUEST = "LtiResourceLinkRequest"
DEEP_LINKING_REQUEST = "LtiDeepLinkingRequest"
DEEP_LINKING_RESPONSE = "LtiDeepLinkingResponse"
#: The launches the tool accepts.
MESSAGE_TYPES = (RESOURCE_LINK_REQUEST, DEEP_LINKING_REQUEST)

_LTI = "https://purl.imsglobal.org/spec/lti/claim/"
_DL = "https://purl.imsglobal.org/spec/lti-dl/claim/"
_AGS = "https://purl.imsglobal.org/spec/lti-ags/claim/"

#: Short name -> claim URI.
CLAIM = {
    "message_type": _LTI + "message_type",
    "version": _LTI + "version",
    "deployment_id": _LTI + "deployment_id",
    "target_link_uri": _LTI + "target_link_uri",
    "resource_link": _LTI + "resource_link",
    "roles": _LTI + "roles",
    "context": _LTI + "context",
    "custom": _LTI + "custom",
    "lis": _LTI + "lis",
    "deep_linking_settings": _DL + "deep_linking_settings",
    "content_items": _DL + "content_items",
    "data": _DL + "data",
    "msg": _DL + "msg",
    "ags_endpoint": _AGS + "endpoint",
}

#: The Assignment and Grade Services scope that lets the tool post scores.
SCOPE_SCORE = "https://purl.imsglobal.org/spec/lti-ags/scope/score"
#: Media type of a score posted to ``<line item>/scores``.
SCORE_MEDIA_TYPE = "application/vnd.ims.lis.v1.score+json"
#: RFC 7523: the client authenticates with a JWT it signed.
CLIENT_ASSERTION_TYPE = "urn:ietf:params:oauth:client-assertion-type:jwt-bearer"

_MEMBERSHIP = "http://purl.imsglobal.org/vocab/lis/v2/membership"
#: Roles that get the instructor's rights: the context roles Instructor (and its sub-roles, such as
#: TeachingAssistant), Administrator and ContentDeveloper, and the system administrator. The short forms
#: ("Instructor") are deprecated in LTI 1.3 but some platforms still send them.
INSTRUCTOR_ROLES = frozenset({
    f"{_MEMBERSHIP}#Instructor", f"{_MEMBERSHIP}#Administrator", f"{_MEMBERSHIP}#ContentDeveloper",
    "http://purl.imsglobal.org/vocab/lis/v2/system/person#Administrator",
    "Instructor", "Administrator", "ContentDeveloper"})


def is_instructor(roles: Iterable[Any]) -> bool:
    """Whether a roles claim gives the instructor's rights (see :data:`INSTRUCTOR_ROLES`).

    Parameters
    ----------
    roles
        The values of the ``.../claim/roles`` claim (URIs; anything not a string is ignored).
    """
    for role in roles:
        if not isinstance(role, str):
            continue
        if role in INSTRUCTOR_ROLES or role.startswith(f"{_MEMBERSHIP}/Instructor#"):
            return True
    return False


def claim(payload: dict[str, Any], name: str, default: Any = None) -> Any:
    """The value of the claim ``name`` (a key of :data:`CLAIM`) in a decoded id_token, or ``default``."""
    return payload.get(CLAIM[name], default)
