"""What the charts of a run draw, without any drawing library: the charts of the explorer's
Results panel (CHARTS, the phase portraits PHASE_CHARTS), each line's label, colour and dash,
and the curves of a run and of the runs kept beside it. The explorer draws them with uPlot
(app/explorer/charts.py), the report page as SVG (app/report_charts.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

import flexarm_core as fc
from flexarm_core.result import SERIES_INFO

from . import style
from .runs import KeptRun
from .units import SI, Units, on_screen

PLOT_POINTS = 400  # samples per time chart curve
PHASE_POINTS = 200  # points per phase portrait curve

REF, PEAK, COMMANDED = (6.0, 4.0), (2.0, 3.0), (1.0, 2.0)  # dash patterns: references,
# actuator peaks, and the torques a controller commands (beyond a motor's limit, say)
KEPT_SECOND = (4.0, 2.0)  # ... and a kept run's second series (its elbow, its link 2)
KEPT_SECOND_REF = (6.0, 2.0, 1.0, 2.0)  # ... and the reference of its second series

# What a kept run's series is called in a legend, after the run's label: the symbol alone (the
# current run's entries name each in full), so eight kept runs keep a legend short.
KEPT_LABELS = {"theta1": "θ1", "theta2": "θ2", "u1": "u1", "u2": "u2", "root_moment": "R",
               "liapunov": "U", "tip_deflection1": "tip 1", "tip_deflection2": "tip 2",
               "theta1_ref": "θ1 ref", "theta2_ref": "θ2 ref", "u1_ref": "u1 ref",
               "u2_ref": "u2 ref", "root_moment_ref": "R ref"}

# A real-arm series -> its ideal counterpart, which it equals when series() leaves it out.
IDEAL = {"u1_cmd": "u1", "u2_cmd": "u2"}


@dataclass(frozen=True)
class Chart:
    """One chart: result series by name (SimResult.series), all in one SI unit, shown in the
    screen's units (units.on_screen)."""

    title: str  # without its unit (`chart_title`)
    series: tuple[str, ...]
    unit: str  # the series' SI unit, as SERIES_INFO names it
    peaks: bool = False  # also the actuator peaks ±eta_ddot_max (torque charts)
    kept: tuple[str, ...] = ()  # what it draws of each kept run: its main measured series
    kept_references: tuple[str, ...] = ()  # and, if asked, the references of those


CHARTS = (
    Chart("Joint angles", ("theta1", "theta2", "theta1_ref", "theta2_ref"), "rad",
          kept=("theta1", "theta2"), kept_references=("theta1_ref", "theta2_ref")),
    Chart("Torques", ("u1", "u2", "u1_ref", "u2_ref", "u1_cmd", "u2_cmd"), "N m", peaks=True,
          kept=("u1", "u2"), kept_references=("u1_ref", "u2_ref")),
    Chart("Root moment", ("root_moment", "root_moment_ref", "root_moment_true"), "N m",
          kept=("root_moment",), kept_references=("root_moment_ref",)),
    Chart("Liapunov function U", ("liapunov",), "J", kept=("liapunov",)),
    Chart("Tip deflections", ("tip_deflection1", "tip_deflection2"), "m",
          kept=("tip_deflection1", "tip_deflection2")),
)


def chart_title(chart: Chart, units: Units = SI) -> str:
    """A chart's title with its unit: "Torques [N·m]"."""
    return f"{chart.title} [{on_screen(units, chart.unit)[0]}]"


@dataclass(frozen=True)
class PhaseChart:
    """A phase portrait: a joint's rate against its angle, with the reference's."""

    title: str
    joint: int  # 0: shoulder, 1: elbow (its encoder angle)


PHASE_CHARTS = (
    PhaseChart("Shoulder phase portrait: θ1' [deg/s] against θ1 [deg]", 0),
    PhaseChart("Elbow phase portrait: θ2' [deg/s] against θ2 [deg]", 1),
)


@dataclass(frozen=True)
class LineStyle:
    """How one line of a chart is drawn and named."""

    label: str
    color: str  # "#rrggbb"
    dash: tuple[float, ...] | None = None  # on, off lengths [px]; None: solid
    width: float = 1.5  # [px]


def _kept_style(run: KeptRun, name: str, first: bool, reference: bool = False) -> LineStyle:
    """A kept run's series: its label in the legend, in the run's colour; the second of a
    chart's pair (the elbow's, link 2's) dashed, as the run's joints are told apart by their
    line, its runs by their colour. A reference: thinner, in a paler shade, dashed (the
    second's dash-dotted)."""
    label = f"{run.label}: {KEPT_LABELS[name]}"
    if reference:
        return LineStyle(label, style.hex_color(style.paler(run.color, 0.35)),
                         REF if first else KEPT_SECOND_REF, 1)
    return LineStyle(label, style.hex_color(run.color), None if first else KEPT_SECOND)


def kept_series(chart: Chart, references: bool) -> tuple[str, ...]:
    """What a chart draws of each kept run: its measured series, then their references if
    asked for."""
    return chart.kept + (chart.kept_references if references else ())


def chart_styles(chart: Chart, kept: Sequence[KeptRun] = (),
                 references: bool = False) -> list[LineStyle]:
    """The lines of a chart: each result series in its joint's colour (references dashed and
    thinner), then the actuator peaks, then each kept run's series (kept_series)."""
    lines = []
    for name in chart.series:
        info = SERIES_INFO[name]
        color = style.hex_color(style.series_color(name, info.joint))
        dash = REF if info.reference else COMMANDED if name in IDEAL else None
        lines.append(LineStyle(info.label, color, dash, 1 if dash else 1.5))
    if chart.peaks:
        for joint, color in enumerate(map(style.hex_color, style.JOINTS)):
            lines += [LineStyle(f"+η̈max {joint + 1}", color, PEAK, 1),
                      LineStyle(f"−η̈max {joint + 1}", color, PEAK, 1)]
    for run in kept:
        lines += [_kept_style(run, name, i == 0) for i, name in enumerate(chart.kept)]
        if references:
            lines += [_kept_style(run, name, i == 0, reference=True)
                      for i, name in enumerate(chart.kept_references)]
    return lines


def chart_curves(r: fc.SimResult, kept: Sequence[KeptRun] = (), t: np.ndarray | None = None,
                 references: bool = False, units: Units = SI) -> list[list[np.ndarray]]:
    """The y arrays of each chart in CHARTS (in chart_styles' order, with the kept runs'
    references if asked for) at times t (default: the result's own), in the screen's `units`;
    a run is NaN past its end."""
    t = r.t if t is None else t
    series = r.series()
    names = [name for chart in CHARTS for name in chart.series]  # (each in one chart only)
    own = dict(zip(names, _at(t, r.t, [series[IDEAL.get(name, name) if name not in series
                                              else name].values for name in names]),
                   strict=True))
    kept_names = [name for chart in CHARTS for name in kept_series(chart, references)]
    kept_curves = []
    for run in kept:
        run_series = run.result.series()
        kept_curves.append(dict(zip(kept_names, _at(
            t, run.result.t, [run_series[name].values for name in kept_names]), strict=True)))
    charts = []
    for chart in CHARTS:
        scale = on_screen(units, chart.unit)[1]
        curves = [scale * own[name] for name in chart.series]
        if chart.peaks:
            for limit in r.config.maneuver.eta_ddot_max:
                curves += [np.full_like(t, scale * limit), np.full_like(t, -scale * limit)]
        for run_curves in kept_curves:
            curves += [scale * run_curves[name] for name in kept_series(chart, references)]
        charts.append(curves)
    return charts


def _at(t: np.ndarray, times: np.ndarray, values: Sequence[np.ndarray]) -> np.ndarray:
    """Each of the arrays `values` sampled at the ascending `times`, linearly interpolated at t
    (held before the first sample, NaN after the last): (len(values), len(t)), all from one
    gather of the stacked arrays."""
    rows = np.array(values, dtype=float).reshape(len(values), len(times))
    if t is times:
        return rows
    if len(times) == 1:
        return np.where(t <= times[0], rows, np.nan)
    j = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    w = np.clip((t - times[j]) / (times[j + 1] - times[j]), 0.0, 1.0)
    left = rows[:, j]
    resampled = left + w * (rows[:, j + 1] - left)
    resampled[:, t > times[-1]] = np.nan
    return resampled


def chart_times(result: fc.SimResult, kept: Sequence[KeptRun]) -> np.ndarray:
    """The time charts' shared x: PLOT_POINTS times over the longest of the runs."""
    end = max(float(r.t[-1]) for r in (result, *(k.result for k in kept)))
    return np.linspace(0.0, end, PLOT_POINTS)


def phase_styles(chart: PhaseChart, kept: Sequence[KeptRun] = ()) -> list[LineStyle]:
    """The curves of a phase portrait (in phase_curves' order): the current run in its
    joint's colour, its reference (dashed, paler), each kept run in its own."""
    joint = chart.joint + 1
    color = style.JOINTS[chart.joint]
    return [LineStyle(f"θ{joint}'", style.hex_color(color)),
            LineStyle(f"θ{joint}' ref", style.hex_color(style.paler(color)), REF, 1),
            *(LineStyle(f"{run.label}: θ{joint}'", style.hex_color(run.color)) for run in kept)]


def phase_curves(r: fc.SimResult, kept: Sequence[KeptRun],
                 joint: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(θ, θ') [deg, deg/s] of the run, its reference and each kept run, PHASE_POINTS each."""
    def sampled(run: fc.SimResult) -> np.ndarray:
        return np.unique(np.linspace(0, len(run.t) - 1, PHASE_POINTS).round().astype(int))

    keep = sampled(r)
    curves = [(r.theta[keep, joint], r.theta_dot[keep, joint]),
              (r.theta_ref[keep, joint], r.theta_ref_dot[keep, joint])]
    for run in (k.result for k in kept):
        index = sampled(run)
        curves.append((run.theta[index, joint], run.theta_dot[index, joint]))
    return [(np.degrees(x), np.degrees(y)) for x, y in curves]


def nice_range(values: Sequence[np.ndarray]) -> tuple[float, float]:
    """A fixed axis range holding every finite value with a margin, rounded outwards to a
    round step (so that a small change of the runs seldom changes it)."""
    finite = np.concatenate([v[np.isfinite(v)] for v in values])
    lo, hi = (float(finite.min()), float(finite.max())) if len(finite) else (0.0, 1.0)
    span = max(hi - lo, 1e-9 * max(abs(lo), abs(hi)), 1e-12)
    step = 10.0 ** math.floor(math.log10(span)) / 2
    return (math.floor((lo - 0.05 * span) / step) * step,
            math.ceil((hi + 0.05 * span) / step) * step)
