"""One playback clock for every session of the explorer.

A single thread ticks every registered session, in rounds that start on a grid FRAME_S apart:
a round that starts late (the thread may wait for the interpreter's lock after its sleep) does
not move the grid, so the rounds keep their rate; one late by a whole frame starts the grid
again. Under load a round starts no sooner than its drawing allows: drawing takes at most
PLAYBACK_SHARE of the time from one round's start to the next's, so frames come further apart
(playback stays in real time, with fewer frames) instead of simulations and GUI updates
waiting. A round's drawing is the clock thread's own CPU time: the time it spends waiting for
the lock while other threads run is theirs.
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
        last = due = time.perf_counter()  # the last round's start, and when the next is due
        drawing = 0.0  # the last round's CPU time [s]
        while True:
            due = max(due + FRAME_S, last + drawing / PLAYBACK_SHARE)
            if due < time.perf_counter() - FRAME_S:  # a whole frame late: the grid anew
                due = time.perf_counter()
            time.sleep(max(0.0, due - time.perf_counter()))
            now, started = time.perf_counter(), time.thread_time()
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
            drawing = time.thread_time() - started
