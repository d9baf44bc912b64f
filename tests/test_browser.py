"""End to end: `flexarm serve` driven by Playwright in Debian's headless Chromium."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import re
import time
import zipfile
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import matplotlib.image
import numpy as np
import pytest
from cli_run import run_flexarm
from html_page import Page
from playwright.sync_api import Error as PlaywrightError
from rerun.chunk import RrdReader
from waiting import wait_until

import flexarm_core as fc
from app import style
from app.explorer.lessons_tab import lesson_label
from app.explorer.results_text import significant
from app.explorer.tune_tab import point_label
from app.files import CSV_COLUMNS
from app.lessons import find_lesson
from app.report import report_html
from app.runs import MAX_KEPT, KeptRun
from app.units import PAPER
from flexarm_core.tune import Tune, tune_gains

pytestmark = pytest.mark.browser

FIRST_LOAD_MS = 120_000  # software WebGL is slow to start
UPDATE_MS = 30_000


def expected_tf(**maneuver: float) -> str:
    """The metrics panel's tf text for the paper preset with some maneuver values changed."""
    paper = fc.load_preset("paper")
    config = dataclasses.replace(paper, maneuver=dataclasses.replace(paper.maneuver, **maneuver))
    return f"tf = {fc.simulate(config).metrics.tf_s:.4f} s"


PAPER_TF = "tf = 1.2245 s"
HUB_PX = 15  # a hub's radius as drawn at 1024 x 768, the view stepped back [px] (at most)


def tip_deflection_row(config: fc.Config) -> str:
    """The Results panel's max tip deflection row, as the page's text shows it, for a run."""
    tip = fc.simulate(config).metrics.max_tip_deflection_m
    return f"max tip deflection [mm]\t{significant(tip[0] * 1e3)}\t{significant(tip[1] * 1e3)}"


@contextlib.contextmanager
def page_opener(browser, url: str, init_script: str | None = None) -> Iterator:
    """A function that opens the explorer at `url` in a fresh browser context (its own tab and
    session; `init_script` run in it first), paused, in its Maneuver tab; the contexts close
    on leaving."""
    contexts = []

    def open_() -> object:
        contexts.append(browser.new_context(viewport={"width": 1280, "height": 800},
                                            accept_downloads=True))
        if init_script is not None:
            contexts[-1].add_init_script(init_script)
        page = contexts[-1].new_page()
        page.goto(url, timeout=FIRST_LOAD_MS)
        wait_for_text(page, PAPER_TF, FIRST_LOAD_MS)
        # Pause: with software WebGL a playing animation leaves Playwright few idle frames.
        page.get_by_role("button", name="Pause").click(timeout=UPDATE_MS)
        page.get_by_role("button", name="Play").wait_for(timeout=UPDATE_MS)
        page.get_by_role("tab", name="Maneuver").click(timeout=UPDATE_MS)  # (after Start here)
        return page

    try:
        yield open_
    finally:
        for context in contexts:
            context.close()


@pytest.fixture
def open_tab(browser, server_url: str) -> Iterator:
    """Opens the explorer in a fresh browser context, paused, in its Maneuver tab."""
    with page_opener(browser, server_url) as open_:
        yield open_


def wait_for_text(page, text: str, timeout_ms: float = UPDATE_MS) -> None:
    page.wait_for_function("text => document.body.innerText.includes(text)", arg=text,
                           timeout=timeout_ms)


def value_box(page, label: str):
    """The typeable box of the control with this label (a number box or a slider's box)."""
    row = page.locator("label", has_text=label).locator(
        "xpath=ancestor::div[.//input[not(@type='hidden')]][1]")
    return row.locator("input:not([type=hidden])").last


def type_value(page, label: str, value: str) -> None:
    box = value_box(page, label)
    box.fill(value, timeout=UPDATE_MS)
    box.press("Tab", timeout=UPDATE_MS)


def area(locator) -> float:
    box = locator.bounding_box()
    return 0.0 if box is None else box["width"] * box["height"]


def status(page) -> str:
    return page.locator(".flexarm-status").inner_text(timeout=UPDATE_MS)


def wait_for_status(page, text: str) -> None:
    """Until the status line says `text` (it follows a result once the tab's turn on the
    simulation pool is over)."""
    page.locator(".flexarm-status", has_text=text).wait_for(timeout=UPDATE_MS)


def test_page_loads_draws_the_arm_and_downloads_the_run(open_tab, tmp_path) -> None:
    page = open_tab()
    assert page.get_by_text("Flexible two-link arm").is_visible()
    wait_for_status(page, "Simulated in")
    canvases = page.locator("canvas")
    scene = max((canvases.nth(i) for i in range(canvases.count())), key=area)  # not a chart
    pixels = matplotlib.image.imread(io.BytesIO(scene.screenshot(timeout=FIRST_LOAD_MS)))
    rgb = (pixels[..., :3] * 255).astype(int)
    distinct = len(np.unique(rgb.reshape(-1, 3), axis=0))
    blue = np.count_nonzero((rgb[..., 2] > rgb[..., 0] + 80) & (rgb[..., 2] > 150))
    assert distinct > 50, f"the 3D view looks blank ({distinct} colours)"
    assert blue > 30, "link 1 (blue) is not drawn in the 3D view"
    path = downloaded(page, "Download recording (.rrd)", tmp_path)
    assert path.name == "flexarm-paper.rrd"
    assert path.read_bytes()[:4] == b"RRF2" and path.stat().st_size > 100_000


def test_typing_delta_changes_tf(open_tab) -> None:
    page = open_tab()
    new_tf = expected_tf(delta=0.3)
    start = time.monotonic()
    type_value(page, "δ [s]", "0.3")
    wait_for_text(page, new_tf)
    print(f"δ typed -> {new_tf} shown after {time.monotonic() - start:.2f} s")
    assert PAPER_TF not in page.locator("body").inner_text()
    assert value_box(page, "δ [s]").input_value() == "0.3"


def test_two_tabs_keep_their_own_parameters_and_one_may_close(open_tab) -> None:
    first, second = open_tab(), open_tab()
    type_value(first, "δ [s]", "0.3")
    wait_for_text(first, expected_tf(delta=0.3))
    type_value(second, "θ1 target [deg]", "60")
    wait_for_text(second, expected_tf(target_deg=(60.0, 30.0)))
    assert value_box(second, "δ [s]").input_value() == "0.1"
    assert value_box(first, "θ1 target [deg]").input_value() == "45"
    assert expected_tf(delta=0.3) in first.locator("body").inner_text()
    type_value(first, "δ [s]", "0.25")  # a run starts on the server...
    first.context.close()  # ...and its tab closes
    type_value(second, "δ [s]", "0.2")
    wait_for_text(second, expected_tf(delta=0.2, target_deg=(60.0, 30.0)))


def test_an_invalid_value_shows_the_error_and_the_page_goes_on(open_tab) -> None:
    page = open_tab()
    page.get_by_role("tab", name="Arm", exact=True).click(timeout=UPDATE_MS)
    page.get_by_text("Advanced").locator("visible=true").first.click(timeout=UPDATE_MS)
    type_value(page, "EI1 [N·m²]", "-1")
    message = "arm.link1.EI: must be in (0, 1e+09] N m^2, got -1.0"
    wait_for_text(page, message)
    assert PAPER_TF in page.locator("body").inner_text()  # the last good result stays
    assert value_box(page, "EI1 [N·m²]").input_value() == "9.35"  # the value in effect
    type_value(page, "EI1 [N·m²]", "1e1")  # as typed, not 11
    wait_for_text(page, "Simulated in")
    wait_for_text(page, tip_deflection_row(fc.replace_path(fc.load_preset("paper"),
                                                           "arm.link1.EI", 10.0)))
    page.get_by_role("tab", name="Maneuver").click(timeout=UPDATE_MS)
    type_value(page, "δ [s]", "0.3")
    wait_for_text(page, expected_tf(delta=0.3))
    assert message not in status(page)


def test_the_playback_boxes_read_what_is_typed(open_tab) -> None:
    """Speed, time and deflection are typed as every number is: "1e0" is a speed of 1 (its
    slider at 1, not at 10, as a browser's number box would read it), "1e9" a magnification
    refused naming the box and its range, the box back at the value in effect."""
    page = open_tab()
    type_value(page, "Speed [×]", "1e0")
    speed = page.locator("label", has_text="Speed [×]").locator(
        "xpath=following::*[@role='slider'][1]")
    wait_until(lambda: speed.get_attribute("aria-valuenow", timeout=UPDATE_MS) == "1",
               "the speed slider at 1")
    type_value(page, "Deflection ×", "1e9")
    wait_for_text(page, "Deflection ×: must be an integer in [1, 100], got 1e+09")
    box = value_box(page, "Deflection ×")
    wait_until(lambda: box.input_value(timeout=UPDATE_MS) == "20", "the box back at 20")


def link_pixels(page) -> np.ndarray:
    """(height, width) where a screenshot of the page is coloured: the arm's links (the grid,
    the hubs and the panels are grey or white), the target marker and the axes' gizmo."""
    pixels = matplotlib.image.imread(io.BytesIO(page.screenshot()))
    rgb = (pixels[..., :3] * 255).astype(int)
    return rgb.max(axis=-1) - rgb.min(axis=-1) > 40


def test_the_arm_is_in_view_on_a_projector(browser, server_url: str) -> None:
    """At 1024 x 768, a common projector, the arm is drawn between the results panel and the
    control panel, not hidden behind them: its links' colours are drawn in the gap, clear of
    both panels' edges with room for the hubs at their ends."""
    context = browser.new_context(viewport={"width": 1024, "height": 768})
    try:
        page = context.new_page()
        page.goto(server_url, timeout=FIRST_LOAD_MS)
        wait_for_text(page, PAPER_TF, FIRST_LOAD_MS)
        page.get_by_role("button", name="Pause").click(timeout=UPDATE_MS)
        for close in page.locator(".mantine-Notification-closeButton").all():
            close.click(timeout=UPDATE_MS)  # (Chromium's note on software WebGL)
        page.locator(".mantine-Notification-root").first.wait_for(state="detached",
                                                                   timeout=UPDATE_MS)
        left = page.locator(".uplot").first.bounding_box(timeout=UPDATE_MS)
        right = page.get_by_text("Flexible two-link arm").bounding_box(timeout=UPDATE_MS)
        gap = (int(left["x"] + left["width"]) + 10, int(right["x"]) - 10)
        assert gap[1] - gap[0] > 250, f"the 3D view is {gap[1] - gap[0]} px wide"
        arm = link_pixels(page)[:-100, gap[0]:gap[1]]  # (the axes' gizmo: bottom corner)
        assert np.count_nonzero(arm) > 120, f"{np.count_nonzero(arm)} pixels of the links"
        columns = np.flatnonzero(arm.any(axis=0))
        margin = (int(columns[0]), gap[1] - gap[0] - 1 - int(columns[-1]))
        # (The links start about 100 px from the results panel, 38 px when the view is not
        # stepped back, and end 70 px or more from the control panel as the arm swings.)
        assert min(margin) >= 2 * HUB_PX, f"the links {margin} px from the panels' edges"
    finally:
        context.close()


def test_the_arm_is_in_view_above_a_phones_control_panel(browser, server_url: str) -> None:
    """At 390 x 844, a phone held upright, the control panel is a sheet over the bottom of the
    3D view: the arm is drawn above it, whole, with room for the hubs at the links' ends, and
    none of it beside the sheet below its top."""
    context = browser.new_context(viewport={"width": 390, "height": 844})
    try:
        page = context.new_page()
        page.goto(server_url, timeout=FIRST_LOAD_MS)
        page.get_by_role("button", name="Pause").click(timeout=FIRST_LOAD_MS)
        for close in page.locator(".mantine-Notification-closeButton").all():
            close.click(timeout=UPDATE_MS)  # (Chromium's note on software WebGL)
        page.locator(".mantine-Notification-root").first.wait_for(state="detached",
                                                                   timeout=UPDATE_MS)
        sheet = page.locator(".mantine-Paper-root", has_text="Flexible two-link arm").first
        box = sheet.bounding_box(timeout=UPDATE_MS)
        top, left = int(box["y"]), int(box["x"])
        assert 200 < top < 500, f"the control panel's top at {top} px"
        shots: list[np.ndarray] = []
        wait_until(lambda: shots.append(link_pixels(page))
                   or np.count_nonzero(shots[-1][:top]) > 120,
                   "the links drawn above the control panel", UPDATE_MS / 1000)
        drawn = shots[-1]
        above = drawn[:top]
        rows, columns = np.flatnonzero(above.any(axis=1)), np.flatnonzero(above.any(axis=0))
        margins = {"left": int(columns[0]), "right": 389 - int(columns[-1]),
                   "above the panel": top - 1 - int(rows[-1])}
        assert min(margins.values()) >= HUB_PX, f"the links' margins {margins} px"
        beside = drawn[top:-100, :left]  # (the axes' gizmo is drawn in the bottom corner)
        assert np.count_nonzero(beside) == 0, "the arm reaches below the panel's top"
    finally:
        context.close()


def test_on_a_phone_the_results_and_charts_are_a_tab(browser, server_url: str) -> None:
    """At 390 x 844, a phone held upright, there is no room beside the 3D view for a docked
    results panel: the results are the control panel's "Results" tab, after "Start here",
    with the metrics and the charts drawn on their data's range."""
    context = browser.new_context(viewport={"width": 390, "height": 844})
    try:
        page = context.new_page()
        page.goto(server_url, timeout=FIRST_LOAD_MS)
        tabs = page.get_by_role("tab")
        tabs.first.wait_for(timeout=FIRST_LOAD_MS)
        assert [tabs.nth(i).inner_text().strip() for i in range(2)] == ["Start here",
                                                                         "Results"]
        page.get_by_role("button", name="Pause").click(timeout=UPDATE_MS)
        page.get_by_role("tab", name="Results").click(timeout=UPDATE_MS)
        assert in_view(page, value_box(page, "Units"))
        metrics = page.get_by_text(PAPER_TF).first
        metrics.wait_for(timeout=FIRST_LOAD_MS)
        metrics.scroll_into_view_if_needed(timeout=UPDATE_MS)
        assert in_view(page, metrics)
        chart = page.locator(".uplot", has_text="Joint angles [deg]")
        chart.scroll_into_view_if_needed(timeout=UPDATE_MS)
        assert in_view(page, chart.locator("canvas").first)
        columns, rows = drawn_extent(page, "Joint angles [deg]")
        assert columns > 0.6 and rows > 0.4, f"{columns:.0%} of the width, {rows:.0%} high"
    finally:
        context.close()


def in_view(page, locator) -> bool:
    """Whether an element is on the screen as it is (not scrolled away, not hidden)."""
    box = locator.bounding_box(timeout=UPDATE_MS)
    size = page.viewport_size
    return (box is not None and locator.is_visible() and box["y"] >= 0 and box["x"] >= 0
            and box["y"] + box["height"] <= size["height"]
            and box["x"] + box["width"] <= size["width"])


def wait_in_view(page, locator, what: str) -> None:
    """Until an element is in view: a notification slides in from the side, so it is on the
    page (visible) a moment before it is all on the screen."""
    wait_until(lambda: in_view(page, locator), f"{what} in view")


def test_an_error_is_in_view_wherever_the_student_is_and_the_results_say_they_are_old(
        open_tab) -> None:
    """A value refused deep in the Real arm tab: the error is shown where it is seen (over the
    3D view), naming the field, and its box shows the value in effect again; a run that fails
    leaves the results saying which run they still show, until a good value runs."""
    page = open_tab()
    page.get_by_role("tab", name="Real arm").click(timeout=UPDATE_MS)
    box = value_box(page, "Elbow limit [N·m]")
    box.scroll_into_view_if_needed(timeout=UPDATE_MS)
    type_value(page, "Elbow limit [N·m]", "-1")
    message = "controller.torque_limit[1]: must be in [0, "
    notification = page.locator(".mantine-Notification-root", has_text=message)
    wait_in_view(page, notification.first, "the elbow limit's error")
    page.wait_for_function("box => box.value === '0'", arg=box.element_handle())
    type_value(page, "Sampling rate [Hz]", "100")  # too slow for the paper's gains: it fails
    wait_for_text(page, "Showing the last good run: paper preset.")
    assert "controller.sample_rate" in status(page)
    type_value(page, "Sampling rate [Hz]", "0")
    wait_for_status(page, "Simulated in")
    notification.first.wait_for(state="detached", timeout=UPDATE_MS)
    assert "Showing the last good run" not in page.locator("body").inner_text()


SCREENS = {"desktop": (1400, 900), "projector": (1024, 768), "phone": (390, 844)}


@pytest.mark.parametrize("screen", SCREENS)
def test_on_every_screen_numbers_read_as_typed_errors_in_view_and_charts_drawn(
        browser, server_url: str, screen: str) -> None:
    """On a desktop, a projector and a phone: δ typed with a decimal comma, "0,3", runs
    δ = 0.3 (its tf in the results); "abc" is refused in a notification in view naming the
    field, the box back at the value in effect; the joint angles are drawn on their range;
    and in the paper's units the torques read in oz-in. (On a phone the results are a tab.)"""
    width, height = SCREENS[screen]
    context = browser.new_context(viewport={"width": width, "height": height})
    try:
        page = context.new_page()
        page.goto(server_url, timeout=FIRST_LOAD_MS)
        page.get_by_role("button", name="Pause").click(timeout=FIRST_LOAD_MS)
        page.get_by_role("button", name="Play").wait_for(timeout=UPDATE_MS)

        def results() -> None:  # in view
            if screen == "phone":
                page.get_by_role("tab", name="Results").click(timeout=UPDATE_MS)

        page.get_by_role("tab", name="Maneuver").click(timeout=UPDATE_MS)
        type_value(page, "δ [s]", "0,3")
        results()
        wait_for_text(page, metrics_tf(fc.simulate(fc.replace_path(
            fc.load_preset("paper"), "maneuver.delta", 0.3)).metrics.tf_s))
        page.get_by_role("tab", name="Maneuver").click(timeout=UPDATE_MS)
        type_value(page, "δ [s]", "abc")
        notification = page.locator(".mantine-Notification-root",
                                    has_text="maneuver.delta: 'abc' is not a number")
        wait_in_view(page, notification.first, "δ's error")
        box = value_box(page, "δ [s]")
        wait_until(lambda: box.input_value(timeout=UPDATE_MS) == "0.3", "δ's box back at 0.3")
        page.evaluate("document.activeElement.blur()")  # no hint left over the chart: one
        page.mouse.move(width / 2, 10)  # comes as the slider loses focus, and goes on a move
        page.wait_for_selector("[role=tooltip]", state="detached", timeout=UPDATE_MS)
        results()
        page.locator(".uplot", has_text="Joint angles [deg]").evaluate(
            "chart => chart.scrollIntoView({block: 'center'})")
        columns, rows = drawn_extent(page, "Joint angles [deg]")
        assert columns > 0.6 and rows > 0.4, f"{columns:.0%} of the width, {rows:.0%} high"
        choose(page, "Units", PAPER.label)
        wait_for_text(page, "peak torque [oz-in]")
    finally:
        context.close()


def test_a_kept_run_is_drawn_beside_the_current_one_and_downloaded_with_it(open_tab,
                                                                         tmp_path) -> None:
    page = open_tab()
    page.get_by_role("button", name="Keep this run").click(timeout=UPDATE_MS)
    wait_for_text(page, f"Kept “paper preset” (1 of {MAX_KEPT}).")
    type_value(page, "δ [s]", "0.3")
    wait_for_text(page, expected_tf(delta=0.3))
    legend = page.locator(".uplot", has_text="Joint angles [deg]").locator(".u-legend")
    legend.get_by_text("paper preset: θ1", exact=True).wait_for(timeout=UPDATE_MS)
    assert "shoulder θ1" in legend.inner_text()  # the current run's, named in full
    assert "paper preset: θ1 ref" not in legend.inner_text()
    value_box(page, "Show kept references").check(timeout=UPDATE_MS)  # its reference, too
    legend.get_by_text("paper preset: θ1 ref").wait_for(timeout=UPDATE_MS)
    value_box(page, "Show kept references").uncheck(timeout=UPDATE_MS)
    legend.get_by_text("paper preset: θ1 ref").wait_for(state="detached",
                                                                   timeout=UPDATE_MS)
    table = page.locator("table", has_text="vibration energy [J]")
    header = table.locator("thead th")
    assert header.count() == 3  # the measure, then the current run and the kept run
    assert [header.nth(i).inner_text() for i in (1, 2)] == ["current: δ = 0.3", "paper preset"]
    path = downloaded(page, "Download recording (.rrd)", tmp_path)
    assert path.name == "flexarm-paper-delta0.3.rrd"
    reader, names = RrdReader(path), set()
    for store in reader.recordings():  # each run a recording of its own
        chunks = reader.stream(store=store).to_chunks()
        assert "/angles/shoulder/theta1" in {chunk.entity_path for chunk in chunks}
        name = next(batch for batch in (c.to_record_batch() for c in chunks)
                    if "RecordingInfo:name" in batch.schema.names)["RecordingInfo:name"]
        names.add(name.to_pylist()[0][0].split(" · ")[1])
    assert names == {"δ = 0.3", "paper preset"}


def test_a_sweep_fills_its_progress_bar_and_draws_its_charts(open_tab) -> None:
    page = open_tab()
    page.get_by_role("tab", name="Sweep").click(timeout=UPDATE_MS)
    type_value(page, "Number of runs", "4")
    page.get_by_role("button", name="Run sweep").click(timeout=UPDATE_MS)
    wait_for_text(page, "Sweep of maneuver.delta: 4 runs.")
    page.wait_for_function("() => [...document.querySelectorAll('[role=progressbar]')]"
                           ".some(bar => bar.getAttribute('aria-valuenow') === '100')",
                           timeout=UPDATE_MS)
    chart = page.locator(".uplot", has_text="tf [s] against maneuver.delta")
    chart.wait_for(timeout=UPDATE_MS)
    rgb = chart_pixels(page, "tf [s] against maneuver.delta")
    drawn = np.count_nonzero(np.all(np.abs(rgb - style.TF) < 40, axis=-1))  # the tf line
    assert drawn > 50, "the sweep's tf line is not drawn"
    page.get_by_role("button", name="Use this value").wait_for(timeout=UPDATE_MS)


def chart_pixels(page, title: str) -> np.ndarray:
    """The chart's canvas as the screen shows it, RGB 0-255 (H, W, 3). The chart builds a new
    canvas when its ranges change, which can detach the one being shot: then the new one is
    shot (within UPDATE_MS)."""
    canvas = page.locator(".uplot", has_text=title).locator("canvas").first
    deadline = time.monotonic() + UPDATE_MS / 1000
    while True:
        try:
            return pixels(canvas)
        except PlaywrightError as exc:
            if "not attached" not in str(exc) or time.monotonic() > deadline:
                raise


def drawn_extent(page, title: str) -> tuple[float, float]:
    """How much of a chart its curves span, read from the screen: (the share of the canvas's
    columns, the share of its rows) holding coloured pixels (the grid and axes are grey)."""
    rgb = chart_pixels(page, title)
    coloured = rgb.max(axis=-1) - rgb.min(axis=-1) > 60
    return float(np.mean(coloured.any(axis=0))), float(np.mean(coloured.any(axis=1)))


def test_the_charts_show_their_data_on_its_range_after_every_comparison(open_tab) -> None:
    """The browser's chart keeps the ranges it was first drawn with unless told: each chart is
    given its data's. The joint angles go from 0 to 45 and 30 deg over the runs: their curves
    span most of the chart's width and height, after the page loads and after each Compare."""
    page = open_tab()

    def check(after: str) -> None:
        columns, rows = drawn_extent(page, "Joint angles [deg]")
        assert columns > 0.6 and rows > 0.4, f"the joint angles squashed after {after}: " \
                                              f"{columns:.0%} of the width, {rows:.0%} high"

    check("the page loaded")
    for name in ("controllers", "references", "shapers"):
        page.get_by_role("button", name=f"Compare {name}").click(timeout=UPDATE_MS)
        wait_for_text(page, f"Compared {name}: kept")
        check(f"Compare {name}")


def choose(page, label: str, option: str) -> None:
    """Pick an option of the dropdown with this label."""
    value_box(page, label).click(timeout=UPDATE_MS)
    page.get_by_role("option", name=option, exact=True).click(timeout=UPDATE_MS)


def metrics_tf(tf_s: float) -> str:
    """The metrics panel's first line for a run of this tf (not a lesson's text quoting it)."""
    return f"tf = {tf_s:.4f} s · settling time"


def shown_tf(page) -> str:
    """The tf the metrics panel shows, as it shows it."""
    found = re.search(r"tf = (\d+\.\d{4}) s · settling time", page.locator("body").inner_text())
    assert found is not None, "no tf in the metrics panel"
    return found[1]


def test_a_lessons_steps_load_their_values_and_run(open_tab) -> None:
    lesson = find_lesson(1)
    assert lesson is not None
    page = open_tab()
    page.get_by_role("tab", name="Start here").click(timeout=UPDATE_MS)
    choose(page, "Lesson", lesson_label(lesson))
    page.get_by_role("heading", name=lesson.title).wait_for(timeout=UPDATE_MS)  # its text
    for number, step in enumerate(lesson.steps, start=1):
        page.get_by_role("button", name=f"Step {number}: {step.title}").click(timeout=UPDATE_MS)
        wait_for_text(page, metrics_tf(fc.simulate(lesson.config(number)).metrics.tf_s))
        wait_for_status(page, "Simulated in")
        page.get_by_role("tab", name="Maneuver").click(timeout=UPDATE_MS)
        delta = step.values["maneuver.delta"]
        assert value_box(page, "δ [s]").input_value() == f"{delta:g}"
        page.get_by_role("tab", name="Start here").click(timeout=UPDATE_MS)
    choose(page, "Lesson", lesson_label(find_lesson(2)))  # another lesson: its own steps
    page.get_by_role("button", name="Step 1: Open loop: u = u_ref").wait_for(timeout=UPDATE_MS)
    assert page.get_by_role("button", name=f"Step 1: {lesson.steps[0].title}").count() == 0


def test_settings_download_run_with_simulate_config_and_upload_back(open_tab,
                                                                    tmp_path) -> None:
    page = open_tab()
    type_value(page, "δ [s]", "0.3")
    wait_for_text(page, metrics_tf(fc.simulate(fc.replace_path(
        fc.load_preset("paper"), "maneuver.delta", 0.3)).metrics.tf_s))
    type_value(page, "Settings name", "classroom arm")
    path = downloaded(page, "Download settings (.toml)", tmp_path)
    assert path.name == "classroom-arm.toml"
    tf = shown_tf(page)
    ran = run_flexarm(["simulate", "--config", str(path), "--json"])
    assert ran.returncode == 0, ran.stderr
    assert f"{json.loads(ran.stdout)['tf_s']:.4f}" == tf  # what the explorer showed
    assert fc.load_config(path).name == "classroom arm"
    page.get_by_role("button", name="Reset to preset").click(timeout=UPDATE_MS)
    wait_for_text(page, metrics_tf(1.2245))
    with page.expect_file_chooser(timeout=UPDATE_MS) as chooser:
        page.get_by_role("button", name="Upload settings").click(timeout=UPDATE_MS)
    chooser.value.set_files(path)
    wait_for_text(page, f"tf = {tf} s · settling time")
    assert value_box(page, "δ [s]").input_value() == "0.3"
    assert value_box(page, "Preset").input_value() == "classroom arm"
    bad = tmp_path / "bad.toml"
    bad.write_text(path.read_text().replace("delta = 0.3", "delta = 12.0"))
    with page.expect_file_chooser(timeout=UPDATE_MS) as chooser:
        page.get_by_role("button", name="Upload settings").click(timeout=UPDATE_MS)
    chooser.value.set_files(bad)
    wait_for_text(page, "Settings not loaded: maneuver.delta: must be in [0, 10] s, got 12.0.")
    assert f"tf = {tf} s" in page.locator("body").inner_text()  # the last good run stays


def downloaded(page: Any, button: str, folder: Path) -> Path:
    """Click a download button and save the file the page gets, under its suggested name."""
    with page.expect_download(timeout=UPDATE_MS) as download:
        page.get_by_role("button", name=button).click(timeout=UPDATE_MS)
    path = folder / download.value.suggested_filename
    download.value.save_as(path)
    return path


def test_the_data_download_has_the_columns_of_simulate_csv(open_tab, tmp_path) -> None:
    path = downloaded(open_tab(), "Download data (.csv)", tmp_path)
    assert path.name == "flexarm-paper.csv"
    assert path.read_text().splitlines()[0] == CSV_COLUMNS
    table = np.loadtxt(path, delimiter=",", skiprows=2)
    paper = fc.simulate(fc.load_preset("paper"))
    assert table.shape == (len(paper.t), 16)
    np.testing.assert_allclose(table[:, 1], paper.theta[:, 0], rtol=1e-8, atol=1e-10)


def test_the_papers_units_are_chosen_in_the_results_and_reach_the_data(open_tab,
                                                                       tmp_path) -> None:
    """Units, at the top of the Results panel: "The paper's (oz-in)" shows the torques as the
    paper quotes them (their limits η̈max = (180, 21) oz-in), titles the torque chart in oz-in
    and draws it on its data's range, and the data download has the units in its second
    row."""
    page = open_tab()
    choose(page, "Units", PAPER.label)
    wait_for_text(page, "peak torque [oz-in]")
    text = page.locator("body").inner_text()
    assert "of the 180 limit" in text and "of the 21 limit" in text, text
    columns, rows = drawn_extent(page, "Torques [oz-in]")
    assert columns > 0.6 and rows > 0.4, f"{columns:.0%} of the width, {rows:.0%} high"
    names, units = downloaded(page, "Download data (.csv)", tmp_path).read_text().splitlines()[:2]
    unit = dict(zip(names.split(","), units.split(","), strict=True))
    assert (unit["theta1"], unit["u1"]) == ("deg", "oz-in")


def test_the_figures_download_is_drawn_by_a_worker(open_tab, tmp_path) -> None:
    """"Download figures (.zip)": the PNGs of `flexarm figures`, drawn in a worker process of
    the server."""
    path = downloaded(open_tab(), "Download figures (.zip)", tmp_path)
    assert path.name == "flexarm-paper.zip"
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
        assert len(names) == 7 and all(n.endswith(".png") for n in names)
        assert "fig4_shoulder_angle.png" in names


def test_the_report_download_is_made_by_a_worker(open_tab, tmp_path) -> None:
    """"Download report (.html)": the report page of the tab's run, made in a worker process of
    the server (which records its 3D scene on a server of its own)."""
    path = downloaded(open_tab(), "Download report (.html)", tmp_path)
    assert path.name == "flexarm-paper.html"
    page = Page(path.read_text())
    assert "tf = 1.2245 s" in page.body_text
    assert "__VISER_EMBED_DATA__" in page.player()

def pixels(locator) -> np.ndarray:
    """What an element shows, as (H, W, 3) RGB integers."""
    image = matplotlib.image.imread(io.BytesIO(locator.screenshot(timeout=UPDATE_MS)))
    return (image[..., :3] * 255).astype(int)


def link1_pixels(rgb: np.ndarray) -> int:
    """The pixels of link 1's blue (the 3D view shades it)."""
    return int(np.count_nonzero((rgb[..., 2] > rgb[..., 0] + 80) & (rgb[..., 2] > 150)))


def test_a_report_opens_offline_from_a_file_and_its_scrubber_moves_the_arm(browser,
                                                                         tmp_path) -> None:
    """The report page from file:// with every request but the file's refused: its tables
    show the runs' tf, the labels show as text, the 3D view draws the arm and its time
    scrubber moves it (its pixels change)."""
    kept = KeptRun("<script>alert(1)</script>", fc.simulate(fc.replace_path(
        fc.load_preset("paper"), "maneuver.delta", 0.3)), style.KEPT[0])
    path = tmp_path / "report.html"
    path.write_text(report_html(fc.simulate(fc.load_preset("paper")), "<b>now</b>", [kept]))
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    requested: list[str] = []

    def only_the_file(route: Any) -> None:
        requested.append(route.request.url)
        if route.request.url == path.as_uri():
            route.continue_()
        else:
            route.abort()

    context.route("**/*", only_the_file)
    page = context.new_page()
    dialogs: list[str] = []
    page.on("dialog", lambda dialog: (dialogs.append(dialog.message), dialog.dismiss()))
    try:
        page.goto(path.as_uri(), timeout=FIRST_LOAD_MS)
        wait_for_text(page, PAPER_TF)
        table = page.locator("table", has_text="current:")
        header = table.locator("thead th")
        assert [header.nth(i).inner_text() for i in (1, 2)] == ["current: <b>now</b>",
                                                               kept.label]
        tf = table.locator("tr", has_text="tf [s]").locator("td")
        assert [tf.nth(i).inner_text() for i in (1, 2)] == [
            "1.2245", f"{kept.result.metrics.tf_s:.4f}"]
        player = page.frame_locator("iframe.player")
        view, scrubber = player.locator("canvas").first, player.locator(".mantine-Slider-root")
        scrubber.wait_for(timeout=FIRST_LOAD_MS)  # the scene is loaded and playing
        page.locator("iframe.player").scroll_into_view_if_needed(timeout=UPDATE_MS)
        time_box = player.locator("input").first

        def scrub(share: float) -> np.ndarray:
            """Click the scrubber at this share of its length (it pauses), and what the view
            shows once it stands still."""
            box = scrubber.bounding_box()
            assert box is not None
            scrubber.click(position={"x": share * box["width"], "y": box["height"] / 2},
                           timeout=UPDATE_MS)
            shown = [pixels(view)]

            def still() -> bool:
                shown.append(pixels(view))
                return np.array_equal(shown[-2], shown[-1])

            wait_until(still, "the paused 3D view to stand still", UPDATE_MS / 1e3)
            return shown[-1]

        early = scrub(0.2)
        early_time = time_box.input_value()
        assert len(np.unique(early.reshape(-1, 3), axis=0)) > 50, "the 3D view is blank"
        assert link1_pixels(early) > 30, "link 1 (blue) is not drawn in the 3D view"
        late = scrub(0.7)
        assert time_box.input_value() != early_time
        moved = np.count_nonzero(np.any(late != early, axis=-1))
        assert moved > 200, f"the arm did not move with the scrubber ({moved} pixels changed)"
        angles = page.locator("figure.chart", has_text="Joint angles [deg]")
        angles.scroll_into_view_if_needed(timeout=UPDATE_MS)
        box = angles.locator("svg").first.bounding_box()
        assert box is not None
        page.mouse.move(box["x"] + 0.5 * box["width"], box["y"] + 0.5 * box["height"])
        readout = angles.locator(".readout").inner_text(timeout=UPDATE_MS)
        hovered = re.fullmatch(r"t = ([\d.]+) s: shoulder θ1 ([-\d.]+) · .*", readout)
        assert hovered is not None, readout  # the values under the pointer
        at = float(hovered[1])
        paper = fc.simulate(fc.load_preset("paper"))
        assert 0.5 < at < 3.0 and float(hovered[2]) == pytest.approx(
            np.degrees(np.interp(at, paper.t, paper.theta[:, 0])), abs=0.01)
        assert requested == [path.as_uri()] and dialogs == []
        assert "b" not in {tag for tag, _ in Page(page.content()).elements}
    finally:
        context.close()


def test_a_tune_draws_its_front_and_a_point_of_it_loads_its_gains(open_tab) -> None:
    """A 10-run tune of the gains: its front is drawn as dots in the front's colour, and
    choosing its first point and Use these gains puts that point's gains in the Controller
    tab (the same tune, run here, says which)."""
    with ThreadPoolExecutor(max_workers=2) as executor:
        expected = tune_gains(Tune(fc.load_preset("paper"), constraints=(), budget=10), executor)
    first = expected.changes(int(expected.front[0]))
    page = open_tab()
    page.get_by_role("tab", name="Tune").click(timeout=UPDATE_MS)
    type_value(page, "Runs", "10")
    page.get_by_role("button", name="Run tune").click(timeout=UPDATE_MS)
    wait_for_text(page, f"Tune of the gains: 10 runs, {len(expected.front)} on the front.")
    chart = page.locator(".uplot", has_text="Pareto front")
    chart.wait_for(timeout=UPDATE_MS)
    rgb = chart_pixels(page, "Pareto front")
    front = np.count_nonzero(np.all(np.abs(rgb - style.PEAK) < 40, axis=-1))
    assert front > 20 * len(expected.front), "the front's points are not drawn"
    choose(page, "Front point", point_label(1, expected, int(expected.front[0])))
    page.get_by_role("button", name="Use these gains").click(timeout=UPDATE_MS)
    wait_for_text(page, "Loaded front point 1:")
    page.get_by_role("tab", name="Controller").click(timeout=UPDATE_MS)
    for label, path in (("g11 [N·m/rad]", "controller.g11"), ("g13 [1]", "controller.g13"),
                        ("g22 [N·m·s/rad]", "controller.g22")):
        box = value_box(page, label)
        wait_until(lambda box=box, path=path: abs(float(box.input_value()) - first[path])
                   <= 0.006, f"{label} to show the point's value")  # the box's 2 decimals
