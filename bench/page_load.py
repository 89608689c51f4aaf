"""How long the pages take to become usable in a real browser (a benchmark, not a test).

Run:  python -m bench.page_load [--repeat 5]

Starts the server (uvicorn on a loopback port, SQLite in a temporary folder) and Debian's Chromium through
Playwright, then opens each page ``--repeat`` times in a fresh browser context (an empty cache, as a
student's first visit) and reads ``document.body.dataset.readyMs``: the milliseconds from the start of
the navigation until the page's script says it is usable (its form filled and wired; plotly, 4.8 MB, is
fetched afterwards). Next to it: the bytes the page fetched until then, and the time of the ``load`` event.

Goal (issue 19): every page usable within 1.5 s on a 2-core machine, loopback network.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for p in (ROOT, ROOT / "tests" / "browser"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

PAGES = ["/", "/playground", "/exercises/exercise_10_10", "/exercises/programming_exercise"]


def measure(repeat: int) -> list[dict]:
    from playwright.sync_api import sync_playwright

    from browser_support import CHROMIUM, CHROMIUM_ARGS, run_server, wait_js

    rows = []
    with run_server() as url, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            for path in PAGES:
                ready, load, size, viewer = [], [], [], []
                for _ in range(repeat + 1):  # the first visit warms the server's caches, not counted
                    ctx = browser.new_context(viewport={"width": 1280, "height": 800})
                    page = ctx.new_page()
                    got = [0]
                    page.on("response", lambda r: got.__setitem__(0, got[0] + int(r.headers.get("content-length")
                                                                                   or 0)))
                    page.goto(url + path, wait_until="commit")
                    # polled from outside (the pages' CSP refuses Playwright's wait_for_function); readyMs is the
                    # page's own clock, so the polling interval does not enter the figure
                    wait_js(page, "document.body && document.body.dataset.ready === '1'", timeout=60_000)
                    ms = float(page.evaluate("Number(document.body.dataset.readyMs)"))
                    if path == "/playground":  # its 3-D viewer is built right after the form is usable
                        wait_js(page, "document.body.dataset.viewerMs", timeout=60_000)
                        viewer.append(float(page.evaluate("Number(document.body.dataset.viewerMs)")))
                    fetched = got[0]
                    page.wait_for_load_state("load")
                    t_load = float(page.evaluate("performance.getEntriesByType('navigation')[0].loadEventEnd"))
                    ctx.close()
                    ready.append(ms), load.append(t_load), size.append(fetched)
                rows.append({"page": path, "ready_ms": statistics.median(ready[1:]), "ready_max_ms": max(ready[1:]),
                             "load_ms": statistics.median(load[1:]), "kB": statistics.median(size[1:]) / 1e3,
                             "viewer_ms": statistics.median(viewer[1:]) if viewer else None})
        finally:
            browser.close()
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="visits per page (after one warm-up visit)")
    ap.add_argument("--load", type=int, default=0, help="busy processes beside the browser (a loaded machine)")
    args = ap.parse_args(argv)
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.load)]
    try:
        rows = measure(args.repeat)
    finally:
        for h in hogs:
            h.kill()
    if args.load:
        print(f"with {args.load} busy process(es) beside the browser and the server")
    print(f"{'page':36} {'usable (median)':>16} {'usable (max)':>13} {'load event':>11} {'fetched until usable':>21}")
    for r in rows:
        print(f"{r['page']:36} {r['ready_ms']:13.0f} ms {r['ready_max_ms']:10.0f} ms {r['load_ms']:8.0f} ms "
              f"{r['kB']:17.0f} kB")
    for r in rows:
        if r["viewer_ms"] is not None:
            print(f"{r['page']}: 3-D viewer built at {r['viewer_ms']:.0f} ms (median)")
    worst = max(r["ready_max_ms"] for r in rows)
    print(f"goal: every page usable within 1500 ms: {'met' if worst <= 1500 else 'NOT met'} (worst {worst:.0f} ms)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
