"""The application's services: what the routers call. Owns the store, the worker pool and the job executor."""

from __future__ import annotations

import asyncio
import hashlib
import hmac
import json
import secrets
import logging
import subprocess
import sys
import threading
import time
from typing import Any, Optional

from sqlalchemy.engine import make_url
from sqlalchemy.exc import SQLAlchemyError
from starlette.responses import Response

from app.api.errors import ApiError
from app.api.results import results_csv, run_record
from app.api.schemas import SimulationRequest, SimulationResponse
from app.jobs import JobSpec, LocalJobExecutor, LocalProcessPool, PoolClosed, TaskError, TimeLimitExceeded, WorkerCrashed
from app.jobs.sweep import SweepError, SweepRequest, expand_sweep
from app.jobs.tasks import (FIELD_GROUPS, SELECTABLE_FIELDS, SIMULATION_TASK, SWEEP_RUN_TASK, encode_response,
                            select_fields)
from app.sim.scenario import tick_count, tick_limit_message
from app.settings import Settings
from app.store import Store
from app.store.preflight import StorageError, check_database, check_folder, check_writable, describe_db_error
from app.store.writer_lock import check_free

__all__ = ["Services", "DEFAULT_POINTS", "FastPathWarmer", "JOB_TOKEN_HEADER", "job_token_digest", "parse_fields",
           "FIELD_NAMES"]

log = logging.getLogger("app.api")

#: The header that carries job tokens (one, or several separated by commas).
JOB_TOKEN_HEADER = "X-Job-Token"


def job_token_digest(token: str) -> str:
    """What the store keeps of a job token: its SHA-256 (a leaked database does not cancel jobs)."""
    return hashlib.sha256(token.encode()).hexdigest()


#: Samples per series when the request does not say.
DEFAULT_POINTS = 400

#: What ``POST /api/simulations?fields=`` accepts: the groups, then the single fields.
FIELD_NAMES = (*FIELD_GROUPS, *SELECTABLE_FIELDS)


def parse_fields(raw: Optional[str]) -> Optional[list[str]]:
    """The names of a ``fields`` query (comma-separated), or None (everything) when it is absent.

    Raises a 422 :class:`ApiError` at ``query.fields`` naming an unknown name and listing the allowed ones.
    """
    if raw is None:
        return None
    names = [n.strip() for n in raw.split(",") if n.strip()]
    allowed = ", ".join(FIELD_NAMES)
    if not names:
        raise ApiError(422, [(("query", "fields"), f"name at least one of: {allowed} (or leave fields out for "
                                                   "everything)")])
    try:
        select_fields(names)
    except ValueError as exc:
        raise ApiError(422, [(("query", "fields"), f"unknown field {str(exc)!r}; allowed: {allowed}")]) from None
    return list(dict.fromkeys(names))


class FastPathWarmer:
    """Prepares the compiled loop (app.sim.fast) in the background, without delaying start-up or any request.

    :meth:`start` returns at once; a thread then (1) checks in a child
    process (``python -m app.api.warm --check``) which models' loops load
    from numba's disk cache without compiling; (2) if some do not, runs
    ``python -m app.api.warm`` in a child process at low priority, which
    compiles them into the cache (seconds to minutes per model, depending on
    the load), and checks again; (3) has every pool worker load the ready
    ones (a pool task queued after any waiting requests). Until then
    :attr:`ready_models` is empty and requests run on the plain loop: a
    request never waits for a compilation.
    """

    #: The child processes' command; ``--check`` is appended for step (2).
    command: list[str] = [sys.executable, "-m", "app.api.warm", "--nice", "10"]
    #: Longest a step may take before the fast path is given up for this server's life [s].
    timeout_s: float = 1800.0

    def __init__(self, pool: Any | None = None, workers: int = 1):
        self.pool = pool
        self.workers = workers
        self.ready_models: frozenset[str] = frozenset()
        self.state = "idle"  # idle -> warming -> ready | unavailable
        self.seconds: float | None = None
        self._proc: subprocess.Popen[str] | None = None
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self.state = "warming"
        self._thread = threading.Thread(target=self._run, name="fast-path-warm-up", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stopping.set()
        proc = self._proc
        if proc is not None and proc.poll() is None:
            proc.kill()  # our own child; it only writes numba's cache (atomic file replaces)
        if self._thread is not None:
            self._thread.join(5.0)

    def _child(self, extra: list[str]) -> Any:
        self._proc = proc = subprocess.Popen([*self.command, *extra], stdout=subprocess.PIPE,
                                             stderr=subprocess.PIPE, text=True)
        try:
            out, err = proc.communicate(timeout=self.timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            raise RuntimeError(f"{' '.join(self.command)} took more than {self.timeout_s:g} s") from None
        finally:
            self._proc = None
        if proc.returncode != 0:
            raise RuntimeError(f"exit status {proc.returncode}: {err.strip()[-500:]}")
        return json.loads(out.strip().splitlines()[-1])

    def _run(self) -> None:
        start = time.perf_counter()
        try:
            found = self._child(["--check"])  # usually everything is in the cache already
            if not all(found.values()) and not self._stopping.is_set():
                self._child([])
                found = self._child(["--check"])
            if self._stopping.is_set():
                return
            ready = sorted(name for name, ok in found.items() if ok)
            import app.sim.fast  # noqa: F401  (numba, here rather than on the event loop later)

            if self.pool is not None and ready and not self._stopping.is_set():
                futs = [self.pool.submit("app.sim.fast.engine:preload_task", {"models": ready}, priority=5)
                        for _ in range(self.workers)]
                for fut in futs:
                    fut.result(timeout=self.timeout_s)
        except Exception as exc:  # the plain loop keeps serving; say why the fast one is off
            if not self._stopping.is_set():
                log.warning("fast path unavailable, simulations use the plain loop: %s", exc)
            self.state = "unavailable"
            return
        self.seconds = time.perf_counter() - start
        self.ready_models = frozenset(ready)
        self.state = "ready" if ready else "unavailable"
        log.info("fast path ready for %s after %.1f s", ", ".join(ready) or "no model", self.seconds)


class Services:
    """Everything with state behind the API, started and stopped with the app.

    Parameters
    ----------
    settings
        Server settings; the store, pool and executor are built from them on :meth:`start`.
    """

    def __init__(self, settings: Settings):
        self.settings = settings
        self.store: Store | None = None
        self.pool: LocalProcessPool | None = None
        self.executor: LocalJobExecutor | None = None
        self.warmer: FastPathWarmer | None = None

    # -- life cycle ------------------------------------------------------------
    def start(self) -> None:
        """Open the data folder and the database (:class:`StorageError`, one line, if either cannot be
        written), then start the worker pool, the job executor and the fast-path warm-up."""
        s = self.settings
        check_folder(s.resolved_data_dir())
        try:
            self.store = Store(s.database_url, s.database_schema)
        except (OSError, SQLAlchemyError) as exc:
            raise StorageError(describe_db_error(s.database_url, exc)) from None
        check_free(self.store.url)  # one server per SQLite file (this process holds the lock: passes)
        check_database(self.store)
        self.pool = LocalProcessPool(s.workers, prestart=True)
        self.executor = LocalJobExecutor(self.store, self.pool, s.run_time_limit_s)
        self.executor.start()
        if s.resume_jobs:
            self.executor.resume()
        self.warmer = FastPathWarmer(self.pool, s.workers)
        self.warmer.start()

    def stop(self) -> None:
        if self.warmer is not None:
            self.warmer.stop()
        if self.executor is not None:
            self.executor.shutdown()
        if self.pool is not None:
            self.pool.shutdown()
        if self.store is not None:
            self.store.close()

    @property
    def backend(self) -> str:
        return make_url(self.settings.database_url).get_backend_name()

    def _need(self) -> tuple[Store, LocalProcessPool, LocalJobExecutor]:
        if self.store is None or self.pool is None or self.executor is None:
            raise ApiError(503, [((), "the server is starting or stopping; try again")], "unavailable")
        return self.store, self.pool, self.executor

    def health(self) -> dict[str, Any]:
        """Liveness with the two things that can fail under a running server: database writes and
        the confinement of student code (added by the route). ``status`` is "degraded" when one fails."""
        active = len(self.executor.in_flight()) if self.executor is not None else 0
        db: dict[str, Any] = {"backend": self.backend, "writable": True, "reason": None}
        if self.store is None:
            db.update(writable=False, reason="the server is starting or stopping")
        else:
            try:
                check_writable(self.store.engine, self.store.url)
            except StorageError as exc:
                db.update(writable=False, reason=str(exc))
        w = self.warmer
        fast = ({"state": w.state, "models": sorted(w.ready_models), "seconds": w.seconds} if w is not None
                else None)
        return {"status": "ok" if db["writable"] else "degraded", "version": _version(), "database": db,
                "workers": self.settings.workers, "jobs_active": active, "fast_path": fast}

    # -- simulations -------------------------------------------------------------
    def _check_limits(self, scenario: Any, loc: tuple[Any, ...]) -> None:
        ticks = tick_count(scenario)
        if ticks > self.settings.max_ticks:
            raise ApiError(422, [((*loc, "duration"), tick_limit_message(ticks, self.settings.max_ticks, server=True))])

    async def simulate(self, req: SimulationRequest, points_query: Optional[int],
                       fields_query: Optional[str] = None) -> Response:
        """Run one scenario in the pool (never on the event loop) and return the response.

        The worker builds and encodes the JSON (``app.jobs.tasks.simulation_task``); the bytes it sends
        back are the body as they are, with only the ``fields`` asked for (default: all of them).
        """
        _, pool, _ = self._need()
        fields = parse_fields(fields_query)
        points = req.points if req.points is not None else (points_query or DEFAULT_POINTS)
        if points > self.settings.max_points:
            where = ("body", "points") if req.points is not None else ("query", "points")
            raise ApiError(422, [(where, f"at most {self.settings.max_points} points are allowed, got {points}")])
        self._check_limits(req, ("body",))
        engine = self._engine(req)
        doc = req.model_dump(mode="json", exclude={"points"}, exclude_unset=True)
        doc["engine"] = engine  # resolved here, so that the response can say which one ran
        try:
            fut = pool.submit(SIMULATION_TASK, {"scenario": doc, "points": points, "fields": fields, "engine": engine},
                              timeout=self.settings.run_time_limit_s, priority=0)
        except PoolClosed:
            raise ApiError(503, [((), "the server is shutting down")], "unavailable") from None
        try:
            return Response(await asyncio.wrap_future(fut), media_type="application/json")
        except asyncio.CancelledError:
            pool.cancel(fut)  # the client went away: free the worker
            raise
        except TimeLimitExceeded as exc:
            message = f"time limit: {exc}"
        except WorkerCrashed as exc:
            message = str(exc)
        except TaskError as exc:
            log.error("simulation task failed: %s", exc)
            message = f"error: {exc}"
        except PoolClosed:
            raise ApiError(503, [((), "the server is shutting down")], "unavailable") from None
        body = SimulationResponse(status="failed", message=message, t_stop=None, servo_rate=req.servo_rate, points=0,
                                  engine=engine).model_dump(mode="json")
        if fields is not None:
            keep = select_fields(fields)
            body = {k: v for k, v in body.items() if k in keep or k not in SELECTABLE_FIELDS}
        return Response(encode_response(body), media_type="application/json")

    def _engine(self, req: SimulationRequest) -> str:
        """``"fast"``, ``"hybrid"`` or ``"plain"`` for this request.

        "auto" uses a compiled engine only once the warm-up has finished for
        the model: the compiled loop if it knows the law, else the compiled
        plant around the Python law; until then the plain loop.
        """
        if req.engine == "plain":
            return "plain"
        from app.sim.scenario import fast_path_supports, hybrid_supports

        built = req.build()
        if req.engine in ("fast", "hybrid"):
            ok = fast_path_supports(req, built) if req.engine == "fast" else hybrid_supports(req, built)
            if not ok:
                what = f"controller {req.controller.name!r} and " if req.engine == "fast" else ""
                raise ApiError(422, [(("body", "engine"),
                                      f"engine {req.engine!r} does not support model {req.model.name!r} with "
                                      f"{what}integrator {req.integrator!r}; allowed here: 'auto' or 'plain'")])
            return req.engine
        warm = self.warmer.ready_models if self.warmer is not None else frozenset()
        if req.model.name not in warm:
            return "plain"
        if fast_path_supports(req, built):
            return "fast"
        return "hybrid" if hybrid_supports(req, built) else "plain"

    # -- sweeps and jobs -----------------------------------------------------------
    def create_sweep(self, req: SweepRequest) -> dict[str, Any]:
        """Validate every run up front, then queue the job; returns at once, with the job's ``job_token``
        (shown only now), which lists and cancels it."""
        store, _, executor = self._need()
        self._check_limits(req.base, ("body", "base"))
        try:
            runs = expand_sweep(req, self.settings.max_sweep_runs, self.settings.max_ticks)
        except SweepError as exc:
            raise ApiError(422, [(("body", *loc), msg) for loc, msg in exc.errors]) from None
        spec = JobSpec(kind="sweep", task=SWEEP_RUN_TASK,
                       items=[(r.params, {"scenario": r.scenario}) for r in runs],
                       spec=req.model_dump(mode="json", exclude_unset=True),
                       time_limit_s=self.settings.run_time_limit_s)
        job_id = executor.submit(spec)
        token = secrets.token_urlsafe(24)
        store.set_capability(job_id, job_token_digest(token))
        return {"job_id": job_id, "status": "queued", "total": len(runs), "job_token": token,
                "status_url": f"/api/jobs/{job_id}", "results_url": f"/api/jobs/{job_id}/results"}

    def job_status(self, job_id: str) -> dict[str, Any]:
        _, _, executor = self._need()
        p = executor.progress(job_id)
        if p is None:
            raise ApiError(404, [(("path", "job_id"), f"no job with id {job_id!r}")], "not_found")
        return dict(p.__dict__)

    def list_jobs(self, limit: int, tokens: list[str], everything: bool) -> list[dict[str, Any]]:
        """Every job for the instructor (``everything``); otherwise only the jobs whose tokens are given."""
        store, _, _ = self._need()
        jobs = (store.list_jobs(limit) if everything else
                store.jobs_with_capabilities([job_token_digest(t) for t in tokens], limit))
        return [self.job_status(j.id) for j in jobs]

    def may_control(self, job_id: str, tokens: list[str], everything: bool) -> bool:
        """Whether the caller may cancel ``job_id``: the instructor, or the holder of the job's token."""
        if everything:
            return True
        store, _, _ = self._need()
        digest = store.capability_digest(job_id)
        return digest is not None and any(hmac.compare_digest(job_token_digest(t), digest) for t in tokens)

    def job_results(self, job_id: str) -> dict[str, Any]:
        store, _, _ = self._need()
        status = self.job_status(job_id)
        return {"job_id": job_id, "status": status["status"], "total": status["total"], "done": status["done"],
                "runs": [run_record(it) for it in store.items(job_id)]}

    def job_results_csv(self, job_id: str) -> str:
        store, _, _ = self._need()
        self.job_status(job_id)
        return results_csv(store.items(job_id))

    def cancel_job(self, job_id: str, tokens: list[str], everything: bool) -> dict[str, Any]:
        _, _, executor = self._need()
        status = self.job_status(job_id)
        if not self.may_control(job_id, tokens, everything):
            raise ApiError(403, [(("header", JOB_TOKEN_HEADER),
                                  "only whoever started this job (its job_token in the X-Job-Token header) or "
                                  "the instructor may cancel it")], "forbidden")
        if not executor.cancel(job_id):
            raise ApiError(409, [(("path", "job_id"), f"job {job_id} has already ended ({status['status']})")],
                           "conflict")
        return self.job_status(job_id)


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("nonlinear-control-lab")
    except Exception:
        return "unknown"
