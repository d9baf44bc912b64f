"""Clamped-free beam eigenfunctions with a tip mass and a tip rotary inertia.

A uniform beam clamped at x = r and free at x = l carries a tip body of mass Mt and rotary
inertia Jt. With L = l - r, xi = (x - r)/L, lambda = beta L, mu = Mt/(rho L) and
j = Jt/(rho L^3), the shapes are

    phi(xi) = A (cosh - cos)(lambda xi) + B (sinh - sin)(lambda xi)

(clamped: phi(0) = phi'(0) = 0) and the tip conditions EI phi'' = omega^2 Jt phi' and
EI phi''' = -omega^2 Mt phi fix B/A and the frequency equation (docs/model.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .roots import bracketed_root

# Gauss-Legendre nodes on [0, 1] for the modal integrals (Eqs. 17, 19); 48 nodes integrate
# the products of up to six modes to machine precision.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(48)
QUAD_XI = 0.5 * (_GL_X + 1.0)
QUAD_W = 0.5 * _GL_W


def frequency_equation(lam: float, mu: float, j: float) -> float:
    """The clamped-free frequency equation (docs/model.md) with tip mass ratio mu and tip
    inertia ratio j."""
    c, s, ch, sh = np.cos(lam), np.sin(lam), np.cosh(lam), np.sinh(lam)
    return (1 + c * ch + mu * lam * (c * sh - s * ch) - j * lam**3 * (s * ch + c * sh)
            + mu * j * lam**4 * (1 - c * ch))


class ModeSearchError(ValueError):
    """The frequency equation has no n roots that can be found: the tip body and the beam
    are too far apart in mass or inertia for the equation to be evaluated."""


GRID_STEP = 0.01  # spacing of the sign-change search in lambda
LAMBDA_MAX = 700.0  # the search stops here: cosh(lambda) overflows a double beyond ~710


def eigenvalues(mu: float, j: float, n: int) -> np.ndarray:
    """The first n roots lambda of the frequency equation: sign changes on a fine grid
    (scaled by cosh so it stays well conditioned), each refined within its grid step
    (roots.bracketed_root). The grid is bounded; ModeSearchError if the roots are not within
    it or the equation overflows."""
    def g(lam: np.ndarray | float) -> np.ndarray | float:
        return frequency_equation(lam, mu, j) / np.cosh(lam)

    # Clamped-free roots lie near (k - 1/2) pi and a tip body lowers them: (n + 1) pi is
    # enough, and the grid doubles, up to LAMBDA_MAX, if not.
    top = min((n + 1) * np.pi, LAMBDA_MAX)
    with np.errstate(all="ignore"):
        while True:
            grid = np.arange(1e-6, top, GRID_STEP)
            values = g(grid)
            if not np.all(np.isfinite(values)):
                raise ModeSearchError(
                    f"the frequency equation overflows (tip mass ratio {mu:.3g}, tip inertia "
                    f"ratio {j:.3g}): the tip body is out of proportion to the beam")
            change = np.flatnonzero(values[:-1] * values[1:] < 0)
            if len(change) >= n:
                return np.array([bracketed_root(g, grid[i], grid[i + 1], xtol=1e-14,
                                                rtol=1e-15) for i in change[:n]])
            if top >= LAMBDA_MAX:
                raise ModeSearchError(f"only {len(change)} of {n} modes found below lambda = "
                                      f"{LAMBDA_MAX:g} (tip mass ratio {mu:.3g}, tip inertia "
                                      f"ratio {j:.3g})")
            top = min(2 * top, LAMBDA_MAX)


@dataclass(frozen=True, eq=False)  # compared and hashed by identity: it can key a cache
class BeamModes:
    """Mass-normalised clamped-free modes of one beam on [r, l].

    Shapes: phi_i(x) = amp_i [(cosh - cos)(lam_i xi) + ratio_i (sinh - sin)(lam_i xi)],
    normalised so that  int rho phi_i phi_j + Mt phi_i(l) phi_j(l) + Jt phi_i' phi_j' = delta_ij.
    """

    r: float  # root position [m]
    l: float  # tip position [m]
    EI: float  # [N m^2]
    rho: float  # [kg/m]
    tip_mass: float  # Mt used for the eigenproblem [kg]
    tip_inertia: float  # Jt used for the eigenproblem [kg m^2]
    lam: np.ndarray  # (n,) dimensionless eigenvalues lambda_i = beta_i L
    ratio: np.ndarray  # (n,) B/A of each shape
    amp: np.ndarray  # (n,) normalising amplitude A

    @property
    def n(self) -> int:
        return len(self.lam)

    @property
    def omega(self) -> np.ndarray:
        """Clamped natural frequencies [rad/s]: lambda^2 sqrt(EI / (rho L^4))."""
        L = self.l - self.r
        return self.lam**2 * np.sqrt(self.EI / (self.rho * L**4))

    def shape(self, x: np.ndarray | float, derivative: int = 0) -> np.ndarray:
        """d^k phi_i / dx^k at positions x [m]: array of shape (len(x), n)."""
        L = self.l - self.r
        xi = (np.atleast_1d(np.asarray(x, dtype=float)) - self.r) / L
        z = xi[:, None] * self.lam[None, :]
        ch, c, sh, s = np.cosh(z), np.cos(z), np.sinh(z), np.sin(z)
        # Derivatives of (cosh - cos) and (sinh - sin) cycle with period 4.
        first = [ch - c, sh + s, ch + c, sh - s][derivative % 4]
        second = [sh - s, ch - c, sh + s, ch + c][derivative % 4]
        scale = (self.lam / L) ** derivative
        return self.amp * scale * (first + self.ratio * second)


def beam_modes(r: float, l: float, EI: float, rho: float, tip_mass: float, tip_inertia: float,
               n: int) -> BeamModes:
    """The first n mass-normalised modes of a clamped-free beam with a tip body."""
    L = l - r
    mu = tip_mass / (rho * L)
    j = tip_inertia / (rho * L**3)
    lam = eigenvalues(mu, j, n)
    c, s, ch, sh = np.cos(lam), np.sin(lam), np.cosh(lam), np.sinh(lam)
    # Tip conditions as rows [coefficient of A, coefficient of B]; use the better-conditioned
    # row for B/A (both are satisfied at a root).
    moment = np.stack([(ch + c) - j * lam**3 * (sh + s), (sh + s) - j * lam**3 * (ch - c)])
    shear = np.stack([(sh - s) + mu * lam * (ch - c), (ch + c) + mu * lam * (sh - s)])
    use_moment = np.abs(moment[1]) >= np.abs(shear[1])
    ratio = np.where(use_moment, -moment[0] / moment[1], -shear[0] / shear[1])
    modes = BeamModes(r, l, EI, rho, tip_mass, tip_inertia, lam, ratio, np.ones(n))
    # Normalise with the modal mass, and make every tip deflection positive.
    x = r + L * QUAD_XI
    phi = modes.shape(x)
    tip, tip_slope = modes.shape(l)[0], modes.shape(l, 1)[0]
    mass = rho * L * QUAD_W @ phi**2 + tip_mass * tip**2 + tip_inertia * tip_slope**2
    amp = np.sign(tip) / np.sqrt(mass)
    return BeamModes(r, l, EI, rho, tip_mass, tip_inertia, lam, ratio, amp)
