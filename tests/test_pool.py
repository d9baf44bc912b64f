"""The simulation pool: runs in worker processes; a worker that dies or a run that takes too
long costs that run only, and heavy runs never take the last free worker."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from processes import cpu_ticks
from waiting import wait_until

import flexarm_core as fc
import flexarm_core.result
from app.pool import (
    LaneClosedError,
    RunTimeLimitError,
    SimulationPool,
    WorkerLostError,
    is_heavy,
)

WAIT_S = 60.0
PAPER = fc.load_preset("paper")
PAPER_TF_S = 1.2245  # the paper's tf for its maneuver (docs/model.md)
LONG = fc.replace_path(PAPER, "simulation.settle", 60.0)  # ~20 times the paper run's work


@pytest.fixture
def pool() -> Iterator[SimulationPool]:
    pool = SimulationPool("paper", workers=1)
    yield pool
    pool.close()


def worker_pids(pool: SimulationPool) -> list[int]:
    return [worker.process.pid for worker in pool.members]


def test_the_long_run_is_heavy_and_the_paper_run_light() -> None:
    assert not is_heavy(fc.run_budget(PAPER))
    assert is_heavy(fc.run_budget(LONG))


def test_a_worker_killed_mid_run_fails_that_run_and_is_replaced(pool) -> None:
    assert pool(PAPER).metrics.tf_s == pytest.approx(PAPER_TF_S, abs=1e-4)
    (pid,) = worker_pids(pool)
    with ThreadPoolExecutor(max_workers=1) as caller:
        before = cpu_ticks(pid)
        run = caller.submit(pool, LONG)
        wait_until(lambda: cpu_ticks(pid) >= before + 5 or run.done(), "the run to start", WAIT_S)
        assert not run.done()
        os.kill(pid, signal.SIGKILL)  # as the out-of-memory killer would
        with pytest.raises(WorkerLostError, match="has been replaced"):
            run.result(timeout=WAIT_S)
    assert pool(PAPER).metrics.tf_s == pytest.approx(PAPER_TF_S, abs=1e-4)  # the next run works
    assert pid not in worker_pids(pool)


def test_a_run_comes_back_with_its_true_root_moment_solved_for(pool, monkeypatch) -> None:
    """The worker solves for the root moment the charts draw, so the server need not."""
    result = pool(PAPER)
    monkeypatch.setattr(flexarm_core.result, "accelerations", lambda *_: pytest.fail(
        "the true root moment was solved for again"))
    values = result.series()["root_moment_true"].values
    assert values.shape == result.t.shape and np.all(np.isfinite(values))
    here = fc.simulate(PAPER)
    monkeypatch.undo()
    np.testing.assert_allclose(values, here.root_moment_true, rtol=1e-12, atol=1e-12)


def test_a_worker_that_died_while_idle_costs_no_run(pool) -> None:
    (worker,) = pool.members
    os.kill(worker.process.pid, signal.SIGKILL)
    wait_until(lambda: not worker.process.is_alive(), "the worker to die", WAIT_S)
    assert pool(PAPER).metrics.tf_s == pytest.approx(PAPER_TF_S, abs=1e-4)
    assert worker not in pool.members and len(pool.members) == 1


def test_a_run_over_the_time_limit_is_stopped_and_the_next_goes_ahead(pool) -> None:
    (pid,) = worker_pids(pool)
    pool.time_limit = 0.05  # the long run takes far longer on any machine
    with pytest.raises(RunTimeLimitError, match=r"0\.05 s"):
        pool(LONG)
    pool.time_limit = None
    assert pool(PAPER).metrics.tf_s == pytest.approx(PAPER_TF_S, abs=1e-4)
    assert pid not in worker_pids(pool)


def test_errors_of_a_run_come_back_as_themselves(pool) -> None:
    unreachable = fc.replace_path(PAPER, "maneuver.target_deg", (90.0, 90.0))
    with pytest.raises(fc.UnreachableTargetError) as caught:
        pool(unreachable)
    assert caught.value.target_deg == (90.0, 90.0)
    over_budget = fc.replace_path(PAPER, "maneuver.eta_ddot_max", (1e-6, 1e-6))
    with pytest.raises(fc.ConfigError, match=r"maneuver\.eta_ddot_max"):
        pool(over_budget)


def test_other_work_runs_in_a_worker_and_its_errors_come_back(pool) -> None:
    """pool.run(function, *args): called in the worker process, not this one."""
    assert pool.run(os.getpid) == worker_pids(pool)[0] != os.getpid()
    with pytest.raises(ZeroDivisionError):
        pool.run(divmod, 1, 0)


def test_heavy_runs_leave_a_worker_to_light_ones() -> None:
    pool = SimulationPool("paper", workers=2)
    try:
        with ThreadPoolExecutor(max_workers=3) as callers:
            heavy = [callers.submit(pool, LONG)]
            wait_until(lambda: pool.heavy_running == 1, "the first heavy run to start", WAIT_S)
            heavy.append(callers.submit(pool, LONG))
            wait_until(lambda: len(pool.waiting) == 1, "the second heavy run to queue", WAIT_S)
            light = callers.submit(pool, PAPER)  # the second worker is free for it
            assert light.result(timeout=WAIT_S).metrics.tf_s == pytest.approx(PAPER_TF_S,
                                                                               abs=1e-4)
            assert not heavy[1].done()  # it waits for the first heavy run's worker
            for run in heavy:
                assert run.result(timeout=WAIT_S).metrics.tf_s == pytest.approx(PAPER_TF_S,
                                                                                 abs=1e-4)
    finally:
        pool.close()


def test_a_given_budget_is_not_computed_again_and_goes_to_the_worker(pool, monkeypatch) -> None:
    """pool(config, budget) does not cost the run again here, and the worker's simulate gets
    the budget (it refuses another configuration's)."""
    budget, other = fc.run_budget(PAPER), fc.run_budget(LONG)

    def refused(*args, **kwargs):
        raise AssertionError("run_budget called again")

    monkeypatch.setattr(fc, "run_budget", refused)
    assert pool(PAPER, budget).metrics.tf_s == pytest.approx(PAPER_TF_S, abs=1e-4)
    with pytest.raises(ValueError, match="another configuration"):
        pool(PAPER, other)


def wait_for_file(path: str) -> str:
    """In a worker: hold it until the test creates `path`."""
    while not os.path.exists(path):
        time.sleep(0.01)
    return path


def test_a_closed_lane_drops_its_waiting_run_at_once(pool, tmp_path) -> None:
    """A tab that leaves while its run waits for a worker costs nobody that run."""
    gate = str(tmp_path / "go")
    busy, gone = pool.new_lane(), pool.new_lane()
    with ThreadPoolExecutor(max_workers=2) as callers:
        holding = callers.submit(busy.run, wait_for_file, gate)
        wait_until(lambda: not pool.idle, "the worker to be taken", WAIT_S)
        waiting = callers.submit(gone, PAPER)
        wait_until(lambda: len(pool.waiting) == 1, "the run to wait", WAIT_S)
        gone.close()
        with pytest.raises(LaneClosedError):
            waiting.result(timeout=WAIT_S)
        assert not holding.done() and not pool.waiting  # dropped while the worker was busy
        with pytest.raises(LaneClosedError):
            gone(PAPER)  # and so is any later one
        Path(gate).touch()
        assert holding.result(timeout=WAIT_S) == gate


def test_lanes_take_turns_however_many_runs_each_asks_for(pool, tmp_path) -> None:
    """Three runs of one lane wait before one of another: the other goes second, not last."""
    gate = str(tmp_path / "go")
    holder, many, one = pool.new_lane(), pool.new_lane(), pool.new_lane()
    with ThreadPoolExecutor(max_workers=5) as callers:
        holding = callers.submit(holder.run, wait_for_file, gate)
        wait_until(lambda: not pool.idle, "the worker to be taken", WAIT_S)
        first = pool.granted
        runs = []
        for k in range(3):
            runs.append(callers.submit(many.run, os.getpid))
            wait_until(lambda k=k: len(pool.waiting) == k + 1, "the run to wait", WAIT_S)
        last = callers.submit(one.run, os.getpid)
        wait_until(lambda: len(pool.waiting) == 4, "the other lane's run to wait", WAIT_S)
        Path(gate).touch()
        for run in (holding, *runs, last):
            run.result(timeout=WAIT_S)
    assert one.served == first + 2  # after one of the three, not after all of them
    assert many.served == first + 4
