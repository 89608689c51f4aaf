"""ORM tables of the LTI 1.3 tool (``app/lti``): platforms, login states, used nonces, LMS users, launch
contexts, the students who launched them, pending deep-linking choices and the score passback queue.

They share :class:`app.store.models.Base` (one :class:`app.store.Store` creates them with the others, in the
same PostgreSQL schema); migration ``0002_lti`` creates them. Times are POSIX seconds (floats), as in the
other tables. Login states and deep-linking tokens are stored as SHA-256 digests of the random value the
browser holds; the tool's private key is not here (it is a file in the data folder, ``app/lti/keys.py``).
"""

from __future__ import annotations

from typing import Any, Optional

from sqlalchemy import JSON, Boolean, Float, ForeignKey, Index, Integer, String, Text, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from app.store.models import Base

__all__ = ["LtiPlatformRow", "LtiStateRow", "LtiNonceRow", "LtiUserRow", "LtiContextRow", "LtiLaunchRow",
           "LtiDeepLinkRow", "LtiPassbackRow", "PASSBACK_STATUSES"]

#: ``lti_passback.status``: waiting (first try or a retry), posted, given up, replaced by a newer score.
PASSBACK_STATUSES = ("pending", "sent", "failed", "superseded")


class LtiPlatformRow(Base):
    """One LMS registration of the tool: the platform's issuer, the client id it gave the tool, a deployment
    and the platform's endpoints (OIDC authorization, OAuth 2 token, JSON Web Key Set)."""

    __tablename__ = "lti_platforms"
    __table_args__ = (UniqueConstraint("issuer", "client_id", "deployment_id", name="uq_lti_platforms_registration"),)

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    issuer: Mapped[str] = mapped_column(String(255))
    client_id: Mapped[str] = mapped_column(String(255))
    deployment_id: Mapped[str] = mapped_column(String(255))
    auth_login_url: Mapped[str] = mapped_column(Text)
    auth_token_url: Mapped[str] = mapped_column(Text)
    key_set_url: Mapped[str] = mapped_column(Text)
    created_at: Mapped[float] = mapped_column(Float)


class LtiStateRow(Base):
    """An OIDC login in progress: ``id`` is the SHA-256 of the ``state`` sent to the platform; the launch that
    comes back must carry that state (and its cookie) and an id_token with this ``nonce``. Used once."""

    __tablename__ = "lti_states"

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    nonce: Mapped[str] = mapped_column(String(64))
    platform_id: Mapped[str] = mapped_column(String(32), ForeignKey("lti_platforms.id", ondelete="CASCADE"),
                                             index=True)
    target_link_uri: Mapped[Optional[str]] = mapped_column(Text, nullable=True)
    created_at: Mapped[float] = mapped_column(Float)
    expires_at: Mapped[float] = mapped_column(Float, index=True)


class LtiNonceRow(Base):
    """A nonce of an accepted id_token: a second launch with it is a replay. Kept until ``expires_at``
    (longer than any id_token carrying it can be valid)."""

    __tablename__ = "lti_nonces"

    issuer: Mapped[str] = mapped_column(String(255), primary_key=True)
    nonce: Mapped[str] = mapped_column(String(255), primary_key=True)
    expires_at: Mapped[float] = mapped_column(Float, index=True)


class LtiUserRow(Base):
    """An LMS user (issuer + ``sub``) and the student made for them on their first launch (None for someone
    who only ever launched as an instructor)."""

    __tablename__ = "lti_users"

    issuer: Mapped[str] = mapped_column(String(255), primary_key=True)
    sub: Mapped[str] = mapped_column(String(255), primary_key=True)
    student_id: Mapped[Optional[str]] = mapped_column(String(64), nullable=True, index=True)
    role: Mapped[str] = mapped_column(String(16))
    name: Mapped[str] = mapped_column(String(200), default="")
    email: Mapped[str] = mapped_column(String(320), default="")
    created_at: Mapped[float] = mapped_column(Float)
    last_launch_at: Mapped[float] = mapped_column(Float)


class LtiContextRow(Base):
    """A resource link of a platform (one placement of the tool in an LMS course): what it opens and, when the
    platform offers Assignment and Grade Services, the line item scores go to and the scopes granted."""

    __tablename__ = "lti_contexts"
    __table_args__ = (UniqueConstraint("platform_id", "deployment_id", "resource_link_id",
                                       name="uq_lti_contexts_resource_link"),)

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    platform_id: Mapped[str] = mapped_column(String(32), ForeignKey("lti_platforms.id", ondelete="CASCADE"))
    deployment_id: Mapped[str] = mapped_column(String(255))
    resource_link_id: Mapped[str] = mapped_column(String(255))
    context_id: Mapped[Optional[str]] = mapped_column(String(255), nullable=True)
    context_title: Mapped[Optional[str]] = mapped_column(String(255), nullable=True)
    #: ``"exercise"`` or ``"assignment"`` and its id; None: the link opens the home page.
    target_kind: Mapped[Optional[str]] = mapped_column(String(16), nullable=True)
    target_id: Mapped[Optional[str]] = mapped_column(String(64), nullable=True)
    lineitem_url: Mapped[Optional[str]] = mapped_column(Text, nullable=True)
    lineitems_url: Mapped[Optional[str]] = mapped_column(Text, nullable=True)
    scopes: Mapped[Any] = mapped_column(JSON)
    updated_at: Mapped[float] = mapped_column(Float)


class LtiLaunchRow(Base):
    """A student who launched a resource link, as the LMS knows them (``sub``): whose scores go back there."""

    __tablename__ = "lti_launches"

    context_pk: Mapped[str] = mapped_column(String(32), ForeignKey("lti_contexts.id", ondelete="CASCADE"),
                                            primary_key=True)
    student_id: Mapped[str] = mapped_column(String(64), primary_key=True, index=True)
    sub: Mapped[str] = mapped_column(String(255))
    last_launch_at: Mapped[float] = mapped_column(Float)


class LtiDeepLinkRow(Base):
    """An instructor's deep-linking request waiting for their choice; ``id`` is the SHA-256 of the one-time
    token in the picker page's form. Used once, then deleted."""

    __tablename__ = "lti_deep_links"

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    platform_id: Mapped[str] = mapped_column(String(32), ForeignKey("lti_platforms.id", ondelete="CASCADE"),
                                             index=True)
    deployment_id: Mapped[str] = mapped_column(String(255))
    return_url: Mapped[str] = mapped_column(Text)
    #: The request's ``data`` value, returned unchanged in the response (None when it had none).
    data: Mapped[Optional[Any]] = mapped_column(JSON, nullable=True)
    accept_multiple: Mapped[bool] = mapped_column(Boolean, default=True)
    created_at: Mapped[float] = mapped_column(Float)
    expires_at: Mapped[float] = mapped_column(Float, index=True)


class LtiPassbackRow(Base):
    """One score to post to a line item (Assignment and Grade Services), with its delivery state.

    ``status``: ``pending`` (tried at ``next_try_at``), ``sent``, ``failed`` (given up; ``last_error`` says
    why) or ``superseded`` (a newer score for the same student and line item was queued before this one was
    sent). ``score_given`` / ``score_maximum`` are what was (or will be) posted: the counted score of the
    gradebook, computed when the row is sent.
    """

    __tablename__ = "lti_passback"
    __table_args__ = (Index("ix_lti_passback_status_next", "status", "next_try_at"),)

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    context_pk: Mapped[str] = mapped_column(String(32), ForeignKey("lti_contexts.id", ondelete="CASCADE"),
                                            index=True)
    submission_id: Mapped[Optional[str]] = mapped_column(String(36), nullable=True)
    student_id: Mapped[str] = mapped_column(String(64), index=True)
    exercise_id: Mapped[str] = mapped_column(String(64))
    sub: Mapped[str] = mapped_column(String(255))
    lineitem_url: Mapped[str] = mapped_column(Text)
    score_given: Mapped[Optional[float]] = mapped_column(Float, nullable=True)
    score_maximum: Mapped[Optional[float]] = mapped_column(Float, nullable=True)
    #: When the submission was made (the score's ``timestamp``).
    submitted_at: Mapped[float] = mapped_column(Float)
    status: Mapped[str] = mapped_column(String(16))
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    next_try_at: Mapped[float] = mapped_column(Float)
    last_error: Mapped[Optional[str]] = mapped_column(Text, nullable=True)
    created_at: Mapped[float] = mapped_column(Float)
    updated_at: Mapped[float] = mapped_column(Float)
    sent_at: Mapped[Optional[float]] = mapped_column(Float, nullable=True)
