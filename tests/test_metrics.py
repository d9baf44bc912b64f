"""The measures that compare runs of any controller (the error from the held target after tf,
the links' vibration energy), in every output that lists the metrics; the series table built
once per result; a run's budget computed once."""

from __future__ import annotations

import csv
import json
import pickle
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from cli_run import run_flexarm
from rerun.chunk import RrdReader

import flexarm_core as fc
from flexarm_core import simulation
from flexarm_core.model import build_model, mass_matrix, vibration_energy
from flexarm_core.result import SETTLE_BAND_DEG

PAPER = fc.load_preset("paper")
KINDS = ("tracking", "nontracking", "open-loop")
NEW_METRICS = ("max_target_error_after_tf_deg", "vibration_energy_after_tf_j",
               "residual_vibration_energy_j")


@pytest.fixture(scope="module")
def runs() -> dict[str, fc.SimResult]:
    """The paper maneuver under each controller, and tracking on a damped arm with a shorter
    settle (its last second starts before tf), with a ZVD shaper, and a slow joint maneuver."""
    configs = {kind: fc.replace_path(PAPER, "controller.kind", kind) for kind in KINDS}
    configs["damped, short settle"] = fc.replace_paths(PAPER, {
        "arm.damping_ratio": (0.02, 0.02), "simulation.settle": 0.6})
    configs["zvd"] = fc.replace_path(PAPER, "maneuver.shaper", "zvd")
    configs["joint, slow"] = joint_maneuver(0.1)
    return {name: fc.simulate(config) for name, config in configs.items()}


def joint_maneuver(scale: float) -> fc.Config:
    """Tracking the joint reference, which is at the target and at rest from tf on, with
    the peak torques scaled."""
    peaks = tuple(scale * u for u in PAPER.maneuver.eta_ddot_max)
    return fc.replace_paths(PAPER, {"maneuver.reference": "joint",
                                    "maneuver.eta_ddot_max": peaks})


def energy_from_the_matrices(r: fc.SimResult) -> np.ndarray:
    """½ qᵀ K q + ½ q̇ᵀ M(q) q̇ with the joint rates set to zero, from the full mass matrix."""
    rates = r.q_dot.copy()
    rates[:, :2] = 0.0
    M = mass_matrix(r.model, r.q)
    return 0.5 * (np.einsum("ti,ij,tj->t", r.q, r.model.K, r.q)
                  + np.einsum("ti,tij,tj->t", rates, M, rates))


def test_vibration_energy_is_the_quadratic_forms_of_the_full_mass_matrix() -> None:
    """On random states (deflections, elbow angles and joint rates all nonzero, so the sin
    term of M(q) is in play), for arms with 1 to 4 modes per link."""
    rng = np.random.default_rng(7)
    for n_modes in ((1, 1), (2, 2), (4, 3)):
        model = build_model(fc.replace_path(PAPER, "arm.n_modes", n_modes).arm)
        q = rng.normal(size=(50, model.n_coords)) * 1e-3
        q[:, :2] = rng.uniform(-3, 3, size=(50, 2))
        q_dot = rng.normal(size=(50, model.n_coords))
        rates = q_dot.copy()
        rates[:, :2] = 0.0
        expected = 0.5 * (np.einsum("ti,ij,tj->t", q, model.K, q)
                          + np.einsum("ti,tij,tj->t", rates, mass_matrix(model, q), rates))
        np.testing.assert_allclose(vibration_energy(model, q, q_dot), expected, rtol=1e-12)


def test_the_vibration_energies_are_the_maxima_after_tf_and_in_the_last_second(runs) -> None:
    for name, r in runs.items():
        energy = energy_from_the_matrices(r)
        assert np.all(energy >= 0.0), name
        m = r.metrics
        assert m.vibration_energy_after_tf_j == pytest.approx(
            energy[r.t >= r.tf].max(), rel=1e-12), name
        assert m.residual_vibration_energy_j == pytest.approx(
            energy[r.t >= r.t[-1] - 1.0].max(), rel=1e-12), name
        assert m.residual_vibration_energy_j > 0.0, name
        if r.t[-1] - 1.0 >= r.tf:  # the last second lies after tf
            assert m.residual_vibration_energy_j <= m.vibration_energy_after_tf_j, name
    short = runs["damped, short settle"]
    assert short.t[-1] - 1.0 < short.tf  # the case above where the windows differ


def test_feedback_damps_the_vibration_and_open_loop_leaves_it_ringing(runs) -> None:
    """Without feedback or structural damping nothing takes the links' energy after tf."""
    def left(r: fc.SimResult) -> float:
        return r.metrics.residual_vibration_energy_j / r.metrics.vibration_energy_after_tf_j

    assert left(runs["open-loop"]) > 0.5
    assert left(runs["tracking"]) < 1e-2 and left(runs["nontracking"]) < 1e-1


def test_the_target_error_after_tf_bounds_the_final_error(runs) -> None:
    for name, r in runs.items():
        m = r.metrics
        final = np.abs(np.subtract(m.final_deg, r.config.maneuver.target_deg))
        assert np.all(np.array(m.max_target_error_after_tf_deg) >= final - 1e-12), name


def test_a_held_target_is_judged_after_tf_on_the_error_it_tracks(runs) -> None:
    """Nontracking follows the target itself: after tf is part of the run its tracking error
    covers, and it has the whole move still to go at t = 0."""
    m = runs["nontracking"].metrics
    assert np.all(np.array(m.max_target_error_after_tf_deg) <= m.max_tracking_error_deg)
    np.testing.assert_allclose(m.max_tracking_error_deg, PAPER.maneuver.target_deg, rtol=1e-9)
    assert m.max_target_error_after_tf_deg[0] < m.max_tracking_error_deg[0] / 1.5


def test_tracking_after_tf_is_off_the_target_by_its_error_and_the_references(runs) -> None:
    """|θ − θf| ≤ |θ − θref| + |θref − θf|: the tracking error plus where the reference is."""
    r = runs["tracking"]
    after = r.t >= r.tf
    target = np.radians(PAPER.maneuver.target_deg)
    reference_off = np.degrees(np.max(np.abs(r.theta_ref[after] - target), axis=0))
    bound = np.array(r.metrics.max_tracking_error_deg) + reference_off
    assert np.all(np.array(r.metrics.max_target_error_after_tf_deg) <= bound + 1e-12)


def test_the_target_error_after_tf_is_within_the_settling_band_when_settled_by_tf(
        runs) -> None:
    """Over the band after tf exactly when the arm settles after tf (to a sample)."""
    for name, r in runs.items():
        m = r.metrics
        settled_by = m.settling_time_s
        over = max(m.max_target_error_after_tf_deg) > SETTLE_BAND_DEG
        if over:
            assert settled_by is None or settled_by > r.tf, name
        else:
            assert settled_by is not None and settled_by < r.tf + (r.t[1] - r.t[0]), name
    assert runs["tracking"].metrics.settling_time_s > runs["tracking"].tf  # both cases occur
    assert max(runs["joint, slow"].metrics.max_target_error_after_tf_deg) <= SETTLE_BAND_DEG


def test_tracking_a_slower_maneuver_leaves_it_ever_closer_to_the_target_after_tf() -> None:
    """The tracking error scales with the reference's accelerations: slower joint maneuvers
    leave ever smaller errors from the target after tf (where that reference is the target),
    down into the settling band."""
    errors = []
    for scale in (1.0, 0.3, 0.1):
        m = fc.simulate(joint_maneuver(scale)).metrics
        assert np.all(np.array(m.max_target_error_after_tf_deg)
                      <= np.array(m.max_tracking_error_deg) + 1e-9), scale
        errors.append(max(m.max_target_error_after_tf_deg))
    assert errors[0] > errors[1] > errors[2]
    assert errors[0] > SETTLE_BAND_DEG >= errors[2]


def text_numbers(text: str, label: str) -> list[float]:
    """The numbers of the line that starts with `label` (its unit and separators dropped)."""
    (line,) = [line for line in text.splitlines() if line.lstrip("| ").startswith(label)]
    values = line.lstrip("| ")[len(label):].strip(" |").rsplit(" ", 1)[0]
    return [float(v) for v in values.split(", ")]


def test_every_output_of_the_metrics_has_the_comparison_measures(tmp_path: Path) -> None:
    """`simulate --json`, the text of `simulate`, a sweep's CSV and a recording's metric table
    all carry the new metrics, with the run's values."""
    m = fc.simulate(PAPER).metrics
    expected = {name: getattr(m, name) for name in NEW_METRICS}
    done = run_flexarm(["simulate", "--preset", "paper", "--json"])
    assert done.returncode == 0, done.stderr
    shown = json.loads(done.stdout)
    assert {name: shown[name] for name in NEW_METRICS} == expected

    done = run_flexarm(["simulate", "--preset", "paper"])
    labels = {"max_target_error_after_tf_deg": "max errors from the target after tf",
              "vibration_energy_after_tf_j": "max vibration energy after tf",
              "residual_vibration_energy_j": "residual vibration energy (last 1 s)"}
    for name, label in labels.items():
        assert text_numbers(done.stdout, label) == pytest.approx(
            np.atleast_1d(expected[name]), rel=1e-3), name

    with ThreadPoolExecutor(max_workers=1) as executor:
        fc.sweep(PAPER, {"maneuver.delta": [0.1]}, executor).to_csv(tmp_path / "sweep.csv")
    (row,) = csv.DictReader((tmp_path / "sweep.csv").open())
    assert [float(row[f"max_target_error_after_tf_deg_{i}"]) for i in (1, 2)] == \
        expected["max_target_error_after_tf_deg"]
    for name in NEW_METRICS[1:]:
        assert float(row[name]) == expected[name]

    rrd = tmp_path / "paper.rrd"
    assert run_flexarm(["record", "--preset", "paper", "-o", str(rrd)]).returncode == 0
    (document,) = [chunk.to_record_batch().column("TextDocument:text").to_pylist()[0][0]
                   for chunk in RrdReader(rrd).stream().to_chunks()
                   if chunk.entity_path == "/configuration"]
    table = document[document.index("## Metrics"):]
    for name, label in labels.items():
        assert text_numbers(table, label) == pytest.approx(
            np.atleast_1d(expected[name]), rel=1e-3), name


# The series table --------------------------------------------------------------------------


def test_the_series_are_built_once_and_cannot_be_changed_through_them() -> None:
    r = fc.simulate(PAPER)
    size = len(pickle.dumps(r))
    first = r.series()
    assert r.series()["theta1"] is first["theta1"]  # the same table, not built again
    first.pop("theta1")
    first["extra"] = first["u1"]
    assert "theta1" in r.series() and "extra" not in r.series()
    for s in r.series().values():
        assert not s.values.flags.writeable, s.name
        with pytest.raises(ValueError):
            s.values[0] = 1.0
    assert r.theta.flags.writeable  # the result's own arrays stay as they were
    np.testing.assert_array_equal(r.series()["theta2"].values, r.theta[:, 1])
    # the table stays behind; the true root moment, solved for, goes with the result
    assert 0 <= len(pickle.dumps(r)) - size - r.root_moment_true.nbytes < 1000
    copy = pickle.loads(pickle.dumps(r))
    assert set(copy.series()) == set(r.series())
    np.testing.assert_array_equal(copy.series()["root_moment_true"].values,
                                  r.series()["root_moment_true"].values)


# The budget, computed once -----------------------------------------------------------------


def test_a_given_budget_is_used_and_not_computed_again(monkeypatch) -> None:
    config = fc.replace_path(PAPER, "maneuver.delta", 0.15)
    budget = fc.run_budget(config)
    expected = fc.simulate(config)

    def refused(*args, **kwargs):
        raise AssertionError("run_budget called again")

    monkeypatch.setattr(simulation, "run_budget", refused)
    result = fc.simulate(config, budget)
    np.testing.assert_array_equal(result.q, expected.q)


def test_a_minimum_time_runs_upper_bound_budget_is_replaced_by_the_exact_one() -> None:
    config = fc.replace_path(PAPER, "maneuver.reference", "minimum-time")
    bound = fc.run_budget(config)  # without the plan: at the joint reference's tf
    result = fc.simulate(config, bound)
    assert result.tf < bound.tf
    assert result.t[-1] == pytest.approx(result.tf + config.simulation.settle,
                                         abs=1 / config.simulation.sample_rate)
    np.testing.assert_array_equal(result.q, fc.simulate(config).q)


def test_the_budget_of_another_configuration_is_refused() -> None:
    other = fc.run_budget(fc.replace_path(PAPER, "simulation.settle", 1.0))
    with pytest.raises(ValueError, match="another configuration"):
        fc.simulate(PAPER, other)


def test_the_peak_torque_ratio_is_the_larger_joints_peak_over_its_bound(runs) -> None:
    """On the paper preset the elbow's peak torque is 1.70 times η̈max2 (the shoulder's 0.79
    times η̈max1); a motor limit replaces η̈max as the bound, and the applied torque, clipped
    to it, never exceeds it."""
    paper = runs["tracking"].metrics
    ratios = np.array(paper.peak_torque_nm) / np.array(PAPER.maneuver.eta_ddot_max)
    assert ratios[1] == pytest.approx(1.70, abs=0.01) and ratios[0] < 1
    assert paper.peak_torque_ratio == pytest.approx(ratios[1], rel=1e-12)
    limited = fc.simulate(fc.replace_path(PAPER, "controller.torque_limit", (2.0, 0.2))).metrics
    assert limited.peak_torque_ratio == pytest.approx(1.0, abs=1e-9)  # the elbow saturates
    assert limited.peak_torque_nm[1] == pytest.approx(0.2, abs=1e-9)
