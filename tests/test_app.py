"""In-process tests of the explorer's state: controls, re-simulation and per-tab isolation."""

from __future__ import annotations

import dataclasses
import html
import io
import itertools
import json
import math
import re
import threading
import time
import types
import typing
import warnings
import zipfile
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest
import viser
from cli_run import run_flexarm
from html_page import Page
from viser_client import ViserTab
from waiting import wait_until

import flexarm_core as fc
from app import style
from app.chart_data import CHARTS
from app.explorer import playback as playback_module
from app.explorer.charts import OFF_CHART, nice_range, phase_curves, phase_data, with_marker
from app.explorer.class_tab import PATHS as CLASS_PATHS
from app.explorer.classroom import Classroom
from app.explorer.compare import default_label
from app.explorer.controls import NO_CHOICE, PARAMS
from app.explorer.lessons_tab import NO_LESSON, lesson_label
from app.explorer.outbound import MAX_UNREAD_BYTES, one_wakeup, tab_updates
from app.explorer.playback import FAILED_TICKS, FRAME_S, PLAYBACK_SHARE, PlaybackClock
from app.explorer.player import MAGNIFICATION_LABEL, SPEED_LABEL, TIME_LABEL
from app.explorer.results_text import comparison_markdown, max_error, metrics_markdown
from app.explorer.scene import PLANE_Z, fit_between_panels, fitted_view, starting_view
from app.explorer.session import CHECK_S, SETTLED_S, Session
from app.explorer.typed_numbers import shown_number
from app.explorer.unchecked import move_unchecked, set_unchecked
from app.explorer.viser_lookups import share_viser_lookups
from app.files import CSV_COLUMNS
from app.labels import MAX_LABEL_CHARS, clean_label, download_name, file_safe
from app.lessons import Lesson, find_lesson, lessons, measure
from app.ports import free_port
from app.runs import MAX_KEPT, KeptRun
from app.units import PAPER, SI
from flexarm_core.config import allowed_text, field_metadata
from flexarm_core.model import beam_points

WAIT_S = 30.0


@pytest.fixture(scope="module")
def executor() -> Iterator[ThreadPoolExecutor]:
    with ThreadPoolExecutor(max_workers=2) as pool:
        yield pool


@pytest.fixture(scope="module")
def playback() -> PlaybackClock:
    return PlaybackClock()


@pytest.fixture
def simulations(monkeypatch: pytest.MonkeyPatch) -> list[fc.Config]:
    """Every config the app simulates, in order."""
    seen: list[fc.Config] = []
    real = fc.simulate

    def counting(config: fc.Config, budget: fc.RunBudget | None = None) -> fc.SimResult:
        seen.append(config)
        return real(config, budget)

    monkeypatch.setattr(fc, "simulate", counting)
    return seen


class RunLog:
    """Every config the app simulates, in order, and the most runs ever in progress at once."""

    def __init__(self) -> None:
        self.configs: list[fc.Config] = []
        self.active = self.most_at_once = 0
        self.lock = threading.Lock()


@pytest.fixture
def run_log(monkeypatch: pytest.MonkeyPatch) -> RunLog:
    log, real = RunLog(), fc.simulate

    def logged(config: fc.Config, budget: fc.RunBudget | None = None) -> fc.SimResult:
        with log.lock:
            log.configs.append(config)
            log.active += 1
            log.most_at_once = max(log.most_at_once, log.active)
        try:
            return real(config, budget)
        finally:
            with log.lock:
                log.active -= 1

    monkeypatch.setattr(fc, "simulate", logged)
    return log


class HeldRuns:
    """After `hold()`, every run signals `started` and waits for `release` before simulating."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.monkeypatch = monkeypatch
        self.started, self.release = threading.Event(), threading.Event()

    def hold(self) -> None:
        real = fc.simulate

        def held(config: fc.Config, budget: fc.RunBudget | None = None) -> fc.SimResult:
            self.started.set()
            self.release.wait(WAIT_S)
            return real(config, budget)

        self.monkeypatch.setattr(fc, "simulate", held)


@pytest.fixture
def held_runs(monkeypatch: pytest.MonkeyPatch) -> Iterator[HeldRuns]:
    """Runs that wait for the test (released at the latest when it ends). Ask for it after
    new_session, so it is released before the sessions are waited for."""
    held = HeldRuns(monkeypatch)
    yield held
    held.release.set()


@pytest.fixture
def new_session(executor: ThreadPoolExecutor,
                playback: PlaybackClock) -> Iterator[Callable[..., Session]]:
    """Makes sessions, each on its own in-process viser server (whose GUI and scene stand in
    for one tab's), on a free loopback port; in a class if given one."""
    servers: list[viser.ViserServer] = []
    sessions: list[Session] = []

    def make(classroom: Classroom | None = None) -> Session:
        servers.append(viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False))
        sessions.append(Session(servers[-1], "paper", executor, playback,
                                classroom=classroom))
        wait_idle(sessions[-1])
        return sessions[-1]

    yield make
    for session in sessions:
        wait_idle(session)
        session.close()
    for server in servers:
        server.stop()


def wait_idle(session: Session) -> None:
    """Until no run is queued or in progress (bounded)."""
    wait_until(lambda: not session.runs.running and (session.result is not None
                                                or session.run_error is not None),
               "the session to finish its run")


def status_text(session: Session) -> str:
    return session.controls.status.content


def shown_status(session: Session) -> str:
    """The status line as the tab shows it (tags dropped, entities decoded)."""
    return html.unescape(re.sub(r"<[^>]+>", "", session.controls.status.content))


def kept_of(session: Session) -> tuple[KeptRun, ...]:
    """The runs the tab keeps to compare, oldest first."""
    return session.kept_runs.kept


def click(button: viser.GuiButtonHandle) -> None:
    """As a click in the tab: the button's callbacks run at once."""
    button.value = True


def set_delta(session: Session, delta: float) -> None:
    session.controls.params["maneuver.delta"].value = delta
    wait_idle(session)


def test_every_parameter_has_a_control_with_the_allowed_range(new_session) -> None:
    session = new_session()
    preset = fc.load_preset("paper")
    assert set(session.controls.params) == {p.path for p in PARAMS}
    for param in PARAMS:
        handle = session.controls.params[param.path]
        meta = field_metadata(param.path)
        assert handle.value == fc.get_path(preset, param.path), param.path
        if "choices" in meta:
            assert allowed_text(meta) in handle.hint, param.path
            assert tuple(handle.options) == meta["choices"]
            continue
        typed = session.controls.typed[param.path]  # a number is typed as text
        assert allowed_text(meta) in typed.hint, param.path
        assert float(typed.value) == handle.value, param.path
        if isinstance(handle, viser.GuiSliderHandle):
            for end in (handle.min, handle.max):  # both slider ends are valid values
                fc.replace_path(preset, param.path, end)
        else:  # the hidden control holding the value: the text box is what the tab shows
            assert not handle.visible, param.path
    assert session.controls.magnification.min == 1
    assert session.controls.magnification.max == 100
    assert (session.controls.speed.min, session.controls.speed.max) == (0.1, 2.0)


def test_one_change_runs_one_simulation(new_session, simulations) -> None:
    session = new_session()
    assert len(simulations) == 1
    session.controls.params["maneuver.delta"].value = 0.2
    wait_idle(session)
    assert len(simulations) == 2
    assert simulations[-1].maneuver.delta == 0.2
    assert session.result is not None and session.result.config.maneuver.delta == 0.2
    assert "tf = 1.3" in session.controls.metrics.content
    assert session.controls.time.max == pytest.approx(session.result.t[-1])


def test_changes_during_a_run_coalesce_into_a_final_run(new_session, simulations,
                                                        held_runs) -> None:
    session = new_session()
    held_runs.hold()
    delta = session.controls.params["maneuver.delta"]
    delta.value = 0.11
    assert held_runs.started.wait(WAIT_S)  # that run is in progress...
    for value in np.linspace(0.12, 0.3, 19):  # ...while the slider is dragged on
        delta.value = float(value)
    held_runs.release.set()
    wait_idle(session)
    assert len(simulations) == 3  # the first, the one in progress, one of the final value
    assert simulations[-1].maneuver.delta == pytest.approx(0.3)
    assert session.result.config.maneuver.delta == pytest.approx(0.3)


def test_a_typed_value_beyond_a_sliders_span_widens_it(new_session) -> None:
    session = new_session()
    delta = session.controls.params["maneuver.delta"]
    assert delta.max == 0.5
    delta.value = 1.0  # valid: the allowed range is [0, 10] s
    wait_idle(session)
    assert delta.max == 1.0 and delta.value == 1.0
    assert session.result.config.maneuver.delta == 1.0


def test_an_invalid_value_names_the_field_and_keeps_the_last_result(new_session,
                                                                    simulations) -> None:
    session = new_session()
    good = session.result
    session.controls.params["arm.link1.EI"].value = -1.0
    wait_idle(session)
    assert "arm.link1.EI: must be in (0, 1e+09] N m^2, got -1.0" in status_text(session)
    assert session.result is good and len(simulations) == 1
    session.controls.params["arm.link1.EI"].value = 9.35
    wait_idle(session)
    assert "Simulated in" in status_text(session) and len(simulations) == 2


def test_a_value_that_fits_only_with_another_runs_once_that_one_changes(new_session,
                                                                         simulations) -> None:
    session = new_session()
    session.controls.params["arm.link1.hub_radius"].value = 0.6  # beyond the 0.5 m link
    wait_idle(session)
    assert "arm.link1.hub_radius: must be less than arm.link1.length" in status_text(session)
    session.controls.params["maneuver.delta"].value = 0.2  # still refused: nothing runs
    wait_idle(session)
    assert "arm.link1.hub_radius" in status_text(session) and len(simulations) == 1
    session.controls.params["arm.link1.length"].value = 1.0
    wait_idle(session)
    assert "hub_radius" not in status_text(session) and len(simulations) == 2  # it ran
    link1 = simulations[-1].arm.link1
    assert (link1.hub_radius, link1.length) == (0.6, 1.0)
    assert simulations[-1].maneuver.delta == 0.2


def test_an_unreachable_target_is_reported(new_session) -> None:
    session = new_session()
    good = session.result
    session.controls.params["maneuver.target_deg[0]"].value = 170.0
    session.controls.params["maneuver.target_deg[1]"].value = 170.0
    wait_idle(session)
    assert "cannot reach the target" in status_text(session)
    assert session.result is good
    session.controls.params["maneuver.reference"].value = "joint"
    wait_idle(session)
    assert session.result.config.maneuver.target_deg == (170.0, 170.0)
    assert "Simulated in" in status_text(session)


def test_an_unexpected_failure_is_shown_and_the_session_goes_on(new_session,
                                                                monkeypatch) -> None:
    session = new_session()
    good = session.result

    def broken(config: fc.Config, budget: fc.RunBudget | None = None) -> fc.SimResult:
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(fc, "simulate", broken)
    session.controls.params["maneuver.delta"].value = 0.2
    wait_idle(session)
    assert "ZeroDivisionError" in status_text(session) and session.result is good
    monkeypatch.undo()
    session.controls.params["maneuver.delta"].value = 0.25
    wait_idle(session)
    assert session.result.config.maneuver.delta == 0.25


def test_sessions_are_independent(new_session) -> None:
    first, second = new_session(), new_session()
    second_result = second.result
    first.controls.params["maneuver.delta"].value = 0.3
    first.controls.params["controller.kind"].value = "open-loop"
    wait_idle(first)
    assert first.result.config.maneuver.delta == 0.3
    assert second.controls.params["maneuver.delta"].value == 0.1
    assert second.config.controller.kind == "tracking"
    assert second.result is second_result
    assert first.controls.metrics.content != second.controls.metrics.content


def test_a_dragging_session_does_not_hold_the_pool(new_session, monkeypatch) -> None:
    first, second, third = new_session(), new_session(), new_session()  # the pool has two
    draggers = (first, second)
    dragging = threading.Event()
    dragging.set()
    values = itertools.cycle(np.linspace(0.11, 0.4, 30))
    real = fc.simulate

    def simulate_while_dragging(config: fc.Config,
                                budget: fc.RunBudget | None = None) -> fc.SimResult:
        if dragging.is_set():  # each run of a dragged slider ends with a newer value waiting
            for session in draggers:
                session.controls.params["maneuver.delta"].value = float(next(values))
        return real(config, budget)

    monkeypatch.setattr(fc, "simulate", simulate_while_dragging)
    try:
        for session in draggers:
            session.controls.params["maneuver.delta"].value = float(next(values))
        third.controls.params["maneuver.delta"].value = 0.2
        wait_until(lambda: third.result.config.maneuver.delta == 0.2,
                   "a waiting session to get a worker", timeout_s=10.0)
        assert all(session.runs.running for session in draggers)  # still dragging meanwhile
    finally:
        dragging.clear()
    for session in draggers:
        wait_idle(session)


class HandClock:
    """Stands in for the PlaybackClock: the test ticks its sessions itself, at the times it
    chooses."""

    def __init__(self) -> None:
        self.sessions: list[Session] = []

    def add(self, session: Session) -> None:
        self.sessions.append(session)

    def remove(self, session: Session) -> None:
        if session in self.sessions:
            self.sessions.remove(session)


class HeldConnection:
    """Stands in for a tab's connection: as much unread as the test says; closes recorded."""

    def __init__(self) -> None:
        self.waiting = 0
        self.closed: list[str] = []

    def unread(self) -> int:
        return self.waiting

    def close(self, reason: str) -> None:
        self.closed.append(reason)


def test_a_tab_that_reads_nothing_it_is_sent_gets_one_download_then_is_closed(
        executor, monkeypatch) -> None:
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    connection = HeldConnection()
    session = Session(server, "paper", executor, HandClock(), connection=connection)
    try:
        wait_idle(session)
        files = sent_files(session, monkeypatch)
        click(session.controls.data)
        wait_idle(session)
        assert len(files) == 1
        connection.waiting = len(files[0][1])  # none of it read yet
        click(session.controls.data)
        wait_idle(session)
        assert len(files) == 1 and "the last download is still on its way" in shown_status(
            session)
        session.tick(CHECK_S, FRAME_S)
        assert not connection.closed  # the file itself may wait to be read
        connection.waiting += MAX_UNREAD_BYTES + 1  # and more besides: the tab reads nothing
        session.tick(2 * CHECK_S, FRAME_S)
        assert connection.closed and "not read" in connection.closed[0]
    finally:
        session.close()
        server.stop()


def test_only_a_settled_result_is_passed_on(executor) -> None:
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    passed_on: list[fc.SimResult] = []
    session = Session(server, "paper", executor, HandClock(), on_result=passed_on.append)
    try:
        wait_idle(session)
        for value in np.linspace(0.11, 0.2, 10):  # a drag: each result replaced too soon
            session.controls.params["maneuver.delta"].value = float(value)
            wait_idle(session)
            session.tick(session.installed_at + SETTLED_S / 2, FRAME_S)
        assert not passed_on
        session.tick(session.installed_at + SETTLED_S, FRAME_S)  # the last one stays
        assert passed_on and passed_on[-1] is session.result
        assert passed_on[-1].config.maneuver.delta == 0.2
        assert len(passed_on) == 1  # the one the drag ended on, not those replaced sooner
    finally:
        session.close()
        server.stop()


def test_a_preset_loads_every_value_with_one_run(new_session, simulations) -> None:
    session = new_session()
    session.controls.params["maneuver.delta"].value = 0.3
    wait_idle(session)
    runs = len(simulations)
    session.controls.preset.value = "de-luca-siciliano-1991"
    wait_idle(session)
    expected = fc.load_preset("de-luca-siciliano-1991")
    assert len(simulations) == runs + 1
    assert simulations[-1] == expected
    assert session.controls.params["arm.link1.hub_inertia"].value == 0.1
    assert session.controls.params["maneuver.delta"].value == expected.maneuver.delta


def test_closing_a_session_mid_run_drops_its_result(new_session, held_runs,
                                                    playback) -> None:
    session = new_session()
    good = session.result
    held_runs.hold()
    session.controls.params["maneuver.delta"].value = 0.2
    assert held_runs.started.wait(WAIT_S)
    session.close()
    held_runs.release.set()
    wait_idle(session)
    assert session.result is good
    assert session not in playback.sessions  # no longer animated


@pytest.mark.parametrize(("label", "text", "value"), [
    (SPEED_LABEL, "1e0", 1.0), (SPEED_LABEL, "0,25", 0.25), (MAGNIFICATION_LABEL, "5E1", 50),
    (TIME_LABEL, ".5", 0.5)])
def test_a_playback_number_is_taken_as_typed(new_session, label: str, text: str,
                                             value: float) -> None:
    """The speed, the time and the magnification are typed into boxes read as typed, not as a
    browser's number box reads them; the time typed pauses playback there."""
    session = new_session()
    session.player.typed.boxes[label].value = text
    assert session.player.sliders[label].value == value
    assert session.player.typed.boxes[label].value == text  # as typed: it spells the value
    if label == TIME_LABEL:
        assert session.player.t_now == 0.5 and not session.player.playing


@pytest.mark.parametrize(("label", "text", "message"), [
    (SPEED_LABEL, "1e9", "Speed [×]: must be a number in [0.1, 2], got 1e+09"),
    (SPEED_LABEL, "abc", "Speed [×]: 'abc' is not a number"),
    (MAGNIFICATION_LABEL, "2.5", "Deflection ×: must be an integer in [1, 100], got 2.5"),
    (TIME_LABEL, "-1", "Time [s]: must be a number in [0, 3.2"),  # the run's 3.225 s
])
def test_playback_text_that_is_no_allowed_number_is_refused_and_the_box_shows_the_value(
        new_session, label: str, text: str, message: str) -> None:
    session = new_session()
    player = session.player
    player.set_playing(False)  # (the time's box moves while playing)
    slider, box = player.sliders[label], player.typed.boxes[label]
    wait_until(lambda: not player.redraw and player.time.value == round(player.t_now, 3),
               "the pause drawn")
    before = slider.value
    box.value = text
    wait_until(lambda: message in shown_status(session), f"{text!r} refused")
    assert slider.value == before
    wait_until(lambda: box.value == shown_number(before), "the box showing the value in effect")


def test_the_times_box_shows_the_time_once_paused_and_is_empty_while_playing(
        new_session) -> None:
    session = new_session()
    player, box = session.player, session.player.typed.boxes[TIME_LABEL]
    assert player.playing and box.value == ""
    player.set_playing(False)
    wait_until(lambda: not player.redraw and box.value == shown_number(player.time.value),
               "the box showing the time paused at")
    assert float(box.value) == pytest.approx(player.t_now, abs=5e-4)
    player.set_playing(True)
    wait_until(lambda: box.value == "", "the box emptied as playback goes on")


def test_playback_advances_loops_and_pauses(new_session, playback) -> None:
    session = new_session()
    c = session.controls
    c.speed.value = 2.0
    start = session.player.t_now
    wait_until(lambda: session.player.t_now != start, "playback to move on")
    assert session.player.t_now != start  # playing by default
    frames = FakeSession(0.0)  # ticked after the session in each of the clock's rounds
    playback.add(frames)
    try:
        session.player.toggle_play()
        seen = len(frames.ticks)
        # Once `frames` is ticked again, a round that began before the pause is over.
        wait_until(lambda: len(frames.ticks) > seen, "the clock's next round")
        paused_at, seen = session.player.t_now, len(frames.ticks)
        wait_until(lambda: len(frames.ticks) >= seen + 3, "three rounds paused")
    finally:
        playback.remove(frames)
    assert session.player.t_now == paused_at and c.play.label == "Play"
    session.player.toggle_play()
    assert c.play.label == "Pause"


def test_other_sessions_keep_playing_while_one_runs(new_session, held_runs) -> None:
    runner, watcher = new_session(), new_session()
    held_runs.hold()
    runner.controls.params["maneuver.delta"].value = 0.2
    assert held_runs.started.wait(WAIT_S)
    before = watcher.player.t_now
    wait_until(lambda: watcher.player.t_now != before, "the other session's playback to move on")
    assert runner.runs.running and watcher.player.t_now != before


class FakeSession:
    """Stands in for a Session on a PlaybackClock: each tick takes `cost` seconds, and the
    first `fails` ticks raise."""

    def __init__(self, cost: float, fails: int = 0) -> None:
        self.cost, self.fails = cost, fails
        self.ticks: list[tuple[float, float]] = []  # (now, dt)
        self.told: list[tuple[str | None, str]] = []  # what its status line was told

    def tick(self, now: float, dt: float) -> None:
        self.ticks.append((now, dt))
        time.sleep(self.cost)
        if len(self.ticks) <= self.fails:
            raise ValueError("a broken session")

    def tell(self, kind: str | None, text: str = "") -> None:
        self.told.append((kind, text))


def test_under_load_the_playback_clock_draws_fewer_frames_in_real_time() -> None:
    # How many frames a second it draws, idle and under load, is `make bench`'s to measure
    # (bench.py, the playback clock rows); here, what holds however slow the machine is.
    clock = PlaybackClock()
    light = FakeSession(0.0)
    clock.add(light)
    wait_until(lambda: len(light.ticks) >= 10, "ten frames")
    assert min(dt for _, dt in list(light.ticks)) >= FRAME_S - 1e-6  # 30 a second at most
    heavy = [FakeSession(0.01) for _ in range(4)]  # a round of ticks now takes 40 ms or more
    for session in heavy:
        clock.add(session)
    wait_until(lambda: len(heavy[-1].ticks) >= 8, "eight frames under load")  # still animating
    ticks = list(heavy[-1].ticks)  # each after a round that drew all four (a copy: it goes on)
    # The rest of the time is left to everything else: a round's 40 ms are PLAYBACK_SHARE of
    # the time to the next at most.
    assert min(dt for _, dt in ticks[1:]) >= 4 * 0.01 / PLAYBACK_SHARE - 1e-6
    assert len(ticks) >= 8
    dts = [dt for _, dt in ticks[1:]]
    assert sum(dts) == pytest.approx(ticks[-1][0] - ticks[0][0], rel=1e-9)  # real time
    for session in (light, *heavy):
        clock.remove(session)


def test_a_late_wake_up_delays_one_round_of_frames_not_the_ones_after(monkeypatch) -> None:
    """On a busy server the clock's thread wakes late (it waits for the interpreter's lock):
    here every sleep ends 5 ms after it should, by the clock's own time. Each round is still
    drawn for its due time, FRAME_S after the last, so frames keep FRAME_S apart on screen
    instead of each late wake-up pushing all the later ones back."""
    late = 0.005

    class LateTime:  # a time of each thread's own (other tests' clocks go on beside)
        def __init__(self) -> None:
            self.now: dict[int, float] = {}

        def perf_counter(self) -> float:
            return self.now.setdefault(threading.get_ident(), 100.0)

        def sleep(self, seconds: float) -> None:
            self.now[threading.get_ident()] = self.perf_counter() + seconds + late
            time.sleep(0.001)  # (the test's own thread goes on meanwhile)

    monkeypatch.setattr(playback_module, "time", LateTime())
    clock = PlaybackClock()
    tab = FakeSession(0.0)
    clock.add(tab)
    wait_until(lambda: len(tab.ticks) >= 20, "twenty frames")
    clock.remove(tab)
    ticks = list(tab.ticks)
    assert [dt for _, dt in ticks[1:]] == pytest.approx([FRAME_S] * (len(ticks) - 1), abs=1e-9)
    assert [b - a for (a, _), (b, _) in itertools.pairwise(ticks)] == pytest.approx(
        [FRAME_S] * (len(ticks) - 1), abs=1e-9)


def test_the_playback_clock_draws_each_round_of_every_tab_in_one_block() -> None:
    """The clock's each_round (one_wakeup in the explorer) holds a whole round: every tab's
    frame of a round is drawn inside one block of it."""
    rounds: list[list[int]] = []  # the tabs drawn in each block, by their number

    @contextmanager
    def each_round() -> Iterator[None]:
        rounds.append([])
        yield
        rounds[-1].append(-1)  # the block's end

    class Tab(FakeSession):
        def __init__(self, number: int) -> None:
            super().__init__(0.0)
            self.number = number

        def tick(self, now: float, dt: float) -> None:
            super().tick(now, dt)
            rounds[-1].append(self.number)

    clock = PlaybackClock(each_round)
    tabs = [Tab(0), Tab(1)]
    for tab in tabs:
        clock.add(tab)
    wait_until(lambda: len(tabs[1].ticks) >= 5, "five frames of both")
    drawn = [list(tabs) for tabs in list(rounds)]  # (as they are now: the clock goes on)
    for tab in tabs:
        clock.remove(tab)
    whole = [tabs for tabs in drawn if tabs[-1:] == [-1]]  # (the last may be under way)
    both = whole[[1 in tabs for tabs in whole].index(True):]  # (tab 1 came a round later?)
    assert len(both) >= 4
    assert all(tabs == [0, 1, -1] for tabs in both)


def test_a_failing_tick_costs_its_tab_a_frame_and_failing_ones_its_playback(capsys) -> None:
    clock = PlaybackClock()
    light, hiccup, broken = FakeSession(0.0), FakeSession(0.0, fails=1), FakeSession(0.0, 10**9)
    for session in (light, hiccup, broken):
        clock.add(session)
    wait_until(lambda: broken.told, "the broken session's tab to be told")
    # One that fails now and then is animated on, and its tab is told nothing.
    assert len(hiccup.ticks) > 1 and hiccup in clock.sessions and hiccup.told == []
    # One that keeps failing is stopped after FAILED_TICKS in a row, and says so.
    assert broken not in clock.sessions and len(broken.ticks) == FAILED_TICKS
    assert broken.told == [("error", "Playback stopped: ValueError: a broken session. The rest "
                                     "of this tab still works; reload the page to play again.")]
    err = capsys.readouterr().err
    assert err.count("Traceback") == 2  # once for each failing session, not once a frame
    assert f"a tab's playback stopped after {FAILED_TICKS} failed frames" in err
    count = len(light.ticks)
    wait_until(lambda: len(light.ticks) > count, "the others' next frame")
    assert light.told == []  # the others go on
    for session in (light, hiccup):
        clock.remove(session)


class TabConnection:
    """Stands in for a tab's connection (outbound.Connection): open, or gone."""

    def __init__(self, open_: bool) -> None:
        self.open = open_

    def unread(self) -> int:
        return 0

    def is_open(self) -> bool:
        return self.open

    def close(self, reason: str) -> None:
        raise AssertionError(f"the tab was closed: {reason}")


@pytest.mark.parametrize("connected", [True, False])
def test_a_tab_whose_frames_fail_says_so_and_still_runs(executor, playback, monkeypatch,
                                                        connected: bool) -> None:
    """viser raises RuntimeError for a tab that has closed; from a tab still connected, a
    fault must not end its session (which would leave the tab open and dead)."""
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    session = Session(server, "paper", executor, playback,
                      connection=TabConnection(connected))  # type: ignore[arg-type]
    try:
        wait_idle(session)

        def broken(*args: Any) -> None:
            raise RuntimeError("the arm cannot be drawn")

        monkeypatch.setattr(session.player.arm, "draw", broken)
        session.player.request_redraw()
        if not connected:  # the tab has gone: its session ends
            wait_until(lambda: session.closed, "the session to end")
            assert session not in playback.sessions
            return
        wait_until(lambda: "Playback stopped" in shown_status(session), "the tab to say so")
        assert shown_status(session).startswith(
            "Playback stopped: RuntimeError: the arm cannot be drawn. The rest of this tab "
            "still works; reload the page to play again.")
        assert not session.closed and session not in playback.sessions
        set_delta(session, 0.3)  # its runs go on
        assert session.result.config.maneuver.delta == 0.3
        assert f"tf = {session.result.metrics.tf_s:.4f} s" in session.controls.metrics.content
    finally:
        session.close()
        server.stop()


def test_frequencies_update_with_the_arm(new_session) -> None:
    session = new_session()
    before = session.controls.frequencies.content
    assert "3.16, 11.8 Hz" in before  # the paper preset's link 1 (metrics agree)
    session.controls.params["arm.link2.tip_mass"].value = 0.5
    assert session.controls.frequencies.content != before


def test_the_marker_is_a_vertical_stroke_at_the_playback_time() -> None:
    t = np.linspace(0.0, 1.0, 11)
    y = 2 * t
    x, y_marked, marker = with_marker(t, [y], 0.35)
    at = int(np.searchsorted(x, np.float32(0.35)))
    assert x.dtype == np.float32  # (what the browser is sent: half of float64's bytes)
    assert np.all(np.diff(x) >= 0) and list(x[at:at + 3]) == [np.float32(0.35)] * 3
    assert np.allclose(y_marked[at:at + 3], 0.7)
    assert marker[at + 1] > 1.0 and np.count_nonzero(marker != OFF_CHART) == 1


def test_the_arm_drawn_is_the_run_at_the_time_the_slider_shows(executor) -> None:
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    session = Session(server, "paper", executor, HandClock())
    try:
        wait_idle(session)
        result, player, arm = session.result, session.player, session.player.arm

        def tip(index: int) -> np.ndarray:
            """Where the run has the payload at a sample, its deflections magnified."""
            q = result.q[index].copy()
            q[2:] *= player.magnification.value
            return beam_points(result.model, q)[1][-1]

        def drawn_at(index: int) -> bool:
            return bool(np.allclose(arm.payload.position, [*tip(index), PLANE_Z], atol=1e-12)
                        and np.allclose(arm.beams.points[-1, 1], arm.payload.position))

        now, shown = 0.0, []
        for _ in range(40):  # playing
            now += FRAME_S
            session.tick(now, FRAME_S)
            t = player.time.value  # in whole milliseconds: the sample drawn is one beside it
            near = int(np.searchsorted(result.t, t)) + np.arange(-1, 2)
            assert any(drawn_at(i) for i in near if 0 <= i < len(result.t))
            shown.append(t)
        assert np.all(np.diff(shown) > 0)
        player.set_playing(False)
        for t in (0.0, 0.4567, float(result.t[-1])):  # paused at a time: its sample exactly
            player.t_now = t
            player.request_redraw()
            now += FRAME_S
            session.tick(now, FRAME_S)
            assert drawn_at(int(np.searchsorted(result.t, t)))
    finally:
        session.close()
        server.stop()


def test_updates_sent_unchecked_reach_the_tab_as_their_setters_send_them() -> None:
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    seen: list[dict] = []
    try:
        lines = server.scene.add_line_segments("/lines", np.zeros((2, 2, 3)), (0, 0, 0))
        ball = server.scene.add_icosphere("/ball", 0.1, (0, 0, 0))
        def positions() -> list[list[float]]:
            return [m["position"] for m in seen if m["type"] == "SetPositionMessage"
                    and m["name"] == "/ball"]

        with ViserTab(f"http://127.0.0.1:{server.get_port()}", on_message=seen.append):
            wait_until(lambda: any(m.get("name") == "/ball" for m in seen), "the scene")
            lines.points = np.full((2, 2, 3), 0.5)  # the setters
            ball.position = (0.4, 0.5, 0.6)
            wait_until(lambda: positions()[-1:] == [[0.4, 0.5, 0.6]], "the setter's position")
            points = np.ones((2, 2, 3), np.float32)
            set_unchecked(lines, "points", points)
            move_unchecked(ball, np.array([0.1, 0.2, 0.3]))
            wait_until(lambda: positions()[-1:] == [[0.1, 0.2, 0.3]], "the position sent")
        updates = [m for m in seen if m["type"] == "SceneNodeUpdateMessage"]
        assert [(m["name"], list(m["updates"])) for m in updates] == [("/lines", ["points"])] * 2
        assert np.array_equal(lines.points, points)  # the handle holds what the tab was sent
        assert np.array_equal(ball.position, [0.1, 0.2, 0.3])
        ball.remove()
        with pytest.raises(RuntimeError):  # as the setter does for a tab that has closed
            move_unchecked(ball, np.zeros(3))
    finally:
        server.stop()


def test_a_round_of_updates_to_every_tab_reaches_each_when_it_ends() -> None:
    """one_wakeup (the playback clock's round): each tab's updates made inside, in a block of
    its own as a frame is (tab_updates), go out when it ends, with nothing else to wake viser's
    loop: each tab's buffer is held from its first update to the round's end. Each
    round is made once both tabs' senders wait for a message (a sender still in its short
    wait after the last one would pick the updates up without being woken); without the
    wake-up they would leave at the websocket's next keep-alive ping, 20 s on."""
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    seen: list[list[dict]] = [[], []]
    url = f"http://127.0.0.1:{server.get_port()}"
    try:
        with ViserTab(url, on_message=seen[0].append), ViserTab(url, on_message=seen[1].append):
            wait_until(lambda: len(server.get_clients()) == 2, "two tabs")
            clients = list(server.get_clients().values())
            balls = [client.scene.add_icosphere("/ball", 0.1, (0, 0, 0)) for client in clients]
            buffers = [state.message_buffer for state in
                       server._websock_server._client_state_from_id.values()]

            def positions(tab: int) -> list[list[float]]:
                return [m["position"] for m in seen[tab] if m["type"] == "SetPositionMessage"]

            for round_ in range(1, 4):
                wait_until(lambda: all(b.message_event._waiters for b in buffers),
                           "both tabs' senders waiting for a message")
                with one_wakeup(server):
                    for ball, client in zip(balls, clients, strict=True):
                        with tab_updates(client, None, lambda: None):  # as a frame is drawn
                            ball.position = (0.1 * round_, 0.0, 0.0)
                    assert [b.atomic_counter for b in buffers] == [1, 1]  # held to the end
                assert [b.atomic_counter for b in buffers] == [0, 0]
                sent = [[0.1 * round_, 0.0, 0.0]]
                for tab in (0, 1):
                    wait_until(lambda tab=tab, sent=sent: positions(tab)[-1:] == sent,
                               f"round {round_}'s position in tab {tab}", timeout_s=10.0)
    finally:
        server.stop()


def test_viser_makes_its_icon_and_property_lookups_once(monkeypatch) -> None:
    """share_viser_lookups (what `serve` does first): controls get the icons and property
    types viser's own lookups give, the icons' zip is opened at most once for all of them, and
    the types of a kind of control are worked out once for every control of the kind."""
    icons = (viser.Icon.PLAYER_PLAY, viser.Icon.SEND, viser.Icon.TRASH, viser.Icon.QRCODE)
    with zipfile.ZipFile(viser._icons.ICONS_DIR / "tabler-icons.zip") as shipped:
        expected = {icon: shipped.read(f"{icon}.svg").decode("utf-8") for icon in icons}
    share_viser_lookups()
    opened: list[object] = []
    real_zip = zipfile.ZipFile
    monkeypatch.setattr(zipfile, "ZipFile",
                        lambda *args, **kwargs: opened.append(args) or real_zip(*args, **kwargs))
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        buttons = [server.gui.add_button(str(icon), icon=icon) for icon in icons]
        assert [b._impl.props._icon_html for b in buttons] == [expected[i] for i in icons]
        assert len(opened) <= 1
        kind = type(buttons[0]._impl.props)
        assert buttons[0]._prop_hints is buttons[1]._prop_hints  # worked out once
        assert buttons[0]._prop_hints == typing.get_type_hints(kind)
        buttons[0].disabled = True  # still checked and cast as viser does
        assert buttons[0].disabled is True
    finally:
        server.stop()


def test_paths_address_pairs_and_nested_fields() -> None:
    config = fc.replace_paths(fc.load_preset("paper"), {"maneuver.target_deg[1]": 12.0,
                                                         "arm.link2.EI": 2.0})
    assert config.maneuver.target_deg == (45.0, 12.0)
    assert config.arm.link2 == dataclasses.replace(fc.load_preset("paper").arm.link2, EI=2.0)
    assert field_metadata("maneuver.target_deg[0]")["unit"] == "deg"


def test_a_run_over_budget_is_refused_before_it_starts(new_session, simulations) -> None:
    session = new_session()
    good, runs = session.result, len(simulations)
    session.controls.params["maneuver.eta_ddot_max[1]"].value = 1e-8  # allowed, but tf ~ hours
    assert "maneuver.eta_ddot_max: tf would be" in status_text(session)
    assert session.result is good and len(simulations) == runs


# Comparing runs ------------------------------------------------------------------------------

def test_a_kept_run_is_labelled_by_what_differs_from_its_preset(new_session) -> None:
    session = new_session()
    compare = session.controls.compare
    assert compare.label.value == "paper preset"
    set_delta(session, 0.2)
    session.controls.params["controller.kind"].value = "open-loop"
    wait_idle(session)
    assert compare.label.value == "δ = 0.2, open-loop"
    click(compare.keep)
    (kept,) = kept_of(session)
    assert kept.label == "δ = 0.2, open-loop" and kept.result is session.result
    assert f"Kept “δ = 0.2, open-loop” (1 of {MAX_KEPT})." in shown_status(session)
    assert compare.kept.options == ("δ = 0.2, open-loop",) and not compare.remove.disabled
    click(compare.keep)  # the same run once more
    assert len(kept_of(session)) == 1 and "kept already" in shown_status(session)
    angles = [line["label"] for line in session.controls.plots.handles[0].series]
    assert "shoulder θ1" in angles and "δ = 0.2, open-loop: θ1" in angles  # named in short
    phase = [line["label"] for line in session.controls.plots.phases[0].series]
    assert "δ = 0.2, open-loop: θ1'" in phase
    header = session.controls.comparison.content.splitlines()[2]
    assert header.count("|") == 4  # the metric's name, the current run, the kept run
    assert "current: δ = 0\\.2, open\\-loop" in header


def test_a_typed_label_is_cleaned_limited_and_escaped(new_session) -> None:
    session = new_session()
    label = session.controls.compare.label
    assert session.refusals.screen(label, "x" * MAX_LABEL_CHARS)
    assert not session.refusals.screen(label, "x" * (MAX_LABEL_CHARS + 1))
    assert not session.refusals.screen(label, None)
    assert "Run label: must be text of at most 40 characters" in session.refusals.text(label,
                                                                                      None)
    label.value = "<img src=x>\n| *mine*\x00"
    click(session.controls.compare.keep)
    assert kept_of(session)[0].label == "<img src=x> | *mine*"
    table = session.controls.comparison.content
    assert "<img" not in table and "&lt;img src=x&gt; \\| \\*mine\\*" in table
    assert clean_label(" a\n\t b ") == "a b" and len(clean_label("y" * 99)) == MAX_LABEL_CHARS


def test_labels_name_the_downloaded_file() -> None:
    assert file_safe("δ = 0.2, open-loop") == "delta0.2-open-loop"
    assert file_safe("θ1 target = 60, g11 = 3") == "theta1-target60-g11-3"
    assert file_safe("../<script>") == "script"
    assert download_name("paper", "δ = 0.2, open-loop") == "flexarm-paper-delta0.2-open-loop.rrd"
    assert download_name("paper", None) == "flexarm-paper.rrd"
    # settings uploaded as "lab week 3" label their run so: the name once, not twice
    named = fc.replace_paths(fc.load_preset("paper"), {"name": "lab week 3"})
    assert download_name(named.name, default_label(named)) == "flexarm-lab-week-3.rrd"


def test_a_tab_keeps_at_most_eight_runs_removed_one_by_one_or_all(new_session) -> None:
    session = new_session()
    compare = session.controls.compare
    deltas = (0.12, 0.14, 0.16, 0.18, 0.22, 0.24, 0.26, 0.28)
    assert len(deltas) == MAX_KEPT == 8
    for delta in deltas:
        set_delta(session, delta)
        click(compare.keep)
    assert [k.label for k in kept_of(session)] == [f"δ = {delta:g}" for delta in deltas]
    assert len({k.color for k in kept_of(session)}) == MAX_KEPT
    angles = session.controls.plots.handles[0]
    assert len(angles.series) == 1 + 4 + 2 * MAX_KEPT + 1  # t, the run, 2 per kept run, now
    set_delta(session, 0.2)
    click(compare.keep)
    assert len(kept_of(session)) == MAX_KEPT
    assert f"Already {MAX_KEPT} kept runs" in shown_status(session)
    removed = kept_of(session)[1]
    compare.kept.value = removed.label
    click(compare.remove)
    assert removed.label not in compare.kept.options and len(kept_of(session)) == MAX_KEPT - 1
    assert f"Removed “{removed.label}”." in shown_status(session)
    click(compare.keep)  # there is room again; the removed run's colour is free again
    assert kept_of(session)[-1].label == "δ = 0.2" and kept_of(session)[-1].color == removed.color
    click(compare.clear)
    assert kept_of(session) == () and compare.kept.options == (NO_CHOICE,)
    assert compare.remove.disabled and compare.clear.disabled
    assert len(angles.series) == 1 + 4 + 1 and session.controls.comparison.content == ""


def test_kept_references_are_drawn_dashed_and_paler_when_asked_for(new_session) -> None:
    """"Show kept references": each kept run's reference angles (and torques and reference
    root moment) beside its measured series, in a paler dashed line of its colour, on the
    data of that run's reference; unticked, they go."""
    session = new_session()
    set_delta(session, 0.3)
    click(session.controls.compare.keep)
    kept = kept_of(session)[0]
    set_delta(session, 0.1)
    angles, torques, moment = session.controls.plots.handles[:3]

    def labels(chart: viser.GuiUplotHandle) -> list[str]:
        return [line.get("label") for line in chart.series]  # series 0 is the time axis

    assert "δ = 0.3: θ1 ref" not in labels(angles)
    session.controls.compare.show_references.value = True
    for chart, names in ((angles, ["θ1 ref", "θ2 ref"]), (torques, ["u1 ref", "u2 ref"]),
                         (moment, ["R ref"])):
        for name in names:
            assert f"δ = 0.3: {name}" in labels(chart), (name, labels(chart))
    series = angles.series[labels(angles).index("δ = 0.3: θ1 ref")]
    assert series["dash"] and series["stroke"] != style.hex_color(kept.color)  # dashed, paler
    t = np.asarray(angles.data[0])
    drawn = np.asarray(angles.data[labels(angles).index("δ = 0.3: θ1 ref")])
    marker = np.isin(t, t[1:][np.diff(t) == 0])  # (the playback marker's columns)
    inside = (t <= kept.result.t[-1]) & ~marker
    np.testing.assert_allclose(drawn[inside], np.degrees(np.interp(
        t[inside], kept.result.t, kept.result.theta_ref[:, 0])), rtol=1e-6, atol=1e-9)  # float32
    session.controls.compare.show_references.value = False
    assert not any(label.endswith(" ref") and label.startswith("δ = 0.3")
                   for label in labels(angles))


def test_a_run_too_long_to_keep_is_refused(new_session, monkeypatch) -> None:
    session = new_session()
    monkeypatch.setattr("app.explorer.compare.MAX_KEPT_BYTES", 100_000)
    click(session.controls.compare.keep)
    assert kept_of(session) == () and "too long to keep (1 MB of samples" in shown_status(session)


def test_compare_controllers_runs_each_kind_in_turn_and_keeps_them(new_session,
                                                                   run_log) -> None:
    session = new_session()
    deltas = (0.02, 0.04, 0.06, 0.08, 0.12, 0.14)  # room for two of the three compared
    assert len(deltas) == MAX_KEPT - 2
    for delta in deltas:
        set_delta(session, delta)
        click(session.controls.compare.keep)
    runs = len(run_log.configs)
    click(session.controls.compare.compare[0])  # "Compare controllers"
    wait_idle(session)
    compared = run_log.configs[runs:]
    assert [c.controller.kind for c in compared] == ["open-loop", "nontracking", "tracking"]
    assert all(c.maneuver == session.config.maneuver and c.arm == session.config.arm
               for c in compared)
    assert run_log.most_at_once == 1  # one after another
    assert [k.label for k in kept_of(session)] == [  # each with what else differs from the preset
        *(f"δ = {delta:g}" for delta in deltas[1:]), "δ = 0.14, open-loop",
        "δ = 0.14, nontracking", "δ = 0.14, tracking"]
    assert [k.result.config for k in kept_of(session)[-3:]] == compared
    assert f"replacing “δ = 0.02” to keep at most {MAX_KEPT}" in shown_status(session)
    assert session.result.config.controller.kind == "tracking"  # the current run stays
    session.controls.compare.show_arms.value = True  # each kept run's arm, on the clock
    wait_until(lambda: len(session.player.arm.kept) == MAX_KEPT, "the kept runs' arms drawn")
    assert [mesh.color for mesh in session.player.arm.kept] == [k.color for k in kept_of(session)]
    session.controls.compare.show_arms.value = False
    wait_until(lambda: not session.player.arm.kept, "the kept runs' arms gone")


def test_compare_references_and_shapers_keep_a_run_of_each(new_session, run_log) -> None:
    """"Compare references": the paper's, the joint and the minimum-time reference on the same
    arm, kept by name, the minimum-time one the fastest; "Compare shapers" then keeps none,
    ZV and ZVD, each shaped run longer by what its shaper adds, said in the metrics."""
    session = new_session()
    click(session.controls.compare.compare[1])  # "Compare references"
    wait_idle(session)
    assert [k.label for k in kept_of(session)] == ["paper reference", "joint reference",
                                               "minimum-time reference"]
    tf = {k.label: k.result.tf for k in kept_of(session)}
    assert tf["minimum-time reference"] < tf["paper reference"] < tf["joint reference"]
    assert "Compared references: kept paper reference" in shown_status(session)
    assert session.result.config.maneuver.reference == "paper"  # the current run stays
    session.controls.params["maneuver.reference"].value = "minimum-time"
    wait_idle(session)
    assert (f"**tf = {tf['minimum-time reference']:.4f} s** (paper: "
            f"{tf['paper reference']:.4f} s, joint: {tf['joint reference']:.4f} s)"
            in session.controls.metrics.content)
    click(session.controls.compare.clear)
    click(session.controls.compare.compare[2])  # "Compare shapers"
    wait_idle(session)
    shaped = {k.label.removeprefix("Reference = minimum-time, "): k.result  # (the run's)
              for k in kept_of(session)}
    assert [k.label for k in kept_of(session)] == [
        f"Reference = minimum-time, {label}" for label in ("no shaper", "ZV shaper",
                                                           "ZVD shaper")]
    for label in ("ZV shaper", "ZVD shaper"):
        m = shaped[label].metrics
        assert m.tf_s == pytest.approx(shaped["no shaper"].tf + m.shaping_s)
        assert f"shaper at {m.shaper_hz:.4g} Hz: +{m.shaping_s:.4f} s" in metrics_markdown(
            shaped[label])
    session.controls.params["maneuver.shaper"].value = "zvd"
    wait_idle(session)
    assert session.result.metrics.shaper_hz == shaped["ZVD shaper"].metrics.shaper_hz


def test_the_real_arm_tab_switches_and_warns(new_session) -> None:
    """A torque limit: the torque chart shows the commanded torque beyond the applied one and
    the status line warns; a sampling rate too slow for the paper's gains is a failed run in
    that tab, and the next value runs."""
    session = new_session()
    assert "Real arm" not in shown_status(session)
    session.controls.params["controller.torque_limit[0]"].value = 0.5
    wait_idle(session)
    result = session.result
    assert np.max(np.abs(result.torque[:, 0])) <= 0.5 + 1e-9
    assert np.max(np.abs(result.torque_commanded[:, 0])) > 0.6  # what the controller asked
    assert "Real arm: torque limits on" in shown_status(session)
    torques = session.controls.plots.handles[1]
    labels = [line.get("label") for line in torques.series]  # series 0 is the time axis
    commanded = np.asarray(torques.data[labels.index("u1 commanded")])
    applied = np.asarray(torques.data[labels.index("shoulder torque u1")])
    assert np.nanmax(np.abs(commanded)) > 0.6
    assert np.nanmax(np.abs(applied)) <= 0.5 + 1e-9
    session.controls.params["controller.sample_rate"].value = 100.0
    wait_idle(session)
    assert "controller.sample_rate" in shown_status(session) and session.result is result
    session.controls.params["controller.sample_rate"].value = 0.0
    wait_idle(session)
    assert session.result is not result and "Simulated in" in shown_status(session)


def test_the_comparison_says_what_each_measure_compares() -> None:
    paper = fc.load_preset("paper")
    runs = {kind: fc.simulate(fc.replace_path(paper, "controller.kind", kind))
            for kind in ("tracking", "nontracking", "open-loop")}
    held = runs["nontracking"]
    error, against = max_error(held)
    after = held.t >= held.tf
    expected = np.degrees(np.max(np.abs(held.theta[after] - np.radians((45.0, 30.0))), axis=0))
    assert against == "vs the held target, t ≥ tf" and error == pytest.approx(expected)
    assert error[0] < held.metrics.max_tracking_error_deg[0] / 1.5  # not the 45° still to go
    assert max_error(runs["tracking"])[1] == "vs the reference"
    # The feedback damps the modes; open loop leaves them ringing.
    tracking, open_loop = ((runs[k].metrics.vibration_energy_after_tf_j,
                            runs[k].metrics.residual_vibration_energy_j)
                           for k in ("tracking", "open-loop"))
    assert 0 < tracking[1] < open_loop[1] / 100
    kept = [KeptRun(kind, r, (0, 0, 0)) for kind, r in runs.items() if kind != "tracking"]
    table = comparison_markdown("tracking", runs["tracking"], kept)
    assert "max U [J] (weights depend on g13)" in table and "a2 = 1 − g13" in table
    assert "vs the held target, t ≥ tf" in table


class ReportedCamera:
    """A tab's camera as the server sees it: no pose (viser's AssertionError) until the tab
    reports one with its view's size, then its callbacks run."""

    position: np.ndarray
    look_at: np.ndarray

    def __init__(self) -> None:
        self.size: tuple[int, int] | None = None
        self.position, self.look_at = np.zeros(3), np.zeros(3)
        self.callbacks: list[Any] = []
        self.fov = math.radians(75.0)  # viser's vertical field of view

    @property
    def image_width(self) -> int:
        assert self.size is not None
        return self.size[0]

    @property
    def image_height(self) -> int:
        assert self.size is not None
        return self.size[1]

    def on_update(self, callback: Any) -> None:
        self.callbacks.append(callback)

    def report(self, width: int, height: int, pose: tuple[np.ndarray, np.ndarray]) -> None:
        self.size = (width, height)
        self.position, self.look_at = (np.array(v, dtype=np.float32) for v in pose)
        for callback in self.callbacks:
            callback(self)


def stepped_back(camera: ReportedCamera, start: tuple[np.ndarray, np.ndarray]) -> float:
    """How far back from the starting view's look-at point the camera is, as a multiple of
    the starting view's distance, asserting it is on the starting line of sight."""
    position, look_at = start
    away = camera.position - look_at
    scale = float(np.linalg.norm(away) / np.linalg.norm(position - look_at))
    np.testing.assert_allclose(camera.look_at, look_at, atol=1e-6)
    np.testing.assert_allclose(away / scale, position - look_at, atol=1e-6)
    return scale


@pytest.mark.parametrize("reported_first", [True, False])
def test_a_narrow_landscape_view_starts_further_back_whenever_its_size_comes(
        reported_first: bool) -> None:
    """A tab reports its whole window first, then, its panels docked, the 3D view between
    them (a projector's 1024 x 768 leaves 336 x 768, taller than wide): that view starts
    further back on the starting line of sight, whether the tab reported its starting view
    before its session was built or after, and again if its page sets the starting view once
    more; 1400 x 900 leaves 712 x 900, which starts where every tab does (the browser test
    sees the arm). A view the tab has turned stays."""
    arm = fc.load_preset("paper").arm
    position, look_at = starting_view(arm)
    turned = (position + np.array([0.3, 0.0, 0.0]), look_at)
    for window, view, far in (((1024, 768), (336, 768), (1.8, 2.0)),
                              ((1400, 900), (712, 900), (1.0, 1.0))):
        camera = ReportedCamera()
        client = types.SimpleNamespace(camera=camera)
        if reported_first:
            camera.report(*window, (position, look_at))
        fit_between_panels(client, arm, upright=False)
        if not reported_first:
            assert camera.size is None  # nothing yet
            camera.report(*window, (position, look_at))
        assert stepped_back(camera, (position, look_at)) == pytest.approx(1.0)
        # the view between the docked panels (before the tab has the view sent for its
        # window), its new pose, the page's start once more
        for pose in ((position, look_at), (camera.position, camera.look_at),
                     (position, look_at)):
            camera.report(*view, pose)
            assert far[0] - 1e-6 <= stepped_back(camera, (position, look_at)) <= far[1] + 1e-6
        camera.report(*view, turned)
        np.testing.assert_allclose(camera.position, turned[0], atol=1e-6)  # left as it is


@pytest.mark.parametrize("size", [(390, 844), (360, 740), (768, 1024)])
def test_an_upright_view_starts_further_back_on_the_same_line_of_sight(size) -> None:
    """A phone's or an upright tablet's view looks at the arm from the starting direction,
    from further back and aimed lower (the arm above a phone's control panel, left of a
    tablet's: the browser test sees it there), whenever the tab reports the starting view; a
    view the tab has turned stays."""
    arm = fc.load_preset("paper").arm
    position, look_at = starting_view(arm)
    camera = ReportedCamera()
    fit_between_panels(types.SimpleNamespace(camera=camera), arm, upright=True)
    for _ in range(2):  # its first pose, and the page's start once more
        camera.report(*size, (position, look_at))
        line = camera.look_at - camera.position
        start_line = look_at - position
        np.testing.assert_allclose(line / np.linalg.norm(line),
                                   start_line / np.linalg.norm(start_line), atol=1e-5)
        assert np.linalg.norm(line) > 1.2 * np.linalg.norm(start_line)
        assert not np.allclose(camera.look_at, look_at, atol=0.05)  # aimed elsewhere
    camera.report(*size, (camera.position, camera.look_at))  # its new pose: no change
    framed = camera.position.copy()
    camera.report(*size, (camera.position, camera.look_at))
    np.testing.assert_allclose(camera.position, framed, atol=1e-6)
    turned = (position + np.array([0.3, 0.0, 0.0]), look_at)
    camera.report(*size, turned)
    np.testing.assert_allclose(camera.position, turned[0], atol=1e-6)  # left as it is


def test_a_framed_view_is_framed_again_for_its_new_size() -> None:
    """A view still as it was framed gets the view for each new size the tab reports (its
    panels docked, its window resized, a phone turned); once turned, it is left as it is."""
    arm = fc.load_preset("paper").arm
    start = starting_view(arm)
    camera = ReportedCamera()
    fit_between_panels(types.SimpleNamespace(camera=camera), arm, upright=False)
    camera.report(1024, 768, start)  # the window, then the view between the docked panels
    camera.report(336, 768, (camera.position, camera.look_at))
    assert 1.8 < stepped_back(camera, start) < 2.0
    camera.report(712, 900, (camera.position, camera.look_at))  # the window made larger
    assert stepped_back(camera, start) == pytest.approx(1.0)
    camera.report(336, 768, (camera.position, camera.look_at))
    assert 1.8 < stepped_back(camera, start) < 2.0
    turned = (camera.position + np.array([0.3, 0.0, 0.0]), camera.look_at)
    camera.report(336, 768, turned)
    camera.report(712, 900, turned)
    np.testing.assert_allclose(camera.position, turned[0], atol=1e-6)  # left as it is
    phone = ReportedCamera()
    fit_between_panels(types.SimpleNamespace(camera=phone), arm, upright=True)
    phone.report(390, 844, start)
    held_upright = phone.position.copy()
    phone.report(844, 390, (phone.position, phone.look_at))  # turned on its side
    assert not np.allclose(phone.position, held_upright, atol=0.01)
    phone.report(390, 844, (phone.position, phone.look_at))
    np.testing.assert_allclose(phone.position, held_upright, atol=1e-5)


def test_any_size_or_angle_a_tab_reports_gives_it_a_finite_view() -> None:
    # (inbound screening lets only finite numbers through, of any size)
    arm = fc.load_preset("paper").arm
    sizes = (0, 1, 2, 577, 1e9, -5, 1e-300)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow, no division by zero
        for width, height, fov, upright in itertools.product(sizes, sizes, (0.0, -1.0, 1.3,
                                                                            1e300),
                                                             (False, True)):
            camera = types.SimpleNamespace(image_width=width, image_height=height, fov=fov)
            assert np.all(np.isfinite(np.concatenate(fitted_view(camera, arm, upright))))


def test_phase_portraits_are_xy_curves_drawn_whole() -> None:
    result = fc.simulate(fc.load_preset("paper"))
    curves = phase_curves(result, [], 0)
    x, current, reference, marker = phase_data(curves, (20.0, 30.0))
    n = len(curves[0][0])
    assert x.dtype == np.float32  # (what the browser is sent: half of float64's bytes)
    np.testing.assert_array_equal(x[:n], curves[0][0].astype(np.float32))  # θ1 [deg] as x
    assert np.all(np.isfinite(current[:n])) and np.all(np.isnan(current[n:]))
    assert np.all(np.isnan(reference[:n])) and np.all(np.isfinite(reference[n:2 * n]))
    assert (x[-1], marker[-1]) == (20.0, 30.0) and np.count_nonzero(np.isfinite(marker)) == 1
    lo, hi = nice_range([c[0] for c in curves])
    assert lo < x.min() and x.max() < hi  # strictly: uPlot then draws every point


# Sweeps ------------------------------------------------------------------------------------

def test_the_sweep_panel_checks_what_is_typed(new_session, run_log) -> None:
    session = new_session()
    sweep, runs = session.controls.sweep, len(run_log.configs)
    for count in ("1", "51", "2.5", "1e9"):  # typed text, read as typed ("1e9" is not 19)
        sweep.count.value = count
        click(sweep.run)
        assert (f"Number of runs: must be an integer in [2, 50], got {count}"
                in shown_status(session))
    sweep.count.value = "5"
    sweep.stop.value = "12"
    click(sweep.run)
    assert "Sweep not started: maneuver.delta: must be in [0, 10] s, got 12.0" in (
        shown_status(session))
    sweep.stop.value = sweep.start.value
    click(sweep.run)
    assert "From and To must differ" in shown_status(session)
    sweep.path.value = "controller.g13"
    assert (sweep.start.value, sweep.stop.value) == ("-1", "0.95")  # its slider's span
    sweep.stop.value = "1"
    click(sweep.run)
    assert "controller.g13: must be in [-1, 1), got 1.0" in shown_status(session)
    sweep.stop.value = "0.9.5"  # typed text is read as typed, or refused
    click(sweep.run)
    assert "Sweep not started: To: '0.9.5' is not a number" in shown_status(session)
    assert len(run_log.configs) == runs and sweep.progress is None  # nothing ran


def test_a_sweep_runs_one_at_a_time_between_the_tabs_own_runs(new_session, run_log,
                                                              held_runs) -> None:
    session = new_session()
    sweep, runs = session.controls.sweep, len(run_log.configs)
    sweep.count.value, sweep.start.value, sweep.stop.value = "6", "0", "0,25"
    held_runs.hold()
    click(sweep.run)
    assert held_runs.started.wait(WAIT_S)  # the sweep's first run is in progress...
    session.controls.params["maneuver.target_deg[0]"].value = 50.0  # ...and a slider moves
    held_runs.release.set()
    wait_idle(session)
    made = run_log.configs[runs:]
    assert len(made) == 7 and run_log.most_at_once == 1
    assert made[1].maneuver.target_deg[0] == 50.0  # next, not after the whole sweep
    assert [c.maneuver.delta for c in made[:1] + made[2:]] == [0.0, 0.05, 0.1, 0.15, 0.2, 0.25]
    assert session.result.config.maneuver.target_deg[0] == 50.0
    assert sweep.progress is not None and sweep.progress.value == 100.0
    assert "Sweep of maneuver.delta: 6 runs." in shown_status(session)
    assert sweep.value.options == ("0", "0.05", "0.1", "0.15", "0.2", "0.25")
    tf_chart = sweep.charts[0]
    assert all(chart.visible for chart in sweep.charts) and "maneuver.delta" in tf_chart.title
    x, tf = tf_chart.data[0], tf_chart.data[1]
    assert np.all(np.diff(tf[np.isin(x, [0.0, 0.25])]) > 0)  # tf grows with δ
    sweep.value.value = "0.15"
    click(sweep.use)
    wait_idle(session)
    assert session.controls.params["maneuver.delta"].value == 0.15
    assert session.result.config.maneuver.delta == 0.15


def test_the_sweep_charts_are_in_the_units_chosen(new_session) -> None:
    """The Sweep tab's peak torques in N·m, then in the paper's oz-in (1 oz-in = 7.0615518e-3
    N·m), redrawn when the units change; the residual deflections in mm either way."""
    session = new_session()
    sweep = session.controls.sweep
    sweep.count.value, sweep.start.value, sweep.stop.value = "3", "0", "0,2"
    click(sweep.run)
    wait_until(lambda: "Sweep of maneuver.delta: 3 runs." in shown_status(session),
               "the sweep")
    _, residual, peaks = sweep.charts
    peak_nm = session.sweep.result.column("peak_torque_nm_1").astype(float).max()
    assert peaks.title == "peak torque [N·m] against maneuver.delta"
    assert np.nanmax(peaks.data[1]) == pytest.approx(peak_nm)
    session.controls.units.value = PAPER.label
    assert peaks.title == "peak torque [oz-in] against maneuver.delta"
    assert np.nanmax(peaks.data[1]) == pytest.approx(peak_nm / 7.0615518e-3)
    assert residual.title == "residual tip deflection [mm] against maneuver.delta"


def test_a_new_sweep_or_closing_the_tab_stops_the_sweep(new_session, run_log,
                                                        held_runs) -> None:
    session = new_session()
    sweep, runs = session.controls.sweep, len(run_log.configs)
    sweep.count.value = "10"
    held_runs.hold()
    click(sweep.run)
    assert held_runs.started.wait(WAIT_S)
    sweep.path.value, sweep.count.value = "controller.g13", "3"  # a new sweep replaces it
    click(sweep.run)
    held_runs.release.set()
    wait_idle(session)
    assert len(run_log.configs) == runs + 1 + 3  # the run in progress, then the new sweep
    assert session.sweep.result is not None
    assert session.sweep.result.paths == ("controller.g13",)
    held_runs.release.clear()
    held_runs.started.clear()
    click(sweep.run)
    assert held_runs.started.wait(WAIT_S)
    session.close()  # the tab goes mid-sweep
    held_runs.release.set()
    wait_idle(session)
    assert len(run_log.configs) == runs + 1 + 3 + 1  # only the run that was in progress




# Tuning ------------------------------------------------------------------------------------

def test_the_tune_panel_checks_what_is_typed(new_session, run_log) -> None:
    session = new_session()
    tune, runs = session.controls.tune, len(run_log.configs)
    for budget in ("9", "501", "20.5", "2e9"):
        tune.budget.value = budget
        click(tune.run)
        assert f"Runs: must be an integer in [10, 500], got {budget}" in shown_status(session)
    tune.budget.value, tune.seed.value = "20", "-1"
    click(tune.run)
    assert "Seed: must be an integer in [0, 4294967295], got -1" in shown_status(session)
    tune.seed.value = "0"
    for typed, message in (("1,2,3", "'1,2,3' is not a number"),
                           ("1e3", "must be in [0, 100] (0: no limit), got 1000")):
        tune.ratio_limit.value = typed  # read as typed, not as 1.23 or 13
        click(tune.run)
        assert f"Tune not started: Peak torque ratio at most: {message}" in shown_status(session)
    tune.ratio_limit.value = "0"
    for box in tune.objectives.values():
        box.value = False
    click(tune.run)
    assert "Tune not started: tick at least one objective." in shown_status(session)
    assert len(run_log.configs) == runs and tune.progress is None  # nothing ran


def test_a_tune_runs_one_at_a_time_between_the_tabs_own_runs_and_loads_a_point(
        new_session, run_log, held_runs) -> None:
    """Generations of 8, 8 and 4 runs, each a group of the tab's runs: a slider moved during
    the first run goes next; the front is drawn as it grows; a point of it loads its gains."""
    session = new_session()
    tune, runs = session.controls.tune, len(run_log.configs)
    tune.budget.value = "20"
    held_runs.hold()
    click(tune.run)
    assert held_runs.started.wait(WAIT_S)  # the tune's first run is in progress...
    session.controls.params["maneuver.target_deg[0]"].value = 50.0  # ...and a slider moves
    held_runs.release.set()
    wait_until(lambda: session.tune.tune is not None and len(session.tune.tune.asked) == 20
               and session.tune.tune.waiting is None, "the tune's last generation")
    wait_idle(session)
    made = run_log.configs[runs:]
    assert len(made) == 21 and run_log.most_at_once == 1
    assert made[1].maneuver.target_deg[0] == 50.0  # next, not after the whole tune
    tuned = [c for i, c in enumerate(made) if i != 1]
    assert all(c.maneuver.target_deg[0] == 45.0 for c in tuned)  # the configuration at start
    assert len({c.controller for c in tuned}) == 20  # every run its own gains
    assert tune.progress is not None and tune.progress.value == 100.0
    result = session.tune.result
    assert result is not None and len(result.outcomes) == 20 and len(result.front) >= 1
    assert "Tune of the gains: 20 runs," in shown_status(session)
    assert len(tune.point.options) == len(result.front) and not tune.use.disabled
    x, runs_y, front_y = tune.chart.data[:3]
    assert tune.chart.visible and np.count_nonzero(np.isfinite(front_y)) == len(result.front)
    assert np.count_nonzero(np.isfinite(runs_y)) == 20
    assert np.all(np.diff(x[np.isfinite(x)]) >= 0)  # x ascending: uPlot draws every point
    last = tune.point.options[-1]
    tune.point.value = last
    chosen = tune.chart.data[4]
    assert np.count_nonzero(np.isfinite(chosen)) == 1
    click(tune.use)
    wait_idle(session)
    index = result.front[-1]
    for path, value in result.changes(index).items():
        assert session.controls.params[path].value == value
        assert fc.get_path(session.result.config, path) == value
    assert session.result.metrics == result.outcomes[index].metrics  # the front's numbers
    assert f"Loaded front point {len(result.front)}:" in shown_status(session)


def test_a_new_tune_or_closing_the_tab_stops_the_tune(new_session, run_log,
                                                      held_runs) -> None:
    session = new_session()
    tune, runs = session.controls.tune, len(run_log.configs)
    tune.budget.value = "40"
    held_runs.hold()
    click(tune.run)
    assert held_runs.started.wait(WAIT_S)
    tune.budget.value = 10  # a new tune replaces it
    click(tune.run)
    held_runs.release.set()
    wait_until(lambda: session.tune.tune is not None and session.tune.tune.budget == 10
               and session.tune.tune.waiting is None and len(session.tune.tune.asked) == 10,
               "the new tune's end")
    wait_idle(session)
    assert len(run_log.configs) == runs + 1 + 10  # the run in progress, then the new tune
    held_runs.release.clear()
    held_runs.started.clear()
    tune.budget.value = 40
    click(tune.run)
    assert held_runs.started.wait(WAIT_S)
    session.close()  # the tab goes mid-tune
    held_runs.release.set()
    wait_until(lambda: not session.runs.running, "the run in progress")
    assert len(run_log.configs) == runs + 1 + 10 + 1  # only the run that was in progress


# Lessons, settings files and data -----------------------------------------------------------

def choose_lesson(session: Session, lesson: Lesson) -> list[viser.GuiButtonHandle]:
    """Choose a lesson in the Lessons tab: its steps' buttons."""
    session.lessons.choice.value = lesson_label(lesson)
    return session.lessons.steps


def reached_angles(status: str) -> dict[str, float]:
    """The angles an unreachable target's reference rests at, as the status line gives them."""
    found = re.search(r"comes to rest at \[(-?[\d.]+), (-?[\d.]+)\] deg", status)
    assert found is not None, status
    return {"reached_deg_1": float(found[1]), "reached_deg_2": float(found[2])}


@pytest.mark.parametrize("lesson", lessons(), ids=lambda lesson: f"lesson{lesson.number}")
def test_every_step_of_every_lesson_loads_and_runs_in_the_explorer(new_session,
                                                                   lesson: Lesson) -> None:
    session = new_session()
    steps = choose_lesson(session, lesson)
    tab = session.lessons  # the lesson's text, and its answer only when asked for
    assert lesson.markdown.startswith(lesson.text.rstrip()) and lesson.answer in lesson.markdown
    assert (tab.text.content, tab.answer.content) == (lesson.text, lesson.answer)
    assert "## What you should see" not in tab.text.content and not tab.answer.visible
    click(tab.reveal)
    assert tab.answer.visible and tab.answer.content.startswith("## What you should see")
    click(tab.reveal)
    assert not tab.answer.visible
    assert [button.label for button in steps] == [
        f"Step {i}: {step.title}" for i, step in enumerate(lesson.steps, start=1)]
    for number, button in enumerate(steps, start=1):
        click(button)
        wait_idle(session)
        expected = lesson.config(number)
        assert session.config == expected and session.controls.preset.value == lesson.preset
        shown = {p.path: session.controls.params[p.path].value for p in PARAMS}
        assert shown == {p.path: fc.get_path(expected, p.path) for p in PARAMS}, number
        if lesson.step(number).fails:
            status = shown_status(session)
            assert "The reference cannot reach the target" in status, status
            measured = reached_angles(status)
        else:
            assert session.result.config == expected and "Simulated in" in shown_status(session)
            tf = session.result.metrics.tf_s
            assert f"tf = {tf:.4f} s" in session.controls.metrics.content
            measured = measure(session.result)
        wrong = [f"{e.metric}: {e.value:g} ± {e.tolerance:g}, the explorer shows "
                 f"{measured.get(e.metric)!r}" for e in lesson.expected(number)
                 if not e.met_by(measured)]
        assert not wrong, f"lesson {lesson.number}, step {number}: " + "; ".join(wrong)


def test_another_lesson_replaces_the_step_buttons_and_reset_returns_to_the_preset(
        new_session) -> None:
    session = new_session()
    tab = session.lessons
    assert tab.choice.value == NO_LESSON and tab.steps == [] and tab.text.content == ""
    first = choose_lesson(session, find_lesson(1))
    orders = [button.order for button in first]
    assert len(first) == 3 and orders == sorted(orders)
    assert tab.choice.order < orders[0] and orders[-1] < tab.text.order  # between the two
    fourth = choose_lesson(session, find_lesson(4))
    assert all(button._impl.removed for button in first)
    assert fourth[0].label == "Step 1: Strong moment feedback: g13 = −0.75"
    click(fourth[0])
    wait_idle(session)
    assert session.controls.params["controller.g13"].value == -0.75
    click(session.controls.reset)
    wait_idle(session)
    assert session.config == fc.load_preset("paper")
    assert session.controls.params["controller.g13"].value == -0.25
    tab.choice.value = NO_LESSON
    assert tab.steps == [] and tab.text.content == ""
    assert all(button._impl.removed for button in fourth)


def sent_files(session: Session, monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, bytes]]:
    """The files the session sends its tab from now on: (name, content)."""
    files: list[tuple[str, bytes]] = []
    monkeypatch.setattr(session.client, "send_file_download",
                        lambda name, content, **_: files.append((name, content)))
    return files


def test_downloaded_settings_run_with_simulate_config_as_in_the_tab(new_session, monkeypatch,
                                                                    tmp_path) -> None:
    session = new_session()
    files = sent_files(session, monkeypatch)
    set_delta(session, 0.25)
    session.controls.params["controller.g13"].value = -0.5
    wait_idle(session)
    settings = session.controls.settings
    settings.name.value, settings.description.value = "My arm: δ", "Slower.\nLess feedback."
    click(settings.download)
    ((name, content),) = files
    assert name == "my-arm-delta.toml"
    path = tmp_path / name
    path.write_bytes(content)
    assert fc.load_config(path) == fc.replace_paths(  # the description on one line
        session.config, {"name": "My arm: δ", "description": "Slower. Less feedback."})
    shown = re.search(r"tf = (\d+\.\d{4}) s", session.controls.metrics.content)
    ran = run_flexarm(["simulate", "--config", str(path), "--json"])
    assert ran.returncode == 0, ran.stderr
    assert f"{json.loads(ran.stdout)['tf_s']:.4f}" == shown[1]


def test_settings_are_not_downloaded_with_a_name_or_value_the_config_refuses(
        new_session, monkeypatch) -> None:
    session = new_session()
    files, settings = sent_files(session, monkeypatch), session.controls.settings
    screen = session.refusals.screen
    assert screen(settings.name, "x" * 101) and not screen(settings.name, 3)
    assert "Settings name: must be text, got 3" in session.refusals.text(settings.name, 3)
    settings.name.value = "x" * 101
    assert "Settings file: name: must be text of at most 100 characters" in shown_status(session)
    click(settings.download)
    assert "Settings not downloaded: name: must be text of at most 100" in shown_status(session)
    settings.name.value = "fine"
    assert "Simulated in" in shown_status(session)
    session.controls.params["arm.link1.EI"].value = -1.0
    click(settings.download)
    assert files == [] and "arm.link1.EI: must be in (0, 1e+09]" in shown_status(session)


def upload(session: Session, name: str, content: bytes) -> None:
    """As a tab's upload of a file to "Upload settings" (past inbound.UploadGate)."""
    session.presets.load_upload(viser.UploadedFile(name, content))
    wait_idle(session)


def test_an_uploaded_settings_file_is_listed_shown_and_run(new_session) -> None:
    session = new_session()
    mine = fc.replace_paths(fc.load_preset("paper"), {"name": "my-arm", "maneuver.delta": 0.25,
                                                      "arm.link2.tip_mass": 0.3})
    upload(session, "my-arm.toml", fc.config_to_toml(mine).encode())
    preset = session.controls.preset
    assert session.config == mine and session.result.config == mine
    assert preset.value == "my-arm" and preset.options == ("my-arm", *fc.preset_names())
    assert session.controls.params["maneuver.delta"].value == 0.25
    assert session.controls.settings.name.value == "my-arm"
    set_delta(session, 0.1)
    click(session.controls.reset)  # back to the uploaded file, not to a shipped preset
    wait_idle(session)
    assert session.result.config == mine
    again = fc.replace_path(fc.load_preset("paper"), "maneuver.delta", 0.3)  # named "paper"
    upload(session, "paper.toml", fc.config_to_toml(again).encode())
    assert preset.options == ("paper (paper.toml)", *fc.preset_names())  # replaces "my-arm"
    assert preset.value == "paper (paper.toml)" and session.result.config == again
    preset.value = "paper"
    wait_idle(session)
    assert session.result.config == fc.load_preset("paper")


def test_an_invalid_uploaded_file_is_refused_as_simulate_config_refuses_it(
        new_session, tmp_path) -> None:
    session = new_session()
    good = session.result
    bad = {"delta.toml": b"[maneuver]\ndelta = 12.0\n",
           "typo.toml": b"[maneuver]\ndelat = 0.2\n",
           "broken.toml": b"[maneuver\n",
           "latin1.toml": 'name = "café"\n'.encode("latin-1"),
           "big.rrd": b"#" * 1_000_001}
    for name, content in bad.items():
        path = tmp_path / name
        path.write_bytes(content)
        cli = run_flexarm(["simulate", "--config", str(path)])
        assert cli.returncode == 2
        message = cli.stderr.strip().removeprefix("flexarm: error: ").replace(str(path), name)
        upload(session, name, content)
        assert shown_status(session) == f"Settings not loaded: {message}.", name
        assert session.result is good and session.config == fc.load_preset("paper")
    upload(session, "delta.toml", bad["delta.toml"])
    assert shown_status(session) == ("Settings not loaded: maneuver.delta: must be in [0, 10] s, "
                                     "got 12.0.")
    upload(session, "big.rrd", bad["big.rrd"])
    assert "big.rrd: larger than 1,000,000 bytes" in shown_status(session)


def test_the_figures_download_holds_what_flexarm_figures_draws(new_session, monkeypatch,
                                                               tmp_path) -> None:
    session = new_session()
    files = sent_files(session, monkeypatch)
    click(session.controls.figures)
    wait_idle(session)  # made between the tab's runs, then sent
    (name, content), = files
    assert name == "flexarm-paper.zip"
    assert run_flexarm(["figures", "--preset", "paper", "-o", str(tmp_path)]).returncode == 0
    with zipfile.ZipFile(io.BytesIO(content)) as archive:
        assert len(archive.namelist()) == 7  # Figs. 4-9 and U(t)
        assert sorted(archive.namelist()) == sorted(p.name for p in tmp_path.glob("*.png"))
        assert all(archive.read(n)[:8] == b"\x89PNG\r\n\x1a\n" for n in archive.namelist())


def test_the_data_download_is_the_csv_of_simulate(new_session, monkeypatch, tmp_path) -> None:
    session = new_session()
    files = sent_files(session, monkeypatch)
    click(session.controls.data)
    wait_idle(session)  # made between the tab's runs, then sent
    set_delta(session, 0.2)
    click(session.controls.data)
    wait_idle(session)
    (paper_name, _), (name, content) = files
    assert (paper_name, name) == ("flexarm-paper.csv", "flexarm-paper-delta0.2.csv")
    path = tmp_path / "cli.csv"
    assert run_flexarm(["simulate", "--preset", "paper", "--csv", str(path)]).returncode == 0
    assert files[0][1] == path.read_bytes()  # the paper preset runs at 1 kHz, as --csv does
    lines = content.decode().splitlines()
    assert lines[0] == CSV_COLUMNS == path.read_text().splitlines()[0]
    table = np.loadtxt(lines[2:], delimiter=",")
    np.testing.assert_allclose(table[:, 0], session.result.t, rtol=1e-9)
    theta1 = CSV_COLUMNS.split(",").index("theta1")
    np.testing.assert_allclose(table[:, theta1], session.result.theta[:, 0], rtol=1e-9,
                               atol=1e-12)


def test_the_papers_units_show_its_numbers_and_the_downloads_are_in_them(
        new_session, monkeypatch, tmp_path) -> None:
    """Units, "The paper's (oz-in)": the results and the torque chart in ounce-inches, where
    the paper's numbers read as it quotes them (η̈max = (180, 21) oz-in, the peak torques'
    limits), and the data download is `simulate --csv --units paper`'s: the joint angles in
    degrees (ending at the target, 45° and 30°), the torques in ounce-inches (1 oz-in =
    7.0615518e-3 N·m). Back in SI, the same limits read 1.27 and 0.148 N·m."""
    session = new_session()
    files = sent_files(session, monkeypatch)
    c = session.controls
    assert c.units.value == SI.label and "of the 1.27 limit" in c.metrics.content
    c.units.value = PAPER.label
    assert "| peak torque [oz-in] |" in c.metrics.content
    assert re.search(r"of the 180 limit\).*of the 21 limit\)", c.metrics.content)
    torques = c.plots.handles[[chart.title for chart in CHARTS].index("Torques")]
    assert torques.title == "Torques [oz-in]"
    peak_oz_in = session.result.metrics.peak_torque_nm[0] / 7.0615518e-3
    assert np.nanmax(np.abs(torques.data[1])) == pytest.approx(peak_oz_in, rel=0.05)
    click(c.data)
    wait_idle(session)
    (name, content), = files
    assert name == "flexarm-paper.csv"
    path = tmp_path / "cli.csv"
    assert run_flexarm(["simulate", "--preset", "paper", "--csv", str(path),
                        "--units", "paper"]).returncode == 0
    assert content == path.read_bytes()
    names, units, *rows = content.decode().splitlines()
    unit = dict(zip(names.split(","), units.split(","), strict=True))
    assert (unit["t"], unit["theta1"], unit["theta2_dot"], unit["u1"], unit["root_moment"]) == (
        "s", "deg", "deg/s", "oz-in", "oz-in")
    table = np.loadtxt(rows, delimiter=",")
    column = names.split(",")
    np.testing.assert_allclose(table[-1, [column.index("theta1"), column.index("theta2")]],
                               [45.0, 30.0], atol=0.05)
    np.testing.assert_allclose(table[:, column.index("u2")] * 7.0615518e-3,
                               session.result.torque[:, 1], rtol=1e-8, atol=1e-12)
    c.units.value = SI.label
    assert "| peak torque [N·m] |" in c.metrics.content
    assert re.search(r"of the 1\.27 limit\).*of the 0\.148 limit\)", c.metrics.content)
    assert torques.title == "Torques [N·m]"


def test_the_report_download_holds_the_run_and_the_kept_runs(new_session,
                                                             monkeypatch) -> None:
    session = new_session()
    files = sent_files(session, monkeypatch)
    session.controls.compare.label.value = "<b>mine</b>"
    click(session.controls.compare.keep)
    set_delta(session, 0.3)
    click(session.downloads.report)
    wait_idle(session)  # made between the tab's runs, then sent
    (name, content), = files
    assert name == "flexarm-paper-delta0.3.html"
    page = Page(content.decode())
    compared = page.table_with("current:")
    assert compared[0][1:] == ["current: δ = 0.3", "<b>mine</b>"]  # the label as text
    assert next(row for row in compared if row[0] == "tf [s]")[1:] == [
        f"{session.result.metrics.tf_s:.4f}", "1.2245"]
    assert "b" not in {tag for tag, _ in page.elements}


def test_loading_presets_faster_than_a_person_does_is_refused(new_session, simulations) -> None:
    """Each load sets every control in the tab: a tab that loads presets as fast as it can
    (a script, or a stuck key) is told so after a burst, instead of taking the server's time."""
    session = new_session()
    for _ in range(20):
        session.presets.load_preset("de-luca-siciliano-1991")
    wait_idle(session)
    assert "Not loaded: a tab loads at most 4 presets" in shown_status(session)
    assert len(simulations) <= 1 + 10  # the first run, then at most the burst's loads


def test_a_students_own_loads_never_refuse_the_setting_the_instructor_sends(
        new_session) -> None:
    room = Classroom("lab-computer-secret-42", fc.load_preset("paper"), CLASS_PATHS)
    teacher, student = new_session(room), new_session(room)
    teacher.class_tab.secret.value = "lab-computer-secret-42"
    click(teacher.class_tab.become)
    set_delta(teacher, 0.3)
    for _ in range(20):  # the student's loads used up
        student.presets.load_preset("de-luca-siciliano-1991")
    click(teacher.class_tab.instructor.send)
    wait_idle(student)
    assert student.controls.params["maneuver.delta"].value == 0.3
    assert "Not loaded" not in shown_status(student)
    assert f"tf = {fc.simulate(teacher.config).metrics.tf_s:.4f} s" in \
        student.controls.metrics.content
    click(teacher.class_tab.instructor.send)  # again at once: the class takes one at a time
    assert "Not sent: the class takes a setting at most every 0.5 s" in shown_status(teacher)


def test_a_run_that_settles_before_tf_says_what_that_means() -> None:
    """A ZVD-shaped reference creeps the last tenth of a degree after the arm is in the band:
    settling (from t = 0 until both joints stay within 0.1 deg) ends before tf, and the
    results panel says why instead of leaving it a puzzle."""
    config = fc.replace_paths(fc.load_preset("paper"), {"maneuver.shaper": "zvd",
                                                        "maneuver.reference": "minimum-time"})
    result = fc.simulate(config)
    m = result.metrics
    assert m.settling_time_s is not None and m.settling_time_s < m.tf_s
    assert "(before tf: both joints stay within 0.1° of the target" in metrics_markdown(result)
    plain = fc.simulate(fc.load_preset("paper"))
    assert "before tf" not in metrics_markdown(plain)


def test_a_refused_value_does_not_widen_its_slider(new_session) -> None:
    session = new_session()
    delta = session.controls.params["maneuver.delta"]
    assert (delta.min, delta.max) == (0.0, 0.5)
    delta.value = -1.0  # outside [0, 10] s: refused
    wait_idle(session)
    assert "maneuver.delta: must be in [0, 10] s, got -1.0" in shown_status(session)
    assert (delta.min, delta.max) == (0.0, 0.5)
    delta.value = 2.0  # typed beyond the span, within the range: widens
    wait_idle(session)
    assert (delta.min, delta.max) == (0.0, 2.0)


def test_an_instructor_can_keep_the_answers_hidden_for_the_class(executor, playback) -> None:
    """serve --hide-answers: no tab can show a lesson's "What you should see"."""
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    session = Session(server, "paper", executor, playback, answers=False)
    try:
        wait_idle(session)
        tab = session.lessons
        tab.choice.value = lesson_label(lessons()[0])
        assert tab.text.content == lessons()[0].text and not tab.reveal.visible
        click(tab.reveal)  # even if a tab sends the click
        assert not tab.answer.visible
    finally:
        session.close()
        server.stop()


def test_runs_of_uploaded_settings_are_named_once(new_session, monkeypatch) -> None:
    """Settings named "lab week 3": a run of them is labelled by that name, and its files are
    named by it once, not "lab-week-3-lab-week-3"."""
    session = new_session()
    lab = fc.replace_paths(fc.load_preset("paper"), {"name": "lab week 3"})
    upload(session, "lab.toml", fc.config_to_toml(lab).encode())
    assert session.controls.compare.label.value == "lab week 3"
    files = sent_files(session, monkeypatch)
    click(session.controls.data)
    wait_idle(session)
    assert [name for name, _ in files] == ["flexarm-lab-week-3.csv"]


def test_the_report_of_a_lesson_step_holds_the_lesson(new_session, monkeypatch) -> None:
    """A lesson's step loaded and downloaded as a report: the lesson's text and its questions,
    each with a box to answer in, above the run; once a value is changed, the run is no longer
    the step's, and the report is of the run alone."""
    session = new_session()
    lesson = lessons()[0]
    click(choose_lesson(session, lesson)[1])
    wait_idle(session)
    files = sent_files(session, monkeypatch)
    click(session.downloads.report)
    wait_idle(session)
    step_page = Page(files[-1][1].decode())
    assert lesson.title in step_page.body_text
    assert any(tag == "textarea" for tag, _ in step_page.elements)
    set_delta(session, 0.3)
    click(session.downloads.report)
    wait_idle(session)
    assert not any(tag == "textarea" for tag, _ in Page(files[-1][1].decode()).elements)


def type_text(session: Session, path: str, text: str) -> None:
    """As typed into the value's box: the tab sends the box's text."""
    session.controls.typed[path].value = text


def test_a_typed_number_runs_as_typed_with_a_decimal_point_or_comma(new_session) -> None:
    session = new_session()
    for text, delta in (("2.5e-1", 0.25), ("0,3", 0.3), (".35", 0.35), (" 4E-1 ", 0.4)):
        type_text(session, "maneuver.delta", text)
        wait_until(lambda delta=delta: session.result.config.maneuver.delta == delta,
                   f"the run of δ = {delta} typed as {text!r}")
    type_text(session, "arm.n_modes[0]", "3")
    wait_until(lambda: session.result.config.arm.n_modes == (3, 2), "3 modes typed")
    assert session.controls.params["arm.n_modes[0]"].value == 3  # its slider shows it


@pytest.mark.parametrize(("text", "message"), [
    ("1e9", "controller.g11: must be in"),  # not 19, as a browser's number box reads it
    ("abc", "controller.g11: 'abc' is not a number"),
    ("0.15.2", "controller.g11: '0.15.2' is not a number"),
    ("1,000.5", "controller.g11: '1,000.5' is not a number"),
    ("", "controller.g11: empty"),
    ("1e999", "controller.g11: '1e999' is too large"),
])
def test_typed_text_that_is_no_allowed_number_is_refused_and_the_box_shows_the_value_in_effect(
        new_session, text: str, message: str) -> None:
    session = new_session()
    g11 = session.config.controller.g11
    type_text(session, "controller.g11", text)
    wait_until(lambda: message in shown_status(session), f"{text!r} refused")
    assert session.config.controller.g11 == g11
    assert session.controls.typed["controller.g11"].value == shown_number(g11)
    type_text(session, "controller.g11", "2")  # the next number runs
    wait_until(lambda: session.result.config.controller.g11 == 2.0, "g11 = 2 typed")
    assert "must be" not in shown_status(session)
