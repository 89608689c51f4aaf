"""Celery grading throughput with one worker process and with two (a benchmark, not a test).

Run:  python -m bench.celery_scaling [--submissions 16] [--exercise exercise_10_10]

Needs the Redis broker (LAB_TEST_REDIS_URL, default redis://127.0.0.1:6379/0) and PostgreSQL
(LAB_TEST_DATABASE_URL, default postgresql+psycopg://postgres@127.0.0.1:5432/test); each run uses a
private queue and a private schema, removed afterwards. Grades ``--submissions`` copies of the
exercise's reference solution as a batch (``submit_batch``, the path `grade-batch --backend celery`
takes) on 1, then 2, Celery worker processes (``--concurrency 1`` each), and reports the wall time
from submitting to the last result and the ratio of the rates. Every item must get full marks. The
goal (issue 16): two workers give at least 1.8x one on a 2-core machine.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

REDIS = os.environ.get("LAB_TEST_REDIS_URL", "redis://127.0.0.1:6379/0")
DATABASE = os.environ.get("LAB_TEST_DATABASE_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test")


def _workers(count: int, queue: str, schema: str, logdir: Path) -> list[subprocess.Popen]:
    env = dict(os.environ, LAB_CELERY_BROKER_URL=REDIS, LAB_CELERY_QUEUE=queue, LAB_DATABASE_URL=DATABASE,
               LAB_DATABASE_SCHEMA=schema)
    procs = []
    for i in range(count):
        cmd = [sys.executable, "-m", "celery", "-A", "app.jobs.celery_executor:celery_app", "worker", "--pool",
               "prefork", "--concurrency", "1", "--queues", queue, "--hostname", f"bench-{i}-{queue}@localhost",
               "--without-gossip", "--without-mingle", "--loglevel", "WARNING"]
        procs.append(subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=(logdir / f"w{i}.log").open("w"),
                                      stderr=subprocess.STDOUT, start_new_session=True))
    return procs


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(10)


def one_run(count: int, n: int, exercise: str) -> float:
    """Seconds from submitting ``n`` submissions to the last result, on ``count`` worker processes."""
    import redis
    import sqlalchemy

    from app.jobs.celery_executor import CeleryJobExecutor, make_celery_app
    from bench.grading import run_job
    from app.store import Store

    queue = f"bench-{uuid.uuid4().hex[:10]}"
    schema = f"bench_{uuid.uuid4().hex[:12]}"
    engine = sqlalchemy.create_engine(DATABASE)
    with engine.begin() as conn:
        conn.execute(sqlalchemy.text(f'CREATE SCHEMA "{schema}"'))
    logdir = Path(tempfile.mkdtemp(prefix="bench-celery-"))
    source = (ROOT / "solutions" / f"{exercise}.py").read_text()
    app = make_celery_app(REDIS, queue)
    store = Store(DATABASE, schema)
    store.create_all()
    procs = _workers(count, queue, schema, logdir)
    try:
        names = {f"bench-{i}-{queue}@localhost" for i in range(count)}
        deadline = time.monotonic() + 120
        while {k for r in app.control.ping(destination=list(names), timeout=1.0) for k in r} < names:
            if time.monotonic() > deadline:
                raise RuntimeError("the workers did not start:\n" + "\n".join(
                    p.read_text()[-1500:] for p in logdir.glob("*.log")))
        # two items per worker first, so that every worker has loaded the grader (as in a class, warm workers)
        executor = CeleryJobExecutor(store, app=app, queue=queue)
        return run_job(executor, store, exercise, source, n, warm=2 * count)[0]
    finally:
        _stop(procs)
        store.close()
        r = redis.Redis.from_url(REDIS)
        r.delete(queue, f"_kombu.binding.{queue}", f"_kombu.binding_permanent.{queue}")
        r.close()
        with engine.begin() as conn:
            conn.execute(sqlalchemy.text(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE'))
        engine.dispose()


def main(argv: list[str] | None = None, out=print) -> list[str]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--submissions", type=int, default=16)
    ap.add_argument("--exercise", default="exercise_10_10")
    args = ap.parse_args(argv)
    lines: list[str] = []

    def emit(s: str = "") -> None:
        out(s)
        lines.append(s)

    one = one_run(1, args.submissions, args.exercise)
    two = one_run(2, args.submissions, args.exercise)
    emit(f"| Celery worker processes | {args.submissions} submissions of {args.exercise} [s] | per s | vs one |")
    emit("|---:|---:|---:|---:|")
    emit(f"| 1 | {one:.1f} | {args.submissions / one:.2f} | 1.00x |")
    emit(f"| 2 | {two:.1f} | {args.submissions / two:.2f} | {one / two:.2f}x (goal >= 1.8x) |")
    return lines


if __name__ == "__main__":
    main()
