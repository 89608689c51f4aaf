"""POST /api/simulations for the benchmark task, end to end and by parts (a benchmark, not a test).

Run:  python -m bench.api [--requests 31] [--workers 2]

Starts the real server (uvicorn on a loopback port, the worker pool, the
fast-path warm-up), waits until the warm-up has finished, then posts the
programming exercise's scenario (three-link arm, computed torque, 5 s at
1 kHz) ``--requests`` times, one after the other, as a browser does
(gzip accepted), and reports the median and spread of the round trip and
the size of the response: the whole answer, and the part the playground's
live mode asks for (``?fields=``). Between the requests, MuJoCo's bare
Python loop for the same run (``bench.run.mujoco_run``) is timed, so that
both see the same load; the ratio of the medians is printed (skipped
without mujoco). The same work is then timed piece by piece in this
process: the run itself (compiled and plain loop), building the response
(decimation to 400 points, rounding, the 3-D frames, overlays), JSON
encoding, the process hop and gzip.
"""

from __future__ import annotations

import argparse
import gzip
import json
import pickle
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SCENARIO = json.loads((ROOT / "exercises/programming_exercise/scenario.json").read_text())
#: Issue 21's run: the PUMA 560 under computed torque with the exact model, 5 s at 1 kHz, along the path of
#: its playground preset (every joint moves; app/api/pages.py).
PUMA = {"model": {"name": "puma_560"}, "controller": {"name": "computed_torque", "params": {"kp": 100, "kv": 20}},
        "trajectory": {"type": "sinusoid", "offset": [0.0, -0.6, 0.4, 0.0, 0.6, 0.0],
                       "amplitude": [0.6, 0.3, 0.3, 0.6, 0.3, 0.6], "frequency": 0.3},
        "duration": 5.0, "servo_rate": 1000}
#: What the playground's live mode asks for (static/js/playground.js, LIVE_FIELDS).
LIVE_FIELDS = "t,q,q_d,error,tau,signals,metrics,overlays"


def _best(fn, repeat: int = 7) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _mujoco():
    """MuJoCo's bare loop for the task (bench/run.py's row (c)), or None without mujoco."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return None
    from bench.run import mujoco_run

    return mujoco_run


def parts(out) -> None:
    """The response's cost by parts, in this process (best of 7)."""
    import numpy as np

    from app.jobs import tasks
    from app.sim.results import round_significant
    from app.sim.scenario import Scenario, run_scenario

    sc = Scenario.model_validate(SCENARIO)
    run_scenario(sc, engine="fast")
    res = run_scenario(sc, engine="fast")
    body = tasks.simulation_response(sc, res, 400)
    raw = tasks.encode_response(body)
    idx = tasks._decimation(len(res.t), 400)
    series = [np.asarray(a)[idx] for a in (res.t, res.q, res.qd, res.qdd, res.tau, res.q_d, res.qd_d,
                                           res.q_d - res.q, *res.signals.values())]

    def build(fields):
        return lambda: tasks.simulation_response(sc, res, 400, fields)

    rows = [
        ("validate the scenario document", lambda: Scenario.model_validate(SCENARIO)),
        ("run, compiled loop (engine fast)", lambda: run_scenario(sc, engine="fast")),
        ("build the response (all of the below)", build(None)),
        ("  decimated series, rounded (fields=series)", build(["series"])),
        ("  metrics at the full rate (fields=metrics)", build(["metrics"])),
        ("  3-D frames, 60 per s (fields=frames)", build(["frames"])),
        ("  ideal-error overlay, eq. 10.17 (fields=overlays)", build(["overlays"])),
        (f"  (of the series: rounding {sum(a.size for a in series)} values to 6 significant digits)",
         lambda: [round_significant(a, 6) for a in series]),
        ("JSON encoding (orjson, from the arrays)", lambda: tasks.encode_response(body)),
        ("pickle + unpickle of the JSON (the process hop)", lambda: pickle.loads(pickle.dumps(raw))),
        ("gzip, level 1 (the server's GZipMiddleware)", lambda: gzip.compress(raw, 1)),
    ]
    out("| part (in one process) | best [ms] |")
    out("|---|---:|")
    for name, fn in rows:
        out(f"| {name} | {_best(fn) * 1e3:.2f} |")
    mj = _mujoco()
    if mj is not None:
        out(f"| (for comparison: MuJoCo's bare loop, bench/run.py (c)) | {_best(mj) * 1e3:.1f} |")
    out(f"| (for comparison: run, plain loop) | {_best(lambda: run_scenario(sc, engine='plain'), 1) * 1e3:.0f} |")
    out()
    out(f"Answer: {len(raw) / 1024:.0f} KB of JSON, {len(gzip.compress(raw, 1)) / 1024:.0f} KB gzipped.")


def end_to_end(requests: int, workers: int, out) -> None:
    import httpx
    import uvicorn

    from app.main import create_app
    from app.settings import Settings

    mujoco_run = _mujoco()
    if mujoco_run is not None:
        mujoco_run()  # import and first call outside the timing
    tmp = tempfile.mkdtemp(prefix="bench-api-")
    app = create_app(Settings(database_url=f"sqlite:///{tmp}/bench.db", workers=workers))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, daemon=True)
    t_start = time.perf_counter()
    thread.start()
    while not server.started:
        time.sleep(0.01)
    started = time.perf_counter() - t_start
    port = server.servers[0].sockets[0].getsockname()[1]
    kinds = {"whole answer (default)": ("/api/simulations", SCENARIO),
             f"live mode (?fields={LIVE_FIELDS})": (f"/api/simulations?fields={LIVE_FIELDS}", SCENARIO),
             "PUMA 560, computed torque, exact model (issue 21), whole answer": ("/api/simulations", PUMA)}
    puma_error: list[float] = []
    times: dict[str, list[float]] = {k: [] for k in kinds}
    sizes: dict[str, set[tuple[int, int]]] = {k: set() for k in kinds}
    engines: set[str] = set()
    mj_times: list[float] = []
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=120,
                          headers={"accept-encoding": "gzip"}) as http:  # as a browser: gzip
            t0 = time.perf_counter()
            first = http.post("/api/simulations", json=SCENARIO)
            first_s = time.perf_counter() - t0
            warmer = app.state.services.warmer
            while warmer.state == "warming":
                time.sleep(0.05)
            warm_s = time.perf_counter() - t_start
            for _ in range(2 * workers):  # each worker loads the loops once
                http.post("/api/simulations", json=SCENARIO)
                http.post("/api/simulations", json=PUMA)
            for _ in range(requests):  # interleaved, so that every kind sees the same load
                for kind, (url, doc) in kinds.items():
                    t0 = time.perf_counter()
                    r = http.post(url, json=doc)  # read and un-gzipped by httpx
                    times[kind].append(time.perf_counter() - t0)
                    sizes[kind].add((len(r.content), r.num_bytes_downloaded))
                    answer = r.json()
                    engines.add(answer["engine"])
                    if doc is PUMA:
                        puma_error.append(max(abs(x) for x in answer["error"][-1]))
                if mujoco_run is not None:
                    t0 = time.perf_counter()
                    mujoco_run()
                    mj_times.append(time.perf_counter() - t0)
    finally:
        server.should_exit = True
        thread.join(30)
    out(f"Server start-up (lifespan: store, {workers} workers, warm-up started in the background): "
        f"{started:.2f} s. First request, during the warm-up: {first_s * 1e3:.0f} ms "
        f"(engine {first.json()['engine']}). Warm-up finished {warm_s:.1f} s after start "
        f"(state {warmer.state}, models {', '.join(sorted(warmer.ready_models))}).")
    out()
    out(f"| POST /api/simulations, warm ({requests} requests each, gzip) | median [ms] | p10 [ms] | p90 [ms] | "
        f"response [KB] | gzipped [KB] | vs MuJoCo's loop (median) |")
    out("|---|---:|---:|---:|---:|---:|---:|")
    mj_median = statistics.median(mj_times) if mj_times else None
    for kind, ts in times.items():
        ts.sort()
        p = lambda f: ts[min(len(ts) - 1, int(f * len(ts)))]  # noqa: E731
        size, wire = max(sizes[kind])
        ratio = f"{statistics.median(ts) / mj_median:.2f}" if mj_median else "-"
        out(f"| {kind} | {statistics.median(ts) * 1e3:.1f} | {p(0.1) * 1e3:.1f} | {p(0.9) * 1e3:.1f} | "
            f"{size / 1024:.0f} | {wire / 1024:.0f} | {ratio} |")
    if mj_median:
        mj_times.sort()
        out(f"| MuJoCo's bare loop for the same run (bench/run.py (c)), between the requests | "
            f"{mj_median * 1e3:.1f} | {mj_times[int(0.1 * len(mj_times))] * 1e3:.1f} | "
            f"{mj_times[min(len(mj_times) - 1, int(0.9 * len(mj_times)))] * 1e3:.1f} | | | 1 |")
    out()
    puma_kind = next(k for k in kinds if k.startswith("PUMA"))
    ratio = statistics.median(times[puma_kind]) / statistics.median(times["whole answer (default)"])
    out(f"PUMA 560 request / three-link arm request in this run: {ratio:.2f} (issue 21's goal: at most 2); "
        f"the PUMA's final tracking error {max(puma_error):.2e} rad (goal: below 1e-3).")
    out()
    if mj_median:
        out(f"Whole warm request / MuJoCo's loop in this run: "
            f"{statistics.median(times['whole answer (default)']) / mj_median:.2f} (goal: at most 0.5); "
            f"engine {'/'.join(sorted(engines))}.")
    else:
        out(f"MuJoCo not installed (pip install mujoco): no ratio; engine {'/'.join(sorted(engines))}.")


def main(argv: list[str] | None = None, out=print) -> list[str]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--requests", type=int, default=31)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    lines: list[str] = []

    def emit(s: str = "") -> None:
        out(s)
        lines.append(s)

    end_to_end(args.requests, args.workers, emit)
    emit()
    parts(emit)
    return lines


if __name__ == "__main__":
    main()
