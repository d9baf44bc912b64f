"""Properties over the whole configuration space, checked with hypothesis.

1. The configuration boundary: any value of any type given to any field, by its path
   (replace_path) or as a nested table (config_from_dict), makes a valid configuration or is
   refused by a ConfigError naming that field; never another exception.
2. simulate over the full allowed ranges: every configuration inside them runs, or fails with
   one of simulate's three documented errors (ConfigError, UnreachableTargetError,
   SimulationError), within a generous deadline and a bound on the memory it allocates.

The examples are derandomized, so every run tests the same ones; the @example rows pin
configurations that once failed. HYPOTHESIS_PROFILE=long explores many more random ones.
"""

from __future__ import annotations

import math
import os
import tracemalloc
from collections.abc import Callable
from datetime import timedelta
from typing import Any

import numpy as np
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st

import flexarm_core as fc
from flexarm_core.config import (
    CONTROLLER_KINDS,
    MIN_BEAM_LENGTH,
    REFERENCE_KINDS,
    SHAPER_KINDS,
    field_metadata,
    iter_fields,
)

PAPER = fc.load_preset("paper")
FIELDS = [path for path, _, _ in iter_fields(PAPER)]
PAIRS = [path for path in FIELDS if field_metadata(path).get("pair")
         or "int_range" in field_metadata(path)]
NUMERIC = [path for path in FIELDS if "range" in field_metadata(path)]
# Every name a ConfigError about a configuration may give: a field or an element of a pair.
FIELD_NAMES = {*FIELDS, *(f"{path}[{i}]" for path in PAIRS for i in (0, 1))}

# A run at the budget's limits allocates about 300 MB (a long run at 10 kHz with six modes a
# link, or 750,000 steps of a one-mode arm); this bound leaves room for numpy's temporaries.
MAX_ALLOCATED_BYTES = 500_000_000
# Budgeted runs take a few seconds; the deadline is generous for a busy machine.
DEADLINE = timedelta(seconds=30)

PROFILES = {
    "default": {"max_examples": 50, "derandomize": True},
    "long": {"max_examples": 2000, "derandomize": False},
}
PROFILE = PROFILES[os.environ.get("HYPOTHESIS_PROFILE", "default")]
BOUNDARY_SETTINGS = settings(max_examples=6 * PROFILE["max_examples"],
                             derandomize=PROFILE["derandomize"], database=None, deadline=None)
SIMULATE_SETTINGS = settings(max_examples=PROFILE["max_examples"],
                             derandomize=PROFILE["derandomize"], database=None,
                             deadline=DEADLINE, suppress_health_check=[HealthCheck.too_slow])


# 1. The configuration boundary ----------------------------------------------------------------

HUGE_INTEGERS = st.integers(min_value=10**399, max_value=10**400) | st.integers(
    min_value=-(10**400), max_value=-(10**399))
SCALARS = st.one_of(
    st.floats(),  # NaN, infinities, subnormals and huge values included
    st.integers(), HUGE_INTEGERS, st.booleans(), st.none(), st.text(max_size=20),
    st.sampled_from([*REFERENCE_KINDS, *CONTROLLER_KINDS, *SHAPER_KINDS, 0.0, 1.0, 2, 5e-324,
                     -1e-300]))
ANY_VALUE = st.recursive(
    SCALARS,
    lambda inner: st.lists(inner, max_size=3) | st.tuples(inner, inner)
    | st.dictionaries(st.text(max_size=8) | st.sampled_from(FIELDS), inner, max_size=3),
    max_leaves=8)


def refused_names(path: str) -> set[str]:
    """The names a refusal of a value at `path` (a field or an element of one) may give: the
    path, the field, an element of it, and for a link's length or hub radius the hub radius
    (the flexible-span rule names it)."""
    field = path.partition("[")[0]
    names = {path, field, f"{field}[0]", f"{field}[1]"}
    if field.endswith((".length", ".hub_radius")):
        names.add(field.rsplit(".", 1)[0] + ".hub_radius")
    return names


def nested(path: str, value: Any) -> dict[str, Any]:
    """{"a": {"b": value}} for the path "a.b": the TOML-table form of one value."""
    *tables, name = path.split(".")
    data: dict[str, Any] = {name: value}
    for table in reversed(tables):
        data = {table: data}
    return data


def check_boundary(path: str, value: Any, configure: Any) -> None:
    try:
        config = configure()
    except fc.ConfigError as error:
        assert error.field in refused_names(path) or error.field.startswith(f"{path}."), (
            f"{path} = {value!r} refused by {error.field!r}: {error}")
        assert error.message
        return
    assert isinstance(config, fc.Config)
    fc.replace_paths(config, {})  # still valid as a whole


@BOUNDARY_SETTINGS
@given(path=st.sampled_from(FIELDS), value=ANY_VALUE, index=st.sampled_from(["", "[0]", "[1]",
                                                                              "[2]"]))
@example(path="maneuver.target_deg", value=[10**5000, 1, 2], index="")  # repr() refuses it
@example(path="controller.kind", value=[10**5000], index="")
@example(path="arm.n_modes", value=(10**5000, 1), index="")
def test_any_value_at_any_path_is_a_config_or_a_config_error_naming_it(
        path: str, value: Any, index: str) -> None:
    target = path + index if path in PAIRS else path
    check_boundary(target, value, lambda: fc.replace_path(PAPER, target, value))
    if not index:
        check_boundary(path, value, lambda: fc.config_from_dict(nested(path, value)))


@BOUNDARY_SETTINGS
@given(path=st.sampled_from(FIELDS), value=ANY_VALUE)
def test_an_accepted_value_is_stored_as_given(path: str, value: Any) -> None:
    try:
        config = fc.replace_path(PAPER, path, value)
    except fc.ConfigError:
        return
    assert fc.get_path(config, path) == (tuple(value) if isinstance(value, list) else value)


# 2. simulate over the full allowed ranges -----------------------------------------------------

SMALLEST = 5e-324  # the smallest positive double


def clipped(low: float, high: float) -> Callable[[float], float]:
    return lambda x: min(max(x, low), high)


def full_range(path: str) -> st.SearchStrategy[float]:
    """Any value of a numeric field's allowed range: its ends, uniform, and log-uniform over
    every decade from the smallest double to the top (of either sign if the range has both)."""
    lo, hi, lo_open, hi_open = field_metadata(path)["range"]
    low = math.nextafter(lo, math.inf) if lo_open else lo
    high = math.nextafter(hi, -math.inf) if hi_open else hi
    decades = st.floats(math.log10(SMALLEST), math.log10(high)).map(lambda e: 10.0**e)
    if low < 0:
        decades = st.tuples(decades, st.booleans()).map(lambda d: -d[0] if d[1] else d[0])
    return st.one_of(st.sampled_from([low, high]), st.floats(low, high),
                     decades.map(clipped(low, high)))


def near_paper(path: str, value: float) -> st.SearchStrategy[float]:
    """A value within a factor of ten of the paper preset's (or uniform if that is not
    positive), inside the allowed range."""
    lo, hi, lo_open, hi_open = field_metadata(path)["range"]
    low = math.nextafter(lo, math.inf) if lo_open else lo
    high = math.nextafter(hi, -math.inf) if hi_open else hi
    if value <= 0 or low < 0:
        return st.floats(low, high)
    return st.floats(-1.0, 1.0).map(lambda e: clipped(low, high)(value * 10.0**e))


# The real arm's switches (docs/model.md, "The real arm"): each is off (the paper's ideal
# model) in two draws of three, so most runs still explore the rest of the space; on, it is
# drawn over its full range like any other field.
REAL_ARM = {"arm.damping_ratio", "arm.elbow_backlash_deg", "controller.torque_limit",
            "controller.sample_rate",
            "controller.sensor_noise.encoder_deg", "controller.sensor_noise.rate_deg_s",
            "controller.sensor_noise.root_moment_nm"}
INTEGERS = [path for path in FIELDS if "int" in field_metadata(path)]


@st.composite
def configurations(draw: st.DrawFn) -> dict[str, Any]:
    """Changes to the paper preset: a random set of numeric fields drawn over their full
    ranges, the others near the paper's values; the modes and every choice at random."""
    wild = draw(st.sets(st.sampled_from(NUMERIC)))
    changes: dict[str, Any] = {}
    for path in NUMERIC:
        value = fc.get_path(PAPER, path)
        if path in REAL_ARM:
            off = draw(st.sampled_from([True, True, False]))
            pair = field_metadata(path).get("pair")
            changes[path] = value if off else (
                tuple(draw(full_range(path)) for _ in value) if pair else draw(full_range(path)))
        elif field_metadata(path).get("pair"):
            changes[path] = tuple(draw(full_range(path) if path in wild
                                       else near_paper(path, v)) for v in value)
        else:
            changes[path] = draw(full_range(path) if path in wild else near_paper(path, value))
    for link in ("arm.link1", "arm.link2"):  # the hub radius within the length, ends included
        length = max(changes[f"{link}.length"], MIN_BEAM_LENGTH)
        share = draw(st.sampled_from([0.0, 1.0]) | st.floats(0.0, 1.0))
        changes[f"{link}.length"] = length
        changes[f"{link}.hub_radius"] = share * (length - MIN_BEAM_LENGTH)
    changes["arm.n_modes"] = draw(st.tuples(st.integers(1, 6), st.integers(1, 6)))
    for path in INTEGERS:  # controller.delay_samples, the noise's seed
        lo, hi = field_metadata(path)["int"]
        changes[path] = draw(st.sampled_from([lo, hi]) | st.integers(lo, hi))
    changes["maneuver.reference"] = draw(st.sampled_from(REFERENCE_KINDS))
    changes["maneuver.shaper"] = draw(st.sampled_from(SHAPER_KINDS))
    changes["controller.kind"] = draw(st.sampled_from(CONTROLLER_KINDS))
    return changes


def simulate_within_bounds(changes: dict[str, Any]) -> None:
    try:
        config = fc.replace_paths(PAPER, changes)
    except fc.ConfigError as error:  # values in range, but a span of exactly 1 cm rounds below
        assert error.field.endswith(".hub_radius"), error
        event("refused when made")
        return
    tracing = tracemalloc.is_tracing()  # e.g. python -X tracemalloc
    if tracing:
        tracemalloc.reset_peak()
    else:
        tracemalloc.start()
    try:
        result = fc.simulate(config)
    except fc.ConfigError as error:
        assert error.field in FIELD_NAMES and error.message, error
        event(f"ConfigError {error.field}")
    except (fc.UnreachableTargetError, fc.SimulationError) as error:
        assert str(error)
        event(type(error).__name__)
    else:
        assert np.all(np.isfinite(result.q)) and np.all(np.isfinite(result.torque))
        assert result.t[-1] >= result.tf
        event("ran")
    finally:
        allocated = tracemalloc.get_traced_memory()[1]  # the peak since the start or reset
        if not tracing:
            tracemalloc.stop()
    assert allocated < MAX_ALLOCATED_BYTES, f"{allocated / 1e6:.0f} MB allocated"


EVERY_LAW = [{"controller.kind": kind, "maneuver.reference": reference}
             for kind in CONTROLLER_KINDS for reference in REFERENCE_KINDS]


@SIMULATE_SETTINGS
@given(changes=configurations())
# Configurations that once raised something else or allocated too much:
@example(changes={"maneuver.delta": 1e-300})  # ZeroDivisionError: 1/delta^3 of Eq. 4
@example(changes={"maneuver.delta": 1e-300, "maneuver.reference": "joint"})
@example(changes={"maneuver.eta_ddot_max": (5e-324, 5e-324)})  # ValueError: tf infinite
@example(changes={"maneuver.eta_ddot_max": (1e-300, 1e-300),  # ValueError: NaN in brentq
                  "maneuver.reference": "joint"})
@example(changes={"maneuver.eta_ddot_max": (1e-300, 1e-300), "maneuver.reference": "joint",
                  "maneuver.delta": 0.0})
@example(changes={"arm.link1.EI": 5e-324, "arm.link2.EI": 5e-324,  # ZeroDivisionError: no
                  "arm.n_modes": (1, 1)})  # stiffness left, fastest frequency 0
@example(changes={  # LinAlgError: a 35 mg beam carrying a ten-tonne link
    "maneuver.eta_ddot_max": (1000.0, 1000.0), "arm.link1.hub_radius": 1e-30,
    "arm.link1.length": 0.035305720184243966, "arm.link1.rho": 0.001,
    "arm.link1.hub_inertia": 1e-30, "arm.link2.length": 9.999999999999998,
    "arm.link2.rho": 999.9999999999999, "arm.link2.hub_mass": 1e-100,
    "arm.link2.hub_inertia": 1e-200, "arm.link2.tip_mass": 1e-100, "arm.n_modes": (3, 3)})
@example(changes={"arm.n_modes": (6, 6), "simulation.settle": 18.7,  # 770 MB: M(q) of
                  "simulation.sample_rate": 10000.0})  # every sample at once
@example(changes={"maneuver.kv": 2000.0, "maneuver.kp": 1e6})  # NaN rest angles passed
# Subnormal arithmetic, five times slower (a 2 s run of a heavier arm took 14 s):
@example(changes={"controller.kind": "nontracking", "controller.g11": 5e-324,
                  "controller.g21": 5e-324, "arm.n_modes": (6, 6), "arm.link1.EI": 93.5,
                  "simulation.settle": 10.0})
# The real arm: a digital controller too slow for the gains, a tight limit, all at once.
@example(changes={"controller.sample_rate": 1000.0})
@example(changes={"controller.sample_rate": 5e-324})
@example(changes={"controller.sample_rate": 100000.0, "arm.n_modes": (6, 6)})
@example(changes={"controller.torque_limit": (5e-324, 1e-3), "arm.damping_ratio": (0.99, 0.5)})
@example(changes={"arm.elbow_backlash_deg": 10.0, "controller.kind": "nontracking",
                  "controller.torque_limit": (0.2, 0.05)})
@example(changes={"controller.torque_limit": (0.3, 0.05), "controller.sample_rate": 40000.0,
                  "controller.delay_samples": 0, "controller.sensor_noise.encoder_deg": 10.0,
                  "controller.sensor_noise.rate_deg_s": 1000.0,
                  "controller.sensor_noise.root_moment_nm": 10.0})
@example(changes={"controller.sensor_noise.rate_deg_s": 1000.0, "arm.n_modes": (6, 6),
                  "simulation.settle": 18.7, "simulation.sample_rate": 10000.0})
@example(changes=EVERY_LAW[0])
@example(changes=EVERY_LAW[1])
@example(changes=EVERY_LAW[2])
@example(changes=EVERY_LAW[3])
@example(changes=EVERY_LAW[4])
@example(changes=EVERY_LAW[5])
def test_simulate_raises_only_its_documented_errors(changes: dict[str, Any]) -> None:
    simulate_within_bounds(changes)
