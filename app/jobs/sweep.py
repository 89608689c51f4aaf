"""Parameter sweeps: one base scenario, many variations of it.

A sweep is either a list of ``variations`` (partial scenario documents
deep-merged into the base, one run each) or a ``grid``: dotted parameter
paths (``"controller.params.kp"``, ``"model.params.payload_mass"``,
``"servo_rate"``, ``"trajectory.offset.0"``) mapped to lists of values, one
run per point of their cartesian product. Every generated scenario is
validated before anything runs; :class:`SweepError` names the run and the field.
"""

from __future__ import annotations

import copy
import itertools
import math
from typing import Any, Optional

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from app.sim.scenario import Scenario, tick_count, tick_limit_message

__all__ = ["SweepRequest", "SweepRun", "SweepError", "expand_sweep", "deep_merge", "set_path", "flatten",
           "MAX_GRID_VALUES"]

#: Most values one grid axis may list.
MAX_GRID_VALUES = 10_000

_EXAMPLE_BASE = {
    "model": {"name": "three_link_arm"},
    "controller": {"name": "computed_torque", "params": {"kp": 100, "kv": 20}},
    "trajectory": {"type": "sinusoid", "offset": [0.3, -0.5, 0.4], "amplitude": [0.5, 0.4, 0.3], "frequency": 0.5},
    "duration": 1.0, "servo_rate": 500,
}


class SweepError(ValueError):
    """A sweep that cannot be expanded or one of whose runs is invalid.

    ``errors`` is a list of ``(location, message)`` pairs, the location a tuple
    such as ``("runs", 3, "controller", "params", "kp")`` or ``("grid", "servo_rate")``.
    """

    def __init__(self, errors: list[tuple[tuple[Any, ...], str]]):
        self.errors = errors
        super().__init__("; ".join(f"{'.'.join(map(str, loc))}: {msg}" for loc, msg in errors))


class SweepRequest(BaseModel):
    """A base scenario and either ``variations`` or a ``grid`` of parameter values."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False,
                              json_schema_extra={"examples": [
                                  {"base": _EXAMPLE_BASE,
                                   "grid": {"controller.params.kp": [25, 100, 400],
                                            "model.params.payload_mass": [0.0, 0.5, 1.0, 2.0]}},
                                  {"base": _EXAMPLE_BASE,
                                   "variations": [{"controller": {"params": {"kp": 50, "kv": 14.1}}},
                                                  {"servo_rate": 100}]},
                              ]})

    base: Scenario = Field(description="the scenario every run starts from")
    variations: Optional[list[dict[str, Any]]] = Field(
        None, min_length=1, description="partial scenario documents, each deep-merged into the base: one run each")
    grid: Optional[dict[str, list[Any]]] = Field(
        None, min_length=1, max_length=32,
        description="dotted parameter path -> list of values; one run per point of the cartesian product")

    @model_validator(mode="after")
    def _one_kind(self) -> "SweepRequest":
        if (self.variations is None) == (self.grid is None):
            raise ValueError("give exactly one of variations (a list of partial scenarios) or grid "
                             "(dotted path -> list of values)")
        if self.grid is not None:
            for path, values in self.grid.items():
                if not values:
                    raise ValueError(f"grid.{path}: needs at least one value")
                if len(values) > MAX_GRID_VALUES:
                    raise ValueError(f"grid.{path}: at most {MAX_GRID_VALUES} values, got {len(values)}")
        return self

    def run_count(self) -> int:
        """Number of runs the sweep generates, without generating them."""
        if self.variations is not None:
            return len(self.variations)
        return math.prod(len(v) for v in self.grid.values())  # type: ignore[union-attr]


class SweepRun(BaseModel):
    """One generated run: the parameters that vary and the full scenario document."""

    index: int
    params: dict[str, Any]
    scenario: dict[str, Any]


def deep_merge(base: Any, patch: Any) -> Any:
    """``patch`` merged into ``base``: dicts recursively, anything else replaced (a copy; inputs untouched)."""
    if isinstance(base, dict) and isinstance(patch, dict):
        out = dict(base)
        for k, v in patch.items():
            out[k] = deep_merge(base[k], v) if k in base else copy.deepcopy(v)
        return out
    return copy.deepcopy(patch)


def set_path(doc: dict[str, Any], path: str, value: Any) -> None:
    """Set ``doc[a][b][c] = value`` for the dotted path ``"a.b.c"``, creating dicts on the way.

    A segment that is an integer indexes an existing list (``"trajectory.offset.0"``).

    Raises
    ------
    ValueError
        On an empty segment, a list index out of range, or a path through a scalar.
    """
    parts = path.split(".")
    if any(not p for p in parts):
        raise ValueError("a path is dot-separated names, e.g. controller.params.kp")
    node: Any = doc
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        where = ".".join(parts[:depth]) or "(document)"
        if isinstance(node, list):
            try:
                i = int(part)
            except ValueError:
                raise ValueError(f"{where} is a list; index it with a number, not {part!r}") from None
            if not -len(node) <= i < len(node):
                raise ValueError(f"index {i} is out of range for {where}, which has {len(node)} entries")
            if last:
                node[i] = value
            else:
                node = node[i]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                if node.get(part) is None:
                    node[part] = {}
                node = node[part]
        else:
            raise ValueError(f"{where} is a value, not an object or list, so it has no field {part!r}")


def flatten(doc: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts as dotted keys (lists stay values): ``{"a": {"b": 1}} -> {"a.b": 1}``."""
    if not isinstance(doc, dict) or not doc:
        return {prefix: doc} if prefix else {}
    out: dict[str, Any] = {}
    for k, v in doc.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) and v:
            out.update(flatten(v, key))
        else:
            out[key] = v
    return out


def _validation_errors(exc: ValidationError, index: int) -> list[tuple[tuple[Any, ...], str]]:
    out = []
    for err in exc.errors():
        msg = err["msg"]
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        out.append((("runs", index, *err["loc"]), msg.replace(": Value error, ", ": ")))
    return out


def expand_sweep(request: SweepRequest, max_runs: int, max_ticks: int | None = None,
                 max_errors: int = 20) -> list[SweepRun]:
    """Generate and validate every run of a sweep.

    Parameters
    ----------
    max_runs
        Most runs allowed; more is a :class:`SweepError` before anything is generated.
    max_ticks
        Optional server limit on duration x servo_rate x substeps per run.
    max_errors
        Stop collecting after this many invalid runs.

    Raises
    ------
    SweepError
        Naming the run index (``runs.<i>.<field>``) and the field, or the grid path.
    """
    count = request.run_count()
    where = "variations" if request.variations is not None else "grid"
    if count > max_runs:
        raise SweepError([((where,), f"the sweep would make {count} runs; at most {max_runs} are allowed")])
    base = request.base.model_dump(mode="json", exclude_unset=True)
    docs: list[tuple[dict[str, Any], dict[str, Any]]] = []
    if request.variations is not None:
        for v in request.variations:
            docs.append((flatten(v), deep_merge(base, v)))
    else:
        assert request.grid is not None
        paths = list(request.grid)
        top = set(Scenario.model_fields)
        for p in paths:
            head = p.split(".")[0]
            if head not in top:
                raise SweepError([(("grid", p), f"unknown scenario field {head!r}; allowed: {', '.join(sorted(top))}")])
        for values in itertools.product(*request.grid.values()):
            doc = copy.deepcopy(base)
            for p, val in zip(paths, values):
                try:
                    set_path(doc, p, copy.deepcopy(val))
                except ValueError as exc:
                    raise SweepError([(("grid", p), str(exc))]) from None
            docs.append((dict(zip(paths, values)), doc))
    runs: list[SweepRun] = []
    errors: list[tuple[tuple[Any, ...], str]] = []
    repeats: dict[tuple[tuple[Any, ...], str], list[int]] = {}  # (loc without the index, msg) -> runs
    for i, (params, doc) in enumerate(docs):
        try:
            sc = Scenario.model_validate(doc)
        except ValidationError as exc:
            for loc, msg in _validation_errors(exc, i):
                key = (loc[2:], msg)
                if key not in repeats:  # one error per distinct problem; the others are counted
                    repeats[key] = []
                    errors.append((loc, msg))
                repeats[key].append(i)
        else:
            ticks = tick_count(sc)
            if max_ticks is not None and ticks > max_ticks:
                errors.append((("runs", i, "duration"), tick_limit_message(ticks, max_ticks, server=True)))
            runs.append(SweepRun(index=i, params=params, scenario=doc))
        if len(errors) >= max_errors:
            break
    if errors:
        out = []
        for loc, msg in errors:
            also = repeats.get((loc[2:], msg), [])[1:]
            if also:
                shown = ", ".join(map(str, also[:5])) + (", ..." if len(also) > 5 else "")
                msg = f"{msg} (the same in {len(also)} other run(s): {shown})"
            out.append((loc, msg))
        raise SweepError(out)
    return runs
