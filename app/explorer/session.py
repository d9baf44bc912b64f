"""One browser tab of the explorer: the configuration on screen, its runs, and the parts that
show them.

A session holds the Config the controls show. Changing a value replaces it at that value's path
(and so validates it), works out what its run will cost (fc.run_budget: milliseconds) and asks
for the run; the tab's RunQueue (run_queue.py) makes its runs one at a time on the pool that
every tab shares, always of the latest configuration. The parts of a tab each own their
controls and reach the session through a few callbacks:

- StatusLine (status_line.py): what the tab is told, errors also as a notification;
- PresetPanel (preset_panel.py): the preset, and the settings file down and up;
- LessonsTab (lessons_tab.py, "Start here"), the tabs of values (controls.py), SweepTab
  (sweep_tab.py), TuneTab (tune_tab.py);
- KeptRunsPanel (compare.py): the runs kept to compare, and the comparisons;
- ClassTab (class_tab.py): the tab's place in the class (classroom.py), and the instructor's
  "Class" tab;
- Downloads (downloads.py): the recording, the data and the figures of the run on screen;
- Player (player.py): playback, the arm in the 3D view and the charts' marker;
- the results panel (charts.py, its text from results_text.py): metrics, comparison, charts.

A value the tab sends that its control cannot take (NaN, a string for a number, an unknown
option) is refused before viser takes it (`screen`); the status line names it.
"""

from __future__ import annotations

import functools
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from typing import Any

import viser

import flexarm_core as fc
from flexarm_core.config import check_value
from flexarm_core.simulation import arm_model

from ..runs import KeptRun
from .charts import add_results_panel
from .class_tab import ClassTab
from .classroom import Classroom
from .compare import KeptRunsPanel
from .controls import PARAMS, add_param_tabs, show_value, widen_to
from .downloads import Downloads
from .handles import Controls
from .inbound import MessageRate, screen_values
from .lessons_tab import LessonsTab
from .outbound import Connection, tab_updates
from .playback import PlaybackClock
from .player import Player
from .preset_panel import PresetPanel
from .refusals import RefusedValues
from .results_text import frequencies_markdown, real_arm_warning
from .run_queue import InProcess, Runner, RunQueue, describe_failure
from .scene import fit_between_panels, portrait
from .status_line import StatusLine, status_text
from .sweep_tab import SweepTab
from .tune_tab import TuneTab
from .typed_numbers import TypedNumbers

SETTLED_S = 1.0  # a result on screen this long unchanged goes to `on_result` (Rerun) [s]
CHECK_S = 1.0  # the tab's connection is checked this often (outbound.py) [s]
# Presets, settings files and lesson steps a tab loads a second, at most: each sets every control
# in the tab. The class's settings are not counted (Classroom.send bounds the instructor's).
LOADS_PER_S = 4


def in_range(path: str, value: Any) -> bool:
    """Whether the configuration allows this value at this path (alone)."""
    try:
        check_value(path, value)
    except fc.ConfigError:
        return False
    return True


class Session:
    """One browser tab. `client` is a viser ClientHandle (or, in tests, the server itself)."""

    def __init__(self, client: viser.ClientHandle | viser.ViserServer, preset: str,
                 executor: Executor, playback: PlaybackClock,
                 on_result: Callable[[fc.SimResult], None] | None = None,
                 runner: Runner | None = None, config: fc.Config | None = None,
                 connection: Connection | None = None, answers: bool = True,
                 classroom: Classroom | None = None) -> None:
        """The tab starts from the shipped preset `preset`, or from `config` if given (listed
        as `preset`). `on_result` gets each result that stayed on screen for SETTLED_S (a
        dragged slider streams the value it stopped at). `runner` makes the runs and files on
        the executor's threads (the server's: the tab's pool.Lane; by default, in this
        process); `connection` tells what the tab has yet to read and closes it. `answers`
        False hides the lessons' answers (serve --hide-answers) unless the instructor shows
        them; the tab joins `classroom` (by default a class of its own)."""
        self.client, self.playback, self.on_result = client, playback, on_result
        # A group of updates sent together (one to a tab that has closed ends the session):
        self.updating_tab = functools.partial(tab_updates, client, connection, self.close)
        self.runner = runner or InProcess()
        self.lock = threading.Lock()
        self.closed = False
        self.config = config or fc.load_preset(preset)  # the configuration the controls show
        self.held_back: dict[str, Any] = {}  # path -> a value the configuration refused
        self.result: fc.SimResult | None = None  # the last good result
        self.run_seconds = 0.0  # duration of the last good run
        self.input_error: str | None = None  # the current values do not form a Config
        self.refused_typed: str | None = None  # why what was last typed was not taken
        self.run_error: str | None = None  # the last run failed
        self.notice: tuple[str, str] | None = None  # (kind, text): what a button did
        self.status_stale = False  # the status line has more to say at the next tick
        self.syncing = False  # the controls are being set from self.config
        self.installed_at = 0.0  # when self.result was installed
        self.checked_at = 0.0  # when the tab's connection was last checked
        self.passed_on: fc.SimResult | None = None  # the last result given to on_result
        self.arm_shown: fc.ArmParams | None = None  # the arm whose frequencies are shown
        self.view_lock = threading.Lock()  # one redraw of the runs at a time
        self.loads = MessageRate(LOADS_PER_S, 2 * LOADS_PER_S, latches=False)
        self.runs = RunQueue(executor, self.runner, self._ran, self.show_status, self._fault,
                             kinds=("download", "compare", "sweep", "tune"))
        gui = client.gui
        self.refusals = RefusedValues(lambda: self.config, self._stale)
        screen_values(gui, self.refusals.screen, self.refusals.refuse)  # before any control
        gui.add_markdown("**Flexible two-link arm** — near-minimum-time maneuver")
        self.status_line = StatusLine(gui, client, self.updating_tab)
        self.player = Player(gui, client.scene, lambda: self.result, self.updating_tab,
                             lambda message: self.tell("error", message))
        self.refusals.labels.update({id(h): label for label, h in self.player.sliders.items()})
        self.presets = PresetPanel(gui, client, preset, self.config,
                                   {} if config is None else {preset: config},
                                   lambda: (self.config, self.input_error), self.show_config,
                                   self.tell, self._refused_upload, self.updating_tab)
        tabs = gui.add_tab_group()
        self.lessons = LessonsTab(gui, tabs, self.show_config, self.updating_tab, answers)
        upright = portrait(client)  # (the results a tab of the control panel, not docked)
        self.results = add_results_panel(gui, tabs if upright else None)
        fit_between_panels(client, self.config.arm, upright)
        values = add_param_tabs(gui, tabs, self.config)
        self.refusals.param_paths.update({id(h): path for path, h in values.params.items()})
        self.refusals.texts.update(self.presets.texts())
        self.sweep = SweepTab(gui, values.tabs, self.runs, self.runner.measure,
                              self._state, self._set_value, self.tell, self.updating_tab)
        self.tune = TuneTab(gui, values.tabs, self.runs, self.runner.measure, self._state,
                            self.show_config, self.tell, self.updating_tab)
        self.kept_runs = KeptRunsPanel(gui, self.runs, self.runner, self._state,
                                       self.show_runs, self.tell)
        self.kept_runs.controls.show_arms.on_update(lambda _: self.player.request_redraw())
        self.kept_runs.controls.show_references.on_update(lambda _: self.show_runs())
        self.class_tab = ClassTab(gui, tabs, client, classroom, values, self.refusals,
                                  self.kept_runs, self.lessons, self._state,
                                  functools.partial(self.show_config, from_class=True), self.tell,
                                  self.updating_tab)
        self.downloads = Downloads(gui, client, self.runs, self.runner.run,
                                   lambda: (self.result, self.kept_runs.label(),
                                            self.kept_runs.kept), self.tell, connection,
                                   lambda: None if self.result is None
                                   else self.lessons.step_shown(self.result.config),
                                   self.results.shown_units)
        self.results.units.on_update(lambda _: self.show_runs())
        self.status_line.stale = self.results.stale
        p, d = self.player, self.downloads
        self.controls = Controls(
            self.status_line.html, self.presets.preset, self.presets.reset, self.presets.settings,
            p.play, p.speed, p.time, p.loop, p.magnification, p.ghost, p.top_down,
            values.params, values.typed, values.frequencies, d.recording, d.data, d.figures,
            d.rerun_link, self.results.units,
            self.results.metrics, self.results.plots, self.kept_runs.controls,
            self.results.comparison, self.sweep.controls, self.tune.controls, values.tabs)
        for path, handle in values.params.items():
            handle.on_update(lambda event, path=path: self.on_param(path, event.target.value))
        self.typed = TypedNumbers(values.typed, {path for path, handle in values.params.items()
                                                 if isinstance(handle.value, int)},
                                  in_range, self.on_typed, self.refuse_typed)
        self.apply_changes({})
        self.class_tab.start()
        playback.add(self)

    # The parts' view of the tab ---------------------------------------------------------

    def _state(self) -> tuple[fc.Config, fc.SimResult | None]:
        return self.config, self.result

    def _set_value(self, path: str, value: Any) -> None:
        show_value(self.controls.params[path], value)  # its control runs it

    # Values -------------------------------------------------------------------------------

    def on_param(self, path: str, value: Any) -> None:
        """A value's control has a new value (a slider dragged, a choice made)."""
        if self.syncing:
            return
        try:
            check_value(path, value)
        except fc.ConfigError:
            pass  # refused below; the slider keeps its span
        else:
            widen_to(self.controls.params[path], value)  # (a value loaded may lie beyond it)
        self.apply_changes({path: value})

    def on_typed(self, path: str, value: float | int) -> None:
        """A number typed into a value's box (typed_numbers.py): out of its field's range it is
        refused, otherwise its slider shows it too and it runs."""
        try:
            check_value(path, value)
        except fc.ConfigError as exc:
            self.refuse_typed(path, str(exc))
            return
        self.syncing = True
        try:
            show_value(self.controls.params[path], value)
        finally:
            self.syncing = False
        self.apply_changes({path: value})

    def refuse_typed(self, path: str, message: str) -> None:
        """What was typed for `path` is not a number or out of its range: said, naming the
        field, and its box shows the value in effect again."""
        self.notice, self.refused_typed = None, message
        with self.lock:
            in_effect = fc.get_path(self.config, path)
        self.typed.show(path, in_effect)
        self.show_status()

    def show_config(self, choice: str | None, config: fc.Config, from_class: bool = False) -> None:
        """Every value from a configuration into the controls (and the preset dropdown set to
        `choice`, if given), then one run; at most LOADS_PER_S a second unless `from_class`."""
        if not from_class and not self.loads.allows():
            self.tell("error", f"Not loaded: a tab loads at most {LOADS_PER_S} presets, "
                               "settings files or lesson steps a second.")
            return
        config = self.class_tab.pinned(config)  # the fields the instructor locked stay
        with self.lock:
            self.config, self.held_back = config, {}
        self.syncing = True
        try:
            self.presets.show(choice, config)
            for param in PARAMS:
                show_value(self.controls.params[param.path], fc.get_path(config, param.path))
                self.typed.show(param.path, fc.get_path(config, param.path))
        finally:
            self.syncing = False
        self.apply_changes({})

    def apply_changes(self, changes: dict[str, Any]) -> None:
        """Put values into the configuration, together with any held back before, and ask
        for a run. If they do not form a valid configuration (a value out of range, or
        inconsistent with another, such as a hub radius beyond the link's length) or a run of
        reasonable cost, they are all held back and tried again with the next change."""
        self.notice = self.refused_typed = None  # a new value: what came before is old news
        with self.lock:
            values = {**self.held_back, **changes}
            try:
                self.config, self.held_back = fc.replace_paths(self.config, values), {}
            except fc.ConfigError as exc:
                self.held_back = values
                self.input_error = str(exc)
            else:
                self.input_error = None
            config = self.config
        for path in values:  # each box shows the value in effect (a held-back one: not yet)
            self.typed.show(path, fc.get_path(config, path))
        if self.input_error is None:
            try:  # the modes, tf and the run's cost: milliseconds (bounded searches)
                model = arm_model(config.arm)  # the one the run itself reuses
                budget = fc.run_budget(config, model)
            except fc.ConfigError as exc:  # e.g. no modes found, or a run over budget
                self.input_error = str(exc)
        if self.input_error is not None:
            self.show_status()
            return
        if config.arm != self.arm_shown:
            self.arm_shown = config.arm
            self.controls.frequencies.content = frequencies_markdown(model.modes1, model.modes2)
        self.runs.request(config, budget)

    # Runs -------------------------------------------------------------------------------

    def _ran(self, outcome: fc.SimResult | Exception, seconds: float) -> None:
        """A requested run is done: its result on screen, or its failure said."""
        if isinstance(outcome, fc.SimResult):
            self.run_seconds, self.run_error = seconds, None
            self.install(outcome)
        else:  # the last good result stays
            self.run_error = describe_failure(outcome)

    def _fault(self, exc: Exception) -> None:
        self.notice = ("error", describe_failure(exc))

    def install(self, result: fc.SimResult) -> None:
        """Make a new result the one on screen (metrics, charts, playback range)."""
        if self.closed:
            return
        self.result = result
        self.class_tab.ran(result)
        with self.updating_tab():
            self.kept_runs.new_run(result)
        self.show_runs()
        self.installed_at = time.perf_counter()

    def show_runs(self) -> None:
        """Draw the current run with the kept runs, in the units chosen: metrics, comparison,
        charts, playback range, the kept runs' controls, and the current value on the sweep
        charts."""
        with self.view_lock:
            result, kept = self.result, self.kept_runs.kept
            if result is None or self.closed:
                return
            with self.updating_tab():
                self.player.show([result, *(k.result for k in kept)])
                self.results.show(result, kept, self.kept_runs.label(), self.player.t_now,
                                  self.kept_runs.controls.show_references.value)
                self.kept_runs.show()
                self.sweep.show(result.config, self.results.shown_units())

    # The status line --------------------------------------------------------------------

    def show_status(self) -> None:
        refused = self.refusals.refused
        kind, text = status_text(
            None if refused is None else self.refusals.text(*refused), self.refused_typed,
            self.input_error, self.notice, self.runs.progress() if self.runs.running else None,
            self.run_error, self.run_seconds,
            None if self.result is None else real_arm_warning(self.result.config))
        stale = self.result is not None and (refused is not None or self.input_error is not None
                                             or self.run_error is not None)
        self.status_line.show(kind, text, self.kept_runs.label() if stale else None)

    def tell(self, kind: str | None, text: str = "") -> None:
        """Say in the status line what a button did ("ok") or why it did not ("error"); with
        kind None, say no more of it (something new has begun)."""
        self.notice = None if kind is None else (kind, text)
        self.show_status()

    def _stale(self) -> None:
        self.status_stale = True

    def _refused_upload(self, text: str) -> None:
        """An upload refused on viser's event loop: said at the next tick of the clock."""
        self.notice, self.status_stale = ("error", text), True

    # Playback ---------------------------------------------------------------------------

    def tick(self, now: float, dt: float) -> None:
        """One step of the playback clock, dt seconds after the last: read what was typed and
        left, say what is stale in the status line, check the connection, play, and pass on a
        result that has settled."""
        self.typed.tick(now)
        if self.status_stale and not self.closed:
            self.status_stale = False
            self.show_status()
        result = self.result
        if result is None or self.closed:
            return
        if now - self.checked_at >= CHECK_S:
            self.checked_at = now
            self.downloads.check_connection()
        arms: Sequence[KeptRun] = (self.kept_runs.kept
                                   if self.kept_runs.controls.show_arms.value else ())
        self.player.tick(result, arms, self.results.plots, now, dt)
        settled = now - self.installed_at >= SETTLED_S
        if self.on_result is not None and result is not self.passed_on and settled:
            self.passed_on = result
            self.on_result(result)

    def close(self) -> None:
        """The tab is gone: stop animating and drop any run not yet started (the runner's
        waiting ones too)."""
        self.closed = True
        self.class_tab.close()
        self.runs.close()
        self.runner.close()
        self.playback.remove(self)
