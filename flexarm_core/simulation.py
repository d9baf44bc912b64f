"""Simulate a configured maneuver: reference, controller and flexible arm, end to end."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

from .config import (
    MAX_DURATION_S,
    MAX_ESTIMATED_S,
    MAX_SAMPLES,
    MAX_STEP_COORDINATES,
    REFERENCE_KINDS,
    ArmParams,
    Config,
    ConfigError,
    ControllerGains,
    Maneuver,
)
from .controller import (
    control_input,
    control_law,
    feedback_matrices,
    followed_reference,
    liapunov,
    noise_torque,
)
from .integrator import GAUSS_C, arm_trajectory
from .minimum_time import continuation_steps, minimum_time_plan
from .model import ArmModel, build_model, mass_matrix, tip_deflections
from .reference import (
    Reference,
    ReferencePlan,
    UnreachableTargetError,
    check_reaches_target,
    integrate_reference,
    longest_tf,
    plan_reference,
    resting_angles,
    shaped_plan,
)
from .result import SimResult
from .shaping import Shaper, input_shaper

# Integrator step: at most MAX_STEP, and omega_max h <= STEP_PHASE for the arm's fastest free
# vibration, but never below MIN_STEP (modes faster than STEP_PHASE / MIN_STEP, i.e. very
# stiff links, stay stable and undamped; only their phase drifts). The free-vibration energy
# of the modes, which Gauss-Legendre keeps, is what sets MAX_STEP: `make bench` prints the
# energy drift and the accuracy against a tight reference solution at this step.
MAX_STEP = 5e-4  # [s]
MIN_STEP = 5e-5  # [s]
STEP_PHASE = 1.0


# What a run costs: the CPU time of a run of a new configuration (nothing kept from a run
# before) on one core of a 2-core AMD EPYC with the compiled integrator (plain Python takes
# hundreds of times longer), calibrated there with bench/bench_budget.py, which `make bench`
# runs to print every estimate against the time measured (each within 3x; the costliest
# runs took up to 1.7 times their estimate). A run's time is RUN_SETUP_S, planning, and its
# step-coordinates (integrator steps x coordinates) at STEP_COORDINATE_S, plus what the real
# arm's switches add to each:
RUN_SETUP_S = 0.006  # [s] the arm's model, the reference's plan, the result's series (a new
# configuration's paper-preset run took 2-3 ms more than a repeated one; with 10 ms two short
# torque-limit runs were estimated at 3.0-3.1x their time)
MINIMUM_TIME_PLANNING_S = 0.027  # [s] a new minimum-time reference's planning at delta = 0
# (0.014-0.051 s over the presets' arms and targets all round) ...
MINIMUM_TIME_STEP_S = 0.015  # [s] ... and more per smoothing step of its continuation
# (minimum_time.continuation_steps: 0.05-0.19 s at delta = 0.5 s, about 5 steps)
STEP_COORDINATE_S = 0.28e-6  # [s] of the paper's continuous linear loop
DIGITAL_STEP_COORDINATE_S = 0.3e-6  # [s] of a digital controller's loop, whatever its
# switches (its limits, dead zone and noise act on the torques held over a period: 0.14-0.31
# µs measured, the plain loop over a long settle the cheapest)
# Under continuous control, more:
NOISE_STEP_COORDINATE_S = 0.45e-6  # [s] with sensor noise: a new draw every step, so the
# predictor misses and simplified Newton takes 3-4 iterations a step instead of 1-2
KINK_STEP_COORDINATE_S = 0.1e-6  # [s] with torque limits or backlash: the kinks of a clip and
# a dead zone in the right-hand side, which a few steps cross with substeps
KINKED_NOISE_S = 4.9e-6  # [s] with both, times sqrt(N) and the sum over the joints of
# weight x share. A joint's rate feedback is a fast pole lambda (its gain over the small
# effective inertia) that settles within a step when h lambda >> 1: a noise draw then sends
# the torque across a kink within the step, where simplified Newton with the Jacobian of the
# step's start fails; the step is tried again with the full Jacobian, then as 2, 4, 8, ...
# substeps (integrator.py), each with a new 2N x 2N Newton matrix. The share of the steps
# that do, x^2 / (x^2 + KINK_SHARE_X^2) with x = h lambda, and the joint's weight, its kinks'
# added: 1 for a torque limit on a noisy torque, DEAD_ZONE_WEIGHT for the elbow's dead zone
# (at its costliest widths, 3-10 degrees), which is crossed also when only the shoulder's
# torque is noisy (root-moment noise shakes the arm), at SHAKEN_WEIGHT of that.
KINK_SHARE_X = 3.75
DEAD_ZONE_WEIGHT = 0.7
SHAKEN_WEIGHT = 0.5


class SimulationError(RuntimeError):
    """The integrator could not continue (e.g. the arm left the model's range)."""


@dataclass(frozen=True)
class RunBudget:
    """What a run will cost, known before it starts (see the limits in config.py)."""

    config: Config = field(repr=False)  # the configuration of the run costed
    tf: float  # the reference maneuver's duration (its upper bound, see run_budget) [s]
    duration: float  # simulated time tf + settle [s]
    step: float  # integrator step h [s]
    n_steps: int  # integrator steps
    stride: int  # integrator steps per output sample
    n_coords: int  # generalized coordinates: 2 joint angles + the modes of both links
    sample_steps: int = 0  # integrator steps per control sample (0: continuous control)
    step_coordinate_s: float = STEP_COORDINATE_S  # a step-coordinate's time, estimated [s]
    kinked_noise_s: float = 0.0  # the part of it due to noisy torques through kinks [s]
    planning_s: float = 0.0  # planning the reference, estimated (minimum-time) [s]

    @property
    def estimated_s(self) -> float:
        """The run's time on one core of the reference machine, estimated (see
        STEP_COORDINATE_S): what the pool's heavy runs and MAX_ESTIMATED_S go by."""
        return RUN_SETUP_S + self.planning_s + self.step_coordinates * self.step_coordinate_s

    @property
    def control_rate(self) -> float:
        """The digital controller's achieved sampling rate [Hz] (0: continuous): the
        configured rate rounded to a whole number of integrator steps per period."""
        return 1.0 / (self.sample_steps * self.step) if self.sample_steps else 0.0

    @property
    def n_control_samples(self) -> int:
        """Control samples (sensor readings and torque updates): at most one a step."""
        return -(-self.n_steps // self.sample_steps) if self.sample_steps else 0

    @property
    def step_coordinates(self) -> int:
        """Integrator steps x coordinates: what the run's time and memory grow with."""
        return self.n_steps * self.n_coords

    @property
    def n_samples(self) -> int:
        """Output samples (after the one at t = 0)."""
        return self.n_steps // self.stride


def planned_reference(model: ArmModel, maneuver: Maneuver,
                      shaper: Shaper | None = None) -> ReferencePlan:
    """The plan of the maneuver's reference, of any kind, shaped by `shaper`: see
    reference.plan_reference (raises the same) and minimum_time.minimum_time_plan (raises
    MinimumTimeError if no such maneuver is found)."""
    if maneuver.reference == "minimum-time":
        return shaped_plan(minimum_time_plan(model, maneuver), shaper)
    return plan_reference(model, maneuver, shaper)


def run_budget(config: Config, model: ArmModel | None = None,
               plan: ReferencePlan | None = None) -> RunBudget:
    """The cost of simulating `config` (milliseconds to compute: the modes and the reference's
    tf, nothing integrated; without its plan, a minimum-time reference is costed at the upper
    bound on its tf, reference.longest_tf), its time estimated. Raises ConfigError, naming
    the fields that drive it, if the run would exceed MAX_DURATION_S, MAX_SAMPLES,
    MAX_STEP_COORDINATES or MAX_ESTIMATED_S."""
    model = model or arm_model(config.arm)
    tf = plan.tf if plan is not None else longest_tf(
        model, config.maneuver, input_shaper(model, config.maneuver, config.controller))
    settle, rate = config.simulation.settle, config.simulation.sample_rate
    duration = tf + settle  # plan_reference refuses a tf over MAX_DURATION_S itself
    if duration > MAX_DURATION_S:
        raise ConfigError("simulation.settle", (
            f"tf + settle would be {duration:,.1f} s (tf = {tf:.3f} s), and a run "
            f"simulates at most {MAX_DURATION_S:g} s: lower simulation.settle to "
            f"{MAX_DURATION_S - tf:.3g} s or less"))
    if duration * rate > MAX_SAMPLES:
        raise ConfigError("simulation.sample_rate", (
            f"the run would have {duration * rate:,.0f} output samples ({duration:.3g} s at "
            f"{rate:g} Hz), and a run has at most {MAX_SAMPLES:,}: lower "
            f"simulation.sample_rate to {MAX_SAMPLES / duration:.4g} Hz or less, or shorten "
            "the run (simulation.settle)"))
    control_rate = config.controller.sample_rate
    h, n_steps, stride = time_grid(model, duration, rate, control_rate)
    step_s, kinked_s = step_coordinate_seconds(config, model, h)
    planning_s = 0.0
    if config.maneuver.reference == "minimum-time":
        planning_s = MINIMUM_TIME_PLANNING_S + MINIMUM_TIME_STEP_S * continuation_steps(
            model, config.maneuver)
    budget = RunBudget(config, tf, duration, h, n_steps, stride, model.n_coords,
                       sample_steps(h, control_rate), step_s, kinked_s, planning_s)
    if budget.step_coordinates > MAX_STEP_COORDINATES and control_rate and (
            time_grid(model, duration, rate)[1] * model.n_coords <= MAX_STEP_COORDINATES):
        raise ConfigError("controller.sample_rate", (
            f"a digital controller at {control_rate:g} Hz needs {n_steps:,} integrator steps "
            f"of {h * 1e6:.3g} µs (a whole number per control period) for {model.n_coords} "
            f"coordinates, and a run takes at most {MAX_STEP_COORDINATES:,} step-coordinates: "
            "a rate that is a multiple or a divisor of simulation.sample_rate, a slower one, "
            "or a shorter run (simulation.settle)"))
    if budget.step_coordinates > MAX_STEP_COORDINATES:
        raise ConfigError("arm.n_modes", (
            f"the run would take {n_steps:,} integrator steps of {h * 1e6:.3g} µs for "
            f"{model.n_coords} coordinates ({budget.step_coordinates:,} step-coordinates), and "
            f"a run takes at most {MAX_STEP_COORDINATES:,}: use fewer modes (arm.n_modes), "
            "less stiff or heavier links (arm.link1/link2 EI and rho: the fastest mode, "
            f"{model.max_frequency / (2 * math.pi):,.0f} Hz, sets the step), or a shorter "
            "run (simulation.settle)"))
    if budget.estimated_s > MAX_ESTIMATED_S:
        raise _too_slow(budget)
    return budget


def step_coordinate_seconds(config: Config, model: ArmModel, h: float) -> tuple[float, float]:
    """A step-coordinate's time at step h [s], estimated (STEP_COORDINATE_S and the constants
    after it), and the part of it due to noisy torques through kinks (KINKED_NOISE_S)."""
    gains = config.controller
    if gains.sample_rate > 0:
        return DIGITAL_STEP_COORDINATE_S, 0.0
    noisy = (noise_torque(gains, np.diag(sensor_noise_std(config))) != 0).any(
        axis=0)  # [shoulder, elbow]: is its commanded torque noisy?
    limits_and_dead_zones = torque_limits_and_dead_zones(config)
    limits, dead_zones = limits_and_dead_zones[:2], limits_and_dead_zones[2:]
    kinked = (limits > 0) | (dead_zones > 0)
    any_noisy, any_kinked = bool(noisy.any()), bool(kinked.any())
    seconds = (STEP_COORDINATE_S + NOISE_STEP_COORDINATE_S * any_noisy
               + KINK_STEP_COORDINATE_S * any_kinked)
    if not (any_noisy and any_kinked):
        return seconds, 0.0
    weight = ((limits > 0) & noisy) + DEAD_ZONE_WEIGHT * (dead_zones > 0) * np.where(
        noisy, 1.0, SHAKEN_WEIGHT)
    _, Gv = feedback_matrices(model, gains)
    poles = np.diag(Gv @ np.linalg.solve(mass_matrix(model, np.zeros(model.n_coords)),
                                         model.input_matrix))  # [1/s] at rest, elbow straight
    x = np.minimum(h * poles, 1e3)  # (a share of 1 from there on; the square stays finite)
    share = x**2 / (x**2 + KINK_SHARE_X**2)
    kinked_s = KINKED_NOISE_S * math.sqrt(model.n_coords) * float(np.sum(weight * share))
    return seconds + kinked_s, kinked_s


def _too_slow(budget: RunBudget) -> ConfigError:
    """The ConfigError of a run whose estimated time is over MAX_ESTIMATED_S. Only sensor
    noise through torque limits or backlash makes one (MAX_STEP_COORDINATES keeps any other
    run within half of it: tests/test_budget.py), so it names the noise field set."""
    noise = budget.config.controller.sensor_noise
    field = next(f"controller.sensor_noise.{name}" for name in
                 ("rate_deg_s", "encoder_deg", "root_moment_nm") if getattr(noise, name))
    n = budget.step_coordinates
    without = budget.estimated_s - budget.kinked_noise_s * n
    return ConfigError(field, (
        f"the run would take about {budget.estimated_s:,.0f} s on one core (estimated: "
        f"{n:,} step-coordinates at {budget.step_coordinate_s * 1e6:.3g} µs, as sensor noise "
        "meets torque limits or backlash under continuous control), and a run may take at "
        f"most {MAX_ESTIMATED_S:g} s: without the noise (controller.sensor_noise) or without "
        "the limits and backlash (controller.torque_limit, arm.elbow_backlash_deg) it would "
        f"take about {without:.2g} s; a digital controller (controller.sample_rate), fewer "
        "modes (arm.n_modes) or a shorter run (simulation.settle) shorten it too"))


# A digital controller's period is a whole number of integrator steps, within this fraction
# of the configured one (the achieved rate is reported: Metrics.control_rate_hz).
CONTROL_PERIOD_TOLERANCE = 0.01


def time_grid(model: ArmModel, duration: float, sample_rate: float,
              control_rate: float = 0.0) -> tuple[float, int, int]:
    """(step h, number of steps, steps per output sample): h divides the sample period, and
    with a digital controller (control_rate > 0 Hz) a whole number of steps, sample_steps(h,
    control_rate), makes its period within CONTROL_PERIOD_TOLERANCE."""
    omega = model.max_frequency  # 0 for links too soft to have a stiffness in a double
    max_step = MAX_STEP if omega * MAX_STEP <= STEP_PHASE else max(MIN_STEP, STEP_PHASE / omega)
    stride = max(1, math.ceil(1.0 / (sample_rate * max_step)))
    if control_rate * MAX_SAMPLE_STEPS * max_step >= 1.0:  # the first stride from there
        # whose step fits the control period (a slower controller samples once, at t = 0)
        strides = np.arange(stride, max(stride, math.ceil(0.5 / CONTROL_PERIOD_TOLERANCE
                                                           * control_rate / sample_rate)) + 2)
        steps = np.maximum(1, np.rint(strides * sample_rate / control_rate))
        error = np.abs(steps * control_rate / (strides * sample_rate) - 1.0)
        stride = int(strides[np.argmax(error <= CONTROL_PERIOD_TOLERANCE)])
    h = 1.0 / (sample_rate * stride)
    n_samples = max(1, math.ceil(duration * sample_rate - 1e-9))
    return h, n_samples * stride, stride


MAX_SAMPLE_STEPS = 2**40  # a control period longer than any run: one sample, at t = 0


def sample_steps(h: float, control_rate: float) -> int:
    """Integrator steps per control period (0: continuous control)."""
    if control_rate <= 0:
        return 0
    if control_rate * h * MAX_SAMPLE_STEPS < 1.0:
        return MAX_SAMPLE_STEPS
    return max(1, round(1.0 / (control_rate * h)))


# Entries this small (SI units) are zero for the physics, a hundred decades below anything a
# run resolves. But products of them are subnormal numbers, which a CPU computes up to a
# hundred times slower (a gain of 5e-324 made a 2 s run take 14 s): the integrator gets them
# as zeros.
NEGLIGIBLE = 1e-150


def _flushed(values: np.ndarray) -> np.ndarray:
    """values with the NEGLIGIBLE entries zero: a new array, or values itself (as floats)
    if it has none and can be written to (the integrator's memoryviews need that), the
    usual case."""
    values = np.asarray(values, dtype=float)
    negligible = np.abs(values) < NEGLIGIBLE
    if negligible.any() or not values.flags.writeable:
        return np.where(negligible, 0.0, values)
    return values


def _trajectory(model: ArmModel, h: float, n_steps: int, stride: int, q0: np.ndarray,
                q_dot0: np.ndarray, w_stages: np.ndarray, stiffness: np.ndarray,
                damping: np.ndarray, **loop: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """arm_trajectory of the model with these stiffness and damping matrices (and the
    real loop's arguments, `loop`), every input flushed (NEGLIGIBLE): q, q' and the sampled
    commanded torques; SimulationError if the integrator fails or a sampled loop diverges."""
    q, q_dot, u_samples, failed = arm_trajectory(
        h=h, n_steps=n_steps, stride=stride, q0=_flushed(q0), q_dot0=_flushed(q_dot0),
        w_stages=_flushed(w_stages), stiffness=_flushed(stiffness), damping=_flushed(damping),
        **flushed_model(model), **loop)
    _check_failed(failed, h, loop.get("sample_steps", 0) > 0)
    return q, q_dot, u_samples


def integrate(model: ArmModel, h: float, n_steps: int, stride: int, q0: np.ndarray,
              q_dot0: np.ndarray, w_stages: np.ndarray, Gq: np.ndarray,
              Gv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The arm under u = w(t) - Gq q - Gv q', w given at the Gauss stages (n_steps, 2, 2):
    q and q' every `stride` steps. Raises SimulationError if the integrator fails."""
    B = flushed_model(model)["input_matrix"]
    q, q_dot, _ = _trajectory(model, h, n_steps, stride, q0, q_dot0, w_stages,
                              model.K + B @ Gq, model.damping + B @ Gv)
    return q, q_dot


def _check_failed(failed: int, h: float, sampled: bool = False) -> None:
    if failed < 0:
        return
    if sampled:
        raise SimulationError(
            f"the sampled loop diverged by t = {failed * h:.4f} s: the digital controller "
            "samples too slowly for these gains (docs/model.md, \"The real arm\"); a higher "
            "controller.sample_rate, fewer controller.delay_samples or lower rate gains "
            "(controller.g12, g22) keep it stable")
    raise SimulationError(
        f"the integrator failed at t = {failed * h:.4f} s: the deflections left the range "
        "of the first-order model (M(q) no longer positive definite) or the state diverged; "
        "stiffer links (arm.link1/link2 EI), a gentler maneuver (maneuver.eta_ddot_max) "
        "or other controller gains keep it in range")


def integrate_real(model: ArmModel, h: float, n_steps: int, stride: int, q0: np.ndarray,
                   q_dot0: np.ndarray, w_stages: np.ndarray, Gq: np.ndarray, Gv: np.ndarray,
                   limits_and_dead_zones: np.ndarray, sample_steps: int = 0, delay: int = 0,
                   w_samples: np.ndarray | None = None,
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The arm under u = clip(dead zone(w - Gq q - Gv q'), +-limit), with the limits and the
    dead zones' half-widths in limits_and_dead_zones (torque_limits_and_dead_zones; 0: none):
    continuously (w at the Gauss stages, w_stages (n_steps, 2, 2)), or with sample_steps > 0
    by a digital controller that computes u_j from the state every sample_steps steps
    (w_samples (n_samples, 2) is w at the samples) and holds clip(u_{j - delay}) over the
    period. Returns q and q' every `stride` steps and the commanded torques of the samples;
    SimulationError if the integrator fails or the sampled loop diverges."""
    return _trajectory(model, h, n_steps, stride, q0, q_dot0, w_stages, model.K,
                       model.damping, Gq=_flushed(Gq), Gv=_flushed(Gv),
                       torque_limit=np.asarray(limits_and_dead_zones, dtype=float),
                       sample_steps=sample_steps, delay=delay,
                       w_samples=None if w_samples is None else _flushed(w_samples))


def open_loop_response(model: ArmModel, q0: np.ndarray, q_dot0: np.ndarray, duration: float,
                       torque: Callable[[np.ndarray], np.ndarray] | None = None,
                       sample_rate: float = 1000.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The arm's motion from (q0, q_dot0) under joint torques torque(t) -> (..., 2) [N m] (free
    motion if None): times (T,), q (T, N) and q' (T, N)."""
    h, n_steps, stride = time_grid(model, duration, sample_rate)
    t_stages = h * (np.arange(n_steps)[:, None] + GAUSS_C)
    w = np.zeros((n_steps, 2, 2)) if torque is None else torque(t_stages)
    no_feedback = np.zeros((2, model.n_coords))
    q, q_dot = integrate(model, h, n_steps, stride, q0, q_dot0, w, no_feedback, no_feedback)
    return h * stride * np.arange(len(q)), q, q_dot


# Runs that differ only in their gains (a g13 sweep, a dragged gain slider) share the arm's
# model and the reference they follow: the last few are kept, read-only, for the next runs.
REUSED_RUNS = 4
REUSED_STEPS = 50_000  # a longer reference is not kept (about 11 MB at this length)


@lru_cache(maxsize=REUSED_RUNS)
def arm_model(arm: ArmParams) -> ArmModel:
    """build_model(arm), kept for the next runs of the same arm."""
    return build_model(arm)


@lru_cache(maxsize=REUSED_RUNS)
def flushed_model(model: ArmModel) -> dict[str, np.ndarray]:
    """The model's constant arrays that the integrator takes, flushed (NEGLIGIBLE), by their
    arm_trajectory names; kept for the next runs of the same model."""
    return {name: _flushed(getattr(model, name))
            for name in ("M0", "C", "alpha", "beta", "gamma", "input_matrix")}


@lru_cache(maxsize=REUSED_RUNS)
def reused_plan(arm: ArmParams, maneuver: Maneuver, shaper: Shaper | None) -> ReferencePlan:
    """planned_reference for the arm, maneuver and shaper, kept for the next runs."""
    return planned_reference(arm_model(arm), maneuver, shaper)


@lru_cache(maxsize=REUSED_RUNS)
def reused_reference(arm: ArmParams, maneuver: Maneuver, law: ControllerGains,
                     shaper: Shaper | None, h: float, n_steps: int,
                     every: int) -> tuple[Reference, Reference]:
    """followed_reference for the arm, maneuver and shaper (law: only the controller's kind
    matters), kept read-only for the next runs."""
    references = followed_reference(arm_model(arm), law, reused_plan(arm, maneuver, shaper),
                                    h, n_steps, every)
    for reference in references:
        for f in dataclasses.fields(reference):
            getattr(reference, f.name).setflags(write=False)
    return references


def sensor_noise_std(config: Config) -> np.ndarray:
    """(5,) standard deviations of the sensor noise [theta1, theta2e (rad), theta1', theta2e'
    (rad/s), R (N m)]."""
    noise = config.controller.sensor_noise
    return np.array([math.radians(noise.encoder_deg)] * 2
                    + [math.radians(noise.rate_deg_s)] * 2 + [noise.root_moment_nm])


def sensor_noise(config: Config, n: int) -> np.ndarray | None:
    """(n, 5) normal draws of the sensor noise (sensor_noise_std), reproducible by
    controller.sensor_noise.seed; None if it is all 0."""
    std = sensor_noise_std(config)
    if not np.any(std):
        return None
    rng = np.random.default_rng(config.controller.sensor_noise.seed)
    return rng.standard_normal((n, 5)) * std


def torque_limits_and_dead_zones(config: Config) -> np.ndarray:
    """[u1 limit, u2 limit, u1 dead zone, u2 dead zone] [N m] between the commanded and the
    applied torques (0: none): the motors' saturation, and the dead zone of the elbow's
    backlash (half-widths). Elbow backlash of width b read by the motor-side encoder, with
    a massless motor, is a dead zone of half-width g21 b/2 in the elbow's torque (docs/model.md,
    "The real arm"); without feedback it moves nothing."""
    gains = config.controller
    backlash = math.radians(config.arm.elbow_backlash_deg)
    dead = gains.g21 * backlash / 2 if control_law(gains).feedback else 0.0
    return np.array([*gains.torque_limit, 0.0, dead], dtype=float)


def simulate(config: Config, budget: RunBudget | None = None) -> SimResult:
    """Run the configured maneuver. Raises ConfigError (a run over budget: run_budget),
    UnreachableTargetError (the reference ends elsewhere) or SimulationError (integrator
    failure, or a sampled loop that diverges); the config itself is validated on
    construction.

    `budget` is run_budget(config) when that is computed already (to queue the run, say):
    it is used as it is if its tf is the planned reference's, which it always is but for a
    minimum-time reference costed without its plan. That budget's tf is only an upper bound
    (run_budget), so the run is costed again here, with the plan. ValueError for the budget
    of another configuration."""
    if budget is not None and budget.config != config:
        raise ValueError("simulate: the budget given is that of another configuration")
    model = arm_model(config.arm)
    gains = config.controller
    shaper = input_shaper(model, config.maneuver, gains)
    plan = reused_plan(config.arm, config.maneuver, shaper)
    if budget is None or budget.tf != plan.tf:
        budget = run_budget(config, model, plan)
    h, n_steps, stride = budget.step, budget.n_steps, budget.stride
    p = budget.sample_steps
    # The reference at the steps of the output samples and of the control samples (if any).
    every = math.gcd(stride, p) if p else stride
    if n_steps <= REUSED_STEPS:
        steps, stages = reused_reference(config.arm, config.maneuver,
                                         ControllerGains(kind=gains.kind), shaper, h, n_steps,
                                         every)
    else:
        steps, stages = followed_reference(model, gains, plan, h, n_steps, every)
    Gq, Gv = feedback_matrices(model, gains)
    q0 = np.zeros(model.n_coords)
    q0[:2] = plan.theta0
    # Sensor noise: one draw per integrator step (continuous) or per control sample.
    noise = sensor_noise(config, budget.n_control_samples if p else n_steps + 1)
    real = RealLoop(limits_and_dead_zones=torque_limits_and_dead_zones(config), noise=noise)
    q_dot0 = np.zeros_like(q0)
    if p:  # the digital controller: u held over each period
        w_samples = control_input(gains, steps[:n_steps // every:p // every])
        if noise is not None:
            w_samples = w_samples + noise_torque(gains, noise)
        q, q_dot, real.u_samples = integrate_real(
            model, h, n_steps, stride, q0, q_dot0, np.zeros((1, 2, 2)), Gq, Gv,
            real.limits_and_dead_zones, p, gains.delay_samples, w_samples)
    else:
        w_stages = control_input(gains, stages)
        if noise is not None:
            w_stages = w_stages + noise_torque(gains, noise[:-1])[:, None, :]
        if np.any(real.limits_and_dead_zones):  # saturation, backlash: in the right-hand side
            q, q_dot, _ = integrate_real(model, h, n_steps, stride, q0, q_dot0, w_stages, Gq,
                                         Gv, real.limits_and_dead_zones)
        else:  # the paper's continuous, linear loop: the fast path
            q, q_dot = integrate(model, h, n_steps, stride, q0, q_dot0, w_stages, Gq, Gv)
    return assemble_result(config, model, plan, q, q_dot, steps[::stride // every], Gq, Gv, real,
                           budget)


@dataclass
class RealLoop:
    """What a run of the real arm's loop adds to the result: sensor noise, the motors'
    limits and a digital controller's commanded samples."""

    limits_and_dead_zones: np.ndarray  # (4,) see torque_limits_and_dead_zones
    noise: np.ndarray | None = None  # (steps + 1 or samples, 5), see sensor_noise
    u_samples: np.ndarray | None = None  # (samples, 2) commanded torques when sampling


def _clipped(u: np.ndarray, limits_and_dead_zones: np.ndarray) -> np.ndarray:
    """The applied torques from the commanded ones (..., 2): through the dead zones, then
    clipped to the limits (torque_limits_and_dead_zones); u itself if there are none."""
    if not np.any(limits_and_dead_zones):
        return u
    limit, dead = limits_and_dead_zones[:2], limits_and_dead_zones[2:]
    u = np.sign(u) * np.maximum(np.abs(u) - dead, 0.0)
    return np.where(limit > 0, np.clip(u, -limit, limit), u)


def assemble_result(config: Config, model: ArmModel, plan: ReferencePlan, q: np.ndarray,
                    q_dot: np.ndarray, ref: Reference, Gq: np.ndarray,
                    Gv: np.ndarray, real: RealLoop, budget: RunBudget) -> SimResult:
    """Derived series (torques, root moments, U, tip deflections) and metrics of a run."""
    gains = config.controller
    k_out = budget.stride * np.arange(len(q))  # the integrator step of every output sample
    enc = model.encoder_row
    theta = np.stack([q[:, 0], q @ enc], axis=1)
    theta_dot = np.stack([q_dot[:, 0], q_dot @ enc], axis=1)
    root_moment = q @ model.root_moment_row
    noise = None
    if budget.sample_steps:
        p, u = budget.sample_steps, real.u_samples
        j = np.minimum(k_out // p, len(u) - 1)  # the latest sample at every output time
        held = j - gains.delay_samples
        commanded = np.where((held >= 0)[:, None], u[np.maximum(held, 0)], 0.0)
        if real.noise is not None:
            noise = real.noise[j]
    else:
        commanded = control_input(gains, ref) - q @ Gq.T - q_dot @ Gv.T
        if real.noise is not None:
            noise = real.noise[k_out]
            commanded = commanded + noise_torque(gains, noise)
    torque = _clipped(commanded, real.limits_and_dead_zones)
    U, dissipation = liapunov(model, gains, q, q_dot, ref.theta, ref.theta_dot)
    sensors = {}
    if noise is not None:
        sensors = {"sensor_theta": theta + noise[:, :2], "sensor_theta_dot": theta_dot
                   + noise[:, 2:4], "sensor_root_moment": root_moment + noise[:, 4]}
    return SimResult(
        config=config, model=model, t=ref.t, q=q, q_dot=q_dot,
        theta=theta, theta_dot=theta_dot,
        theta_ref=ref.theta, theta_ref_dot=ref.theta_dot,
        torque=torque, torque_ref=ref.torque,
        root_moment=root_moment,
        root_moment_ref=ref.root_moment,
        liapunov=U, dissipation=dissipation,
        tip_deflection=tip_deflections(model, q),
        tf=plan.tf, reference_warnings=plan.warnings,
        shaper_hz=None if plan.shaper is None else plan.shaper.hz,
        shaping_s=0.0 if plan.shaper is None else plan.shaper.duration,
        torque_commanded=commanded,
        control_rate_hz=budget.control_rate,
        **sensors,
    )


def reference_times(config: Config,
                    kinds: tuple[str, ...] = REFERENCE_KINDS) -> dict[str, float | None]:
    """tf of each reference kind for the configured arm, maneuver and shaper [s], None for a
    kind with no maneuver to the target (it ends elsewhere, no minimum-time maneuver is found,
    or it is too long): what the minimum-time reference saves."""
    model = arm_model(config.arm)
    times: dict[str, float | None] = {}
    for kind in kinds:
        maneuver = dataclasses.replace(config.maneuver, reference=kind)
        try:
            plan = planned_reference(model, maneuver,
                                     input_shaper(model, maneuver, config.controller))
            if kind == "paper":  # does it come to rest at the target? (Eq. 6, coarse step)
                h = min(MAX_STEP, 0.5 / max(plan.kv, math.sqrt(plan.kp)))
                n_steps = math.ceil(plan.tf / h)  # (only the last step's values are used)
                steps, _ = integrate_reference(model, plan, h, n_steps, every=n_steps)
                check_reaches_target(plan, resting_angles(
                    model, plan, steps.t[-1], steps.theta[-1], steps.theta_dot[-1]))
        except (UnreachableTargetError, ConfigError):
            times[kind] = None
        else:
            times[kind] = plan.tf
    return times
