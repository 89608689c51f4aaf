"""Exercise folders: ``exercises/<id>/{statement.md, starter.py, checks.toml}``.

``checks.toml`` holds three tables::

    [exercise]            # id, title, section, kind, model, params, state_names, param_args, time_limit
    [[functions]]         # name, signature, doc: what the submission must define
    [[checks]]            # name, type, points, visibility, then the type's own fields
    [variants]            # optional: per-student numbers and their constraints (app.grading.variants)

Every string of the file (and the statement) may hold ``{{name}}`` placeholders of the variant's
parameters: :func:`load_exercise` fills them with a variant's numbers (the book's by default) before
the file is validated, so the plant, every check and the statement agree.

It may hold hidden parameters: serve only statement.md and starter.py to
students, never checks.toml or anything under solutions/.
"""

from __future__ import annotations

import tomllib
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from app.dynamics import get_model
from app.grading.checks import CheckSpec
from app.grading.variants import VariantSpec, substitute, substitute_text, variant_label

__all__ = ["EXERCISES_DIR", "SOLUTIONS_DIR", "ExerciseMeta", "FunctionSpec", "Exercise", "load_exercise",
           "list_exercises", "ExerciseNotFound"]

ROOT = Path(__file__).resolve().parents[2]
#: Where the exercise folders live.
EXERCISES_DIR = ROOT / "exercises"
#: Reference solutions (never served to students).
SOLUTIONS_DIR = ROOT / "solutions"


class ExerciseNotFound(LookupError):
    """No exercise folder with that id (the message lists the known ones)."""


class _Spec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class ExerciseMeta(_Spec):
    id: str = Field(description="folder name, e.g. 'exercise_10_1'")
    title: str
    section: str = Field(description="book section the exercise belongs to, e.g. '10.2'")
    kind: Literal["exercise", "example"] = "exercise"
    number: str = Field("", description="the book's number, e.g. '10.1'")
    model: str = Field(description="registered plant model the checks simulate")
    params: dict[str, Any] = Field(default_factory=dict, description="plant parameters (visible ones)")
    state_names: list[str] = Field(description="names of q then qd, used in formulas and feedback")
    param_args: list[str] = Field(default_factory=list,
                                  description="plant parameters appended to alpha()/beta() arguments")
    time_limit: float = Field(120.0, gt=0, le=1800, description="wall-clock limit for the whole submission [s]")


class FunctionSpec(_Spec):
    name: str
    signature: str
    doc: str = ""


class _ChecksFile(_Spec):
    exercise: ExerciseMeta
    functions: list[FunctionSpec]
    checks: list[CheckSpec] = Field(min_length=1)


class Exercise:
    """A loaded exercise: metadata, required functions, checks and its folder, for one variant.

    ``variant_spec`` is the exercise's ``[variants]`` table; ``variant`` the numbers it was loaded
    with (every parameter; the book's unless another variant was asked for).
    """

    def __init__(self, spec: _ChecksFile, folder: Path, variant_spec: VariantSpec | None = None,
                 variant: dict[str, float] | None = None, files: Path | None = None):
        self.meta = spec.exercise
        self.functions = spec.functions
        self.checks = spec.checks
        self.folder = folder
        #: where checks.toml, statement.md and starter.py were read: ``folder``, or for a student's numbers
        #: of an exercise the book states in letters its ``[variants] numbers`` subfolder
        self.files = files or folder
        self.variant_spec = variant_spec or VariantSpec()
        self.variant: dict[str, float] = dict(variant or {})

    @property
    def is_book_variant(self) -> bool:
        """Whether these are the book's numbers (always so for an exercise without variants)."""
        return self.variant == self.variant_spec.book()

    def variant_info(self) -> dict[str, Any] | None:
        """``{"values", "label", "book"}`` of the loaded variant, or None for an exercise without variants."""
        if not self.variant_spec.parametric:
            return None
        return {"values": dict(self.variant), "label": variant_label(self.variant), "book": self.is_book_variant}

    @property
    def id(self) -> str:
        return self.meta.id

    @cached_property
    def n(self) -> int:
        return get_model(self.meta.model, self.meta.params).n

    @property
    def max_score(self) -> float:
        return float(sum(c.points for c in self.checks))

    def statement(self) -> str:
        """statement.md with the variant's numbers in its ``{{...}}`` placeholders."""
        return substitute_text((self.files / "statement.md").read_text(), self.variant)

    def starter(self) -> str:
        """starter.py with the variant's numbers in its ``{{...}}`` placeholders (its docstrings name them)."""
        return substitute_text((self.files / "starter.py").read_text(), self.variant)

    def solution_path(self) -> Path:
        return SOLUTIONS_DIR / f"{self.id}.py"

    def __repr__(self) -> str:
        return f"Exercise({self.id!r}, {len(self.checks)} checks, {self.max_score:g} points)"


_ADAPTER = TypeAdapter(_ChecksFile)
_VARIANTS = TypeAdapter(VariantSpec)


def load_exercise(exercise_id: str | Path, root: Path | None = None,
                  variant: dict[str, Any] | None = None) -> Exercise:
    """Load and validate ``exercises/<exercise_id>/checks.toml`` (or a folder path) for one variant.

    Parameters
    ----------
    exercise_id
        The folder name (or the folder).
    root
        Where the exercise folders are (default :data:`EXERCISES_DIR`).
    variant
        Numbers for (some of) the ``[variants]`` parameters; the others, and all of them when None,
        are the book's.

    Raises
    ------
    ExerciseNotFound
        If there is no such folder.
    ValueError
        If checks.toml is malformed, or ``variant`` names an unknown parameter or breaks a
        constraint; the message names the field.
    """
    folder = Path(exercise_id) if isinstance(exercise_id, Path) else (root or EXERCISES_DIR) / str(exercise_id)
    path = folder / "checks.toml"
    if not path.is_file():
        raise ExerciseNotFound(f"unknown exercise {str(exercise_id)!r}; known: {', '.join(list_exercises(root))}")
    files = folder
    try:
        data = tomllib.loads(path.read_text())
        variant_spec = _VARIANTS.validate_python(data.pop("variants", {}))
        values = variant_spec.resolve(variant)
        if variant_spec.numbers and values != variant_spec.book():  # a student's numbers, not the book's letters
            files = folder / variant_spec.numbers
            path = files / "checks.toml"
            data = tomllib.loads(path.read_text())
            if "variants" in data:
                raise ValueError("[variants] belongs to the exercise's own checks.toml, not to its numbers folder")
        spec = _ADAPTER.validate_python(substitute(data, values))
    except (tomllib.TOMLDecodeError, OSError) as exc:
        raise ValueError(f"{path}: {exc}") from None
    except ValidationError as exc:
        parts = [".".join(str(x) for x in e["loc"]) + ": " + e["msg"] for e in exc.errors()]
        raise ValueError(f"{path}: " + "; ".join(parts)) from None
    except ValueError as exc:  # a variant that names an unknown parameter, breaks a constraint, a bad placeholder
        raise ValueError(f"{path}: {exc}") from None
    if spec.exercise.id != folder.name:
        raise ValueError(f"{path}: exercise.id {spec.exercise.id!r} must equal the folder name {folder.name!r}")
    return Exercise(spec, folder, variant_spec, values, files)


def list_exercises(root: Path | None = None) -> list[str]:
    """Ids of the gradable exercises (folders with a checks.toml)."""
    base = root or EXERCISES_DIR
    return sorted(p.name for p in base.iterdir() if (p / "checks.toml").is_file()) if base.is_dir() else []
