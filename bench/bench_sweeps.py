"""The sweep rows of the benchmark: a 200-run δ × g13 sweep of the paper preset, run one by one
in this process, on a local process pool over every core, and on a Dask cluster of two local
worker processes started here; one run inside a sweep (metrics only) against a full
`simulate()` of the same configuration; and the `flexarm sweep` command as a whole process, a
4-run and the 200-run sweep (with its files and trade-off figure), run in turn with `flexarm
simulate --preset paper --json`.

A sweep's run keeps only its metrics, and runs that differ only in their gains share the arm's
model, the reference's plan and the reference (flexarm_core.simulation keeps the last few); a
lone simulate() has none of them and computes every series.

Rates are compared within this run: the pool against cores × the one-by-one rate, Dask against
the pool. Pools are started and warmed up (every worker has run once) before they are timed, as
a study that runs for minutes would see them; the command starts its own, and its time is the
process's from start to exit. The command's fixed cost (a 4-run sweep's whole process less its
runs at the one-by-one rate) is judged against the simulate command's whole process, and its
runs' rate (the 196 runs the 200-run sweep has beyond the 4-run one, over the difference of
their processes' times) against cores × the one-by-one rate.

bench.py calls `run()`; alone:

    .venv/bin/python bench/bench_sweeps.py [--quick]
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

import numpy as np

import flexarm_core as fc
from flexarm_core import simulation
from flexarm_core.sweeps import local_executor, run_point

TARGET_POOL_EFFICIENCY = 0.8  # the pool's rate >= this x cores x the one-by-one rate
TARGET_DASK_SHARE = 0.7  # Dask's rate >= this x the pool's
TARGET_POINT_SHARE = 0.6  # a run inside a sweep takes <= this share of a full simulate()
TARGET_COMMAND_EXTRA_S = 1.0  # the sweep command's fixed cost <= simulate's process + this
DASK_WORKERS = 2
ROOT = Path(__file__).resolve().parent.parent
SIMULATE_ARGS = ["simulate", "--preset", "paper", "--json"]


def grid(quick: bool) -> dict[str, list[float]]:
    """δ x g13: 20 x 10 = 200 runs (5 x 4 with --quick)."""
    n_delta, n_g13 = (5, 4) if quick else (20, 10)
    return {"maneuver.delta": np.linspace(0.0, 0.3, n_delta).round(6).tolist(),
            "controller.g13": np.linspace(-0.5, 0.25, n_g13).round(6).tolist()}


def warmed(executor: Executor, workers: int) -> Executor:
    """The executor once each of its workers has run a simulation (imports and kernels)."""
    paper = fc.load_preset("paper")
    for future in [executor.submit(run_point, paper) for _ in range(4 * workers)]:
        future.result()
    return executor


def timed_sweep(vary: dict[str, list[float]], executor: Executor | None) -> float:
    """Seconds for the sweep on the executor (None: one by one in this process)."""
    paper = fc.load_preset("paper")
    start = time.perf_counter()
    if executor is None:
        study = fc.Sweep(paper, vary)
        outcomes = [run_point(config) for config in study.configs]
        assert all(o.status == "ok" for o in outcomes)
    else:
        result = fc.sweep(paper, vary, executor)
        assert (result.status == "ok").all()
    return time.perf_counter() - start


def grid_arguments(vary: dict[str, list[float]]) -> list[str]:
    """The same grid as `flexarm sweep` options: --vary PATH=V1,V2,... for each path."""
    return [argument for path, values in vary.items()
            for argument in ("--vary", f"{path}={','.join(f'{v:g}' for v in values)}")]


def process_seconds(args: list[str]) -> float:
    """Wall seconds of `flexarm ARGS` (the installed console script) from its start to its
    exit; bytecode is written and read as by an installed flexarm."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    command = [str(Path(sys.executable).with_name("flexarm")), *args]
    start = time.perf_counter()
    subprocess.run(command, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, check=True)
    return time.perf_counter() - start


def command_rows(cores: int, repeats: int) -> list[dict[str, Any]]:
    """`flexarm sweep` as a whole process: a 2 x 2 and the 20 x 10 δ x g13 grid (the same
    trade-off figure, heat maps), run in turn with `flexarm simulate --preset paper --json` and
    the 200 runs one by one in this process (the rate the command's is judged by: measured in
    each round, as a shared machine's load drifts), after one untimed round."""
    small, large = ({"maneuver.delta": [0.0, 0.3], "controller.g13": [-0.5, 0.25]},
                    grid(quick=False))
    n_small, n_large = (len(v["maneuver.delta"]) * len(v["controller.g13"])
                        for v in (small, large))
    with tempfile.TemporaryDirectory() as tmp:
        sweeps = [["sweep", "--preset", "paper", *grid_arguments(vary), "--quiet", "-o",
                   str(Path(tmp) / name)] for name, vary in (("small", small), ("large", large))]
        times: list[tuple[float, ...]] = []
        for _ in range(repeats + 1):
            times.append((*(process_seconds(args) for args in (SIMULATE_ARGS, *sweeps)),
                          timed_sweep(large, None) / n_large))
        written = sorted(path.name for path in (Path(tmp) / "large").iterdir())
    simulate_s, small_s, large_s, one_by_one_s = (list(t) for t in zip(*times[1:], strict=True))
    one_by_one = statistics.median(one_by_one_s)
    simulate_median, large_median = statistics.median(simulate_s), statistics.median(large_s)
    runs_s = large_median - statistics.median(small_s)  # the runs the large sweep has more
    return [
        {"case": f"`flexarm sweep`, {n_small} runs: whole process less its runs", "unit": "s",
         "samples": [s - n_small * one_by_one for s in small_s],
         "target": simulate_median + TARGET_COMMAND_EXTRA_S, "baseline_s": simulate_median,
         "note": f"the command's fixed cost (its runs at the one-by-one rate); target: `flexarm "
                 f"{' '.join(SIMULATE_ARGS)}`'s whole process (the baseline, run in turn with "
                 f"it) + {TARGET_COMMAND_EXTRA_S:g} s"},
        {"case": f"`flexarm sweep`, {n_large} runs on {cores} cores: whole process", "unit": "s",
         "samples": large_s, "target": None, "baseline_s": n_large * one_by_one,
         "ratio": n_large * one_by_one / large_median,
         "note": f"writing {', '.join(written)}; baseline: its runs one by one in one process; "
                 "ratio: the process's rate over that (the fixed cost above included)"},
        {"case": f"`flexarm sweep`, {n_large} runs on {cores} cores: its runs' rate", "unit": "s",
         "samples": [runs_s / (n_large - n_small)], "target": None, "baseline_s": one_by_one,
         "ratio": one_by_one * (n_large - n_small) / runs_s,
         "ratio_target": TARGET_POOL_EFFICIENCY * cores,
         "note": f"per run: the {n_large}-run process's median time less the {n_small}-run "
                 f"one's, over the {n_large - n_small} runs more; ratio: their rate over one "
                 f"process's (target {TARGET_POOL_EFFICIENCY:g} x {cores} cores)"},
    ]


def full_simulate_times(repeats: int) -> list[float]:
    """Seconds of a full simulate() of the paper preset as a lone run sees it: nothing kept
    from a run before (simulation's arm_model, reused_plan and reused_reference cleared),
    every series computed (SimResult.series(), as the explorer, the CSV and the recordings
    ask for)."""
    paper = fc.load_preset("paper")
    times = []
    for _ in range(repeats):
        simulation.arm_model.cache_clear()
        simulation.reused_plan.cache_clear()
        simulation.reused_reference.cache_clear()
        start = time.perf_counter()
        fc.simulate(paper).series()
        times.append(time.perf_counter() - start)
    return times


def run(quick: bool = False) -> list[dict[str, Any]]:
    """The sweep rows, as dicts of bench.Row fields."""
    vary = grid(quick)
    n_runs = len(vary["maneuver.delta"]) * len(vary["controller.g13"])
    cores = os.cpu_count() or 1
    one_by_one = timed_sweep(vary, None) / n_runs
    with warmed(local_executor(cores), cores) as pool:
        pooled = timed_sweep(vary, pool) / n_runs
    rows = [
        {"case": f"sweep: {n_runs} runs one by one in one process", "unit": "s",
         "samples": [one_by_one], "target": None, "note": "per run; the rate pools are judged by"},
        {"case": f"sweep: {n_runs}-run δ×g13, local pool on {cores} cores", "unit": "s",
         "samples": [pooled], "target": None, "baseline_s": one_by_one,
         "ratio": one_by_one / pooled, "ratio_target": TARGET_POOL_EFFICIENCY * cores,
         "note": f"per run; ratio: the pool's rate over one process's (target "
                 f"{TARGET_POOL_EFFICIENCY:g} x {cores} cores)"},
    ]
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        rows.append({"case": "sweep: Dask cluster", "unit": "s", "samples": [], "target": None,
                     "error": "dask[distributed] is not installed (pip install flexarm[cluster])"})
    else:
        with LocalCluster(n_workers=DASK_WORKERS, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            dask = timed_sweep(vary, warmed(client.get_executor(), DASK_WORKERS)) / n_runs
        rows.append({"case": f"sweep: the same on a Dask cluster of {DASK_WORKERS} local "
                             "workers", "unit": "s", "samples": [dask], "target": None,
                     "baseline_s": pooled, "ratio": pooled / dask,
                     "ratio_target": TARGET_DASK_SHARE,
                     "note": f"per run; ratio: Dask's rate over the local pool's (target "
                             f"{TARGET_DASK_SHARE:g})"})
    rows.extend(command_rows(cores, 3 if quick else 7))
    full = statistics.median(full_simulate_times(11 if quick else 41))
    rows.append({"case": "sweep: a run inside a sweep (metrics only)", "unit": "s",
                 "samples": [one_by_one], "target": None, "baseline_s": full,
                 "ratio": full / one_by_one, "ratio_target": 1 / TARGET_POINT_SHARE,
                 "note": f"per run of the one-by-one sweep; ratio: a lone full simulate() "
                         f"over it (target {1 / TARGET_POINT_SHARE:.2f}, i.e. <= "
                         f"{TARGET_POINT_SHARE:.0%} of its time)"})
    return rows


if __name__ == "__main__":
    from alone import run_alone

    run_alone(__doc__, run)
