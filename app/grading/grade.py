"""Grading one submission: load it in fresh processes (one per simulating check), run the checks, build the report."""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Callable, Optional

from app.grading.checks import run_check
from app.grading.exercise import Exercise, load_exercise
from app.grading.report import CheckResult, Report
from app.grading.runner import GradingUnavailable, Runner, StudentCodeError, default_runner
from app.settings import SandboxSettings

__all__ = ["grade", "grade_file"]

#: Check types that simulate with the student's code in the loop (one process each).
SIMULATING = {"critically_damped_response", "tracking", "cartesian_critically_damped", "lyapunov_converges"}

#: Largest submission accepted, in bytes.
MAX_SOURCE_BYTES = 200_000


_in_flight = 0  # gradings of this process now running (they share its cores)
_in_flight_lock = threading.Lock()


def _cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def auto_lanes(in_flight: int, cores: int, most: int) -> int:
    """Lanes for a grading that starts while ``in_flight`` gradings (itself included) run on ``cores``.

    Each lane keeps one sandboxed worker busy, and each lane beyond the first costs a worker start
    (0.3 s of CPU, mostly numpy's import) that only pays off while a core would otherwise be idle: so
    a grading alone gets ``most`` lanes, and gradings side by side share the cores (at least one each).
    """
    return max(1, min(most, cores // max(1, in_flight)))


def _fail_all(exercise: Exercise, message: str, start: float, load_error: str | None,
              checks: list | None = None) -> Report:
    checks = tuple(CheckResult(c.name, c.type, 0.0, c.points, False, message, c.visibility)
                   for c in (exercise.checks if checks is None else checks))
    return Report(exercise.id, exercise.meta.title, checks, round(time.monotonic() - start, 3), load_error,
                  _variant(exercise))


def _variant(exercise: Exercise) -> dict[str, float] | None:
    """The numbers a report records: a student's variant's; None for the book's (as a submission's ``variant``)."""
    return None if exercise.is_book_variant else dict(exercise.variant)


def grade(exercise: Exercise | str, source: str, runner: Runner | None = None,
          time_limit: float | None = None, only: list[str] | None = None, workers: int | None = None,
          progress: Callable[[int, int, Optional[str]], None] | None = None) -> Report:
    """Grade ``source`` (the student's Python file as text) against an exercise.

    The student's code runs in separate processes (see the comment in the
    body for how checks share them); the checks share the submission's time budget
    (``time_limit``, default the exercise's). The same source always gets
    the same report (sampling is seeded per check), apart from timings.

    Never raises because of the submission: syntax errors, exceptions,
    NaN, wrong shapes and time-outs become failed checks with the reason.
    Fails closed when the runner cannot run student code at all (no
    confinement, a sandbox fault): :class:`GradingUnavailable` is raised and
    no report is made, so nothing can be recorded as a score.
    ``only`` restricts grading to the checks with these names (for tests
    and for a quick "run the visible checks" button). ``workers`` groups of
    checks run at a time, each in its own sandboxed worker; default
    (``None``): :func:`auto_lanes` of LAB_GRADING_LANES, the gradings this
    process is running and its cores. ``progress(done, total, name)``, if given, is
    called as each check starts (``name``: that check) and once at the end
    (``name`` None), from the grading threads; it must be quick and not raise.
    """
    ex = load_exercise(exercise) if isinstance(exercise, str) else exercise
    runner = runner or default_runner()
    start = time.monotonic()
    budget = ex.meta.time_limit if time_limit is None else time_limit
    if len(source.encode()) > MAX_SOURCE_BYTES:
        return _fail_all(ex, f"the file is larger than {MAX_SOURCE_BYTES // 1000} kB", start, "file too large")
    checks = [c for c in ex.checks if only is None or c.name in only]
    if only is not None and len(checks) != len(set(only)):
        known = ", ".join(repr(c.name) for c in ex.checks)
        raise ValueError(f"only: unknown check name(s) in {only}; known: {known}")

    def run_one(check: Any, session: Any) -> CheckResult:
        left = budget - (time.monotonic() - start)
        if left <= 0:
            return CheckResult(check.name, check.type, 0.0, check.points, False,
                               f"not run: the submission's time limit of {budget:g} s was used up", check.visibility)
        missing = [f for f in check.uses() if f not in session.defined]
        if missing:
            sigs = {f.name: f.signature for f in ex.functions}
            names = ", ".join(sigs.get(m, f"{m}()") for m in missing)
            return CheckResult(check.name, check.type, 0.0, check.points, False,
                               f"your file does not define {names}", check.visibility)
        return run_check(check, ex, session, left)

    def run_group(group: list[Any], session: Any) -> tuple[list[CheckResult], Any | None]:
        """The group's checks on ``session``, in order; returns the results and the session, or None
        once it was closed (a timeout or crash: the rest of the group gets a fresh process)."""
        out = []
        for check in group:
            if session is None:
                session = runner.start(source, timeout=max(1e-3, budget - (time.monotonic() - start)))
            result = run_check_safely(check, session)
            out.append(result)
            if result.details.get("reason") in ("timeout", "crashed"):
                session.close()  # the process is gone or stuck: the next check gets a fresh one
                session = None
        return out, session

    def fresh(session: Any | None) -> Any:
        """A freshly loaded process for the next group: the session's worker forks anew (milliseconds)
        where the runner can, else a new process is started (a tenth of a second or more)."""
        left = max(1e-3, budget - (time.monotonic() - start))
        if session is not None:
            renew = getattr(session, "renew", None)
            if renew is not None:
                try:
                    renew(timeout=left)
                    return session
                except StudentCodeError:
                    session.close()  # (renew closed it already on most failures)
                    raise
            session.close()
        return runner.start(source, timeout=left)

    pending: list[list[Any]] = []  # groups not yet taken by a lane, in order
    pending_lock = threading.Lock()
    by_name: dict[str, CheckResult] = {}

    def fail_group(group: list[Any], message: str, **details: Any) -> None:
        for check in group:
            by_name.setdefault(check.name, CheckResult(check.name, check.type, 0.0, check.points, False, message,
                                                       check.visibility, details=dict(details)))

    def lane(session: Any | None) -> None:
        """Take groups until none is left, each on a fresh process of this lane's worker."""
        used = False  # whether ``session`` has served a group (then it is renewed before the next)
        try:
            while True:
                with pending_lock:
                    if not pending:
                        return
                    group = pending.pop(0)
                try:
                    if session is None or used:
                        session = fresh(session)
                    used = True
                    results, session = run_group(group, session)
                    for r in results:
                        by_name[r.name] = r
                except StudentCodeError as exc:  # e.g. a fresh process did not load in time
                    session = None
                    fail_group(group, str(exc))
                except GradingUnavailable:  # the sandbox broke down mid-way: a partial report would be wrong
                    raise
                except Exception as exc:  # noqa: BLE001 - a runner fault must not sink the other checks
                    if session is not None:
                        session.close()
                    session = None
                    fail_group(group, "the grader could not run this check (not your fault; please tell the "
                               "instructor)", error=f"{type(exc).__name__}: {exc}")
        finally:
            if session is not None:
                session.close()

    finished = [0]
    finished_lock = threading.Lock()

    def tell(name: Optional[str]) -> None:
        if progress is None:
            return
        try:
            progress(finished[0], len(checks), name)
        except Exception:  # noqa: BLE001 - a display hook must never cost a grade
            pass

    def run_check_safely(check: Any, session: Any) -> CheckResult:
        tell(check.name)
        try:
            return run_one(check, session)
        except StudentCodeError as exc:
            return CheckResult(check.name, check.type, 0.0, check.points, False, str(exc), check.visibility,
                               details={"reason": exc.kind})
        finally:
            with finished_lock:
                finished[0] += 1

    # Every simulating check starts from the freshly loaded module in a process of its own, so that
    # nothing a simulation did (a payload given to configure(), a dual-rate law's cache) carries over
    # into another. The process that loaded the file serves the first simulating check and then the
    # checks that only evaluate functions, in order. ``workers`` lanes run the groups side by side (the
    # grader mostly waits for the student's process); each lane keeps one sandboxed worker and gets a
    # fresh process for each further group by renewing it (a fork of the worker's clean parent, see
    # app.sandbox.protocol), not by starting another: a start, mostly numpy's import, costs as much CPU
    # as a simulation. A worker serves one submission only. Results do not depend on the order or the
    # lane because each check seeds its own sampling.
    simulating = [c for c in checks if c.type in SIMULATING]
    groups = [simulating[:1] + [c for c in checks if c.type not in SIMULATING]] + [[c] for c in simulating[1:]]
    groups = [g for g in groups if g]
    try:  # the first group's process doubles as the check that the file loads at all
        first = runner.start(source, timeout=budget)
    except StudentCodeError as exc:
        return _fail_all(ex, str(exc), start, str(exc), checks)
    except GradingUnavailable:
        raise
    except Exception as exc:  # noqa: BLE001 - the runner itself failed: not the student's fault, no score
        raise GradingUnavailable(f"the grader could not start the submission: {type(exc).__name__}: {exc}") from exc
    pending.extend(groups)
    global _in_flight
    with _in_flight_lock:
        _in_flight += 1
        running = _in_flight
    try:
        if workers is None:
            workers = auto_lanes(running, _cores(), SandboxSettings().grading_lanes)
        lanes = max(1, min(workers, len(groups)))
        if lanes == 1:
            lane(first)  # (in this thread: a pool of one would only add a hand-over)
        else:
            with ThreadPoolExecutor(max_workers=lanes) as pool:
                futures = [pool.submit(lane, first if i == 0 else None) for i in range(lanes)]
                try:
                    for fut in futures:
                        fut.result()
                except GradingUnavailable:
                    with pending_lock:
                        pending.clear()  # the other lanes stop after their current check
                    raise
    finally:
        with _in_flight_lock:
            _in_flight -= 1
    results = [by_name[c.name] for c in checks]
    finished[0] = len(checks)
    tell(None)
    return Report(ex.id, ex.meta.title, tuple(results), round(time.monotonic() - start, 3), variant=_variant(ex))


def grade_file(exercise: Exercise | str, path: str | Path, runner: Runner | None = None) -> Report:
    """:func:`grade` on a file (the exercise is looked up first, so an unknown id is reported as such)."""
    ex = load_exercise(exercise) if isinstance(exercise, str) else exercise
    return grade(ex, Path(path).read_text(errors="replace"), runner)
