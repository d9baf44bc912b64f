# cython: boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled time stepping: the closed-loop flexible arm and the Eq. 6 rigid reference.

The closed loop is  M(q) q'' + h(q, q') + D q' + K q = B (w(t) - Gq q - Gv q'): every control
law of the paper (Eqs. 9, 21 and open loop) is a known input w(t) plus linear feedback of q and
q', and D is the structural damping (zero for the paper's arm). The real arm's controller
(docs/model.md, "The real arm") adds two loops on the same steps: motors that saturate (and
a dead zone for elbow backlash) as a clip in the right-hand side, and a digital controller
whose torque is computed at the samples and held in between.

Integrator choice (docs/model.md, Sec. 7; `make bench` prints the closed-loop poles behind
it): the loop is stiff, with a fast real pole from g12 acting through the small effective hub
inertia, while the flexible modes are lightly damped. An explicit method would be held to a
step set by the fast pole alone; an A-stable implicit one is not. The 2-stage Gauss-Legendre
collocation method (order 4; Hairer and Wanner, Solving ODEs II, Sec. IV.5) is A-stable and
symplectic: |R(i y)| = 1, so it adds no numerical damping to the modes (free-vibration energy
is kept, see tests/test_model.py), and R(-6) = 1/7 still damps a pole six times faster than
the step. Its stage equations are solved by simplified Newton with the exact stiff part of the
Jacobian (-M^-1 (K + B Gq), -M^-1 (D + B Gv)), its Newton matrix inverted again only when the
elbow has turned (M depends on theta2) or Newton slows down; the neglected terms are the slow
Coriolis and dM/dq ones, so 1-2 iterations converge. Where they are not slow (large
deflections), a step falls back to the full finite-difference Jacobian. The arrays of the two
stages hold them side by side (a last axis of 2), and their accelerations are computed and
their mass matrices factored together, so that the two chains of dependent operations
interleave. The helpers a step calls on every iteration are declared inline, so that the
compiler works them into the step's own loop.

This file is Cython in pure Python mode: `pip install` compiles it to a C extension (setup.py),
which Python imports in place of this source. Where no C compiler was available, the same code
runs as plain Python: the same results, about a hundred times slower, and a warning says so.
"""

import math
import warnings
from itertools import pairwise

import cython
import numpy as np
from cython.cimports.libc.math import cos, fabs, isfinite, sin

if not cython.compiled:
    warnings.warn("flexarm_core.integrator runs as plain Python, about a hundred times slower "
                  "than compiled (FLEXARM_PURE_PYTHON=1 is set, or there was no C compiler "
                  "when flexarm was installed: `make` reinstalls it).",
                  RuntimeWarning, stacklevel=2)

SQRT3 = math.sqrt(3.0)
SQRT3_C = cython.declare(cython.double, 1.7320508075688772)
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

MAX_NEWTON = cython.declare(cython.int, 12)
NEWTON_TOL = cython.declare(cython.double, 1e-9)  # on the rate increments' remaining error,
# relative to max(1, |q'|): well below the method's own error, so tightening it changes nothing
# measurable. The remaining error is estimated as Hairer & Wanner's RADAU5 does (Solving ODEs
# II, Sec. IV.8): eta |dZ| with eta = theta / (1 - theta), theta the contraction rate
# |dZ_k| / |dZ_k-1|; a step's first iterate is judged by max(eta of the step before,
# ETA_FLOOR)^0.8, so a step the predictor got right takes one iteration.
ETA_FLOOR = cython.declare(cython.double, 1e-3)  # eta is taken as at least this: on the
# paper preset theta is 5e-4 typically and 0.05 at worst, so a first iterate accepted by
# the estimate is off by at most 50 x less than it would allow
REFACTOR_ANGLE = cython.declare(cython.double, 0.02)  # refactor the Newton matrix after the
# elbow turns this far [rad] ...
REFACTOR_ITERATIONS = cython.declare(cython.int, 4)  # ... or after a step needing more iterations


@cython.cfunc
@cython.inline
@cython.nogil
@cython.exceptval(check=False)
def dot(x: cython.double[::1], y: cython.double[::1]) -> cython.double:
    """x . y by a plain loop."""
    s: cython.double = 0.0
    i: cython.Py_ssize_t
    for i in range(x.shape[0]):
        s += x[i] * y[i]
    return s


@cython.cfunc
@cython.inline
@cython.nogil
@cython.exceptval(check=False)
def mass_matrix_into(c: cython.double, sg: cython.double, M0: cython.double[:, ::1],
                     C: cython.double[:, ::1], M: cython.double[:, :, ::1],
                     s: cython.Py_ssize_t) -> cython.void:
    """The lower triangle of M(q) = M0 + cos(theta2) C + sin(theta2) (gamma . q) S0
    (docs/model.md), from c = cos(theta2) and sg = sin(theta2) (gamma . q), written into
    M[:, :, s], one of a pair of matrices (ldlt_pair)."""
    n: cython.Py_ssize_t = M.shape[0]
    i: cython.Py_ssize_t
    j: cython.Py_ssize_t
    for i in range(n):
        for j in range(i + 1):
            M[i, j, s] = M0[i, j] + c * C[i, j]
    M[0, 0, s] += 2.0 * sg
    M[1, 0, s] += sg


@cython.cfunc
@cython.inline
@cython.nogil
@cython.exceptval(check=False)
def ldlt_pair(L: cython.double[:, :, ::1]) -> cython.bint:
    """M = L D L^T in place for two symmetric N x N matrices at once, L[:, :, 0] and
    L[:, :, 1], given by their lower triangles; False if either is not positive definite.
    Side by side, the two factorizations' chains of dependent operations (a division per
    column, then its updates) interleave. Right-looking: each column updates the rest of the
    triangle. Each matrix becomes its unit lower L below the diagonal, 1/D on it and (L D)^T
    above it (read by rows in ldlt_pair_solve)."""
    n: cython.Py_ssize_t = L.shape[0]
    i: cython.Py_ssize_t
    j: cython.Py_ssize_t
    k: cython.Py_ssize_t
    r0: cython.double
    r1: cython.double
    l0: cython.double
    l1: cython.double
    for j in range(n):
        if L[j, j, 0] <= 0.0 or L[j, j, 1] <= 0.0:
            return False
        r0 = 1.0 / L[j, j, 0]
        r1 = 1.0 / L[j, j, 1]
        L[j, j, 0] = r0
        L[j, j, 1] = r1
        for i in range(j + 1, n):
            L[j, i, 0] = L[i, j, 0]
            L[j, i, 1] = L[i, j, 1]
            L[i, j, 0] *= r0
            L[i, j, 1] *= r1
        for i in range(j + 1, n):
            l0 = L[i, j, 0]
            l1 = L[i, j, 1]
            for k in range(j + 1, i + 1):
                L[i, k, 0] -= l0 * L[j, k, 0]
                L[i, k, 1] -= l1 * L[j, k, 1]
    return True


@cython.cfunc
@cython.inline
@cython.nogil
@cython.exceptval(check=False)
def ldlt_pair_solve(L: cython.double[:, :, ::1], b: cython.double[:, ::1]) -> cython.void:
    """Solve L D L^T x = b[:, s] in place with the pair's matrix s, for s = 0, 1 (L from
    ldlt_pair, b (N, 2)): z = D^-1 L^-1 b from (L D)^T, then x = L^-T z."""
    n: cython.Py_ssize_t = L.shape[0]
    i: cython.Py_ssize_t
    j: cython.Py_ssize_t
    x0: cython.double
    x1: cython.double
    for j in range(n):
        x0 = b[j, 0] * L[j, j, 0]
        x1 = b[j, 1] * L[j, j, 1]
        b[j, 0] = x0
        b[j, 1] = x1
        for i in range(j + 1, n):
            b[i, 0] -= L[j, i, 0] * x0
            b[i, 1] -= L[j, i, 1] * x1
    for j in range(n - 1, 0, -1):
        x0 = b[j, 0]
        x1 = b[j, 1]
        for i in range(j):
            b[i, 0] -= L[j, i, 0] * x0
            b[i, 1] -= L[j, i, 1] * x1


@cython.cfunc
@cython.inline
@cython.nogil
@cython.exceptval(check=False)
def saturated(u: cython.double, limit: cython.double, dead: cython.double) -> cython.double:
    """u through a dead zone of half-width `dead` (none if <= 0), then clipped to
    [-limit, limit] (no limit if <= 0)."""
    if dead > 0.0:
        if u > dead:
            u -= dead
        elif u < -dead:
            u += dead
        else:
            return 0.0
    if limit > 0.0:
        if u > limit:
            return limit
        if u < -limit:
            return -limit
    return u


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def feedback_jacobian_into(Keff: cython.double[:, ::1], Deff: cython.double[:, ::1],
                           B: cython.double[:, ::1], Gq: cython.double[:, ::1],
                           Gv: cython.double[:, ::1], active0: cython.bint,
                           active1: cython.bint, Kj: cython.double[:, ::1],
                           Dj: cython.double[:, ::1]) -> cython.void:
    """Kj = Keff + B S Gq, Dj = Deff + B S Gv with S = diag(active0, active1): the stiff
    matrices of a saturating loop, whose feedback acts only on a joint within its limit."""
    n: cython.Py_ssize_t = Keff.shape[0]
    i: cython.Py_ssize_t
    j: cython.Py_ssize_t
    b0: cython.double
    b1: cython.double
    for i in range(n):
        b0 = B[i, 0] if active0 else 0.0
        b1 = B[i, 1] if active1 else 0.0
        for j in range(n):
            Kj[i, j] = Keff[i, j] + b0 * Gq[0, j] + b1 * Gq[1, j]
            Dj[i, j] = Deff[i, j] + b0 * Gv[0, j] + b1 * Gv[1, j]


@cython.cfunc
@cython.inline
@cython.nogil
@cython.exceptval(check=False)
def accelerations_into(Q: cython.double[:, ::1], V: cython.double[:, ::1],
                       w: cython.double[:, ::1], M0: cython.double[:, ::1],
                       C: cython.double[:, ::1], alpha: cython.double[::1],
                       beta: cython.double[::1], gamma: cython.double[::1],
                       Keff: cython.double[:, ::1], Deff: cython.double[:, ::1],
                       B: cython.double[:, ::1], Gq: cython.double[:, ::1],
                       Gv: cython.double[:, ::1], u_limit: cython.double[::1],
                       saturate: cython.bint, L: cython.double[:, :, ::1],
                       a: cython.double[:, ::1]) -> cython.bint:
    """q'' = M^-1 (B u - Keff q - Deff q' - h(q, q')) at two states at once, q = Q[:, s]
    and q' = V[:, s] under w[s] for s = 0, 1 (a step's two stages, or the two sides of a
    central difference), into a[:, s] (Q, V, a (N, 2)): u = w[s], or with `saturate`
    u = clip(dead zone(w[s] - Gq q - Gv q', u_limit[2:]), +-u_limit[:2]) (a limit or a
    half-width <= 0: none). The two mass matrices are factored side by side (ldlt_pair,
    scratch L (N, N, 2)). False if either M is not SPD."""
    n: cython.Py_ssize_t = Q.shape[0]
    s: cython.Py_ssize_t
    i: cython.Py_ssize_t
    j: cython.Py_ssize_t
    u0: cython.double
    u1: cython.double
    c: cython.double
    sn: cython.double
    wa: cython.double
    wb: cython.double
    gq: cython.double
    gv: cython.double
    th1_omega: cython.double
    v0: cython.double
    v1: cython.double
    h: cython.double
    f0: cython.double
    f1: cython.double
    for s in range(2):  # the terms of each state
        u0 = w[s, 0]
        u1 = w[s, 1]
        wa = 0.0
        wb = 0.0
        gq = 0.0
        gv = 0.0
        for i in range(n):
            wa += alpha[i] * V[i, s]
            wb += beta[i] * V[i, s]
            gq += gamma[i] * Q[i, s]
            gv += gamma[i] * V[i, s]
        if saturate:  # f = Gq q + Gv q'
            f0 = 0.0
            f1 = 0.0
            for i in range(n):
                f0 += Gq[0, i] * Q[i, s] + Gv[0, i] * V[i, s]
                f1 += Gq[1, i] * Q[i, s] + Gv[1, i] * V[i, s]
            u0 = saturated(w[s, 0] - f0, u_limit[0], u_limit[2])
            u1 = saturated(w[s, 1] - f1, u_limit[1], u_limit[3])
        c = cos(Q[1, s])
        sn = sin(Q[1, s])
        v0 = V[0, s]
        v1 = V[1, s]
        th1_omega = v0 * (v0 + v1)
        for i in range(n):
            # h = (dM/dt) q' - 1/2 q'^T (dM/dq_i) q'  (see model.bias_forces)
            h = v1 * (-sn * (alpha[i] * wb + beta[i] * wa)) - sn * th1_omega * gamma[i]
            a[i, s] = B[i, 0] * u0 + B[i, 1] * u1 - h
        a[0, s] -= (v1 * c * gq + sn * gv) * (2.0 * v0 + v1)
        a[1, s] -= (v1 * c * gq + sn * gv) * v0 - (-sn * wa * wb + c * gq * th1_omega)
        mass_matrix_into(c, sn * gq, M0, C, L, s)
    for i in range(n):  # - Keff q - Deff q', both states in one pass over the matrices
        f0 = 0.0
        f1 = 0.0
        for j in range(n):
            f0 += Keff[i, j] * Q[j, 0] + Deff[i, j] * V[j, 0]
            f1 += Keff[i, j] * Q[j, 1] + Deff[i, j] * V[j, 1]
        a[i, 0] -= f0
        a[i, 1] -= f1
    if not ldlt_pair(L):
        return False
    ldlt_pair_solve(L, a)
    return True


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def lu_factor(A: cython.double[:, ::1], piv: cython.Py_ssize_t[::1]) -> cython.bint:
    """LU with partial pivoting in place, U's diagonal stored as reciprocals for lu_solve;
    False if singular."""
    n: cython.Py_ssize_t = A.shape[0]
    i: cython.Py_ssize_t
    j: cython.Py_ssize_t
    k: cython.Py_ssize_t
    p: cython.Py_ssize_t
    big: cython.double
    f: cython.double
    for k in range(n):
        p = k
        big = fabs(A[k, k])
        for i in range(k + 1, n):
            if fabs(A[i, k]) > big:
                big = fabs(A[i, k])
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
    for k in range(n):
        A[k, k] = 1.0 / A[k, k]
    return True


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def lu_solve(LU: cython.double[:, ::1], piv: cython.Py_ssize_t[::1],
             b: cython.double[::1]) -> cython.void:
    """Solve A x = b in place, A factored by lu_factor."""
    n: cython.Py_ssize_t = b.shape[0]
    i: cython.Py_ssize_t
    k: cython.Py_ssize_t
    p: cython.Py_ssize_t
    s: cython.double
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
        b[i] = s * LU[i, i]


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def stiff_jacobian(q: cython.double[::1], M0: cython.double[:, ::1], C: cython.double[:, ::1],
                   gamma: cython.double[::1], Keff: cython.double[:, ::1],
                   Deff: cython.double[:, ::1], L: cython.double[:, :, ::1],
                   cols: cython.double[:, ::1], Jq: cython.double[:, ::1],
                   Jv: cython.double[:, ::1]) -> cython.bint:
    """The stiff part of d q''/d(q, q'): Jq = -M^-1 Keff, Jv = -M^-1 Deff at q (both
    matrices of the pair ldlt_pair factors are M(q), so that each solve takes a column of
    Keff and one of Deff). L (N, N, 2) and cols (N, 2) are scratch."""
    n: cython.Py_ssize_t = q.shape[0]
    i: cython.Py_ssize_t
    j: cython.Py_ssize_t
    s: cython.Py_ssize_t
    for s in range(2):
        mass_matrix_into(cos(q[1]), sin(q[1]) * dot(gamma, q), M0, C, L, s)
    if not ldlt_pair(L):
        return False
    for j in range(n):
        for i in range(n):
            cols[i, 0] = Keff[i, j]
            cols[i, 1] = Deff[i, j]
        ldlt_pair_solve(L, cols)
        for i in range(n):
            Jq[i, j] = -cols[i, 0]
            Jv[i, j] = -cols[i, 1]
    return True


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def full_jacobian(q: cython.double[::1], q_dot: cython.double[::1], w: cython.double[::1],
                  M0: cython.double[:, ::1], C: cython.double[:, ::1],
                  alpha: cython.double[::1], beta: cython.double[::1],
                  gamma: cython.double[::1], Keff: cython.double[:, ::1],
                  Deff: cython.double[:, ::1], B: cython.double[:, ::1],
                  Gq: cython.double[:, ::1], Gv: cython.double[:, ::1],
                  u_limit: cython.double[::1], saturate: cython.bint,
                  L: cython.double[:, :, ::1], Qp: cython.double[:, ::1],
                  Vp: cython.double[:, ::1], w_pair: cython.double[:, ::1],
                  a: cython.double[:, ::1], Jq: cython.double[:, ::1],
                  Jv: cython.double[:, ::1]) -> cython.bint:
    """d q''/d(q, q') by central differences (for steps where the stiff part is not enough:
    large deflections make M(q) nearly singular and its q-dependence matters), both sides of
    each difference in one call of accelerations_into. Qp, Vp, a (N, 2) and w_pair (2, 2) are
    scratch."""
    n: cython.Py_ssize_t = q.shape[0]
    i: cython.Py_ssize_t
    j: cython.Py_ssize_t
    s: cython.Py_ssize_t
    which: cython.int
    eps: cython.double
    x0: cython.double
    x: cython.double[:, ::1]
    J: cython.double[:, ::1]
    for s in range(2):
        for i in range(n):
            Qp[i, s] = q[i]
            Vp[i, s] = q_dot[i]
        w_pair[s, 0] = w[0]
        w_pair[s, 1] = w[1]
    for j in range(n):
        for which in range(2):
            x = Qp if which == 0 else Vp
            x0 = x[j, 0]
            eps = 1e-7 * max(1.0, fabs(x0))
            x[j, 0] = x0 + eps
            x[j, 1] = x0 - eps
            if not accelerations_into(Qp, Vp, w_pair, M0, C, alpha, beta, gamma, Keff, Deff,
                                      B, Gq, Gv, u_limit, saturate, L, a):
                return False
            x[j, 0] = x0
            x[j, 1] = x0
            J = Jq if which == 0 else Jv
            for i in range(n):
                J[i, j] = (a[i, 0] - a[i, 1]) / (2 * eps)
    return True


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def factor_newton_matrix(h: cython.double, gauss_a: cython.double[:, ::1],
                         Jq: cython.double[:, ::1], Jv: cython.double[:, ::1],
                         W: cython.double[:, ::1], piv: cython.Py_ssize_t[::1],
                         W_inv: cython.double[:, ::1]) -> cython.bint:
    """The inverse of W = I - h A (x) Jv - h^2 A^2 (x) Jq, the simplified-Newton matrix on
    the stage rate increments, into W_inv, from the LU of W in place; increment m of stage s
    is entry 2 m + s (the memory order of solve_stages' Zv). newton_step applies it as a
    product, whose rows are independent sums, where a triangular solve is a chain of
    dependent operations."""
    n: cython.Py_ssize_t = Jq.shape[0]
    bi: cython.Py_ssize_t
    bj: cython.Py_ssize_t
    i: cython.Py_ssize_t
    j: cython.Py_ssize_t
    a2: cython.double
    for bi in range(2):
        for bj in range(2):
            a2 = gauss_a[bi, 0] * gauss_a[0, bj] + gauss_a[bi, 1] * gauss_a[1, bj]  # (A^2)[bi, bj]
            for i in range(n):
                for j in range(n):
                    W[2 * i + bi, 2 * j + bj] = (
                        -h * gauss_a[bi, bj] * Jv[i, j] - h * h * a2 * Jq[i, j])
                if bi == bj:
                    W[2 * i + bi, 2 * i + bi] += 1.0
    if not lu_factor(W, piv):
        return False
    for j in range(2 * n):  # the columns of W^-1 as the rows of W_inv, then transposed
        for i in range(2 * n):
            W_inv[j, i] = 1.0 if i == j else 0.0
        lu_solve(W, piv, W_inv[j])
    for j in range(2 * n):
        for i in range(j):
            W_inv[i, j], W_inv[j, i] = W_inv[j, i], W_inv[i, j]
    return True


@cython.cfunc
@cython.inline
@cython.nogil
@cython.exceptval(check=False)
def newton_step(W_inv: cython.double[:, ::1], residual: cython.double[::1],
                step: cython.double[::1]) -> cython.void:
    """step = -W^-1 residual (W_inv from factor_newton_matrix, an even size), two rows at a
    time and each row's sum in two halves, its even and odd terms: four sums that add up side
    by side."""
    n: cython.Py_ssize_t = step.shape[0]
    i: cython.Py_ssize_t
    j: cython.Py_ssize_t
    even: cython.double
    odd: cython.double
    even2: cython.double
    odd2: cython.double
    for i in range(0, n, 2):
        even = 0.0
        odd = 0.0
        even2 = 0.0
        odd2 = 0.0
        for j in range(0, n, 2):
            even += W_inv[i, j] * residual[j]
            odd += W_inv[i, j + 1] * residual[j + 1]
            even2 += W_inv[i + 1, j] * residual[j]
            odd2 += W_inv[i + 1, j + 1] * residual[j + 1]
        step[i] = -(even + odd)
        step[i + 1] = -(even2 + odd2)


@cython.cfunc
@cython.inline
@cython.nogil
@cython.exceptval(check=False)
def solve_stages(q: cython.double[::1], q_dot: cython.double[::1], h: cython.double,
                 w_step: cython.double[:, ::1], M0: cython.double[:, ::1],
                 C: cython.double[:, ::1], alpha: cython.double[::1],
                 beta: cython.double[::1], gamma: cython.double[::1],
                 Keff: cython.double[:, ::1], Deff: cython.double[:, ::1],
                 B: cython.double[:, ::1], Gq: cython.double[:, ::1],
                 Gv: cython.double[:, ::1], u_limit: cython.double[::1],
                 saturate: cython.bint, gauss_a: cython.double[:, ::1],
                 W_inv: cython.double[:, ::1], Zv: cython.double[:, ::1],
                 Zq: cython.double[:, ::1], acc: cython.double[:, ::1],
                 Qs: cython.double[:, ::1], Vs: cython.double[:, ::1],
                 L: cython.double[:, :, ::1], residual: cython.double[::1],
                 step: cython.double[::1], eta: cython.double[::1]) -> cython.int:
    """Simplified Newton for the stage rate increments of one step, Zv (N, 2) (Zv[:, s]:
    stage s), starting from the given Zv, with W_inv from factor_newton_matrix; the position
    increments Zq (N, 2) follow from Zv exactly. eta[0] carries the convergence estimate from
    step to step (NEWTON_TOL; 1 for a step judged afresh). acc, Qs, Vs (N, 2), L (N, N, 2),
    residual and step (2 N) are scratch. Returns the iterations used, or -1."""
    n: cython.Py_ssize_t = q.shape[0]
    i: cython.Py_ssize_t
    m: cython.Py_ssize_t
    iteration: cython.int
    change: cython.double
    previous: cython.double = 0.0
    theta: cython.double
    eta_k: cython.double = max(eta[0], ETA_FLOOR) ** 0.8
    scale: cython.double = 1.0
    for m in range(n):
        scale = max(scale, fabs(q_dot[m]))
    for iteration in range(1, MAX_NEWTON + 1):
        for m in range(n):
            for i in range(2):
                Zq[m, i] = h * (gauss_a[i, 0] * (q_dot[m] + Zv[m, 0])
                                + gauss_a[i, 1] * (q_dot[m] + Zv[m, 1]))
                Qs[m, i] = q[m] + Zq[m, i]
                Vs[m, i] = q_dot[m] + Zv[m, i]
        if not accelerations_into(Qs, Vs, w_step, M0, C, alpha, beta, gamma, Keff, Deff, B, Gq,
                                  Gv, u_limit, saturate, L, acc):
            return -1
        for m in range(n):
            for i in range(2):
                residual[2 * m + i] = Zv[m, i] - h * (gauss_a[i, 0] * acc[m, 0]
                                                      + gauss_a[i, 1] * acc[m, 1])
        newton_step(W_inv, residual, step)
        change = 0.0
        for m in range(n):
            for i in range(2):
                Zv[m, i] += step[2 * m + i]
                change = max(change, fabs(step[2 * m + i]))
        if not isfinite(change):
            return -1
        if iteration > 1:
            theta = change / previous if previous > 0.0 else 0.0
            eta_k = theta / (1.0 - theta) if theta < 1.0 else 1e300  # diverging: go on
        previous = change
        if eta_k * change <= NEWTON_TOL * scale:
            eta[0] = eta_k
            for m in range(n):
                for i in range(2):
                    Zq[m, i] = h * (gauss_a[i, 0] * (q_dot[m] + Zv[m, 0])
                                    + gauss_a[i, 1] * (q_dot[m] + Zv[m, 1]))
            return iteration
    return -1


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def saturation_state(q: cython.double[::1], q_dot: cython.double[::1], w: cython.double[::1],
                     Gq: cython.double[:, ::1], Gv: cython.double[:, ::1],
                     u_limit: cython.double[::1]) -> cython.int:
    """Which joints' feedback acts at this state: bit 0 the shoulder, bit 1 the elbow (a
    joint outside its dead zone and within its limit, or without one)."""
    u0: cython.double = w[0] - dot(Gq[0], q) - dot(Gv[0], q_dot)
    u1: cython.double = w[1] - dot(Gq[1], q) - dot(Gv[1], q_dot)
    return ((fabs(u0) > u_limit[2] or u_limit[2] <= 0.0)
            and (fabs(u0) - max(u_limit[2], 0.0) < u_limit[0] or u_limit[0] <= 0.0)) + 2 * (
        (fabs(u1) > u_limit[3] or u_limit[3] <= 0.0)
        and (fabs(u1) - max(u_limit[3], 0.0) < u_limit[1] or u_limit[1] <= 0.0))


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def sub_steps(q: cython.double[::1], q_dot: cython.double[::1], h: cython.double,
              n_sub: cython.Py_ssize_t, w_step: cython.double[:, ::1],
              M0: cython.double[:, ::1], C: cython.double[:, ::1], alpha: cython.double[::1],
              beta: cython.double[::1], gamma: cython.double[::1],
              Keff: cython.double[:, ::1], Deff: cython.double[:, ::1],
              B: cython.double[:, ::1], Gq: cython.double[:, ::1], Gv: cython.double[:, ::1],
              u_limit: cython.double[::1], Kj: cython.double[:, ::1],
              Dj: cython.double[:, ::1], gauss_a: cython.double[:, ::1],
              gauss_d: cython.double[::1], W: cython.double[:, ::1],
              piv: cython.Py_ssize_t[::1], W_inv: cython.double[:, ::1],
              Zv: cython.double[:, ::1], Zq: cython.double[:, ::1],
              acc: cython.double[:, ::1], Qs: cython.double[:, ::1],
              Vs: cython.double[:, ::1], L: cython.double[:, :, ::1],
              residual: cython.double[::1], step: cython.double[::1],
              cols: cython.double[:, ::1], Jq: cython.double[:, ::1],
              Jv: cython.double[:, ::1], w_sub: cython.double[:, ::1],
              qs: cython.double[::1], vs: cython.double[::1],
              eta: cython.double[::1]) -> cython.bint:
    """One step of a saturating loop as n_sub Gauss-Legendre steps of h / n_sub, for a step
    across a saturation kink where Newton does not converge at the full step: w at the
    substeps' stages interpolated linearly between the step's two stage values, the Newton
    matrix made afresh for each substep's saturation state. q and q_dot are advanced only if
    every substep converges."""
    n: cython.Py_ssize_t = q.shape[0]
    i: cython.Py_ssize_t
    m: cython.Py_ssize_t
    r: cython.Py_ssize_t
    st: cython.Py_ssize_t
    active: cython.int
    c: cython.double
    f: cython.double
    c1: cython.double = 0.5 - SQRT3_C / 6
    c2: cython.double = 0.5 + SQRT3_C / 6
    hs: cython.double = h / n_sub
    for m in range(n):
        qs[m] = q[m]
        vs[m] = q_dot[m]
    for i in range(n_sub):
        for st in range(2):
            c = (i + (c1 if st == 0 else c2)) / n_sub
            f = (c - c1) / (c2 - c1)
            for r in range(2):
                w_sub[st, r] = w_step[0, r] + f * (w_step[1, r] - w_step[0, r])
        active = saturation_state(qs, vs, w_sub[0], Gq, Gv, u_limit)
        feedback_jacobian_into(Keff, Deff, B, Gq, Gv, active & 1, active & 2, Kj, Dj)
        if not (stiff_jacobian(qs, M0, C, gamma, Kj, Dj, L, cols, Jq, Jv)
                and factor_newton_matrix(hs, gauss_a, Jq, Jv, W, piv, W_inv)):
            return False
        for st in range(2):
            for m in range(n):
                Zv[m, st] = 0.0
        eta[0] = 1.0
        if solve_stages(qs, vs, hs, w_sub, M0, C, alpha, beta, gamma, Keff, Deff, B, Gq, Gv,
                        u_limit, True, gauss_a, W_inv, Zv, Zq, acc, Qs, Vs, L, residual,
                        step, eta) < 0:
            return False
        for m in range(n):
            qs[m] += gauss_d[0] * Zq[m, 0] + gauss_d[1] * Zq[m, 1]
            vs[m] += gauss_d[0] * Zv[m, 0] + gauss_d[1] * Zv[m, 1]
    for m in range(n):
        q[m] = qs[m]
        q_dot[m] = vs[m]
    return True


MAX_SUBSTEP_LEVEL = cython.declare(cython.int, 6)  # a failed saturating step is retried as
# 2, 4, ... 64 substeps

DIVERGED = cython.declare(cython.double, 1e8)  # |q| or |q'| beyond this: a sampled loop
# that went unstable (a bound no arm in the model's range reaches), stopped at once


def integrate_arm(h: cython.double, n_steps: cython.Py_ssize_t, stride: cython.Py_ssize_t,
                  q0: cython.double[::1], q_dot0: cython.double[::1],
                  w_stages: cython.double[:, :, ::1], M0: cython.double[:, ::1],
                  C: cython.double[:, ::1], alpha: cython.double[::1],
                  beta: cython.double[::1], gamma: cython.double[::1],
                  Keff: cython.double[:, ::1], Deff: cython.double[:, ::1],
                  B: cython.double[:, ::1], Gq: cython.double[:, ::1],
                  Gv: cython.double[:, ::1], u_limit: cython.double[::1],
                  saturate: cython.bint, sample_steps: cython.Py_ssize_t,
                  delay: cython.Py_ssize_t, w_samples: cython.double[:, ::1],
                  gauss_a: cython.double[:, ::1], gauss_d: cython.double[::1],
                  gauss_p: cython.double[:, ::1]) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                           int]:
    """Gauss-Legendre steps of the closed-loop arm (all arrays C-contiguous float64).

    Three loops (arm_trajectory): continuous linear feedback folded into Keff, Deff (w_stages
    (n_steps, 2, 2) holds w at the two stage times of every step); continuous saturating
    feedback (`saturate`: Keff, Deff without the feedback, u = clip(w - Gq q - Gv q') in the
    right-hand side); or sampled (sample_steps > 0: every sample_steps steps the commanded
    u = w_samples[j] - Gq q - Gv q' is computed from the state, and clip(u) of `delay`
    samples before is held over the period; w_stages is not used). Returns (q, q_dot) every
    `stride` steps, shapes (n_steps // stride + 1, N), the commanded torques of the samples
    (len(w_samples), 2) and a status: the step at which the solve failed or the state
    diverged, or -1. Runs without the GIL.
    """
    n: cython.Py_ssize_t = q0.shape[0]
    n_out: cython.Py_ssize_t = n_steps // stride + 1
    q_out_array = np.empty((n_out, n))
    q_dot_out_array = np.empty((n_out, n))
    u_samples_array = np.zeros((w_samples.shape[0], 2))
    q_out: cython.double[:, ::1] = q_out_array
    q_dot_out: cython.double[:, ::1] = q_dot_out_array
    u_samples: cython.double[:, ::1] = u_samples_array
    q: cython.double[::1] = np.empty(n)
    q_dot: cython.double[::1] = np.empty(n)
    L: cython.double[:, :, ::1] = np.zeros((n, n, 2))
    Jq: cython.double[:, ::1] = np.empty((n, n))
    Jv: cython.double[:, ::1] = np.empty((n, n))
    W: cython.double[:, ::1] = np.empty((2 * n, 2 * n))
    piv: cython.Py_ssize_t[::1] = np.empty(2 * n, dtype=np.intp)
    W_inv: cython.double[:, ::1] = np.empty((2 * n, 2 * n))
    cols: cython.double[:, ::1] = np.empty((n, 2))
    Zq: cython.double[:, ::1] = np.zeros((n, 2))
    Zv: cython.double[:, ::1] = np.zeros((n, 2))
    Zv_old: cython.double[:, ::1] = np.zeros((n, 2))
    acc: cython.double[:, ::1] = np.empty((n, 2))
    Qs: cython.double[:, ::1] = np.empty((n, 2))
    Vs: cython.double[:, ::1] = np.empty((n, 2))
    residual: cython.double[::1] = np.empty(2 * n)
    step: cython.double[::1] = np.empty(2 * n)
    w_held: cython.double[:, :, ::1] = np.zeros((1, 2, 2))  # a digital controller's torque
    w_sub: cython.double[:, ::1] = np.zeros((2, 2))
    qs: cython.double[::1] = np.empty(n)
    eta: cython.double[::1] = np.ones(1)  # Newton's convergence estimate (solve_stages)
    vs: cython.double[::1] = np.empty(n)
    advanced: cython.bint = False
    level: cython.int
    Kj: cython.double[:, ::1] = Keff  # the stiff matrices of the Newton Jacobian
    Dj: cython.double[:, ::1] = Deff
    if saturate:
        Kj = np.empty((n, n))
        Dj = np.empty((n, n))
    sampled: cython.bint = sample_steps > 0
    w_all: cython.double[:, :, ::1] = w_held if sampled else w_stages  # w at step kw's stages
    kw: cython.Py_ssize_t = 0
    infinity: cython.double = math.inf
    theta2_factored: cython.double = infinity
    active_factored: cython.int = -1
    active: cython.int = 0
    u0: cython.double
    iterations: cython.int = 0
    failed: cython.Py_ssize_t = -1
    k: cython.Py_ssize_t
    i: cython.Py_ssize_t
    j: cython.Py_ssize_t
    m: cython.Py_ssize_t
    with cython.nogil:
        for m in range(n):
            q[m] = q0[m]
            q_dot[m] = q_dot0[m]
            q_out[0, m] = q[m]
            q_dot_out[0, m] = q_dot[m]
        for k in range(n_steps):
            if sampled:
                if k % sample_steps == 0:  # a sample: read the sensors, hold a torque
                    j = k // sample_steps
                    u_samples[j, 0] = w_samples[j, 0] - dot(Gq[0], q) - dot(Gv[0], q_dot)
                    u_samples[j, 1] = w_samples[j, 1] - dot(Gq[1], q) - dot(Gv[1], q_dot)
                    for i in range(2):
                        u0 = 0.0
                        if j >= delay:
                            u0 = saturated(u_samples[j - delay, i], u_limit[i],
                                           u_limit[2 + i])
                        w_held[0, 0, i] = u0
                        w_held[0, 1, i] = u0
            else:
                kw = k
            if saturate:  # which joints are within their limits: the Jacobian's feedback
                active = saturation_state(q, q_dot, w_all[kw, 0], Gq, Gv, u_limit)
                if active != active_factored:
                    feedback_jacobian_into(Keff, Deff, B, Gq, Gv, active & 1, active & 2,
                                           Kj, Dj)
                    active_factored = active
                    theta2_factored = infinity
            # The Newton matrix depends on M(theta2): refactor when the elbow has turned or
            # Newton slowed down.
            if fabs(q[1] - theta2_factored) > REFACTOR_ANGLE or iterations > REFACTOR_ITERATIONS:
                theta2_factored = q[1]
                if not (stiff_jacobian(q, M0, C, gamma, Kj, Dj, L, cols, Jq, Jv)
                        and factor_newton_matrix(h, gauss_a, Jq, Jv, W, piv, W_inv)):
                    failed = k
                    break
            # Predictor: extrapolated collocation polynomial of the previous step.
            for i in range(2):
                for m in range(n):
                    Zv[m, i] = gauss_p[i, 0] * Zv_old[m, 0] + gauss_p[i, 1] * Zv_old[m, 1]
            iterations = solve_stages(q, q_dot, h, w_all[kw], M0, C, alpha, beta, gamma, Keff,
                                      Deff, B, Gq, Gv, u_limit, saturate, gauss_a, W_inv, Zv,
                                      Zq, acc, Qs, Vs, L, residual, step, eta)
            if iterations < 0:
                # Newton failed with the stiff Jacobian: retry with the full one at this
                # state, then let the next step start afresh.
                theta2_factored = infinity
                if not (full_jacobian(q, q_dot, w_all[kw, 0], M0, C, alpha, beta, gamma, Keff,
                                      Deff, B, Gq, Gv, u_limit, saturate, L, Qs, Vs, w_sub,
                                      acc, Jq, Jv)
                        and factor_newton_matrix(h, gauss_a, Jq, Jv, W, piv, W_inv)):
                    failed = k
                    break
                for i in range(2):
                    for m in range(n):
                        Zv[m, i] = 0.0
                eta[0] = 1.0
                iterations = solve_stages(q, q_dot, h, w_all[kw], M0, C, alpha, beta, gamma,
                                          Keff, Deff, B, Gq, Gv, u_limit, saturate, gauss_a,
                                          W_inv, Zv, Zq, acc, Qs, Vs, L, residual, step, eta)
            advanced = False
            if iterations < 0 and saturate:  # across a saturation kink: substeps
                for level in range(1, MAX_SUBSTEP_LEVEL + 1):
                    if sub_steps(q, q_dot, h, 1 << level, w_all[kw], M0, C, alpha, beta, gamma,
                                 Keff, Deff, B, Gq, Gv, u_limit, Kj, Dj, gauss_a, gauss_d, W,
                                 piv, W_inv, Zv, Zq, acc, Qs, Vs, L, residual, step, cols,
                                 Jq, Jv, w_sub, qs, vs, eta):
                        advanced = True
                        break
                active_factored = -1  # Kj, Dj and the Newton matrix made afresh next step
                theta2_factored = infinity
                iterations = 0
                for i in range(2):
                    for m in range(n):
                        Zv[m, i] = 0.0
                if not advanced:
                    failed = k
                    break
            if iterations < 0:
                failed = k
                break
            for m in range(n):
                if not advanced:
                    q[m] += gauss_d[0] * Zq[m, 0] + gauss_d[1] * Zq[m, 1]
                    q_dot[m] += gauss_d[0] * Zv[m, 0] + gauss_d[1] * Zv[m, 1]
                Zv_old[m, 0] = Zv[m, 0]
                Zv_old[m, 1] = Zv[m, 1]
                if sampled and not (fabs(q[m]) < DIVERGED and fabs(q_dot[m]) < DIVERGED):
                    failed = k + 1
            if (k + 1) % stride == 0:
                j = (k + 1) // stride
                for m in range(n):
                    q_out[j, m] = q[m]
                    q_dot_out[j, m] = q_dot[m]
            if failed >= 0:
                break
    return q_out_array, q_dot_out_array, u_samples_array, failed


# The Eq. 6 rigid reference -------------------------------------------------------------------
#
# The rigid arm under the computed torque of Eq. 6 is a smooth, non-stiff ODE in four
# variables: Butcher's explicit 6th-order method (7 stages; Butcher, J. Austral. Math. Soc. 4,
# 1964) takes it in steps of at most REFERENCE_STEP (shorter for fast Eq. 6 gains), aligned
# with the profile's breakpoints so that each step sees one polynomial piece of Eq. 4 (its
# jerk jumps at them, and with delta = 0 its acceleration; within a piece a step's first stage
# is the step before's end, evaluated already). The arm integrator needs the reference at its
# own, finer stage times, and a run at the steps of its output and control samples (one step
# in two at 1 kHz, one in seven in the explorer): there theta and theta' are the quintic
# Hermite polynomial through the steps' [theta, theta', theta''], and theta'' is Eq. 6 at that state
# (cos and sin of theta2 from those at the step's start: sincos_near). Against a DOP853
# solution at rtol 1e-13 this is as accurate as Gauss-Legendre steps of 0.5 ms were on the
# paper preset (theta 5e-13 rad, theta'' 1e-9 rad/s^2), and more accurate with delta = 0, for
# a seventh of the right-hand side evaluations.

REFERENCE_STEP = cython.declare(cython.double, 3e-3)  # [s], and at most
REFERENCE_STEP_RATE = cython.declare(cython.double, 0.12)  # over max(kv, sqrt(kp)), the
# fastest rate of the Eq. 6 error dynamics (an explicit method's steps must follow it)
# The method's coefficients, written as floats (compiled with cdivision, 1 / 3 would be 0):
BUTCHER_C = np.array([0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0 / 3.0, 1.0 / 2.0, 1.0 / 2.0, 1.0])
BUTCHER_A = np.zeros((7, 7))
BUTCHER_A[1, :1] = [1.0 / 3.0]
BUTCHER_A[2, :2] = [0.0, 2.0 / 3.0]
BUTCHER_A[3, :3] = [1.0 / 12.0, 1.0 / 3.0, -1.0 / 12.0]
BUTCHER_A[4, :4] = [-1.0 / 16.0, 9.0 / 8.0, -3.0 / 16.0, -3.0 / 8.0]
BUTCHER_A[5, :5] = [0.0, 9.0 / 8.0, -3.0 / 8.0, -3.0 / 4.0, 1.0 / 2.0]
BUTCHER_A[6, :6] = [9.0 / 44.0, -9.0 / 11.0, 63.0 / 44.0, 18.0 / 11.0, 0.0, -16.0 / 11.0]
BUTCHER_B = np.array([11.0 / 120.0, 0.0, 27.0 / 40.0, 27.0 / 40.0, -4.0 / 15.0, -4.0 / 15.0,
                       11.0 / 120.0])


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def piece_value(s: cython.double, piece: cython.Py_ssize_t, coefs: cython.double[:, ::1],
                first: cython.Py_ssize_t, rows: cython.Py_ssize_t) -> cython.double:
    """Value at local time s of one piece of a piecewise polynomial whose coefficients are
    coefs[first:first + rows, piece], highest power first."""
    value: cython.double = 0.0
    k: cython.Py_ssize_t
    for k in range(first, first + rows):
        value = value * s + coefs[k, piece]
    return value


NEAR_ANGLE = cython.declare(cython.double, 0.1)  # [rad] how far sincos_near's polynomials reach


@cython.cfunc
@cython.inline
@cython.nogil
@cython.exceptval(check=False)
def sincos_near(angle: cython.double, base: cython.double, cos_base: cython.double,
                sin_base: cython.double) -> tuple[cython.double, cython.double]:
    """(cos, sin) of `angle` from those of a `base` angle near it, by the angle-sum formulas
    with the Taylor polynomials of the difference d to d^9 (within 3e-17 for |d| <=
    NEAR_ANGLE: theta2 moves far less within one reference step), or by the library's
    functions farther away."""
    d: cython.double = angle - base
    if not -NEAR_ANGLE <= d <= NEAR_ANGLE:
        return cos(angle), sin(angle)
    d2: cython.double = d * d
    cos_d: cython.double = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (
        1.0 / 720.0 - d2 * (1.0 / 40320.0))))
    sin_d: cython.double = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (
        1.0 / 5040.0 - d2 * (1.0 / 362880.0)))))
    return cos_base * cos_d - sin_base * sin_d, sin_base * cos_d + cos_base * sin_d


@cython.cfunc
@cython.inline
@cython.nogil
@cython.exceptval(check=False)
def rigid_reference_rhs(piece: cython.Py_ssize_t, s: cython.double, y: cython.double[::1],
                        c: cython.double, coefs: cython.double[:, ::1],
                        constants: cython.double[::1], out: cython.double[::1]) -> cython.void:
    """Rigid arm under the Eq. 6 computed torque: y = [theta1, theta2, theta1', theta2'] at
    local time s of the profile's piece `piece` (past the last piece: after tf, at rest), c
    = cos(theta2) (the caller's: where it needs sin(theta2) too, both come from one sincos).
    coefs: the profile's acceleration, rate and position pieces (rows 0-3, 4-8, 9-14);
    constants: [peaks (2), eta0 (2), kp, kv, m11, m12, m22, l1e20, the final position, the
    shoulder's hub inertia]. out is y' and then M theta'' = u - N (six entries)."""
    p_acc: cython.double = 0.0
    p_rate: cython.double = 0.0
    p_pos: cython.double = constants[10]
    if piece < coefs.shape[1]:
        p_acc = piece_value(s, piece, coefs, 0, 4)
        p_rate = piece_value(s, piece, coefs, 4, 5)
        p_pos = piece_value(s, piece, coefs, 9, 6)
    kp: cython.double = constants[4]
    kv: cython.double = constants[5]
    m22: cython.double = constants[8]
    M11: cython.double = constants[6] + 2 * constants[9] * c
    M12: cython.double = constants[7] + constants[9] * c
    inverse_det: cython.double = 1.0 / (M11 * m22 - M12 * M12)
    # Eq. 6: M theta'' + N = u + Kp (eta - M theta) + Kv (eta' - M theta') + N
    r1: cython.double = (constants[0] * p_acc
                         + kp * (constants[2] + constants[0] * p_pos - M11 * y[0] - M12 * y[1])
                         + kv * (constants[0] * p_rate - M11 * y[2] - M12 * y[3]))
    r2: cython.double = (constants[1] * p_acc
                         + kp * (constants[3] + constants[1] * p_pos - M12 * y[0] - m22 * y[1])
                         + kv * (constants[1] * p_rate - M12 * y[2] - m22 * y[3]))
    out[0] = y[2]
    out[1] = y[3]
    out[2] = (m22 * r1 - M12 * r2) * inverse_det
    out[3] = (M11 * r2 - M12 * r1) * inverse_det
    out[4] = r1
    out[5] = r2


def _reference_intervals(t0: float, t_end: float, breaks: np.ndarray, kp: float,
                         kv: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """From t0 to t_end cut at the breakpoints inside: the intervals' ends (m + 1,), the
    reference steps each takes (m,), at most REFERENCE_STEP long and REFERENCE_STEP_RATE /
    max(kv, sqrt(kp)), and the profile's piece it lies in (m,; len(breaks) - 1: after tf)."""
    inside = [float(b) for b in breaks if t0 < b < t_end]
    ends = [t0, *inside, t_end]
    step = min(REFERENCE_STEP, REFERENCE_STEP_RATE / max(kv, math.sqrt(kp), 1e-300))
    counts = [max(1, math.ceil((b - a) / step - 1e-9)) if b > a else 0
              for a, b in pairwise(ends)]
    last = len(breaks) - 1
    pieces = [min(int(np.searchsorted(breaks, a, side="right")) - 1, last) for a in ends[:-1]]
    return (np.array(ends), np.array(counts, dtype=np.intp), np.array(pieces, dtype=np.intp))


def integrate_rigid_reference(t0: cython.double, h: cython.double, n_steps: cython.Py_ssize_t,
                              every: cython.Py_ssize_t, y0: cython.double[::1],
                              breaks: cython.double[::1], coefs: cython.double[:, ::1],
                              constants: cython.double[::1], gauss_c: cython.double[::1]
                              ) -> tuple[np.ndarray, np.ndarray]:
    """The Eq. 6 rigid arm from y0 at t0 (see above; coefs and constants as
    rigid_reference_rhs takes them) at the P = n_steps / every + 1 times t = t0 + k h of
    every `every`-th step (every divides n_steps) and at the P = 2 n_steps times
    t0 + (k + gauss_c[i]) h of every step: for each, one buffer (10 P,) of [theta, theta',
    theta'', u] (P, 2) each, then R and t (P,) each, every one contiguous."""
    if every < 1 or n_steps % every != 0:
        raise ValueError(f"every ({every}) must divide n_steps ({n_steps})")
    ends_array, counts_array, interval_pieces_array = _reference_intervals(
        t0, t0 + n_steps * h, np.asarray(breaks), constants[4], constants[5])
    ends: cython.double[::1] = ends_array
    counts: cython.Py_ssize_t[::1] = counts_array
    interval_pieces: cython.Py_ssize_t[::1] = interval_pieces_array
    n_ref: cython.Py_ssize_t = int(counts_array.sum())
    times: cython.double[::1] = np.empty(n_ref + 1)  # the reference steps' times
    pieces: cython.Py_ssize_t[::1] = np.empty(max(n_ref, 1), dtype=np.intp)  # and pieces
    # each reference step's start [theta, theta'], and its theta'' at both ends (on its piece)
    nodes: cython.double[:, ::1] = np.empty((n_ref + 1, 4))
    start_acc: cython.double[:, ::1] = np.empty((max(n_ref, 1), 2))
    end_acc: cython.double[:, ::1] = np.empty((max(n_ref, 1), 2))
    a: cython.double[:, ::1] = BUTCHER_A
    b: cython.double[::1] = BUTCHER_B
    c: cython.double[::1] = BUTCHER_C
    k_stages: cython.double[:, ::1] = np.zeros((7, 6))
    Y: cython.double[::1] = np.empty(4)
    f: cython.double[::1] = np.empty(6)
    # the steps' and the stages' values (see above), written in time order: the step k, then
    # its stages
    n_kept: cython.Py_ssize_t = n_steps // every + 1  # the steps whose values are kept
    values_array = np.empty(10 * n_kept + 20 * n_steps)  # the steps', the stages'
    values: cython.double[::1] = values_array
    base: cython.Py_ssize_t  # where the step's or stage's buffer starts in it
    n_points: cython.Py_ssize_t
    point: cython.Py_ssize_t
    stage: cython.Py_ssize_t
    quintic: cython.double[:, ::1] = np.empty((2, 6))  # theta's polynomial on one step, in x
    hermite_step: cython.Py_ssize_t = -1  # the step it is for
    last: cython.Py_ssize_t = breaks.shape[0] - 1
    l1e20: cython.double = constants[9]
    hub_inertia: cython.double = constants[11]
    j: cython.Py_ssize_t
    i: cython.Py_ssize_t
    m: cython.Py_ssize_t
    k: cython.Py_ssize_t
    e: cython.Py_ssize_t
    piece: cython.Py_ssize_t
    H: cython.double
    per_H: cython.double = 0.0  # 1 / H of the step the quintic is for
    s: cython.double
    t: cython.double
    x: cython.double
    y_a: cython.double
    v_a: cython.double
    a_a: cython.double
    y_b: cython.double
    v_b: cython.double
    a_b: cython.double
    bias: cython.double
    u1: cython.double
    cos2: cython.double
    sin2: cython.double
    # cos and sin of theta2 at the start of the reference step the arm's time is in (at y0
    # until the first step is reached, or for good where no time passes)
    cos_start: cython.double = cos(y0[1])
    sin_start: cython.double = sin(y0[1])
    with cython.nogil:
        j = 0
        for i in range(counts.shape[0]):
            for k in range(counts[i]):
                times[j] = ends[i] + (ends[i + 1] - ends[i]) * k / counts[i]
                pieces[j] = interval_pieces[i]
                j += 1
        times[n_ref] = ends[counts.shape[0]]
        pieces[0] = interval_pieces[0]  # (also where no time passes)
        for m in range(4):
            nodes[0, m] = y0[m]
        for j in range(n_ref):
            piece = pieces[j]
            s = times[j] - breaks[min(piece, last)]
            H = times[j + 1] - times[j]
            for i in range(7):
                if i == 0 and j > 0 and pieces[j - 1] == piece:  # the last step's end: f
                    for m in range(6):
                        k_stages[0, m] = f[m]
                    continue
                for m in range(4):
                    Y[m] = nodes[j, m]
                    for k in range(i):
                        Y[m] += H * a[i, k] * k_stages[k, m]
                rigid_reference_rhs(piece, s + c[i] * H, Y, cos(Y[1]), coefs, constants,
                                    k_stages[i])
            for m in range(4):
                Y[m] = nodes[j, m]
                for i in range(7):
                    Y[m] += H * b[i] * k_stages[i, m]
                nodes[j + 1, m] = Y[m]
            rigid_reference_rhs(piece, s + H, Y, cos(Y[1]), coefs, constants, f)
            start_acc[j, 0] = k_stages[0, 2]
            start_acc[j, 1] = k_stages[0, 3]
            end_acc[j, 0] = f[2]
            end_acc[j, 1] = f[3]
        # At the arm's times: theta, theta' from the quintic Hermite polynomial through the
        # reference steps, theta'' from Eq. 6, u = M theta'' + N (Eq. 1).
        j = 0
        for e in range(3 * n_steps + 1):  # step k = e // 3, then its two stages
            k, stage = e // 3, e % 3
            if stage == 0:
                if k % every != 0:
                    continue
                t = t0 + k * h
                base, n_points, point = 0, n_kept, k // every
            else:
                t = t0 + (k + gauss_c[stage - 1]) * h
                base, n_points, point = 10 * n_kept, 2 * n_steps, 2 * k + stage - 1
            if n_ref == 0:  # no time passes: the start itself
                for m in range(4):
                    Y[m] = nodes[0, m]
                piece = pieces[0]
                s = t - breaks[min(piece, last)]
            else:
                while j < n_ref - 1 and t >= times[j + 1]:
                    j += 1
                if j != hermite_step:  # the quintic through step j's ends, in powers of x
                    hermite_step = j
                    H = times[j + 1] - times[j]
                    per_H = 1.0 / H
                    cos_start, sin_start = cos(nodes[j, 1]), sin(nodes[j, 1])
                    for m in range(2):
                        y_a, v_a, a_a = (nodes[j, m], H * nodes[j, m + 2],
                                         H * H * start_acc[j, m])
                        y_b, v_b, a_b = (nodes[j + 1, m], H * nodes[j + 1, m + 2],
                                         H * H * end_acc[j, m])
                        quintic[m, 0] = y_a
                        quintic[m, 1] = v_a
                        quintic[m, 2] = 0.5 * a_a
                        quintic[m, 3] = 10 * (y_b - y_a) - 6 * v_a - 4 * v_b - 1.5 * a_a + 0.5 * a_b
                        quintic[m, 4] = 15 * (y_a - y_b) + 8 * v_a + 7 * v_b + 1.5 * a_a - a_b
                        quintic[m, 5] = 6 * (y_b - y_a) - 3 * (v_a + v_b) - 0.5 * (a_a - a_b)
                x = (t - times[j]) * per_H
                for m in range(2):
                    Y[m] = (((((quintic[m, 5] * x + quintic[m, 4]) * x + quintic[m, 3]) * x
                              + quintic[m, 2]) * x + quintic[m, 1]) * x + quintic[m, 0])
                    Y[m + 2] = ((((5 * quintic[m, 5] * x + 4 * quintic[m, 4]) * x
                                  + 3 * quintic[m, 3]) * x + 2 * quintic[m, 2]) * x
                                + quintic[m, 1]) * per_H
                piece = pieces[j]
                s = t - breaks[min(piece, last)]
            cos2, sin2 = sincos_near(Y[1], nodes[j, 1], cos_start, sin_start)
            rigid_reference_rhs(piece, s, Y, cos2, coefs, constants, f)
            bias = l1e20 * sin2
            for m in range(2):
                values[base + 2 * point + m] = Y[m]
                values[base + 2 * n_points + 2 * point + m] = Y[m + 2]
                values[base + 4 * n_points + 2 * point + m] = f[2 + m]
            u1 = f[4] - bias * (2 * Y[2] + Y[3]) * Y[3]
            values[base + 6 * n_points + 2 * point] = u1
            values[base + 6 * n_points + 2 * point + 1] = f[5] + bias * Y[2] * Y[2]
            values[base + 8 * n_points + point] = hub_inertia * f[2] - u1  # R = I1 theta1'' - u1
            values[base + 9 * n_points + point] = t
    return values_array[:10 * n_kept], values_array[10 * n_kept:]


# The rigid arm under smoothed bang-bang torques (flexarm_core.minimum_time) -----------------

@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def bang_bang_segments(p: cython.double[::1], k1: cython.Py_ssize_t,
                       signs: cython.double[::1], delta: cython.double,
                       u_max: cython.double[::1], steps: cython.double[:, ::1],
                       points: cython.double[::1], breaks: cython.double[::1],
                       cubics: cython.double[:, :, ::1]) -> cython.Py_ssize_t:
    """Both joints' smoothed bang-bang torques [N m] as cubics between breakpoints, from
    p = [tf, joint 1's k1 switch times, joint 2's switch times] (minimum_time.cubic_steps
    explains the steps). Writes breaks[0] = 0 < ... < breaks[n] = tf and cubics[seg, joint]
    (powers 0..3 of s = t - breaks[seg]); returns the number of segments n. Scratch: steps
    (len(p) + 3, 4), points (2 len(p) + 8)."""
    tf: cython.double = p[0]
    n_steps: cython.Py_ssize_t = 0
    joint: cython.Py_ssize_t
    first: cython.Py_ssize_t
    count: cython.Py_ssize_t
    i: cython.Py_ssize_t
    j: cython.Py_ssize_t
    level: cython.double
    for joint in range(2):
        first = 1 if joint == 0 else 1 + k1
        count = k1 if joint == 0 else p.shape[0] - 1 - k1
        level = signs[joint]
        steps[n_steps, 0] = 0.0  # the rise: start, width, jump, joint
        steps[n_steps, 1] = delta
        steps[n_steps, 2] = level
        steps[n_steps, 3] = joint
        n_steps += 1
        for i in range(count):  # a turn at each switch
            steps[n_steps, 0] = p[first + i] - delta
            steps[n_steps, 1] = 2.0 * delta
            steps[n_steps, 2] = -2.0 * level
            steps[n_steps, 3] = joint
            level = -level
            n_steps += 1
        steps[n_steps, 0] = tf - delta  # the fall
        steps[n_steps, 1] = delta
        steps[n_steps, 2] = -level
        steps[n_steps, 3] = joint
        n_steps += 1
    # The breakpoints: 0, tf and every step's start and end, sorted, rounding-level gaps
    # merged.
    n_points: cython.Py_ssize_t = 2
    points[0] = 0.0
    points[1] = tf
    x: cython.double
    for i in range(n_steps):
        for j in range(2):
            x = steps[i, 0] + j * steps[i, 1]
            points[n_points] = min(max(x, 0.0), tf)
            n_points += 1
    for i in range(1, n_points):  # insertion sort
        x = points[i]
        j = i - 1
        while j >= 0 and points[j] > x:
            points[j + 1] = points[j]
            j -= 1
        points[j + 1] = x
    n_breaks: cython.Py_ssize_t = 1
    breaks[0] = 0.0
    for i in range(1, n_points):
        if points[i] - breaks[n_breaks - 1] > 1e-12 * tf:
            breaks[n_breaks] = points[i]
            n_breaks += 1
    breaks[n_breaks - 1] = tf
    # Each segment's cubic: the sum of the steps, expanded in powers of s.
    seg: cython.Py_ssize_t
    a: cython.double
    middle: cython.double
    d: cython.double
    jump: cython.double
    for seg in range(n_breaks - 1):
        a = breaks[seg]
        middle = 0.5 * (a + breaks[seg + 1])
        for joint in range(2):
            for j in range(4):
                cubics[seg, joint, j] = 0.0
        for i in range(n_steps):
            joint = cython.cast(cython.Py_ssize_t, steps[i, 3])
            jump = steps[i, 2] * u_max[joint]
            if middle >= steps[i, 0] + steps[i, 1]:  # the step is complete
                cubics[seg, joint, 0] += jump
            elif middle > steps[i, 0]:  # r((a + s - start) / width), r(x) = 3x^2 - 2x^3
                d = 1.0 / steps[i, 1]
                x = (a - steps[i, 0]) * d
                cubics[seg, joint, 0] += jump * (3.0 * x * x - 2.0 * x * x * x)
                cubics[seg, joint, 1] += jump * (6.0 * x - 6.0 * x * x) * d
                cubics[seg, joint, 2] += jump * (3.0 - 6.0 * x) * d * d
                cubics[seg, joint, 3] += jump * -2.0 * d * d * d
    return n_breaks - 1


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def rigid_rates(y: cython.double[::1], u1: cython.double, u2: cython.double,
                arm: cython.double[::1], out: cython.double[::1]) -> cython.void:
    """y' of the rigid arm of Eq. 1 under torques u: y = [theta1, theta2, theta1', theta2'],
    arm = [m11, m12, m22, k] (minimum_time.RigidArm)."""
    c: cython.double = cos(y[1])
    s: cython.double = sin(y[1])
    m11: cython.double = arm[0] + 2.0 * arm[3] * c
    m12: cython.double = arm[1] + arm[3] * c
    f1: cython.double = u1 + arm[3] * s * (2.0 * y[2] + y[3]) * y[3]  # u - N
    f2: cython.double = u2 - arm[3] * s * y[2] * y[2]
    det: cython.double = m11 * arm[2] - m12 * m12
    out[0] = y[2]
    out[1] = y[3]
    out[2] = (arm[2] * f1 - m12 * f2) / det
    out[3] = (m11 * f2 - m12 * f1) / det


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def cubic_at(cubics: cython.double[:, :, ::1], seg: cython.Py_ssize_t, joint: cython.Py_ssize_t,
             s: cython.double) -> cython.double:
    return (cubics[seg, joint, 0] + s * (cubics[seg, joint, 1] + s * (
        cubics[seg, joint, 2] + s * cubics[seg, joint, 3])))


@cython.cfunc
@cython.nogil
@cython.exceptval(check=False)
def rigid_rk4(y: cython.double[::1], breaks: cython.double[::1],
              cubics: cython.double[:, :, ::1], first: cython.Py_ssize_t,
              n_segments: cython.Py_ssize_t, steps_per_segment: cython.Py_ssize_t,
              max_step: cython.double, arm: cython.double[::1], k: cython.double[:, ::1],
              stage: cython.double[::1], y_starts: cython.double[:, ::1],
              t_out: cython.double[::1], y_out: cython.double[:, ::1],
              acc_end: cython.double[:, ::1]) -> cython.Py_ssize_t:
    """Classical RK4 of the rigid arm under the torques from y at breaks[first] to tf, in
    place: steps_per_segment steps per segment, or more where a step would exceed max_step
    (> 0). With y_starts not empty, y at each segment's start goes to its row. With t_out not
    empty, every step's start time, [theta, theta'] and theta'' (under the step's own torque)
    go to t_out, y_out, the last row being tf, and the step's theta'' at its end to acc_end
    (they differ from the next row's where the torque jumps, delta = 0). Returns the number of
    steps taken, -1 if y went non-finite. Scratch: k (5, 4), stage (4)."""
    seg: cython.Py_ssize_t
    i: cython.Py_ssize_t
    m: cython.Py_ssize_t
    n: cython.Py_ssize_t
    taken: cython.Py_ssize_t = 0
    store: cython.bint = t_out.shape[0] > 0
    h: cython.double
    s: cython.double
    length: cython.double
    for seg in range(first, n_segments):
        if y_starts.shape[0] > 0:
            for m in range(4):
                y_starts[seg, m] = y[m]
        length = breaks[seg + 1] - breaks[seg]
        n = steps_per_segment
        if max_step > 0.0 and length > n * max_step:
            n = cython.cast(cython.Py_ssize_t, length / max_step) + 1
        h = length / n
        for i in range(n):
            s = i * h
            if store and i > 0:  # the previous step's end, under the same torque
                for m in range(4):
                    k[0, m] = k[4, m]
            else:
                rigid_rates(y, cubic_at(cubics, seg, 0, s), cubic_at(cubics, seg, 1, s), arm,
                            k[0])
            if store:
                t_out[taken] = breaks[seg] + s
                for m in range(4):
                    y_out[taken, m] = y[m]
                y_out[taken, 4] = k[0, 2]
                y_out[taken, 5] = k[0, 3]
            for m in range(4):
                stage[m] = y[m] + 0.5 * h * k[0, m]
            rigid_rates(stage, cubic_at(cubics, seg, 0, s + 0.5 * h),
                        cubic_at(cubics, seg, 1, s + 0.5 * h), arm, k[1])
            for m in range(4):
                stage[m] = y[m] + 0.5 * h * k[1, m]
            rigid_rates(stage, cubic_at(cubics, seg, 0, s + 0.5 * h),
                        cubic_at(cubics, seg, 1, s + 0.5 * h), arm, k[2])
            for m in range(4):
                stage[m] = y[m] + h * k[2, m]
            rigid_rates(stage, cubic_at(cubics, seg, 0, s + h), cubic_at(cubics, seg, 1, s + h),
                        arm, k[3])
            for m in range(4):
                y[m] += h / 6.0 * (k[0, m] + 2.0 * k[1, m] + 2.0 * k[2, m] + k[3, m])
            if store:
                rigid_rates(y, cubic_at(cubics, seg, 0, s + h),
                            cubic_at(cubics, seg, 1, s + h), arm, k[4])
                acc_end[taken, 0] = k[4, 2]
                acc_end[taken, 1] = k[4, 3]
            taken += 1
        for m in range(4):
            if not isfinite(y[m]):
                return -1
    if store:  # the end, at tf
        t_out[taken] = breaks[n_segments]
        for m in range(4):
            y_out[taken, m] = y[m]
        y_out[taken, 4] = k[4, 2]
        y_out[taken, 5] = k[4, 3]
    return taken


@cython.cclass
class BangBangShooting:
    """The terminal conditions of the rigid arm under one structure's smoothed bang-bang
    torques (bang_bang_segments) at one smoothing time, and their solution.

    For p = [tf, joint 1's k1 switch times, joint 2's switch times], F(p) = (y(tf) - goal)
    scale, y(tf) the state at tf from y0 by RK4 with steps_per_segment steps per segment (a
    fixed count, so F is smooth in p). Its Jacobian is forward differences of fd_step, each
    perturbed shot taken up where its torques first differ from p's; dF/d delta likewise
    (from the start)."""

    k1: cython.Py_ssize_t
    n: cython.Py_ssize_t
    delta: cython.double
    steps_per_segment: cython.Py_ssize_t
    fd_step: cython.double
    signs: cython.double[::1]
    u_max: cython.double[::1]
    y0: cython.double[::1]
    arm: cython.double[::1]
    goal: cython.double[::1]
    scale: cython.double[::1]
    # scratch
    steps: cython.double[:, ::1]
    points: cython.double[::1]
    base_breaks: cython.double[::1]
    base_cubics: cython.double[:, :, ::1]
    y_starts: cython.double[:, ::1]
    breaks: cython.double[::1]
    cubics: cython.double[:, :, ::1]
    q: cython.double[::1]
    y: cython.double[::1]
    k: cython.double[:, ::1]
    stage: cython.double[::1]
    trial: cython.double[::1]
    r_trial: cython.double[::1]
    J_trial: cython.double[:, ::1]
    d: cython.double[::1]
    system: cython.double[:, ::1]
    rhs: cython.double[::1]
    piv: cython.Py_ssize_t[::1]
    met: cython.int[::1]
    held: cython.int[::1]

    def __init__(self, n: int, k1: int, signs: np.ndarray, delta: float, u_max: np.ndarray,
                 y0: np.ndarray, arm: np.ndarray, goal: np.ndarray, scale: np.ndarray,
                 steps_per_segment: int, fd_step: float, n_bounds: int) -> None:
        size = 2 * n + 8  # breakpoints at most (bang_bang_segments)
        self.n, self.k1, self.delta = n, k1, delta
        self.steps_per_segment, self.fd_step = steps_per_segment, fd_step
        self.signs, self.u_max, self.y0 = _c(signs), _c(u_max), _c(y0)
        self.arm, self.goal, self.scale = _c(arm), _c(goal), _c(scale)
        self.steps = np.empty((n + 3, 4))
        self.points = np.empty(size)
        self.base_breaks = np.empty(size)
        self.base_cubics = np.empty((size, 2, 4))
        self.y_starts = np.empty((size, 4))
        self.breaks = np.empty(size)
        self.cubics = np.empty((size, 2, 4))
        self.q = np.empty(n)
        self.y = np.empty(4)
        self.k = np.empty((5, 4))
        self.stage = np.empty(4)
        self.trial = np.empty(n)
        self.r_trial = np.empty(4)
        self.J_trial = np.empty((4, n))
        self.d = np.empty(n)
        self.system = np.empty((n + n_bounds, n + n_bounds))
        self.rhs = np.empty(n + n_bounds)
        self.piv = np.empty(n + n_bounds, dtype=np.intp)
        self.met = np.empty(n_bounds, dtype=np.intc)
        self.held = np.empty(n_bounds, dtype=np.intc)

    @cython.cfunc
    @cython.nogil
    @cython.exceptval(check=False)
    def shoot(self, p: cython.double[::1], r: cython.double[::1], J: cython.double[:, ::1],
              dF: cython.double[::1], jacobian: cython.bint,
              by_delta: cython.bint) -> cython.bint:
        """F(p) into r, with `jacobian` dF/dp into J (4, n), with `by_delta` dF/d delta into
        dF; False if the shooting went non-finite."""
        n: cython.Py_ssize_t = self.n
        none: cython.double[::1] = self.points[:0]
        none2: cython.double[:, ::1] = self.k[:0, :]
        column: cython.Py_ssize_t
        m: cython.Py_ssize_t
        first: cython.Py_ssize_t
        n_segments: cython.Py_ssize_t
        same: cython.bint
        n_base: cython.Py_ssize_t = bang_bang_segments(
            p, self.k1, self.signs, self.delta, self.u_max, self.steps, self.points,
            self.base_breaks, self.base_cubics)
        for m in range(4):
            self.y[m] = self.y0[m]
        if rigid_rk4(self.y, self.base_breaks, self.base_cubics, 0, n_base,
                     self.steps_per_segment, 0.0, self.arm, self.k, self.stage, self.y_starts,
                     none, none2, none2) < 0:
            return False
        for m in range(4):
            r[m] = (self.y[m] - self.goal[m]) * self.scale[m]
        for column in range(n + 1):  # n: delta
            if (column < n and not jacobian) or (column == n and not by_delta):
                continue
            for m in range(n):
                self.q[m] = p[m]
            if column < n:
                self.q[column] += self.fd_step
            n_segments = bang_bang_segments(
                self.q, self.k1, self.signs, self.delta + (self.fd_step if column == n else 0.0),
                self.u_max, self.steps, self.points, self.breaks, self.cubics)
            first = 0  # the first segment whose torques differ from p's
            same = True
            while same and first < n_segments - 1 and first < n_base - 1:
                same = self.breaks[first + 1] == self.base_breaks[first + 1]
                for m in range(4):
                    same = same and (self.cubics[first, 0, m] == self.base_cubics[first, 0, m]
                                     and self.cubics[first, 1, m] == self.base_cubics[first, 1, m])
                if same:
                    first += 1
            for m in range(4):
                self.y[m] = self.y_starts[first, m]
            if rigid_rk4(self.y, self.breaks, self.cubics, first, n_segments,
                         self.steps_per_segment, 0.0, self.arm, self.k, self.stage,
                         self.y_starts[:0, :], none, none2, none2) < 0:
                return False
            for m in range(4):
                if column < n:
                    J[m, column] = ((self.y[m] - self.goal[m]) * self.scale[m] - r[m]) / (
                        self.fd_step)
                else:
                    dF[m] = ((self.y[m] - self.goal[m]) * self.scale[m] - r[m]) / self.fd_step
        return True

    def __call__(self, p: np.ndarray, jacobian: bool = True, by_delta: bool = False
                 ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """(F, dF/dp or None, dF/d delta or None) at p; F is NaN where the shooting went
        non-finite."""
        r = np.empty(4)
        J = np.empty((4, self.n))
        dF = np.empty(4)
        if not self.shoot(_c(p), r, J, dF, jacobian, by_delta):
            r[:] = math.nan
        return r, (J if jacobian else None), (dF if by_delta else None)

    @cython.cfunc
    @cython.nogil
    @cython.exceptval(check=False)
    def ordered(self, p: cython.double[::1]) -> cython.void:
        """Each joint's switch times clipped into delta <= tau_1 <= ... <= tf - delta."""
        joint: cython.Py_ssize_t
        i: cython.Py_ssize_t
        first: cython.Py_ssize_t
        last: cython.Py_ssize_t
        earliest: cython.double
        for joint in range(2):
            first = 1 if joint == 0 else 1 + self.k1
            last = 1 + self.k1 if joint == 0 else self.n
            earliest = self.delta
            for i in range(first, last):
                p[i] = min(max(p[i], earliest), p[0] - self.delta)
                earliest = p[i]

    @cython.cfunc
    @cython.nogil
    @cython.exceptval(check=False)
    def held_step(self, J: cython.double[:, ::1], r: cython.double[::1],
                  A: cython.double[:, ::1], damping: cython.double,
                  hold_met: cython.bint) -> cython.bint:
        """The Levenberg-Marquardt step into self.d, the d minimising |J d + r|^2 +
        damping |d|^2 with A_i d = 0 for the bounds held: those met that it would cross, or
        with hold_met all those met; False if its system is singular."""
        n: cython.Py_ssize_t = self.n
        m: cython.Py_ssize_t = A.shape[0]
        i: cython.Py_ssize_t
        j: cython.Py_ssize_t
        c: cython.Py_ssize_t
        size: cython.Py_ssize_t
        largest: cython.double
        rate: cython.double
        crossing: cython.bint = True
        for i in range(m):
            self.held[i] = 1 if hold_met and self.met[i] else 0
        while crossing:
            size = n
            for i in range(m):
                size += self.held[i]
            system: cython.double[:, ::1] = self.system[:size, :size]
            rhs: cython.double[::1] = self.rhs[:size]
            for i in range(n):
                for j in range(n):
                    system[i, j] = 0.0
                    for c in range(4):
                        system[i, j] += J[c, i] * J[c, j]
                system[i, i] += damping
                rhs[i] = 0.0
                for c in range(4):
                    rhs[i] -= J[c, i] * r[c]
            size = n
            for i in range(m):
                if self.held[i]:
                    for j in range(n):
                        system[size, j] = A[i, j]
                        system[j, size] = A[i, j]
                    for j in range(n, system.shape[0]):
                        system[size, j] = 0.0
                        system[j, size] = 0.0
                    rhs[size] = 0.0
                    size += 1
            if not lu_factor(system, self.piv[:size]):
                return False
            lu_solve(system, self.piv[:size], rhs)
            largest = 0.0
            for j in range(n):
                self.d[j] = rhs[j]
                largest = max(largest, fabs(rhs[j]))
            crossing = False
            for i in range(m):
                if self.met[i] and not self.held[i]:
                    rate = 0.0
                    for j in range(n):
                        rate += A[i, j] * self.d[j]
                    if rate < -1e-12 * largest:
                        self.held[i] = 1
                        crossing = True
        return True

    def solve(self, p_start: np.ndarray, A_bounds: np.ndarray, b_bounds: np.ndarray,
              iterations: cython.Py_ssize_t, feasible: cython.double, at_bound: cython.double,
              hold_met: cython.bint) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(p, F, dF/dp) with F(p) = 0 by Levenberg-Marquardt from p_start within the bounds
        A p >= b (the least damping first, Gauss-Newton's minimum-norm step; a bound met and
        crossed by a step is held, a step is cut short where it meets another; with hold_met
        every bound met is held and the damping kept least: Newton where they fix p), or
        None if it does not converge within `iterations`."""
        n: cython.Py_ssize_t = self.n
        p_array = np.array(p_start, dtype=float)
        r_array = np.empty(4)
        J_array = np.empty((4, n))
        p: cython.double[::1] = p_array
        r: cython.double[::1] = r_array
        J: cython.double[:, ::1] = J_array
        A: cython.double[:, ::1] = _c(A_bounds)
        b: cython.double[::1] = _c(b_bounds)
        m: cython.Py_ssize_t = A.shape[0]
        i: cython.Py_ssize_t
        j: cython.Py_ssize_t
        c: cython.Py_ssize_t
        iteration: cython.Py_ssize_t
        solved: cython.bint = False
        failed: cython.bint = False
        accepted: cython.bint
        size: cython.double
        norm_J: cython.double = 0.0
        least: cython.double
        damping: cython.double
        fraction: cython.double
        slack: cython.double
        rate: cython.double
        largest: cython.double
        linear: cython.double
        predicted: cython.double
        actual: cython.double
        with cython.nogil:
            self.ordered(p)
            if not self.shoot(p, r, J, r, True, False):
                failed = True
            else:
                for c in range(4):
                    for j in range(n):
                        norm_J += J[c, j] * J[c, j]
                least = 1e-12 * norm_J
                damping = least
                for iteration in range(iterations):  # noqa: B007 (C loop counter)
                    largest = 0.0
                    for c in range(4):
                        largest = max(largest, fabs(r[c]))
                    if largest <= feasible:
                        solved = True
                        break
                    size = 0.0
                    for c in range(4):
                        size += r[c] * r[c]
                    for i in range(m):
                        slack = -b[i]
                        for j in range(n):
                            slack += A[i, j] * p[j]
                        self.met[i] = slack <= at_bound * (1.0 + p[0])
                    accepted = False
                    while not accepted:
                        fraction = 0.0
                        if self.held_step(J, r, A, damping, hold_met):
                            # the largest fraction of d that keeps the bounds not met
                            largest = 0.0
                            for j in range(n):
                                largest = max(largest, fabs(self.d[j]))
                            fraction = 1.0
                            for i in range(m):
                                if self.met[i]:
                                    continue
                                rate = 0.0
                                slack = -b[i]
                                for j in range(n):
                                    rate += A[i, j] * self.d[j]
                                    slack += A[i, j] * p[j]
                                if rate < -1e-12 * largest:
                                    fraction = min(fraction, max(slack, 0.0) / -rate)
                        for j in range(n):
                            self.trial[j] = p[j] + fraction * self.d[j]
                        self.ordered(self.trial)
                        predicted = size
                        for c in range(4):
                            linear = r[c]
                            for j in range(n):
                                linear += J[c, j] * (self.trial[j] - p[j])
                            predicted -= linear * linear
                        if self.shoot(self.trial, self.r_trial, self.J_trial, self.r_trial, True,
                                      False):
                            actual = size
                            for c in range(4):
                                actual -= self.r_trial[c] * self.r_trial[c]
                            accepted = actual > 0.25 * predicted and predicted > 0.0
                        if accepted:
                            if not hold_met:
                                damping = max(least, damping / 10.0)
                        else:
                            damping = max(10.0 * damping, 1e-6 * norm_J)
                            if damping > 1e4 * norm_J:
                                break
                    if not accepted:
                        break
                    for j in range(n):
                        p[j] = self.trial[j]
                    for c in range(4):
                        r[c] = self.r_trial[c]
                        for j in range(n):
                            J[c, j] = self.J_trial[c, j]
        if failed or not solved:
            return None
        return p_array, r_array, J_array


def bang_bang_torques(p: cython.double[::1], k1: cython.Py_ssize_t, signs: cython.double[::1],
                      delta: cython.double,
                      u_max: cython.double[::1]) -> tuple[np.ndarray, np.ndarray]:
    """The smoothed bang-bang torques of p [N m]: breaks (n + 1,) from 0 to tf and the
    cubics (n, 2, 4), powers 0..3 of t - breaks[seg] (bang_bang_segments)."""
    n_p: cython.Py_ssize_t = p.shape[0]
    breaks_array = np.empty(2 * n_p + 8)
    cubics_array = np.empty((2 * n_p + 8, 2, 4))
    n_segments: cython.Py_ssize_t = bang_bang_segments(
        p, k1, signs, delta, u_max, np.empty((n_p + 3, 4)), np.empty(2 * n_p + 8),
        breaks_array, cubics_array)
    return breaks_array[:n_segments + 1].copy(), cubics_array[:n_segments].copy()


def rigid_trajectory(breaks: cython.double[::1], cubics: cython.double[:, :, ::1],
                     y0: cython.double[::1], arm: cython.double[::1],
                     steps_per_segment: cython.Py_ssize_t,
                     max_step: cython.double) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rigid arm from y0 at t = 0 under the torques (breaks, cubics as bang_bang_torques
    gives them) by RK4 steps of at most max_step, at least steps_per_segment a segment: the
    step times (n + 1,), [theta, theta', theta''] at them (n + 1, 6) (theta'' under the torque
    of the step that starts there) and theta'' at each step's end (n, 2); NaN if the
    integration went non-finite."""
    n_segments: cython.Py_ssize_t = breaks.shape[0] - 1
    total: cython.Py_ssize_t = 0
    seg: cython.Py_ssize_t
    n: cython.Py_ssize_t
    length: cython.double
    for seg in range(n_segments):
        length = breaks[seg + 1] - breaks[seg]
        n = steps_per_segment
        if max_step > 0.0 and length > n * max_step:
            n = cython.cast(cython.Py_ssize_t, length / max_step) + 1
        total += n
    t_array = np.empty(total + 1)
    y_array = np.empty((total + 1, 6))
    acc_end_array = np.empty((total, 2))
    y: cython.double[::1] = np.array(y0, dtype=float)
    if rigid_rk4(y, breaks, cubics, 0, n_segments, steps_per_segment, max_step, arm,
                 np.empty((5, 4)), np.empty(4), np.empty((0, 4)), t_array, y_array,
                 acc_end_array) < 0:
        y_array[:] = math.nan
    return t_array, y_array, acc_end_array


# Keyword entry points ------------------------------------------------------------------------


def _c(a: object) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float)


NO_SAMPLES = np.zeros((0, 2))


def arm_trajectory(*, h: float, n_steps: int, stride: int, q0: np.ndarray, q_dot0: np.ndarray,
                   w_stages: np.ndarray, M0: np.ndarray, C: np.ndarray, alpha: np.ndarray,
                   beta: np.ndarray, gamma: np.ndarray, stiffness: np.ndarray,
                   damping: np.ndarray, input_matrix: np.ndarray,
                   Gq: np.ndarray | None = None, Gv: np.ndarray | None = None,
                   torque_limit: np.ndarray | None = None, sample_steps: int = 0,
                   delay: int = 0, w_samples: np.ndarray | None = None,
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """The closed-loop arm M(q) q'' + h(q, q') + stiffness q + damping q' = B u, with
    M(q) from M0, C, alpha, beta, gamma (model.mass_matrix) and B = input_matrix, from
    (q0, q_dot0) in n_steps Gauss-Legendre steps of h [s].

    Without Gq, Gv: u = w(t), w_stages (n_steps, 2, 2) being w at the two stage times of each
    step (linear feedback folded into stiffness and damping). With Gq, Gv (2, N) and
    torque_limit (2,) (a limit <= 0: none), or (4,) with the half-widths of a dead zone
    applied before the limits: u = clip(w - Gq q - Gv q'), continuously, or
    with sample_steps > 0 sampled every sample_steps steps, u_j = w_samples[j] - Gq q - Gv q'
    at the sample, clip(u_{j - delay}) held over the period (zero before). Returns q and q'
    every `stride` steps, (n_out, N) each, the sampled commanded torques (len(w_samples), 2)
    and the step at which the integrator failed or the state diverged, or -1."""
    feedback = Gq is not None
    n = len(q0)
    Gq = np.zeros((2, n)) if Gq is None else Gq
    Gv = np.zeros((2, n)) if Gv is None else Gv
    limit = np.zeros(4)
    if torque_limit is not None:
        limit[:len(torque_limit)] = torque_limit
    samples = NO_SAMPLES if w_samples is None else w_samples
    saturate = feedback and sample_steps == 0
    return integrate_arm(h, n_steps, stride, _c(q0), _c(q_dot0), _c(w_stages), _c(M0), _c(C),
                         _c(alpha), _c(beta), _c(gamma), _c(stiffness), _c(damping),
                         _c(input_matrix), _c(Gq), _c(Gv), _c(limit), saturate,
                         sample_steps, delay, _c(samples), GAUSS_A, GAUSS_D, GAUSS_P)


def rigid_reference_trajectory(*, t0: float, h: float, n_steps: int, every: int = 1,
                               y0: np.ndarray, profile_breaks: np.ndarray,
                               accel_coefficients: np.ndarray,
                               rate_coefficients: np.ndarray,
                               position_coefficients: np.ndarray, peaks: np.ndarray,
                               eta0: np.ndarray, kp: float, kv: float, m11: float, m12: float,
                               m22: float, l1e20: float, hub_inertia: float
                               ) -> tuple[np.ndarray, np.ndarray]:
    """The Eq. 6 computed-torque rigid arm from y0 = [theta, theta'] at t0, tracking
    eta0 + peaks * (the unit Eq. 4 profile given as piecewise polynomials, highest power
    first: breaks and coefficients of its acceleration (4, pieces), rate (5, pieces) and
    position (6, pieces)) with gains kp, kv; the rigid mass matrix is [[m11 + 2 l1e20 cos,
    m12 + l1e20 cos], [., m22]] in theta2. Returns [theta, theta', theta'', u, R, t] (u = M
    theta'' + N, the torque it needs, and R = hub_inertia theta1'' - u1, the reference root
    moment) at the steps t = t0 + k h of every `every`-th k (n_steps / every + 1 of them: every
    divides n_steps) and at every step's Gauss stages t = t0 + (k + c_i) h, as
    integrate_rigid_reference lays them out."""
    coefs = np.concatenate([accel_coefficients, rate_coefficients, position_coefficients])
    if coefs.shape[0] != 15:
        raise ValueError("the profile's pieces must be cubic in acceleration")
    final = position_coefficients[:, -1] @ (profile_breaks[-1] - profile_breaks[-2]) ** np.arange(
        position_coefficients.shape[0] - 1, -1, -1)
    constants = np.array([*peaks, *eta0, kp, kv, m11, m12, m22, l1e20, final, hub_inertia],
                         dtype=float)
    return integrate_rigid_reference(t0, h, n_steps, every, _c(y0), _c(profile_breaks),
                                     _c(coefs), constants, GAUSS_C)
