"""The real lab arm (docs/model.md, "The real arm"): structural damping, motors that saturate,
a digital controller and sensor noise, each checked against closed-form values or invariants,
and each off by default (the paper's ideal model, unchanged)."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest
from scipy.signal import find_peaks

import flexarm_core as fc
from flexarm_core.model import build_model, kinetic_energy, potential_energy
from flexarm_core.result import describe_metric
from flexarm_core.shaping import held_poles
from flexarm_core.simulation import open_loop_response

PAPER = fc.load_preset("paper")


@pytest.fixture(scope="module")
def paper_run() -> fc.SimResult:
    return fc.simulate(PAPER)


def run(changes: dict) -> fc.SimResult:
    return fc.simulate(fc.replace_paths(PAPER, changes))


# Every switch off: the paper's ideal model -----------------------------------------------------

def test_the_defaults_are_the_ideal_arm(paper_run):
    assert PAPER.arm.damping_ratio == (0.0, 0.0) and PAPER.arm.elbow_backlash_deg == 0.0
    gains = PAPER.controller
    assert gains.torque_limit == (0.0, 0.0) and gains.sample_rate == 0.0
    noise = gains.sensor_noise
    assert (noise.encoder_deg, noise.rate_deg_s, noise.root_moment_nm, noise.seed) == (0, 0, 0, 0)
    r = paper_run
    assert r.torque_commanded is r.torque and r.sensor_theta is r.theta
    assert r.sensor_root_moment is r.root_moment
    assert not {"u1_cmd", "theta1_sensor", "root_moment_sensor"} & set(r.series())
    assert r.metrics.saturation_time_s == [0.0, 0.0] and r.metrics.control_rate_hz is None
    assert np.all(build_model(PAPER.arm).damping == 0)


@pytest.mark.parametrize(("path", "value", "named"), [
    ("arm.damping_ratio", (1.0, 0.0), "arm.damping_ratio[0]"),
    ("arm.damping_ratio", (0.0, -0.1), "arm.damping_ratio[1]"),
    ("arm.elbow_backlash_deg", 11.0, "arm.elbow_backlash_deg"),
    ("controller.torque_limit", (-1.0, 0.0), "controller.torque_limit[0]"),
    ("controller.sample_rate", -1.0, "controller.sample_rate"),
    ("controller.sample_rate", 1e6, "controller.sample_rate"),
    ("controller.delay_samples", 1.5, "controller.delay_samples"),
    ("controller.delay_samples", -1, "controller.delay_samples"),
    ("controller.delay_samples", True, "controller.delay_samples"),
    ("controller.sensor_noise.encoder_deg", math.nan, "controller.sensor_noise.encoder_deg"),
    ("controller.sensor_noise.seed", 2**32, "controller.sensor_noise.seed"),
])
def test_new_fields_are_checked_by_name_with_their_range(path, value, named):
    with pytest.raises(fc.ConfigError) as caught:
        fc.replace_path(PAPER, path, value)
    assert caught.value.field == named
    assert "[" in caught.value.message or "(" in caught.value.message  # the allowed range


def test_new_fields_round_trip_through_toml():
    config = fc.replace_paths(PAPER, {
        "arm.damping_ratio": (0.01, 0.02), "controller.torque_limit": (0.5, 0.1),
        "controller.sample_rate": 20000.0, "controller.delay_samples": 2,
        "controller.sensor_noise.encoder_deg": 0.01, "controller.sensor_noise.seed": 7})
    text = fc.config_to_toml(config)
    assert "[controller.sensor_noise]" in text
    assert fc.config_from_dict(__import__("tomllib").loads(text)) == config


# 1. Structural damping ------------------------------------------------------------------------

# Weak coupling, so that one mode vibrates at its clamped frequency: link 1's test on a heavy
# shoulder hub carrying a link 2 of almost nothing (2 cm, 20 mg); link 2's on heavy hubs at
# both joints and a link 1 of 1 cm, rigid for it (its mode some 40,000 rad/s).
WEAK_COUPLING = (
    fc.replace_paths(PAPER, {"arm.link1.hub_inertia": 50.0, "arm.n_modes": (1, 1),
                             "arm.link2.length": 0.02, "arm.link2.hub_radius": 0.0,
                             "arm.link2.rho": 1e-3, "arm.link2.EI": 1e-4,
                             "arm.link2.hub_mass": 0.0, "arm.link2.hub_inertia": 1e-12,
                             "arm.link2.tip_mass": 0.0, "arm.link2.tip_inertia": 0.0}),
    fc.replace_paths(PAPER, {"arm.link1.hub_inertia": 50.0, "arm.link2.hub_inertia": 50.0,
                             "arm.n_modes": (1, 1), "arm.link1.length": 0.061,
                             "arm.link1.EI": 1e9}),
)
HEAVY_HUBS = WEAK_COUPLING[1]


@pytest.mark.parametrize(("link", "zeta"), [(0, 0.02), (1, 0.05)])
def test_a_free_mode_decays_at_zeta_omega(link, zeta):
    config = fc.replace_path(WEAK_COUPLING[link], "arm.damping_ratio",
                             (zeta, 0.0) if link == 0 else (0.0, zeta))
    model = build_model(config.arm)
    omega = (model.modes1, model.modes2)[link].omega[0]
    q0 = np.zeros(model.n_coords)
    q0[2 + link] = 1e-3  # the link's first mode, a millimetre or so
    duration = 6.0 / (zeta * omega) / 2  # three e-foldings of the amplitude
    t, q, q_dot = open_loop_response(model, q0, np.zeros_like(q0), duration, sample_rate=5000)
    a = q[:, 2 + link]
    peaks, _ = find_peaks(a, distance=int(0.8 * 2 * np.pi / omega * 5000))
    assert len(peaks) > 5 and np.all(a[peaks] > 0)
    decay = -np.polyfit(t[peaks], np.log(a[peaks]), 1)[0]  # log decrement per second
    assert decay == pytest.approx(zeta * omega, rel=0.03)
    period = np.mean(np.diff(t[peaks]))
    assert 2 * np.pi / period == pytest.approx(omega * math.sqrt(1 - zeta**2), rel=0.01)
    energy = kinetic_energy(model, q, q_dot) + potential_energy(model, q)
    assert np.all(np.diff(energy) <= 1e-12 * energy[0])  # D is positive semidefinite
    assert energy[-1] < 0.01 * energy[0]


def test_undamped_free_vibration_keeps_its_energy():
    model = build_model(HEAVY_HUBS.arm)
    q0 = np.zeros(model.n_coords)
    q0[2] = 1e-3
    _, q, q_dot = open_loop_response(model, q0, np.zeros_like(q0), 1.0)
    energy = kinetic_energy(model, q, q_dot) + potential_energy(model, q)
    np.testing.assert_allclose(energy, energy[0], rtol=1e-6)


def test_damping_quiets_the_residual_vibration_of_the_maneuver(paper_run):
    damped = run({"arm.damping_ratio": (0.05, 0.05)})
    assert np.all(np.array(damped.metrics.residual_tip_deflection_m)
                  < np.array(paper_run.metrics.residual_tip_deflection_m))
    # Stiffly damped fast modes: the Newton Jacobian holds D, so the run still converges.
    assert np.all(np.isfinite(run({"arm.damping_ratio": (0.95, 0.95),
                                   "arm.n_modes": (4, 4)}).q))


# 2. Motors that saturate ----------------------------------------------------------------------

def test_saturated_torques_stay_within_the_limits(paper_run):
    limit = np.array([0.5, 0.1])
    r = run({"controller.torque_limit": tuple(limit)})
    assert np.all(np.abs(r.torque) <= limit + 1e-12)
    np.testing.assert_array_equal(r.torque, np.clip(r.torque_commanded, -limit, limit))
    assert np.all(np.max(np.abs(r.torque_commanded), axis=0) > limit)
    sat = np.array(r.metrics.saturation_time_s)
    assert np.all(sat > 0.05) and np.all(sat < r.t[-1])
    # the time in saturation is the time the applied torque sits at the limit
    at_limit = (np.abs(r.torque[:-1]) >= limit - 1e-12).sum(axis=0) * np.diff(r.t)[0]
    np.testing.assert_allclose(sat, at_limit, atol=2e-3)
    assert {"u1_cmd", "u2_cmd"} <= set(r.series())
    # the applied torque is what moves the arm: the true hub reaction follows from it
    assert np.all(np.isfinite(r.root_moment_true))
    assert np.all(np.array(r.metrics.max_tracking_error_deg)
                  > np.array(paper_run.metrics.max_tracking_error_deg))


def test_a_limit_above_the_peak_is_the_unlimited_run(paper_run):
    peak = np.array(paper_run.metrics.peak_torque_nm)
    r = run({"controller.torque_limit": tuple(1.01 * peak)})
    np.testing.assert_allclose(r.q, paper_run.q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(r.torque, paper_run.torque, rtol=0, atol=1e-9)
    assert r.metrics.saturation_time_s == [0.0, 0.0]


def test_one_limited_joint_leaves_the_other_unlimited():
    r = run({"controller.torque_limit": (0.0, 0.2)})
    assert np.max(np.abs(r.torque[:, 1])) <= 0.2 + 1e-12
    assert r.metrics.saturation_time_s[0] == 0.0 and r.metrics.saturation_time_s[1] > 0


def test_open_loop_saturation_clips_the_reference_torque():
    r = run({"controller.kind": "open-loop", "controller.torque_limit": (0.6, 0.1)})
    np.testing.assert_allclose(r.torque, np.clip(r.torque_ref, [-0.6, -0.1], [0.6, 0.1]),
                               atol=1e-12)


# 3. The digital controller --------------------------------------------------------------------

def fastest_real_pole(config: fc.Config) -> float:
    """|λ| of the fastest real pole of the continuous closed loop, linearised at rest at the
    start of the maneuver (θ2 = 0 on every preset: where the pole is fastest) [1/s]."""
    at_start = dataclasses.replace(config.maneuver, target_deg=config.maneuver.initial_deg)
    poles = held_poles(build_model(config.arm), at_start, config.controller)
    return float(-poles[np.abs(poles.imag) < 1e-9].real.min())


@pytest.mark.parametrize("preset", fc.preset_names())
@pytest.mark.parametrize("delay", [0, 1])
def test_sampling_fails_below_the_closed_form_rate(preset, delay):
    """The rate loop's fast pole λ, sampled at T with a zero-order hold: x+ = (1 - λT) x
    (no delay) is stable for λT < 2, z^2 - z + λT = 0 (one sample's delay) for λT < 1."""
    config = fc.load_preset(preset)
    critical = fastest_real_pole(config) / (2 if delay == 0 else 1)  # [Hz]
    stable = fc.simulate(fc.replace_paths(config, {"controller.sample_rate": 1.1 * critical,
                                                   "controller.delay_samples": delay}))
    base = fc.simulate(config)
    np.testing.assert_allclose(stable.metrics.max_tracking_error_deg,
                               base.metrics.max_tracking_error_deg, rtol=0.02)
    unstable = fc.replace_paths(config, {"controller.sample_rate": 0.9 * critical,
                                         "controller.delay_samples": delay})
    with pytest.raises(fc.SimulationError, match=r"controller\.sample_rate") as info:
        fc.simulate(unstable)
    assert stopped_at(info.value) < 0.5 * fc.run_budget(unstable).duration  # as it diverged


def stopped_at(error: fc.SimulationError) -> float:
    """The simulated time a diverging run was stopped at, as its message says [s]."""
    found = re.search(r"diverged by t = ([0-9.]+) s", str(error))
    assert found is not None, error
    return float(found.group(1))


def test_slow_sampling_is_stopped_as_it_diverges():
    config = fc.replace_path(PAPER, "controller.sample_rate", 100.0)
    with pytest.raises(fc.SimulationError, match="diverged") as info:
        fc.simulate(config)
    assert stopped_at(info.value) < 0.1 * fc.run_budget(config).duration


def test_the_held_torque_is_the_sampled_reference_when_open_loop():
    """Open loop, the controller holds u_ref(t_j) of delay samples before: a closed-form ZOH."""
    fs, delay = 200.0, 2
    r = run({"controller.kind": "open-loop", "controller.sample_rate": fs,
             "controller.delay_samples": delay})
    assert r.metrics.control_rate_hz == pytest.approx(fs)
    j = np.floor(r.t * fs + 1e-9).astype(int) - delay  # the sample each output time holds
    j = np.minimum(j, np.floor((r.t[-1] - 1e-9) * fs).astype(int) - delay)
    held = np.where((j >= 0)[:, None], r.torque_ref[np.clip(j, 0, None) * 5], 0.0)  # 1 kHz out
    np.testing.assert_allclose(r.torque, held, atol=1e-12)


def test_the_achieved_rate_is_a_whole_number_of_steps_near_the_configured_one():
    for fs in (1234.5, 7777.0, 30000.0, 99999.0):
        config = fc.replace_path(PAPER, "controller.sample_rate", fs)
        budget = fc.run_budget(config)
        assert budget.sample_steps >= 1
        assert budget.control_rate == pytest.approx(1 / (budget.sample_steps * budget.step))
        assert budget.control_rate == pytest.approx(fs, rel=0.01)
        assert budget.n_control_samples == math.ceil(budget.n_steps / budget.sample_steps)
        assert budget.stride * budget.step == pytest.approx(1 / config.simulation.sample_rate)


def test_a_fast_digital_controller_is_the_continuous_one(paper_run):
    r = run({"controller.sample_rate": 100000.0, "controller.delay_samples": 0})
    assert r.metrics.control_rate_hz == pytest.approx(100000.0)
    np.testing.assert_allclose(r.theta, paper_run.theta, atol=np.radians(0.01))
    assert "u1_cmd" not in r.series()  # without limits the applied torque is the commanded


def test_sampling_and_saturation_together():
    r = run({"controller.sample_rate": 30000.0, "controller.torque_limit": (0.6, 0.15)})
    assert np.all(np.abs(r.torque) <= np.array([0.6, 0.15]) + 1e-12)
    assert np.all(np.array(r.metrics.saturation_time_s) > 0)


# 4. Sensor noise ------------------------------------------------------------------------------

NOISE = {"controller.sensor_noise.encoder_deg": 0.01, "controller.sensor_noise.rate_deg_s": 0.5,
         "controller.sensor_noise.root_moment_nm": 0.002}


def test_sensor_noise_is_reproducible_by_seed(paper_run):
    a = run({**NOISE, "controller.sensor_noise.seed": 1})
    b = run({**NOISE, "controller.sensor_noise.seed": 1})
    c = run({**NOISE, "controller.sensor_noise.seed": 2})
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.sensor_theta, b.sensor_theta)
    assert np.max(np.abs(a.q - c.q)) > 0 and np.max(np.abs(a.torque - c.torque)) > 1e-3
    zero = run({"controller.sensor_noise.seed": 5})  # a seed without noise: the ideal run
    np.testing.assert_array_equal(zero.q, paper_run.q)
    np.testing.assert_array_equal(zero.torque, paper_run.torque)


def test_the_noise_is_on_the_sensors_with_the_configured_spread():
    r = run({**NOISE, "controller.sensor_noise.seed": 3})
    angle = np.degrees(r.sensor_theta - r.theta)
    rate = np.degrees(r.sensor_theta_dot - r.theta_dot)
    moment = r.sensor_root_moment - r.root_moment
    for values, std in ((angle, 0.01), (rate, 0.5), (moment, 0.002)):
        assert np.std(values) == pytest.approx(std, rel=0.05)
        assert abs(np.mean(values)) < 0.1 * std
    assert {"theta1_sensor", "theta2_dot_sensor", "root_moment_sensor"} <= set(r.series())
    # The torques follow the noisy readings: u = u_cmd(true state) - G (noise).
    g = PAPER.controller
    noise1 = (g.g11 * np.radians(angle[:, 0]) + g.g12 * np.radians(rate[:, 0])
              + g.g13 * moment)
    ideal = fc.simulate(fc.replace_paths(PAPER, {}))
    assert np.std(r.torque[:, 0] - ideal.torque[:, 0]) == pytest.approx(np.std(noise1),
                                                                      rel=0.2)


def test_sampled_noise_is_drawn_once_a_sample():
    r = run({**NOISE, "controller.sample_rate": 50000.0, "controller.sensor_noise.seed": 4})
    assert np.all(np.isfinite(r.sensor_theta))
    assert np.std(np.degrees(r.sensor_theta - r.theta)) == pytest.approx(0.01, rel=0.05)


def test_metrics_of_the_real_arm_are_in_the_json(paper_run):
    data = paper_run.metrics.to_dict()
    assert data["saturation_time_s"] == [0.0, 0.0] and data["control_rate_hz"] is None
    assert describe_metric("control_rate_hz", None) == "continuous"


# 5. Elbow backlash ----------------------------------------------------------------------------

@pytest.mark.parametrize("backlash_deg", [0.5, 2.0])
def test_backlash_is_a_dead_zone_of_the_elbow_torque(backlash_deg):
    """A massless motor crosses the gap at once, its encoder reads the link angle shifted by
    half the gap toward the side in contact: the elbow torque gets a dead zone of g21 b/2,
    and the elbow may rest anywhere within b/2 of its target."""
    r = run({"arm.elbow_backlash_deg": backlash_deg})
    dead = PAPER.controller.g21 * math.radians(backlash_deg) / 2
    cmd = r.torque_commanded[:, 1]
    np.testing.assert_allclose(r.torque[:, 1], np.sign(cmd) * np.maximum(np.abs(cmd) - dead, 0),
                               atol=1e-15)
    np.testing.assert_array_equal(r.torque[:, 0], r.torque_commanded[:, 0])
    error = abs(np.degrees(r.theta[-1, 1]) - PAPER.maneuver.target_deg[1])
    assert error <= backlash_deg / 2 * 1.001
    assert abs(r.torque[-1, 1]) < 1e-4  # come to rest at its edge: (almost) no elbow torque


def test_backlash_moves_nothing_in_open_loop():
    open_loop = {"controller.kind": "open-loop"}
    np.testing.assert_array_equal(run({**open_loop, "arm.elbow_backlash_deg": 2.0}).q,
                                  run(open_loop).q)


# The compiled and the plain-Python integrator ------------------------------------------------

SHORT = {"maneuver.target_deg": (5.0, 3.0), "simulation.settle": 0.0,
         "simulation.sample_rate": 100.0}
REAL_RUNS = [
    {**SHORT, "arm.damping_ratio": (0.02, 0.05), "controller.torque_limit": (0.1, 0.02),
     **NOISE, "controller.sensor_noise.seed": 9},
    {**SHORT, "controller.sample_rate": 20000.0, "controller.delay_samples": 0,
     "controller.torque_limit": (0.1, 0.02), "arm.elbow_backlash_deg": 1.0},
]


def test_the_uncompiled_integrator_runs_the_real_arm_the_same():
    import json
    import os
    import subprocess
    import sys

    code = f"""
import json, sys, warnings
warnings.simplefilter("ignore")
import flexarm_core as fc
assert sys.modules["flexarm_core.integrator"].__file__.endswith("integrator.py")  # uncompiled
paper = fc.load_preset("paper")
runs = [fc.simulate(fc.replace_paths(paper, {{k: tuple(v) if isinstance(v, list) else v
                                            for k, v in changes.items()}}))
        for changes in json.loads({json.dumps(json.dumps(REAL_RUNS))})]
print(json.dumps([[r.theta.tolist(), r.torque.tolist()] for r in runs]))
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=600, env={**os.environ, "FLEXARM_PURE_PYTHON": "1"})
    assert done.returncode == 0, done.stderr
    for changes, (theta, torque) in zip(REAL_RUNS, json.loads(done.stdout), strict=True):
        r = run(changes)
        assert r.metrics.saturation_time_s[0] > 0
        np.testing.assert_allclose(theta, r.theta, rtol=0, atol=1e-10)
        np.testing.assert_allclose(torque, r.torque, rtol=0, atol=1e-8)


def test_a_sweep_varies_the_new_fields():
    from app.sweeping import parse_vary

    assert parse_vary("controller.delay_samples=0:2:3") == ("controller.delay_samples",
                                                            [0, 1, 2])
    assert parse_vary("controller.sensor_noise.seed=1,2") == ("controller.sensor_noise.seed",
                                                              [1, 2])
    assert parse_vary("controller.sample_rate=15000,20000")[1] == [15000.0, 20000.0]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(1) as executor:
        result = fc.sweep(PAPER, {"controller.sample_rate": [1000.0, 20000.0]}, executor)
    assert [values for values, _ in result.failed] == [{"controller.sample_rate": 1000.0}]
    assert result.column("control_rate_hz")[1] == pytest.approx(20000.0)


def test_a_digital_controller_held_in_a_limit_cycle_by_its_limits_is_called_one() -> None:
    """At 2 kHz the paper's gains are unstable when sampled (the loop needs more than
    12 kHz), but torque limits keep the arm from diverging: it chatters, saturated, and never
    settles. The metrics say so plainly, and the results panel shows the time saturated; at
    20 kHz the same limits leave a settled run and no such warning."""
    from app.explorer.results_text import metrics_markdown

    limited = {"controller.torque_limit": (1.2, 0.3)}
    slow = fc.simulate(fc.replace_paths(PAPER, {**limited, "controller.sample_rate": 2000.0}))
    assert slow.metrics.settling_time_s is None
    assert any(w.startswith("a limit cycle: after tf the motor of joint") and "2000 Hz" in w
               for w in slow.metrics.warnings)
    assert "| time in torque saturation [s] |" in metrics_markdown(slow)
    fast = fc.simulate(fc.replace_paths(PAPER, {**limited, "controller.sample_rate": 20000.0}))
    assert fast.metrics.settling_time_s is not None
    assert not any("limit cycle" in w for w in fast.metrics.warnings)
