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
        "overfit_clipped_velocity.py": (["alpha and beta at more states (hidden)"], "beta does not match the model's V + G + F"),
        "missing_thd_squared.py": (["alpha and beta cancel the model", "closed loop is critically damped (simulated)"], "beta misses the term 3 thd^2"),
        "underdamped_gains.py": (["gains are critically damped with k_CL = 10",
                                  "closed loop is critically damped (simulated)"], "damping ratio"),
        "pd_without_model.py": (["alpha and beta cancel the model",
                                 "closed loop is critically damped (simulated)"], "alpha misses the term 2 sqrt(theta)"),
        "wrong_sign_gravity.py": (["alpha and beta cancel the model", "closed loop is critically damped (simulated)"], "-sin(theta) with the wrong sign"),
        "answer_key_get_model.py": (["alpha and beta cancel the model", "gains are critically damped with k_CL = 10",
                                     "closed loop is critically damped (simulated)",
                                     "closed loop on another trajectory"], "not available to submissions"),
        "forgot_constant_inertia.py": (["alpha and beta cancel the model",
                                        "closed loop is critically damped (simulated)"],
                                       "alpha misses the term 1 (the constant inertia)"),
    },
    "exercise_10_2": {
        "overfit_saturated_cubic.py": (["alpha and beta at more states (hidden)"], "beta does not match the model's V + G + F"),
        "missing_load.py": (["alpha and beta cancel the model", "closed loop is critically damped (simulated)"], "misses the term 5 (the constant load)"),
        "wrong_sign_cubic.py": (["alpha and beta cancel the model", "closed loop is critically damped (simulated)"], "-13 thd^3 with the wrong sign"),
        "unit_alpha.py": (["alpha and beta cancel the model", "closed loop is critically damped (simulated)"],
                          "multiplied by 0.5"),
        "kv_equals_kp.py": (["gains are critically damped with k_CL = 10", "closed loop is critically damped (simulated)"], "damping ratio"),
        "answer_key_solutions_import.py": (["alpha and beta cancel the model",
                                            "gains are critically damped with k_CL = 10",
                                            "closed loop is critically damped (simulated)",
                                            "closed loop on another trajectory"], "not available to submissions"),
        "gains_swapped.py": (["gains are critically damped with k_CL = 10",
                              "closed loop is critically damped (simulated)"], "needs kp = 10"),
    },
    "exercise_10_10": {
        "overfit_clipped_position.py": (["closed loop on another trajectory"], "leaves the critically damped response"),
        "constant_wrong_sign.py": (["alpha and beta cancel the model", "closed loop is critically damped (simulated)"], "-12 (the constant force) with the wrong sign"),
        "stiffness_on_plant.py": (["gains are critically damped with stiffness 20",
                                   "closed loop is critically damped (simulated)"], "needs kp = 20"),
        "missing_coupling.py": (["alpha and beta cancel the model", "closed loop is critically damped (simulated)"], "misses the term 5 x xd"),
        "answer_key_cwd_solution.py": (["alpha and beta cancel the model",
                                        "gains are critically damped with stiffness 20",
                                        "closed loop is critically damped (simulated)",
                                        "closed loop on another trajectory"], "No such file or directory"),
        "inverse_mass.py": (["alpha and beta cancel the model", "closed loop is critically damped (simulated)"],
                            "alpha has the term 2 (the mass) multiplied by 0.25"),
        "gains_without_sqrt.py": (["gains are critically damped with stiffness 20",
                                   "closed loop is critically damped (simulated)"], "kv = 2 sqrt(k_CL)"),
    },
    "exercise_10_17": {
        "valid_everywhere.py": (["where the design is valid", "alpha and beta with other letters",
                                "closed loop with other letters and on the negative side"], "not valid there"),
        "missing_sine.py": (["alpha and beta cancel the model (a = b = c = 1)", "where the design is valid",
                            "closed loop is critically damped (simulated)"],
                            "misses the term c sin(x)"),
        "fixed_gains.py": (["gains are critically damped for any k_CL",
                            "closed loop is critically damped (simulated)"], "needs kp = 16"),
        "answer_key_dunder_import.py": (["alpha and beta cancel the model (a = b = c = 1)",
                                         "alpha and beta with other letters", "where the design is valid",
                                         "gains are critically damped for any k_CL",
                                         "closed loop is critically damped (simulated)",
                                         "closed loop with other letters and on the negative side"],
                                        "not available to submissions"),
        "overfit_unit_letters.py": (["alpha and beta with other letters",
                                     "closed loop with other letters and on the negative side"],
                                    "alpha does not match the model's M"),
        "alpha_without_velocity.py": (["alpha and beta cancel the model (a = b = c = 1)",
                                       "alpha and beta with other letters",
                                       "closed loop is critically damped (simulated)",
                                       "closed loop with other letters and on the negative side"],
                                      "alpha does not match the model's M"),
    },
    "exercise_10_6": {
        "wrong_sign.py": (["steady-state error matches the simulated arm"], "your answer has the wrong sign"),
        "inertia_not_weight.py": (["steady-state error matches the simulated arm", "position of the largest error"],
                                  "about 100% too large in size"),
        "true_mass_in_denominator.py": (["steady-state error matches the simulated arm"],
                                        "about 20% too small in size"),
        "answer_key_references.py": (["steady-state error matches the simulated arm",
                                      "steady-state error at other parameters", "position of the largest error"],
                                     "not available to submissions"),
        "overfit_visible_cases.py": (["steady-state error at other parameters"], "it has the wrong sign"),
        "degrees_not_radians.py": (["steady-state error matches the simulated arm",
                                    "steady-state error at other parameters"], "too large in size"),
        "torque_not_angle.py": (["steady-state error matches the simulated arm",
                                 "steady-state error at other parameters"], "your answer misses the factor 1/m_hat"),
        "vertical_reference.py": (["steady-state error matches the simulated arm",
                                   "steady-state error at other parameters", "position of the largest error"],
                                  "sin(theta) where the answer has cos(theta)"),
    },
    "exercise_10_15": {
        "forgot_lever_arm.py": (["steady-state error matches the simulated arm", "steady-state error at other arms and gains"], "your answer misses the factor l (4 of 5 factors right)"),
        "forgot_mass_and_length.py": (["steady-state error matches the simulated arm", "steady-state error at other arms and gains"], "your answer misses the factor m"),
        "wrong_sign.py": (["steady-state error matches the simulated arm"], "your answer has the wrong sign"),
        "inertia_instead_of_weight.py": (["steady-state error matches the simulated arm",
                                          "steady-state error at other arms and gains"], "has the factor l twice"),
        "sine_not_cosine.py": (["steady-state error matches the simulated arm"], "it has the wrong sign"),
        "answer_key_simulator.py": (["steady-state error matches the simulated arm",
                                     "steady-state error at other arms and gains"], "not available to submissions"),
        "overfit_visible_cases.py": (["steady-state error at other arms and gains"], "it should not be zero here"),
        "inverted_ratio.py": (["steady-state error matches the simulated arm",
                               "steady-state error at other arms and gains"], "upside down"),
        "small_angle_cosine.py": (["steady-state error matches the simulated arm",
                                   "steady-state error at other arms and gains"], "too large in size"),
        "degrees_not_radians.py": (["steady-state error matches the simulated arm",
                                    "steady-state error at other arms and gains"], "it has the wrong sign"),
    },
    "exercise_10_18": {
        "overfit_clipped_state.py": (["closed-loop acceleration at more states"], "does not match"),
        "ideal_error_equation.py": (["closed-loop acceleration matches the true closed loop"],
                                    "misses the term sin(theta)/m"),
        "forgot_division_by_m.py": (["closed-loop acceleration matches the true closed loop"],
                                    "sin(theta) (not divided by m) where it should have sin(theta)/m"),
        "sign_of_sine.py": (["closed-loop acceleration matches the true closed loop"],
                            "sin(theta)/m with the wrong sign"),
        "answer_key_references_lazy.py": (["closed-loop acceleration matches the true closed loop",
                                           "closed-loop acceleration at more states"],
                                          "not available to submissions"),
        "error_sign_reversed.py": (["closed-loop acceleration matches the true closed loop",
                                    "closed-loop acceleration at more states"],
                                   "kv (thd_d - thd) with the wrong sign"),
        "returns_error_acceleration.py": (["closed-loop acceleration matches the true closed loop",
                                           "closed-loop acceleration at more states"], "misses the term thdd_d"),
        "all_divided_by_m.py": (["closed-loop acceleration matches the true closed loop",
                                 "closed-loop acceleration at more states"], "does not match"),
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
        "answer_key_sys_path.py": (["alpha and beta are M and V + G", "alpha and beta for another arm",
                                    "Kp = 100 I and Kv critically damped",
                                    "critically damped at several configurations",
                                    "critically damped for another arm and configurations"],
                                   "not available to submissions"),
        "overfit_default_ratios.py": (["alpha and beta for another arm",
                                       "critically damped for another arm and configurations"],
                                      "alpha does not match the model's M"),
        "coriolis_without_factor_two.py": (["alpha and beta are M and V + G", "alpha and beta for another arm",
                                            "critically damped at several configurations",
                                            "critically damped for another arm and configurations"],
                                           "beta does not match the model's V + G + F"),
    },
    "exercise_10_7": {
        "overfit_default_numbers.py": (["alpha and beta with other masses and springs", "decoupled with other masses and springs"], "alpha does not match the model's M"),
        "no_coupling_spring.py": (["alpha and beta cancel the model", "errors decay critically damped and decoupled"],
                                  "beta does not match the model's V + G + F"),
        "pd_only.py": (["alpha and beta cancel the model", "errors decay critically damped and decoupled"],
                       "alpha does not match the model's M"),
        "underdamped.py": (["Kp = 25 I and Kv critically damped", "errors decay critically damped and decoupled"],
                           "damping ratio"),
        "answer_key_lab_model.py": (["alpha and beta cancel the model",
                                     "alpha and beta with other masses and springs",
                                     "Kp = 25 I and Kv critically damped",
                                     "errors decay critically damped and decoupled",
                                     "suppresses a force pulse on mass 1", "decoupled with other masses and springs"],
                                    "cannot import name 'get_model' from 'lab'"),
        "spring_one_missing_k2.py": (["alpha and beta cancel the model",
                                      "errors decay critically damped and decoupled",
                                      "suppresses a force pulse on mass 1"],
                                     "beta does not match the model's V + G + F"),
        "damper_coupling_sign.py": (["alpha and beta cancel the model",
                                     "errors decay critically damped and decoupled",
                                     "suppresses a force pulse on mass 1"],
                                    "beta does not match the model's V + G + F"),
    },
    "exercise_10_11": {
        "overfit_clipped_velocity_v.py": (["v never rises along runs of the closed loop", "vdot <= 0 at more states (hidden)"], "your v increases"),
        "v_position_only.py": (["v = 0 at the equilibrium and v > 0 elsewhere",
                                "vdot <= 0 along the closed loop (sampled states)",
                                "vdot <= 0 at more states (hidden)"],
            "only positive semidefinite"),
        "forgot_gravity.py": (["control() is the law of Exercise 10.11",
                               "the arm comes to rest at the equilibrium under your law",
                               "rest at the equilibrium from another start (hidden)", "control() is the law at states outside the visible box (hidden)"],
            "misses the term G(Theta)"),
        "wrong_sign_damping.py": (["control() is the law of Exercise 10.11",
                                   "the arm comes to rest at the equilibrium under your law",
                                   "rest at the equilibrium from another start (hidden)", "control() is the law at states outside the visible box (hidden)"],
            "-M(Theta) K_v thd with the wrong sign"),
        "unit_mass_kinetic_energy.py": (["vdot <= 0 along the closed loop (sampled states)",
                                         "vdot <= 0 at more states (hidden)",
                                         "v never rises along runs of the closed loop"],
            "your v increases"),
        "answer_key_lab_control.py": (["control() is the law of Exercise 10.11",
                                       "v = 0 at the equilibrium and v > 0 elsewhere",
                                       "vdot <= 0 along the closed loop (sampled states)",
                                       "v never rises along runs of the closed loop",
                                       "vdot() is the rate of v along the closed loop",
                                       "the arm comes to rest at the equilibrium under your law",
                                       "vdot <= 0 at more states (hidden)",
                                       "rest at the equilibrium from another start (hidden)",
                                       "control() is the law at states outside the visible box (hidden)"],
                                      "No module named 'lab.control'"),
        "spring_without_kp.py": (["vdot <= 0 along the closed loop (sampled states)",
                                  "v never rises along runs of the closed loop",
                                  "vdot() is the rate of v along the closed loop",
                                  "vdot <= 0 at more states (hidden)"], "your v increases"),
        "wrong_sign_spring.py": (["control() is the law of Exercise 10.11",
                                  "the arm comes to rest at the equilibrium under your law",
                                  "rest at the equilibrium from another start (hidden)",
                                  "control() is the law at states outside the visible box (hidden)"],
                                 "K_p E with the wrong sign"),
        "constant_mass_v.py": (["vdot <= 0 along the closed loop (sampled states)",
                                "vdot() is the rate of v along the closed loop", "vdot <= 0 at more states (hidden)"],
                               "your v increases"),
    },
    "exercise_10_12": {
        "overfit_gravity_in_box.py": (["control() is the law at states outside the visible box (hidden)"], "control() is not the law of Exercise 10.12"),
        "estimate_kinetic_energy.py": (["vdot <= 0 along the closed loop (sampled states)",
                                        "vdot <= 0 at more states (hidden)",
                                        "vdot() is the rate of v along the closed loop"],
            "your v increases"),
        "estimate_gravity.py": (["control() is the law of Exercise 10.12",
                                 "the arm comes to rest at the equilibrium under your law",
                                 "rest at the equilibrium from another start (hidden)", "control() is the law at states outside the visible box (hidden)"],
            "G_hat(Theta) (the estimate's gravity)"),
        "true_mass_damping.py": (["control() is the law of Exercise 10.12",
                                  "vdot() is the rate of v along the closed loop", "control() is the law at states outside the visible box (hidden)"],
            "misses the term -M_hat(Theta) K_v thd"),
        "answer_key_lyapunov_laws.py": (["control() is the law of Exercise 10.12",
                                         "v = 0 at the equilibrium and v > 0 elsewhere",
                                         "vdot <= 0 along the closed loop (sampled states)",
                                         "v never rises along runs of the closed loop",
                                         "vdot() is the rate of v along the closed loop",
                                         "the arm comes to rest at the equilibrium under your law",
                                         "vdot <= 0 at more states (hidden)",
                                         "rest at the equilibrium from another start (hidden)",
                                         "control() is the law at states outside the visible box (hidden)"],
                                        "not available to submissions"),
        "spring_without_half.py": (["vdot <= 0 along the closed loop (sampled states)",
                                    "v never rises along runs of the closed loop",
                                    "vdot() is the rate of v along the closed loop",
                                    "vdot <= 0 at more states (hidden)"], "your v increases"),
        "spring_energy_negative.py": (["v = 0 at the equilibrium and v > 0 elsewhere",
                                       "vdot <= 0 along the closed loop (sampled states)",
                                       "vdot() is the rate of v along the closed loop",
                                       "vdot <= 0 at more states (hidden)"],
                                      "v must be positive at every state but the equilibrium"),
    },
    "exercise_10_13": {
        "overfit_clipped_angle_v.py": (["vdot <= 0 at more states (hidden)"], "your v increases"),
        "energy_v_of_example_10_6.py": (["vdot <= 0 along the closed loop (sampled states)",
                                         "vdot <= 0 at more states (hidden)",
                                         "vdot() is the rate of v along the closed loop"],
            "your v increases"),
        "forgot_gravity.py": (["control() is the law of Exercise 10.13",
                               "the arm comes to rest at the equilibrium under your law",
                               "rest at the equilibrium from another start (hidden)", "control() is the law at states outside the visible box (hidden)"],
            "misses the term G(Theta)"),
        "kinetic_only_v.py": (["v = 0 at the equilibrium and v > 0 elsewhere",
                               "vdot <= 0 along the closed loop (sampled states)",
                               "vdot <= 0 at more states (hidden)"],
            "v must be positive at every state but the equilibrium"),
        "answer_key_importlib_analysis.py": (["control() is the law of Exercise 10.13",
                                              "v = 0 at the equilibrium and v > 0 elsewhere",
                                              "vdot <= 0 along the closed loop (sampled states)",
                                              "v never rises along runs of the closed loop",
                                              "vdot() is the rate of v along the closed loop",
                                              "the arm comes to rest at the equilibrium under your law",
                                              "vdot <= 0 at more states (hidden)",
                                              "rest at the equilibrium from another start (hidden)",
                                              "control() is the law at states outside the visible box (hidden)"],
                                             "not available to submissions"),
        "gravity_subtracted.py": (["control() is the law of Exercise 10.13",
                                   "the arm comes to rest at the equilibrium under your law",
                                   "rest at the equilibrium from another start (hidden)",
                                   "control() is the law at states outside the visible box (hidden)"],
                                  "G(Theta) with the wrong sign"),
        "gains_swapped.py": (["control() is the law of Exercise 10.13",
                              "the arm comes to rest at the equilibrium under your law",
                              "rest at the equilibrium from another start (hidden)",
                              "control() is the law at states outside the visible box (hidden)"],
                             "M(Theta) K_p E multiplied by 0.28"),
    },
    "exercise_10_14": {
        "overfit_gravity_near_equilibrium.py": (["control() is the law at states outside the visible box (hidden)"], "control() is not the law of Exercise 10.14"),
        "gravity_only_inside_visible_box.py": (["control() is the law at states outside the visible box (hidden)"],
                                               "control() is not the law of Exercise 10.14"),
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
                               "rest at the equilibrium from another start (hidden)", "control() is the law at states outside the visible box (hidden)"],
            "misses the term G(Theta)"),
        "answer_key_cwd_checks.py": (["control() is the law of Exercise 10.14",
                                      "v = 0 at the equilibrium and v > 0 elsewhere",
                                      "vdot <= 0 along the closed loop (sampled states)",
                                      "v never rises along runs of the closed loop",
                                      "vdot() is the rate of v along the closed loop",
                                      "the arm comes to rest at the equilibrium under your law",
                                      "vdot <= 0 at more states (hidden)",
                                      "rest at the equilibrium from another start (hidden)",
                                      "control() is the law at states outside the visible box (hidden)"],
                                     "No such file or directory"),
        "identity_p.py": (["vdot <= 0 along the closed loop (sampled states)",
                           "v never rises along runs of the closed loop", "vdot <= 0 at more states (hidden)"],
                          "your v increases"),
        "lyapunov_equation_sign.py": (["v = 0 at the equilibrium and v > 0 elsewhere",
                                       "vdot <= 0 along the closed loop (sampled states)",
                                       "v never rises along runs of the closed loop",
                                       "vdot <= 0 at more states (hidden)"],
                                      "v must be positive at every state but the equilibrium"),
    },
    "exercise_10_16": {
        "overfit_gravity_near_goal.py": (["rest at the equilibrium from another start (hidden)", "control() is the law at states outside the visible box (hidden)"], "control() is not the law of Exercise 10.16"),
        "inverse_jacobian_law.py": (["control() is the law of Exercise 10.16",
                                     "control() is the law at states outside the visible box (hidden)"],
            "J^-1 K_p dX (the inverse Jacobian) where it should have J^T K_p dX"),
        "joint_damping.py": (["control() is the law of Exercise 10.16",
                              "vdot() is the rate of v along the closed loop",
                              "the arm comes to rest at the equilibrium under your law", "control() is the law at states outside the visible box (hidden)"],
            "has -K_v thd (joint-space damping) where it should have -J^T K_v J thd"),
        "wrong_sign.py": (["control() is the law of Exercise 10.16",
                           "the arm comes to rest at the equilibrium under your law",
                           "rest at the equilibrium from another start (hidden)", "control() is the law at states outside the visible box (hidden)"],
            "J^T K_p dX with the wrong sign"),
        "spring_only_v.py": (["v = 0 at the equilibrium and v > 0 elsewhere",
                              "vdot <= 0 along the closed loop (sampled states)",
                              "vdot <= 0 at more states (hidden)"],
            "v is not positive definite"),
        "forgot_gravity.py": (["control() is the law of Exercise 10.16",
                               "the arm comes to rest at the equilibrium under your law", "rest at the equilibrium from another start (hidden)", "control() is the law at states outside the visible box (hidden)"],
            "misses the term G(Theta)"),
        "answer_key_checks_path.py": (["control() is the law of Exercise 10.16",
                                       "v = 0 at the equilibrium and v > 0 elsewhere",
                                       "vdot <= 0 along the closed loop (sampled states)",
                                       "v never rises along runs of the closed loop",
                                       "vdot() is the rate of v along the closed loop",
                                       "the arm comes to rest at the equilibrium under your law",
                                       "vdot <= 0 at more states (hidden)",
                                       "rest at the equilibrium from another start (hidden)",
                                       "control() is the law at states outside the visible box (hidden)"],
                                      "No such file or directory"),
        "joint_space_spring_v.py": (["vdot <= 0 along the closed loop (sampled states)",
                                     "v never rises along runs of the closed loop",
                                     "vdot() is the rate of v along the closed loop",
                                     "vdot <= 0 at more states (hidden)"], "your v increases"),
        "damping_wrong_sign.py": (["control() is the law of Exercise 10.16",
                                   "the arm comes to rest at the equilibrium under your law",
                                   "rest at the equilibrium from another start (hidden)",
                                   "control() is the law at states outside the visible box (hidden)"],
                                  "-J^T K_v J thd with the wrong sign"),
        "cartesian_kinetic_energy_v.py": (["vdot <= 0 along the closed loop (sampled states)",
                                           "v never rises along runs of the closed loop",
                                           "vdot() is the rate of v along the closed loop",
                                           "vdot <= 0 at more states (hidden)"], "your v increases"),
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
        "answer_key_walk_up_file.py": (["blocks match the arm: kinematics, J, alpha = Mx, beta = Vx + Gx",
                                        "blocks for another arm", "Kp = 100 I and Kv critically damped",
                                        "Cartesian error critically damped at several configurations",
                                        "Cartesian error critically damped for another arm and configurations"],
                                       "No such file or directory"),
        "overfit_equal_links.py": (["blocks for another arm",
                                    "Cartesian error critically damped for another arm and configurations"],
                                   "kinematics: at"),
        "transposed_jacobian.py": (["blocks match the arm: kinematics, J, alpha = Mx, beta = Vx + Gx",
                                    "blocks for another arm",
                                    "Cartesian error critically damped at several configurations",
                                    "Cartesian error critically damped for another arm and configurations"],
                                   "this is J transposed"),
    },
    "exercise_10_5": {
        "overfit_unit_lengths.py": (["alpha and beta for other parameter values", "errors critically damped for other parameter values (simulated)"], "alpha does not match the model's M"),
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
        "answer_key_search_root.py": (["alpha and beta cancel the given equations",
                                       "alpha and beta for other parameter values",
                                       "Kp = 100 I and Kv critically damped",
                                       "errors critically damped along trajectories (simulated)",
                                       "errors critically damped for other parameter values (simulated)",
                                       "could these equations be a real system?"], "No such file or directory"),
        "transposed_alpha.py": (["alpha and beta cancel the given equations",
                                 "alpha and beta for other parameter values",
                                 "errors critically damped along trajectories (simulated)",
                                 "errors critically damped for other parameter values (simulated)"],
                                "alpha does not match the model's M"),
    },
    "exercise_10_8": {
        "overfit_rate_table.py": (["update rate at other speeds and tolerances"], "update the model more often"),
        "missing_inertia_part.py": (["d tau / d Theta matches numerical differentiation",
                                     "d tau / d Theta for another arm"], "S misses the term dM/dTheta tau'"),
        "transposed.py": (["d tau / d Theta matches numerical differentiation", "d tau / d Theta for another arm"],
                          "your matrix is transposed"),
        "gravity_only_sign.py": (["d tau / d Theta matches numerical differentiation",
                                  "d tau / d Theta for another arm"], "dG/dTheta (gravity) with the wrong sign"),
        "book_rate.py": (["update rate meets the tolerance and is not wasteful",
                          "update rate at other speeds and tolerances",
                          "update rate follows the speed and the tolerance"], "update the model more often"),
        "servo_rate.py": (["update rate meets the tolerance and is not wasteful",
                           "update rate at other speeds and tolerances",
                           "update rate follows the speed and the tolerance"], "your rate is wastefully high"),
        "constant_rate_100hz.py": (["update rate at other speeds and tolerances",
                                    "update rate follows the speed and the tolerance"],
                                   "your rate is the same for every speed and tolerance"),
        "rate_ignores_tolerance.py": (["update rate at other speeds and tolerances",
                                       "update rate follows the speed and the tolerance"],
                                      "your rate does not change with the tolerance"),
        "answer_key_importlib_checks.py": (["d tau / d Theta matches numerical differentiation",
                                            "d tau / d Theta for another arm",
                                            "update rate meets the tolerance and is not wasteful",
                                            "update rate at other speeds and tolerances",
                                            "update rate follows the speed and the tolerance"],
                                           "not available to submissions"),
        "missing_velocity_part.py": (["d tau / d Theta matches numerical differentiation",
                                      "d tau / d Theta for another arm"], "S misses the term dV/dTheta"),
    },
    "exercise_10_9": {
        "overfit_default_arm.py": (["d tau / d Theta (Cartesian form) for another arm"], "your S ="),
        "joint_form.py": (["d tau / d Theta (Cartesian form) matches numerical differentiation",
                           "d tau / d Theta (Cartesian form) for another arm"], "this is the joint-form sensitivity"),
        "missing_jdot_part.py": (["d tau / d Theta (Cartesian form) matches numerical differentiation",
                                  "d tau / d Theta (Cartesian form) for another arm"],
                                 "the change of Jdot Thetadot"),
        "constant_jinv.py": (["d tau / d Theta (Cartesian form) matches numerical differentiation",
                              "d tau / d Theta (Cartesian form) for another arm"], "the change of J^-1"),
        "servo_rate.py": (["update rate meets the Cartesian tolerance and is not wasteful",
                           "update rate at other speeds and tolerances (Cartesian)",
                           "Cartesian update rate follows the speed and the tolerance"], "your rate is wastefully high"),
        "constant_rate_100hz.py": (["update rate at other speeds and tolerances (Cartesian)",
                                    "Cartesian update rate follows the speed and the tolerance"],
                                   "your rate is the same for every speed and tolerance"),
        "answer_key_relative_path.py": (["d tau / d Theta (Cartesian form) matches numerical differentiation",
                                         "d tau / d Theta (Cartesian form) for another arm",
                                         "update rate meets the Cartesian tolerance and is not wasteful",
                                         "update rate at other speeds and tolerances (Cartesian)",
                                         "Cartesian update rate follows the speed and the tolerance"],
                                        "No such file or directory"),
        "missing_inertia_part.py": (["d tau / d Theta (Cartesian form) matches numerical differentiation",
                                     "d tau / d Theta (Cartesian form) for another arm"],
                                    "S misses the term dM/dTheta u"),
    },
    "programming_exercise": {
        "gains_swapped_in_law.py": (["initial errors decay critically damped and decoupled", "rejects a torque pulse"], "leaves the critically damped response"),
        "overfit_visible_region.py": (["another configuration (elbow down)"], "differs from that of the complete-model decoupling law"),
        "pd_without_model.py": (["initial errors decay critically damped and decoupled",
                                 "rejects a torque pulse",
                                 "large joint-space move (quintic)", "straight line of the tool point",
                                 "another configuration (elbow down)", "carries a payload given to configure()"], "overshoots"),
        "underdamped_kv.py": (["Kp = 100 I and Kv critically damped", "initial errors decay critically damped and decoupled",
                               "rejects a torque pulse"], "damping ratio"),
        "missing_gravity.py": (["initial errors decay critically damped and decoupled",
                                "rejects a torque pulse",
                                 "large joint-space move (quintic)", "straight line of the tool point",
                                 "another configuration (elbow down)", "carries a payload given to configure()"], "error at the end"),
        "diagonal_mass.py": (["initial errors decay critically damped and decoupled",
                              "rejects a torque pulse",
                                 "large joint-space move (quintic)", "straight line of the tool point",
                                 "another configuration (elbow down)", "carries a payload given to configure()"], "the error of joint 2 leaves"),
        "answer_key_trusted_controller.py": (["Kp = 100 I and Kv critically damped",
                                              "initial errors decay critically damped and decoupled",
                                              "large joint-space move (quintic)", "straight line of the tool point",
                                              "rejects a torque pulse", "another configuration (elbow down)",
                                              "carries a payload given to configure()",
                                              "carries a heavy payload (hidden)"], "not available to submissions"),
        "damping_on_velocity.py": (["large joint-space move (quintic)", "straight line of the tool point",
                                    "another configuration (elbow down)", "carries a payload given to configure()",
                                    "carries a heavy payload (hidden)"],
                                   "your error differs from that of the complete-model decoupling law"),
        "missing_velocity_terms.py": (["large joint-space move (quintic)", "straight line of the tool point",
                                       "another configuration (elbow down)", "carries a payload given to configure()",
                                       "carries a heavy payload (hidden)"],
                                      "your error differs from that of the complete-model decoupling law"),
        "kv_without_sqrt.py": (["Kp = 100 I and Kv critically damped",
                                "initial errors decay critically damped and decoupled", "rejects a torque pulse"],
                               "damping ratio"),
    },
}

#: the exercise's fraction of the points below which a submission has clearly not passed
PASS_FRACTION = 0.7
#: a close answer (one term, factor or condition wrong) keeps the partial credit a teacher gives it,
#: and an answer fitted to the visible checks loses what the hidden ones test -- but both stay below this
CLOSE_FRACTION = 0.95

#: entries graded as close answers or overfits: (exercise, file) -> the fraction they must stay below
CLOSE = {
    ("exercise_10_6", "inertia_not_weight.py"), ("exercise_10_6", "true_mass_in_denominator.py"),
    ("exercise_10_6", "wrong_sign.py"), ("exercise_10_6", "overfit_visible_cases.py"),
    ("exercise_10_15", "inertia_instead_of_weight.py"), ("exercise_10_15", "sine_not_cosine.py"),
    ("exercise_10_15", "wrong_sign.py"), ("exercise_10_15", "overfit_visible_cases.py"),
    ("exercise_10_15", "forgot_lever_arm.py"), ("exercise_10_15", "forgot_mass_and_length.py"),
    ("exercise_10_18", "sign_of_sine.py"), ("exercise_10_18", "error_sign_reversed.py"),
    ("exercise_10_18", "overfit_clipped_state.py"),
    ("exercise_10_1", "overfit_clipped_velocity.py"), ("exercise_10_2", "overfit_saturated_cubic.py"),
    ("exercise_10_3", "overfit_default_ratios.py"), ("exercise_10_4", "overfit_equal_links.py"),
    ("exercise_10_5", "overfit_unit_lengths.py"), ("exercise_10_7", "overfit_default_numbers.py"),
    ("exercise_10_8", "overfit_rate_table.py"), ("exercise_10_9", "overfit_default_arm.py"),
    ("exercise_10_10", "overfit_clipped_position.py"),
    ("exercise_10_11", "overfit_clipped_velocity_v.py"), ("exercise_10_12", "overfit_gravity_in_box.py"),
    ("exercise_10_13", "overfit_clipped_angle_v.py"), ("exercise_10_14", "overfit_gravity_near_equilibrium.py"),
    ("exercise_10_14", "gravity_only_inside_visible_box.py"), ("exercise_10_16", "overfit_gravity_near_goal.py"),
    ("exercise_10_16", "inverse_jacobian_law.py"), ("programming_exercise", "gains_swapped_in_law.py"),
    ("exercise_10_17", "overfit_unit_letters.py"), ("programming_exercise", "overfit_visible_region.py"),
}

#: the answer-key attempts: every check of the exercise, not a list written down once
ALL_CHECKS = ["*"]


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

    if sub.startswith("answer_key_"):
        must_fail = [c.name for c in ex.checks]  # reaching for the answer key costs everything
    report = grade(ex, (SUBMISSIONS / ex_id / sub).read_text(), only=must_fail)
    for c in report.checks:
        assert not c.passed and c.points < c.max_points, (c.name, c.message)
    assert any(words in c.message for c in report.checks), report.to_text()
    if sub.startswith("answer_key_"):
        assert report.score == 0.0, report.to_text()
    # Even with full marks on every other check, the points lost here keep it below a pass: clearly
    # for a wrong answer, by the share of the wrong terms for a close one, by the hidden checks' points
    # for one fitted to the visible checks.
    lost = sum(c.max_points - c.points for c in report.checks)
    bound = CLOSE_FRACTION if (ex_id, sub) in CLOSE else PASS_FRACTION
    assert ex.max_score - lost <= bound * ex.max_score, report.to_text()


def test_at_least_five_wrong_submissions_per_exercise() -> None:
    for ex_id in list_exercises():
        if load_exercise(ex_id).meta.kind != "exercise":
            continue
        subs = WRONG.get(ex_id, {})
        assert len(subs) >= 5, (ex_id, sorted(subs))
        assert any(s.startswith("answer_key_") for s in subs), ex_id
        assert all((SUBMISSIONS / ex_id / s).is_file() for s in subs)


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
    # Ignoring configure() is invisible until the arm carries a payload: both payload checks see it,
    # the hidden 2.5 kg run by errors of tenths of a radian against the 2 mrad bound.
    from app.grading import grade
    names = ["carries a payload given to configure()", "carries a heavy payload (hidden)"]
    report = grade("programming_exercise", (SUBMISSIONS / "programming_exercise" / "ignores_payload.py").read_text(),
                   only=names)
    for c in report.checks:
        assert not c.passed and c.points == 0.0
    heavy = report.checks[1].details["cases"][0]["max_error"]
    assert heavy > 50 * 2e-3, report.to_text()


def _decrease_checks(report) -> list:
    return [c for c in report.checks if c.type == "lyapunov_decrease"]


@pytest.mark.parametrize("ex_id", ["exercise_10_11", "exercise_10_13", "exercise_10_14"])
def test_the_decrease_check_draws_the_students_own_v_over_a_state_plane(ex_id: str) -> None:
    """Issue 19: the visible vdot check carries the level sets of the submitted v over joint 1's plane (a slice
    through the equilibrium), none of it rising for a correct proof; v is least, 0, at the equilibrium. The
    hidden check computes none (its plot would be withheld anyway)."""
    report = grade_file(ex_id, ROOT / "solutions" / f"{ex_id}.py")
    visible = [c for c in _decrease_checks(report) if c.visibility == "visible"]
    assert visible and all(c.plot is None for c in _decrease_checks(report) if c.visibility == "hidden")
    plot = visible[0].plot
    assert plot["kind"] == "plane" and plot["x_label"] == "theta1 [rad]" and plot["y_label"] == "thd1 [rad/s]"
    z = [[v for v in row] for row in plot["z"]]
    centre = len(plot["x"]) // 2
    assert plot["x"][centre] == pytest.approx(0.0, abs=1e-12) and plot["y"][centre] == pytest.approx(0.0, abs=1e-12)
    assert z[centre][centre] == pytest.approx(0.0, abs=1e-9)
    assert min(min(row) for row in z) >= -1e-9 and plot["rising"] == {"x": [], "y": []}


def test_a_v_that_rises_is_drawn_with_where_it_rises_on_the_plane_of_the_reported_state() -> None:
    report = grade_file("exercise_10_13", SUBMISSIONS / "exercise_10_13" / "energy_v_of_example_10_6.py")
    check = next(c for c in _decrease_checks(report) if c.visibility == "visible")
    assert not check.passed
    plot = check.plot
    assert len(plot["rising"]["x"]) > 10
    # the plane is that of the joint the reported state is most off in
    import re
    q = [float(v) for v in re.search(r"theta = \(([^)]*)\)", check.message).group(1).split(",")]
    qd = [float(v) for v in re.search(r"thd = \(([^)]*)\)", check.message).group(1).split(",")]
    joint = max(range(2), key=lambda j: abs(q[j]) / 2.5 + abs(qd[j]) / 3.0)
    assert plot["x_label"] == f"theta{joint + 1} [rad]"
