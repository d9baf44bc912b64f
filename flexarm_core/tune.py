"""Tuning: the trade-off between objectives that some configuration values (the controller's
five gains, by default) can reach, found by a multi-objective search.

    >>> tune = Tune(fc.load_preset("paper"), budget=500, seed=1)
    >>> result = tune_gains(tune)            # on a local process pool
    >>> result.front                         # the Pareto-optimal runs, indices into the history
    >>> result.config_of(result.front[0])    # a configuration to simulate or save

Each point is a full simulation (sweeps.run_point) judged on metric columns as
sweeps.metric_columns names them: `objectives` to minimise (by default the settling time, the
residual vibration energy and the peak torque ratio, Metrics.peak_torque_ratio) under
`constraints` (by default peak_torque_ratio <= 1: both joints' peak torques within η̈max, or
within the motors' limits where they are set). A run that fails (an integrator failure, a
reference that cannot reach the target) or leaves a judged metric undefined (it does not
settle) is infeasible, never an error.

The search is pymoo's NSGA-II (pip install 'flexarm[tune]'), asked for a generation of
configurations at a time and told their outcomes (`ask`, `tell`), so the runs can go anywhere:
`run` sends each generation to a concurrent.futures.Executor as a sweep does (a process pool,
a Dask cluster's executor), the explorer to a tab's run queue. A tune is reproducible: the same
configuration, variables, objectives, constraints, budget and seed ask for the same runs,
whatever order they finish in.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from .config import Config, ConfigError, field_metadata, get_path, replace_paths, shown
from .sweeps import (
    NOT_RUN,
    OK,
    Outcome,
    metric_columns,
    metric_names,
    metric_value,
    outcome_columns,
    run_all,
    run_changed_points,
    write_columns,
)

GAINS = tuple(f"controller.{g}" for g in ("g11", "g12", "g13", "g21", "g22"))
DEFAULT_OBJECTIVES = ("settling_time_s", "residual_vibration_energy_j", "peak_torque_ratio")
GAIN_DECADES = 1.0  # a positive gain is searched this many decades either side of its value
MAX_BUDGET = 20_000  # runs in one tune
SEED_RANGE = (0, 2**32 - 1)  # the seeds a command line or a tab takes
SIGNIFICANT_DIGITS = 6  # a varied value is run (and written) rounded to this many digits
FAILED = 1e30  # what the optimiser is told of an objective a run left undefined


@dataclass(frozen=True)
class Variable:
    """A configuration value the search varies, in [low, high]; on a log scale if `log`."""

    path: str
    low: float
    high: float
    log: bool = False

    def __post_init__(self) -> None:
        if not self.low < self.high:
            raise ConfigError(self.path, f"the range to tune must have low < high, got "
                                         f"[{self.low:g}, {self.high:g}]")
        if self.log and self.low <= 0:
            raise ConfigError(self.path, "a log scale needs a positive range")

    @property
    def bounds(self) -> tuple[float, float]:
        """The range as the optimiser searches it (log10 of it on a log scale)."""
        if self.log:
            return math.log10(self.low), math.log10(self.high)
        return self.low, self.high

    def value(self, x: float) -> float:
        """The value at the optimiser's coordinate x, within the range, rounded to
        SIGNIFICANT_DIGITS."""
        value = 10.0 ** x if self.log else x
        return min(max(float(f"{value:.{SIGNIFICANT_DIGITS}g}"), self.low), self.high)


def variable(config: Config, path: str, low: float | None = None,
             high: float | None = None) -> Variable:
    """The variable at `path`, a number field of the configuration, within [low, high] or by
    default within its allowed range, but for a positive gain (g11, g12, g21, g22): GAIN_DECADES
    either side of its value in `config`. A range whose low end is positive and whose high end
    is ten times that or more is searched on a log scale. ConfigError naming the path for one
    that is not a number field or a range outside the allowed one."""
    meta = field_metadata(path)
    if meta.get("pair") and not path.endswith("]"):
        raise ConfigError(path, f"a pair; tune one element of it, e.g. {path}[0]")
    if "range" not in meta:
        raise ConfigError(path, "not a number that can be tuned")
    if low is None and high is None and path in GAINS and path != "controller.g13":
        value = float(get_path(config, path))
        low, high = value / 10**GAIN_DECADES, value * 10**GAIN_DECADES
        low, high = within_range(path, low), within_range(path, high)
    else:
        allowed = meta["range"]
        low = within_range(path, allowed[0]) if low is None else float(low)
        high = within_range(path, allowed[1]) if high is None else float(high)
        for end in (low, high):
            if within_range(path, end) != end:
                lo, hi, lo_open, hi_open = allowed
                raise ConfigError(path, f"the range to tune must be within "
                                        f"{'(' if lo_open else '['}{lo:g}, {hi:g}"
                                        f"{')' if hi_open else ']'}, got {end:g}")
    return Variable(path, low, high, log=low > 0 and high >= 10 * low)


def within_range(path: str, value: float) -> float:
    """value held within the allowed range of the number field at `path` (an open end: the
    nearest value inside it)."""
    lo, hi, lo_open, hi_open = field_metadata(path)["range"]
    lo = float(np.nextafter(lo, math.inf)) if lo_open else lo
    hi = float(np.nextafter(hi, -math.inf)) if hi_open else hi
    return min(max(value, lo), hi)


CONSTRAINT = re.compile(r"^\s*([\w\[\]]+)\s*(<=|>=)\s*(\S+)\s*$")


@dataclass(frozen=True)
class Constraint:
    """metric <= bound (or >= bound if not `upper`): a run that breaks it is infeasible."""

    metric: str
    bound: float
    upper: bool = True

    @classmethod
    def parse(cls, text: str) -> Constraint:
        """"peak_torque_ratio<=1" or "settling_time_s >= 0.5"; ValueError otherwise."""
        found = CONSTRAINT.match(text)
        if found is None:
            raise ValueError(f"{text!r}: write METRIC<=VALUE or METRIC>=VALUE")
        metric, sign, number = found.groups()
        try:
            bound = float(number)
        except ValueError:
            bound = math.nan
        if not math.isfinite(bound):
            raise ValueError(f"{text!r}: {number!r} is not a finite number")
        return cls(metric, bound, sign == "<=")

    def __str__(self) -> str:
        return f"{self.metric} {'<=' if self.upper else '>='} {self.bound:g}"

    def violation(self, value: float) -> float:
        """How far `value` breaks the constraint, relative to |bound| (0 if it holds; 1 for an
        undefined value, NaN)."""
        if math.isnan(value):
            return 1.0
        excess = value - self.bound if self.upper else self.bound - value
        return max(excess, 0.0) / (abs(self.bound) or 1.0)


DEFAULT_CONSTRAINTS = (Constraint("peak_torque_ratio", 1.0),)


def dominates(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether objective vector a is no worse than b in every objective and better in one."""
    return bool(np.all(a <= b) and np.any(a < b))


def non_dominated(points: np.ndarray) -> np.ndarray:
    """Indices of the rows of points (k, m) that no other row dominates (equal rows all)."""
    keep = []
    for i, point in enumerate(points):
        no_worse = np.all(points <= point, axis=1)
        better = np.any(points < point, axis=1)
        if not np.any(no_worse & better):
            keep.append(i)
    return np.array(keep, dtype=int)


@dataclass(frozen=True, eq=False)
class TuneResult:
    """The runs of a tune, in the order they were asked for, and its Pareto front.

    `values` (n_runs, n_variables) holds each run's varied values (the variables' order),
    `generation` (n_runs,) the generation that asked for it and `outcomes` its metrics or
    error (status "not run" for one a stopped tune did not run). The arrays derived from them:
    `objective_values` (n_runs, n_objectives), NaN where a run failed; `violation` (n_runs,),
    the sum of the constraints' relative violations; `feasible` (n_runs,); and `front`
    (n_front,), the indices of the feasible runs that no other feasible run dominates, by the
    first objective."""

    config: Config  # the configuration the variables vary
    variables: tuple[Variable, ...]
    objectives: tuple[str, ...]
    constraints: tuple[Constraint, ...]
    seed: int
    values: np.ndarray
    generation: np.ndarray
    outcomes: tuple[Outcome, ...]

    @property
    def paths(self) -> tuple[str, ...]:
        return tuple(v.path for v in self.variables)

    def judged(self, name: str) -> np.ndarray:
        """(n_runs,) a metric column of every run as a float, NaN where undefined."""
        return np.array([metric_of(o, name) for o in self.outcomes])

    @cached_property
    def objective_values(self) -> np.ndarray:
        return np.column_stack([self.judged(name) for name in self.objectives]).reshape(
            len(self.outcomes), len(self.objectives))

    @cached_property
    def violation(self) -> np.ndarray:
        return np.array([sum(c.violation(metric_of(o, c.metric)) for c in self.constraints)
                         for o in self.outcomes])

    @cached_property
    def feasible(self) -> np.ndarray:
        ran = np.array([o.status == OK for o in self.outcomes], dtype=bool)
        defined = np.all(np.isfinite(self.objective_values), axis=1)
        return ran & defined & (self.violation == 0)

    @cached_property
    def front(self) -> np.ndarray:
        candidates = np.flatnonzero(self.feasible)
        front = candidates[non_dominated(self.objective_values[candidates])]
        return front[np.argsort(self.objective_values[front, 0], kind="stable")]

    def changes(self, index: int) -> dict[str, float]:
        """The varied values of run `index`, by path."""
        return dict(zip(self.paths, (float(v) for v in self.values[index]), strict=True))

    def config_of(self, index: int) -> Config:
        """The configuration of run `index` (the tuned configuration with its values)."""
        return replace_paths(self.config, self.changes(index))

    def best(self, objective: str) -> int | None:
        """The front's run that is best in one objective (None for an empty front)."""
        if not len(self.front):
            return None
        column = self.objectives.index(objective)
        return int(self.front[np.argmin(self.objective_values[self.front, column])])

    def dominating(self, outcome: Outcome) -> np.ndarray:
        """The front's runs that dominate another run's outcome (the configuration's own
        gains, say): feasible, and no worse than it in every objective, better in one."""
        other = np.array([metric_of(outcome, name) for name in self.objectives])
        other = np.where(np.isnan(other), math.inf, other)  # a failed run: anything beats it
        return np.array([i for i in self.front if dominates(self.objective_values[i], other)],
                        dtype=int)

    def columns(self, indices: Sequence[int] | np.ndarray | None = None
                ) -> dict[str, np.ndarray]:
        """The varied values, generation, feasible, status, message and every metric column
        of these runs (default: all of them, in the order asked)."""
        rows = np.arange(len(self.outcomes)) if indices is None else np.asarray(indices, int)
        table: dict[str, np.ndarray] = {path: self.values[rows, i]
                                        for i, path in enumerate(self.paths)}
        table["generation"] = self.generation[rows]
        table["feasible"] = self.feasible[rows]
        ran = next((o.metrics for o in self.outcomes if o.metrics is not None), None)
        names = None if ran is None else list(metric_columns(ran))  # an empty front's too
        return table | outcome_columns([self.outcomes[i] for i in rows], names)

    def to_csv(self, path: str | Path, indices: Sequence[int] | np.ndarray | None = None
               ) -> None:
        """One row per run (`columns`), with a header of the column names."""
        write_columns(self.columns(indices), path)


def metric_of(outcome: Outcome, name: str) -> float:
    """A metric column of a run (sweeps.metric_value), NaN for a failed run."""
    return math.nan if outcome.metrics is None else metric_value(outcome.metrics, name)


def default_population(budget: int) -> int:
    """Configurations per generation: a tenth of the budget, between 8 and 40."""
    return max(8, min(40, budget // 10))


@dataclass
class Asked:
    """One run asked for: its varied values and its outcome once known."""

    values: tuple[float, ...]
    generation: int
    outcome: Outcome = field(default_factory=lambda: Outcome(NOT_RUN))


class Tune:
    """A tune being run (module docstring): `ask` for a generation's configurations, run them,
    `tell` their outcomes, until `ask` has none; `result` at any time. Everything is checked
    when it is made: ConfigError naming the path, metric or budget at fault."""

    def __init__(self, config: Config, variables: Sequence[Variable] | None = None,
                 objectives: Sequence[str] = DEFAULT_OBJECTIVES,
                 constraints: Sequence[Constraint] = DEFAULT_CONSTRAINTS,
                 budget: int = 500, seed: int = 0, population: int | None = None) -> None:
        variables = tuple(variables) if variables is not None else tuple(
            variable(config, path) for path in GAINS)
        check_tune(config, variables, objectives, constraints, budget)
        self.config, self.variables = config, variables
        self.objectives, self.constraints = tuple(objectives), tuple(constraints)
        self.budget, self.seed = budget, seed
        self.population = min(population or default_population(budget), budget)
        self.asked: list[Asked] = []  # every run asked for, in order
        self.waiting: Any = None  # the generation asked for and not yet told (pymoo's)
        self.algorithm, self.problem = self._setup()

    def _setup(self) -> tuple[Any, Any]:
        try:
            from pymoo.algorithms.moo.nsga2 import NSGA2
            from pymoo.core.problem import Problem
        except ImportError:
            raise ConfigError("tune", "needs pymoo: pip install 'flexarm[tune]'") from None
        lows, highs = zip(*(v.bounds for v in self.variables), strict=True)
        problem = Problem(n_var=len(self.variables), n_obj=len(self.objectives),
                          n_ieq_constr=len(self.constraints) + 1, xl=np.array(lows),
                          xu=np.array(highs))
        algorithm = NSGA2(pop_size=self.population, eliminate_duplicates=True)
        algorithm.setup(problem, termination=("n_eval", self.budget), seed=self.seed)
        return algorithm, problem

    @property
    def generation(self) -> int:
        return self.asked[-1].generation + 1 if self.asked else 0

    def ask(self) -> list[dict[str, float]]:
        """The runs of the next generation, each the values to set on `config` (path ->
        value; sweeps.run_changed runs one), none once the budget is spent or while the last
        generation's outcomes are still to be told."""
        remaining = self.budget - len(self.asked)
        if remaining <= 0 or self.waiting is not None:
            return []
        self.waiting = self.algorithm.ask()[:remaining]
        if not len(self.waiting):  # every offspring a duplicate of a run before: the end
            self.waiting = None
            return []
        generation = self.generation
        for x in self.waiting.get("X"):
            self.asked.append(Asked(tuple(v.value(float(xi)) for v, xi in
                                          zip(self.variables, x, strict=True)), generation))
        return [self.changes(a.values) for a in self._generation()]

    def changes(self, values: Sequence[float]) -> dict[str, float]:
        """The varied values of a run, by path."""
        return dict(zip((v.path for v in self.variables), values, strict=True))

    def _generation(self) -> list[Asked]:
        """The runs of the generation waiting to be told."""
        return self.asked[len(self.asked) - len(self.waiting):]

    def record(self, index: int, outcome: Outcome) -> None:
        """The outcome of run `index` of the last `ask`, as soon as it is known (so a stopped
        tune keeps it)."""
        self._generation()[index].outcome = outcome

    def tell(self, outcomes: Sequence[Outcome] | None = None) -> None:
        """The outcomes of the configurations of the last `ask`, in its order (or those given
        to `record` already), to the optimiser."""
        if self.waiting is None:
            raise RuntimeError("Tune.tell: no generation was asked for")
        if outcomes is not None:
            for index, outcome in enumerate(outcomes):
                self.record(index, outcome)
        from pymoo.core.evaluator import Evaluator
        from pymoo.problems.static import StaticProblem

        judged = [self._judged(a.outcome) for a in self._generation()]
        F = np.array([f for f, _ in judged]).reshape(len(judged), len(self.objectives))
        G = np.array([g for _, g in judged]).reshape(len(judged), len(self.constraints) + 1)
        Evaluator().eval(StaticProblem(self.problem, F=F, G=G), self.waiting)
        self.algorithm.tell(infills=self.waiting)
        self.waiting = None

    def _judged(self, outcome: Outcome) -> tuple[np.ndarray, np.ndarray]:
        """What the optimiser is told of a run: its objectives (FAILED where undefined) and
        its constraints' violations, then 1 if it failed or left an objective undefined
        (an infeasible run), else 0."""
        objectives = np.array([metric_of(outcome, name) for name in self.objectives])
        undefined = outcome.status != OK or not np.all(np.isfinite(objectives))
        violations = [c.violation(metric_of(outcome, c.metric)) for c in self.constraints]
        return (np.where(np.isfinite(objectives), objectives, FAILED),
                np.array([*violations, 1.0 if undefined else 0.0]))

    def run(self, executor: Executor) -> Iterator[int]:
        """Ask, run each generation on the executor (sweeps.run_all) and tell, until the budget
        is spent, yielding the number of runs done after each one. Closing the iterator early
        cancels the runs not started; what finished stays in `result`."""
        done = 0
        while runs := self.ask():
            for index, outcome in run_all(executor, [(self.config, changes) for changes in runs],
                                          run_changed_points):
                self.record(index, outcome)
                done += 1
                yield done
            self.tell()

    def result(self) -> TuneResult:
        """The runs so far, in the order asked for."""
        values = np.array([a.values for a in self.asked], dtype=float).reshape(
            len(self.asked), len(self.variables))
        return TuneResult(self.config, self.variables, self.objectives, self.constraints,
                          self.seed, values, np.array([a.generation for a in self.asked], int),
                          tuple(a.outcome for a in self.asked))


def check_tune(config: Config, variables: Sequence[Variable], objectives: Sequence[str],
               constraints: Sequence[Constraint], budget: int) -> None:
    """ConfigError naming what cannot be tuned, its field "vary", "objective", "constraint" or
    "budget": no variable, a path twice, no objective or one twice, a metric that is not a
    number column of a run, a budget out of [1, MAX_BUDGET]."""
    if not variables:
        raise ConfigError("vary", "give at least one value to vary")
    paths = [v.path for v in variables]
    for path in paths:
        if paths.count(path) > 1:
            raise ConfigError("vary", f"{path} is varied twice")
        get_path(config, path)  # an element index beyond a pair
    if not objectives or len(set(objectives)) < len(objectives):
        raise ConfigError("objective", "give at least one objective, each once")
    names = metric_names(config)
    for kind, metrics in (("objective", objectives), ("constraint", [c.metric for c in
                                                                     constraints])):
        for name in metrics:
            if name not in names:
                raise ConfigError(kind, f"{shown(name)} is not a metric; the metrics are "
                                        f"{', '.join(sorted(names))}")
    if isinstance(budget, bool) or not isinstance(budget, int) or not 1 <= budget <= MAX_BUDGET:
        raise ConfigError("budget", f"must be a whole number of runs in [1, {MAX_BUDGET:,}], "
                                    f"got {shown(budget)}")


def tune_gains(tune: Tune, executor: Executor | None = None,
               on_run: Callable[[int, int], None] | None = None) -> TuneResult:
    """Run a tune to its end on `executor` (default: sweeps.local_executor()); on_run(done,
    budget) after each run."""
    from .sweeps import local_executor

    own = executor is None
    executor = executor or local_executor()
    try:
        for done in tune.run(executor):
            if on_run is not None:
                on_run(done, tune.budget)
    finally:
        if own:
            executor.shutdown(cancel_futures=True)
    return tune.result()
