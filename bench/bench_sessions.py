"""Explorer server load: N clients on a real `flexarm serve`, each changing δ once per second.

Each client speaks viser's websocket protocol as the page does: it reports a camera (which
makes it a connected client, so the server opens a session for it), receives and decodes
every message the server sends it (GUI updates, and the scene updates of its session's
playback, up to 30 frames a second), and sets δ with the message the slider sends. An update is
timed from sending the new δ until the metrics panel's content with that δ's tf arrives.

The server is the explorer itself, one process with its simulation worker processes, and its
memory is theirs together. What is not here is a browser drawing the scene, which happens on
the students' machines (bench_explorer.py times one real tab end to end; 20 headless tabs with
software WebGL would take both cores from the server being measured).

    .venv/bin/python bench/bench_sessions.py [--sessions 20] [--seconds 60] [--paused]
"""

from __future__ import annotations

import argparse
import asyncio
import functools
import json
import statistics
import time
from pathlib import Path
from typing import Any

import msgspec
import viser
import websockets
import zstandard
from bench_explorer import (
    DELTAS,
    Server,
    first_line,
    memory_samples,
    once_a_second,
    rss_mb,
    tf_texts,
)

TARGET_S = 0.500
MEMORY_GROWTH_LIMIT = 0.10  # "flat": the second half grows by at most 10%
UPDATE_TIMEOUT_S = 30.0
CONNECT_TIMEOUT_S = 120.0
CAMERA = {"type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0),
          "position": (0.0, -1.0, 1.0), "fov": 1.0, "near": 0.01, "far": 100.0,
          "image_height": 720, "image_width": 1280, "look_at": (0.0, 0.0, 0.0),
          "up_direction": (0.0, 0.0, 1.0)}
PRESET_DELTA = 0.1  # the paper preset's δ, which a new session shows first [s]
FAILURE_TEXTS = ("The simulation failed", "Invalid configuration", "cannot reach")


def server_rss_mb(pid: int) -> float:
    """Resident memory of a process and its children (the simulation workers) [MB]."""
    total = 0.0
    pids = [pid]
    while pids:
        p = pids.pop()
        try:
            total += rss_mb(p)
            for task in Path(f"/proc/{p}/task").iterdir():
                pids.extend(int(c) for c in (task / "children").read_text().split())
        except (FileNotFoundError, ProcessLookupError):
            continue  # a process that just ended
    return total


def decode(frame: bytes) -> list[dict[str, Any]]:
    """The messages of one server frame: [8 B length][8 B compressed length][zstd msgpack]
    [binary buffers] (viser.infra._infra._message_producer)."""
    length = int.from_bytes(frame[:8], "little")
    compressed = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + compressed],
                                                   max_output_size=length)
    return msgspec.msgpack.decode(inner)["messages"]


class PlaybackFrames:
    """The playback frames a tab is sent, counted from its messages: each moves the time
    slider (websocket frames also carry results, downloads and status lines)."""

    def __init__(self) -> None:
        self.slider: str | None = None  # the time slider's uuid, once the tab has it
        self.count = 0

    def see(self, message: dict[str, Any]) -> None:
        kind = message["type"]
        if kind == "GuiSliderMessage" and message["props"].get("label") == "Time [s]":
            self.slider = message["uuid"]
        elif (kind == "GuiUpdateMessage" and message["uuid"] == self.slider
              and "value" in message["updates"]):
            self.count += 1


class Client:
    """One tab's worth of protocol: knows the δ input, the Pause button and the shown tf."""

    def __init__(self, url: str, texts: dict[float, str]) -> None:
        self.url = url
        self.texts = texts
        self.ws: Any = None
        self.delta_id: str | None = None
        self.pause_id: str | None = None
        self.shown_tf: str | None = None  # the tf text of the metrics panel
        self.changed = asyncio.Event()
        self.errors: list[str] = []
        self.playback = PlaybackFrames()

    async def connect(self) -> None:
        self.ws = await websockets.connect(self.url, max_size=None,
                                           subprotocols=[f"viser-v{viser.__version__}"])
        await self.send(CAMERA)
        self.reader = asyncio.create_task(self.read())

    async def send(self, message: dict[str, Any]) -> None:
        await self.ws.send(msgspec.msgpack.encode(message))

    async def read(self) -> None:
        try:
            async for frame in self.ws:
                for message in decode(frame):
                    self.handle(message)
        except websockets.ConnectionClosed as exc:
            if exc.rcvd is None or exc.rcvd.code != 1000:
                self.errors.append(f"connection closed: {first_line(exc)}")

    @property
    def frames(self) -> int:
        """Playback frames received so far (PlaybackFrames)."""
        return self.playback.count

    def handle(self, message: dict[str, Any]) -> None:
        self.playback.see(message)
        kind = message["type"]
        label = message.get("props", {}).get("label")
        if kind in ("GuiSliderMessage", "GuiNumberMessage") and label == "δ [s]":
            self.delta_id = message["uuid"]
        elif kind == "GuiButtonMessage" and label == "Pause":
            self.pause_id = message["uuid"]
        fields = message.get("updates" if kind == "GuiUpdateMessage" else "props", {})
        for content in (v for v in fields.values() if isinstance(v, str)):  # markdown, html
            if content.startswith("**tf = "):
                self.shown_tf = content.split("**", 2)[1]
                self.changed.set()
            elif any(text in content for text in FAILURE_TEXTS):
                self.errors.append(f"server reported: {content[:200]}")

    async def wait_for(self, predicate: Any, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            self.changed.clear()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            try:
                await asyncio.wait_for(self.changed.wait(), remaining)
            except TimeoutError:
                return predicate()
        return True

    async def set_delta(self, delta: float) -> float | None:
        """Send a new δ; seconds until its metrics arrived, or None after UPDATE_TIMEOUT_S."""
        start = time.perf_counter()
        await self.send({"type": "GuiUpdateMessage", "uuid": self.delta_id,
                         "updates": {"value": delta}})
        if await self.wait_for(lambda: self.shown_tf == self.texts[delta], UPDATE_TIMEOUT_S):
            return time.perf_counter() - start
        self.errors.append(f"δ = {delta}: metrics not shown within {UPDATE_TIMEOUT_S:g} s")
        return None

    async def close(self) -> None:
        await self.ws.close()
        await self.reader


async def measure(url: str, server_pid: int, sessions: int, seconds: float,
                  paused: bool) -> dict[str, Any]:
    texts = tf_texts()
    first_text = texts[PRESET_DELTA]
    clients = [Client(url, texts) for _ in range(sessions)]
    for client in clients:
        await client.connect()
    ready = await asyncio.gather(*(
        c.wait_for(lambda c=c: c.shown_tf == first_text and c.delta_id is not None,
                   CONNECT_TIMEOUT_S) for c in clients))
    if not all(ready):
        raise RuntimeError(f"{ready.count(False)} of {sessions} sessions never showed a result")
    if paused:
        for client in clients:
            await client.send({"type": "GuiUpdateMessage", "uuid": client.pause_id,
                               "updates": {"value": True}})
    latencies: list[float] = []

    async def change(index: int, client: Client, k: int) -> None:
        # Never PRESET_DELTA (DELTAS[0]), which is on screen at the start.
        seconds_taken = await client.set_delta(DELTAS[1 + (index + k) % (len(DELTAS) - 1)])
        if seconds_taken is not None:
            latencies.append(seconds_taken)

    frames_before = sum(c.frames for c in clients)
    started = time.monotonic()
    async with memory_samples(lambda: server_rss_mb(server_pid)) as memory:
        await asyncio.gather(*(  # staggered across the second
            once_a_second(seconds, i / sessions, functools.partial(change, i, c))
            for i, c in enumerate(clients)))
        frame_rate = (sum(c.frames for c in clients) - frames_before) / (
            (time.monotonic() - started) * sessions)
    for client in clients:
        await client.close()
    return {"latencies": latencies, "errors": [e for c in clients for e in c.errors],
            "memory_mb": memory, "frames_per_s": frame_rate}


def run(sessions: int = 20, seconds: float = 60.0, paused: bool = False) -> dict[str, Any]:
    """A bench.Row dict for the concurrent-sessions case."""
    with Server() as server:
        url = f"ws://127.0.0.1:{server.port}"
        m = asyncio.run(measure(url, server.process.pid, sessions, seconds, paused))
    errors, memory = m["errors"], m["memory_mb"]
    half = len(memory) // 2  # the start includes every session's first run
    growth = (max(memory[half:]) - memory[half]) / memory[half]
    ok = not errors and growth <= MEMORY_GROWTH_LIMIT
    playback = "paused" if paused else f"playing ({m['frames_per_s']:.0f} frames/s per tab)"
    return {
        "case": f"explorer: {sessions} sessions, 1 change/s each for {seconds:g} s, playback "
                f"{'paused' if paused else 'on'}",
        "unit": "s", "samples": m["latencies"], "target": TARGET_S,
        "veto": None if ok else (f"{len(errors)} errors" if errors
                                 else f"memory grew {growth:.0%}"),
        "note": f"websocket clients on flexarm serve, {playback}; {len(m['latencies'])} "
                f"updates, {len(errors)} errors; server RSS {memory[0]:.0f} → {memory[-1]:.0f} "
                f"MB ({growth:+.1%} in the second half)",
        "extra": {"errors": errors[:20], "rss_mb": memory, "frames_per_s": m["frames_per_s"]},
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=int, default=20)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--paused", action="store_true", help="sessions not playing back")
    args = parser.parse_args()
    row = run(args.sessions, args.seconds, paused=args.paused)
    samples = row.pop("samples")
    if samples:
        row["median_s"] = statistics.median(samples)
        row["max_s"] = max(samples)
    print(json.dumps(row, indent=2, ensure_ascii=False))
