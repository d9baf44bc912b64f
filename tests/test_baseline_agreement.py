"""simulate() against the benchmark's independent baseline (bench/baseline.py).

The two share only the model's constant matrices, its plain numpy M(q) and h(q, q'), and the
plan of the reference maneuver. Everything else is written twice: the reference arm of Eq. 6
(compiled explicit Runge-Kutta steps, interpolated, vs. extra states of one scipy ODE), the
control law of Eq. 21, the generalised forces of Eq. 20, the strain-gauge root moment, the
compiled h(q, q') and the integrator (fixed-step implicit Gauss-Legendre vs. adaptive explicit
DOP853). h is checked
against finite differences of M here too, so the shared part is pinned down as well.
"""

from __future__ import annotations

import importlib.util
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import flexarm_core as fc
from flexarm_core.model import bias_forces, build_model, mass_matrix

_spec = importlib.util.spec_from_file_location(
    "flexarm_bench_baseline", Path(__file__).resolve().parent.parent / "bench" / "baseline.py")
assert _spec is not None and _spec.loader is not None
baseline = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(baseline)

# Joint-angle agreement [rad]. Measured: 4e-11 rad at a 0.5 ms step, 3e-10 at 1 ms, and ~2e-11
# between the baseline at rtol 1e-10 and 1e-11, so both are converged far below this. The
# bound leaves simulate() room to take coarser steps (a 4th-order method's error grows as h^4)
# while staying 10x inside the README's accuracy target (1e-5 rad over
# the full 3.2 s run). Modelling slips are larger on this maneuver (measured by breaking the
# baseline on purpose): g13 1% off moves the angles by 1.5e-5 rad, the kinetic energy of Eq. 16
# as printed (without its sin(theta2) line) by 6e-6 rad, dropping the -phi'(l1) u2 of Eq. 20 by
# 8e-3 rad.
ANGLE_TOL_RAD = 1e-6
REFERENCE_TOL_RAD = 1e-8  # the rigid reference is smooth and non-stiff; measured 2e-10 at 1 ms


def short_maneuver(n_modes: tuple[int, int]) -> fc.Config:
    """The paper preset with a short move (tf ~ 0.47 s, all five Eq. 4 segments) and 0.1 s of
    settling, so the baseline (stiff for DOP853) stays quick."""
    cfg = fc.load_preset("paper")
    return replace(cfg, arm=replace(cfg.arm, n_modes=n_modes),
                   maneuver=replace(cfg.maneuver, target_deg=(10.0, -10.0)),
                   simulation=replace(cfg.simulation, settle=0.1))


@pytest.mark.parametrize(("n_modes", "t_end"), [((2, 2), None), ((3, 1), 0.1)])
def test_simulate_agrees_with_independent_baseline(n_modes: tuple[int, int],
                                                    t_end: float | None) -> None:
    """The whole short maneuver with the paper's 2 + 2 modes; the first 0.1 s of it with
    unequal mode counts (to catch a mix-up of the link 1 and link 2 slices)."""
    cfg = short_maneuver(n_modes)
    fast = fc.simulate(cfg)
    k = len(fast.t) if t_end is None else int(np.searchsorted(fast.t, t_end)) + 1
    slow = baseline.baseline_simulate(cfg, rtol=1e-10, t_eval=fast.t[:k])
    # Joint angles: theta1 and the elbow encoder angle theta2 - phi'(l1).a, from the modes.
    dphi = fast.model.modes1.shape(cfg.arm.link1.length, 1)[0]
    theta = np.stack([slow.q[:, 0], slow.q[:, 1] - slow.q[:, fast.model.link1_slice] @ dphi],
                     axis=1)
    assert np.max(np.abs(theta - fast.theta[:k])) < ANGLE_TOL_RAD
    assert np.max(np.abs(slow.theta_ref - fast.theta_ref[:k])) < REFERENCE_TOL_RAD
    # The compared stretch moves the arm enough that the bound is not trivially met.
    assert np.max(np.abs(fast.theta[k - 1] - fast.theta[0])) > 0.01
    if t_end is None:
        assert fast.t[-1] > fast.tf  # the whole maneuver, into the settling phase


def test_bias_forces_are_the_christoffel_terms_of_the_mass_matrix() -> None:
    """h_i = sum_jk (dM_ij/dq_k - dM_jk/dq_i / 2) q'_j q'_k, with dM/dq by central differences
    (error ~ eps^2 ~ 1e-12 relative)."""
    cfg = fc.load_preset("paper")
    model = build_model(replace(cfg.arm, n_modes=(3, 2)))
    rng = np.random.default_rng(5)
    N = model.n_coords
    eps = 1e-6
    for _ in range(3):
        q = np.concatenate([rng.uniform(-2, 2, 2), rng.uniform(-5e-3, 5e-3, N - 2)])
        qd = np.concatenate([rng.uniform(-2, 2, 2), rng.uniform(-0.5, 0.5, N - 2)])
        dM = np.stack([(mass_matrix(model, q + eps * e) - mass_matrix(model, q - eps * e))
                       / (2 * eps) for e in np.eye(N)])  # dM[k, i, j] = dM_ij / dq_k
        h = np.einsum("kij,j,k->i", dM, qd, qd) - 0.5 * np.einsum("ijk,j,k->i", dM, qd, qd)
        np.testing.assert_allclose(bias_forces(model, q, qd), h, rtol=1e-7,
                                   atol=1e-9 * np.abs(h).max())
