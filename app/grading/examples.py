"""The book's worked examples as guided, ungraded demonstrations: ``exercises/example_10_N/``.

Each folder holds::

    statement.md    what the example shows, what to try in the playground and what to look for
    example.toml    [example] id, number, title, section, kind = "example"
    scenario.json   a ready scenario document (:class:`app.sim.scenario.Scenario`)

Examples have no ``checks.toml``, so :func:`app.grading.exercise.list_exercises`
never lists them; :func:`list_examples` does.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from app.grading.exercise import EXERCISES_DIR
from app.sim.scenario import Scenario

__all__ = ["ExampleMeta", "Example", "ExampleNotFound", "list_examples", "load_example"]


class ExampleNotFound(LookupError):
    """No example folder with that id (the message lists the known ones)."""


class ExampleMeta(BaseModel):
    """The ``[example]`` table of example.toml."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    id: str = Field(description="folder name, e.g. 'example_10_1'")
    number: str = Field(description="the book's number, e.g. '10.1'")
    title: str
    section: str = Field(description="book section, e.g. '10.2'")
    kind: Literal["example"] = "example"


class Example:
    """A loaded example: metadata, statement and its ready scenario."""

    def __init__(self, meta: ExampleMeta, folder: Path):
        self.meta = meta
        self.folder = folder

    @property
    def id(self) -> str:
        return self.meta.id

    def statement(self) -> str:
        """The Markdown page (with $...$ math)."""
        return (self.folder / "statement.md").read_text()

    def scenario(self) -> dict[str, Any]:
        """The scenario document (a fresh dict each call), validated by :class:`Scenario`.

        Raises
        ------
        ValueError
            If scenario.json is not valid JSON or not a valid scenario (the message names the field).
        """
        path = self.folder / "scenario.json"
        try:
            doc = json.loads(path.read_text())
            Scenario.model_validate(doc)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: {exc}") from None
        except ValidationError as exc:
            parts = [".".join(str(x) for x in e["loc"]) + ": " + e["msg"] for e in exc.errors()]
            raise ValueError(f"{path}: " + "; ".join(parts)) from None
        return doc

    def __repr__(self) -> str:
        return f"Example({self.id!r})"


def _is_example(folder: Path) -> bool:
    return (folder / "example.toml").is_file() and not (folder / "checks.toml").exists()


def list_examples(root: Path | None = None) -> list[str]:
    """Ids of the example folders (those with an example.toml), in book order."""
    base = root or EXERCISES_DIR
    if not base.is_dir():
        return []

    def order(name: str) -> tuple:
        return tuple(int(p) if p.isdigit() else p for p in name.split("_"))

    return sorted((p.name for p in base.iterdir() if _is_example(p)), key=order)


def load_example(example_id: str, root: Path | None = None) -> Example:
    """Load ``exercises/<example_id>/example.toml``.

    Raises
    ------
    ExampleNotFound
        If there is no such example folder.
    ValueError
        If example.toml is malformed (the message names the field) or its id differs from the folder.
    """
    base = root or EXERCISES_DIR
    if "/" in example_id or "\\" in example_id or example_id.startswith("."):
        raise ExampleNotFound(f"unknown example {example_id!r}; known: {', '.join(list_examples(root))}")
    folder = base / example_id
    if not _is_example(folder):
        raise ExampleNotFound(f"unknown example {example_id!r}; known: {', '.join(list_examples(root))}")
    path = folder / "example.toml"
    try:
        data = tomllib.loads(path.read_text())
        meta = ExampleMeta.model_validate(data.get("example", {}))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: {exc}") from None
    except ValidationError as exc:
        parts = ["example." + ".".join(str(x) for x in e["loc"]) + ": " + e["msg"] for e in exc.errors()]
        raise ValueError(f"{path}: " + "; ".join(parts)) from None
    if meta.id != folder.name:
        raise ValueError(f"{path}: example.id {meta.id!r} must equal the folder name {folder.name!r}")
    return Example(meta, folder)
