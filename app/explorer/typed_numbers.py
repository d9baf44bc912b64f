"""Numbers as a person types them into a box: read exactly as typed, or refused.

A browser's number box rewrites what is typed before the server sees it (it drops the "e" of
"1e9" and sends 19, and the comma of "0,2" and sends 2), so the explorer's typed numbers come
as text and are read here. A number is an optional sign, digits with at most one decimal
separator (a point, or a comma as most of Europe writes it), and an optional exponent:
"2.5e-1", "1E3", "-0.5", ".25", "0,2". Anything else, a thousands separator included, is
refused with a message rather than guessed at.
"""

from __future__ import annotations

import math
import re
import threading
import time
from collections.abc import Callable
from typing import Any

import viser

from .tab_callbacks import assign

NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:[.,][0-9]*)?|[.,][0-9]+)(?:[eE][+-]?[0-9]+)?")
MAX_TYPED_CHARS = 40  # longer text is not a number anyone types
TYPING_PAUSE_S = 0.6  # what is typed is read once typing has paused this long [s]


def read_number(text: str) -> float:
    """The number `text` spells (surrounding spaces ignored); ValueError, saying what is
    wrong, if it spells none or one too large for a double."""
    typed = text.strip()
    if not typed:
        raise ValueError("empty: type a number")
    if len(typed) > MAX_TYPED_CHARS or NUMBER.fullmatch(typed) is None:
        shown = typed if len(typed) <= MAX_TYPED_CHARS else typed[:MAX_TYPED_CHARS] + "…"
        raise ValueError(f"{shown!r} is not a number (e.g. 0.25, -1.5, 2e-3, or 0,25)")
    value = float(typed.replace(",", "."))
    if not math.isfinite(value):
        raise ValueError(f"{typed!r} is too large a number")
    return value


def read_whole_number(text: str, lo: int, hi: int) -> int:
    """The whole number in [lo, hi] that `text` spells (read_number: "20", "2e1", "20,0");
    ValueError saying what is wrong otherwise."""
    value = read_number(text)
    if not (value.is_integer() and lo <= value <= hi):
        raise ValueError(f"must be an integer in [{lo}, {hi}], got {text.strip()}")
    return int(value)


def shown_number(value: float) -> str:
    """A value as its box shows it: every digit a double needs to read back as itself,
    without an exponent where a person would not write one ("0.2", "1000", "2.5e-07")."""
    if value == int(value) and abs(value) < 1e15:
        return str(int(value))
    return repr(float(value))


class TypedNumbers:
    """The text boxes of one tab that numbers are typed into, by configuration path. A box
    sends every keystroke: a number its field allows is given to `take(path, value)` at once
    (`allowed(path, value)` says; an int for a whole number in `integers`), while what is
    not (yet) one, such as "1e" on the way to "1e9", waits until typing has paused for
    TYPING_PAUSE_S (`tick`, on the playback clock) and is then refused with
    `refuse(path, message)` ("not a number"), or given to `take`, which refuses a number
    out of range. `show` puts the value in effect into a box, unless it is being typed
    into."""

    def __init__(self, boxes: dict[str, viser.GuiTextHandle], integers: set[str],
                 allowed: Callable[[str, float | int], bool],
                 take: Callable[[str, float | int], None],
                 refuse: Callable[[str, str], None]) -> None:
        self.boxes, self.integers = boxes, integers
        self.allowed, self.take, self.refuse = allowed, take, refuse
        self.lock = threading.Lock()
        self.pending: dict[str, tuple[str, float]] = {}  # path -> (text, when it came)
        self.shown: dict[str, str] = {path: box.value for path, box in boxes.items()}
        for path, box in boxes.items():
            box.on_update(lambda event, path=path: self._typed(path, event.target.value))

    def _read(self, path: str, text: str) -> float | int:
        value = read_number(text)
        return int(value) if path in self.integers and value == int(value) else value

    def _typed(self, path: str, text: str) -> None:
        with self.lock:
            self.pending.pop(path, None)
            if text == self.shown[path]:  # what `show` put there, or the value in effect as
                return  # it was typed
        try:
            value = self._read(path, text)
        except ValueError:
            value = None
        if value is not None and self.allowed(path, value):
            self.take(path, value)
            return
        with self.lock:
            self.pending[path] = (text, time.perf_counter())

    def tick(self, now: float) -> None:
        """Refuse what has been typed, is no allowed number and was left for TYPING_PAUSE_S
        by `now` (perf_counter)."""
        if not self.pending:  # (nothing typed: every tab, at every tick of the clock)
            return
        with self.lock:
            due = [(path, text) for path, (text, at) in self.pending.items()
                   if now - at >= TYPING_PAUSE_S]
            for path, _ in due:
                del self.pending[path]
        for path, text in due:
            try:
                value = self._read(path, text)
            except ValueError as exc:
                self.refuse(path, f"{path}: {exc}")
            else:
                self.take(path, value)

    def show(self, path: str, value: Any) -> None:
        """The value in effect for `path` into its box (none for a choice)."""
        box = self.boxes.get(path)
        if box is None:
            return
        with self.lock:
            if path in self.pending:
                return  # being typed into
            if _spells(box.value, value):  # showing it already (as typed: "0,25", "1e3")
                self.shown[path] = box.value
                return
            self.shown[path] = text = shown_number(value)
        assign(box, text)

    def clear(self, path: str) -> None:
        """Empty the box of `path` (it shows no value for now), unless it is being typed
        into."""
        with self.lock:
            if path in self.pending:
                return
            self.shown[path] = ""
        assign(self.boxes[path], "")


def _spells(text: str, value: Any) -> bool:
    try:
        return read_number(text) == value
    except ValueError:
        return False
