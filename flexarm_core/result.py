"""The result of a simulation: named arrays with time on axis 0, and its metrics."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from functools import cached_property
from typing import Any

import numpy as np

from .config import Config
from .controller import liapunov_warnings
from .model import ArmModel, accelerations, vibration_energy

SETTLE_BAND_DEG = 0.1  # settling: both joint angles within this of the target, for good
# A digital controller that never settles with a motor saturated this share of the time after
# tf: held in a limit cycle by its torque limits (without them it would diverge).
LIMIT_CYCLE_SHARE = 0.2


def metric_field(label: str, unit: str, fmt: str, none: str = "not settled") -> Any:
    """A metric field: what it is, its unit and number format, and how None reads, for every
    place that shows it."""
    return field(metadata={"label": label, "unit": unit, "format": fmt, "none": none})


@dataclass(frozen=True)
class Metrics:
    """Scalar summaries of a run. Pairs are [shoulder/link 1, elbow/link 2]; each field's
    metadata holds its label, unit and format (`describe_metric`).

    Two kinds of run compare fairly on different errors: a controller that follows the
    planned reference on max_tracking_error_deg, one that holds the target from t = 0
    (`control_law(...).holds_target`) on max_target_error_after_tf_deg. The vibration
    energies (model.vibration_energy) weigh nothing by the gains, unlike max_liapunov."""

    tf_s: float = metric_field("maneuver time tf", "s", ".4f")  # reference maneuver duration
    shaper_hz: float | None = metric_field(  # damped frequency it cancels
        "input shaper tuned to", "Hz", ".4g", none="no shaper")
    shaping_s: float = metric_field("input shaping adds to tf", "s", ".4f")
    link1_frequencies_hz: list[float] = metric_field(  # clamped modal frequencies
        "link 1 frequencies", "Hz", ".4g")
    link2_frequencies_hz: list[float] = metric_field("link 2 frequencies", "Hz", ".4g")
    reference_final_deg: list[float] = metric_field(  # [theta1, theta2] of the reference
        "reference ends at", "deg", ".4f")
    final_deg: list[float] = metric_field(  # [theta1, elbow encoder angle] at the end
        "arm ends at", "deg", ".4f")
    settling_time_s: float | None = metric_field(  # from t = 0 until both stay in the band
        f"settling time ({SETTLE_BAND_DEG} deg)", "s", ".3f")
    peak_torque_nm: list[float] = metric_field("peak torques", "N m", ".4f")  # max |u|
    peak_torque_ratio: float = metric_field(  # max over the joints of peak / torque_bounds
        "peak torque / its bound (larger joint)", "1", ".3f")
    max_tracking_error_deg: list[float] = metric_field(  # max |theta - theta_ref|
        "max tracking errors", "deg", ".4f")
    max_target_error_after_tf_deg: list[float] = metric_field(  # max |theta - target|, t >= tf
        "max errors from the target after tf", "deg", ".4f")
    max_tip_deflection_m: list[float] = metric_field("max tip deflections", "m", ".3e")
    residual_tip_deflection_m: list[float] = metric_field(  # max |tip deflection|, last 1 s
        "residual tip deflections (last 1 s)", "m", ".3e")
    vibration_energy_after_tf_j: float = metric_field(  # max of model.vibration_energy, t >= tf
        "max vibration energy after tf", "J", ".4e")
    residual_vibration_energy_j: float = metric_field(  # its max in the last 1 s
        "residual vibration energy (last 1 s)", "J", ".4e")
    max_liapunov: float = metric_field("max U", "J", ".4e")
    final_liapunov: float = metric_field("final U", "J", ".4e")
    saturation_time_s: list[float] = metric_field(  # time with |commanded u| over the limit
        "time in torque saturation", "s", ".4f")
    control_rate_hz: float | None = metric_field(  # a digital controller's achieved rate
        "controller sampling rate", "Hz", ".6g", none="continuous")
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


def describe_metric(name: str, value: Any) -> str:
    """One metric as text with its unit: "1.2245 s", "0.4170, 0.0213 N m", "not settled"."""
    meta = next(f.metadata for f in fields(Metrics) if f.name == name)
    if value is None:
        return meta["none"]
    values = value if isinstance(value, list) else [value]
    return ", ".join(format(v, meta["format"]) for v in values) + f" {meta['unit']}"


def metric_rows(metrics: Metrics) -> list[tuple[str, str]]:
    """(label, value with unit) of every metric but the warnings, in order."""
    return [(f.metadata["label"], describe_metric(f.name, getattr(metrics, f.name)))
            for f in fields(Metrics) if "label" in f.metadata]


@dataclass(frozen=True)
class SeriesInfo:
    """What one named time series of a result is."""

    name: str  # unique key, and the CSV column: "theta1", "u1_ref", "a1"
    path: str  # where it sits among the result's quantities: "angles/shoulder/theta1"
    label: str  # for a reader: "shoulder θ1"
    unit: str  # SI unit of the values: "rad", "N m", "J"
    joint: int | None  # 0: shoulder / link 1, 1: elbow / link 2, None: the whole arm
    reference: bool  # the reference that another series follows


@dataclass(frozen=True)
class Series(SeriesInfo):
    """A named time series of a result, sampled at the result's times t."""

    values: np.ndarray  # (T,)


def _info(name: str, path: str, label: str, unit: str, joint: int | None = None,
          reference: bool = False) -> SeriesInfo:
    return SeriesInfo(name, path, label, unit, joint, reference)


# The series every result has, each with the SimResult array (and column) it is read from.
# The modal coordinates a1.., b1.. follow them (their number depends on the arm).
SERIES: tuple[tuple[SeriesInfo, str, int | None], ...] = (
    (_info("theta1", "angles/shoulder/theta1", "shoulder θ1", "rad", 0), "theta", 0),
    (_info("theta1_ref", "angles/shoulder/theta1_ref", "shoulder θ1 ref", "rad", 0, True),
     "theta_ref", 0),
    (_info("theta2", "angles/elbow/theta2", "elbow encoder θ2", "rad", 1), "theta", 1),
    (_info("theta2_ref", "angles/elbow/theta2_ref", "elbow θ2 ref", "rad", 1, True),
     "theta_ref", 1),
    (_info("theta1_dot", "rates/shoulder/theta1_dot", "shoulder rate θ1'", "rad/s", 0),
     "theta_dot", 0),
    (_info("theta2_dot", "rates/elbow/theta2_dot", "elbow encoder rate θ2'", "rad/s", 1),
     "theta_dot", 1),
    (_info("u1", "torques/shoulder/u1", "shoulder torque u1", "N m", 0), "torque", 0),
    (_info("u1_ref", "torques/shoulder/u1_ref", "u1 ref", "N m", 0, True), "torque_ref", 0),
    (_info("u2", "torques/elbow/u2", "elbow torque u2", "N m", 1), "torque", 1),
    (_info("u2_ref", "torques/elbow/u2_ref", "u2 ref", "N m", 1, True), "torque_ref", 1),
    (_info("liapunov", "energy/liapunov", "Liapunov function U", "J"), "liapunov", None),
    (_info("dissipation", "energy/dissipation", "dissipation g12 ė1² + a2 g22 ė2²", "W"),
     "dissipation", None),
    (_info("root_moment", "root_moment/estimate", "root moment R (strain gauge)", "N m"),
     "root_moment", None),
    (_info("root_moment_true", "root_moment/true", "true root moment", "N m"),
     "root_moment_true", None),
    (_info("root_moment_ref", "root_moment/reference", "root moment ref R_ref", "N m",
           None, True), "root_moment_ref", None),
    (_info("tip_deflection1", "tip_deflection/link1", "link 1 tip deflection", "m", 0),
     "tip_deflection", 0),
    (_info("tip_deflection2", "tip_deflection/link2", "link 2 tip deflection", "m", 1),
     "tip_deflection", 1),
)
# The real arm's series, listed by series() only when they differ from the ideal ones above
# (torque limits or a digital controller; sensor noise), with the SimResult array each
# defaults to.
REAL_ARM: tuple[tuple[SeriesInfo, str, int | None], ...] = (
    (_info("u1_cmd", "torques/shoulder/u1_cmd", "u1 commanded", "N m", 0),
     "torque_commanded", 0),
    (_info("u2_cmd", "torques/elbow/u2_cmd", "u2 commanded", "N m", 1), "torque_commanded", 1),
    (_info("theta1_sensor", "sensors/shoulder/theta1", "shoulder encoder θ1 (noisy)", "rad", 0),
     "sensor_theta", 0),
    (_info("theta2_sensor", "sensors/elbow/theta2", "elbow encoder θ2 (noisy)", "rad", 1),
     "sensor_theta", 1),
    (_info("theta1_dot_sensor", "sensors/shoulder/theta1_dot", "shoulder rate θ1' (noisy)",
           "rad/s", 0), "sensor_theta_dot", 0),
    (_info("theta2_dot_sensor", "sensors/elbow/theta2_dot", "elbow rate θ2' (noisy)", "rad/s",
           1), "sensor_theta_dot", 1),
    (_info("root_moment_sensor", "sensors/root_moment", "root moment R (noisy strain gauge)",
           "N m"), "sensor_root_moment", None),
)
REAL_ARM_SERIES = {"torque_commanded": "torque", "sensor_theta": "theta",
                   "sensor_theta_dot": "theta_dot", "sensor_root_moment": "root_moment"}
SERIES_INFO = {info.name: info for info, _, _ in (*SERIES, *REAL_ARM)}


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
    root_moment_ref: np.ndarray  # (T,) R_ref of the rigid reference [N m]
    liapunov: np.ndarray  # (T,) U, normalised as in docs/model.md [J]
    dissipation: np.ndarray  # (T,) g12 de1'^2 + a2 g22 de2'^2 >= 0 [W]
    tip_deflection: np.ndarray  # (T, 2) tip deflections from the undeformed axes [m]
    tf: float  # reference maneuver duration, shaping included [s]
    reference_warnings: tuple[str, ...] = ()  # from planning the reference (tf raised to 4 delta)
    shaper_hz: float | None = None  # damped frequency the input shaper cancels [Hz]
    shaping_s: float = 0.0  # what the input shaper adds to tf [s]
    # The real arm (docs/model.md, "The real arm"); each defaults to its ideal counterpart.
    torque_commanded: np.ndarray | None = None  # (T, 2) the controller's torques before the
    #   motors saturate (and held by a digital controller) [N m]; default: torque
    sensor_theta: np.ndarray | None = None  # (T, 2) joint angles as the sensors read them,
    #   noise included [rad]; default: theta
    sensor_theta_dot: np.ndarray | None = None  # (T, 2) [rad/s]; default: theta_dot
    sensor_root_moment: np.ndarray | None = None  # (T,) [N m]; default: root_moment
    control_rate_hz: float = 0.0  # the digital controller's achieved rate (0: continuous)
    metrics: Metrics = field(init=False)  # derived from the arrays when the result is made

    def __post_init__(self) -> None:
        for name, ideal in REAL_ARM_SERIES.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, getattr(self, ideal))  # frozen: set once here
        object.__setattr__(self, "metrics", compute_metrics(self))

    @cached_property
    def root_moment_true(self) -> np.ndarray:
        """(T,) the true reaction I_hub1 theta1'' - u1 [N m] (solved for when first asked)."""
        q_ddot = accelerations(self.model, self.q, self.q_dot, self.torque)
        return self.model.params.link1.hub_inertia * q_ddot[:, 0] - self.torque[:, 0]

    def series(self) -> dict[str, Series]:
        """Every time series of the run by name (SERIES, then the modal coordinates a1..,
        b1.. [sqrt(kg) m]): the table the CSV, the recordings and the charts are made from.
        The table is built once per result; each call returns a new dict of it, and its
        values are read-only views of the result's arrays."""
        return dict(self._series)

    @cached_property
    def _series(self) -> dict[str, Series]:
        table = []
        real = [row for row in REAL_ARM
                if getattr(self, row[1]) is not getattr(self, REAL_ARM_SERIES[row[1]])]
        for info, array, column in (*SERIES, *real):
            values = getattr(self, array)
            table.append(Series(**vars(info), values=_read_only(
                values if column is None else values[:, column])))
        for joint, letter, index in ((0, "a", self.model.link1_slice),
                                     (1, "b", self.model.link2_slice)):
            for k, values in enumerate(self.q[:, index].T):
                name = f"{letter}{k + 1}"
                table.append(Series(name, f"modal/link{joint + 1}/{name}",
                                    f"link {joint + 1} mode {k + 1} {name}", "√kg m", joint,
                                    False, _read_only(values)))
        return {s.name: s for s in table}

    def __getstate__(self) -> dict[str, Any]:
        """The fields, and root_moment_true once solved for (a worker process can solve for
        it, so the process it is sent to need not): the series table, views of these, is
        built again where it is asked for."""
        state = {f.name: self.__dict__[f.name] for f in fields(self)}
        if "root_moment_true" in self.__dict__:
            state["root_moment_true"] = self.__dict__["root_moment_true"]
        return state


def _read_only(values: np.ndarray) -> np.ndarray:
    """A view of values that cannot be written through."""
    view = values.view()
    view.setflags(write=False)
    return view


def compute_metrics(r: SimResult) -> Metrics:
    """Metrics of a result's arrays."""
    cfg = r.config
    target = np.radians(cfg.maneuver.target_deg)
    band = math.radians(SETTLE_BAND_DEG)
    outside = np.flatnonzero((np.abs(r.theta[:, 0] - target[0]) > band)
                             | (np.abs(r.theta[:, 1] - target[1]) > band))  # either joint
    if len(outside) == 0:
        settling: float | None = 0.0
    elif outside[-1] == len(r.t) - 1:
        settling = None
    else:
        settling = float(r.t[outside[-1] + 1])
    after_tf = int(np.searchsorted(r.t, min(r.tf, r.t[-1])))  # the first sample at t >= tf
    last_second = int(np.searchsorted(r.t, r.t[-1] - 1.0))  # the first of the last 1 s
    first = min(after_tf, last_second)  # the vibration energy at these samples only
    energy = vibration_energy(r.model, r.q[first:], r.q_dot[first:])
    peak = _max_abs(r.torque)
    warnings = list(r.reference_warnings)
    for i, (p, limit) in enumerate(zip(peak, cfg.maneuver.eta_ddot_max, strict=True)):
        if p > 2.0 * limit:
            warnings.append(f"u{i + 1} peaks at {p:.3g} N m, {p / limit:.1f}x the actuator "
                            f"peak eta_ddot_max = {limit:.3g} N m")
    warnings += liapunov_warnings(cfg.controller, r.t, r.liapunov, r.tf)
    if settling is None:
        miss = np.degrees(np.max(np.abs(r.theta[-1] - target)))
        warnings.append(f"the arm has not settled within {SETTLE_BAND_DEG} deg of the target "
                        f"by the end (off by {miss:.3g} deg)")
        saturated = saturation_time(r, after=r.tf)
        settle_s = max(float(r.t[-1]) - r.tf, 1e-12)
        if r.control_rate_hz and np.max(saturated) > LIMIT_CYCLE_SHARE * settle_s:
            joint = int(np.argmax(saturated))
            warnings.append(
                f"a limit cycle: after tf the motor of joint {joint + 1} is saturated "
                f"{saturated[joint] / settle_s:.0%} of the time, so the digital controller at "
                f"{r.control_rate_hz:.6g} Hz is too slow for these gains and the torque limits "
                "hold it in a chatter instead of letting it diverge: sample faster "
                "(controller.sample_rate) or lower the rate gains (g12, g22)")
    return Metrics(
        tf_s=float(r.tf),
        shaper_hz=r.shaper_hz,
        shaping_s=float(r.shaping_s),
        link1_frequencies_hz=(r.model.modes1.omega / (2 * np.pi)).tolist(),
        link2_frequencies_hz=(r.model.modes2.omega / (2 * np.pi)).tolist(),
        reference_final_deg=np.degrees(r.theta_ref[-1]).tolist(),
        final_deg=np.degrees(r.theta[-1]).tolist(),
        settling_time_s=settling,
        peak_torque_nm=peak.tolist(),
        peak_torque_ratio=float(np.max(peak / torque_bounds(cfg))),
        max_tracking_error_deg=np.degrees(_max_abs(r.theta, r.theta_ref)).tolist(),
        max_target_error_after_tf_deg=np.degrees(_max_abs(r.theta[after_tf:], target)).tolist(),
        max_tip_deflection_m=_max_abs(r.tip_deflection).tolist(),
        residual_tip_deflection_m=_max_abs(r.tip_deflection[last_second:]).tolist(),
        vibration_energy_after_tf_j=float(np.max(energy[after_tf - first:])),
        residual_vibration_energy_j=float(np.max(energy[last_second - first:])),
        max_liapunov=float(np.max(r.liapunov)),
        final_liapunov=float(r.liapunov[-1]),
        saturation_time_s=saturation_time(r).tolist(),
        control_rate_hz=float(r.control_rate_hz) if r.control_rate_hz else None,
        warnings=warnings,
    )


def _max_abs(values: np.ndarray, minus: np.ndarray | None = None) -> np.ndarray:
    """The largest |value| (|value - minus|: minus (T, k) or (k,)) of each column of values
    (T, k), column by column: for a narrow array numpy does that many times faster than one
    operation over both axes."""
    columns = range(values.shape[1])
    if minus is None:
        return np.array([np.abs(values[:, j]).max() for j in columns])
    minus = np.broadcast_to(minus, values.shape)
    return np.array([np.abs(values[:, j] - minus[:, j]).max() for j in columns])


def torque_bounds(config: Config) -> np.ndarray:
    """(2,) the torque each joint is held to [N m]: its motor's limit
    (controller.torque_limit) where one is set, else the reference's peak η̈max
    (maneuver.eta_ddot_max). Metrics.peak_torque_ratio measures the peak torques against it."""
    limit = np.asarray(config.controller.torque_limit, dtype=float)
    return np.where(limit > 0, limit, np.asarray(config.maneuver.eta_ddot_max, dtype=float))


def saturation_time(r: SimResult, after: float = 0.0) -> np.ndarray:
    """(2,) time each motor spends saturated [s], from `after` on: output intervals that start
    with the applied torque at its limit (resolved at the output rate, simulation.sample_rate)."""
    limit = np.asarray(r.config.controller.torque_limit, dtype=float)
    if not np.any(limit) or len(r.t) < 2:
        return np.zeros(2)
    over = (np.abs(r.torque[:-1]) >= limit) & (limit > 0) & (r.t[:-1, None] >= after)
    return np.diff(r.t) @ over
