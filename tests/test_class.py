"""The class mode end to end: `flexarm serve --instructor-token` with tabs in Debian's headless
Chromium (two or three browser contexts on loopback, each its own tab) and, where a tab is
to send what no browser would, tests/viser_client.py's websocket tabs."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import pytest
from cli_run import run_flexarm
from serving import Served, serve_flexarm
from test_browser import (
    UPDATE_MS,
    expected_tf,
    page_opener,
    type_value,
    value_box,
    wait_for_text,
)
from viser_client import ViserTab, running_tab, status_line

import flexarm_core as fc
from app.explorer.classroom import ATTEMPTS_PER_TAB, MISSED_NEWS

SECRET = "lab-computer-secret-42"
# No 3D view: three tabs drawing it with software WebGL leave Chromium no idle frame for a
# click on a loaded machine (and the class mode draws nothing there).
NO_3D_VIEW = """document.addEventListener("DOMContentLoaded", () => {
  const style = document.createElement("style");
  style.textContent = "canvas { display: none !important; }";
  document.head.appendChild(style);
});"""


@pytest.fixture
def served(tmp_path: Path) -> Iterator[Served]:
    """A class of its own for each test: `flexarm serve --rerun off` with a known secret."""
    with serve_flexarm("--instructor-token", SECRET, log=tmp_path / "serve.log") as served:
        yield served


@pytest.fixture
def open_page(browser, served: Served) -> Iterator:
    """Opens the explorer in a fresh browser context, paused, its 3D view hidden, in its
    Maneuver tab."""
    with page_opener(browser, served.url, NO_3D_VIEW) as open_:
        yield open_


def claim(page, secret: str) -> None:
    """Type a secret into "Instructor" and press "Become instructor"."""
    type_value(page, "Instructor", secret)
    page.get_by_role("button", name="Become instructor").click(timeout=UPDATE_MS)


def claim_ws(tab: ViserTab, secret: str) -> None:
    tab.send_update(tab.find("Instructor"), {"value": secret})
    tab.send_update(tab.find("Become instructor"), {"value": True})


def delta_slider(tab: ViserTab) -> str:
    """The uuid of δ's slider: the slider next after δ's text box."""
    inputs = tab.inputs()
    after = inputs[tab.find("δ [s]")]["props"]["order"]
    return min((uuid for uuid, e in inputs.items() if e["type"] == "GuiSliderMessage"
                and e["props"]["order"] > after), key=lambda u: inputs[u]["props"]["order"])


def class_tab(page) -> None:
    page.get_by_role("tab", name="Class", exact=True).click(timeout=UPDATE_MS)


@pytest.mark.browser
def test_the_secret_makes_a_tab_the_instructors_and_a_wrong_one_is_refused_and_limited(
        open_page, served: Served) -> None:
    guesser, teacher = open_page(), open_page()
    for _ in range(ATTEMPTS_PER_TAB):
        claim(guesser, "not-the-secret")
        wait_for_text(guesser, "That is not the instructor secret.")
    claim(guesser, SECRET)  # the right one, but this tab has tried enough for a minute
    wait_for_text(guesser, "Too many tries")
    assert guesser.get_by_role("tab", name="Class", exact=True).count() == 0
    assert value_box(guesser, "Instructor").input_value() == ""  # not kept in the tab
    claim(teacher, SECRET)
    wait_for_text(teacher, "This tab is the instructor's")
    class_tab(teacher)
    teacher.get_by_role("button", name="Send to class").wait_for(timeout=UPDATE_MS)
    assert guesser.get_by_role("tab", name="Class", exact=True).count() == 0
    log = served.output()
    assert "is the instructor's" in log and "wrong instructor secret" in log
    assert SECRET not in log and "not-the-secret" not in log  # (given: never printed)


@pytest.mark.browser
def test_send_to_class_changes_delta_and_the_results_in_a_students_tab(open_page) -> None:
    teacher, student = open_page(), open_page()
    claim(teacher, SECRET)
    type_value(teacher, "δ [s]", "0.3")
    wait_for_text(teacher, expected_tf(delta=0.3))
    class_tab(teacher)
    teacher.get_by_role("button", name="Send to class").click(timeout=UPDATE_MS)
    wait_for_text(student, expected_tf(delta=0.3))
    wait_for_text(student, "From the instructor")
    wait_for_text(student, "maneuver.delta = 0.3")  # the notification says what changed
    assert value_box(student, "δ [s]").input_value() == "0.3"


@pytest.mark.browser
def test_in_three_browsers_a_send_reaches_both_students_and_the_board_names_them(
        open_page) -> None:
    """Three Chromium contexts: the instructor and two named students. A setting sent reaches
    both students' results, and the instructor's board lists each by name with its tf."""
    teacher, ada, bob = open_page(), open_page(), open_page()
    for page, name in ((ada, "Ada"), (bob, "Bob")):
        type_value(page, "Your name", name)
    claim(teacher, SECRET)
    type_value(teacher, "δ [s]", "0.3")
    wait_for_text(teacher, expected_tf(delta=0.3))
    class_tab(teacher)
    teacher.get_by_role("button", name="Send to class").click(timeout=UPDATE_MS)
    for page in (ada, bob):
        wait_for_text(page, expected_tf(delta=0.3))
    board = teacher.locator("table", has_text="differs from the setting sent")
    tf = expected_tf(delta=0.3).split()[2]
    for name in ("Ada", "Bob"):
        row = board.locator("tr", has_text=name)
        row.locator("td", has_text=tf).wait_for(timeout=UPDATE_MS)
        assert "as sent" in row.inner_text(timeout=UPDATE_MS)


@pytest.mark.browser
def test_a_locked_field_cannot_be_changed_from_a_students_tab(open_page, served) -> None:
    teacher, student = open_page(), open_page()
    with running_tab(served.url) as script:  # a student sending the value without a browser
        claim(teacher, SECRET)
        class_tab(teacher)
        teacher.get_by_text("Lock δ").click(timeout=UPDATE_MS)
        box = value_box(student, "δ [s]")
        student.wait_for_function("box => box.disabled", arg=box.element_handle(),
                                  timeout=UPDATE_MS)
        with pytest.raises(Exception, match=r"disabled|not editable|Timeout"):
            box.fill("0.3", timeout=2000)
        delta = script.find("δ [s]")
        script.wait_for(lambda: script.prop(delta, "disabled") is True, "δ disabled")
        script.send_update(delta, {"value": "0.3"})  # the typed text, as a browser sends it
        script.wait_for(lambda: "maneuver.delta: locked by the instructor" in status_line(
            script), "the refusal")
        slider = delta_slider(script)
        script.send_update(slider, {"value": 0.3})
        assert script.value(delta) == "0.1"
        type_value(student, "θ1 target [deg]", "60")  # what is not locked still runs
        wait_for_text(student, expected_tf(target_deg=(60.0, 30.0)))
        assert "tf = " in script.text_containing("**tf = ")
        assert expected_tf(delta=0.3) not in script.text_containing("**tf = ")


@pytest.mark.browser
def test_the_board_shows_named_students_and_a_shared_run_reaches_every_tab(
        open_page, served: Served) -> None:
    """Two students in Chromium; the instructor's tab a websocket one (a third Chromium tab
    on this loaded machine is too slow to drive)."""
    ada, bob = open_page(), open_page()
    with running_tab(served.url) as teacher:
        claim_ws(teacher, SECRET)
        for page, name, delta in ((ada, "Ada", "0.3"), (bob, "Bob", "0.2")):
            type_value(page, "Your name", name)
            type_value(page, "δ [s]", delta)
            wait_for_text(page, expected_tf(delta=float(delta)))

        def board_row(name: str) -> str:
            board = teacher.text_containing("flexarm-class-board")
            return next((row for row in board.split("<tr") if f"<td>{name}</td>" in row), "")

        for name, delta in (("Ada", 0.3), ("Bob", 0.2)):
            tf = expected_tf(delta=delta).split()[2]
            teacher.wait_for(lambda name=name, tf=tf: f"<td>{tf}</td>" in board_row(name),
                             f"{name}'s tf on the board")
            assert f"maneuver.delta = {delta}" in board_row(name)
        ada.get_by_role("button", name="Share with class").click(timeout=UPDATE_MS)
        wait_for_text(ada, "Shared “δ = 0.3” with the class")
        shared = teacher.find("Shared runs")
        teacher.wait_for(lambda: "Ada: δ = 0.3" in teacher.prop(shared, "options"),
                         "Ada's run among the shared runs")
        teacher.send_update(shared, {"value": "Ada: δ = 0.3"})
        teacher.send_update(teacher.find("Show in every tab"), {"value": True})
        table = bob.locator("table", has_text="vibration energy [J]")
        table.locator("thead th", has_text="Ada: δ = 0.3").wait_for(timeout=UPDATE_MS)
        assert expected_tf(delta=0.3).split()[2] in table.inner_text()  # beside Bob's


def test_the_challenge_ranks_the_students_best_runs(served: Served) -> None:
    teacher = running_tab(served.url)
    students = [running_tab(served.url) for _ in range(3)]
    try:
        claim_ws(teacher, SECRET)
        goal = teacher.find("Goal")
        for tab, delta in zip(students, (0.06, 0.0, 0.03), strict=True):
            tab.send_update(tab.find("δ [s]"), {"value": str(delta)})
            tab.wait_for(lambda tab=tab, delta=delta: expected_tf(delta=delta) in
                         tab.text_containing("**tf = "), f"δ = {delta} run")
        teacher.send_update(goal, {"value": "shortest tf"})
        tfs = [fc.replace_path(fc.load_preset("paper"), "maneuver.delta", d)
               for d in (0.06, 0.0, 0.03)]
        order = sorted(range(3), key=lambda i: fc.simulate(tfs[i]).metrics.tf_s)
        for rank, index in enumerate(order, start=1):
            tab = students[index]
            tab.wait_for(lambda tab=tab, rank=rank: f"{rank} of 3" in tab.text_containing(
                "Challenge"), f"rank {rank}")
        # (each below the preset's δ, 0.1, whose first run every student has made)
        best = students[order[0]]  # a worse run later does not lower the best one's rank
        best.send_update(best.find("δ [s]"), {"value": "0.4"})
        best.wait_for(lambda: expected_tf(delta=0.4) in best.text_containing("**tf = "),
                      "δ = 0.4 run")
        assert "1 of 3" in best.text_containing("Challenge")
    finally:
        for tab in (teacher, *students):
            tab.close()


def test_serve_prints_a_random_secret_that_works_and_refuses_a_short_given_one(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("FLEXARM_INSTRUCTOR_TOKEN", raising=False)
    done = run_flexarm(["serve", "--rerun", "off", "--instructor-token", "short"])
    assert done.returncode == 2 and "--instructor-token" in done.stderr
    with serve_flexarm(log=tmp_path / "serve.log") as served:
        secret = re.search(r"instructor secret: (\S+)", served.output()).group(1)
        assert len(secret) >= 20  # 16 random bytes, URL-safe
        with running_tab(served.url) as tab:
            claim_ws(tab, secret)
            tab.find("Send to class")  # its Class tab


def test_a_second_tab_given_the_secret_takes_the_class_and_the_first_becomes_a_students(
        served: Served) -> None:
    notices: list[str] = []

    def noticed(message: dict) -> None:
        if message["type"] == "NotificationShowMessage":
            notices.append(message["props"].get("body", ""))

    first = ViserTab(served.url, on_message=noticed)
    second, student = running_tab(served.url), running_tab(served.url)
    try:
        first.wait_for(lambda: "Simulated in" in status_line(first), "the first run")
        claim_ws(first, SECRET)
        first.send_update(first.find("Goal"), {"value": "shortest tf"})  # every tab is told
        claim_ws(second, SECRET)
        second.find("Send to class")
        first.wait_for(lambda: first.uuid_of("Send to class") is None, "the old Class tab gone")
        first.wait_for(lambda: any("Another tab has become the instructor's" in n
                                   for n in notices), "the old instructor's tab told")
        assert "on the instructor's class board" in first.text_containing("You are")
        first.wait_for(lambda: "instructor's" not in status_line(first), "its status line")
        # The class goes on: a student's named run reaches the new instructor's board.
        tf = fc.simulate(fc.replace_path(fc.load_preset("paper"), "maneuver.delta", 0.2))
        student.send_update(student.find("Your name"), {"value": "Ada"})
        student.send_update(student.find("δ [s]"), {"value": "0.2"})
        row = f"<td>Ada</td><td>maneuver.delta = 0.2</td><td>{tf.metrics.tf_s:.4f}</td>"
        second.wait_for(lambda: row in second.text_containing("Class board"),
                        "Ada's run on the board")
        log = served.output()  # (the class's lines are in it: both claims)
        assert log.count("tab is the instructor's") == 2 and MISSED_NEWS not in log
    finally:
        for tab in (first, second, student):
            tab.close()
