"""The run queue of a tab, without a browser: coalescing, groups of runs between the tab's own,
turns between tabs on one executor, and closing."""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor

import pytest

import flexarm_core as fc
from app.explorer.run_queue import Batch, RunQueue

WAIT_S = 30.0
PAPER = fc.load_preset("paper")


def config(delta: float) -> fc.Config:
    return fc.replace_path(PAPER, "maneuver.delta", delta)


class FakeRuns:
    """A stand-in for simulate: records what it made, in order, and with `hold()` each run
    waits for `release` (the test holds runs in progress while it asks for more)."""

    def __init__(self) -> None:
        self.made: list[tuple[str, float]] = []  # (who, delta) in the order run
        self.lock = threading.Lock()
        self.in_progress = self.most_at_once = 0
        self.started = threading.Semaphore(0)
        self.release = threading.Event()
        self.release.set()

    def hold(self) -> None:
        self.release.clear()

    def run(self, who: str) -> Callable[..., str]:
        def made(config: fc.Config, budget: fc.RunBudget | None = None) -> str:
            with self.lock:
                self.in_progress += 1
                self.most_at_once = max(self.most_at_once, self.in_progress)
            self.started.release()
            assert self.release.wait(WAIT_S)
            with self.lock:
                self.in_progress -= 1
                self.made.append((who, config.maneuver.delta))
            if config.maneuver.delta >= 5.0:
                raise ValueError("a run that fails")
            return f"{who} {config.maneuver.delta:g}"
        return made


@dataclasses.dataclass
class Tab:
    """What a tab hears from its queue."""

    done: list[object] = dataclasses.field(default_factory=list)
    faults: list[Exception] = dataclasses.field(default_factory=list)
    changes: int = 0
    idle: threading.Event = dataclasses.field(default_factory=threading.Event)


@pytest.fixture
def executor() -> Iterator[ThreadPoolExecutor]:
    with ThreadPoolExecutor(max_workers=1) as pool:  # one worker: tabs must take turns
        yield pool


def new_queue(executor: ThreadPoolExecutor, runs: FakeRuns, who: str = "tab") -> tuple[
        RunQueue, Tab]:
    tab = Tab()
    queue: RunQueue

    def changed() -> None:
        tab.changes += 1
        if not queue.running:
            tab.idle.set()

    queue = RunQueue(executor, runs.run(who), lambda outcome, _: tab.done.append(outcome),
                     changed, tab.faults.append, kinds=("compare", "sweep"))
    return queue, tab


def wait_idle(queue: RunQueue, tab: Tab) -> None:
    assert tab.idle.wait(WAIT_S), "the queue did not finish"
    assert not queue.running


def test_changes_during_a_run_coalesce_into_one_final_run(executor) -> None:
    runs = FakeRuns()
    queue, tab = new_queue(executor, runs)
    runs.hold()
    queue.request(config(0.1))
    assert runs.started.acquire(timeout=WAIT_S)  # that run is in progress...
    for delta in (0.11, 0.12, 0.13, 0.14):  # ...while the slider is dragged on
        queue.request(config(delta))
    tab.idle.clear()
    runs.release.set()
    wait_idle(queue, tab)
    assert runs.made == [("tab", 0.1), ("tab", 0.14)]
    assert tab.done == ["tab 0.1", "tab 0.14"]


def test_a_group_runs_one_at_a_time_and_the_tabs_own_run_goes_next(executor) -> None:
    runs, seen = FakeRuns(), []
    queue, tab = new_queue(executor, runs)
    runs.hold()
    batch = Batch([config(d) for d in (0.2, 0.3, 0.4)], runs.run("sweep"),
                  lambda b, i, outcome: seen.append((i, outcome, b.finished)))
    queue.add("sweep", batch)
    assert runs.started.acquire(timeout=WAIT_S)  # the group's first run is in progress
    assert queue.progress() == [("sweep", 0, 3)]
    queue.request(config(0.05))  # the tab's own run comes before the group's next
    tab.idle.clear()
    runs.release.set()
    wait_idle(queue, tab)
    assert runs.made == [("sweep", 0.2), ("tab", 0.05), ("sweep", 0.3), ("sweep", 0.4)]
    assert seen == [(0, "sweep 0.2", 1), (1, "sweep 0.3", 2), (2, "sweep 0.4", 3)]
    assert runs.most_at_once == 1 and batch.done
    assert queue.retire("sweep", batch) and queue.progress() == []


def test_groups_go_in_the_order_of_their_kinds(executor) -> None:
    runs = FakeRuns()
    queue, tab = new_queue(executor, runs)
    runs.hold()
    queue.add("sweep", Batch([config(0.2), config(0.3)], runs.run("sweep"),
                             lambda *_: None))
    assert runs.started.acquire(timeout=WAIT_S)
    queue.add("compare", Batch([config(0.01), config(0.02)], runs.run("compare"),
                               lambda *_: None))
    tab.idle.clear()
    runs.release.set()
    wait_idle(queue, tab)
    assert [who for who, _ in runs.made] == ["sweep", "compare", "compare", "sweep"]


def test_a_new_group_of_a_kind_replaces_the_rest_of_the_old(executor) -> None:
    runs = FakeRuns()
    queue, tab = new_queue(executor, runs)
    runs.hold()
    old = Batch([config(d) for d in (0.2, 0.3, 0.4)], runs.run("old"), lambda *_: None)
    queue.add("sweep", old)
    assert runs.started.acquire(timeout=WAIT_S)
    new = Batch([config(0.25)], runs.run("new"), lambda *_: None)
    queue.add("sweep", new)
    assert not queue.is_current("sweep", old) and queue.is_current("sweep", new)
    tab.idle.clear()
    runs.release.set()
    wait_idle(queue, tab)
    assert runs.made == [("old", 0.2), ("new", 0.25)]
    assert not queue.retire("sweep", old) and queue.retire("sweep", new)


def test_closing_drops_what_has_not_started(executor) -> None:
    runs = FakeRuns()
    queue, tab = new_queue(executor, runs)
    runs.hold()
    batch = Batch([config(0.2), config(0.3)], runs.run("sweep"), lambda *_: None)
    queue.add("sweep", batch)
    assert runs.started.acquire(timeout=WAIT_S)
    queue.request(config(0.05))
    queue.close()
    tab.idle.clear()
    runs.release.set()
    wait_idle(queue, tab)
    assert runs.made == [("sweep", 0.2)]  # the run in progress was the last
    assert not queue.is_current("sweep", batch) and not queue.retire("sweep", batch)
    queue.request(config(0.06))  # a closed queue starts nothing
    assert not queue.running and runs.made == [("sweep", 0.2)]


def test_failures_are_the_tabs_to_show_and_the_queue_goes_on(executor) -> None:
    runs, seen = FakeRuns(), []

    def ran(batch: Batch[fc.Config, str], index: int, outcome: str | Exception) -> None:
        seen.append(outcome)
        if index == 0:
            raise KeyError("a fault in showing the first")

    queue, tab = new_queue(executor, runs)
    queue.request(config(9.0))  # the fake fails from 5 s on
    wait_idle(queue, tab)
    assert isinstance(tab.done[0], ValueError)
    tab.idle.clear()
    queue.add("compare", Batch([config(0.1), config(8.0), config(0.3)], runs.run("c"), ran))
    wait_idle(queue, tab)
    assert [type(x) for x in seen] == [str, ValueError, str]
    assert [type(x) for x in tab.faults] == [KeyError]
    tab.idle.clear()
    queue.request(config(0.15))
    wait_idle(queue, tab)
    assert tab.done[-1] == "tab 0.15"


def test_a_fault_in_showing_a_run_is_said_and_the_next_runs_are_made(executor) -> None:
    runs, tab = FakeRuns(), Tab()
    queue: RunQueue

    def done(outcome: object, _: float) -> None:
        tab.done.append(outcome)
        if len(tab.done) == 1:
            raise RuntimeError("a fault in showing the first run")

    def changed() -> None:
        if not queue.running:
            tab.idle.set()

    queue = RunQueue(executor, runs.run("tab"), done, changed, tab.faults.append)
    queue.request(config(0.1))
    wait_idle(queue, tab)
    assert [str(x) for x in tab.faults] == ["a fault in showing the first run"]
    tab.idle.clear()
    queue.request(config(0.2))  # the queue still makes the tab's runs
    wait_idle(queue, tab)
    assert tab.done == ["tab 0.1", "tab 0.2"] and len(tab.faults) == 1


def test_tabs_take_turns_on_a_shared_executor(executor) -> None:
    """A tab with a long group of runs holds the only worker for one run at a time: another
    tab's run goes in between."""
    runs = FakeRuns()
    busy, busy_tab = new_queue(executor, runs, "busy")
    other, other_tab = new_queue(executor, runs, "other")
    runs.hold()
    busy.add("sweep", Batch([config(0.01 * k) for k in range(1, 11)], runs.run("busy"),
                            lambda *_: None))
    assert runs.started.acquire(timeout=WAIT_S)
    other.request(config(0.3))
    runs.release.set()
    wait_idle(other, other_tab)
    wait_idle(busy, busy_tab)
    assert runs.made.index(("other", 0.3)) <= 2  # after at most one more run of the group
    assert runs.most_at_once == 1
