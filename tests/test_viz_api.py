"""The browser app over HTTP: pages, vendor JS, static files, chapter map, presets, /api/viz/*."""

from __future__ import annotations

import json

import pytest

from test_api_support import client_for, exercise, settings_for


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with client_for(settings_for(tmp_path_factory.mktemp("viz"))) as c:
        yield c


def test_pages_and_static_files(client):
    for url in ("/", "/playground"):
        r = client.get(url)
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert client.get("/static/js/playground.js").status_code == 200
    assert client.get("/static/css/app.css").status_code == 200


def test_vendor_js_from_the_installed_packages_with_long_cache(client):
    for name, marker in (("meshcat.js", b"MeshCat"), ("plotly.js", b"plotly")):
        r = client.get(f"/vendor/{name}")
        assert r.status_code == 200 and marker in r.content
        assert "max-age=31536000" in r.headers["cache-control"]
        assert r.headers["content-type"].startswith("text/javascript")
    assert client.get("/vendor/nope.js").status_code == 404


@pytest.mark.parametrize("url", ["/solutions/", "/static/../solutions/", "/static/%2e%2e/solutions/",
                                 "/static/..%2fapp%2fmain.py", "/exercises/programming_exercise/scenario.json",
                                 "/app/main.py"])
def test_repository_files_are_not_served(client, url):
    assert client.get(url).status_code == 404


def test_chapter_lists_sections_and_existing_exercises(client):
    sections = client.get("/api/chapter").json()
    assert [s["number"] for s in sections[:9]] == [f"10.{i}" for i in range(1, 10)]
    exercises = {e["id"]: (s["number"], e) for s in sections for e in s["exercises"]}
    assert exercises["programming_exercise"][0] == "10.4"
    assert exercises["exercise_10_1"][1]["title"].startswith("Partitioned control")
    assert all(e["status"] == "not_tried" for _, e in exercises.values())


def test_chapter_map_lists_examples_and_ready_playground_runs(client):
    """Every section's playground runs are presets; worked examples are listed as examples, not exercises."""
    sections = {s["number"]: s for s in client.get("/api/chapter").json()}
    presets = client.get("/api/presets").json()
    for s in sections.values():
        for run in s["playground"]:
            assert run["preset"] in presets and run["title"] == presets[run["preset"]]["title"]
    # the sections with no worked example of their own still offer a run: 10.6 (PID) and 10.9 (adaptive)
    assert [r["preset"] for r in sections["10.9"]["playground"]] == ["adaptive"]
    assert sections["10.6"]["playground"]
    kinds = {e["id"]: e["kind"] for s in sections.values() for e in s["exercises"]}
    assert kinds["example_10_6"] == "example" and kinds["exercise_10_11"] == "exercise"
    assert "" not in sections  # nothing fell into "Other exercises"


def test_presets_are_valid_scenarios(client):
    presets = client.get("/api/presets").json()
    assert "programming_exercise" in presets
    from app.api.schemas import SimulationRequest

    for name, p in presets.items():
        SimulationRequest(**p["scenario"])  # raises if a preset went stale


def test_simulation_response_under_300_kb(client):
    r = client.post("/api/simulations", json=exercise())
    assert r.status_code == 200 and r.json()["status"] == "ok"
    assert len(r.content) < 300_000, len(r.content)


def test_viz_scene_animation_export(client):
    r = client.post("/api/viz/scene", json={"model": {"name": "three_link_arm"}, "q": [0.1, 0.2, 0.3]})
    assert r.status_code == 200
    paths = {c["path"] for c in r.json()["commands"] if c["type"] == "set_object"}
    assert "/lab/robot/link3/body" in paths and "/lab/ghost/tool/body" in paths
    body = {"model": {"name": "two_link_arm"}, "t": [0.0, 0.5, 1.0], "q": [[0, 0], [0.1, 0.2], [0.2, 0.4]],
            "q_d": [[0, 0], [0.1, 0.1], [0.2, 0.2]]}
    r = client.post("/api/viz/animation", json=body)
    assert r.status_code == 200
    assert r.json()["info"]["frames"] == 61  # 1 s at 60 fps, both ends
    r = client.post("/api/viz/export", json=body | {"title": "demo"})
    assert r.status_code == 200 and "attachment" in r.headers["content-disposition"]
    assert "new MeshCat.Viewer" in r.text and "<title>demo</title>" in r.text


def test_viz_errors_name_the_field(client):
    r = client.post("/api/viz/scene", json={"model": {"name": "three_link_arm"}, "q": [0.1]})
    assert r.status_code == 422 and r.json()["message"].startswith("body.q: needs 3")
    r = client.post("/api/viz/animation", json={"model": {"name": "two_link_arm"}, "t": [0, 1], "q": [[0, 0]]})
    assert r.status_code == 422 and "body.t" in r.json()["message"]
    r = client.post("/api/viz/scene", json={"model": {"name": "no_such_model"}})
    assert r.status_code == 422 and "model.name" in r.json()["message"]
