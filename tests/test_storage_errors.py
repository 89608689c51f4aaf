"""A data folder or database that cannot be written: one line naming the path and the cause, a non-zero
exit at start, and a 503 health answer while a running server's disk is full.

Read-only folders and small full disks are made with bubblewrap (a read-only bind, a size-capped
tmpfs) around a real ``python -m app`` process: the test runs as root, which ignores file modes,
so chmod alone could not make a folder read-only.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from test_api_support import ROOT, clean_env, free_port, stop_process, wait_for_server

BWRAP = shutil.which("bwrap")
needs_bwrap = pytest.mark.skipif(BWRAP is None and os.environ.get("CI") != "true",
                                 reason="bubblewrap makes the read-only and full file systems")
# The whole file system as it is; the server dies with bwrap (stop_process signals bwrap, not the server).
BWRAP_ROOT = [BWRAP or "bwrap", "--die-with-parent", "--dev-bind", "/", "/"]


def _env(data: Path, **extra: str) -> dict[str, str]:
    return clean_env(LAB_DATA_DIR=str(data), LAB_DATABASE_URL=f"sqlite:///{data}/lab.db", LAB_WORKERS="1", **extra)


def _serve(prefix: list[str], data: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*prefix, sys.executable, "-m", "app", "--port", str(free_port())], cwd=ROOT,
                          env=_env(data), capture_output=True, text=True, timeout=timeout)


def _one_line(r: subprocess.CompletedProcess) -> str:
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert r.returncode == 3, (r.returncode, r.stderr[-2000:])
    assert len(lines) == 1, r.stderr[-2000:]
    return lines[0]


def test_a_data_folder_that_cannot_be_made_is_named_with_the_cause(tmp_path):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("a file where the data folder should go")
    line = _one_line(_serve([], blocker / "data"))
    assert line.startswith("cannot start: ") and str(blocker / "data") in line
    assert "a part of the path is a file" in line


@needs_bwrap
def test_a_read_only_data_folder_is_named_with_the_cause(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    line = _one_line(_serve([*BWRAP_ROOT, "--ro-bind", str(data), str(data), "--"], data))
    assert str(data) in line and "read-only" in line, line


@needs_bwrap
def test_a_full_disk_at_start_is_named_with_the_cause(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    # 512 KiB: the database fits, but below the 1 MiB of free space a working server needs
    line = _one_line(_serve([*BWRAP_ROOT, "--size", str(512 << 10), "--tmpfs", str(data), "--"], data))
    assert str(data) in line and "full" in line, line


@needs_bwrap
def test_health_answers_503_while_the_disk_is_full_and_recovers(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    port = free_port()
    r_info, w_info = os.pipe()
    cmd = [*BWRAP_ROOT, "--size", str(24 << 20), "--tmpfs", str(data), "--info-fd", str(w_info),
           "--", sys.executable, "-m", "app", "--port", str(port)]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=_env(data), pass_fds=(w_info,), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    os.close(w_info)
    try:
        with os.fdopen(r_info) as f:
            child = json.loads(f.read())["child-pid"]
        inside = Path(f"/proc/{child}/root") / str(data).lstrip("/")  # the server's view of its tmpfs
        url = f"http://127.0.0.1:{port}/api/health"
        wait_for_server(proc, f"http://127.0.0.1:{port}")
        r = httpx.get(url, timeout=30)
        assert r.status_code == 200 and r.json()["database"]["writable"] is True, r.text

        filler = inside / "filler"
        with open(filler, "wb") as f:  # fill the server's disk to the last block
            block = b"\0" * (1 << 20)
            try:
                while True:
                    f.write(block)
                    f.flush()
            except OSError:
                pass
        r = httpx.get(url, timeout=30)
        assert r.status_code == 503, r.text
        body = r.json()
        assert body["status"] == "degraded" and body["database"]["writable"] is False
        assert str(data) in body["database"]["reason"] and "full" in body["database"]["reason"], body

        filler.unlink()
        r = httpx.get(url, timeout=30)
        assert r.status_code == 200 and r.json()["database"]["writable"] is True, r.text
    finally:
        stop_process(proc)


def test_the_data_folder_and_database_are_private(tmp_path):
    """Other local users must not read submissions: a data folder the server makes is 0700, lab.db and its
    WAL 0600 (an existing folder is left as the operator made it: it might be /tmp)."""
    import stat

    from test_api_support import client_for, settings_for

    data = tmp_path / "data"  # made by the server
    with client_for(settings_for(data)) as client:
        assert client.get("/api/health").json()["database"]["writable"] is True  # a write: the WAL exists
        modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in data.iterdir()}
    assert stat.S_IMODE(data.stat().st_mode) == 0o700
    assert modes["lab.db"] == 0o600 and modes["instructor_token"] == 0o600, modes
    assert all(m & 0o077 == 0 for name, m in modes.items() if name.startswith("lab.db")), modes
