"""Web hardening: CSV injection, and access codes kept out of URLs.

CSV injection: no cell of a CSV the app writes starts a spreadsheet formula (OWASP's rule: text that
starts with = + - @, a tab or a carriage return gets a leading apostrophe; numbers stay numbers).

A hostile roster is imported and every CSV that carries its names is read back cell by cell:
the gradebook (all assignments and one assignment's), and the access codes the instructor page writes.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import pytest

from app.spreadsheet import FORMULA_PREFIXES, safe_cell, write_csv
from test_api_support import client_for, settings_for

HOSTILE = ['=HYPERLINK("http://127.0.0.1:9/?leak="&A1;"click") Alice', "+Bob Plus", "-Carol Minus",
           "@Dave At", "\tEve Tab", "\rFrank Return", "=1+1"]


def _cells(text: str) -> list[str]:
    return [c for row in csv.reader(io.StringIO(text)) for c in row]


def _dangerous(cell: str) -> bool:
    return cell.startswith(FORMULA_PREFIXES) and safe_cell(cell) != cell


@pytest.mark.parametrize("value,expected", [
    ("=1+1", "'=1+1"), ("@SUM(A1:A9)", "'@SUM(A1:A9)"), ("+Bob", "'+Bob"), ("-Carol", "'-Carol"),
    ("\tx", "'\tx"), ("\rx", "'\rx"), ("\t5", "'\t5"), ("-", "'-"),
    ("-1.5", "-1.5"), ("+3", "+3"), ("1e5", "1e5"), ("Ada", "Ada"), ("", ""),
    (-2.0, -2.0), (3, 3), (None, None)])
def test_safe_cell(value, expected):
    assert safe_cell(value) == expected


def test_write_csv_neutralises_header_and_rows():
    text = write_csv(["id", "=h"], [["s1", "=cmd|' /C calc'!A0"], ["s2", -1.5]])
    assert _cells(text) == ["id", "'=h", "s1", "'=cmd|' /C calc'!A0", "s2", "-1.5"]


def test_gradebook_csvs_of_a_hostile_roster(tmp_path):
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n", quoting=csv.QUOTE_ALL)
    w.writerow(["student_id", "name", "email"])
    for i, name in enumerate(HOSTILE):
        w.writerow([f"s{i}", name, f"s{i}@example.org"])
    with client_for(settings_for(tmp_path)) as client:
        token = Path(client.app.state.course.instructor_token_file).read_text().strip()
        inst = {"Authorization": f"Bearer {token}"}
        r = client.post("/api/instructor/roster", content=buf.getvalue(), headers={**inst, "content-type": "text/csv"})
        assert r.status_code in (200, 201), r.text
        r = client.post("/api/instructor/assignments", headers=inst, json={
            "id": "hw1", "title": "HW 1", "exercises": ["exercise_10_10"], "due_at": "2099-01-01T00:00:00Z"})
        assert r.status_code == 201, r.text
        for url in ("/api/instructor/gradebook.csv", "/api/instructor/gradebook.csv?assignment=hw1"):
            text = client.get(url, headers=inst).text
            cells = _cells(text)
            bad = [c for c in cells if _dangerous(c)]
            assert not bad, (url, bad)
            # the names are all there, as text
            joined = "\n".join(cells)
            for part in ("'=HYPERLINK(", "'+Bob", "'-Carol", "'@Dave"):
                assert part in joined, (url, part, text)
            rows = list(csv.DictReader(io.StringIO(text)))
            assert len(rows) == len(HOSTILE)
            # numbers stay numbers: nothing was submitted, so the scores are blank (as in Gradescope and
            # PrairieLearn) and the maximum is a number
            score_col = "score" if "assignment" in url else "hw1:score"
            max_col = "max_score" if "assignment" in url else "hw1:max_score"
            assert all(r[score_col] == "" and float(r[max_col]) > 0 for r in rows)


def test_a_bare_carriage_return_in_a_roster_ends_a_line_instead_of_a_500(tmp_path):
    # it used to raise csv.Error ("new-line character seen in unquoted field") out of the route: a 500;
    # read as CSV should be (newline=""), a lone CR ends a row, as in old Mac files
    with client_for(settings_for(tmp_path)) as client:
        token = Path(client.app.state.course.instructor_token_file).read_text().strip()
        r = client.post("/api/instructor/roster", content="student_id,name,email\rs1,Ada Lovelace,a@x.org\r",
                        headers={"Authorization": f"Bearer {token}", "content-type": "text/csv"})
        assert r.status_code == 200, r.text
        assert [s["student_id"] for s in r.json()["students"]] == ["s1"]


def test_sign_in_links_keep_the_access_code_out_of_the_url_the_server_sees(tmp_path):
    # the code travels in the fragment (#...), which browsers never send: no access log can record it
    with client_for(settings_for(tmp_path)) as client:
        token = Path(client.app.state.course.instructor_token_file).read_text().strip()
        r = client.post("/api/instructor/roster", content="student_id,name,email\ns1,Ada Lovelace,a@x.org\n",
                        headers={"Authorization": f"Bearer {token}", "content-type": "text/csv"})
        s = r.json()["students"][0]
        path, _, fragment = s["signin_link"].partition("#")
        assert path == "/signin" and fragment == f"student=s1&code={s['code']}", s["signin_link"]


def test_pages_carry_a_csp_without_inline_scripts_and_every_answer_nosniff(tmp_path):
    with client_for(settings_for(tmp_path)) as client:
        for path in ("/", "/playground", "/exercises/exercise_10_10", "/signin", "/instructor"):
            r = client.get(path)
            assert r.status_code == 200 and r.headers["content-type"].startswith("text/html"), path
            csp = r.headers["content-security-policy"]
            directives = dict(d.strip().split(" ", 1) for d in csp.split(";"))
            assert directives["script-src"] == "'self'", csp  # no 'unsafe-inline', no 'unsafe-eval'
            assert directives["frame-ancestors"] == "'none'" and directives["object-src"] == "'none'", csp
            assert r.headers["x-content-type-options"] == "nosniff"
        for path in ("/api/health", "/static/js/api.js"):
            r = client.get(path)
            assert r.headers["x-content-type-options"] == "nosniff", path
            assert "content-security-policy" not in r.headers, path  # not a page


def test_frame_ancestors_takes_origins_and_refuses_header_injection(tmp_path):
    from app.settings import Settings

    with client_for(settings_for(tmp_path, frame_ancestors="https://canvas.example.edu 'self'")) as client:
        csp = client.get("/").headers["content-security-policy"]
        assert csp.endswith("frame-ancestors https://canvas.example.edu 'self'"), csp
    for bad in ("'none'; script-src *", "https://x.edu\r\nSet-Cookie: a=b", "*", ""):
        with pytest.raises(ValueError, match="frame_ancestors"):
            Settings(frame_ancestors=bad)
