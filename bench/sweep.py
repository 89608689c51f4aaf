"""Sweep throughput: a 1 000-run gain x payload grid (a benchmark, not a test).

Run:  python -m bench.sweep [--runs 1000] [--workers 1 2] [--batch 50]

Every run is the programming exercise's task (three-link arm, computed
torque, 5 s at 1 kHz, RK4) with kp from a grid of 25 values in [25, 400]
(kv = 2 sqrt(kp), critical damping) and a payload from 40 values in
[0, 2] kg that the controller's model does not know (``model_estimate``
payload 0). The runs are generated and validated by
``app.jobs.sweep.expand_sweep`` and run by the server's own task
(``app.jobs.tasks:sweep_run_task``, engine "auto"), so the figures include
everything the server does per run except the database writes:

* in one process, one run after the other;
* through the server's worker pool (``app.jobs.LocalProcessPool``) with 1
  and 2 workers, one pool task per run (what a sweep job does today);
* the same with ``--batch`` runs per pool task, which spreads the process
  hop (pickling the payload and result, waking the worker) over many runs;
  the results are checked to be identical to the one-per-task ones.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from app.jobs import LocalProcessPool  # noqa: E402
from app.jobs.sweep import SweepRequest, expand_sweep  # noqa: E402
from app.jobs.tasks import sweep_run_task  # noqa: E402

BASE = {
    "model": {"name": "three_link_arm", "params": {"payload_mass": 0.0}},
    "model_estimate": {"params": {"payload_mass": 0.0}},
    "controller": {"name": "computed_torque", "params": {"kp": 100, "kv": 20}},
    "trajectory": {"type": "sinusoid", "offset": [0.3, -0.5, 0.4], "amplitude": [0.5, 0.4, 0.3], "frequency": 0.5},
    "initial_state": {"q": [0, 0, 0], "qd": [0, 0, 0]},
    "duration": 5.0, "servo_rate": 1000,
}


def grid_runs(n_runs: int) -> list[dict[str, Any]]:
    """The run payloads of an n-run kp x payload grid (25 gains x n/25 payloads), as the server builds them."""
    n_pay = max(1, n_runs // 25)
    kps = [25.0 + (400.0 - 25.0) * i / 24 for i in range(25)]
    request = SweepRequest.model_validate({
        "base": BASE,
        "variations": [{"controller": {"params": {"kp": kp, "kv": 2.0 * math.sqrt(kp)}},
                        "model": {"params": {"payload_mass": 2.0 * j / max(1, n_pay - 1)}}}
                       for kp in kps for j in range(n_pay)][:n_runs]})
    return [{"scenario": r.scenario} for r in expand_sweep(request, max_runs=10 ** 6)]


def sweep_batch_task(payloads: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Many runs in one pool task: the server's per-run task applied to each payload."""
    return [sweep_run_task(p) for p in payloads]


def warm_task(_: Any = None) -> str:
    """Load the compiled loop into a worker (from numba's disk cache) and report the engine."""
    from app.dynamics import get_model
    from app.sim.fast import is_ready

    return "fast" if is_ready(get_model("three_link_arm"), load=True) else "plain"


def in_process(payloads: list[dict[str, Any]]) -> tuple[float, list[dict[str, Any]]]:
    t0 = time.perf_counter()
    out = [sweep_run_task(p) for p in payloads]
    return len(payloads) / (time.perf_counter() - t0), out


def pooled(payloads: list[dict[str, Any]], workers: int, batch: int) -> tuple[float, list[dict[str, Any]], str]:
    """Runs per second through a LocalProcessPool of ``workers`` (started and warmed before the clock)."""
    pool = LocalProcessPool(workers, prestart=True)
    try:
        engines = {f.result() for f in [pool.submit("bench.sweep:warm_task", None) for _ in range(2 * workers)]}
        t0 = time.perf_counter()
        if batch <= 1:
            futs = [pool.submit("app.jobs.tasks:sweep_run_task", p) for p in payloads]
            out = [f.result() for f in futs]
        else:
            chunks = [payloads[i:i + batch] for i in range(0, len(payloads), batch)]
            futs = [pool.submit("bench.sweep:sweep_batch_task", c) for c in chunks]
            out = [r for f in futs for r in f.result()]
        rate = len(payloads) / (time.perf_counter() - t0)
    finally:
        pool.shutdown()
    return rate, out, "/".join(sorted(engines))


def main(argv: list[str] | None = None, out=print) -> list[str]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--batch", type=int, default=50, help="runs per pool task in the batched variant")
    args = ap.parse_args(argv)
    lines: list[str] = []

    def emit(s: str = "") -> None:
        out(s)
        lines.append(s)

    t0 = time.perf_counter()
    payloads = grid_runs(args.runs)
    expand_s = time.perf_counter() - t0
    warm_task()
    rate1, ref = in_process(payloads)
    emit(f"{len(payloads)}-run grid (25 kp x {len(payloads) // 25} payloads), each the 5 s task at 1 kHz; "
         f"expanding and validating the grid took {expand_s:.2f} s.")
    emit()
    emit("| how | workers | runs per task | runs/s | engine | same results |")
    emit("|---|---:|---:|---:|---|---|")
    emit(f"| one process, run after run | - | - | {rate1:.0f} | {warm_task()} | reference |")
    for w in args.workers:
        for batch in (1, args.batch):
            rate, res, engines = pooled(payloads, w, batch)
            same = "yes" if res == ref else "NO"
            emit(f"| worker pool | {w} | {batch} | {rate:.0f} | {engines} | {same} |")
    statuses = {r["status"] for r in ref}
    worst = max(max(abs(x) for x in r["metrics"]["final_error"]) for r in ref if r["metrics"].get("final_error"))
    emit()
    emit(f"Statuses: {sorted(statuses)}; worst final tracking error over the grid {worst:.2e} rad.")
    return lines


if __name__ == "__main__":
    main()
