"""The tune rows of the benchmark: a 500-run tune of the paper preset's five gains (NSGA-II,
the default objectives and constraint, seed 1) on a local process pool over every core, its
throughput against the same 500 runs one by one in this process, and the optimiser's own time
per generation (ask and tell) against the time the generation's runs take on the pool.

The tune is driven as flexarm_core.tune.Tune.run drives it (ask, the generation's runs on the
executor by sweeps.run_all, tell), with a clock on each part, and each generation's runs are
made again one by one in this process right after, so that both rates are measured under the
same load. The pool is started and warmed up before it is timed, as in bench_sweeps.py.

bench.py calls `run()`; alone:

    .venv/bin/python bench/bench_tune.py [--quick]
"""

from __future__ import annotations

import os
import statistics
import time
from dataclasses import dataclass
from typing import Any

import flexarm_core as fc
from flexarm_core.sweeps import local_executor, run_all, run_changed, run_changed_points
from flexarm_core.tune import Tune

TARGET_POOL_EFFICIENCY = 0.8  # the tune's rate >= this x cores x the one-by-one rate
TARGET_OVERHEAD = 0.1  # the optimiser's time per generation <= this x its runs' time
SEED = 1


@dataclass
class Generation:
    """The clocks of one generation [s]."""

    optimiser: float  # ask + tell
    pool: float  # its runs on the pool
    serial: float  # the same runs one by one in this process, right after


def timed_tune(budget: int, executor: Any) -> tuple[Tune, list[Generation]]:
    """A tune run to its end, each generation timed (Generation); its runs are made again one
    by one right after the pool made them, so the two rates are measured under the same load
    (a shared machine's load drifts over a benchmark)."""
    tune = Tune(fc.load_preset("paper"), budget=budget, seed=SEED)
    generations = []
    while True:
        t0 = time.perf_counter()
        asked = tune.ask()
        t1 = time.perf_counter()
        if not asked:
            generations[-1].optimiser += t1 - t0  # the last ask, which finds the budget spent
            return tune, generations
        for index, outcome in run_all(executor, [(tune.config, c) for c in asked],
                                      run_changed_points):
            tune.record(index, outcome)
        t2 = time.perf_counter()
        tune.tell()
        t3 = time.perf_counter()
        for changes in asked:
            run_changed(tune.config, changes)
        generations.append(Generation(t1 - t0 + t3 - t2, t2 - t1, time.perf_counter() - t3))


def run(quick: bool = False) -> list[dict[str, Any]]:
    """The tune rows, as dicts of bench.Row fields."""
    budget = 100 if quick else 500
    cores = os.cpu_count() or 1
    paper = fc.load_preset("paper")
    with local_executor(cores) as pool:
        for future in [pool.submit(run_changed, paper, {}) for _ in range(4 * cores)]:
            future.result()  # warmed: every worker has run once
        for changes in ({}, {"controller.g13": 0.0}):
            run_changed(paper, changes)  # and this process
        tune, generations = timed_tune(budget, pool)
    assert len(tune.result().outcomes) == budget
    one_by_one = sum(g.serial for g in generations) / budget
    pooled = sum(g.pool + g.optimiser for g in generations) / budget
    speedup = statistics.median(g.serial / (g.pool + g.optimiser) for g in generations)
    overhead = [g.optimiser / g.pool for g in generations]
    return [
        {"case": f"tune: its {budget} runs one by one in one process", "unit": "s",
         "samples": [one_by_one], "target": None,
         "note": "per run, each generation right after the pool made it"},
        {"case": f"tune: {budget} runs of the five gains, local pool on {cores} cores",
         "unit": "s", "samples": [pooled], "target": None, "baseline_s": one_by_one,
         "ratio": speedup, "ratio_target": TARGET_POOL_EFFICIENCY * cores,
         "note": f"per run, optimiser included ({len(generations)} generations of "
                 f"{tune.population}); ratio: the tune's rate over one process's, median of "
                 f"the generations (target {TARGET_POOL_EFFICIENCY:g} x {cores} cores)"},
        {"case": "tune: the optimiser's own time per generation (ask + tell)", "unit": "s",
         "samples": [g.optimiser for g in generations], "target": None,
         "baseline_s": statistics.median(g.pool for g in generations),
         "ratio": 1 / statistics.median(overhead), "ratio_target": 1 / TARGET_OVERHEAD,
         "note": f"ratio: the generation's runs' time on the pool over it, median (target "
                 f"{1 / TARGET_OVERHEAD:g}, i.e. <= {TARGET_OVERHEAD:.0%}); worst "
                 f"{max(overhead):.1%}"},
    ]


if __name__ == "__main__":
    from alone import run_alone

    run_alone(__doc__, run)
