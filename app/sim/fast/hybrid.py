"""Compiled plant, Python controller: the fast path for control laws the kernels do not know.

A student's controller (run in the sandbox), a subclass of a built-in law or
any other :class:`~app.control.base.Controller` cannot run inside the
compiled loop, but the plant can: :func:`simulate_hybrid` is
:func:`app.sim.simulator.simulate` with the controller's part of every tick
(noise, the call, the checks of its answer, the computation delay, the
signals) done by the same Python statements, and the plant's part (record
the acceleration, the RK4 substeps with the torque held, Karnopp friction,
disturbance, divergence check) done by the compiled loop of
:mod:`app.sim.fast.kernels`, called for one tick with the open-loop law
holding the controller's torque. For the built-in arms the plant's part
costs a few microseconds instead of a few hundred, so a run is about as
fast as its controller. Results equal the plain loop's to 1e-12
(tests/test_fast_path.py), for the same reason the fully compiled loop's do.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.control.base import Controller
from app.arms.base import Model, as_vector
from app.sim.fast.controllers import CONTROLLER_CODES
from app.sim.fast.engine import _SIMULATE_OPTIONS, _disturbance_samples, _plant_message
from app.sim.fast.kernels import RUNNERS
from app.sim.fast.models import model_code, pack_model
from app.sim.simulator import SimResult, controller_command

__all__ = ["supports_plant", "simulate_hybrid"]

_OPEN_LOOP = 10  # the kernels' code of the open-loop law: it holds K[5] as the torque
assert 10 in CONTROLLER_CODES.values()


def supports_plant(plant: Model, options: dict[str, Any] | None = None) -> bool:
    """Whether :func:`simulate_hybrid` can run this plant with these simulator options (any controller)."""
    options = dict(options or {})
    if set(options) - _SIMULATE_OPTIONS or options.get("integrator", "rk4") != "rk4":
        return False
    return model_code(plant) is not None


def simulate_hybrid(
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
    """:func:`app.sim.simulator.simulate` with the plant compiled; same arguments, same result to 1e-12.

    Raises
    ------
    ValueError
        If the plant has no compiled kernel or ``integrator`` is not ``"rk4"``
        (see :func:`supports_plant`), and on the plain loop's bad arguments.
    """
    if not supports_plant(plant, {"integrator": integrator}):
        raise ValueError(f"no compiled plant for {type(plant).__name__} with integrator {integrator!r}; "
                         f"use app.sim.simulator.simulate")
    n = plant.n
    # -- the plain loop's checks and set-up, statement for statement ---------------
    if controller.n != n:
        raise ValueError(f"controller is built for {controller.n} joints but the plant has {n}")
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
        q_d, qd_d, qdd_d = (np.asarray(a, dtype=float).reshape(len(t), n) for a in trajectory.evaluate_many(t))
    else:
        rows = [trajectory.evaluate(tk) for tk in t]
        q_d, qd_d, qdd_d = (np.array([r[i] for r in rows], dtype=float).reshape(len(t), n) for i in range(3))

    rng = np.random.default_rng(seed)
    if noise_std is not None:
        std_q = np.broadcast_to(np.asarray(noise_std[0], dtype=float), (n,))
        std_qd = np.broadcast_to(np.asarray(noise_std[1], dtype=float), (n,))

    # -- the compiled plant's arguments, allocated once --------------------------------
    h = dt / substeps
    if disturbance is not None:
        ts = t[:, None] + np.arange(substeps) * h  # the stage times, formed as in the plain loop
        D = np.array(_disturbance_samples(disturbance, np.stack([ts, ts + 0.5 * h, ts + h], axis=-1), n),
                     order="C")
    else:
        D = np.zeros((1, 1, 3, n))
    mp, mc = pack_model(plant)
    has_c = bool(np.any(mc > 0))
    K = np.zeros((6, n))
    fl = np.zeros(8)
    two = [np.zeros(2), np.zeros(1)]  # the tick's times: [t_k, t_k+1], or [t_k] at the last tick
    zeros2 = np.zeros((2, n))
    noise0, std0 = np.zeros((1, 2, n)), np.zeros(n)
    out_q, out_qd, out_qdd, out_tau = (np.empty((2, n)) for _ in range(4))
    out_sig = np.empty((2, 3, n))
    info = np.zeros(3, dtype=np.int64)
    errstate = np.zeros((3, n))
    runner = RUNNERS[model_code(plant)]

    def plant_tick(k: int, tau: np.ndarray) -> int:
        """Record qdd at t_k and (unless k is the last tick) integrate over [t_k, t_k+1); the kernel's code."""
        last = k == n_ticks
        tt = two[1] if last else two[0]
        tt[0] = t[k]
        if not last:
            tt[1] = t[k + 1]
        K[5] = tau
        dk = D[k:k + len(tt)] if disturbance is not None else D
        runner(mp, mc, mp, mc, has_c, _OPEN_LOOP, K, fl, q, qd, tt, dt, substeps, False, zeros2, zeros2, zeros2,
               False, noise0, std0, std0, disturbance is not None, dk, float(stick_velocity), float(max_state),
               out_q, out_qd, out_qdd, out_tau, out_sig, info, errstate)
        code = int(info[0])
        if code == 3 and info[1] == 0:
            return 0  # the next tick's record fails: reported there, after its controller call, as the plain loop
        return code

    qs, qds, qdds, taus = (np.empty((n_ticks + 1, n)) for _ in range(4))
    signals: dict[str, list[np.ndarray]] = {}
    controller.reset()
    controller.plan(trajectory, t)
    pending = np.zeros(n)
    status, message, t_stop, last = "ok", "", None, n_ticks

    for k in range(n_ticks + 1):
        tk = t[k]
        # --- the controller's tick (as in the plain loop) -----------------------------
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
        # --- the plant's tick, compiled -------------------------------------------------
        qs[k], qds[k], taus[k] = q, qd, tau
        code = plant_tick(k, tau)
        if code == 3:
            status = "domain_error"
            message = f"plant left its domain at t = {tk:.6g} s: {_plant_message(plant, errstate, stick_velocity)}"
            last, t_stop = k - 1, tk
            break
        qdds[k] = out_qdd[0]
        if k == n_ticks:
            break
        if code == 4:
            status = "domain_error"
            message = (f"plant left its domain between t = {tk:.6g} s and {tk + dt:.6g} s: "
                       f"{_plant_message(plant, errstate, stick_velocity)}")
            last, t_stop = k, tk + dt
            break
        if code == 5:
            qq, vv = errstate[0], errstate[1]
            big = max(float(np.max(np.abs(qq))), float(np.max(np.abs(vv)))) \
                if np.all(np.isfinite(qq)) and np.all(np.isfinite(vv)) else np.inf
            what = "became NaN or infinite" if not np.isfinite(big) else f"exceeded {max_state:g} (|state| = {big:.3g})"
            status = "diverged"
            message = f"state {what} at t = {tk + dt:.6g} s; the closed loop is unstable or the step too coarse"
            last, t_stop = k, tk + dt
            break
        q, qd = out_q[1].copy(), out_qd[1].copy()

    m = last + 1
    sig = {key: np.array(vals[:m]) for key, vals in signals.items()}
    return SimResult(t=t[:m], q=qs[:m], qd=qds[:m], qdd=qdds[:m], tau=taus[:m], q_d=q_d[:m], qd_d=qd_d[:m],
                     qdd_d=qdd_d[:m], signals=sig, status=status, message=message, t_stop=t_stop,
                     servo_rate=float(servo_rate), final_tick_held=status == "ok")
