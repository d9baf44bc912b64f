"""One playback clock for every session of the explorer.

A single thread ticks every registered session FRAME_S apart, each round of them inside
`each_round` (in the explorer, one_wakeup: a round's frames leave with one wake-up of viser's
event loop). When drawing all of them takes longer than PLAYBACK_SHARE of the time, frames
come further apart (playback stays in real time, with fewer frames) instead of simulations and
GUI updates waiting. A tick that raises costs its tab that frame (the error is logged); a tab
whose ticks keep failing is no longer animated, and says so in its status line, while the rest
of it goes on working.
"""

from __future__ import annotations

import sys
import threading
import time
import traceback
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from typing import Protocol

FRAME_S = 1 / 30  # animation frame period [s]
PLAYBACK_SHARE = 2 / 3  # under load, frames slow down so drawing takes at most this share of
# the server's time (the rest is for simulations and GUI updates: a class's runs, one a student
# every few seconds, need far less; `make soak` measures both)
FAILED_TICKS = 30  # a tab's ticks failing in a row (a second of frames) stop its playback
STOPPED = ("Playback stopped: {error}. The rest of this tab still works; reload the page to "
           "play again.")


class Animated(Protocol):
    def tick(self, now: float, dt: float) -> None:
        """Advance by dt seconds to time `now` (perf_counter) and draw if anything changed."""

    def tell(self, kind: str | None, text: str = "") -> None:
        """Say this in the tab's status line ("error": what went wrong)."""


class PlaybackClock:
    """Ticks its sessions from one daemon thread, started with the first session."""

    def __init__(self, each_round: Callable[[], AbstractContextManager[None]] = nullcontext
                 ) -> None:
        self.each_round = each_round  # the context of a round of every session's frames
        self.sessions: list[Animated] = []
        self.failed: dict[int, int] = {}  # id(session) -> its ticks failed in a row
        self.logged: set[int] = set()  # the sessions whose failure the log has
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
            self.failed.pop(id(session), None)
            self.logged.discard(id(session))

    def _run(self) -> None:
        last = time.perf_counter()
        due = last + FRAME_S  # when the next round of frames is due
        while True:
            time.sleep(max(0.0, due - time.perf_counter()))
            start = time.perf_counter()
            with self.lock:
                sessions = list(self.sessions)
            try:
                # A round's frames are for its due time: a late wake-up (the sleep's own, or
                # the interpreter's lock taken meanwhile) delays that round alone, and rounds
                # FRAME_S apart show frames FRAME_S apart.
                with self.each_round() if sessions else nullcontext():
                    self._tick_all(sessions, due, due - last)
            except Exception:  # (the round's block itself failed: logged, and the clock goes on)
                traceback.print_exc()
            end = time.perf_counter()
            last, due = due, max(due + FRAME_S, end + (end - start) * (1 / PLAYBACK_SHARE - 1))

    def _tick_all(self, sessions: list[Animated], now: float, dt: float) -> None:
        for session in sessions:
            try:
                session.tick(now, dt)
            except Exception as exc:  # one broken session must not stop the others'
                self._failed(session, exc)
            else:
                self.failed.pop(id(session), None)

    def _failed(self, session: Animated, exc: Exception) -> None:
        """A session's tick raised: logged the first time (a tab failing every other frame
        would fill the log), and its playback stopped (and the tab told) once FAILED_TICKS
        have in a row."""
        count = self.failed[id(session)] = self.failed.get(id(session), 0) + 1
        if id(session) not in self.logged:
            self.logged.add(id(session))
            traceback.print_exc()
        if count >= FAILED_TICKS:
            print(f"flexarm explorer: a tab's playback stopped after {count} failed frames: "
                  f"{type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
            self.remove(session)
            try:
                session.tell("error", STOPPED.format(error=f"{type(exc).__name__}: {exc}"))
            except Exception:  # (its tab has gone meanwhile)
                traceback.print_exc()
