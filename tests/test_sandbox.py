"""The sandbox runner (app.sandbox): API, validation, limits, SandboxedController.

Hostile submissions are in test_sandbox_hostile.py, the concurrency test in
test_sandbox_concurrency.py. Everything here runs at the strongest
confinement level the machine supports; under CI (CI=true) that must be
bubblewrap, or the first test fails.
"""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from app.control.computed_torque import ComputedTorque
from app.dynamics import ThreeLinkArm
from app.sandbox import (BUBBLEWRAP, BadReturnValue, Limits, MissingFunction, SandboxedController,
                         SandboxRunner, SandboxSessionRunner, SubmissionCrashed, SubmissionError,
                         SubmissionTimeout, confinement_report, protocol)
from app.sandbox.confinement import UID_BASE, UID_COUNT
from app.sim.simulator import simulate
from app.sim.trajectories import SinusoidTrajectory

LEVEL, REPORT = confinement_report()
FAST = Limits(call_timeout_s=2.0, startup_timeout_s=30.0, memory_mb=512, cpu_s=20)


def sandbox_pids(uid: int | None = None) -> list[int]:
    """Live processes whose real uid is ``uid`` (or any sandbox uid)."""
    out = []
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/status") as f:
                for line in f:
                    if line.startswith("Uid:"):
                        real = int(line.split()[1])
                        break
                else:
                    continue
        except OSError:
            continue
        if (uid is not None and real == uid) or (uid is None and UID_BASE <= real < UID_BASE + UID_COUNT):
            out.append(int(name))
    return out


def gone(uid: int | None, timeout: float = 5.0) -> bool:
    if uid is None:
        return True
    end = time.monotonic() + timeout
    while sandbox_pids(uid):
        if time.monotonic() > end:
            return False
        time.sleep(0.02)
    return True


# ---------------------------------------------------------------------------
# level and protocol
# ---------------------------------------------------------------------------
def test_runs_at_the_strongest_level_available():
    if os.environ.get("CI") == "true" or shutil.which("bwrap"):
        # CI installs bubblewrap (.ci/run): a missing or broken bwrap must fail, not skip.
        assert LEVEL == BUBBLEWRAP, REPORT
    assert LEVEL in ("bubblewrap", "rlimits"), REPORT
    if LEVEL == BUBBLEWRAP:
        assert "namespaces" in REPORT and "no network" in REPORT
    if os.geteuid() == 0:
        assert "unprivileged uid" in REPORT


def test_worker_repeats_the_protocol_constants():
    # The worker may not import the project, so it keeps its own copy.
    tree = ast.parse((Path(protocol.__file__).parent / "_worker.py").read_text())
    consts = {t.id: ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
              for t in n.targets if isinstance(t, ast.Name) and isinstance(n.value, (ast.Constant, ast.Tuple))}
    for name in ("REQ_HELLO", "REQ_CALL", "REQ_RENEW", "RESP_READY", "RESP_RESULT", "RESP_ERROR", "RESP_RESULTS",
                 "OFF_REQ_SEQ", "OFF_RESP_SEQ", "OFF_BOOT", "OFF_CPU", "OFF_WCPU", "BOOT_MAGIC", "OFF_REQ", "MAX_NDIM",
                 "PRELOADABLE"):
        assert consts[name] == getattr(protocol, name), name


# ---------------------------------------------------------------------------
# calls
# ---------------------------------------------------------------------------
SOURCE = textwrap.dedent("""
    import os, time
    import numpy as np

    def control(t, q, qd, q_d, qd_d, qdd_d):
        return qdd_d + 20.0 * (qd_d - qd) + 100.0 * (q_d - q) + t

    def outer(x, y):
        return np.outer(x, y)

    def gains():
        return np.array([100.0, 20.0])

    def scalar(t):
        return t * 2

    def clobber(q):
        q[:] = 99.0          # its own copy: must not reach the caller
        return q

    def types(t, v, m):
        return [float(type(t) is float), float(v.flags.writeable), float(m.shape == (2, 3))]

    def ints():
        return [1, 2, 3]

    def positive(x):
        return x > 0         # a bool: counts as 1.0 / 0.0

    def affinity():
        return sorted(os.sched_getaffinity(0))

    def cpu_time():
        return time.process_time()
""")


def test_calls_return_what_the_same_code_computes_in_process():
    ns: dict = {}
    exec(SOURCE, ns)
    rng = np.random.default_rng(1)
    q, qd, q_d, qd_d, qdd_d = (rng.standard_normal(3) for _ in range(5))
    with SandboxRunner(SOURCE, FAST) as r:
        assert r.level == LEVEL
        assert set(r.functions) >= {"control", "outer", "gains"}
        got = r.call("control", 0.25, q, qd, q_d, qd_d, qdd_d, expect_shape=(3,))
        # Same numpy, same operations on the same float64 bits: equal exactly.
        assert np.array_equal(got, ns["control"](0.25, q, qd, q_d, qd_d, qdd_d))
        assert np.array_equal(r.call("outer", q, qd), np.outer(q, qd))
        assert np.array_equal(r.call("gains"), [100.0, 20.0])
        assert r.call("scalar", 1.5).shape == ()
        assert np.array_equal(r.call("scalar", 1.5, expect_shape=(1,)), [3.0])
        assert np.array_equal(r.call("ints", expect_shape=(3,)), [1.0, 2.0, 3.0])
        assert r.call("positive", 2.0) == 1.0 and r.call("positive", -2.0) == 0.0
        # arguments arrive as float, writable float64 arrays of the right shape
        assert np.array_equal(r.call("types", 1.0, q, np.zeros((2, 3))), [1.0, 1.0, 1.0])
        before = q.copy()
        out = r.call("clobber", q)
        assert np.array_equal(q, before) and np.all(out == 99.0)
        out[0] = 1.0  # the answer is a fresh writable array
        assert r.output() == ""


def test_paired_calls_keep_the_worker_on_the_callers_cpu_and_an_idle_worker_sleeps():
    # Pairing is what keeps a call a same-CPU hand-over (see app/sandbox/runner.py); the runner turns
    # it on by itself when the worker answers from another CPU, where its trial found pairing faster.
    from app.sandbox import runner as runner_module
    full = sorted(os.sched_getaffinity(0))
    with SandboxRunner(SOURCE, FAST) as r:
        if runner_module._getcpu is not None and len(full) > 1:
            # past the trial, which found pairing the faster way
            r._calls, r._pairing = runner_module._TRIAL_SKIP + 2 * runner_module._TRIAL + 1, True
            r._pair = 3
            got = r.call("affinity").tolist()
            assert got == [r._ch.hint - 1], (got, r._ch.hint)  # the CPU this thread ran on
            assert sorted(os.sched_getaffinity(0)) == full     # this thread is unpinned again
            r._pair = 1  # the last paired call releases the worker
            assert r.call("affinity").tolist() == full
        # An idle worker sleeps on its doorbell: it burns no CPU between calls.
        c0 = float(r.call("cpu_time"))
        time.sleep(0.3)
        c1 = float(r.call("cpu_time"))
        assert c1 - c0 < 0.03, f"the idle worker used {c1 - c0:.3f} s of CPU in 0.3 s"
    with SandboxRunner(SOURCE, FAST, pin=False) as r:
        for _ in range(20):
            assert r.call("affinity").tolist() == full  # placement left to the kernel
        assert r._pair == 0


def test_wrong_shape_and_name_are_rejected():
    with SandboxRunner(SOURCE, FAST) as r:
        with pytest.raises(BadReturnValue, match=r"shape \(2,\), expected shape \(3,\)"):
            r.call("gains", expect_shape=(3,))
        with pytest.raises(MissingFunction, match="'nope'"):
            r.call("nope")
        with pytest.raises(ValueError, match="identifier"):
            r.call("os.system")
        assert np.array_equal(r.call("gains"), [100.0, 20.0])  # still usable


def test_syntax_error_is_reported_with_its_line():
    src = "def control(t, q, qd, q_d, qd_d, qdd_d):\n    x = 1\n    return q +\n"
    with pytest.raises(SubmissionError) as ei:
        SandboxRunner(src, FAST).start()
    assert ei.value.line == 3
    assert "SyntaxError" in str(ei.value) and "line 3" in str(ei.value)


def test_exception_at_import_and_in_a_call_give_the_students_line_and_traceback():
    with pytest.raises(SubmissionError) as ei:
        SandboxRunner("import numpy\n\nraise RuntimeError('boom at import')\n", FAST).start()
    assert ei.value.line == 3 and "boom at import" in ei.value.reason
    src = "def helper(x):\n    return 1.0 / x\n\ndef beta(x, xd):\n    return helper(x - x)\n"
    with SandboxRunner(src, FAST) as r:
        with pytest.raises(SubmissionError) as ei:
            r.call("beta", 1.0, 2.0)
        e = ei.value
        assert e.exc_type == "ZeroDivisionError" and e.line == 2 and e.function == "beta"
        assert "beta() raised ZeroDivisionError" in e.reason and "line 2" in e.reason
        # only the student's frames: lines 5 (beta) and 2 (helper), none of the worker's
        assert 'submission.py", line 5' in e.student_traceback
        assert 'submission.py", line 2' in e.student_traceback
        assert "_worker" not in e.student_traceback


def test_output_is_captured_and_capped():
    src = "print('hello from import')\ndef f(n):\n    print('y' * int(n))\n    return 0.0\n"
    lim = FAST.model_copy(update={"output_bytes": 1000})
    with SandboxRunner(src, lim) as r:
        r.call("f", 10.0)
        assert r.output() == "hello from import\n" + "y" * 10 + "\n"
        r.call("f", 5000.0)
        out = r.output()
        assert out.startswith("hello from import\n")
        assert "[output truncated: 4030 more bytes were discarded" in out  # 18 + 11 + 5001 - 1000
        assert len(out.split("\n[output truncated")[0]) == 1000


def test_call_timeout_kills_the_worker_and_restart_gives_a_fresh_one():
    src = "import time\ndef control(t):\n    while t > 0:\n        pass\n    return t\n"
    r = SandboxRunner(src, FAST.model_copy(update={"call_timeout_s": 0.5}))
    r.start()
    uid = r.uid
    t0 = time.monotonic()
    with pytest.raises(SubmissionTimeout, match="did not return within"):
        r.call("control", 1.0)
    # the deadline is enforced to poll granularity plus the kill and reap
    assert 0.45 < time.monotonic() - t0 < 3.0
    assert not r.alive and gone(uid)
    with pytest.raises(SubmissionCrashed, match="no longer running .*did not return"):
        r.call("control", 0.0)
    r.restart()
    assert r.call("control", 0.0) == 0.0
    r.close()
    assert gone(r.uid)


def test_a_worker_that_hangs_up_but_keeps_running_is_stopped():
    # Closing every inherited fd closes the session's doorbell, but the worker's parent (which forks the
    # sessions) keeps its copy open, so the trusted side cannot tell a hang-up from a slow answer: the
    # call's time limit stops it, and the whole worker goes.
    src = "import os, time\ndef hang_up():\n    os.closerange(3, 1024)\n    time.sleep(30)\n    return 1.0\n"
    r = SandboxRunner(src, FAST.model_copy(update={"call_timeout_s": 2.0}))
    r.start()
    uid = r.uid
    with pytest.raises(SubmissionTimeout, match=r"hang_up\(\) did not return within its time limit"):
        r.call("hang_up")
    assert not r.alive and gone(uid)
    r.close()


RENEW_SRC = textwrap.dedent("""
    import os
    loads = len(os.listdir("."))          # the sandbox's work folder is shared by the worker's sessions
    open(f"load-{loads}", "w").close()
    if loads == 2:
        raise RuntimeError("third load fails")
    if loads == 3:
        import time; time.sleep(30)
    state = []
    def step(x):
        state.append(x)
        return float(len(state))
    def pid():
        return float(os.getpid())
    def crash():
        import signal; os.kill(os.getpid(), signal.SIGSEGV)
""")


def test_renew_gives_a_fresh_process_of_the_same_submission():
    r = SandboxRunner(RENEW_SRC, FAST)
    r.start()
    uid = r.uid
    assert [float(r.call("step", 0.0)) for _ in range(3)] == [1.0, 2.0, 3.0]
    first_pid = float(r.call("pid"))
    t0 = time.monotonic()
    r.renew()
    assert time.monotonic() - t0 < 2.0  # a fork, not a start (which takes longer under load, not less)
    assert r.uid == uid and r.alive and "step" in r.defined and r.used_s < 2.0
    assert float(r.call("step", 0.0)) == 1.0  # the module was executed afresh: nothing carried over
    assert float(r.call("pid")) != first_pid
    with pytest.raises(SubmissionError, match="third load fails"):  # a load error on renew is reported
        r.renew()
    assert not r.alive and gone(uid)
    r.close()


def test_a_renewed_session_that_crashes_or_hangs_ends_the_worker_as_a_fresh_one_would():
    r = SandboxRunner(RENEW_SRC, FAST)
    r.start()
    r.renew()
    with pytest.raises(SubmissionCrashed, match=r"SIGSEGV .* during crash\(\)"):
        r.call("crash")  # the parent exits with the child's signal, so the grader names it
    assert not r.alive
    r.close()
    hang = RENEW_SRC.replace("loads == 3", "loads == 1")  # the second load sleeps
    r = SandboxRunner(hang, FAST)
    r.start()
    uid = r.uid
    t0 = time.monotonic()
    with pytest.raises(SubmissionTimeout):
        r.renew(timeout=1.0)
    assert time.monotonic() - t0 < 5.0 and not r.alive and gone(uid)
    r.close()


def test_total_time_of_a_submission_is_limited():
    src = "import time\ndef f():\n    time.sleep(0.3)\n    return 1.0\n"
    with SandboxRunner(src, FAST.model_copy(update={"total_timeout_s": 1.0})) as r:
        with pytest.raises(SubmissionTimeout, match="total time of 1 s"):
            for _ in range(10):
                r.call("f")
        assert r.used_s == pytest.approx(1.0, abs=0.35)


def test_cpu_time_limit_is_a_kernel_rlimit():
    # One call that burns CPU longer than RLIMIT_CPU: the kernel stops the worker (SIGXCPU).
    src = "def burn():\n    x = 0\n    while True:\n        x += 1\n"
    with SandboxRunner(src, FAST.model_copy(update={"cpu_s": 1, "call_timeout_s": 30.0})) as r:
        t0 = time.monotonic()
        with pytest.raises(SubmissionTimeout, match="CPU time"):
            r.call("burn")
        assert time.monotonic() - t0 < 10.0


def test_limits_are_validated():
    with pytest.raises(ValidationError):
        Limits(call_timeout_s=0)
    with pytest.raises(ValidationError):
        Limits(memory_mb=10)
    with pytest.raises(ValidationError):
        Limits(unknown=1)
    with pytest.raises(TypeError):
        SandboxRunner(b"x = 1")  # type: ignore[arg-type]
    with pytest.raises(SubmissionError, match="larger than"):
        SandboxRunner("x = 1  " + "#" * 100, Limits(max_source_bytes=50))


# ---------------------------------------------------------------------------
# what the student's process sees
# ---------------------------------------------------------------------------
INSPECT = textwrap.dedent("""
    import os, sys
    import numpy as np
    import lab
    from lab import OneLinkArm, ThreeLinkArm

    def env_keys():
        return float(len(os.environ))

    def has_key(i):
        return float(sorted(os.environ)[int(i)] in
                     ("PATH", "LANG", "LC_ALL", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                      "MKL_NUM_THREADS", "PYDANTIC_DISABLE_PLUGINS", "HOME", "TMPDIR", "PWD"))

    def ids():
        return [os.getuid(), os.geteuid(), os.getgid(), len(os.getgroups())]

    def open_fds():
        return sorted(int(x) for x in os.listdir("/proc/self/fd"))

    def cwd_entries():
        return float(len(os.listdir(".")))

    def lab_siblings():
        parent = os.path.dirname(os.path.dirname(lab.__file__))
        return float(sorted(os.listdir(parent)) == ["lab"])

    def lab_files():
        # the student package holds the arms and nothing of the grader
        folder = os.path.dirname(lab.__file__)
        return float(sorted(f for f in os.listdir(folder) if f.endswith(".py")) ==
                     ["__init__.py", "base.py", "one_link.py", "three_link.py", "two_link.py"])

    def server_code_reachable():
        try:
            import app  # noqa: F401
        except ImportError as exc:
            return 0.0 if "not available to submissions" in str(exc) else 2.0
        return 1.0

    def model():
        arm = ThreeLinkArm()
        return arm.gravity(np.array([0.1, 0.2, 0.3]))
""")


def test_the_student_process_gets_a_clean_minimal_environment(monkeypatch):
    monkeypatch.setenv("NCLAB_HIDDEN_PLANT_MASS", "4.6")
    with SandboxRunner(INSPECT, FAST) as r:
        n = int(r.call("env_keys"))
        assert all(r.call("has_key", float(i)) == 1.0 for i in range(n))
        assert r.call("cwd_entries") == 0.0  # an empty working directory
        # stdin/stdout/stderr, the channel (the memfd kept by the mmap object and
        # two doorbell pipes) and the descriptor listing /proc/self/fd: nothing else
        fds = r.call("open_fds")
        assert len(fds) <= 7 and list(fds[:3]) == [0, 1, 2]
        uid, euid, gid, ngroups = r.call("ids")
        if os.geteuid() == 0:
            assert uid == euid == gid == r.uid and UID_BASE <= uid < UID_BASE + UID_COUNT
            assert ngroups == 0
        if LEVEL == BUBBLEWRAP:
            assert r.call("lab_siblings") == 1.0  # the student package only: no app/, solutions/, tests/, data/
            assert r.call("lab_files") == 1.0
        assert r.call("server_code_reachable") == 0.0  # and importing the server's code says why it fails
        # the public model classes with nominal parameters are importable
        assert np.allclose(r.call("model"), ThreeLinkArm().gravity(np.array([0.1, 0.2, 0.3])))


def test_workers_of_concurrent_submissions_get_distinct_uids():
    if os.geteuid() != 0:
        pytest.skip("distinct uids are only assigned when the server runs as root")
    runners = [SandboxRunner(INSPECT, FAST) for _ in range(3)]
    try:
        for r in runners:
            r.start()
        uids = [int(r.call("ids")[0]) for r in runners]
        assert len(set(uids)) == 3
    finally:
        for r in runners:
            r.close()
    assert all(gone(u) for u in uids)


def test_worker_dies_with_the_server():
    # A server process that is SIGKILLed must not leave its worker running.
    script = textwrap.dedent("""
        import os, sys
        sys.path.insert(0, %r)
        from app.sandbox import SandboxRunner, Limits
        r = SandboxRunner("import time\\ndef f():\\n    return 1.0\\n", Limits(startup_timeout_s=30))
        r.start()
        r.call("f")
        print(r.uid, flush=True)
        os.kill(os.getpid(), 9)
    """) % str(Path(__file__).resolve().parents[1])
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert p.returncode == -9, p.stderr
    uid = p.stdout.strip()
    if uid != "None":
        assert gone(int(uid)), f"worker of uid {uid} survived its server"


# ---------------------------------------------------------------------------
# the controller adapter in the existing simulator
# ---------------------------------------------------------------------------
CT_SOURCE = textwrap.dedent("""
    import numpy as np
    from lab import ThreeLinkArm

    arm = ThreeLinkArm()          # nominal, public parameters
    KP, KV = 100.0, 20.0

    def control(t, q, qd, q_d, qd_d, qdd_d):
        # computed torque, eqs. 10.13-10.16
        tau_prime = qdd_d + KV * (qd_d - qd) + KP * (q_d - q)
        return arm.mass_matrix(q) @ tau_prime + arm.velocity_terms(q, qd) + arm.gravity(q)
""")


TRAJ = SinusoidTrajectory(offset=[0.2, -0.3, 0.1], amplitude=[0.3, 0.2, 0.4], frequency=0.5)
Q0_OFFSET = np.array([0.05, -0.05, 0.02])


def _ct_run(controller, duration=0.5):
    q0 = TRAJ.evaluate(0.0)[0] + Q0_OFFSET
    return simulate(ThreeLinkArm(), controller, TRAJ, q0, np.zeros(3), duration, 1000.0)


def test_sandboxed_controller_runs_in_the_simulator_like_the_built_in_law():
    ref = _ct_run(ComputedTorque(ThreeLinkArm(), {"kp": 100.0, "kv": 20.0}, dt=1e-3))
    with SandboxedController(ThreeLinkArm(), dt=1e-3, source=CT_SOURCE, limits=FAST) as ctl:
        got = _ct_run(ctl)
        assert ctl.runner.alive
    assert got.ok and ref.ok
    # Same law, same model: only floating-point rounding differs (operation
    # order), ~1e-15 relative per tick on a stable closed loop.
    assert np.allclose(got.q, ref.q, rtol=0, atol=1e-9)
    assert np.allclose(got.tau, ref.tau, rtol=0, atol=1e-6)
    # and the physics: a perfect-model computed-torque loop obeys eq. 10.17; with
    # kp = 100, kv = 20 each joint is critically damped with a double pole at
    # w = -10 (eq. 10.18), so e(t) = (e0 + (ed0 + w e0) t) exp(-w t). The 1 kHz
    # zero-order hold delays the torque by half a tick on average, which moves
    # the closed-loop poles by about w^2 dt / 2 = 5 % of w; over this 0.5 s
    # transient that leaves ~1e-4 rad on errors of ~4e-3 rad: allow 2e-4 rad.
    w, t_end = 10.0, got.t[-1]
    e0 = -Q0_OFFSET
    ed0 = TRAJ.evaluate(0.0)[1]  # the arm starts at rest
    analytic = (e0 + (ed0 + w * e0) * t_end) * np.exp(-w * t_end)
    assert np.allclose(got.error[-1], analytic, rtol=0, atol=2e-4)


def test_sandboxed_controller_failure_stops_the_run_cleanly():
    src = ("import numpy as np\ndef control(t, q, qd, q_d, qd_d, qdd_d):\n"
           "    return np.full(3, np.nan) if t > 0.05 else np.zeros(3)\n")
    with SandboxedController(ThreeLinkArm(), dt=1e-3, source=src, limits=FAST) as ctl:
        res = _ct_run(ctl, duration=0.2)
    assert not res.ok and res.status == "controller_error"
    assert "non-finite" in res.message and "control()" in res.message


def test_sandboxed_controller_needs_exactly_one_source():
    with pytest.raises(ValueError):
        SandboxedController(ThreeLinkArm())
    with SandboxRunner(CT_SOURCE, FAST) as r:
        ctl = SandboxedController(ThreeLinkArm(), runner=r)
        assert ctl.n == 3 and ctl.runner is r
        ctl.close()  # does not own the runner
        assert r.alive


def test_session_runner_matches_the_graders_runner_protocol():
    session = SandboxSessionRunner(FAST).start("def beta(x, xd):\n    return x * xd\n", timeout=30)
    try:
        assert session.defined == ["beta"]
        assert session.call("beta", 2.0, 3.0, expect_shape=(1,))[0] == 6.0
        assert [a.tolist() for a in session.call_many(["beta", "beta"], 1.0, 2.0)] == [2.0, 2.0]
    finally:
        session.close()


def test_pairing_worker_and_caller_is_kept_only_where_a_trial_measured_it_faster():
    """Whether pinning the worker to the caller's CPU pays depends on the machine (it halved a round trip
    on one kind of VM and cost 15 % on another), so each runner measures it: after a warm-up, blocks of
    calls with the worker left alone and paired, in turn, then the faster way (pairing only if clearly
    faster) until the next trial. Pairing is a speed hint only: the answers are the same either way."""
    from app.sandbox import runner as rm

    r = SandboxRunner("def f(x):\n    return 2.0 * x\n", FAST)
    r._pin = True
    blocks = [r._placement() for _ in range(rm._TRIAL_SKIP + 2 * rm._TRIAL)]
    b = rm._TRIAL_BLOCK
    assert blocks[:rm._TRIAL_SKIP] == [-1] * rm._TRIAL_SKIP
    trial = blocks[rm._TRIAL_SKIP:]
    assert trial.count(0) == trial.count(1) == rm._TRIAL
    assert trial[:2 * b] == [0] * b + [1] * b
    r._trial_ns = [100_000, 95_000]  # paired 5 % faster: not worth pinning for
    assert r._placement() == -1 and r._pairing is False
    r._calls = rm._TRIAL_EVERY  # the next call starts a new trial
    blocks = [r._placement() for _ in range(rm._TRIAL_SKIP + 2 * rm._TRIAL)]
    assert r._pairing is None and blocks.count(1) == rm._TRIAL
    r._trial_ns = [100_000, 60_000]
    r._placement()
    assert r._pairing is True
    with SandboxRunner("def f(x):\n    return 2.0 * x\n", FAST) as live:
        answers = [float(live.call("f", float(i))[()]) for i in range(rm._TRIAL_SKIP + 2 * rm._TRIAL + 50)]
        assert answers == [2.0 * i for i in range(len(answers))]
        assert live._pairing in (True, False)  # decided by its own measurement
        if live._pairing is False:
            assert live._pair == 0 and live._ch.hint == 0  # the last paired block released the worker
