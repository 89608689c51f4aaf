"""The command line's exit statuses when the machine, not the input, is at fault (status 3)."""

from __future__ import annotations

import subprocess
import sys

from test_api_support import ROOT, clean_env, free_port

EX = "exercise_10_10"


def _env(tmp_path, **extra: str) -> dict[str, str]:
    return clean_env(LAB_DATABASE_URL=f"sqlite:///{tmp_path}/lab.db", LAB_DATA_DIR=str(tmp_path), **extra)


def test_grade_batch_on_celery_with_the_broker_down_says_so_and_exits_3(tmp_path):
    subs = tmp_path / "subs"
    subs.mkdir()
    (subs / "s1.py").write_text((ROOT / "solutions" / f"{EX}.py").read_text())
    dead = f"redis://127.0.0.1:{free_port()}/0"  # nothing listens there
    r = subprocess.run([sys.executable, "-m", "app", "grade-batch", EX, str(subs), "--backend", "celery",
                        "--out", str(tmp_path / "grades.csv")], cwd=ROOT, capture_output=True, text=True,
                       env=_env(tmp_path, LAB_CELERY_BROKER_URL=dead), timeout=180)
    assert r.returncode == 3, (r.returncode, r.stderr[-2000:])
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert lines[-1].startswith("nothing graded: ") and "broker" in lines[-1].lower(), r.stderr[-2000:]
    assert not (tmp_path / "grades.csv").exists()  # no gradebook of zeros
