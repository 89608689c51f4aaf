"""Sampled-data simulation: a continuous plant under a digital controller (Section 10.5).

At every servo tick t_k = k / servo_rate the controller reads the (optionally
noisy) state, computes a torque, and that torque is held constant until the
next tick (zero-order hold). Between ticks the plant is integrated by
fixed-step RK4 (``substeps`` steps per tick) or, as an accuracy reference, by
scipy's adaptive ``solve_ivp``. Optional: a one-tick computation delay, a
disturbance torque tau_d(t) at the joints (Fig. 10.8), seeded sensor noise and
a true plant different from the controller's model estimate.

Coulomb friction
----------------
``c sgn(qd)`` is discontinuous at qd = 0, where a naive integrator either
chatters (the sign flips every step) or, with a smoothed sign, hides stiction.
We use the Karnopp stick-slip model: a joint whose speed is inside a small
band ``|qd_i| < stick_velocity`` is *stuck* if the friction needed to hold it
(computed with the other stuck joints locked) is within ``+-c_i``; then its
acceleration is zero and friction takes exactly that holding value. Otherwise
it slips with friction ``c_i sgn(.)`` opposing the motion (or, inside the band,
opposing the applied force). After every RK4 step, a joint whose velocity changed sign within the step
has its velocity set to zero (friction stopped it somewhere inside the step;
whether it sticks or reverses is decided by the stick test of the next step),
and so does a joint that the stick test holds (so it rests instead of
creeping at its small band velocity). This costs an error of order
(acceleration x step) at each reversal, never chatter. The scipy reference
integrator uses the same friction law but no velocity resets: use it for
smooth plants.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from app.control.base import Controller
from app.arms.base import DynamicsError, Model, as_vector
from app.sim.metrics import error_metrics

__all__ = ["SimResult", "simulate", "karnopp_friction"]

Disturbance = Callable[[float], np.ndarray]


@dataclass
class SimResult:
    """Everything a run produced, sampled at the servo ticks.

    Arrays have one row per tick, ``t[k] = k / servo_rate``; ``tau[k]`` is the
    torque *applied* over [t_k, t_k+1) (the held controller output, delayed by
    one tick when a computation delay is simulated), ``qdd[k]`` the plant's
    acceleration under ``tau[k]`` at t_k, ``error = q_d - q`` (eq. 10.16,
    true state, not the noisy measurement). ``signals`` holds the controller's
    internal signals. ``status`` is ``"ok"``, ``"diverged"`` (NaN or runaway
    state), ``"domain_error"`` (the plant left its domain, e.g. a singular M)
    or ``"controller_error"`` (the law returned no finite torque of length n);
    then ``message`` says when and why and the arrays stop at that tick.

    The last tick of a completed run (t = duration) starts no interval, so no
    new torque is applied there: the controller is still called (its signals
    are recorded) but ``tau[-1]`` repeats the torque held over the last
    interval (a run of a single tick keeps its one command, never applied)
    and ``final_tick_held`` is True. A zero-order-hold plot of ``tau`` thus
    ends flat, every series keeps one row per tick, and the torque metrics
    use :attr:`tau_applied`, which leaves that row out. A run that stops
    early applied every torque it recorded.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    q_d: np.ndarray
    qd_d: np.ndarray
    qdd_d: np.ndarray
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    status: str = "ok"
    message: str = ""
    t_stop: float | None = None
    servo_rate: float = 0.0
    final_tick_held: bool = False

    @property
    def tau_applied(self) -> np.ndarray:
        """The rows of ``tau`` applied over an interval: all but the held last row of a completed run."""
        return self.tau[:-1] if self.final_tick_held and len(self.tau) else self.tau

    @property
    def error(self) -> np.ndarray:
        return self.q_d - self.q

    @property
    def error_dot(self) -> np.ndarray:
        return self.qd_d - self.qd

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def metrics(self, settle_fraction: float = 0.02) -> dict[str, Any]:
        """Summary metrics of the error and of the applied torques (see :func:`app.sim.metrics.error_metrics`)."""
        return error_metrics(self.t, self.error, self.tau_applied, settle_fraction=settle_fraction)


def karnopp_friction(plant: Model, q: np.ndarray, qd: np.ndarray, applied: np.ndarray,
                     stick_velocity: float) -> tuple[np.ndarray, np.ndarray]:
    """Friction F of eq. 10.12 under the Karnopp stick-slip model (see module doc).

    Parameters
    ----------
    applied
        Everything but friction on the right of M qdd = ...: tau + tau_d - V - G.

    Returns
    -------
    friction, stuck
        The friction vector and the mask of joints held by stiction.

    Notes
    -----
    Joints outside the band get ``smooth + c sgn(qd)``. For the band joints we
    start by assuming all stuck (qdd = 0 there), solve the free joints'
    accelerations from the partitioned M, and read off the friction ``h`` each
    stuck joint needs. Joints whose Coulomb part ``h - smooth`` exceeds ``c``
    break loose with friction ``c`` in that direction; repeat until the stuck
    set is consistent (at most n rounds).
    """
    c = plant.coulomb_level()
    smooth = plant.smooth_friction(q, qd)
    f = smooth + c * np.sign(qd)
    band = (np.abs(qd) < stick_velocity) & (c > 0)
    if not np.any(band):
        return f, band
    m = plant.mass_matrix(q, qd)
    stuck = band.copy()
    for _ in range(int(band.sum())):
        free = ~stuck
        if np.any(free):
            qdd_free = np.linalg.solve(m[np.ix_(free, free)], applied[free] - f[free])
            hold = applied[stuck] - m[np.ix_(stuck, free)] @ qdd_free
        else:
            hold = applied[stuck].copy()
        coulomb_needed = hold - smooth[stuck]
        breaks = np.abs(coulomb_needed) > c[stuck]
        if not np.any(breaks):
            f[stuck] = hold
            return f, stuck
        idx = np.flatnonzero(stuck)[breaks]
        f[idx] = smooth[idx] + c[idx] * np.sign(coulomb_needed[breaks])
        stuck[idx] = False
        if not np.any(stuck):
            break
    return f, stuck


def _applied(plant: Model, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Everything but friction on the right of M qdd = ...: ``tau - V - G`` (``tau`` includes tau_d)."""
    return tau - plant.velocity_terms(q, qd) - plant.gravity(q)


def _acceleration(plant: Model, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
                  stick_velocity: float) -> np.ndarray:
    """qdd of the true plant with the Karnopp friction model."""
    applied = _applied(plant, q, qd, tau)
    f, _ = karnopp_friction(plant, q, qd, applied, stick_velocity)
    return plant.solve_mass(q, qd, applied - f)


def _settle(plant: Model, t: float, q: np.ndarray, qd: np.ndarray, v_before: np.ndarray, tau: np.ndarray,
            dist: Disturbance, stick_velocity: float) -> None:
    """After a step: zero the velocity of Coulomb joints that reversed or are held by stiction.

    A reversal within the step means friction stopped the joint inside it; a
    joint in the stick band whose holding force is within +-c is at rest (so
    it does not creep at its small band velocity).
    """
    c = plant.coulomb_level()
    if not np.any(c > 0):
        return
    qd[(c > 0) & (v_before * qd < 0)] = 0.0
    if np.any((np.abs(qd) < stick_velocity) & (c > 0)):
        applied = _applied(plant, q, qd, tau + dist(t))
        _, stuck = karnopp_friction(plant, q, qd, applied, stick_velocity)
        qd[stuck] = 0.0


def controller_command(controller: Controller, tk: float, qm: np.ndarray, qdm: np.ndarray, q_d: np.ndarray,
                       qd_d: np.ndarray, qdd_d: np.ndarray, n: int) -> tuple[np.ndarray | None, str]:
    """One call of the control law at tick time ``tk`` on the measured state.

    Returns the torque command, or ``None`` and the reason (the run then stops
    with status ``controller_error``): the law raised, or did not return ``n``
    finite torques. The law gets copies of the state so it cannot change the plant's.
    """
    try:
        if controller.copies_state:
            cmd = controller(tk, qm, qdm, q_d, qd_d, qdd_d)
            if controller.checks_torque:
                return cmd, ""
            cmd = np.asarray(cmd, dtype=float)
        else:
            cmd = np.asarray(controller(tk, qm.copy(), qdm.copy(), q_d, qd_d, qdd_d), dtype=float)
    except DynamicsError as exc:
        return None, f"controller failed at t = {tk:.6g} s: {exc}"
    except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
        return None, f"controller failed at t = {tk:.6g} s: {type(exc).__name__}: {exc}"
    if cmd.shape != (n,) or not np.isfinite(cmd).all():
        return None, (f"controller returned {cmd.tolist() if cmd.size <= 12 else cmd.shape} at t = {tk:.6g} s; "
                      f"expected {n} finite torques")
    return cmd, ""


def simulate(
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
    disturbance: Disturbance | None = None,
    noise_std: tuple[Any, Any] | None = None,
    seed: int = 0,
    stick_velocity: float = 1e-3,
    max_state: float = 1e6,
) -> SimResult:
    """Run the sampled-data closed loop and record it.

    Parameters
    ----------
    plant
        The true plant (may differ from ``controller.model``, the estimate).
    controller
        Called once per tick; its ``dt`` should equal ``1 / servo_rate``.
    trajectory
        Anything with ``evaluate(t) -> (q_d, qd_d, qdd_d)`` (and optionally
        ``evaluate_many``), e.g. the specs of :mod:`app.sim.trajectories`.
    q0, qd0
        Initial state of the plant.
    duration, servo_rate
        Run length [s] and servo (sampling) rate [Hz].
    substeps
        RK4 steps per servo tick (plant integration only; the torque is held).
    integrator
        ``"rk4"`` (fixed step) or ``"scipy"`` (adaptive ``solve_ivp``, DOP853,
        tight tolerances; a reference for smooth plants).
    computation_delay
        Apply each torque one tick late (zero torque during the first tick).
    disturbance
        tau_d(t) added to the actuator torque (Fig. 10.8), evaluated inside the
        integrator at the stage times.
    noise_std
        (std of q noise, std of qd noise): scalars or n-vectors; Gaussian,
        drawn from ``numpy.random.default_rng(seed)``. The controller sees the
        noisy values; the plant and the recorded state are the true ones.
    stick_velocity
        Width of the Karnopp stick band for Coulomb friction [rad/s or m/s].
    max_state
        A run whose |q| or |qd| exceeds this is stopped as diverged.

    Returns
    -------
    SimResult
        Same inputs and seed give bit-identical results.
    """
    n = plant.n
    if controller.n != n:
        raise ValueError(f"controller is built for {controller.n} joints but the plant has {n}")
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a finite positive number of seconds, got {duration}")
    if not (np.isfinite(servo_rate) and servo_rate > 0):
        raise ValueError(f"servo_rate must be a finite positive rate in Hz, got {servo_rate}")
    if integrator not in ("rk4", "scipy"):
        raise ValueError(f"integrator must be 'rk4' or 'scipy', got {integrator!r}")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps}")
    q = as_vector(q0, n, "q0").copy()
    qd = as_vector(qd0, n, "qd0").copy()

    dt = 1.0 / servo_rate
    n_ticks = int(round(duration * servo_rate))
    t = np.arange(n_ticks + 1) * dt
    if hasattr(trajectory, "evaluate_many"):
        q_d, qd_d, qdd_d = (np.asarray(a, dtype=float).reshape(len(t), n) for a in trajectory.evaluate_many(t))
    else:
        rows = [trajectory.evaluate(tk) for tk in t]
        q_d, qd_d, qdd_d = (np.array([r[i] for r in rows], dtype=float).reshape(len(t), n) for i in range(3))

    rng = np.random.default_rng(seed)
    if noise_std is not None:
        std_q = np.broadcast_to(np.asarray(noise_std[0], dtype=float), (n,))
        std_qd = np.broadcast_to(np.asarray(noise_std[1], dtype=float), (n,))
    no_dist = np.zeros(n)
    dist = disturbance if disturbance is not None else (lambda _t: no_dist)

    qs, qds, qdds, taus = (np.empty((n_ticks + 1, n)) for _ in range(4))
    signals: dict[str, list[np.ndarray]] = {}
    controller.reset()
    controller.plan(trajectory, t)
    pending = np.zeros(n)  # the torque in flight when a computation delay is simulated
    status, message, t_stop, last = "ok", "", None, n_ticks
    h = dt / substeps

    def accel(tt: float, qq: np.ndarray, vv: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return _acceleration(plant, qq, vv, tau + dist(tt), stick_velocity)

    for k in range(n_ticks + 1):
        tk = t[k]
        # --- the controller's tick -------------------------------------------------
        if noise_std is not None:
            qm = q + std_q * rng.standard_normal(n)
            qdm = qd + std_qd * rng.standard_normal(n)
        else:
            qm, qdm = q, qd
        cmd, message = controller_command(controller, tk, qm, qdm, q_d[k], qd_d[k], qdd_d[k], n)
        if cmd is None:
            status, last, t_stop = "controller_error", k - 1, tk
            break
        if k < n_ticks or k == 0:  # the last tick starts no interval: the last interval's torque stays held
            tau = pending if computation_delay else cmd
            if computation_delay:
                pending = cmd
        for key, val in controller.signals().items():
            signals.setdefault(key, []).append(np.array(val, dtype=float).reshape(-1))
        # --- record the state and the held torque ------------------------------------
        qs[k], qds[k], taus[k] = q, qd, tau
        try:
            qdds[k] = accel(tk, q, qd, tau)
        except DynamicsError as exc:
            status, message = "domain_error", f"plant left its domain at t = {tk:.6g} s: {exc}"
            last, t_stop = k - 1, tk
            break
        if k == n_ticks:
            break
        # --- integrate the plant over [t_k, t_k+1) with tau held ----------------------
        try:
            if integrator == "rk4":
                for s in range(substeps):
                    ts = tk + s * h
                    v_before = qd
                    q, qd = _rk4_step(accel, ts, q, qd, tau, h)
                    _settle(plant, ts + h, q, qd, v_before, tau, dist, stick_velocity)
            else:
                q, qd = _scipy_interval(accel, tk, tk + dt, q, qd, tau)
        except DynamicsError as exc:
            status, message = "domain_error", f"plant left its domain between t = {tk:.6g} s and {tk + dt:.6g} s: {exc}"
            last, t_stop = k, tk + dt
            break
        big = max(float(np.max(np.abs(q))), float(np.max(np.abs(qd)))) if np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) else np.inf
        if not big <= max_state:
            what = "became NaN or infinite" if not np.isfinite(big) else f"exceeded {max_state:g} (|state| = {big:.3g})"
            status, message = "diverged", f"state {what} at t = {tk + dt:.6g} s; the closed loop is unstable or the step too coarse"
            last, t_stop = k, tk + dt
            break

    m = last + 1
    sig = {key: np.array(vals[:m]) for key, vals in signals.items()}
    return SimResult(t=t[:m], q=qs[:m], qd=qds[:m], qdd=qdds[:m], tau=taus[:m], q_d=q_d[:m], qd_d=qd_d[:m],
                     qdd_d=qdd_d[:m], signals=sig, status=status, message=message, t_stop=t_stop,
                     servo_rate=float(servo_rate), final_tick_held=status == "ok")


def _rk4_step(accel: Callable, t: float, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
              h: float) -> tuple[np.ndarray, np.ndarray]:
    """One classical Runge-Kutta step of (q, qd)' = (qd, qdd) with tau held."""
    k1q, k1v = qd, accel(t, q, qd, tau)
    k2q = qd + 0.5 * h * k1v
    k2v = accel(t + 0.5 * h, q + 0.5 * h * k1q, k2q, tau)
    k3q = qd + 0.5 * h * k2v
    k3v = accel(t + 0.5 * h, q + 0.5 * h * k2q, k3q, tau)
    k4q = qd + h * k3v
    k4v = accel(t + h, q + h * k3q, k4q, tau)
    q_new = q + (h / 6.0) * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
    qd_new = qd + (h / 6.0) * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
    return q_new, qd_new


def _scipy_interval(accel: Callable, t0: float, t1: float, q: np.ndarray, qd: np.ndarray,
                    tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from scipy.integrate import solve_ivp

    n = len(q)

    def f(tt: float, x: np.ndarray) -> np.ndarray:
        return np.concatenate([x[n:], accel(tt, x[:n], x[n:], tau)])

    sol = solve_ivp(f, (t0, t1), np.concatenate([q, qd]), method="DOP853", rtol=1e-11, atol=1e-12)
    if not sol.success:
        raise DynamicsError(f"solve_ivp failed: {sol.message}")
    x = sol.y[:, -1]
    return x[:n].copy(), x[n:].copy()
