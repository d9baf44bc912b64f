"""The budget of a run: known before it starts, and a run over it refused by the fields that
drive it (the limits are in flexarm_core/config.py)."""

from __future__ import annotations

import math
import re

import pytest

import flexarm_core as fc
from flexarm_core.config import MAX_DURATION_S, MAX_SAMPLES, MAX_STEP_COORDINATES

PAPER = fc.load_preset("paper")
PAPER_TF_S = 1.2245  # published tf of the paper's maneuver (delta = 0.1 s)


def refusal(changes: dict) -> fc.ConfigError:
    config = fc.replace_paths(PAPER, changes)  # every value is in its range...
    with pytest.raises(fc.ConfigError) as caught:
        fc.simulate(config)  # ...but the run is over budget, refused before any work
    return caught.value


def test_a_tiny_peak_torque_is_refused_by_the_tf_it_would_take() -> None:
    error = refusal({"maneuver.eta_ddot_max": (1e-6 * PAPER.maneuver.eta_ddot_max[0],
                                               1e-6 * PAPER.maneuver.eta_ddot_max[1])})
    assert error.field == "maneuver.eta_ddot_max"
    # tf = delta + sqrt(0.6 delta^2 + 4 d_eta/u_max) (docs/model.md): d_eta/u_max from the
    # published tf, a million times larger.
    delta = PAPER.maneuver.delta
    distance = ((PAPER_TF_S - delta) ** 2 - 0.6 * delta**2) / 4
    expected = delta + math.sqrt(0.6 * delta**2 + 4 * distance * 1e6)
    quoted = float(re.search(r"tf would be ([\d,]+) s", str(error)).group(1).replace(",", ""))
    assert quoted == pytest.approx(expected, abs=1.0)
    assert f"at most {MAX_DURATION_S:g} s" in str(error)


def test_a_long_settle_is_refused_by_name() -> None:
    slow = tuple(1e-4 * u for u in PAPER.maneuver.eta_ddot_max)  # tf about 112 s
    error = refusal({"simulation.settle": 60.0, "maneuver.eta_ddot_max": slow})
    assert error.field == "simulation.settle" and "lower simulation.settle" in str(error)


def test_too_many_output_samples_are_refused_by_the_sample_rate() -> None:
    error = refusal({"simulation.settle": 60.0, "simulation.sample_rate": 10_000.0})
    assert error.field == "simulation.sample_rate"
    assert f"{MAX_SAMPLES:,}" in str(error)


def test_stiff_links_with_six_modes_are_refused_by_their_step_count() -> None:
    error = refusal({"arm.n_modes": (6, 6), "arm.link1.EI": 1e9, "arm.link2.EI": 1e9,
                     "simulation.settle": 60.0})
    assert error.field == "arm.n_modes"
    assert "14 coordinates" in str(error) and f"{MAX_STEP_COORDINATES:,}" in str(error)


def test_the_budget_is_what_the_run_does() -> None:
    config = fc.replace_paths(PAPER, {"arm.n_modes": (3, 1), "simulation.sample_rate": 500.0})
    budget = fc.run_budget(config)
    result = fc.simulate(config)
    assert budget.tf == pytest.approx(result.tf)
    assert budget.duration == pytest.approx(result.tf + config.simulation.settle)
    assert result.t[-1] == pytest.approx(budget.duration, abs=1 / 500)
    assert len(result.t) == budget.n_samples + 1  # the samples after t = 0, and t = 0
    assert result.q.shape == (len(result.t), budget.n_coords) and budget.n_coords == 2 + 3 + 1
    assert budget.n_steps * budget.step == pytest.approx(budget.n_samples / 500)


def test_a_digital_controller_is_costed_and_refused_by_its_rate() -> None:
    config = fc.replace_paths(PAPER, {"controller.sample_rate": 20_000.0})
    budget = fc.run_budget(config)
    assert budget.control_rate == 20_000.0 and budget.step == 5e-5
    assert budget.n_control_samples == budget.n_steps  # one sample a step here
    result = fc.simulate(config)
    assert result.metrics.control_rate_hz == 20_000.0
    # 99,999 Hz is no multiple of 1 kHz: a step of 1/(100 kHz) or less, for a minute
    error = refusal({"controller.sample_rate": 99_999.0, "simulation.settle": 60.0})
    assert error.field == "controller.sample_rate" and f"{MAX_STEP_COORDINATES:,}" in str(error)
