"""One playback clock for every session of the explorer.

A single thread ticks every registered session FRAME_S apart, on a schedule (`next_round`): a
round that wakes a little late does not make the next one late too. When drawing all of them
takes longer than PLAYBACK_SHARE of the time, frames come further apart (playback stays in real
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
        last = due = time.perf_counter()  # the last round's start, and when the next is due
        while True:
            time.sleep(max(0.0, due - time.perf_counter()))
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
            due = next_round(due, now, busy)


def next_round(due: float, start: float, busy: float) -> float:
    """When the round after one due at `due` that started at `start` and drew for `busy`
    seconds is due (perf_counter times): FRAME_S after it was due, so a round that started late
    (the interpreter's lock is handed over a few milliseconds after a sleep ends, when other
    threads hold it) does not make every later one late too, and 30 rounds take a second; but
    no earlier than busy / PLAYBACK_SHARE after its start, nor before its start if it was a
    whole frame late (no burst of rounds to catch up)."""
    on_time = due if start - due < FRAME_S else start
    return max(on_time + FRAME_S, start + busy / PLAYBACK_SHARE)
