"""Which numbers a student gets (the course's variant secret, a student's variant) and the "try my numbers" link.

An assignment with ``variants`` on gives every student their own numbers for each of its exercises
that declares ``[variants]`` (:mod:`app.grading.variants`): :func:`app.grading.variants.pick_variant`
of the course secret, the assignment, the exercise and the student. The secret is 32 random bytes kept
in ``<data dir>/variant_secret`` (mode 0600, made at first use), so the numbers survive restarts and
sign-ins; it never leaves this process (graders, batch workers and student code get the numbers only).
Signed-out visitors, the instructor and exercises outside a variant assignment get the book's numbers.
"""

from __future__ import annotations

import base64
import json
import math
import os
import secrets
import threading
from pathlib import Path
from typing import Any, Optional

from pydantic import BaseModel

from app.course.context import CourseContext, CourseError
from app.grading import Exercise, load_exercise
from app.store.course_models import AssignmentRow

__all__ = ["variant_secret", "student_variant", "variant_values", "playground_scenario", "playground_link",
           "SECRET_FILE"]

#: The file in the data dir holding the course's variant secret (hex).
SECRET_FILE = "variant_secret"
_lock = threading.Lock()
_cache: dict[Path, bytes] = {}


def variant_secret(data_dir: Path) -> bytes:
    """The course's variant secret, made at first use (atomically: parallel servers agree on one).

    Raises
    ------
    CourseError
        503 when the file cannot be read or written (no numbers can be decided without it).
    """
    path = data_dir / SECRET_FILE
    with _lock:
        if path in _cache:
            return _cache[path]
        try:
            if not path.is_file():
                data_dir.mkdir(parents=True, exist_ok=True)
                tmp = data_dir / f".{SECRET_FILE}.{os.getpid()}.{secrets.token_hex(4)}"
                fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
                with os.fdopen(fd, "w") as f:
                    f.write(secrets.token_hex(32) + "\n")
                try:
                    os.link(tmp, path)  # fails if another server made it first: then theirs is the secret
                except FileExistsError:
                    pass
                finally:
                    tmp.unlink(missing_ok=True)
            secret = bytes.fromhex(path.read_text().strip())
        except (OSError, ValueError) as exc:
            raise CourseError(503, (), f"the variant secret {path} cannot be used: {exc}", "unavailable") from None
        if len(secret) < 16:
            raise CourseError(503, (), f"the variant secret {path} is too short", "unavailable")
        _cache[path] = secret
        return secret


def student_variant(data_dir: Path, a: Optional[AssignmentRow], exercise_id: str,
                    student_id: Optional[str]) -> Optional[dict[str, float]]:
    """The student's numbers for ``exercise_id`` under assignment ``a``, with the secret of ``data_dir``;
    None for the book's.

    None when there is no student, no assignment, the assignment has variants off, or the exercise
    declares no variant parameters.
    """
    if a is None or not getattr(a, "variants", False) or not student_id:
        return None
    from app.grading.variants import pick_variant

    book = load_exercise(exercise_id)
    if not book.variant_spec.parametric:
        return None
    return pick_variant(book.variant_spec, variant_secret(data_dir), a.id, exercise_id, student_id)


def variant_values(ctx: CourseContext, a: Optional[AssignmentRow], exercise_id: str,
                   student_id: Optional[str]) -> Optional[dict[str, float]]:
    """:func:`student_variant` with the server's data dir."""
    return student_variant(ctx.data_dir(), a, exercise_id, student_id)


def playground_scenario(ex: Exercise) -> Optional[dict[str, Any]]:
    """A playground scenario on the exercise's plant with its loaded numbers, or None when it has none.

    Built from the exercise's own *visible* checks (nothing of a hidden one may reach the page), with no
    per-exercise code: the plant is ``[exercise] model`` and ``params`` (with the first simulated case's and
    check's overrides), the law computed torque critically damped at the first visible ``k_cl`` (eq. 10.18:
    kp = k_CL, kv = 2 sqrt(k_CL); the law's defaults without one); the trajectory, start and duration are
    that first case's.
    """
    from app.sim.scenario import Scenario

    visible = [c for c in ex.checks if c.visibility == "visible"]
    check = next((c for c in visible if getattr(c, "cases", None) and isinstance(c.cases[0], BaseModel)
                  and hasattr(c.cases[0], "trajectory")), None)
    if check is None:
        return None
    case = check.cases[0]
    params = {**ex.meta.params, **dict(getattr(check, "params", {}) or {}), **dict(case.params or {})}
    k_cl = next((float(c.k_cl) for c in visible if isinstance(getattr(c, "k_cl", None), (int, float))), None)
    if k_cl is not None:
        controller = {"name": "computed_torque", "params": {"kp": k_cl, "kv": 2.0 * math.sqrt(k_cl)}}
    else:
        controller = {"name": "computed_torque"}
    doc: dict[str, Any] = {"model": {"name": ex.meta.model, "params": params}, "controller": controller,
                           "trajectory": dict(case.trajectory), "duration": float(case.duration)}
    start = {k: v for k, v in (("q", case.q0), ("qd", case.qd0)) if v is not None}
    if start:
        doc["initial_state"] = start
    try:
        Scenario.model_validate(doc).build()
    except Exception:  # noqa: BLE001 - a plant or law the playground cannot run: no link rather than a 500
        return None
    return doc


def playground_link(ex: Exercise) -> Optional[str]:
    """``/playground#s=...``: :func:`playground_scenario` as the playground's share link (base64url of the
    UTF-8 JSON, unpadded, as static/js/playground.js encodes and decodes it), or None."""
    doc = playground_scenario(ex)
    if doc is None:
        return None
    b64 = base64.urlsafe_b64encode(json.dumps(doc, separators=(",", ":")).encode()).decode().rstrip("=")
    return f"/playground#s={b64}"
