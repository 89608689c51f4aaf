"""Command line.

* ``python -m app [--host H --port P]`` or ``python -m app serve [--host H --port P]`` -- the web server
  (uvicorn, 127.0.0.1:8000);
* ``python -m app simulate SCENARIO.json --out RESULT.json`` -- one run, result as JSON;
* ``python -m app sweep SWEEP.json --out results.csv`` -- a parameter sweep on local worker processes;
* ``python -m app grade EXERCISE SUBMISSION.py [--format text|gradescope|prairielearn]`` -- autograde a file.
* ``python -m app grade-batch EXERCISE DIR --out grades.csv [--roster R.csv] [--workers N] [--assignment ID]`` -- a
  whole class (with ``--assignment``: each student graded on their own numbers when it has variants on);
* ``python -m app jobs list|show|resume|retry [JOB_ID]`` -- inspect a database's jobs, resume stalled ones,
  retry failed items;
* ``python -m app db upgrade|current|revision`` -- migrate the database's schema to this version's
  (the server does it when it starts), show its revision, write a new migration (developers);
* ``python -m app settings`` -- every LAB_* setting with its default and meaning (docs/settings.md).

Exit status: 0 done, 1 not full marks / failed items, 2 bad input, 3 the machine cannot do it
(no writable storage, no sandbox for student code, a grade-batch that made no progress for LAB_STALL_S).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from pydantic import ValidationError


def _print_validation(source: str, what: str, exc: ValidationError) -> None:
    print(f"{source} is not a valid {what}:", file=sys.stderr)
    for err in exc.errors():
        loc = ".".join(str(x) for x in err["loc"]) or "(document)"
        print(f"  {loc}: {err['msg']}", file=sys.stderr)


def _simulate(args: argparse.Namespace) -> int:
    from app.sim.results import result_to_dict
    from app.sim.scenario import Scenario, run_scenario

    try:
        text = Path(args.scenario).read_text()
    except OSError as exc:
        print(f"cannot read {args.scenario}: {exc.strerror}", file=sys.stderr)
        return 2
    try:
        scenario = Scenario.model_validate_json(text)
    except ValidationError as exc:
        _print_validation(args.scenario, "scenario", exc)
        return 2
    result = run_scenario(scenario)
    data = result_to_dict(result, max_points=args.max_points)
    data["scenario"] = scenario.model_dump(mode="json")
    out = json.dumps(data)
    if args.out:
        Path(args.out).write_text(out)
    else:
        sys.stdout.write(out + "\n")
    m = data["metrics"]
    print(f"{result.status}: {len(result.t)} ticks, rms error {m.get('rms_error_total', float('nan')):.3g}"
          + (f" -- {result.message}" if result.message else ""), file=sys.stderr)
    return 0 if result.ok else 1


#: Exit status when the machine cannot do the work (no writable storage, no sandbox): not the input's fault.
EXIT_UNAVAILABLE = 3


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from app.main import create_app
    from app.settings import Settings
    from app.store import Store
    from app.store.preflight import StorageError, check_database, check_folder, describe_db_error
    from app.store.writer_lock import check_free

    overrides = {k: v for k, v in (("host", args.host), ("port", args.port)) if v is not None}
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        _print_validation("the environment (LAB_* variables) or the command line", "setting", exc)
        return 2
    # The storage first, with a one-line answer: uvicorn would print a long traceback from the lifespan.
    try:
        check_folder(settings.resolved_data_dir())
        try:
            store = Store(settings.database_url, settings.database_schema)
        except Exception as exc:  # noqa: BLE001 - reported in one line, whatever the driver raised
            raise StorageError(describe_db_error(settings.database_url, exc)) from None
        try:
            check_free(store.url)  # one server per SQLite file
            check_database(store)
        finally:
            store.close()
    except StorageError as exc:
        print(f"cannot start: {exc}", file=sys.stderr)
        return EXIT_UNAVAILABLE
    # uvicorn trusts X-Forwarded-For from 127.0.0.1 by default, which would let anything behind a local
    # proxy pick its own client address (and dodge the per-address sign-in limit): only listed proxies.
    trusted = ",".join(x.strip() for x in settings.trusted_proxies.split(",") if x.strip())
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level=args.log_level,
                proxy_headers=bool(trusted), forwarded_allow_ips=trusted or None)
    return 0


class _Progress:
    """A one-line progress bar on a terminal, occasional plain lines otherwise."""

    def __init__(self, total: int, stream: Any = None):
        # sys.stderr looked up now, not when the module was imported (it may have been replaced since)
        stream = sys.stderr if stream is None else stream
        self.total, self.stream = total, stream
        self.tty = stream.isatty()
        self._last = -1.0
        self._shown: tuple[int, int] | None = None

    def update(self, done: int, failed: int, elapsed: float, remaining: float | None) -> None:
        now = time.monotonic()
        if not self.tty and ((now - self._last < 5.0 and done < self.total) or self._shown == (done, failed)):
            return
        self._last, self._shown = now, (done, failed)
        width = 30
        filled = int(width * done / self.total) if self.total else width
        eta = f", ~{remaining:.0f} s left" if remaining is not None and done < self.total else ""
        line = (f"[{'#' * filled}{'.' * (width - filled)}] {done}/{self.total} runs"
                f"{f', {failed} failed' if failed else ''}, {elapsed:.1f} s{eta}")
        if self.tty:
            self.stream.write("\r" + line.ljust(78))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")


class _Stalled(RuntimeError):
    """A followed job made no progress for the stall time."""


def _follow(executor: Any, job_id: str, total: int, pool: Any = None, stall_s: float | None = None) -> bool:
    """Show a job's progress until it ends, then shut the executor (and pool) down.

    Returns False when the user pressed Ctrl-C (the job is cancelled first). With ``stall_s``, raises
    :class:`_Stalled` when no item finished for that long (the job is left as it is).
    """
    bar = _Progress(total)
    cancelled = False
    last_done, last_change = -1, time.monotonic()
    try:
        while True:
            p = executor.progress(job_id)
            assert p is not None
            bar.update(p.done, p.failed, p.elapsed_s, p.remaining_s)
            if p.status in ("done", "failed", "cancelled"):
                break
            now = time.monotonic()
            if p.done != last_done:
                last_done, last_change = p.done, now
            elif stall_s is not None and now - last_change > stall_s:
                raise _Stalled(f"no progress for {stall_s:g} s ({p.done}/{p.total} done)")
            time.sleep(0.2)
    except KeyboardInterrupt:
        executor.cancel(job_id)
        cancelled = True
    finally:
        bar.close()
        executor.shutdown()
        if pool is not None:
            pool.shutdown()
    if cancelled:
        print("cancelled", file=sys.stderr)
    return not cancelled


def _sweep(args: argparse.Namespace) -> int:
    import tempfile

    from app.api.results import results_csv, run_record
    from app.jobs import JobSpec, LocalJobExecutor, LocalProcessPool
    from app.jobs.sweep import SweepError, SweepRequest, expand_sweep
    from app.jobs.tasks import SWEEP_RUN_TASK
    from app.settings import Settings
    from app.store import Store

    try:
        text = Path(args.sweep).read_text()
    except OSError as exc:
        print(f"cannot read {args.sweep}: {exc.strerror}", file=sys.stderr)
        return 2
    try:
        request = SweepRequest.model_validate_json(text)
    except ValidationError as exc:
        _print_validation(args.sweep, "sweep", exc)
        return 2
    settings = Settings()
    workers = args.workers or settings.workers
    try:
        runs = expand_sweep(request, settings.max_sweep_runs, settings.max_ticks)
    except SweepError as exc:
        print(f"{args.sweep} is not a valid sweep:", file=sys.stderr)
        for loc, msg in exc.errors:
            print(f"  {'.'.join(map(str, loc))}: {msg}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="lab-sweep-") as tmp:
        store = Store(args.database or f"sqlite:///{tmp}/sweep.db")
        store.create_all()
        pool = LocalProcessPool(workers, prestart=True)
        executor = LocalJobExecutor(store, pool, args.time_limit or settings.run_time_limit_s)
        executor.start()
        job_id = executor.submit(JobSpec("sweep", SWEEP_RUN_TASK, [(r.params, {"scenario": r.scenario}) for r in runs],
                                         spec=request.model_dump(mode="json", exclude_unset=True)))
        if not _follow(executor, job_id, len(runs), pool):
            return 130
        items = store.items(job_id)
        store.close()
    if args.out and args.out.endswith(".json"):
        Path(args.out).write_text(json.dumps([run_record(it) for it in items]))
    elif args.out:
        Path(args.out).write_text(results_csv(items))
    else:
        sys.stdout.write(results_csv(items))
    failed = sum(it.status == "failed" for it in items)
    counts: dict[str, int] = {}
    for it in items:
        counts[it.status] = counts.get(it.status, 0) + 1
    print(", ".join(f"{v} {k}" for k, v in sorted(counts.items())), file=sys.stderr)
    return 1 if failed else 0


def _grade(args: argparse.Namespace) -> int:
    """``grade EXERCISE SUBMISSION.py``: grade a file; exit status 0 only with full marks."""
    from app.grading import ExerciseNotFound, GradingUnavailable, grade_file
    from app.grading.export import to_gradescope, to_prairielearn

    try:
        report = grade_file(args.exercise, args.submission)
    except ExerciseNotFound as exc:
        print(exc, file=sys.stderr)
        return 2
    except GradingUnavailable as exc:  # no score at all: the machine, not the file, is at fault
        print(f"not graded: {exc.reason}", file=sys.stderr)
        return EXIT_UNAVAILABLE
    except OSError as exc:
        print(f"cannot read {args.submission}: {exc.strerror}", file=sys.stderr)
        return 2
    if args.view == "student":
        report = report.for_student()
    if args.format == "gradescope":
        sys.stdout.write(json.dumps(to_gradescope(report), indent=1) + "\n")
    elif args.format == "prairielearn":
        sys.stdout.write(json.dumps(to_prairielearn(report), indent=1) + "\n")
    else:
        sys.stdout.write(report.to_text() + "\n")
    return 0 if report.score == report.max_score else 1


def _with_assignment_variants(entries: list[Any], assignment_id: str, exercise_id: str) -> list[Any]:
    """The entries with each student's numbers under the server's assignment ``assignment_id`` (its database,
    LAB_DATABASE_URL, and its variant secret, in LAB_DATA_DIR), from each file's student id.

    Raises
    ------
    ValueError
        No such assignment, or the exercise is not in it (the message says which).
    """
    from dataclasses import replace

    from app.course.variants import student_variant
    from app.settings import Settings
    from app.store import Store
    from app.store.course_models import AssignmentRow
    from sqlalchemy import select
    from sqlalchemy.orm import Session

    settings = Settings()
    store = Store(settings.database_url, settings.database_schema)
    try:
        store.create_all()
        with Session(store.engine) as s:
            a = s.get(AssignmentRow, assignment_id)
            known = sorted(s.scalars(select(AssignmentRow.id)))
        if a is None:
            raise ValueError(f"--assignment: no assignment {assignment_id!r} in {settings.database_url}; "
                             f"known: {', '.join(known) or 'none'}")
        if exercise_id not in (a.exercises or []):
            raise ValueError(f"--assignment: {exercise_id} is not in assignment {assignment_id!r} "
                             f"(it has {', '.join(a.exercises or [])})")
        data_dir = settings.resolved_data_dir()
        return [replace(e, variant=student_variant(data_dir, a, exercise_id, e.student_id)) for e in entries]
    finally:
        store.close()


def _grade_batch(args: argparse.Namespace) -> int:
    """``grade-batch EXERCISE DIR --out grades.csv``: grade a folder of submissions on the job machinery."""
    import tempfile

    from app.course.batch import (BatchError, batch_results, gradebook_rows, report_from_dict, scan_dir,
                                  submit_batch)
    from app.grading import ExerciseNotFound, load_exercise
    from app.grading.export import to_gradescope, to_prairielearn, write_gradebook
    from app.jobs import LocalJobExecutor, LocalProcessPool
    from app.settings import Settings
    from app.store import Store

    if args.workers is not None and args.workers < 1:
        print(f"--workers must be at least 1, got {args.workers}", file=sys.stderr)
        return 2
    try:
        exercise = load_exercise(args.exercise)
        entries = scan_dir(args.dir, args.exercise)
    except (ExerciseNotFound, BatchError) as exc:
        print(exc, file=sys.stderr)
        return 2
    if args.assignment:
        try:
            entries = _with_assignment_variants(entries, args.assignment, args.exercise)
        except ValueError as exc:
            print(exc, file=sys.stderr)
            return 2
    roster: dict[str, dict[str, str]] = {}
    if args.roster:
        from app.course.auth import RosterError, parse_roster

        try:
            students = parse_roster(Path(args.roster).read_text(encoding="utf-8-sig"))
        except OSError as exc:
            print(f"cannot read {args.roster}: {exc.strerror}", file=sys.stderr)
            return 2
        except RosterError as exc:
            print(f"{args.roster} is not a valid roster: {exc}", file=sys.stderr)
            return 2
        roster = {s.student_id: {"student_id": s.student_id, "last_name": s.last_name,
                                 "first_name": s.first_name, "email": s.email} for s in students}
    settings = Settings()
    if args.backend == "local":
        from app.grading import grading_availability

        status = grading_availability(refresh=True)
        if not status["available"]:
            print(f"nothing graded: {status['reason']}", file=sys.stderr)
            return EXIT_UNAVAILABLE
    with tempfile.TemporaryDirectory(prefix="lab-grade-batch-") as tmp:
        url = args.database or (settings.database_url if args.backend == "celery" else f"sqlite:///{tmp}/batch.db")
        store = Store(url, settings.database_schema if args.database is None and args.backend == "celery" else None)
        store.create_all()
        pool = None
        if args.backend == "celery":
            from app.jobs import CeleryJobExecutor

            executor = CeleryJobExecutor(store)
            executor.start()  # sweeps expired leases: items of a killed worker are sent again
        else:
            pool = LocalProcessPool(args.workers or settings.workers, prestart=True)
            executor = LocalJobExecutor(store, pool)
            executor.start()
        try:
            job_id = submit_batch(executor, entries, label=f"grade-batch {args.exercise} {args.dir}")
        except RuntimeError as exc:  # the Celery broker is unreachable: the machine's fault, not the files'
            print(f"nothing graded: {exc}", file=sys.stderr)
            executor.shutdown()
            store.close()
            return EXIT_UNAVAILABLE
        stall_s = args.stall_timeout if args.stall_timeout is not None else settings.stall_s
        try:
            if not _follow(executor, job_id, len(entries), pool, stall_s=stall_s):
                return 130
        except _Stalled as exc:
            _report_stall(store, job_id, entries, str(exc), args.backend)
            store.close()
            return EXIT_UNAVAILABLE
        results = batch_results(store, job_id)
        store.close()
    failed = [f"{e['filename']}: {status}: {message}" for e, r, status, message in results if r is None]
    graded = {e["student_id"]: report_from_dict(r) for e, r, _, _ in results if r is not None}
    rows = gradebook_rows(results, exercise.max_score, roster)
    text = write_gradebook(rows)
    if args.out:
        Path(args.out).write_text(text)
    else:
        sys.stdout.write(text)
    if args.results_dir:
        base = Path(args.results_dir)
        for fmt, conv in (("gradescope", to_gradescope), ("prairielearn", to_prairielearn)):
            (base / fmt).mkdir(parents=True, exist_ok=True)
            for sid, rep in graded.items():
                (base / fmt / f"{sid}__{args.exercise}.json").write_text(json.dumps(conv(rep), indent=1))
    unknown = sorted(set(graded) - set(roster)) if roster else []
    missing = [sid for sid in roster if sid not in graded]
    mean = sum(r.score for r in graded.values()) / len(graded) if graded else 0.0
    print(f"{len(graded)} graded (mean {mean:.3g} / {exercise.max_score:g}), {len(failed)} failed"
          + (f", {len(missing)} on the roster without a graded file" if missing else "")
          + (f", {len(unknown)} not on the roster: {', '.join(unknown[:10])}" if unknown else ""), file=sys.stderr)
    for line in failed:
        print(f"  {line}", file=sys.stderr)
    return 1 if failed else 0


def _report_stall(store: Any, job_id: str, entries: Any, why: str, backend: str) -> None:
    """Say that a batch stalled and which items are not finished (who holds them, since when)."""
    now = time.time()
    left = [it for it in store.items(job_id) if not it.finished]
    print(f"stopped waiting: job {job_id} stalled, {why}; {len(left)} item(s) unfinished:", file=sys.stderr)
    for it in left[:50]:
        e = entries[it.idx] if it.idx < len(entries) else None
        name = getattr(e, "filename", None) or (it.params or {}).get("student_id", "")
        where = it.status
        if it.status == "running":
            where += f" on {it.lease_owner or 'an unknown worker'}"
            if it.started_at is not None:
                where += f" for {now - it.started_at:.0f} s"
            if it.lease_expires is not None:
                where += (f", lease expired {now - it.lease_expires:.0f} s ago" if it.lease_expires < now
                          else f", lease valid {it.lease_expires - now:.0f} s more")
        print(f"  item {it.idx} ({name}): {where}, attempt {it.attempts}", file=sys.stderr)
    if len(left) > 50:
        print(f"  ... and {len(left) - 50} more", file=sys.stderr)
    hint = ("are Celery workers running on this queue and database? The job stays in the database; "
            "workers started later will finish it" if backend == "celery" else "the local worker processes "
            "made no progress")
    print(f"  ({hint}; LAB_STALL_S or --stall-timeout sets how long to wait)", file=sys.stderr)


def _open_store(args: argparse.Namespace) -> Any:
    """The store of ``--database`` (default LAB_DATABASE_URL, LAB_DATABASE_SCHEMA); a StorageError if unreachable."""
    from app.settings import Settings
    from app.store import Store
    from app.store.preflight import StorageError, describe_db_error

    settings = Settings()
    url = args.database or settings.database_url
    try:
        store = Store(url, settings.database_schema if args.database is None else None)
        store.create_all()
    except Exception as exc:  # noqa: BLE001 - one line, whatever the driver raised
        raise StorageError(describe_db_error(url, exc)) from None
    return store


def _ago(t: float | None, now: float) -> str:
    if t is None:
        return "-"
    d = t - now
    return f"in {d:.0f} s" if d >= 0 else f"expired {-d:.0f} s ago"


def _item_name(it: Any) -> str:
    p = it.params if isinstance(it.params, dict) else {}
    name = p.get("filename") or ""
    who = p.get("student_id")
    if who and who not in name:
        name = f"{name} ({who})" if name else str(who)
    return name or json.dumps(it.params, default=str)[:40]


def _jobs(args: argparse.Namespace) -> int:
    """``jobs list|show|resume|retry``: inspect the jobs of a database, resume stalled ones, retry failed items."""
    from app.store.preflight import StorageError

    try:
        store = _open_store(args)
    except StorageError as exc:
        print(f"cannot open the job database: {exc}", file=sys.stderr)
        return EXIT_UNAVAILABLE
    try:
        return _jobs_command(args, store)
    finally:
        store.close()


def _jobs_command(args: argparse.Namespace, store: Any) -> int:
    now = time.time()
    if args.jobs_command == "list":
        jobs = store.list_jobs(limit=args.limit)
        if not jobs:
            print("no jobs", file=sys.stderr)
            return 0
        print(f"{'id':32}  {'kind':8}  {'backend':7}  {'state':11}  {'done':>5}  {'failed':>6}  {'running':>7}  "
              f"{'pending':>7}  {'stalled':>7}  total")
        for j in jobs:
            c = store.job_summary(j.id, now)
            graded = sum(v for k, v in c.items() if k not in ("pending", "running", "failed", "cancelled", "stalled"))
            print(f"{j.id:32}  {j.kind:8}  {j.backend or 'local':7}  {j.status:11}  {graded:>5}  "
                  f"{c.get('failed', 0):>6}  {c.get('running', 0):>7}  {c.get('pending', 0):>7}  "
                  f"{c['stalled']:>7}  {j.total}")
        return 0
    job = store.get_job(args.job_id)
    if job is None:
        print(f"no job {args.job_id!r} in {store.url.split('@')[-1]} (python -m app jobs list shows them)",
              file=sys.stderr)
        return 2
    if args.jobs_command == "show":
        c = store.job_summary(job.id, now)
        print(f"job {job.id}: {job.kind}, backend {job.backend or 'local'}, {job.status}, {job.done}/{job.total} "
              f"finished, {job.failed} failed, {c['stalled']} stalled" + (f" -- {job.error}" if job.error else ""))
        print(f"{'item':>4}  {'file / student':30}  {'state':9}  {'lease owner':40}  {'lease':22}  attempts  error")
        for it in store.items(job.id):
            error = it.message if it.status == "failed" else ""
            print(f"{it.idx:>4}  {_item_name(it)[:30]:30}  {it.status:9}  {(it.lease_owner or '-')[:40]:40}  "
                  f"{_ago(it.lease_expires, now):22}  {it.attempts:>8}  {error}")
        return 0
    backend = args.backend or (job.backend or "local")
    if args.jobs_command == "retry":
        try:
            idxs = store.retry_items(job.id, args.item)
        except ValueError as exc:  # cancelled
            print(exc, file=sys.stderr)
            return 2
        if not idxs:
            print(f"job {job.id}: {'none of those items' if args.item else 'no item'} has failed; nothing to retry",
                  file=sys.stderr)
            return 2
        print(f"job {job.id}: {len(idxs)} failed item(s) back to pending: {', '.join(map(str, idxs[:50]))}",
              file=sys.stderr)
        job = store.get_job(job.id)
    elif job.status == "cancelled":
        print(f"job {job.id} was cancelled; nothing to resume", file=sys.stderr)
        return 2
    return _run_job(store, job, backend, args)


def _run_job(store: Any, job: Any, backend: str, args: argparse.Namespace) -> int:
    """Run a job's claimable items: in this process's pool until the job ends (local), or send them (celery)."""
    from app.settings import Settings

    settings = Settings()
    if backend == "celery":
        from app.jobs import CeleryJobExecutor

        executor = CeleryJobExecutor(store)
        try:
            sent = executor.resume_job(job.id)
        except RuntimeError as exc:
            print(f"nothing sent: {exc}", file=sys.stderr)
            return EXIT_UNAVAILABLE
        finally:
            executor.shutdown()
        rec = store.get_job(job.id)
        print(f"job {job.id}: {len(sent)} item(s) sent to the Celery workers; now {rec.status}", file=sys.stderr)
        return 0
    from app.jobs import LocalJobExecutor, LocalProcessPool

    if args.workers is not None and args.workers < 1:
        print(f"--workers must be at least 1, got {args.workers}", file=sys.stderr)
        return 2
    if job.kind == "grading":
        from app.grading import grading_availability

        status = grading_availability(refresh=True)
        if not status["available"]:
            print(f"nothing graded: {status['reason']}", file=sys.stderr)
            return EXIT_UNAVAILABLE
    pool = LocalProcessPool(args.workers or settings.workers, prestart=True)
    executor = LocalJobExecutor(store, pool)
    executor.start()
    executor.adopt(job.id)
    stall_s = args.stall_timeout if args.stall_timeout is not None else settings.stall_s
    try:
        if not _follow(executor, job.id, job.total, pool, stall_s=stall_s):
            return 130
    except _Stalled as exc:
        _report_stall(store, job.id, [], str(exc), backend)
        return EXIT_UNAVAILABLE
    rec = store.get_job(job.id)
    print(f"job {job.id}: {rec.status}, {rec.done}/{rec.total} finished, {rec.failed} failed", file=sys.stderr)
    return 1 if rec.failed else 0


def _db(args: argparse.Namespace) -> int:
    """``db upgrade|current|revision``: the schema migrations of a database (app/store/migrate.py)."""
    import tempfile

    from app.settings import Settings
    from app.store import Store
    from app.store import migrate
    from app.store.preflight import StorageError, describe_db_error
    from app.store.writer_lock import acquire

    settings = Settings()
    if args.db_command == "revision":
        # The models against a scratch database at head, not the production one: writing a migration must not
        # depend on (or touch) a live database.
        with tempfile.TemporaryDirectory(prefix="lab-db-revision-") as tmp:
            store = Store(args.database or f"sqlite:///{tmp}/scratch.db")
            try:
                path = migrate.new_revision(store, args.message)
            finally:
                store.close()
        if path is None:
            print("the models and the migrations agree: nothing to write", file=sys.stderr)
            return 0
        print(f"wrote {path}: read it, and adjust what autogenerate cannot know (renames, data to move)",
              file=sys.stderr)
        return 0
    url = args.database or settings.database_url
    try:
        store = Store(url, settings.database_schema if args.database is None else None)
    except Exception as exc:  # noqa: BLE001 - one line, whatever the driver raised
        print(f"cannot open the database: {describe_db_error(url, exc)}", file=sys.stderr)
        return EXIT_UNAVAILABLE
    try:
        if args.db_command == "current":
            st = migrate.state(store)
            print(st.describe())
            return EXIT_UNAVAILABLE if st.unknown else 0 if st.at_head else 1
        # upgrade: a SQLite file is migrated only by the one process that may write it (no server running)
        lock = acquire(url)
        try:
            result = migrate.upgrade(store)
        finally:
            if lock is not None:
                lock.release()
        if not result.changed:
            print(f"already at {', '.join(result.after)} (head): nothing to do", file=sys.stderr)
        else:
            what = ("adopted the tables made before migrations (every row kept), "
                    if result.adopted else "created the tables, " if result.before is None else "")
            print(f"{what}upgraded from {', '.join(result.before or ()) or 'nothing'} to {', '.join(result.after)}",
                  file=sys.stderr)
        return 0
    except StorageError as exc:  # a newer revision, the SQLite file in use by a server
        print(f"cannot upgrade: {exc}" if args.db_command == "upgrade" else str(exc), file=sys.stderr)
        return EXIT_UNAVAILABLE
    except Exception as exc:  # noqa: BLE001 - the database refused: one line
        print(f"cannot use the database: {describe_db_error(url, exc)}", file=sys.stderr)
        return EXIT_UNAVAILABLE
    finally:
        store.close()


def _settings(args: argparse.Namespace) -> int:
    """``settings``: every LAB_* variable with its default and meaning (docs/settings.md is this output)."""
    from app.settings import settings_markdown

    sys.stdout.write(settings_markdown())
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m app", description="Nonlinear manipulator control lab "
                                     "(no command: serve the web app on 127.0.0.1:8000)",
                                     epilog="exit status: 0 done (full marks for grade), 1 not full marks or "
                                            "failed items, 2 bad input, 3 the machine cannot do it (no "
                                            "writable storage, no sandbox for student code)")
    # `python -m app --port 8080` serves like `python -m app serve --port 8080`
    parser.add_argument("--host", default=None, help="with no command: address to bind (default 127.0.0.1, "
                                                     "or LAB_HOST)")
    parser.add_argument("--port", type=int, default=None, help="with no command: port (default 8000, or LAB_PORT)")
    sub = parser.add_subparsers(dest="command")
    sim = sub.add_parser("simulate", help="run a scenario document and write the result as JSON")
    sim.add_argument("scenario", help="scenario JSON file")
    sim.add_argument("--out", help="result JSON file (default: standard output)")
    sim.add_argument("--max-points", type=int, default=None,
                     help="decimate the time series to this many samples (metrics stay full rate)")
    sim.set_defaults(func=_simulate)

    serve = sub.add_parser("serve", help="run the web server (settings from LAB_* environment variables)")
    serve.add_argument("--host", default=None, help="address to bind (default 127.0.0.1, or LAB_HOST)")
    serve.add_argument("--port", type=int, default=None, help="port (default 8000, or LAB_PORT)")
    serve.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"])
    serve.set_defaults(func=_serve)

    sweep = sub.add_parser("sweep", help="run a parameter sweep locally and write one row per run")
    sweep.add_argument("sweep", help="sweep JSON file: {base, grid | variations}, as POST /api/sweeps takes")
    sweep.add_argument("--out", help="results file: .csv (default) or .json; default: CSV on standard output")
    sweep.add_argument("--workers", type=int, default=None, help="worker processes (default: LAB_WORKERS or all cores)")
    sweep.add_argument("--time-limit", type=float, default=None, help="wall-clock limit per run [s]")
    sweep.add_argument("--database", default=None,
                       help="keep the job in this database URL (default: a temporary SQLite file)")
    sweep.set_defaults(func=_sweep)

    grd = sub.add_parser("grade", help="grade a submission file against an exercise (see app.grading)")
    grd.add_argument("exercise", help="exercise id, e.g. exercise_10_1 (a folder under exercises/)")
    grd.add_argument("submission", help="the student's Python file")
    grd.add_argument("--format", choices=["text", "gradescope", "prairielearn"], default="text",
                     help="text report, or a platform's results.json on standard output")
    grd.add_argument("--view", choices=["full", "student"], default="full",
                     help="'student' hides the details of hidden checks")
    grd.set_defaults(func=_grade)

    gb = sub.add_parser("grade-batch", help="grade a folder of submissions in parallel and write a gradebook CSV")
    gb.add_argument("exercise", help="exercise id, e.g. exercise_10_18")
    gb.add_argument("dir", help="folder of submissions: <student_id>.py, <student_id>/<exercise_id>.py, "
                                "<exercise_id>/<student_id>.py or <student_id>__<exercise_id>.py")
    gb.add_argument("--out", help="gradebook CSV (default: standard output)")
    gb.add_argument("--roster", help="roster CSV (student_id, name or last_name/first_name, email): "
                                     "names and e-mails in the gradebook, one row per student")
    gb.add_argument("--workers", type=int, default=None, help="worker processes (default: LAB_WORKERS or all cores)")
    gb.add_argument("--results-dir", default=None,
                    help="also write gradescope/ and prairielearn/ results.json files per submission here")
    gb.add_argument("--backend", choices=["local", "celery"], default="local",
                    help="local worker processes, or Celery workers (LAB_CELERY_* settings; see docs)")
    gb.add_argument("--database", default=None, help="keep the job in this database URL (default: a temporary "
                                                     "SQLite file; with --backend celery: LAB_DATABASE_URL)")
    gb.add_argument("--assignment", default=None, metavar="ID",
                    help="grade each file against its student's own numbers in this assignment of the server "
                         "(LAB_DATABASE_URL; the variant secret in LAB_DATA_DIR) when it has variants on")
    gb.add_argument("--stall-timeout", type=float, default=None, metavar="S",
                    help="give up (exit status 3, naming the unfinished items) after S seconds without progress "
                         "(default: LAB_STALL_S)")
    gb.set_defaults(func=_grade_batch)
    jb = sub.add_parser("jobs", help="list or show the jobs of a database, resume stalled ones, retry failed items")

    def job_options(p: argparse.ArgumentParser, names: tuple[str, ...], suppress: bool) -> None:
        # Given to `jobs` itself (so `python -m app jobs --database URL list` works) and to each action with
        # SUPPRESS defaults (so `jobs list --database URL` works too, without resetting the other's value).
        d = (lambda v: argparse.SUPPRESS) if suppress else (lambda v: v)
        if "database" in names:
            p.add_argument("--database", default=d(None), help="the job database URL (default: LAB_DATABASE_URL)")
        if "limit" in names:
            p.add_argument("--limit", type=int, default=d(100), help="list: the newest N jobs (default 100)")
        if "item" in names:
            p.add_argument("--item", type=int, action="append", default=d(None), metavar="N",
                           help="retry: only this item index (repeatable; default: every failed item)")
        if "backend" in names:
            p.add_argument("--backend", choices=["local", "celery"], default=d(None),
                           help="resume/retry: local grades the items in this process's worker pool until the job "
                                "ends; celery sends them to the Celery workers (default: the job's own backend)")
        if "workers" in names:
            p.add_argument("--workers", type=int, default=d(None),
                           help="with local: worker processes (default: LAB_WORKERS or all cores)")
        if "stall" in names:
            p.add_argument("--stall-timeout", type=float, default=d(None), metavar="S",
                           help="with local: give up (exit status 3) after S seconds without progress "
                                "(default: LAB_STALL_S)")

    run_opts = ("database", "backend", "workers", "stall")
    job_options(jb, ("database", "limit", "item", *run_opts[1:]), suppress=False)
    jsub = jb.add_subparsers(dest="jobs_command", required=True)
    jl = jsub.add_parser("list", help="every job: id, kind, backend, state, items done/failed/running/pending/stalled")
    job_options(jl, ("database", "limit"), suppress=True)
    js = jsub.add_parser("show", help="one job's items: file/student, state, lease owner and expiry, attempts, error")
    job_options(js, ("database",), suppress=True)
    jr = jsub.add_parser("resume", help="re-queue a job's stalled items (expired leases) and run what is pending")
    job_options(jr, run_opts, suppress=True)
    jt = jsub.add_parser("retry", help="put a job's failed items back to pending and run them")
    job_options(jt, (*run_opts, "item"), suppress=True)
    for p in (js, jr, jt):
        p.add_argument("job_id", help="the job's id (python -m app jobs list)")
    jb.set_defaults(func=_jobs)

    db = sub.add_parser("db", help="the database's schema: upgrade it to this version's (the server does so when "
                                   "it starts), show its revision, write a new migration")
    # As for `jobs`: --database before or after the action.
    db.add_argument("--database", default=None, help="the database URL (default: LAB_DATABASE_URL, in "
                                                     "LAB_DATABASE_SCHEMA; for revision: a scratch SQLite file)")
    dsub = db.add_subparsers(dest="db_command", required=True)
    du = dsub.add_parser("upgrade", help="migrate the database to this version's schema, keeping every row "
                                         "(a SQLite file only while no server uses it)")
    dc = dsub.add_parser("current", help="the database's schema revision and this version's head; exit status 1 "
                                         "when an upgrade is pending, 3 for a revision this version does not know")
    dr = dsub.add_parser("revision", help="(developers) write the next migration, app/store/migrations/versions/"
                                          "NNNN_MESSAGE.py, from what the models have and the migrations lack")
    dr.add_argument("--message", "-m", required=True, help="what the migration does (also its file name)")
    for p in (du, dc, dr):
        p.add_argument("--database", default=argparse.SUPPRESS, help="as before the action")
    db.set_defaults(func=_db)
    st = sub.add_parser("settings", help="list every LAB_* environment variable with its default and meaning")
    st.set_defaults(func=_settings)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from app.settings import Settings

    try:  # every command depends on the settings: a bad LAB_* value is named before anything starts
        Settings()
    except ValidationError as exc:
        for err in exc.errors():
            name = "LAB_" + "_".join(str(x) for x in err["loc"][:1]).upper()
            print(f"{name}: {err['msg']} (docs/settings.md)", file=sys.stderr)
        return 2
    if not getattr(args, "func", None):  # no subcommand: serve, with the top-level --host / --port
        extra = [x for k in ("host", "port") if getattr(args, k) is not None for x in (f"--{k}", str(getattr(args, k)))]
        args = parser.parse_args(["serve", *extra])
    return args.func(args)
