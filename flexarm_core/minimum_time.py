"""The rigid arm's torque-limited minimum-time maneuver, found by optimising switch times.

The paper closes (Sec. VI) with "determining true minimum-time reference maneuvers based on
optimizing switch times deserves attention". This module does it for the rigid arm of Eq. 1:

    M(theta) theta'' + N(theta, theta') = u,      |u_i(t)| <= u_max,i  (maneuver.eta_ddot_max)

from rest at theta0 (t = 0) to rest at the target (t = tf), with tf as small as possible.

Switching structure. By Pontryagin's principle the optimal torques are bang-bang. With M
constant and N = 0 the problem is the paper's linear one: eta = M theta obeys eta'' = u
(Eqs. 2-3), the axis with the longer bang-bang move sets tf and switches once, at tf/2, and the
other axis has time to spare. On the real arm the coupling decides how that axis spends it.
The four terminal conditions theta(tf) = theta_f, theta'(tf) = 0 need at least three switch
times besides tf, and three is what the optimum of the paper arm typically has: one joint
switches once and the other twice (+-+ or -+-), often opening with a short bang against its
own move whose reaction helps the other joint. Both choices of the joint that switches once,
and both sign patterns of the other, are candidates. If none of them reaches the target, four
switches (each joint twice, every pair of first signs) are tried. The fastest maneuver found
that reaches the target wins; like any local optimisation, it is not proven globally fastest.

Smoothing. As Eq. 4 smooths the paper's profile, each joint's torque rises from 0 over
[0, delta], turns over [tau - delta, tau + delta] at each switch tau, and falls back to 0 over
[tf - delta, tf], all with Eq. 4's cubics. The optimiser works on this smoothed profile, so the
smoothed maneuver itself ends at rest at the target. Written as a sum of cubic steps (rise +1,
turns -2, +2, ..., fall +1, times the first bang's sign), the torque stays within +-u_max for
every delta <= tau_1 <= ... <= tau_k <= tf - delta: the steps are then ordered, and an
alternating sum of ordered steps in [0, 1] with these weights lies in [-1, 1]. Where two
switches are closer than 2 delta their turns overlap and the torque turns back before it
reaches its limit.

Optimiser. The unknowns are p = [tf, switch times]. scipy's trust-constr minimises tf subject
to the shooting terminal conditions and the ordering constraints above, starting from the
linear problem's switch times (shortened). The shooting integrates Eq. 1 by RK4 with a fixed
number of steps per profile segment, so the end state is a smooth function of p, and the
Jacobian comes from forward differences. Newton steps then refine the winner on the same
terminal conditions integrated by DOP853 (rtol 1e-10) between the profile's breakpoints, and
that integration's dense output is the maneuver.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from dataclasses import dataclass, field
from functools import lru_cache
from itertools import pairwise
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from .config import Maneuver
from .model import ArmModel
from .reference import (
    MIN_SMOOTHING_S,
    ReferencePlan,
    UnreachableTargetError,
    move_time,
    plan_reference,
)

if TYPE_CHECKING:  # scipy's integrators, optimisers and PPoly: imported where they are used
    from scipy.integrate import OdeSolution
    from scipy.interpolate import PPoly

TARGET_TOLERANCE_DEG = 0.01  # the maneuver must end this close to the target [deg]
REST_TOLERANCE_DEG_S = 0.01  # and this close to rest [deg/s]
GUESS_SCALE = 0.75  # the linear problem's times, shortened, start the optimiser
RK4_STEPS = 8  # fixed RK4 steps per profile segment in the optimiser's shooting
MAX_ITERATIONS = 60  # trust-constr iterations per structure, at most
STALL_ITERATIONS, STALL_VIOLATION = 20, 1e-4  # give a structure up this far off [rad] by then
SOLVED_VIOLATION = 1e-9  # [rad] terminal error (rates times tf/2) at which it has converged
RTOL, ATOL = 1e-10, 1e-12  # DOP853 tolerances of the maneuver's trajectory
NEWTON_STEPS = 6  # at most, refining the switch times on the DOP853 trajectory
NEWTON_TOL = 1e-11  # [rad] terminal error at which the refinement stops


class MinimumTimeError(UnreachableTargetError):
    """No minimum-time maneuver to the target was found: the optimiser did not converge, its
    maneuver misses the target, or it is slower than the joint reference. `target_deg` is
    the target [deg], `reason` what failed."""

    def __init__(self, target_deg: tuple[float, float], reason: str) -> None:
        want = ", ".join(f"{v:.2f}" for v in target_deg)
        ValueError.__init__(self, f"no minimum-time maneuver to the target [{want}] deg was "
                                  f"found: {reason}. Choose reference = \"joint\" for this "
                                  "target, or a smaller maneuver.delta.")
        self.target_deg = target_deg
        self.reached_deg = None
        self.reason = reason

    def __reduce__(self) -> tuple[type, tuple]:  # picklable across processes
        return MinimumTimeError, (self.target_deg, self.reason)


class _FailedError(Exception):
    """The shooting left the finite numbers (a wild optimiser step), or the optimiser stalled
    far from the target."""


@dataclass(frozen=True)
class RigidArm:
    """The rigid arm of Eq. 1 (docs/model.md, Sec. 3): with c = cos(theta2), s = sin(theta2),

        M(theta) = [[m11 + 2 k c, m12 + k c], [m12 + k c, m22]]
        N(theta, theta') = k s [-(2 theta1' + theta2') theta2', theta1'^2]
    """

    m11: float  # J1 + I2e [kg m^2]
    m12: float  # I2e [kg m^2]
    m22: float  # I2e [kg m^2]
    k: float  # l1 e20 [kg m^2]

    @staticmethod
    def of(model: ArmModel) -> RigidArm:
        return RigidArm(float(model.M0[0, 0]), float(model.M0[0, 1]), float(model.M0[1, 1]),
                        float(model.alpha[0] * model.beta[0]))

    def mass_matrix(self, theta2: float) -> np.ndarray:
        """M(theta) (Eq. 1) [kg m^2], (2, 2)."""
        c = math.cos(theta2)
        return np.array([[self.m11 + 2 * self.k * c, self.m12 + self.k * c],
                         [self.m12 + self.k * c, self.m22]])

    def accelerations(self, theta2: Any, w1: Any, w2: Any, u1: Any, u2: Any,
                      xp: ModuleType = math) -> tuple[Any, Any]:
        """theta'' = M(theta)^-1 (u - N(theta, theta')) (Eq. 1) [rad/s^2] from the elbow angle
        [rad], the joint rates w [rad/s] and the torques u [N m]: floats with xp = math (the
        shooting loop), arrays with xp = numpy."""
        c, s = xp.cos(theta2), xp.sin(theta2)
        m11, m12 = self.m11 + 2 * self.k * c, self.m12 + self.k * c
        f1 = u1 + self.k * s * (2 * w1 + w2) * w2  # u - N
        f2 = u2 - self.k * s * w1 * w1
        det = m11 * self.m22 - m12 * m12
        return (self.m22 * f1 - m12 * f2) / det, (m11 * f2 - m12 * f1) / det


# The smoothed bang-bang torques ------------------------------------------------------------

Cubic = tuple[float, float, float, float]  # c0 + c1 s + c2 s^2 + c3 s^3, s from a segment start


def cubic_steps(tf: float, delta: float, sign: int,
                switches: tuple[float, ...]) -> list[tuple[float, float, float]]:
    """One joint's torque / u_max as steps (start, width, jump), the torque being the sum of
    jump * r((t - start) / width) with r(x) = 3x^2 - 2x^3 on [0, 1], 0 before and 1 after (a
    unit step for width 0). These are Eq. 4's cubics: the rise 0 -> sign over [0, delta], a
    turn by -2 sign, +2 sign, ... over [tau - delta, tau + delta] at each switch tau (Eq. 4 at
    t1: 1 - 2 r((t - t1) / 2 delta)), and the fall to 0 over [tf - delta, tf]."""
    steps = [(0.0, delta, float(sign))]
    level = float(sign)
    for tau in switches:
        steps.append((tau - delta, 2 * delta, -2 * level))
        level = -level
    steps.append((tf - delta, delta, -level))
    return steps


def _segment_cubic(steps: list[tuple[float, float, float]], a: float, b: float,
                   u_max: float) -> Cubic:
    """The torque [N m] on the segment [a, b] between breakpoints as a cubic in s = t - a."""
    c = [0.0, 0.0, 0.0, 0.0]
    middle = (a + b) / 2
    for start, width, jump in steps:
        if middle >= start + width:  # the step is complete
            c[0] += jump
        elif middle > start:  # r((a + s - start) / width) expanded in powers of s
            x, d = (a - start) / width, 1 / width
            c[0] += jump * (3 * x**2 - 2 * x**3)
            c[1] += jump * (6 * x - 6 * x**2) * d
            c[2] += jump * (3 - 6 * x) * d**2
            c[3] += jump * -2 * d**3
    return (u_max * c[0], u_max * c[1], u_max * c[2], u_max * c[3])


def torque_segments(tf: float, delta: float, u_max: tuple[float, float],
                    signs: tuple[int, int], switches: tuple[tuple[float, ...], ...]
                    ) -> tuple[list[float], list[tuple[Cubic, Cubic]]]:
    """Both joints' smoothed bang-bang torques as cubics between the profile's breakpoints:
    breaks t_0 = 0 < ... < t_n = tf and, per segment, one cubic per joint (in s = t - t_j)."""
    steps = [cubic_steps(tf, delta, sign, tau) for sign, tau in zip(signs, switches,
                                                                     strict=True)]
    points = sorted({0.0, tf} | {x for joint in steps for start, width, _ in joint
                                 for x in (start, start + width)})
    breaks = [points[0]]
    for x in points[1:]:
        if x - breaks[-1] > 1e-12 * tf:  # merge the rounding-level gaps
            breaks.append(x)
    breaks[-1] = tf
    cubics = [tuple(_segment_cubic(joint, a, b, u) for joint, u in zip(steps, u_max,
                                                                      strict=True))
              for a, b in pairwise(breaks)]
    return breaks, cubics  # type: ignore[return-value]


def _horner(c: Cubic, s: float) -> float:
    return c[0] + s * (c[1] + s * (c[2] + s * c[3]))


# Integrating Eq. 1 under the torques -------------------------------------------------------

State = tuple[float, float, float, float]  # [theta1, theta2, theta1', theta2'] [rad, rad/s]


def _shoot(arm: RigidArm, y: State, breaks: list[float], cubics: list[tuple[Cubic, Cubic]],
           first: int = 0) -> list[State]:
    """The states at breaks[first:] from state y at breaks[first]: classical RK4 with
    RK4_STEPS steps per segment (a fixed count, so the states are smooth in the breaks)."""
    acc = arm.accelerations
    t1, t2, w1, w2 = y
    states = [y]
    for a, b, (c1, c2) in zip(breaks[first:-1], breaks[first + 1:], cubics[first:],
                              strict=True):
        h = (b - a) / RK4_STEPS
        for i in range(RK4_STEPS):
            u0, um, u1 = ((_horner(c1, s), _horner(c2, s)) for s in (i * h, (i + 0.5) * h,
                                                                      (i + 1) * h))
            a1, a2 = acc(t2, w1, w2, *u0)  # stage 1: rates (w1, w2), accelerations (a1, a2)
            v1, v2 = w1 + h / 2 * a1, w2 + h / 2 * a2
            b1, b2 = acc(t2 + h / 2 * w2, v1, v2, *um)  # stage 2: (v, b)
            x1, x2 = w1 + h / 2 * b1, w2 + h / 2 * b2
            d1, d2 = acc(t2 + h / 2 * v2, x1, x2, *um)  # stage 3: (x, d)
            z1, z2 = w1 + h * d1, w2 + h * d2
            e1, e2 = acc(t2 + h * x2, z1, z2, *u1)  # stage 4: (z, e)
            t1 += h / 6 * (w1 + 2 * v1 + 2 * x1 + z1)
            t2 += h / 6 * (w2 + 2 * v2 + 2 * x2 + z2)
            w1 += h / 6 * (a1 + 2 * b1 + 2 * d1 + e1)
            w2 += h / 6 * (a2 + 2 * b2 + 2 * d2 + e2)
        states.append((t1, t2, w1, w2))
    if not all(math.isfinite(v) for v in states[-1]):
        raise _FailedError
    return states


def _trajectory(arm: RigidArm, theta0: tuple[float, float], breaks: list[float],
                cubics: list[tuple[Cubic, Cubic]]) -> OdeSolution:
    """[theta, theta'] on [0, tf] from rest at theta0: DOP853 from breakpoint to breakpoint
    (the torques are smooth in between), joined into one dense output."""
    from scipy.integrate import OdeSolution, solve_ivp

    y = np.array([theta0[0], theta0[1], 0.0, 0.0])
    ts, interpolants = [breaks[0]], []
    for a, b, (c1, c2) in zip(breaks[:-1], breaks[1:], cubics, strict=True):

        def rate(t: float, y: np.ndarray, a: float = a, c1: Cubic = c1,
                 c2: Cubic = c2) -> list[float]:
            u1, u2 = _horner(c1, t - a), _horner(c2, t - a)
            return [y[2], y[3], *arm.accelerations(y[1], y[2], y[3], u1, u2)]

        sol = solve_ivp(rate, (a, b), y, method="DOP853", rtol=RTOL, atol=ATOL,
                        dense_output=True)
        if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
            raise _FailedError
        ts.extend(sol.sol.ts[1:])
        interpolants.extend(sol.sol.interpolants)
        y = sol.y[:, -1]
    return OdeSolution(np.array(ts), interpolants)


# The maneuver ------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class MinimumTimeManeuver:
    """The rigid arm's minimum-time rest-to-rest maneuver under smoothed bang-bang torques.

    Joint i's torque starts with a bang of sign signs[i], switches at switch_times[i] and is
    smoothed by delta as Eq. 4 is (module docstring); `at(t)` gives the motion at any times."""

    tf: float  # final time [s]
    delta: float  # smoothing time [s]
    u_max: tuple[float, float]  # the torque peaks [N m]
    signs: tuple[int, int]  # sign of each joint's first bang
    switch_times: tuple[tuple[float, ...], tuple[float, ...]]  # per joint [s]
    theta0: np.ndarray  # (2,) initial [theta1, theta2] [rad]
    theta_target: np.ndarray  # (2,) target [rad]
    arm: RigidArm = field(repr=False)
    torque_profile: PPoly = field(repr=False)  # u(t) on [0, tf] [N m], values (2,)
    trajectory: OdeSolution = field(repr=False)  # [theta, theta'](t) on [0, tf]

    def at(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                  np.ndarray]:
        """(theta [rad], theta' [rad/s], theta'' [rad/s^2], u [N m]) at times t of any shape,
        each (..., 2). At rest at theta0 before t = 0 and at the target after tf; theta'' is
        M^-1 (u - N) (Eq. 1)."""
        t = np.asarray(t, dtype=float)
        tc = np.clip(t, 0.0, self.tf)
        y = (self.trajectory(tc.ravel()).T.reshape(*t.shape, 4) if t.size
             else np.zeros((*t.shape, 4)))
        moving = ((t >= 0.0) & (t <= self.tf))[..., None]
        rest = np.where((t > self.tf)[..., None], self.theta_target, self.theta0)
        theta = np.where(moving, y[..., :2], rest)
        theta_dot = np.where(moving, y[..., 2:], 0.0)
        u = np.where(moving, self.torque_profile(tc), 0.0)
        theta_ddot = np.stack(self.arm.accelerations(
            theta[..., 1], theta_dot[..., 0], theta_dot[..., 1], u[..., 0], u[..., 1], xp=np),
            axis=-1)
        return theta, theta_dot, theta_ddot, u


def minimum_time_plan(model: ArmModel, maneuver: Maneuver) -> ReferencePlan:
    """The minimum-time maneuver as the plan of a reference (reference.ReferencePlan)."""
    planned = minimum_time_maneuver(model, maneuver)
    return ReferencePlan("minimum-time", None, planned.theta0, planned.theta_target,
                         np.array(planned.u_max), planned.theta0, maneuver.kp, maneuver.kv,
                         motion=planned)


def minimum_time_maneuver(model: ArmModel, maneuver: Maneuver) -> MinimumTimeManeuver:
    """The rigid arm's minimum-time maneuver from maneuver.initial_deg to maneuver.target_deg
    with torque peaks maneuver.eta_ddot_max and smoothing maneuver.delta. Cached: a rigid arm
    (its Eq. 1 constants) and maneuver are planned once. Raises MinimumTimeError if no
    maneuver is found that ends at the target at rest and is no slower than the joint
    reference (so the joint reference's tf bounds it: simulation.run_budget relies on that),
    ConfigError if there is no move or the maneuver would take longer than a run may
    simulate."""
    delta = maneuver.delta if maneuver.delta >= MIN_SMOOTHING_S else 0.0
    joint_tf = plan_reference(model, dataclasses.replace(maneuver, reference="joint")).tf
    return _planned(RigidArm.of(model), tuple(maneuver.initial_deg),
                    tuple(maneuver.target_deg), tuple(maneuver.eta_ddot_max), delta, joint_tf)


@dataclass(frozen=True)
class _Problem:
    """One rest-to-rest move of the rigid arm under smoothed bang-bang torques."""

    arm: RigidArm
    theta0: tuple[float, float]  # [rad]
    target: tuple[float, float]  # [rad]
    u_max: tuple[float, float]  # [N m]
    delta: float  # [s]


@dataclass(frozen=True)
class _Structure:
    """A switching structure: the sign of each joint's first bang and its number of switches.
    Its unknowns are p = [tf, joint 1's switch times, joint 2's switch times] [s]."""

    signs: tuple[int, int]
    counts: tuple[int, int]

    def unpack(self, p: np.ndarray) -> tuple[float, tuple[tuple[float, ...],
                                                         tuple[float, ...]]]:
        values = [float(v) for v in p]
        k = self.counts[0]
        return values[0], (tuple(values[1:1 + k]), tuple(values[1 + k:]))

    def ordering(self, delta: float) -> tuple[np.ndarray, np.ndarray]:
        """A, b of the linear constraints A p >= b: delta <= tau_1 <= ... <= tau_k <= tf -
        delta for each joint, under which the torques stay within their peaks."""
        rows, bounds = [], []
        first = 1
        for count in self.counts:
            for i in range(count + 1):
                row = np.zeros(1 + sum(self.counts))
                row[first + i if i < count else 0] += 1.0  # the later of two neighbours ...
                if i > 0:
                    row[first + i - 1] -= 1.0  # ... minus the earlier
                rows.append(row)
                bounds.append(delta if i in (0, count) else 0.0)
            first += count
        return np.array(rows), np.array(bounds)

    def ordered(self, p: np.ndarray, delta: float) -> np.ndarray:
        """p with each joint's switch times clipped into the ordering above (an optimiser
        meets its constraints only to a tolerance)."""
        q = np.array(p, dtype=float)
        first = 1
        for count in self.counts:
            earliest = delta
            for i in range(first, first + count):
                q[i] = earliest = min(max(q[i], earliest), q[0] - delta)
            first += count
        return q


@lru_cache(maxsize=64)
def _planned(arm: RigidArm, initial_deg: tuple[float, float], target_deg: tuple[float, float],
             u_max: tuple[float, float], delta: float, joint_tf: float) -> MinimumTimeManeuver:
    theta0 = (math.radians(initial_deg[0]), math.radians(initial_deg[1]))
    target = (math.radians(target_deg[0]), math.radians(target_deg[1]))
    problem = _Problem(arm, theta0, target, u_max, delta)
    found = _solutions(problem, four=False) or _solutions(problem, four=True)
    reason = "the optimiser did not converge for any switching structure"
    for _, structure, p in sorted(found, key=lambda f: f[0]):
        try:
            maneuver = _refined(problem, structure, p)
        except _FailedError:
            reason = "the refined maneuver diverged"
            continue
        end = maneuver.trajectory(maneuver.tf)
        miss = np.degrees(np.abs(end - np.array([*target, 0.0, 0.0])))
        if miss[:2].max() > TARGET_TOLERANCE_DEG or miss[2:].max() > REST_TOLERANCE_DEG_S:
            reason = (f"it ends {miss[:2].max():.3g} deg from the target, at "
                      f"{miss[2:].max():.3g} deg/s")
        elif maneuver.tf > joint_tf * (1 + 1e-9):  # (equal where the joint one is optimal)
            reason = (f"the fastest maneuver found (tf = {maneuver.tf:.4f} s) is slower than "
                      f"the joint reference (tf = {joint_tf:.4f} s)")
            break  # the others found are slower still
        else:  # the joint reference's tf is within MAX_DURATION_S (plan_reference checks)
            return maneuver
    raise MinimumTimeError((float(target_deg[0]), float(target_deg[1])), reason)


def _solutions(problem: _Problem, four: bool) -> list[tuple[float, _Structure, np.ndarray]]:
    """(tf, structure, p) of each candidate structure the optimiser solves."""
    found = []
    for structure, guess in _candidates(problem, four):
        p = _optimised(problem, structure, guess)
        if p is not None:
            found.append((float(p[0]), structure, p))
    return found


def _candidates(problem: _Problem, four: bool) -> list[tuple[_Structure, np.ndarray]]:
    """The switching structures to try, each with its initial p = [tf, switch times]: three
    switches (one joint switches once, the other twice; both ways round, with either first
    sign of the joint that switches twice), or four (each joint twice, every pair of first
    signs). The guess is the paper's linear problem, eta = M theta with M at the middle elbow
    angle and each axis a double integrator eta_i'' = u_i, with its times shortened."""
    theta0, target, u_max, delta = problem.theta0, problem.target, problem.u_max, problem.delta
    d_eta = problem.arm.mass_matrix((theta0[1] + target[1]) / 2) @ np.subtract(target, theta0)
    # The Eq. 4 move time of each axis (docs/model.md, Sec. 5); the slower one sets tf.
    tf = max(move_time(abs(d) / u, delta) for d, u in zip(d_eta, u_max, strict=True))
    # The linear problem leaves out how the other joint's reaction helps the slower one: the
    # optimum is shorter, so the guess starts from its times shortened.
    short = GUESS_SCALE * tf

    def twice(i: int, sign: int) -> list[float]:
        # Bangs a, tf/2 and tf/2 - a (signs +-+ times sign) cover sign u_max (2a - tf/2) tf/2.
        a = tf / 4 + sign * d_eta[i] / (u_max[i] * tf)
        a = min(max(GUESS_SCALE * a, delta), short / 2 - delta)
        return [a, a + short / 2]

    if four:
        return [(_Structure(signs, (2, 2)), np.array([short, *twice(0, signs[0]),
                                                      *twice(1, signs[1])]))
                for signs in ((1, 1), (1, -1), (-1, 1), (-1, -1))]
    toward = [1 if d >= 0 else -1 for d in d_eta]  # a joint that switches once starts so
    candidates = []
    for sign in (1, -1):  # and switches at tf/2
        candidates.append((_Structure((sign, toward[1]), (2, 1)),
                           np.array([short, *twice(0, sign), short / 2])))
        candidates.append((_Structure((toward[0], sign), (1, 2)),
                           np.array([short, short / 2, *twice(1, sign)])))
    return candidates


class _Shooting:
    """The terminal conditions of one structure as a function of p = [tf, switch times]:
    [theta(tf) - theta_f, theta'(tf) t_scale] [rad] from the RK4 shooting, and their Jacobian
    by forward differences (each perturbed shot restarts where its torques first differ)."""

    def __init__(self, problem: _Problem, structure: _Structure, t_scale: float) -> None:
        self.problem, self.structure, self.t_scale = problem, structure, t_scale
        self.goal = np.array([*problem.target, 0.0, 0.0])
        self.scale = np.array([1.0, 1.0, t_scale, t_scale])
        self._last: tuple[bytes, list[float], list, list[State]] | None = None

    def _segments(self, p: np.ndarray) -> tuple[list[float], list[tuple[Cubic, Cubic]]]:
        tf, switches = self.structure.unpack(p)
        pb = self.problem
        return torque_segments(tf, pb.delta, pb.u_max, self.structure.signs, switches)

    def _shot(self, p: np.ndarray) -> tuple[list[float], list, list[State]]:
        key = p.tobytes()
        if self._last is None or self._last[0] != key:
            breaks, cubics = self._segments(p)
            y0 = (*self.problem.theta0, 0.0, 0.0)
            self._last = (key, breaks, cubics, _shoot(self.problem.arm, y0, breaks, cubics))
        return self._last[1:]

    def residual(self, p: np.ndarray) -> np.ndarray:
        return (np.array(self._shot(p)[2][-1]) - self.goal) * self.scale

    def jacobian(self, p: np.ndarray) -> np.ndarray:
        breaks, cubics, states = self._shot(p)
        r = (np.array(states[-1]) - self.goal) * self.scale
        step = 1e-7 * self.t_scale
        columns = []
        for e in np.eye(len(p)):
            moved_breaks, moved_cubics = self._segments(p + step * e)
            first = 0  # the first segment whose torques differ
            while (first < min(len(cubics), len(moved_cubics))
                   and moved_breaks[first + 1] == breaks[first + 1]
                   and moved_cubics[first] == cubics[first]):
                first += 1
            end = _shoot(self.problem.arm, states[first], moved_breaks, moved_cubics, first)[-1]
            columns.append(((np.array(end) - self.goal) * self.scale - r) / step)
        return np.stack(columns, axis=1)


def _optimised(problem: _Problem, structure: _Structure, guess: np.ndarray) -> np.ndarray | None:
    """trust-constr from the guess: the smallest tf whose switch times bring the RK4-shot arm
    to rest at the target, the ordering constraints kept. With three switches the terminal
    conditions fix p locally, so it stops once they hold; with four it returns the feasible
    iterate of smallest tf. None if no iterate reaches the target."""
    from scipy.optimize import LinearConstraint, NonlinearConstraint, minimize

    shooting = _Shooting(problem, structure, guess[0] / 2)
    A, b = structure.ordering(problem.delta)
    n = len(guess)
    best: np.ndarray | None = None  # the feasible iterate of smallest tf
    iterations = 0

    def progress(p: np.ndarray, state: Any) -> bool:  # True stops trust-constr
        nonlocal best, iterations
        iterations += 1
        if state.constr_violation <= SOLVED_VIOLATION:  # terminal and ordering constraints
            if best is None or p[0] < best[0]:
                best = p.copy()
            return n == 4  # as many unknowns as terminal conditions: solved
        if best is None and iterations >= STALL_ITERATIONS and (
                state.constr_violation > STALL_VIOLATION):
            raise _FailedError  # far from the target still: this structure does not reach it
        return False

    # ValueError: math.cos of an infinite angle, after a wild step
    with contextlib.suppress(_FailedError, ValueError):
        minimize(lambda p: p[0], guess, jac=lambda p: np.eye(n)[0],
                 hess=lambda p: np.zeros((n, n)), method="trust-constr",
                 constraints=[NonlinearConstraint(shooting.residual, 0.0, 0.0,
                                                  jac=shooting.jacobian),
                              LinearConstraint(A, b, np.inf)],
                 callback=progress,
                 options={"maxiter": MAX_ITERATIONS, "gtol": 1e-9, "xtol": 1e-11,
                          # SVD: the constraint Jacobian may be singular on the way
                          "factorization_method": "SVDFactorization"})
    return None if best is None else structure.ordered(best, problem.delta)


def _refined(problem: _Problem, structure: _Structure, p: np.ndarray) -> MinimumTimeManeuver:
    """The maneuver of the optimiser's p, refined by Newton steps on the terminal conditions of
    the DOP853 trajectory (with the RK4 shooting's Jacobian at p), each kept in the ordering;
    the caller checks where it ends."""
    from scipy.interpolate import PPoly

    shooting = _Shooting(problem, structure, p[0] / 2)
    J = shooting.jacobian(p)
    for i in range(NEWTON_STEPS + 1):
        tf, switches = structure.unpack(p)
        breaks, cubics = torque_segments(tf, problem.delta, problem.u_max, structure.signs,
                                         switches)
        trajectory = _trajectory(problem.arm, problem.theta0, breaks, cubics)
        r = (trajectory(tf) - shooting.goal) * shooting.scale
        if np.max(np.abs(r)) <= NEWTON_TOL or i == NEWTON_STEPS:
            break
        p = structure.ordered(p - np.linalg.lstsq(J, r, rcond=None)[0], problem.delta)
    torque = PPoly(np.array([[c[::-1] for c in seg] for seg in cubics]).transpose(2, 0, 1),
                   np.array(breaks))
    return MinimumTimeManeuver(tf, problem.delta, problem.u_max, structure.signs, switches,
                               np.array(problem.theta0), np.array(problem.target), problem.arm,
                               torque, trajectory)
