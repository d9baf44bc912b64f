"""One playback clock for every session of the explorer.

A single thread ticks every registered session FRAME_S apart. When drawing all of them takes
longer than PLAYBACK_SHARE of the time, frames come further apart (playback stays in real
time, with fewer frames) instead of simulations and GUI updates waiting.
"""

from __future__ import annotations

import threading
import time
import traceback
from typing import Protocol

FRAME_S = 1 / 30  # animation frame period [s]
PLAYBACK_SHARE = 2 / 3  # under load, frames slow down so drawing takes at most this share of
# the server's time (the rest is for simulations and GUI updates: a class's runs, one a student
# every few seconds, need far less; `make soak` measures both)


class Animated(Protocol):
    def tick(self, now: float, dt: float) -> None:
        """Advance by dt seconds to time `now` (perf_counter) and draw if anything changed."""

    def close(self) -> None:
        """Stop: called when a tick raised."""


class PlaybackClock:
    """Ticks its sessions from one daemon thread, started with the first session."""

    def __init__(self) -> None:
        self.sessions: list[Animated] = []
        self.lock = threading.Lock()
        self.thread: threading.Thread | None = None

    def add(self, session: Animated) -> None:
        with self.lock:
            self.sessions.append(session)
            if self.thread is None:
                self.thread = threading.Thread(target=self._run, name="playback", daemon=True)
                self.thread.start()

    def remove(self, session: Animated) -> None:
        with self.lock:
            if session in self.sessions:
                self.sessions.remove(session)

    def _run(self) -> None:
        last = time.perf_counter()
        busy = 0.0  # how long the last round of drawing took [s]
        while True:
            time.sleep(max(FRAME_S - busy, busy * (1 / PLAYBACK_SHARE - 1)))
            now = time.perf_counter()
            dt, last = now - last, now
            with self.lock:
                sessions = list(self.sessions)
            for session in sessions:
                try:
                    session.tick(now, dt)
                except Exception:  # one broken session must not stop the others' playback
                    traceback.print_exc()
                    self.remove(session)
                    session.close()
            busy = time.perf_counter() - now
