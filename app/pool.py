"""Simulations in worker processes for the explorer (`flexarm serve`): every tab's runs, its
comparisons and its sweeps, and other work it sends off (SimulationPool.run). The sweep command
and flexarm_core.sweep run on flexarm_core.sweeps' executors instead (a process pool or a Dask
cluster), and the other commands simulate in their own process.

Much of a run is Python and numpy that holds the GIL, so threads alone would run simulations
one at a time; a pool of processes, one per core, runs them side by side. Each worker is a
process of its own with a pipe to it, so one can be lost or stopped alone:

- a worker that dies (ended by the operating system when memory runs out, say) costs only the
  run it was doing (WorkerLostError); it is replaced and the next run goes ahead;
- a run that takes longer than the pool's time limit is stopped (RunTimeLimitError): its
  worker is ended and replaced;
- each tab calls through a `Lane` of its own: waiting runs get workers lane by lane, the lane
  served least recently first, so tabs take turns however many runs each asks for; a lane
  closed (its tab has gone) drops its runs still waiting at once (LaneClosedError);
- a heavy run (one its budget estimates over HEAVY_ESTIMATED_S) never takes the last free
  worker, so however many heavy runs are waiting, a light one (most take tens of
  milliseconds) gets a worker at once or after a light run ahead of it.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
import typing
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.context import SpawnProcess

import flexarm_core as fc
from flexarm_core.sweeps import Outcome, run_point

T = typing.TypeVar("T")
HEAVY_ESTIMATED_S = 0.1  # a run estimated longer is heavy (fc.RunBudget.estimated_s; the
# paper preset: 0.02 s)
START_TIMEOUT_S = 120.0  # a new worker must be ready within this
WORKER_NICENESS = 10  # the workers' CPU priority below the server's: runs wait, playback not
RESTART_DELAY_S = 1.0  # between attempts to start a worker that failed to start


def is_heavy(budget: fc.RunBudget) -> bool:
    """Whether a run of this budget is heavy: it never takes the last free worker."""
    return budget.estimated_s > HEAVY_ESTIMATED_S


class WorkerLostError(RuntimeError):
    """The worker process running a simulation died before it finished."""


class RunTimeLimitError(RuntimeError):
    """A simulation ran longer than the pool's time limit and was stopped."""


class LaneClosedError(RuntimeError):
    """A run was still waiting for a worker when its lane closed (its tab has gone)."""


def simulated(config: fc.Config, budget: fc.RunBudget) -> fc.SimResult:
    """fc.simulate(config, budget), the true root moment that the charts draw solved for here,
    in the worker, and sent with the result (SimResult.__getstate__): the server's own time
    is the playback and every tab's messages."""
    result = fc.simulate(config, budget)
    result.root_moment_true  # noqa: B018  (solved for and kept)
    return result


def serve_simulations(connection: Connection, preset: str) -> None:
    """A worker process: call each (function, args) received (`simulated` from
    Lane.__call__, or whatever SimulationPool.run is given) and send back (True, the
    result) or (False, the exception), until the pool closes the connection."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is for the parent to handle
    if hasattr(os, "nice"):  # the server's own work (playback, every tab's messages) first
        os.nice(WORKER_NICENESS)
    fc.simulate(fc.load_preset(preset))  # load the compiled kernels before the first real run
    connection.send(None)  # ready
    while True:
        try:
            job = connection.recv()
        except EOFError:
            return
        try:
            function, args = job
            reply: tuple[bool, object] = (True, function(*args))
        except Exception as exc:
            reply = (False, exc)
        try:
            connection.send(reply)
        except Exception as exc:  # an exception that cannot be pickled
            connection.send((False, RuntimeError(f"{type(exc).__name__}: {exc}")))


@dataclass(eq=False)
class Worker:
    process: SpawnProcess
    connection: Connection


@dataclass(eq=False)
class Waiter:
    """A run waiting for a worker."""

    lane: Lane
    heavy: bool
    arrival: int  # the pool's count of runs asked for, when this one was


class SimulationPool:
    """fc.simulate(config, budget) in `workers` processes (default: one per core), each
    warmed up on a preset; a call blocks the calling thread until the result is back.
    `time_limit` [s] stops a run that takes longer (None: no limit)."""

    def __init__(self, preset: str, workers: int | None = None,
                 time_limit: float | None = None) -> None:
        self.preset = preset
        self.workers = workers or os.cpu_count() or 2
        self.time_limit = time_limit
        self.max_heavy = max(1, self.workers - 1)  # heavy runs in progress at most
        self.context = multiprocessing.get_context("spawn")
        self.changed = threading.Condition()  # guards everything below
        self.members: list[Worker] = []  # every live worker, idle or busy
        self.idle: list[Worker] = []
        self.heavy_running = 0
        self.waiting: list[Waiter] = []
        self.asked = self.granted = 0  # runs asked for and given a worker, so far
        self.closed = False
        self.lane = Lane(self)  # for calls of the pool itself
        starting = [self._start() for _ in range(self.workers)]
        for worker in starting:
            self._wait_ready(worker)
        self.members, self.idle = list(starting), list(starting)

    # Workers --------------------------------------------------------------------------

    def _start(self) -> Worker:
        ours, theirs = self.context.Pipe()
        process = self.context.Process(target=serve_simulations, args=(theirs, self.preset),
                                       name="flexarm-simulation", daemon=True)
        process.start()
        theirs.close()
        return Worker(process, ours)

    @staticmethod
    def _wait_ready(worker: Worker) -> None:
        try:
            if worker.connection.poll(START_TIMEOUT_S) and worker.connection.recv() is None:
                return
        except (EOFError, OSError):
            pass
        worker.process.kill()
        raise RuntimeError("a simulation worker process failed to start")

    def _replace(self, worker: Worker) -> None:
        """End a worker and start another in its place, in the background."""
        worker.process.kill()
        worker.connection.close()
        with self.changed:
            if worker in self.members:
                self.members.remove(worker)
        threading.Thread(target=self._add_worker, name="simulation-restart", daemon=True).start()

    def _add_worker(self) -> None:
        while not self.closed:
            try:
                worker = self._start()
                self._wait_ready(worker)
            except (OSError, RuntimeError) as exc:
                print(f"flexarm: {exc}; trying again", file=sys.stderr)
                threading.Event().wait(RESTART_DELAY_S)
                continue
            with self.changed:
                if self.closed:
                    worker.process.kill()
                    return
                self.members.append(worker)
                self.idle.append(worker)
                self.changed.notify_all()
            return

    # Scheduling -----------------------------------------------------------------------

    def _granted(self, waiter: Waiter) -> bool:
        """Whether this waiting run gets a worker now: the idle workers go to the waiting runs
        lane by lane, the lane served least recently first (then in arrival order), skipping
        heavy runs while max_heavy of them are in progress."""
        free, heavy_free = len(self.idle), self.max_heavy - self.heavy_running
        for other in sorted(self.waiting, key=lambda w: (w.lane.served, w.arrival)):
            if free == 0:
                return False
            if other.heavy and heavy_free == 0:
                continue
            if other is waiter:
                return True
            free, heavy_free = free - 1, heavy_free - other.heavy
        return False

    def _acquire(self, heavy: bool, lane: Lane) -> Worker:
        with self.changed:
            self.asked += 1
            waiter = Waiter(lane, heavy, self.asked)
            self.waiting.append(waiter)
            try:
                while not (self.closed or lane.closed or self._granted(waiter)):
                    self.changed.wait()
            finally:
                self.waiting.remove(waiter)
            if self.closed:
                raise RuntimeError("the simulation pool has been closed")
            if lane.closed:
                self.changed.notify_all()  # its place in the queue is free for the others
                raise LaneClosedError("the tab that asked for this run has gone")
            self.granted += 1
            lane.served = self.granted
            self.heavy_running += heavy
            return self.idle.pop()

    def _release(self, worker: Worker, heavy: bool, healthy: bool) -> None:
        with self.changed:
            self.heavy_running -= heavy
            if healthy:
                self.idle.append(worker)
            self.changed.notify_all()
        if not healthy:
            self._replace(worker)

    # Runs -----------------------------------------------------------------------------

    def __call__(self, config: fc.Config, budget: fc.RunBudget | None = None) -> fc.SimResult:
        """Lane.__call__, in the pool's own lane."""
        return self.lane(config, budget)

    def measure(self, config: fc.Config) -> Outcome:
        """Lane.measure, in the pool's own lane."""
        return self.lane.measure(config)

    def run(self, function: typing.Callable[..., T], *args: object) -> T:
        """Lane.run, in the pool's own lane."""
        return self.lane.run(function, *args)

    def new_lane(self) -> Lane:
        """A lane of its own, for one tab."""
        return Lane(self)

    def _run(self, job: object, heavy: bool, lane: Lane) -> object:
        worker = self._acquire(heavy, lane)
        while not worker.process.is_alive():  # died while idle: that costs no run
            self._release(worker, heavy, healthy=False)
            worker = self._acquire(heavy, lane)
        healthy = False
        try:
            worker.connection.send(job)
            if not worker.connection.poll(self.time_limit):
                raise RunTimeLimitError(
                    f"the run took longer than the limit of {self.time_limit:g} s a run may take "
                    "here, and was stopped; shorten it (simulation.settle, fewer modes)")
            ok, value = worker.connection.recv()
            healthy = True
        except (EOFError, OSError) as exc:
            raise WorkerLostError(
                "the worker process running this simulation stopped (the operating system "
                "may have ended it for lack of memory); it has been replaced, and the next "
                "run will go ahead") from exc
        finally:
            self._release(worker, heavy, healthy)
        if not ok:
            raise typing.cast(Exception, value)
        return value

    def close(self) -> None:
        """End every worker; runs waiting for one fail with RuntimeError."""
        with self.changed:
            self.closed = True
            members, self.members, self.idle = self.members, [], []
            self.changed.notify_all()
        for worker in members:
            worker.process.kill()
            worker.connection.close()
        for worker in members:
            worker.process.join(timeout=5.0)


class Lane:
    """One tab's calls into a SimulationPool: waiting runs get workers lane by lane, the lane
    served least recently first; `close` makes the lane's calls still waiting for a worker fail
    at once (LaneClosedError), and its later ones too. A call blocks the calling thread until
    its result is back."""

    def __init__(self, pool: SimulationPool) -> None:
        self.pool = pool
        self.served = 0  # the pool's count of runs given a worker, at this lane's last
        self.closed = False

    def __call__(self, config: fc.Config, budget: fc.RunBudget | None = None) -> fc.SimResult:
        """Simulate config in a worker; raises what fc.simulate raises (its ConfigError for a
        run over budget before any worker is taken), WorkerLostError, RunTimeLimitError or
        LaneClosedError. `budget`, fc.run_budget(config) if already computed, tells a heavy
        run and goes with the config to the worker's fc.simulate (which refuses another
        config's)."""
        budget = fc.run_budget(config) if budget is None else budget
        heavy = is_heavy(budget)
        return typing.cast(fc.SimResult,
                           self.pool._run((simulated, (config, budget)), heavy, self))

    def measure(self, config: fc.Config) -> Outcome:
        """flexarm_core.sweeps.run_point(config) in a worker: a sweep's run, its metrics only
        (no arrays come back), heavy or light by its budget as a run is; raises what __call__
        raises but the run's own errors, which are its outcome."""
        try:
            heavy = is_heavy(fc.run_budget(config))
        except fc.ConfigError as exc:
            return Outcome(type(exc).__name__, str(exc))
        return typing.cast(Outcome, self.pool._run((run_point, (config,)), heavy, self))

    def run(self, function: typing.Callable[..., T], *args: object) -> T:
        """function(*args) in a worker, as a light run (function: a module's, args picklable):
        off the calling process, under the same time limit; raises what it raises,
        WorkerLostError, RunTimeLimitError or LaneClosedError."""
        return typing.cast(T, self.pool._run((function, args), False, self))

    def close(self) -> None:
        with self.pool.changed:
            self.closed = True
            self.pool.changed.notify_all()
