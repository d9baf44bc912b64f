"""One browser tab of the explorer: its configuration, runs, playback, controls and scene.

A session holds the Config on screen. Changing a value replaces it at that value's path (and
so validates it) and asks for a run; runs happen on a shared thread pool, one at a time per
session, always of the latest configuration (changes made while a run is in progress coalesce
into one more run, which throttles a dragged slider and still finishes on its final value),
and sessions take turns on the pool. The playback clock animates its last good result.

A value the tab sends that its control cannot take (NaN, a string for a number, an unknown
option) is refused before viser takes it (`screen`); the status line names it.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Executor
from contextlib import contextmanager
from typing import Any

import numpy as np
import viser

import flexarm_core as fc

from ..pool import RunTimeLimitError, WorkerLostError
from .controls import (
    PARAMS,
    accepts,
    build_controls,
    frequencies_markdown,
    metrics_markdown,
    refusal,
    show_value,
    status_html,
    widen_to,
)
from .inbound import screen_values
from .playback import PlaybackClock
from .scene import ArmScene, view_from_above

MARKER_S = 0.4  # while playing, the chart marker moves this often [s]
SETTLED_S = 1.0  # a result on screen this long unchanged goes to `on_result` (Rerun) [s]


def describe_failure(exc: Exception) -> str:
    """A one-line message for a run that produced no result."""
    if isinstance(exc, fc.ConfigError):
        return f"Invalid configuration: {exc}"
    if isinstance(exc, fc.UnreachableTargetError):
        return f"The reference cannot reach the target: {exc}"
    if isinstance(exc, fc.SimulationError | WorkerLostError | RunTimeLimitError):
        return f"The simulation failed: {exc}"
    return f"The simulation failed unexpectedly ({type(exc).__name__}: {exc})"


class Session:
    """One browser tab. `client` is a viser ClientHandle (or, in tests, the server itself)."""

    def __init__(self, client: viser.ClientHandle | viser.ViserServer, preset: str,
                 executor: Executor, playback: PlaybackClock,
                 on_result: Callable[[fc.SimResult], None] | None = None,
                 simulate: Callable[[fc.Config], fc.SimResult] | None = None) -> None:
        """`on_result` gets each result that stayed on screen for SETTLED_S, so a dragged
        slider streams the value it stopped at rather than every intermediate run. Runs are
        `simulate(config)` (default fc.simulate) on the executor's threads."""
        self.client = client
        self.executor = executor
        self.playback = playback
        self.on_result = on_result
        self.simulate = simulate
        self.lock = threading.Lock()
        self.closed = False
        self.config = fc.load_preset(preset)  # the configuration the controls show
        self.refused: dict[str, Any] = {}  # path -> a value in a control that config refused
        self.pending: fc.Config | None = None  # the newest config not yet simulated
        self.running = False
        self.result: fc.SimResult | None = None  # the last good result
        self.run_seconds = 0.0  # duration of the last good run
        self.input_error: str | None = None  # the current values do not form a Config
        self.run_error: str | None = None  # the last run failed
        self.syncing = False  # the handles are being set from self.config
        self.playing = True
        self.t_now = 0.0
        self.redraw = False
        self.last_marker = 0.0
        self.installed_at = 0.0  # when self.result was installed
        self.passed_on: fc.SimResult | None = None  # the last result given to on_result
        self.arm_shown: fc.ArmParams | None = None  # the arm whose frequencies are shown
        self.downloading = False  # a recording is being prepared for the tab
        # The last value the tab sent that its control could not take (see `screen`), and
        # whether the status line has yet to show that.
        self.refused_input: tuple[viser.GuiInputHandle, Any] | None = None
        self.status_stale = False
        self.param_paths: dict[int, str] = {}  # id(handle) -> path, for the parameters' handles
        screen_values(client.gui, self.screen, self.refuse)  # before any control exists
        self.controls = build_controls(client.gui, preset, self.config)
        self.param_paths = {id(h): path for path, h in self.controls.params.items()}
        self.arm = ArmScene(client.scene)
        self._connect_callbacks()
        self.apply_changes({})
        playback.add(self)

    # Parameters -------------------------------------------------------------------------

    def _connect_callbacks(self) -> None:
        c = self.controls
        for path, handle in c.params.items():
            handle.on_update(lambda event, path=path: self.on_param(path, event.target.value))
        c.preset.on_update(lambda _: self.load_preset(c.preset.value))
        c.reset.on_click(lambda _: self.load_preset(c.preset.value))
        c.play.on_click(lambda _: self.toggle_play())
        c.time.on_update(self._on_time)
        for handle in (c.magnification, c.ghost):
            handle.on_update(lambda _: self._request_redraw())
        c.top_down.on_click(self._on_top_down)
        c.download.on_click(self._on_download)

    def on_param(self, path: str, value: Any) -> None:
        if self.syncing:
            return
        widen_to(self.controls.params[path], value)  # a slider widens to a typed value
        self.apply_changes({path: value})

    def screen(self, handle: viser.GuiInputHandle, value: Any) -> bool:
        """Whether a control may take a value the tab sent (inbound.screen_values asks, on
        viser's event loop, before viser takes it): a value of the control's kind
        (`controls.accepts`: a finite number, one of its options, ...), for a parameter's
        slider also beyond its span (the range is the configuration's to check, and the slider
        widens to a typed value). A value taken clears the notice of an earlier refused one."""
        taken = accepts(handle, value, within_span=id(handle) not in self.param_paths)
        if taken and self.refused_input is not None:
            self.refused_input, self.status_stale = None, True
        return taken

    def refuse(self, handle: viser.GuiInputHandle, value: Any) -> None:
        """A value the control could not take (it keeps its own): the status line says so
        at the next tick of the playback clock, however many come."""
        self.refused_input, self.status_stale = (handle, value), True

    def refusal_text(self, handle: viser.GuiInputHandle, value: Any) -> str:
        """What was wrong with a refused value: for a parameter the configuration's own message
        (naming the field and its allowed range), otherwise the control's label and range."""
        path = self.param_paths.get(id(handle))
        if path is not None:
            try:
                fc.replace_path(self.config, path, value)
            except fc.ConfigError as exc:
                return str(exc)
        return refusal(handle, value, within_span=path is None)

    def load_preset(self, name: str) -> None:
        """Every value from a shipped preset (a name in fc.preset_names()), then one run."""
        try:
            config = fc.load_preset(name)
        except fc.ConfigError as exc:  # not the name of a shipped preset
            self.input_error = str(exc)
            self.show_status()
            return
        with self.lock:
            self.config, self.refused = config, {}
        self.syncing = True
        try:
            for param in PARAMS:
                show_value(self.controls.params[param.path], fc.get_path(config, param.path))
        finally:
            self.syncing = False
        self.apply_changes({})

    def apply_changes(self, changes: dict[str, Any]) -> None:
        """Put values into the configuration, together with any the controls still hold that
        were refused before, and ask for a run. If they do not form a valid configuration (a
        value out of range, or inconsistent with another, such as a hub radius beyond the
        link's length) they are all kept back and tried again with the next change."""
        with self.lock:
            values = {**self.refused, **changes}
            try:
                self.config, self.refused = fc.replace_paths(self.config, values), {}
            except fc.ConfigError as exc:
                self.refused = values
                error: str | None = str(exc)
            else:
                error = None
            config = self.config
        if error is not None:
            self.input_error = error
            self.show_status()
            return
        try:  # the modes, tf and the run's cost: milliseconds (bounded searches)
            model = fc.build_model(config.arm)
            fc.run_budget(config, model)
        except fc.ConfigError as exc:  # e.g. no modes found, or a run over budget
            self.input_error = str(exc)
            self.show_status()
            return
        if config.arm != self.arm_shown:
            self.arm_shown = config.arm
            self.controls.frequencies.content = frequencies_markdown(model.modes1, model.modes2)
        self.input_error = None
        self.request_run(config)

    # Simulation ------------------------------------------------------------------------

    def request_run(self, config: fc.Config) -> None:
        with self.lock:
            self.pending = config
            if self.running:
                return
            self.running = True
        self.show_status()
        self.executor.submit(self._run_pending)

    def _run_pending(self) -> None:
        """Run the newest pending config, then queue up again for any newer one: sessions
        take turns on the pool, so one dragging user cannot hold a worker."""
        with self.lock:
            config, self.pending = self.pending, None
            self.running = config is not None and not self.closed
        if config is None or not self.running:
            self.show_status()
            return
        start = time.perf_counter()
        try:
            result = (self.simulate or fc.simulate)(config)
            self.run_seconds = time.perf_counter() - start
            self.install(result)
        except Exception as exc:  # any failure is shown; the last good result stays
            self.run_error = describe_failure(exc)
        else:
            self.run_error = None
        self.executor.submit(self._run_pending)

    def install(self, result: fc.SimResult) -> None:
        """Make a new result the one on screen (metrics, charts, playback range)."""
        if self.closed:
            return
        c = self.controls
        end = float(result.t[-1])
        self.t_now = min(self.t_now, end)
        with self.updating_tab():
            c.metrics.content = metrics_markdown(result.metrics,
                                                 result.config.maneuver.eta_ddot_max)
            c.time.max = end
            c.plots.show(result, self.t_now)
            self.arm.fit(result.config.arm)
        self.result = result
        self.installed_at = time.perf_counter()
        self._request_redraw()

    def show_status(self) -> None:
        refused = self.refused_input
        if refused is not None:
            kind, text = "error", (f"{self.refusal_text(*refused)}. The control keeps its "
                                   "last accepted value.")
        elif self.input_error is not None:
            kind, text = "error", (f"{self.input_error}. Showing the last good result; "
                                   "correct the value to re-simulate.")
        elif self.running:
            kind, text = "running", "Running…"
        elif self.run_error is not None:
            kind, text = "error", f"{self.run_error} Showing the last good result."
        else:
            kind, text = "ok", f"Simulated in {self.run_seconds * 1e3:.0f} ms."
        with self.updating_tab():
            self.controls.status.content = status_html(kind, text)

    @contextmanager
    def updating_tab(self) -> Iterator[None]:
        """Send a group of updates to the tab. viser raises RuntimeError for updates to the
        handles of a tab that has closed, possibly before `close` is called: end the session."""
        try:
            with self.client.atomic():
                yield
        except RuntimeError:
            self.close()

    # Playback --------------------------------------------------------------------------

    def toggle_play(self) -> None:
        result = self.result
        if not self.playing and result is not None and self.t_now >= result.t[-1]:
            self.t_now = 0.0
        self.set_playing(not self.playing)

    def set_playing(self, playing: bool) -> None:
        self.playing = playing
        play = self.controls.play
        play.label, play.icon = (("Pause", viser.Icon.PLAYER_PAUSE) if playing
                                 else ("Play", viser.Icon.PLAYER_PLAY))
        self._request_redraw()

    def _on_time(self, event: viser.GuiEvent) -> None:
        if event.client is None:  # set by the animation itself
            return
        self.t_now = float(self.controls.time.value)
        if self.playing:
            self.set_playing(False)  # scrubbing pauses
        self._request_redraw()

    def _request_redraw(self) -> None:
        self.redraw = True

    def _advance(self, result: fc.SimResult, dt: float) -> None:
        end = float(result.t[-1])
        t = self.t_now + dt * self.controls.speed.value
        if t > end:
            if self.controls.loop.value:
                t = 0.0
            else:
                t = end
                self.set_playing(False)
        self.t_now = t
        self.redraw = True

    def tick(self, now: float, dt: float) -> None:
        """One step of the playback clock, dt seconds after the last: advance, draw if
        anything changed, and pass on a result that has settled."""
        if self.status_stale and not self.closed:
            self.status_stale = False
            self.show_status()
        result = self.result
        if result is None or self.closed:
            return
        if self.playing:
            self._advance(result, dt)
        if self.redraw:
            self.redraw = False
            self.draw_frame(result, now)
        settled = now - self.installed_at >= SETTLED_S
        if self.on_result is not None and result is not self.passed_on and settled:
            self.passed_on = result
            self.on_result(result)

    def draw_frame(self, result: fc.SimResult, now: float) -> None:
        c = self.controls
        index = min(int(np.searchsorted(result.t, self.t_now)), len(result.t) - 1)
        with self.updating_tab():
            self.arm.draw(result, index, c.magnification.value, c.ghost.value)
            c.time.value = round(self.t_now, 3)
            if not self.playing or now - self.last_marker >= MARKER_S:
                c.plots.mark(self.t_now)
                self.last_marker = now

    # Buttons ---------------------------------------------------------------------------

    def _on_top_down(self, event: viser.GuiEvent) -> None:
        if event.client is not None and self.result is not None:
            view_from_above(event.client.camera, self.result.config.arm)

    def _on_download(self, event: viser.GuiEvent) -> None:
        """Send the tab a recording of the result on screen; clicks while one is being
        prepared are ignored (each costs the server a recording)."""
        result = self.result
        if event.client is None or result is None:
            return
        with self.lock:
            if self.downloading:
                return
            self.downloading = True
        from ..recording import recording_bytes  # lazily: rerun is only needed here

        try:
            event.client.send_file_download(f"flexarm-{result.config.name}.rrd",
                                            recording_bytes(result), save_immediately=True)
        finally:
            self.downloading = False

    def close(self) -> None:
        """The tab is gone: stop animating and drop any run still in flight."""
        self.closed = True
        self.playback.remove(self)


