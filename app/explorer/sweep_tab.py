"""The Sweep tab: one value over a range, each run's metrics against it (tf, the residual tip
deflections, the peak torques), and a button that sets the value to one of the swept ones."""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
import viser

import flexarm_core as fc
from flexarm_core.sweeps import Outcome

from ..units import SI, Units
from .charts import add_sweep_charts, show_sweep
from .compare import plain_number
from .controls import NO_CHOICE, SWEEP_COUNTS, SWEEP_PATHS, sweep_span
from .run_queue import Batch, RunQueue
from .tab_callbacks import assign
from .typed_numbers import read_number, read_whole_number, shown_number


@dataclass
class SweepControls:
    """The Sweep tab's handles."""

    tab: viser.GuiTabHandle  # where the progress bar goes when the first sweep starts
    path: viser.GuiDropdownHandle
    start: viser.GuiTextHandle  # the range's ends, as typed (typed_numbers.py)
    stop: viser.GuiTextHandle
    count: viser.GuiTextHandle  # as typed too
    run: viser.GuiButtonHandle
    charts: list[viser.GuiUplotHandle]  # tf, residual tip deflections, peak torques
    value: viser.GuiDropdownHandle  # the swept values
    use: viser.GuiButtonHandle
    progress: viser.GuiProgressBarHandle | None = None


def add_sweep_controls(gui: viser.GuiApi, tab: viser.GuiTabHandle) -> SweepControls:
    path = gui.add_dropdown("Vary", SWEEP_PATHS, initial_value=SWEEP_PATHS[0],
                            hint="The value to sweep, by its configuration path.")
    lo, hi = sweep_span(path.value)
    start = gui.add_text("From", shown_number(lo), hint="The first value.")
    stop = gui.add_text("To", shown_number(hi), hint="The last value.")
    count = gui.add_text("Number of runs", "7",
                         hint="Values from From to To, evenly spaced: an integer in "
                              f"[{SWEEP_COUNTS[0]}, {SWEEP_COUNTS[1]}].")
    run = gui.add_button("Run sweep", icon=viser.Icon.PLAYER_TRACK_NEXT,
                         hint="Simulate every value, one run at a time; a new sweep or "
                              "closing the tab stops it.")
    charts = add_sweep_charts(gui)
    value = gui.add_dropdown("Swept value", (NO_CHOICE,), disabled=True, visible=False)
    use = gui.add_button("Use this value", icon=viser.Icon.CHECK, disabled=True, visible=False)
    return SweepControls(tab, path, start, stop, count, run, charts, value, use)


class SweepTab:
    """The Sweep tab of one browser tab. A sweep's runs are a group of the tab's `runs`, each
    `measure(config)` (flexarm_core.sweeps.run_point: the metrics only). It reaches the tab
    through `current()` (the configuration in the controls and the run on screen),
    `set_value(path, value)` (into that value's control, which runs it), `tell(kind, text)`
    (the status line) and `updating()` (Session.updating_tab)."""

    def __init__(self, gui: viser.GuiApi, tabs: viser.GuiTabGroupHandle, runs: RunQueue,
                 measure: Callable[[fc.Config], Outcome],
                 current: Callable[[], tuple[fc.Config, fc.SimResult | None]],
                 set_value: Callable[[str, Any], None],
                 tell: Callable[[str | None, str], None],
                 updating: Callable[[], AbstractContextManager[None]]) -> None:
        self.gui, self.runs, self.measure, self.current = gui, runs, measure, current
        self.set_value, self.tell, self.updating = set_value, tell, updating
        self.result: fc.SweepResult | None = None  # the last sweep that finished
        self.units = SI  # the units its charts show
        with tabs.add_tab("Sweep") as tab:
            self.controls = c = add_sweep_controls(gui, tab)
        c.path.on_update(lambda _: self._new_path())
        c.run.on_click(lambda _: self.start())
        c.use.on_click(lambda _: self.use_value())

    def _new_path(self) -> None:
        """A new value to sweep: its slider's span as the range."""
        c = self.controls
        start, stop = sweep_span(c.path.value)
        assign(c.start, shown_number(start))
        assign(c.stop, shown_number(stop))

    def start(self) -> None:
        """Sweep the chosen value over the typed range (each checked: the count an integer in
        SWEEP_COUNTS, the values within the field's range), replacing a sweep in progress."""
        c = self.controls
        path, ends = c.path.value, []
        for name, box in (("From", c.start), ("To", c.stop)):
            try:
                ends.append(read_number(box.value))
            except ValueError as exc:
                self.tell("error", f"Sweep not started: {name}: {exc}.")
                return
        start, stop = ends
        try:
            count = read_whole_number(c.count.value, *SWEEP_COUNTS)
        except ValueError as exc:
            self.tell("error", f"Sweep not started: Number of runs: {exc}.")
            return
        if start == stop:
            self.tell("error", f"Sweep not started: From and To must differ (both {start:g}).")
            return
        values = [float(f"{v:.12g}") for v in np.linspace(start, stop, count)]
        config, _ = self.current()
        try:
            study = fc.Sweep(config, {path: values})
        except fc.ConfigError as exc:
            self.tell("error", f"Sweep not started: {exc}.")
            return
        with self.updating():
            if c.progress is None:  # added with the first sweep, below its button
                with c.tab:
                    c.progress = self.gui.add_progress_bar(0.0, order=c.run.order + 0.5)
            c.progress.value = 0.0
        self.tell(None, "")  # what a button did before is old news
        self.runs.add("sweep", Batch(study.configs, self.measure, partial(self._ran, study)))

    def _ran(self, study: fc.Sweep, batch: Batch[fc.Config, Outcome], index: int,
             outcome: Outcome | Exception) -> None:
        study.outcomes[index] = (outcome if isinstance(outcome, Outcome)  # a lost worker, say
                                 else Outcome(type(outcome).__name__, str(outcome)))
        if not self.runs.is_current("sweep", batch):
            return  # replaced by a newer sweep, or the tab has gone
        c = self.controls
        with self.updating():
            if c.progress is not None:
                c.progress.value = 100.0 * batch.finished / len(batch.items)
        if not batch.done or not self.runs.retire("sweep", batch):
            return
        self.result = result = study.result()
        (path,) = result.paths
        _, shown = self.current()
        with self.updating():
            c.value.options = tuple(plain_number(v) for v in result.axes[0])
            for handle in (c.value, c.use):
                handle.disabled, handle.visible = False, True
            if shown is not None:
                self.show(shown.config, self.units)
        failed = result.failed
        text = f"Sweep of {path}: {len(result.outcomes)} runs"
        if failed:
            values, message = failed[0]
            text += (f", {len(failed)} failed (e.g. at {plain_number(values[path])}: "
                     f"{message})")
        self.tell("error" if failed else "ok", text + ".")

    def show(self, config: fc.Config, units: Units) -> None:
        """The last sweep's charts in `units` with the value of `config` (the run on screen)
        marked (within the tab's update)."""
        self.units = units
        if self.result is not None:
            show_sweep(self.controls.charts, self.result,
                       fc.get_path(config, self.result.paths[0]), units)

    def use_value(self) -> None:
        """Set the swept value to the one chosen among the last sweep's."""
        sweep, choice = self.result, self.controls.value.value
        if sweep is not None and choice != NO_CHOICE:
            self.set_value(sweep.paths[0], float(choice))
