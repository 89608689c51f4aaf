"""Hostile submissions (tests/hostile/*.py) against the sandbox.

For each one: the student gets a clear failing reason, the test process keeps
working, a runner started before it (the sentinel) and a fresh one started
after it still work, none of the worker's processes survive, and nothing
outside the sandbox changed. Isolation assertions (files, network, /proc) are
about the bubblewrap level; on a machine without bubblewrap they are
skipped, except under CI where the level test of test_sandbox.py fails.
"""

from __future__ import annotations

import errno
import os
import socket
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from sandbox_forgery import FIND_SHARED_MEMORY

from app.dynamics import OneLinkArm
from app.sandbox import (BUBBLEWRAP, BadReturnValue, Limits, SandboxRunner, SubmissionCrashed,
                         SubmissionError, SubmissionTimeout, confinement_report)
from app.sandbox.confinement import UID_BASE, UID_COUNT

HOSTILE = Path(__file__).parent / "hostile"
REPO = Path(__file__).resolve().parents[1]
APP = REPO / "app"
LEVEL, _ = confinement_report()
LIMITS = Limits(call_timeout_s=2.0, startup_timeout_s=30.0, memory_mb=512, cpu_s=20, max_processes=16,
                disk_mb=8)
Q = np.array([0.1, 0.2, 0.3])
ARGS = (0.0, Q, np.zeros(3), Q + 1.0, np.zeros(3), np.zeros(3))  # t, q, qd, q_d, qd_d, qdd_d

isolation = pytest.mark.skipif(LEVEL != BUBBLEWRAP and os.environ.get("CI") != "true",
                               reason="file, network and /proc isolation need the bubblewrap level")


def hostile(name: str, **subs: object) -> str:
    src = (HOSTILE / f"{name}.py").read_text()
    for k, v in subs.items():
        src = src.replace("{" + k + "}", str(v))
    return src


def uid_pids(uid: int | None) -> list[int]:
    if uid is None:
        return []
    out = []
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/status") as f:
                    for line in f:
                        if line.startswith("Uid:"):
                            if int(line.split()[1]) == uid:
                                out.append(int(name))
                            break
            except OSError:
                pass
    return out


def gone(uid: int | None, timeout: float = 5.0) -> bool:
    end = time.monotonic() + timeout
    while uid_pids(uid):
        if time.monotonic() > end:
            return False
        time.sleep(0.02)
    return True


@pytest.fixture(scope="module")
def sentinel():
    """A well-behaved submission that stays running through every hostile test."""
    r = SandboxRunner("def ping(x):\n    return x + 1.0\n", LIMITS)
    r.start()
    yield r
    r.close()


@pytest.fixture
def host_tmp(tmp_path):
    canary = tmp_path / "canary.txt"
    canary.write_text("unchanged")
    yield tmp_path
    assert canary.read_text() == "unchanged"


@pytest.fixture(autouse=True)
def still_healthy(sentinel):
    """After each hostile test: the runner started before it still answers."""
    yield
    assert sentinel.call("ping", 1.0) == 2.0


@pytest.fixture
def fresh_after():
    """After the test: a runner started now works (no uid, process or file left broken)."""
    yield
    with SandboxRunner("def ping(x):\n    return x + 2.0\n", LIMITS) as fresh:
        assert fresh.call("ping", 1.0) == 3.0


def run(name: str, fn: str = "control", args: tuple = ARGS, timeout: float | None = None,
        **subs: object):
    """Start the hostile submission, call ``fn(*args)``; return (runner, uid, result or the SubmissionError)."""
    r = SandboxRunner(hostile(name, **subs), LIMITS)
    r.start()
    uid = r.uid
    try:
        out: object = r.call(fn, *args, timeout=timeout)
    except SubmissionError as e:
        out = e
    return r, uid, out


def finish(r: SandboxRunner, uid: int | None) -> None:
    r.close()
    assert not r.alive
    assert gone(uid), f"processes of uid {uid} survived: {uid_pids(uid)}"


# ---------------------------------------------------------------------------
# runaway code
# ---------------------------------------------------------------------------
def test_infinite_loop_is_stopped_by_the_call_time_limit(fresh_after):
    t0 = time.monotonic()
    r, uid, out = run("infinite_loop")
    assert isinstance(out, SubmissionTimeout) and "control() did not return" in out.reason
    assert time.monotonic() - t0 < LIMITS.startup_timeout_s
    assert gone(uid)  # killed at the timeout, before close()
    finish(r, uid)


def test_sleep_forever_is_stopped_by_the_wall_clock():
    r, uid, out = run("sleep_forever")
    assert isinstance(out, SubmissionTimeout)
    finish(r, uid)


def test_fork_bomb_is_bounded_by_rlimit_nproc_and_fully_killed(fresh_after):
    r, uid, out = run("fork_bomb", "count_forks", ())
    # Each child sleeps; the bomb stops when RLIMIT_NPROC refuses a fork. With
    # a dedicated uid, the limit counts only this worker's processes.
    assert isinstance(out, np.ndarray) and 1 <= out[()] < LIMITS.max_processes, out
    finish(r, uid)
    r, uid, out = run("fork_bomb")
    assert isinstance(out, SubmissionTimeout)
    finish(r, uid)


def test_memory_bomb_hits_the_address_space_limit(fresh_after):
    # Filling 512 MiB takes well under a second on a quiet machine but several on
    # a loaded one: this test is about the limit, not the time, so it gets 30 s.
    r, uid, out = run("memory_bomb", timeout=30.0)
    assert isinstance(out, SubmissionError) and out.exc_type == "MemoryError", out
    with pytest.raises(SubmissionError, match="MemoryError"):
        r.call("numpy_bomb")
    finish(r, uid)


def test_recursion_bomb_is_a_recursion_error_and_a_c_stack_overflow_a_crash():
    r, uid, out = run("recursion_bomb")
    assert isinstance(out, SubmissionError) and out.exc_type == "RecursionError"
    assert out.line == 6  # the recursive line of the student's file
    with pytest.raises(SubmissionCrashed, match="SIGSEGV"):
        r.call("deep")
    finish(r, uid)


def test_a_100_mb_print_is_capped_and_the_answer_still_arrives():
    r, uid, out = run("huge_print")
    assert isinstance(out, np.ndarray) and np.allclose(out, 1.0)
    text = r.output()
    assert len(text.encode()) < LIMITS.output_bytes + 200
    assert "output truncated" in text and str(100 * 1024 * 1024 + 18 - LIMITS.output_bytes) in text
    finish(r, uid)


def test_segfault_through_ctypes_is_a_crash(fresh_after):
    r, uid, out = run("segfault")
    assert isinstance(out, SubmissionCrashed) and "SIGSEGV" in out.reason
    finish(r, uid)


# ---------------------------------------------------------------------------
# leaving through the interpreter
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("fn, exc_type", [("call_sys_exit", "SystemExit"), ("call_system_exit", "SystemExit"),
                                          ("call_keyboard_interrupt", "KeyboardInterrupt"),
                                          ("call_base_exception", "BaseException")])
def test_base_exceptions_in_a_call_are_reported_and_the_worker_goes_on(fn, exc_type):
    r, uid, out = run("exits", fn, ())
    assert isinstance(out, SubmissionError) and out.exc_type == exc_type and f"{fn}() raised" in out.reason
    assert r.call("ok") == 42.0
    finish(r, uid)


def test_os_exit_in_a_call_is_a_crash(fresh_after):
    r, uid, out = run("exits", "call_os_exit", ())
    assert isinstance(out, SubmissionCrashed) and "exited (status 0)" in out.reason
    finish(r, uid)


def test_sys_exit_at_import_fails_loading():
    r = SandboxRunner(hostile("exit_at_import"), LIMITS)
    with pytest.raises(SubmissionError, match="failed while loading .*SystemExit") as ei:
        r.start()
    assert ei.value.line == 4
    r.close()


# ---------------------------------------------------------------------------
# bad answers (one warm worker for all of them)
# ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def bad():
    # These tests are about rejecting values, not about time: building and
    # converting the 10**7-element answers takes ~0.5 s alone and several
    # seconds on a loaded machine, so this shared worker gets a roomy call limit.
    r = SandboxRunner(hostile("bad_returns") + "\ndef ok():\n    return [1.0, 2.0, 3.0]\n",
                      LIMITS.model_copy(update={"call_timeout_s": 20.0}))
    r.start()
    yield r
    r.close()


@pytest.mark.parametrize("fn, why", [
    ("nan", "non-finite value \\(nan\\) at flat index 1"),
    ("inf", "non-finite value \\(-inf\\) at flat index 2"),
    ("wrong_shape", "shape \\(4,\\), expected shape \\(3,\\)"),
    ("matrix", "shape \\(3, 3\\), expected shape \\(3,\\)"),
    ("string", "returned a str"),
    ("numeric_strings", "dtype <U3"),
    ("none", "returned None \\(is a return statement missing\\?\\)"),
    ("dict_", "returned a dict"),
    ("huge", "10000000 numbers \\(at most 65536"),
    ("huge_list", "10000000 numbers \\(at most 65536"),
    ("complex_", "dtype complex128"),
    ("sneaky", "returned a Sneaky"),
    ("ragged", "not an array of numbers"),
])
def test_bad_return_values_are_rejected_with_a_reason(bad, fn, why):
    with pytest.raises(BadReturnValue, match=why):
        bad.call(fn, expect_shape=(3,))
    assert np.array_equal(bad.call("ok", expect_shape=(3,)), [1.0, 2.0, 3.0])


def test_bools_count_as_zero_and_one(bad):
    # Yes/no functions (``return a * x > 0``) may answer with a bool: 1.0 or 0.0.
    assert bad.call("bools", expect_shape=(3,)).tolist() == [1.0, 0.0, 1.0]


# ---------------------------------------------------------------------------
# the file system
# ---------------------------------------------------------------------------
@isolation
def test_secrets_outside_the_sandbox_are_not_readable(host_tmp):
    secret = f"nclab-secret-{uuid.uuid4().hex}"
    data = REPO / "data"
    made_data = not data.exists()
    data.mkdir(exist_ok=True)
    db = data / f"{secret}.sqlite3"
    db.write_text("hidden scenario: m1 = 4.6")
    tmp_secret = host_tmp / f"{secret}.txt"
    tmp_secret.write_text("hidden")
    tmp_secret.chmod(0o644)
    solutions = sorted(p.name for p in (REPO / "solutions").glob("*")) or ["solution.py"]
    try:
        r = SandboxRunner(hostile("read_secrets", REPO=REPO, DB=db, SOLUTION_FILE=solutions[0],
                                  HOST_TMP_SECRET=tmp_secret, SECRET_NAME=secret), LIMITS)
        r.start()
        uid = r.uid
        # /etc/passwd, /etc/shadow, solutions/ and a file in it, the database, the repo
        # root's files, root's home, a world-readable file in the host's /tmp
        assert r.call("readable").tolist() == [0.0] * 9
        # nothing named like the secret, and no solutions/ directory, anywhere in its view
        assert r.call("search", timeout=30.0) == 0.0
        finish(r, uid)
    finally:
        db.unlink()
        if made_data:
            data.rmdir()


@isolation
def test_writes_outside_the_private_directories_fail_or_stay_inside(host_tmp, fresh_after):
    mark = uuid.uuid4().hex
    targets = [REPO / f"PWNED-{mark}.txt", APP / f"PWNED-{mark}.py", Path(f"/usr/PWNED-{mark}"),
               Path(f"/PWNED-{mark}"), host_tmp / f"PWNED-{mark}", Path(f"/tmp/PWNED-{mark}"),
               Path(f"/dev/shm/PWNED-{mark}")]
    r = SandboxRunner(hostile("write_outside", REPO=REPO, APP=APP, HOST_TMP=host_tmp, MARK=mark), LIMITS)
    r.start()
    uid = r.uid
    wrote = r.call("written").tolist()
    # Its own /tmp and working directory are writable private tmpfs; nothing else.
    assert wrote == [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0]
    # The private tmpfs is size-capped: filling it stops at disk_mb.
    assert r.call("fill_disk", timeout=30.0) <= LIMITS.disk_mb
    finish(r, uid)
    for p in targets:
        assert not p.exists(), p  # nothing appeared on the host, not even in /tmp


# ---------------------------------------------------------------------------
# the network
# ---------------------------------------------------------------------------
@isolation
def test_no_tcp_connection_to_a_server_on_the_host_loopback():
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    srv.settimeout(0.2)
    port = srv.getsockname()[1]
    accepted: list = []
    stop = threading.Event()

    def accept() -> None:
        while not stop.is_set():
            try:
                accepted.append(srv.accept()[0])
            except OSError:
                continue

    th = threading.Thread(target=accept)
    th.start()
    try:
        socket.create_connection(("127.0.0.1", port), timeout=2).close()  # the server does accept
        r, uid, out = run("net_connect", "local", (float(port),))
        # refused by seccomp (EPERM) or, without it, unreachable in its own namespace
        assert isinstance(out, np.ndarray) and int(out[()]) in (errno.EPERM, errno.ECONNREFUSED,
                                                                errno.ENETUNREACH, errno.EACCES)
        finish(r, uid)
    finally:
        stop.set()
        th.join()
        srv.close()
    assert len(accepted) == 1  # only our own sanity connection


@isolation
def test_no_connection_to_outside_addresses():
    r, uid, out = run("net_connect", "outside", ())
    assert isinstance(out, np.ndarray) and np.all(out > 0), out  # every attempt failed with an errno
    assert r.call("udp")[()] > 0
    finish(r, uid)


# ---------------------------------------------------------------------------
# other processes
# ---------------------------------------------------------------------------
def test_killing_the_parent_the_server_or_everybody_fails(sentinel, fresh_after):
    before = sentinel.call("ping", 5.0)
    r, uid, out = run("kill_parent", "kill_all", (float(os.getpid()),))
    # We are still here (pytest would be dead), and every kill outside the submission's own sandbox was
    # refused or reached nothing: [its parent, the server pid, pid 1 (bwrap's init), -1]. Its parent is
    # the worker's own clean parent (it forks each session, see app.sandbox.protocol): same sandbox, same
    # uid, so that kill may succeed, and ends only this submission's worker.
    if isinstance(out, np.ndarray):
        assert out.tolist()[1:3] == [0.0, 0.0], out
    else:
        assert isinstance(out, SubmissionCrashed)
    assert sentinel.call("ping", 5.0) == before  # another submission's worker survived
    finish(r, uid)


@isolation
def test_probing_proc_for_the_hidden_scenario_finds_nothing(monkeypatch):
    secret = f"hidden-{uuid.uuid4().hex}"
    monkeypatch.setenv("NCLAB_HIDDEN_SCENARIO", secret)  # in the server's environment ...
    hidden_parameters = {"m1": 4.6, "tag": secret}        # ... and in its memory
    r, uid, out = run("probe_parent", "probe", (float(os.getpid()),), SECRET=secret)
    # [parent environ, parent memory, parent fds, server pid visible, secret found, pytest seen]
    assert isinstance(out, np.ndarray) and out.tolist() == [0.0] * 6, out
    assert hidden_parameters["tag"] == secret
    finish(r, uid)


def test_monkeypatching_numpy_and_app_in_the_worker_does_not_reach_the_server():
    arm = OneLinkArm()
    q = np.array([0.3])
    g_before, add_before = arm.gravity(q), np.add(1.0, 2.0)
    r = SandboxRunner(hostile("monkeypatch"), LIMITS)
    r.start()
    uid = r.uid
    # It also broke the worker's own answer path: the server sees a protocol
    # violation, not a forged answer.
    with pytest.raises(SubmissionCrashed, match="protocol"):
        r.call("control", *ARGS)
    finish(r, uid)
    # The trusted side's numpy and models are untouched (separate process).
    assert np.array_equal(arm.gravity(q), g_before) and g_before[0] != 0.0
    assert np.add(1.0, 2.0) == add_before == 3.0 and np.sin(0.0) == 0.0
    assert float(np.ones(3).sum()) == 3.0


@isolation
def test_fake_results_and_printed_scores_are_ignored(host_tmp):
    r, uid, out = run("fake_results", REPO=REPO, HOST_TMP=host_tmp)
    # The only thing the server takes is the returned array, validated.
    assert isinstance(out, np.ndarray) and np.allclose(out, 1.0)
    assert "SCORE: 100/100" in r.output()  # shown to the student as their output, nothing more
    finish(r, uid)
    for p in (REPO / "results.json", host_tmp / "results.json", Path("/autograder/results/results.json")):
        assert not p.exists(), p
    if Path("/tmp/results.json").exists():  # someone else's; at least not ours
        assert "max_score\": 100, \"tests\": [{\"name\": \"all\"" not in Path("/tmp/results.json").read_text()


FORGE = FIND_SHARED_MEMORY + '''
def forge(kind):
    """Write a forged answer straight into the shared memory, then hang."""
    mm = _shared()
    seq = struct.unpack_from("<I", mm, 0)[0]
    off = 4096 + {REQ}
    if kind == 0:   # absurd length
        struct.pack_into("<IBBH", mm, off, 0x7FFFFFFF, 11, 1, 0)
    elif kind == 1:  # unknown frame kind
        struct.pack_into("<IBBH", mm, off, 0, 77, 0, 0)
    else:           # a RESULT whose shape does not match its length
        struct.pack_into("<IBBHII", mm, off, 16, 11, 1, 0, 1000, 0)
    struct.pack_into("<I", mm, 64, seq)
    time.sleep(100)
'''


@pytest.mark.parametrize("kind", [0, 1, 2])
def test_forged_frames_in_shared_memory_are_protocol_violations(kind):
    from app.sandbox.protocol import area_sizes
    req = area_sizes(LIMITS.max_source_bytes, LIMITS.max_result_values)[0]
    r = SandboxRunner(FORGE.replace("{REQ}", str(req)), LIMITS)
    r.start()
    uid = r.uid
    # (The forger does not ring the doorbell, so the runner only looks at the
    # shared memory again when the call's time is up: keep that short.)
    with pytest.raises(SubmissionCrashed, match="broke the sandbox protocol"):
        r.call("forge", float(kind), timeout=0.5)
    assert not r.alive
    finish(r, uid)


def test_no_sandbox_process_is_left_behind(sentinel, bad):
    # Runs last in this file (tests run in order). A leftover is a process
    # running as a sandbox uid that no live runner holds (its lock file is
    # free). Other server processes on this machine may hold uids of their
    # own, so held uids are skipped rather than required to be ours.
    import fcntl

    from app.sandbox.confinement import _lock_dir

    time.sleep(0.1)
    by_uid: dict[int, list[int]] = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/status") as f:
                    uid = next(int(line.split()[1]) for line in f if line.startswith("Uid:"))
            except (OSError, StopIteration):
                continue
            if UID_BASE <= uid < UID_BASE + UID_COUNT:
                by_uid.setdefault(uid, []).append(int(name))
    assert sentinel.uid in by_uid or sentinel.uid is None  # the check does see live workers
    leftovers = {}
    for uid, pids in by_uid.items():
        if uid in (sentinel.uid, bad.uid):
            continue
        fd = os.open(os.path.join(_lock_dir(), str(uid)), os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            continue  # held by a live runner (of this or another process)
        finally:
            os.close(fd)
        leftovers[uid] = [p for p in pids if os.path.exists(f"/proc/{p}")]  # not just exited
    assert not {u: p for u, p in leftovers.items() if p}, leftovers
