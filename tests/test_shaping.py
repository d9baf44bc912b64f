"""Input shaping (ZV, ZVD): the impulse trains, the shaped references, the tuned frequency and
what shaping does to the residual vibration."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.linalg import eigh

import flexarm_core as fc
from flexarm_core.model import build_model
from flexarm_core.reference import plan_reference
from flexarm_core.shaping import Shaper, held_poles, input_shaper

PAPER = fc.load_preset("paper")
MODEL = build_model(PAPER.arm)


def residual_vibration(shaper: Shaper, hz: float, zeta: float) -> float:
    """Singer and Seering's residual vibration of a train of impulses: the amplitude of a
    vibration (damped frequency hz, damping ratio zeta) after the last impulse, relative to
    one unit impulse."""
    wn = 2 * math.pi * hz / math.sqrt(1 - zeta**2)
    t_last = shaper.times[-1]
    terms = shaper.amplitudes * np.exp(-zeta * wn * (t_last - shaper.times))
    phase = 2 * math.pi * hz * shaper.times
    return float(abs(np.sum(terms * np.exp(1j * phase))))


@pytest.mark.parametrize("kind", ["zv", "zvd"])
@pytest.mark.parametrize("zeta", [0.0, 0.05, 0.3])
def test_impulses_sum_to_one_and_cancel_their_vibration(kind, zeta):
    shaper = Shaper(kind, 2.5, zeta)
    assert np.sum(shaper.amplitudes) == pytest.approx(1.0, rel=1e-14)
    assert np.all(shaper.amplitudes > 0)
    assert residual_vibration(shaper, 2.5, zeta) < 1e-12
    period = 1 / 2.5
    assert shaper.duration == pytest.approx(period / 2 if kind == "zv" else period)
    # Off the design frequency some vibration is left; ZVD tolerates the error better.
    assert residual_vibration(shaper, 2.5 * 1.2, zeta) > 1e-3


def test_zvd_is_flat_at_its_frequency_where_zv_is_not():
    """A frequency error e leaves a residual vibration of order e with ZV, e^2 with ZVD."""
    e = 1e-3
    zv, zvd = Shaper("zv", 2.0, 0.0), Shaper("zvd", 2.0, 0.0)
    assert residual_vibration(zv, 2.0 * (1 + e), 0.0) / e > 1.0
    assert residual_vibration(zvd, 2.0 * (1 + e), 0.0) / e < 1e-2


@pytest.mark.parametrize("kind", ["zv", "zvd"])
def test_the_shaped_profile_is_the_convolution(kind):
    """a_shaped(t) = sum_i A_i a(t - t_i), and its integrals likewise (the profile is at rest
    at 0 before it starts)."""
    shaper = Shaper(kind, 3.0, 0.1)
    maneuver = dataclasses.replace(PAPER.maneuver, reference="joint")
    shaped = plan_reference(MODEL, maneuver, shaper).profile
    unshaped = plan_reference(MODEL, maneuver).profile
    assert shaped.tf == pytest.approx(unshaped.tf + shaper.duration, rel=1e-12)
    t = np.linspace(0.0, shaped.tf + 0.3, 2001)
    expected = [sum(A * unshaped(t - t_i)[k] * (t - t_i >= 0)
                    for t_i, A in zip(shaper.times, shaper.amplitudes, strict=True))
                for k in range(3)]
    for got, want in zip(shaped(t), expected, strict=True):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


@pytest.mark.parametrize("reference", fc.config.REFERENCE_KINDS)
@pytest.mark.parametrize("kind", ["zv", "zvd"])
def test_every_reference_kind_is_shaped_and_still_ends_at_the_target(reference, kind):
    config = fc.replace_paths(PAPER, {"maneuver.reference": reference, "maneuver.shaper": kind,
                                      "controller.kind": "open-loop"})
    plain = fc.simulate(fc.replace_path(config, "maneuver.shaper", "none"))
    result = fc.simulate(config)
    m = result.metrics
    assert m.shaper_hz is not None and m.shaper_hz > 0 and plain.metrics.shaper_hz is None
    assert m.shaping_s == pytest.approx((0.5 if kind == "zv" else 1.0) / m.shaper_hz, rel=0.2)
    assert m.tf_s == pytest.approx(plain.metrics.tf_s + m.shaping_s, rel=1e-9)
    # (the paper kind's Eq. 6 loop lags its eta profile a little, and catches up after tf)
    np.testing.assert_allclose(np.degrees(result.theta_ref[-1]), PAPER.maneuver.target_deg,
                               atol=0.01)
    np.testing.assert_allclose(np.degrees(result.theta_ref_dot[-1]), 0.0, atol=0.01)


def test_open_loop_tuning_is_the_free_arms_lowest_vibration():
    """Without feedback the held arm is free: its poles are 0 (the rigid motions) and i times
    the natural frequencies of K q = omega^2 M q, found here by the symmetric generalised
    eigensolver."""
    gains = dataclasses.replace(PAPER.controller, kind="open-loop")
    maneuver = dataclasses.replace(PAPER.maneuver, shaper="zv")
    M = MODEL.M0 + math.cos(math.radians(maneuver.target_deg[1])) * MODEL.C
    omega2 = eigh(MODEL.K, M, eigvals_only=True)
    lowest = math.sqrt(min(w for w in omega2 if w > 1e-6 * omega2.max())) / (2 * math.pi)
    shaper = input_shaper(MODEL, maneuver, gains)
    assert shaper.hz == pytest.approx(lowest, rel=1e-8) and shaper.zeta < 1e-8
    # Freeing the two joints of the clamped arm (its modal coordinates alone) cannot lower
    # its lowest frequency below the clamped one (Cauchy interlacing, two constraints freed).
    clamped = eigh(MODEL.K[2:, 2:], M[2:, 2:], eigvals_only=True)
    assert shaper.hz >= math.sqrt(clamped[0]) / (2 * math.pi)


def test_the_closed_loop_poles_are_stable_and_tuning_follows_the_controller():
    gains = PAPER.controller
    poles = held_poles(MODEL, PAPER.maneuver, gains)
    assert np.all(poles.real < 0)  # the Liapunov controller is asymptotically stable (Sec. III)
    maneuver = dataclasses.replace(PAPER.maneuver, shaper="zvd")
    tracking = input_shaper(MODEL, maneuver, gains)
    free = input_shaper(MODEL, maneuver, dataclasses.replace(gains, kind="open-loop"))
    assert tracking.hz != pytest.approx(free.hz, rel=1e-3) and tracking.zeta > 0
    given = input_shaper(MODEL, dataclasses.replace(maneuver, shaper_hz=4.0), gains)
    assert (given.hz, given.zeta) == (4.0, 0.0)
    assert input_shaper(MODEL, PAPER.maneuver, gains) is None


@pytest.mark.parametrize("kind", ["zv", "zvd"])
def test_shaping_cuts_the_residual_vibration_of_an_open_loop_bang_bang_move(kind):
    """Bang-bang (delta = 0) without feedback leaves the arm vibrating; a shaper tuned to that
    vibration leaves far less."""
    config = fc.replace_paths(PAPER, {"maneuver.delta": 0.0, "controller.kind": "open-loop",
                                      "maneuver.reference": "joint"})
    plain = fc.simulate(config).metrics.residual_tip_deflection_m
    shaped = fc.simulate(fc.replace_path(config, "maneuver.shaper", kind)
                         ).metrics.residual_tip_deflection_m
    assert max(shaped) < 0.3 * max(plain)


def test_a_shaper_too_slow_for_a_run_is_refused_naming_its_frequency():
    config = fc.replace_paths(PAPER, {"maneuver.shaper": "zvd", "maneuver.shaper_hz": 0.005})
    with pytest.raises(fc.ConfigError, match=r"maneuver\.shaper_hz"):
        fc.simulate(config)
    with pytest.raises(fc.ConfigError, match=r"maneuver\.shaper_hz"):
        fc.run_budget(config)
