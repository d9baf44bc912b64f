"""Sweeps: every combination a full simulation, rows in grid order whatever order the runs
finish in, failed runs as rows with their reason, on any executor (a Dask cluster too)."""

from __future__ import annotations

import csv
import itertools
import math
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import flexarm_core as fc
from flexarm_core.sweeps import (
    NOT_RUN,
    OK,
    TASKS_AT_LEAST,
    Sweep,
    local_executor,
    metric_columns,
    run_point,
    shared_reference,
    task_slices,
)

PAPER = fc.load_preset("paper")


def metrics_one_by_one(paths: list[str], points: list[tuple]) -> list[dict]:
    return [metric_columns(fc.simulate(fc.replace_paths(PAPER, dict(zip(paths, p,
                                                                         strict=True)))).metrics)
            for p in points]


def assert_rows_equal(result: fc.SweepResult, expected: list[dict]) -> None:
    table = result.columns()
    for i, row in enumerate(expected):
        for name, value in row.items():
            got = table[name][i]
            if isinstance(value, str):
                assert got == value, name
            else:
                assert got == pytest.approx(value, rel=1e-12, nan_ok=True), (i, name)


def test_rows_are_the_runs_one_by_one_in_grid_order() -> None:
    vary = {"simulation.settle": [4.0, 0.5],  # the first run is the longest: it ends last
            "controller.g13": [-0.25, 0.0, 0.25]}
    with ThreadPoolExecutor(max_workers=3) as executor:
        result = fc.sweep(PAPER, vary, executor)
    assert result.shape == (2, 3) and list(result.status) == [OK] * 6
    points = [(s, g) for s in vary["simulation.settle"] for g in vary["controller.g13"]]
    assert list(zip(result.values["simulation.settle"], result.values["controller.g13"],
                    strict=True)) == points
    assert_rows_equal(result, metrics_one_by_one(list(vary), points))
    assert result.grid("tf_s").shape == (2, 3)
    assert np.allclose(result.grid("tf_s"), 1.2245, atol=1e-4)  # the paper's tf for all


def test_the_default_local_pool_gives_the_same_rows() -> None:
    vary = {"maneuver.delta": [0.0, 0.2]}
    result = fc.sweep(PAPER, vary)
    assert_rows_equal(result, metrics_one_by_one(list(vary), [(0.0,), (0.2,)]))
    # tf = delta + sqrt(0.6 delta^2 + 4 d_eta/u_max) (docs/model.md): longer with smoothing
    assert result.column("tf_s")[0] < 1.2245 < result.column("tf_s")[1]


def test_a_local_worker_starts_with_what_a_run_imports_and_no_figures_or_explorer() -> None:
    modules = "sorted(__import__('sys').modules)"  # evaluated in the worker
    with local_executor(1) as executor:
        before = set(executor.submit(eval, modules).result())
        assert executor.submit(run_point, PAPER).result().status == OK
        after = set(executor.submit(eval, modules).result())
    assert "flexarm_core" in before and "scipy" not in before  # a run needs no scipy
    assert sorted(after - before) == []  # its first run imported nothing
    assert sorted({name.partition(".")[0] for name in before}
                  & {"matplotlib", "viser", "rerun", "tyro", "app"}) == []


def test_an_unreachable_target_is_a_row_with_its_reason() -> None:
    vary = {"maneuver.target_deg": [(45.0, 30.0), (90.0, 90.0), (30.0, 20.0)]}
    with ThreadPoolExecutor(max_workers=2) as executor:
        result = fc.sweep(PAPER, vary, executor)
    assert list(result.status) == [OK, "UnreachableTargetError", OK]
    ((values, message),) = result.failed
    assert values == {"maneuver.target_deg": (90.0, 90.0)}
    assert "cannot reach the target [90.00, 90.00] deg" in message
    tf = result.column("tf_s")
    assert math.isnan(tf[1]) and not np.isnan(tf[[0, 2]]).any()
    assert list(result.columns())[:2] == ["maneuver.target_deg[0]", "maneuver.target_deg[1]"]


class Recording(Executor):
    """Records what is submitted and runs nothing."""

    def __init__(self) -> None:
        self.submitted = 0

    def submit(self, fn, /, *args, **kwargs) -> Future:  # type: ignore[override]
        self.submitted += 1
        return Future()


@pytest.mark.parametrize(("vary", "field"), [
    ({"maneuver.delta": [0.1, 11.0]}, "maneuver.delta"),
    ({"controller.g14": [1.0]}, "controller.g14"),
    ({"arm.link1.hub_radius": [0.05, 0.6]}, "arm.link1.hub_radius"),  # beyond the link
])
def test_a_bad_path_or_value_is_refused_before_any_run(vary, field) -> None:
    executor = Recording()
    with pytest.raises(fc.ConfigError) as caught:
        fc.sweep(PAPER, vary, executor)
    assert caught.value.field == field and executor.submitted == 0


def test_a_sweep_stopped_early_keeps_what_finished() -> None:
    study = Sweep(PAPER, {"maneuver.delta": [0.0, 0.1, 0.2, 0.3]})
    with ThreadPoolExecutor(max_workers=1) as executor:
        runs = study.run(executor)
        first = next(runs)
        runs.close()  # as Ctrl-C would
    result = study.result()
    assert result.status[first] == OK
    assert NOT_RUN in set(result.status)  # the single worker cannot have done them all


def test_csv_has_a_column_per_path_then_status_message_and_metrics(tmp_path: Path) -> None:
    with ThreadPoolExecutor(max_workers=2) as executor:
        result = fc.sweep(PAPER, {"maneuver.delta": [0.1], "controller.kind":
                                  ["tracking", "open-loop"]}, executor)
    path = tmp_path / "sweep.csv"
    result.to_csv(path)
    rows = list(csv.DictReader(path.open()))
    assert list(rows[0])[:5] == ["maneuver.delta", "controller.kind", "status", "message",
                                 "tf_s"]
    assert {"peak_torque_nm_1", "peak_torque_nm_2", "max_tip_deflection_m_2"} <= set(rows[0])
    assert [r["controller.kind"] for r in rows] == ["tracking", "open-loop"]
    # Without feedback the arm vibrates on after the maneuver (Sec. V).
    residual = [float(r["residual_tip_deflection_m_2"]) for r in rows]
    assert residual[1] > 3 * residual[0]


def test_a_dask_cluster_gives_the_same_rows() -> None:
    distributed = pytest.importorskip("distributed")
    vary = {"maneuver.delta": [0.0, 0.2]}
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        result = fc.sweep(PAPER, vary, client.get_executor())
    assert_rows_equal(result, metrics_one_by_one(list(vary), [(0.0,), (0.2,)]))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 3), max_size=300))
def test_tasks_cover_the_runs_in_order_and_keep_a_shared_reference_together(keys) -> None:
    """Every run in exactly one task, in order; enough tasks to share among workers; and runs
    of one key (one arm and maneuver: one reference) no more than a share of the sweep make
    their reference once, in one task."""
    tasks = task_slices(keys, key=lambda k: k)
    assert [i for task in tasks for i in range(len(keys))[task]] == list(range(len(keys)))
    share = max(1, len(keys) // TASKS_AT_LEAST)
    assert all(0 < task.stop - task.start <= share for task in tasks)
    assert len(tasks) >= min(len(keys), TASKS_AT_LEAST)
    changes = [i for i in range(1, len(keys)) if keys[i] != keys[i - 1]]
    starts = [0, *changes, len(keys)] if keys else []
    for start, stop in itertools.pairwise(starts):
        if stop - start <= share:
            assert any(task.start <= start and stop <= task.stop for task in tasks)


def test_a_delta_by_gain_grid_runs_each_delta_in_one_task() -> None:
    study = Sweep(PAPER, {"maneuver.delta": [0.1 + 0.01 * k for k in range(20)],
                          "controller.g13": [-0.5 + 0.05 * k for k in range(10)]})
    tasks = task_slices(study.configs, key=shared_reference)
    assert [(task.start, task.stop) for task in tasks] == [(10 * k, 10 * k + 10) for k in range(20)]
