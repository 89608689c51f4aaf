"""Per-call overhead of the sandbox channel (a benchmark, not a test).

Run:  python bench/sandbox_overhead.py [--calls N] [--repeats R] [--gap-us G]

Times a trivial ``control`` returning a 3-vector, called with the six servo
arguments (t and five 3-vectors):

* in-process: the same function called directly, plus ``np.asarray`` (what a
  caller does with any controller's answer), back to back and with
  ``--gap-us`` of busy work between calls (a servo tick steps the plant
  between calls, which leaves the caches colder);
* sandboxed: ``SandboxRunner.call(..., expect_shape=(3,))`` into the confined
  worker, likewise, with the default ``pin=True`` (the runner pairs worker and
  caller on one CPU when it sees them apart, if a trial of both ways found
  pairing faster on this machine; see ``app/sandbox/runner.py``)
  and, for comparison, ``pin=False`` (placement left to the kernel).

Blocks of ``--calls`` calls of every variant are interleaved ``--repeats``
times, so that a change of the machine's load hits all variants alike. It
prints, per variant, the median / p90 / p99 of the round trip and of the
overhead (round trip minus the in-process median with the same gap), the
range of the block medians, and the CPU time per call of each side (the
caller's thread, and the worker's own ``time.process_time``), which separates
the work done from the time spent waiting to be scheduled. The numbers depend
on the machine's load: compare variants within one run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.sandbox import Limits, SandboxRunner, confinement_report  # noqa: E402

SOURCE = """
import time

def control(t, q, qd, q_d, qd_d, qdd_d):
    return qdd_d + 100.0 * (q_d - q) + 20.0 * (qd_d - qd)

def cpu():
    return time.process_time()
"""


def control(t, q, qd, q_d, qd_d, qdd_d):
    return qdd_d + 100.0 * (q_d - q) + 20.0 * (qd_d - qd)


def busy(seconds: float) -> None:
    t1 = time.perf_counter()
    while time.perf_counter() - t1 < seconds:
        pass


def pct(a: np.ndarray) -> tuple[float, float, float]:
    return float(np.median(a)), float(np.percentile(a, 90)), float(np.percentile(a, 99))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=4000, help="calls per block")
    ap.add_argument("--repeats", type=int, default=5, help="interleaved blocks per variant")
    ap.add_argument("--gap-us", type=float, default=100.0, help="busy work between calls in the gap variants")
    opt = ap.parse_args()
    level, _ = confinement_report()
    print(f"confinement: {level}")
    rng = np.random.default_rng(0)
    q, qd, q_d, qd_d, qdd_d = (rng.standard_normal(3) for _ in range(5))
    warm = min(200, opt.calls // 10)

    gaps = (0.0, opt.gap_us * 1e-6)
    base = {}
    for gap in gaps:  # the same busy work between calls: caches are as cold as in the sandboxed runs
        ns = []
        for i in range(opt.calls if gap else max(opt.calls, 20000)):
            if gap:
                busy(gap)
            t0 = time.perf_counter_ns()
            np.asarray(control(i * 1e-3, q, qd, q_d, qd_d, qdd_d), dtype=np.float64)
            ns.append(time.perf_counter_ns() - t0)
        b = base[gap] = pct(np.asarray(ns[warm:], dtype=float) / 1000.0)
        print(f"{f'in-process, gap {gap * 1e6:g} us':<26} median {b[0]:6.2f} us  p90 {b[1]:6.2f} us  "
              f"p99 {b[2]:6.2f} us")

    limits = Limits(call_timeout_s=5, total_timeout_s=3600)
    runners = {"pinned": SandboxRunner(SOURCE, limits), "unpinned": SandboxRunner(SOURCE, limits, pin=False)}
    want = control(0.0, q, qd, q_d, qd_d, qdd_d)
    for r in runners.values():
        r.start()
        assert np.allclose(r.call("control", 0.0, q, qd, q_d, qd_d, qdd_d), want)
    variants = [(name, gap) for gap in gaps for name in runners]
    lat: dict[tuple, list[np.ndarray]] = {v: [] for v in variants}
    cpu: dict[tuple, list[tuple[float, float]]] = {v: [] for v in variants}
    try:
        for _ in range(opt.repeats):
            for v in variants:
                r, gap = runners[v[0]], v[1]
                out = np.empty(opt.calls)
                w0, s0 = float(r.call("cpu")), 0.0
                for i in range(opt.calls):
                    if gap:
                        busy(gap)
                    c0 = time.thread_time()
                    t0 = time.perf_counter_ns()
                    r.call("control", i * 1e-3, q, qd, q_d, qd_d, qdd_d, expect_shape=(3,))
                    out[i] = time.perf_counter_ns() - t0
                    s0 += time.thread_time() - c0
                w1 = float(r.call("cpu"))
                lat[v].append(out[warm:] / 1000.0)
                cpu[v].append((s0 / opt.calls * 1e6, (w1 - w0) / (opt.calls + 1) * 1e6))
    finally:
        for r in runners.values():
            r.close()

    print(f"{opt.repeats} interleaved blocks of {opt.calls} calls per variant; overhead = round trip - "
          f"in-process median with the same gap; CPU per call: caller thread / worker")
    for v in variants:
        s = pct(np.concatenate(lat[v]))
        b0 = base[v[1]][0]
        meds = [float(np.median(b)) for b in lat[v]]
        cs, cw = np.mean([c[0] for c in cpu[v]]), np.mean([c[1] for c in cpu[v]])
        label = f"{v[0]}, gap {v[1] * 1e6:g} us"
        print(f"{label:<26} median {s[0]:6.2f} us  p90 {s[1]:6.2f} us  p99 {s[2]:7.2f} us | overhead median "
              f"{s[0] - b0:6.2f} p90 {s[1] - b0:6.2f} p99 {s[2] - b0:7.2f} us | block medians "
              f"{min(meds):.1f}-{max(meds):.1f} us | CPU {cs:.1f} / {cw:.1f} us")

    t0 = time.perf_counter()
    with SandboxRunner(SOURCE) as r:
        r.call("control", 0.0, q, qd, q_d, qd_d, qdd_d)
    print(f"worker start + first call + close: {1000 * (time.perf_counter() - t0):.0f} ms")


if __name__ == "__main__":
    main()
