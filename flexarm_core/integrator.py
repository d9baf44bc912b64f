"""Compiled time stepping of the closed-loop flexible arm.

The closed loop is  M(q) q'' + h(q, q') + K q = B (w(t) - Gq q - Gv q'): every control law of
the paper (Eqs. 9, 21 and open loop) is a known input w(t) plus linear feedback of q and q'.

Integrator choice (numbers for the paper preset, 2 modes per link, from the linearised closed
loop at rest): the fastest pole is real at -1.2e4 1/s (g12 acting through the small effective
hub inertia; -2.4e4 1/s with 4 modes), while the flexible modes are lightly damped (zeta ~ 0.01,
up to 449 rad/s; 1712 rad/s with 4 modes). An explicit method is held to h < 2.8 / 1.2e4 =
0.23 ms by the real pole alone; an A-stable implicit one is not. The 2-stage Gauss-Legendre
collocation method (order 4) is A-stable and symplectic: |R(i y)| = 1, so it adds no numerical
damping to the modes (free-vibration energy is kept, see tests/test_model.py), and at the
0.5 ms step R(-6) = 1/7 still damps the stiff pole. Its stage equations are solved by
simplified Newton with the exact stiff part of the Jacobian (-M^-1 (K + B Gq), -M^-1 B Gv),
factored again only when the elbow has turned (M depends on theta2) or Newton slows down; the
neglected terms are the slow Coriolis and dM/dq ones, so 2-3 iterations converge. Where they
are not slow (large deflections), a step falls back to the full finite-difference Jacobian.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import njit

SQRT3 = math.sqrt(3.0)
GAUSS_C = np.array([0.5 - SQRT3 / 6, 0.5 + SQRT3 / 6])
GAUSS_A = np.array([[0.25, 0.25 - SQRT3 / 6], [0.25 + SQRT3 / 6, 0.25]])
GAUSS_D = np.array([-SQRT3, SQRT3])  # y1 = y0 + d . Z, d = b^T A^-1


def _predictor_matrix() -> np.ndarray:
    """P[i, j]: next step's stage increments from this step's, by extrapolating the
    collocation polynomial through (0, 0), (c1, Z1), (c2, Z2)."""
    c1, c2 = GAUSS_C

    def lagrange(s: float) -> tuple[float, float]:
        return s * (s - c2) / (c1 * (c1 - c2)), s * (s - c1) / (c2 * (c2 - c1))

    one = lagrange(1.0)
    return np.array([[lagrange(1.0 + c)[j] - one[j] for j in range(2)] for c in GAUSS_C])


GAUSS_P = _predictor_matrix()

MAX_NEWTON = 12
NEWTON_TOL = 1e-9  # on the rate increments, relative to max(1, |q'|): 1.7 iterations a
# step on average; 1e-11 (2.4 iterations) changes q by < 1e-12 and the free-motion drift not at all
REFACTOR_ANGLE = 0.02  # refactor the Newton matrix after the elbow turns this far [rad]
REFACTOR_ITERATIONS = 4  # ... or after a step that needed more Newton iterations


@njit(cache=True)
def dot(x, y):
    """x . y by a plain loop (for vectors this short numba's BLAS call costs more)."""
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i] * y[i]
    return s


@njit(cache=True)
def mass_matrix_into(q, M0, C, gamma, M):
    """M(q) = M0 + cos(theta2) C + sin(theta2) (gamma . q) S0 (MODEL.md), written into M."""
    n = q.shape[0]
    c = math.cos(q[1])
    sg = math.sin(q[1]) * dot(gamma, q)
    for i in range(n):
        for j in range(n):
            M[i, j] = M0[i, j] + c * C[i, j]
    M[0, 0] += 2.0 * sg
    M[0, 1] += sg
    M[1, 0] += sg


@njit(cache=True)
def cholesky_into(M, L):
    """Lower Cholesky factor of the symmetric positive definite M; False if M is not."""
    n = M.shape[0]
    for j in range(n):
        s = M[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if s <= 0.0:
            return False
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    return True


@njit(cache=True)
def cholesky_solve(L, b):
    """Solve L L^T x = b in place."""
    n = b.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * b[k]
        b[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= L[k, i] * b[k]
        b[i] = s / L[i, i]


@njit(cache=True)
def accelerations_into(q, v, w, M0, C, alpha, beta, gamma, Keff, Deff, B, M, L, a):
    """q'' = M^-1 (B w - Keff q - Deff q' - h(q, q')) into a; False if M is not SPD."""
    n = q.shape[0]
    c = math.cos(q[1])
    s = math.sin(q[1])
    wa = dot(alpha, v)
    wb = dot(beta, v)
    gq = dot(gamma, q)
    gv = dot(gamma, v)
    s0v0 = 2.0 * v[0] + v[1]
    s0v1 = v[0]
    th1_omega = v[0] * (v[0] + v[1])
    for i in range(n):
        # h = (dM/dt) q' - 1/2 q'^T (dM/dq_i) q'  (see model.bias_forces)
        h = v[1] * (-s * (alpha[i] * wb + beta[i] * wa)) - s * th1_omega * gamma[i]
        f = B[i, 0] * w[0] + B[i, 1] * w[1]
        for j in range(n):
            f -= Keff[i, j] * q[j] + Deff[i, j] * v[j]
        a[i] = f - h
    a[0] -= (v[1] * c * gq + s * gv) * s0v0
    a[1] -= (v[1] * c * gq + s * gv) * s0v1 - (-s * wa * wb + c * gq * th1_omega)
    mass_matrix_into(q, M0, C, gamma, M)
    if not cholesky_into(M, L):
        return False
    cholesky_solve(L, a)
    return True


@njit(cache=True)
def lu_factor(A, piv):
    """LU with partial pivoting in place; False if singular."""
    n = A.shape[0]
    for k in range(n):
        p = k
        big = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                p = i
        if big == 0.0:
            return False
        piv[k] = p
        if p != k:
            for j in range(n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
        for i in range(k + 1, n):
            A[i, k] /= A[k, k]
            f = A[i, k]
            for j in range(k + 1, n):
                A[i, j] -= f * A[k, j]
    return True


@njit(cache=True)
def lu_solve(LU, piv, b):
    n = b.shape[0]
    for k in range(n):
        p = piv[k]
        if p != k:
            b[k], b[p] = b[p], b[k]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= LU[i, k] * b[k]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= LU[i, k] * b[k]
        b[i] = s / LU[i, i]


@njit(cache=True)
def stiff_jacobian(q, M0, C, gamma, Keff, Deff, M, L, col, Jq, Jv):
    """The stiff part of d q''/d(q, q'): Jq = -M^-1 Keff, Jv = -M^-1 Deff at q."""
    n = q.shape[0]
    mass_matrix_into(q, M0, C, gamma, M)
    if not cholesky_into(M, L):
        return False
    for j in range(n):
        for i in range(n):
            col[i] = Keff[i, j]
        cholesky_solve(L, col)
        for i in range(n):
            Jq[i, j] = -col[i]
        for i in range(n):
            col[i] = Deff[i, j]
        cholesky_solve(L, col)
        for i in range(n):
            Jv[i, j] = -col[i]
    return True


@njit(cache=True)
def full_jacobian(q, v, w, M0, C, alpha, beta, gamma, Keff, Deff, B, M, L, Jq, Jv):
    """d q''/d(q, q') by central differences (for steps where the stiff part is not enough:
    large deflections make M(q) nearly singular and its q-dependence matters)."""
    n = q.shape[0]
    qp, vp = q.copy(), v.copy()
    ap, am = np.empty(n), np.empty(n)
    for j in range(n):
        for which in range(2):
            x = qp if which == 0 else vp
            eps = 1e-7 * max(1.0, abs(x[j]))
            x0 = x[j]
            x[j] = x0 + eps
            ok = accelerations_into(qp, vp, w, M0, C, alpha, beta, gamma, Keff, Deff, B, M, L,
                                    ap)
            x[j] = x0 - eps
            ok = ok and accelerations_into(qp, vp, w, M0, C, alpha, beta, gamma, Keff, Deff, B,
                                           M, L, am)
            x[j] = x0
            if not ok:
                return False
            J = Jq if which == 0 else Jv
            for i in range(n):
                J[i, j] = (ap[i] - am[i]) / (2 * eps)
    return True


@njit(cache=True)
def factor_newton_matrix(h, gauss_a, a2, Jq, Jv, W, piv):
    """LU of W = I - h A (x) Jv - h^2 A^2 (x) Jq, the simplified-Newton matrix on the rate
    increments."""
    n = Jq.shape[0]
    for bi in range(2):
        for bj in range(2):
            for i in range(n):
                for j in range(n):
                    W[bi * n + i, bj * n + j] = (
                        -h * gauss_a[bi, bj] * Jv[i, j] - h * h * a2[bi, bj] * Jq[i, j])
                if bi == bj:
                    W[bi * n + i, bi * n + i] += 1.0
    return lu_factor(W, piv)


@njit(cache=True)
def solve_stages(q, v, h, w_step, M0, C, alpha, beta, gamma, Keff, Deff, B, gauss_a, W, piv,
                 Zv, Zq, acc, Qs, Vs, M, L, rhs):
    """Simplified Newton for the stage rate increments Zv (2, N) of one step, starting from
    the given Zv; Zq follows from Zv exactly. Returns the iterations used, or -1."""
    n = q.shape[0]
    scale = 1.0
    for m in range(n):
        scale = max(scale, abs(v[m]))
    for iteration in range(1, MAX_NEWTON + 1):
        for i in range(2):
            for m in range(n):
                Zq[i, m] = h * (gauss_a[i, 0] * (v[m] + Zv[0, m])
                                + gauss_a[i, 1] * (v[m] + Zv[1, m]))
                Qs[m] = q[m] + Zq[i, m]
                Vs[m] = v[m] + Zv[i, m]
            if not accelerations_into(Qs, Vs, w_step[i], M0, C, alpha, beta, gamma, Keff, Deff,
                                      B, M, L, acc[i]):
                return -1
        for i in range(2):
            for m in range(n):
                rhs[i * n + m] = -(Zv[i, m] - h * (gauss_a[i, 0] * acc[0, m]
                                                    + gauss_a[i, 1] * acc[1, m]))
        lu_solve(W, piv, rhs)
        change = 0.0
        for i in range(2):
            for m in range(n):
                Zv[i, m] += rhs[i * n + m]
                change = max(change, abs(rhs[i * n + m]))
        if not math.isfinite(change):
            return -1
        if change <= NEWTON_TOL * scale:
            for i in range(2):
                for m in range(n):
                    Zq[i, m] = h * (gauss_a[i, 0] * (v[m] + Zv[0, m])
                                    + gauss_a[i, 1] * (v[m] + Zv[1, m]))
            return iteration
    return -1


@njit(cache=True, nogil=True)
def integrate_arm(h, n_steps, stride, q0, v0, w_stages, M0, C, alpha, beta, gamma, Keff, Deff,
                  B, gauss_a, gauss_d, gauss_p):
    """Gauss-Legendre steps of the closed-loop arm.

    w_stages (n_steps, 2, 2) holds the input w at the two stage times of every step. Returns
    (q, v) every `stride` steps, shapes (n_steps // stride + 1, N), and a status: the step at
    which the solve failed, or -1.
    """
    n = q0.shape[0]
    n_out = n_steps // stride + 1
    q_out = np.empty((n_out, n))
    v_out = np.empty((n_out, n))
    q = q0.copy()
    v = v0.copy()
    q_out[0] = q
    v_out[0] = v
    M = np.empty((n, n))
    L = np.zeros((n, n))
    Jq = np.empty((n, n))
    Jv = np.empty((n, n))
    W = np.empty((2 * n, 2 * n))
    piv = np.empty(2 * n, dtype=np.int64)
    col = np.empty(n)
    Zq = np.zeros((2, n))
    Zv = np.zeros((2, n))
    Zv_old = np.zeros((2, n))
    acc = np.empty((2, n))
    Qs = np.empty(n)
    Vs = np.empty(n)
    rhs = np.empty(2 * n)
    a2 = gauss_a @ gauss_a  # A^2, for the q-block of the reduced Newton matrix
    theta2_factored = np.inf
    iterations = 0
    for k in range(n_steps):
        # The Newton matrix depends on M(theta2): refactor when the elbow has turned or
        # Newton slowed down.
        if abs(q[1] - theta2_factored) > REFACTOR_ANGLE or iterations > REFACTOR_ITERATIONS:
            theta2_factored = q[1]
            if not (stiff_jacobian(q, M0, C, gamma, Keff, Deff, M, L, col, Jq, Jv)
                    and factor_newton_matrix(h, gauss_a, a2, Jq, Jv, W, piv)):
                return q_out, v_out, k
        # Predictor: extrapolated collocation polynomial of the previous step.
        for i in range(2):
            for m in range(n):
                Zv[i, m] = gauss_p[i, 0] * Zv_old[0, m] + gauss_p[i, 1] * Zv_old[1, m]
        iterations = solve_stages(q, v, h, w_stages[k], M0, C, alpha, beta, gamma, Keff, Deff,
                                  B, gauss_a, W, piv, Zv, Zq, acc, Qs, Vs, M, L, rhs)
        if iterations < 0:
            # Newton failed with the stiff Jacobian: retry with the full one at this state,
            # then let the next step start afresh.
            theta2_factored = np.inf
            if not (full_jacobian(q, v, w_stages[k, 0], M0, C, alpha, beta, gamma, Keff, Deff,
                                  B, M, L, Jq, Jv)
                    and factor_newton_matrix(h, gauss_a, a2, Jq, Jv, W, piv)):
                return q_out, v_out, k
            Zv[:] = 0.0
            iterations = solve_stages(q, v, h, w_stages[k], M0, C, alpha, beta, gamma, Keff,
                                      Deff, B, gauss_a, W, piv, Zv, Zq, acc, Qs, Vs, M, L, rhs)
        if iterations < 0:
            return q_out, v_out, k
        for m in range(n):
            q[m] += gauss_d[0] * Zq[0, m] + gauss_d[1] * Zq[1, m]
            v[m] += gauss_d[0] * Zv[0, m] + gauss_d[1] * Zv[1, m]
        Zv_old[:] = Zv
        if (k + 1) % stride == 0:
            q_out[(k + 1) // stride] = q
            v_out[(k + 1) // stride] = v
    return q_out, v_out, -1
