"""Input shaping: the classical alternative to the paper's smoothing (Singer and Seering's ZV
and ZVD shapers).

A shaper is a short train of impulses with amplitudes A_i >= 0 summing to 1 at times t_i. The
reference's acceleration profile convolved with it, sum_i A_i a(t - t_i), still moves the same
distance and ends at rest, t_last later, and excites a vibration of damped frequency f_d and
damping ratio zeta no more at the end than at the start (ZV), and with a zero slope in f_d too
(ZVD), which tolerates an error in the frequency. With K = exp(-zeta pi / sqrt(1 - zeta^2)) and
the damped period T_d = 1 / f_d:

    ZV:   A = [1, K] / (1 + K),                t = [0, T_d / 2]
    ZVD:  A = [1, 2 K, K^2] / (1 + K)^2,       t = [0, T_d / 2, T_d]

`maneuver.shaper_hz` = 0 tunes the shaper to the arm as it will be held at the end of the
maneuver: the lowest-frequency lightly damped (zeta < 1/sqrt(2)) pole pair of the arm linearised
at the target angles at rest, under the configured controller's feedback (Eqs. 9 and 21; none
for open loop). That is the vibration left when the maneuver stops, which the residual tip
deflection measures. A frequency typed in is taken as undamped (zeta = 0).
"""

from __future__ import annotations

import math

import numpy as np

from .config import ConfigError, ControllerGains, Maneuver
from .controller import feedback_matrices
from .model import ArmModel
from .reference import Shaper

LIGHTLY_DAMPED = 1 / math.sqrt(2)  # a pole pair with a damping ratio below this vibrates


def input_shaper(model: ArmModel, maneuver: Maneuver,
                 gains: ControllerGains) -> Shaper | None:
    """The shaper the maneuver asks for (None for "none"), tuned to maneuver.shaper_hz or, if
    that is 0, to the lowest vibration of the arm held at the target (module docstring)."""
    if maneuver.shaper == "none":
        return None
    if maneuver.shaper_hz > 0:
        return Shaper(maneuver.shaper, maneuver.shaper_hz, 0.0)
    poles = held_poles(model, maneuver, gains)
    floor = 1e-9 * np.max(np.abs(poles))  # the free arm's rigid poles are 0 up to rounding
    poles = [p for p in poles if p.imag > floor and -p.real / abs(p) < LIGHTLY_DAMPED]
    if not poles:
        raise ConfigError("maneuver.shaper_hz", "the arm held at the target has no lightly "
                          "damped vibration to tune the shaper to: give its frequency")
    pole = min(poles, key=lambda p: p.imag)
    return Shaper(maneuver.shaper, pole.imag / (2 * math.pi), -pole.real / abs(pole))


def held_poles(model: ArmModel, maneuver: Maneuver, gains: ControllerGains) -> np.ndarray:
    """Poles [1/s] of the arm linearised at rest at the target angles under the controller's
    feedback u = -Gq q - Gv q': M(q*) q'' + (K + B Gq) q + B Gv q' = 0 (2 N,)."""
    theta2 = math.radians(maneuver.target_deg[1])  # at rest the encoder reads theta2
    M = model.M0 + math.cos(theta2) * model.C
    Gq, Gv = feedback_matrices(model, gains)
    B = model.input_matrix
    n = model.n_coords
    stiffness = np.linalg.solve(M, model.K + B @ Gq)
    damping = np.linalg.solve(M, B @ Gv)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-stiffness, -damping]])
    return np.linalg.eigvals(A)
