"""Starting a confined worker process: detection, uids, rlimits, bubblewrap.

Two confinement levels, detected at run time (strongest first):

``"bubblewrap"``
    ``bwrap`` puts the worker in its own mount, pid, network, IPC, UTS and
    cgroup namespaces. Its file system holds only read-only binds of /usr,
    the Python prefix(es) and the site-packages directory holding numpy (with
    an empty directory over an installed ``app`` package there), the worker
    script, and the student package ``app/arms`` as ``lab``: never the rest of
    ``app/`` (grader, references, the exercises' plants), the repository root
    (solutions/, the database) or exercises/, plus an empty size-capped tmpfs as working
    directory and another as /tmp. No network device but loopback in its own
    namespace, so no host or outside address is reachable. bwrap kills the
    worker when it or its parent dies; killing bwrap tears down the pid
    namespace and every process in it.
``"rlimits"``
    No namespaces: a separate process in a new session with a clean
    environment, an empty private working directory, the rlimits below, and
    (when the server runs as root) its own unprivileged uid. It can still read
    world-readable files of the host and see other processes. Development
    fallback only.

At both levels: rlimits (AS, CPU, NPROC, NOFILE, FSIZE, CORE=0) are set
before the worker starts; when the server runs as root each worker gets its
own uid from a range (lock files keep two workers, even of different server
processes, from sharing one, so one student's fork bomb cannot use up another
worker's RLIMIT_NPROC); inherited descriptors are closed except the channel;
the seccomp filter of :mod:`app.sandbox.seccomp` is installed when libseccomp
is available.
"""

from __future__ import annotations

import fcntl
import functools
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.sandbox.errors import SandboxError
from app.sandbox.limits import Limits
from app.sandbox.seccomp import SeccompFilter, seccomp_filter
from app.settings import SandboxSettings

__all__ = ["BUBBLEWRAP", "RLIMITS", "LEVELS", "Host", "host", "blocked_paths", "UidLease", "acquire_uid",
           "Spawned", "spawn", "sweep_uid", "UID_BASE", "UID_COUNT"]

BUBBLEWRAP = "bubblewrap"
RLIMITS = "rlimits"
#: Confinement levels, weakest first.
LEVELS = (RLIMITS, BUBBLEWRAP)

#: Worker uids when the server runs as root: [UID_BASE, UID_BASE + UID_COUNT).
#: Far above login users and the usual subordinate-uid ranges of containers.
def _uid_range() -> tuple[int, int]:
    # Read once at import; an invalid LAB_SANDBOX_UID_* is reported by the CLI and the server's own
    # validation of the settings (one line naming the variable), not as an import-time traceback here.
    try:
        s = SandboxSettings()
        return s.sandbox_uid_base, s.sandbox_uid_count
    except ValueError:
        f = SandboxSettings.model_fields
        return f["sandbox_uid_base"].default, f["sandbox_uid_count"].default


UID_BASE, UID_COUNT = _uid_range()

#: Longest time a uid sweep keeps killing and waiting for the uid's processes to exit [s].
SWEEP_TIMEOUT_S = 5.0

#: Where the student package is mounted inside bubblewrap (the directory put on sys.path).
SANDBOX_LIB = "/sandbox/lib"
#: The worker script, bound alone (the rest of app/sandbox is not mounted).
SANDBOX_WORKER = "/sandbox/worker.py"
#: The one project package student code can import: app/arms, mounted as ``lab`` in SANDBOX_LIB.
STUDENT_PACKAGE = "lab"
SANDBOX_WORK = "/sandbox/work"

_CLEAN_ENV = {
    "PATH": "/usr/bin:/bin",
    "LANG": "C.UTF-8",
    "LC_ALL": "C.UTF-8",
    # one BLAS/OpenMP thread: a controller needs none and threads count against NPROC
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    # `lab` builds pydantic models: no plugin search through every installed package's metadata (10 ms of
    # each worker's start) and no third-party plugin code in a student's process
    "PYDANTIC_DISABLE_PLUGINS": "__all__",
}


@dataclass(frozen=True)
class Host:
    """What this machine offers, found once per server process."""

    root: bool
    bwrap: str | None
    bwrap_version: str
    prlimit: str | None
    python: str
    #: host directories bound read-only at the same path (interpreter prefixes, site dirs)
    ro_dirs: tuple[str, ...]
    #: directories to put on the worker's sys.path (site-packages with numpy, pydantic)
    site_dirs: tuple[str, ...]
    app_dir: str
    #: app/arms: mounted as the package ``lab``, the only project code a submission can import
    student_lib: str
    #: app/sandbox/_worker.py
    worker_script: str
    seccomp: SeccompFilter | None = field(repr=False)


def _package_site_dir(module_name: str) -> str | None:
    try:
        mod = __import__(module_name)
    except ImportError:
        return None
    f = getattr(mod, "__file__", None)
    if not f:
        return None
    p = Path(f).resolve().parent
    return str(p.parent) if p.name == module_name else str(p)


def _covered(path: str, dirs: list[str]) -> bool:
    return any(path == d or path.startswith(d.rstrip("/") + "/") for d in dirs)


@functools.lru_cache(maxsize=1)
def host() -> Host:
    """Inspect the machine: root or not, bwrap, the interpreter and its packages."""
    bwrap = shutil.which("bwrap")
    version = ""
    if bwrap:
        try:
            version = subprocess.run([bwrap, "--version"], capture_output=True, text=True,
                                     timeout=5).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            bwrap = None
    python = os.path.realpath(sys.executable)
    ro: list[str] = []
    for p in (sys.base_prefix, sys.prefix, sys.exec_prefix):
        rp = os.path.realpath(p)
        if rp not in ro and not _covered(rp, ["/usr"]):
            ro.append(rp)
    if not _covered(python, ro + ["/usr"]):
        ro.append(os.path.dirname(python))
    sites: list[str] = []
    for name in ("numpy", "pydantic", "pydantic_core", "typing_extensions", "annotated_types"):
        d = _package_site_dir(name)
        if d and d not in sites:
            sites.append(d)
            if not _covered(d, ro + ["/usr"]):
                ro.append(d)
    import app
    app_dir = str(Path(app.__file__).resolve().parent)
    return Host(root=os.geteuid() == 0, bwrap=bwrap, bwrap_version=version,
                prlimit=shutil.which("prlimit"), python=python, ro_dirs=tuple(ro),
                site_dirs=tuple(sites), app_dir=app_dir, student_lib=str(Path(app_dir) / "arms"),
                worker_script=str(Path(app_dir) / "sandbox" / "_worker.py"), seccomp=seccomp_filter())


def blocked_paths(level: str) -> list[str]:
    """Host paths an unprivileged sandbox uid would need but cannot read, each with the reason.

    Only matters when the server runs as root (workers drop to their own uid).
    Under bubblewrap the bound directories themselves must be readable by
    others (their parents are recreated inside the sandbox); at the rlimits
    level the worker sees the host's tree, so every parent must be
    traversable too (a pyenv under /root, mode 0700, is not).
    """
    h = host()
    if not h.root:
        return []
    out: list[str] = []
    if level == BUBBLEWRAP:
        check = [(d, False) for d in h.ro_dirs]
    else:
        check = [(p, True) for p in (h.python, *h.site_dirs, h.student_lib, h.worker_script)]
    seen: set[str] = set()
    for path, with_parents in check:
        chain = [path] + ([str(x) for x in Path(path).parents] if with_parents else [])
        for d in chain:
            if d in seen:
                continue
            seen.add(d)
            try:
                st = os.stat(d)
            except OSError as e:
                out.append(f"{d} ({e.strerror})")
                continue
            # the path itself: read + enter/run (0o005); a parent on the way: enter (0o001)
            need = 0o005 if d == path else 0o001
            if st.st_mode & need != need:
                what = "read" if d == path else "enter"
                out.append(f"{d} (mode {st.st_mode & 0o777:04o}: other users cannot {what} it)")
    return out


# ---------------------------------------------------------------------------
# uids
# ---------------------------------------------------------------------------
@dataclass
class UidLease:
    """One worker uid held through an exclusive lock on its lock file."""

    uid: int
    fd: int

    def release(self) -> None:
        if self.fd >= 0:
            sweep_uid(self.uid)
            os.close(self.fd)  # drops the flock
            self.fd = -1


def _lock_dir() -> str:
    for base in ("/run", tempfile.gettempdir()):
        d = os.path.join(base, f"nclab-sandbox-uids-{os.geteuid()}")
        try:
            os.makedirs(d, mode=0o700, exist_ok=True)
            st = os.stat(d)
            if st.st_uid == os.geteuid() and not st.st_mode & 0o077:
                return d
        except OSError:
            continue
    raise SandboxError("no private directory for the sandbox uid lock files")


_uid_lock = threading.Lock()
_uid_next = 0


def acquire_uid() -> UidLease:
    """Reserve a worker uid no other live worker (of any server process) uses."""
    global _uid_next
    d = _lock_dir()
    with _uid_lock:
        start = _uid_next
        _uid_next = (_uid_next + 1) % UID_COUNT
    for i in range(UID_COUNT):
        uid = UID_BASE + (start + i) % UID_COUNT
        fd = os.open(os.path.join(d, str(uid)), os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        sweep_uid(uid)  # leftovers of a server that crashed
        return UidLease(uid, fd)
    raise SandboxError(f"all {UID_COUNT} sandbox uids are in use")


def _uid_processes(uid: int) -> list[int]:
    out = []
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/status") as f:
                    for line in f:
                        if line.startswith("Uid:"):
                            if uid in map(int, line.split()[1:]):
                                out.append(int(name))
                            break
            except (OSError, ValueError):
                pass
    return out


def sweep_uid(uid: int) -> None:
    """SIGKILL every process owned by ``uid`` (root only).

    A helper running as ``uid`` calls ``kill(-1, SIGKILL)``, which the kernel
    delivers to every process of that uid but the helper, atomically with
    respect to fork, so even an escaped fork bomb cannot outrun it. Skipped
    when /proc shows no such process (the usual case: bubblewrap's pid
    namespace has already taken them all down).
    """
    if os.geteuid() != 0 or not (UID_BASE <= uid < UID_BASE + UID_COUNT):
        return  # never signal anything but a dedicated sandbox uid
    kill = shutil.which("kill", path="/usr/bin:/bin")
    if kill:
        cmd = [kill, "-s", "KILL", "--", "-1"]
    else:
        cmd = [host().python, "-I", "-S", "-c", "import os\ntry:\n os.kill(-1, 9)\nexcept OSError:\n pass"]
    # Killed processes still need CPU time to exit (a fork bomb pinned to one
    # busy CPU takes a while), and until they are gone they count against the
    # uid's RLIMIT_NPROC: keep killing and looking for a bounded time.
    end = time.monotonic() + SWEEP_TIMEOUT_S
    last_kill = -1.0
    while _uid_processes(uid):
        now = time.monotonic()
        if now > end:
            return
        if now - last_kill > 0.05:
            last_kill = now
            try:
                subprocess.run(cmd, user=uid, group=uid, extra_groups=[], env=_CLEAN_ENV, cwd="/",
                               close_fds=True, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL, timeout=10)
            except (OSError, subprocess.SubprocessError):
                pass
        time.sleep(0.005)


def _user_process_count() -> int:
    uid = os.getuid()
    n = 0
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                if os.stat(f"/proc/{name}").st_uid == uid:
                    n += 1
            except OSError:
                pass
    return n


# ---------------------------------------------------------------------------
# rlimits
# ---------------------------------------------------------------------------
def _rlimits(limits: Limits, dedicated_uid: bool) -> dict[int, tuple[int, int]]:
    nproc = limits.max_processes
    if not dedicated_uid:
        # RLIMIT_NPROC counts every process of the uid: without a dedicated
        # uid, allow the user's current processes plus the worker's budget.
        nproc += _user_process_count()
    fsize = limits.disk_mb << 20
    return {
        resource.RLIMIT_AS: (limits.memory_mb << 20, limits.memory_mb << 20),
        # soft: SIGXCPU (reported as a timeout); hard one second later: SIGKILL
        resource.RLIMIT_CPU: (limits.cpu_s, limits.cpu_s + 1),
        resource.RLIMIT_NPROC: (nproc, nproc),
        resource.RLIMIT_NOFILE: (limits.max_open_files, limits.max_open_files),
        resource.RLIMIT_FSIZE: (fsize, fsize),
        resource.RLIMIT_CORE: (0, 0),
    }


_PRLIMIT_NAMES = {resource.RLIMIT_AS: "as", resource.RLIMIT_CPU: "cpu", resource.RLIMIT_NPROC: "nproc",
                  resource.RLIMIT_NOFILE: "nofile", resource.RLIMIT_FSIZE: "fsize",
                  resource.RLIMIT_CORE: "core"}


def _with_rlimits(cmd: list[str], rl: dict[int, tuple[int, int]]) -> tuple[list[str], Any]:
    """Prefix ``cmd`` with util-linux ``prlimit`` (async-signal-safe: no Python
    runs between fork and exec), or fall back to a ``preexec_fn``."""
    h = host()
    if h.prlimit:
        opts = [f"--{_PRLIMIT_NAMES[k]}={s}:{hd}" for k, (s, hd) in rl.items()]
        return [h.prlimit, *opts, "--", *cmd], None

    def preexec() -> None:  # pragma: no cover - only without util-linux
        for k, v in rl.items():
            resource.setrlimit(k, v)
    return cmd, preexec


# ---------------------------------------------------------------------------
# spawning
# ---------------------------------------------------------------------------
@dataclass
class Spawned:
    """A started worker: the outer process and what to clean up after it."""

    proc: subprocess.Popen
    level: str
    lease: UidLease | None
    host_dir: str | None  # rlimits level: the private directory on the host

    def kill(self) -> None:
        """SIGKILL the worker's process group, reap it, sweep its uid, remove its files."""
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        try:
            self.proc.kill()
        except OSError:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:  # pragma: no cover - a kernel problem
            pass
        if self.lease is not None:
            self.lease.release()
            self.lease = None
        if self.host_dir is not None:
            shutil.rmtree(self.host_dir, ignore_errors=True)
            self.host_dir = None


def _bwrap_args(h: Host, limits: Limits) -> list[str]:
    size = str(limits.disk_mb << 20)
    a: list[str] = []
    if h.root:
        # Root needs no user namespace; the worker drops to its own uid itself,
        # for which bwrap leaves it CAP_SETUID/CAP_SETGID and nothing else.
        a += ["--unshare-ipc", "--unshare-pid", "--unshare-net", "--unshare-uts", "--unshare-cgroup-try",
              "--cap-add", "CAP_SETUID", "--cap-add", "CAP_SETGID"]
    else:
        a += ["--unshare-user", "--unshare-ipc", "--unshare-pid", "--unshare-net", "--unshare-uts",
              "--unshare-cgroup-try", "--disable-userns"]
    a += ["--die-with-parent", "--new-session", "--clearenv"]
    for k, v in _CLEAN_ENV.items():
        a += ["--setenv", k, v]
    a += ["--setenv", "HOME", SANDBOX_WORK, "--setenv", "TMPDIR", "/tmp"]
    a += ["--ro-bind", "/usr", "/usr"]
    for name in ("bin", "sbin", "lib", "lib32", "lib64", "libx32"):
        p = "/" + name
        if os.path.islink(p):
            a += ["--symlink", os.readlink(p), p]
        elif os.path.isdir(p):
            a += ["--ro-bind", p, p]
    a += ["--proc", "/proc", "--dev", "/dev"]
    # bwrap applies its operations in order and a later mount hides what is below it: the empty /tmp
    # comes before the interpreter's binds, which may well live under /tmp (a venv made there).
    a += ["--size", size, "--perms", "1777", "--tmpfs", "/tmp"]
    made: set[str] = {"/", "/usr", "/proc", "/dev", "/tmp"}

    def parents(dest: str) -> None:
        # bwrap would create missing parents with mode 0700 when run as root,
        # which the unprivileged worker could not traverse.
        for parent in reversed(Path(dest).parents):
            s = str(parent)
            if s not in made:
                made.add(s)
                a.extend(["--perms", "0755", "--dir", s])

    for d in h.ro_dirs:
        parents(d)
        a += ["--ro-bind", d, d]
        made.add(d)
    for d in h.site_dirs:
        # A non-editable install puts the whole app package (grader, references) into site-packages:
        # cover it with an empty, read-only directory.
        if os.path.isdir(os.path.join(d, "app")):
            a += ["--perms", "0555", "--tmpfs", os.path.join(d, "app"), "--remount-ro", os.path.join(d, "app")]
    # Of the project only the student package and the worker script: no grader, references, exercise
    # plants or solutions exist in the sandbox's file system, so no import or open() can reach them.
    parents(f"{SANDBOX_LIB}/{STUDENT_PACKAGE}")
    a += ["--ro-bind", h.student_lib, f"{SANDBOX_LIB}/{STUDENT_PACKAGE}"]
    a += ["--ro-bind", h.worker_script, SANDBOX_WORKER]
    parents(SANDBOX_WORK)
    a += ["--size", size, "--perms", "1777", "--tmpfs", SANDBOX_WORK, "--chdir", SANDBOX_WORK]
    return a


def spawn(level: str, limits: Limits, *, channel: dict[str, int], out_w: int,
          options: dict[str, str]) -> Spawned:
    """Start a worker at ``level``.

    ``channel`` maps worker options to the descriptors it inherits (shared
    memory, doorbells), ``out_w`` becomes its stdout and stderr, ``options``
    are passed on its command line. The caller closes its copies afterwards.
    """
    h = host()
    if level == BUBBLEWRAP and not h.bwrap:
        raise SandboxError("bubblewrap confinement requested but bwrap is not installed "
                           "(Debian: apt-get install bubblewrap)")
    lease = acquire_uid() if h.root else None
    host_dir = None
    close_after: list[int] = []
    try:
        worker_opts = ["--max-values", str(limits.max_result_values)]
        pass_fds = []
        for k, fd in channel.items():
            worker_opts += [f"--{k}", str(fd)]
            pass_fds.append(fd)
        for k, v in options.items():
            worker_opts += [f"--{k}", v]
        if h.seccomp is not None:
            sr, sw = os.pipe()
            os.write(sw, h.seccomp.program)  # a few KiB: fits the pipe buffer
            os.close(sw)
            close_after.append(sr)
            pass_fds.append(sr)
            worker_opts += ["--seccomp", str(sr)]
        popen: dict[str, Any] = dict(stdin=subprocess.DEVNULL, stdout=out_w, stderr=out_w,
                                     close_fds=True, start_new_session=True, env=dict(_CLEAN_ENV))
        if level == BUBBLEWRAP:
            if lease is not None:
                worker_opts += ["--uid", str(lease.uid), "--gid", str(lease.uid)]
            for d in h.site_dirs:
                worker_opts += ["--path", d]
            worker_opts += ["--path", SANDBOX_LIB, "--workdir", SANDBOX_WORK]
            worker_argv = [h.python, "-I", "-S", "-B", SANDBOX_WORKER, *worker_opts]
            args = _bwrap_args(h, limits)
            ar, aw = os.pipe()
            data = b"".join(x.encode() + b"\0" for x in args)
            if len(data) > 60000:
                raise SandboxError("bwrap argument list too long")
            os.write(aw, data)
            os.close(aw)
            close_after.append(ar)
            pass_fds.append(ar)
            # The bind list travels on a descriptor (--args), which keeps it
            # out of the sandbox's /proc/1/cmdline.
            cmd = [h.bwrap, "--args", str(ar), "--", *worker_argv]
            popen["cwd"] = "/"
        elif level == RLIMITS:
            host_dir = tempfile.mkdtemp(prefix="nclab-sandbox-")
            os.chmod(host_dir, 0o711)
            work = os.path.join(host_dir, "work")
            lib = os.path.join(host_dir, "lib")
            os.mkdir(work, 0o700)
            os.mkdir(lib, 0o755)
            # sys.path gets a directory holding only a link to app/, not the repo root
            os.symlink(h.student_lib, os.path.join(lib, STUDENT_PACKAGE))
            if lease is not None:
                os.chown(work, lease.uid, lease.uid)
                popen.update(user=lease.uid, group=lease.uid, extra_groups=[])
            env = dict(_CLEAN_ENV, HOME=work, TMPDIR=work)
            popen["env"] = env
            for d in h.site_dirs:
                worker_opts += ["--path", d]
            worker_opts += ["--path", lib, "--workdir", work]
            cmd = [h.python, "-I", "-S", "-B", h.worker_script, *worker_opts]
            popen["cwd"] = work
        else:
            raise SandboxError(f"unknown confinement level {level!r}; allowed: {', '.join(LEVELS)}")
        cmd, preexec = _with_rlimits(cmd, _rlimits(limits, dedicated_uid=lease is not None))
        if preexec is not None:
            popen["preexec_fn"] = preexec
        try:
            proc = subprocess.Popen(cmd, pass_fds=pass_fds, **popen)
        except OSError as e:
            raise SandboxError(f"could not start the sandbox worker: {e}") from e
    except BaseException:
        if lease is not None:
            lease.release()
        if host_dir is not None:
            shutil.rmtree(host_dir, ignore_errors=True)
        raise
    finally:
        for fd in close_after:
            os.close(fd)
    return Spawned(proc, level, lease, host_dir)
