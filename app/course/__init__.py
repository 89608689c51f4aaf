"""Course operations: rosters, assignments, batch grading, gradebook and similarity reports.

* :mod:`app.course.render` -- exercise statements, Markdown + LaTeX to HTML + MathML;
* :mod:`app.course.auth` -- the instructor credential, hashed access codes, tokens, sign-in rate limit, roster CSV;
* :mod:`app.course.queue` -- the fair queue in front of the grading threads (signed-in work first, anonymous
  runs in a bounded share, one grading in flight per student or client, queue position and wait estimates);
* :mod:`app.course.service` -- :class:`~app.course.service.CourseService`: who may see what, submissions,
  deadlines and late penalties, assignments, the gradebook, batch/regrade jobs (the rules behind ``/api``);
* :mod:`app.course.batch` -- a whole class's files graded as one job; :mod:`app.course.similarity` -- near-identical code.

The tables live in :mod:`app.store.course_models` (the job store's ``Base``: one database, SQLite or PostgreSQL).
"""
