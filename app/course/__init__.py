"""Course operations: sign-in, roster, exercises, gradings, submissions, assignments, gradebook, batches.

:class:`app.course.service.CourseService` builds one service per resource, all sharing one
:class:`app.course.context.CourseContext` (settings, database, clock, grading availability):

* :mod:`app.course.context` -- the shared state, :class:`~app.course.context.CourseError`, the caller
  (:class:`~app.course.context.Principal`);
* :mod:`app.course.sign_in` -- who is calling (bearer token or session cookie), sign-in and out, API tokens;
* :mod:`app.course.roster` -- the students and their access codes;
* :mod:`app.course.catalog` -- the exercise list, an exercise's page, looking an exercise up;
* :mod:`app.course.assignments` -- due dates, the late policy and submission limits;
* :mod:`app.course.gradings` -- ``run`` and ``submit`` through the fair queue, a grading's state;
* :mod:`app.course.submissions` -- stored submissions (owner's and instructor's views), exports, similarity;
* :mod:`app.course.gradebook` -- the gradebook and its CSV;
* :mod:`app.course.batch_jobs` -- batch uploads and regrades as jobs, recorded as submissions when they end;
* :mod:`app.course.visibility` -- what a student may see of the checks and of a report.

The pieces they use:

* :mod:`app.course.render` -- exercise statements, Markdown + LaTeX to HTML + MathML;
* :mod:`app.course.auth` -- the instructor credential, hashed access codes, tokens, sign-in rate limit, roster CSV;
* :mod:`app.course.queue` -- the fair queue in front of the grading threads (signed-in work first, anonymous
  runs in a bounded share, one grading in flight per student or client, queue position and wait estimates);
* :mod:`app.course.batch` -- a whole class's files graded as one job;
* :mod:`app.course.similarity` -- near-identical code;
* :mod:`app.course.variants` -- per-student numbers: the course's variant secret, a student's variant of an
  exercise in an assignment with variants on, the "try my numbers" playground link.

The tables live in :mod:`app.store.course_models` (the job store's ``Base``: one database, SQLite or PostgreSQL).
"""
