"""The report page's charts as inline SVG: the Results panel's time charts and phase portraits
(app/chart_data.py) of a run and its kept runs, each with its legend; a time chart also holds
its curves as JSON, from which the page's script shows the values under the pointer. And the
arm seen from above at a few instants, which the page prints in place of the 3D player. A
sweep's trade-off figure (app/sweep_figure.py) is drawn with the same frames, axes and lines.

Every text is escaped here (labels are the user's); numbers are written by this module.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from html import escape

import numpy as np

import flexarm_core as fc
from flexarm_core.model import beam_points

from . import style
from .chart_data import (
    CHARTS,
    PHASE_CHARTS,
    LineStyle,
    chart_curves,
    chart_styles,
    chart_times,
    chart_title,
    nice_range,
    phase_curves,
    phase_styles,
)
from .runs import KeptRun
from .units import SI, Units

WIDTH, HEIGHT = 640.0, 260.0  # a chart's SVG view box
LEFT, RIGHT, TOP, BOTTOM = 58.0, 12.0, 10.0, 30.0  # its margins around the plot area
TICKS = 6  # tick labels per axis, about
STROBE_POINTS = 24  # points along each beam of the arm seen from above
STROBE_INSTANTS = 6  # the arm drawn at this many times from 0 to tf, and at the end


def tick_values(lo: float, hi: float, count: int = TICKS) -> list[float]:
    """Round values from lo to hi, about `count` of them, a step of 1, 2 or 5 times a power
    of ten apart."""
    raw = (hi - lo) / max(count - 1, 1)
    power = 10.0 ** math.floor(math.log10(raw))
    step = next(m * power for m in (1, 2, 5, 10) if m * power >= raw)
    first = math.ceil(lo / step - 1e-9)
    return [(first + i) * step for i in range(int((hi - lo) / step + 1e-9) + 1)
            if lo - 1e-9 * step <= (first + i) * step <= hi + 1e-9 * step]


def tick_text(value: float, step: float) -> str:
    """A tick's label, with as many decimals as its step needs ("0.25", "1e-05")."""
    if value != 0 and (abs(value) >= 1e5 or abs(value) < 1e-3):
        return f"{value:.2g}"
    decimals = max(0, -math.floor(math.log10(step) + 1e-9))
    return f"{value:.{decimals}f}"


class Frame:
    """A chart's plot area and its data ranges: maps data to view-box coordinates."""

    def __init__(self, x_range: tuple[float, float], y_range: tuple[float, float],
                 right: float = RIGHT) -> None:
        self.x_range, self.y_range = x_range, y_range
        self.box = (LEFT, TOP, WIDTH - right, HEIGHT - BOTTOM)  # (its right margin: `right`)

    def x(self, values: np.ndarray) -> np.ndarray:
        lo, hi = self.x_range
        return self.box[0] + (values - lo) / (hi - lo) * (self.box[2] - self.box[0])

    def y(self, values: np.ndarray) -> np.ndarray:
        lo, hi = self.y_range
        return self.box[3] - (values - lo) / (hi - lo) * (self.box[3] - self.box[1])


Ticks = Sequence[tuple[float, str]]  # an axis's ticks: (value, label) pairs


def round_ticks(lo: float, hi: float) -> list[tuple[float, str]]:
    """Ticks at round values from lo to hi (tick_values), labelled with tick_text."""
    ticks = tick_values(lo, hi)
    step = ticks[1] - ticks[0] if len(ticks) > 1 else hi - lo
    return [(value, tick_text(value, step)) for value in ticks]


def axes_svg(frame: Frame, x_label: str, x_ticks: Ticks | None = None,
             y_ticks: Ticks | None = None) -> str:
    """The grid, the tick labels and the x axis's name; ticks at round values unless given."""
    x0, y0, x1, y1 = frame.box
    parts = [f'<rect class="plot" x="{x0}" y="{y0}" width="{x1 - x0}" height="{y1 - y0}"/>']
    for axis, (lo, hi), given in (("x", frame.x_range, x_ticks), ("y", frame.y_range, y_ticks)):
        for value, label in round_ticks(lo, hi) if given is None else given:
            text = escape(label)
            if axis == "x":
                at = float(frame.x(np.array(value)))
                parts.append(f'<line class="grid" x1="{at:.1f}" y1="{y0}" x2="{at:.1f}" '
                             f'y2="{y1}"/><text x="{at:.1f}" y="{y1 + 13}" '
                             f'text-anchor="middle">{text}</text>')
            else:
                at = float(frame.y(np.array(value)))
                parts.append(f'<line class="grid" x1="{x0}" y1="{at:.1f}" x2="{x1}" '
                             f'y2="{at:.1f}"/><text x="{x0 - 4}" y="{at + 3.5:.1f}" '
                             f'text-anchor="end">{text}</text>')
    parts.append(f'<text x="{(x0 + x1) / 2}" y="{HEIGHT - 3}" text-anchor="middle">'
                 f"{escape(x_label)}</text>")
    return "".join(parts)


def polylines(frame: Frame, x: np.ndarray, y: np.ndarray, line: LineStyle) -> str:
    """A curve as SVG polylines, broken where it is NaN (a run past its end), clipped to the
    plot area."""
    px, py = frame.x(x), frame.y(y)
    finite = np.isfinite(px) & np.isfinite(py)
    dash = "" if line.dash is None else f' stroke-dasharray="{" ".join(map(str, line.dash))}"'
    parts = []
    edges = np.flatnonzero(np.diff(np.r_[False, finite, False].astype(int)))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        points = " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(px[start:stop], py[start:stop],
                                                            strict=True))
        parts.append(f'<polyline points="{points}" stroke="{line.color}" '
                     f'stroke-width="{line.width}"{dash}/>')
    return "".join(parts)


def legend(lines: Sequence[LineStyle]) -> str:
    """The lines' names, each after a short stroke drawn as its line is."""
    items = []
    for line in lines:
        dash = ("" if line.dash is None else
                f' stroke-dasharray="{" ".join(map(str, line.dash))}"')
        items.append(f'<li><svg width="22" height="8" aria-hidden="true"><line x1="0" y1="4" '
                     f'x2="22" y2="4" stroke="{line.color}" stroke-width="{max(line.width, 1.5)}"'
                     f"{dash}/></svg>{escape(line.label)}</li>")
    return f'<ul class="legend">{"".join(items)}</ul>'


def _figure(title: str, frame: Frame, body: str, lines: Sequence[LineStyle], x_label: str,
            data: dict | None = None) -> str:
    x0, y0, _, y1 = frame.box
    hover = ""
    if data is not None:  # the pointer's time, moved by the page's script
        hover = (f'<line class="cursor" x1="{x0}" y1="{y0}" x2="{x0}" y2="{y1}" '
                 f'visibility="hidden"/>')
    svg = (f'<svg viewBox="0 0 {WIDTH:g} {HEIGHT:g}" role="img" aria-label="{escape(title)}">'
           f'{axes_svg(frame, x_label)}<g class="lines">{body}</g>{hover}</svg>')
    script = ""
    if data is not None:  # "<" written as \u003c: no text can end the script element
        script = ('<script type="application/json" class="chart-data">'
                  + json.dumps(data, ensure_ascii=False).replace("<", "\\u003c") + "</script>"
                  '<div class="readout" aria-live="polite"></div>')
    return (f'<figure class="chart"><figcaption>{escape(title)}</figcaption>{svg}{script}'
            f"{legend(lines)}</figure>")


def _rounded(values: np.ndarray) -> list[float | None]:
    """Values for the page's JSON: 5 significant digits, None for NaN."""
    return [None if not math.isfinite(v) else float(f"{v:.5g}") for v in values.tolist()]


def time_chart(title: str, t: np.ndarray, curves: Sequence[np.ndarray],
               lines: Sequence[LineStyle]) -> str:
    """One time chart: the curves against t, and their values as JSON for the pointer."""
    frame = Frame((0.0, float(t[-1])), nice_range(list(curves)))
    body = "".join(polylines(frame, t, y, line) for y, line in zip(curves, lines, strict=True))
    data = {"x": _rounded(t), "box": frame.box, "range": frame.x_range,
            "labels": [line.label for line in lines], "y": [_rounded(y) for y in curves]}
    return _figure(title, frame, body, lines, "t [s]", data)


def phase_chart(title: str, curves: Sequence[tuple[np.ndarray, np.ndarray]],
                lines: Sequence[LineStyle], x_label: str) -> str:
    """One phase portrait: each curve's rate against its angle."""
    frame = Frame(nice_range([x for x, _ in curves]), nice_range([y for _, y in curves]))
    body = "".join(polylines(frame, x, y, line)
                   for (x, y), line in zip(curves, lines, strict=True))
    return _figure(title, frame, body, lines, x_label)


def charts_html(result: fc.SimResult, kept: Sequence[KeptRun], units: Units = SI) -> str:
    """Every chart of the Results panel, for the run and its kept runs, in `units`."""
    t = chart_times(result, kept)
    figures = [time_chart(chart_title(chart, units), t, curves, chart_styles(chart, kept))
               for chart, curves in zip(CHARTS, chart_curves(result, kept, t, units=units),
                                        strict=True)]
    figures += [phase_chart(chart.title, phase_curves(result, kept, chart.joint),
                            phase_styles(chart, kept), f"θ{chart.joint + 1} [deg]")
                for chart in PHASE_CHARTS]
    return "".join(figures)


def arm_from_above(result: fc.SimResult, magnification: float) -> str:
    """The run's arm seen from above at STROBE_INSTANTS times from 0 to tf and at the end of
    the run (the later the darker), deflections magnified, and the rigid reference at the
    end (grey, dashed)."""
    tf = result.metrics.tf_s
    times = [*np.linspace(0.0, tf, STROBE_INSTANTS), float(result.t[-1])]
    index = [min(int(np.searchsorted(result.t, t)), len(result.t) - 1) for t in times]
    q = result.q[index].copy()
    q[:, 2:] *= magnification
    link1, link2 = beam_points(result.model, q, STROBE_POINTS)  # (instants, P, 2) each
    ghost = np.zeros_like(q[-1:])
    ghost[0, :2] = result.theta_ref[index[-1]]
    ghost1, ghost2 = beam_points(result.model, ghost, 2)
    start = np.zeros((len(times), 1, 2))
    arms = [np.concatenate([start, link1], axis=1), np.concatenate([link1[:, -1:], link2], 1)]
    reach = result.config.arm.link1.length + result.config.arm.link2.length
    points = np.concatenate([a.reshape(-1, 2) for a in arms] + [np.zeros((1, 2))])
    lo = points.min(axis=0) - 0.08 * reach
    hi = points.max(axis=0) + 0.08 * reach
    scale = 360.0 / max(hi - lo)
    size = (hi - lo) * scale

    def path(xy: np.ndarray) -> str:
        return " ".join(f"{(x - lo[0]) * scale:.1f},{(hi[1] - y) * scale:.1f}" for x, y in xy)

    parts = []
    for i in range(len(times)):
        opacity = 0.25 + 0.75 * i / (len(times) - 1)
        for arm, color in zip(arms, style.JOINTS, strict=True):
            parts.append(f'<polyline points="{path(arm[i])}" stroke="{style.hex_color(color)}" '
                         f'stroke-width="2.5" opacity="{opacity:.2f}"/>')
    rigid = np.vstack([np.zeros(2), ghost1[0, -1], ghost2[0, -1]])
    parts.append(f'<polyline points="{path(rigid)}" stroke="{style.hex_color(style.GHOST)}" '
                 'stroke-width="1.5" stroke-dasharray="4 3"/>')
    caption = (f"The arm from above at t = {', '.join(f'{t:.2f}' for t in times)} s (the "
               f"later the darker), deflections ×{magnification:g}; grey dashed: the rigid "
               "reference at the end.")
    return (f'<figure class="arm-from-above"><svg viewBox="0 0 {size[0]:.0f} {size[1]:.0f}" '
            f'role="img" aria-label="the arm from above"><g class="lines">{"".join(parts)}</g>'
            f"</svg><figcaption>{escape(caption)}</figcaption></figure>")
