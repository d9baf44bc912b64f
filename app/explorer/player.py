"""A tab's playback of its runs: the Playback and View folders, and the arm in the 3D view
animated on the explorer's playback clock (playback.py), with a marker on the charts.

While playing, the arm is drawn in frames one FRAME_S of the screen's time apart, worked out
FRAMES_AHEAD at a time for the run, the playback range, the speed and the magnification
(scene.arm_frames: arrays ready to send), so a frame is the one nearest to the time on screen,
looked up and sent. Paused, the arm is drawn at the time on screen, and only when something
changed."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager

import numpy as np
import viser

import flexarm_core as fc

from ..runs import KeptRun
from .charts import Plots
from .controls import hide_slider_boxes
from .playback import FRAME_S
from .scene import ArmFrames, ArmScene, arm_frames, view_from_above
from .tab_callbacks import assign
from .typed_numbers import TypedNumbers

MARKER_S = 1.0  # while playing, the chart marker moves this often [s]: each move sends every
# chart's data again, which at 0.4 s took 30 playing tabs from 24.9 to 20.3 frames a second
# (bench/bench_sessions.py)
SPEED_LABEL, TIME_LABEL, MAGNIFICATION_LABEL = "Speed [×]", "Time [s]", "Deflection ×"
SPEED, MAGNIFICATION = (0.1, 2.0), (1, 100)  # what the speed and the magnification take
SPEED_HINT = "Playback speed: 1 is real time. A number in [0.1, 2]."
TIME_HINT = ("The time on screen, in the box once paused (typing or dragging it pauses "
             "playback; the box is empty while playing).")
MAGNIFICATION_HINT = ("Magnification of the beam deflections in the 3D view (real deflections "
                      "are millimetres). An integer in [1, 100].")
FRAMES_AHEAD = 300  # frames worked out at a time: 10 s of playback (the paper run's 3.2 s at
# 0.5x, whole), 0.7 MB


class Player:
    """The playback of one tab: the time on screen (`t_now`, over the longest of the runs
    shown), play and pause, the speed, the deflection magnification and the rigid ghost. The
    speed, the time and the magnification are each typed into a text box (read as typed:
    typed_numbers.py) above a slider. It reaches the tab through `shown()` (the run on screen),
    `updating()` and `refuse(message)` (what was typed is not a value it takes)."""

    def __init__(self, gui: viser.GuiApi, scene: viser.SceneApi,
                 shown: Callable[[], fc.SimResult | None],
                 updating: Callable[[], AbstractContextManager[None]],
                 refuse: Callable[[str], None] = lambda message: None) -> None:
        self.shown, self.updating, self.refuse = shown, updating, refuse
        self.playing = True
        self.t_now = 0.0  # the time on screen [s]
        self.end = 0.0  # the playback range: the longest of the runs shown [s]
        self.redraw = False  # something on screen has changed since the last frame
        self.lock = threading.RLock()  # a frame drawn, a time or number taken: one at a time
        self.last_marker = 0.0  # when the chart marker last moved (perf_counter) [s]
        self.frames: ArmFrames | None = None  # the frames playing, and what they are of: the
        self.frames_of: tuple[fc.SimResult, float, float, float] | None = None  # run, range,
        self.first_frame = 0  # step between frames [s] and magnification; the first's number
        with gui.add_folder("Playback"):
            self.play = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE)
            boxes = {SPEED_LABEL: gui.add_text(SPEED_LABEL, "0.5", hint=SPEED_HINT)}
            self.speed = gui.add_slider("", *SPEED, 0.05, 0.5, hint=SPEED_HINT,
                                        marks=((0.1, "0.1"), (1.0, "1"), (2.0, "2")))
            boxes[TIME_LABEL] = gui.add_text(TIME_LABEL, "", hint=TIME_HINT)  # (playing)
            self.time = gui.add_slider("", 0.0, 1.0, 0.001, 0.0, hint=TIME_HINT)
            self.loop = gui.add_checkbox("Loop", True)
        with gui.add_folder("View"):
            boxes[MAGNIFICATION_LABEL] = gui.add_text(MAGNIFICATION_LABEL, "20",
                                                      hint=MAGNIFICATION_HINT)
            self.magnification = gui.add_slider(
                "", *MAGNIFICATION, 1, 20, marks=((1, "×1"), (50, "×50"), (100, "×100")),
                hint=MAGNIFICATION_HINT)
            self.ghost = gui.add_checkbox("Rigid ghost", True,
                                          hint="Translucent rigid arm following the reference.")
            self.top_down = gui.add_button("Top-down view", icon=viser.Icon.ARROW_DOWN)
        self.arm = ArmScene(scene)
        self.sliders = {TIME_LABEL: self.time, SPEED_LABEL: self.speed,
                        MAGNIFICATION_LABEL: self.magnification}  # by their boxes' labels
        hide_slider_boxes(gui, list(self.sliders.values()))
        self.typed = TypedNumbers(boxes, {MAGNIFICATION_LABEL}, self._allowed, self._take,
                                  self._refused)
        self.play.on_click(lambda _: self.toggle_play())
        self.time.on_update(self._on_time)
        self.speed.on_update(lambda event: self._on_slider(SPEED_LABEL, event))
        self.magnification.on_update(lambda event: self._on_slider(MAGNIFICATION_LABEL, event))
        self.ghost.on_update(lambda _: self.request_redraw())
        self.top_down.on_click(self._on_top_down)

    def _range(self, label: str) -> tuple[float, float]:
        return {SPEED_LABEL: SPEED, TIME_LABEL: (0.0, self.end),
                MAGNIFICATION_LABEL: MAGNIFICATION}[label]

    def _allowed(self, label: str, value: float | int) -> bool:
        lo, hi = self._range(label)
        return lo <= value <= hi and (label != MAGNIFICATION_LABEL or isinstance(value, int))

    def _take(self, label: str, value: float | int) -> None:
        """A number typed into a box: its slider set to it, or refused if out of range (and
        the box showing the value in effect)."""
        if not self._allowed(label, value):
            lo, hi = self._range(label)
            kind = "an integer" if label == MAGNIFICATION_LABEL else "a number"
            self._refused(label, f"{label}: must be {kind} in [{lo:g}, {hi:g}], got {value:g}")
            return
        with self.lock:  # (not in the middle of a frame worked out for the time before)
            if label == TIME_LABEL:
                self.set_playing(False)  # (as scrubbing does)
                self.t_now = float(value)
            assign(self.sliders[label], value)
            self.request_redraw()

    def _refused(self, label: str, message: str) -> None:
        self.refuse(message)
        self.typed.show(label, self.sliders[label].value)

    def _on_slider(self, label: str, event: viser.GuiEvent) -> None:
        self.typed.show(label, event.target.value)
        self.request_redraw()

    def show(self, runs: Sequence[fc.SimResult]) -> None:
        """New runs on screen, the current one first (within the tab's update): the range
        over the longest of them, and the view fitted to the current arm."""
        self.end = max(float(r.t[-1]) for r in runs)
        self.t_now = min(self.t_now, self.end)
        self.time.max = self.end
        self.arm.fit(runs[0].config.arm)
        self.request_redraw()

    def request_redraw(self) -> None:
        self.redraw = True

    def toggle_play(self) -> None:
        if not self.playing and self.shown() is not None and self.t_now >= self.end:
            self.t_now = 0.0
        self.set_playing(not self.playing)

    def set_playing(self, playing: bool) -> None:
        self.playing = playing
        self.play.label, self.play.icon = (("Pause", viser.Icon.PLAYER_PAUSE) if playing
                                           else ("Play", viser.Icon.PLAYER_PLAY))
        self.request_redraw()

    def _on_time(self, event: viser.GuiEvent) -> None:
        if event.client is None:  # set by the animation itself, or from its box
            return
        with self.lock:  # (not in the middle of a frame worked out for the time before)
            if self.playing:  # scrubbing pauses
                self.set_playing(False)
            self.t_now = float(self.time.value)
            self.typed.show(TIME_LABEL, self.time.value)
            self.request_redraw()

    def _on_top_down(self, event: viser.GuiEvent) -> None:
        result = self.shown()
        if event.client is not None and result is not None:
            view_from_above(event.client.camera, result.config.arm)

    def _advance(self, result: fc.SimResult, dt: float) -> None:
        end = self.end or float(result.t[-1])
        t = self.t_now + dt * self.speed.value
        if t > end:
            if self.loop.value:
                t = 0.0
            else:
                t = end
                self.set_playing(False)
        self.t_now = t
        self.redraw = True

    def tick(self, result: fc.SimResult, kept: Sequence[KeptRun], plots: Plots, now: float,
             dt: float) -> None:
        """One step of the playback clock, dt seconds after the last (at `now`,
        perf_counter): read what was typed and left, advance, and draw the run and the kept
        arms if anything changed. Not while a time or number is being taken: the clock, which
        calls this for every tab, waits for none (the frame comes at the next tick)."""
        if not self.lock.acquire(blocking=False):
            return
        try:
            self._tick(result, kept, plots, now, dt)
        finally:
            self.lock.release()

    def _tick(self, result: fc.SimResult, kept: Sequence[KeptRun], plots: Plots, now: float,
              dt: float) -> None:
        self.typed.tick(now)
        if self.playing:
            self._advance(result, dt)
        if not self.redraw:
            return
        self.redraw = False
        frames, k = self._frame(result)
        t = float(frames.times[k])
        with self.updating():
            self.arm.draw(frames, k, self.ghost.value)
            self.arm.draw_kept(kept, t, frames.magnification)
            assign(self.time, round(t, 3))
            if not self.playing:  # (its box while playing would cost every tab frames)
                self.typed.show(TIME_LABEL, round(t, 3))
            elif self.typed.shown[TIME_LABEL]:  # empty while playing, not a time long gone
                self.typed.clear(TIME_LABEL)
            if not self.playing or now - self.last_marker >= MARKER_S:
                if plots.mark(t):
                    self.last_marker = now
                else:  # the charts are being drawn: the marker at the next tick
                    self.redraw = True

    def _frame(self, result: fc.SimResult) -> tuple[ArmFrames, int]:
        """The arm's frames and the one of them to draw. Playing: the frame nearest to the time
        on screen of those one FRAME_S of the screen's time apart from 0 to the end of the
        range (the last at the end), worked out FRAMES_AHEAD at a time and kept while the run,
        the range, the speed and the magnification stay. Paused: the one at the time on
        screen."""
        magnification = float(self.magnification.value)
        if not self.playing:
            return arm_frames(result, np.array([self.t_now]), magnification), 0
        end, step = self.end or float(result.t[-1]), FRAME_S * self.speed.value
        number = round(self.t_now / step)  # (t_now is within the range)
        of, frames = self.frames_of, self.frames
        if (frames is None or of is None or of[0] is not result
                or of[1:] != (end, step, magnification)
                or not 0 <= number - self.first_frame < len(frames.times)):
            last = math.ceil(end / step)
            numbers = np.arange(number, min(number + FRAMES_AHEAD, last + 1))
            self.frames = arm_frames(result, np.minimum(numbers * step, end), magnification)
            self.frames_of, self.first_frame = (result, end, step, magnification), number
        return self.frames, number - self.first_frame
