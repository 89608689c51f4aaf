"""The trusted side: :class:`SandboxRunner` drives one submission's worker.

Usage::

    with SandboxRunner(source, Limits(call_timeout_s=2)) as r:
        tau = r.call("control", t, q, qd, q_d, qd_d, qdd_d, expect_shape=(3,))
        kp = r.call("gains")
        print(r.output())          # the student's prints, capped

Every answer is validated here: the frame must be well formed and within
size limits, the values float64, finite and of the expected shape. Anything
else raises a :class:`~app.sandbox.errors.SubmissionError` subclass whose
``reason`` the grader shows to the student. Nothing the worker sends is ever
unpickled or evaluated; error details are small JSON objects whose fields are
type-checked and truncated.

Channel (see :mod:`app.sandbox.protocol`): frames in sealed shared memory,
two pipes as doorbells, a third pipe for the worker's stdout/stderr (drained
into a capped buffer), and a pidfd to notice the worker's exit at once.

Speed: a call hands the CPU over between two processes that never need to run
at the same time (the caller waits for the answer, the worker for the next
call), so neither side spins: both sleep on their doorbell, and an idle worker
uses no CPU. A hand-over on one CPU costs a few microseconds (the woken worker
often runs at once and answers before the caller even sleeps); waking a
sleeping process on another CPU that is idle costs tens of microseconds on a
virtual machine, and the kernel prefers exactly that when a CPU is idle, which
made the median round trip slow on a quiet machine of one kind (on another
kind it is the faster way, so each runner first measures both, see _TRIAL,
and pairs only where pairing was clearly faster). When pairing pays and the
worker answers from another CPU than the caller's, the runner *pairs* them for the
next calls: the worker pins itself to the CPU the caller names in the shared
memory, and once the caller has been woken on another CPU as well, its thread
also stays on that CPU while it sleeps for an answer (only during the sleep:
it is unpinned before anything else runs). On a busy machine both usually
share a CPU anyway and nothing is pinned. Affinity is a performance hint,
not a limit: the worker may change its own, which costs it nothing but speed.
"""

from __future__ import annotations

import fcntl
import json
import math
import mmap
import os
import platform
import select
import struct
import threading
import time
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from app.sandbox import confinement
from app.sandbox.confinement import BUBBLEWRAP, LEVELS, RLIMITS, Spawned, host, spawn
from app.sandbox.errors import (BadReturnValue, MissingFunction, SandboxError, SubmissionCrashed,
                                SubmissionError, SubmissionTimeout)
from app.sandbox.limits import Limits
from app.settings import SandboxSettings
from app.sandbox.protocol import (BOOT_MAGIC, HEADER, MAX_BATCH, MAX_JSON_BYTES, MAX_NDIM, OFF_BOOT, OFF_CPU,
                                  OFF_REQ, OFF_REQ_SEQ, OFF_RESP_SEQ, OFF_WCPU, PRELOADABLE, REQ_CALL, REQ_HELLO, REQ_RENEW,
                                  RESP_ERROR, RESP_READY, RESP_RESULT, RESP_RESULTS, align8, area_sizes)

__all__ = ["SandboxRunner", "SandboxSessionRunner", "Availability", "availability", "probe", "confinement_report",
           "detect_level"]

_PACK_D = struct.Struct("<d").pack
_U32 = struct.Struct("<I").unpack_from
_PACK_U32 = struct.Struct("<I").pack
_F64 = np.dtype(np.float64)
_POLLIN = select.POLLIN | select.POLLHUP | select.POLLERR
_SIGNALS = {4: "SIGILL", 6: "SIGABRT", 7: "SIGBUS", 8: "SIGFPE", 9: "SIGKILL", 11: "SIGSEGV",
            13: "SIGPIPE", 15: "SIGTERM", 24: "SIGXCPU", 25: "SIGXFSZ", 31: "SIGSYS"}
_UNPACKERS: dict[int, Any] = {}
#: Calls that stay paired on one CPU once the worker was seen answering from another one.
_PAIR_CALLS = 4096
#: Whether pairing pays is measured, not assumed (it did on one kind of VM and cost 15 % on another): after
#: _TRIAL_SKIP calls of warming up, _TRIAL calls with the worker where the kernel puts it and _TRIAL calls
#: paired, in blocks of _TRIAL_BLOCK taken in turn; the faster way is kept until the trial comes round
#: again, every _TRIAL_EVERY calls.
_TRIAL_SKIP, _TRIAL, _TRIAL_EVERY = 32, 256, 16384
_TRIAL_BLOCK = 32


def _find_getcpu() -> Any:
    """glibc's ``sched_getcpu`` (Python 3.11 has no binding), or None."""
    try:
        import ctypes
        f = ctypes.CDLL(None, use_errno=True).sched_getcpu
        f.restype = ctypes.c_int
        f.argtypes = []
        return f if f() >= 0 and hasattr(os, "sched_setaffinity") else None
    except (OSError, AttributeError):
        return None


_getcpu = _find_getcpu()


def _pin_thread(cpu: int) -> Any:
    """Pin the calling thread to ``cpu``; return its previous mask (None: nothing done)."""
    try:
        mask = os.sched_getaffinity(0)
        if len(mask) < 2 or cpu not in mask:
            return None
        os.sched_setaffinity(0, (cpu,))
        return mask
    except OSError:
        return None


def _unpin_thread(mask: Any) -> None:
    try:
        os.sched_setaffinity(0, mask)
    except OSError:
        pass


def _unpacker(n: int) -> Any:
    u = _UNPACKERS.get(n)
    if u is None:
        u = _UNPACKERS[n] = struct.Struct(f"<{n}d").unpack_from
    return u


def _text(x: Any, cap: int) -> str:
    return x[:cap] if isinstance(x, str) else ""


class SandboxRunner:
    """Runs one submission in a confined worker process and calls its functions.

    Parameters
    ----------
    source
        The submission's Python source. It is executed only inside the worker,
        as a module named ``submission`` (file name ``submission.py``).
    limits
        Resource limits; see :class:`~app.sandbox.limits.Limits`.
    level
        Confinement level, ``"bubblewrap"`` or ``"rlimits"``; ``None`` picks
        the strongest available (:func:`detect_level`). Asking for
        ``"bubblewrap"`` where it cannot work raises :class:`SandboxError`.
    pin
        Pair the worker with the calling thread on one CPU whenever it is
        seen answering from another one (default; see the module docstring).
        ``False`` leaves placement to the kernel (for comparison in
        ``bench/sandbox_overhead.py``).

    A runner is one warm worker for one submission, reused across calls and
    never shared with another submission. Calls are serialised by a lock; use
    one runner per thread. Start it with ``with`` or :meth:`start`; a call on
    a runner not yet started starts it.
    """

    def __init__(self, source: str, limits: Limits | None = None, *, level: str | None = None,
                 pin: bool = True, preload: Sequence[str] = ()):
        if not isinstance(source, str):
            raise TypeError(f"source must be a str, got {type(source).__name__}")
        self.limits = limits if limits is not None else Limits()
        if len(source.encode("utf-8", "replace")) > self.limits.max_source_bytes:
            raise SubmissionError(f"the submission is larger than {self.limits.max_source_bytes} bytes")
        if level is not None and level not in LEVELS:
            raise SandboxError(f"unknown confinement level {level!r}; allowed: {', '.join(LEVELS)}")
        if platform.machine() not in ("x86_64", "AMD64"):
            # The shared-memory channel relies on x86-64's in-order store visibility.
            raise SandboxError(f"the sandbox channel supports x86-64 only, not {platform.machine()}")
        self.source = source
        bad = [m for m in preload if m not in PRELOADABLE]
        if bad:
            raise SandboxError(f"cannot preload {bad}; allowed: {', '.join(PRELOADABLE)}")
        self.preload = tuple(preload)
        self._level_req = level
        self._probe_level: str | None = None  # set by the level probe, which must not recurse
        self.level: str | None = None
        self._pin = bool(pin) and _getcpu is not None
        self._pair = 0  # calls left with the worker kept on the caller's CPU
        self._pairing: bool | None = None  # whether pairing was the faster in the last trial (None: trying)
        self._calls = 0
        self._trial_ns = [0, 0]  # round trips of the trial's free and paired blocks [ns]
        self._pin_sleep = 0  # calls left in which the caller also sleeps on that CPU
        self._lock = threading.RLock()
        self._sp: Spawned | None = None
        self._loaded = False  # the source has been sent (start() ran)
        self._dead: SubmissionError | None = None
        self._out = bytearray()
        self._dropped = 0
        self._used = 0.0
        self._prefixes: dict[tuple, bytes] = {}
        self._layout_id = 0
        self._seq = 0
        self._ch: _Channel | None = None
        self.functions: tuple[str, ...] = ()

    # -- life cycle -------------------------------------------------------
    def __enter__(self) -> "SandboxRunner":
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # best effort; close() is the real API
        try:
            self.close()
        except Exception:
            pass

    @property
    def alive(self) -> bool:
        """Whether the worker is running and can take calls."""
        return self._sp is not None and self._dead is None

    @property
    def used_s(self) -> float:
        """Wall time charged to the submission so far (its top level and calls) [s]."""
        return self._used

    def start(self) -> None:
        """Start the worker (unless :meth:`boot` did) and execute the submission's top level.

        Raises
        ------
        SubmissionError
            Syntax error or exception at import (with ``line``), timeout, crash.
        SandboxError
            The sandbox itself could not start.
        """
        with self._lock:
            if self._loaded or self._dead is not None:
                return
            self.boot()
            self._loaded = True
            self._hello()

    def boot(self) -> None:
        """Start the worker and wait until it is confined and waits for its source.

        No student code runs yet: a booted runner is a spare that :meth:`attach`
        gives its one submission (``app.sandbox.spares``).

        Raises
        ------
        SandboxError
            The sandbox could not start, or the worker did not announce itself
            within ``limits.startup_timeout_s``.
        """
        with self._lock:
            if self._sp is not None or self._dead is not None:
                return
            self.level = self._probe_level or resolve_level(self._level_req)
            ch = _Channel(self.limits)
            try:
                options = {"shm-size": str(ch.size), "resp-off": str(ch.off_resp), "resp-cap": str(ch.resp_cap)}
                if self.preload:
                    options["preload"] = ",".join(self.preload)
                self._sp = spawn(self.level, self.limits, channel=ch.child_fds, out_w=ch.out_w, options=options)
            except BaseException:
                ch.close()
                raise
            ch.after_spawn(self._sp.proc.pid)
            self._ch = ch
            t0 = time.monotonic()
            try:
                # Nothing of the student's runs before the worker announces itself.
                self._wait(lambda: ch.boot[0] == BOOT_MAGIC, t0 + self.limits.startup_timeout_s, None)
            except SubmissionError as e:
                out = self._out.decode("utf-8", "replace")[-2000:]
                self._teardown()
                self._dead = SubmissionCrashed("the sandbox worker did not start")
                raise SandboxError(f"the sandbox worker did not start: {e.reason}; output: {out!r}") from None

    @property
    def booted(self) -> bool:
        """Whether the worker has announced itself and has not been given a source yet (a usable spare)."""
        with self._lock:
            ch = self._ch
            if self._loaded or self._dead is not None or ch is None or ch.boot[0] != BOOT_MAGIC:
                return False
            if ch.pidfd >= 0:
                p = select.poll()
                p.register(ch.pidfd, select.POLLIN)
                return not p.poll(0)  # readable: the worker has exited
            return self._sp is not None and self._sp.proc.poll() is None

    def attach(self, source: str, limits: Limits | None = None) -> None:
        """Give a booted spare its submission (and, optionally, limits that differ from those it was
        started with only in ``startup_timeout_s``); :meth:`start` then executes it."""
        if not isinstance(source, str):
            raise TypeError(f"source must be a str, got {type(source).__name__}")
        with self._lock:
            if self._loaded:
                raise RuntimeError("this runner already holds a submission")
            if limits is not None:
                if limits.model_copy(update={"startup_timeout_s": self.limits.startup_timeout_s}) != self.limits:
                    raise ValueError("a spare's limits may differ only in startup_timeout_s")
                self.limits = limits
            if len(source.encode("utf-8", "replace")) > self.limits.max_source_bytes:
                raise SubmissionError(f"the submission is larger than {self.limits.max_source_bytes} bytes")
            self.source = source

    def _hello(self) -> None:
        body = self.source.encode("utf-8", "replace")
        self._load(HEADER.pack(len(body), REQ_HELLO, 0, 0) + body)

    def renew(self, timeout: float | None = None) -> None:
        """A fresh process for the same submission, from the worker's clean parent (a fork, not a start).

        The new process has executed the file anew and knows nothing of what
        the previous one did (a payload given to ``configure()``, a cache);
        the submission's time used (:attr:`used_s`) and output start again.
        Confinement is that of this runner: the parent is the same sandbox,
        which never served another submission. ``timeout`` bounds the load
        (default, and at most: ``limits.startup_timeout_s``).

        Raises
        ------
        SubmissionError
            The file failed to load again, the worker died or timed out (the
            runner is then closed), or it was never started.
        """
        with self._lock:
            if self._dead is not None:
                raise SubmissionCrashed(f"the submission is no longer running ({self._dead.reason})")
            if not self._loaded:
                raise RuntimeError("renew() needs a started runner")
            self._used = 0.0
            self._out.clear()
            self._dropped = 0
            self.functions = ()
            self._load(HEADER.pack(0, REQ_RENEW, 0, 0), timeout)

    def _load(self, frame: bytes, timeout: float | None = None) -> None:
        """Send HELLO or RENEW and take the READY (the functions the file defines) or the load error."""
        ch = self._ch
        assert ch is not None
        lim = self.limits
        limit = min(lim.startup_timeout_s, lim.total_timeout_s, float("inf") if timeout is None else timeout)
        t1 = time.monotonic()
        try:
            kind, _, buf = self._exchange(frame, t1 + limit, None)
        finally:
            self._used += time.monotonic() - t1
        if kind == RESP_ERROR:
            raise self._kill(self._error(buf, None))
        if kind != RESP_READY:
            raise self._violation(None, "unexpected answer to the source")
        names = self._json(buf, None).get("functions")
        if isinstance(names, list):
            self.functions = tuple(n[:100] for n in names[:200] if isinstance(n, str))

    def restart(self) -> None:
        """Stop the worker (if any) and start a fresh one from the same source."""
        self.close()
        with self._lock:
            self._dead = None
            self._loaded = False
            self._used = 0.0
            self._seq = 0
            self._out.clear()
            self._dropped = 0
        self.start()

    def close(self) -> None:
        """Kill the worker's whole process tree, remove its files, free its uid.

        Safe to call from another thread while a call is waiting: that call
        then fails with :class:`SubmissionCrashed`.
        """
        sp = self._sp
        if sp is None:
            return
        if not self._lock.acquire(blocking=False):
            sp.kill()  # the waiting call sees the worker exit
            self._lock.acquire()
        try:
            if self._dead is None:
                self._dead = SubmissionCrashed("the runner was closed")
            self._teardown()
        finally:
            self._lock.release()

    def _teardown(self) -> None:
        sp, self._sp = self._sp, None
        if sp is not None:
            sp.kill()
        ch, self._ch = self._ch, None
        if ch is not None:
            self._drain(ch)
            ch.close()

    def _kill(self, err: SubmissionError) -> SubmissionError:
        """Record ``err`` as the cause of death, kill the worker, return ``err``."""
        if self._dead is None:
            self._dead = err
        self._teardown()
        return err

    # -- calls ------------------------------------------------------------
    def call(self, name: str, *args: Any, expect_shape: Sequence[int] | None = None,
             timeout: float | None = None) -> np.ndarray:
        """Call the submission's function ``name`` with float64 arguments.

        Parameters
        ----------
        name
            A function defined at the top level of the submission.
        *args
            Floats or float arrays (at most 4-D, 1 MiB in all); sent as raw float64.
        expect_shape
            Required shape of the answer. An answer with the same number of
            values is reshaped to it (a scalar for ``(1,)``, a column or row
            for a vector), as ``app.grading.runner.check_output`` does.
            ``None`` accepts any shape.
        timeout
            Wall-clock limit of this call [s]; default ``limits.call_timeout_s``.

        Returns
        -------
        numpy.ndarray
            A fresh float64 array, finite, of the expected shape.

        Raises
        ------
        SubmissionError
            The student's code raised (``.line``, ``.student_traceback``).
        MissingFunction, BadReturnValue, SubmissionTimeout, SubmissionCrashed
            See :mod:`app.sandbox.errors`.
        """
        if type(name) is not str or "," in name:  # (a comma-separated name is a batch: call_many)
            raise ValueError(f"function name must be a Python identifier, got {name!r}")
        kind, count, buf = self._call(name, args, timeout)
        if kind == RESP_RESULT:
            return self._result(name, count, buf, expect_shape)
        if kind == RESP_ERROR:
            raise self._error(buf, name)
        raise self._violation(name, "unexpected frame")

    def _call(self, name: str, args: tuple, timeout: float | None) -> tuple[int, int, bytes]:
        """One CALL round trip under the call and total time limits: (kind, count, answer)."""
        with self._lock:
            if self._sp is None and self._dead is None:
                self.start()
            frame = self._encode(name, args)  # (validates the name on first use)
            if self._dead is not None:
                raise SubmissionCrashed(f"the submission is no longer running ({self._dead.reason})",
                                        function=name)
            lim = self.limits
            budget = lim.total_timeout_s - self._used
            if budget <= 0:
                raise self._kill(SubmissionTimeout(
                    f"the submission used up its total time of {lim.total_timeout_s:g} s", function=name))
            limit = lim.call_timeout_s if timeout is None else float(timeout)
            t0 = time.monotonic()
            try:
                return self._exchange(frame, t0 + min(limit, budget), name, budget < limit)
            finally:
                self._used += time.monotonic() - t0

    @property
    def defined(self) -> list[str]:
        """Public callables the submission defined (as reported by the worker: untrusted)."""
        return list(self.functions)

    def call_many(self, names: Sequence[str], *args: Any,
                  expect_shapes: Sequence[Sequence[int] | None] | None = None,
                  timeout: float | None = None) -> list[np.ndarray]:
        """Call several functions with the same arguments, in order, in one round trip.

        The worker answers all of them or the error of the first that failed
        (the exception names that function); ``timeout`` covers the whole batch.
        Otherwise as :meth:`call`.
        """
        names = list(names)
        shapes = list(expect_shapes) if expect_shapes is not None else [None] * len(names)
        if len(shapes) != len(names):
            raise ValueError("expect_shapes must have one entry per name")
        if len(names) == 1:
            return [self.call(names[0], *args, expect_shape=shapes[0], timeout=timeout)]
        if not names or len(names) > MAX_BATCH or not all(isinstance(n, str) and n.isidentifier() for n in names):
            raise ValueError(f"call_many takes 1 to {MAX_BATCH} function names (Python identifiers), got {names!r}")
        joined = ",".join(names)
        kind, count, buf = self._call(joined, args, timeout)
        if kind == RESP_RESULTS:
            return self._results(names, count, buf, shapes)
        if kind == RESP_ERROR:
            raise self._error(buf, names)
        raise self._violation(joined, "unexpected frame")

    @property
    def uid(self) -> int | None:
        """The worker's unprivileged uid (``None`` when the server is not root or no worker runs)."""
        sp = self._sp
        return sp.lease.uid if sp is not None and sp.lease is not None else None

    def output(self) -> str:
        """The submission's stdout and stderr so far, capped at ``limits.output_bytes``."""
        with self._lock:
            if self._ch is not None:
                self._drain(self._ch)
            text = self._out.decode("utf-8", "replace")
            if self._dropped:
                text += (f"\n[output truncated: {self._dropped} more bytes were discarded; "
                         f"at most {self.limits.output_bytes} bytes are kept]\n")
            return text

    # -- the channel ------------------------------------------------------
    def _encode(self, name: str, args: tuple) -> bytes:
        """A CALL frame; the descriptor prefix is cached per (name, shapes)."""
        parts = [b""]
        key: list[Any] = [name]
        for x in args:
            tx = type(x)
            if tx is np.ndarray and x.dtype is _F64:  # the per-tick fast path
                parts.append(x.tobytes())
                key.append(x.shape)
            elif tx is float:
                parts.append(_PACK_D(x))
                key.append(())
            else:
                a = np.asarray(x, dtype=np.float64)
                if a.ndim > MAX_NDIM:
                    raise ValueError(f"call arguments may have at most {MAX_NDIM} dimensions")
                parts.append(a.tobytes())
                key.append(a.shape)
        k = tuple(key)
        prefix = self._prefixes.get(k)
        if prefix is None:
            prefix = self._prefix(name, key[1:])
            if len(self._prefixes) > 256:
                self._prefixes.clear()
            self._prefixes[k] = prefix
        parts[0] = prefix
        return b"".join(parts)

    def _prefix(self, name: str, shapes: list[tuple[int, ...]]) -> bytes:
        # several comma-separated names: a batch (call_many)
        if not (isinstance(name, str) and all(n.isidentifier() and len(n) <= 100 for n in name.split(","))):
            raise ValueError(f"function name must be a Python identifier, got {name!r}")
        if len(shapes) > 255:
            raise ValueError("at most 255 call arguments")
        nb = name.encode()
        ndims = bytes(len(s) for s in shapes)
        flat = [d for s in shapes for d in s]
        dims = struct.pack(f"<{len(flat)}I", *flat)
        head = 12 + len(nb) + len(ndims) + len(dims)
        data = 8 * sum(math.prod(s) for s in shapes)
        body = align8(head) - 8 + data
        self._layout_id = (self._layout_id + 1) & 0xFFFFFFFF  # ids are never reused
        return (HEADER.pack(body, REQ_CALL, len(shapes), len(nb)) + _PACK_U32(self._layout_id) + nb + ndims
                + dims + b"\0" * (align8(head) - head))

    def _exchange(self, frame: bytes, deadline: float, function: str | None,
                  total_limited: bool = False) -> tuple[int, int, bytes]:
        """Send one request frame and return (kind, count, a private copy of the answer)."""
        ch = self._ch
        assert ch is not None
        if len(frame) > ch.req_cap:
            raise ValueError(f"the call's arguments are too large ({len(frame)} bytes, "
                             f"at most {ch.req_cap})")
        seq = self._seq = (self._seq + 1) & 0xFFFFFFFF
        timed = -1
        if self._pin and function is not None:  # calls only: a load or renewal takes milliseconds
            timed = self._placement()
        if timed >= 0:
            t0 = time.perf_counter_ns()
        ch.mv[OFF_REQ:OFF_REQ + len(frame)] = frame
        cpu = -1
        if self._pair:
            # Paired: the worker runs on this thread's CPU, so that the ring wakes
            # it there and, usually, it answers before this thread even sleeps.
            self._pair -= 1
            cpu = _getcpu()
            hint = cpu + 1 if self._pair else 0  # the last paired call releases the worker
            if hint != ch.hint:
                ch.hint = ch.cpu[0] = hint
        ch.req_seq[0] = seq  # after the frame: x86 stores become visible in order
        ch.ring()
        resp_seq = ch.resp_seq
        if resp_seq[0] != seq:
            # Once the kernel has been seen waking this thread on another CPU
            # than the worker's (it prefers an idle one), it sleeps pinned to the
            # worker's CPU for a while (two more system calls per sleep).
            pin = cpu if self._pair and self._pin_sleep else -1
            self._wait(lambda: resp_seq[0] == seq, deadline, function, total_limited, pin)
            if self._pair and pin < 0 and _getcpu() != cpu:
                self._pin_sleep = _PAIR_CALLS
        if self._pin_sleep:
            self._pin_sleep -= 1
        if timed >= 0:
            self._trial_ns[timed] += time.perf_counter_ns() - t0
        if self._pairing and not self._pair and ch.wcpu[0] != _getcpu() + 1:
            # The worker answered from another CPU (the kernel likes to wake a
            # process on an idle CPU, which is slow on some VMs): pair for a while.
            self._pair = _PAIR_CALLS
        if not seq & 1023:
            ch.drain_bell()  # rings of answers that were there before we waited
        # Copy the answer out before looking at it: the worker may still write.
        body_len, kind, _, _ = HEADER.unpack_from(ch.mm, ch.off_resp)
        if kind == RESP_RESULT:
            cap = 8 + 4 * MAX_NDIM + 8 * self.limits.max_result_values
        elif kind == RESP_RESULTS:
            cap = 8 + 4 * (1 + MAX_NDIM) * MAX_BATCH + 8 + 8 * self.limits.max_result_values
        elif kind in (RESP_ERROR, RESP_READY):
            cap = MAX_JSON_BYTES
        else:
            raise self._violation(function, f"unknown frame kind {kind}")
        if body_len > min(cap, ch.resp_cap - 8):
            raise self._violation(function, f"a frame of {body_len} bytes, more than {cap}")
        buf = ch.mm[ch.off_resp:ch.off_resp + 8 + body_len]
        body_len2, kind, count, _ = HEADER.unpack_from(buf)
        if body_len2 != body_len:
            raise self._violation(function, "an answer that changed while it was read")
        return kind, count, buf

    def _placement(self) -> int:
        """Count this call in the pairing trial (see _TRIAL); the block its time goes to (0: the worker left
        where the kernel puts it, 1: paired), or -1 when it is not timed."""
        self._calls += 1
        phase = self._calls % _TRIAL_EVERY
        if phase == 1:  # a trial starts: nothing paired
            self._pairing, self._trial_ns = None, [0, 0]
            self._pair = self._pin_sleep = 0
            ch = self._ch
            if ch is not None and ch.hint:
                ch.hint = ch.cpu[0] = 0
        if self._pairing is not None or phase <= _TRIAL_SKIP:
            return -1
        k = phase - _TRIAL_SKIP - 1
        if k < 2 * _TRIAL:
            # short blocks, free and paired in turn, so that whatever else the machine does (a spare worker
            # starting beside the first calls) slows both alike
            block, at = divmod(k, _TRIAL_BLOCK)
            if block & 1 and at == 0:
                self._pair = _TRIAL_BLOCK  # this block's calls, paired; its last one releases the worker
            return block & 1
        free, paired = self._trial_ns  # the trial is over: pair (when seen apart) only if clearly faster
        self._pairing = paired < 0.9 * free
        return -1

    def _wait(self, done: Any, deadline: float, function: str | None, total_limited: bool = False,
              cpu: int = -1) -> None:
        """Sleep on the doorbell (and the output pipe, and the worker's exit) until ``done()``.

        With ``cpu >= 0`` the thread is pinned to that CPU during each sleep
        only: what follows a sleep (draining output, killing a worker and
        sweeping its uid) runs with the thread's own affinity, so that it is
        never stuck on one CPU with a runaway worker.
        """
        ch = self._ch
        assert ch is not None
        while not done():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise self._timeout(function, total_limited)
            ms = max(1, math.ceil(remaining * 1000))
            if ch.pidfd < 0:
                ms = min(ms, 50)  # no pidfd: look at the process now and then
            mask = _pin_thread(cpu) if cpu >= 0 else None
            try:
                events = ch.poller.poll(ms)
            finally:
                if mask is not None:
                    _unpin_thread(mask)
            for fd, _ in events:
                if fd == ch.bell_r:
                    if not ch.drain_bell():
                        raise self._died(function)
                elif fd == ch.out_r:
                    self._drain(ch)
                elif fd == ch.pidfd:
                    if done():
                        return
                    raise self._died(function)
            if ch.pidfd < 0 and self._sp is not None and self._sp.proc.poll() is not None and not done():
                raise self._died(function)

    def _drain(self, ch: "_Channel") -> None:
        """Move the worker's pending stdout/stderr into the capped buffer."""
        if ch.out_r < 0:
            return
        cap = self.limits.output_bytes
        while True:
            try:
                b = os.read(ch.out_r, 65536)
            except BlockingIOError:
                return
            except OSError:
                b = b""
            if not b:
                ch.close_out()
                return
            room = cap - len(self._out)
            if room > 0:
                self._out += b[:room]
            self._dropped += max(0, len(b) - max(room, 0))

    # -- answers ------------------------------------------------------------
    def _result(self, name: str, nd: int, buf: bytes, expect_shape: Sequence[int] | None) -> np.ndarray:
        if nd == 1:
            (size,) = _U32(buf, 8)
            dims: tuple[int, ...] = (size,)
            off = 16
        elif nd <= MAX_NDIM:
            dims = struct.unpack_from(f"<{nd}I", buf, 8)
            off = align8(8 + 4 * nd)
            size = math.prod(dims)
        else:
            raise self._violation(name, f"{nd} dimensions")
        if size > self.limits.max_result_values or len(buf) != off + 8 * size:
            raise self._violation(name, "a result whose size does not match its shape")
        return self._value(name, dims, size, buf, off, expect_shape)

    def _results(self, names: list[str], count: int, buf: bytes,
                 shapes: list[Sequence[int] | None]) -> list[np.ndarray]:
        """The answers of a batch (RESULTS frame), each checked as :meth:`_result` checks one."""
        joined = ",".join(names)
        k = len(names)
        per = 1 + MAX_NDIM
        off = align8(8 + 4 * per * k)
        if count != k or len(buf) < off:
            raise self._violation(joined, "a batch answer with the wrong number of results")
        desc = struct.unpack_from(f"<{per * k}I", buf, 8)
        out = []
        total = 0
        for i, name in enumerate(names):
            nd = desc[per * i]
            if not 0 <= nd <= MAX_NDIM:
                raise self._violation(name, f"{nd} dimensions")
            dims = tuple(desc[per * i + 1:per * i + 1 + nd])
            size = math.prod(dims)
            total += size
            if total > self.limits.max_result_values or len(buf) < off + 8 * size:
                raise self._violation(name, "a result whose size does not match its shape")
            out.append(self._value(name, dims, size, buf, off, shapes[i]))
            off += 8 * size
        if off != len(buf):
            raise self._violation(joined, "a batch answer longer than its results")
        return out

    def _value(self, name: str, dims: tuple[int, ...], size: int, buf: bytes, off: int,
               expect_shape: Sequence[int] | None) -> np.ndarray:
        """A validated copy of one answer (its shape ``dims``, its data at ``buf[off:]``)."""
        nd = len(dims)
        want = None
        if expect_shape is not None:
            want = expect_shape if type(expect_shape) is tuple else tuple(int(d) for d in expect_shape)
            if dims != want and size != math.prod(want):
                raise BadReturnValue(f"{name}() returned an array of shape {dims}, expected shape {want}",
                                     function=name)
        if size <= 32:
            vals = _unpacker(size)(buf, off)
            total = sum(vals)
            if total - total != 0.0 and not all(map(math.isfinite, vals)):  # nan/inf (or an overflowing sum)
                idx = next(i for i, v in enumerate(vals) if not math.isfinite(v))
                raise BadReturnValue(f"{name}() returned a non-finite value ({vals[idx]}) at flat index {idx}; "
                                     f"every number must be finite", function=name)
            arr = np.array(vals, dtype=np.float64)
        else:
            arr = np.frombuffer(buf, dtype="<f8", count=size, offset=off).copy()
            finite = np.isfinite(arr)
            if not finite.all():
                idx = int(np.flatnonzero(~finite)[0])
                raise BadReturnValue(f"{name}() returned a non-finite value ({arr[idx]}) at flat index "
                                     f"{idx}; every number must be finite", function=name)
        if want is not None and dims != want:
            return arr.reshape(want)  # same size: a scalar for (1,), a column for a vector ...
        return arr if nd == 1 else arr.reshape(dims)

    def _json(self, buf: bytes, name: str | None) -> dict:
        try:
            obj = json.loads(buf[8:].decode("utf-8", "replace"))
        except (ValueError, RecursionError):
            obj = None
        if not isinstance(obj, dict):
            raise self._violation(name, "a malformed message")
        return obj

    def _error(self, buf: bytes, name: str | list[str] | None) -> SubmissionError:
        obj = self._json(buf, ",".join(name) if isinstance(name, list) else name)
        if isinstance(name, list):  # a batch: the worker names the function that failed (untrusted)
            fn = obj.get("function")
            name = fn if isinstance(fn, str) and fn in name else name[0]
        kind = _text(obj.get("kind"), 20)
        etype = _text(obj.get("type"), 100)
        msg = _text(obj.get("message"), 2000)
        tb = _text(obj.get("traceback"), 8000)
        line = obj.get("line")
        line = line if type(line) is int and 0 < line < 10**7 else None
        where = f" (line {line})" if line else ""
        what = f"{etype}: {msg}" if etype else msg
        if kind == "import":
            return SubmissionError(f"your file failed while loading{where}: {what}", student_traceback=tb,
                                   line=line, exc_type=etype)
        if kind == "missing":
            return MissingFunction(f"your file does not define a function named {name!r}", function=name)
        if kind == "bad_return":
            return BadReturnValue(msg or f"{name}() returned an unusable value", function=name)
        return SubmissionError(f"{name}() raised {what}{where}", function=name, student_traceback=tb,
                               line=line, exc_type=etype)

    # -- failures -------------------------------------------------------------
    def _violation(self, function: str | None, detail: str) -> SubmissionError:
        where = f"{function}()" if function else "loading"
        return self._kill(SubmissionCrashed(
            f"the submission's process broke the sandbox protocol during {where} ({detail}) and was stopped",
            function=function))

    def _timeout(self, function: str | None, total_limited: bool) -> SubmissionError:
        lim = self.limits
        if function is None:
            reason = f"your file did not finish loading within {lim.startup_timeout_s:g} s"
        elif total_limited:
            reason = (f"{function}() was stopped: the submission used up its total time of "
                      f"{lim.total_timeout_s:g} s")
        else:
            reason = (f"{function}() did not return within its time limit (wall clock); "
                      f"look for an endless loop or a blocking call")
        return self._kill(SubmissionTimeout(reason, function=function))

    def _died(self, function: str | None) -> SubmissionError:
        """The worker closed its channel: find out why, and clean up."""
        import subprocess  # local: only this method needs it

        sp = self._sp
        rc = None
        still_running = False
        if sp is not None:
            try:
                rc = sp.proc.wait(timeout=2)
            except subprocess.TimeoutExpired:
                still_running = True  # it closed the channel but did not exit: say so below
        if self._ch is not None:
            self._drain(self._ch)
        sig = None
        if rc is not None:
            if rc < 0:
                sig = -rc
            elif sp is not None and sp.level == BUBBLEWRAP and rc > 128:
                sig = rc - 128  # bwrap reports a signalled child as 128 + signal
        where = f"{function}()" if function else "loading your file"
        lim = self.limits
        if sig == 24:
            err: SubmissionError = SubmissionTimeout(
                f"the submission used more than its {lim.cpu_s} s of CPU time (during {where})",
                function=function)
        elif sig == 25:
            err = SubmissionCrashed(f"the submission wrote a file larger than {lim.disk_mb} MiB (during {where})",
                                    function=function)
        elif sig is not None:
            name = _SIGNALS.get(sig, f"signal {sig}")
            hint = {11: " (segmentation fault)", 9: " (killed: memory or CPU limit, or killed itself)",
                    31: " (a forbidden system call)"}.get(sig, "")
            err = SubmissionCrashed(f"the submission's process crashed with {name}{hint} during {where}",
                                    function=function)
        elif rc is not None:
            err = SubmissionCrashed(f"the submission's process exited (status {rc}) during {where}; "
                                    f"do not exit the interpreter (os._exit, os.kill) from your file",
                                    function=function)
        elif still_running:
            err = SubmissionCrashed(f"the submission's process closed its connection to the grader during {where} "
                                    f"but had not exited 2 s later; it was stopped (do not close or redirect the "
                                    f"process's file descriptors from your file)", function=function)
        else:
            err = SubmissionCrashed(f"the submission's process stopped answering during {where}",
                                    function=function)
        return self._kill(err)




class _Channel:
    """The trusted side's ends: sealed shared memory, two doorbell pipes, the
    output pipe and a pidfd of the worker's outer process."""

    def __init__(self, limits: Limits):
        self.req_cap, self.resp_cap = area_sizes(limits.max_source_bytes, limits.max_result_values)
        self.off_resp = OFF_REQ + self.req_cap
        self.size = self.off_resp + self.resp_cap
        self.pidfd = -1
        fds: list[int] = []
        try:
            shm = os.memfd_create("nclab-sandbox", os.MFD_CLOEXEC | os.MFD_ALLOW_SEALING)
            fds.append(shm)
            os.ftruncate(shm, self.size)
            # Sealed size: the worker cannot shrink the file under our mapping (SIGBUS).
            fcntl.fcntl(shm, fcntl.F_ADD_SEALS, fcntl.F_SEAL_SHRINK | fcntl.F_SEAL_GROW | fcntl.F_SEAL_SEAL)
            self.mm = mmap.mmap(shm, self.size)
            req_r, self.req_w = os.pipe()
            fds += [req_r, self.req_w]
            self.bell_r, resp_w = os.pipe()
            fds += [self.bell_r, resp_w]
            self.out_r, self.out_w = os.pipe()
            fds += [self.out_r, self.out_w]
        except BaseException:
            for fd in fds:
                os.close(fd)
            raise
        # Our ends are separate open files from the worker's, so it cannot
        # change their flags (e.g. make our writes block).
        for fd in (self.req_w, self.bell_r, self.out_r):
            os.set_blocking(fd, False)
        self.child_fds = {"shm": shm, "req-bell": req_r, "resp-bell": resp_w}
        self.mv = memoryview(self.mm)
        self.req_seq = self.mv[OFF_REQ_SEQ:OFF_REQ_SEQ + 4].cast("I")
        self.resp_seq = self.mv[OFF_RESP_SEQ:OFF_RESP_SEQ + 4].cast("I")
        self.boot = self.mv[OFF_BOOT:OFF_BOOT + 4].cast("I")
        # CPU hints, + 1 so that 0 means none: ours for the worker to follow, and the
        # one the worker says it answered from (untrusted: only used for speed)
        self.cpu = self.mv[OFF_CPU:OFF_CPU + 4].cast("I")
        self.wcpu = self.mv[OFF_WCPU:OFF_WCPU + 4].cast("I")
        self.hint = 0
        self.poller = select.poll()
        self.poller.register(self.bell_r, _POLLIN)
        self.poller.register(self.out_r, _POLLIN)

    def after_spawn(self, pid: int) -> None:
        """Close the worker's ends here and watch the worker's exit."""
        for fd in (*self.child_fds.values(), self.out_w):
            os.close(fd)
        self.child_fds = {}
        self.out_w = -1
        try:
            self.pidfd = os.pidfd_open(pid)
            self.poller.register(self.pidfd, select.POLLIN)
        except (AttributeError, OSError):
            self.pidfd = -1

    def ring(self) -> None:
        try:
            os.write(self.req_w, b"\0")
        except BlockingIOError:
            pass  # full of unread rings: the worker wakes anyway
        except BrokenPipeError:
            pass  # the worker is gone; the wait notices

    def drain_bell(self) -> bool:
        """Read stale rings; False once the worker's end is closed."""
        try:
            return bool(os.read(self.bell_r, 65536))
        except BlockingIOError:
            return True

    def close_out(self) -> None:
        if self.out_r >= 0:
            self.poller.unregister(self.out_r)
            os.close(self.out_r)
            self.out_r = -1

    def close(self) -> None:
        for v in (self.req_seq, self.resp_seq, self.boot, self.cpu, self.wcpu, self.mv):
            v.release()
        try:
            self.mm.close()
        except BufferError:  # a slice still referenced by a traceback: the GC unmaps it
            pass
        self.close_out()
        for fd in (*self.child_fds.values(), self.out_w, self.req_w, self.bell_r, self.pidfd):
            if fd >= 0:
                os.close(fd)
        self.child_fds = {}
        self.out_w = self.req_w = self.bell_r = self.pidfd = -1


class SandboxSessionRunner:
    """Starts :class:`SandboxRunner` sessions; matches the ``Runner`` protocol of
    :mod:`app.grading.runner` (``start(source, timeout) -> session`` with
    ``call``, ``call_many``, ``defined``, ``close``).

    Parameters
    ----------
    limits
        Limits of every session; ``start``'s ``timeout`` overrides the
        start-up time limit.
    level
        Confinement level (``None``: the strongest available).
    spares
        Workers kept booted ahead of demand by this process's shared
        :class:`app.sandbox.spares.SparePool` for these limits (0: none,
        every session starts its own worker).
    """

    def __init__(self, limits: Limits | None = None, level: str | None = None, spares: int = 0):
        self.limits = limits if limits is not None else Limits()
        self.level = level
        self.spares = int(spares)

    def start(self, source: str, timeout: float | None = None) -> SandboxRunner:
        limits = self.limits
        if timeout is not None:
            limits = limits.model_copy(update={"startup_timeout_s": min(float(timeout), 600.0)})
        r = None
        if self.spares > 0:
            from app.sandbox.spares import shared_pool  # (spares imports this module)

            # A spare is used only at the level confinement resolves to now: when the sandbox has become
            # unavailable (bubblewrap removed), nothing is graded, as without spares.
            level = resolve_level(self.level)
            r = shared_pool(self.limits, self.level, self.spares, wanted_preload(source)).take(source, limits, level)
        if r is None:  # a worker of its own, started now (preloading would gain nothing)
            r = SandboxRunner(source, limits, level=self.level)
        try:
            r.start()
        except BaseException:
            r.close()
            raise
        return r

    def warm(self) -> None:
        """Start this runner's spares now rather than at its first submission."""
        if self.spares > 0:
            from app.sandbox.spares import shared_pool

            for preload in ((), PRELOADABLE):
                shared_pool(self.limits, self.level, self.spares, preload).warm()


def wanted_preload(source: str) -> tuple[str, ...]:
    """The :data:`~app.sandbox.protocol.PRELOADABLE` modules ``source`` imports (a hint for speed only: a
    worker that has them loaded is used for it; what it imports is still up to the file)."""
    import ast

    try:
        tree = ast.parse(source)
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        return ()
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.partition(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module.partition(".")[0])
    return tuple(m for m in PRELOADABLE if m in names)


# ---------------------------------------------------------------------------
# level detection and the start-up report
# ---------------------------------------------------------------------------
_level_lock = threading.Lock()
#: level -> (works, why not, when probed)
_probes: dict[str, tuple[bool, str, float]] = {}
#: A failed probe is tried again after this long, so installing bubblewrap needs no restart [s].
REPROBE_AFTER_S = 60.0


@dataclass(frozen=True)
class Availability:
    """Whether student code can be run here, at which confinement level, and why not.

    ``setting`` is LAB_SANDBOX_LEVEL (what the operator requires); ``level``
    the level in use (``None`` when nothing may run); ``reason`` one sentence.
    """

    available: bool
    level: str | None
    setting: str
    reason: str

    def as_dict(self) -> dict[str, Any]:
        return {"available": self.available, "level": self.level, "required": self.setting,
                "reason": self.reason}


def probe(level: str, refresh: bool = False) -> tuple[bool, str]:
    """Start a trivial submission at ``level``: ``(works, why not)``, cached per process."""
    if level not in LEVELS:
        raise SandboxError(f"unknown confinement level {level!r}; allowed: {', '.join(LEVELS)}")
    with _level_lock:
        cached = _probes.get(level)
        if cached is not None and (cached[0] or not refresh or time.monotonic() - cached[2] < REPROBE_AFTER_S):
            return cached[0], cached[1]
        ok, why = _probe(level)
        _probes[level] = (ok, why, time.monotonic())
        return ok, why


def _probe(level: str) -> tuple[bool, str]:
    h = host()
    if level == BUBBLEWRAP and not h.bwrap:
        return False, "bwrap is not on PATH (Debian: apt-get install bubblewrap)"
    blocked = confinement.blocked_paths(level)
    if blocked:
        return False, ("the sandbox's unprivileged uid cannot read the Python installation: "
                       + "; ".join(blocked[:4]) + ("; ..." if len(blocked) > 4 else ""))
    try:
        r = SandboxRunner("def probe():\n    return 1.0\n", Limits(startup_timeout_s=60), level=level)
        r._probe_level = level
        try:
            r.start()
            if float(r.call("probe")[()]) != 1.0:
                return False, "a trivial submission returned a wrong value"
        finally:
            r.close()
    except (SandboxError, SubmissionError) as e:
        return False, f"a trivial submission could not run: {e}"
    return True, ""


def availability(refresh: bool = False) -> Availability:
    """The confinement student code gets under LAB_SANDBOX_LEVEL, or why it gets none.

    ``bubblewrap`` (the default) requires namespace confinement; ``auto``
    falls back to the weaker rlimits-only level (an operator's opt-in);
    ``rlimits`` uses that level only. ``refresh`` probes a level that failed
    more than :data:`REPROBE_AFTER_S` ago again.
    """
    setting = SandboxSettings().sandbox_level
    if setting in (BUBBLEWRAP, "auto"):
        ok, why_bwrap = probe(BUBBLEWRAP, refresh)
        if ok:
            return Availability(True, BUBBLEWRAP, setting, "bubblewrap namespace confinement works")
        if setting == BUBBLEWRAP:
            return Availability(False, None, setting,
                                f"student code cannot be confined, so nothing is graded: {why_bwrap}. "
                                "LAB_SANDBOX_LEVEL=bubblewrap requires namespace confinement "
                                "(LAB_SANDBOX_LEVEL=auto opts in to the weaker rlimits-only level)")
    ok, why = probe(RLIMITS, refresh)
    if ok:
        note = "" if setting == RLIMITS else f" (bubblewrap does not work: {why_bwrap})"
        return Availability(True, RLIMITS, setting, "rlimits only, no namespaces: development use" + note)
    prefix = f"bubblewrap does not work ({why_bwrap}) and " if setting == "auto" else ""
    return Availability(False, None, setting,
                        f"student code cannot be confined, so nothing is graded: {prefix}the rlimits level "
                        f"does not work either ({why})")


def detect_level() -> str:
    """The level student code runs at under LAB_SANDBOX_LEVEL; :class:`SandboxError` with the reason if none."""
    a = availability(refresh=True)
    if not a.available or a.level is None:
        raise SandboxError(a.reason)
    return a.level


def resolve_level(level: str | None) -> str:
    """Check an explicitly requested level, or detect one when ``None``."""
    if level is None:
        return detect_level()
    ok, why = probe(level, refresh=True)
    if not ok:
        raise SandboxError(f"the {level} confinement level does not work here: {why}")
    return level


def confinement_report(limits: Limits | None = None) -> tuple[str, str]:
    """``(level, description)`` of the confinement student code will get here.

    ``level`` is ``"bubblewrap"``, ``"rlimits"`` or ``"none"`` (nothing works:
    the server must refuse to run submissions; the description says why).

    For the server to print at start-up, e.g.
    ``level, text = confinement_report(); print(f"sandbox: {text}")``.
    """
    lim = limits or Limits()
    a = availability()
    if not a.available or a.level is None:
        return "none", f"NO SANDBOX: {a.reason}"
    level = a.level
    h = host()
    parts = []
    if level == BUBBLEWRAP:
        binds = ", ".join(["/usr", *h.ro_dirs])
        parts.append(f"bubblewrap ({h.bwrap_version or 'bwrap'}): each submission runs in its own process with "
                     f"private mount, pid, network, IPC, UTS and cgroup namespaces; no network; file system = "
                     f"read-only {binds} and the student package lab (app/arms) only, plus an empty {lim.disk_mb} MiB tmpfs as "
                     f"working directory and /tmp; the process tree dies with bwrap")
    else:
        parts.append("rlimits only (bubblewrap not available): each submission runs in its own process and "
                     "session with a clean environment and a private working directory, but it can read "
                     "world-readable host files and (without seccomp) use the network; DEVELOPMENT ONLY")
    if h.root:
        parts.append(f"unprivileged uid per worker from {confinement.UID_BASE}-"
                     f"{confinement.UID_BASE + confinement.UID_COUNT - 1}")
    else:
        parts.append("server is not root: workers keep the server's uid")
    parts.append(f"rlimits: address space {lim.memory_mb} MiB, CPU {lim.cpu_s} s, {lim.max_processes} "
                 f"processes, {lim.max_open_files} files, {lim.disk_mb} MiB per file, no core dumps")
    parts.append(h.seccomp.description if h.seccomp else "no seccomp filter (libseccomp not found)")
    parts.append(f"wall-clock limits: {lim.call_timeout_s:g} s per call, {lim.total_timeout_s:g} s per submission")
    return level, "; ".join(parts)
