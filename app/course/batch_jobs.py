"""Batch and regrade jobs: started on the job executor, followed, cancelled, retried, and recorded.

A batch grades an uploaded zip of a whole class's files, a regrade every stored submission of an
exercise again (:mod:`app.course.batch` does the parsing and the job items). Both run as jobs of the
job machinery (the local process pool or Celery workers); each is remembered as a
:class:`~app.store.course_models.CourseJobRow`, and once it has ended its graded items are recorded
as submissions (batch) or rewrite the submissions they regraded (regrade).
"""

from __future__ import annotations

import time
import uuid
from dataclasses import replace
from typing import Any, Callable, Optional

from sqlalchemy import func, select, update
from sqlalchemy.exc import IntegrityError

from app.course import batch
from app.course.assignments import assignment_of
from app.course.catalog import find_exercise
from app.course.context import CourseContext, CourseError, not_found
from app.course.variants import variant_values
from app.store.course_models import CourseJobRow, SubmissionRow

__all__ = ["BatchJobService"]

_ENDED = ("done", "cancelled", "failed")


def _entry_dict(entry: Any) -> dict[str, Any]:
    if isinstance(entry, dict):
        return entry
    return {k: getattr(entry, k, None) for k in ("student_id", "exercise_id", "filename", "source", "submitted_at",
                                                "variant")}


def _unknown_job(job_id: str) -> CourseError:
    return not_found(("path", "job_id"), f"no batch or regrade job {job_id!r}")


def _unreachable(exc: RuntimeError) -> CourseError:
    return CourseError(503, (), f"the grading workers are not reachable: {exc}", "unavailable")


class BatchJobService:
    """The instructor's batch uploads and regrades.

    Parameters
    ----------
    ctx
        The shared course state (its ``executor`` runs the jobs, its ``store`` holds their items).
    """

    def __init__(self, ctx: CourseContext):
        self.ctx = ctx

    def _need_executor(self) -> Any:
        if self.ctx.executor is None:
            raise CourseError(503, (), "the job machinery is not running", "unavailable")
        return self.ctx.executor

    def _require_grading_here(self) -> None:
        # Celery workers check their own sandbox (an item that cannot be graded there is not scored)
        if self.ctx.settings.grading_backend == "local":
            self.ctx.require_grading()

    def create_batch(self, data: bytes, exercise_id: Optional[str]) -> dict[str, Any]:
        """Grade a zip of submissions (named as :mod:`app.course.batch` says) as one job."""
        if exercise_id is not None:
            find_exercise(exercise_id, ("query", "exercise"))
        try:
            entries = batch.parse_zip(data, exercise_id)
        except ValueError as exc:
            raise CourseError(422, ("body", "file"), str(exc)) from None
        if not entries:
            raise CourseError(422, ("body", "file"), "the zip holds no submissions")
        entries = self.with_variants(entries)
        # parse_zip has already refused unknown exercises and invalid student ids, naming the files
        return self._start_job("batch", exercise_id, ("body", "file"), lambda executor: batch.submit_batch(
            executor, entries, label=f"batch upload ({len(entries)} files)"), len(entries))

    def with_variants(self, entries: list[batch.BatchEntry]) -> list[batch.BatchEntry]:
        """The entries with each student's numbers (from the file's student id) where the exercise's
        assignment has variants on; the others unchanged (the book's numbers)."""
        with self.ctx.db()() as s:
            owner = {e: assignment_of(s, e) for e in {x.exercise_id for x in entries}}
        return [replace(e, variant=variant_values(self.ctx, owner[e.exercise_id], e.exercise_id, e.student_id))
                for e in entries]

    def regrade(self, exercise_id: str) -> dict[str, Any]:
        """Grade every stored submission of an exercise again with its current checks, as one job."""
        find_exercise(exercise_id)
        with self.ctx.db()() as s:
            rows = s.scalars(select(SubmissionRow).where(SubmissionRow.exercise_id == exercise_id)
                             .order_by(SubmissionRow.submitted_at)).all()
        if not rows:
            raise CourseError(409, ("path", "exercise_id"), f"{exercise_id} has no submissions to regrade",
                              "conflict")
        entries = [batch.BatchEntry(student_id=r.student_id, exercise_id=r.exercise_id, filename=f"{r.id}.py",
                                    source=r.source, submitted_at=r.submitted_at, submission_id=r.id,
                                    variant=r.variant or None)  # the numbers it was graded with, not today's
                   for r in rows]
        return self._start_job("regrade", exercise_id, ("path", "exercise_id"), lambda executor: batch.regrade(
            executor, entries, label=f"regrade {exercise_id}"), len(entries))

    def _start_job(self, kind: str, exercise_id: Optional[str], loc: tuple[Any, ...],
                   submit: Callable[[Any], str], total: int) -> dict[str, Any]:
        """Queue a batch or regrade job on the grading executor and remember it as a course job."""
        self._require_grading_here()
        try:
            job_id = submit(self._need_executor())
        except ValueError as exc:
            raise CourseError(422, loc, str(exc)) from None
        except RuntimeError as exc:  # e.g. the Celery broker is down
            raise _unreachable(exc) from None
        with self.ctx.db().begin() as s:
            s.add(CourseJobRow(job_id=job_id, kind=kind, exercise_id=exercise_id, created_at=self.ctx.clock()))
        return {"job_id": job_id, "total": total, "status_url": f"/api/instructor/batches/{job_id}"}

    def _course_job(self, job_id: str) -> CourseJobRow:
        with self.ctx.db()() as s:
            row = s.get(CourseJobRow, job_id)
        if row is None:
            raise _unknown_job(job_id)
        return row

    def batch_status(self, job_id: str) -> dict[str, Any]:
        """Progress, timing and stalled items of a job; once ended also what was recorded and per-file results."""
        cj = self._course_job(job_id)
        prog = self._need_executor().progress(job_id)
        if prog is None:
            raise _unknown_job(job_id)
        out = {"job_id": job_id, "kind": cj.kind, "exercise_id": cj.exercise_id, "status": prog.status,
               "done": prog.done, "failed": prog.failed, "total": prog.total, "elapsed_s": prog.elapsed_s,
               "remaining_s": prog.remaining_s, "error": prog.error, "stalled": self._stalled_items(job_id)}
        if prog.status in _ENDED:
            out["recorded"] = self._record_job(cj)
            out["results"] = self._job_results(job_id)
        return out

    def _stalled_items(self, job_id: str) -> list[dict[str, Any]]:
        """The job's running items that look stuck, with the worker holding each: under an expired lease (the
        worker is gone; a sweep queues the item again soon) or claimed more than LAB_STALL_S ago."""
        now, stall_s = time.time(), self.ctx.settings.stall_s  # the store's times are POSIX time, not ctx.clock
        out = []
        for it in self.ctx.store.stalled_items(job_id, stall_s, now):
            e = it.params if isinstance(it.params, dict) else {}
            running_s = now - it.started_at if it.started_at is not None else None
            expired = it.lease_expires is not None and it.lease_expires < now
            if expired:
                why = f"lease expired {now - it.lease_expires:.0f} s ago: its worker is gone, it is queued again soon"
            else:
                why = f"running for {running_s:.0f} s, longer than LAB_STALL_S ({stall_s:g} s)"
            out.append({"index": it.idx, "student_id": e.get("student_id"), "exercise_id": e.get("exercise_id"),
                        "filename": e.get("filename"), "lease_owner": it.lease_owner,
                        "lease_expires": it.lease_expires, "lease_expired": expired, "started_at": it.started_at,
                        "running_s": running_s, "attempts": it.attempts, "reason": why})
        return out

    def cancel_batch(self, job_id: str) -> dict[str, Any]:
        """Cancel a job that has not ended (409 otherwise); its status."""
        self._course_job(job_id)
        if not self._need_executor().cancel(job_id):
            raise CourseError(409, ("path", "job_id"), f"job {job_id} has already ended", "conflict")
        return self.batch_status(job_id)

    def retry_batch(self, job_id: str, items: Optional[list[int]] = None) -> dict[str, Any]:
        """Grade a batch's or regrade's failed items again (all, or those of ``items``), not the whole job.

        404 for an unknown job, 409 when none of the items asked for has failed (or the job was cancelled),
        422 for an index the job does not have, 503 when the executor cannot take them."""
        self._course_job(job_id)
        executor = self._need_executor()
        prog = executor.progress(job_id)
        if prog is None:
            raise _unknown_job(job_id)
        if items is not None:
            bad = sorted({i for i in items if i < 0 or i >= prog.total})
            if bad:
                raise CourseError(422, ("body", "items"), f"job {job_id} has items 0..{prog.total - 1}; "
                                  f"no item {', '.join(map(str, bad[:10]))}")
        self._require_grading_here()
        retry = getattr(executor, "retry", None)
        if retry is None:
            raise CourseError(503, (), "this job backend cannot retry items", "unavailable")
        try:
            idxs = retry(job_id, items)
        except ValueError as exc:  # cancelled
            raise CourseError(409, ("path", "job_id"), str(exc), "conflict") from None
        except RuntimeError as exc:  # the Celery broker is down (the items stay pending)
            raise _unreachable(exc) from None
        if idxs is None:
            raise _unknown_job(job_id)
        if not idxs:
            which = "none of the items asked for" if items is not None else "no item"
            raise CourseError(409, ("path", "job_id"), f"{which} of job {job_id} has failed: nothing to retry",
                              "conflict")
        rec = executor.progress(job_id)
        return {"job_id": job_id, "requeued": len(idxs), "items": idxs,
                "status": rec.status if rec is not None else "queued",
                "status_url": f"/api/instructor/batches/{job_id}"}

    def _job_results(self, job_id: str) -> list[dict[str, Any]]:
        out = []
        for entry, report, status, message in batch.batch_results(self.ctx.store, job_id):
            e = _entry_dict(entry)
            out.append({"student_id": e.get("student_id"), "exercise_id": e.get("exercise_id"),
                        "filename": e.get("filename"), "status": status, "message": message,
                        "score": report.get("score") if report else None,
                        "max_score": report.get("max_score") if report else None})
        return out

    def _record_job(self, cj: CourseJobRow) -> int:
        """Record a finished job's graded items: new submissions (batch) or updated ones (regrade).

        Idempotent: a batch item becomes at most one submission (unique
        ``(batch_job_id, batch_idx)``), a regrade rewrites the same rows.
        """
        db = self.ctx.db()
        results = batch.batch_results(self.ctx.store, cj.job_id)
        n = 0
        now = self.ctx.clock()
        for idx, (entry, report, status, message) in enumerate(results):
            if not report:
                continue
            e = _entry_dict(entry)
            score, max_score = float(report["score"]), float(report["max_score"])
            if cj.kind == "regrade":
                sub_id = str(e.get("submission_id") or "")
                with db.begin() as s:
                    # this runs again on every later read of the job: hooks hear only of a score that changed
                    old = s.execute(select(SubmissionRow.score, SubmissionRow.max_score)
                                    .where(SubmissionRow.id == sub_id)).first()
                    s.execute(update(SubmissionRow).where(SubmissionRow.id == sub_id).values(
                        report=report, score=score, max_score=max_score, graded_at=now, regraded=True))
                n += 1
                if old is not None and tuple(old) != (score, max_score):
                    self.ctx.submission_recorded(submission_id=sub_id, student_id=e["student_id"],
                                                 exercise_id=e["exercise_id"], score=score, max_score=max_score,
                                                 timestamp=now)
                continue
            sub_id = uuid.uuid4().hex
            try:
                with db.begin() as s:
                    exists = s.scalar(select(func.count()).select_from(SubmissionRow).where(
                        SubmissionRow.batch_job_id == cj.job_id, SubmissionRow.batch_idx == idx))
                    if exists:
                        continue
                    s.add(SubmissionRow(id=sub_id, exercise_id=e["exercise_id"],
                                        student_id=e["student_id"],
                                        submitted_at=float(e.get("submitted_at") or cj.created_at), graded_at=now,
                                        score=score, max_score=max_score,
                                        source=e.get("source", ""), report=report, origin="batch",
                                        batch_job_id=cj.job_id, batch_idx=idx, variant=e.get("variant") or None))
                n += 1
            except IntegrityError:  # recorded meanwhile by a parallel request
                continue
            self.ctx.submission_recorded(submission_id=sub_id, student_id=e["student_id"],
                                         exercise_id=e["exercise_id"], score=score, max_score=max_score, timestamp=now)
        with db.begin() as s:
            row = s.get(CourseJobRow, cj.job_id)
            if row is not None:
                row.recorded = max(row.recorded or 0, n)
        return n

    def sync_jobs(self) -> None:
        """Record every finished course job (called before the gradebook or a similarity report is computed)."""
        if self.ctx.executor is None or self.ctx.session is None:
            return
        with self.ctx.db()() as s:
            jobs = list(s.scalars(select(CourseJobRow)))
        for cj in jobs:
            prog = self.ctx.executor.progress(cj.job_id)
            if prog is not None and prog.status in _ENDED:
                try:
                    self._record_job(cj)
                except ImportError:
                    return
