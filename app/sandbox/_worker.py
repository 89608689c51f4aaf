"""The worker: runs ONE student submission inside the confined process.

This file is executed as a script (``python -I -S -B _worker.py ...``) inside
the sandbox. It imports nothing from the project, so that starting it does
not run project code with privileges. Everything it does is convenience, not
security: once the student's module has been executed, the student controls
this whole process (they can patch this module, write anything into the
shared memory, or exit). The trusted side (``app.sandbox.runner``) therefore
validates every byte that comes back, and the confinement is done by the OS
(uid, rlimits, namespaces, seccomp) before any student code runs.

Start-up, in order, before the first student byte is executed:

1. drop to the worker uid/gid when asked (the sandbox starts as root only
   when the server runs as root), set no_new_privs and a parent-death signal;
2. close every inherited descriptor except stdin/stdout/stderr and the
   channel (shared memory, two doorbell pipes);
3. set ``sys.path`` to the standard library, the given package directories
   (numpy, pydantic) and the directory holding the student package ``lab``
   (``app/arms``), and make ``import app...`` fail with a plain message;
4. load the seccomp filter handed over on a descriptor, if any;
5. import numpy (and the ``--preload`` modules), announce BOOT_MAGIC, wait for HELLO (the source);
6. fork: the child executes the source as module ``submission`` (file name
   ``submission.py``) and answers CALL frames; this process, which never
   executes a byte of the submission, waits for it. When the child leaves on
   a RENEW request, another child is forked from the same clean state and
   executes the source afresh (a new process for the next check, without the
   cost of a start); when it leaves in any other way this process exits the
   same way.

See app/sandbox/protocol.py for the channel and frame layout.
"""

import os
import struct
import sys

# --- protocol constants: keep in sync with app/sandbox/protocol.py --------
HEADER = struct.Struct("<IBBH")
REQ_HELLO = 1
REQ_CALL = 2
REQ_RENEW = 3
RESP_READY = 10
RESP_RESULT = 11
RESP_ERROR = 12
RESP_RESULTS = 13
OFF_REQ_SEQ = 0
OFF_RESP_SEQ = 64
OFF_BOOT = 128
OFF_CPU = 192
OFF_WCPU = 256
BOOT_MAGIC = 0x5AFEB007
OFF_REQ = 4096
MAX_NDIM = 4
SUBMISSION_FILE = "submission.py"
#: Modules a worker may load before its submission arrives (``--preload``): the student package, whose
#: import (pydantic) costs about as much as numpy's. A spare worker waits with them loaded.
PRELOADABLE = ("lab",)

PR_SET_PDEATHSIG = 1
PR_SET_SECCOMP = 22
PR_SET_NO_NEW_PRIVS = 38
SECCOMP_MODE_FILTER = 2


def _parse_argv(argv):
    opts = {"path": []}
    for i in range(0, len(argv) - 1, 2):
        key = argv[i].lstrip("-")
        if key == "path":
            opts["path"].append(argv[i + 1])
        else:
            opts[key] = argv[i + 1]
    return opts


def _libc():
    import ctypes
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    return libc


def _prctl(option, arg2=0):
    import ctypes
    if _libc().prctl(option, arg2, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(%d) failed" % option)


def _load_seccomp(fd):
    """Install the classic-BPF program read from ``fd`` (built by the trusted side)."""
    import ctypes
    chunks = []
    while True:
        b = os.read(fd, 65536)
        if not b:
            break
        chunks.append(b)
    os.close(fd)
    prog = b"".join(chunks)
    if not prog or len(prog) % 8:
        raise RuntimeError("bad seccomp program")

    class SockFprog(ctypes.Structure):
        _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.c_void_p)]

    buf = ctypes.create_string_buffer(prog, len(prog))
    fprog = SockFprog(len(prog) // 8, ctypes.addressof(buf))
    _prctl(PR_SET_NO_NEW_PRIVS, 1)  # required to load a filter without CAP_SYS_ADMIN
    if _libc().prctl(PR_SET_SECCOMP, SECCOMP_MODE_FILTER, ctypes.addressof(fprog), 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "could not install the seccomp filter")


def _setup(opts):
    uid = int(opts.get("uid", "-1"))
    if uid >= 0:
        gid = int(opts["gid"])
        os.setgroups([])
        os.setresgid(gid, gid, gid)
        os.setresuid(uid, uid, uid)
        if os.getresuid() != (uid, uid, uid) or os.getresgid() != (gid, gid, gid):
            os._exit(97)
    # Changing credentials clears the parent-death signal; set it again so the
    # worker dies with its parent (bwrap's init, or the server itself).
    _prctl(PR_SET_PDEATHSIG, 9)
    _prctl(PR_SET_NO_NEW_PRIVS, 1)
    shm, req_bell, resp_bell = int(opts["shm"]), int(opts["req-bell"]), int(opts["resp-bell"])
    os.set_blocking(req_bell, True)  # the worker sleeps in read() until rung
    os.set_blocking(resp_bell, False)
    seccomp_fd = int(opts.get("seccomp", "-1"))
    keep = {0, 1, 2, shm, req_bell, resp_bell, seccomp_fd}
    for name in os.listdir("/proc/self/fd"):
        fd = int(name)
        if fd not in keep:
            try:
                os.close(fd)
            except OSError:
                pass
    sys.path[:] = [p for p in sys.path if p] + list(opts["path"])
    sys.meta_path.insert(0, _ServerCodeFinder())
    workdir = opts.get("workdir")
    if workdir:
        os.chdir(workdir)
    os.umask(0o077)
    import mmap
    import numpy  # noqa: F401  (warm import, also what students use)
    mm = mmap.mmap(shm, int(opts["shm-size"]))
    os.close(shm)
    if seccomp_fd >= 0:
        _load_seccomp(seccomp_fd)
    return mm, req_bell, resp_bell


class _BadReturn(Exception):
    pass


#: Top-level names of the project that are not in the sandbox (nothing of them is mounted).
NOT_FOR_SUBMISSIONS = ("app", "solutions", "exercises", "tests", "bench")


class _ServerCodeFinder:
    """Says plainly why ``import app...`` fails: a message, not a barrier (the files are simply absent)."""

    def find_spec(self, name, path=None, target=None):
        top = name.partition(".")[0]
        if top in NOT_FOR_SUBMISSIONS:
            raise ModuleNotFoundError(
                "No module named %r: the lab's own code (%s) is not available to submissions. Import the "
                "arms from 'lab' (from lab import OneLinkArm, TwoLinkArm, ThreeLinkArm) and use numpy, "
                "scipy and math." % (name, top), name=name)
        return None


def _hint(exc):
    """Why a file or a name a submission reached for is not there (the sandbox holds only the submission)."""
    if isinstance(exc, OSError) and getattr(exc, "filename", None):
        return (" (a submission runs on its own: the course's files, the solutions and the checks are not in "
                "its sandbox; only numpy, scipy, math and the package 'lab' are)")
    if isinstance(exc, ImportError) and getattr(exc, "name", None) == "lab" and "lab" in sys.modules:
        names = getattr(sys.modules["lab"], "__all__", ())
        return " (the package 'lab' has %s)" % ", ".join(names) if names else ""
    return ""


def main():
    opts = _parse_argv(sys.argv[1:])
    mm, req_bell, resp_bell = _setup(opts)
    max_values = int(opts.get("max-values", "65536"))
    off_resp = int(opts["resp-off"])
    resp_cap = int(opts["resp-cap"])

    import json
    import linecache
    import traceback
    import types

    import numpy as np

    for name in opts.get("preload", "").split(","):
        if name in PRELOADABLE:
            try:
                __import__(name)
            except Exception:  # the submission's own import reports it, in its words
                pass

    mv = memoryview(mm)
    req_seq = mv[OFF_REQ_SEQ:OFF_REQ_SEQ + 4].cast("I")
    resp_seq = mv[OFF_RESP_SEQ:OFF_RESP_SEQ + 4].cast("I")
    f64 = np.float64
    F64 = np.dtype(f64)
    frombuffer = np.frombuffer
    ndarray = np.ndarray
    unpack_from = HEADER.unpack_from
    pack_header = HEADER.pack
    read = os.read
    write = os.write
    setaffinity = getattr(os, "sched_setaffinity", None)
    home = tuple(os.sched_getaffinity(0)) if setaffinity is not None else ()
    cpu_hint = mv[OFF_CPU:OFF_CPU + 4].cast("I")
    wcpu = mv[OFF_WCPU:OFF_WCPU + 4].cast("I")
    try:
        import ctypes
        getcpu = ctypes.CDLL(None).sched_getcpu
        getcpu.restype = ctypes.c_int
        getcpu.argtypes = []
        getcpu()
    except (OSError, AttributeError):
        def getcpu():
            return -1

    def ring():
        try:
            write(resp_bell, b"\0")
        except BlockingIOError:
            pass  # the pipe is full of rings: the trusted side will wake anyway

    try:
        sys.stdout.reconfigure(line_buffering=True)
        sys.stderr.reconfigure(line_buffering=True)
    except Exception:
        pass

    def flush():
        for s in (sys.stdout, sys.stderr):
            try:
                s.flush()
            except Exception:
                pass

    # state: [sequence number of the request being answered, CPU hint followed]
    state = [0, 0]

    def send(frame):
        """Put one answer into the response area and ring the trusted side."""
        flush()
        if len(frame) > resp_cap:
            body = json.dumps({"kind": "bad_return", "type": "", "line": None, "traceback": "",
                               "message": "the answer is too large"}).encode()
            frame = pack_header(len(body), RESP_ERROR, 0, 0) + body
        mv[off_resp:off_resp + len(frame)] = frame
        wcpu[0] = getcpu() + 1
        resp_seq[0] = state[0]  # after the frame: x86 stores become visible in order
        ring()

    def send_json(kind, obj):
        body = json.dumps(obj).encode("utf-8", "replace")
        send(pack_header(len(body), kind, 0, 0) + body)

    def wait_request(want):
        """Sleep until the trusted side has posted request number ``want``.

        No spinning: the trusted side waits for our answer while we compute
        and we wait for its next request while it steps the simulation, so
        one CPU serves both, and a process that spins would only keep the
        other one from running. A ring left over from a request seen before
        its ring was read makes one read return at once; the loop looks again.
        """
        while req_seq[0] != want:
            if not read(req_bell, 65536):
                os._exit(0)  # the trusted side closed the channel

    def follow_cpu():
        """Run on the CPU the trusted side names, or anywhere again (a hint for
        speed; see app/sandbox/runner.py)."""
        c = state[1] = cpu_hint[0]
        if setaffinity is not None:
            try:
                setaffinity(0, (c - 1,) if c else home)
            except (OSError, ValueError):
                pass  # e.g. a CPU outside our cpuset: stay where we are

    def describe(exc, kind):
        """An ERROR object for an exception raised by the student's code."""
        tb = traceback.TracebackException.from_exception(exc, limit=-20)
        line = None
        if isinstance(exc, SyntaxError) and exc.filename == SUBMISSION_FILE:
            line = exc.lineno
        frames = [fr for fr in tb.stack if fr.filename == SUBMISSION_FILE]
        if frames:
            line = frames[-1].lineno
        # Keep only the student's frames: ours are noise to them.
        tb.stack = traceback.StackSummary.from_list(frames)
        text = "".join(tb.format())
        return {"kind": kind, "type": type(exc).__name__, "message": (str(exc) + _hint(exc))[:2000],
                "traceback": text[-8000:], "line": line}

    mv[OFF_BOOT:OFF_BOOT + 4].cast("I")[0] = BOOT_MAGIC
    ring()

    # ---- HELLO: the source; each session is a child forked from here -----
    wait_request(1)
    body_len, kind, _, _ = unpack_from(mm, OFF_REQ)
    raw = mm[OFF_REQ:OFF_REQ + 8 + body_len]
    if kind != REQ_HELLO:
        os._exit(98)
    source = raw[8:8 + body_len].decode("utf-8", "replace")
    first = 1
    # Everything loaded so far (numpy, lab) lives as long as the worker: out of the collector's sight, a
    # child's collections do not write to those objects, so fewer of the parent's pages are copied.
    import gc
    gc.collect()
    gc.freeze()
    while True:
        flush()
        pid = os.fork()
        if pid == 0:
            break
        status = os.waitpid(pid, 0)[1]
        # Renew only on a RENEW the trusted side posted and nobody answered yet; any other exit (a crash,
        # os._exit, the channel closed) is this worker's exit too, so that the trusted side sees it.
        want = req_seq[0]
        if status == 0 and unpack_from(mm, OFF_REQ)[1] == REQ_RENEW and resp_seq[0] != want:
            first = want
            continue
        _exit_like(status)
    _prctl(PR_SET_PDEATHSIG, 9)  # the child dies with the parent
    state[0] = first
    linecache.cache[SUBMISSION_FILE] = (len(source), None, source.splitlines(True), SUBMISSION_FILE)
    module = types.ModuleType("submission")
    module.__file__ = SUBMISSION_FILE
    sys.modules["submission"] = module
    try:
        code = compile(source, SUBMISSION_FILE, "exec")
        exec(code, module.__dict__)
    except BaseException as exc:  # SystemExit and KeyboardInterrupt too
        send_json(RESP_ERROR, describe(exc, "import"))
        os._exit(0)
    names = sorted(k for k, v in vars(module).items() if callable(v) and not k.startswith("_"))
    send_json(RESP_READY, {"functions": names[:200]})

    def missing(name):
        return {"kind": "missing", "type": "", "line": None, "traceback": "", "function": name,
                "message": "the submission defines no function %r" % name}

    def as_answer(name, res):
        """The student's return value as a C-ordered float64 array, or an ERROR object."""
        try:
            if type(res) is ndarray:
                arr = res
            elif res is None:
                raise _BadReturn("None (is a return statement missing?)")
            elif isinstance(res, (int, float, bool, np.integer, np.floating, np.bool_, list, tuple, ndarray)):
                arr = np.asarray(res)
            else:
                raise _BadReturn("a %s" % type(res).__name__)
            # bool counts as 0/1, for yes/no functions (``return a * x > 0``)
            if arr.dtype.kind not in "fiub":
                raise _BadReturn("an array of dtype %s" % arr.dtype)
            if arr.ndim > MAX_NDIM:
                raise _BadReturn("an array with %d dimensions (at most %d allowed)" % (arr.ndim, MAX_NDIM))
            if arr.size > max_values:
                raise _BadReturn("%d numbers (at most %d allowed)" % (arr.size, max_values))
            return np.asarray(arr, dtype=f64, order="C")  # (ascontiguousarray would make 0-d 1-d)
        except _BadReturn as exc:
            return {"kind": "bad_return", "type": "", "line": None, "traceback": "", "function": name,
                    "message": "%s() returned %s, expected float numbers" % (name, exc)}
        except BaseException as exc:
            return {"kind": "bad_return", "type": type(exc).__name__, "line": None, "traceback": "",
                    "function": name, "message": "%s() returned a value that is not an array of numbers: %s"
                    % (name, str(exc)[:500])}

    pack_d = struct.Struct("<d").pack
    pad_dims = [(0,) * (MAX_NDIM - k) for k in range(MAX_NDIM + 1)]

    def call_batch(names, args):
        """RESULTS frame for several functions called with the same arguments, in order (or the
        ERROR frame of the first that fails, naming it): header (count = number of results) |
        per result: ndim u32 and MAX_NDIM dims u32 | pad to 8 | the float64 data one after another."""
        desc = []
        data = []
        total = 0
        get = module.__dict__.get
        for n in names:
            fn = get(n)
            if not callable(fn):
                err = missing(n)
            else:
                try:
                    res = fn(*args)
                    if type(res) is float:  # the common answer of a one-joint law: no array at all
                        desc.append(0)
                        desc.extend(pad_dims[0])
                        data.append(pack_d(res))
                        total += 1
                        continue
                    err = as_answer(n, res)
                except BaseException as exc:
                    err = describe(exc, "exception")
                    err["function"] = n
            if type(err) is dict:
                body = json.dumps(err).encode("utf-8", "replace")
                return pack_header(len(body), RESP_ERROR, 0, 0) + body
            nd = err.ndim
            desc.append(nd)
            desc.extend(err.shape)
            desc.extend(pad_dims[nd])
            data.append(err.tobytes())
            total += err.size
        if total > max_values:
            body = json.dumps({"kind": "bad_return", "type": "", "line": None, "traceback": "",
                               "function": names[-1], "message": "the answers hold more than %d numbers in all"
                               % max_values}).encode()
            return pack_header(len(body), RESP_ERROR, 0, 0) + body
        head = struct.pack("<%dI" % len(desc), *desc)
        if len(head) & 7:
            head += b"\0" * (8 - (len(head) & 7))  # (the header is 8 bytes: the data starts 8-aligned)
        payload = head + b"".join(data)
        return pack_header(len(payload), RESP_RESULTS, len(names), 0) + payload

    # ---- CALL loop ------------------------------------------------------
    layouts = {}
    result1 = struct.Struct("<IBBHII")  # header + one dim + pad: the common 1-D answer
    u32 = struct.Struct("<I").unpack_from
    stdout_flush = sys.stdout.flush
    stderr_flush = sys.stderr.flush
    while True:
        want = (state[0] + 1) & 0xFFFFFFFF
        if req_seq[0] != want:
            wait_request(want)
        state[0] = want
        if cpu_hint[0] != state[1]:
            follow_cpu()
        body_len, kind, nargs, name_len = unpack_from(mm, OFF_REQ)
        if kind != REQ_CALL:
            flush()
            os._exit(0 if kind == REQ_RENEW else 98)  # RENEW: the parent forks the next session
        layout = layouts.get(u32(mm, OFF_REQ + 8)[0])
        if layout is None:
            if len(layouts) > 1024:
                layouts.clear()
            raw = mm[OFF_REQ:OFF_REQ + 8 + body_len]
            layout = layouts[u32(raw, 8)[0]] = _layout(raw, name_len, nargs)
        name, names, off, count, build = layout
        # One copy out of the shared memory; every argument is a view of it,
        # a fresh writable float64 array.
        args = build(frombuffer(mm, f64, count, OFF_REQ + off).copy())
        if names is not None:  # a batch: several functions, the same arguments, one answer
            send(call_batch(names, args))
            continue
        fn = module.__dict__.get(name)
        if not callable(fn):
            send_json(RESP_ERROR, missing(name))
            continue
        try:
            res = fn(*args)
        except BaseException as exc:
            send_json(RESP_ERROR, describe(exc, "exception"))
            continue
        if type(res) is ndarray and res.dtype is F64 and res.ndim == 1 and res.size <= max_values:
            # fast path: a float64 vector
            frame = result1.pack(8 + 8 * res.size, RESP_RESULT, 1, 0, res.size, 0) + res.tobytes()
            try:
                stdout_flush()
                stderr_flush()
            except Exception:
                pass
            mv[off_resp:off_resp + len(frame)] = frame
            wcpu[0] = getcpu() + 1
            resp_seq[0] = state[0]
            ring()
            continue
        arr = as_answer(name, res)
        if type(arr) is dict:
            send_json(RESP_ERROR, arr)
            continue
        nd = arr.ndim
        head = struct.pack("<%dI" % nd, *arr.shape)
        pad = b"\0" * (((8 + 4 * nd + 7) & ~7) - 8 - 4 * nd)
        payload = head + pad + arr.tobytes()
        send(pack_header(len(payload), RESP_RESULT, nd, 0) + payload)


def _exit_like(status):
    """Exit as a child with wait status ``status`` did (the same signal, or the same exit code)."""
    if os.WIFSIGNALED(status):
        import signal
        sig = os.WTERMSIG(status)
        try:
            signal.signal(sig, signal.SIG_DFL)
        except (OSError, ValueError):
            pass  # SIGKILL and SIGSTOP keep their action anyway
        os.kill(os.getpid(), sig)
    os._exit(os.WEXITSTATUS(status) if os.WIFEXITED(status) else 1)


def _layout(raw, name_len, nargs):
    """Decode a CALL frame's argument descriptors (new layout id): returns
    (name, the names of a batch or None, data offset, number of floats, function building the
    arguments). A batch is a name of several comma-separated functions, called with the same
    arguments."""
    p = 12  # header + layout id
    name = raw[p:p + name_len].decode()
    ndims = raw[p + name_len:p + name_len + nargs]
    total_dims = sum(ndims)
    dims = struct.unpack_from("<%dI" % total_dims, raw, p + name_len + nargs)
    off = (p + name_len + nargs + 4 * total_dims + 7) & ~7
    exprs, k, o = [], 0, 0
    for nd in ndims:
        shape = tuple(int(d) for d in dims[k:k + nd])
        k += nd
        size = 1
        for d in shape:
            size *= d
        if nd == 0:
            exprs.append("float(d[%d])" % o)
        elif nd == 1:
            exprs.append("d[%d:%d]" % (o, o + size))
        else:
            exprs.append("d[%d:%d].reshape(%r)" % (o, o + size, shape))
        o += size
    # Generated from integers of the trusted side's frame: one call slices all.
    build = eval("lambda d: (%s)" % "".join(e + ", " for e in exprs), {"float": float})
    return name, (name.split(",") if "," in name else None), off, o, build


if __name__ == "__main__":
    main()
