"""Parameter sweeps: every combination of values at some configuration paths, each a full
simulation, and their metrics as a table.

    >>> result = fc.sweep(fc.load_preset("paper"), {"maneuver.delta": [0.0, 0.1, 0.2],
    ...                                              "controller.g13": [-0.5, 0.0]})
    >>> result.column("tf_s")        # (6,), in grid order: the last path varies fastest

Runs go to any `concurrent.futures.Executor` (a process pool on every core by default; a Dask
cluster's `Client(...).get_executor()` for a larger study). A run that fails (an unreachable
target, a run over budget, an integrator failure) is a row with its error, not a failed sweep.
"""

from __future__ import annotations

import csv
import itertools
import os
import signal
import typing
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Executor, Future, as_completed
from dataclasses import dataclass, fields
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .config import Config, ConfigError, replace_paths
from .reference import UnreachableTargetError
from .result import Metrics, SimResult
from .simulation import SimulationError, simulate

if TYPE_CHECKING:  # the process pool (multiprocessing): imported by local_executor
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing.context import BaseContext

OK, NOT_RUN = "ok", "not run"  # a row's status, or the class of the error that stopped it
# Runs per task, at most: a task's own cost (pickling, a Dask scheduler's round trip: about as
# long as a paper-preset run) is then small beside its runs', and a sweep still has at least
# TASKS_AT_LEAST tasks to share among the workers (task_slices).
MAX_RUNS_PER_TASK, TASKS_AT_LEAST = 8, 16
RUN_ERRORS = (ConfigError, UnreachableTargetError, SimulationError)  # a row, not a crash
METRIC_FIELDS = frozenset(f.name for f in fields(Metrics))


@dataclass(frozen=True)
class Outcome:
    """What one run of a sweep gave: its metrics, or the error that stopped it."""

    status: str  # OK, NOT_RUN or the error's class name
    message: str = ""
    metrics: Metrics | None = None


def run_point(config: Config,
              simulate: Callable[[Config], SimResult] = simulate) -> Outcome:
    """Simulate one configuration of a sweep (in a worker) and keep only its metrics."""
    try:
        return Outcome(OK, metrics=simulate(config).metrics)
    except RUN_ERRORS as exc:
        return Outcome(type(exc).__name__, str(exc))


def run_points(configs: Sequence[Config]) -> list[Outcome]:
    """run_point for each configuration, in order: one task of a sweep."""
    return [run_point(config) for config in configs]


def metric_columns(metrics: Metrics) -> dict[str, Any]:
    """The metrics of one run as flat columns, as `flexarm simulate --json` names them, with
    pairs and lists split into _1, _2, ...; a missing settling time is NaN and the warnings
    are one text."""
    columns: dict[str, Any] = {}
    for f in fields(Metrics):
        value = getattr(metrics, f.name)
        if f.name == "warnings":
            columns[f.name] = "; ".join(value)
        elif isinstance(value, list):
            columns.update({f"{f.name}_{i + 1}": float(v) for i, v in enumerate(value)})
        else:
            columns[f.name] = np.nan if value is None else float(value)
    return columns


def metric_value(metrics: Metrics, name: str) -> float:
    """One numeric column of metric_columns(metrics) by name ("settling_time_s",
    "peak_torque_nm_2"), NaN where it is undefined or not a column, without the others."""
    value = getattr(metrics, name, None) if name in METRIC_FIELDS else None
    if value is None and name not in METRIC_FIELDS:
        field, _, index = name.rpartition("_")
        items = getattr(metrics, field, None) if field in METRIC_FIELDS else None
        if isinstance(items, list) and index.isdigit() and 1 <= int(index) <= len(items):
            value = items[int(index) - 1]
    return float(value) if isinstance(value, int | float) else np.nan


def metric_names(config: Config) -> set[str]:
    """The numeric keys of metric_columns for a run of this configuration, without running it:
    a pair gives _1 and _2, a link's frequencies one column per mode."""
    modes = {"link1_frequencies_hz": config.arm.n_modes[0],
             "link2_frequencies_hz": config.arm.n_modes[1]}
    hints = typing.get_type_hints(Metrics)
    names: set[str] = set()
    for f in fields(Metrics):
        if "label" not in f.metadata:  # the warnings are text
            continue
        if typing.get_origin(hints[f.name]) is list:
            names |= {f"{f.name}_{i + 1}" for i in range(modes.get(f.name, 2))}
        else:
            names.add(f.name)
    return names


def outcome_columns(outcomes: Sequence[Outcome],
                    names: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    """Columns of runs' outcomes, one row per run: status, message, then every metric column
    (NaN, or "" for the warnings, in a row whose run failed), or those `names`."""
    rows = [metric_columns(o.metrics) if o.metrics is not None else {} for o in outcomes]
    if names is None:
        names = list(dict.fromkeys(name for row in rows for name in row))
    table = {"status": np.array([o.status for o in outcomes], dtype=str),
             "message": np.array([o.message for o in outcomes], dtype=str)}
    for name in names:
        text = name == "warnings"
        table[name] = np.array([row.get(name, "" if text else np.nan) for row in rows])
    return table


def write_columns(table: Mapping[str, np.ndarray], path: str | Path) -> None:
    """Columns of equal length as CSV: a header of their names, then one row per entry."""
    with Path(path).open("w", newline="") as out:
        writer = csv.writer(out)
        writer.writerow(table)
        for row in zip(*table.values(), strict=True):
            writer.writerow(v.item() if isinstance(v, np.generic) else v for v in row)


@dataclass(frozen=True)
class SweepResult:
    """The runs of a sweep in grid order (the last path varies fastest), as columns.

    `paths` are the varied configuration paths and `axes` their values; `values[path]`,
    `status`, `message` and every metric column are arrays of shape (n_runs,). A failed run
    has its error's class in `status` and NaN metrics."""

    config: Config  # the configuration the sweep varies
    paths: tuple[str, ...]
    axes: tuple[tuple[Any, ...], ...]
    outcomes: tuple[Outcome, ...]

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(axis) for axis in self.axes)

    @property
    def points(self) -> list[tuple[Any, ...]]:
        """The varied values of each run, in grid order."""
        return list(itertools.product(*self.axes))

    @property
    def values(self) -> dict[str, np.ndarray]:
        """The value at each varied path per run: (n_runs,), or (n_runs, 2) for a pair."""
        points = self.points
        return {path: np.array([point[i] for point in points])
                for i, path in enumerate(self.paths)}

    @property
    def status(self) -> np.ndarray:
        return np.array([o.status for o in self.outcomes])

    @property
    def message(self) -> np.ndarray:
        return np.array([o.message for o in self.outcomes])

    @property
    def failed(self) -> list[tuple[dict[str, Any], str]]:
        """(the varied values, the message) of every run that did not succeed."""
        return [(dict(zip(self.paths, point, strict=True)), o.message)
                for point, o in zip(self.points, self.outcomes, strict=True) if o.status != OK]

    def columns(self) -> dict[str, np.ndarray]:
        """Every column: the varied paths (a pair as path[0], path[1]), status, message,
        then the metrics (read-only arrays, made once: a result's files and figure read them
        several times)."""
        return dict(self._table)

    @cached_property
    def _table(self) -> dict[str, np.ndarray]:
        table: dict[str, np.ndarray] = {}
        for path, values in self.values.items():
            if values.ndim == 1:
                table[path] = values
            else:
                table.update({f"{path}[{j}]": values[:, j] for j in range(values.shape[1])})
        table |= outcome_columns(self.outcomes)
        for column in table.values():
            column.flags.writeable = False
        return table

    def column(self, name: str) -> np.ndarray:
        """One column by name, e.g. "tf_s", "peak_torque_nm_1" or "maneuver.delta"."""
        table = self.columns()
        if name not in table:
            raise KeyError(f"no column {name!r}; the columns are {', '.join(table)}")
        return table[name]

    def grid(self, name: str) -> np.ndarray:
        """A numeric column shaped as the grid: (len(axes[0]), len(axes[1]), ...)."""
        return self.column(name).astype(float).reshape(self.shape)

    def to_csv(self, path: str | Path) -> None:
        """One row per run, with a header of the column names."""
        write_columns(self.columns(), path)

    def to_pandas(self) -> Any:
        """The columns as a pandas DataFrame (pandas is not a dependency of flexarm)."""
        import pandas as pd

        return pd.DataFrame(self.columns())


class Sweep:
    """A sweep being run: every combination is checked when it is made (ConfigError naming
    the path and its range, before any run starts); `run` yields as runs finish."""

    def __init__(self, config: Config, vary: Mapping[str, Sequence[Any]]) -> None:
        if not vary:
            raise ConfigError("sweep", "give at least one path to vary")
        self.config = config
        self.paths = tuple(vary)
        self.axes = tuple(tuple(values) for values in vary.values())
        for path, axis in zip(self.paths, self.axes, strict=True):
            if not axis:
                raise ConfigError(path, "give at least one value to sweep")
        self.configs = [replace_paths(config, dict(zip(self.paths, point, strict=True)))
                        for point in itertools.product(*self.axes)]
        self.outcomes: list[Outcome] = [Outcome(NOT_RUN)] * len(self.configs)

    def __len__(self) -> int:
        return len(self.configs)

    def run(self, executor: Executor) -> Iterator[int]:
        """Submit every run to the executor (run_all) and yield the index of each run as it
        finishes (its outcome is then in `outcomes`). Closing the iterator early cancels the
        rest."""
        for index, outcome in run_all(executor, self.configs, key=shared_reference):
            self.outcomes[index] = outcome
            yield index

    def result(self) -> SweepResult:
        """The runs so far (those that did not run have status "not run")."""
        return SweepResult(self.config, self.paths, self.axes, tuple(self.outcomes))


def run_changed(config: Config, changes: Mapping[str, Any]) -> Outcome:
    """run_point of `config` with the values at these paths replaced; values that do not make
    a configuration are a failed run too (its ConfigError)."""
    try:
        changed = replace_paths(config, changes)
    except ConfigError as exc:
        return Outcome(type(exc).__name__, str(exc))
    return run_point(changed)


def run_changed_points(runs: Sequence[tuple[Config, Mapping[str, Any]]]) -> list[Outcome]:
    """run_changed for each (configuration, changes), in order: one task of a tune (the
    configurations are made in the worker, where they cost the runs' time, not the caller's)."""
    return [run_changed(config, changes) for config, changes in runs]


def shared_reference(config: Config) -> tuple[Any, ...]:
    """What a run's rigid reference depends on: runs with the same (the same arm and maneuver,
    other gains) share it in a worker (flexarm_core.simulation keeps the last few); it is
    1.9 ms of a 7 ms paper-preset run made afresh on this 2-core machine."""
    return config.arm, config.maneuver


def task_slices(items: Sequence[Any], key: Callable[[Any], Any] | None = None) -> list[slice]:
    """Where run_all cuts the items into tasks: runs of consecutive items, at most `size` of
    them (MAX_RUNS_PER_TASK, and fewer in a sweep too small for TASKS_AT_LEAST tasks). With a
    `key`, consecutive items of the same key stay in one task, as long as there are no more of
    them than a sweep of TASKS_AT_LEAST tasks would give one (a δ × gain grid's gains, say):
    the runs of a task are made in order by one worker, which then makes their shared part
    once; a longer such run of items is cut into tasks of `size`, and items of different
    keys share a task only within `size`."""
    balance = max(1, len(items) // TASKS_AT_LEAST)
    size = min(MAX_RUNS_PER_TASK, balance)
    if key is None or not items:
        return [slice(i, i + size) for i in range(0, len(items), size)]
    keys = [key(item) for item in items]
    groups = [i for i in range(1, len(items)) if keys[i] != keys[i - 1]]
    tasks: list[slice] = []
    for start, stop in itertools.pairwise([0, *groups, len(items)]):
        if stop - start > balance:
            tasks += [slice(i, min(i + size, stop)) for i in range(start, stop, size)]
        elif tasks and stop - tasks[-1].start <= size:
            tasks[-1] = slice(tasks[-1].start, stop)  # with the group before, within size
        else:
            tasks.append(slice(start, stop))
    return tasks


def run_all(executor: Executor, items: Sequence[Any],
            task: Callable[[Sequence[Any]], list[Outcome]] = run_points,
            key: Callable[[Any], Any] | None = None) -> Iterator[tuple[int, Outcome]]:
    """`task` (run_points: items are configurations; run_changed_points) of every item on the
    executor, a few consecutive items per task (task_slices, with `key`), yielding (index,
    outcome) of each run as it finishes. Closing the iterator early cancels the tasks not
    started."""
    futures: dict[Future, int] = {executor.submit(task, items[part]): part.start
                                  for part in task_slices(items, key)}
    try:
        for future in as_completed(futures):
            yield from enumerate(future.result(), start=futures[future])
    finally:
        for future in futures:
            future.cancel()


def ignore_interrupts() -> None:
    """In a worker: Ctrl-C is for the program that runs the sweep to handle."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


WORKER_PRELOAD = "flexarm_core.worker"  # what the local workers' server imports


def worker_context() -> BaseContext:
    """The start method of the local workers: "forkserver" where there is one (Unix): each
    worker a fork of one server process that has imported WORKER_PRELOAD (safe from a threaded
    program, and a new worker imports nothing but the caller's main module, as a spawned one
    would); "spawn" elsewhere. The server starts with the first worker (or earlier: the
    `flexarm` command starts it before its own imports) and ends with the calling process."""
    import multiprocessing

    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload([WORKER_PRELOAD])
    return context


def local_executor(workers: int | None = None) -> ProcessPoolExecutor:
    """A process pool with one worker per core (worker_context: forked from a server that has
    imported what a run needs; safe from a threaded program)."""
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1,
                               mp_context=worker_context(), initializer=ignore_interrupts)


def sweep(config: Config, vary: Mapping[str, Sequence[Any]], executor: Executor | None = None,
          on_run: Callable[[int, int], None] | None = None) -> SweepResult:
    """Simulate every combination of the values at these configuration paths, e.g.
    sweep(config, {"maneuver.delta": [0, 0.1, 0.2], "controller.g13": [-0.25, 0]}), on
    `executor` (default: local_executor()); on_run(done, total) after each run."""
    study = Sweep(config, vary)
    own = executor is None
    executor = executor or local_executor()
    try:
        for done, _ in enumerate(study.run(executor), start=1):
            if on_run is not None:
                on_run(done, len(study))
    finally:
        if own:
            executor.shutdown(cancel_futures=True)
    return study.result()
