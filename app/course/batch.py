"""Batch grading: a whole class's submissions graded as one job of the job machinery.

A batch is a list of :class:`BatchEntry` (one student's file for one
exercise), read from a zip upload (:func:`parse_zip`) or a folder on the
server (:func:`scan_dir`). :func:`submit_batch` turns it into a job of kind
``"grading"`` on any :class:`app.jobs.JobExecutor` (the local process pool
or the Celery backend); each item runs :func:`grade_entry_task` in a worker,
which grades the file with :func:`app.grading.grade` -- the student's code
runs in the sandbox through the grader's runner, never in the worker itself.
Progress, cancellation and resumption after a restart are the job
machinery's; :func:`batch_results` reads the reports back from the store.

Naming convention (zip entries and folder contents)
---------------------------------------------------
One Python file per student per exercise, in any of these forms:

* ``<student_id>/<exercise_id>.py``  -- a folder per student;
* ``<exercise_id>/<student_id>.py``  -- a folder per exercise;
* ``<student_id>__<exercise_id>.py`` -- flat, two underscores between the ids;
* ``<student_id>.py``                -- flat, only when the exercise is given.

The whole set may sit in one wrapper folder (the zip of a folder). Which
part is the exercise is decided by the known exercise ids. Directories,
hidden files and folders (``.DS_Store``, ``.ipynb_checkpoints/``) and macOS
``__MACOSX/`` metadata are ignored; anything else that does not fit is an
error, and :class:`BatchError` lists every offending name at once.
"""

from __future__ import annotations

import io
import os
import re
import stat
import time
import tokenize
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path, PurePosixPath
from typing import Any, Iterable, Mapping, Optional, Sequence

from app.course.auth import STUDENT_ID
from app.grading.exercise import list_exercises, load_exercise
from app.grading.grade import MAX_SOURCE_BYTES
from app.grading.report import Report

__all__ = ["BatchEntry", "BatchError", "GRADING_TASK", "GRADED", "parse_zip", "scan_dir", "submit_batch",
           "regrade", "batch_results", "batch_progress", "entries_from_job", "grade_entry_task",
           "report_from_dict", "gradebook_rows", "wait", "MAX_ENTRIES", "MAX_TOTAL_BYTES", "MAX_RATIO"]

#: The task every grading item runs (``module:function``, resolved in the worker).
GRADING_TASK = "app.course.batch:grade_entry_task"
#: Item status of a submission the grader graded (whatever its score).
GRADED = "graded"
#: Most files one batch may hold (500 students x 20 exercises, with room).
MAX_ENTRIES = 20_000
#: Most bytes all files of one upload may expand to.
MAX_TOTAL_BYTES = 200_000_000
#: Largest compression ratio accepted for an entry above 1 kB (source code compresses ~3-10x).
MAX_RATIO = 100.0
#: Extra wall-clock time per item on top of the exercise's own time limit, for loading and reporting.
TIME_MARGIN_S = 30.0

_JUNK_DIRS = {"__MACOSX", "__pycache__"}


class BatchError(ValueError):
    """A batch that cannot be used; ``problems`` lists one message per offending file or pair."""

    def __init__(self, summary: str, problems: Sequence[str] = ()):
        self.problems = list(problems)
        shown = self.problems[:50]
        more = f"\n  ... and {len(self.problems) - 50} more" if len(self.problems) > 50 else ""
        super().__init__(summary + "".join(f"\n  {p}" for p in shown) + more)


@dataclass(frozen=True)
class BatchEntry:
    """One student's file for one exercise.

    ``submitted_at`` is POSIX seconds when known (a file's modification
    time; zip timestamps carry no time zone and are not used).
    ``submission_id`` identifies a stored submission when the entry is a
    regrade of one (None for a fresh upload). ``variant`` is the student's
    numbers for the exercise (None: the book's); the worker grades against
    them and is given nothing else of how they were chosen.
    """

    student_id: str
    exercise_id: str
    filename: str
    source: str
    submitted_at: float | None = None
    submission_id: int | str | None = None
    variant: Optional[dict[str, float]] = None

    def key(self) -> tuple[str, str]:
        return (self.student_id, self.exercise_id)


# -- naming ----------------------------------------------------------------------
def _ignored(parts: Sequence[str]) -> bool:
    return any(p.startswith(".") or p in _JUNK_DIRS for p in parts)


def _check_id(value: str, what: str, name: str) -> str | None:
    if not STUDENT_ID.match(value):
        return (f"{name}: {what} {value!r} is not a valid id (letters, digits and . _ @ -, "
                "starting with a letter or digit, at most 64 characters)")
    return None


def _wrapper(paths: Iterable[list[str]], known: set[str]) -> str | None:
    """The one folder every file sits in (a zipped folder), if there is one and it is not an exercise."""
    firsts = {p[0] if len(p) > 1 else None for p in paths}
    if len(firsts) == 1:
        (first,) = firsts
        if first is not None and first not in known:
            return first
    return None


def _classify(name: str, parts: list[str], known: set[str], exercise_id: str | None,
              wrapper: str | None = None) -> tuple[str, str] | str:
    """(student_id, exercise_id) of one file path, or a message saying why it does not fit."""
    conventions = ("use <student_id>/<exercise_id>.py, <exercise_id>/<student_id>.py or "
                   "<student_id>__<exercise_id>.py" + (", or <student_id>.py" if exercise_id else ""))
    if not parts[-1].endswith(".py"):
        return f"{name}: only .py files are accepted"
    stem_parts = parts[:-1] + [parts[-1][:-3]]
    if len(stem_parts) == 3 and stem_parts[0] == wrapper:  # a folder around the whole set
        stem_parts = stem_parts[1:]
    if len(stem_parts) == 1:
        stem = stem_parts[0]
        if "__" in stem:
            student, _, ex = stem.rpartition("__")
        elif exercise_id is not None:
            student, ex = stem, exercise_id
        else:
            return f"{name}: the file name names no exercise; {conventions}"
    elif len(stem_parts) == 2:
        a, b = stem_parts
        if a in known and b in known:
            return f"{name}: both parts are exercise ids; {conventions}"
        if a in known:
            ex, student = a, b
        elif b in known:
            student, ex = a, b
        elif exercise_id is not None and "__" not in b and a == wrapper:
            student, ex = b, exercise_id  # a folder around flat <student_id>.py files
        elif "__" in b:
            student, _, ex = b.rpartition("__")
        else:
            return f"{name}: neither {a!r} nor {b!r} is a known exercise id; {conventions}"
    else:
        return f"{name}: nested too deep; {conventions}"
    for value, what in ((student, "student id"), (ex, "exercise id")):
        err = _check_id(value, what, name)
        if err:
            return err
    if ex not in known:
        return f"{name}: unknown exercise {ex!r}; known: {', '.join(sorted(known))}"
    if student in known:
        return f"{name}: the student id {student!r} is an exercise id; {conventions}"
    if exercise_id is not None and ex != exercise_id:
        return f"{name}: is for exercise {ex!r}, but this batch is for {exercise_id!r}"
    return student, ex


def _decode(data: bytes, name: str) -> str | BatchError:
    """Python source text: the encoding from a coding cookie or BOM (PEP 263), UTF-8 by default."""
    try:
        encoding, _ = tokenize.detect_encoding(io.BytesIO(data).readline)
        text = data.decode(encoding)
    except (SyntaxError, LookupError, UnicodeDecodeError) as exc:
        return BatchError("", [f"{name}: not readable as Python source text ({exc})"])
    return text[1:] if text.startswith("\ufeff") else text


def _known(exercise_id: str | None, known: Iterable[str] | None) -> set[str]:
    ids = set(list_exercises() if known is None else known)
    if exercise_id is not None and exercise_id not in ids:
        raise BatchError(f"exercise: unknown exercise {exercise_id!r}; known: {', '.join(sorted(ids))}")
    return ids


def _duplicates(found: list[BatchEntry]) -> list[str]:
    seen: dict[tuple[str, str], str] = {}
    out = []
    for e in found:
        if e.key() in seen:
            out.append(f"{e.filename}: student {e.student_id!r} already has a file for {e.exercise_id!r} "
                       f"({seen[e.key()]}); keep one file per student per exercise")
        else:
            seen[e.key()] = e.filename
    return out


def parse_zip(data: bytes, exercise_id: str | None = None, *, known: Iterable[str] | None = None,
              max_entry_bytes: int = MAX_SOURCE_BYTES, max_total_bytes: int = MAX_TOTAL_BYTES,
              max_entries: int = MAX_ENTRIES) -> list[BatchEntry]:
    """The submissions in a zip file (see the module docstring for the naming convention).

    Parameters
    ----------
    data
        The zip file's bytes.
    exercise_id
        The exercise every file is for (allows flat ``<student_id>.py``); None: named by each path.
    known
        Valid exercise ids (default: the exercise folders).
    max_entry_bytes, max_total_bytes, max_entries
        Limits on one file's size, all files' expanded size and the number of files. Sizes are
        enforced while inflating, so a zip whose headers understate them (a zip bomb) cannot
        expand past them.

    Returns
    -------
    list of BatchEntry
        In the zip's order.

    Raises
    ------
    BatchError
        (a ValueError) Not a zip, no submissions, or any bad entry: path traversal, absolute
        paths, non-.py files, unknown exercise, bad ids, oversize or suspiciously compressed
        entries, encrypted entries, duplicate student/exercise pairs -- every problem listed.
    """
    ids = _known(exercise_id, known)
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
    except (zipfile.BadZipFile, ValueError) as exc:
        raise BatchError(f"file: not a zip archive ({exc})") from None
    with zf:
        infos = zf.infolist()
        if len(infos) > max_entries:
            raise BatchError(f"file: the zip holds {len(infos)} entries; at most {max_entries} are allowed")
        problems: list[str] = []
        found: list[BatchEntry] = []
        total = 0
        names = [[p for p in i.filename.replace("\\", "/").split("/") if p not in ("", ".")] for i in infos
                 if not i.is_dir()]
        wrapper = _wrapper((p for p in names if p and not _ignored(p)), ids)
        for info in infos:
            raw = info.filename
            if info.is_dir():
                continue
            name = raw.replace("\\", "/")
            parts = [p for p in name.split("/") if p not in ("", ".")]
            if (name.startswith("/") or re.match(r"^[A-Za-z]:", name) or ".." in parts or "\\" in raw
                    or "\x00" in raw):
                problems.append(f"{raw}: unsafe path (absolute, a drive letter, '..' or a backslash); "
                                "use plain relative names")
                continue
            if not parts or _ignored(parts):
                continue
            if stat.S_ISLNK(info.external_attr >> 16):
                problems.append(f"{raw}: symbolic links are not accepted")
                continue
            if info.flag_bits & 0x1:
                problems.append(f"{raw}: encrypted entries are not accepted")
                continue
            where = _classify(raw, parts, ids, exercise_id, wrapper)
            if isinstance(where, str):
                problems.append(where)
                continue
            if info.file_size > max_entry_bytes:
                problems.append(f"{raw}: {info.file_size} bytes; a submission may have at most "
                                f"{max_entry_bytes} bytes")
                continue
            if info.file_size > 1000 and info.file_size > MAX_RATIO * max(1, info.compress_size):
                problems.append(f"{raw}: compressed {info.file_size / max(1, info.compress_size):.0f}:1, "
                                "far more than source code compresses (a zip bomb?)")
                continue
            try:
                with zf.open(info) as fh:
                    body = fh.read(max_entry_bytes + 1)  # never inflate more than the limit
            except (zipfile.BadZipFile, NotImplementedError, RuntimeError, OSError, EOFError) as exc:
                problems.append(f"{raw}: cannot be read ({exc})")
                continue
            if len(body) > max_entry_bytes:
                problems.append(f"{raw}: larger than {max_entry_bytes} bytes once expanded (its header says "
                                f"{info.file_size}: a zip bomb?)")
                continue
            total += len(body)
            if total > max_total_bytes:
                raise BatchError(f"file: the zip expands to more than {max_total_bytes} bytes")
            text = _decode(body, raw)
            if isinstance(text, BatchError):
                problems.extend(text.problems)
                continue
            student, ex = where
            found.append(BatchEntry(student, ex, raw, text))
    problems += _duplicates(found)
    if problems:
        raise BatchError(f"file: {len(problems)} problem(s) in the zip; nothing was graded", problems)
    if not found:
        raise BatchError("file: the zip holds no submissions (.py files named as the convention says)")
    return found


def scan_dir(path: str | os.PathLike[str], exercise_id: str | None = None, *,
             known: Iterable[str] | None = None, max_entry_bytes: int = MAX_SOURCE_BYTES) -> list[BatchEntry]:
    """The submissions in a folder on the server, with the zip's naming convention.

    ``submitted_at`` is each file's modification time. Symbolic links are not
    followed (a link could point at files the grader must not read).

    Raises
    ------
    BatchError
        No such folder, no submissions, or bad names / sizes / duplicates (all listed).
    """
    root = Path(path)
    if not root.is_dir():
        raise BatchError(f"DIR: {str(path)!r} is not a folder")
    ids = _known(exercise_id, known)
    files: list[tuple[Path, str, list[str]]] = []
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith(".") and d not in _JUNK_DIRS)
        for fn in sorted(filenames):
            full = Path(dirpath) / fn
            rel = full.relative_to(root).as_posix()
            parts = list(PurePosixPath(rel).parts)
            if not _ignored(parts):
                files.append((full, rel, parts))
    wrapper = _wrapper((parts for _, _, parts in files), ids)
    problems: list[str] = []
    found: list[BatchEntry] = []
    for full, rel, parts in files:
        if full.is_symlink():
            problems.append(f"{rel}: symbolic links are not followed")
            continue
        where = _classify(rel, parts, ids, exercise_id, wrapper)
        if isinstance(where, str):
            problems.append(where)
            continue
        st = full.stat()
        if st.st_size > max_entry_bytes:
            problems.append(f"{rel}: {st.st_size} bytes; a submission may have at most {max_entry_bytes} bytes")
            continue
        text = _decode(full.read_bytes(), rel)
        if isinstance(text, BatchError):
            problems.extend(text.problems)
            continue
        found.append(BatchEntry(where[0], where[1], rel, text, submitted_at=st.st_mtime))
    problems += _duplicates(found)
    if problems:
        raise BatchError(f"DIR: {len(problems)} problem(s) in {str(path)!r}; nothing was graded", problems)
    if not found:
        raise BatchError(f"DIR: {str(path)!r} holds no submissions (.py files named as the convention says)")
    return found


# -- the job ---------------------------------------------------------------------
def _params(e: BatchEntry) -> dict[str, Any]:
    d = asdict(e)
    d.pop("source")
    return d


def submit_batch(executor: Any, entries: Sequence[BatchEntry], label: str = "", *,
                 purpose: str = "batch") -> str:
    """Queue a grading job, one item per entry; returns the job id at once.

    Parameters
    ----------
    executor
        Any :class:`app.jobs.JobExecutor` (local pool or Celery).
    entries
        The submissions (an upload's pairs are unique -- :func:`parse_zip` checks that --
        a regrade may hold several submissions of one student).
    label
        Free text kept in the job's spec (e.g. the upload's file name).
    purpose
        ``"batch"`` (an upload) or ``"regrade"`` (stored submissions graded again).

    Raises
    ------
    BatchError
        No entries, or unknown exercises.
    """
    from app.jobs import JobSpec  # the course layer sits above the job machinery

    if not entries:
        raise BatchError("entries: the batch is empty")
    known = set(list_exercises())
    unknown = sorted({e.exercise_id for e in entries} - known)
    if unknown:
        raise BatchError(f"entries: unknown exercise(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    exercises = sorted({e.exercise_id for e in entries})
    limit = max(load_exercise(x).meta.time_limit for x in exercises) + TIME_MARGIN_S
    items = [(_params(e), {"entry": asdict(e)}) for e in entries]
    spec = {"purpose": purpose, "label": label, "exercises": exercises, "count": len(entries)}
    return executor.submit(JobSpec("grading", GRADING_TASK, items, spec=spec, time_limit_s=limit))


def regrade(executor: Any, entries: Sequence[BatchEntry], label: str = "") -> str:
    """Grade stored submissions again (e.g. after an exercise's checks changed); the job id.

    The entries carry their ``submission_id``; a student may have several
    submissions of one exercise here, unlike in an upload.
    """
    return submit_batch(executor, entries, label, purpose="regrade")


def grade_entry_task(payload: Mapping[str, Any]) -> dict[str, Any]:
    """Worker task: grade one entry; ``{"status": "graded", "metrics": {"report": full report dict}}``.

    The report is the full (instructor) view; callers derive the student
    view with :meth:`Report.for_student`. An exception here (the grader's
    own fault, never the submission's) fails the item with its message.
    """
    from app.grading.grade import grade

    e = payload["entry"]
    # One lane: the pool's (or Celery's) other processes grade other items on the other cores.
    report = grade(load_exercise(e["exercise_id"], variant=e.get("variant") or None), e["source"], workers=1)
    return {"status": GRADED, "message": f"{report.score:g} / {report.max_score:g}",
            "metrics": {"report": report.to_dict()}}


#: The report back from its stored dict form (:meth:`Report.from_dict`).
report_from_dict = Report.from_dict


def batch_results(store: Any, job_id: str) -> list[tuple[dict[str, Any], Optional[dict[str, Any]], str, str]]:
    """Every item of a grading job: ``(entry, report, status, message)`` in the batch's order.

    ``entry`` is the :class:`BatchEntry` as a dict (with its source),
    ``report`` the full report dict (None unless the status is ``"graded"``);
    status is ``graded``, ``failed`` (the grader could not grade it; message
    says why), ``cancelled``, or ``pending``/``running`` while the job runs.

    Raises
    ------
    LookupError
        For an unknown job or one that is not a grading job.
    """
    job = store.get_job(job_id)
    if job is None or job.kind != "grading":
        raise LookupError(f"job_id: no grading job {job_id!r}")
    out = []
    for it in store.items(job_id):
        entry = dict((it.payload or {}).get("entry") or it.params)
        report = (it.metrics or {}).get("report") if it.status == GRADED else None
        out.append((entry, report, it.status, it.message))
    return out


def gradebook_rows(results: Sequence[tuple[Mapping[str, Any], Optional[Mapping[str, Any]], str, str]],
                   max_score: float, roster: Mapping[str, Mapping[str, str]] | None = None) -> list[dict[str, Any]]:
    """Gradebook rows (:data:`app.grading.export.GRADEBOOK_FIELDS`) of a one-exercise batch.

    One row per student: the roster's students first, in its order (a student
    without a graded file gets empty scores rather than a made-up 0), then any
    student not on the roster, by id, with empty names. No late penalty: a
    batch has no due date (assignments apply theirs in the course gradebook).

    Parameters
    ----------
    results
        :func:`batch_results` of the job.
    max_score
        The exercise's maximum, for the rows without a report.
    roster
        student_id -> {"student_id", "last_name", "first_name", "email"}.

    Raises
    ------
    ValueError
        If the results span several exercises.
    """
    from app.grading.export import gradebook_row

    exercises = {e["exercise_id"] for e, *_ in results}
    if len(exercises) > 1:
        raise ValueError(f"results: a gradebook of one batch needs one exercise, got {sorted(exercises)}")
    roster = roster or {}
    graded = {e["student_id"]: report_from_dict(r) for e, r, *_ in results if r is not None}
    blank = {"student_id": "", "last_name": "", "first_name": "", "email": ""}
    order = list(roster) + sorted(({e["student_id"] for e, *_ in results} | set(graded)) - set(roster))
    rows = []
    for sid in order:
        student = {**blank, **roster.get(sid, {}), "student_id": sid}
        if sid in graded:
            rows.append(gradebook_row(graded[sid], student))
        else:
            rows.append({**student, "raw_score": "", "late_submission_penalty": "", "score": "",
                         "max_score": max_score})
    return rows


def entries_from_job(store: Any, job_id: str) -> list[BatchEntry]:
    """The entries a grading job was made of (to regrade a whole batch)."""
    fields = BatchEntry.__dataclass_fields__
    return [BatchEntry(**{k: v for k, v in e.items() if k in fields}) for e, *_ in batch_results(store, job_id)]


def batch_progress(executor: Any, job_id: str) -> Optional[dict[str, Any]]:
    """``{"status", "done", "failed", "total", "elapsed_s", "remaining_s"}`` of a job; None if unknown."""
    p = executor.progress(job_id)
    if p is None:
        return None
    return {"status": p.status, "done": p.done, "failed": p.failed, "total": p.total,
            "elapsed_s": round(p.elapsed_s, 3),
            "remaining_s": None if p.remaining_s is None else round(p.remaining_s, 3)}


def wait(executor: Any, job_id: str, timeout: float = 3600.0, poll: float = 0.2,
         on_progress: Any = None) -> Any:
    """Block until a job ends (done, failed, cancelled); its last :class:`~app.jobs.JobProgress`."""
    deadline = time.monotonic() + timeout
    while True:
        p = executor.progress(job_id)
        if p is None:
            raise LookupError(f"job_id: no job {job_id!r}")
        if on_progress is not None:
            on_progress(p)
        if p.status in ("done", "failed", "cancelled"):
            return p
        if time.monotonic() > deadline:
            raise TimeoutError(f"job {job_id} still {p.status} after {timeout:g} s ({p.done}/{p.total})")
        time.sleep(poll)
