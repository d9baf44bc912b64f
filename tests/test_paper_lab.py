"""The `paper-lab` preset: an arm on which every qualitative statement of the paper's Sec. V
holds with the paper's gains and maneuver. Each test is one criterion of docs/paper-lab.md,
checked against a fresh run and compared with the criterion's threshold, not with a recorded
output: a change to the arm, the model or the controller that breaks a statement fails here."""

from __future__ import annotations

import numpy as np
import pytest

import flexarm_core as fc
from flexarm_core.reference import plan_reference

# The thresholds of docs/paper-lab.md, as fractions of a joint's travel or of a peak torque.
MAX_TRACKING_ERROR = 0.05  # "good tracking": max |theta - theta_ref| <= 5 % of the travel
MIN_OVERSHOOT, MAX_OVERSHOOT = 0.005, 0.05  # "slight overshoot": 0.5 % to 5 % of the travel
OVERSHOOT_WINDOW_S = 1.0  # "as the maneuver ends": the largest excess in [tf - delta, tf + 1 s]
SHOULDER_CLOSE = 0.15  # "close": peak |u1| within 15 % of peak |u1_ref|
ELBOW_LARGER = 1.15  # "larger": peak |u2| at least 15 % above peak |u2_ref| (outside "close")
NEGATIVE_BIAS = -0.02  # (max u_ref + min u_ref) / peak |u_ref| <= -2 % for both joints
NOTICEABLE_DEPARTURE = 0.10  # max |u - u_ref| >= 10 % of peak |u_ref| for both joints
NOMINAL_BOUND_FACTOR = 2.0  # "without greatly exceeding the nominal control bounds"
G13_EFFECT = 0.01  # g13 = 0 instead of -0.25 moves each joint by at most 1 % of its travel
LIAPUNOV_DECAY = 1e-3  # U at the end of the run <= 1e-3 of its maximum

PRESET = "paper-lab"


def sec5_measures(result: fc.SimResult) -> dict[str, np.ndarray]:
    """The measured quantities of the Sec. V criteria for one run (pairs: [shoulder, elbow])."""
    config = result.config
    tf = result.metrics.tf_s
    start = np.array(config.maneuver.initial_deg)
    target = np.array(config.maneuver.target_deg)
    travel = np.abs(target - start)
    direction = np.sign(target - start)
    theta, theta_ref = np.degrees(result.theta), np.degrees(result.theta_ref)
    excess = (theta - target) * direction  # > 0: past the target
    u, u_ref = result.torque, result.torque_ref
    peak, peak_ref = np.max(np.abs(u), axis=0), np.max(np.abs(u_ref), axis=0)
    plan = plan_reference(result.model, config.maneuver)
    return {
        "tracking_error": np.max(np.abs(theta - theta_ref), axis=0) / travel,
        "overshoot": np.max(excess, axis=0) / travel,
        "overshoot_time": result.t[np.argmax(excess, axis=0)] - tf,
        "torque_ratio": peak / peak_ref,
        "reference_asymmetry": (u_ref.max(axis=0) + u_ref.min(axis=0)) / peak_ref,
        "departure": np.max(np.abs(u - u_ref), axis=0) / peak_ref,
        "planned_peak_fraction": np.abs(plan.peaks) / np.array(config.maneuver.eta_ddot_max),
        "bound_factor": peak / np.array(config.maneuver.eta_ddot_max),
    }


@pytest.fixture(scope="module")
def run() -> fc.SimResult:
    return fc.simulate(fc.load_preset(PRESET))


@pytest.fixture(scope="module")
def measures(run: fc.SimResult) -> dict[str, np.ndarray]:
    return sec5_measures(run)


def test_preset_loads_with_the_papers_maneuver_and_gains():
    config = fc.load_preset(PRESET)
    assert PRESET in fc.preset_names()
    assert config.name == PRESET and config.description
    paper = fc.load_preset("paper")
    assert config.maneuver == paper.maneuver  # 45/30 deg, delta = 0.1 s, eta_ddot_max, Kp, Kv
    assert config.controller == paper.controller  # g11 ... g22 of Sec. V
    assert config.arm.n_modes == (2, 2)  # "the first two flexible modes for each link"


def test_good_tracking(measures):
    assert np.all(measures["tracking_error"] <= MAX_TRACKING_ERROR), measures["tracking_error"]


def test_slight_overshoot_of_both_joints_as_the_maneuver_ends(run, measures):
    overshoot = measures["overshoot"]
    assert np.all(overshoot >= MIN_OVERSHOOT), overshoot
    assert np.all(overshoot <= MAX_OVERSHOOT), overshoot
    when = measures["overshoot_time"]
    assert np.all(when >= -run.config.maneuver.delta), when
    assert np.all(when <= OVERSHOOT_WINDOW_S), when


def test_shoulder_torque_close_to_its_reference(measures):
    assert abs(measures["torque_ratio"][0] - 1.0) <= SHOULDER_CLOSE, measures["torque_ratio"]


def test_elbow_torque_larger_than_its_reference(measures):
    assert measures["torque_ratio"][1] >= ELBOW_LARGER, measures["torque_ratio"]


def test_reference_torques_biased_negative(measures):
    assert np.all(measures["reference_asymmetry"] <= NEGATIVE_BIAS), (
        measures["reference_asymmetry"])


def test_torques_depart_noticeably_from_their_references(measures):
    assert np.all(measures["departure"] >= NOTICEABLE_DEPARTURE), measures["departure"]


def test_shoulder_reference_reduced_to_match_the_final_time(measures):
    fraction = measures["planned_peak_fraction"]
    assert fraction[1] == pytest.approx(1.0, rel=1e-9)  # the elbow is the slower axis
    assert fraction[0] < 1.0  # the shoulder's peak is lowered to meet its tf


def test_torques_do_not_greatly_exceed_the_nominal_bounds(measures):
    assert np.all(measures["bound_factor"] <= NOMINAL_BOUND_FACTOR), measures["bound_factor"]


def test_moment_feedback_has_little_effect_on_the_trajectory(run):
    without = fc.simulate(fc.replace_path(run.config, "controller.g13", 0.0))
    config = run.config.maneuver
    travel = np.abs(np.array(config.target_deg) - np.array(config.initial_deg))
    moved = np.max(np.abs(np.degrees(without.theta - run.theta)), axis=0) / travel
    assert np.all(moved <= G13_EFFECT), moved


def test_liapunov_function_decays_after_the_maneuver(run):
    assert run.metrics.final_liapunov <= LIAPUNOV_DECAY * run.metrics.max_liapunov
    assert run.metrics.warnings == []


def test_time_mean_of_the_reference_torques_is_not_negative(run):
    """Why the bias criterion compares the lobes, not the mean (docs/paper-lab.md): the rigid
    reference starts and ends at rest, so the integral of u1_ref is the change of its angular
    momentum about the shoulder, zero, and the integral of u2_ref is that of -dT/dtheta2,
    positive for an elbow between 0 and 180 degrees."""
    integral = np.trapezoid(run.torque_ref, run.t, axis=0)
    peak = np.max(np.abs(run.torque_ref), axis=0)
    duration = run.t[-1]
    assert abs(integral[0]) / duration <= 1e-3 * peak[0]
    assert integral[1] > 0
