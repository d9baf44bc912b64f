"""Tuning the gains: the front is the non-dominated feasible runs, constraints hold on it, a
seeded tune asks for the same runs on any executor (a Dask cluster too), a failed run is
infeasible, a front point's preset reproduces it, and the LQR baseline stabilises the arm
linearised at the target."""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import os
import signal
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from cli_run import run_flexarm
from processes import cpu_ticks, descendants, running
from waiting import wait_until

import flexarm_core as fc
from app.sweeping import STOPPING
from flexarm_core.lqr import LqrWeights, linearised_arm, lqr_design
from flexarm_core.shaping import held_poles
from flexarm_core.simulation import arm_model
from flexarm_core.sweeps import OK, metric_columns
from flexarm_core.tune import (
    GAINS,
    Constraint,
    Tune,
    TuneResult,
    dominates,
    tune_gains,
    variable,
)

PAPER = fc.load_preset("paper")
PAPER_SETTLING_S, PAPER_RESIDUAL_J, PAPER_RATIO = 1.629, 1.5276e-6, 1.704  # test_metrics
RELAXED = (Constraint("peak_torque_ratio", 1.3),)  # the paper's gains break it (1.70)


def tuned(tune: Tune, workers: int = 2) -> TuneResult:
    with ThreadPoolExecutor(max_workers=workers) as executor:
        return tune_gains(tune, executor)


@pytest.fixture(scope="module")
def relaxed() -> TuneResult:
    return tuned(Tune(PAPER, constraints=RELAXED, budget=120, seed=3))


def test_the_front_is_the_feasible_runs_that_nothing_feasible_dominates(relaxed) -> None:
    F, front = relaxed.objective_values, set(relaxed.front.tolist())
    feasible = np.flatnonzero(relaxed.feasible)
    assert len(front) >= 3 and front <= set(feasible.tolist())
    for i in feasible:
        beaten = any(dominates(F[j], F[i]) for j in feasible)
        assert beaten == (i not in front), i  # on the front exactly when nothing beats it
    assert list(F[relaxed.front, 0]) == sorted(F[relaxed.front, 0])


def test_every_front_point_meets_the_constraints_that_other_runs_break(relaxed) -> None:
    bounds = np.array(PAPER.maneuver.eta_ddot_max)
    ratios = []
    for outcome in relaxed.outcomes:
        columns = metric_columns(outcome.metrics)
        peaks = np.array([columns["peak_torque_nm_1"], columns["peak_torque_nm_2"]])
        ratios.append(float(np.max(peaks / bounds)))  # the ratio, from the peaks themselves
    ratios = np.array(ratios)
    assert np.all(ratios[relaxed.front] <= 1.3)
    assert np.any(ratios > 1.3)  # the constraint had something to do
    assert not relaxed.feasible[ratios > 1.3].any()


def test_a_seeded_tune_asks_for_the_same_runs_whatever_order_they_finish_in() -> None:
    def once(seed: int, workers: int) -> TuneResult:
        return tuned(Tune(PAPER, budget=30, seed=seed, population=10), workers)

    first, again, other = once(7, 1), once(7, 3), once(8, 2)
    np.testing.assert_array_equal(first.values, again.values)
    np.testing.assert_array_equal(first.objective_values, again.objective_values)
    np.testing.assert_array_equal(first.front, again.front)
    assert not np.array_equal(first.values, other.values)
    assert list(first.generation) == [0] * 10 + [1] * 10 + [2] * 10


def test_a_dask_cluster_gives_the_same_tune() -> None:
    distributed = pytest.importorskip("distributed")
    local = tuned(Tune(PAPER, budget=16, seed=5, population=8))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        remote = tune_gains(Tune(PAPER, budget=16, seed=5, population=8), client.get_executor())
    np.testing.assert_array_equal(local.values, remote.values)
    np.testing.assert_array_equal(local.objective_values, remote.objective_values)


def test_a_failed_run_is_infeasible_and_the_tune_goes_on() -> None:
    """A hub radius beyond link 1's length makes no arm: those runs fail with the reason."""
    result = tuned(Tune(PAPER, [variable(PAPER, "arm.link1.hub_radius", 0.3, 0.6)],
                        objectives=("settling_time_s",), constraints=(), budget=16, seed=2,
                        population=8))
    failed = np.array([o.status != OK for o in result.outcomes])
    radius = result.values[:, 0]
    np.testing.assert_array_equal(failed, radius > PAPER.arm.link1.length - 0.01)
    assert failed.any() and (~failed).any()
    assert {o.status for o, f in zip(result.outcomes, failed, strict=True) if f} == {
        "ConfigError"}
    assert not result.feasible[failed].any() and np.all(np.isnan(result.objective_values[failed]))
    assert len(result.front) >= 1


def test_a_preset_of_a_front_point_reproduces_its_metrics_exactly(relaxed, tmp_path) -> None:
    for index in relaxed.front[[0, -1]]:
        path = tmp_path / f"point-{index}.toml"
        path.write_text(fc.config_to_toml(relaxed.config_of(index)))
        assert fc.simulate(fc.load_config(path)).metrics == relaxed.outcomes[index].metrics


def test_the_default_ranges_are_a_decade_about_each_gain_and_g13_its_own() -> None:
    for path in GAINS:
        v = variable(PAPER, path)
        if path.endswith("g13"):
            assert (v.low, v.log) == (-1.0, False) and 0.999 < v.high < 1.0
        else:
            value = fc.get_path(PAPER, path)
            assert v.log and v.low == pytest.approx(value / 10) and v.high == pytest.approx(
                value * 10)


@pytest.mark.parametrize(("make", "field"), [
    (lambda: Tune(PAPER, objectives=("settling_time",)), "objective"),
    (lambda: Tune(PAPER, constraints=(Constraint("peak_torque", 1.0),)), "constraint"),
    (lambda: Tune(PAPER, budget=0), "budget"),
    (lambda: Tune(PAPER, [variable(PAPER, "controller.g11")] * 2), "vary"),
    (lambda: variable(PAPER, "controller.kind"), "controller.kind"),
    (lambda: variable(PAPER, "maneuver.eta_ddot_max"), "maneuver.eta_ddot_max"),
    (lambda: variable(PAPER, "controller.g13", -2.0, 0.0), "controller.g13"),
])
def test_what_cannot_be_tuned_is_refused_by_name(make, field) -> None:
    with pytest.raises(fc.ConfigError) as refused:
        make()
    assert refused.value.field == field


@pytest.mark.parametrize("preset", ["paper", "paper-lab", "de-luca-siciliano-1991"])
def test_the_lqr_design_and_its_mapped_gains_stabilise_the_linearised_arm(preset) -> None:
    config = fc.load_preset(preset)
    design = lqr_design(config)
    model = arm_model(config.arm)
    assert np.all(design.lqr_poles.real < 0)
    assert np.all(design.structured_poles(model).real < 0)
    g = design.gains
    assert min(g.g11, g.g12, g.g21, g.g22) > 0 and -1 <= g.g13 < 1 and 0 < design.captured < 1
    # Without structural damping the linearised loop is the one the shaper is tuned to.
    np.testing.assert_allclose(np.sort_complex(design.structured_poles(model)),
                               np.sort_complex(held_poles(model, config.maneuver, g)),
                               rtol=1e-8, atol=1e-8)
    # Asking for a tighter angle makes the angle gains stiffer.
    tight = lqr_design(config, LqrWeights(angle_deg=0.5)).gains
    assert tight.g11 > g.g11 and tight.g21 > g.g21


def test_the_linearised_free_arm_vibrates_undamped_unless_its_modes_are_damped() -> None:
    def vibrating_poles(damping: tuple[float, float]) -> np.ndarray:
        arm = dataclasses.replace(PAPER.arm, damping_ratio=damping)
        A, _ = linearised_arm(arm_model(arm), PAPER.maneuver)
        poles = np.linalg.eigvals(A)
        return poles[np.abs(poles.imag) > 1.0]  # not the joints' rigid motion (at 0)

    ideal, damped = vibrating_poles((0.0, 0.0)), vibrating_poles((0.05, 0.05))
    assert len(ideal) == len(damped) == 2 * (sum(PAPER.arm.n_modes))
    assert np.all(np.abs(ideal.real) <= 1e-9 * np.abs(ideal))  # conservative: no damping
    assert np.all(damped.real < -1.0)


def test_on_the_paper_preset_500_runs_find_gains_that_dominate_the_papers_within_1_3() -> None:
    """With the peaks allowed to 1.3 times η̈max (the paper's gains reach 1.70), the search
    finds gains that settle no later, leave no more vibration and keep to it; each checked
    by a run of its own."""
    result = tuned(Tune(PAPER, constraints=RELAXED, budget=500, seed=1))
    winners = result.dominating(fc.sweeps.run_point(PAPER))
    assert len(winners) >= 1
    for index in winners[:3]:
        m = fc.simulate(result.config_of(index)).metrics
        assert m.settling_time_s <= PAPER_SETTLING_S
        assert m.residual_vibration_energy_j <= PAPER_RESIDUAL_J
        assert m.peak_torque_ratio <= 1.3 < PAPER_RATIO


# flexarm tune ----------------------------------------------------------------------------

FLEXARM = str(Path(sys.executable).with_name("flexarm"))
TIMEOUT_S = 120.0  # a safety net only


def test_tune_says_plainly_that_no_gains_keep_the_paper_preset_within_its_peaks(
        tmp_path) -> None:
    """The paper's reference asks the elbow for 1.073 times η̈max2 before any feedback: the
    500-run search finds no gains that keep both peaks within η̈max, and says so."""
    done = run_flexarm(["tune", "--preset", "paper", "--budget", "500", "--workers", "2",
                        "-o", str(tmp_path)])
    assert done.returncode == 0, done.stderr
    reference = fc.simulate(PAPER)
    ratio = np.max(np.max(np.abs(reference.torque_ref), axis=0)
                   / np.array(PAPER.maneuver.eta_ddot_max))
    assert f"the reference torques alone peak at {ratio:.3f} times their bounds" in done.stdout
    assert "no run met peak_torque_ratio <= 1, so no gains in these ranges dominate" in \
        done.stdout
    history = list(csv.DictReader((tmp_path / "history.csv").open()))
    assert len(history) == 500 and not any(row["feasible"] == "True" for row in history)
    assert min(float(row["peak_torque_ratio"]) for row in history) > 1.0
    assert len(list(csv.DictReader((tmp_path / "front.csv").open()))) == 0
    assert (tmp_path / "front.png").stat().st_size > 10_000


def test_a_best_preset_loaded_with_config_reproduces_its_row_of_the_front(tmp_path) -> None:
    done = run_flexarm(["tune", "--preset", "paper", "--constraint", "none", "--budget", "24",
                        "--seed", "4", "--workers", "2", "-o", str(tmp_path)])
    assert done.returncode == 0, done.stderr
    front = list(csv.DictReader((tmp_path / "front.csv").open()))
    assert front and all(row["feasible"] == "True" for row in front)
    for objective in ("settling_time_s", "residual_vibration_energy_j", "peak_torque_ratio"):
        preset = tmp_path / f"best-{objective}.toml"
        ran = run_flexarm(["simulate", "--config", str(preset), "--json"])
        assert ran.returncode == 0, ran.stderr
        metrics = json.loads(ran.stdout)
        best = min(front, key=lambda row: float(row[objective]))
        gains = fc.load_config(preset).controller
        assert all(float(best[path]) == fc.get_path(fc.load_config(preset), path)
                   for path in GAINS), gains
        for name in ("settling_time_s", "residual_vibration_energy_j", "peak_torque_ratio",
                     "max_liapunov"):
            assert float(best[name]) == metrics[name], name  # exactly
        assert [float(best[f"peak_torque_nm_{j}"]) for j in (1, 2)] == metrics["peak_torque_nm"]


@pytest.mark.parametrize(("args", "message"), [
    (["--budget", "0"], "--budget must be in [1, 20000]"),
    (["--budget", "many"], "--budget must be in [1, 20000] (a whole number), got 'many'"),
    (["--seed", "-1"], "--seed must be in [0, 4294967295]"),
    (["--objective", "settling"], "--objective: 'settling' is not a metric; the metrics are"),
    (["--constraint", "peak_torque_ratio<1"], "--constraint 'peak_torque_ratio<1': write "
                                              "METRIC<=VALUE or METRIC>=VALUE"),
    (["--constraint", "peak_torque_ratio<=x"], "is not a finite number"),
    (["--constraint", "peak<=1"], "--constraint: 'peak' is not a metric"),
    (["--vary", "controller.g11=0:5"], "--vary controller.g11: must be in (0, 10000] N m/rad"),
    (["--vary", "controller.g11=5"], "--vary 'controller.g11=5': write PATH or PATH=LO:HI"),
    (["--vary", "controller.g11=9:1"], "the range to tune must have low < high"),
    (["--vary", "controller.kind"], "--vary controller.kind: not a number that can be tuned"),
    (["--vary", "controller.g99"], "--vary controller.g99: not a configuration field"),
    (["--vary", "controller.g11", "--vary", "controller.g11"],
     "--vary: controller.g11 is varied twice"),
])
def test_a_bad_option_exits_2_with_one_line(args, message, tmp_path) -> None:
    done = run_flexarm(["tune", "--preset", "paper", *args, "-o", str(tmp_path / "out")])
    assert done.returncode == 2, done.stdout + done.stderr
    assert len(done.stderr.splitlines()) == 1 and message in done.stderr, done.stderr
    assert not (tmp_path / "out").exists()


def test_ctrl_c_stops_a_tune_and_writes_what_it_has(tmp_path: Path) -> None:
    stdout, stderr = tmp_path / "stdout.txt", tmp_path / "stderr.txt"
    with stdout.open("w") as out, stderr.open("w") as err:  # files: no pipe a worker holds open
        process = subprocess.Popen(
            [FLEXARM, "tune", "--preset", "paper", "--budget", "20000", "--workers", "2",
             "-o", str(tmp_path)], stdin=subprocess.DEVNULL, stdout=out, stderr=err,
            text=True, start_new_session=True)
    try:
        # 6 s of CPU time of the workers and the server they are forked from: past their
        # start (about 1 s), runs are under way.
        wait_until(lambda: process.poll() is not None
                   or sum(cpu_ticks(pid) for pid in descendants(process.pid)) >= 600,
                   "6 s of the workers' CPU time", TIMEOUT_S)
        assert process.poll() is None
        workers = descendants(process.pid)
        os.killpg(process.pid, signal.SIGINT)  # Ctrl-C reaches the workers too
        wait_until(lambda: process.poll() is not None or STOPPING in stderr.read_text(),
                   "the promise to write what it has", TIMEOUT_S)
        os.killpg(process.pid, signal.SIGINT)  # again: ignored
        process.wait(timeout=TIMEOUT_S)
        wait_until(lambda: not any(running(pid) for pid in workers), "the workers to exit",
                   TIMEOUT_S)
    finally:
        with contextlib.suppress(ProcessLookupError):  # the command and any worker it left
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    assert process.returncode == 130 and stderr.read_text().splitlines() == [STOPPING]
    history = list(csv.DictReader((tmp_path / "history.csv").open()))
    assert 0 < sum(row["status"] == "ok" for row in history) < 20000
    assert "paper: " in stdout.read_text() and (tmp_path / "front.png").exists()

