"""The rigid arm's torque-limited minimum-time maneuver (the switch-time optimisation the paper
names as future work in Sec. VI)."""

import dataclasses
import json
import math
import pickle
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from cli_run import run_flexarm

import flexarm_core as fc
from flexarm_core import minimum_time as mt
from flexarm_core.model import build_model
from flexarm_core.reference import plan_reference, rigid_torques

PAPER = fc.load_preset("paper")
MODEL = build_model(PAPER.arm)
U_MAX = np.array(PAPER.maneuver.eta_ddot_max)
# The preset's target and two others that every reference reaches (the paper reference comes
# to rest at them) and that the minimum-time search solves.
TARGETS = [(45.0, 30.0), (-30.0, 90.0), (10.0, 80.0)]


def maneuver(target: tuple[float, float], delta: float) -> fc.Maneuver:
    return dataclasses.replace(PAPER.maneuver, target_deg=target, delta=delta)


def plan(target: tuple[float, float], delta: float) -> mt.MinimumTimeManeuver:
    return mt.minimum_time_maneuver(MODEL, maneuver(target, delta))


def smoothing_windows(m: mt.MinimumTimeManeuver, joint: int) -> list[tuple[float, float]]:
    """Where joint's smoothed torque may be off its peak: the rise, each turn, the fall."""
    d = m.delta
    return ([(0.0, d)] + [(tau - d, tau + d) for tau in m.switch_times[joint]]
            + [(m.tf - d, m.tf)])


@pytest.mark.parametrize("delta", [0.0, 0.1])
@pytest.mark.parametrize("target", TARGETS)
def test_ends_at_the_target_at_rest(target, delta):
    m = plan(target, delta)
    theta, theta_dot, _, _ = m.at(m.tf)
    np.testing.assert_allclose(np.degrees(theta), target, rtol=0, atol=0.01)
    np.testing.assert_allclose(np.degrees(theta_dot), 0.0, rtol=0, atol=0.01)
    np.testing.assert_allclose(m.at(0.0)[0], np.radians(PAPER.maneuver.initial_deg), atol=1e-12)
    np.testing.assert_allclose(m.at(0.0)[1], 0.0, atol=1e-12)


@pytest.mark.parametrize("delta", [0.0, 0.1])
@pytest.mark.parametrize("target", TARGETS)
def test_torques_stay_within_their_peaks_and_bang_between_the_smoothing(target, delta):
    m = plan(target, delta)
    t = np.linspace(0.0, m.tf, 20001)
    u = m.at(t)[3]
    assert np.all(np.abs(u) <= U_MAX * (1 + 1e-12))
    at_limit = np.abs(u) >= 0.999 * U_MAX
    for joint in (0, 1):  # bang-bang: at its peak outside the smoothing windows
        off = np.zeros_like(t, dtype=bool)
        for start, end in smoothing_windows(m, joint):
            off |= (t > start - 1e-9) & (t < end + 1e-9)
        assert np.all(at_limit[~off, joint])
    if delta == 0:
        assert np.mean(at_limit.any(axis=1)) > 0.8


@pytest.mark.parametrize("target", TARGETS)
def test_smoothed_torques_start_and_end_at_zero_with_the_eq4_slope(target):
    delta = 0.1
    m = plan(target, delta)
    t = np.linspace(0.0, m.tf, 40001)
    u = m.at(t)[3]
    np.testing.assert_allclose(u[[0, -1]], 0.0, atol=1e-12)
    # Eq. 4's cubics turn at most at 3/(2 delta) times the peak; overlapping turns of opposite
    # direction only turn slower.
    slope = np.abs(np.diff(u, axis=0)) / np.diff(t)[:, None]
    assert np.all(slope <= 1.5 / delta * U_MAX * (1 + 1e-3))


@pytest.mark.parametrize("delta", [0.0, 0.1])
def test_motion_obeys_eq1_under_the_torques(delta):
    """theta'' and the torque satisfy M(theta) theta'' + N = u (Eq. 1, the model's own M and N),
    and theta', theta'' are the time derivatives of theta, theta' (central differences)."""
    m = plan(TARGETS[0], delta)
    t = np.linspace(0.01, m.tf - 0.01, 400)
    theta, theta_dot, theta_ddot, u = m.at(t)
    np.testing.assert_allclose(rigid_torques(MODEL, theta, theta_dot, theta_ddot), u,
                               rtol=0, atol=1e-10)
    h = 1e-5
    ahead, behind = m.at(t + h), m.at(t - h)
    np.testing.assert_allclose((ahead[0] - behind[0]) / (2 * h), theta_dot, rtol=0, atol=1e-7)
    if delta > 0:  # theta'' is continuous; with delta = 0 it jumps at the switches
        np.testing.assert_allclose((ahead[1] - behind[1]) / (2 * h), theta_ddot, rtol=0,
                                   atol=1e-5)


def test_holds_the_initial_angles_before_and_the_target_after():
    m = plan(TARGETS[0], 0.1)
    theta, theta_dot, theta_ddot, u = m.at(np.array([[-1.0, -1e-9], [m.tf + 1e-9, m.tf + 5.0]]))
    np.testing.assert_allclose(theta[0], [np.radians(PAPER.maneuver.initial_deg)] * 2)
    np.testing.assert_allclose(theta[1], [np.radians(TARGETS[0])] * 2)
    for a in (theta_dot, theta_ddot, u):
        assert np.all(a == 0.0)


@pytest.mark.parametrize("target", TARGETS)
def test_is_faster_than_the_paper_and_joint_references(target):
    man = maneuver(target, PAPER.maneuver.delta)
    tf = mt.minimum_time_maneuver(MODEL, man).tf
    for kind in ("paper", "joint"):
        assert tf < plan_reference(MODEL, dataclasses.replace(man, reference=kind)).tf


@pytest.mark.parametrize("delta", [0.0, 0.1])
@pytest.mark.parametrize("elbow_deg", [30.0, 90.0])
def test_matches_the_closed_form_when_link2_is_balanced_on_the_elbow(elbow_deg, delta):
    """An elbow-only move of an arm whose link 2 has its mass centre on the elbow axis.

    With link 2's first moment about the elbow e20 = 0 (a counterweight; no preset can
    express it, so the rigid model's e20 is zeroed), k = l1 e20 = 0: M is constant
    ([[J1 + I2e, I2e], [I2e, I2e]]) and N = 0, so eta = M theta obeys eta'' = u exactly (Eqs.
    2-3) and each eta_i is a double integrator with |eta_i''| <= u_max,i. The elbow-only move
    needs d_eta = (I2e d, I2e d). No torque history brings eta_2 from rest to rest over I2e d
    faster than the bang-bang one, 2 sqrt(d I2e / u_max,2) (with Eq. 4's smoothing: delta +
    sqrt(0.6 delta^2 + 4 d I2e / u_max,2), docs/model.md Sec. 5), and eta_1's shorter move
    (I2e d / u_max,1 is far smaller) fits in that time, so this is the minimum time.
    """
    beta = MODEL.beta.copy()
    beta[:2] = 0.0  # e20
    balanced = dataclasses.replace(MODEL, beta=beta,
                                   C=np.outer(MODEL.alpha, beta) + np.outer(beta, MODEL.alpha))
    man = dataclasses.replace(PAPER.maneuver, initial_deg=(0.0, 0.0),
                              target_deg=(0.0, elbow_deg), delta=delta)
    d, I2e = math.radians(elbow_deg), MODEL.M0[1, 1]
    assert I2e / U_MAX[0] < 0.2 * I2e / U_MAX[1]  # the shoulder's eta has time to spare
    m = mt.minimum_time_maneuver(balanced, man)
    expected = delta + math.sqrt(0.6 * delta**2 + 4 * d * I2e / U_MAX[1])
    assert m.tf == pytest.approx(expected, rel=1e-6)
    if delta == 0:
        assert expected == pytest.approx(2 * math.sqrt(d * I2e / U_MAX[1]), rel=1e-15)


@pytest.mark.parametrize("preset", ["paper", "paper-lab"])
@pytest.mark.parametrize("target", [(t1, t2) for t1 in (-90.0, 30.0, 90.0)
                                    for t2 in (-90.0, 30.0, 90.0)])
def test_is_found_for_every_smoothing_and_slows_as_the_smoothing_grows(preset, target):
    """For smoothing times from 0 to 0.5 s and targets all round, on both arms: a maneuver is
    found every time, never slower than the joint reference (which meets the same torque
    limits), and more smoothing (less time at full torque) always costs time."""
    config = fc.load_preset(preset)
    model = build_model(config.arm)
    tfs = []
    for delta in (0.0, 0.1, 0.2, 0.3, 0.4, 0.5):
        man = dataclasses.replace(config.maneuver, target_deg=target, delta=delta)
        tfs.append(mt.minimum_time_maneuver(model, man).tf)
        assert tfs[-1] <= plan_reference(model, dataclasses.replace(man, reference="joint")).tf
    assert np.all(np.diff(tfs) > 0), tfs


def test_a_plan_does_not_depend_on_what_was_planned_before():
    def fresh() -> None:
        for cached in (mt._planned, mt._start, mt._candidates_on_grid):
            cached.cache_clear()

    target = (20.0, 50.0)
    fresh()
    alone = plan(target, 0.12).tf
    fresh()
    for delta in (0.02, 0.2, 0.05):
        plan(target, delta)
    assert plan(target, 0.12).tf == alone


def test_refuses_a_maneuver_that_misses_the_target(monkeypatch):
    """A crude shooting (one RK4 step per segment) with no refinement misses the target by
    more than 0.01 deg: the planner raises instead of returning it."""
    monkeypatch.setattr(mt, "RK4_STEPS", 1)
    monkeypatch.setattr(mt, "NEWTON_STEPS", 0)
    with pytest.raises(mt.MinimumTimeError) as info:
        mt.minimum_time_maneuver(MODEL, maneuver((12.5, 7.5), 0.1))  # not cached elsewhere
    assert info.value.target_deg == (12.5, 7.5)
    assert "12.50, 7.50" in str(info.value)


def test_error_pickles_with_its_target():
    error = mt.MinimumTimeError((45.0, 30.0), "the optimiser did not converge")
    copy = pickle.loads(pickle.dumps(error))
    assert isinstance(copy, mt.MinimumTimeError) and isinstance(copy, ValueError)
    assert copy.target_deg == (45.0, 30.0) and str(copy) == str(error)


def test_no_move_is_a_config_error():
    with pytest.raises(fc.ConfigError, match=r"maneuver\.target_deg"):
        mt.minimum_time_maneuver(MODEL, maneuver(PAPER.maneuver.initial_deg, 0.1))


def test_the_same_rigid_arm_and_maneuver_are_planned_once():
    first = mt.minimum_time_maneuver(MODEL, PAPER.maneuver)
    again = mt.minimum_time_maneuver(build_model(PAPER.arm), dataclasses.replace(
        PAPER.maneuver, kp=100.0))  # kp does not change the rigid maneuver
    assert again is first
    assert pickle.loads(pickle.dumps(first)).tf == first.tf


# As a reference kind ---------------------------------------------------------------------

MINIMUM_TIME = fc.replace_path(PAPER, "maneuver.reference", "minimum-time")


def test_a_tracking_run_follows_it_to_the_target():
    result = fc.simulate(MINIMUM_TIME)
    planned = mt.minimum_time_maneuver(MODEL, PAPER.maneuver)
    assert result.metrics.tf_s == planned.tf
    assert np.all(np.abs(result.torque_ref) <= U_MAX * (1 + 1e-9))  # the reference's torques
    np.testing.assert_allclose(result.metrics.reference_final_deg, PAPER.maneuver.target_deg,
                               atol=0.01)
    np.testing.assert_allclose(result.metrics.final_deg, PAPER.maneuver.target_deg, atol=0.1)
    assert max(result.metrics.max_tracking_error_deg) < 1.0


def test_simulate_json_reports_every_kinds_tf():
    """On the paper preset: the paper reference's published tf, the joint reference slower, the
    minimum-time one faster than both."""
    done = run_flexarm(["simulate", "--config", str(write(MINIMUM_TIME)), "--json"])
    assert done.returncode == 0, done.stderr
    times = json.loads(done.stdout)["reference_tf_s"]
    assert times["paper"] == pytest.approx(1.2245, abs=5e-5)  # paper Sec. V
    assert times["minimum-time"] < times["paper"] < times["joint"]
    assert json.loads(done.stdout)["tf_s"] == times["minimum-time"]


def write(config: fc.Config) -> Path:
    path = Path(tempfile.mkdtemp()) / "minimum-time.toml"
    path.write_text(fc.config_to_toml(config))
    return path


def test_no_maneuver_found_is_exit_3_and_a_failed_row_in_a_sweep(monkeypatch):
    monkeypatch.setattr(mt, "RK4_STEPS", 1)  # a shooting too crude to reach the target
    monkeypatch.setattr(mt, "NEWTON_STEPS", 0)
    config = fc.replace_path(MINIMUM_TIME, "maneuver.target_deg", (17.5, 22.5))  # uncached
    done = run_flexarm(["simulate", "--config", str(write(config))])
    assert done.returncode == 3
    assert "no minimum-time maneuver to the target [17.50, 22.50] deg" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    with ThreadPoolExecutor(1) as in_this_process:  # where the crude shooting is set
        swept = fc.sweep(config, {"maneuver.target_deg[1]": [22.5, 27.5]}, in_this_process)
    assert list(swept.status) == ["MinimumTimeError", "MinimumTimeError"]


def test_a_runs_budget_is_known_without_planning_it(monkeypatch):
    """run_budget costs a minimum-time run at the joint reference's tf, which bounds it."""
    def never(*args: object) -> None:
        raise AssertionError("the optimiser ran")

    config = fc.replace_path(MINIMUM_TIME, "maneuver.target_deg", (40.0, 35.0))
    monkeypatch.setattr(mt, "_planned", never)
    budget = fc.run_budget(config)
    monkeypatch.undo()
    assert budget.tf >= fc.simulate(config).tf
