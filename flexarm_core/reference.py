"""The rigid-link near-minimum-time reference maneuver (paper Sec. II).

Two kinds of reference share the smoothed bang-bang profile of Eq. 4:

- "paper": the profile drives eta = M(theta) theta from eta0 to etaf (Eqs. 2-3), each axis with
  its own peak, and the computed-torque rigid arm of Eq. 6 tracks it. As docs/model.md explains, the
  map theta -> M(theta2) theta is not one-to-one, so the rigid arm may come to rest at other
  angles with the same eta; `plan_reference` refuses such a maneuver (UnreachableTargetError).
- "joint": the profile drives the joint angles along the straight line from the initial to the
  target angles, time-scaled so the computed torques M theta'' + N peak at the actuator limits
  eta_ddot_max. It always ends at the target.

A third kind goes beyond the paper (its Sec. VI asks for it): "minimum-time", the rigid arm's
torque-limited minimum-time maneuver with Eq. 4's smoothing at every switch, found by
optimising the switch times (flexarm_core.minimum_time, which builds on this module). It is a
solution of Eq. 1 under the torques, so Eq. 6's computed-torque loop tracking it would reproduce
it exactly (its error starts and stays at zero): it is sampled as planned.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from itertools import pairwise
from typing import Protocol

import numpy as np

from .config import MAX_DURATION_S, ConfigError, Maneuver
from .integrator import GAUSS_C, rigid_reference_trajectory
from .model import ArmModel, rigid_bias_forces, rigid_mass_matrix
from .roots import bracketed_root

REACH_TOLERANCE_RAD = math.radians(0.01)  # the reference must end this close to the target
# A smoothing time below this is planned as plain bang-bang (delta = 0): it is four decades
# below the shortest integrator step (25 µs), so no run can resolve it, and the Eq. 4
# coefficients (1/delta^3) would overflow for the tiniest ones.
MIN_SMOOTHING_S = 1e-9


class UnreachableTargetError(ValueError):
    """The paper's eta = M(theta) theta reference comes to rest away from the target.

    `target_deg` is the target and `reached_deg` the angles where the rigid arm comes to rest
    instead, or None if it has not come to rest within REST_HORIZON (both [deg])."""

    def __init__(self, target_deg: tuple[float, float],
                 reached_deg: tuple[float, float] | None) -> None:
        want = ", ".join(f"{v:.2f}" for v in target_deg)
        if reached_deg is None:
            message = (f"the paper reference (eta = M(theta) theta) does not come to rest near "
                       f"the target [{want}] deg within {REST_HORIZON:g} s. Choose reference = "
                       f"\"joint\".")
        else:
            got = ", ".join(f"{v:.2f}" for v in reached_deg)
            message = (f"the paper reference (eta = M(theta) theta) cannot reach the target "
                       f"[{want}] deg: the rigid arm comes to rest at [{got}] deg instead. "
                       f"Choose reference = \"joint\" for this target.")
        super().__init__(message)
        self.target_deg = target_deg
        self.reached_deg = reached_deg

    def __reduce__(self) -> tuple[type, tuple]:  # picklable across processes
        return UnreachableTargetError, (self.target_deg, self.reached_deg)


def move_time(distance_over_peak: float, delta: float) -> float:
    """tf of the Eq. 4 profile covering distance/peak (Delta eta / u_max) with smoothing delta:
    Delta eta = u_max (tf^2/4 - delta tf/2 + delta^2/10) (docs/model.md)."""
    return delta + math.sqrt(0.6 * delta**2 + 4.0 * distance_over_peak)


def profile_distance(tf: float, delta: float) -> float:
    """Distance covered by the unit-peak Eq. 4 profile in time tf."""
    return tf**2 / 4 - delta * tf / 2 + delta**2 / 10


@dataclass(frozen=True)
class PiecewisePolynomial:
    """On [x[j], x[j+1]] the polynomial with coefficients c[:, j], highest power first, in
    t - x[j] (the layout of scipy's PPoly); the end pieces extend beyond the ends."""

    c: np.ndarray  # (degree + 1, pieces)
    x: np.ndarray  # (pieces + 1,) breakpoints, increasing [s]

    def __call__(self, t: np.ndarray | float) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        j = np.clip(np.searchsorted(self.x, t, side="right") - 1, 0, self.c.shape[1] - 1)
        s = t - self.x[j]
        value = self.c[0, j]
        for row in self.c[1:]:
            value = value * s + row[j]
        return value

    def antiderivative(self) -> PiecewisePolynomial:
        """The integral from x[0]: continuous, 0 at x[0]."""
        degree = self.c.shape[0] - 1
        c = np.vstack([self.c / np.arange(degree + 1, 0, -1)[:, None],
                       np.zeros(self.c.shape[1])])
        lengths = np.diff(self.x)
        gain = np.zeros_like(lengths)  # each piece's integral over its length
        for row in c[:-1]:
            gain = (gain + row) * lengths
        c[-1, 1:] = np.cumsum(gain[:-1])  # each piece starts where the one before ends
        return PiecewisePolynomial(c, self.x)


@dataclass(frozen=True)
class Profile:
    """The unit-peak smoothed bang-bang profile of Eq. 4 and its integrals, as piecewise
    polynomials in time: accel (Eq. 4), its first integral and second integral. Zero after tf."""

    tf: float  # final time [s]
    accel: PiecewisePolynomial
    rate: PiecewisePolynomial
    position: PiecewisePolynomial

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, rate, accel) of the unit profile at times t, held constant after tf."""
        tc = np.clip(t, 0.0, self.tf)
        return self.position(tc), self.rate(tc) * (t <= self.tf), self.accel(tc) * (t <= self.tf)


def smoothed_bang_bang(tf: float, delta: float) -> Profile:
    """The five segments of Eq. 4 (with Eq. 5's switch times) for a unit peak; tf >= 4 delta."""
    if tf < 4 * delta * (1 - 1e-12):
        raise ValueError(f"tf = {tf:g} s is shorter than 4 delta = {4 * delta:g} s")
    t1, t2, t3 = tf / 2 - delta, tf / 2 + delta, tf - delta  # Eq. 5
    if delta == 0.0:  # plain bang-bang
        segments = [(0.0, [0.0, 0.0, 0.0, 1.0]), (tf / 2, [0.0, 0.0, 0.0, -1.0])]
    else:
        d = delta
        # Cubic coefficients, highest power first, in the local time s = t - t_start.
        segments = [
            (0.0, [-2 / d**3, 3 / d**2, 0.0, 0.0]),  # 3 s^2/d^2 - 2 s^3/d^3
            (delta, [0.0, 0.0, 0.0, 1.0]),  # +1
            (t1, [1 / (2 * d**3), -3 / (2 * d**2), 0.0, 1.0]),  # 1 - 3s^2/(2d^2) + s^3/(2d^3)
            (t2, [0.0, 0.0, 0.0, -1.0]),  # -1 (the segment Eq. 4 as printed omits)
            (t3, [-2 / d**3, 3 / d**2, 0.0, -1.0]),  # 3 s^2/d^2 - 2 s^3/d^3 - 1
        ]
    ends = [s for s, _ in segments[1:]] + [tf]
    keep = [(s, c) for (s, c), e in zip(segments, ends, strict=True) if e - s > 1e-15 * tf]
    breaks = np.array([s for s, _ in keep] + [tf])
    accel = PiecewisePolynomial(np.array([c for _, c in keep]).T, breaks)
    rate = accel.antiderivative()
    return Profile(tf, accel, rate, rate.antiderivative())


@dataclass(frozen=True)
class Shaper:
    """A ZV or ZVD input shaper for a vibration of damped frequency `hz` and damping ratio
    `zeta` (flexarm_core.shaping tunes it)."""

    kind: str  # "zv" or "zvd"
    hz: float  # damped frequency of the vibration it cancels [Hz]
    zeta: float  # its damping ratio [1]

    @property
    def times(self) -> np.ndarray:
        """Impulse times [s] (2,) for ZV, (3,) for ZVD."""
        half = 0.5 / self.hz
        return np.array([0.0, half] if self.kind == "zv" else [0.0, half, 2 * half])

    @property
    def amplitudes(self) -> np.ndarray:
        """Impulse amplitudes [1], summing to 1."""
        K = math.exp(-self.zeta * math.pi / math.sqrt(1 - self.zeta**2))
        if self.kind == "zv":
            return np.array([1.0, K]) / (1 + K)
        return np.array([1.0, 2 * K, K * K]) / (1 + K) ** 2

    @property
    def duration(self) -> float:
        """How much the shaper lengthens the maneuver [s]: T_d / 2 (ZV) or T_d (ZVD)."""
        return float(self.times[-1])


class PlannedMotion(Protocol):
    """A rigid maneuver planned in joint space: minimum_time.MinimumTimeManeuver."""

    tf: float  # [s]

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(theta, theta', theta'', u) at times t, each (..., 2); at rest outside [0, tf]."""
        ...


@dataclass(frozen=True)
class ReferencePlan:
    """What the reference maneuver will do, before it is integrated."""

    kind: str  # "paper", "joint" or "minimum-time"
    profile: Profile | None  # the unit Eq. 4 profile ("paper", "joint")
    theta0: np.ndarray  # (2,) initial [theta1, theta2] [rad]
    theta_target: np.ndarray  # (2,) target [rad]
    peaks: np.ndarray  # (2,) signed profile amplitudes: eta'' peaks [N m] ("paper"), joint
    #                    accelerations [rad/s^2] ("joint"), or the torque peaks [N m]
    eta0: np.ndarray  # (2,) eta at the start ("paper"; theta0 for the others)
    kp: float
    kv: float
    warnings: tuple[str, ...] = field(default=())
    motion: PlannedMotion | None = None  # the planned maneuver ("minimum-time")
    shaper: Shaper | None = None  # the input shaper: the profile is shaped already, the
    #                               minimum-time maneuver is shaped where it is sampled

    @property
    def tf(self) -> float:
        """The maneuver's duration, shaping included [s]."""
        if self.profile is not None:
            return self.profile.tf
        assert self.motion is not None
        return self.motion.tf + (0.0 if self.shaper is None else self.shaper.duration)


def eta(model: ArmModel, theta: np.ndarray) -> np.ndarray:
    """eta = M(theta) theta with the rigid mass matrix (Eq. 2); theta (..., 2)."""
    return np.einsum("...ij,...j->...i", rigid_mass_matrix(model, theta[..., 1]), theta)


def rigid_torques(model: ArmModel, theta: np.ndarray, theta_dot: np.ndarray,
                  theta_ddot: np.ndarray) -> np.ndarray:
    """u = M(theta) theta'' + N(theta, theta') for the rigid arm (Eq. 1); arrays (..., 2).
    M(theta) theta'' is written out by entries (M = M0 + cos(theta2) C, rigid_mass_matrix):
    for the arm integrator's tens of thousands of stages that is several times faster than
    a stack of 2x2 matrices."""
    c = np.cos(theta[..., 1])
    M0, C = model.M0, model.C
    a1, a2 = theta_ddot[..., 0], theta_ddot[..., 1]
    u = rigid_bias_forces(model, theta[..., 1], theta_dot)
    u[..., 0] += (M0[0, 0] + c * C[0, 0]) * a1 + (M0[0, 1] + c * C[0, 1]) * a2
    u[..., 1] += (M0[1, 0] + c * C[1, 0]) * a1 + (M0[1, 1] + c * C[1, 1]) * a2
    return u


def _stretch_for_smoothing(tf: float, delta: float, warnings: list[str]) -> float:
    """The documented rule for a move too short for its smoothing: tf is raised to 4 delta and
    the peaks are lowered so the profile keeps the Eq. 4 shape."""
    if tf >= 4 * delta:
        return tf
    warnings.append(f"the move needs only tf = {tf:.3f} s < 4 delta = {4 * delta:.3f} s; tf "
                    f"is set to 4 delta and the torque peaks are lowered to match")
    return 4 * delta


def _too_long(tf: float | None) -> ConfigError:
    """The refusal of a maneuver longer than a run may simulate (MAX_DURATION_S); tf None:
    only known to be longer."""
    if tf is None:
        shown = f"more than {MAX_DURATION_S:g} s"
    elif math.isfinite(tf):
        shown = f"{tf:,.0f} s" if tf < 1e9 else f"{tf:.3g} s"
    else:
        shown = "unbounded"
    return ConfigError("maneuver.eta_ddot_max", (
        f"tf would be {shown}, and a run simulates at most {MAX_DURATION_S:g} s "
        "(tf + simulation.settle): raise maneuver.eta_ddot_max, lower maneuver.delta or "
        "make a smaller move (maneuver.target_deg)"))


def plan_reference(model: ArmModel, maneuver: Maneuver,
                   shaper: Shaper | None = None) -> ReferencePlan:
    """tf and the per-axis peaks of an Eq. 4 reference maneuver ("paper" or "joint"; the
    minimum-time one is minimum_time.minimum_time_plan, and simulation.planned_reference plans
    any kind), its acceleration convolved with the input shaper if one is given
    (shaping.input_shaper). A maneuver longer than MAX_DURATION_S is refused (ConfigError
    naming maneuver.eta_ddot_max, or maneuver.shaper_hz if shaping makes it so)."""
    return shaped_plan(_unshaped_plan(model, maneuver), shaper)


def shaped_plan(plan: ReferencePlan, shaper: Shaper | None) -> ReferencePlan:
    """The plan with its acceleration convolved with the shaper's impulses (None: as it is)."""
    if shaper is None:
        return plan
    tf = plan.tf + shaper.duration
    if tf > MAX_DURATION_S:
        raise ConfigError("maneuver.shaper_hz", (
            f"the {shaper.kind.upper()} shaper at {shaper.hz:.3g} Hz makes tf {tf:,.1f} s, "
            f"and a run simulates at most {MAX_DURATION_S:g} s: raise maneuver.shaper_hz"))
    profile = None if plan.profile is None else shaped_profile(plan.profile, shaper)
    return dataclasses.replace(plan, profile=profile, shaper=shaper)


def shaped_profile(profile: Profile, shaper: Shaper) -> Profile:
    """The profile's acceleration convolved with the shaper's impulses, sum_i A_i a(t - t_i),
    and its integrals: piecewise cubics again, on the union of the shifted breakpoints."""
    shifted = [(t_i, A) for t_i, A in zip(shaper.times, shaper.amplitudes, strict=True)]
    breaks = np.unique(np.concatenate([profile.accel.x + t_i for t_i, _ in shifted]))
    breaks = breaks[np.concatenate([[True], np.diff(breaks) > 1e-12 * breaks[-1]])]
    old = profile.accel
    coefficients = np.zeros((4, len(breaks) - 1))
    for k, (a, b) in enumerate(pairwise(breaks)):
        for t_i, A in shifted:
            middle = (a + b) / 2 - t_i
            if not 0.0 <= middle <= profile.tf:
                continue
            j = min(int(np.searchsorted(old.x, middle, side="right")) - 1, old.c.shape[1] - 1)
            # the piece in powers of t - t_i - x_j, re-expanded in powers of t - a
            piece = np.poly1d(old.c[:, j])(np.poly1d([1.0, a - t_i - old.x[j]]))
            coefficients[4 - len(piece.coeffs):, k] += A * piece.coeffs
    accel = PiecewisePolynomial(coefficients, breaks)
    rate = accel.antiderivative()
    return Profile(float(breaks[-1]), accel, rate, rate.antiderivative())


def _unshaped_plan(model: ArmModel, maneuver: Maneuver) -> ReferencePlan:
    """plan_reference without shaping."""
    if maneuver.reference not in ("paper", "joint"):
        raise ValueError(f"{maneuver.reference!r} is not an Eq. 4 reference: plan it with "
                         "simulation.planned_reference")
    theta0 = np.radians(np.array(maneuver.initial_deg, dtype=float))
    target = np.radians(np.array(maneuver.target_deg, dtype=float))
    u_max = np.array(maneuver.eta_ddot_max, dtype=float)
    delta = maneuver.delta if maneuver.delta >= MIN_SMOOTHING_S else 0.0
    warnings: list[str] = []
    if delta != maneuver.delta:
        warnings.append(f"delta = {maneuver.delta:.3g} s is below {MIN_SMOOTHING_S:g} s, "
                        "shorter than any integrator step: planned as plain bang-bang")
    if np.allclose(theta0, target, rtol=0, atol=1e-12):
        raise ConfigError("maneuver.target_deg", "must differ from maneuver.initial_deg: "
                                                 "there is no move to make")
    if maneuver.reference == "paper":
        eta0, etaf = eta(model, theta0), eta(model, target)
        d_eta = etaf - eta0
        # The slower axis sets tf; the other axis's peak is reduced to meet it (Sec. II).
        with np.errstate(over="ignore"):  # a tiny u_max makes tf infinite: refused below
            tf = max(move_time(abs(d) / u, delta) for d, u in zip(d_eta, u_max, strict=True))
        if not tf <= MAX_DURATION_S:
            raise _too_long(tf)
        tf = _stretch_for_smoothing(tf, delta, warnings)
        peaks = d_eta / profile_distance(tf, delta)
        return ReferencePlan("paper", smoothed_bang_bang(tf, delta), theta0, target, peaks,
                             eta0, maneuver.kp, maneuver.kv, tuple(warnings))

    # "joint": the smallest tf whose computed torques stay within the actuator peaks.
    d_theta = target - theta0

    def peak_ratio(tf: float) -> float:
        profile = smoothed_bang_bang(tf, delta)
        t = np.linspace(0.0, tf, 801)
        x, v, a = profile(t)
        scale = d_theta / profile_distance(tf, delta)
        u = rigid_torques(model, theta0 + np.outer(x, scale), np.outer(v, scale),
                          np.outer(a, scale))
        with np.errstate(over="ignore"):  # a tiny u_max: the ratio is infinite
            return float(np.max(np.abs(u) / u_max))

    if delta > 0 and peak_ratio(4 * delta) <= 1.0:
        tf = 4 * delta
        warnings.append(f"at full torque the move would be shorter than 4 delta; tf is set to "
                        f"4 delta = {tf:.3f} s and the torques stay below their peaks")
    elif delta == 0:
        # Without smoothing the profile keeps its shape as tf scales and the torques scale
        # exactly as 1/tf^2: the time at which they peak at their limits is closed form.
        tf = math.sqrt(peak_ratio(1.0))
        if not tf <= MAX_DURATION_S:
            raise _too_long(tf)
    else:
        if peak_ratio(MAX_DURATION_S) > 1.0:
            raise _too_long(None)
        # The torques scale nearly as 1/tf^2, so log(peak ratio) is nearly linear in log tf:
        # a secant search on the logarithms takes a few steps where one on tf takes twenty.
        log_tf = bracketed_root(lambda s: math.log(peak_ratio(math.exp(s))),
                                math.log(4 * delta), math.log(MAX_DURATION_S),
                                xtol=1e-10, rtol=0.0)  # tf to 1e-10 of itself
        tf = math.exp(log_tf)
    peaks = d_theta / profile_distance(tf, delta)
    return ReferencePlan("joint", smoothed_bang_bang(tf, delta), theta0, target, peaks,
                         theta0, maneuver.kp, maneuver.kv, tuple(warnings))


def longest_tf(model: ArmModel, maneuver: Maneuver, shaper: Shaper | None = None) -> float:
    """An upper bound on the reference's tf [s], in milliseconds: its tf, or for
    "minimum-time" the joint reference's tf (the planner refuses a slower maneuver)."""
    if maneuver.reference == "minimum-time":
        maneuver = dataclasses.replace(maneuver, reference="joint")
    return plan_reference(model, maneuver, shaper).tf


@dataclass(frozen=True)
class Reference:
    """The rigid reference maneuver sampled at times t (any shape (...)): angles, rates and
    accelerations (..., 2) [rad, rad/s, rad/s^2], torques u_ref (..., 2) [N m], and the
    reference root moment R_ref = I_hub1 theta1''_ref - u1_ref (...) [N m]."""

    t: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    theta_ddot: np.ndarray
    torque: np.ndarray
    root_moment: np.ndarray

    def __getitem__(self, index: slice | np.ndarray) -> Reference:
        """The reference at a subset of its times (indexing the leading axis)."""
        return Reference(self.t[index], self.theta[index], self.theta_dot[index],
                         self.theta_ddot[index], self.torque[index], self.root_moment[index])


def _complete(model: ArmModel, t: np.ndarray, theta: np.ndarray, theta_dot: np.ndarray,
              theta_ddot: np.ndarray) -> Reference:
    """The reference with its torques (Eq. 1) and root moment, from its motion."""
    torque = rigid_torques(model, theta, theta_dot, theta_ddot)
    root = model.params.link1.hub_inertia * theta_ddot[..., 0] - torque[..., 0]
    return Reference(t, theta, theta_dot, theta_ddot, torque, root)


def joint_reference(model: ArmModel, plan: ReferencePlan, t: np.ndarray) -> Reference:
    """The "joint" reference in closed form at times t."""
    assert plan.profile is not None
    x, v, a = plan.profile(t)
    theta = plan.theta0 + x[..., None] * plan.peaks
    return _complete(model, t, theta, v[..., None] * plan.peaks, a[..., None] * plan.peaks)


def minimum_time_reference(model: ArmModel, plan: ReferencePlan, t: np.ndarray) -> Reference:
    """The "minimum-time" reference at times t: the planned motion, or with a shaper the
    motion's sum sum_i A_i theta(t - t_i) (its acceleration convolved with the impulses)."""
    assert plan.motion is not None
    shaper = plan.shaper
    times, amplitudes = ((0.0,), (1.0,)) if shaper is None else (shaper.times,
                                                                  shaper.amplitudes)
    motion = [np.zeros((*t.shape, 2)) for _ in range(3)]  # theta, theta', theta''
    for t_i, A in zip(times, amplitudes, strict=True):
        for total, part in zip(motion, plan.motion.at(t - t_i)[:3], strict=True):
            total += A * part
    return _complete(model, t, *motion)


def _paper_steps(model: ArmModel, plan: ReferencePlan, t0: float, h: float, n_steps: int,
                 y0: np.ndarray, every: int = 1) -> tuple[np.ndarray, np.ndarray]:
    pr = plan.profile
    assert pr is not None
    return rigid_reference_trajectory(
        t0=t0, h=h, n_steps=n_steps, every=every, y0=y0, profile_breaks=pr.accel.x,
        accel_coefficients=pr.accel.c, rate_coefficients=pr.rate.c,
        position_coefficients=pr.position.c, peaks=plan.peaks, eta0=plan.eta0,
        kp=plan.kp, kv=plan.kv, m11=model.M0[0, 0], m12=model.M0[0, 1], m22=model.M0[1, 1],
        l1e20=model.alpha[0] * model.beta[0], hub_inertia=model.params.link1.hub_inertia)


def integrate_reference(model: ArmModel, plan: ReferencePlan, h: float, n_steps: int,
                        every: int = 1) -> tuple[Reference, Reference]:
    """The reference at the step times k h of every `every`-th step (n_steps / every + 1,),
    where every divides n_steps (a run needs it only at its output samples' steps, say), and
    at the Gauss stage times k h + c_i h of every step (n_steps, 2), which the arm integrator
    uses."""
    if every < 1 or n_steps % every != 0:
        raise ValueError(f"every ({every}) must divide n_steps ({n_steps})")
    if plan.kind == "paper":
        steps, stages = _paper_steps(model, plan, 0.0, h, n_steps,
                                     np.concatenate([plan.theta0, [0.0, 0.0]]), every)
        return (_paper_reference(steps, (n_steps // every + 1,)),
                _paper_reference(stages, (n_steps, 2)))
    t_steps = h * every * np.arange(n_steps // every + 1)
    t_stages = h * (np.arange(n_steps)[:, None] + GAUSS_C)
    if plan.motion is not None:
        return minimum_time_reference(model, plan, t_steps), minimum_time_reference(
            model, plan, t_stages)
    return joint_reference(model, plan, t_steps), joint_reference(model, plan, t_stages)


def _paper_reference(values: np.ndarray, shape: tuple[int, ...]) -> Reference:
    """The reference at times of this shape from the Eq. 6 kernel's buffer of them (P times:
    theta, theta', theta'', u as (P, 2) each, then R and t as (P,), one after the other)."""
    n = math.prod(shape)
    pairs = [values[2 * n * i:2 * n * (i + 1)].reshape(*shape, 2) for i in range(4)]
    return Reference(values[9 * n:].reshape(shape), *pairs, values[8 * n:9 * n].reshape(shape))


REST_RATE = 1e-7  # [rad/s]: the reference is at rest when both joint rates are below this
REST_HORIZON = 120.0  # [s] after the maneuver: give up waiting for rest
REST_CHUNK = 1.0  # [s] followed at a time while waiting


def resting_angles(model: ArmModel, plan: ReferencePlan, t: float, theta: np.ndarray,
                   theta_dot: np.ndarray) -> np.ndarray | None:
    """Where the reference, in state (theta, theta') at time t >= tf, comes to rest [rad]:
    Eq. 6 is followed further, REST_CHUNK at a time, until both rates are below REST_RATE;
    None if it has not come to rest within REST_HORIZON."""
    if plan.kind != "paper":  # they end at the target by construction
        return plan.theta_target
    y = np.concatenate([theta, theta_dot])
    while not np.max(np.abs(y[2:])) <= REST_RATE:  # NaN: the reference diverged
        if t > plan.tf + REST_HORIZON or not np.all(np.isfinite(y)):
            return None
        steps, _ = _paper_steps(model, plan, t, REST_CHUNK, 1, y)  # (only its end is used)
        end = _paper_reference(steps, (2,))
        y, t = np.concatenate([end.theta[-1], end.theta_dot[-1]]), t + REST_CHUNK
    return y[:2]


def check_reaches_target(plan: ReferencePlan, rest: np.ndarray | None) -> None:
    """Raise UnreachableTargetError unless the reference comes to rest at the target."""
    if rest is None or np.max(np.abs(rest - plan.theta_target)) > REACH_TOLERANCE_RAD:
        target = tuple(np.degrees(plan.theta_target).tolist())
        raise UnreachableTargetError(target, None if rest is None else tuple(
            np.degrees(rest).tolist()))
