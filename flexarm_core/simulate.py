"""Simulate a configured maneuver: reference, controller and flexible arm, end to end."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .config import Config, ControllerGains
from .integrator import GAUSS_A, GAUSS_C, GAUSS_D, GAUSS_P, integrate_arm
from .model import (
    ArmModel,
    accelerations,
    build_model,
    mass_matrix,
    max_frequency,
    potential_energy,
    tip_deflections,
)
from .reference import (
    Reference,
    check_reaches_target,
    integrate_reference,
    plan_reference,
    resting_angles,
)
from .result import SimResult

# Integrator step: at most MAX_STEP, and omega_max h <= STEP_PHASE for the arm's fastest free
# vibration, but never below MIN_STEP (modes faster than STEP_PHASE / MIN_STEP, i.e. very
# stiff links, stay stable and undamped; only their phase drifts). Measured by bench/ on the
# paper arm: closed-loop joint angles within 6e-12 rad of a DOP853 rtol 1e-11 solution at
# h = 0.5 ms (1.5e-10 at 1 ms); T + V in 5 s of free motion within 7.8e-9 with 2 modes per link
# and 3.5e-8 with 4 at 0.5 ms, but 1.2e-7 at 1 ms: the free-vibration energy sets the step.
MAX_STEP = 5e-4  # [s]
MIN_STEP = 5e-5  # [s]
STEP_PHASE = 1.0


class SimulationError(RuntimeError):
    """The integrator could not continue (e.g. the arm left the model's range)."""


def time_grid(model: ArmModel, duration: float,
              sample_rate: float) -> tuple[float, int, int]:
    """(step h, number of steps, steps per output sample): h divides the sample period."""
    max_step = min(MAX_STEP, max(MIN_STEP, STEP_PHASE / max_frequency(model)))
    stride = max(1, math.ceil(1.0 / (sample_rate * max_step)))
    h = 1.0 / (sample_rate * stride)
    n_samples = max(1, math.ceil(duration * sample_rate - 1e-9))
    return h, n_samples * stride, stride


def feedback_matrices(model: ArmModel, gains: ControllerGains) -> tuple[np.ndarray, np.ndarray]:
    """Gq, Gv (2, N) with u = w(t) - Gq q - Gv q' (Eqs. 9 and 21); zero for open loop."""
    N = model.n_coords
    Gq, Gv = np.zeros((2, N)), np.zeros((2, N))
    if gains.kind != "open-loop":
        Gq[0, 0], Gv[0, 0] = gains.g11, gains.g12
        Gq[0] += gains.g13 * model.root_moment_row  # g13 (R_ref - R), R from strain gauges
        Gq[1], Gv[1] = gains.g21 * model.encoder_row, gains.g22 * model.encoder_row
    return Gq, Gv


def control_input(gains: ControllerGains, ref: Reference) -> np.ndarray:
    """The known part w(t) of the control law, (..., 2), from the reference it tracks."""
    if gains.kind == "open-loop":
        return ref.torque
    # Eq. 21: u1 = u1ref + g11 (th1ref - th1) + g12 (th1ref' - th1') + g13 (Rref - R), etc.
    w1 = (ref.torque[..., 0] + gains.g11 * ref.theta[..., 0] + gains.g12 * ref.theta_dot[..., 0]
          + gains.g13 * ref.root_moment)
    w2 = ref.torque[..., 1] + gains.g21 * ref.theta[..., 1] + gains.g22 * ref.theta_dot[..., 1]
    return np.stack([w1, w2], axis=-1)


def held_reference(target: np.ndarray, t: np.ndarray) -> Reference:
    """Eq. 9's reference: the target, at rest, with u_ref = R_ref = 0."""
    zeros = np.zeros((*t.shape, 2))
    return Reference(t, zeros + target, zeros, zeros, zeros, np.zeros(t.shape))


def liapunov(model: ArmModel, gains: ControllerGains, q: np.ndarray, q_dot: np.ndarray,
             theta_ref: np.ndarray, theta_ref_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """U (MODEL.md's normalisation: a1 = 1, a2 = a3 = a4 = 1 - g13, b1 = g11, b2 = a2 g21) and
    its dissipation g12 de1'^2 + a2 g22 de2'^2, for arrays with time on axis 0."""
    a2 = 1.0 - gains.g13
    hub = model.params.link1.hub_inertia
    dq = q_dot.copy()
    dq[:, :2] -= theta_ref_dot
    e1 = q[:, 0] - theta_ref[:, 0]
    e2 = q @ model.encoder_row - theta_ref[:, 1]
    structure = 0.5 * np.einsum("ti,tij,tj->t", dq, mass_matrix(model, q), dq)
    hub_kinetic = 0.5 * hub * dq[:, 0] ** 2
    U = (hub_kinetic + a2 * (structure - hub_kinetic + potential_energy(model, q))
         + 0.5 * gains.g11 * e1**2 + 0.5 * a2 * gains.g21 * e2**2)
    de2 = q_dot @ model.encoder_row - theta_ref_dot[:, 1]
    dissipation = gains.g12 * dq[:, 0] ** 2 + a2 * gains.g22 * de2**2
    return U, dissipation


def integrate(model: ArmModel, h: float, n_steps: int, stride: int, q0: np.ndarray,
              v0: np.ndarray, w_stages: np.ndarray, Gq: np.ndarray,
              Gv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The arm under u = w(t) - Gq q - Gv q', w given at the Gauss stages (n_steps, 2, 2):
    q and q' every `stride` steps. Raises SimulationError if the integrator fails."""
    B = model.input_matrix
    arrays = (q0, v0, w_stages, model.M0, model.C, model.alpha, model.beta, model.gamma,
              model.K + B @ Gq, B @ Gv, B)
    q, v, failed = integrate_arm(h, n_steps, stride,
                                 *(np.ascontiguousarray(a, dtype=float) for a in arrays),
                                 GAUSS_A, GAUSS_D, GAUSS_P)
    if failed >= 0:
        raise SimulationError(
            f"the integrator failed at t = {failed * h:.4f} s: the deflections left the range "
            f"of the first-order model (M(q) no longer positive definite) or the state diverged")
    return q, v


def open_loop_response(model: ArmModel, q0: np.ndarray, v0: np.ndarray, duration: float,
                       torque: Callable[[np.ndarray], np.ndarray] | None = None,
                       sample_rate: float = 1000.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The arm's motion from (q0, v0) under joint torques torque(t) -> (..., 2) [N m] (free
    motion if None): times (T,), q (T, N) and q' (T, N)."""
    h, n_steps, stride = time_grid(model, duration, sample_rate)
    t_stages = h * (np.arange(n_steps)[:, None] + GAUSS_C)
    w = np.zeros((n_steps, 2, 2)) if torque is None else torque(t_stages)
    no_feedback = np.zeros((2, model.n_coords))
    q, v = integrate(model, h, n_steps, stride, q0, v0, w, no_feedback, no_feedback)
    return h * stride * np.arange(len(q)), q, v


def simulate(config: Config) -> SimResult:
    """Run the configured maneuver. Raises UnreachableTargetError (reference ends elsewhere)
    or SimulationError (integrator failure); the config itself is validated on construction."""
    model = build_model(config.arm)
    gains = config.controller
    plan = plan_reference(model, config.maneuver)
    h, n_steps, stride = time_grid(model, plan.tf + config.simulation.settle,
                                   config.simulation.sample_rate)
    if gains.kind == "nontracking":
        t_steps = h * np.arange(n_steps + 1)
        steps = held_reference(plan.theta_target, t_steps)
        stages = held_reference(plan.theta_target, t_steps[:-1, None] + h * GAUSS_C)
    else:
        steps, stages = integrate_reference(model, plan, h, n_steps)
        # Follow the reference past the run until it rests, to check where it ends.
        check_reaches_target(plan, resting_angles(model, plan, steps.t[-1], steps.theta[-1],
                                                  steps.theta_dot[-1]))
    Gq, Gv = feedback_matrices(model, gains)
    q0 = np.zeros(model.n_coords)
    q0[:2] = plan.theta0
    q, q_dot = integrate(model, h, n_steps, stride, q0, np.zeros_like(q0),
                         control_input(gains, stages), Gq, Gv)
    return assemble_result(config, model, plan.tf, q, q_dot, steps[::stride], Gq, Gv,
                           plan.warnings)


def assemble_result(config: Config, model: ArmModel, tf: float, q: np.ndarray,
                    q_dot: np.ndarray, ref: Reference, Gq: np.ndarray, Gv: np.ndarray,
                    warnings: tuple[str, ...]) -> SimResult:
    """Derived series (torques, root moments, U, tip deflections) and metrics of a run."""
    gains = config.controller
    torque = control_input(gains, ref) - q @ Gq.T - q_dot @ Gv.T
    q_ddot = accelerations(model, q, q_dot, torque)
    U, dissipation = liapunov(model, gains, q, q_dot, ref.theta, ref.theta_dot)
    enc = model.encoder_row
    return SimResult(
        config=config, model=model, t=ref.t, q=q, q_dot=q_dot,
        theta=np.stack([q[:, 0], q @ enc], axis=1),
        theta_dot=np.stack([q_dot[:, 0], q_dot @ enc], axis=1),
        theta_ref=ref.theta, theta_ref_dot=ref.theta_dot,
        torque=torque, torque_ref=ref.torque,
        root_moment=q @ model.root_moment_row,
        root_moment_true=model.params.link1.hub_inertia * q_ddot[:, 0] - torque[:, 0],
        root_moment_ref=ref.root_moment,
        liapunov=U, dissipation=dissipation,
        tip_deflection=tip_deflections(model, q),
        tf=tf, reference_warnings=warnings,
    )
