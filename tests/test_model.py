"""Invariants of the discretised arm: M(q), h(q, q'), conservation laws, the rigid limit."""

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import flexarm_core as fc
from flexarm_core.model import (
    accelerations,
    bias_forces,
    build_model,
    kinetic_energy,
    link2_inertia,
    link2_mass,
    mass_matrix,
    potential_energy,
    shoulder_momentum,
    tip_deflections,
)
from flexarm_core.modes import QUAD_W, QUAD_XI
from flexarm_core.simulation import open_loop_response

RNG = np.random.default_rng(20261214)


def arm_with_modes(n1: int, n2: int, preset: str = "paper") -> fc.ArmParams:
    arm = fc.load_preset(preset).arm
    return dataclasses.replace(arm, n_modes=(n1, n2))


def random_state(model, tip_fraction: float = 1e-3):
    """Random angles and rates, and modal amplitudes with comparable strain energy in every
    mode, scaled so the larger tip deflection is tip_fraction of its link's length."""
    omega = np.sqrt(np.diag(model.K)[2:])
    q = np.concatenate([RNG.uniform(-np.pi, np.pi, 2),
                        RNG.normal(0, 1, model.n_coords - 2) * omega.min() / omega])
    tips = np.abs(tip_deflections(model, q)) / [model.modes1.l, model.modes2.l]
    q[2:] *= tip_fraction / tips.max()
    return q, RNG.normal(0, 1.0, model.n_coords)


@pytest.mark.parametrize("preset", ["paper", "de-luca-siciliano-1991"])
@pytest.mark.parametrize("modes", [(1, 1), (2, 2), (3, 2), (4, 4), (6, 6)])
def test_mass_matrix_symmetric_positive_definite(preset, modes):
    """Over random states with deflections up to 0.1% of the link lengths. (The first-order
    model's M(q) stays definite only for small deflections: with the paper arm's light elbow
    hub the margin is the hub inertia, lost near 0.15% in the worst direction.)"""
    model = build_model(arm_with_modes(*modes, preset=preset))
    for _ in range(300):
        q, _ = random_state(model)
        M = mass_matrix(model, q)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0


def test_mass_matrix_keeps_its_margin_along_the_paper_maneuver():
    result = fc.simulate(fc.load_preset("paper"))
    at_rest = np.linalg.eigvalsh(mass_matrix(result.model, np.zeros(result.model.n_coords)))
    along = np.linalg.eigvalsh(mass_matrix(result.model, result.q))[:, 0]
    assert along.min() > 0.99 * at_rest[0]  # the deflections stay in a benign direction


@pytest.mark.parametrize("modes", [(2, 2), (3, 4)])
def test_bias_forces_match_christoffel_terms_of_the_mass_matrix(modes):
    """h_i = sum_jk (dM_ij/dq_k - 1/2 dM_jk/dq_i) q'_j q'_k with dM/dq by finite differences."""
    model = build_model(arm_with_modes(*modes))
    N, eps = model.n_coords, 1e-6
    for _ in range(5):
        q, qd = random_state(model, tip_fraction=0.05)
        dM = np.empty((N, N, N))  # dM[k] = dM/dq_k
        for k in range(N):
            e = np.zeros(N)
            e[k] = eps
            dM[k] = (mass_matrix(model, q + e) - mass_matrix(model, q - e)) / (2 * eps)
        expected = (np.einsum("kij,j,k->i", dM, qd, qd)
                    - 0.5 * np.einsum("ijk,j,k->i", dM, qd, qd))
        np.testing.assert_allclose(bias_forces(model, q, qd), expected, rtol=1e-7, atol=1e-9)


def test_rigid_mass_matrix_is_the_two_link_arm_from_the_physical_parameters():
    arm = fc.load_preset("paper").arm
    model = build_model(arm)
    l1, l2 = arm.link1, arm.link2
    # Independently: link 1 with hub, stator and link 2's mass at the elbow; link 2 about the
    # elbow; its first moment e20 = int rho x dx + m_payload l2.
    J1 = (l1.hub_inertia + l1.rho * (l1.length**3 - l1.hub_radius**3) / 3
          + l1.tip_mass * l1.length**2 + l1.tip_inertia
          + (l2.hub_mass + l2.rho * (l2.length - l2.hub_radius) + l2.tip_mass) * l1.length**2)
    I2 = (l2.hub_inertia + l2.rho * (l2.length**3 - l2.hub_radius**3) / 3
          + l2.tip_mass * l2.length**2 + l2.tip_inertia)
    e20 = l2.rho * (l2.length**2 - l2.hub_radius**2) / 2 + l2.tip_mass * l2.length
    assert link2_inertia(l2) == pytest.approx(I2)
    assert link2_mass(l2) == pytest.approx(0.05 + 0.2177 * 0.37 + 0.1)
    for th2 in np.linspace(-3, 3, 7):
        c = np.cos(th2)
        expected = [[J1 + I2 + 2 * l1.length * e20 * c, I2 + l1.length * e20 * c],
                    [I2 + l1.length * e20 * c, I2]]
        q = np.zeros(model.n_coords)
        q[1] = th2
        np.testing.assert_allclose(mass_matrix(model, q)[:2, :2], expected, rtol=1e-12)


@pytest.mark.parametrize(("preset", "modes"), [("paper", (2, 2)), ("paper", (4, 4)),
                                               ("de-luca-siciliano-1991", (2, 2))])
def test_free_motion_conserves_energy_and_shoulder_momentum(preset, modes):
    model = build_model(arm_with_modes(*modes, preset=preset))
    q0, _ = random_state(model, tip_fraction=2e-4)  # every mode deflected, then released
    q0[:2] = [0.0, 0.7]
    v0 = np.zeros(model.n_coords)
    v0[:2] = [1.5, -2.0]
    t, q, v = open_loop_response(model, q0, v0, duration=5.0)
    assert t[-1] == pytest.approx(5.0)
    energy = kinetic_energy(model, q, v) + potential_energy(model, q)
    momentum = shoulder_momentum(model, q, v)
    assert np.max(np.abs(energy / energy[0] - 1)) <= 1e-7
    assert np.max(np.abs(momentum / momentum[0] - 1)) <= 1e-7
    # The motion is real: the elbow swings and the beams vibrate.
    assert np.ptp(q[:, 1]) > 1.0
    assert np.all(np.ptp(q[:, 2:], axis=0) > np.abs(q0[2:]))


def rigid_arm_response(arm: fc.ArmParams, torque, duration: float, t_eval):
    """The rigid two-link arm of Eq. 1, integrated by scipy at tight tolerance."""
    model = build_model(dataclasses.replace(arm, n_modes=(1, 1)))
    k = model.alpha[0] * model.beta[0]
    M0 = model.M0[:2, :2]

    def rhs(t, y):
        th2, w1, w2 = y[1], y[2], y[3]
        c, s = np.cos(th2), np.sin(th2)
        M = M0 + k * c * np.array([[2.0, 1.0], [1.0, 0.0]])
        N = np.array([-k * s * (2 * w1 + w2) * w2, k * s * w1**2])
        return np.concatenate([y[2:], np.linalg.solve(M, torque(t) - N)])

    sol = solve_ivp(rhs, (0, duration), np.zeros(4), method="DOP853", rtol=1e-11, atol=1e-12,
                    t_eval=t_eval)
    return sol.y[:2].T


def test_very_stiff_links_reproduce_the_rigid_arm():
    arm = fc.load_preset("paper").arm
    stiff = dataclasses.replace(
        arm, link1=dataclasses.replace(arm.link1, EI=arm.link1.EI * 1e6),
        link2=dataclasses.replace(arm.link2, EI=arm.link2.EI * 1e6))

    def torque(t):
        t = np.asarray(t)
        return np.stack([0.2 * np.sin(2 * t), 0.02 * np.sin(3 * t)], axis=-1)

    model = build_model(stiff)
    zero = np.zeros(model.n_coords)
    t, q, _ = open_loop_response(model, zero, zero, 3.0, torque)
    rigid = rigid_arm_response(arm, torque, 3.0, t)
    encoder = np.stack([q[:, 0], q @ model.encoder_row], axis=1)
    assert np.ptp(rigid[:, 0]) > 0.5  # a large motion
    np.testing.assert_allclose(encoder, rigid, atol=1e-6)
    # ... and the flexible arm with the real stiffness does not (the test can tell).
    flexible = build_model(arm)
    _, qf, _ = open_loop_response(flexible, zero, zero, 3.0, torque)
    assert np.max(np.abs(qf[:, 1] - rigid[:, 1])) > 1e-4


def test_accelerations_solve_the_equations_of_motion():
    model = build_model(arm_with_modes(2, 3))
    q, qd = random_state(model)
    u = np.array([0.3, -0.1])
    a = accelerations(model, q, qd, u)
    residual = (mass_matrix(model, q) @ a + bias_forces(model, q, qd) + model.K @ q
                - np.concatenate([u, -model.modes1.shape(model.modes1.l, 1)[0] * u[1],
                                  np.zeros(3)]))
    np.testing.assert_allclose(residual, 0, atol=1e-10)


def exact_kinetic_energy(model, q, qd, dt=1e-7):
    """T of the deflected arm from the exact planar kinematics of every mass element (beams by
    quadrature, tip bodies, hubs), with velocities by central differences along q + qd t.
    Independent of the mass matrix: nothing is linearised."""
    p1, p2 = model.params.link1, model.params.link2
    m1, m2 = model.modes1, model.modes2
    x1, w1 = m1.r + (m1.l - m1.r) * QUAD_XI, (m1.l - m1.r) * QUAD_W
    x2, w2 = m2.r + (m2.l - m2.r) * QUAD_XI, (m2.l - m2.r) * QUAD_W

    def rot(angle):
        return np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])

    def pose(q):
        a, b = q[model.link1_slice], q[model.link2_slice]
        R1, R12 = rot(q[0]), rot(q[0] + q[1])
        beam1 = (R1 @ np.stack([x1, m1.shape(x1) @ a])).T
        elbow = R1 @ np.array([m1.l, m1.shape(m1.l)[0] @ a])
        beam2 = elbow + (R12 @ np.stack([x2, m2.shape(x2) @ b])).T
        payload = elbow + R12 @ np.array([m2.l, m2.shape(m2.l)[0] @ b])
        angles = np.array([q[0], q[0] + m1.shape(m1.l, 1)[0] @ a, q[0] + q[1],
                           q[0] + q[1] + m2.shape(m2.l, 1)[0] @ b])
        return beam1, elbow, beam2, payload, angles

    v = [(b - a) / (2 * dt) for a, b in zip(pose(q - qd * dt), pose(q + qd * dt), strict=True)]
    return (0.5 * p1.rho * w1 @ np.sum(v[0] ** 2, axis=1)
            + 0.5 * (p1.tip_mass + p2.hub_mass) * v[1] @ v[1]
            + 0.5 * p2.rho * w2 @ np.sum(v[2] ** 2, axis=1) + 0.5 * p2.tip_mass * v[3] @ v[3]
            + 0.5 * np.array([p1.hub_inertia, p1.tip_inertia, p2.hub_inertia,
                              p2.tip_inertia]) @ v[4] ** 2)


@pytest.mark.parametrize("complete", [True, False])
def test_kinetic_energy_is_exact_to_first_order_in_the_deflections(complete):
    """With the links turning (modal rates zero), T(q) - T_exact(q) must vanish to second order
    in the deflection: halving the deflection quarters the error. The printed Eq. 16 (without
    docs/model.md's sin(theta2) line) is wrong at first order: its error only halves."""
    model = build_model(fc.load_preset("paper").arm, complete=complete)
    rng = np.random.default_rng(7)
    q = np.concatenate([[0.3, 0.9], rng.normal(0, 1, model.n_coords - 2)])
    qd = np.zeros(model.n_coords)
    qd[:2] = [1.3, -0.8]
    errors = []
    for scale in (2e-3, 1e-3):
        qs = np.concatenate([q[:2], scale * q[2:]])
        errors.append(abs(kinetic_energy(model, qs, qd) - exact_kinetic_energy(model, qs, qd)))
    ratio = errors[0] / errors[1]
    if complete:
        assert ratio == pytest.approx(4.0, rel=0.02)
    else:
        assert ratio < 3.0  # a first-order error (ratio 2) plus second-order terms


def test_batched_accelerations_and_kinetic_energy_match_the_mass_matrix_sample_by_sample():
    """Solved in chunks and summed term by term (no (T, N, N) array), over more samples than
    one chunk: the same as with M(q) of each sample."""
    from flexarm_core.model import SOLVE_CHUNK

    model = build_model(arm_with_modes(3, 2))
    states = [random_state(model) for _ in range(5)]
    q = np.repeat([s[0] for s in states], SOLVE_CHUNK // 2, axis=0)
    qd = np.repeat([s[1] for s in states], SOLVE_CHUNK // 2, axis=0)
    u = RNG.normal(0, 0.3, (len(q), 2))
    a = accelerations(model, q, qd, u)
    for k in (0, SOLVE_CHUNK - 1, SOLVE_CHUNK, len(q) - 1):
        np.testing.assert_allclose(a[k], accelerations(model, q[k], qd[k], u[k]), rtol=1e-12)
        M = mass_matrix(model, q[k])
        assert kinetic_energy(model, q, qd)[k] == pytest.approx(0.5 * qd[k] @ M @ qd[k],
                                                                rel=1e-12)


def test_a_beam_carrying_a_body_millions_of_times_heavier_is_refused_by_its_density():
    """A 35 mg link 1 carrying a ten-tonne link 2: M(q) is not positive definite in double
    precision, so no mode or step could be computed from it."""
    arm = fc.replace_paths(fc.load_preset("paper"), {
        "arm.link1.length": 0.035, "arm.link1.hub_radius": 0.0, "arm.link1.rho": 1e-3,
        "arm.link1.hub_inertia": 1e-30, "arm.link2.length": 10.0, "arm.link2.rho": 1e3,
        "arm.n_modes": (3, 3)}).arm
    with pytest.raises(fc.ConfigError) as info:
        build_model(arm)
    assert info.value.field == "arm.link1.rho"
    assert "not positive definite" in str(info.value) and "raise arm.link1.rho" in str(info.value)
    heavier = dataclasses.replace(arm, link1=dataclasses.replace(arm.link1, rho=1.0))
    assert build_model(heavier).n_coords == 8  # a gram per millimetre carries it
