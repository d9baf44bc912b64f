"""The flexible two-link arm discretised by assumed modes: M(q) q'' + h(q, q') + K q = Q.

Coordinates q = [theta1, theta2, a_1..a_n, b_1..b_m] (docs/model.md): theta1 is link 1's undeformed
axis from the inertial x axis, theta2 is link 2's axis from link 1's *undeformed* axis, a and b
are the modal amplitudes of links 1 and 2. The elbow encoder reads theta2e = theta2 - phi'(l1).a.

The kinetic energy keeps every term of first order in the deflections (docs/model.md; Eq. 16 of the
paper plus its missing sin(theta2) line), so the mass matrix has the closed form

    M(q) = M0 + cos(theta2) (alpha beta^T + beta alpha^T) + sin(theta2) (gamma . q) S0

with constant M0, alpha, beta, gamma, and S0 = [[2, 1], [1, 0]] on (theta1, theta2). The rigid
arm of Sec. II is the same model without modes.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from .config import ArmParams, ConfigError, LinkParams
from .modes import QUAD_W, QUAD_XI, BeamModes, ModeSearchError, beam_modes


def generalized_eigenvalues(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """The eigenvalues w of A v = w B v, ascending, for symmetric A and symmetric positive
    definite B: those of L^-1 A L^-T with B = L L^T (numpy alone, no scipy to import)."""
    L_inv = np.linalg.inv(np.linalg.cholesky(B))
    C = L_inv @ A @ L_inv.T
    return np.linalg.eigvalsh(0.5 * (C + C.T))


def link2_mass(link2: LinkParams) -> float:
    """m2: total mass of link 2 (elbow hub + beam + payload) [kg]."""
    return link2.hub_mass + link2.rho * link2.beam_length + link2.tip_mass


def link2_inertia(link2: LinkParams) -> float:
    """I2e: rigid inertia of link 2 (hub + beam + payload) about the elbow axis [kg m^2]."""
    r, l, rho = link2.hub_radius, link2.length, link2.rho
    return (link2.hub_inertia + rho * (l**3 - r**3) / 3 + link2.tip_mass * l**2
            + link2.tip_inertia)


def link_modes(arm: ArmParams) -> tuple[BeamModes, BeamModes]:
    """Shape functions of both links (Sec. IV): link 1 carries the undeformed link 2 as its tip
    body (Mt = m1tip + m2, Jt = I1tip + I2e), link 2 carries the payload. ConfigError, naming
    the link's rho, if its modes cannot be found."""
    l1, l2 = arm.link1, arm.link2
    tips = ((l1.tip_mass + link2_mass(l2), l1.tip_inertia + link2_inertia(l2)),
            (l2.tip_mass, l2.tip_inertia))
    modes = []
    for i, (link, (tip_mass, tip_inertia)) in enumerate(zip((l1, l2), tips, strict=True)):
        try:
            modes.append(beam_modes(link.hub_radius, link.length, link.EI, link.rho, tip_mass,
                                    tip_inertia, arm.n_modes[i]))
        except ModeSearchError as exc:
            raise ConfigError(f"arm.link{i + 1}.rho", f"no clamped-free modes: {exc}; check "
                              "its rho, length and the masses and inertias it carries") from exc
    return modes[0], modes[1]


def _beam_integrals(modes: BeamModes) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """int rho phi_i phi_j, int rho x phi_i, int rho phi_i and int EI phi_i'' phi_j'' over the
    beam (the integral parts of Eqs. 17 and 19)."""
    L = modes.l - modes.r
    x = modes.r + L * QUAD_XI
    w = L * QUAD_W
    phi, phi2 = modes.shape(x), modes.shape(x, 2)
    mass = modes.rho * (phi.T * w) @ phi
    first_moment = modes.rho * (w * x) @ phi
    zeroth_moment = modes.rho * w @ phi
    stiffness = modes.EI * (phi2.T * w) @ phi2
    return mass, first_moment, zeroth_moment, stiffness


@dataclass(frozen=True, eq=False)  # compared and hashed by identity: it can key a cache
class ArmModel:
    """Constant matrices of the discretised arm; N = 2 + n + m coordinates.

    Shapes: M0, C, K (N, N); alpha, beta, gamma, root_moment_row, encoder_row (N,);
    input_matrix (N, 2) maps [u1, u2] to the generalised forces Q (Eq. 20).
    """

    params: ArmParams
    modes1: BeamModes
    modes2: BeamModes
    M0: np.ndarray  # constant part of the mass matrix
    C: np.ndarray  # alpha beta^T + beta alpha^T, multiplies cos(theta2)
    alpha: np.ndarray  # w = alpha . q': transverse speed of link 1's tip [m/s]
    beta: np.ndarray  # beta . q' = e20 Omega + e2 . b'
    gamma: np.ndarray  # gamma . q = e20 Y - l1 e2 . b, multiplies sin(theta2)
    K: np.ndarray  # stiffness, diag(k1, k2) (Eq. 19)
    input_matrix: np.ndarray  # Q = input_matrix @ [u1, u2] (Eq. 20)
    root_moment_row: np.ndarray  # R = root_moment_row . q, strain-gauge root moment [N m]
    encoder_row: np.ndarray  # theta2e = encoder_row . q, elbow encoder angle [rad]
    damping: np.ndarray  # D (N, N): structural damping 2 zeta_i omega_k on the modes [1/s]

    @property
    def n_coords(self) -> int:
        return self.M0.shape[0]

    @cached_property
    def max_frequency(self) -> float:
        """The fastest free vibration of the arm at rest [rad/s]: sqrt of the largest
        eigenvalue of K v = w^2 M(0) v (no gyroscopic or control terms)."""
        return float(np.sqrt(max(generalized_eigenvalues(
            self.K, mass_matrix(self, np.zeros(self.n_coords))).max(), 0.0)))

    @property
    def link1_slice(self) -> slice:
        return slice(2, 2 + self.modes1.n)

    @property
    def link2_slice(self) -> slice:
        return slice(2 + self.modes1.n, self.n_coords)


def build_model(arm: ArmParams, complete: bool = True) -> ArmModel:
    """The arm's constant matrices. `complete=False` drops the sin(theta2) line of docs/model.md
    and reproduces Eq. 16 exactly as printed (for comparison only)."""
    p1, p2 = arm.link1, arm.link2
    modes1, modes2 = link_modes(arm)
    n, m = modes1.n, modes2.n
    N = 2 + n + m
    ia, ib = slice(2, 2 + n), slice(2 + n, N)
    l1, l2 = p1.length, p2.length
    m2, I2e = link2_mass(p2), link2_inertia(p2)

    mass1, first1, _, k1 = _beam_integrals(modes1)
    mass2, first2, zeroth2, k2 = _beam_integrals(modes2)
    phi_l1, dphi_l1 = modes1.shape(l1)[0], modes1.shape(l1, 1)[0]
    psi_l2, dpsi_l2 = modes2.shape(l2)[0], modes2.shape(l2, 1)[0]

    # Eq. 17 with the actual tip terms of link 1 (m1tip + m2, I1tip).
    tip1 = p1.tip_mass + m2
    modal_mass1 = (mass1 + tip1 * np.outer(phi_l1, phi_l1)
                   + p1.tip_inertia * np.outer(dphi_l1, dphi_l1))
    f1 = first1 + tip1 * l1 * phi_l1 + p1.tip_inertia * dphi_l1
    modal_mass2 = (mass2 + p2.tip_mass * np.outer(psi_l2, psi_l2)
                   + p2.tip_inertia * np.outer(dpsi_l2, dpsi_l2))
    f2 = first2 + p2.tip_mass * l2 * psi_l2 + p2.tip_inertia * dpsi_l2
    e20 = p2.rho * (l2**2 - p2.hub_radius**2) / 2 + p2.tip_mass * l2
    e2 = zeroth2 + p2.tip_mass * psi_l2
    # J1: link 1 with its hub, stator and the elbow-lumped link 2 mass, about the shoulder.
    J1 = (p1.hub_inertia + p1.rho * (l1**3 - p1.hub_radius**3) / 3 + p1.tip_mass * l1**2
          + p1.tip_inertia + m2 * l1**2)

    M0 = np.zeros((N, N))
    M0[0, 0] = J1 + I2e
    M0[0, 1] = M0[1, 0] = M0[1, 1] = I2e
    M0[0, ia] = M0[ia, 0] = f1
    M0[ia, ia] = modal_mass1
    M0[0, ib] = M0[ib, 0] = M0[1, ib] = M0[ib, 1] = f2
    M0[ib, ib] = modal_mass2

    alpha = np.zeros(N)
    alpha[0], alpha[ia] = l1, phi_l1
    beta = np.zeros(N)
    beta[0] = beta[1] = e20
    beta[ib] = e2
    gamma = np.zeros(N)
    if complete:
        gamma[ia] = e20 * phi_l1
        gamma[ib] = -l1 * e2

    K = np.zeros((N, N))
    K[ia, ia] = k1
    K[ib, ib] = k2

    input_matrix = np.zeros((N, 2))
    input_matrix[0, 0] = input_matrix[1, 1] = 1.0
    input_matrix[ia, 1] = -dphi_l1  # Eq. 20: u2 acts on theta2 - phi'(l1).a

    r1 = p1.hub_radius
    root_moment_row = np.zeros(N)
    # Eq. 21 (corrected): R = EI1 [phi''(r1) - r1 phi'''(r1)] . a
    root_moment_row[ia] = p1.EI * (modes1.shape(r1, 2)[0] - r1 * modes1.shape(r1, 3)[0])
    encoder_row = np.zeros(N)
    encoder_row[1], encoder_row[ia] = 1.0, -dphi_l1

    M0, K = (M0 + M0.T) / 2, (K + K.T) / 2  # exactly symmetric despite quadrature rounding
    C = np.outer(alpha, beta) + np.outer(beta, alpha)
    _check_positive_definite(arm, M0, C)
    # Modal damping (docs/model.md, "The real arm"): the clamped modes are mass-orthonormal,
    # so 2 zeta omega_k on the diagonal damps mode k of link i at the rate zeta_i omega_k.
    D = np.zeros((N, N))
    D[ia, ia] = np.diag(2.0 * arm.damping_ratio[0] * modes1.omega)
    D[ib, ib] = np.diag(2.0 * arm.damping_ratio[1] * modes2.omega)
    return ArmModel(arm, modes1, modes2, M0, C, alpha, beta, gamma, K, input_matrix,
                    root_moment_row, encoder_row, D)


def _check_positive_definite(arm: ArmParams, M0: np.ndarray, C: np.ndarray) -> None:
    """ConfigError unless M = M0 + cos(theta2) C of the undeformed arm is positive definite
    in double precision at every elbow angle (it is at cos = +-1, then so between). It is not
    when a beam carries a tip body millions of times heavier than itself; the error names the
    link with the larger tip-to-beam ratio, mass (Mt / (rho L)) or inertia (Jt / (rho L^3))."""
    try:
        np.linalg.cholesky(M0 + C)
        np.linalg.cholesky(M0 - C)
    except np.linalg.LinAlgError:
        pass
    else:
        return
    l1, l2 = arm.link1, arm.link2
    tips = ((l1.tip_mass + link2_mass(l2), l1.tip_inertia + link2_inertia(l2)),
            (l2.tip_mass, l2.tip_inertia))
    ratios = [max(mass / (link.rho * link.beam_length),
                  inertia / (link.rho * link.beam_length**3))
              for link, (mass, inertia) in zip((l1, l2), tips, strict=True)]
    i = int(np.argmax(ratios))
    (mass, inertia), link = tips[i], (l1, l2)[i]
    raise ConfigError(f"arm.link{i + 1}.rho", (
        f"the arm's mass matrix is not positive definite in double precision: link {i + 1}'s "
        f"beam ({link.rho * link.beam_length:.3g} kg) carries {mass:.3g} kg and "
        f"{inertia:.3g} kg m^2 at its tip, {ratios[i]:.3g} times its own mass or inertia; "
        f"raise arm.link{i + 1}.rho or lighten what it carries"))


_S0 = np.array([[2.0, 1.0], [1.0, 0.0]])


def mass_matrix(model: ArmModel, q: np.ndarray) -> np.ndarray:
    """M(q) for q of shape (..., N): shape (..., N, N)."""
    q = np.asarray(q, dtype=float)
    theta2 = q[..., 1, None, None]
    M = model.M0 + np.cos(theta2) * model.C
    M[..., :2, :2] += np.sin(theta2) * (q @ model.gamma)[..., None, None] * _S0
    return M


def bias_forces(model: ArmModel, q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
    """h(q, q'): Coriolis and centrifugal terms, h_i = sum_jk (dM_ij/dq_k - dM_jk/dq_i / 2)
    q'_j q'_k, written out for M(q) above. q, q_dot of shape (..., N) -> (..., N)."""
    q, q_dot = np.asarray(q, dtype=float), np.asarray(q_dot, dtype=float)
    c, s = np.cos(q[..., 1, None]), np.sin(q[..., 1, None])
    wa, wb = (q_dot @ model.alpha)[..., None], (q_dot @ model.beta)[..., None]
    gq, gq_dot = (q @ model.gamma)[..., None], (q_dot @ model.gamma)[..., None]
    S0q_dot = np.zeros_like(q_dot)
    S0q_dot[..., 0], S0q_dot[..., 1] = 2 * q_dot[..., 0] + q_dot[..., 1], q_dot[..., 0]
    th1_Omega = (q_dot[..., 0] * (q_dot[..., 0] + q_dot[..., 1]))[..., None]
    # (dM/dt) q'
    h = q_dot[..., 1, None] * (-s * (model.alpha * wb + model.beta * wa) + c * gq * S0q_dot)
    h += s * gq_dot * S0q_dot
    # - 1/2 q'^T (dM/dq_i) q'
    h[..., 1] -= (-s * wa * wb + c * gq * th1_Omega)[..., 0]
    h -= s * th1_Omega * model.gamma
    return h


def kinetic_energy(model: ArmModel, q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
    """T = 1/2 q'^T M(q) q' [J]; batched over leading axes, term by term of M(q), so no
    (..., N, N) array is made: q'^T C q' = 2 (alpha . q')(beta . q') and q'^T S0 q' =
    2 theta1' (theta1' + theta2')."""
    q, q_dot = np.asarray(q, dtype=float), np.asarray(q_dot, dtype=float)
    rate1, rate2 = q_dot[..., 0], q_dot[..., 1]
    quadratic = (quadratic_form(q_dot, model.M0)
                 + 2.0 * np.cos(q[..., 1]) * (q_dot @ model.alpha) * (q_dot @ model.beta)
                 + 2.0 * np.sin(q[..., 1]) * (q @ model.gamma) * rate1 * (rate1 + rate2))
    return 0.5 * quadratic


def quadratic_form(x: np.ndarray, A: np.ndarray) -> np.ndarray:
    """x^T A x over the leading axes of x (..., n), A (n, n): a matrix product first, which is
    several times faster than one three-operand einsum."""
    return np.einsum("...i,...i->...", x @ A, x)


def potential_energy(model: ArmModel, q: np.ndarray) -> np.ndarray:
    """V = 1/2 q^T K q [J] (Eq. 18; horizontal plane, no gravity)."""
    return 0.5 * quadratic_form(q, model.K)


def vibration_energy(model: ArmModel, q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
    """The links' vibration energy [J]: their strain energy 1/2 q^T K q plus the kinetic energy
    1/2 q'^T M(q) q' of the modal rates alone (the joint rates set to zero); batched over
    leading axes. Unlike U it weighs nothing by the controller's gains, so it compares any two
    runs. With the joint rates zero only M's modal block is left, M0 + cos(theta2) C there (S0
    acts on the joints), and C's is alpha beta^T + beta alpha^T: three small products."""
    q, q_dot = np.asarray(q, dtype=float), np.asarray(q_dot, dtype=float)
    modal, rates = q[..., 2:], q_dot[..., 2:]
    coupling = 2.0 * (rates @ model.alpha[2:]) * (rates @ model.beta[2:])  # rates^T C rates
    kinetic = quadratic_form(rates, model.M0[2:, 2:]) + np.cos(q[..., 1]) * coupling
    return 0.5 * (kinetic + quadratic_form(modal, model.K[2:, 2:]))


def shoulder_momentum(model: ArmModel, q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
    """Angular momentum about the shoulder, dT/dtheta1' [kg m^2/s]."""
    return np.einsum("...j,...j->...", mass_matrix(model, q)[..., 0, :], q_dot)


SOLVE_CHUNK = 4096  # samples whose mass matrices are made at once (14 x 14 each: 6 MB)


def accelerations(model: ArmModel, q: np.ndarray, q_dot: np.ndarray, u: np.ndarray) -> np.ndarray:
    """q'' from M q'' = Q - h - K q - D q' with Q = input_matrix u; batched over leading axes,
    solved SOLVE_CHUNK samples at a time (M(q) of every sample of a long run takes 300 MB or
    more)."""
    rhs = (u @ model.input_matrix.T - bias_forces(model, q, q_dot) - q @ model.K.T
           - q_dot @ model.damping.T)
    flat_q = np.broadcast_to(q, rhs.shape).reshape(-1, model.n_coords)
    flat_rhs = rhs.reshape(-1, model.n_coords)
    q_ddot = np.empty_like(flat_rhs)
    for start in range(0, len(flat_rhs), SOLVE_CHUNK):
        part = slice(start, start + SOLVE_CHUNK)
        q_ddot[part] = np.linalg.solve(mass_matrix(model, flat_q[part]),
                                       flat_rhs[part, :, None])[..., 0]
    return q_ddot.reshape(rhs.shape)


def rigid_mass_matrix(model: ArmModel, theta2: np.ndarray | float) -> np.ndarray:
    """The rigid arm's 2x2 M(theta) (Eq. 1) for an array of elbow angles: shape (..., 2, 2)."""
    c = np.cos(np.asarray(theta2, dtype=float))[..., None, None]
    return model.M0[:2, :2] + c * model.C[:2, :2]


def rigid_bias_forces(model: ArmModel, theta2: np.ndarray, theta_dot: np.ndarray) -> np.ndarray:
    """The rigid arm's N(theta, theta') (Eq. 1): the first two entries of h with no modes.
    Vectorised: theta2 (...,), theta_dot (..., 2) -> (..., 2)."""
    k = model.alpha[0] * model.beta[0] * np.sin(theta2)  # l1 e20 sin(theta2)
    t1, t2 = theta_dot[..., 0], theta_dot[..., 1]
    return np.stack([-k * (2 * t1 + t2) * t2, k * t1**2], axis=-1)


def tip_deflections(model: ArmModel, q: np.ndarray) -> np.ndarray:
    """Tip deflections of both beams from their undeformed axes [m]: (..., 2) for q (..., N)."""
    q = np.asarray(q)
    y1 = q[..., model.link1_slice] @ tip_shapes(model.modes1)
    y2 = q[..., model.link2_slice] @ tip_shapes(model.modes2)
    return np.stack([y1, y2], axis=-1)


@lru_cache(maxsize=64)
def tip_shapes(modes: BeamModes) -> np.ndarray:
    """The mode shapes at the beam's tip, phi_i(l) (n,), read-only (cached: every run's tip
    deflections are made from them)."""
    shapes = modes.shape(modes.l)[0]
    shapes.setflags(write=False)
    return shapes


@lru_cache(maxsize=64)
def beam_stations(modes: BeamModes, n_points: int) -> tuple[np.ndarray, np.ndarray]:
    """n_points positions x [m] from a beam's root to its tip and its mode shapes there
    (n_points, n), read-only (cached: the explorer asks for them every frame)."""
    x = np.linspace(modes.r, modes.l, n_points)
    shapes = modes.shape(x)
    x.setflags(write=False)
    shapes.setflags(write=False)
    return x, shapes


def beam_points(model: ArmModel, q: np.ndarray,
                n_points: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """Positions [m] in the arm's plane of n_points along each beam's deflected centreline, from
    its root (x = r) to its tip: two arrays of shape (..., n_points, 2) for q of shape (..., N).
    A rigid pose is q with zero modal coordinates."""
    q = np.asarray(q, dtype=float)
    modes1, modes2 = model.modes1, model.modes2
    (x1, shapes1), (x2, shapes2) = beam_stations(modes1, n_points), beam_stations(modes2,
                                                                                  n_points)
    y1 = q[..., model.link1_slice] @ shapes1.T  # (..., n_points)
    y2 = q[..., model.link2_slice] @ shapes2.T
    th1, th12 = q[..., 0, None], q[..., 0, None] + q[..., 1, None]
    c1, s1, c12, s12 = np.cos(th1), np.sin(th1), np.cos(th12), np.sin(th12)
    link1 = np.stack([x1 * c1 - y1 * s1, x1 * s1 + y1 * c1], axis=-1)
    l1 = modes1.l
    elbow = np.stack([l1 * c1 - y1[..., -1:] * s1, l1 * s1 + y1[..., -1:] * c1], axis=-1)
    link2 = elbow + np.stack([x2 * c12 - y2 * s12, x2 * s12 + y2 * c12], axis=-1)
    return link1, link2
