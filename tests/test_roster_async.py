"""A roster import hashes every new access code (scrypt, slow on purpose): in a thread, never on the event
loop, so the server answers other requests meanwhile (issue 18, item 5).

Timing on a loaded machine: the bound is relative. Health answers that are stalled behind the event loop
take about as long as what is left of the import; answered from their own thread they take a small part
of it.
"""

from __future__ import annotations

import threading
import time

import httpx

from test_api_support import live_server, settings_for

TOKEN = "instructor-token-for-roster-tests"
STUDENTS = 30


def _roster(n: int) -> str:
    return "student_id,last_name,first_name,email\n" + "".join(
        f"s{i:03d},Last{i},First{i},s{i}@example.org\n" for i in range(n))


def test_health_answers_while_a_roster_import_hashes_codes(tmp_path):
    settings = settings_for(tmp_path, workers=1, instructor_token=TOKEN)
    with live_server(settings) as url:
        assert httpx.get(f"{url}/api/health", timeout=30).status_code in (200, 503)  # warm: first answer
        result: dict = {}

        def import_roster() -> None:
            t0 = time.monotonic()
            r = httpx.post(f"{url}/api/instructor/roster", content=_roster(STUDENTS), timeout=120,
                           headers={"content-type": "text/csv", "Authorization": f"Bearer {TOKEN}"})
            result.update(response=r, started=t0, ended=time.monotonic())

        worker = threading.Thread(target=import_roster)
        worker.start()
        time.sleep(0.1)  # the import is under way: parsed, hashing
        latencies = []
        with httpx.Client(timeout=120) as client:
            while worker.is_alive():
                t = time.monotonic()
                r = client.get(f"{url}/api/health")
                done = time.monotonic()
                assert r.status_code in (200, 503), r.text
                if worker.is_alive():  # answered while the import was still running
                    latencies.append(done - t)
                time.sleep(0.02)
        worker.join()
        r = result["response"]
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["created"] == STUDENTS and all(s["code"] for s in body["students"])
        duration = result["ended"] - result["started"]
        # real hashing takes long enough to measure against (~50 ms a code); else the test proves nothing
        assert duration > 0.5, f"the import took {duration:.2f} s: too fast to tell"
        assert len(latencies) >= 3, (latencies, duration)
        # stalled behind the event loop, the first answer would wait for most of the import
        assert max(latencies) < max(0.3, duration / 4), (f"health took up to {max(latencies):.2f} s during a "
                                                          f"{duration:.2f} s import: {latencies}")
