"""What the server offers: the registered models, controllers and trajectory types, as JSON."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from pydantic import BaseModel, ValidationError

from app.analysis.lyapunov import REGULATOR_LYAPUNOV
from app.control import CONTROLLERS
from app.control.gains import ServoGains
from app.dynamics import MODELS, Arm
from app.sim.trajectories import TRAJECTORIES

__all__ = ["models", "controllers", "trajectories"]


def _one_line(text: str) -> str:
    return " ".join((text or "").strip().splitlines()[0].split()) if text and text.strip() else ""


@lru_cache(maxsize=1)
def models() -> list[dict[str, Any]]:
    """Every registered plant model with its parameter schema and defaults."""
    out = []
    for name, cls in MODELS:
        try:  # the default instance: a chain sets n, its coordinate names and angular per instance
            default: Any = cls()
            n: int | None = default.n
        except Exception:  # a plugin model without usable defaults: n depends on its parameters
            default, n = cls, None
        out.append({"name": name, "description": _one_line(cls.description or cls.__doc__ or ""),
                    "n": n, "coordinate_names": list(default.coordinate_names), "angular": bool(default.angular),
                    "arm": issubclass(cls, Arm), "params_schema": cls.Params.model_json_schema(),
                    "defaults": _defaults(cls.Params)})
    return out


def _defaults(params_cls: type[BaseModel]) -> dict[str, Any]:
    """The parameter defaults; only the fields that have one if some are required."""
    try:
        return params_cls().model_dump(mode="json")
    except ValidationError:
        return {k: f.get_default(call_default_factory=True) for k, f in params_cls.model_fields.items()
                if not f.is_required()}


@lru_cache(maxsize=1)
def controllers() -> list[dict[str, Any]]:
    """Every registered control law with its parameter schema and defaults."""
    return [{"name": name, "description": _one_line(cls.description or cls.__doc__ or ""),
             "params_schema": cls.Params.model_json_schema(), "defaults": _defaults(cls.Params),
             "ideal_error": issubclass(cls.Params, ServoGains), "lyapunov": name in REGULATOR_LYAPUNOV}
            for name, cls in CONTROLLERS]


@lru_cache(maxsize=1)
def trajectories() -> list[dict[str, Any]]:
    """Every trajectory type with its JSON schema."""
    return [{"name": name, "description": _one_line(cls.description or cls.__doc__ or ""),
             "params_schema": cls.model_json_schema()} for name, cls in TRAJECTORIES.items()]
