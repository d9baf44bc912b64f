"""The uPlot charts of a run and of the runs kept beside it, with a marker at the playback time.
What each chart draws (its series, their colours and dashes, the curves) is app/chart_data.py's,
which the report page draws too.

uPlot draws every series against one shared x array (mode 1; viser's charts have no other), so:

- the time charts resample every run onto one time grid spanning the longest run (a run
  shorter than that is NaN beyond its end: no line), and the marker is one more series on its
  own fixed [0, 1] scale: off the chart everywhere except a vertical stroke at three copies of
  the current time inserted into x (the other series get their interpolated values there);
- the phase portraits (the paper's Figs. 6-7, θ' against θ) are true x-y plots: the curves'
  points one after another in the shared x array, each series NaN outside its own curve (NaN
  draws nothing, so no line joins two curves), and the marker a dot at the current run's
  (θ, θ') at the playback time. uPlot assumes x ascending only to find the samples in view,
  by bisection: with both scales fixed to ranges that hold every point, the bisection finds the
  first and the last sample, so every point is drawn; zooming is off on these charts, since a
  zoomed range would cut the curves at arbitrary samples.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import viser
import viser.uplot

import flexarm_core as fc

from .. import style
from ..chart_data import (
    CHARTS,
    PEAK,
    PHASE_CHARTS,
    Chart,
    LineStyle,
    PhaseChart,
    chart_curves,
    chart_styles,
    chart_times,
    chart_title,
    nice_range,
    phase_curves,
    phase_styles,
)
from ..runs import KeptRun
from ..units import SI, UNITS, Units, on_screen
from .results_text import comparison_markdown, metrics_markdown, other_references
from .unchecked import set_unchecked

# The results panel's width [px]: with the control panel's 320 px (viser's "medium"), a
# 1024 px projector keeps a third of its width for the 3D arm between them.
RESULTS_WIDTH_PX = 360
OFF_CHART = -1.0  # marker value below its [0, 1] scale
# The charts' data as the tab is sent them: seven digits are finer than any chart draws, and the
# data, sent again each time the marker moves, are most of what a playing tab receives.
CHART_DTYPE = np.float32
MARKER = style.hex_color(style.MARKER)


def _line(label: str, color: str, dash: tuple[float, ...] | None = None,
          width: float = 1.5) -> viser.uplot.Series:
    series = viser.uplot.Series(label=label, stroke=color, width=width)
    if dash is not None:
        series["dash"] = dash
    return series


def _styled(line: LineStyle) -> viser.uplot.Series:
    return _line(line.label, line.color, line.dash, line.width)


def chart_lines(chart: Chart, kept: Sequence[KeptRun] = (),
                references: bool = False) -> list[viser.uplot.Series]:
    """The uPlot series of a chart (chart_data.chart_styles)."""
    return [_styled(line) for line in chart_styles(chart, kept, references)]


def phase_lines(chart: PhaseChart, kept: Sequence[KeptRun] = ()) -> list[viser.uplot.Series]:
    """The uPlot series of a phase portrait: the angle (x), the curves
    (chart_data.phase_styles), and the playback marker's dot."""
    dot = viser.uplot.Series_Points(show=True, size=7, fill=MARKER, stroke=MARKER)
    return [viser.uplot.Series(label=f"θ{chart.joint + 1} [deg]"),
            *(_styled(line) for line in phase_styles(chart, kept)),
            viser.uplot.Series(label="now", stroke=MARKER, width=0, points=dot)]


def phase_data(curves: list[tuple[np.ndarray, np.ndarray]],
               now: tuple[float, float] | None) -> tuple[np.ndarray, ...]:
    """uPlot data (x, one y per curve, marker) of a phase portrait: the curves' points one
    after another, each series NaN outside its own curve, then the marker's point (float32,
    CHART_DTYPE)."""
    x = np.concatenate([cx for cx, _ in curves] + [[now[0] if now else np.nan]])
    ys, start = [], 0
    for cx, cy in curves:
        y = np.full(len(x), np.nan)
        y[start:start + len(cx)] = cy
        ys.append(y)
        start += len(cx)
    marker = np.full(len(x), np.nan)
    marker[-1] = now[1] if now else np.nan
    if now is None:  # no marker: its point at the first curve's start, undrawn
        x[-1] = x[0]
    return tuple(np.vstack([x, *ys, marker]).astype(CHART_DTYPE))


def with_marker(t: np.ndarray, curves: list[np.ndarray],
                t_now: float) -> tuple[np.ndarray, ...]:
    """uPlot data (x, *curves, marker) with the marker's vertical stroke at t_now, as float32
    (CHART_DTYPE)."""
    rows = np.vstack([t, *curves])
    at = int(np.searchsorted(t, t_now))
    column = _values_at(t, rows, t_now)
    column[0] = t_now
    rows = np.concatenate([rows[:, :at], np.repeat(column[:, None], 3, axis=1), rows[:, at:]],
                          axis=1)
    marker = np.full(rows.shape[1], OFF_CHART)
    marker[at + 1] = 2.0  # above the scale: the stroke crosses the whole chart
    return tuple(np.vstack([rows, marker]).astype(CHART_DTYPE))


def _values_at(t: np.ndarray, rows: np.ndarray, t_now: float) -> np.ndarray:
    """Each row of values at the ascending times t, linearly interpolated at t_now (as
    np.interp does, a row at a time: held at either end, NaN next to a NaN)."""
    j = int(np.searchsorted(t, t_now, side="right"))  # t[j - 1] <= t_now < t[j]
    if j == 0:
        return rows[:, 0].copy()
    if j == len(t):
        return rows[:, -1].copy()
    w = (t_now - t[j - 1]) / (t[j] - t[j - 1])
    left = rows[:, j - 1]
    return left.copy() if w == 0 else left + w * (rows[:, j] - left)


@dataclass
class Plots:
    """The charts of one session (time charts, phase portraits) and what they draw of the runs
    on screen; `show` and `mark` run on different threads, one at a time."""

    handles: list[viser.GuiUplotHandle]
    phases: list[viser.GuiUplotHandle]
    lock: threading.Lock = field(default_factory=threading.Lock)
    result: fc.SimResult | None = None  # the current run, for the phase marker
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))  # the time charts' x
    curves: list[list[np.ndarray]] = field(default_factory=list)  # per time chart
    phase_curves: list[list[tuple[np.ndarray, np.ndarray]]] = field(default_factory=list)
    marked: float | None = None  # the time the marker is at [s]

    def show(self, result: fc.SimResult, kept: Sequence[KeptRun], t_now: float,
             references: bool = False, units: Units = SI) -> None:
        """Draw the current run and the kept runs (with their references, if asked for) in
        `units`, marked at t_now."""
        with self.lock:
            self.result, self.t = result, chart_times(result, kept)
            self.curves = chart_curves(result, kept, self.t, references, units)
            self.phase_curves = [phase_curves(result, kept, c.joint) for c in PHASE_CHARTS]
            for handle, chart, curves in zip(self.handles, CHARTS, self.curves, strict=True):
                title = chart_title(chart, units)
                if handle.title != title:
                    set_unchecked(handle, "title", title)
                _replace(handle, time_series(chart_lines(chart, kept, references)),
                         with_marker(self.t, curves, t_now))
                _fix_ranges(handle, (0.0, float(self.t[-1])), nice_range(curves), marker=True)
            for handle, chart, curves in zip(self.phases, PHASE_CHARTS, self.phase_curves,
                                             strict=True):
                _replace(handle, phase_lines(chart, kept),
                         phase_data(curves, self._now(chart.joint, t_now)))
                _fix_ranges(handle, *(nice_range([c[i] for c in curves]) for i in (0, 1)))
            self.marked = t_now

    def mark(self, t_now: float) -> bool:
        """Move the marker to the playback time t_now (each chart's data sent again), unless it
        is there already; False, doing nothing, while the charts are being drawn anew (`show`):
        the playback clock, which calls this for every tab, never waits for one."""
        if not self.lock.acquire(blocking=False):
            return False
        try:
            if self.result is None or t_now == self.marked:
                return True
            self.marked = t_now
            for handle, curves in zip(self.handles, self.curves, strict=True):
                set_unchecked(handle, "data", with_marker(self.t, curves, t_now))
            for handle, chart, curves in zip(self.phases, PHASE_CHARTS, self.phase_curves,
                                             strict=True):
                set_unchecked(handle, "data", phase_data(curves, self._now(chart.joint, t_now)))
            return True
        finally:
            self.lock.release()

    def _now(self, joint: int, t_now: float) -> tuple[float, float] | None:
        r = self.result
        if r is None or t_now > r.t[-1]:
            return None
        return (math.degrees(np.interp(t_now, r.t, r.theta[:, joint])),
                math.degrees(np.interp(t_now, r.t, r.theta_dot[:, joint])))


def _fix_ranges(handle: viser.GuiUplotHandle, x_range: tuple[float, float],
                y_range: tuple[float, float], marker: bool = False) -> None:
    """Fix a chart's axes to these ranges (and the marker's scale to [0, 1]). The browser's
    chart does not rescale itself when its data change (it keeps the ranges of the data it was
    first drawn with: zeros, or another run's), so every chart gets the ranges of its data;
    new ranges rebuild it in the browser, which nice_range's rounding keeps seldom."""
    scales = {"x": viser.uplot.Scale(time=False, range=x_range),
              "y": viser.uplot.Scale(range=y_range)}
    if marker:
        scales["marker"] = viser.uplot.Scale(auto=False, range=(0.0, 1.0))
    if handle.scales != scales:
        set_unchecked(handle, "scales", scales)


def _replace(handle: viser.GuiUplotHandle, series: list[viser.uplot.Series],
             data: tuple[np.ndarray, ...]) -> None:
    """New series and data (as CHART_DTYPE, sent as they are) for a chart. In between, the
    browser may draw either alone: it copes with more data arrays than series, not fewer, so
    the longer goes first."""
    if list(handle.series) == series:
        set_unchecked(handle, "data", data)
    elif len(series) > len(handle.series):
        set_unchecked(handle, "data", data)
        set_unchecked(handle, "series", tuple(series))
    else:
        set_unchecked(handle, "series", tuple(series))
        set_unchecked(handle, "data", data)


def time_series(lines: list[viser.uplot.Series]) -> list[viser.uplot.Series]:
    """A time chart's uPlot series: t, the lines, the marker."""
    return [viser.uplot.Series(label="t [s]"), *lines,
            viser.uplot.Series(label="now", stroke=MARKER, width=1, scale="marker")]


@dataclass
class ResultsPanel:
    """The results panel (left): the units its numbers are in (and the downloads'), a note
    while they are stale (status_line.py), the metrics, the comparison of the kept runs, the
    charts."""

    units: viser.GuiDropdownHandle  # a Units' label (app/units.py)
    stale: viser.GuiMarkdownHandle
    metrics: viser.GuiMarkdownHandle
    comparison: viser.GuiMarkdownHandle
    plots: Plots

    def shown_units(self) -> Units:
        return next(u for u in UNITS.values() if u.label == self.units.value)

    def show(self, result: fc.SimResult, kept: Sequence[KeptRun], label: str, t_now: float,
             references: bool) -> None:
        """The run on screen (called `label`) and the kept runs, in the units chosen: the
        metrics, the comparison and the charts, marked at t_now (within the tab's update)."""
        units = self.shown_units()
        self.metrics.content = metrics_markdown(result, other_references(result.config), units)
        self.comparison.content = comparison_markdown(label, result, kept, units)
        self.plots.show(result, kept, t_now, references, units)


def add_results_panel(gui: viser.GuiApi,
                      tabs: viser.GuiTabGroupHandle | None = None) -> ResultsPanel:
    """The results panel, docked left, with the control panel docked right: the 3D view fills
    the space between them. Or, given the control panel's `tabs` (a portrait screen, a
    phone's, has no room beside the 3D view for a docked panel), a "Results" tab there."""
    if tabs is not None:
        with tabs.add_tab("Results", viser.Icon.CHART_LINE):
            return _results(gui)
    results = gui.add_panel()
    with results.add_tab("Results", viser.Icon.CHART_LINE):
        panel = _results(gui)
    results.dock_left()
    results.set_width(RESULTS_WIDTH_PX)
    gui.main_panel.dock_right()
    return panel


def _results(gui: viser.GuiApi) -> ResultsPanel:
    units = gui.add_dropdown(
        "Units", [u.label for u in UNITS.values()], initial_value=SI.label,
        hint="Torques and moments in N·m or in the paper's ounce-inches, here, on the charts "
             "and in the downloads (the data's and figures' angles: radians in SI, degrees in "
             "the paper's). On screen angles are in degrees either way.")
    return ResultsPanel(units, gui.add_markdown(""), gui.add_markdown(""),
                        gui.add_markdown(""), add_plots(gui))


def add_plots(gui: viser.GuiApi) -> Plots:
    """Empty charts; `Plots.show` fills them in."""
    handles = []
    for chart in CHARTS:
        series = time_series(chart_lines(chart))
        handles.append(gui.add_uplot(
            data=tuple(np.zeros(2) for _ in series),
            series=tuple(series),
            title=chart_title(chart),
            scales={"x": viser.uplot.Scale(time=False),
                    "marker": viser.uplot.Scale(auto=False, range=(0.0, 1.0))},
            legend=viser.uplot.Legend(live=False),
            aspect=2.0,
        ))
    phases = []
    for phase in PHASE_CHARTS:
        series = phase_lines(phase)
        phases.append(gui.add_uplot(
            data=tuple(np.zeros(2) for _ in series),
            series=tuple(series),
            title=phase.title,
            scales={"x": viser.uplot.Scale(time=False, range=(0.0, 1.0)),
                    "y": viser.uplot.Scale(range=(0.0, 1.0))},
            legend=viser.uplot.Legend(live=False),
            cursor=viser.uplot.Cursor(show=False, drag=viser.uplot.Cursor_Drag(x=False,
                                                                               y=False)),
            aspect=1.6,
        ))
    return Plots(handles, phases)


SWEEP_CHARTS = (  # title, SI unit, (metric column, legend, colour) per line
    ("tf", "s", (("tf_s", "tf", style.TF),)),
    ("residual tip deflection", "m",
     (("residual_tip_deflection_m_1", "link 1", style.SHOULDER),
      ("residual_tip_deflection_m_2", "link 2", style.ELBOW))),
    ("peak torque", "N m", (("peak_torque_nm_1", "u1", style.SHOULDER),
                           ("peak_torque_nm_2", "u2", style.ELBOW))),
)


def sweep_lines(path: str, lines: tuple[tuple[str, str, style.Color], ...],
                peaks: bool) -> list[viser.uplot.Series]:
    """A sweep chart's uPlot series: the swept value, each metric with a dot per run, the
    actuator peaks on the torque chart, the marker."""
    dots = viser.uplot.Series_Points(show=True, size=5)
    series = [viser.uplot.Series(label=path)]
    series += [viser.uplot.Series(label=label, stroke=style.hex_color(color), width=1.5,
                                  points=dots) for _, label, color in lines]
    if peaks:
        flat = viser.uplot.Series_Points(show=False)
        series += [{**_line(f"η̈max {joint + 1}", style.hex_color(color), PEAK, 1),
                    "points": flat} for joint, color in enumerate(style.JOINTS)]
    return [*series, viser.uplot.Series(label="current", stroke=MARKER, width=1,
                                        scale="marker")]


def add_sweep_charts(gui: viser.GuiApi) -> list[viser.GuiUplotHandle]:
    """The Sweep tab's charts, hidden until a sweep has run (`show_sweep`)."""
    handles = []
    for title, si_unit, lines in SWEEP_CHARTS:
        series = sweep_lines("value", lines, peaks=title.startswith("peak"))
        handles.append(gui.add_uplot(
            data=tuple(np.zeros(2) for _ in series), series=tuple(series),
            title=f"{title} [{on_screen(SI, si_unit)[0]}]",
            scales={"x": viser.uplot.Scale(time=False),
                    "marker": viser.uplot.Scale(auto=False, range=(0.0, 1.0))},
            legend=viser.uplot.Legend(live=False), aspect=2.2, visible=False))
    return handles


def show_sweep(handles: list[viser.GuiUplotHandle], result: fc.SweepResult,
               current: float, units: Units = SI) -> None:
    """tf, the residual tip deflections and the peak torques (in `units`) of a one-value sweep
    against that value (its runs that failed left out), the current value marked."""
    (path,) = result.paths
    ok = result.status == "ok"
    x = result.column(path).astype(float)[ok]
    order = np.argsort(x, kind="stable")
    columns = result.columns()
    peaks = result.config.maneuver.eta_ddot_max
    for handle, (title, si_unit, lines) in zip(handles, SWEEP_CHARTS, strict=True):
        is_peak = title.startswith("peak")
        unit, scale = on_screen(units, si_unit)
        curves = [scale * columns[name].astype(float)[ok][order] for name, _, _ in lines]
        if is_peak:
            curves += [np.full(len(x), scale * limit) for limit in peaks]
        series = sweep_lines(path, lines, is_peak)
        data = (with_marker(x[order], curves, current) if len(x) else
                tuple(np.zeros(0) for _ in series))
        _replace(handle, series, data)
        if len(x):
            _fix_ranges(handle, nice_range([x]), nice_range(curves), marker=True)
        handle.title = f"{title} [{unit}] against {path}"
        handle.visible = True
