"""The result of a simulation: named arrays with time on axis 0, and its metrics."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from .config import Config
from .model import ArmModel

SETTLE_BAND_DEG = 0.1  # settling: both joint angles within this of the target, for good


@dataclass(frozen=True)
class Metrics:
    """Scalar summaries of a run. Pairs are [shoulder/link 1, elbow/link 2]."""

    tf_s: float  # duration of the reference maneuver [s]
    link1_frequencies_hz: list[float]  # clamped modal frequencies of link 1 [Hz]
    link2_frequencies_hz: list[float]  # clamped modal frequencies of link 2 [Hz]
    reference_final_deg: list[float]  # [theta1, theta2] of the reference at the end [deg]
    final_deg: list[float]  # [theta1, elbow encoder angle] at the end [deg]
    settling_time_s: float | None  # from t = 0 until both angles stay within the band
    peak_torque_nm: list[float]  # max |u| [N m]
    max_tracking_error_deg: list[float]  # max |theta - theta_ref| [deg]
    max_tip_deflection_m: list[float]  # max |tip deflection| [m]
    residual_tip_deflection_m: list[float]  # max |tip deflection| over the last second [m]
    max_liapunov: float  # max U [J]
    final_liapunov: float  # U at the end [J]
    warnings: list[str]

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class SimResult:
    """A simulated maneuver. T samples, N = 2 + n + m generalised coordinates.

    Angles are [theta1, elbow encoder angle theta2e] in rad; torques [u1, u2] in N m.
    """

    config: Config
    model: ArmModel
    t: np.ndarray  # (T,) time [s]
    q: np.ndarray  # (T, N) generalised coordinates [theta1, theta2, a.., b..]
    q_dot: np.ndarray  # (T, N) their rates
    theta: np.ndarray  # (T, 2) encoder angles [rad]
    theta_dot: np.ndarray  # (T, 2) encoder rates [rad/s]
    theta_ref: np.ndarray  # (T, 2) reference the controller tracks [rad]
    theta_ref_dot: np.ndarray  # (T, 2) [rad/s]
    torque: np.ndarray  # (T, 2) applied joint torques [N m]
    torque_ref: np.ndarray  # (T, 2) reference torques u_ref [N m]
    root_moment: np.ndarray  # (T,) strain-gauge estimate R of the beam's torque on hub 1 [N m]
    root_moment_true: np.ndarray  # (T,) true reaction I_hub1 theta1'' - u1 [N m]
    root_moment_ref: np.ndarray  # (T,) R_ref of the rigid reference [N m]
    liapunov: np.ndarray  # (T,) U, normalised as in MODEL.md [J]
    dissipation: np.ndarray  # (T,) g12 de1'^2 + a2 g22 de2'^2 >= 0 [W]
    tip_deflection: np.ndarray  # (T, 2) tip deflections from the undeformed axes [m]
    tf: float  # reference maneuver duration [s]
    reference_warnings: tuple[str, ...] = ()  # from planning the reference (tf raised to 4 delta)
    metrics: Metrics = field(init=False)  # derived from the arrays when the result is made

    def __post_init__(self) -> None:
        object.__setattr__(self, "metrics", compute_metrics(self))  # frozen: set once here


def compute_metrics(r: SimResult) -> Metrics:
    """Metrics of a result's arrays."""
    cfg = r.config
    target = np.radians(cfg.maneuver.target_deg)
    err = np.abs(r.theta - target)
    outside = np.flatnonzero(np.any(err > math.radians(SETTLE_BAND_DEG), axis=1))
    if len(outside) == 0:
        settling: float | None = 0.0
    elif outside[-1] == len(r.t) - 1:
        settling = None
    else:
        settling = float(r.t[outside[-1] + 1])
    last_second = r.t >= r.t[-1] - 1.0
    peak = np.max(np.abs(r.torque), axis=0)
    warnings = list(r.reference_warnings)
    for i, (p, limit) in enumerate(zip(peak, cfg.maneuver.eta_ddot_max, strict=True)):
        if p > 2.0 * limit:
            warnings.append(f"u{i + 1} peaks at {p:.3g} N m, {p / limit:.1f}x the actuator "
                            f"peak eta_ddot_max = {limit:.3g} N m")
    after = r.t >= r.tf
    if np.any(after) and cfg.controller.kind != "open-loop":
        U_after = r.liapunov[after]
        if np.max(U_after) > U_after[0] * 1.01 + 1e-12:
            warnings.append("U rises after the maneuver ends (root-moment feedback g13 feeds "
                            "energy in): the controller is not dissipative here")
    if settling is None:
        miss = np.degrees(np.max(np.abs(r.theta[-1] - target)))
        warnings.append(f"the arm has not settled within {SETTLE_BAND_DEG} deg of the target "
                        f"by the end (off by {miss:.3g} deg)")
    return Metrics(
        tf_s=float(r.tf),
        link1_frequencies_hz=(r.model.modes1.omega / (2 * np.pi)).tolist(),
        link2_frequencies_hz=(r.model.modes2.omega / (2 * np.pi)).tolist(),
        reference_final_deg=np.degrees(r.theta_ref[-1]).tolist(),
        final_deg=np.degrees(r.theta[-1]).tolist(),
        settling_time_s=settling,
        peak_torque_nm=peak.tolist(),
        max_tracking_error_deg=np.degrees(np.max(np.abs(r.theta - r.theta_ref), axis=0)).tolist(),
        max_tip_deflection_m=np.max(np.abs(r.tip_deflection), axis=0).tolist(),
        residual_tip_deflection_m=np.max(np.abs(r.tip_deflection[last_second]), axis=0).tolist(),
        max_liapunov=float(np.max(r.liapunov)),
        final_liapunov=float(r.liapunov[-1]),
        warnings=warnings,
    )
