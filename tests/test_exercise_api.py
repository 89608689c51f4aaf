"""Issue 5's exercise endpoints with the real grader (sandboxed runner), and statement rendering.

Kept fast: exercise 10.10's starter fails every check at its first call, and the
reference solution is run on the visible checks only through ``/run`` (a few seconds).
"""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest

from app.course.render import render_statement
from app.course.visibility import error_line
from app.grading import load_exercise
from test_api_support import ROOT, client_for, settings_for

EX = "exercise_10_10"


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("exercise_api")
    with client_for(settings_for(tmp, workers=1, instructor_token=None)) as c:
        yield c


def test_render_markdown_and_math():
    html = render_statement("# Title\n\nInline $\\alpha f' + \\beta$ and\n\n$$\\ddot e + k_v \\dot e = 0$$\n\n"
                            "| a | b |\n|---|---|\n| 1 | 2 |\n\n<script>alert(1)</script>\n\n"
                            "<svg viewBox='0 0 1 1'><rect/></svg>\n\nPrices: $5 and $6.")
    assert "<h1>Title</h1>" in html and "<table>" in html
    assert '<math xmlns="http://www.w3.org/1998/Math/MathML" display="inline">' in html
    assert 'display="block"' in html and "&#x003B1;" in html  # alpha as MathML
    assert "<script>" not in html and "&lt;script&gt;" in html  # raw HTML escaped...
    assert "<svg viewBox='0 0 1 1'><rect/></svg>" in html  # ...except the authors' SVG diagrams
    assert "$5 and $6" in html  # dollar amounts are not math
    bad = render_statement("$\\frac{$")  # LaTeX latex2mathml cannot parse: shown as its source, not dropped
    assert '<code class="math-error">\\frac{</code>' in bad and "<math" not in bad


def test_every_statement_renders():
    for folder in sorted((ROOT / "exercises").iterdir()):
        if (folder / "statement.md").is_file():
            html = render_statement((folder / "statement.md").read_text())
            assert "<math" in html and "$$" not in html, folder.name


def test_error_line_parsing():
    assert error_line("beta() raised ZeroDivisionError: division by zero (line 5)") == 5
    assert error_line("your file failed while loading (line 1): SyntaxError") == 1
    assert error_line("kv = 9: critical damping needs kv = 8.94") is None


def test_list_and_detail(client):
    secs = client.get("/api/exercises").json()["sections"]
    assert [s["number"] for s in secs] == sorted((s["number"] for s in secs), key=lambda n: int(n.split(".")[1]))
    items = {i["id"]: i for s in secs for i in s["items"]}
    assert items[EX]["kind"] == "exercise" and items[EX]["max_score"] == 12.0 and items[EX]["status"] is None
    assert items["programming_exercise"]["kind"] == "programming"
    assert items["example_10_1"]["kind"] == "example" and items["example_10_1"]["max_score"] is None
    d = client.get(f"/api/exercises/{EX}").json()
    assert d["number"] == "10.10" and d["section"] == "10.2" and "<math" in d["statement_html"]
    assert d["starter"] == load_exercise(EX).starter()  # starter.py with the book's numbers in its placeholders
    assert [f["name"] for f in d["functions"]] == ["alpha", "beta", "gains"]
    assert [c["visibility"] for c in d["checks"]] == ["visible"] * 3 and d["hidden"] == {"count": 1, "points": 2.0}
    text = json.dumps(d)
    assert "another trajectory" not in text and "sinusoid" not in text and "tol_abs" not in text
    ex = client.get("/api/exercises/example_10_1").json()
    assert ex["kind"] == "example" and ex["scenario"]["model"] and "<math" in ex["statement_html"]
    assert client.get("/api/exercises/nope").status_code == 404
    assert client.get("/api/exercises/..%2Fsolutions").status_code == 404


def test_run_real_grader_starter_and_solution(client):
    r = client.post(f"/api/exercises/{EX}/run", json={"source": (ROOT / "exercises" / EX / "starter.py").read_text()})
    assert r.status_code == 200, r.text
    rep = r.json()
    assert rep["score"] == 0 and len(rep["checks"]) == 3  # visible checks only
    alpha = rep["checks"][0]
    assert "NotImplementedError" in alpha["message"] and alpha["error_line"] == 12
    r = client.post(f"/api/exercises/{EX}/run", json={"source": (ROOT / "solutions" / f"{EX}.py").read_text()})
    rep = r.json()
    assert rep["score"] == rep["max_score"] == 10.0 and all(c["error_line"] is None for c in rep["checks"])
    sim = rep["checks"][2]
    assert sim["plot"] and sim["plot"]["t"]
    # bad bodies: named fields
    r = client.post(f"/api/exercises/{EX}/run", json={"code": "x"})
    assert r.status_code == 422 and "source" in r.json()["message"]
    r = client.post(f"/api/exercises/{EX}/run", json={"source": "x" * 200_001})
    assert r.status_code == 422


def test_server_answers_while_grading(client):
    """A grading in progress (held open by the test until it has had its answers) does not stop
    the server answering other requests; no sleeps and no time budget: if the requests waited for
    the grading they would only return after the hold's 60 s safety timeout, with it over."""
    svc = client.app.state.course
    real = svc.gradings.grader
    started, release = threading.Event(), threading.Event()
    out = {}

    def slow(ex, source, only):
        started.set()
        out["released"] = release.wait(60)  # the grading stays in progress until the test says so
        return real(ex, source, ["gains are critically damped with stiffness 20"])

    svc.gradings.grader = slow
    try:
        t = threading.Thread(target=lambda: out.update(r=client.post(f"/api/exercises/{EX}/run",
                                                                     json={"source": "def gains():\n return 1, 2\n"})))
        t.start()
        assert started.wait(60)
        assert client.get("/api/health").status_code == 200
        assert client.get(f"/api/exercises/{EX}").status_code == 200
        assert t.is_alive() and "released" not in out  # answered while the grading was still running
        release.set()
        t.join(60)
        assert out["released"] is True
        assert out["r"].status_code == 200 and out["r"].json()["checks"][0]["passed"] is False
    finally:
        release.set()
        svc.gradings.grader = real


def test_submission_real_grader_recorded(client):
    token = (Path(client.app.state.course.instructor_token_file)).read_text().strip()
    inst = {"Authorization": f"Bearer {token}"}
    r = client.post("/api/instructor/roster", content="student_id,name,email\nreal1,Real Student,r@x.org\n",
                    headers={**inst, "content-type": "text/csv"})
    code = r.json()["students"][0]["code"]
    login = client.post("/api/auth/login", json={"student_id": "real1", "code": code}).json()
    src = (ROOT / "solutions" / f"{EX}.py").read_text()
    r = client.post(f"/api/exercises/{EX}/submissions", json={"source": src},
                    headers={"X-CSRF-Token": login["csrf_token"]})
    assert r.status_code == 201, r.text
    sub = r.json()
    assert sub["score"] == sub["max_score"] == 12.0 and sub["student_id"] == "real1" and not sub["late"]
    hidden = [c for c in sub["report"]["checks"] if c["visibility"] == "hidden"]
    assert len(hidden) == 1 and hidden[0]["name"] == "hidden check 1" and hidden[0]["plot"] is None
    assert "another trajectory" not in json.dumps(sub) and "sinusoid" not in json.dumps(sub)
    full = client.get(f"/api/instructor/submissions/{sub['id']}", headers=inst).json()
    assert full["report"]["checks"][3]["name"] == "closed loop on another trajectory"
    client.post("/api/auth/logout", headers={"X-CSRF-Token": login["csrf_token"]})
