"""The "Start here" tab, the lessons: a lesson of assets/labs/ followed in the explorer, the
first tab a newcomer sees. Choosing one shows its text and a button per step; a step's button
loads that step's configuration into the tab as choosing a preset does (the controls show its
values, and it runs)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from contextlib import AbstractContextManager

import viser

import flexarm_core as fc

from ..lessons import Lesson, LessonError, lessons
from .controls import NO_CHOICE

NO_LESSON = NO_CHOICE  # the dropdown's entry before a lesson is chosen


def lesson_label(lesson: Lesson) -> str:
    """A lesson as the dropdown lists it: "1. The rigid reference: δ and tf"."""
    return f"{lesson.number}. {lesson.title}"


def step_label(number: int, title: str) -> str:
    """A step's button: "Step 1: Bang-bang: δ = 0"."""
    return f"Step {number}: {title}"


class LessonsTab:
    """The "Start here" tab of one browser tab, the lessons. `load(preset, config)` puts a
    step's configuration (made from the lesson's preset) into the controls and runs it;
    `updating()` wraps the changes to the tab (Session.updating_tab). A lesson's answer ("What
    you should see") stays hidden until the student asks for it, or for good with `answers`
    False (serve --hide-answers)."""

    def __init__(self, gui: viser.GuiApi, tabs: viser.GuiTabGroupHandle,
                 load: Callable[[str, fc.Config], None],
                 updating: Callable[[], AbstractContextManager[None]],
                 answers: bool = True) -> None:
        self.gui, self.load, self.updating = gui, load, updating
        try:
            self.lessons = {lesson_label(lesson): lesson for lesson in lessons()}
            problem = ""
        except LessonError as exc:  # a broken lesson file: said, and the rest goes on
            self.lessons, problem = {}, f"The lessons cannot be read: {exc}"
        with tabs.add_tab("Start here", viser.Icon.SCHOOL) as self.tab:
            gui.add_markdown(START_HERE)
            self.choice = gui.add_dropdown(
                "Lesson", (NO_LESSON, *self.lessons), initial_value=NO_LESSON,
                hint="A lab to follow: its text, and a button per step that sets the step's "
                     "values (as a preset does) and runs them.")
            self.text = gui.add_markdown(problem)
            self.reveal = gui.add_button(SHOW_ANSWER, icon=viser.Icon.EYE, visible=False,
                                         hint="The answer to the lesson's questions: try them "
                                              "first.")
            self.answer = gui.add_markdown("", visible=False)
        self.answers = answers
        self.steps: list[viser.GuiButtonHandle] = []
        self.loaded: tuple[Lesson, int] | None = None  # the last step loaded
        self.lock = threading.Lock()  # one change of lesson at a time
        self.choice.on_update(lambda _: self.show(self.choice.value))
        self.reveal.on_click(lambda _: self.toggle_answer())

    def show(self, label: str) -> None:
        """Show the lesson with this dropdown label (none for NO_LESSON): its text, and its
        steps' buttons in place of the last lesson's; its answer hidden."""
        lesson = self.lessons.get(label)
        with self.lock, self.updating():
            for button in self.steps:
                button.remove()
            self.steps = []
            self.text.content = "" if lesson is None else lesson.text
            self.answer.content = "" if lesson is None else lesson.answer
            self.answer.visible = False
            self.reveal.label = SHOW_ANSWER
            self.reveal.visible = self.answers and bool(self.answer.content)
            if lesson is not None:
                self._add_steps(lesson)

    def load_step(self, lesson: Lesson, number: int) -> None:
        self.loaded = (lesson, number)
        self.load(lesson.preset, lesson.config(number))

    def step_shown(self, config: fc.Config) -> tuple[Lesson, int] | None:
        """The lesson and step (from 1) a run of `config` is, if it is the last step loaded."""
        if self.loaded is not None and self.loaded[0].config(self.loaded[1]) == config:
            return self.loaded
        return None

    def toggle_answer(self) -> None:
        with self.updating():
            shown = not self.answer.visible and self.answers
            self.answer.visible = shown
            self.reveal.label = HIDE_ANSWER if shown else SHOW_ANSWER

    def _add_steps(self, lesson: Lesson) -> None:
        low, high = self.choice.order, self.text.order  # the buttons go between the two
        count = len(lesson.steps)
        with self.tab:
            for number, step in enumerate(lesson.steps, start=1):
                button = self.gui.add_button(
                    step_label(number, step.title), icon=viser.Icon.PLAYER_PLAY,
                    order=low + (high - low) * number / (count + 1),
                    hint="Set this step's values (the others as the lesson's preset has "
                         "them) and run.")
                button.on_click(lambda _, lesson=lesson, number=number:
                                self.load_step(lesson, number))
                self.steps.append(button)


SHOW_ANSWER, HIDE_ANSWER = "Show what you should see", "Hide what you should see"
START_HERE = ("**New here?** Choose a lesson: each step sets up a maneuver and runs it, and the "
              "lesson asks what you see. Or change any value in the *Maneuver*, *Controller* "
              "or *Arm* tab: every change runs at once, and its results are under *Results*.")
