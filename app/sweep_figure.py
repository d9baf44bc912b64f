"""A sweep's trade-off figure (tradeoffs.svg), drawn as SVG with the report page's charts
(app/report_charts.py): one varied value, tf, the residual tip deflections (log scale) and the
peak torques against it; two, heat maps of tf, the payload's residual deflection and both peak
torques. It takes milliseconds, where a plotting library's import and drawing took longer
than a short sweep's runs. A failed run is a gap in a line, a grey cell in a map.

Every text is escaped here (the configuration's name is the user's).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from html import escape
from typing import Any

import numpy as np

import flexarm_core as fc
from flexarm_core.sweeps import OK

from . import style
from .chart_data import LineStyle, nice_range
from .report_charts import (
    HEIGHT,
    WIDTH,
    Frame,
    Ticks,
    axes_svg,
    polylines,
    round_ticks,
    tick_values,
)

TITLE_H, PANEL_TITLE_H = 30.0, 22.0  # the figure's title and each panel's, above the panels
SCALE = 0.69  # on screen, one view-box unit is this many pixels (a 3-panel figure: 1325 px)
COLOR_BAR = 74.0  # a map's right margin: its colour bar and the bar's labels
NO_RUN = "#ced4da"  # a map's cell whose run failed
# matplotlib's viridis at ten even steps, interpolated between them (a map's colour scale)
VIRIDIS = np.array([[68, 1, 84], [72, 40, 120], [62, 73, 137], [49, 104, 142], [38, 130, 142],
                    [31, 158, 137], [53, 183, 121], [110, 206, 88], [181, 222, 43],
                    [253, 231, 37]], dtype=float)
STYLE = ("text { font-family: system-ui, sans-serif; font-size: 10.5px; fill: #495057; } "
         ".title { font-size: 15px; fill: #212529; } .panel { font-size: 12.5px; "
         "fill: #212529; } .plot { fill: none; stroke: #adb5bd; } .grid { stroke: #e9ecef; } "
         ".lines polyline { fill: none; stroke-linejoin: round; }")
JOINT_COLORS = tuple(style.hex_color(c) for c in style.JOINTS)
TF_COLOR = "#333333"
MAPS = (("tf_s", "tf [s]"), ("residual_tip_deflection_m_2", "residual tip 2 [m]"),
        ("peak_torque_nm_1", "peak u1 [N m]"), ("peak_torque_nm_2", "peak u2 [N m]"))


def viridis(fraction: np.ndarray) -> list[str]:
    """"#rrggbb" of each fraction in [0, 1] on the viridis scale (NaN: NO_RUN)."""
    f = np.asarray(fraction, dtype=float).ravel()
    stops = np.linspace(0.0, 1.0, len(VIRIDIS))
    at = np.clip(np.nan_to_num(f), 0.0, 1.0)
    rgb = np.rint([np.interp(at, stops, channel) for channel in VIRIDIS.T]).astype(int).T
    return [NO_RUN if not math.isfinite(v) else "#{:02x}{:02x}{:02x}".format(*c)
            for v, c in zip(f.tolist(), rgb.tolist(), strict=True)]


def axis_positions(axis: tuple[Any, ...]) -> tuple[np.ndarray, Ticks | None]:
    """Numeric values where they are (round ticks); choices at 0, 1, ... with their names."""
    if all(isinstance(v, int | float) for v in axis):
        return np.array(axis, dtype=float), None
    return np.arange(len(axis), dtype=float), [(float(i), str(v)) for i, v in enumerate(axis)]


def value_range(*values: np.ndarray) -> tuple[float, float]:
    """An axis range around the values (nice_range; all one value: a tenth of it either side,
    or a half if it is 0)."""
    finite = np.concatenate([v[np.isfinite(v)] for v in values])
    if len(finite) and finite.min() == finite.max():
        half = 0.1 * abs(float(finite[0])) or 0.5
        return nice_range([float(finite[0]) + np.array([-half, half])])
    return nice_range(list(values))


def log_ticks(lo: float, hi: float) -> list[tuple[float, str]]:
    """Ticks of a log10 axis from lo to hi (its values are decades): at each whole decade
    ("1e-05") if it spans two or more, else at round values between (1.2e-04, 1.4e-04, ...)."""
    decades = range(math.ceil(lo - 1e-9), math.floor(hi + 1e-9) + 1)
    if len(decades) >= 2:
        return [(float(k), f"1e{k:+03d}".replace("+", "")) for k in decades]
    return [(math.log10(v), f"{v:.2g}") for v in tick_values(10**lo, 10**hi, 8) if v > 0]


def panel(index: int, title: str, body: str) -> str:
    """A panel of the figure: its title above its chart, the index-th from the left."""
    return (f'<g transform="translate({index * WIDTH:g} {TITLE_H:g})"><text class="panel" '
            f'x="{WIDTH / 2:g}" y="15" text-anchor="middle">{escape(title)}</text>'
            f'<g transform="translate(0 {PANEL_TITLE_H:g})">{body}</g></g>')


def legend_svg(frame: Frame, lines: Sequence[LineStyle]) -> str:
    """The lines' names in the plot area's top right corner, each after a short stroke."""
    x1, y0 = frame.box[2], frame.box[1]
    parts = [f'<rect x="{x1 - 118:g}" y="{y0 + 2:g}" width="114" height="{14 * len(lines) + 4:g}" '
             'fill="white" fill-opacity="0.85"/>'] if lines else []
    for i, line in enumerate(lines):
        y = y0 + 12 + 14 * i
        dash = "" if line.dash is None else f' stroke-dasharray="{" ".join(map(str, line.dash))}"'
        parts.append(f'<line x1="{x1 - 112:g}" y1="{y - 3.5:g}" x2="{x1 - 92:g}" '
                     f'y2="{y - 3.5:g}" stroke="{line.color}" stroke-width="2"{dash}/>'
                     f'<text x="{x1 - 88:g}" y="{y:g}">{escape(line.label)}</text>')
    return "".join(parts)


def line_panel(x: np.ndarray, x_ticks: Ticks | None, x_label: str,
               curves: Sequence[np.ndarray], lines: Sequence[LineStyle],
               limits: Sequence[tuple[float, LineStyle]] = (), log: bool = False) -> str:
    """Curves against x (in the order of x, whatever the order the values were given in), a dot
    at each run, and horizontal lines at `limits`; log: on a log scale (values <= 0 left out)."""
    order = np.argsort(x, kind="stable")
    x, curves = x[order], [y[order] for y in curves]
    if log:
        curves = [np.where(y > 0, np.log10(np.where(y > 0, y, 1.0)), np.nan) for y in curves]
    y_range = value_range(*curves, np.array([value for value, _ in limits]))
    frame = Frame(value_range(x), y_range)
    y_ticks = log_ticks(*y_range) if log else None
    body = []
    for value, line in limits:
        body.append(polylines(frame, np.array(frame.x_range), np.array([value, value]), line))
    for y, line in zip(curves, lines, strict=True):
        body.append(polylines(frame, x, y, line))
        ok = np.isfinite(y)
        body += [f'<circle cx="{a:.1f}" cy="{b:.1f}" r="3.2" fill="{line.color}"/>'
                 for a, b in zip(frame.x(x[ok]), frame.y(y[ok]), strict=True)]
    shown = [*lines, *(line for _, line in limits)] if len(lines) > 1 or limits else []
    return (axes_svg(frame, x_label, x_ticks, y_ticks) + f'<g class="lines">{"".join(body)}</g>'
            + legend_svg(frame, shown))


def line_panels(result: fc.SweepResult) -> list[tuple[str, str]]:
    """One varied value: (title, chart) of tf, the residual tip deflections and the peaks."""
    (path,), (axis,) = result.paths, result.axes
    x, ticks = axis_positions(axis)
    joints = [LineStyle(f"joint {j}", color, width=2.0) for j, color in enumerate(JOINT_COLORS, 1)]
    links = [LineStyle(f"link {j}", color, width=2.0) for j, color in enumerate(JOINT_COLORS, 1)]
    limits = [(float(limit), LineStyle(f"η̈max {j}", color, dash=(6.0, 4.0), width=1.0))
              for j, (limit, color) in enumerate(zip(result.config.maneuver.eta_ddot_max,
                                                     JOINT_COLORS, strict=True), start=1)]
    column = result.column
    return [
        ("tf [s]", line_panel(x, ticks, path, [column("tf_s")],
                              [LineStyle("tf", TF_COLOR, width=2.0)])),
        ("residual tip deflection [m]", line_panel(
            x, ticks, path, [column(f"residual_tip_deflection_m_{j}") for j in (1, 2)], links,
            log=True)),
        ("peak torque [N m]", line_panel(
            x, ticks, path, [column(f"peak_torque_nm_{j}") for j in (1, 2)], joints, limits)),
    ]


def edges(centres: np.ndarray) -> np.ndarray:
    """The cells' edges around centres (ascending or not): halfway between neighbours, the
    ends as far out as their neighbours' halfway (one value: half a unit either side)."""
    if len(centres) == 1:
        return np.array([centres[0] - 0.5, centres[0] + 0.5])
    middle = (centres[:-1] + centres[1:]) / 2
    return np.concatenate([[2 * centres[0] - middle[0]], middle, [2 * centres[-1] - middle[-1]]])


def map_panel(values: np.ndarray, x: np.ndarray, x_ticks: Ticks | None, x_label: str,
              y: np.ndarray, y_ticks: Ticks | None) -> str:
    """values (len(y), len(x)) as coloured cells on the viridis scale, with its colour bar;
    the y axis's name is under the panel's title."""
    x_edges, y_edges = edges(x), edges(y)
    frame = Frame((float(x_edges.min()), float(x_edges.max())),
                  (float(y_edges.min()), float(y_edges.max())), right=COLOR_BAR)
    finite = values[np.isfinite(values)]
    lo, hi = (float(finite.min()), float(finite.max())) if len(finite) else (0.0, 1.0)
    span = hi - lo if hi > lo else 1.0
    colors = viridis((values - lo) / span)
    px, py = frame.x(x_edges).tolist(), frame.y(y_edges).tolist()  # every cell's edges, once
    cells = []
    for k, color in enumerate(colors):
        i, j = divmod(k, len(x))
        (ax, bx), (ay, by) = px[j:j + 2], py[i:i + 2]
        cells.append(f'<rect x="{min(ax, bx):.1f}" y="{min(ay, by):.1f}" '
                     f'width="{abs(bx - ax):.1f}" height="{abs(by - ay):.1f}" fill="{color}"/>')
    _, y0, x1, y1 = frame.box
    bar = [f'<rect x="{x1 + 12:g}" y="{y1 - (y1 - y0) * (s + 1) / 32:.2f}" width="12" '
           f'height="{(y1 - y0) / 32 + 0.3:.2f}" fill="{color}"/>'
           for s, color in enumerate(viridis(np.linspace(0.0, 1.0, 32)))]
    for value, label in round_ticks(lo, hi) if hi > lo else [(lo, f"{lo:.4g}")]:
        at = y1 - (value - lo) / span * (y1 - y0)
        bar.append(f'<text x="{x1 + 28:g}" y="{at + 3.5:.1f}">{escape(label)}</text>')
    return (axes_svg(frame, x_label, x_ticks, y_ticks) + f'<g class="cells">{"".join(cells)}</g>'
            + "".join(bar))


def map_panels(result: fc.SweepResult) -> list[tuple[str, str]]:
    """Two varied values: (title, chart) of each map of MAPS."""
    (path_y, path_x), (axis_y, axis_x) = result.paths, result.axes
    x, x_ticks = axis_positions(axis_x)
    y, y_ticks = axis_positions(axis_y)
    return [(f"{title} (rows: {path_y})", map_panel(result.grid(name), x, x_ticks, path_x, y,
                                                    y_ticks))
            for name, title in MAPS]


def tradeoff_svg(result: fc.SweepResult) -> str | None:
    """The trade-off figure of a sweep of one or two values as an SVG document (None for
    more values, or if no run succeeded)."""
    if len(result.paths) > 2 or (result.status != OK).all():
        return None
    panels = (line_panels if len(result.paths) == 1 else map_panels)(result)
    width, height = len(panels) * WIDTH, TITLE_H + PANEL_TITLE_H + HEIGHT
    done = int((result.status == OK).sum())
    title = (f"{result.config.name}: sweep of {', '.join(result.paths)} ({done} of "
             f"{len(result.status)} runs)")
    body = "".join(panel(i, name, chart) for i, (name, chart) in enumerate(panels))
    return (f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {width:g} {height:g}" '
            f'width="{width * SCALE:.0f}" height="{height * SCALE:.0f}" role="img" '
            f'aria-label="{escape(title)}"><style>{STYLE}</style>'
            f'<rect width="100%" height="100%" fill="white"/><text class="title" '
            f'x="{width / 2:g}" y="21" text-anchor="middle">{escape(title)}</text>{body}</svg>\n')
