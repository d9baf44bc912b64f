"""The Tune tab: a search of the controller's five gains (flexarm_core.tune) for the trade-off
between the objectives ticked, its Pareto front drawn as it grows, and a button that loads one
of the front's points into the tab and runs it.

viser's uPlot charts do not report clicks, so a point is picked in the "Front point" dropdown
(the chart marks it) and loaded with "Use these gains"."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
import viser
import viser.uplot

import flexarm_core as fc
from flexarm_core.sweeps import Outcome, metric_value
from flexarm_core.tune import SEED_RANGE, Constraint, Tune, TuneResult

from .. import style
from .charts import _fix_ranges, _replace, nice_range
from .controls import NO_CHOICE
from .run_queue import Batch, RunQueue
from .tab_callbacks import assign
from .typed_numbers import read_number, read_whole_number

# The objectives a tab may tick: metric column -> (checkbox label, chart label, initially on).
OBJECTIVES = {
    "settling_time_s": ("Settling time", "settling time [s]", True),
    "residual_vibration_energy_j": ("Residual vibration", "residual vibration energy [J]", True),
    "peak_torque_ratio": ("Peak torque ratio", "peak torque / bound", True),
    "vibration_energy_after_tf_j": ("Vibration after tf", "max vibration energy after tf [J]",
                                    False),
}
TUNE_BUDGETS = (10, 500)  # runs in one tune of the Tune tab, at least and at most
RATIO_LIMITS = (0.0, 100.0)  # the peak torque ratio's limit (0: none)
LOG_SPAN = 100.0  # an objective whose positive values span this factor is charted as log10
CURRENT = (73, 80, 87)  # the configuration's own gains, on the front chart


@dataclass
class TuneControls:
    """The Tune tab's handles."""

    tab: viser.GuiTabHandle  # where the progress bar goes when the first tune starts
    objectives: dict[str, viser.GuiCheckboxHandle]
    ratio_limit: viser.GuiTextHandle  # as typed (typed_numbers.py)
    budget: viser.GuiTextHandle  # as typed too
    seed: viser.GuiTextHandle
    run: viser.GuiButtonHandle
    chart: viser.GuiUplotHandle  # the front: the first two ticked objectives
    point: viser.GuiDropdownHandle  # the front's points
    use: viser.GuiButtonHandle
    progress: viser.GuiProgressBarHandle | None = None


def add_tune_controls(gui: viser.GuiApi, tab: viser.GuiTabHandle) -> TuneControls:
    objectives = {name: gui.add_checkbox(label, on, hint=f"Minimise the {chart_label}.")
                  for name, (label, chart_label, on) in OBJECTIVES.items()}
    ratio_limit = gui.add_text(
        "Peak torque ratio at most", "0",
        hint="Only gains whose peak torques stay within this many times their bounds (η̈max, "
             "or the motors' limits where set) count: 1 keeps them within η̈max (the paper's "
             "reference alone needs 1.07 at the elbow); 0: no limit.")
    budget = gui.add_text("Runs", "200", hint=f"Runs in all: an integer in [{TUNE_BUDGETS[0]}, "
                                             f"{TUNE_BUDGETS[1]}].")
    seed = gui.add_text("Seed", "0", hint="The same seed, the same runs: an integer in "
                                          f"[{SEED_RANGE[0]}, {SEED_RANGE[1]}].")
    run = gui.add_button("Run tune", icon=viser.Icon.ADJUSTMENTS,
                         hint="Search g11, g12, g13, g21 and g22 (NSGA-II), a generation of "
                              "runs at a time; a new tune or closing the tab stops it.")
    chart = gui.add_uplot(data=(np.zeros(2),) * 5, series=tuple(front_series("x")),
                          title="Pareto front", scales={"x": viser.uplot.Scale(time=False)},
                          legend=viser.uplot.Legend(live=False), aspect=1.4, visible=False,
                          cursor=viser.uplot.Cursor(show=False, drag=viser.uplot.Cursor_Drag(
                              x=False, y=False)))
    point = gui.add_dropdown("Front point", (NO_CHOICE,), disabled=True, visible=False)
    use = gui.add_button("Use these gains", icon=viser.Icon.CHECK, disabled=True,
                         visible=False, hint="Load the chosen point's gains into the tab and "
                                             "run them; Keep this run keeps it.")
    return TuneControls(tab, objectives, ratio_limit, budget, seed, run, chart, point, use)


def front_series(x_label: str) -> list[viser.uplot.Series]:
    """The front chart's series: its x, every run, the front, the current gains, the chosen
    point (dots only)."""
    def dots(label: str, color: style.Color, size: float) -> viser.uplot.Series:
        points = viser.uplot.Series_Points(show=True, size=size, fill=style.hex_color(color),
                                           stroke=style.hex_color(color))
        return viser.uplot.Series(label=label, stroke=style.hex_color(color), width=0,
                                  points=points)

    return [viser.uplot.Series(label=x_label), dots("runs", style.GHOST, 4),
            dots("front", style.PEAK, 7), dots("current gains", CURRENT, 11),
            dots("chosen", style.KEPT[0], 13)]


def charted(values: np.ndarray) -> tuple[np.ndarray, bool]:
    """An objective's values as charted: log10 of them if positive and spanning LOG_SPAN."""
    finite = values[np.isfinite(values)]
    log = bool(len(finite) and finite.min() > 0 and finite.max() >= LOG_SPAN * finite.min())
    return (np.log10(np.where(values > 0, values, np.nan)) if log else values), log


def point_label(number: int, result: TuneResult, index: int) -> str:
    """A front point as the dropdown lists it: "3. settling 1.444 s · residual 2e-08 J · ..."."""
    parts = [f"{OBJECTIVES[name][0].lower()} {value:.4g}"
             for name, value in zip(result.objectives, result.objective_values[index],
                                    strict=True)]
    return f"{number}. " + " · ".join(parts)


class TuneTab:
    """The Tune tab of one browser tab. A generation's runs are a group of the tab's `runs`
    (kind "tune"), each `measure(config)` (flexarm_core.sweeps.run_point: the metrics only),
    so a tune takes turns with the tab's own runs and the other tabs; when one is in, the
    front is drawn and the next generation asked for. It reaches the tab through `current()`
    (the configuration in the controls and the run on screen), `load(choice, config)`
    (Session.show_config: every value into the controls, then a run), `tell(kind, text)` (the
    status line) and `updating()` (Session.updating_tab)."""

    def __init__(self, gui: viser.GuiApi, tabs: viser.GuiTabGroupHandle, runs: RunQueue,
                 measure: Callable[[fc.Config], Outcome],
                 current: Callable[[], tuple[fc.Config, fc.SimResult | None]],
                 load: Callable[[str | None, fc.Config], None],
                 tell: Callable[[str | None, str], None],
                 updating: Callable[[], AbstractContextManager[None]]) -> None:
        self.gui, self.runs, self.measure, self.current = gui, runs, measure, current
        self.load, self.tell, self.updating = load, tell, updating
        self.tune: Tune | None = None  # the tab's latest tune
        self.own: Outcome | None = None  # the metrics of its configuration's own gains
        self.result: TuneResult | None = None  # its runs when the front was last drawn
        self.points: dict[str, int] = {}  # the dropdown's labels -> runs of the front
        self.lock = threading.RLock()  # one redraw at a time (a choice, a generation in)
        with tabs.add_tab("Tune", viser.Icon.ADJUSTMENTS) as tab:
            self.controls = c = add_tune_controls(gui, tab)
        c.run.on_click(lambda _: self.start())
        c.point.on_update(lambda _: self.show())
        c.use.on_click(lambda _: self.use_point())

    def start(self) -> None:
        """A tune of the five gains of the configuration in the controls for the ticked
        objectives (each setting checked), replacing a tune in progress."""
        c = self.controls
        objectives = tuple(name for name, box in c.objectives.items() if box.value)
        try:
            if not objectives:
                raise ValueError("tick at least one objective")
            budget = typed_whole("Runs", c.budget, TUNE_BUDGETS)
            seed = typed_whole("Seed", c.seed, SEED_RANGE)
            limit = typed_ratio_limit(c.ratio_limit)
        except ValueError as exc:
            self.tell("error", f"Tune not started: {exc}.")
            return
        config, shown = self.current()
        try:
            tune = Tune(config, objectives=objectives,
                        constraints=(Constraint("peak_torque_ratio", limit),) if limit else (),
                        budget=budget, seed=seed)
        except fc.ConfigError as exc:  # pymoo missing, say
            self.tell("error", f"Tune not started: {exc}.")
            return
        self.tune, self.result, self.points = tune, None, {}
        self.own = (Outcome("ok", metrics=shown.metrics)
                    if shown is not None and shown.config == config else None)
        with self.updating():
            if c.progress is None:  # added with the first tune, below its button
                with c.tab:
                    c.progress = self.gui.add_progress_bar(0.0, order=c.run.order + 0.5)
            c.progress.value = 0.0
            for handle in (c.point, c.use):
                handle.disabled = True
        self.tell(None, "")  # what a button did before is old news
        self._ask(tune)

    def _ask(self, tune: Tune) -> None:
        """The tune's next generation as a group of the tab's runs, or its end."""
        changes = tune.ask()
        if not changes:
            self._finished(tune)
            return
        self.runs.add("tune", Batch(changes, partial(self._measure, tune.config),
                                    partial(self._ran, tune)))

    def _measure(self, config: fc.Config, changes: dict[str, float]) -> Outcome:
        try:
            changed = fc.replace_paths(config, changes)
        except fc.ConfigError as exc:
            return Outcome(type(exc).__name__, str(exc))
        return self.measure(changed)

    def _ran(self, tune: Tune, batch: Batch[Any, Outcome], index: int,
             outcome: Outcome | Exception) -> None:
        tune.record(index, outcome if isinstance(outcome, Outcome)  # a lost worker, say
                    else Outcome(type(outcome).__name__, str(outcome)))
        if tune is not self.tune or not self.runs.is_current("tune", batch):
            return  # replaced by a newer tune, or the tab has gone
        c = self.controls
        done = len(tune.asked) - len(batch.items) + batch.finished
        with self.updating():
            if c.progress is not None:
                c.progress.value = 100.0 * done / tune.budget
        if not batch.done or not self.runs.retire("tune", batch):
            return
        tune.tell()
        self.result = tune.result()
        self.show_front()
        self._ask(tune)

    def _finished(self, tune: Tune) -> None:
        result = tune.result()
        front = len(result.front)
        if front:
            text = (f"Tune of the gains: {len(result.outcomes)} runs, {front} on the front. "
                    "Choose a Front point and Use these gains.")
        else:
            text = (f"Tune of the gains: {len(result.outcomes)} runs, none met "
                    f"{', '.join(map(str, result.constraints))}: raise Peak torque ratio at "
                    "most (0: no limit) to see the trade-off.")
        self.tell("ok" if front else "error", text)

    def show_front(self) -> None:
        """The front so far in the dropdown (its first point chosen if the last choice is not
        on it) and on the chart."""
        result, c = self.result, self.controls
        if result is None:
            return
        with self.lock, self.updating():
            chosen = self.points.get(c.point.value)
            self.points = {point_label(n, result, int(i)): int(i)
                           for n, i in enumerate(result.front, start=1)}
            labels = tuple(self.points) or (NO_CHOICE,)
            c.point.options = labels
            chosen_label = next((label for label, i in self.points.items() if i == chosen),
                                labels[0])
            assign(c.point, chosen_label)
            for handle in (c.point, c.use):
                handle.disabled, handle.visible = not self.points, True
            self.show()

    def show(self) -> None:
        """The front chart: the first ticked objective against the second (or against the
        run's number), every run, the front, the current gains and the chosen point."""
        with self.lock:
            self._draw()

    def _draw(self) -> None:
        result, c = self.result, self.controls
        if result is None:
            return
        F = result.objective_values
        names = result.objectives
        if len(names) > 1:
            x, x_log = charted(F[:, 0])
            y, y_log = charted(F[:, 1])
            x_label = ("log10 " if x_log else "") + OBJECTIVES[names[0]][1]
            title = ("log10 " if y_log else "") + OBJECTIVES[names[1]][1]
        else:
            x, x_log = np.arange(len(F), dtype=float), False
            y, y_log = charted(F[:, 0])
            x_label, title = "run", ("log10 " if y_log else "") + OBJECTIVES[names[0]][1]
        own = self._own_point(names, x_log, y_log)
        xs = np.concatenate([x, [own[0]]])
        order = np.argsort(np.where(np.isfinite(xs), xs, np.inf), kind="stable")
        runs = np.concatenate([y, [np.nan]])
        front = np.full(len(xs), np.nan)
        front[result.front] = y[result.front]
        current = np.full(len(xs), np.nan)
        current[-1] = own[1]
        chosen = np.full(len(xs), np.nan)
        index = self.points.get(c.point.value)
        if index is not None:
            chosen[index] = y[index]
        data = tuple(np.asarray(a)[order] for a in (xs, runs, front, current, chosen))
        with self.updating():
            _replace(c.chart, front_series(x_label), data)
            finite = np.isfinite(data[0])
            if finite.any():
                _fix_ranges(c.chart, nice_range([data[0][finite]]),
                            nice_range([a[finite] for a in data[1:]]))
            c.chart.title = f"Pareto front: {title} against {x_label}"
            c.chart.visible = True

    def _own_point(self, names: tuple[str, ...], x_log: bool, y_log: bool) -> tuple[float, float]:
        """Where the current gains are on the chart (NaN if unknown, or one objective)."""
        metrics = None if self.own is None else self.own.metrics
        if metrics is None or len(names) < 2:
            return math.nan, math.nan
        values = [metric_value(metrics, name) for name in names[:2]]
        return tuple(math.log10(v) if log and v > 0 else (math.nan if log else v)
                     for v, log in zip(values, (x_log, y_log), strict=True))

    def use_point(self) -> None:
        """Load the chosen front point's gains (its tuned configuration) and run it."""
        result, choice = self.result, self.controls.point.value
        index = self.points.get(choice)
        if result is None or index is None:
            return
        self.load(None, result.config_of(index))
        self.tell("ok", f"Loaded front point {choice.split('.', 1)[0]}: "
                        + ", ".join(f"{path.rsplit('.', 1)[1]} = {value:.4g}"
                                    for path, value in result.changes(index).items())
                        + ". Keep this run keeps it.")


def typed_whole(label: str, box: viser.GuiTextHandle, span: tuple[int, int]) -> int:
    """The whole number in span typed into the box labelled `label`; ValueError naming it."""
    try:
        return read_whole_number(box.value, *span)
    except ValueError as exc:
        raise ValueError(f"{label}: {exc}") from None


def typed_ratio_limit(box: viser.GuiTextHandle) -> float:
    """The peak torque ratio limit typed (in RATIO_LIMITS; 0: none); ValueError naming it."""
    lo, hi = RATIO_LIMITS
    try:
        limit = read_number(box.value)
    except ValueError as exc:
        raise ValueError(f"Peak torque ratio at most: {exc}") from None
    if not lo <= limit <= hi:
        raise ValueError(f"Peak torque ratio at most: must be in [{lo:g}, {hi:g}] (0: no "
                         f"limit), got {limit:g}")
    return limit
