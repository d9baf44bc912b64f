"""Every number a lesson quotes, on the screen it points to, in headless Chromium: each lesson
chosen in the "Start here" tab of one explorer tab, each step's button pressed and its run
waited for, and each number the step's expectations quote (as the lesson file writes it, read
with app.lessons) found among the numbers of that screen's visible text: the Results panel's
metrics, the comparison table (the runs of a lesson that compares kept as it goes, as its steps
say), the Arm tab's modal frequencies, or the status line for a step that fails."""

from __future__ import annotations

import re

import pytest
from test_browser import UPDATE_MS, choose, open_tab, value_box  # noqa: F401 (a fixture)
from waiting import wait_until

import flexarm_core as fc
from app.explorer.compare import default_label
from app.explorer.lessons_tab import lesson_label, step_label
from app.lessons import (
    ARM_TAB,
    COMPARISON,
    RESULTS,
    STATUS_LINE,
    Expectation,
    Lesson,
    lessons,
    numbers_in,
)

pytestmark = pytest.mark.browser

LESSONS = lessons()
RUN_S = UPDATE_MS / 1e3  # a step's run on screen, at most


def screen(page, name: str):
    """The element that shows a screen's text. The metrics and the comparison are Markdown
    blocks of the Results panel, found by the bold text each begins with."""
    if name == STATUS_LINE:
        return page.locator(".flexarm-status")
    if name == ARM_TAB:
        return page.locator("p", has_text="Modal frequencies:")
    first = re.compile(r"^tf = ") if name == RESULTS else "Compared runs"
    return page.locator("strong", has_text=first).locator("xpath=ancestor::div[1]")


def missing_numbers(page, expectations: list[Expectation]) -> list[str]:
    """Waits until every expectation's number, as quoted, is among the numbers of its
    screen's visible text (the Arm tab opened for its own, then Start here again), at most
    RUN_S for each screen: what is missing then, with what its screen shows."""
    missing = []
    for name in dict.fromkeys(e.screen for e in expectations):
        wanted = [e for e in expectations if e.screen == name]
        shown: list[str] = []

        def all_shown(name: str = name, wanted: list[Expectation] = wanted,
                      shown: list[str] = shown) -> bool:
            element = screen(page, name)
            shown[:] = numbers_in(element.inner_text(timeout=UPDATE_MS)) if element.count() else []
            return all(e.quoted in shown for e in wanted)

        if name == ARM_TAB:
            page.get_by_role("tab", name="Arm", exact=True).click(timeout=UPDATE_MS)
        try:
            wait_until(all_shown, f"the numbers on {name}", RUN_S)
        except AssertionError:
            absent = ", ".join(f"{e.metric} = {e.quoted} (step {e.step})" for e in wanted
                               if e.quoted not in shown)
            missing.append(f"{name} does not show {absent}; it shows {' '.join(shown)}")
        finally:
            if name == ARM_TAB:
                page.get_by_role("tab", name="Start here").click(timeout=UPDATE_MS)
    return missing


def run_step(page, lesson: Lesson, number: int, shown: fc.Config) -> fc.Config:
    """Press a step's button and wait for its run: a new result on screen (its label in the
    Run label box, and new metrics unless the run on screen, of `shown`, has the same
    configuration), or for a step that fails, the status line saying so. The configuration
    of the run on screen then."""
    config = lesson.config(number)
    before = screen(page, RESULTS).inner_text(timeout=UPDATE_MS)
    page.get_by_role("button", name=step_label(number, lesson.step(number).title)).click(
        timeout=UPDATE_MS)
    if lesson.step(number).fails:
        page.locator(".flexarm-status", has_text="cannot reach the target").wait_for(
            timeout=UPDATE_MS)
        return shown
    label, box = default_label(config), value_box(page, "Run label")
    wait_until(lambda: box.input_value() == label and (
        config == shown or screen(page, RESULTS).inner_text() != before),
        f"the run of {lesson.source}, step {number}", RUN_S)
    return config


def test_every_number_a_lesson_quotes_is_on_the_screen_it_points_to(open_tab) -> None:  # noqa: F811
    """All the lessons in one tab (a tab takes long to load under software WebGL), one after
    the other as a class would follow them; what any step misses is said at the end. A lesson
    that compares keeps the run of each step before its last, and clears them after."""
    page = open_tab()
    shown = fc.load_preset("paper")  # the run on screen
    page.get_by_role("tab", name="Start here").click(timeout=UPDATE_MS)
    missing = []
    for lesson in LESSONS:
        choose(page, "Lesson", lesson_label(lesson))
        page.get_by_role("heading", name=lesson.title).wait_for(timeout=UPDATE_MS)
        compares = any(e.screen == COMPARISON for e in lesson.expectations)
        last, kept = len(lesson.steps), 0
        for number in range(1, last + 1):
            shown = run_step(page, lesson, number, shown)
            here = [e for e in lesson.expected(number) if e.screen != COMPARISON]
            missing += [f"{lesson.source}, step {number}: {m}"
                        for m in missing_numbers(page, here)]
            if compares and number < last and not lesson.step(number).fails:
                kept += 1
                page.get_by_role("button", name="Keep this run").click(timeout=UPDATE_MS)
                page.locator(".flexarm-status", has_text=f"({kept} of ").wait_for(
                    timeout=UPDATE_MS)
        compared = [e for e in lesson.expectations if e.screen == COMPARISON]
        missing += [f"{lesson.source}, the comparison after step {last}: {m}"
                    for m in missing_numbers(page, compared)]
        if compares:
            page.get_by_role("button", name="Clear kept runs").click(timeout=UPDATE_MS)
            screen(page, COMPARISON).wait_for(state="detached", timeout=UPDATE_MS)
    assert not missing, "\n".join(missing)
