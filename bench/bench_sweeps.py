"""The sweep rows of the benchmark: a 200-run δ × g13 sweep of the paper preset, run one by one
in this process, on a local process pool over every core, and on a Dask cluster of two local
worker processes started here; one run inside a sweep (metrics only) against a full
`simulate()` of the same configuration; and the `flexarm sweep` command as a whole process, a
4-run δ sweep, a 2 × 2 and the 200-run δ × g13 grid (with their files and trade-off figures),
run in turn with `flexarm simulate --preset paper --json`.

A sweep's run keeps only its metrics, and runs that differ only in their gains share the arm's
model, the reference's plan and the reference (flexarm_core.simulation keeps the last few); a
lone simulate() has none of them and computes every series.

Rates are compared within this run: the pool against cores × the one-by-one rate, Dask against
the pool, each ratio the median of ROUNDS rounds that make the sweep one by one, on the pool and
on Dask in turn (a shared machine's load drifts over a benchmark; one sweep of each can land in
different loads). Pools are started and warmed up (every worker has run once) before they are
timed, as a study that runs for minutes would see them, and both stay up through the rounds (the
idle one's heartbeats are all it costs the other); the command starts its own, and its time is the
process's from start to exit. The command's fixed cost (the 4-run sweep's whole process less
its runs at the one-by-one rate) is judged against the simulate command's whole process, and its
runs' rate (the 196 runs the 200-run sweep has beyond the 2 × 2 one, whose figure is of the
same kind, over the difference of their processes' times) against cores × the one-by-one rate.

bench.py calls `run()`; alone:

    .venv/bin/python bench/bench_sweeps.py [--quick]
"""

from __future__ import annotations

import contextlib
import math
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
ROUNDS = 5  # one-by-one, pool and Dask sweeps made in turn this many times (2 with --quick)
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
    """`flexarm sweep` as a whole process: a 4-run δ sweep (its figure: lines), a 2 x 2 and the
    20 x 10 δ x g13 grid (both: heat maps), run in turn with `flexarm simulate --preset paper
    --json` and the 200 runs one by one in this process (the rate the command's is judged by,
    measured in each round: a shared machine's load drifts), after one untimed round."""
    vary = {"4-run δ": {"maneuver.delta": [0.0, 0.1, 0.2, 0.3]},
            "2 x 2 δ x g13": {"maneuver.delta": [0.0, 0.3], "controller.g13": [-0.5, 0.25]},
            "200-run": grid(quick=False)}
    n_runs = {name: math.prod(len(v) for v in grid_.values()) for name, grid_ in vary.items()}
    with tempfile.TemporaryDirectory() as tmp:
        commands = {"simulate": SIMULATE_ARGS} | {
            name: ["sweep", "--preset", "paper", *grid_arguments(grid_), "--quiet", "-o",
                   str(Path(tmp) / str(i))] for i, (name, grid_) in enumerate(vary.items())}
        times: dict[str, list[float]] = {name: [] for name in [*commands, "one by one"]}
        for round_ in range(repeats + 1):
            for name, args in commands.items():
                times[name].append(process_seconds(args))
            times["one by one"].append(timed_sweep(vary["200-run"], None) / n_runs["200-run"])
            if round_ == 0:  # untimed
                for samples in times.values():
                    samples.clear()
        written = sorted(path.name for path in (Path(tmp) / "2").iterdir())
    median = {name: statistics.median(samples) for name, samples in times.items()}
    one_by_one, simulate_s = median["one by one"], median["simulate"]

    def fixed_cost(name: str, target: float | None, note: str) -> dict[str, Any]:
        return {"case": f"`flexarm sweep`, {name} sweep: whole process less its runs",
                "unit": "s", "samples": [s - n_runs[name] * one_by_one for s in times[name]],
                "target": target, "baseline_s": simulate_s,
                "note": f"{note}; its runs at the one-by-one rate; baseline: `flexarm "
                        f"{' '.join(SIMULATE_ARGS)}`'s whole process, run in turn with it"}

    more = n_runs["200-run"] - n_runs["2 x 2 δ x g13"]
    runs_s = median["200-run"] - median["2 x 2 δ x g13"]  # the runs the large sweep has more
    return [
        fixed_cost("4-run δ", simulate_s + TARGET_COMMAND_EXTRA_S,
                   f"the command's fixed cost; target: the baseline + "
                   f"{TARGET_COMMAND_EXTRA_S:g} s"),
        fixed_cost("2 x 2 δ x g13", None, "its figure heat maps, not lines"),
        {"case": f"`flexarm sweep`, 200 runs on {cores} cores: whole process", "unit": "s",
         "samples": times["200-run"], "target": None, "baseline_s": 200 * one_by_one,
         "ratio": 200 * one_by_one / median["200-run"],
         "note": f"writing {', '.join(written)}; baseline: its runs one by one in one process; "
                 "ratio: the process's rate over that (the fixed cost above included)"},
        {"case": f"`flexarm sweep`, 200 runs on {cores} cores: its runs' rate", "unit": "s",
         "samples": [runs_s / more], "target": None, "baseline_s": one_by_one,
         "ratio": one_by_one * more / runs_s, "ratio_target": TARGET_POOL_EFFICIENCY * cores,
         "note": f"per run: the 200-run process's median time less the 2 x 2 one's, over the "
                 f"{more} runs more; ratio: their rate over one process's (target "
                 f"{TARGET_POOL_EFFICIENCY:g} x {cores} cores)"},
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
    rows: list[dict[str, Any]] = []
    with contextlib.ExitStack() as stack:
        executors: dict[str, Executor | None] = {
            "one by one": None,
            "pool": warmed(stack.enter_context(local_executor(cores)), cores)}
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            rows.append({"case": "sweep: Dask cluster", "unit": "s", "samples": [],
                         "target": None, "error": "dask[distributed] is not installed "
                                                  "(pip install flexarm[cluster])"})
        else:
            cluster = stack.enter_context(LocalCluster(
                n_workers=DASK_WORKERS, threads_per_worker=1, processes=True,
                dashboard_address=None))
            client = stack.enter_context(Client(cluster))
            executors["Dask"] = warmed(client.get_executor(), DASK_WORKERS)
        per_run: dict[str, list[float]] = {name: [] for name in executors}
        for _ in range(2 if quick else ROUNDS):
            for name, executor in executors.items():
                per_run[name].append(timed_sweep(vary, executor) / n_runs)

    def ratio(baseline: str, name: str) -> float:
        """The median over the rounds of baseline's time over name's."""
        return statistics.median(b / t for b, t in zip(per_run[baseline], per_run[name],
                                                      strict=True))

    one_by_one = statistics.median(per_run["one by one"])
    rounds = f"median of {len(per_run['pool'])} rounds in turn"
    rows[:0] = [
        {"case": f"sweep: {n_runs} runs one by one in one process", "unit": "s",
         "samples": per_run["one by one"], "target": None,
         "note": "per run; the rate pools are judged by"},
        {"case": f"sweep: {n_runs}-run δ×g13, local pool on {cores} cores", "unit": "s",
         "samples": per_run["pool"], "target": None, "baseline_s": one_by_one,
         "ratio": ratio("one by one", "pool"), "ratio_target": TARGET_POOL_EFFICIENCY * cores,
         "note": f"per run; ratio: the pool's rate over one process's, {rounds} (target "
                 f"{TARGET_POOL_EFFICIENCY:g} x {cores} cores)"},
    ]
    if "Dask" in per_run:
        rows.append({"case": f"sweep: the same on a Dask cluster of {DASK_WORKERS} local "
                             "workers", "unit": "s", "samples": per_run["Dask"], "target": None,
                     "baseline_s": statistics.median(per_run["pool"]),
                     "ratio": ratio("pool", "Dask"), "ratio_target": TARGET_DASK_SHARE,
                     "note": f"per run; ratio: Dask's rate over the local pool's, {rounds} "
                             f"(target {TARGET_DASK_SHARE:g})"})
    rows.extend(command_rows(cores, 3 if quick else 7))
    full = statistics.median(full_simulate_times(11 if quick else 41))
    rows.append({"case": "sweep: a run inside a sweep (metrics only)", "unit": "s",
                 "samples": per_run["one by one"], "target": None, "baseline_s": full,
                 "ratio": full / one_by_one, "ratio_target": 1 / TARGET_POINT_SHARE,
                 "note": f"per run of the one-by-one sweep; ratio: a lone full simulate() "
                         f"over it (target {1 / TARGET_POINT_SHARE:.2f}, i.e. <= "
                         f"{TARGET_POINT_SHARE:.0%} of its time)"})
    return rows


if __name__ == "__main__":
    from alone import run_alone

    run_alone(__doc__, run)
