"""The rigid arm's torque-limited minimum-time maneuver, found by optimising switch times.

The paper closes (Sec. VI) with "determining true minimum-time reference maneuvers based on
optimizing switch times deserves attention". This module does it for the rigid arm of Eq. 1:

    M(theta) theta'' + N(theta, theta') = u,      |u_i(t)| <= u_max,i  (maneuver.eta_ddot_max)

from rest at theta0 (t = 0) to rest at the target (t = tf), with tf as small as possible.

Switching structures. By Pontryagin's principle the optimal torques are bang-bang. With M
constant and N = 0 the problem is the paper's linear one: eta = M theta obeys eta'' = u
(Eqs. 2-3), the axis with the longer bang-bang move sets tf and switches once, at tf/2, and the
other axis has time to spare. On the real arm the coupling decides how that axis spends it.
The four terminal conditions theta(tf) = theta_f, theta'(tf) = 0 need at least three switch
times besides tf. A structure is the sign of each joint's first bang and its number of
switches, here at most MAX_SWITCHES a joint.

Smoothing. As Eq. 4 smooths the paper's profile, each joint's torque rises from 0 over
[0, delta], turns over [tau - delta, tau + delta] at each switch tau, and falls back to 0 over
[tf - delta, tf], all with Eq. 4's cubics (integrator.bang_bang_segments). The optimiser works
on this smoothed profile, so the smoothed maneuver itself ends at rest at the target. Written as
a sum of cubic steps (rise +1, turns -2, +2, ..., fall +1, times the first bang's sign), the
torque stays within +-u_max for every delta <= tau_1 <= ... <= tau_k <= tf - delta: the steps
are then ordered, and an alternating sum of ordered steps in [0, 1] with these weights lies in
[-1, 1]. Where two switches are closer than 2 delta their turns overlap and the torque turns
back before it reaches its limit; two equal switches cancel, and a first switch at delta leaves
the first bang a blip. So with smoothing a structure's optimum often sits on these bounds, and
which structure wins changes with delta.

Search. Without smoothing (delta = 0) the three-switch structures (one joint switches once, the
other twice, both ways round, either first sign of the joint that switches twice) and the four
with two switches on each joint are solved from the linear problem's switch times, continued
from a small move (a quarter of the way, where the linear problem holds) to the whole one.
Each solution is then embedded, unchanged, in the structures one or two switches richer: the
first bang of a joint split off (a zero-length bang of the other sign in front), a zero-length
bang added at the end, two equal switches inserted in a bang. At delta = 0 these are the same
maneuver; with smoothing they differ, and each is continued from delta = 0 to the maneuver's
delta over a fixed grid of smoothing times (every step from the same neighbours, so a plan
does not depend on what was planned before), those more than PRUNE slower than the fastest
dropped at each grid point. The fastest at delta wins. Like any local optimisation, it is not
proven globally fastest; the joint reference, which meets the same torque limits, bounds it
(tests/test_minimum_time.py checks that it is never slower, and that tf grows with delta).

Optimiser (one structure at one delta). The unknowns are p = [tf, switch times]. The terminal
conditions F(p) = [theta(tf) - theta_f, theta'(tf) t_scale] = 0 come from RK4 shooting with a
fixed number of steps per profile segment (integrator.BangBangShooting, compiled), so F is smooth
in p, with its Jacobian by forward differences. Every iterate solves F = 0 (Gauss-Newton onto
it, the minimum-norm step kept within the ordering) and tf is lowered along that solution set:
the projected gradient with Barzilai-Borwein steps, an ordering bound added as it is met and
released when its multiplier says tf falls off it. A structure with as many free unknowns as
terminal conditions has isolated solutions, and the search stops at once. Newton steps then
refine the winner on a finer integration of the same maneuver (RK4 steps of at most
MANEUVER_STEP_S), whose states, interpolated by quintic Hermite polynomials, are the
maneuver.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import lru_cache
from itertools import pairwise
from types import ModuleType
from typing import Any

import numpy as np

from .config import Maneuver
from .integrator import BangBangShooting, bang_bang_torques, rigid_trajectory
from .model import ArmModel
from .reference import (
    MIN_SMOOTHING_S,
    ReferencePlan,
    UnreachableTargetError,
    move_time,
    plan_reference,
)

TARGET_TOLERANCE_DEG = 0.01  # the maneuver must end this close to the target [deg]
REST_TOLERANCE_DEG_S = 0.01  # and this close to rest [deg/s]
MAX_SWITCHES = 3  # per joint
RK4_STEPS = 8  # fixed RK4 steps per profile segment in the optimiser's shooting
FD_STEP = 1e-7  # forward-difference step of the Jacobian, times t_scale [s]
FEASIBLE = 1e-10  # [rad] terminal error (rates times t_scale) at which F = 0 is solved
AT_BOUND = 1e-12  # [s] an ordering bound this close is met
ZERO_LENGTH = 1e-7  # a bang this short, times tf, is none (_reduced)
NEWTON_ITERATIONS = 20  # Levenberg-Marquardt iterations onto F = 0, at most
VERTEX_ITERATIONS = 5  # Newton iterations of a continuation step at a vertex, at most
DESCENT_ITERATIONS = 40  # steps lowering tf, at most
BACKTRACKS = 4  # shorter steps tried (a quarter each) before a descent gives up
DESCENT_TOL = 1e-12  # a descent stops where a step would lower tf by less than this, times tf
HOMOTOPY = (0.25, 0.5, 0.75, 1.0)  # the delta = 0 move, s^2 of the way to the target
GRID_GROWTH = 1.2  # the continuation's smoothing times: delta_j = tf0 / 4 (1.2^j - 1)
PRUNE = 0.5  # a candidate this much slower than the fastest is dropped
MANEUVER_STEP_S = 1e-3  # the maneuver's RK4 steps, at most [s]
NEWTON_STEPS = 6  # at most, refining the switch times on the maneuver's integration
NEWTON_TOL = 1e-11  # [rad] terminal error at which the refinement stops


class MinimumTimeError(UnreachableTargetError):
    """No minimum-time maneuver to the target was found: the search found none, its maneuver
    misses the target, or it is slower than the joint reference. `target_deg` is the target
    [deg], `reason` what failed."""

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
        [rad], the joint rates w [rad/s] and the torques u [N m]: floats with xp = math,
        arrays with xp = numpy."""
        c, s = xp.cos(theta2), xp.sin(theta2)
        m11, m12 = self.m11 + 2 * self.k * c, self.m12 + self.k * c
        f1 = u1 + self.k * s * (2 * w1 + w2) * w2  # u - N
        f2 = u2 - self.k * s * w1 * w1
        det = m11 * self.m22 - m12 * m12
        return (self.m22 * f1 - m12 * f2) / det, (m11 * f2 - m12 * f1) / det

    @property
    def constants(self) -> np.ndarray:
        """[m11, m12, m22, k], as the compiled kernels take them."""
        return np.array([self.m11, self.m12, self.m22, self.k])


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
    breaks: np.ndarray = field(repr=False)  # (n + 1,) the torque's breakpoints, 0 to tf [s]
    cubics: np.ndarray = field(repr=False)  # (n, 2, 4) each joint's torque between them, in
    #                                         powers 0..3 of t - breaks[j] [N m]
    times: np.ndarray = field(repr=False)  # (m + 1,) the integration's steps, 0 to tf [s]
    states: np.ndarray = field(repr=False)  # (m + 1, 6) [theta, theta', theta''] at them,
    #                                         theta'' under the torque of the step starting there
    step_end_accelerations: np.ndarray = field(repr=False)  # (m, 2) theta'' at each step's end

    def torques(self, t: np.ndarray) -> np.ndarray:
        """u(t) [N m] at times t in [0, tf] (any shape), (..., 2)."""
        j = np.clip(np.searchsorted(self.breaks, t, side="right") - 1, 0, len(self.cubics) - 1)
        s = (t - self.breaks[j])[..., None]
        c = self.cubics[j]
        return c[..., 0] + s * (c[..., 1] + s * (c[..., 2] + s * c[..., 3]))

    def at(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                  np.ndarray]:
        """(theta [rad], theta' [rad/s], theta'' [rad/s^2], u [N m]) at times t of any shape,
        each (..., 2). At rest at theta0 before t = 0 and at the target after tf. theta and
        theta' are the quintic Hermite polynomial through the integration's steps (their
        [theta, theta', theta'']), theta'' is M^-1 (u - N) (Eq. 1)."""
        t = np.asarray(t, dtype=float)
        tc = np.clip(t, 0.0, self.tf)
        i = np.clip(np.searchsorted(self.times, tc, side="right") - 1, 0, len(self.times) - 2)
        h = (self.times[i + 1] - self.times[i])[..., None]
        s = (tc - self.times[i])[..., None] / h
        start, end = self.states[i], self.states[i + 1]
        values = (start[..., :2], h * start[..., 2:4], h * h * start[..., 4:],
                  end[..., :2], h * end[..., 2:4], h * h * self.step_end_accelerations[i])
        s2, s3 = s * s, s * s * s
        basis = (1 - s3 * (10 - 15 * s + 6 * s2), s - s3 * (6 - 8 * s + 3 * s2),
                 0.5 * (s2 - s3 * (3 - 3 * s + s2)), s3 * (10 - 15 * s + 6 * s2),
                 -s3 * (4 - 7 * s + 3 * s2), 0.5 * s3 * (1 - 2 * s + s2))
        slopes = (-s2 * (30 - 60 * s + 30 * s2), 1 - s2 * (18 - 32 * s + 15 * s2),
                  s - s2 * (4.5 - 6 * s + 2.5 * s2), s2 * (30 - 60 * s + 30 * s2),
                  -s2 * (12 - 28 * s + 15 * s2), s2 * (1.5 - 4 * s + 2.5 * s2))
        theta = sum(b * v for b, v in zip(basis, values, strict=True))
        theta_dot = sum(b * v for b, v in zip(slopes, values, strict=True)) / h
        moving = ((t >= 0.0) & (t <= self.tf))[..., None]
        rest = np.where((t > self.tf)[..., None], self.theta_target, self.theta0)
        theta = np.where(moving, theta, rest)
        theta_dot = np.where(moving, theta_dot, 0.0)
        u = np.where(moving, self.torques(tc), 0.0)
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
    (its Eq. 1 constants) and maneuver are planned once, and the search's continuation is kept
    per arm and move for the next smoothing times. Raises MinimumTimeError if no maneuver is
    found that ends at the target at rest and is no slower than the joint reference (so the
    joint reference's tf bounds it: simulation.run_budget relies on that), ConfigError if
    there is no move or the maneuver would take longer than a run may simulate."""
    delta = maneuver.delta if maneuver.delta >= MIN_SMOOTHING_S else 0.0
    joint_tf = plan_reference(model, dataclasses.replace(maneuver, reference="joint")).tf
    return _planned(RigidArm.of(model), tuple(maneuver.initial_deg),
                    tuple(maneuver.target_deg), tuple(maneuver.eta_ddot_max), delta, joint_tf)


def continuation_steps(model: ArmModel, maneuver: Maneuver) -> float:
    """The continuation's smoothing steps from delta = 0 to maneuver.delta (GRID_GROWTH),
    estimated from the linear problem's tf instead of the one planned: what the time of a new
    minimum-time plan grows with (simulation.run_budget costs it so). Nothing is planned."""
    delta = maneuver.delta if maneuver.delta >= MIN_SMOOTHING_S else 0.0
    problem = _Problem.of(RigidArm.of(model), tuple(maneuver.initial_deg),
                          tuple(maneuver.target_deg), tuple(maneuver.eta_ddot_max))
    if not problem.t_scale > 0:  # no move (plan_reference refuses it)
        return 0.0
    return _steps_to(delta, 2 * problem.t_scale)


@lru_cache(maxsize=64)
def _planned(arm: RigidArm, initial_deg: tuple[float, float], target_deg: tuple[float, float],
             u_max: tuple[float, float], delta: float, joint_tf: float) -> MinimumTimeManeuver:
    problem = _Problem.of(arm, initial_deg, target_deg, u_max)
    candidates = sorted(_candidates_at(problem, delta), key=lambda c: c.p[0])
    reason = "the search found no maneuver for any switching structure"
    for candidate in candidates:
        maneuver = _maneuver(problem, delta, candidate)
        if maneuver is None:
            reason = "the refined maneuver diverged"
            continue
        end = maneuver.states[-1, :4]
        miss = np.degrees(np.abs(end - problem.goal))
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


# Structures and the terminal conditions ----------------------------------------------------


@dataclass(frozen=True)
class _Problem:
    """One rest-to-rest move of the rigid arm under smoothed bang-bang torques. t_scale [s]
    weighs the terminal rates against the angles: half the linear problem's tf."""

    arm: RigidArm
    theta0: tuple[float, float]  # [rad]
    target: tuple[float, float]  # [rad]
    u_max: tuple[float, float]  # [N m]
    t_scale: float  # [s]

    @staticmethod
    def of(arm: RigidArm, initial_deg: tuple[float, float], target_deg: tuple[float, float],
           u_max: tuple[float, float]) -> _Problem:
        theta0 = (math.radians(initial_deg[0]), math.radians(initial_deg[1]))
        target = (math.radians(target_deg[0]), math.radians(target_deg[1]))
        d_eta = arm.mass_matrix((theta0[1] + target[1]) / 2) @ np.subtract(target, theta0)
        tf = max(move_time(abs(d) / u, 0.0) for d, u in zip(d_eta, u_max, strict=True))
        return _Problem(arm, theta0, target, u_max, tf / 2)

    @property
    def goal(self) -> np.ndarray:
        """[theta_f, 0, 0] [rad, rad/s]."""
        return np.array([*self.target, 0.0, 0.0])

    def part_way(self, s: float) -> _Problem:
        """The move s^2 of the way to the target (its linear problem's tf is s times this
        one's)."""
        target = tuple(a + s * s * (b - a) for a, b in zip(self.theta0, self.target,
                                                           strict=True))
        return dataclasses.replace(self, target=target, t_scale=s * self.t_scale)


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

    def ordering(self, delta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A, b of the linear constraints A p >= b: delta <= tau_1 <= ... <= tau_k <= tf -
        delta for each joint, under which the torques stay within their peaks, and db/d delta
        (1 for the bounds at delta)."""
        return _ordering(self.counts, delta)

    def ordered(self, p: np.ndarray, delta: float) -> np.ndarray:
        """p with each joint's switch times clipped into the ordering above."""
        q = np.array(p, dtype=float)
        first = 1
        for count in self.counts:
            earliest = delta
            for i in range(first, first + count):
                q[i] = earliest = min(max(q[i], earliest), q[0] - delta)
            first += count
        return q

    def richer(self, p: np.ndarray) -> list[tuple[_Structure, np.ndarray]]:
        """The same maneuver without smoothing (delta = 0) in each structure one or two
        switches richer (at most MAX_SWITCHES a joint): a joint's first bang split off (a
        zero-length bang of the other sign in front), a zero-length bang added at its end, or
        two equal switches in the middle of one of its bangs."""
        tf, switches = self.unpack(p)
        found = []
        for joint in (0, 1):
            own = switches[joint]
            flipped = tuple(-sign if j == joint else sign for j, sign in enumerate(self.signs))
            options = [(flipped, (0.0, *own)), (self.signs, (*own, tf))]
            for i, (a, b) in enumerate(pairwise((0.0, *own, tf))):
                options.append((self.signs, (*own[:i], (a + b) / 2, (a + b) / 2, *own[i:])))
            for signs, new in options:
                if len(new) <= MAX_SWITCHES:
                    both = (new, switches[1]) if joint == 0 else (switches[0], new)
                    found.append((_Structure((signs[0], signs[1]), (len(both[0]), len(both[1]))),
                                  np.array([tf, *both[0], *both[1]])))
        return found


@lru_cache(maxsize=1024)
def _ordering(counts: tuple[int, int], delta: float) -> tuple[np.ndarray, np.ndarray,
                                                              np.ndarray]:
    rows, bounds, slopes = [], [], []
    first = 1
    for count in counts:
        for i in range(count + 1):
            row = np.zeros(1 + sum(counts))
            row[first + i if i < count else 0] += 1.0  # the later of two neighbours ...
            if i > 0:
                row[first + i - 1] -= 1.0  # ... minus the earlier
            rows.append(row)
            at_delta = i in (0, count)
            bounds.append(delta if at_delta else 0.0)
            slopes.append(1.0 if at_delta else 0.0)
        first += count
    return np.array(rows), np.array(bounds), np.array(slopes)


class _Shooting:
    """The terminal conditions of one structure at one smoothing time as a function of p:
    F(p) = [theta(tf) - theta_f, theta'(tf) t_scale] [rad] from the compiled RK4 shooting
    (integrator.BangBangShooting), with their Jacobian dF/dp and dF/d delta."""

    def __init__(self, problem: _Problem, structure: _Structure, delta: float) -> None:
        self.problem, self.structure, self.delta = problem, structure, delta
        self.scale = np.array([1.0, 1.0, problem.t_scale, problem.t_scale])
        self.y0 = np.array([*problem.theta0, 0.0, 0.0])
        self.kernel = BangBangShooting(
            1 + sum(structure.counts), structure.counts[0],
            np.array(structure.signs, dtype=float), delta, np.array(problem.u_max), self.y0,
            problem.arm.constants, problem.goal, self.scale, RK4_STEPS,
            FD_STEP * problem.t_scale, len(structure.ordering(delta)[1]))

    def __call__(self, p: np.ndarray, jacobian: bool = True,
                 by_delta: bool = False) -> tuple[np.ndarray, Any, Any]:
        """(F, dF/dp or None, dF/d delta or None); F is NaN where the shooting diverged."""
        return self.kernel(p, jacobian, by_delta)

    def solved(self, p: np.ndarray, hold_met: bool = False,
               iterations: int | None = None) -> tuple[np.ndarray, np.ndarray,
                                                      np.ndarray] | None:
        """(p, F, dF/dp) with F(p) = 0 by Levenberg-Marquardt from p within the ordering
        (integrator.BangBangShooting.solve), or None if it does not converge."""
        A, b, _ = self.structure.ordering(self.delta)
        return self.kernel.solve(p, A, b, NEWTON_ITERATIONS if iterations is None
                                 else iterations, FEASIBLE, AT_BOUND, hold_met)


# The optimiser -----------------------------------------------------------------------------


def _minimum_norm(K: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """y with K K^T y = rhs (then K^T y is the minimum-norm solution of K x = rhs); a least-
    squares y where K K^T is singular."""
    try:
        y = np.linalg.solve(K @ K.T, rhs)
    except np.linalg.LinAlgError:
        y = np.full(len(rhs), np.nan)
    if not np.all(np.isfinite(y)) or np.max(np.abs(K @ (K.T @ y) - rhs)) > 1e-8 * (
            1.0 + np.max(np.abs(rhs))):
        y = np.linalg.lstsq(K @ K.T, rhs, rcond=None)[0]
    return y


def _met(A: np.ndarray, b: np.ndarray, p: np.ndarray) -> list[int]:
    """The ordering bounds that p meets."""
    return [int(i) for i in np.flatnonzero(A @ p - b <= AT_BOUND * (1.0 + p[0]))]


def _longest_step(A: np.ndarray, b: np.ndarray, p: np.ndarray, d: np.ndarray,
                  met: list[int]) -> float:
    """The largest fraction (at most 1) of the step d that keeps p within the bounds it does
    not meet."""
    rate = A @ d
    stopping = rate < -1e-12 * np.max(np.abs(d))
    stopping[met] = False
    if not stopping.any():
        return 1.0
    return min(1.0, float(np.min(np.maximum(A[stopping] @ p - b[stopping], 0.0)
                                 / -rate[stopping])))


def _optimised(shooting: _Shooting, p: np.ndarray) -> np.ndarray | None:
    """The smallest tf on F = 0 from p (module docstring): every iterate solves F = 0; None
    if p cannot be brought onto it."""
    solved = shooting.solved(p)
    if solved is None:
        return None
    p, _, J = solved
    A, b, _ = shooting.structure.ordering(shooting.delta)
    tf_axis = np.eye(len(p))[0]
    previous: tuple[np.ndarray, np.ndarray] | None = None  # the last step and gradient
    for _ in range(DESCENT_ITERATIONS):
        met = _met(A, b, p)
        while True:  # tf's gradient projected on F = 0 and the bounds met
            K = np.vstack([J, A[met]])
            y = _minimum_norm(K, K @ tf_axis)
            gradient = tf_axis - K.T @ y
            multipliers = y[4:]
            if np.max(np.abs(gradient)) > 1e-10 or not met or multipliers.min() >= -1e-10:
                break
            met.pop(int(np.argmin(multipliers)))  # tf falls off this bound
        if np.max(np.abs(gradient)) <= 1e-10:
            return p  # a Karush-Kuhn-Tucker point
        largest = 0.05 * p[0] / np.max(np.abs(gradient))  # a tf change of 5 % at most
        alpha = largest
        if previous is not None:  # Barzilai-Borwein
            step, change = previous[0], gradient - previous[1]
            if step @ change > 0:
                alpha = min(largest, (step @ step) / (step @ change))
        for _ in range(BACKTRACKS):
            fraction = _longest_step(A, b, p, -alpha * gradient, met)
            predicted = fraction * alpha * (gradient @ gradient)  # tf's first-order decrease
            if predicted < DESCENT_TOL * p[0]:
                return p  # converged
            moved = shooting.solved(p - fraction * alpha * gradient)
            if moved is not None and moved[0][0] < p[0] - 1e-4 * predicted:
                break
            alpha /= 4
        else:
            return p  # no lower tf nearby
        previous = (moved[0] - p, gradient)
        p, J = moved[0], moved[2]
    return p


def _tangent(shooting: _Shooting, p: np.ndarray, dF: np.ndarray,
             db: np.ndarray) -> np.ndarray:
    """dp/dc along F(p, c) = 0 with the bounds met held, from dF/dc and db/dc of a parameter
    c of the problem (the minimum-norm one)."""
    A, b, _ = shooting.structure.ordering(shooting.delta)
    met = _met(A, b, p)
    _, J, _ = shooting(p)
    K = np.vstack([J, A[met]])
    return K.T @ _minimum_norm(K, np.concatenate([-dF, db[met]]))


# The search ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Candidate:
    """A structure and its optimised p at some smoothing time."""

    structure: _Structure
    p: tuple[float, ...]

    def same_as(self, other: _Candidate) -> bool:
        return self.structure == other.structure and np.allclose(self.p, other.p, rtol=0,
                                                                 atol=1e-9)


def _linear_guesses(problem: _Problem) -> list[tuple[_Structure, np.ndarray]]:
    """The structures the search starts from, each with the switch times of the paper's linear
    problem (eta = M theta with M at the middle elbow angle, each axis a double integrator
    eta_i'' = u_i): three switches (one joint switches once, the other twice; both ways round,
    with either first sign of the joint that switches twice), and two on each joint (every
    pair of first signs)."""
    theta0, target, u_max = problem.theta0, problem.target, problem.u_max
    d_eta = problem.arm.mass_matrix((theta0[1] + target[1]) / 2) @ np.subtract(target, theta0)
    tf = max(move_time(abs(d) / u, 0.0) for d, u in zip(d_eta, u_max, strict=True))

    def twice(i: int, sign: int) -> list[float]:
        # Bangs a, tf/2 and tf/2 - a (signs +-+ times sign) cover sign u_max (2a - tf/2) tf/2.
        a = min(max(tf / 4 + sign * d_eta[i] / (u_max[i] * tf), 0.0), tf / 2)
        return [a, a + tf / 2]

    toward = [1 if d >= 0 else -1 for d in d_eta]  # a joint that switches once starts so
    guesses = []
    for sign in (1, -1):  # and switches at tf/2
        guesses.append((_Structure((sign, toward[1]), (2, 1)),
                        np.array([tf, *twice(0, sign), tf / 2])))
        guesses.append((_Structure((toward[0], sign), (1, 2)),
                        np.array([tf, tf / 2, *twice(1, sign)])))
    for signs in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        guesses.append((_Structure(signs, (2, 2)),
                        np.array([tf, *twice(0, signs[0]), *twice(1, signs[1])])))
    return guesses


def _without_smoothing(problem: _Problem, structure: _Structure,
                       guess: np.ndarray) -> np.ndarray | None:
    """The structure's optimised p at delta = 0, continued from the linear problem's guess
    on the move HOMOTOPY[0]^2 of the way to the target (where the linear problem holds; p
    grows as s does) to the whole move; None where it is lost."""
    p = HOMOTOPY[0] * guess
    reached = None
    for s in HOMOTOPY:
        if reached is not None:  # predictor: dp/ds at the previous s
            previous = _Shooting(problem.part_way(reached), structure, 0.0)
            move = -2 * reached * (np.array(problem.target) - problem.theta0)
            dF = np.concatenate([move, [0.0, 0.0]])
            p = p + (s - reached) * _tangent(previous, p, dF, np.zeros(len(
                structure.ordering(0.0)[1])))
        p = _optimised(_Shooting(problem.part_way(s), structure, 0.0), p)
        if p is None:
            return None
        reached = s
    return p


@lru_cache(maxsize=64)
def _start(problem: _Problem) -> tuple[_Candidate, ...]:
    """The candidates at delta = 0: each distinct maneuver the structures reach, in its
    simplest structure (_reduced), and the same maneuver in the richer structures
    (_Structure.richer), optimised there, within PRUNE of the fastest."""
    reached: list[_Candidate] = []
    for structure, guess in _linear_guesses(problem):
        p = _without_smoothing(problem, structure, guess)
        if p is None:
            continue
        simplest = _reduced(structure, p)
        q = _optimised(_Shooting(problem, simplest.structure, 0.0), np.array(simplest.p))
        if q is not None:
            candidate = _Candidate(simplest.structure, tuple(q))
            if not any(candidate.same_as(other) for other in reached):
                reached.append(candidate)
    found = list(reached)
    for candidate in reached:
        for richer, q in candidate.structure.richer(np.array(candidate.p)):
            optimised = _optimised(_Shooting(problem, richer, 0.0), q)
            if optimised is not None:
                found.append(_Candidate(richer, tuple(optimised)))
    return _fastest(found)


def _reduced(structure: _Structure, p: np.ndarray) -> _Candidate:
    """The maneuver of p without smoothing (delta = 0) in its simplest structure: two equal
    switches removed (their turns cancel), a zero-length first bang removed (the next one
    starts the joint, of the other sign), a zero-length last bang removed."""
    tf, switches = structure.unpack(p)
    signs, simplest = list(structure.signs), []
    short = ZERO_LENGTH * tf
    for joint, own in enumerate(switches):
        times = list(own)
        changed = True
        while changed:
            changed = False
            for i in range(len(times) - 1):
                if times[i + 1] - times[i] <= short:
                    del times[i:i + 2]
                    changed = True
                    break
            if times and times[0] <= short:
                del times[0]
                signs[joint] = -signs[joint]
                changed = True
            if times and tf - times[-1] <= short:
                del times[-1]
                changed = True
        simplest.append(tuple(times))
    return _Candidate(_Structure((signs[0], signs[1]), (len(simplest[0]), len(simplest[1]))),
                      (tf, *simplest[0], *simplest[1]))


def _fastest(found: list[_Candidate]) -> tuple[_Candidate, ...]:
    """The candidates within PRUNE of the fastest, fastest first, each once."""
    kept: list[_Candidate] = []
    for candidate in sorted(found, key=lambda c: c.p[0]):
        if kept and candidate.p[0] > (1 + PRUNE) * kept[0].p[0]:
            break
        if not any(candidate.same_as(other) for other in kept):
            kept.append(candidate)
    return tuple(kept)


def _steps_to(delta: float, tf0: float) -> float:
    """j with _grid's delta_j = delta, for a fastest tf without smoothing tf0 (not rounded)."""
    return math.log1p(4 * delta / tf0) / math.log(GRID_GROWTH)


def _grid(problem: _Problem, j: int) -> float:
    """The continuation's j-th smoothing time [s]: delta_j = tf0/4 (GRID_GROWTH^j - 1), tf0
    the fastest tf without smoothing (steps of about a fifth of tf/4 in tf's scale)."""
    return _start(problem)[0].p[0] / 4 * (GRID_GROWTH**j - 1) if j else 0.0


@lru_cache(maxsize=512)
def _candidates_on_grid(problem: _Problem, j: int) -> tuple[_Candidate, ...]:
    """The candidates at the grid's j-th smoothing time, continued from the (j-1)-th."""
    if j == 0:
        return _start(problem)
    return _continued(problem, _candidates_on_grid(problem, j - 1), _grid(problem, j - 1),
                      _grid(problem, j))


def _candidates_at(problem: _Problem, delta: float) -> tuple[_Candidate, ...]:
    """The candidates at delta: continued from the grid's last smoothing time before it."""
    if not _start(problem):
        return ()
    j = int(_steps_to(delta, _start(problem)[0].p[0]) + 1e-9)
    while _grid(problem, j + 1) <= delta:  # (rounding in the logarithm)
        j += 1
    if delta == _grid(problem, j):
        return _candidates_on_grid(problem, j)
    return _continued(problem, _candidates_on_grid(problem, j), _grid(problem, j), delta)


def _continued(problem: _Problem, candidates: tuple[_Candidate, ...], start: float,
               end: float) -> tuple[_Candidate, ...]:
    """The candidates continued from smoothing time `start` to `end`, those lost dropped."""
    found = []
    for candidate in candidates:
        p = _stepped(problem, candidate.structure, np.array(candidate.p), start, end, depth=2)
        if p is not None:
            found.append(_Candidate(candidate.structure, tuple(p)))
    return _fastest(found)


def _stepped(problem: _Problem, structure: _Structure, p: np.ndarray, start: float,
             end: float, depth: int) -> np.ndarray | None:
    """p optimised at delta = end from its optimum at `start`: the tangent predicts, the
    optimiser corrects (Newton alone where the bounds met and F fix p, _vertex); a step that
    fails is split in two (depth times at most)."""
    _, J, dF = _Shooting(problem, structure, start)(p, by_delta=True)
    A, b, slopes = structure.ordering(start)
    met = _met(A, b, p)
    K = np.vstack([J, A[met]])
    predicted = p + (end - start) * (K.T @ _minimum_norm(K, np.concatenate([-dF,
                                                                              slopes[met]])))
    there = _Shooting(problem, structure, end)
    q = _vertex(there, predicted, met) if len(K) == len(p) else None
    if q is None:
        q = _optimised(there, predicted)
    if q is None and depth > 0:
        middle = (start + end) / 2
        half = _stepped(problem, structure, p, start, middle, depth - 1)
        q = None if half is None else _stepped(problem, structure, half, middle, end, depth - 1)
    return q


def _vertex(shooting: _Shooting, p: np.ndarray, met: list[int]) -> np.ndarray | None:
    """Newton on F = 0 with the bounds `met` held, where they fix p: the optimum if it keeps
    the other bounds and the multipliers of these are positive (tf falls off none), else
    None."""
    solved = shooting.solved(p, hold_met=True, iterations=VERTEX_ITERATIONS)
    if solved is None:
        return None
    p, _, J = solved
    A, b, _ = shooting.structure.ordering(shooting.delta)
    if _met(A, b, p) != met:
        return None
    try:
        multipliers = np.linalg.solve(np.vstack([J, A[met]]).T, np.eye(len(p))[0])[4:]
    except np.linalg.LinAlgError:
        return None
    return p if np.all(multipliers >= 0.0) else None


# The maneuver, refined ---------------------------------------------------------------------


def _maneuver(problem: _Problem, delta: float,
              candidate: _Candidate) -> MinimumTimeManeuver | None:
    """The candidate's maneuver, integrated with RK4 steps of at most MANEUVER_STEP_S and
    refined by Newton steps on where that integration ends (with the shooting's Jacobian at
    the candidate, the bounds it meets held); None if it diverged."""
    structure = candidate.structure
    shooting = _Shooting(problem, structure, delta)
    p = np.array(candidate.p)
    A, b, _ = structure.ordering(delta)
    met = _met(A, b, p)
    K = np.vstack([shooting(p)[1], A[met]])
    signs, u_max = np.array(structure.signs, dtype=float), np.array(problem.u_max)
    for i in range(NEWTON_STEPS + 1):
        breaks, cubics = bang_bang_torques(p, structure.counts[0], signs, delta, u_max)
        times, states, step_end = rigid_trajectory(breaks, cubics, shooting.y0,
                                                   problem.arm.constants, RK4_STEPS,
                                                   MANEUVER_STEP_S)
        if not np.all(np.isfinite(states[-1])):
            return None
        r = (states[-1, :4] - problem.goal) * shooting.scale
        if np.max(np.abs(r)) <= NEWTON_TOL or i == NEWTON_STEPS:
            break
        rhs = np.concatenate([-r, b[met] - A[met] @ p])
        p = structure.ordered(p + K.T @ _minimum_norm(K, rhs), delta)
    tf, switches = structure.unpack(p)
    return MinimumTimeManeuver(tf, delta, problem.u_max, structure.signs, switches,
                               np.array(problem.theta0), np.array(problem.target),
                               problem.arm, breaks, cubics, times, states, step_end)
