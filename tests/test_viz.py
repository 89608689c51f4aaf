"""The 3-D view's command lists (app.viz): objects per plant, keyframes, JSON, the HTTP endpoints."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.dynamics import MODELS
from app.arms.base import InputError
from app.viz import animation_commands, drawing_for, scene_commands, standalone_html, viz_commands
from app.viz.scene import ROOT, resample


def _objects(commands):
    return {c["path"] for c in commands if c["type"] == "set_object"}


def _animation(commands):
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    return {a["path"]: a["clip"] for a in anim["animations"]}


@pytest.mark.parametrize("name, expected", [
    ("one_link_arm", ["link1/body", "link1/joint", "tool/body"]),
    ("two_link_arm", ["link1/body", "link2/body", "link2/joint", "tool/body"]),
    ("three_link_arm", ["link1/body", "link2/body", "link3/body", "link3/joint", "tool/body"]),
    ("mass_spring_block", ["spring1/body", "mass1/body"]),
    ("two_mass_system", ["spring1/body", "mass1/body", "spring2/body", "mass2/body"]),
    ("exercise_10_1", ["link1/body", "tool/body"]),      # angular 1-DOF: a pendulum
    ("exercise_10_10", ["mass1/body"]),                  # linear 1-DOF: a slider
])
def test_scene_has_the_bodies_and_their_ghost(name, expected):
    cmds = scene_commands(MODELS.get(name)())
    objs = _objects(cmds)
    for part in expected:
        assert f"{ROOT}/robot/{part}" in objs
        assert f"{ROOT}/ghost/{part}" in objs
    assert any(p.startswith(f"{ROOT}/base/") for p in objs)
    ghost_mats = [c["object"]["materials"][0] for c in cmds if c["type"] == "set_object" and "/ghost/" in c["path"]]
    assert ghost_mats and all(m["transparent"] and m["opacity"] < 0.5 for m in ghost_mats)
    json.dumps(cmds)  # plain JSON, no msgpack extension types


def test_every_registered_model_can_be_drawn():
    for name, cls in MODELS:
        cmds = scene_commands(cls())
        assert len(_objects(cmds)) >= 2, name


def test_link_pose_follows_joint_positions():
    """The link boxes start at each joint and point at the next (eq.-free check of the kinematics use)."""
    arm = MODELS.get("three_link_arm")()
    q = np.array([0.3, -0.5, 0.4])
    d = drawing_for(arm)
    poses = d.bodies(q)
    pts = arm.joint_positions(q)
    for i in range(3):
        p = poses[f"link{i + 1}"]
        np.testing.assert_allclose(p.position, pts[i], atol=1e-12)
        x, y, z, w = p.quaternion
        # rotate the x axis by the quaternion; it must point along the link
        axis = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)])
        np.testing.assert_allclose(axis * p.length, pts[i + 1] - pts[i], atol=1e-12)
    np.testing.assert_allclose(poses["tool"].position, pts[-1], atol=1e-12)


def test_spring_length_follows_the_masses():
    m = MODELS.get("two_mass_system")()
    d = drawing_for(m)
    a, b = d.bodies(np.array([0.0, 0.0])), d.bodies(np.array([0.2, -0.1]))
    # spring 1 grows with x1; spring 2 spans x2 - x1 (block faces 0.3 m wide)
    assert b["spring1"].length - a["spring1"].length == pytest.approx(0.2)
    assert b["spring2"].length - a["spring2"].length == pytest.approx(-0.3)


def test_animation_keyframes_count_and_times():
    arm = MODELS.get("two_link_arm")()
    t = np.linspace(0.0, 2.0, 401)
    q = np.column_stack([np.sin(t), np.cos(t)])
    cmds, info = animation_commands(arm, t, q, 0.9 * q, fps=60)
    # 2 s at 60 frames per second, both ends included
    assert info == {"fps": 60.0, "frames": 121, "t0": 0.0, "duration": 2.0}
    clips = _animation(cmds)
    assert set(clips) == {f"{ROOT}/{g}/{b}" for g in ("robot", "ghost") for b in ("link1", "link2", "tool")}
    link = clips[f"{ROOT}/robot/link1"]
    assert link["fps"] == 60.0
    tracks = {tr["name"]: tr for tr in link["tracks"]}
    assert set(tracks) == {".position", ".quaternion"}
    assert [k["time"] for k in tracks[".position"]["keys"]] == list(range(121))
    # the last keyframe's link-2 start is joint 2 at q(2 s), rounded to 0.1 mm
    pts = arm.joint_positions(q[-1])
    last = clips[f"{ROOT}/robot/link2"]["tracks"][0]["keys"][-1]["value"]
    np.testing.assert_allclose(last, pts[1], atol=1e-4)
    assert {c["path"] for c in cmds if c["type"] == "set_object"} == {f"{ROOT}/paths/actual", f"{ROOT}/paths/desired"}
    json.dumps(cmds)


def test_long_runs_get_fewer_frames_per_second():
    times, frames, fps = resample([0.0, 100.0], [[0.0], [1.0]], 60)
    assert len(times) <= 1200 and fps < 60
    np.testing.assert_allclose(frames[:, 0], times / 100.0)


def test_bad_shapes_name_the_field():
    arm = MODELS.get("three_link_arm")()
    with pytest.raises(InputError, match="q: needs 3"):
        scene_commands(arm, [0.0, 0.0])
    with pytest.raises(InputError, match="t and q"):
        animation_commands(arm, [0.0, 1.0], [[0.0, 0.0, 0.0]])


def test_standalone_html_inlines_viewer_and_commands():
    arm = MODELS.get("one_link_arm")()
    cmds, info = viz_commands(arm, [0.0, 1.0], [[0.0], [1.0]])
    page = standalone_html(cmds, "/* viewer */ var MeshCat = {};</script>", "run A", info)
    assert "/* viewer */" in page and "<\\/script>" in page  # a closing tag inside the JS cannot end the script
    assert "http://" not in page and "https://" not in page  # nothing loaded from the network
    start = page.index('id="commands" type="application/json">') + len('id="commands" type="application/json">')
    payload = page[start:page.index("</script>", start)].replace("<\\/", "</")
    assert json.loads(payload) == json.loads(json.dumps(cmds))


def test_programming_exercise_sizes():
    """The simulation response stays under 300 KB; the 3-D commands for it come separately."""
    from app.api.schemas import PROGRAMMING_EXERCISE, SimulationRequest
    from app.jobs.tasks import SIMULATION_TASK  # noqa: F401  (the task the server runs)
    from app.sim.scenario import run_scenario

    scenario = SimulationRequest(**PROGRAMMING_EXERCISE)
    res = run_scenario(scenario)
    arm = scenario.model.build()
    idx = np.linspace(0, len(res.t) - 1, 400).astype(int)
    cmds, info = viz_commands(arm, res.t[idx], res.q[idx], res.q_d[idx])
    size = len(json.dumps({"commands": cmds, "info": info}, separators=(",", ":")))
    assert size < 300_000, size


def _camera(commands):
    (pos,) = [c["value"] for c in commands if c["type"] == "set_property" and c["path"].endswith("rotated/<object>")
              and c["property"] == "position"]
    (root,) = [c["matrix"] for c in commands if c["type"] == "set_transform" and c["path"] == ROOT]
    return np.array(pos), np.array(root).reshape(4, 4).T  # meshcat sends column-major matrices


@pytest.mark.parametrize("name", ["one_link_arm", "two_link_arm", "three_link_arm"])
def test_the_camera_frames_the_whole_run_and_the_arm_fills_the_view(name):
    """Every body of the run, actual and desired, is inside the camera's view (fov 75 deg, the narrowest pane
    1.3 wide per 1 high), and the run's extent reaches at least half of the view's half-size: the arm fills
    the view instead of sitting small in its middle."""
    from app.viz.scene import CAMERA_FOV_DEG, PANE_ASPECT

    model = MODELS.get(name)()
    n = model.n
    t = np.linspace(0.0, 2.0, 201)
    q = 0.6 * np.sin(np.outer(t, np.arange(1, n + 1)))
    q_d = 0.5 * np.sin(np.outer(t, np.arange(1, n + 1)) + 0.2)
    cmds, _ = viz_commands(model, t, q, q_d, fps=30)
    pos, root = _camera(cmds)
    d = drawing_for(model)
    pts = np.vstack([d.points(r) for r in np.vstack([q, q_d])])
    world = (root @ np.column_stack([pts, np.ones(len(pts))]).T).T[:, :3]  # model plane -> world (x, z up)
    dist = pos[2]
    tan = np.tan(np.radians(CAMERA_FOV_DEG / 2))
    # seen from the camera's distance, in the plane of motion through the origin it looks at
    ux, uz = np.abs(world[:, 0]) / (dist * tan * PANE_ASPECT), np.abs(world[:, 2]) / (dist * tan)
    assert max(ux.max(), uz.max()) <= 1.0, (ux.max(), uz.max())   # all in view
    assert max(ux.max(), uz.max()) >= 0.5, (ux.max(), uz.max())   # and filling it


def test_the_payload_is_drawn_at_the_tool():
    arm = MODELS.get("three_link_arm")
    bare = _objects(scene_commands(arm()))
    loaded = _objects(scene_commands(arm(arm.Params(payload_mass=1.0))))
    assert f"{ROOT}/robot/tool/payload" in loaded and f"{ROOT}/ghost/tool/payload" in loaded
    assert not any(p.endswith("/payload") for p in bare)
