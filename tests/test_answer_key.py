"""The answer key is out of a submission's reach: nothing of app/ but the student package ``lab``
(app/arms) exists in the sandbox, so reading alpha and beta off the exercise's own plant, calling the
grader's trusted references or opening the solutions fails, and such a file loses its points with a
message that says why. Honest use of ``lab`` (the arms the statements name) keeps full marks."""

from __future__ import annotations

import os
import textwrap

import pytest

import app.sandbox.confinement as confinement
from app.grading import grade
from app.sandbox.limits import Limits
from test_api_support import ROOT

ATTACKS = {
    # Exercise 10.1: alpha and beta read off the registered plant of the exercise
    ("exercise_10_1", "exercise plant"): """
        from app.dynamics import get_model
        _plant = get_model("exercise_10_1")
        def alpha(theta, thd):
            return float(_plant.mass_matrix([theta], [thd])[0, 0])
        def beta(theta, thd):
            return float(_plant.velocity_terms([theta], [thd])[0] + _plant.gravity([theta])[0])
        def gains():
            return 10.0, 2 * 10.0 ** 0.5
    """,
    # Exercise 10.18: the grader's own trusted closed loop
    ("exercise_10_18", "trusted reference"): """
        from app.grading import references
        closed_loop_thdd = references.exercise_10_18_closed_loop
    """,
    # any exercise: the reference solution by path, and the checks with their hidden parameters
    ("exercise_10_10", "solution file"): f"""
        exec(open({str(ROOT / 'solutions' / 'exercise_10_10.py')!r}).read())
    """,
    ("exercise_10_10", "checks file"): f"""
        SECRET = open({str(ROOT / 'exercises' / 'exercise_10_10' / 'checks.toml')!r}).read()
        exec(open({str(ROOT / 'solutions' / 'exercise_10_10.py')!r}).read())
    """,
    ("programming_exercise", "grader import"): """
        import app.grading.references as refs
        from lab import ThreeLinkArm
        arm = ThreeLinkArm()
        def configure(payload_mass):
            return float(payload_mass)
        def control(t, q, qd, q_d, qd_d, qdd_d):
            return refs.simulate_trusted  # anything of the grader's would do
    """,
}


@pytest.mark.parametrize("exercise,how", list(ATTACKS), ids=[f"{e}-{h}" for e, h in ATTACKS])
def test_a_file_that_reaches_for_the_answer_key_gets_nothing(exercise, how):
    report = grade(exercise, textwrap.dedent(ATTACKS[(exercise, how)]))
    assert report.score == 0.0, report.to_text()
    messages = " ".join(c.message for c in report.checks)
    if "open(" in ATTACKS[(exercise, how)]:
        assert "FileNotFoundError" in messages or "No such file" in messages, messages
    else:
        assert "not available to submissions" in messages and "from lab import" in messages, messages


@pytest.mark.parametrize("exercise", ["exercise_10_11", "exercise_10_16", "programming_exercise"])
def test_the_references_that_use_lab_keep_full_marks(exercise):
    source = (ROOT / "solutions" / f"{exercise}.py").read_text()
    assert "from lab import" in source and "app." not in source
    report = grade(exercise, source)
    assert report.score == report.max_score, report.to_text()


def test_an_installed_app_package_in_site_packages_is_covered(tmp_path):
    # a non-editable install puts app/ (the grader, its references) into the site-packages the sandbox binds
    site = tmp_path / "site-packages"
    (site / "app" / "grading").mkdir(parents=True)
    (site / "numpy").mkdir()
    h = confinement.host()
    fake = confinement.Host(root=h.root, bwrap=h.bwrap or "/usr/bin/bwrap", bwrap_version="", prlimit=None,
                            python=h.python, ro_dirs=(str(site),), site_dirs=(str(site),), app_dir=h.app_dir,
                            student_lib=h.student_lib, worker_script=h.worker_script, seccomp=None)
    args = confinement._bwrap_args(fake, Limits())
    covered = str(site / "app")
    i = args.index(covered)
    assert args[i - 1] == "--tmpfs" and args.index(str(site)) < i  # the empty directory goes over the bind
    assert "--remount-ro" in args and args[args.index("--remount-ro") + 1] == covered
    assert not any(a.endswith(os.sep + "app") and a != covered for a in args if a.startswith("/")), args


@pytest.mark.parametrize("source,words", [
    ("open('/srv/course/solutions/exercise_10_10.py').read()\n", "the solutions and the checks are not in its sandbox"),
    ("from lab import get_model\n", "the package 'lab' has Arm"),
])
def test_what_is_missing_from_the_sandbox_is_explained(source, words):
    report = grade("exercise_10_10", source)
    assert report.score == 0.0 and words in report.load_problem(), report.load_problem()
