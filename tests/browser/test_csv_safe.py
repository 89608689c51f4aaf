"""The access-codes CSV is written by the instructor page itself: its cells follow the server's rule
(app/spreadsheet.py), checked on the same table of values in the browser."""

from __future__ import annotations

from app.spreadsheet import safe_cell

VALUES = ['=HYPERLINK("http://127.0.0.1:9/?leak="&A1;"click") Alice', "+Bob", "-Carol", "@Dave", "\tEve",
          "\rFrank", "-1.5", "+3", "1e5", "Ada Lovelace", "\t5", "-", "s1"]


def test_the_pages_csv_cells_match_the_servers(page, server):
    page.goto(f"{server}/instructor")
    page.wait_for_load_state("networkidle")
    got = page.evaluate("async (vals) => { const m = await import('/static/js/instructor.js');"
                        " return vals.map((v) => m.csvSafe(v)); }", VALUES)
    assert got == [safe_cell(v) for v in VALUES]
