"""The budget of a run: known before it starts, and a run over it refused by the fields that
drive it (the limits are in flexarm_core/config.py); its estimated time orders runs as their
measured times do (bench/bench_budget.py measures them) and tells the pool's heavy runs."""

from __future__ import annotations

import math
import re

import pytest

import flexarm_core as fc
from app.pool import is_heavy
from flexarm_core.config import (
    MAX_DURATION_S,
    MAX_ESTIMATED_S,
    MAX_SAMPLES,
    MAX_STEP_COORDINATES,
)

PAPER = fc.load_preset("paper")
LAB = fc.load_preset("paper-lab")
PAPER_TF_S = 1.2245  # published tf of the paper's maneuver (delta = 0.1 s)
LIMITS = {"controller.torque_limit": (1.2, 0.3)}
BACKLASH = {"arm.elbow_backlash_deg": 1.0}
RATE_NOISE = {"controller.sensor_noise.rate_deg_s": 10.0}
NOISY_KINKS = {**LIMITS, **BACKLASH, **RATE_NOISE}
DIGITAL = {"controller.sample_rate": 20_000.0}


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


def step_coordinate_s(changes: dict, preset: fc.Config = PAPER) -> float:
    return fc.run_budget(fc.replace_paths(preset, changes)).step_coordinate_s


def test_the_estimate_orders_the_switches_as_their_measured_times() -> None:
    """What bench/bench_budget.py measures per step-coordinate: damping costs nothing, a limit
    or backlash a little, sensor noise more (Newton iterations), and noise through the elbow's
    limit or dead zone ten times more, through a shoulder limit far less (its pole is slower);
    more so with more modes, less on the paper-lab arm (slower poles); a digital controller
    costs the same whatever its switches."""
    ideal = step_coordinate_s({})
    assert step_coordinate_s({"arm.damping_ratio": (0.01, 0.02)}) == ideal
    assert ideal < step_coordinate_s(LIMITS) == step_coordinate_s(BACKLASH)
    assert step_coordinate_s(LIMITS) < step_coordinate_s(RATE_NOISE)
    noisy_kinks = step_coordinate_s(NOISY_KINKS)
    assert noisy_kinks > 10 * step_coordinate_s(RATE_NOISE)
    assert step_coordinate_s({**RATE_NOISE, "controller.torque_limit": (0.0, 0.3)}) > 5 * (
        step_coordinate_s({**RATE_NOISE, "controller.torque_limit": (1.2, 0.0)}))
    assert step_coordinate_s({**NOISY_KINKS, "arm.n_modes": (4, 4)}) > noisy_kinks
    assert step_coordinate_s(NOISY_KINKS, LAB) < noisy_kinks / 2
    digital = step_coordinate_s(DIGITAL)
    assert step_coordinate_s({**DIGITAL, **NOISY_KINKS}) == digital < noisy_kinks / 10


def test_root_moment_noise_costs_through_the_dead_zone_not_the_elbow_limit() -> None:
    """Root-moment noise enters the shoulder's torque only: it shakes the arm across the
    elbow's dead zone (measured: half as often as encoder noise does), not to the elbow's
    torque limit."""
    root = {"controller.sensor_noise.root_moment_nm": 3.0}
    elbow_limit = fc.run_budget(fc.replace_paths(PAPER, {**root, "controller.torque_limit":
                                                          (0.0, 0.3)}))
    assert elbow_limit.kinked_noise_s == 0.0
    encoder = {"controller.sensor_noise.encoder_deg": 3.0}
    dead_zone = step_coordinate_s({**root, **BACKLASH})
    assert 3 * elbow_limit.step_coordinate_s < dead_zone < step_coordinate_s(
        {**encoder, **BACKLASH})


def test_a_minimum_time_reference_is_costed_with_its_planning() -> None:
    joint = fc.run_budget(fc.replace_path(PAPER, "maneuver.reference", "joint"))
    planned = fc.run_budget(fc.replace_path(PAPER, "maneuver.reference", "minimum-time"))
    assert planned.step_coordinates == joint.step_coordinates  # costed at the joint's tf
    assert planned.estimated_s > joint.estimated_s  # its planning is costed
    smoothings = [fc.run_budget(fc.replace_paths(PAPER, {
        "maneuver.reference": "minimum-time", "maneuver.delta": delta})).planning_s
        for delta in (0.0, 0.1, 0.3, 0.5)]
    assert smoothings == sorted(smoothings) and smoothings[0] < smoothings[-1], smoothings
    # (more smoothing, a longer continuation from the maneuver without)


def test_a_run_estimated_too_long_is_refused_by_its_noise() -> None:
    long = {"simulation.settle": 60.0}
    error = refusal({**NOISY_KINKS, **long})
    assert error.field == "controller.sensor_noise.rate_deg_s"
    assert f"at most {MAX_ESTIMATED_S:g} s" in str(error)
    for other in ("controller.torque_limit", "arm.elbow_backlash_deg", "arm.n_modes",
                  "controller.sample_rate", "simulation.settle"):
        assert other in str(error)
    quoted = float(re.search(r"would take about ([\d,]+) s", str(error)).group(1))
    assert quoted > MAX_ESTIMATED_S
    encoder = {**LIMITS, **BACKLASH, "controller.sensor_noise.encoder_deg": 1.0, **long}
    assert refusal(encoder).field == "controller.sensor_noise.encoder_deg"
    # what the message offers is allowed: no noise, no limits and backlash, a digital
    # controller (at a divisor of the output rate: no more steps)
    for allowed in ({**LIMITS, **BACKLASH, **long}, {**RATE_NOISE, **long},
                    {**NOISY_KINKS, **long, "controller.sample_rate": 500.0}):
        assert fc.run_budget(fc.replace_paths(PAPER, allowed)).estimated_s < MAX_ESTIMATED_S


@pytest.mark.parametrize("changes", [
    {"arm.n_modes": (6, 6), "simulation.settle": 40.0, **RATE_NOISE},  # h = 200 µs
    {"arm.n_modes": (6, 6), "simulation.settle": 40.0, **LIMITS, **BACKLASH},
    {"simulation.settle": 23.0, **DIGITAL, **NOISY_KINKS, "maneuver.reference": "joint"},
    {"arm.n_modes": (6, 6), "simulation.settle": 39.0, **RATE_NOISE,
     "maneuver.reference": "minimum-time"},
])
def test_only_noise_through_kinks_comes_near_the_time_limit(changes) -> None:
    """A run of any other switches as long as MAX_STEP_COORDINATES allows is estimated at
    less than half of MAX_ESTIMATED_S, so the limit on the time refuses only noisy kinks."""
    budget = fc.run_budget(fc.replace_paths(PAPER, changes))
    assert budget.step_coordinates > 0.9 * MAX_STEP_COORDINATES
    assert budget.estimated_s < MAX_ESTIMATED_S / 2


def test_the_paper_presets_are_light_and_noise_through_kinks_heavy() -> None:
    assert not is_heavy(fc.run_budget(PAPER)) and not is_heavy(fc.run_budget(LAB))
    assert is_heavy(fc.run_budget(fc.replace_paths(PAPER, NOISY_KINKS)))
    assert not is_heavy(fc.run_budget(fc.replace_paths(PAPER, {**LIMITS, **BACKLASH})))
