"""Grading a class: N copies of the programming exercise's reference solution (a benchmark, not a test).

Run:  python -m bench.grading [--submissions 6] [--workers 2]

Grades ``--submissions`` copies of ``solutions/programming_exercise.py``
with ``app.grading.grade`` -- every check, the student's code confined by
the project's sandbox as for a real submission -- ``--workers`` submissions
at a time (threads; the work happens in the sandboxed processes), and
reports the time per submission and the projected time for a class of 200
(linear in the number of submissions: they are independent). Every copy must
get the full score, or the figure means nothing. On a machine shared with
other jobs the projection is pessimistic; for the figure of the issue run
``--submissions 200`` on a quiet 2-core machine.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

EXERCISE = "programming_exercise"


def main(argv: list[str] | None = None, out=print) -> list[str]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--submissions", type=int, default=6)
    ap.add_argument("--workers", type=int, default=2, help="submissions graded at the same time")
    ap.add_argument("--class-size", type=int, default=200, help="class size to project to")
    args = ap.parse_args(argv)
    lines: list[str] = []

    def emit(s: str = "") -> None:
        out(s)
        lines.append(s)

    from app.grading import grade
    from app.grading.runner import default_runner

    source = (ROOT / "solutions" / f"{EXERCISE}.py").read_text()
    runner = default_runner()
    per: list[float] = []

    def one(i: int):
        t0 = time.perf_counter()
        report = grade(EXERCISE, source, runner)
        per.append(time.perf_counter() - t0)
        return report

    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=args.workers) as pool:
        reports = list(pool.map(one, range(args.submissions)))
    wall = time.perf_counter() - t0
    scores = [(r.score, r.max_score) for r in reports]
    full = all(abs(s - m) < 1e-9 for s, m in scores)
    per_sub = wall / args.submissions
    projected = per_sub * args.class_size
    emit(f"Runner: {type(runner).__name__}. {args.submissions} submissions of the reference solution, "
         f"{args.workers} at a time: {wall:.1f} s wall, {per_sub:.2f} s per submission "
         f"(each one alone took median {statistics.median(per):.2f} s, max {max(per):.2f} s); "
         f"all full score: {'yes' if full else 'NO ' + str(scores)}.")
    emit()
    emit("| submissions | at a time | wall [s] | per submission [s] | projected for "
         f"{args.class_size} [min] | goal |")
    emit("|---:|---:|---:|---:|---:|---|")
    emit(f"| {args.submissions} | {args.workers} | {wall:.1f} | {per_sub:.2f} | {projected / 60:.1f} | < 5 min |")
    return lines


if __name__ == "__main__":
    main()
