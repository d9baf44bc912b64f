"""One tab's runs, made one at a time on an executor shared by every tab.

A tab asks for runs of two sorts:

- the configuration its controls show (`request`): the newest one asked for replaces any not
  yet started, so changes made while a run is in progress coalesce into one more run, which
  throttles a dragged slider and still finishes on its final value;
- groups of runs asked for together (`add`): a sweep's values, the controller kinds. A group's
  runs go one at a time between the tab's own runs, so a tab never has more than one run in
  progress; a new group of a kind replaces the rest of the old one.

Each run is one task on the executor, which queues the next when it is done: tabs take turns,
so one dragging user (or one sweep) cannot hold the executor. `close` drops whatever has not
started. Nothing here knows of the browser: the tab is told through callbacks.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any, Generic, Protocol, TypeVar

import flexarm_core as fc
from flexarm_core.sweeps import Outcome, run_point

from ..pool import RunTimeLimitError, WorkerLostError

T = TypeVar("T")
I = TypeVar("I")


def describe_failure(exc: Exception) -> str:
    """A one-line message for a run that produced no result."""
    if isinstance(exc, fc.ConfigError):
        return f"Invalid configuration: {exc}"
    if isinstance(exc, fc.UnreachableTargetError):
        return f"The reference cannot reach the target: {exc}"
    if isinstance(exc, fc.SimulationError | WorkerLostError | RunTimeLimitError):
        return f"The simulation failed: {exc}"
    return f"The simulation failed unexpectedly ({type(exc).__name__}: {exc})"


@dataclass(eq=False)
class Batch(Generic[I, T]):
    """Jobs asked for together (configurations to run, a file to make): each item made by
    `run(item)`, one at a time, and `ran(batch, index, what it returned or the exception it
    raised)` called after each."""

    items: Sequence[I]
    run: Callable[[I], T]
    ran: Callable[[Batch[I, T], int, T | Exception], None]
    started: int = 0
    finished: int = 0

    @property
    def done(self) -> bool:
        return self.finished == len(self.items)

    def take(self) -> tuple[int, I] | None:
        """The next job to do (its index and item), or None."""
        if self.started == len(self.items):
            return None
        self.started += 1
        return self.started - 1, self.items[self.started - 1]


class Runner(Protocol):
    """What makes a tab's runs and other jobs: pool.Lane, or InProcess."""

    def __call__(self, config: fc.Config,
                 budget: fc.RunBudget | None = None) -> fc.SimResult: ...

    def measure(self, config: fc.Config) -> Outcome: ...

    def run(self, function: Callable[..., T], *args: Any) -> T: ...

    def close(self) -> None: ...


class InProcess:
    """Runs and other jobs made in this process (tests; the server's are a pool.Lane's, with
    the same calls)."""

    def __call__(self, config: fc.Config, budget: fc.RunBudget | None = None) -> fc.SimResult:
        return fc.simulate(config, budget)

    def measure(self, config: fc.Config) -> Outcome:
        return run_point(config, self)

    def run(self, function: Callable[..., T], *args: Any) -> T:
        return function(*args)

    def close(self) -> None:
        pass


class RunQueue:
    """The runs of one tab (see the module's docstring).

    `simulate(config, budget)` makes a requested run, and `done(result or exception, seconds)`
    hears how it went; `changed()` is called whenever `running` or a group's progress may have
    changed, and `fault(exception)` if `done` or a group's `ran` raised (the queue goes on).
    Groups are taken in the order of `kinds` (a comparison before a sweep's next run, say)."""

    def __init__(self, executor: Executor,
                 simulate: Callable[[fc.Config, fc.RunBudget | None], fc.SimResult],
                 done: Callable[[fc.SimResult | Exception, float], None],
                 changed: Callable[[], None], fault: Callable[[Exception], None],
                 kinds: Sequence[str] = ()) -> None:
        self.executor, self.simulate = executor, simulate
        self.done, self.changed, self.fault = done, changed, fault
        self.kinds = tuple(kinds)
        self.lock = threading.Lock()
        self.pending: tuple[fc.Config, fc.RunBudget | None] | None = None  # not yet started
        self.batches: dict[str, Batch[Any, Any]] = {}  # kind -> its group of runs
        self.running = False  # a task of this queue is on the executor
        self.closed = False

    def request(self, config: fc.Config, budget: fc.RunBudget | None = None) -> None:
        """Run `config` next (its budget, if known, goes with it), in place of any requested
        run not yet started."""
        with self.lock:
            self.pending = (config, budget)
        self._start()

    def add(self, kind: str, batch: Batch[Any, Any]) -> None:
        """Make the runs of a group of this kind, in place of what is left of the last one."""
        assert kind in self.kinds, kind
        with self.lock:
            self.batches[kind] = batch
        self._start()

    def retire(self, kind: str, batch: Batch[Any, Any]) -> bool:
        """Once a group's last run is in: whether it is still the tab's group of its kind (not
        replaced by a newer one, nor the tab closed); it is then no longer kept."""
        with self.lock:
            current = self.batches.get(kind) is batch and not self.closed
            if current:
                del self.batches[kind]
        return current

    def is_current(self, kind: str, batch: Batch[Any, Any]) -> bool:
        with self.lock:
            return self.batches.get(kind) is batch and not self.closed

    def progress(self) -> list[tuple[str, int, int]]:
        """(kind, runs done, runs in all) of each group in progress."""
        with self.lock:
            return [(kind, b.finished, len(b.items)) for kind, b in self.batches.items()]

    def close(self) -> None:
        """Drop every run not yet started; the one in progress, if any, is the last."""
        with self.lock:
            self.closed, self.pending = True, None
            self.batches.clear()

    def _start(self) -> None:
        """Make the runs asked for, unless a task of this queue is doing so already."""
        with self.lock:
            if self.running or self.closed:
                return
            self.running = True
        self.changed()
        self.executor.submit(self._run_next)

    def _next_in_batch(self) -> tuple[Batch[Any, Any], int, Any] | None:
        """The next run of a group, in the order of `kinds` (under self.lock)."""
        for kind in self.kinds:
            batch = self.batches.get(kind)
            taken = None if batch is None else batch.take()
            if batch is not None and taken is not None:
                return batch, *taken
        return None

    def _run_next(self) -> None:
        """Make the requested run, or else the next run of a group, then queue up again."""
        with self.lock:
            pending, self.pending = self.pending, None
            job = self._next_in_batch() if pending is None and not self.closed else None
            self.running = (pending is not None or job is not None) and not self.closed
            running = self.running
        if not running:
            self._told(self.changed)
            return
        if pending is not None:
            start = time.perf_counter()
            try:
                outcome: fc.SimResult | Exception = self.simulate(*pending)
            except Exception as exc:  # any failure is the tab's to show
                outcome = exc
            if not self._told(self.done, outcome, time.perf_counter() - start):
                self._told(self.changed)
        elif job is not None:
            batch, index, item = job
            try:
                made = batch.run(item)
            except Exception as exc:  # a row of the group, not a failure of the tab
                made = exc
            batch.finished += 1
            self._told(batch.ran, batch, index, made)
            self._told(self.changed)
        self.executor.submit(self._run_next)

    def _told(self, tell: Callable[..., None], *args: Any) -> bool:
        """tell(*args), and whether it went through: a fault in it (in showing a run, say) is
        said, and the queue goes on."""
        try:
            tell(*args)
        except Exception as exc:
            self.fault(exc)
            return False
        return True
