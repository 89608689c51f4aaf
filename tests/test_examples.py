"""The worked examples 10.1-10.6: the loader, and the physics each demonstration teaches."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from app.analysis.lyapunov import pd_gravity_lyapunov
from app.dynamics import get_model
from app.grading import list_exercises
from app.grading.checks import expected_critically_damped
from app.grading.examples import Example, ExampleNotFound, list_examples, load_example
from app.sim.scenario import Scenario, run_scenario

IDS = [f"example_10_{k}" for k in range(1, 7)]


def _run(ex_id: str):
    doc = load_example(ex_id).scenario()
    res = run_scenario(Scenario.model_validate(doc))
    assert res.ok, res.message
    return doc, res


def test_loader_lists_the_six_examples_and_not_as_exercises() -> None:
    assert list_examples() == IDS
    assert not set(IDS) & set(list_exercises())
    for ex_id in IDS:
        ex = load_example(ex_id)
        assert isinstance(ex, Example)
        assert ex.meta.id == ex_id and ex.meta.kind == "example"
        assert ex.meta.number == ex_id.removeprefix("example_").replace("_", ".")
        assert ex.meta.section in ("10.2", "10.7")
        text = ex.statement()
        assert "$" in text and "What to try" in text
        doc = ex.scenario()
        assert isinstance(doc, dict) and doc is not ex.scenario()  # a fresh copy each time


@pytest.mark.parametrize("bad", ["example_10_99", "exercise_10_1", "../example_10_1", ""])
def test_unknown_example_is_a_lookup_error(bad: str) -> None:
    with pytest.raises(ExampleNotFound) as info:
        load_example(bad)
    assert isinstance(info.value, LookupError) and "example_10_1" in str(info.value)


def test_bad_example_folder_names_the_field(tmp_path) -> None:
    folder = tmp_path / "example_10_9"
    folder.mkdir()
    (folder / "example.toml").write_text('[example]\nid = "example_10_9"\nnumber = "10.9"\nsection = "10.7"\n')
    with pytest.raises(ValueError, match="example.title"):
        load_example("example_10_9", root=tmp_path)
    (folder / "example.toml").write_text('[example]\nid = "example_10_9"\nnumber = "10.9"\ntitle = "t"\n'
                                         'section = "10.7"\n')
    (folder / "scenario.json").write_text('{"model": {"name": "no_such_model"}}')
    with pytest.raises(ValueError, match="model"):
        load_example("example_10_9", root=tmp_path).scenario()


# Examples 10.1-10.3: the model-based portion cancels the nonlinearity, so the error follows the
# critically damped response (e0 + (ed0 + w e0) t) exp(-w t), w = sqrt(k_CL). Measured deviation
# 8.2e-4 (10.1), 7.0e-4 (10.2), 4.6e-4 (10.3) m or rad: the 1 kHz zero-order hold; 2e-3 is a
# 2.4x margin, while a wrong model (below) misses by centimetres.
@pytest.mark.parametrize("ex_id,w", [("example_10_1", 4.0), ("example_10_2", 4.0), ("example_10_3", 5.0)])
def test_partitioned_examples_are_critically_damped(ex_id: str, w: float) -> None:
    doc, res = _run(ex_id)
    assert doc["controller"]["name"] == "partitioned"
    expect = expected_critically_damped(res.t, res.error[0], res.error_dot[0], w)
    assert np.max(np.abs(res.error - expect)) < 2e-3
    assert abs(res.error[-1, 0]) < 1e-3


def test_example_10_1_without_the_cubic_term_is_not_critically_damped() -> None:
    doc = load_example("example_10_1").scenario()
    doc["model_estimate"] = {"params": {"q_cubic": 0.0}}
    res = run_scenario(Scenario.model_validate(doc))
    expect = expected_critically_damped(res.t, res.error[0], res.error_dot[0], 4.0)
    assert np.max(np.abs(res.error - expect)) > 0.05


def test_example_10_2_without_the_friction_model_sticks_short_of_the_goal() -> None:
    doc = load_example("example_10_2").scenario()
    doc["model_estimate"] = {"params": {"b_c": 0.0}}
    res = run_scenario(Scenario.model_validate(doc))
    # It sticks where |kp e| <= b_c: within 0.5 / 16 = 3.1 cm, and clearly off the goal.
    assert 5e-3 < abs(res.error[-1, 0]) <= 0.5 / 16 + 1e-3


def test_example_10_4_weighted_norm_shrinks_exponentially() -> None:
    doc, res = _run("example_10_4")
    p = doc["model"]["params"]
    f = np.array([[0.0, 1.0], [-p["k"] / p["m"], -p["b"] / p["m"]]])
    big_p = scipy.linalg.solve_continuous_lyapunov(f.T, -np.eye(2))
    t = np.real(scipy.linalg.sqrtm(big_p))
    a = -t @ f @ np.linalg.inv(t)
    lam = float(np.min(np.linalg.eigvalsh(0.5 * (a + a.T))))
    assert lam > 0.4  # A is positive definite in the weighted coordinates (0.409)
    # In (x, xd) itself it is not: the symmetric part of -F has a zero on its diagonal.
    assert np.min(np.linalg.eigvalsh(-0.5 * (f + f.T))) <= 0
    x = np.hstack([res.q, res.qd]) @ t.T
    norm = np.linalg.norm(x, axis=1)
    assert np.all(np.diff(norm) < 0)  # vdot = -X^T A X < 0: |X| falls at every tick
    # |X(t)| <= |X(0)| exp(-lambda t) (eq. 10.38 with X^T A X >= lambda |X|^2); RK4 error is ~1e-12.
    assert np.all(norm <= norm[0] * np.exp(-lam * res.t) + 1e-9)


def test_example_10_5_energy_never_rises_and_reaches_zero() -> None:
    doc, res = _run("example_10_5")
    p = doc["model"]["params"]
    assert p["m"] == 1.0 and p["b_c"] == 0.0
    x, xd = res.q[:, 0], res.qd[:, 0]
    v = 0.5 * xd**2 + 0.5 * p["k"] * x**2 + 0.25 * p["q_cubic"] * x**4  # eq. 10.41
    # Open loop: no sampling effect, only RK4 error (measured rise 0; 1e-10 of v0 allowed).
    assert np.max(np.diff(v)) <= 1e-10 * v[0]
    assert v[-1] < 1e-3 * v[0]
    # vdot = -xd b(xd) (eq. 10.42): zero at the turning points, negative in between.
    vdot = np.gradient(v, res.t)
    assert np.max(np.abs(vdot + p["b"] * xd**2)) < 1e-3 * np.max(np.abs(vdot))


def test_example_10_5_with_coulomb_friction_gets_stuck() -> None:
    doc = load_example("example_10_5").scenario()
    doc["model"]["params"]["b_c"] = 0.5
    res = run_scenario(Scenario.model_validate(doc))
    x = res.q[-1, 0]
    assert abs(x) > 1e-2 and abs(x + 3 * x**3) <= 0.5 + 1e-3  # rests where |k(x)| <= b_c


def test_example_10_6_lyapunov_function_decreases_to_zero() -> None:
    doc, res = _run("example_10_6")
    params = doc["controller"]["params"]
    model = get_model("two_link_arm", doc["model"]["params"])
    q_d = np.array(doc["trajectory"]["q"])
    v = pd_gravity_lyapunov(model, res.q, res.qd, q_d, np.array(params["kp"]))
    # Non-increasing up to the 1 kHz sampling effect (measured 1.2e-8 of v(0)).
    assert np.max(np.diff(v)) <= 1e-6 * v[0]
    assert v[-1] < 1e-6 * v[0]
    # vdot = -qd^T Kd qd (eq. 10.48), to the differencing error of the 1 ms samples.
    vdot = np.gradient(v, res.t)
    expect = -np.sum(np.array(params["kd"]) * res.qd**2, axis=1)
    assert np.max(np.abs(vdot - expect)[1:-1]) < 1e-2 * np.max(np.abs(expect))
    assert np.max(np.abs(res.error[-1])) < 1e-3


# -- the grader's trusted laws of Exercises 10.11-10.16 (app/grading/checks_lyapunov.py) ---------------
def test_trusted_lyapunov_laws_match_the_control_layer() -> None:
    """The grader's laws equal app/control's regulators (exact model) and the transpose-Jacobian law."""
    from app.control import CONTROLLERS
    from app.grading.checks_lyapunov import trusted_law

    arm = get_model("two_link_arm")
    hat = arm.with_params(m1=1.5, m2=1.4)
    rng = np.random.default_rng(0)
    goal = np.array([-0.20115044679716954, 1.7517827780414443])
    zero = np.zeros(2)
    for _ in range(5):
        q, qd = rng.uniform(-2, 2, 2), rng.uniform(-2, 2, 2)
        for law, ctl, kp, kv in (("exercise_10_11", "exercise_10_11", [40.0, 20.0], 10.0),
                                 ("exercise_10_13", "exercise_10_13", [50.0, 50.0], 14.0)):
            c = CONTROLLERS.get(ctl)(arm, {"kp": kp, "kv": kv})
            assert np.allclose(trusted_law(law, arm, None, kp, [kv, kv])(q, qd), c(0.0, q, qd, zero, zero, zero),
                               rtol=1e-12, atol=1e-12)
        c = CONTROLLERS.get("transpose_jacobian")(arm, {"kp": 300.0, "kv": 30.0})
        assert np.allclose(trusted_law("exercise_10_16", arm, None, [300.0] * 2, [30.0] * 2, goal)(q, qd),
                           c(0.0, q, qd, goal, zero, zero), rtol=1e-12, atol=1e-12)
        # 10.12 / 10.14: M-hat in the damping (and in the whole PD for 10.14), the TRUE gravity.
        m_hat = hat.mass_matrix(q)
        assert np.allclose(trusted_law("exercise_10_12", arm, hat, [40.0, 20.0], [10.0] * 2)(q, qd),
                           -np.array([40.0, 20.0]) * q - m_hat @ (10.0 * qd) + arm.gravity(q))
        assert np.allclose(trusted_law("exercise_10_14", arm, hat, [50.0] * 2, [14.0] * 2)(q, qd),
                           -m_hat @ (50.0 * q + 14.0 * qd) + arm.gravity(q))
