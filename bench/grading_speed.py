"""Interactive grading through the real server: latency, throughput and a class burst (a benchmark, not a test).

Run:  python -m bench.grading_speed [--repeat 15] [--students 30] [--skip burst ...]

Starts the server (uvicorn on a loopback port, SQLite in a temporary folder, the default sandboxed grader
with its spare workers), imports a roster and signs the students in, then measures, one section at a time:

* ``latency``: ``POST /api/exercises/exercise_10_10/run`` (the visible checks) of the reference solution,
  one request after another, and the same for the programming exercise; next to it, in the same run, the
  start of a bare ``python -c "import numpy"`` (the issue's yardstick: a grading should cost a few such
  starts, not many);
* ``throughput``: 4 students each posting the 10.10 run back to back, all at once: gradings per second;
* ``burst``: every student submits the 10.10 solution twice at once (the second when the first returns: one
  grading in flight per student), as at a deadline: the time each submission waited for its answer
  (median, p95) and the gradings per minute.

Every answer must get full marks, or the figures mean nothing. Goals (issue 16, 2-core machine): latency
median <= 0.5 s and <= 4x the bare start, programming exercise <= 1.0 s; throughput >= 2 per second; burst
p95 <= 30 s.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

EX = "exercise_10_10"
PROG = "programming_exercise"


def _pct(values: list[float], q: float) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, int(q * len(v)))]


def numpy_start(repeat: int = 7) -> float:
    """Median wall time of ``python -c "import numpy"`` [s] (this interpreter, no site customisation)."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import numpy"], check=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


class Server:
    """The app on a loopback port in this process, with ``students`` signed-in students."""

    def __init__(self, students: int):
        import uvicorn

        from app.main import create_app
        from app.settings import Settings

        self.tmp = Path(tempfile.mkdtemp(prefix="bench-grading-"))
        self.app = create_app(Settings(database_url=f"sqlite:///{self.tmp}/lab.db", data_dir=str(self.tmp)))
        self.server = uvicorn.Server(uvicorn.Config(self.app, host="127.0.0.1", port=0, log_level="warning",
                                                    lifespan="on"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        while not self.server.started:
            time.sleep(0.01)
        self.url = f"http://127.0.0.1:{self.server.servers[0].sockets[0].getsockname()[1]}"
        self.tokens = self._students(students)
        self.fast_path = self._wait_for_fast_path()

    def _wait_for_fast_path(self, limit_s: float = 900.0) -> dict:
        """Wait until the compiled loops are warm (a server that has been up for a while): on a fresh
        machine the first start compiles them, a minute or more, and grading meanwhile runs the plain loop."""
        import httpx

        end = time.monotonic() + limit_s
        while True:
            fast = httpx.get(self.url + "/api/health", timeout=30).json().get("fast_path") or {}
            if fast.get("state") in ("ready", "unavailable") or time.monotonic() > end:
                return fast
            time.sleep(1.0)

    def _students(self, n: int) -> list[str]:
        import httpx

        token = (self.tmp / "instructor_token").read_text().strip()
        roster = "student_id,name,email\n" + "".join(f"b{i},Student {i},b{i}@example.org\n" for i in range(n))
        with httpx.Client(base_url=self.url, timeout=120) as http:
            r = http.post("/api/instructor/roster", content=roster,
                          headers={"content-type": "text/csv", "Authorization": f"Bearer {token}"})
            r.raise_for_status()
            tokens = []
            for s in r.json()["students"]:
                http.cookies.clear()
                login = http.post("/api/auth/login", json={"student_id": s["student_id"], "code": s["code"]})
                login.raise_for_status()
                t = http.post("/api/auth/token", headers={"X-CSRF-Token": login.json()["csrf_token"]})
                t.raise_for_status()
                tokens.append(t.json()["token"])
        return tokens

    def client(self, i: int):
        import httpx

        return httpx.Client(base_url=self.url, timeout=600, headers={"Authorization": f"Bearer {self.tokens[i]}"})

    def close(self) -> None:
        self.server.should_exit = True
        self.thread.join(30)


def _full(r) -> float:
    """The score of an answer, which must be full marks."""
    r.raise_for_status()
    body = r.json()
    if abs(body["score"] - body["max_score"]) > 1e-9:
        raise AssertionError(f"not full marks: {body['score']}/{body['max_score']}")
    return body["score"]


def latency(srv: Server, repeat: int, emit) -> None:
    yard = numpy_start()
    rows = []
    for ex, n in ((EX, repeat), (PROG, max(3, repeat // 2))):
        source = (ROOT / "solutions" / f"{ex}.py").read_text()
        with srv.client(0) as http:
            _full(http.post(f"/api/exercises/{ex}/run", json={"source": source}))  # first: warms this exercise
            times = []
            for _ in range(n):
                t0 = time.perf_counter()
                _full(http.post(f"/api/exercises/{ex}/run", json={"source": source}))
                times.append(time.perf_counter() - t0)
        rows.append((ex, n, statistics.median(times), min(times), max(times)))
    emit(f"Bare `python -c \"import numpy\"` in the same run: median {yard * 1e3:.0f} ms.")
    emit()
    emit("| visible checks of the reference solution | requests | median [s] | min [s] | max [s] | "
         "median / bare start | goal |")
    emit("|---|---:|---:|---:|---:|---:|---|")
    goals = {EX: "<= 0.5 s and <= 4x", PROG: "<= 1.0 s"}
    for ex, n, med, lo, hi in rows:
        emit(f"| {ex} | {n} | {med:.2f} | {lo:.2f} | {hi:.2f} | {med / yard:.1f}x | {goals[ex]} |")


def throughput(srv: Server, per_client: int, emit, clients: int = 4) -> None:
    source = (ROOT / "solutions" / f"{EX}.py").read_text()

    def one(i: int) -> int:
        with srv.client(i) as http:
            for _ in range(per_client):
                _full(http.post(f"/api/exercises/{EX}/run", json={"source": source}))
        return per_client

    t0 = time.perf_counter()
    with ThreadPoolExecutor(clients) as pool:
        done = sum(pool.map(one, range(clients)))
    wall = time.perf_counter() - t0
    emit(f"| {clients} clients at once, {done} runs of {EX} | {wall:.1f} s | {done / wall:.2f} per s | >= 2 per s |")


def burst(srv: Server, students: int, emit, per_student: int = 2) -> None:
    source = (ROOT / "solutions" / f"{EX}.py").read_text()
    waits: list[float] = []
    lock = threading.Lock()
    start = threading.Barrier(students)

    def one(i: int) -> None:
        with srv.client(i) as http:
            start.wait()
            for _ in range(per_student):
                t0 = time.perf_counter()
                _full(http.post(f"/api/exercises/{EX}/submissions", json={"source": source}))
                with lock:
                    waits.append(time.perf_counter() - t0)

    t0 = time.perf_counter()
    with ThreadPoolExecutor(students) as pool:
        list(pool.map(one, range(students)))
    wall = time.perf_counter() - t0
    emit(f"| {students} students x {per_student} submissions of {EX} at once | {wall:.1f} s | "
         f"{len(waits) / wall * 60:.1f} per min | median wait {statistics.median(waits):.1f} s, "
         f"p95 {_pct(waits, 0.95):.1f} s (goal <= 30 s) |")


def main(argv: list[str] | None = None, out=print) -> list[str]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=15, help="requests per exercise in the latency section")
    ap.add_argument("--students", type=int, default=30)
    ap.add_argument("--per-client", type=int, default=6, help="runs per client in the throughput section")
    ap.add_argument("--skip", nargs="*", default=[], choices=["latency", "throughput", "burst"])
    args = ap.parse_args(argv)
    lines: list[str] = []

    def emit(s: str = "") -> None:
        out(s)
        lines.append(s)

    srv = Server(max(args.students, 4))
    try:
        emit(f"Compiled loops: {srv.fast_path.get('state')} ({len(srv.fast_path.get('models', []))} models, "
             f"warm-up {srv.fast_path.get('seconds') or 0:.0f} s).")
        time.sleep(2.0)  # let the spare workers boot, as on a server that has been up for a while
        if "latency" not in args.skip:
            latency(srv, args.repeat, emit)
            emit()
        if "throughput" not in args.skip or "burst" not in args.skip:
            emit("| load | wall | rate | goal |")
            emit("|---|---:|---:|---|")
        if "throughput" not in args.skip:
            throughput(srv, args.per_client, emit)
        if "burst" not in args.skip:
            burst(srv, args.students, emit)
    finally:
        srv.close()
    return lines


if __name__ == "__main__":
    main()
