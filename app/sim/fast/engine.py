"""Python side of the compiled closed loop: checks, packing, precomputation, result assembly.

Everything that can be prepared outside the loop is: the desired trajectory
at every tick (``evaluate_many``, as the plain loop does), the sensor noise
(drawn from the same ``numpy.random.default_rng(seed)`` in the same order,
two ``standard_normal(n)`` per tick, so the runs match) and the disturbance
at every RK4 stage time (the times are formed by the same arithmetic as in
the plain loop). Error messages are rebuilt by replaying the failing
evaluation through the plain model or controller, so they read the same.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, Iterable, Mapping

import numpy as np

from app.control.base import Controller
from app.control.feedforward import Feedforward
from app.arms.base import DynamicsError, Model, as_vector
from app.sim.disturbances import ConstantDisturbance, PulseDisturbance, SinusoidDisturbance, StepDisturbance
from app.sim.fast.controllers import CONTROLLER_CODES, controller_code, pack_controller, third_signal
from app.sim.fast.kernels import RUNNERS
from app.sim.fast.models import MODEL_CODES, model_code, pack_model
from app.sim.simulator import SimResult, _acceleration

__all__ = ["FastPathUnsupported", "supports", "simulate_fast", "warm_up", "WARM_UP_MODELS", "is_ready",
           "preload"]

_SIMULATE_OPTIONS = {"substeps", "integrator", "computation_delay", "disturbance", "noise_std", "seed",
                     "stick_velocity", "max_state"}


class FastPathUnsupported(ValueError):
    """The (plant, controller, options) combination has no compiled kernel; use the plain loop."""


def supports(plant: Model, controller: Controller, options: Mapping[str, Any] | None = None) -> bool:
    """Whether :func:`simulate_fast` can run this combination.

    True for the built-in models (not the serial chain) under the built-in
    joint-space laws, with the controller's estimate of a supported class,
    the RK4 integrator and only the options :func:`app.sim.simulator.simulate`
    knows. Student (sandboxed) controllers, subclasses of the built-in
    classes, the Cartesian laws and ``integrator="scipy"`` are not.
    """
    options = dict(options or {})
    if set(options) - _SIMULATE_OPTIONS or options.get("integrator", "rk4") != "rk4":
        return False
    if model_code(plant) is None or controller_code(controller) is None:
        return False
    estimate = getattr(controller, "model", None)
    # the compiled loops are specialised per model class, the estimate's included
    return type(estimate) is type(plant) and controller.n == plant.n


@lru_cache(maxsize=1)
def _signature() -> tuple:
    """The numba argument types every compiled loop is called with (the same for every model).

    Mirrors the call in :func:`simulate_fast`: float64 C arrays of fixed rank, Python bools,
    ints and floats, the arguments after the fifth gathered into numba's star-args tuple;
    ``tests/test_fast_path.py`` checks it against the compiled signature.
    """
    from numba import typeof, types

    f1, f2, f3, f4 = np.zeros(1), np.zeros((1, 1)), np.zeros((1, 1, 1)), np.zeros((1, 1, 1, 1))
    values = (f1, f1, f1, f1, True, 0, f2, f1, f1, f1, f1, 0.0, 1, True, f2, f2, f2, True, f3, f1, f1, True, f4,
              0.0, 0.0, f2, f2, f2, f2, f3, np.zeros(1, dtype=np.int64), f2)
    head = tuple(typeof(v) for v in values[:5])  # the loops' named arguments, then *args as one tuple
    return head + (types.Tuple([typeof(v) for v in values[5:]]),)


def is_ready(plant: Model, load: bool = False) -> bool:
    """Whether the compiled loop for ``plant``'s model is ready in this process, without compiling.

    Ready means already compiled or loaded here; with ``load`` also a loop that
    numba's disk cache holds, which is then loaded (well under a second).
    Never starts a compilation (tens of seconds), so ``engine="auto"`` can
    ask it on a request's path.
    """
    code = model_code(plant)
    if code is None:
        return False
    disp = RUNNERS[code]
    sig = _signature()
    if sig in disp.overloads:
        return True
    if not load:
        return False
    try:  # numba's own cache lookup (Dispatcher.compile), minus the compile on a miss
        from numba.core.compiler_lock import global_compiler_lock

        with global_compiler_lock:
            if sig in disp.overloads:
                return True
            cres = disp._cache.load_overload(sig, disp.targetctx)
            if cres is None:
                return False
            if not cres.objectmode:
                disp.targetctx.insert_user_function(cres.entry_point, cres.fndesc, [cres.library])
            disp.add_overload(cres)
            return True
    except Exception:  # another numba version's internals: report "not ready", the plain loop runs
        return False


def preload(models: Iterable[str] | None = None) -> dict[str, bool]:
    """Load the disk-cached loops of ``models`` (default :data:`WARM_UP_MODELS`) into this process.

    Never compiles; returns which models are ready. A worker process calls it
    (as a pool task) once the server's warm-up has filled the cache.
    """
    from app.dynamics import MODELS

    names = list(WARM_UP_MODELS if models is None else models)
    return {name: is_ready(MODELS.get(name)(), load=True) for name in names}


def preload_task(payload: Any = None) -> dict[str, bool]:
    """:func:`preload` as a worker-pool task: ``{"models": [...]}`` or None."""
    return preload((payload or {}).get("models"))


def _disturbance_samples(dist: Any, times: np.ndarray, n: int) -> np.ndarray:
    """tau_d at every stage time, shape times.shape + (n,); vectorised for the built-in types."""
    kind = type(dist)
    if kind in (ConstantDisturbance, StepDisturbance, PulseDisturbance, SinusoidDisturbance) and dist.dim == n:
        if kind is ConstantDisturbance:
            env = np.ones_like(times)
        elif kind is StepDisturbance:
            env = np.where(times >= dist.start, 1.0, 0.0)
        elif kind is PulseDisturbance:
            env = np.where((dist.start <= times) & (times < dist.start + dist.width), 1.0, 0.0)
        else:
            env = np.sin(2.0 * np.pi * dist.frequency * times)
        return np.asarray(dist.torque, dtype=float) * env[..., None]
    flat = [np.broadcast_to(np.asarray(dist(float(tt)), dtype=float), (n,)) for tt in times.ravel()]
    return np.array(flat).reshape(times.shape + (n,))


def simulate_fast(
    plant: Model,
    controller: Controller,
    trajectory: Any,
    q0: Any,
    qd0: Any,
    duration: float,
    servo_rate: float,
    *,
    substeps: int = 1,
    integrator: str = "rk4",
    computation_delay: bool = False,
    disturbance: Any = None,
    noise_std: tuple[Any, Any] | None = None,
    seed: int = 0,
    stick_velocity: float = 1e-3,
    max_state: float = 1e6,
) -> SimResult:
    """The compiled version of :func:`app.sim.simulator.simulate`; same arguments, same result.

    q, qd, tau agree with the plain loop to about 1e-14 (the 2x2 / 3x3
    solves and matrix-vector products sum in another order than LAPACK/BLAS),
    and status, stop tick and messages are the same. All signals of the
    built-in laws are recorded (``tau_servo``, ``tau_model``, plus
    ``integral`` for PID and ``model_age`` for dual rate).

    Raises
    ------
    FastPathUnsupported
        If :func:`supports` is false for these arguments.
    ValueError
        On the same bad arguments as the plain loop.
    """
    options = {"substeps": substeps, "integrator": integrator}
    if not supports(plant, controller, options):
        raise FastPathUnsupported(
            f"no compiled kernel for plant {type(plant).__name__} with controller {type(controller).__name__} "
            f"(integrator {integrator!r}); use app.sim.simulator.simulate")
    n = plant.n
    # -- the same argument checks as the plain loop -------------------------------
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a finite positive number of seconds, got {duration}")
    if not (np.isfinite(servo_rate) and servo_rate > 0):
        raise ValueError(f"servo_rate must be a finite positive rate in Hz, got {servo_rate}")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps}")
    substeps = int(substeps)
    q = as_vector(q0, n, "q0").copy()
    qd = as_vector(qd0, n, "qd0").copy()

    dt = 1.0 / servo_rate
    n_ticks = int(round(duration * servo_rate))
    t = np.arange(n_ticks + 1) * dt
    if hasattr(trajectory, "evaluate_many"):
        # fresh writeable C arrays: a read-only input would be a new type (a new numba compilation)
        q_d, qd_d, qdd_d = (np.array(np.asarray(a, dtype=float).reshape(len(t), n), order="C")
                            for a in trajectory.evaluate_many(t))
    else:
        rows = [trajectory.evaluate(tk) for tk in t]
        q_d, qd_d, qdd_d = (np.array([r[i] for r in rows], dtype=float).reshape(len(t), n) for i in range(3))

    if noise_std is not None:
        std_q = np.array(np.broadcast_to(np.asarray(noise_std[0], dtype=float), (n,)), order="C")
        std_qd = np.array(np.broadcast_to(np.asarray(noise_std[1], dtype=float), (n,)), order="C")
        # Two standard_normal(n) per tick, q first: one draw of the whole block gives the same stream.
        noise = np.random.default_rng(seed).standard_normal((n_ticks + 1) * 2 * n).reshape(n_ticks + 1, 2, n)
    else:
        std_q = std_qd = np.zeros(n)
        noise = np.zeros((1, 2, n))

    h = dt / substeps
    if disturbance is not None:
        ts = t[:, None] + np.arange(substeps) * h  # the stage times, formed as in the plain loop
        times = np.stack([ts, ts + 0.5 * h, ts + h], axis=-1)
        D = np.array(_disturbance_samples(disturbance, times, n), order="C")
    else:
        D = np.zeros((1, 1, 3, n))

    controller.reset()
    est = controller.model
    if type(controller) is Feedforward and controller.params.table \
            and type(est).check_domain is not Model.check_domain:
        controller.plan(trajectory, t)  # raises like the plain loop if the path leaves the domain

    mp, mc = pack_model(plant)
    ep, ec = pack_model(est)
    K, fl = pack_controller(controller)
    qs, qds, qdds, taus = (np.empty((n_ticks + 1, n)) for _ in range(4))
    sigs = np.empty((n_ticks + 1, 3, n))
    info = np.zeros(3, dtype=np.int64)
    errstate = np.zeros((3, n))
    RUNNERS[model_code(plant)](mp, mc, ep, ec, bool(np.any(mc > 0)), CONTROLLER_CODES[type(controller)], K, fl,
             q, qd, t, dt, substeps, bool(computation_delay), q_d, qd_d, qdd_d, noise_std is not None, noise,
             std_q, std_qd, disturbance is not None, D, float(stick_velocity), float(max_state),
             qs, qds, qdds, taus, sigs, info, errstate)

    code, last = int(info[0]), int(info[1])
    status, message, t_stop = "ok", "", None
    if code in (1, 2):
        tk = t[last + 1]
        status, t_stop = "controller_error", tk
        message = _controller_message(controller, code, tk, last + 1, errstate, q_d, qd_d, qdd_d, n)
    elif code == 3:
        tk = t[last + 1]
        status, t_stop = "domain_error", tk
        message = f"plant left its domain at t = {tk:.6g} s: {_plant_message(plant, errstate, stick_velocity)}"
    elif code == 4:
        tk = t[last]
        status, t_stop = "domain_error", tk + dt
        message = (f"plant left its domain between t = {tk:.6g} s and {tk + dt:.6g} s: "
                   f"{_plant_message(plant, errstate, stick_velocity)}")
    elif code == 5:
        tk = t[last]
        status, t_stop = "diverged", tk + dt
        qq, vv = errstate[0], errstate[1]
        big = max(float(np.max(np.abs(qq))), float(np.max(np.abs(vv)))) \
            if np.all(np.isfinite(qq)) and np.all(np.isfinite(vv)) else np.inf
        what = "became NaN or infinite" if not np.isfinite(big) else f"exceeded {max_state:g} (|state| = {big:.3g})"
        message = f"state {what} at t = {tk + dt:.6g} s; the closed loop is unstable or the step too coarse"

    m = last + 1
    signals = {"tau_servo": sigs[:m, 0].copy(), "tau_model": sigs[:m, 1].copy()}
    third = third_signal(controller)
    if third == "integral":
        signals["integral"] = sigs[:m, 2].copy()
    elif third == "model_age":
        signals["model_age"] = sigs[:m, 2, :1].copy()
    if m == 0:  # as the plain loop: np.array([]) per key, no keys if no tick produced signals
        signals = {} if code in (1, 2) else {key: np.array([]) for key in signals}
    return SimResult(t=t[:m], q=qs[:m], qd=qds[:m], qdd=qdds[:m], tau=taus[:m], q_d=q_d[:m], qd_d=qd_d[:m],
                     qdd_d=qdd_d[:m], signals=signals, status=status, message=message, t_stop=t_stop,
                     servo_rate=float(servo_rate), final_tick_held=status == "ok")


def _plant_message(plant: Model, errstate: np.ndarray, stick_velocity: float) -> str:
    """The plain model's own error text for the failing evaluation."""
    try:
        _acceleration(plant, errstate[0].copy(), errstate[1].copy(), errstate[2].copy(), stick_velocity)
    except DynamicsError as exc:
        return str(exc)
    return f"{plant.name}: M(q) is singular or outside the model's domain at q = {errstate[0].tolist()}"


def _controller_message(controller: Controller, code: int, tk: float, k: int, errstate: np.ndarray,
                        q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray, n: int) -> str:
    if code == 2:
        cmd = errstate[2]
        return f"controller returned {cmd.tolist()} at t = {tk:.6g} s; expected {n} finite torques"
    controller.reset()  # the failing laws are model evaluations, independent of the law's state
    try:
        controller(tk, errstate[0].copy(), errstate[1].copy(), q_d[k], qd_d[k], qdd_d[k])
    except DynamicsError as exc:
        return f"controller failed at t = {tk:.6g} s: {exc}"
    except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
        return f"controller failed at t = {tk:.6g} s: {type(exc).__name__}: {exc}"
    finally:
        controller.reset()
    return f"controller failed at t = {tk:.6g} s: the model estimate left its domain"


#: Models warm_up() prepares by default: every model with a compiled loop, the playground's arms first. The
#: exercises' plants belong here too: the grader simulates a student's law on them through the hybrid loop
#: (compiled plant, sandboxed law), which a server can use only once the loop is in numba's disk cache; left
#: out, a fresh server graded on the plain loop, 4x slower for Exercise 10.10.
WARM_UP_MODELS = tuple(cls.name for cls in sorted(MODEL_CODES, key=MODEL_CODES.get))  # codes 0-2: the arms


def warm_up(models: Iterable[str] | None = None, coulomb: bool = False) -> dict[str, float]:
    """Compile (or load from numba's disk cache) the compiled loops; seconds per model.

    One loop is compiled per model class (and per Coulomb-or-not for the
    models with a Coulomb parameter); it covers every control law. From the
    disk cache a loop loads in well under a second; a first compilation takes
    tens of seconds per model, so call this at server start-up.

    Parameters
    ----------
    models
        Registered model names (default :data:`WARM_UP_MODELS`); ``"all"`` for every supported one.
    coulomb
        Also prepare the Coulomb-friction variant of the models that have one.
    """
    import time

    from app.control.computed_torque import ComputedTorque
    from app.dynamics import MODELS

    class _Hold:  # a set point at the model's default state, cheap to evaluate
        def __init__(self, q):
            self.q = q

        def evaluate_many(self, tt):
            z = np.zeros((len(tt), self.q.size))
            return z + self.q, z, z

    if models == "all":
        names = [cls.name for cls in MODEL_CODES]
    else:
        names = list(WARM_UP_MODELS if models is None else models)
    spent: dict[str, float] = {}
    for name in names:
        start = time.perf_counter()
        variants = [False, True] if coulomb else [False]
        for with_c in variants:
            plant = MODELS.get(name)()
            levels = np.asarray(plant.coulomb_level())
            if with_c:
                if "coulomb" in type(plant).Params.model_fields:
                    plant = plant.with_params(coulomb=[0.1] * plant.n)
                elif "c" in type(plant).Params.model_fields:
                    plant = plant.with_params(c=0.1)
                elif "b_c" in type(plant).Params.model_fields:
                    plant = plant.with_params(b_c=0.1)
                else:
                    continue
            elif np.any(levels > 0):
                continue
            q = plant.default_state()
            qd = np.full(plant.n, 0.1)  # Exercise 10.17's inertia needs xd > 0
            simulate_fast(plant, ComputedTorque(type(plant)(plant.params), dt=0.01), _Hold(q), q, qd, 0.02, 100.0)
        spent[name] = time.perf_counter() - start
    return spent
