"""Grading a class: N copies of the programming exercise's reference solution (a benchmark, not a test).

Run:  python -m bench.grading [--submissions 6] [--workers 2] [--mode batch|threads]

Grades ``--submissions`` copies of ``solutions/programming_exercise.py``, every check, the student's
code confined by the project's sandbox as for a real submission, ``--workers`` at a time:

* ``--mode batch`` (default): the way an instructor grades a class (``python -m app grade-batch``, a
  regrade, an upload): one job of N items on the local job executor, whose ``--workers`` worker
  processes (LAB_WORKERS) grade one item each at a time. The executor and its processes are warmed
  up first with a job of one item per worker, as a running server's are; the time is from submitting
  the job to its last result.
* ``--mode threads``: ``app.grading.grade`` from ``--workers`` threads of this process, as the server's
  interactive grading threads call it (the gradings share this process's interpreter lock).

Reports the time per submission and the projection for a class of ``--class-size`` (linear in the
number of submissions: they are independent). Every copy must get the full score, or the figure means
nothing. Goal (issue 16, a quiet 2-core machine): 200 submissions in at most 2 minutes; for that figure
run ``--submissions 200``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

EXERCISE = "programming_exercise"


def run_job(executor, store, exercise: str, source: str, n: int, warm: int) -> tuple[float, list]:
    """Grade ``n`` copies of ``source`` as one job on ``executor``, after a warm-up job of ``warm`` items (every
    worker has loaded the grader, as in a class): seconds from submitting to the last result, and the items
    (``batch_results``). Raises unless every item was graded with full marks. Shared with bench.celery_scaling."""
    from app.course.batch import GRADED, BatchEntry, batch_results, submit_batch, wait

    entries = [BatchEntry(f"w{i}", exercise, f"w{i}/{exercise}.py", source) for i in range(warm)]
    wait(executor, submit_batch(executor, entries, label="warm-up"), timeout=600, poll=0.05)
    time.sleep(2.0)  # the spare sandbox workers the warm-up used are replaced
    entries = [BatchEntry(f"s{i:03d}", exercise, f"s{i:03d}/{exercise}.py", source) for i in range(n)]
    t0 = time.perf_counter()
    job_id = submit_batch(executor, entries, label="bench")
    final = wait(executor, job_id, timeout=3600, poll=0.05)
    wall = time.perf_counter() - t0
    results = batch_results(store, job_id)
    if final.status != "done" or any(status != GRADED or r["score"] != r["max_score"]
                                     for _, r, status, _ in results):
        raise AssertionError(f"not every item got full marks: {final}")
    return wall, results


def _batch(source: str, n: int, workers: int) -> tuple[float, list[tuple[float, float]], list[float]]:
    """Wall time of a job of ``n`` items on ``workers`` warm processes; (score, max) and seconds per item."""
    from app.jobs import LocalJobExecutor, LocalProcessPool
    from app.store import Store

    with tempfile.TemporaryDirectory(prefix="bench-grading-") as tmp:
        store = Store(f"sqlite:///{tmp}/batch.db")
        store.create_all()
        pool = LocalProcessPool(workers, prestart=True)
        executor = LocalJobExecutor(store, pool)
        executor.start()
        try:
            wall, results = run_job(executor, store, EXERCISE, source, n, warm=workers)
        finally:
            executor.shutdown()
            pool.shutdown()
            store.close()
    scores = [(r["score"], r["max_score"]) for _, r, _, _ in results]
    per = [float(r.get("execution_time") or 0.0) for _, r, _, _ in results]
    return wall, scores, per


def _threads(source: str, n: int, workers: int) -> tuple[float, list[tuple[float, float]], list[float]]:
    from app.grading import grade
    from app.grading.runner import default_runner

    runner = default_runner()
    per: list[float] = []

    def one(i: int):
        t0 = time.perf_counter()
        report = grade(EXERCISE, source, runner)
        per.append(time.perf_counter() - t0)
        return report

    one(-1)  # imports and the compiled loops, once, as in a running server
    per.clear()
    time.sleep(2.0)
    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=workers) as pool:
        reports = list(pool.map(one, range(n)))
    return time.perf_counter() - t0, [(r.score, r.max_score) for r in reports], per


def main(argv: list[str] | None = None, out=print) -> list[str]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--submissions", type=int, default=6)
    ap.add_argument("--workers", type=int, default=2, help="submissions graded at the same time")
    ap.add_argument("--mode", choices=["batch", "threads"], default="batch",
                    help="a job on the worker processes (grade-batch, regrades) or threads of one process")
    ap.add_argument("--class-size", type=int, default=200, help="class size to project to")
    args = ap.parse_args(argv)
    lines: list[str] = []

    def emit(s: str = "") -> None:
        out(s)
        lines.append(s)

    source = (ROOT / "solutions" / f"{EXERCISE}.py").read_text()
    run = _batch if args.mode == "batch" else _threads
    wall, scores, per = run(source, args.submissions, args.workers)
    full = all(abs(s - m) < 1e-9 for s, m in scores)
    per_sub = wall / args.submissions
    projected = per_sub * args.class_size
    how = (f"a job on {args.workers} worker processes" if args.mode == "batch"
           else f"{args.workers} threads of one process")
    emit(f"{args.submissions} submissions of the reference solution, {how}: {wall:.1f} s wall, "
         f"{per_sub:.2f} s per submission (each one took median {statistics.median(per):.2f} s, "
         f"max {max(per):.2f} s); all full score: {'yes' if full else 'NO ' + str(scores)}.")
    emit()
    emit("| submissions | how | wall [s] | per submission [s] | projected for "
         f"{args.class_size} [min] | goal |")
    emit("|---:|---|---:|---:|---:|---|")
    emit(f"| {args.submissions} | {how} | {wall:.1f} | {per_sub:.2f} | {projected / 60:.2f} | <= 2 min |")
    return lines


if __name__ == "__main__":
    main()
