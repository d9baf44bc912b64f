"""Explorer server load: N sessions, each changing δ once per second, without browsers.

Each session is the explorer's own `app.server.Session` on its own in-process viser server
(whose GUI and scene stand in for one tab's, as in tests/test_app.py), all sharing the
`flexarm serve` simulation pool (`SimulationPool`: one worker process per core). An update is
timed from the value change (the δ handle's value set, which runs the handle's callbacks as a
tab's input does) until the
session has installed the result of that value, i.e. its metrics panel shows it. This
measures the server's capacity: the simulations queueing on 2 cores and the GUI updates they
produce. The browser side of many tabs cannot be measured here (20 headless tabs with
software WebGL take both cores on their own; see bench_explorer.py), and one tab's
end-to-end latency is measured there.

    .venv/bin/python bench/bench_sessions.py [--sessions 20] [--seconds 60]
"""

from __future__ import annotations

import argparse
import json
import statistics
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import viser

from app.ports import free_port
from app.server import Session, SimulationPool

TARGET_S = 0.500
MEMORY_GROWTH_LIMIT = 0.10  # "flat": at most 10% growth over the run
DELTAS = [round(0.11 + 0.01 * k, 2) for k in range(20)]  # δ cycled, never the preset's [s]
UPDATE_TIMEOUT_S = 30.0


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def wait_for(predicate: Any, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.002)
    return True


def drive(session: Session, index: int, sessions: int, seconds: float,
          latencies: list[float], errors: list[str]) -> None:
    """Change δ once a second, staggered across sessions; time each update."""
    time.sleep(index / sessions)
    start = time.monotonic()
    for k in range(int(seconds)):
        delta = DELTAS[(index + k + 1) % len(DELTAS)]
        t0 = time.perf_counter()
        session.controls.params["maneuver.delta"].value = delta  # as a tab's input does

        def shown(delta: float = delta) -> bool:
            r = session.result
            return r is not None and r.config.maneuver.delta == delta and not session.running

        if wait_for(shown, UPDATE_TIMEOUT_S):
            latencies.append(time.perf_counter() - t0)
        else:
            errors.append(f"session {index}: δ = {delta} not shown within {UPDATE_TIMEOUT_S} s")
        if session.run_error or session.input_error:
            errors.append(f"session {index}: {session.run_error or session.input_error}")
        time.sleep(max(0.0, start + k + 1 - time.monotonic()))


def run(sessions: int = 20, seconds: float = 60.0, playing: bool = True) -> dict[str, Any]:
    """A bench.Row dict for the concurrent-sessions case."""
    simulations = SimulationPool("paper")
    executor = ThreadPoolExecutor(max_workers=simulations.workers)
    servers = [viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
               for _ in range(sessions)]
    tabs = [Session(server, "paper", executor, simulate=simulations) for server in servers]
    if not playing:
        for tab in tabs:
            tab.set_playing(False)
    wait_for(lambda: all(t.result is not None for t in tabs), 120.0)
    memory = [rss_mb()]
    latencies: list[float] = []
    errors: list[str] = []
    threads = [threading.Thread(target=drive, args=(t, i, sessions, seconds, latencies, errors))
               for i, t in enumerate(tabs)]
    sampling = threading.Event()

    def sample_memory() -> None:
        while not sampling.wait(5.0):
            memory.append(rss_mb())

    sampler = threading.Thread(target=sample_memory)
    sampler.start()
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    sampling.set()
    sampler.join()
    memory.append(rss_mb())
    for tab in tabs:
        tab.close()
    for server in servers:
        server.stop()
    executor.shutdown()
    simulations.close()
    # "Flat": compare the second half's memory with the first's (the start includes warm-up).
    half = len(memory) // 2
    growth = (max(memory[half:]) - memory[half]) / memory[half]
    ok = not errors and growth <= MEMORY_GROWTH_LIMIT
    return {
        "case": f"explorer server: {sessions} sessions, 1 change/s each for {seconds:g} s",
        "unit": "s", "samples": latencies, "target": TARGET_S,
        "veto": None if ok else (f"{len(errors)} errors" if errors
                                 else f"memory grew {growth:.0%}"),
        "note": f"in-process sessions, no browser; {len(latencies)} updates, {len(errors)} "
                f"errors; RSS {memory[0]:.0f} → {memory[-1]:.0f} MB ({growth:+.1%} in the "
                f"second half)",
        "extra": {"errors": errors[:20], "rss_mb": memory},
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=int, default=20)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--paused", action="store_true", help="sessions not playing back")
    args = parser.parse_args()
    row = run(args.sessions, args.seconds, playing=not args.paused)
    samples = row.pop("samples")
    if samples:
        row["median_s"] = statistics.median(samples)
        row["max_s"] = max(samples)
    print(json.dumps(row, indent=2, ensure_ascii=False))
