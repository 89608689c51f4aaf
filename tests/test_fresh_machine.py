"""A fresh machine: the sandbox works wherever Python lives, and grading fails closed when it cannot.

The environments are real: a new virtual environment under /tmp (and one inside a directory of mode
0700) holding its own copy of the installed packages (hard links where the file system allows), whose
interpreter then grades a correct answer through ``python -m app grade``. Under bubblewrap a bind below
/tmp used to be hidden by the sandbox's own empty /tmp (the worker failed with "No module named 'numpy'").
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy
import pytest

import app.sandbox.confinement as confinement
import app.sandbox.runner as sandbox_runner
from app.grading import GradingUnavailable, grade, grading_availability
from app.sandbox import availability
from test_api_support import ROOT, clean_env, client_for, path_without_bwrap, settings_for

EX = "exercise_10_10"
SOLUTION = (ROOT / "solutions" / f"{EX}.py").read_text()
ROOT_USER = os.geteuid() == 0


def _copy_tree(src: Path, dst: Path) -> None:
    """Hard links when src and dst share a file system (instant), else copies."""
    def link_or_copy(a: str, b: str) -> None:
        try:
            os.link(a, b)
        except OSError:
            shutil.copy2(a, b)
    shutil.copytree(src, dst, symlinks=True, copy_function=link_or_copy, dirs_exist_ok=True)


def make_venv(where: Path) -> Path:
    """A virtual environment at ``where`` with its own copy of this environment's site-packages."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(where)], check=True, timeout=120)
    py = where / "bin" / "python"
    new_site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                   capture_output=True, text=True, check=True).stdout.strip())
    site = Path(numpy.__file__).resolve().parents[1]  # the site-packages that holds numpy (and the app)
    _copy_tree(site, new_site)
    if sysconfig.get_paths()["platlib"] != sysconfig.get_paths()["purelib"]:
        _copy_tree(Path(sysconfig.get_paths()["platlib"]), new_site)
    return py


def _run(py: Path, *args: str, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(py), *args], cwd=ROOT, env=clean_env(**env), capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def venvs(tmp_path_factory):
    base = tmp_path_factory.mktemp("fresh")
    assert str(base).startswith(("/tmp/", os.environ.get("TMPDIR", "/tmp"))), base
    plain = make_venv(base / "venv")
    private = base / "private"
    private.mkdir(mode=0o700)
    os.chmod(private, 0o700)
    hidden = make_venv(private / "venv")
    yield {"tmp": plain, "private": hidden, "private_dir": private}


@pytest.mark.parametrize("which", ["tmp", "private"])
def test_a_venv_under_tmp_grades_a_correct_answer_in_full(venvs, which):
    py = venvs[which]
    # the sandbox in that interpreter binds the new venv's own site-packages: the case that used to break
    r = _run(py, "-c", "import json; from app.sandbox.confinement import host; h = host(); "
                       "print(json.dumps([h.site_dirs, h.ro_dirs]))")
    assert r.returncode == 0, r.stderr
    site_dirs, ro_dirs = json.loads(r.stdout)
    venv_dir = str(py.parent.parent)
    assert site_dirs[0].startswith(venv_dir), (site_dirs, venv_dir)
    assert any(d == venv_dir or d.startswith(venv_dir + "/") for d in ro_dirs), ro_dirs

    r = _run(py, "-m", "app", "grade", EX, str(ROOT / "solutions" / f"{EX}.py"), "--format", "gradescope",
             LAB_SANDBOX_LEVEL="bubblewrap")
    assert r.returncode == 0, r.stderr[-3000:]
    result = json.loads(r.stdout)
    assert result["score"] == 12.0 and all(t["status"] == "passed" for t in result["tests"]), result


@pytest.mark.skipif(not ROOT_USER, reason="the rlimits level's uid drop, and so its unreadable paths, need root")
def test_rlimits_level_names_the_directory_the_sandbox_uid_cannot_enter(venvs):
    py = venvs["private"]
    r = _run(py, "-c", "import json; from app.sandbox import availability; print(json.dumps(availability().as_dict()))",
             LAB_SANDBOX_LEVEL="rlimits")
    assert r.returncode == 0, r.stderr
    a = json.loads(r.stdout)
    assert a["available"] is False and a["level"] is None and a["required"] == "rlimits"
    assert str(venvs["private_dir"]) in a["reason"] and "0700" in a["reason"], a["reason"]


# -- no namespace sandbox: nothing graded, nothing recorded, and everyone is told why ---------------------

@pytest.fixture
def no_bwrap(monkeypatch, tmp_path):
    """bubblewrap not on PATH for this process (the machine-wide caches are reset before and after)."""
    bindir = path_without_bwrap(tmp_path / "bin")
    monkeypatch.setenv("PATH", bindir)
    monkeypatch.delenv("LAB_SANDBOX_LEVEL", raising=False)

    def reset():
        confinement.host.cache_clear()
        sandbox_runner._probes.clear()
    reset()
    yield bindir
    monkeypatch.undo()
    reset()


def test_without_bubblewrap_grading_is_unavailable_and_says_why(no_bwrap):
    a = availability()
    assert a.available is False and a.level is None and a.setting == "bubblewrap"
    assert "bwrap is not on PATH" in a.reason and "LAB_SANDBOX_LEVEL=auto" in a.reason
    with pytest.raises(GradingUnavailable, match="bwrap is not on PATH"):
        grade(EX, SOLUTION)


def test_without_bubblewrap_the_api_answers_503_and_records_nothing(no_bwrap, tmp_path):
    with client_for(settings_for(tmp_path)) as client:
        health = client.get("/api/health")
        assert health.status_code == 200  # the server is alive and the database works ...
        body = health.json()
        assert body["status"] == "degraded" and body["database"]["writable"] is True
        assert body["grading"]["available"] is False and "bwrap" in body["grading"]["reason"]  # ... it cannot grade

        token = Path(client.app.state.course.instructor_token_file).read_text().strip()
        inst = {"Authorization": f"Bearer {token}"}
        r = client.post("/api/instructor/roster", content="student_id,name,email\ns1,Ada Lovelace,a@x.org\n",
                        headers={**inst, "content-type": "text/csv"})
        code = r.json()["students"][0]["code"]
        login = client.post("/api/auth/login", json={"student_id": "s1", "code": code}).json()
        r = client.post("/api/instructor/assignments", headers=inst, json={
            "id": "hw1", "title": "HW 1", "exercises": [EX], "due_at": "2099-01-01T00:00:00Z", "submission_limit": 1})
        assert r.status_code == 201, r.text
        csrf = {"X-CSRF-Token": login["csrf_token"]}
        for _ in range(3):  # a limit of one submission: a counted attempt would turn the next into a 409
            r = client.post(f"/api/exercises/{EX}/submissions", json={"source": SOLUTION}, headers=csrf)
            assert r.status_code == 503, r.text
            assert "grading is unavailable" in r.json()["message"] and "bwrap" in r.json()["message"]
        r = client.post(f"/api/exercises/{EX}/run", json={"source": SOLUTION}, headers=csrf)
        assert r.status_code == 503 and "bwrap" in r.json()["message"], r.text
        assert client.get(f"/api/exercises/{EX}/submissions").json() == []
        assert client.get("/api/instructor/students/s1/submissions", headers=inst).json() == []
        import io
        import zipfile
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as z:
            z.writestr(f"s1/{EX}.py", SOLUTION)
        r = client.post("/api/instructor/batches", headers=inst, files={"file": ("class.zip", buf.getvalue())})
        assert r.status_code == 503 and "bwrap" in r.json()["message"], r.text


def test_without_bubblewrap_the_grade_command_prints_one_line_and_no_score(tmp_path):
    bindir = tmp_path / "bin"
    bindir.mkdir()
    r = subprocess.run([sys.executable, "-m", "app", "grade", EX, str(ROOT / "solutions" / f"{EX}.py")],
                       cwd=ROOT, env=clean_env(PATH=str(bindir)), capture_output=True, text=True, timeout=120)
    assert r.returncode == 3, (r.returncode, r.stdout, r.stderr)
    assert r.stdout == ""  # no report, no score
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("not graded: ") and "bwrap" in lines[0], r.stderr


def test_auto_opts_in_to_the_weaker_level_and_health_says_which(no_bwrap, monkeypatch):
    monkeypatch.setenv("LAB_SANDBOX_LEVEL", "auto")
    a = availability()
    assert a.setting == "auto"
    if a.available:  # rlimits works where the interpreter is readable by the sandbox uid
        assert a.level == "rlimits" and "bwrap is not on PATH" in a.reason
        assert grade(EX, SOLUTION).score == 12.0
    else:            # e.g. the interpreter under /root (0700): both reasons are given
        assert "bwrap is not on PATH" in a.reason and "rlimits level" in a.reason


def test_unconfined_grading_is_refused_unless_allowed(monkeypatch):
    monkeypatch.setenv("LAB_GRADER_RUNNER", "unconfined")
    status = grading_availability()
    assert status["available"] is False and "LAB_ALLOW_UNCONFINED_GRADING" in status["reason"]
    with pytest.raises(GradingUnavailable, match="LAB_ALLOW_UNCONFINED_GRADING"):
        grade(EX, SOLUTION)
    monkeypatch.setenv("LAB_ALLOW_UNCONFINED_GRADING", "true")
    status = grading_availability()
    assert status["available"] is True and status["level"] == "none" and "WITHOUT confinement" in status["reason"]


def test_mount_order_keeps_binds_below_tmp_visible():
    # bwrap applies mounts in order: the empty /tmp must come before every bind below /tmp
    h = confinement.host()
    fake = confinement.Host(root=h.root, bwrap="/usr/bin/bwrap", bwrap_version="", prlimit=None, python=h.python,
                            ro_dirs=("/tmp/x/venv",), site_dirs=("/tmp/x/venv/lib",), app_dir=h.app_dir,
                            student_lib=h.student_lib, worker_script=h.worker_script, seccomp=None)
    from app.sandbox.limits import Limits
    args = confinement._bwrap_args(fake, Limits())
    tmpfs = [i for i, a in enumerate(args) if a == "--tmpfs" and args[i + 1] == "/tmp"]
    bind = args.index("/tmp/x/venv")
    assert len(tmpfs) == 1 and tmpfs[0] < bind


def test_first_start_message_is_short_points_to_instructor_and_keeps_the_token_out_of_the_log(tmp_path, capfd):
    with client_for(settings_for(tmp_path)):
        pass
    err = capfd.readouterr().err
    token = (tmp_path / "instructor_token").read_text().strip()
    lines = [x for x in err.splitlines() if x.startswith(("grading:", "instructor:", "  "))]
    assert any(x.startswith("grading: student code runs under bubblewrap") for x in lines), err
    assert any("a new credential was generated in" in x and str(tmp_path) in x for x in lines), err
    assert any("sign in at /instructor" in x for x in lines) and "/signin" not in err
    assert token not in err  # the log is read by more people than the instructor
    short = [x.replace(str(tmp_path), "DIR") for x in lines]  # a path is as long as it is
    assert all(len(x) <= 100 for x in short), [x for x in short if len(x) > 100]
    with client_for(settings_for(tmp_path)):  # a second start: the same file, nothing new
        pass
    err = capfd.readouterr().err
    assert "a new credential" not in err and f"credential in {tmp_path}/instructor_token" in err, err


def test_a_failed_probe_is_tried_again_so_installing_bubblewrap_needs_no_restart(no_bwrap, monkeypatch):
    assert availability(refresh=True).available is False
    monkeypatch.undo()  # bubblewrap "installed": PATH as before
    confinement.host.cache_clear()
    assert availability(refresh=True).available is False  # within REPROBE_AFTER_S: the cached answer
    ok, why, when = sandbox_runner._probes["bubblewrap"]
    sandbox_runner._probes["bubblewrap"] = (ok, why, when - sandbox_runner.REPROBE_AFTER_S - 1)
    a = availability(refresh=True)
    assert a.available is True and a.level == "bubblewrap", a
