"""One browser tab of the explorer: its configuration, runs, playback, controls and scene.

A session holds the Config on screen. Changing a value replaces it at that value's path (and
so validates it) and asks for a run; runs happen on a shared thread pool, one at a time per
session, always of the latest configuration (changes made while a run is in progress coalesce
into one more run, which throttles a dragged slider and still finishes on its final value),
and sessions take turns on the pool. The playback clock animates its last good result.

A value the tab sends that its control cannot take (NaN, a string for a number, an unknown
option) is refused before viser takes it (`screen`); the status line names it.

A tab may also start from a lesson's step (the Lessons tab, lessons_tab.py), download its
configuration as a preset file and upload one back (checked as `flexarm simulate --config`
checks a file; the upload is gated in inbound.UploadGate), and download the current run's time
series as CSV.

A tab may also keep runs to compare (at most MAX_KEPT, drawn beside the current run in every
view), and ask for runs in a group: a sweep of one value, or every controller kind. A group's
runs go one at a time between the tab's own runs, through the same `simulate` (the pool), so a
tab never has more than one run in progress; a new group of a kind, or closing the tab, drops
the rest of one still running.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Executor
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache, partial
from typing import Any

import numpy as np
import viser

import flexarm_core as fc
from flexarm_core.config import MAX_CONFIG_BYTES, TOO_LARGE
from flexarm_core.simulation import arm_model
from flexarm_core.sweeps import OK, Outcome

from ..files import config_from_bytes, csv_bytes, figures_zip, shown_source
from ..pool import RunTimeLimitError, WorkerLostError
from ..runs import (
    MAX_KEPT,
    MAX_KEPT_BYTES,
    KeptRun,
    clean_label,
    download_name,
    file_safe,
    one_line_text,
    result_bytes,
)
from .charts import show_sweep
from .compare import (
    PRESET_LABEL,
    comparison_markdown,
    default_label,
    free_color,
    plain_number,
    unique_label,
)
from .controls import (
    COMPARISONS,
    NO_CHOICE,
    PARAMS,
    SWEEP_COUNTS,
    Comparison,
    accepts,
    build_controls,
    frequencies_markdown,
    metrics_markdown,
    real_arm_warning,
    refusal,
    show_value,
    status_html,
    sweep_span,
    widen_to,
)
from .inbound import UploadGate, screen_values
from .lessons_tab import LessonsTab
from .playback import PlaybackClock
from .scene import ArmScene, view_from_above

MARKER_S = 0.4  # while playing, the chart marker moves this often [s]
SETTLED_S = 1.0  # a result on screen this long unchanged goes to `on_result` (Rerun) [s]


@lru_cache(maxsize=32)
def other_references(config: fc.Config) -> dict[str, float | None] | None:
    """For a minimum-time run, the tf of the paper and joint references it is measured against
    (milliseconds to plan both); None for the other kinds."""
    if config.maneuver.reference != "minimum-time":
        return None
    return fc.reference_times(config, ("paper", "joint"))


def describe_failure(exc: Exception) -> str:
    """A one-line message for a run that produced no result."""
    if isinstance(exc, fc.ConfigError):
        return f"Invalid configuration: {exc}"
    if isinstance(exc, fc.UnreachableTargetError):
        return f"The reference cannot reach the target: {exc}"
    if isinstance(exc, fc.SimulationError | WorkerLostError | RunTimeLimitError):
        return f"The simulation failed: {exc}"
    return f"The simulation failed unexpectedly ({type(exc).__name__}: {exc})"


def choice_label(config: fc.Config, source: str, taken: list[str]) -> str:
    """How the preset dropdown lists a configuration read from a file: by its name, or if a
    choice has that name already, with the file's name too ("paper (my-arm.toml)")."""
    return (config.name if config.name not in taken
            else unique_label(f"{config.name} ({source})", taken))


def settings_file(config: fc.Config) -> tuple[str, bytes]:
    """A configuration as a preset file: its name ("my-arm.toml", by the configuration's
    name) and content, which reads back as the same configuration (checked)."""
    content = fc.config_to_toml(config).encode()
    name = f"{file_safe(config.name) or 'flexarm-settings'}.toml"
    if config_from_bytes(content, name) != config:
        raise fc.ConfigError(name, "would not read back as the same configuration")
    return name, content


@dataclass(eq=False)
class Batch:
    """Runs a tab asked for together (a sweep's values, the controller kinds), made one at a
    time between the tab's own runs; `ran(batch, index, result or the exception)` after each."""

    configs: list[fc.Config]
    ran: Callable[[Batch, int, fc.SimResult | Exception], None]
    started: int = 0
    finished: int = 0

    def take(self) -> tuple[int, fc.Config] | None:
        """The next run to make (its index and configuration), or None."""
        if self.started == len(self.configs):
            return None
        self.started += 1
        return self.started - 1, self.configs[self.started - 1]


class Session:
    """One browser tab. `client` is a viser ClientHandle (or, in tests, the server itself)."""

    def __init__(self, client: viser.ClientHandle | viser.ViserServer, preset: str,
                 executor: Executor, playback: PlaybackClock,
                 on_result: Callable[[fc.SimResult], None] | None = None,
                 simulate: Callable[[fc.Config], fc.SimResult] | None = None,
                 config: fc.Config | None = None,
                 draw_figures: Callable[[fc.SimResult], bytes] | None = None) -> None:
        """The tab starts from the shipped preset `preset` or, if `config` is given, from that
        (listed in the preset dropdown as `preset`, before the shipped ones). `on_result` gets
        each result that stayed on screen for SETTLED_S, so a dragged slider streams the value
        it stopped at rather than every intermediate run. Runs are `simulate(config)` (default
        fc.simulate) on the executor's threads, and the figures to download
        `draw_figures(result)` (default files.figures_zip, in this process)."""
        self.client = client
        self.executor = executor
        self.playback = playback
        self.on_result = on_result
        self.simulate = simulate
        self.draw_figures = draw_figures
        self.lock = threading.Lock()
        self.closed = False
        # The preset dropdown's choices that are not shipped presets: label -> configuration.
        self.choices: dict[str, fc.Config] = {} if config is None else {preset: config}
        self.uploaded: str | None = None  # the choice of the last settings file uploaded
        self.config = config or fc.load_preset(preset)  # the configuration the controls show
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
        self.kept: tuple[KeptRun, ...] = ()  # runs kept to compare, oldest first
        self.batches: dict[str, Batch] = {}  # "compare", "sweep" -> its group of runs, if any
        self.notice: tuple[str, str] | None = None  # (kind, text): what a button did
        self.sweep_result: fc.SweepResult | None = None  # the last sweep that finished
        self.end = 0.0  # the playback range: the longest of the current and kept runs [s]
        self.view_lock = threading.Lock()  # one redraw of the runs at a time
        screen_values(client.gui, self.screen, self.refuse)  # before any control exists
        uploads = UploadGate(client.gui, MAX_CONFIG_BYTES, self.refuse_upload)
        self.controls = build_controls(client.gui, preset, self.config,
                                       [*self.choices, *fc.preset_names()])
        uploads.button = self.controls.settings.upload
        self.param_paths = {id(h): path for path, h in self.controls.params.items()}
        settings = self.controls.settings
        self.texts = {id(settings.name), id(settings.description)}  # checked by the config
        self.lessons = LessonsTab(client.gui, self.controls.tabs, self.show_config,
                                  self.updating_tab)
        self.arm = ArmScene(client.scene)
        self._connect_callbacks()
        self.apply_changes({})
        playback.add(self)

    # Parameters -------------------------------------------------------------------------

    def _connect_callbacks(self) -> None:
        c = self.controls
        for path, handle in c.params.items():
            handle.on_update(lambda event, path=path: self.on_param(path, event.target.value))
        c.preset.on_update(lambda _: self.syncing or self.load_preset(c.preset.value))
        c.reset.on_click(lambda _: self.load_preset(c.preset.value))
        for handle in (c.settings.name, c.settings.description):
            handle.on_update(lambda _: self.syncing or self.check_settings_text())
        c.settings.download.on_click(lambda _: self.download_settings())
        c.settings.upload.on_upload(lambda _: self.load_upload(c.settings.upload.value))
        c.data.on_click(lambda _: self.download_data())
        c.figures.on_click(lambda _: self.download_figures())
        c.play.on_click(lambda _: self.toggle_play())
        c.time.on_update(self._on_time)
        for handle in (c.magnification, c.ghost):
            handle.on_update(lambda _: self._request_redraw())
        c.top_down.on_click(self._on_top_down)
        c.download.on_click(self._on_download)
        c.compare.keep.on_click(lambda _: self.keep_run())
        for button, comparison in zip(c.compare.compare, COMPARISONS, strict=True):
            button.on_click(lambda _, comparison=comparison: self.compare(comparison))
        c.compare.show_arms.on_update(lambda _: self._request_redraw())
        c.compare.remove.on_click(lambda _: self.remove_kept(c.compare.kept.value))
        c.compare.clear.on_click(lambda _: self.clear_kept())
        c.sweep.path.on_update(lambda _: self._on_sweep_path())
        c.sweep.run.on_click(lambda _: self.start_sweep())
        c.sweep.use.on_click(lambda _: self.use_swept_value())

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
        taken = accepts(handle, value, within_span=not self._checked_by_config(handle))
        if taken and self.refused_input is not None:
            self.refused_input, self.status_stale = None, True
        return taken

    def _checked_by_config(self, handle: viser.GuiInputHandle) -> bool:
        """A parameter's control or a settings text box: the configuration checks its value."""
        return id(handle) in self.param_paths or id(handle) in self.texts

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
        return refusal(handle, value, within_span=not self._checked_by_config(handle))

    def load_preset(self, name: str) -> None:
        """Every value from a choice of the preset dropdown (a shipped preset, a name in
        fc.preset_names(), or one of self.choices), then one run."""
        config = self.choices.get(name)
        if config is None:
            try:
                config = fc.load_preset(name)
            except fc.ConfigError as exc:  # not the name of a shipped preset
                self.input_error = str(exc)
                self.show_status()
                return
        self.show_config(None, config)

    def show_config(self, choice: str | None, config: fc.Config) -> None:
        """Every value from a configuration into the controls (and the preset dropdown set to
        `choice`, if given, without loading it again), then one run."""
        with self.lock:
            self.config, self.refused = config, {}
        settings = self.controls.settings
        self.syncing = True
        try:
            if choice is not None:
                self.controls.preset.value = choice
            for param in PARAMS:
                show_value(self.controls.params[param.path], fc.get_path(config, param.path))
            settings.name.value, settings.description.value = config.name, config.description
        finally:
            self.syncing = False
        self.apply_changes({})

    def apply_changes(self, changes: dict[str, Any]) -> None:
        """Put values into the configuration, together with any the controls still hold that
        were refused before, and ask for a run. If they do not form a valid configuration (a
        value out of range, or inconsistent with another, such as a hub radius beyond the
        link's length) they are all kept back and tried again with the next change."""
        self.notice = None  # a new value: what a button did is old news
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
            model = arm_model(config.arm)  # the one the pool's budget check reuses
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
        self._start_runs()

    def _start_runs(self) -> None:
        """Make the runs asked for, unless they are being made already."""
        with self.lock:
            if self.running:
                return
            self.running = True
        self.show_status()
        self.executor.submit(self._run_pending)

    def _run_pending(self) -> None:
        """Run the newest pending config, or else the next run of a group, then queue up again
        for any newer one: sessions take turns on the pool, so one dragging user (or one
        sweep) cannot hold a worker."""
        with self.lock:
            config, self.pending = self.pending, None
            job = self._next_batch_run() if config is None and not self.closed else None
            self.running = (config is not None or job is not None) and not self.closed
        if not self.running:
            self.show_status()
            return
        simulate = self.simulate or fc.simulate
        if config is not None:
            start = time.perf_counter()
            try:
                result = simulate(config)
                self.run_seconds = time.perf_counter() - start
                self.install(result)
            except Exception as exc:  # any failure is shown; the last good result stays
                self.run_error = describe_failure(exc)
            else:
                self.run_error = None
        elif job is not None:
            batch, index, batch_config = job
            try:
                outcome: fc.SimResult | Exception = simulate(batch_config)
            except Exception as exc:  # a row of the group, not a failure of the tab
                outcome = exc
            batch.finished += 1
            try:
                batch.ran(batch, index, outcome)
            except Exception as exc:  # a fault in showing it: said, and the tab goes on
                self.notice = ("error", describe_failure(exc))
            self.show_status()
        self.executor.submit(self._run_pending)

    def _next_batch_run(self) -> tuple[Batch, int, fc.Config] | None:
        """The next run of a group (the controllers to compare first), under self.lock."""
        for kind in ("compare", "sweep"):
            batch = self.batches.get(kind)
            taken = None if batch is None else batch.take()
            if batch is not None and taken is not None:
                return batch, *taken
        return None

    def install(self, result: fc.SimResult) -> None:
        """Make a new result the one on screen (metrics, charts, playback range)."""
        if self.closed:
            return
        self.result = result
        with self.updating_tab():
            self.controls.compare.label.value = default_label(result.config)
        self.show_runs()
        self.installed_at = time.perf_counter()

    def show_runs(self) -> None:
        """Draw the current run with the kept runs: metrics, comparison, charts, playback
        range, the kept runs' controls, and the current value on the sweep charts."""
        with self.view_lock:
            result, kept, c = self.result, self.kept, self.controls
            if result is None or self.closed:
                return
            self.end = max(float(r.t[-1]) for r in (result, *(k.result for k in kept)))
            self.t_now = min(self.t_now, self.end)
            with self.updating_tab():
                c.metrics.content = metrics_markdown(result, other_references(result.config))
                c.comparison.content = comparison_markdown(self.current_label(), result, kept)
                c.time.max = self.end
                c.plots.show(result, kept, self.t_now)
                self.arm.fit(result.config.arm)
                labels = tuple(k.label for k in kept) or (NO_CHOICE,)
                if c.compare.kept.options != labels:
                    c.compare.kept.options = labels
                for handle in (c.compare.kept, c.compare.remove, c.compare.clear):
                    handle.disabled = not kept
                sweep = self.sweep_result
                if sweep is not None:
                    show_sweep(c.sweep.charts, sweep, fc.get_path(result.config,
                                                                  sweep.paths[0]))
        self._request_redraw()

    def show_status(self) -> None:
        refused = self.refused_input
        if refused is not None:
            kind, text = "error", (f"{self.refusal_text(*refused)}. The control keeps its "
                                   "last accepted value.")
        elif self.input_error is not None:
            kind, text = "error", (f"{self.input_error}. Showing the last good result; "
                                   "correct the value to re-simulate.")
        elif self.notice is not None:
            kind, text = self.notice
        elif self.running:
            kind, text = "running", "Running…" + self._batch_progress()
        elif self.run_error is not None:
            kind, text = "error", f"{self.run_error} Showing the last good result."
        else:
            kind, text = "ok", f"Simulated in {self.run_seconds * 1e3:.0f} ms."
            warning = None if self.result is None else real_arm_warning(self.result.config)
            if warning is not None:
                kind, text = "warning", f"{text} {warning}"
        with self.updating_tab():
            self.controls.status.content = status_html(kind, text)

    def _batch_progress(self) -> str:
        """What the groups of runs in progress have done: " (sweep: 3 of 13 runs done)"."""
        with self.lock:
            groups = [f"{kind}: {b.finished} of {len(b.configs)} runs done"
                      for kind, b in self.batches.items()]
        return f" ({'; '.join(groups)})" if groups else ""

    def tell(self, kind: str, text: str) -> None:
        """Say in the status line what a button did ("ok") or why it did not ("error")."""
        self.notice = (kind, text)
        self.show_status()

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
        if not self.playing and result is not None and self.t_now >= self.end:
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
        end = self.end or float(result.t[-1])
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
            self.arm.draw_kept(self.kept if c.compare.show_arms.value else (), self.t_now,
                               c.magnification.value)
            c.time.value = round(self.t_now, 3)
            if not self.playing or now - self.last_marker >= MARKER_S:
                c.plots.mark(self.t_now)
                self.last_marker = now

    # Buttons ---------------------------------------------------------------------------

    def _on_top_down(self, event: viser.GuiEvent) -> None:
        if event.client is not None and self.result is not None:
            view_from_above(event.client.camera, self.result.config.arm)

    def _on_download(self, event: viser.GuiEvent) -> None:
        """Send the tab a recording of the result on screen and the kept runs, named by the
        run's label."""
        result, kept = self.result, self.kept
        if event.client is None or result is None:
            return
        from ..recording import recording_bytes  # lazily: rerun is only needed here

        label = self._file_label(result)
        self._send(download_name(result.config.name, label),
                   lambda: recording_bytes(result, label, kept))

    # Settings and data files ------------------------------------------------------------

    def settings_config(self) -> fc.Config:
        """The configuration on screen with the name and description typed for its file, each
        on one line (`one_line_text`); ConfigError if they do not fit it (naming the field)."""
        s = self.controls.settings
        return fc.replace_paths(self.config, {"name": one_line_text(s.name.value),
                                              "description": one_line_text(s.description.value)})

    def check_settings_text(self) -> None:
        """A name or description typed: checked as the configuration checks them."""
        try:
            self.settings_config()
        except fc.ConfigError as exc:
            self.tell("error", f"Settings file: {exc}.")
        else:
            self.notice = None
            self.show_status()

    def download_settings(self) -> None:
        """Send the tab its configuration as a preset file, named by the name typed; not
        while the controls hold a value the configuration refused."""
        if self.input_error is not None:
            self.tell("error", f"Settings not downloaded: {self.input_error}.")
            return
        try:
            name, content = settings_file(self.settings_config())
        except fc.ConfigError as exc:
            self.tell("error", f"Settings not downloaded: {exc}.")
            return
        self.client.send_file_download(name, content, save_immediately=True)

    def refuse_upload(self, filename: str, oversized: bool) -> None:
        """An upload inbound.UploadGate refused (on viser's event loop): said in the status
        line at the next tick of the playback clock."""
        why = TOO_LARGE if oversized else "the upload sent other than it declared"
        self.notice = ("error", f"Settings not loaded: {shown_source(filename)}: {why}.")
        self.status_stale = True

    def load_upload(self, file: viser.UploadedFile) -> None:
        """A settings file uploaded: checked as `flexarm simulate --config` checks a file, then
        listed in the preset dropdown (in place of the last one uploaded), shown and run."""
        source = shown_source(file.name)
        try:
            config = config_from_bytes(file.content, source)
        except fc.ConfigError as exc:
            self.tell("error", f"Settings not loaded: {exc}.")
            return
        with self.lock:
            choices = {k: v for k, v in self.choices.items() if k != self.uploaded}
            label = choice_label(config, source, [*choices, *fc.preset_names()])
            self.choices, self.uploaded = {**choices, label: config}, label
        self.syncing = True
        try:
            with self.updating_tab():
                self.controls.preset.options = (*self.choices, *fc.preset_names())
        finally:
            self.syncing = False
        self.show_config(label, config)

    def download_data(self) -> None:
        """Send the tab the current run's time series as CSV, named by the run's label."""
        result = self.result
        if result is not None:
            self._send(download_name(result.config.name, self._file_label(result), ".csv"),
                       lambda: csv_bytes(result))

    def download_figures(self) -> None:
        """Send the tab the current run's figures (`flexarm figures`) as a zip of PNGs, drawn
        by `draw_figures` (a worker process, in the server: matplotlib takes about a second);
        a failure is said in the status line."""
        result = self.result
        if result is None:
            return
        draw = self.draw_figures or figures_zip
        try:
            self._send(download_name(result.config.name, self._file_label(result), ".zip"),
                       lambda: draw(result))
        except Exception as exc:  # a worker lost or stopped: this download only
            self.tell("error", f"The figures were not drawn: {describe_failure(exc)}")

    def _file_label(self, result: fc.SimResult) -> str | None:
        """The run's label for a downloaded file's name: none for the preset itself."""
        label = self.current_label()
        return None if label == PRESET_LABEL.format(result.config.name) else label

    def _send(self, name: str, content: Callable[[], bytes]) -> None:
        """Send the tab a file made by `content()`; clicks while one is being made are
        ignored (each costs the server the file)."""
        with self.lock:
            if self.downloading:
                return
            self.downloading = True
        try:
            self.client.send_file_download(name, content(), save_immediately=True)
        finally:
            self.downloading = False

    # Kept runs -------------------------------------------------------------------------

    def current_label(self) -> str:
        """The current run's label: as typed (cleaned), or what it changes from its preset."""
        typed = clean_label(self.controls.compare.label.value)
        if typed:
            return typed
        return default_label(self.result.config) if self.result is not None else ""

    def keep_run(self) -> None:
        """Keep the current run under its label (made unique), if fewer than MAX_KEPT are."""
        result = self.result
        if result is None:
            return
        if result_bytes(result) > MAX_KEPT_BYTES:
            self.tell("error", f"This run is too long to keep ({result_bytes(result) / 1e6:.0f} "
                               f"MB of samples; a kept run may take {MAX_KEPT_BYTES / 1e6:.0f} "
                               "MB): shorten simulation.settle or use fewer modes.")
            return
        with self.lock:
            same = [k.label for k in self.kept if k.result is result]
            full = len(self.kept) >= MAX_KEPT
            if not same and not full:
                label = unique_label(self.current_label(), [k.label for k in self.kept])
                self.kept += (KeptRun(label, result, free_color(self.kept)),)
        if same:
            self.tell("error", f"This run is kept already, as “{same[0]}”.")
        elif full:
            self.tell("error", f"Already {MAX_KEPT} kept runs, as many as a tab keeps: remove "
                               "one (Compare runs) to keep this one.")
        else:
            self.show_runs()
            self.tell("ok", f"Kept “{label}” ({len(self.kept)} of {MAX_KEPT}).")

    def remove_kept(self, label: str) -> None:
        with self.lock:
            before = len(self.kept)
            self.kept = tuple(k for k in self.kept if k.label != label)
            removed = len(self.kept) < before
        if removed:
            self.show_runs()
            self.tell("ok", f"Removed “{label}”.")

    def clear_kept(self) -> None:
        with self.lock:
            count, self.kept = len(self.kept), ()
        self.show_runs()
        self.tell("ok", f"Cleared {count} kept run{'s' if count != 1 else ''}.")

    def compare(self, comparison: Comparison) -> None:
        """Run every choice of the comparison's value on the current arm and maneuver, as a
        group, and keep the runs under their labels once all have run (`_compared`)."""
        configs = [fc.replace_path(self.config, comparison.path, choice)
                   for choice in comparison.labels]
        outcomes: dict[int, fc.SimResult | Exception] = {}
        with self.lock:
            self.batches["compare"] = Batch(configs, partial(self._compared, comparison,
                                                             outcomes))
        self.notice = None
        self._start_runs()

    def _compared(self, comparison: Comparison, outcomes: dict[int, fc.SimResult | Exception],
                  batch: Batch, index: int, outcome: fc.SimResult | Exception) -> None:
        outcomes[index] = outcome
        if batch.finished < len(batch.configs):
            return
        runs = [(label, outcomes[i]) for i, label in enumerate(comparison.labels.values())]
        with self.lock:
            if self.batches.get("compare") is not batch or self.closed:
                return  # asked for again since, or the tab has gone
            del self.batches["compare"]
            ran = [(label, r) for label, r in runs if isinstance(r, fc.SimResult)
                   and result_bytes(r) <= MAX_KEPT_BYTES]
            labels = [label for label, _ in ran]
            stay = [k for k in self.kept if k.label not in labels]
            replaced = [k for k in self.kept if k.label in labels]
            if len(stay) + len(ran) > MAX_KEPT:
                cut = len(stay) + len(ran) - MAX_KEPT
                replaced, stay = replaced + stay[:cut], stay[cut:]
            for label, result in ran:
                stay.append(KeptRun(label, result, free_color(stay)))
            self.kept = tuple(stay)
        self.show_runs()
        failed = [f"{label}: {describe_failure(r)}" if isinstance(r, Exception) else
                  f"{label}: too long to keep ({result_bytes(r) / 1e6:.0f} MB of samples)"
                  for label, r in runs if label not in labels]
        text = f"Compared {comparison.name}: kept {', '.join(labels) or 'none'}"
        if replaced:
            text += (f", replacing {', '.join(f'“{k.label}”' for k in replaced)} to keep at "
                     f"most {MAX_KEPT}")
        self.tell("error" if failed else "ok", ". ".join([text, *failed]) + ".")

    # Sweeps ----------------------------------------------------------------------------

    def _on_sweep_path(self) -> None:
        """A new value to sweep: its slider's span as the range."""
        s = self.controls.sweep
        s.start.value, s.stop.value = sweep_span(s.path.value)

    def start_sweep(self) -> None:
        """Sweep the chosen value over the typed range (each checked: the count an integer in
        SWEEP_COUNTS, the values within the field's range), replacing a sweep in progress."""
        s = self.controls.sweep
        path, start, stop, count = s.path.value, s.start.value, s.stop.value, s.count.value
        lo, hi = SWEEP_COUNTS
        if not lo <= count <= hi:
            self.tell("error", f"Sweep not started: Number of runs: must be an integer in "
                               f"[{lo}, {hi}], got {count}.")
            return
        if start == stop:
            self.tell("error", f"Sweep not started: From and To must differ (both {start:g}).")
            return
        values = [float(f"{v:.12g}") for v in np.linspace(start, stop, int(count))]
        try:
            study = fc.Sweep(self.config, {path: values})
        except fc.ConfigError as exc:
            self.tell("error", f"Sweep not started: {exc}.")
            return
        with self.lock:
            self.batches["sweep"] = Batch(study.configs, partial(self._swept, study))
        with self.updating_tab():
            if s.progress is None:  # added with the first sweep, below its button
                with s.tab:
                    s.progress = self.client.gui.add_progress_bar(0.0, order=s.run.order + 0.5)
            s.progress.value = 0.0
        self.notice = None
        self._start_runs()

    def _swept(self, study: fc.Sweep, batch: Batch, index: int,
               outcome: fc.SimResult | Exception) -> None:
        study.outcomes[index] = (Outcome(OK, metrics=outcome.metrics)
                                 if isinstance(outcome, fc.SimResult)
                                 else Outcome(type(outcome).__name__, str(outcome)))
        s = self.controls.sweep
        with self.lock:
            if self.batches.get("sweep") is not batch or self.closed:
                return  # replaced by a newer sweep, or the tab has gone
            done = batch.finished == len(batch.configs)
            if done:
                del self.batches["sweep"]
        with self.updating_tab():
            if s.progress is not None:
                s.progress.value = 100.0 * batch.finished / len(batch.configs)
        if not done:
            return
        result = study.result()
        self.sweep_result = result
        (path,) = result.paths
        with self.updating_tab():
            s.value.options = tuple(plain_number(v) for v in result.axes[0])
            for handle in (s.value, s.use):
                handle.disabled, handle.visible = False, True
        self.show_runs()
        failed = result.failed
        text = f"Sweep of {path}: {len(result.outcomes)} runs"
        if failed:
            values, message = failed[0]
            text += (f", {len(failed)} failed (e.g. at {plain_number(values[path])}: "
                     f"{message})")
        self.tell("error" if failed else "ok", text + ".")

    def use_swept_value(self) -> None:
        """Set the swept value to the one chosen among the last sweep's."""
        sweep, choice = self.sweep_result, self.controls.sweep.value.value
        if sweep is None or choice == NO_CHOICE:
            return
        (path,) = sweep.paths
        show_value(self.controls.params[path], float(choice))

    def close(self) -> None:
        """The tab is gone: stop animating and drop any run still in flight, and the rest of
        any group of runs."""
        self.closed = True
        with self.lock:
            self.batches.clear()
        self.playback.remove(self)


