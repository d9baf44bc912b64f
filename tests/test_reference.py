"""The Eq. 4 profile and the two reference kinds (Sec. II)."""

import dataclasses
from itertools import pairwise

import numpy as np
import pytest

import flexarm_core as fc
from flexarm_core.config import REFERENCE_KINDS
from flexarm_core.model import build_model, rigid_mass_matrix
from flexarm_core.reference import (
    REACH_TOLERANCE_RAD,
    PiecewisePolynomial,
    UnreachableTargetError,
    eta,
    integrate_reference,
    move_time,
    plan_reference,
    resting_angles,
    smoothed_bang_bang,
)
from flexarm_core.simulation import planned_reference

PAPER = fc.load_preset("paper")


@pytest.mark.parametrize(("delta", "tf"), [(0.0, 2.000000), (0.05, 2.050375), (0.1, 2.101499),
                                           (0.25, 2.259353), (0.5, 2.537155)])
def test_closed_form_move_time_matches_model_table(delta, tf):
    assert move_time(1.0, delta) == pytest.approx(tf, abs=1e-6)


@pytest.mark.parametrize("delta", [0.0, 0.05, 0.1, 0.25, 0.5])
def test_profile_covers_the_distance_with_unit_peak_and_ends_at_rest(delta):
    tf = move_time(1.0, delta)
    profile = smoothed_bang_bang(tf, delta)
    t = np.linspace(0, tf, 20001)
    x, v, a = profile(t)
    assert np.max(a) == pytest.approx(1.0, abs=1e-12)
    assert np.min(a) == pytest.approx(-1.0, abs=1e-12)
    assert x[-1] == pytest.approx(1.0, abs=1e-9)  # Delta eta / u_max = 1
    assert v[-1] == pytest.approx(0.0, abs=1e-12)
    assert np.all(v >= -1e-12)  # monotone move
    # Eq. 5: full peak between delta and t1 = tf/2 - delta, full negative peak from t2 to t3.
    flat = (t > delta + 1e-6) & (t < tf / 2 - delta - 1e-6)
    np.testing.assert_allclose(a[flat], 1.0)
    flat_neg = (t > tf / 2 + delta + 1e-6) & (t < tf - delta - 1e-6)
    np.testing.assert_allclose(a[flat_neg], -1.0)
    if delta > 0:  # smoothed: continuous, with slope at most 3/(2 delta)
        assert np.max(np.abs(np.diff(a))) <= 1.5 / delta * (t[1] - t[0]) * 1.001
    after = profile(np.array([tf + 0.5]))
    assert after[0][0] == pytest.approx(1.0) and after[1][0] == 0 and after[2][0] == 0


def test_slower_axis_sets_tf_and_the_other_peak_is_reduced():
    model = build_model(PAPER.arm)
    plan = plan_reference(model, PAPER.maneuver)
    u_max = np.array(PAPER.maneuver.eta_ddot_max)
    d_eta = eta(model, np.radians(PAPER.maneuver.target_deg)) - eta(model, plan.theta0)
    tfs = [move_time(abs(d) / u, PAPER.maneuver.delta) for d, u in zip(d_eta, u_max,
                                                                         strict=True)]
    assert plan.tf == pytest.approx(max(tfs))
    slow = int(np.argmax(tfs))
    assert abs(plan.peaks[slow]) == pytest.approx(u_max[slow])
    assert abs(plan.peaks[1 - slow]) < u_max[1 - slow]
    # The paper reduces the shoulder's peak (Sec. V).
    assert slow == 1


def test_paper_reference_reaches_target_and_tracks_eta():
    model = build_model(PAPER.arm)
    plan = plan_reference(model, PAPER.maneuver)
    h = 5e-4
    steps, _ = integrate_reference(model, plan, h, int((plan.tf + 2.0) / h))
    target = np.radians(PAPER.maneuver.target_deg)
    rest = resting_angles(model, plan, steps.t[-1], steps.theta[-1], steps.theta_dot[-1])
    assert np.max(np.abs(rest - target)) < 1e-6  # converges to the target itself
    assert np.max(np.abs(steps.theta[-1] - target)) < REACH_TOLERANCE_RAD
    # Eq. 6 makes M(theta) theta follow eta(t): the error stays small through the move.
    x, _, _ = plan.profile(steps.t)
    eta_t = plan.eta0 + x[:, None] * plan.peaks
    err = eta_t - np.einsum("tij,tj->ti", rigid_mass_matrix(model, steps.theta[:, 1]),
                            steps.theta)
    assert np.max(np.abs(err)) < 0.01 * np.max(np.abs(plan.peaks * x[-1]))
    # u_ref = M theta'' + N: the torque the rigid arm needs, biased by N (Sec. V).
    assert np.max(np.abs(steps.torque[:, 1])) > PAPER.maneuver.eta_ddot_max[1]


def test_reference_that_ends_at_the_wrong_angles_is_refused():
    maneuver = dataclasses.replace(PAPER.maneuver, target_deg=(90.0, 90.0))
    config = dataclasses.replace(PAPER, maneuver=maneuver)
    with pytest.raises(UnreachableTargetError) as info:
        fc.simulate(config)
    message = str(info.value)
    assert "[90.00, 90.00]" in message and 'reference = "joint"' in message
    assert info.value.target_deg == pytest.approx((90.0, 90.0))
    # The angles it names do give the same eta as the target: the map is not one-to-one.
    reached = np.radians(info.value.reached_deg)
    assert "rest at [" + ", ".join(f"{v:.2f}" for v in info.value.reached_deg) + "]" in message
    model = build_model(PAPER.arm)
    np.testing.assert_allclose(eta(model, reached), eta(model, np.radians([90.0, 90.0])),
                               atol=1e-4)
    assert np.max(np.abs(np.degrees(reached) - 90.0)) > 10


@pytest.mark.parametrize("target", [(45.0, 30.0), (90.0, 90.0), (-60.0, 120.0)])
def test_joint_reference_reaches_target_within_torque_peaks(target):
    maneuver = dataclasses.replace(PAPER.maneuver, target_deg=target, reference="joint")
    model = build_model(PAPER.arm)
    plan = plan_reference(model, maneuver)
    steps, _ = integrate_reference(model, plan, 5e-4, int((plan.tf + 0.5) / 5e-4))
    np.testing.assert_allclose(steps.theta[-1], np.radians(target), atol=1e-12)
    ratio = np.max(np.abs(steps.torque), axis=0) / maneuver.eta_ddot_max
    assert np.max(ratio) == pytest.approx(1.0, abs=2e-3)  # one actuator at its peak
    assert np.all(ratio <= 1.0 + 2e-3)


def test_move_too_short_for_its_smoothing_stretches_tf_to_four_delta():
    maneuver = dataclasses.replace(PAPER.maneuver, target_deg=(2.0, 1.0), delta=0.5)
    model = build_model(PAPER.arm)
    plan = plan_reference(model, maneuver)
    assert plan.tf == pytest.approx(4 * 0.5)
    assert any("4 delta" in w for w in plan.warnings)
    assert np.all(np.abs(plan.peaks) < maneuver.eta_ddot_max)
    result = fc.simulate(dataclasses.replace(PAPER, maneuver=maneuver))
    assert any("4 delta" in w for w in result.metrics.warnings)
    np.testing.assert_allclose(result.theta_ref[-1], np.radians([2.0, 1.0]), atol=1e-5)


@pytest.mark.parametrize("reference", ["paper", "joint"])
def test_a_smoothing_time_far_below_any_step_is_planned_as_plain_bang_bang(reference):
    """1/delta^3 of Eq. 4 overflows for the tiniest delta; below MIN_SMOOTHING_S the profile
    is the delta = 0 one, and a warning says so."""
    from flexarm_core.reference import MIN_SMOOTHING_S

    model = build_model(PAPER.arm)
    plans = [plan_reference(model, dataclasses.replace(PAPER.maneuver, delta=delta,
                                                       reference=reference))
             for delta in (1e-300, 0.5 * MIN_SMOOTHING_S, 0.0)]
    for plan in plans[:2]:
        assert plan.tf == plans[2].tf
        np.testing.assert_array_equal(plan.peaks, plans[2].peaks)
        assert any("plain bang-bang" in w for w in plan.warnings)
    smoothed = plan_reference(model, dataclasses.replace(PAPER.maneuver, delta=MIN_SMOOTHING_S,
                                                         reference=reference))
    assert smoothed.tf == pytest.approx(plans[2].tf, rel=1e-6) and not smoothed.warnings


@pytest.mark.parametrize(("reference", "delta", "shown"), [
    ("paper", 0.1, "tf would be unbounded"), ("joint", 0.1, "tf would be more than 120 s"),
    ("joint", 0.0, "tf would be unbounded")])
def test_a_maneuver_longer_than_a_run_is_refused_before_it_is_planned(reference, delta, shown):
    maneuver = dataclasses.replace(PAPER.maneuver, eta_ddot_max=(5e-324, 5e-324), delta=delta,
                                   reference=reference)
    with pytest.raises(fc.ConfigError) as info:
        plan_reference(build_model(PAPER.arm), maneuver)
    assert info.value.field == "maneuver.eta_ddot_max" and shown in str(info.value)


def test_the_joint_reference_without_smoothing_has_its_torques_peak_at_the_limits():
    """delta = 0: the profile keeps its shape as tf scales and the torques scale as 1/tf^2, so
    tf is closed form and one actuator reaches its peak exactly."""
    maneuver = dataclasses.replace(PAPER.maneuver, delta=0.0, reference="joint")
    model = build_model(PAPER.arm)
    plan = plan_reference(model, maneuver)
    steps, _ = integrate_reference(model, plan, plan.tf / 800, 800)
    ratio = np.max(np.abs(steps.torque), axis=0) / maneuver.eta_ddot_max
    assert np.max(ratio) == pytest.approx(1.0, rel=1e-9)


def test_a_fast_eq6_reference_is_followed_to_rest_at_a_step_it_converges_at():
    """kv = 2000 1/s: at the coarse rest-check step (2 ms) the stage iteration diverged and
    its NaN angles passed for the target; the step now follows the fastest pole."""
    maneuver = dataclasses.replace(PAPER.maneuver, kv=2000.0)
    model = build_model(PAPER.arm)
    plan = plan_reference(model, maneuver)
    steps, _ = integrate_reference(model, plan, 5e-4, int(plan.tf / 5e-4))
    rest = resting_angles(model, plan, steps.t[-1], steps.theta[-1], steps.theta_dot[-1])
    np.testing.assert_allclose(rest, plan.theta_target, atol=REACH_TOLERANCE_RAD)


def test_piecewise_polynomials_and_their_integrals_match_scipys_ppoly():
    from scipy.interpolate import PPoly

    rng = np.random.default_rng(7)
    c, x = rng.normal(size=(4, 6)), np.sort(rng.uniform(0.0, 3.0, 7))
    ours, scipys = PiecewisePolynomial(c, x), PPoly(c, x)
    t = np.concatenate([np.linspace(-0.5, 3.5, 2001), x])  # the breakpoints themselves too
    for _ in range(3):  # the polynomial, its integral and the integral of that
        np.testing.assert_allclose(ours(t), scipys(t), rtol=0, atol=1e-12)
        ours, scipys = ours.antiderivative(), scipys.antiderivative()


def eq6_by_dop853(model, plan, times: np.ndarray) -> np.ndarray:
    """[theta, theta', theta''] of the Eq. 6 rigid arm at `times` (increasing), by scipy's
    DOP853 at rtol 1e-13 from one profile breakpoint to the next, written out from the
    equation independently of the compiled kernel."""
    from scipy.integrate import solve_ivp

    profile = plan.profile
    breaks = profile.accel.x

    def rate(t: float, y: np.ndarray, piece: int) -> np.ndarray:
        theta, theta_dot = y[:2], y[2:]
        if piece < len(breaks) - 1:  # the piece's own polynomials, at their ends too
            s = t - breaks[piece]
            x, v, a = (np.polyval(pp.c[:, piece], s) for pp in (profile.position,
                                                                profile.rate, profile.accel))
        else:  # after tf
            x, v, a = float(profile.position(profile.tf)), 0.0, 0.0
        M = rigid_mass_matrix(model, theta[1])
        # Eq. 6 with its N terms cancelled: M theta'' = eta'' + Kp (eta - M theta) + Kv (...)
        rhs = (plan.peaks * a + plan.kp * (plan.eta0 + plan.peaks * x - M @ theta)
               + plan.kv * (plan.peaks * v - M @ theta_dot))
        return np.concatenate([theta_dot, np.linalg.solve(M, rhs)])

    ends = np.concatenate([[0.0], breaks[(breaks > 0) & (breaks < times[-1])], [times[-1]]])
    out, y = np.zeros((len(times), 6)), np.concatenate([plan.theta0, [0.0, 0.0]])
    for piece, (a, b) in enumerate(pairwise(ends)):
        sol = solve_ivp(rate, (a, b), y, method="DOP853", rtol=1e-13, atol=1e-15,
                        dense_output=True, args=(piece,))
        inside = (times >= a) & ((times < b) | (b == ends[-1]))
        states = sol.sol(times[inside]).T
        out[inside, :4] = states
        out[inside, 4:] = [rate(t, s, piece)[2:] for t, s in zip(times[inside], states,
                                                                  strict=True)]
        y = sol.y[:, -1]
    return out


@pytest.mark.parametrize("delta", [0.1, 0.0])
def test_the_eq6_reference_at_the_arms_steps_and_stages_agrees_with_dop853(delta):
    """The reference is integrated on its own steps and interpolated to the arm's: at the
    arm's step and Gauss stage times it agrees with a tight DOP853 solution, with smoothing
    and without (where the acceleration jumps at the switch)."""
    model = build_model(PAPER.arm)
    plan = plan_reference(model, dataclasses.replace(PAPER.maneuver, delta=delta))
    h = 5e-4
    steps, stages = integrate_reference(model, plan, h, int((plan.tf + 0.5) / h))
    for reference in (steps, stages):
        times = reference.t.ravel()
        want = eq6_by_dop853(model, plan, times).reshape(*reference.t.shape, 6)
        np.testing.assert_allclose(reference.theta, want[..., :2], rtol=0, atol=1e-11)
        np.testing.assert_allclose(reference.theta_dot, want[..., 2:4], rtol=0, atol=1e-9)
        np.testing.assert_allclose(reference.theta_ddot, want[..., 4:], rtol=0, atol=1e-7)


@pytest.mark.parametrize("kind", REFERENCE_KINDS)
def test_the_reference_kept_at_every_kth_step_is_the_same_reference(kind):
    """A run keeps the reference's steps only where it samples them: the values kept are those
    of every step, and the stages the arm integrator uses are all there."""
    model = build_model(PAPER.arm)
    plan = planned_reference(model, dataclasses.replace(PAPER.maneuver, reference=kind), None)
    h, n_steps = 5e-4, 3 * 700
    all_steps, all_stages = integrate_reference(model, plan, h, n_steps)
    steps, stages = integrate_reference(model, plan, h, n_steps, every=3)
    assert steps.t.shape == (n_steps // 3 + 1,) and steps.t[-1] == pytest.approx(n_steps * h)
    for field in dataclasses.fields(steps):
        np.testing.assert_array_equal(getattr(steps, field.name),
                                      getattr(all_steps, field.name)[::3])
        np.testing.assert_array_equal(getattr(stages, field.name),
                                      getattr(all_stages, field.name))
    with pytest.raises(ValueError, match="must divide"):
        integrate_reference(model, plan, h, n_steps, every=11)
