"""The controllers: the paper's Liapunov controllers (Eqs. 9 and 21) and open loop.

Every control law is a known input w(t) plus linear feedback of the generalised coordinates,

    u = w(t) - Gq q - Gv q',

so the integrator needs only w at its stage times and the two (2, N) feedback matrices (the
real arm's motor limits, backlash, sampling and sensor noise act on this u: simulation.py). A
controller kind is one entry of CONTROL_LAWS and its choice in config.CONTROLLER_KINDS; what it
feeds back, which reference it follows and its known input are decided here and nowhere else.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import ControllerGains
from .integrator import GAUSS_C
from .model import ArmModel, kinetic_energy, potential_energy
from .reference import (
    Reference,
    ReferencePlan,
    check_reaches_target,
    integrate_reference,
    resting_angles,
)


@dataclass(frozen=True)
class ControlLaw:
    """What a controller kind does, as far as the simulation needs to know."""

    feedback: bool  # feeds back angles, rates and the root moment; False: u = u_ref
    holds_target: bool  # regulates to the target at rest (Eq. 9) instead of following the
    #                     planned reference maneuver


CONTROL_LAWS = {
    "tracking": ControlLaw(feedback=True, holds_target=False),  # Eq. 21
    "nontracking": ControlLaw(feedback=True, holds_target=True),  # Eq. 9
    "open-loop": ControlLaw(feedback=False, holds_target=False),  # u = u_ref
}


def control_law(gains: ControllerGains) -> ControlLaw:
    return CONTROL_LAWS[gains.kind]


def feedback_matrices(model: ArmModel, gains: ControllerGains) -> tuple[np.ndarray, np.ndarray]:
    """Gq, Gv (2, N) with u = w(t) - Gq q - Gv q' (Eqs. 9 and 21); zero without feedback."""
    N = model.n_coords
    Gq, Gv = np.zeros((2, N)), np.zeros((2, N))
    if control_law(gains).feedback:
        Gq[0, 0], Gv[0, 0] = gains.g11, gains.g12
        Gq[0] += gains.g13 * model.root_moment_row  # g13 (R_ref - R), R from strain gauges
        Gq[1], Gv[1] = gains.g21 * model.encoder_row, gains.g22 * model.encoder_row
    return Gq, Gv


def control_input(gains: ControllerGains, ref: Reference) -> np.ndarray:
    """The known part w(t) of the control law, (..., 2), from the reference it follows."""
    if not control_law(gains).feedback:
        return ref.torque
    # Eq. 21: u1 = u1ref + g11 (th1ref - th1) + g12 (th1ref' - th1') + g13 (Rref - R), etc.
    w1 = (ref.torque[..., 0] + gains.g11 * ref.theta[..., 0] + gains.g12 * ref.theta_dot[..., 0]
          + gains.g13 * ref.root_moment)
    w2 = ref.torque[..., 1] + gains.g21 * ref.theta[..., 1] + gains.g22 * ref.theta_dot[..., 1]
    return np.stack([w1, w2], axis=-1)


def noise_torque(gains: ControllerGains, noise: np.ndarray) -> np.ndarray:
    """(..., 2) what sensor noise (..., 5) adds to the commanded torques: the feedback of
    the measured (true + noise) angles, rates and root moment (Eqs. 9 and 21), a known input."""
    if not control_law(gains).feedback:
        return np.zeros((*noise.shape[:-1], 2))
    return -np.stack([gains.g11 * noise[..., 0] + gains.g12 * noise[..., 2]
                      + gains.g13 * noise[..., 4],
                      gains.g21 * noise[..., 1] + gains.g22 * noise[..., 3]], axis=-1)


def held_reference(target: np.ndarray, t: np.ndarray) -> Reference:
    """Eq. 9's reference: the target, at rest, with u_ref = R_ref = 0."""
    zeros = np.zeros((*t.shape, 2))
    return Reference(t, zeros + target, zeros, zeros, zeros, np.zeros(t.shape))


def followed_reference(model: ArmModel, gains: ControllerGains, plan: ReferencePlan, h: float,
                       n_steps: int, every: int = 1) -> tuple[Reference, Reference]:
    """The reference the controller follows at the step times k h of every `every`-th step
    (n_steps / every + 1,) and at the integrator's stage times (n_steps, 2), as
    integrate_reference gives them. A planned maneuver is checked to come to rest at the
    target (UnreachableTargetError if not)."""
    if control_law(gains).holds_target:
        return (held_reference(plan.theta_target, h * every * np.arange(n_steps // every + 1)),
                held_reference(plan.theta_target, h * (np.arange(n_steps)[:, None] + GAUSS_C)))
    steps, stages = integrate_reference(model, plan, h, n_steps, every)
    # Follow the reference past the run until it rests, to check where it ends.
    check_reaches_target(plan, resting_angles(model, plan, steps.t[-1], steps.theta[-1],
                                              steps.theta_dot[-1]))
    return steps, stages


def liapunov(model: ArmModel, gains: ControllerGains, q: np.ndarray, q_dot: np.ndarray,
             theta_ref: np.ndarray, theta_ref_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """U (docs/model.md's normalisation: a1 = 1, a2 = a3 = a4 = 1 - g13, b1 = g11,
    b2 = a2 g21) and its dissipation g12 de1'^2 + a2 g22 de2'^2, for arrays with time on
    axis 0."""
    a2 = 1.0 - gains.g13
    hub = model.params.link1.hub_inertia
    dq = q_dot.copy()
    dq[:, 0] -= theta_ref_dot[:, 0]  # column by column: the reference's (T, 2) arrays are
    dq[:, 1] -= theta_ref_dot[:, 1]  # views with rows apart, slow to subtract as a whole
    e1 = q[:, 0] - theta_ref[:, 0]
    e2 = q @ model.encoder_row - theta_ref[:, 1]
    structure = kinetic_energy(model, q, dq)
    hub_kinetic = 0.5 * hub * dq[:, 0] ** 2
    U = (hub_kinetic + a2 * (structure - hub_kinetic + potential_energy(model, q))
         + 0.5 * gains.g11 * e1**2 + 0.5 * a2 * gains.g21 * e2**2)
    de2 = q_dot @ model.encoder_row - theta_ref_dot[:, 1]
    dissipation = gains.g12 * dq[:, 0] ** 2 + a2 * gains.g22 * de2**2
    return U, dissipation


def liapunov_warnings(gains: ControllerGains, t: np.ndarray, U: np.ndarray,
                      tf: float) -> list[str]:
    """A warning if U, which a dissipative controller only lowers once the reference is at
    rest, rises after the maneuver (U means nothing without feedback)."""
    after = t >= tf
    if not control_law(gains).feedback or not np.any(after):
        return []
    U_after = U[after]
    if np.max(U_after) > U_after[0] * 1.01 + 1e-12:
        return ["U rises after the maneuver ends (root-moment feedback g13 feeds energy in): "
                "the controller is not dissipative here"]
    return []
