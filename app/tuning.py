"""`flexarm tune`: the variables, objectives and constraints as the command line gives them, the
baselines a tune is compared with (the configuration's own gains, the LQR design), and what a
tune writes (front.csv, history.csv, front.png, best-<objective>.toml) and says.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import flexarm_core as fc
from flexarm_core.config import element_metadata, field_metadata, shown
from flexarm_core.result import torque_bounds
from flexarm_core.sweeps import OK, RUN_ERRORS, Outcome, metric_value, run_point
from flexarm_core.tune import (
    DEFAULT_CONSTRAINTS,
    DEFAULT_OBJECTIVES,
    GAINS,
    Constraint,
    TuneResult,
    Variable,
    variable,
)

from . import style
from .sweeping import SweepArgumentError, parse_number

NO_CONSTRAINTS = "none"  # --constraint none: no constraint at all


class TuneArgumentError(SweepArgumentError):
    """A --vary, --objective, --constraint, --budget or --seed that cannot be used (exit 2)."""


def parse_variable(config: fc.Config, argument: str) -> Variable:
    """"controller.g11" (its default range, tune.variable) or "controller.g11=1:50", each end
    within the field's allowed range."""
    path, equals, spec = (part.strip() for part in argument.partition("="))
    try:
        if not equals:
            return variable(config, path)
        low, colon, high = spec.partition(":")
        if not colon or ":" in high:
            raise TuneArgumentError(f"--vary {shown(argument)}: write PATH or PATH=LO:HI")
        meta = element_metadata(field_metadata(path))
        if "range" not in meta:
            return variable(config, path)  # refused there, by name
        return variable(config, path, *(float(parse_number(v, path, meta)) for v in (low, high)))
    except fc.ConfigError as exc:
        raise TuneArgumentError(f"--vary {exc}") from None


def parse_constraints(arguments: Sequence[str]) -> tuple[Constraint, ...]:
    """The --constraint arguments (default: DEFAULT_CONSTRAINTS; "none": no constraint)."""
    if not arguments:
        return DEFAULT_CONSTRAINTS
    if list(arguments) == [NO_CONSTRAINTS]:
        return ()
    try:
        return tuple(Constraint.parse(a) for a in arguments)
    except ValueError as exc:
        raise TuneArgumentError(f"--constraint {exc}") from None


@dataclass(frozen=True)
class Baseline:
    """A run the tune is compared with: the configuration's own gains, or the LQR design."""

    label: str
    config: fc.Config
    outcome: Outcome
    marker: str  # matplotlib marker in front.png


def reference_ratio(config: fc.Config) -> float | None:
    """The reference torques' peak over their bounds, as Metrics.peak_torque_ratio measures
    the applied ones (None if the configuration does not run): what feedback adds to."""
    try:
        result = fc.simulate(config)
    except RUN_ERRORS:
        return None
    return float(np.max(np.max(np.abs(result.torque_ref), axis=0) / torque_bounds(config)))


def baselines(config: fc.Config) -> list[Baseline]:
    """The configuration as it is and, for a controller with feedback, with the LQR design's
    gains (flexarm_core.lqr, default weights), each run."""
    runs = [Baseline(f"{config.name} gains", config, run_point(config), "*")]
    if config.controller.kind != "open-loop":
        from flexarm_core.lqr import lqr_design

        lqr = fc.replace_path(config, "controller", lqr_design(config).gains)
        runs.append(Baseline("LQR design", lqr, run_point(lqr), "D"))
    return runs


def gains_text(config: fc.Config, paths: Sequence[str] = GAINS) -> str:
    """"g11 = 3.28, g12 = 1.18, ..." of these paths' values."""
    return ", ".join(f"{p.rsplit('.', 1)[-1]} = {fc.get_path(config, p):.4g}" for p in paths)


def judged_text(result: TuneResult, outcome: Outcome) -> str:
    """The objectives of a run, "settling_time_s 1.629, ...", or why it has none."""
    if outcome.metrics is None:
        return f"failed ({outcome.status}: {outcome.message})"
    return ", ".join(f"{name} {metric_value(outcome.metrics, name):.4g}"
                     for name in result.objectives)


def broken(result: TuneResult, outcome: Outcome) -> list[str]:
    """The constraints a run's outcome breaks, as written."""
    if outcome.metrics is None:
        return [str(c) for c in result.constraints]
    return [str(c) for c in result.constraints
            if c.violation(metric_value(outcome.metrics, c.metric)) > 0]


def summary(result: TuneResult, compared: Sequence[Baseline]) -> list[str]:
    """What a tune found, in plain words: its runs, the baselines, whether anything on the
    front dominates the configuration's own gains, or that no run met the constraints."""
    ran = int(sum(o.status != "not run" for o in result.outcomes))
    constraints = ", ".join(map(str, result.constraints)) or "no constraints"
    lines = [f"{result.config.name}: {ran} runs, {int(result.feasible.sum())} feasible "
             f"({constraints}), {len(result.front)} on the front"]
    for base in compared:
        breaks = broken(result, base.outcome)
        lines.append(f"{base.label} ({gains_text(base.config)}): "
                     f"{judged_text(result, base.outcome)}"
                     + (f"; breaks {', '.join(breaks)}" if breaks else ""))
    own = compared[0].outcome
    if not len(result.front):
        lines.append(f"no run met {constraints}, so no gains in these ranges dominate the "
                     f"configuration's own" + least_violation(result))
        if "peak_torque_ratio" in (c.metric for c in result.constraints):
            ratio = reference_ratio(result.config)
            if ratio is not None:
                lines.append(f"(the reference torques alone peak at {ratio:.3f} times their "
                             "bounds, before any feedback)")
        return lines
    winners = result.dominating(own)
    if not len(winners):
        lines.append("no gains on the front dominate the configuration's own within these "
                     "ranges")
    else:
        best = winners[np.argmin(result.objective_values[winners, 0])]
        lines.append(f"{len(winners)} of the front's gains dominate the configuration's own "
                     f"(no worse in every objective, better in one, every constraint met); "
                     f"the best in {result.objectives[0]}: "
                     f"{gains_text(result.config_of(best), result.paths)}: "
                     f"{judged_text(result, result.outcomes[best])}")
    return lines


def least_violation(result: TuneResult) -> str:
    """", the closest run: ..." for a tune with no feasible run (or "" if none ran)."""
    ran = np.flatnonzero([o.status == OK for o in result.outcomes])
    if not len(ran):
        return ""
    closest = ran[np.argmin(result.violation[ran])]
    names = dict.fromkeys(c.metric for c in result.constraints)
    measured = ", ".join(f"{name} {metric_value(result.outcomes[closest].metrics, name):.4g}"
                         for name in names)
    return (f"; the closest: {measured} at "
            f"{gains_text(result.config_of(closest), result.paths)}")


def best_presets(result: TuneResult, out_dir: Path) -> list[Path]:
    """best-<objective>.toml: the front's run best in each objective, as a preset file that
    `flexarm simulate --config` reads."""
    paths = []
    for objective in result.objectives:
        index = result.best(objective)
        if index is None:
            continue
        config = result.config_of(index)
        description = (f"{result.config.name} tuned by flexarm tune (seed {result.seed}) for "
                       f"the least {objective}: {judged_text(result, result.outcomes[index])}")
        config = fc.replace_paths(config, {"name": f"{result.config.name} best {objective}"[:100],
                                           "description": description[:2000]})
        path = out_dir / f"best-{objective}.toml"
        path.write_text(fc.config_to_toml(config))
        paths.append(path)
    return paths


def scale_of(values: np.ndarray) -> str:
    """"log" for positive values spanning two decades or more, else "linear"."""
    finite = values[np.isfinite(values)]
    if len(finite) and finite.min() > 0 and finite.max() >= 100 * finite.min():
        return "log"
    return "linear"


def baseline_point(base: Baseline, objectives: Sequence[str]) -> np.ndarray:
    """A baseline's objectives (NaN for a failed run)."""
    metrics = base.outcome.metrics
    return np.array([math.nan if metrics is None else metric_value(metrics, name)
                     for name in objectives])


def plot_pair(ax: Axes, result: TuneResult, compared: Sequence[Baseline], i: int,
              j: int) -> None:
    """Objective j against objective i: every run, the front, the baselines."""
    F = result.objective_values
    ok = np.all(np.isfinite(F), axis=1)
    infeasible = ok & ~result.feasible
    ax.scatter(F[infeasible, i], F[infeasible, j], s=6, color="0.8", label="infeasible runs")
    ax.scatter(F[result.feasible, i], F[result.feasible, j], s=6, color="0.55",
               label="feasible runs")
    front = result.front
    ax.scatter(F[front, i], F[front, j], s=16, color=style.hex_color(style.PEAK),
               label="Pareto front", zorder=3)
    points = np.array([baseline_point(base, result.objectives) for base in compared])
    for base, point in zip(compared, points, strict=True):
        ax.scatter(point[[i]], point[[j]], s=90, marker=base.marker, color="black",
                   label=base.label, zorder=4)
    everything = np.vstack([F[ok], points])
    ax.set_xscale(scale_of(everything[:, i]))
    ax.set_yscale(scale_of(everything[:, j]))
    ax.set(xlabel=result.objectives[i], ylabel=result.objectives[j])
    ax.grid(alpha=0.3)


def write_front_plot(result: TuneResult, compared: Sequence[Baseline], path: Path) -> Path:
    """front.png: each pair of objectives (at most three pairs), every run in grey, the front
    in red, the baselines in black; one objective: it against the run number."""
    pairs = list(itertools.combinations(range(len(result.objectives)), 2))[:3]
    fig = Figure(figsize=(5.0 * max(1, len(pairs)) + 1.0, 4.2), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, max(1, len(pairs)), squeeze=False)[0]
    if pairs:
        for ax, (i, j) in zip(axes, pairs, strict=True):
            plot_pair(ax, result, compared, i, j)
    else:
        F = result.objective_values[:, 0]
        axes[0].scatter(np.arange(len(F)), F, s=6, color="0.55")
        axes[0].scatter(result.front, F[result.front], s=16,
                        color=style.hex_color(style.PEAK))
        axes[0].set(xlabel="run", ylabel=result.objectives[0], yscale=scale_of(F))
    axes[0].legend(fontsize="small")
    ran = int(sum(o.status != "not run" for o in result.outcomes))
    constraints = ", ".join(map(str, result.constraints)) or "no constraints"
    varied = ", ".join(path.rsplit(".", 1)[-1] for path in result.paths)
    fig.suptitle(f"{result.config.name}: tune of {varied} ({ran} runs, "
                 f"seed {result.seed}; {constraints}; front: {len(result.front)} runs"
                 + ("" if len(result.front) else ", no run met the constraints") + ")",
                 fontsize="medium")
    fig.savefig(path)
    return path


def write_tune(result: TuneResult, compared: Sequence[Baseline], out_dir: Path) -> list[Path]:
    """front.csv (the front's runs), history.csv (every run), front.png and the presets."""
    out_dir.mkdir(parents=True, exist_ok=True)
    front, history = out_dir / "front.csv", out_dir / "history.csv"
    result.to_csv(front, result.front)
    result.to_csv(history)
    return [front, history, write_front_plot(result, compared, out_dir / "front.png"),
            *best_presets(result, out_dir)]


def objectives_given(names: Sequence[str]) -> tuple[str, ...]:
    """The --objective names (default: DEFAULT_OBJECTIVES)."""
    return tuple(names) or DEFAULT_OBJECTIVES
