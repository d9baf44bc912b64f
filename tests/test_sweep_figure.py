"""The trade-off figure of a sweep (app/sweep_figure.py), read back as the SVG it is: where its
dots and cells are says what was swept, as a reader of the figure would see it."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import flexarm_core as fc
from app.sweep_figure import NO_RUN, VIRIDIS, log_ticks, tradeoff_svg

PAPER = fc.load_preset("paper")
SVG = "{http://www.w3.org/2000/svg}"


def swept(vary: dict, config: fc.Config = PAPER) -> fc.SweepResult:
    with ThreadPoolExecutor(max_workers=2) as executor:
        return fc.sweep(config, vary, executor)


def panels(svg: str) -> dict[str, ET.Element]:
    """Each panel of the figure by its title."""
    root = ET.fromstring(svg)
    return {group.find(f"{SVG}text").text: group for group in root.findall(f"{SVG}g")}


def texts(element: ET.Element) -> list[str]:
    return [t.text for t in element.iter(f"{SVG}text")]


def test_a_one_value_sweep_draws_each_measure_against_it() -> None:
    result = swept({"maneuver.delta": [0.0, 0.1, 0.2, 0.3]})
    svg = tradeoff_svg(result)
    assert svg is not None
    found = panels(svg)
    assert list(found) == ["tf [s]", "residual tip deflection [m]", "peak torque [N m]"]
    assert "paper: sweep of maneuver.delta (4 of 4 runs)" in texts(ET.fromstring(svg))
    # tf grows with delta (Eq. 5: the smoothing lengthens the move): its dots climb, left to
    # right (SVG's y points down)
    dots = [(float(c.get("cx")), float(c.get("cy"))) for c in found["tf [s]"].iter(f"{SVG}circle")]
    assert len(dots) == 4
    assert [x for x, _ in dots] == sorted(x for x, _ in dots)
    assert [y for _, y in dots] == sorted((y for _, y in dots), reverse=True)
    torque = found["peak torque [N m]"]
    assert {"joint 1", "joint 2", "η̈max 1", "η̈max 2"} <= set(texts(torque))
    assert sum(1 for line in torque.iter(f"{SVG}polyline") if line.get("stroke-dasharray")) == 2
    # The deflections, a tenth of a millimetre, on a log scale: its labels are positive values
    # around them, from the bottom up
    labels = [(float(t.get("y")), float(t.text)) for t in
              found["residual tip deflection [m]"].iter(f"{SVG}text")
              if t.get("text-anchor") == "end"]
    values = [value for _, value in sorted(labels, reverse=True)]
    deflections = np.concatenate([result.column(f"residual_tip_deflection_m_{j}") for j in (1, 2)])
    assert len(values) >= 2 and values == sorted(values) and values[0] > 0
    assert values[0] / 10 < deflections.min() and deflections.max() < values[-1] * 10


def test_a_line_joins_the_runs_in_the_order_of_the_value_swept() -> None:
    svg = tradeoff_svg(swept({"maneuver.delta": [0.3, 0.0, 0.2]}))  # given out of order
    assert svg is not None
    line = panels(svg)["tf [s]"].find(f".//{SVG}polyline")
    xs = [float(point.split(",")[0]) for point in line.get("points").split()]
    assert len(xs) == 3 and xs == sorted(xs)


def test_a_two_value_sweep_colours_each_cell_by_its_run() -> None:
    result = swept({"maneuver.delta": [0.0, 0.1, 0.2], "maneuver.target_deg[0]": [45.0, 60.0]})
    svg = tradeoff_svg(result)
    assert svg is not None
    found = panels(svg)
    assert len(found) == 4
    tf_map = next(group for title, group in found.items() if title.startswith("tf [s]"))
    cells = tf_map.find(f"{SVG}g/{SVG}g[@class='cells']")
    assert cells is not None and len(cells) == 6
    # The longest move (delta 0.2 s, to 60 deg) is the scale's top colour, the shortest its
    # bottom one, and each cell sits where its values are: delta up, the target to the right.
    top, bottom = ("#{:02x}{:02x}{:02x}".format(*map(int, VIRIDIS[i])) for i in (-1, 0))
    colours = [rect.get("fill") for rect in cells]
    tf = result.column("tf_s")
    assert colours[int(np.argmax(tf))] == top and colours[int(np.argmin(tf))] == bottom
    assert int(np.argmax(tf)) == 5 and int(np.argmin(tf)) == 0
    first, last = cells[0], cells[5]
    assert float(last.get("x")) > float(first.get("x"))
    assert float(last.get("y")) < float(first.get("y"))


def test_a_failed_run_is_a_grey_cell_and_text_is_escaped() -> None:
    config = fc.replace_path(PAPER, "name", "<b>&")
    result = swept({"maneuver.target_deg[1]": [30.0, 90.0], "maneuver.target_deg[0]": [45.0, 90.0]},
                   config)
    # 90 deg at the shoulder is out of the paper reference's reach (it comes to rest elsewhere)
    assert list(result.status) == ["ok", "UnreachableTargetError"] * 2
    svg = tradeoff_svg(result)
    assert svg is not None and "<b>" not in svg and "&lt;b&gt;&amp;" in svg
    tf_map = next(group for title, group in panels(svg).items() if title.startswith("tf"))
    cells = tf_map.find(f"{SVG}g/{SVG}g[@class='cells']")
    assert [rect.get("fill") == NO_RUN for rect in cells] == [False, True, False, True]


def test_no_figure_for_three_values_or_no_run_done() -> None:
    three = swept({"maneuver.delta": [0.1], "controller.g13": [0.0], "controller.g21": [3.0]})
    assert tradeoff_svg(three) is None
    failed = swept({"maneuver.target_deg[0]": [90.0], "maneuver.target_deg[1]": [90.0]})
    assert tradeoff_svg(failed) is None


@pytest.mark.parametrize(("lo", "hi", "labels"), [
    (-5.3, -3.2, ["1e-05", "1e-04"]),  # two decades or more: the decades
    (-4.3, -3.8, ["6e-05", "8e-05", "0.0001", "0.00012", "0.00014"]),  # less: round values
])
def test_a_log_axis_is_labelled_with_the_values_it_spans(lo: float, hi: float,
                                                        labels: list[str]) -> None:
    ticks = log_ticks(lo, hi)
    assert [label for _, label in ticks] == labels
    assert all(lo <= value <= hi for value, _ in ticks)
