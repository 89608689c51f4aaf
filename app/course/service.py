"""The course behind the API: :class:`CourseService` builds the resource services and starts and stops them.

It holds no HTTP code and no course rules of its own; each resource is a module of ``app/course`` and an
attribute of the service:

* ``sign_in`` -- :class:`~app.course.sign_in.SignInService`: who is calling, sessions, API tokens;
* ``roster`` -- :class:`~app.course.roster.RosterService`: the students and their access codes;
* ``catalog`` -- :class:`~app.course.catalog.CatalogService`: the exercise list and pages;
* ``assignments`` -- :class:`~app.course.assignments.AssignmentService`: due dates, late policy, limits;
* ``gradings`` -- :class:`~app.course.gradings.GradingService`: ``run`` and ``submit`` through the fair queue;
* ``submissions`` -- :class:`~app.course.submissions.SubmissionService`: stored submissions, exports, similarity;
* ``gradebook`` -- :class:`~app.course.gradebook.GradebookService`: the gradebook and its CSV;
* ``batches`` -- :class:`~app.course.batch_jobs.BatchJobService`: batch uploads and regrades.

They share one :class:`~app.course.context.CourseContext` (settings, database, clock, grading
availability). What a caller may see is checked in two places: the API's dependencies
(``app/api/deps.py``) admit the role an endpoint is for (anonymous, student, instructor), and the
resources answer another student's data "not found", so ids cannot be probed.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any, Callable, Optional

from app.course.assignments import AssignmentService
from app.course.batch_jobs import BatchJobService
from app.course.catalog import CatalogService
from app.course.context import Availability, CourseContext
from app.course.gradebook import GradebookService
from app.course.gradings import Grader, GradingService
from app.course.roster import RosterService
from app.course.sign_in import SignInService
from app.course.submissions import SubmissionService
from app.grading import grading_availability
from app.settings import Settings

__all__ = ["CourseService"]


def _injected_grader_available() -> dict[str, Any]:
    return {"available": True, "level": "injected", "required": "injected", "reason": "a grader given by the caller"}


class CourseService:
    """The course's resource services, made from one shared context (see the module docstring).

    Parameters
    ----------
    settings
        Server settings (instructor token, data dir, lifetimes, rate limits).
    clock
        POSIX time source for deadlines, sessions and submission times (tests inject one).
    grader
        Grades one submission; default :func:`app.course.gradings.default_grader` (the sandboxed runner).
    availability
        Whether student code may run now (:data:`app.course.context.Availability`). Default:
        :func:`app.grading.grading_availability` for the default grader; an injected grader is taken
        to be available unless this says otherwise.
    """

    def __init__(self, settings: Settings, clock: Callable[[], float] = time.time, grader: Grader | None = None,
                 availability: Availability | None = None):
        if availability is None:
            # refresh: a failed probe is tried again after a minute (installing bubblewrap needs no restart)
            availability = ((lambda: grading_availability(refresh=True)) if grader is None
                            else _injected_grader_available)
        self.context = ctx = CourseContext(settings, clock, availability)
        self.sign_in = SignInService(ctx)
        self.roster = RosterService(ctx)
        self.catalog = CatalogService(ctx)
        self.assignments = AssignmentService(ctx)
        self.batches = BatchJobService(ctx)
        self.submissions = SubmissionService(ctx, self.batches)
        self.gradings = GradingService(ctx, self.submissions, grader)
        self.gradebook = GradebookService(ctx, self.batches)
        self._own_executor: Any = None

    # The shared state, as the app and the tests reach it (read at call time by every resource).
    @property
    def settings(self) -> Settings:
        return self.context.settings

    @settings.setter
    def settings(self, value: Settings) -> None:
        self.context.settings = value

    @property
    def clock(self) -> Callable[[], float]:
        return self.context.clock

    @clock.setter
    def clock(self, value: Callable[[], float]) -> None:
        self.context.clock = value

    @property
    def store(self) -> Any:
        """The job store the course tables live in (None before :meth:`start`)."""
        return self.context.store

    @property
    def instructor_token_file(self) -> Optional[Path]:
        """The file of the generated instructor credential (None: LAB_INSTRUCTOR_TOKEN, or not started)."""
        return self.sign_in.instructor_token_file

    def start(self, store: Any, executor: Any = None) -> None:
        """Attach to the started job store and executor, settle the instructor credential, start grading.

        Parameters
        ----------
        store
            The started job store (same engine and tables).
        executor
            The job executor for batch and regrade jobs; replaced by a Celery one when
            LAB_GRADING_BACKEND is ``celery`` (several machines, one PostgreSQL database).
        """
        if self.settings.grading_backend == "celery":
            from app.jobs import CeleryJobExecutor

            executor = self._own_executor = CeleryJobExecutor(store)
            executor.start()
        self.context.attach(store, executor)
        credential = self.sign_in.start()
        self.gradings.start()
        print(credential, file=sys.stderr, flush=True)

    def stop(self) -> None:
        """Stop what :meth:`start` started: the Celery executor (if it made one) and the grading queue."""
        if self._own_executor is not None:
            self._own_executor.shutdown()
            self._own_executor = None
        self.gradings.stop()
