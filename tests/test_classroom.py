"""The class a shared explorer serves (app/explorer/classroom.py), without a browser or viser:
the instructor secret and its limits, names, what is sent and locked, the board, shared runs
and the challenge's ranking."""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field, replace
from functools import cache

import pytest
from waiting import wait_until

import flexarm_core as fc
from app.explorer import classroom
from app.explorer.classroom import (
    ATTEMPT_WINDOW_S,
    ATTEMPTS_PER_SERVER,
    ATTEMPTS_PER_TAB,
    LEFT_FOR_S,
    MAX_STUDENTS,
    MISSED_NEWS,
    RUNS_PER_STUDENT,
    SEND_GAP_S,
    Challenge,
    Classroom,
    NotInstructorError,
    TooSoonError,
)
from app.labels import MAX_LABEL_CHARS

SECRET = "correct-horse-battery"
PATHS = ("maneuver.delta", "controller.g11", "arm.link2.tip_mass")
PAPER = fc.load_preset("paper")


def with_delta(delta: float) -> fc.Config:
    return fc.replace_path(PAPER, "maneuver.delta", delta)


@cache
def run(delta: float, g11: float | None = None) -> fc.SimResult:
    config = with_delta(delta)
    if g11 is not None:
        config = fc.replace_path(config, "controller.g11", g11)
    return fc.simulate(config)


@dataclass
class Tab:
    """A tab's listener: what it was told."""

    settings: list[tuple[fc.Config, str]] = field(default_factory=list)
    locked: list[frozenset[str]] = field(default_factory=list)
    modes: list[str] = field(default_factory=list)
    kept: list[tuple[str, fc.SimResult]] = field(default_factory=list)
    boards: int = 0

    def sent(self, config: fc.Config, what: str) -> None:
        self.settings.append((config, what))

    def locks(self, paths: frozenset[str]) -> None:
        self.locked.append(paths)

    def answers(self, mode: str) -> None:
        self.modes.append(mode)

    def shown_run(self, label: str, result: fc.SimResult) -> None:
        self.kept.append((label, result))

    def board_changed(self) -> None:
        self.boards += 1


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def clock() -> Clock:
    return Clock()


@pytest.fixture
def log() -> list[str]:
    return []


@pytest.fixture
def room(clock: Clock, log: list[str]) -> Classroom:
    return Classroom(SECRET, PAPER, PATHS, clock=clock, log=log.append)


def test_the_secret_makes_a_tab_the_instructors_and_a_wrong_one_is_refused(room, log) -> None:
    student, teacher = room.join(Tab()), room.join(Tab())
    ok, message = room.claim(student, "correct-horse-batterz")
    assert not ok and "not the instructor secret" in message
    assert not room.is_instructor(student)
    ok, _ = room.claim(teacher, SECRET)
    assert ok and room.is_instructor(teacher) and not room.is_instructor(student)
    assert len(log) == 2 and not any(SECRET in line or "batterz" in line for line in log)


def test_attempts_are_limited_per_tab_and_per_server_within_a_minute(room, clock) -> None:
    tab = room.join(Tab())
    for _ in range(ATTEMPTS_PER_TAB):
        assert not room.claim(tab, "wrong")[0]
    ok, message = room.claim(tab, SECRET)  # even the right one: the tab has tried enough
    assert not ok and "Too many tries" in message
    clock.now += ATTEMPT_WINDOW_S
    assert room.claim(tab, SECRET)[0]  # a minute later it may try again
    clock.now += ATTEMPT_WINDOW_S
    others = [room.join(Tab()) for _ in range(ATTEMPTS_PER_SERVER)]
    for other in others:  # one wrong try each: the server's limit
        assert not room.claim(other, "wrong")[0]
    late = room.join(Tab())
    assert "Too many tries" in room.claim(late, SECRET)[1]
    assert not room.is_instructor(late)


def test_without_a_secret_no_tab_is_the_instructors(clock) -> None:
    room = Classroom(None, PAPER, PATHS, clock=clock, log=lambda _: None)
    tab = room.join(Tab())
    assert room.claim(tab, "")[0] is False and not room.is_instructor(tab)


def test_unnamed_tabs_are_students_in_joining_order_and_names_are_labels(room) -> None:
    first, second = room.join(Tab()), room.join(Tab())
    assert (room.name_of(first), room.name_of(second)) == ("student 1", "student 2")
    long = "Ada\nLovelace " + "x" * 100
    name = room.rename(second, long)
    assert "\n" not in name and len(name) <= MAX_LABEL_CHARS and name.startswith("Ada")
    assert room.rename(second, "  ") == "student 2"


def test_only_the_instructor_sends_locks_shows_runs_and_reads_the_board(room) -> None:
    student = room.join(Tab())
    for attempt in (lambda: room.send(student, PAPER, "x"),
                    lambda: room.lock_fields(student, PATHS),
                    lambda: room.set_answers(student, "shown"),
                    lambda: room.set_challenge(student, Challenge("shortest tf")),
                    lambda: room.board(student), lambda: room.board_csv(student),
                    lambda: room.shared_runs(student)):
        with pytest.raises(NotInstructorError):
            attempt()


def test_a_setting_sent_reaches_every_other_tab_and_later_ones_start_from_it(room) -> None:
    tabs = [Tab() for _ in range(3)]
    teacher, _, _ = [room.join(t) for t in tabs]
    room.claim(teacher, SECRET)
    assert room.setting() == PAPER
    sent = with_delta(0.3)
    assert room.send(teacher, sent, "δ = 0.3") == 2
    assert [t.settings for t in tabs] == [[], [(sent, "δ = 0.3")], [(sent, "δ = 0.3")]]
    assert room.setting() == sent  # where a tab that joins now starts


def test_locks_go_to_the_students_and_never_bind_the_instructor(room) -> None:
    teacher_tab, student_tab = Tab(), Tab()
    teacher, student = room.join(teacher_tab), room.join(student_tab)
    room.claim(teacher, SECRET)
    room.lock_fields(teacher, ["controller.g11", "arm.link2.tip_mass", "not.a.field"])
    locked = frozenset({"controller.g11", "arm.link2.tip_mass"})
    assert student_tab.locked == [locked] and teacher_tab.locked == []
    assert room.locked_for(student) == locked and room.locked_for(teacher) == frozenset()
    room.set_answers(teacher, "hidden")
    assert student_tab.modes == ["hidden"]


def test_the_board_lists_students_their_changes_and_metrics(room, clock) -> None:
    teacher = room.join(Tab())
    ada, bob = room.join(Tab()), room.join(Tab())
    room.claim(teacher, SECRET)
    room.rename(ada, "Ada")
    room.report(ada, run(0.2))
    room.report(bob, run(0.1))
    rows = room.board(teacher)
    assert [r.name for r in rows] == ["Ada", "student 3"]  # not the instructor
    assert rows[0].changes == ("maneuver.delta = 0.2",) and rows[1].changes == ()
    assert rows[0].last.tf_s == run(0.2).metrics.tf_s > run(0.1).metrics.tf_s  # δ slows it
    table = list(csv.reader(io.StringIO(room.board_csv(teacher))))
    assert table[0] == list(classroom.BOARD_COLUMNS)
    assert float(table[1][3]) == pytest.approx(run(0.2).metrics.tf_s, rel=1e-5)
    assert len(room.points(teacher)) == 2
    carl = room.join(Tab())
    room.leave(bob)
    room.leave(carl)  # without a run: gone at once
    assert [r.present for r in room.board(teacher)] == [True, False]  # bob greyed out
    clock.now += LEFT_FOR_S
    assert [r.name for r in room.board(teacher)] == ["Ada"]  # gone


def test_the_board_is_bounded(room) -> None:
    teacher = room.join(Tab())
    room.claim(teacher, SECRET)
    student = room.join(Tab())
    for _ in range(RUNS_PER_STUDENT + 5):
        room.report(student, run(0.1))
    assert room.board(teacher)[0].runs == RUNS_PER_STUDENT
    joined = [room.join(Tab()) for _ in range(MAX_STUDENTS)]
    assert joined.count(None) == 2  # the instructor and the student took two places


def test_a_shared_run_is_shown_in_every_tab_as_a_kept_run(room) -> None:
    tabs = [Tab(), Tab(), Tab()]
    teacher, ada, _ = [room.join(t) for t in tabs]
    room.claim(teacher, SECRET)
    room.rename(ada, "Ada")
    room.share(ada, "δ = 0.2", run(0.2))
    shared = room.shared_runs(teacher)
    assert shared == {"Ada: δ = 0.2": ada}
    label = room.show_shared(teacher, ada)
    assert all(t.kept == [(label, run(0.2))] for t in tabs)


def test_the_challenge_ranks_each_students_best_run_meeting_the_constraints(room) -> None:
    teacher, a, b, c = (room.join(Tab()) for _ in range(4))
    room.claim(teacher, SECRET)
    assert room.rank_of(a) is None  # no challenge yet
    room.set_challenge(teacher, Challenge("shortest tf", ("settles",)))
    for member, deltas in ((a, (0.3, 0.2)), (b, (0.1,)), (c, (0.25,))):
        for delta in deltas:
            room.report(member, run(delta))
    tfs = {d: run(d).metrics.tf_s for d in (0.1, 0.2, 0.25, 0.3)}
    assert tfs[0.1] < tfs[0.2] < tfs[0.25] < tfs[0.3]  # (what the ranking rests on)
    assert all(run(d).metrics.settling_time_s is not None for d in tfs)
    ranking = room.ranking()
    assert [m for m, _, _ in ranking] == [b, a, c]  # a's best is its δ = 0.2 run
    assert ranking[1][2] == tfs[0.2]
    assert room.rank_of(a) == (2, 3) and room.rank_of(teacher) == (None, 3)


def test_a_run_outside_the_constraint_does_not_count() -> None:
    result = run(0.1)
    summary = classroom.RunSummary.of(result)
    bound = summary.eta_ddot_max
    peaks = summary.peak_torque_nm
    within = Challenge("smallest residual vibration", ("peak torques within η̈max",))
    tight = replace(summary, config=fc.replace_path(
        result.config, "maneuver.eta_ddot_max[0]", peaks[0] * 0.5))
    assert summary.within_eta_ddot_max == (peaks[0] <= bound[0] and peaks[1] <= bound[1])
    assert within.score(tight) is None
    assert Challenge("smallest residual vibration").score(tight) == \
        summary.residual_vibration_energy_j
    with pytest.raises(ValueError):
        Challenge("largest tf")


def test_the_instructor_is_told_of_new_runs_and_students_only_with_a_challenge(room) -> None:
    teacher_tab, student_tab = Tab(), Tab()
    teacher, student = room.join(teacher_tab), room.join(student_tab)
    room.claim(teacher, SECRET)
    room.report(student, run(0.1))
    wait_until(lambda: teacher_tab.boards > 0, "the instructor told of the run")
    assert student_tab.boards == 0  # nothing of the board is the student's to see
    room.set_challenge(teacher, Challenge("shortest tf"))
    wait_until(lambda: student_tab.boards > 0, "the student told of the challenge")


def test_a_tab_that_claims_the_instructor_role_takes_it_and_the_old_one_is_told(room) -> None:
    first_tab, second_tab = Tab(), Tab()
    first, second = room.join(first_tab), room.join(second_tab)
    room.claim(first, SECRET)
    wait_until(lambda: first_tab.boards > 0, "the first instructor shown the board")
    told = first_tab.boards
    assert room.claim(second, SECRET)[0]
    assert room.is_instructor(second) and not room.is_instructor(first)
    wait_until(lambda: first_tab.boards > told, "the old instructor's tab told of its role")
    with pytest.raises(NotInstructorError):
        room.board(first)


class BrokenTab(Tab):
    """A tab whose updates fail (it closed meanwhile, say)."""

    def board_changed(self) -> None:
        super().board_changed()
        raise RuntimeError("this tab cannot show the board")

    def sent(self, config: fc.Config, what: str) -> None:
        super().sent(config, what)
        raise RuntimeError("this tab cannot load the setting")


def test_a_tab_whose_board_update_fails_leaves_the_board_to_the_others(room, log) -> None:
    broken_tab, teacher_tab, student_tab = BrokenTab(), Tab(), Tab()
    broken = room.join(broken_tab)
    teacher, student = room.join(teacher_tab), room.join(student_tab)
    room.claim(broken, SECRET)
    wait_until(lambda: broken_tab.boards > 0, "the failing tab told")
    room.claim(teacher, SECRET)  # the failing tab is told of its role, and fails again
    wait_until(lambda: broken_tab.boards > 1, "the failing tab told of its role")
    for k, delta in enumerate((0.1, 0.2, 0.3), start=1):  # the board goes on for the others
        room.report(student, run(delta))
        wait_until(lambda k=k: teacher_tab.boards >= k, f"the instructor told of run {k}")
    assert any(f"{MISSED_NEWS}: RuntimeError: this tab cannot show the board" in line
               for line in log)


def test_a_setting_sent_reaches_the_tabs_after_one_that_fails(room, log) -> None:
    teacher = room.join(Tab())
    first, broken, last = Tab(), BrokenTab(), Tab()
    for tab in (first, broken, last):
        room.join(tab)
    room.claim(teacher, SECRET)
    assert room.send(teacher, with_delta(0.2), "δ = 0.2") == 3
    assert [len(tab.settings) for tab in (first, broken, last)] == [1, 1, 1]
    assert any(f"{MISSED_NEWS}: RuntimeError: this tab cannot load the setting" in line
               for line in log)


def test_settings_are_sent_at_most_every_send_gap(room, clock) -> None:
    student_tab = Tab()
    teacher, _ = room.join(Tab()), room.join(student_tab)
    room.claim(teacher, SECRET)
    assert room.send(teacher, with_delta(0.2), "δ = 0.2") == 1
    clock.now += 0.9 * SEND_GAP_S
    with pytest.raises(TooSoonError):  # each is a load and a run in every tab
        room.send(teacher, with_delta(0.3), "δ = 0.3")
    assert room.setting() == with_delta(0.2)
    clock.now += 0.1 * SEND_GAP_S
    assert room.send(teacher, with_delta(0.3), "δ = 0.3") == 1
    assert [what for _, what in student_tab.settings] == ["δ = 0.2", "δ = 0.3"]
