"""Compiled (numba) closed loop for the built-in models and control laws.

:func:`simulate_fast` is a drop-in for :func:`app.sim.simulator.simulate`
that runs the whole sampled-data loop -- controller, zero-order hold, RK4
substeps, Karnopp friction, delay, disturbance, noise, divergence checks --
in one compiled function. The plain loop stays the reference: every fast
path is tested against it (tests/test_fast_path.py). :func:`supports` says
whether a combination can use it; :func:`warm_up` compiles or loads the
disk-cached machine code ahead of the first request, :func:`is_ready` /
:func:`preload` check or load it without ever compiling (``python -m
app.api.warm`` does both in a separate process for the server).
:mod:`app.sim.fast.hybrid` runs any other controller (a student's, a
subclass) in Python around the compiled plant.
"""

from app.sim.fast.engine import (WARM_UP_MODELS, FastPathUnsupported, is_ready, preload, simulate_fast, supports,
                                 warm_up)

__all__ = ["FastPathUnsupported", "simulate_fast", "supports", "warm_up", "WARM_UP_MODELS", "is_ready", "preload"]
