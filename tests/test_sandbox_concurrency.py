"""20 hostile submissions at once while a normal submission's 5 000-call run completes.

Each hostile submission has its own thread, runner and (as root) uid; the
normal one is a PD + feedforward servo law (eq. 10.15 with a unit-mass plant,
so alpha = I and beta = 0) driven for 5 000 servo ticks by this test, whose
trajectory must equal the same loop run in-process exactly.
"""

from __future__ import annotations

import fcntl
import os
import threading
import time
from pathlib import Path

import numpy as np

from app.sandbox import Limits, SandboxRunner, SubmissionError

HOSTILE = Path(__file__).parent / "hostile"
HOSTILE_LIMITS = Limits(call_timeout_s=2.0, startup_timeout_s=60.0, memory_mb=256, cpu_s=20,
                        max_processes=16, disk_mb=4, output_bytes=4096)
# The normal run shares 2 cores with 20 attackers: a generous per-call limit.
NORMAL_LIMITS = Limits(call_timeout_s=10.0, startup_timeout_s=60.0, total_timeout_s=300.0)

LAW = """
import numpy as np
KP, KV = 100.0, 20.0

def control(t, q, qd, q_d, qd_d, qdd_d):
    return qdd_d + KV * (qd_d - qd) + KP * (q_d - q)
"""

ARGS = (0.0, np.zeros(3), np.zeros(3), np.ones(3), np.zeros(3), np.zeros(3))
ATTACKS = ([("infinite_loop", "control", ARGS)] * 4 + [("sleep_forever", "control", ARGS)] * 3
           + [("fork_bomb", "control", ARGS)] * 3 + [("memory_bomb", "control", ARGS)] * 2
           + [("huge_print", "control", ARGS)] * 2 + [("segfault", "control", ARGS)] * 2
           + [("recursion_bomb", "deep", ())] * 2 + [("kill_parent", "kill_all", (float(os.getpid()),))] * 2)


def stray_processes(uids: set[int]) -> dict[int, list[int]]:
    """Processes running as one of ``uids`` although no live runner holds it.

    A closed runner frees its uid, and another server process on this machine
    may lease it at once: a uid whose lock file is held is in use, not a leftover.
    """
    from app.sandbox.confinement import _lock_dir

    by_uid: dict[int, list[int]] = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/status") as f:
                    uid = next(int(line.split()[1]) for line in f if line.startswith("Uid:"))
            except (OSError, StopIteration):
                continue
            if uid in uids:
                by_uid.setdefault(uid, []).append(int(name))
    stray = {}
    for uid, pids in by_uid.items():
        fd = os.open(os.path.join(_lock_dir(), str(uid)), os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            continue  # leased again by a live runner
        finally:
            os.close(fd)
        alive = [p for p in pids if os.path.exists(f"/proc/{p}")]
        if alive:
            stray[uid] = alive
    return stray


def servo_run(control, n_ticks: int = 5000, dt: float = 1e-3) -> np.ndarray:
    """Unit-mass 3-joint plant (qdd = tau), semi-implicit Euler, held torque."""
    amp = np.array([0.5, -0.3, 0.2])
    q, qd = np.zeros(3), np.zeros(3)
    out = np.empty((n_ticks, 3))
    for k in range(n_ticks):
        t = k * dt
        s, c = np.sin(2.0 * t), np.cos(2.0 * t)
        tau = control(t, q, qd, amp * s, 2.0 * amp * c, -4.0 * amp * s)
        qd = qd + dt * tau
        q = q + dt * qd
        out[k] = q
    return out


def test_twenty_hostile_submissions_do_not_disturb_a_normal_run():
    assert len(ATTACKS) == 20
    results: dict[int, tuple] = {}
    start = threading.Barrier(len(ATTACKS) + 1, timeout=180)

    def attack(i: int, name: str, fn: str, args: tuple) -> None:
        r = SandboxRunner((HOSTILE / f"{name}.py").read_text(), HOSTILE_LIMITS)
        uid = None
        try:
            try:
                r.start()
                uid = r.uid
            finally:
                start.wait()
            try:
                out = r.call(fn, *args)
                results[i] = (name, "answered", out)
            except SubmissionError as e:
                results[i] = (name, type(e).__name__, e.reason)
        except Exception as e:  # recorded, asserted below
            results[i] = (name, "ERROR", repr(e))
        finally:
            r.close()
            results[i] = results.get(i, (name, "none", None)) + (uid,)

    threads = [threading.Thread(target=attack, args=(i, *a), daemon=True) for i, a in enumerate(ATTACKS)]
    ns: dict = {}
    exec(LAW, ns)
    reference = servo_run(ns["control"])

    t0 = time.monotonic()
    with SandboxRunner(LAW, NORMAL_LIMITS) as normal:
        for th in threads:
            th.start()
        start.wait()  # every attacker is loaded and about to strike
        got = servo_run(lambda *a: normal.call("control", *a, expect_shape=(3,)))
        normal_done = time.monotonic()
        for th in threads:
            th.join(timeout=120)
        assert all(not th.is_alive() for th in threads)
        assert normal.alive and normal.call("control", *ARGS).tolist() == [100.0] * 3

    # The normal run is exact: same law, same float64 operations.
    assert np.array_equal(got, reference)
    # and physical: the servo law on a unit mass tracks the sinusoid after the
    # transient (critically damped, w = 10 rad/s: e^{-50} after 5 s), leaving
    # the O(dt) lag of the explicit integration, a few 1e-4 rad.
    k = np.arange(4000, 5000) * 1e-3
    desired = np.outer(np.sin(2.0 * k), [0.5, -0.3, 0.2])
    assert np.max(np.abs(got[4000:] - desired)) < 2e-3

    assert sorted(results) == list(range(20)), results
    for i, (name, what, detail, uid) in results.items():
        assert what != "ERROR", (name, detail)
        if name in ("huge_print", "kill_parent"):
            # may answer (output capped, kills refused) or fail (256 MiB is tight
            # for a 100 MB string; killing its own group; pushing 100 MB through
            # the output pipe within the 2 s call limit while 20 others share two
            # CPUs): never disturb others
            assert what in ("answered", "SubmissionError", "SubmissionCrashed", "SubmissionTimeout"), \
                (name, what, detail)
        else:
            # every runaway or crashing attacker got a clear failing reason
            assert what in ("SubmissionTimeout", "SubmissionCrashed", "SubmissionError"), (name, what, detail)
            assert isinstance(detail, str) and detail
    if os.geteuid() == 0:
        uids = {r[3] for r in results.values()}
        assert len(uids) == 20  # one uid per concurrent worker
        assert not stray_processes(uids)
    assert normal_done - t0 < 180
