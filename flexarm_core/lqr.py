"""A designed baseline for the controller's gains: LQR on the arm linearised at the target,
mapped onto the paper's controller.

The arm held at rest at the target angles, linearised, is M x'' + D x' + K x = B u in the
deviations x = q - q* of the generalised coordinates (M = M0 + cos θ2* C: the mass matrix
there; no gravity, so u = 0 holds it). With the state z = [x, x'] (2 N),

    z' = A z + B_z u,    A = [[0, I], [-M⁻¹K, -M⁻¹D]],    B_z = [[0], [M⁻¹B]].

python-control's `lqr` gives the state feedback u = -K_lqr z that minimises

    ∫ Σ_j (e_j / angle)² + (ė_j / rate)² + E_vib / vibration + Σ_i (u_i / bound_i)² dt

with e_j the joint angles as the encoders read them (θ1, θ2e), E_vib the links' vibration
energy (model.vibration_energy: strain plus modal kinetic energy) and bound_i each joint's
torque bound (result.torque_bounds: the motor's limit, else η̈max): Bryson's rule, with the
scales in LqrWeights.

The paper's controller (Eqs. 9 and 21) is a structured state feedback: the shoulder feeds back
θ1, θ1' and the root moment R (g11, g12, g13), the elbow its encoder angle and rate (g21, g22),
u = -Gq q - Gv q' (controller.feedback_matrices). K_lqr has no such structure: it feeds every
modal coordinate and modal rate back to both motors, and each joint's state to the other's
motor. The mapping keeps the five gains whose feedback comes closest to K_lqr's in the mean
square over the motion that torque disturbances cause in the LQR loop (its controllability
Gramian P): minimise trace((K_lqr - G) P (K_lqr - G)ᵀ) over G = [Gq, Gv] of the paper's form,
a linear least-squares problem. What it loses is what that structure cannot express: the
feedback of the modal rates, of the link-2 modes (but through the encoder) and the joints'
cross-coupling; `LqrDesign.captured` says how much of the LQR's feedback is kept. Each gain is
then held within its allowed range (g11, g12, g21, g22 > 0; -1 <= g13 < 1), where the paper's
Liapunov argument makes the loop stable.

Needs python-control (pip install 'flexarm[tune]'), imported by lqr_design alone; python-control
imports matplotlib as it loads, so a process that designs an LQR loads matplotlib too (nothing
of flexarm_core uses it).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .config import Config, ControllerGains, Maneuver
from .controller import feedback_matrices
from .model import ArmModel
from .result import torque_bounds
from .simulation import arm_model
from .tune import within_range

STRUCTURED_GAINS = ("g11", "g12", "g13", "g21", "g22")


@dataclass(frozen=True)
class LqrWeights:
    """What costs as much as a joint's torque at its bound (Bryson's rule): a joint angle error
    of `angle_deg`, a joint rate error of `rate_deg_s`, a vibration energy of the links of
    `vibration_j`."""

    angle_deg: float = 1.0
    rate_deg_s: float = 20.0
    vibration_j: float = 1e-4

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"LqrWeights.{f.name} must be a positive number, got "
                                 f"{value!r}")


@dataclass(frozen=True)
class LqrDesign:
    """An LQR design and the paper's gains closest to it.

    `state_gain` K_lqr (2, 2 N) acts on z = [q - q*, q']; `A` (2 N, 2 N) and `B` (2 N, 2) are
    the linearised arm (module docstring), so A - B K_lqr is the LQR loop and A - B G that of
    the mapped gains, G = [Gq, Gv] (controller.feedback_matrices of `gains`)."""

    A: np.ndarray
    B: np.ndarray
    state_gain: np.ndarray
    gains: ControllerGains  # the configuration's controller with the mapped g11 ... g22
    captured: float  # 1 - |K_lqr - G|²_P / |K_lqr|²_P: the share of the LQR's feedback kept
    held: tuple[str, ...]  # the gains that were held within their allowed range

    @property
    def lqr_poles(self) -> np.ndarray:
        """(2 N,) eigenvalues of the LQR loop A - B K_lqr [1/s]."""
        return np.linalg.eigvals(self.A - self.B @ self.state_gain)

    def structured_gain(self, model: ArmModel) -> np.ndarray:
        """G = [Gq, Gv] (2, 2 N) of the mapped gains."""
        return np.hstack(feedback_matrices(model, self.gains))

    def structured_poles(self, model: ArmModel) -> np.ndarray:
        """(2 N,) eigenvalues of the linearised arm under the mapped gains [1/s]."""
        return np.linalg.eigvals(self.A - self.B @ self.structured_gain(model))


def linearised_arm(model: ArmModel, maneuver: Maneuver) -> tuple[np.ndarray, np.ndarray]:
    """A (2 N, 2 N) and B (2 N, 2) of the arm linearised at rest at the target angles."""
    theta2 = math.radians(maneuver.target_deg[1])  # at rest the encoder reads theta2
    M = model.M0 + math.cos(theta2) * model.C
    n = model.n_coords
    A = np.block([[np.zeros((n, n)), np.eye(n)],
                  [-np.linalg.solve(M, model.K), -np.linalg.solve(M, model.damping)]])
    B = np.vstack([np.zeros((n, 2)), np.linalg.solve(M, model.input_matrix)])
    return A, B


def cost_matrices(model: ArmModel, maneuver: Maneuver, bounds: np.ndarray,
                  weights: LqrWeights) -> tuple[np.ndarray, np.ndarray]:
    """Q (2 N, 2 N) and R (2, 2) of the cost in the module docstring."""
    n = model.n_coords
    joints = np.vstack([np.eye(n)[0], model.encoder_row])  # (2, N): theta1, theta2e
    angle, rate = math.radians(weights.angle_deg), math.radians(weights.rate_deg_s)
    theta2 = math.radians(maneuver.target_deg[1])
    modal = np.zeros((n, n))  # the modal block of M at the target: the modal kinetic energy
    modal[2:, 2:] = (model.M0 + math.cos(theta2) * model.C)[2:, 2:]
    Q = np.block([[joints.T @ joints / angle**2 + model.K / (2 * weights.vibration_j),
                   np.zeros((n, n))],
                  [np.zeros((n, n)), joints.T @ joints / rate**2
                   + modal / (2 * weights.vibration_j)]])
    return Q, np.diag(1.0 / np.asarray(bounds, dtype=float) ** 2)


def structure_basis(model: ArmModel) -> np.ndarray:
    """(5, 2, 2 N): the feedback G = [Gq, Gv] of each of g11, g12, g13, g21, g22 at 1 alone."""
    n = model.n_coords
    basis = np.zeros((5, 2, 2 * n))
    basis[0, 0, 0] = 1.0  # g11: theta1
    basis[1, 0, n] = 1.0  # g12: theta1'
    basis[2, 0, :n] = model.root_moment_row  # g13: R
    basis[3, 1, :n] = model.encoder_row  # g21: theta2e
    basis[4, 1, n:] = model.encoder_row  # g22: theta2e'
    return basis


def lqr_design(config: Config, weights: LqrWeights | None = None) -> LqrDesign:
    """The LQR design for the configured arm and target, and the paper's gains closest to it
    (module docstring); the rest of the configuration's controller is kept."""
    import control  # python-control: the optional extra flexarm[tune]

    weights = weights or LqrWeights()
    model = arm_model(config.arm)
    A, B = linearised_arm(model, config.maneuver)
    Q, R = cost_matrices(model, config.maneuver, torque_bounds(config), weights)
    K, _, _ = control.lqr(A, B, Q, R)
    K = np.asarray(K, dtype=float)
    closed = A - B @ K
    P = scipy.linalg.solve_continuous_lyapunov(closed, -B @ B.T)  # controllability Gramian
    P = (P + P.T) / 2
    basis = structure_basis(model)
    # The normal equations of min trace((K - sum g_j S_j) P (K - sum g_j S_j)^T).
    gram = np.einsum("aij,jk,bik->ab", basis, P, basis)
    rhs = np.einsum("aij,jk,ik->a", basis, P, K)
    fitted = np.linalg.solve(gram, rhs)
    values, held = {}, []
    for name, value in zip(STRUCTURED_GAINS, fitted, strict=True):
        kept = within_range(f"controller.{name}", float(value))
        if kept != value:
            held.append(name)
        values[name] = kept
    gains = dataclasses.replace(config.controller, **values)
    G = np.hstack(feedback_matrices(model, gains))
    captured = 1.0 - np.trace((K - G) @ P @ (K - G).T) / np.trace(K @ P @ K.T)
    return LqrDesign(A, B, K, gains, float(captured), tuple(held))
