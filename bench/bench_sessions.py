"""Explorer server load: N clients on a real `flexarm serve`, each changing δ once per second.

Each client is a tests/viser_client.py tab, speaking viser's websocket protocol as the page
does: it reports a camera (which makes it a connected client, so the server opens a session
for it), receives and decodes every message the server sends it (GUI updates, and the scene
updates of its session's playback, up to 30 frames a second), and sets δ with the message the
slider sends. An update is timed from sending the new δ until the metrics panel's content with
that δ's tf arrives; a tab's frame rate is the time slider's moves it received a second. A
playing class passes if the median update takes at most TARGET_S, nothing failed, memory
stayed flat and every tab got TARGET_FRAMES_PER_S or more.

The server is the explorer itself, one process with its simulation worker processes, and its
memory and CPU time are reported for both (from /proc), and how long the tabs, all opened at
once as a class joining, took until every one showed its first run. What is not here is a
browser drawing the scene, which happens on the students' machines (bench_explorer.py times
one real tab end to end; 30 headless tabs with software WebGL would take both cores from the
server being measured).

    .venv/bin/python bench/bench_sessions.py [--sessions 30] [--seconds 60] [--paused]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import functools
import json
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))  # see viser_client.py
from bench_explorer import (
    DELTAS,
    memory_samples,
    once_a_second,
    rss_mb,
    tf_texts,
)
from serving import serve_flexarm
from viser_client import ViserTab

TARGET_S = 0.500
TARGET_FRAMES_PER_S = 29.0  # in every playing tab: 30 a second, less one for the clock's sleeps
SESSIONS = 30  # a class
MEMORY_GROWTH_LIMIT = 0.10  # "flat": the second half grows by at most 10%
UPDATE_TIMEOUT_S = 30.0
CONNECT_TIMEOUT_S = 120.0
PRESET_DELTA = 0.1  # the paper preset's δ, which a new session shows first [s]
FAILURE_TEXTS = ("The simulation failed", "Invalid configuration", "cannot reach")
TIME_BOX = "Time [s]"  # the time's box; the slider below it moves with each playback frame


def process_tree(pid: int) -> list[int]:
    """A process and its children (the server's simulation workers), and theirs."""
    found, pids = [], [pid]
    while pids:
        p = pids.pop()
        try:
            children = [int(c) for task in Path(f"/proc/{p}/task").iterdir()
                        for c in (task / "children").read_text().split()]
        except (FileNotFoundError, ProcessLookupError):
            continue  # a process that just ended
        found.append(p)
        pids.extend(children)
    return found


def server_rss_mb(pid: int) -> float:
    """Resident memory of a process and its children (the simulation workers) [MB]."""
    total = 0.0
    for p in process_tree(pid):
        with contextlib.suppress(FileNotFoundError, ProcessLookupError):
            total += rss_mb(p)
    return total


def cpu_seconds(pid: int) -> float:
    """The CPU time a process has used, all its threads together [s] (0 once it has ended)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


def server_cpu_seconds(pid: int) -> tuple[float, float]:
    """CPU time so far of the server process and of its simulation workers together [s]."""
    return cpu_seconds(pid), sum(cpu_seconds(p) for p in process_tree(pid)[1:])


def student_address(k: int) -> str:
    """The k-th student's address: one loopback address each (127.0.0.2, ...), as students
    reach the explorer from their own machines."""
    return f"127.0.{(k + 2) // 256}.{(k + 2) % 256}"


class Client:
    """One student's tab in the benchmark: a ViserTab that changes δ and times how long its tf
    takes to arrive, and the errors it saw (a failed run, a timeout, an abnormal close)."""

    def __init__(self, url: str, texts: dict[float, str], source: str | None = None) -> None:
        self.url, self.source = url, source  # source: the student's own (loopback) address
        self.texts = texts
        self.tab: ViserTab | None = None
        self.reported: list[str] = []  # failures the server showed in this tab
        self.timeouts: list[str] = []
        self.delta_id = self.pause_id = self.time_id = ""  # the controls' uuids, from start()

    def connect(self) -> None:
        self.tab = ViserTab(self.url, on_message=self._watch, source=self.source)

    def _watch(self, message: dict[str, Any]) -> None:
        """(On the tab's receiving thread.) Any failure the server shows, even briefly."""
        fields = message.get("updates" if message["type"] == "GuiUpdateMessage" else "props",
                             {})
        for content in (v for v in fields.values() if isinstance(v, str)):  # markdown, html
            if any(text in content for text in FAILURE_TEXTS):
                self.reported.append(f"server reported: {content[:200]}")

    def shown_tf(self) -> str | None:
        """The tf text of the metrics panel ("tf = 1.2245 s"), once it shows one."""
        content = self.tab.text_containing("**tf = ")
        return content.split("**", 2)[1] if content else None

    def ready(self) -> bool:
        """The session's first run is shown, with the controls this client uses."""
        return (self.shown_tf() == self.texts[PRESET_DELTA]
                and None not in (self.tab.uuid_of("δ [s]"), self.tab.uuid_of("Pause"),
                                 self.tab.uuid_of(TIME_BOX)))

    async def start(self) -> bool:
        """Until `ready()` (False after CONNECT_TIMEOUT_S); then note the controls' uuids."""
        if not await self.tab.until(self.ready, CONNECT_TIMEOUT_S):
            return False
        self.delta_id = self.tab.find("δ [s]")
        self.pause_id = self.tab.find("Pause")  # (its label turns to Play; its uuid stays)
        self.time_id = self.tab.slider_below(TIME_BOX)
        return True

    @property
    def errors(self) -> list[str]:
        closed = [] if self.tab.close_error is None else [self.tab.close_error]
        return [*self.reported, *self.timeouts, *closed]

    @property
    def frames(self) -> int:
        """Playback frames received so far: the time slider's moves this tab was sent."""
        return self.tab.value_updates.get(self.time_id, 0)

    def click(self, uuid: str) -> None:
        self.tab.send_update(uuid, {"value": True})

    async def set_delta(self, delta: float,
                        superseded: Callable[[], bool] | None = None) -> float | None:
        """Send a new δ; seconds until its metrics arrived, or None after UPDATE_TIMEOUT_S. If
        `superseded()` turns true meanwhile (something else replaced the δ sent), None, and no
        timeout."""
        start = time.perf_counter()
        self.tab.send_update(self.delta_id, {"value": str(delta)})  # typed text
        replaced = superseded or (lambda: False)
        if await self.tab.until(lambda: self.shown_tf() == self.texts[delta] or replaced(),
                                UPDATE_TIMEOUT_S):
            return None if replaced() else time.perf_counter() - start
        self.timeouts.append(f"δ = {delta}: metrics not shown within {UPDATE_TIMEOUT_S:g} s")
        return None

    def close(self) -> None:
        self.tab.close()


async def measure(url: str, server_pid: int, sessions: int, seconds: float,
                  paused: bool) -> dict[str, Any]:
    texts = tf_texts()
    clients = [Client(url, texts, student_address(k)) for k in range(sessions)]
    opened = time.monotonic()
    for client in clients:
        client.connect()
    ready = await asyncio.gather(*(c.start() for c in clients))
    joined_s = time.monotonic() - opened
    if not all(ready):
        raise RuntimeError(f"{ready.count(False)} of {sessions} sessions never showed a result")
    if paused:
        for client in clients:
            client.click(client.pause_id)
    latencies: list[float] = []

    async def change(index: int, client: Client, k: int) -> None:
        # Never PRESET_DELTA (DELTAS[0]), which is on screen at the start.
        seconds_taken = await client.set_delta(DELTAS[1 + (index + k) % (len(DELTAS) - 1)])
        if seconds_taken is not None:
            latencies.append(seconds_taken)

    frames_before = [c.frames for c in clients]
    cpu_before = server_cpu_seconds(server_pid)
    started = time.monotonic()
    async with memory_samples(lambda: server_rss_mb(server_pid)) as memory:
        await asyncio.gather(*(  # staggered across the second
            once_a_second(seconds, i / sessions, functools.partial(change, i, c))
            for i, c in enumerate(clients)))
        elapsed = time.monotonic() - started
        frame_rates = [(c.frames - f0) / elapsed for c, f0 in zip(clients, frames_before,
                                                                    strict=True)]
        cpu = [(after - before) / elapsed for before, after in
               zip(cpu_before, server_cpu_seconds(server_pid), strict=True)]
    for client in clients:
        client.close()
    return {"latencies": latencies, "errors": [e for c in clients for e in c.errors],
            "memory_mb": memory, "frame_rates": frame_rates, "server_cpu": cpu[0],
            "workers_cpu": cpu[1], "joined_s": joined_s}


def run(sessions: int = SESSIONS, seconds: float = 60.0,
        paused: bool = False) -> dict[str, Any]:
    """A bench.Row dict for the concurrent-sessions case."""
    with serve_flexarm() as served:
        m = asyncio.run(measure(served.url, served.pid, sessions, seconds, paused))
    errors, memory, frame_rates = m["errors"], m["memory_mb"], m["frame_rates"]
    half = len(memory) // 2  # the start includes every session's first run
    growth = (max(memory[half:]) - memory[half]) / memory[half]
    slowest = min(frame_rates)
    veto = (f"{len(errors)} errors" if errors else f"memory grew {growth:.0%}"
            if growth > MEMORY_GROWTH_LIMIT else
            f"playback {slowest:.1f} frames/s in the slowest tab, below {TARGET_FRAMES_PER_S:g}"
            if not paused and slowest < TARGET_FRAMES_PER_S else None)
    playback = ("paused" if paused else f"playing ({slowest:.1f} frames/s in the slowest tab, "
                f"median {statistics.median(frame_rates):.1f})")
    return {
        "case": f"explorer: {sessions} sessions, 1 change/s each for {seconds:g} s, playback "
                f"{'paused' if paused else 'on'}",
        "unit": "s", "samples": m["latencies"], "target": TARGET_S, "veto": veto,
        "note": f"websocket clients on flexarm serve, {playback}; all {sessions}, opened at "
                f"once, showed their first run after {m['joined_s']:.1f} s; "
                f"{len(m['latencies'])} updates, {len(errors)} errors; server CPU "
                f"{m['server_cpu']:.0%} of a core, its simulation workers "
                f"{m['workers_cpu']:.0%}; server RSS {memory[0]:.0f} → {memory[-1]:.0f} MB "
                f"({growth:+.1%} in the second half)",
        "extra": {"errors": errors[:20], "rss_mb": memory, "frames_per_s": frame_rates,
                  "server_cpu_cores": m["server_cpu"], "workers_cpu_cores": m["workers_cpu"],
                  "joined_s": m["joined_s"]},
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=int, default=SESSIONS)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--paused", action="store_true", help="sessions not playing back")
    args = parser.parse_args()
    row = run(args.sessions, args.seconds, paused=args.paused)
    samples = row.pop("samples")
    if samples:
        row["median_s"] = statistics.median(samples)
        row["max_s"] = max(samples)
    print(json.dumps(row, indent=2, ensure_ascii=False))
