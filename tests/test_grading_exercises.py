"""Every exercise: the reference solution scores full marks, plausible wrong answers do not.

Each wrong submission under tests/submissions/<exercise>/ is graded only on
the checks named here (to keep the suite fast); the test asserts that those
checks catch it, that the feedback says why, and that the points lost there
alone keep it clearly below a pass (at most 70 % of the exercise's points,
even with full marks on every other check).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from app.grading import grade_file, list_exercises, load_exercise

ROOT = Path(__file__).resolve().parents[1]
SUBMISSIONS = ROOT / "tests" / "submissions"

#: exercise -> {wrong submission: (checks that must fail, expected words in the first failing message)}
WRONG = {
    "exercise_10_1": {
        "missing_thd_squared.py": (["alpha and beta cancel the model", "closed loop is critically damped (simulated)"], "beta misses the term 3 thd^2"),
        "underdamped_gains.py": (["gains are critically damped with k_CL = 10",
                                  "closed loop is critically damped (simulated)"], "damping ratio"),
        "pd_without_model.py": (["alpha and beta cancel the model",
                                 "closed loop is critically damped (simulated)"], "alpha misses the term 2 sqrt(theta)"),
        "wrong_sign_gravity.py": (["alpha and beta cancel the model", "closed loop is critically damped (simulated)"], "-sin(theta) with the wrong sign"),
    },
    "exercise_10_2": {
        "missing_load.py": (["alpha and beta cancel the model", "closed loop is critically damped (simulated)"], "misses the term 5 (the constant load)"),
        "wrong_sign_cubic.py": (["alpha and beta cancel the model", "closed loop is critically damped (simulated)"], "-13 thd^3 with the wrong sign"),
        "unit_alpha.py": (["alpha and beta cancel the model", "closed loop is critically damped (simulated)"],
                          "multiplied by 0.5"),
        "kv_equals_kp.py": (["gains are critically damped with k_CL = 10", "closed loop is critically damped (simulated)"], "damping ratio"),
    },
    "exercise_10_10": {
        "constant_wrong_sign.py": (["alpha and beta cancel the model", "closed loop is critically damped (simulated)"], "-12 (the constant force) with the wrong sign"),
        "stiffness_on_plant.py": (["gains are critically damped with stiffness 20",
                                   "closed loop is critically damped (simulated)"], "needs kp = 20"),
        "missing_coupling.py": (["alpha and beta cancel the model", "closed loop is critically damped (simulated)"], "misses the term 5 x xd"),
    },
    "exercise_10_17": {
        "valid_everywhere.py": (["where the design is valid", "alpha and beta with other letters",
                                "closed loop with other letters and on the negative side"], "not valid there"),
        "missing_sine.py": (["alpha and beta cancel the model (a = b = c = 1)", "where the design is valid",
                            "closed loop is critically damped (simulated)"],
                            "misses the term c sin(x)"),
        "fixed_gains.py": (["gains are critically damped for any k_CL",
                            "closed loop is critically damped (simulated)"], "needs kp = 16"),
    },
    "exercise_10_6": {
        "wrong_sign.py": (["steady-state error matches the simulated arm"], "the sign is wrong"),
        "inertia_not_weight.py": (["steady-state error matches the simulated arm", "position of the largest error"],
                                  "about 100% too large in size"),
        "true_mass_in_denominator.py": (["steady-state error matches the simulated arm"],
                                        "about 20% too small in size"),
    },
    "exercise_10_15": {
        "wrong_sign.py": (["steady-state error matches the simulated arm"], "the sign is wrong"),
        "inertia_instead_of_weight.py": (["steady-state error matches the simulated arm",
                                          "steady-state error at other arms and gains"], "about 50% too small in size"),
        "sine_not_cosine.py": (["steady-state error matches the simulated arm"], "it has the wrong sign"),
    },
    "exercise_10_18": {
        "ideal_error_equation.py": (["closed-loop acceleration matches the true closed loop"],
                                    "misses the term sin(theta)/m"),
        "forgot_division_by_m.py": (["closed-loop acceleration matches the true closed loop"], "does not match"),
        "sign_of_sine.py": (["closed-loop acceleration matches the true closed loop"],
                            "sin(theta)/m with the wrong sign"),
    },
    "exercise_10_3": {
        "constant_inertia.py": (["alpha and beta are M and V + G", "critically damped at several configurations"],
                                "alpha does not match the model's M"),
        "no_coriolis.py": (["alpha and beta are M and V + G", "critically damped at several configurations",
                            "critically damped for another arm and configurations"],
                           "beta does not match the model's V + G + F"),
        "hard_coded_arm.py": (["alpha and beta for another arm", "critically damped for another arm and configurations"],
                              "alpha does not match"),
        "overdamped.py": (["Kp = 100 I and Kv critically damped", "critically damped at several configurations"],
                          "needs kp = 100"),
    },
    "exercise_10_7": {
        "no_coupling_spring.py": (["alpha and beta cancel the model", "errors decay critically damped and decoupled"],
                                  "beta does not match the model's V + G + F"),
        "pd_only.py": (["alpha and beta cancel the model", "errors decay critically damped and decoupled"],
                       "alpha does not match the model's M"),
        "underdamped.py": (["Kp = 25 I and Kv critically damped", "errors decay critically damped and decoupled"],
                           "damping ratio"),
    },
    "exercise_10_11": {
        "v_position_only.py": (["v = 0 at the equilibrium and v > 0 elsewhere",
                                "vdot <= 0 along the closed loop (sampled states)",
                                "vdot <= 0 at more states (hidden)"],
            "only positive semidefinite"),
        "forgot_gravity.py": (["control() is the law of Exercise 10.11",
                               "the arm comes to rest at the equilibrium under your law",
                               "rest at the equilibrium from another start (hidden)"],
            "misses the term G(Theta)"),
        "wrong_sign_damping.py": (["control() is the law of Exercise 10.11",
                                   "the arm comes to rest at the equilibrium under your law",
                                   "rest at the equilibrium from another start (hidden)"],
            "-M(Theta) K_v thd with the wrong sign"),
        "unit_mass_kinetic_energy.py": (["vdot <= 0 along the closed loop (sampled states)",
                                         "vdot <= 0 at more states (hidden)",
                                         "v never rises along runs of the closed loop"],
            "your v increases"),
    },
    "exercise_10_12": {
        "estimate_kinetic_energy.py": (["vdot <= 0 along the closed loop (sampled states)",
                                        "vdot <= 0 at more states (hidden)",
                                        "vdot() is the rate of v along the closed loop"],
            "your v increases"),
        "estimate_gravity.py": (["control() is the law of Exercise 10.12",
                                 "the arm comes to rest at the equilibrium under your law",
                                 "rest at the equilibrium from another start (hidden)"],
            "G_hat(Theta) (the estimate's gravity)"),
        "true_mass_damping.py": (["control() is the law of Exercise 10.12",
                                  "vdot() is the rate of v along the closed loop"],
            "misses the term -M_hat(Theta) K_v thd"),
    },
    "exercise_10_13": {
        "energy_v_of_example_10_6.py": (["vdot <= 0 along the closed loop (sampled states)",
                                         "vdot <= 0 at more states (hidden)",
                                         "vdot() is the rate of v along the closed loop"],
            "your v increases"),
        "forgot_gravity.py": (["control() is the law of Exercise 10.13",
                               "the arm comes to rest at the equilibrium under your law",
                               "rest at the equilibrium from another start (hidden)"],
            "misses the term G(Theta)"),
        "kinetic_only_v.py": (["v = 0 at the equilibrium and v > 0 elsewhere",
                               "vdot <= 0 along the closed loop (sampled states)",
                               "vdot <= 0 at more states (hidden)"],
            "v must be positive at every state but the equilibrium"),
    },
    "exercise_10_14": {
        "unit_mass_v_of_10_13.py": (["vdot <= 0 along the closed loop (sampled states)",
                                     "vdot <= 0 at more states (hidden)",
                                     "vdot() is the rate of v along the closed loop"],
            "your v increases"),
        "energy_v_of_example_10_6.py": (["vdot <= 0 along the closed loop (sampled states)",
                                         "vdot <= 0 at more states (hidden)",
                                         "v never rises along runs of the closed loop"],
            "your v increases"),
        "forgot_gravity.py": (["control() is the law of Exercise 10.14",
                               "the arm comes to rest at the equilibrium under your law",
                               "rest at the equilibrium from another start (hidden)"],
            "misses the term G(Theta)"),
    },
    "exercise_10_16": {
        "joint_damping.py": (["control() is the law of Exercise 10.16",
                              "vdot() is the rate of v along the closed loop",
                              "the arm comes to rest at the equilibrium under your law"],
            "contains -K_v thd (joint-space damping), a term the model does not have"),
        "wrong_sign.py": (["control() is the law of Exercise 10.16",
                           "the arm comes to rest at the equilibrium under your law",
                           "rest at the equilibrium from another start (hidden)"],
            "J^T K_p dX with the wrong sign"),
        "spring_only_v.py": (["v = 0 at the equilibrium and v > 0 elsewhere",
                              "vdot <= 0 along the closed loop (sampled states)",
                              "vdot <= 0 at more states (hidden)"],
            "v is not positive definite"),
        "forgot_gravity.py": (["control() is the law of Exercise 10.16",
                               "the arm comes to rest at the equilibrium under your law"],
            "misses the term G(Theta)"),
    },
    "exercise_10_4": {
        "joint_mass_matrix.py": (["blocks match the arm: kinematics, J, alpha = Mx, beta = Vx + Gx",
                                  "Cartesian error critically damped at several configurations"],
                                 "this is the joint-space mass matrix M"),
        "no_jdot_term.py": (["blocks match the arm: kinematics, J, alpha = Mx, beta = Vx + Gx", "blocks for another arm",
                             "Cartesian error critically damped at several configurations",
                             "Cartesian error critically damped for another arm and configurations"],
                            "beta misses the term -J^-T M J^-1 Jdot Thetadot"),
        "transpose_jacobian_pd.py": (["blocks match the arm: kinematics, J, alpha = Mx, beta = Vx + Gx",
                                      "Cartesian error critically damped at several configurations"],
                                     "alpha = I leaves the arm's inertia uncancelled"),
        "overdamped.py": (["Kp = 100 I and Kv critically damped",
                           "Cartesian error critically damped at several configurations"], "damping ratio"),
        "hard_coded_arm.py": (["blocks for another arm",
                               "Cartesian error critically damped for another arm and configurations"],
                              "kinematics: at"),
    },
    "exercise_10_5": {
        "says_real_system.py": (["could these equations be a real system?"], "they cannot: they fail a structural test"),
        "symmetrized_alpha.py": (["alpha and beta cancel the given equations",
                                  "errors critically damped along trajectories (simulated)",
                                  "errors critically damped for other parameter values (simulated)"],
                                 "alpha does not match the model's M"),
        "no_friction.py": (["alpha and beta cancel the given equations", "alpha and beta for other parameter values",
                            "errors critically damped along trajectories (simulated)",
                            "errors critically damped for other parameter values (simulated)"],
                           "beta does not match the model's V + G + F"),
        "pd_without_model.py": (["alpha and beta cancel the given equations",
                                 "errors critically damped along trajectories (simulated)"],
                                "alpha does not match the model's M"),
    },
    "exercise_10_8": {
        "missing_inertia_part.py": (["d tau / d Theta matches numerical differentiation",
                                     "d tau / d Theta for another arm"], "S misses the term dM/dTheta tau'"),
        "transposed.py": (["d tau / d Theta matches numerical differentiation", "d tau / d Theta for another arm"],
                          "your matrix is transposed"),
        "gravity_only_sign.py": (["d tau / d Theta matches numerical differentiation",
                                  "d tau / d Theta for another arm"], "dG/dTheta (gravity) with the wrong sign"),
        "book_rate.py": (["update rate meets the tolerance and is not wasteful",
                          "update rate at other speeds and tolerances"], "update the model more often"),
        "servo_rate.py": (["update rate meets the tolerance and is not wasteful",
                           "update rate at other speeds and tolerances"], "your rate is wastefully high"),
    },
    "exercise_10_9": {
        "joint_form.py": (["d tau / d Theta (Cartesian form) matches numerical differentiation",
                           "d tau / d Theta (Cartesian form) for another arm"], "this is the joint-form sensitivity"),
        "missing_jdot_part.py": (["d tau / d Theta (Cartesian form) matches numerical differentiation",
                                  "d tau / d Theta (Cartesian form) for another arm"],
                                 "the change of Jdot Thetadot"),
        "constant_jinv.py": (["d tau / d Theta (Cartesian form) matches numerical differentiation",
                              "d tau / d Theta (Cartesian form) for another arm"], "the change of J^-1"),
        "servo_rate.py": (["update rate meets the Cartesian tolerance and is not wasteful",
                           "update rate at other speeds and tolerances (Cartesian)"], "your rate is wastefully high"),
    },
    "programming_exercise": {
        "pd_without_model.py": (["initial errors decay critically damped and decoupled",
                                 "rejects a torque pulse"], "overshoots"),
        "underdamped_kv.py": (["Kp = 100 I and Kv critically damped", "initial errors decay critically damped and decoupled",
                               "rejects a torque pulse"], "damping ratio"),
        "missing_gravity.py": (["initial errors decay critically damped and decoupled",
                                "rejects a torque pulse"], "error at the end"),
        "diagonal_mass.py": (["initial errors decay critically damped and decoupled",
                              "rejects a torque pulse"], "the error of joint 2 leaves"),
    },
}

#: the exercise's fraction of the points below which a submission has clearly not passed
PASS_FRACTION = 0.7


def _solution(ex_id: str) -> Path:
    return ROOT / "solutions" / f"{ex_id}.py"


@pytest.mark.parametrize("ex_id", sorted(WRONG))
def test_reference_solution_scores_full_marks(ex_id: str) -> None:
    report = grade_file(ex_id, _solution(ex_id))
    failing = [(c.name, c.message) for c in report.checks if not c.passed]
    assert not failing, failing
    assert report.score == report.max_score == load_exercise(ex_id).max_score


@pytest.mark.parametrize("ex_id,sub", [(e, s) for e, subs in WRONG.items() for s in subs])
def test_wrong_submission_is_caught(ex_id: str, sub: str) -> None:
    must_fail, words = WRONG[ex_id][sub]
    ex = load_exercise(ex_id)
    from app.grading import grade

    report = grade(ex, (SUBMISSIONS / ex_id / sub).read_text(), only=must_fail)
    for c in report.checks:
        assert not c.passed and c.points < c.max_points, (c.name, c.message)
    assert any(words in c.message for c in report.checks), report.to_text()
    # Even with full marks on every other check, the points lost here keep it clearly below a pass.
    lost = sum(c.max_points - c.points for c in report.checks)
    assert ex.max_score - lost <= PASS_FRACTION * ex.max_score, report.to_text()


def test_every_exercise_folder_is_complete() -> None:
    ids = list_exercises()
    assert set(WRONG) <= set(ids)
    for ex_id in ids:
        ex = load_exercise(ex_id)
        assert "$" in ex.statement(), f"{ex_id}: the statement should show the equations in LaTeX"
        starter = ex.starter()
        for f in ex.functions:
            assert f"def {f.name}(" in starter, f"{ex_id}: starter.py lacks {f.name}"
        assert _solution(ex_id).is_file(), f"no reference solution for {ex_id}"
        assert not (ex.folder / "solution.py").exists()


def test_starter_files_score_zero() -> None:
    # The starter raises NotImplementedError everywhere: every check fails with that reason.
    report = grade_file("exercise_10_1", ROOT / "exercises" / "exercise_10_1" / "starter.py")
    assert report.score == 0
    assert "NotImplementedError" in report.checks[0].message


def test_programming_exercise_payload_is_checked() -> None:
    # Ignoring configure() is invisible until the arm carries a payload: the hidden check sees it.
    from app.grading import grade

    report = grade("programming_exercise", (SUBMISSIONS / "programming_exercise" / "ignores_payload.py").read_text(),
                   only=["other configurations and a payload"])
    (c,) = report.checks
    assert not c.passed and c.points == c.max_points / 2
    assert "with a 0.8 kg payload: max |E|" in c.message

