"""The pages in a real browser: home page, playground run, 3-D scene, plots, errors, compare, share.

Screenshots of each page at 1280x800 and 800 px wide are saved to
tests/browser/artifacts/ for a person to look at.
"""

from __future__ import annotations

import json

import pytest

from browser_support import painted, wait_js

#: Generous: a run of the programming exercise takes ~1-5 s on 2 busy cores; the 3-D animation ~1 s more.
RUN_TIMEOUT_MS = 90_000


def _run(page, count: int) -> None:
    page.click("#run")
    # while it runs: the button is disabled and a spinner shows (the page itself stays responsive)
    assert page.evaluate("document.getElementById('run').disabled || Number(document.body.dataset.runs || 0) >= %d" % count)
    wait_js(page, f"Number(document.body.dataset.runs || 0) >= {count}", timeout=RUN_TIMEOUT_MS)


def _open_playground(page, url: str) -> None:
    page.goto(url)
    wait_js(page, "document.body.dataset.ready === '1' && window.lab && window.lab.view", timeout=30_000)


def test_home_page_lists_sections(page, server, artifacts):
    page.goto(f"{server}/")
    page.wait_for_selector("body[data-ready='1'] [data-section='10.9']")
    sections = page.eval_on_selector_all("[data-section]", "els => els.map(e => e.dataset.section)")
    assert [f"10.{i}" for i in range(1, 10)] == sections[:9]
    # the exercises that exist under exercises/ are listed with a status
    assert page.locator("[data-exercise='programming_exercise']").count() == 1
    assert "not tried" in page.inner_text("[data-exercise='exercise_10_1']")
    page.screenshot(path=str(artifacts / "home-1280.png"), full_page=True)
    page.set_viewport_size({"width": 800, "height": 900})
    page.screenshot(path=str(artifacts / "home-800.png"), full_page=True)
    assert not page.console_errors, page.console_errors


@pytest.mark.timing  # a wall-clock goal: deselected by default, run with pytest -m timing
def test_home_page_usable_within_goal(page, server):
    """The goal: usable within 1.5 s in headless Chromium, measured in the page from navigation start
    to the chapter map drawn (about 0.3 s on an idle machine, 0.5 s with the two cores loaded)."""
    # warm the browser's renderer and the connection first: the measure is the page, not Chromium's start-up
    page.goto(f"{server}/api/health")
    page.goto(f"{server}/")
    page.wait_for_selector("body[data-ready='1'] [data-section='10.9']")
    ready_ms = float(page.evaluate("document.body.dataset.readyMs"))
    print(f"home page: usable {ready_ms:.0f} ms after navigation start")
    assert ready_ms < 1500, f"home page took {ready_ms:.0f} ms"


def test_every_control_has_a_label(page, server):
    _open_playground(page, f"{server}/playground")
    unlabelled = page.evaluate("""() => [...document.querySelectorAll('input, select, textarea')]
        .filter(e => !e.closest('.dg'))  // meshcat's own (hidden) dat.GUI panel
        .filter(e => !(e.labels && e.labels.length) && !e.getAttribute('aria-label'))
        .map(e => e.id || e.outerHTML.slice(0, 80))""")
    assert unlabelled == []
    # keyboard: Tab from the top reaches the Run button without the mouse
    page.focus("#preset")
    for _ in range(200):
        if page.evaluate("document.activeElement && document.activeElement.id") == "run":
            break
        page.keyboard.press("Tab")
    assert page.evaluate("document.activeElement.id") == "run"


def test_playground_run_compare_share(page, server, artifacts, browser):
    _open_playground(page, f"{server}/playground#preset=programming_exercise")
    # before a run the plant is drawn from /api/viz/scene
    wait_js(page, "window.lab.view.viewer.scene_tree.find(['lab','robot']).children['link1'] !== undefined")
    _run(page, 1)
    tree = page.evaluate("""() => {
        const t = window.lab.view.viewer.scene_tree;
        return {robot: Object.keys(t.find(['lab','robot']).children).sort(),
                ghost: Object.keys(t.find(['lab','ghost']).children).sort(),
                paths: Object.keys(t.find(['lab','paths']).children).sort()}; }""")
    assert tree["robot"] == ["link1", "link2", "link3", "tool"]
    assert tree["ghost"] == ["link1", "link2", "link3", "tool"]
    assert tree["paths"] == ["actual", "desired"]
    # the animation plays: its time advances
    t1 = page.evaluate("window.lab.view.time")
    wait_js(page, "t => window.lab.view.time > t", arg=t1, timeout=10_000)
    # the error plot has the three joint errors and the ideal response, with data
    traces = page.evaluate("document.getElementById('plot-error').data.map(d => [d.name, d.x.length])")
    assert len(traces) >= 6 and all(n > 100 for _, n in traces), traces
    page.evaluate("window.lab.view.seek(2.5)")
    painted(page)
    page.screenshot(path=str(artifacts / "playground-run-1280.png"), full_page=True)

    # downloads: the data CSV, and the standalone 3-D page, which plays offline from a file:// URL
    with page.expect_download() as dl:
        page.click("#dl-csv")
    csv_path = artifacts / "run.csv"
    dl.value.save_as(str(csv_path))
    header = csv_path.read_text().splitlines()[0].split(",")
    assert header[:2] == ["t", "q_theta1"] and "tau_theta3" in header and "ideal_error_theta1" in header
    with page.expect_download() as dl:
        page.click("#dl-html")
    html_path = artifacts / "animation.html"
    dl.value.save_as(str(html_path))
    offline = page.context.new_page()
    offline.goto(html_path.as_uri())
    offline.wait_for_function("typeof viewer !== 'undefined' && viewer.animator.actions.length > 0", timeout=20_000)
    offline.close()

    # share: the URL hash carries the scenario; opening it reproduces the form
    shared = page.url
    assert "#s=" in shared
    scenario_a = json.loads(page.evaluate("JSON.stringify(window.lab.buildScenario())"))
    assert scenario_a["controller"] == {"name": "computed_torque", "params": {"kp": 100, "kv": 20}}
    other = page.context.new_page()
    _open_playground(other, shared)
    scenario_b = json.loads(other.evaluate("JSON.stringify(window.lab.buildScenario())"))
    assert scenario_b == scenario_a
    # ... and runs it: the plots are not left empty ("No run yet")
    wait_js(other, "Number(document.body.dataset.runs || 0) >= 1", timeout=RUN_TIMEOUT_MS)
    assert other.evaluate("document.getElementById('plot-error').data.length") >= 3
    assert other.input_value("#preset") == ""  # a shared scenario is not a preset
    other.close()

    assert not page.console_errors, page.console_errors
    # a bad input gets a readable message next to its field (Chromium logs the 422 response itself)
    page.fill("[data-path='controller.params.kp']", "-5")
    page.click("#run")
    page.wait_for_selector("[data-field='controller.params.kp'].invalid", timeout=30_000)
    msg = page.inner_text("[data-field='controller.params.kp'] .error")
    assert "> 0" in msg, msg
    assert page.is_visible("#form-error")
    page.screenshot(path=str(artifacts / "playground-error-1280.png"), full_page=True)

    # compare (off by default): run B = PID with the same gains; run A (computed torque) stays in the plots and
    # the table
    assert not page.is_checked("#compare")
    page.check("#compare")
    page.select_option("#controller-name", "pid")
    page.fill("[data-path='controller.params.kp']", "100")
    page.fill("[data-path='controller.params.kv']", "20")
    _run(page, 2)
    heads = page.eval_on_selector_all("#metrics th", "els => els.map(e => e.textContent)")
    assert any("A (previous): computed_torque" in h for h in heads) and any("B (latest): pid" in h for h in heads), heads
    names = page.evaluate("document.getElementById('plot-error').data.map(d => d.name)")
    assert any(n.startswith("A ") for n in names) and any(n.startswith("B ") for n in names), names
    page.evaluate("window.lab.view.seek(2.5)")
    painted(page)
    page.screenshot(path=str(artifacts / "playground-compare-1280.png"), full_page=True)
    page.set_viewport_size({"width": 800, "height": 900})
    painted(page)
    page.screenshot(path=str(artifacts / "playground-compare-800.png"), full_page=True)
    unexpected = [e for e in page.console_errors if "status of 422" not in e]
    assert not unexpected, unexpected


def _share_hash(doc: dict) -> str:
    import base64

    return base64.urlsafe_b64encode(json.dumps(doc).encode()).decode().rstrip("=")


def test_playground_adaptive_estimates_cursor_and_damping_map(page, server, artifacts):
    # adaptive computed torque (Section 10.9) with a wrong m2 in the controller's model
    doc = {"model": {"name": "two_link_arm"}, "model_estimate": {"params": {"m2": 2.0}},
           "controller": {"name": "adaptive_computed_torque", "params": {"kp": 100, "kv": 20, "gamma": 0.5}},
           "trajectory": {"type": "sinusoid", "offset": [0.3, -0.5], "amplitude": [0.5, 0.4], "frequency": 0.5},
           "duration": 2.0, "servo_rate": 1000}
    _open_playground(page, f"{server}/playground#s={_share_hash(doc)}")
    wait_js(page, "Number(document.body.dataset.runs || 0) >= 1", timeout=RUN_TIMEOUT_MS)  # a shared link runs
    # the estimates are plotted with the regressor's parameter names
    page.wait_for_selector("#adapt-box:not([hidden])")
    names = page.evaluate("document.getElementById('plot-adapt').data.map(d => d.name)")
    assert names == ["m1_plus_m2", "m2"], names
    # the estimate of m2 moves from the wrong 2.0 (the plant has 1.0)
    m2 = page.evaluate("document.getElementById('plot-adapt').data[1].y")
    assert abs(m2[0] - 2.0) < 1e-6 and abs(m2[-1] - 2.0) > 0.05, (m2[0], m2[-1])
    # the linked time cursor follows the 3-D view
    page.evaluate("window.lab.view.seek(1.25)")
    wait_js(page, """(() => { const s = document.getElementById('plot-error').layout.shapes;
        return s && s.length === 1 && Math.abs(s[0].x0 - 1.25) < 0.02; })()""", timeout=10_000)
    # the damping map: computed torque keeps zeta = 1 everywhere (eq. 10.18)
    wait_js(page, "document.body.dataset.damping === '1'", timeout=30_000)
    z = page.evaluate("document.getElementById('plot-damping').data[0].z.flat()")
    assert len(z) == 21 * 21 and min(z) > 0.999 and max(z) < 1.001
    # PID with the same gains: fixed torque gains, the damping moves with M(q) (eq. 10.19)
    page.select_option("#controller-name", "pid")
    page.fill("[data-path='controller.params.kp']", "100")
    page.fill("[data-path='controller.params.kv']", "20")
    page.evaluate("document.body.dataset.damping = ''")
    page.click("#damping-run")
    wait_js(page, "document.body.dataset.damping === '1'", timeout=30_000)
    z = page.evaluate("document.getElementById('plot-damping').data[0].z.flat()")
    assert max(z) - min(z) > 0.05, (min(z), max(z))
    page.screenshot(path=str(artifacts / "playground-adaptive-damping-1280.png"), full_page=True)
    assert not page.console_errors, page.console_errors


def test_shared_link_the_forms_cannot_show_gets_a_message_not_a_broken_page(page, server):
    """A valid API scenario with a Cartesian path (no form for it) loads the programming exercise and says why."""
    doc = {"model": {"name": "two_link_arm"}, "controller": {"name": "cartesian_decoupling", "params": {"k_cl": 100}},
           "trajectory": {"type": "cartesian", "path": {"type": "cartesian_circle", "center": [0.45, 0.35],
                                                        "radius": 0.15, "duration": 2.0}}, "duration": 2.0}
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    _open_playground(page, f"{server}/playground#s={_share_hash(doc)}")
    assert page.is_visible("#form-error")
    assert 'no trajectory "cartesian"' in page.inner_text("#form-error")
    assert page.input_value("#controller-name") == "computed_torque" and errors == []


def test_playground_live_mode_asks_only_for_what_it_shows(page, server):
    """Live mode runs on every change with ?fields= naming what the plots and the metrics table draw (no
    frames, no qd, qdd, qd_d); the 3-D motion is fetched only when Play asks for it. A run asks for no frames
    either (the 3-D view is drawn by /api/viz/animation)."""
    sims: list[str] = []
    anims: list[str] = []
    page.on("request", lambda r: sims.append(r.url) if "/api/simulations" in r.url else
            anims.append(r.url) if "/api/viz/animation" in r.url else None)
    _open_playground(page, f"{server}/playground#preset=programming_exercise")
    _run(page, 1)
    assert len(sims) == 1 and "fields=" in sims[0] and "frames" not in sims[0], sims
    assert len(anims) == 1
    page.check("#live")
    page.check("#compare")
    page.fill("[data-path='controller.params.kp']", "400")
    page.fill("[data-path='controller.params.kv']", "40")
    wait_js(page, "Number(document.body.dataset.liveRuns || 0) >= 1", timeout=RUN_TIMEOUT_MS)
    live = sims[1:]
    assert live and all(u.endswith("/api/simulations?fields=t,q,q_d,error,tau,signals,metrics,overlays")
                        for u in live), live
    body = json.loads(page.evaluate("JSON.stringify(window.lab.runs.B.response)"))
    assert "frames" not in body and "qdd" not in body and "qd" not in body and len(body["t"]) == 400
    assert sorted(body) == sorted(["status", "message", "t_stop", "servo_rate", "points", "engine", "model", "t", "q",
                                   "q_d", "error", "tau", "signals", "metrics", "ideal_error", "lyapunov"])
    # the plots and the table follow: B is the live run of the last change (kp = 400, kv = 40), A the run before
    # it. Each fill may start its own live run (when the page is slow the two fall outside one debounce), so the
    # wait is for the last one: after it nothing else is coming that could make the 3-D motion stale again.
    wait_js(page, "window.lab.runs.B.live && window.lab.runs.B.scenario.controller.params.kp === 400"
                  " && window.lab.runs.B.scenario.controller.params.kv === 40", timeout=30_000)
    heads = page.eval_on_selector_all("#metrics th", "els => els.map(e => e.textContent)")
    assert any("A (previous)" in h for h in heads), heads
    assert len(anims) == 1  # no 3-D motion fetched for a live run ...
    page.click("#play")     # ... until the 3-D view asks
    wait_js(page, "window.lab.animStale === false", timeout=30_000)
    assert len(anims) == 2
    assert not page.console_errors, page.console_errors


def test_live_tuning_after_one_run_sliders_cancel_and_the_phase_portrait(page, server, artifacts):
    """Issue 19: after one cheap run, changing Kv re-simulates by itself (no click) within 3 s; the gains have
    sliders; a run can be cancelled; the phase portrait (e against e_dot) is drawn with the ideal response."""
    _open_playground(page, f"{server}/playground#preset=programming_exercise")
    assert page.input_value("#preset") == "programming_exercise"  # the preset box says what is loaded
    _run(page, 1)
    assert page.is_checked("#live"), page.inner_text("#status")  # switched on by the cheap run
    assert "Simulating" not in page.inner_text("#status")  # the clock stopped writing when the run came back
    phase = page.evaluate("document.getElementById('plot-phase').data.map(d => [d.name, d.x.length])")
    assert sum(1 for n, k in phase if n.startswith("ideal ") and k > 100) == 3, phase
    assert sum(1 for n, k in phase if not n.startswith("ideal ") and k > 100) == 3, phase
    # Kv through its slider: the field follows, and a live run follows without a click
    slider = page.locator("[data-field='controller.params.kv'] input[type=range]")
    assert slider.count() == 1 and float(slider.get_attribute("max")) >= 4 * 20
    before = int(page.evaluate("Number(document.body.dataset.liveRuns || 0)"))
    slider.evaluate("s => { s.value = '8'; s.dispatchEvent(new Event('input', {bubbles: true})); }")
    assert page.input_value("[data-path='controller.params.kv']") == "8"
    wait_js(page, f"Number(document.body.dataset.liveRuns || 0) > {before}", timeout=3_000)
    wait_js(page, "window.lab.runs.B.scenario.controller.params.kv === 8", timeout=3_000)
    # the underdamped run (kv 8 < 2 sqrt(100)) overshoots: its error changes sign, as the ideal one does
    e = page.evaluate("window.lab.runs.B.response.error.map(r => r[0])")
    assert min(e) < 0 < max(e), (min(e), max(e))
    painted(page)
    page.screenshot(path=str(artifacts / "playground-live-1280.png"), full_page=True)
    # Cancel: a run that does not come back (the test holds the request: however fast the server, the page
    # must give the user a way out) is stopped from the page, which is usable again at once
    page.uncheck("#live")
    held: list = []
    page.route("**/api/simulations?*", lambda route: held.append(route))  # never answered
    try:
        page.click("#run")
        page.wait_for_selector("#cancel:not([hidden])", timeout=10_000)
        wait_js(page, "document.getElementById('status').textContent.includes('Simulating')", timeout=10_000)
        page.click("#cancel")
        wait_js(page, "document.getElementById('status').textContent.includes('Cancelled')", timeout=10_000)
        assert page.is_hidden("#cancel") and not page.is_disabled("#run") and held
    finally:
        page.unroute("**/api/simulations?*")
    assert not page.is_checked("#live")  # turned off by the user: the next runs leave it off
    page.set_viewport_size({"width": 390, "height": 844})
    # on a phone (one column, the form first) a run ends with the 3-D view and the plots on screen
    runs = int(page.evaluate("Number(document.body.dataset.runs || 0)"))
    page.evaluate("window.scrollTo(0, 0)")
    _run(page, runs + 1)
    top = page.evaluate("document.getElementById('viewer').closest('section').getBoundingClientRect().top")
    assert 0 <= top < 100, top
    painted(page)
    page.screenshot(path=str(artifacts / "playground-live-390.png"), full_page=True)


def test_pd_gravity_phase_portrait_shows_the_level_sets_of_v(page, server, artifacts):
    """Section 10.6: for the PD + gravity regulator of one joint the phase portrait has the level sets of
    v (eq. 10.47) under the run, which crosses them inwards."""
    doc = {"model": {"name": "one_link_arm"}, "controller": {"name": "pd_gravity", "params": {"kp": 50, "kd": 4}},
           "trajectory": {"type": "setpoint", "q": [0.8]}, "initial_state": {"q": [0.0]}, "duration": 4.0}
    _open_playground(page, f"{server}/playground#s={_share_hash(doc)}")
    wait_js(page, "Number(document.body.dataset.runs || 0) >= 1", timeout=RUN_TIMEOUT_MS)
    kinds = page.evaluate("document.getElementById('plot-phase').data.map(d => d.type)")
    assert kinds[0] == "contour" and kinds.count("scatter") >= 1, kinds
    z = page.evaluate("document.getElementById('plot-phase').data[0].z")
    assert len(z) == 41 and len(z[0]) == 41 and min(min(r) for r in z) >= 0
    assert "level sets" in page.inner_text("#phase-note")
    ticks = page.evaluate("document.getElementById('plot-lyap').layout.yaxis.exponentformat")
    assert ticks == "power"  # 10^-6 on the log axis, not "1µ"
    painted(page)
    page.screenshot(path=str(artifacts / "playground-phase-pd-gravity-1280.png"), full_page=True)


def test_exercise_10_15_phase_portrait_has_v_with_the_potential_energy(page, server, artifacts):
    """Exercise 10.15's law (no gravity model) on one joint: v adds the potential energy, so its level sets
    close in on the rest point short of e = 0, where the run ends; the note says why."""
    doc = {"model": {"name": "one_link_arm"}, "controller": {"name": "exercise_10_15", "params": {"kp": 60, "kv": 8}},
           "trajectory": {"type": "setpoint", "q": [0.8]}, "initial_state": {"q": [0.0]}, "duration": 3.0}
    _open_playground(page, f"{server}/playground#s={_share_hash(doc)}")
    wait_js(page, "Number(document.body.dataset.runs || 0) >= 1", timeout=RUN_TIMEOUT_MS)
    kinds = page.evaluate("document.getElementById('plot-phase').data.map(d => d.type)")
    assert kinds[0] == "contour" and kinds.count("scatter") >= 1, kinds
    e = page.evaluate("document.getElementById('plot-phase').data[0].x")
    z = page.evaluate("document.getElementById('plot-phase').data[0].z")
    row = z[len(z) // 2]  # e_dot = 0
    e_least = e[row.index(min(row))]
    err = page.evaluate("window.lab.runs.B.response.error")
    assert abs(e_least - err[-1][0]) <= e[1] - e[0] and err[-1][0] > 0.05  # least where the arm rests, short
    assert "potential energy" in page.inner_text("#phase-note")
    painted(page)
    page.screenshot(path=str(artifacts / "playground-phase-exercise-10-15-1280.png"), full_page=True)


def test_a_choice_that_may_be_left_out_starts_blank(page, server):
    """A nullable choice (the serial chain's task: null lets the chain pick) shows "(default)" and sends nothing,
    rather than its first option (which would ask a spatial chain for a planar task)."""
    _open_playground(page, f"{server}/playground")
    page.select_option("#model-name", "serial_chain")
    task = page.locator("[data-path='model.params.task']")
    assert task.input_value() == "" and task.locator("option").first.text_content() == "(default)"
    assert "task" not in page.evaluate("window.lab.buildScenario().model.params || {}")
    page.click("#model-details summary")  # the plant's parameters are folded away at first
    page.select_option("[data-path='model.params.task']", "position")
    assert page.evaluate("window.lab.buildScenario().model.params.task") == "position"


def test_every_preset_loads_into_the_forms(page, server):
    """Each preset of the dropdown (and of the chapter map's playground links) can be shown by the forms: choosing
    it fills them with its plant and law, with no error box (a preset the forms cannot show was once listed)."""
    _open_playground(page, f"{server}/playground")
    names = page.eval_on_selector_all("#preset option", "os => os.map(o => o.value).filter(Boolean)")
    presets = page.evaluate("window.lab.presets")
    assert len(names) == len(presets) > 10
    for name in names:
        page.select_option("#preset", name)
        assert page.is_hidden("#form-error"), (name, page.inner_text("#form-error"))
        assert page.input_value("#model-name") == presets[name]["scenario"]["model"]["name"], name
        assert page.input_value("#controller-name") == presets[name]["scenario"]["controller"]["name"], name
    assert not page.console_errors, page.console_errors


def test_the_puma_560_preset_runs_and_shows_six_joints(page, server, artifacts):
    """Issue 21: the PUMA 560 (six joints, a 3-D arm) from its preset: computed torque with the payload missing
    from the model; the run ends ok, every plot has six joints and the 3-D view shows the arm."""
    _open_playground(page, f"{server}/playground#preset=puma_560")
    assert page.input_value("#model-name") == "puma_560"
    _run(page, 1)
    body = page.evaluate("window.lab.runs.B.response.status")
    assert body == "ok", page.inner_text("#status")
    names = page.evaluate("document.getElementById('plot-error').data.map(d => d.name)")
    assert [n for n in names if n.startswith("e theta")] == [f"e theta{i}" for i in range(1, 7)], names
    assert page.evaluate("window.lab.view && window.lab.view.duration > 0")
    assert not page.console_errors, page.console_errors
    painted(page)
    page.screenshot(path=str(artifacts / "playground-puma-560-1280.png"), full_page=False)


#: A hand-written URDF of a small spatial arm: a waist about the vertical, shoulder and elbow about a horizontal
#: axis, a tool frame on a fixed joint (ROS's z-up convention; meshes are referenced but never loaded).
_DESK_ARM_URDF = """<?xml version="1.0"?>
<robot name="desk_arm">
  <material name="orange"><color rgba="0.95 0.55 0.15 1"/></material>
  <link name="base_link"><visual><geometry><mesh filename="package://desk_arm/base.stl"/></geometry></visual>
    <visual><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.07" length="0.1"/></geometry></visual></link>
  <link name="waist"><inertial><origin xyz="0 0 0.05"/><mass value="1.5"/>
    <inertia ixx="0.004" iyy="0.004" izz="0.003" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.05"/><geometry><box size="0.08 0.08 0.1"/></geometry><material name="orange"/></visual></link>
  <link name="upper_arm"><inertial><origin xyz="0.15 0 0"/><mass value="1.0"/>
    <inertia ixx="0.0005" iyy="0.008" izz="0.008" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.15 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.03" length="0.3"/></geometry>
      <material name="orange"/></visual></link>
  <link name="forearm"><inertial><origin xyz="0.12 0 0"/><mass value="0.6"/>
    <inertia ixx="0.0003" iyy="0.003" izz="0.003" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.125 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.022" length="0.25"/></geometry>
      <material name="orange"/></visual></link>
  <link name="tool0"/>
  <joint name="waist_yaw" type="revolute"><parent link="base_link"/><child link="waist"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="20" velocity="3"/></joint>
  <joint name="shoulder" type="revolute"><parent link="waist"/><child link="upper_arm"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 -1 0"/><limit lower="-2" upper="2" effort="20" velocity="3"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper_arm"/><child link="forearm"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 -1 0"/><limit lower="-2.5" upper="2.5" effort="10" velocity="3"/></joint>
  <joint name="flange" type="fixed"><parent link="forearm"/><child link="tool0"/><origin xyz="0.25 0 0"/></joint>
</robot>
"""


def test_a_urdf_file_becomes_the_plant_and_runs(page, server, artifacts):
    """Issue 21: an instructor's URDF, chosen in the playground's file box, becomes a serial chain (three
    joints, named in the status line); computed torque tracks it and the 3-D view draws the arm."""
    _open_playground(page, f"{server}/playground#preset=programming_exercise")
    page.uncheck("#live")
    page.set_input_files("#urdf-file", files=[{"name": "desk_arm.urdf", "mimeType": "application/xml",
                                               "buffer": _DESK_ARM_URDF.encode()}])
    wait_js(page, "document.getElementById('urdf-status').textContent.includes('3 joints')", timeout=15_000)
    assert page.input_value("#model-name") == "serial_chain"
    assert "waist_yaw, shoulder, elbow" in page.inner_text("#urdf-status")
    assert "tool0" in page.inner_text("#urdf-status") and "1 mesh visual is not drawn" in page.inner_text("#urdf-status")
    page.select_option("#controller-name", "computed_torque")
    _run(page, 1)
    assert page.evaluate("window.lab.runs.B.response.status") == "ok", page.inner_text("#status")
    names = page.evaluate("document.getElementById('plot-error').data.map(d => d.name)")
    assert [n for n in names if n.startswith("e theta")] == ["e theta1", "e theta2", "e theta3"], names
    assert page.evaluate("window.lab.view && window.lab.view.duration > 0")
    assert not page.console_errors, page.console_errors
    painted(page)
    page.screenshot(path=str(artifacts / "playground-urdf-1280.png"), full_page=False)
    # a URDF that is not a serial chain: the reason, under the file box
    page.set_input_files("#urdf-file", files=[{"name": "tree.urdf", "mimeType": "application/xml", "buffer": (
        b'<robot name="t"><link name="a"/><link name="b"/><link name="c"/>'
        b'<joint name="j1" type="revolute"><parent link="a"/><child link="b"/></joint>'
        b'<joint name="j2" type="revolute"><parent link="a"/><child link="c"/></joint></robot>')}])
    wait_js(page, "document.getElementById('err-urdf').textContent.length > 0", timeout=15_000)
    assert "not a serial chain" in page.inner_text("#err-urdf")


def test_notebook_keeps_runs_to_compare_and_never_across_joint_counts(page, server, artifacts):
    """Issue 19: comparing is off by default; runs kept in the notebook are drawn beside later ones (each its own
    dash) with a column in the table, can be hidden or removed, and a run of a plant with another joint count
    is never drawn with them."""
    _open_playground(page, f"{server}/playground#preset=programming_exercise")
    _run(page, 1)
    page.uncheck("#live")
    assert not page.is_checked("#compare") and page.is_hidden("#notebook-box")
    names = page.evaluate("document.getElementById('plot-error').data.map(d => d.name)")
    assert not any(n.startswith(("A ", "#")) for n in names), names  # one run: nothing to compare
    page.click("#keep")  # run 1: computed torque, kv = 20
    assert page.locator("#notebook li").count() == 1 and "computed_torque" in page.inner_text("#notebook")
    page.fill("[data-path='controller.params.kv']", "6")
    _run(page, 2)
    page.click("#keep")  # run 2: kv = 6, underdamped
    page.fill("[data-path='controller.params.kv']", "60")
    _run(page, 3)  # the latest: kv = 60, overdamped
    names = page.evaluate("document.getElementById('plot-error').data.map(d => d.name)")
    assert sum(n.startswith("#1 e ") for n in names) == 3 and sum(n.startswith("#2 e ") for n in names) == 3, names
    dashes = page.evaluate("[...new Set(document.getElementById('plot-error').data.filter(d => d.name.startsWith('#'))"
                           ".map(d => d.line.dash))]")
    assert len(dashes) == 2, dashes  # each kept run its own line style
    heads = page.eval_on_selector_all("#metrics th", "els => els.map(e => e.textContent)")
    assert any(h.startswith("#1 (kept)") for h in heads) and any(h.startswith("#2 (kept)") for h in heads), heads
    painted(page)
    page.screenshot(path=str(artifacts / "playground-notebook-1280.png"), full_page=True)
    # hide #1, remove #2
    page.uncheck("#nb-1")
    names = page.evaluate("document.getElementById('plot-error').data.map(d => d.name)")
    assert not any(n.startswith("#1 ") for n in names) and any(n.startswith("#2 ") for n in names), names
    page.click("#notebook li[data-run='2'] button")
    assert page.locator("#notebook li").count() == 1
    # another plant (one joint): the kept three-joint run is not drawn, and the page says why
    page.check("#nb-1")
    page.select_option("#model-name", "one_link_arm")
    page.select_option("#trajectory-type", "setpoint")
    page.fill("[data-path='trajectory.q']", "0.5")
    _run(page, 4)
    names = page.evaluate("document.getElementById('plot-error').data.map(d => d.name)")
    assert not any(n.startswith("#1 ") for n in names), names
    assert "3 joints" in page.inner_text("#compare-note") and page.is_disabled("#nb-1")
    assert not page.console_errors, page.console_errors
