"""A tab's part of the class (classroom.py holds the class itself): the "Classroom" folder every
tab has ("Your name", "Share with class", the challenge's rank, and the "Instructor" secret
with "Become instructor") and, in the instructor's tab only, the "Class" tab: "Send to class",
the locks, the answers, the challenge, the board, the runs shared and the board's CSV.

A student's tab applies what the instructor sends at once, as loading a preset does (its kept
runs stay), and says what changed in a notification; its locked controls are disabled, and a
value for one is refused before viser takes it (refusals.py), so a websocket that sends it
anyway changes nothing. A tab that was the instructor's when another gave the secret loses its
Class tab, with a notification, and is a student's from then on.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from contextlib import AbstractContextManager, suppress
from html import escape
from typing import Any

import numpy as np
import viser
import viser.uplot

import flexarm_core as fc

from .. import style
from .classroom import (
    CONSTRAINTS,
    GOALS,
    Answers,
    BoardRow,
    Challenge,
    Classroom,
    NotInstructorError,
    TooSoonError,
    differences,
)
from .compare import KeptRunsPanel, default_label
from .controls import PARAMS, ParamTabs
from .lessons_tab import HIDE_ANSWER, SHOW_ANSWER, LessonsTab
from .refusals import RefusedValues
from .tab_callbacks import assign

CHANGES_SHOWN = 6  # the values a notification or a board row names, at most
SENT_TITLE = "From the instructor"  # the notification of a setting sent to the class
INSTRUCTOR_TITLE = "Instructor"  # the notification of a tab no longer the instructor's
PATHS = tuple(param.path for param in PARAMS)
LOCKS = (  # the lock controls: label, the paths it locks
    ("Lock δ", ("maneuver.delta",)),
    ("Lock the rest of the maneuver",
     tuple(p for p in PATHS if p.startswith("maneuver.") and p != "maneuver.delta")),
    ("Lock the controller and gains", tuple(p for p in PATHS if p.startswith("controller."))),
    ("Lock the arm", tuple(p for p in PATHS if p.startswith(("arm.", "simulation.")))),
)
ANSWERS: dict[str, Answers] = {"Each student's choice": "choice",
                               "Shown to the class": "shown", "Hidden from the class": "hidden"}
NO_CHALLENGE = "No challenge"
NO_SHARED = "—"


def listed(changes: list[str]) -> str:
    """At most CHANGES_SHOWN changes, and how many more."""
    more = len(changes) - CHANGES_SHOWN
    return ", ".join(changes[:CHANGES_SHOWN]) + (f" and {more} more" if more > 0 else "")


class ClassTab:
    """One tab's part of the class. It reaches the tab through `state()` (its configuration
    and result on screen), `load(choice, config)` (Session.show_config, for the class's
    settings), `tell(kind, text)` and `updating()`, and the parts it works with: the tab's
    value controls (to disable the locked ones), its refusals (to refuse values for them),
    its kept runs (a run shown to the class is kept there; "Share with class" shares the one
    chosen there) and its lessons (the answers, and which step the instructor sends).
    `start()` joins the class, once the tab is complete; `close()` leaves it."""

    def __init__(self, gui: viser.GuiApi, tabs: viser.GuiTabGroupHandle,
                 client: viser.ClientHandle | viser.ViserServer, classroom: Classroom | None,
                 values: ParamTabs, refusals: RefusedValues, kept_runs: KeptRunsPanel,
                 lessons: LessonsTab, state: Callable[[], tuple[fc.Config, fc.SimResult | None]],
                 load: Callable[[str | None, fc.Config], None],
                 tell: Callable[[str | None, str], None],
                 updating: Callable[[], AbstractContextManager[None]]) -> None:
        """`classroom` None: a class of the tab's own, without an instructor."""
        self.gui, self.tabs, self.client = gui, tabs, client
        self.classroom = classroom or Classroom(None, state()[0], PATHS)
        self.values, self.kept_runs, self.lessons = values, kept_runs, lessons
        self.state, self.load, self.tell, self.updating = state, load, tell, updating
        self.member: int | None = None
        self.locked: frozenset[str] = frozenset()
        self.own_answers = lessons.answers  # what the tab's answers are without the class's
        self.instructor: InstructorTab | None = None
        refusals.typed_paths.update({id(h): path for path, h in values.typed.items()})
        refusals.locked = lambda path: path in self.locked
        with gui.add_folder("Classroom"):
            self.about = gui.add_markdown("")
            self.name = gui.add_text("Your name", "", hint="The name the instructor's class "
                                     "board shows for you (by default: student N).")
            self.share = gui.add_button("Share with class", icon=viser.Icon.SHARE,
                                        hint="Share the kept run chosen in Compare runs (or, "
                                             "with none kept, this run) with the instructor, "
                                             "who may show it in every tab.")
            self.secret = gui.add_text("Instructor", "", hint="The instructor secret `flexarm "
                                       "serve` printed: this tab becomes the instructor's.")
            self.become = gui.add_button("Become instructor", icon=viser.Icon.KEY)
            gui.add_html(f'<style>[id="{self.secret._impl.uuid}"] input, '
                         f'input[id="{self.secret._impl.uuid}"] '
                         '{ -webkit-text-security: disc; }</style>')  # shown as dots
        self.name.on_update(lambda _: self.rename())
        self.share.on_click(lambda _: self.share_run())
        self.become.on_click(lambda _: self.become_instructor())

    # Joining and leaving ------------------------------------------------------------------

    def start(self) -> None:
        """Join the class: from the last setting sent, with the fields locked."""
        self.member = self.classroom.join(self)
        if self.member is None:
            self.about.content = "The class is full: this tab is not on the class board."
            for handle in (self.name, self.share, self.secret, self.become):
                handle.disabled = True
            return
        self.locks(self.classroom.locked_for(self.member))
        self.answers(self.classroom.answer_mode)
        config, _ = self.state()
        if self.classroom.sent is not None and config != self.classroom.sent:
            self.load(None, self.pinned(self.classroom.sent))
        self.show()

    def close(self) -> None:
        if self.member is not None:
            self.classroom.leave(self.member)

    # What the tab does --------------------------------------------------------------------

    def ran(self, result: fc.SimResult) -> None:
        """A run of this tab is on its screen."""
        if self.member is not None:
            self.classroom.report(self.member, result)

    def pinned(self, config: fc.Config) -> fc.Config:
        """A configuration about to be loaded, with the locked values the class's (all the
        class's setting if the two do not fit together)."""
        if not self.locked:
            return config
        setting = self.classroom.setting()
        try:
            return fc.replace_paths(config, {p: fc.get_path(setting, p) for p in self.locked})
        except fc.ConfigError:
            return setting

    def rename(self) -> None:
        if self.member is not None:
            name = self.classroom.rename(self.member, self.name.value)
            self.about.content = self.about_text(name)

    def share_run(self) -> None:
        if self.member is None:
            return
        chosen = self.kept_runs.controls.kept.value
        kept = next((k for k in self.kept_runs.kept if k.label == chosen), None)
        _, result = self.state()
        label, result = ((kept.label, kept.result) if kept is not None
                         else (self.kept_runs.label(), result))
        if result is None:
            self.tell("error", "No run to share yet.")
            return
        try:
            self.classroom.share(self.member, label, result)
        except ValueError as exc:
            self.tell("error", f"Not shared: {exc}.")
            return
        self.tell("ok", f"Shared “{label}” with the class: the instructor may show it in "
                        "every tab.")

    def become_instructor(self) -> None:
        attempt = self.secret.value
        assign(self.secret, "")  # not kept in the tab
        if self.member is None or self.instructor is not None:
            return
        ok, message = self.classroom.claim(self.member, attempt)
        self.tell("ok" if ok else "error", message)
        if ok:
            self.locks(frozenset())
            with self.updating():
                self.instructor = InstructorTab(self)
            self.show()

    # What the class tells the tab (classroom.Listener) ------------------------------------

    def sent(self, config: fc.Config, what: str) -> None:
        before, _ = self.state()
        changes = differences(config, before, PATHS)
        self.load(None, self.pinned(config))
        self.notify(SENT_TITLE, f"{what}: {listed(changes) or 'nothing changed'}.")

    def locks(self, paths: frozenset[str]) -> None:
        self.locked = paths
        with self.updating():
            for path, handle in self.values.params.items():
                handle.disabled = path in paths
                if path in self.values.typed:
                    self.values.typed[path].disabled = path in paths
        config, _ = self.state()
        if self.pinned(config) != config:
            self.load(None, self.pinned(config))

    def answers(self, mode: Answers) -> None:
        """The lessons' answers as the instructor decides: each student's choice, shown or
        hidden."""
        lessons = self.lessons
        with self.updating():
            lessons.answers = {"choice": self.own_answers, "shown": True, "hidden": False}[mode]
            has_answer = bool(lessons.answer.content)
            lessons.answer.visible = mode == "shown" and has_answer
            lessons.reveal.visible = lessons.answers and has_answer
            lessons.reveal.label = HIDE_ANSWER if lessons.answer.visible else SHOW_ANSWER

    def shown_run(self, label: str, result: fc.SimResult) -> None:
        self.kept_runs.add(label, result)

    def board_changed(self) -> None:
        self.show()

    # Showing it ---------------------------------------------------------------------------

    def show(self) -> None:
        """This tab's place in the class and, in the instructor's, the board."""
        if self.member is None:
            return
        if self.instructor is not None and not self.classroom.is_instructor(self.member):
            self.step_down()
        with self.updating():
            self.about.content = self.about_text(self.classroom.name_of(self.member))
            if self.instructor is not None:
                # (another tab may claim the role meanwhile: this one is told, Classroom.claim,
                # and steps down then)
                with suppress(NotInstructorError):
                    self.instructor.show()

    def step_down(self) -> None:
        """Another tab has become the instructor's: this one's Class tab goes, and the class's
        locks hold in it as in any student's."""
        assert self.instructor is not None and self.member is not None
        with self.updating():
            self.instructor.tab.remove()
        self.instructor = None
        self.locks(self.classroom.locked_for(self.member))
        self.tell(None, "")  # not the instructor's, as the status line may say
        self.notify(INSTRUCTOR_TITLE, "Another tab has become the instructor's: this tab is a "
                                      "student's now.")

    def about_text(self, name: str) -> str:
        if self.instructor is not None:
            return "**This tab is the instructor's**: the *Class* tab runs the class."
        text = f"You are **{escape(name)}** on the instructor's class board."
        rank = self.classroom.rank_of(self.member) if self.member is not None else None
        challenge = self.classroom.challenge
        if rank is not None and challenge is not None:
            place, count = rank
            text += (f"\n\n**Challenge**: {escape(challenge.text())}. " + (
                f"Your best run is **{place} of {count}**." if place is not None
                else "No run of yours meets it yet."))
        return text

    def notify(self, title: str, body: str) -> None:
        add = getattr(self.client, "add_notification", None)  # (a tab's; not the server's)
        if add is not None:
            add(title, body, color="blue", with_close_button=True, auto_close_seconds=15.0)


class InstructorTab:
    """The "Class" tab of the instructor's tab, its controls as the class is (an instructor
    who reloads the page finds the locks, answers and challenge as they were left)."""

    def __init__(self, part: ClassTab) -> None:
        self.part = part
        gui, classroom = part.gui, part.classroom
        assert part.member is not None
        self.member = part.member
        self.shared: dict[str, int] = {}
        self.tab = part.tabs.add_tab("Class", viser.Icon.USERS)
        with self.tab:
            gui.add_markdown("Everything here reaches the students' tabs: they keep their own "
                             "kept runs. Names come from their *Your name* boxes.")
            self.send = gui.add_button("Send to class", icon=viser.Icon.SEND,
                                       hint="Every student's tab takes this tab's values "
                                            "(a preset or lesson step loaded here, say) at "
                                            "once; tabs that join later start from them.")
            with gui.add_folder("Locks"):
                self.lock_boxes = [gui.add_checkbox(label, bool(classroom.locked) and set(
                    paths) <= classroom.locked, hint="Disabled in the students' tabs, at the "
                                                     "values sent.")
                                   for label, paths in LOCKS]
            mode = next(k for k, v in ANSWERS.items() if v == classroom.answer_mode)
            self.answers = gui.add_dropdown("Answers", tuple(ANSWERS), initial_value=mode,
                                            hint="The lessons' “What you should see” in "
                                                 "the students' tabs.")
            with gui.add_folder("Challenge"):
                challenge = classroom.challenge
                self.goal = gui.add_dropdown("Goal", (NO_CHALLENGE, *GOALS),
                                             initial_value=NO_CHALLENGE if challenge is None
                                             else challenge.goal)
                self.constraints = {name: gui.add_checkbox(
                    name.capitalize(), challenge is not None and name in challenge.constraints)
                                    for name in CONSTRAINTS}
            self.board = gui.add_html("")
            self.chart = gui.add_uplot(
                data=(np.zeros(1), np.zeros(1)), series=(
                    viser.uplot.Series(label="tf [s]"),
                    viser.uplot.Series(label="log10 residual vibration [J]", width=0,
                                       stroke=style.hex_color(style.KEPT[0]),
                                       points=viser.uplot.Series_Points(
                                           show=True, size=6,
                                           fill=style.hex_color(style.KEPT[0])))),
                title="The class's runs: residual vibration against tf",
                scales={"x": viser.uplot.Scale(time=False)}, aspect=1.4, visible=False)
            self.shared_runs = gui.add_dropdown("Shared runs", (NO_SHARED,),
                                                initial_value=NO_SHARED)
            self.show_run = gui.add_button("Show in every tab", icon=viser.Icon.USERS,
                                           disabled=True, hint="Every tab keeps this run "
                                                               "(Compare runs).")
            self.download = gui.add_button("Download board (.csv)",
                                           icon=viser.Icon.FILE_DOWNLOAD)
        self.send.on_click(lambda _: self.send_setting())
        for box in self.lock_boxes:
            box.on_update(lambda _: classroom.lock_fields(self.member, self.locked_paths()))
        self.answers.on_update(
            lambda _: classroom.set_answers(self.member, ANSWERS[self.answers.value]))
        self.goal.on_update(lambda _: self.set_challenge())
        for box in self.constraints.values():
            box.on_update(lambda _: self.set_challenge())
        self.show_run.on_click(lambda _: self.show_shared())
        self.download.on_click(lambda _: self.download_board())

    def locked_paths(self) -> set[str]:
        return {p for box, (_, paths) in zip(self.lock_boxes, LOCKS, strict=True)
                if box.value for p in paths}

    def send_setting(self) -> None:
        config, _ = self.part.state()
        step = self.part.lessons.step_shown(config)
        what = (f"lesson {step[0].number}, step {step[1]}" if step is not None
                else default_label(config))
        try:
            count = self.part.classroom.send(self.member, config, what)
        except TooSoonError as exc:
            self.part.tell("error", f"Not sent: {exc}.")
            return
        self.part.tell("ok", f"Sent “{what}” to {count} tab{'s' if count != 1 else ''}.")

    def set_challenge(self) -> None:
        goal = self.goal.value
        challenge = None if goal == NO_CHALLENGE else Challenge(
            goal, tuple(name for name, box in self.constraints.items() if box.value))
        self.part.classroom.set_challenge(self.member, challenge)

    def show_shared(self) -> None:
        student = self.shared.get(self.shared_runs.value)
        if student is not None:
            label = self.part.classroom.show_shared(self.member, student)
            self.part.tell("ok", f"Showed “{label}” in every tab.")

    def download_board(self) -> None:
        content = self.part.classroom.board_csv(self.member).encode()
        self.part.client.send_file_download("flexarm-class-board.csv", content,
                                            save_immediately=True)

    def show(self) -> None:
        """The board, the chart and the shared runs as the class is (within the tab's
        update)."""
        classroom = self.part.classroom
        self.board.content = board_html(classroom.board(self.member))
        points = sorted((tf, math.log10(e)) for tf, e in classroom.points(self.member)
                        if e > 0)
        if points:
            self.chart.data = tuple(np.array(column) for column in zip(*points, strict=True))
        self.chart.visible = bool(points)
        self.shared = classroom.shared_runs(self.member)
        options = tuple(self.shared) or (NO_SHARED,)
        if self.shared_runs.options != options:
            self.shared_runs.options = options
        self.show_run.disabled = not self.shared


def board_html(rows: list[BoardRow]) -> str:
    """The board as a table: a row per student (greyed out once gone), names escaped."""
    if not rows:
        return "<p><b>Class board</b>: no student yet.</p>"

    def cells(row: BoardRow) -> list[Any]:
        r = row.last
        if r is None:
            return [row.name, "", "", "", "", "", row.runs, ""]
        peaks = " / ".join(f"{p:.3f} ({p / b:.0%})" for p, b in
                           zip(r.peak_torque_nm, r.eta_ddot_max, strict=True))
        return [row.name, listed(list(row.changes)) or "as sent", f"{r.tf_s:.4f}",
                "—" if r.settling_time_s is None else f"{r.settling_time_s:.3f}", peaks,
                f"{r.residual_vibration_energy_j:.3e}", row.runs,
                "" if row.rank is None else row.rank]

    head = "".join(f"<th>{escape(h)}</th>" for h in BOARD_HEADINGS)
    body = "".join(
        f'<tr style="{"" if row.present else "color: #999"}">'
        + "".join(f"<td>{escape(str(c))}</td>" for c in cells(row)) + "</tr>" for row in rows)
    return (f'<p><b>Class board</b> ({sum(r.present for r in rows)} present)</p>'
            f'<table class="flexarm-class-board" style="font-size: 0.8em">'
            f"<tr>{head}</tr>{body}</table>")


BOARD_HEADINGS = ("name", "differs from the setting sent", "tf [s]", "settling [s]",
                  "peak torques [N·m] (of η̈max)", "residual vibration [J]", "runs", "rank")
