"""POST /api/simulations for the benchmark task, end to end and by parts (a benchmark, not a test).

Run:  python -m bench.api [--requests 31] [--workers 2]

Starts the real server (uvicorn on a loopback port, the worker pool, the
fast-path warm-up), waits until the warm-up has finished, then posts the
programming exercise's scenario (three-link arm, computed torque, 5 s at
1 kHz) ``--requests`` times, one after the other, and reports the median and
spread of the round trip and the size of the response. The same work is then
timed piece by piece in this process: the run itself (compiled and plain
loop), building the response (decimation to 400 points, rounding, the 3-D
frames, overlays), JSON encoding, and the pickling of the process hop.
"""

from __future__ import annotations

import argparse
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


def _best(fn, repeat: int = 7) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def parts(out) -> None:
    """The response's cost by parts, in this process (best of 7)."""
    from app.jobs import tasks
    from app.sim.scenario import Scenario, run_scenario

    sc = Scenario.model_validate(SCENARIO)
    run_scenario(sc, engine="fast")
    res = run_scenario(sc, engine="fast")
    body = tasks.simulation_response(sc, res, 400)
    plant = sc.model.build()
    idx = tasks._decimation(len(res.t), 400)
    rows = [
        ("validate the scenario document", lambda: Scenario.model_validate(SCENARIO)),
        ("run, compiled loop (engine fast)", lambda: run_scenario(sc, engine="fast")),
        ("build the response (all of the below)", lambda: tasks.simulation_response(sc, res, 400)),
        ("  decimated series + metrics (result_to_dict)",
         lambda: __import__("app.sim.results", fromlist=["x"]).result_to_dict(res, max_points=400)),
        ("  rounding to 6 significant digits", lambda: tasks._round(
            __import__("app.sim.results", fromlist=["x"]).result_to_dict(res, max_points=400))),
        ("  3-D frames (60 per s, joint_positions)", lambda: tasks.frames(plant, res)),
        ("  ideal-error overlay (eq. 10.17)", lambda: tasks.ideal_error_overlay(sc, res, idx)),
        ("pickle + unpickle (the process hop)", lambda: pickle.loads(pickle.dumps(body))),
        ("JSON encoding", lambda: json.dumps(body)),
    ]
    out("| part (in one process) | best [ms] |")
    out("|---|---:|")
    for name, fn in rows:
        out(f"| {name} | {_best(fn) * 1e3:.2f} |")
    out(f"| (for comparison: run, plain loop) | {_best(lambda: run_scenario(sc, engine='plain'), 1) * 1e3:.0f} |")


def end_to_end(requests: int, workers: int, out) -> None:
    import httpx
    import uvicorn

    from app.main import create_app
    from app.settings import Settings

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
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=120) as http:
            t0 = time.perf_counter()
            first = http.post("/api/simulations", json=SCENARIO)
            first_s = time.perf_counter() - t0
            warmer = app.state.services.warmer
            while warmer.state == "warming":
                time.sleep(0.05)
            warm_s = time.perf_counter() - t_start
            http.post("/api/simulations", json=SCENARIO)  # each worker loads the loop once
            http.post("/api/simulations", json=SCENARIO)
            times, sizes, engines = [], set(), set()
            for _ in range(requests):
                t0 = time.perf_counter()
                r = http.post("/api/simulations", json=SCENARIO)
                times.append(time.perf_counter() - t0)
                sizes.add(len(r.content))
                engines.add(r.json()["engine"])
    finally:
        server.should_exit = True
        thread.join(30)
    times.sort()
    out(f"Server start-up (lifespan: store, {workers} workers, warm-up started in the background): "
        f"{started:.2f} s. First request, during the warm-up: {first_s * 1e3:.0f} ms "
        f"(engine {first.json()['engine']}). Warm-up finished {warm_s:.1f} s after start "
        f"(state {warmer.state}, models {', '.join(sorted(warmer.ready_models))}).")
    out()
    out(f"| POST /api/simulations, warm ({requests} requests) | median [ms] | p10 [ms] | p90 [ms] | "
        f"response [KB] | engine |")
    out("|---|---:|---:|---:|---:|---|")
    p = lambda f: times[min(len(times) - 1, int(f * len(times)))]  # noqa: E731
    out(f"| the programming exercise's task, 400 points | {statistics.median(times) * 1e3:.1f} | "
        f"{p(0.1) * 1e3:.1f} | {p(0.9) * 1e3:.1f} | {max(sizes) / 1024:.0f} | {'/'.join(sorted(engines))} |")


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
