"""The class mode's load: "Send to class" on a real `flexarm serve` with a class of websocket
tabs (tests/viser_client.py, one loopback address each, as bench_sessions.py's students).

One tab becomes the instructor's with the secret, sets δ and sends it; each send is timed from
the click until every student tab has been sent the new δ (its δ box shows it: what the tab
draws at once) and until every one has its new tf (the run made and shown). The baseline,
measured in the same run, is one tab's own δ change: sent until its tf arrives.

    .venv/bin/python bench/bench_class.py [--students 30] [--sends 5] [--paused]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))  # see viser_client.py
from bench_explorer import DELTAS, tf_texts
from bench_sessions import Client, student_address
from serving import serve_flexarm

from app.explorer.typed_numbers import shown_number

TARGET_S = 2.0  # every tab of the class has the setting sent within this
SECRET = "bench-instructor-secret"
SEND_TIMEOUT_S = 60.0


async def measure(url: str, students: int, sends: int, paused: bool) -> dict[str, Any]:
    texts = tf_texts()
    teacher = Client(url, texts, "127.0.0.1")
    clients = [Client(url, texts, student_address(k)) for k in range(students)]
    for client in (teacher, *clients):
        client.connect()
    ready = await asyncio.gather(*(c.start() for c in (teacher, *clients)))
    if not all(ready):
        raise RuntimeError(f"{ready.count(False)} of {students + 1} tabs never showed a result")
    if paused:
        for client in (teacher, *clients):
            client.click(client.pause_id)
    tab = teacher.tab
    tab.send_update(tab.find("Instructor"), {"value": SECRET})
    tab.send_update(tab.find("Become instructor"), {"value": True})
    send = tab.find("Send to class")
    reached: list[float] = []  # per send: until every tab had δ [s]
    shown: list[float] = []  # per send: until every tab showed its tf [s]
    baseline: list[float] = []
    for k in range(sends):
        delta = DELTAS[1 + k % (len(DELTAS) - 1)]
        own = await teacher.set_delta(delta)
        if own is None:
            raise RuntimeError(f"the instructor's δ = {delta} never ran")
        baseline.append(own)
        text = shown_number(delta)
        start = time.perf_counter()
        teacher.click(send)

        async def arrival(client: Client, text: str = text, delta: float = delta,
                          start: float = start) -> float:
            if not await client.tab.until(lambda: client.tab.value(client.delta_id) == text,
                                          SEND_TIMEOUT_S):
                raise RuntimeError(f"δ = {text} never reached a student's tab")
            at = time.perf_counter() - start
            if not await client.tab.until(lambda: client.shown_tf() == texts[delta],
                                          SEND_TIMEOUT_S):
                raise RuntimeError(f"δ = {text} never ran in a student's tab")
            return at

        values = await asyncio.gather(*(arrival(c) for c in clients))
        reached.append(max(values))
        shown.append(time.perf_counter() - start)
    errors = [e for c in clients for e in c.errors]
    for client in (teacher, *clients):
        client.close()
    return {"reached": reached, "shown": shown, "baseline": baseline, "errors": errors}


def run(students: int = 30, sends: int = 5, paused: bool = False) -> dict[str, Any]:
    """A bench.Row dict: "Send to class" to `students` tabs."""
    with serve_flexarm("--instructor-token", SECRET) as served:
        m = asyncio.run(measure(served.url, students, sends, paused))
    base = statistics.median(m["baseline"])
    median = statistics.median(m["reached"])
    return {
        "case": f"explorer: Send to class, {students} student tabs, playback "
                f"{'paused' if paused else 'on'}",
        "unit": "s", "samples": m["reached"], "target": TARGET_S,
        "baseline_s": base, "ratio": base / median,
        "veto": f"{len(m['errors'])} errors" if m["errors"] else None,
        "note": f"click until every tab has the new δ (the last of {students}); every tab "
                f"shows its run after {statistics.median(m['shown']):.2f} s (median of "
                f"{sends}); baseline: one tab's own δ change until its tf",
        "extra": {"shown_s": m["shown"], "errors": m["errors"][:20]},
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--students", type=int, default=30)
    parser.add_argument("--sends", type=int, default=5)
    parser.add_argument("--paused", action="store_true", help="tabs not playing back")
    args = parser.parse_args()
    print(json.dumps(run(args.students, args.sends, args.paused), indent=2,
                     ensure_ascii=False))
