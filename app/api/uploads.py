"""An uploaded file in a request: a multipart field (``curl -F file=@...``) or the raw body.

Used by the endpoints that take a document (a roster CSV, a batch zip, a URDF). A body that says it
is multipart but is not, or a multipart body without the field, is a 422 naming the field.
"""

from __future__ import annotations

from fastapi import Request

from app.api.errors import ApiError

__all__ = ["uploaded"]


async def uploaded(request: Request, field: str = "file") -> tuple[bytes, dict[str, str]]:
    """The uploaded bytes (multipart field ``field``, or the raw body) and the form's other text fields."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype != "multipart/form-data":
        return await request.body(), {}
    try:
        form = await request.form()
    except Exception:  # noqa: BLE001 -- starlette's 400 for a body that is not multipart as it says
        raise ApiError(422, [(("body", field), "the body is not valid multipart/form-data")]) from None
    try:
        up = form.get(field)
        if up is None or isinstance(up, str):
            raise ApiError(422, [(("body", field), f"expected a file in the multipart field {field!r}")])
        data = await up.read()
        return data, {k: v for k, v in form.items() if isinstance(v, str)}
    finally:
        await form.close()
