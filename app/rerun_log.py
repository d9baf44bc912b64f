"""Runs as rerun recordings: time series, the 3D arm, the configuration and a default layout.

One `log_*` function per concern, each sending whole arrays with `send_columns` on the
"sim_time" timeline (simulated seconds). `RerunOutput` sends each run to a viewer as its own
recording; `recording_bytes` / `write_recording` make a complete .rrd file of a run.
"""

from __future__ import annotations

import atexit
import dataclasses
import os
import socket
import subprocess
import sys
import uuid
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any
from urllib.parse import quote, urlsplit

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import rerun_cli

import flexarm_core as fc
from flexarm_core.model import beam_points

from .ports import free_port, stop_process, wait_for_port

APP_ID = "flexarm"
TIMELINE = "sim_time"
RERUN_MODES = ("web", "spawn", "connect", "off")
DEFAULT_CONNECT_URL = "rerun+http://127.0.0.1:9876/proxy"
GRPC_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")
RERUN_BINARY = Path(rerun_cli.__file__).parent / "rerun"  # the viewer/server of rerun-sdk
BEAM_POINTS = 32  # points along each drawn beam
# The 3D arm is drawn at most this often: viewers show <= 60 frames/s, and 250 Hz still gives
# 6 frames per period of the paper preset's fastest mode (42.6 Hz). The plots keep every sample.
ARM_RATE_HZ = 250.0
HUB_THICKNESS = 0.02  # drawn height of the hub cylinders [m]
SERVER_START_TIMEOUT_S = 15.0
FLUSH_TIMEOUT_S = 10.0

Color = tuple[int, int, int]
SHOULDER: Color = (31, 119, 180)
ELBOW: Color = (255, 127, 14)
PEAK: Color = (214, 39, 40)
LIAPUNOV: Color = (44, 160, 44)
DISSIPATION: Color = (148, 103, 189)
ROOT_MOMENT: Color = (140, 86, 75)
TRUE_MOMENT: Color = (127, 127, 127)
GHOST: Color = (170, 170, 170)
PAYLOAD: Color = (50, 50, 50)


def paler(color: Color, amount: float = 0.55) -> Color:
    """`color` blended towards white, for reference series."""
    r, g, b = (round(c + (255 - c) * amount) for c in color)
    return r, g, b


@dataclass(frozen=True)
class Series:
    """One plotted line: its entity path, legend name, samples (T,) and style."""

    path: str
    name: str
    values: np.ndarray
    color: Color
    width: float = 2.0


def reference(path: str, name: str, values: np.ndarray, color: Color) -> Series:
    """A reference line: paler and thinner than the line it belongs to."""
    return Series(path, name, values, paler(color), 1.5)


def result_series(result: fc.SimResult) -> list[Series]:
    """Every time series of a run that shares the run's time samples."""
    r = result
    series = [
        Series("angles/shoulder/theta1", "shoulder θ1 [rad]", r.theta[:, 0], SHOULDER),
        reference("angles/shoulder/theta1_ref", "shoulder θ1 ref [rad]", r.theta_ref[:, 0],
                  SHOULDER),
        Series("angles/elbow/theta2", "elbow encoder θ2 [rad]", r.theta[:, 1], ELBOW),
        reference("angles/elbow/theta2_ref", "elbow θ2 ref [rad]", r.theta_ref[:, 1], ELBOW),
        Series("torques/shoulder/u1", "shoulder torque u1 [N m]", r.torque[:, 0], SHOULDER),
        reference("torques/shoulder/u1_ref", "u1 ref [N m]", r.torque_ref[:, 0], SHOULDER),
        Series("torques/elbow/u2", "elbow torque u2 [N m]", r.torque[:, 1], ELBOW),
        reference("torques/elbow/u2_ref", "u2 ref [N m]", r.torque_ref[:, 1], ELBOW),
        Series("energy/liapunov", "Liapunov function U [J]", r.liapunov, LIAPUNOV),
        Series("energy/dissipation", "dissipation g12 ė1² + a2 g22 ė2² [W]", r.dissipation,
               DISSIPATION),
        Series("root_moment/estimate", "root moment R (strain gauge) [N m]", r.root_moment,
               ROOT_MOMENT),
        Series("root_moment/true", "true root moment [N m]", r.root_moment_true, TRUE_MOMENT,
               1.0),
        reference("root_moment/reference", "root moment ref R_ref [N m]", r.root_moment_ref,
                  ROOT_MOMENT),
        Series("tip_deflection/link1", "link 1 tip deflection [m]", r.tip_deflection[:, 0],
               SHOULDER),
        Series("tip_deflection/link2", "link 2 tip deflection [m]", r.tip_deflection[:, 1],
               ELBOW),
    ]
    for link, letter, index, color in ((1, "a", r.model.link1_slice, SHOULDER),
                                       (2, "b", r.model.link2_slice, ELBOW)):
        modal = r.q[:, index]
        for k in range(modal.shape[1]):
            shade = paler(color, 0.6 * k / modal.shape[1])
            series.append(Series(f"modal/link{link}/{letter}{k + 1}",
                                 f"link {link} mode {k + 1} {letter}{k + 1} [√kg m]",
                                 modal[:, k], shade))
    return series


def sim_time(t: np.ndarray) -> list[rr.TimeColumn]:
    """The "sim_time" index of samples at times t [s], rounded to whole nanoseconds (rerun
    would truncate 1.025 s to 1.024999999 s)."""
    return [rr.TimeColumn(TIMELINE, duration=np.round(t * 1e9).astype("timedelta64[ns]"))]


def log_series(rec: rr.RecordingStream, t: np.ndarray, series: Series) -> None:
    rec.log(series.path, rr.SeriesLines(colors=series.color, names=series.name,
                                        widths=series.width), static=True)
    rec.send_columns(series.path, indexes=sim_time(t),
                     columns=rr.Scalars.columns(scalars=series.values))


def log_time_series(result: fc.SimResult, rec: rr.RecordingStream) -> None:
    for series in result_series(result):
        log_series(rec, result.t, series)


def log_torque_peaks(result: fc.SimResult, rec: rr.RecordingStream) -> None:
    """The actuator peaks ±eta_ddot_max as flat lines across the whole run."""
    ends = result.t[[0, -1]]
    for joint, peak in zip(("shoulder", "elbow"), result.config.maneuver.eta_ddot_max,
                           strict=True):
        for sign, label in ((1, "upper"), (-1, "lower")):
            log_series(rec, ends, Series(f"torques/{joint}/peak_{label}",
                                         f"{joint} peak {sign * peak:+.4g} N m",
                                         np.full(2, sign * peak), paler(PEAK), 1.0))


def in_3d(points: np.ndarray) -> np.ndarray:
    """Points in the arm's plane (..., 2) lifted to z = 0 (..., 3)."""
    return np.concatenate([points, np.zeros((*points.shape[:-1], 1))], axis=-1)


def interleave(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Two per-frame arrays (T, ...) as one (2T, ...): a[0], b[0], a[1], b[1], ..."""
    return np.stack([a, b], axis=1).reshape(2 * len(a), *a.shape[1:])


def log_arm(result: fc.SimResult, rec: rr.RecordingStream) -> None:
    """The arm over time: deflected beams, hubs, payload and the rigid reference ghost."""
    model, arm = result.model, result.config.arm
    step = max(1, round(result.config.simulation.sample_rate / ARM_RATE_HZ))
    frames = np.unique(np.r_[np.arange(0, len(result.t), step), len(result.t) - 1])
    times = sim_time(result.t[frames])
    T = len(frames)
    q = result.q[frames]
    link1, link2 = (in_3d(p) for p in beam_points(model, q, BEAM_POINTS))
    ghost_q = np.zeros_like(q)
    ghost_q[:, :2] = result.theta_ref[frames]
    ghost1, ghost2 = (in_3d(p) for p in beam_points(model, ghost_q, BEAM_POINTS))

    rec.log("arm", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("arm/beams", rr.LineStrips3D.from_fields(colors=[SHOULDER, ELBOW], radii=0.004),
            static=True)
    rec.send_columns("arm/beams", indexes=times, columns=rr.LineStrips3D.columns(
        strips=interleave(link1, link2)).partition([2] * T))
    rec.log("arm/reference", rr.LineStrips3D.from_fields(colors=GHOST, radii=0.002,
                                                         labels="rigid reference"), static=True)
    rec.send_columns("arm/reference", indexes=times, columns=rr.LineStrips3D.columns(
        strips=interleave(ghost1, ghost2)).partition([2] * T))
    rec.log("arm/hubs", rr.Cylinders3D.from_fields(
        lengths=HUB_THICKNESS, radii=[arm.link1.hub_radius, arm.link2.hub_radius],
        colors=[paler(SHOULDER, 0.3), paler(ELBOW, 0.3)]), static=True)
    hubs = interleave(np.zeros((T, 3)), link1[:, -1])  # shoulder axis, elbow axis
    rec.send_columns("arm/hubs", indexes=times,
                     columns=rr.Cylinders3D.columns(centers=hubs).partition([2] * T))
    rec.log("arm/payload", rr.Points3D.from_fields(radii=0.015, colors=PAYLOAD,
                                                   labels="payload"), static=True)
    rec.send_columns("arm/payload", indexes=times,
                     columns=rr.Points3D.columns(positions=link2[:, -1]))


def parameter_rows(obj: Any, prefix: str = "") -> list[str]:
    """Markdown table rows `| path | value | unit | meaning |` of every parameter field."""
    rows = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            rows += parameter_rows(value, f"{prefix}{f.name}.")
        elif "doc" in f.metadata:
            shown = ", ".join(map(str, value)) if isinstance(value, tuple) else str(value)
            doc = f.metadata["doc"].replace("|", "\\|")
            rows.append(f"| `{prefix}{f.name}` | {shown} | {f.metadata.get('unit', '')} "
                        f"| {doc} |")
    return rows


def configuration_markdown(result: fc.SimResult) -> str:
    """The run explained: preset, versions, every parameter with its unit, and the metrics."""
    cfg, m = result.config, result.metrics
    lines = [
        f"# flexarm run: {cfg.name}", "", cfg.description, "",
        f"- preset / configuration name: `{cfg.name}`",
        f"- software: flexarm {fc.__version__}, rerun-sdk {rr.__version__}",
        f"- logged: {datetime.now().astimezone():%Y-%m-%d %H:%M:%S %Z}", "",
        "## Parameters", "", "| parameter | value | unit | meaning |", "|---|---|---|---|",
        *parameter_rows(cfg), "",
        "## Metrics", "", "| metric | value |", "|---|---|",
    ]
    for name, value in m.to_dict().items():
        if name != "warnings":
            shown = ", ".join(f"{v:.6g}" for v in value) if isinstance(value, list) else (
                "–" if value is None else f"{value:.6g}")
            lines.append(f"| {name} | {shown} |")
    lines += ["", "## Warnings", ""] + ([f"- {w}" for w in m.warnings] or ["none"])
    return "\n".join(lines) + "\n"


def log_configuration(result: fc.SimResult, rec: rr.RecordingStream) -> None:
    rec.log("configuration", rr.TextDocument(configuration_markdown(result),
                                             media_type=rr.MediaType.MARKDOWN), static=True)


def plot(origin: str, name: str) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(origin=origin, name=name,
                              plot_legend=rrb.PlotLegend(corner="RightBottom"))


def blueprint() -> rrb.Blueprint:
    """The default layout: the arm (and the configuration) beside a grid of time series."""
    arm_view = rrb.Spatial3DView(
        origin="arm", name="arm (grey: rigid reference)",
        eye_controls=rrb.EyeControls3D(position=[0.35, -0.45, 1.1], look_target=[0.35, 0.3, 0.0],
                                       eye_up=[0.0, 0.0, 1.0]))
    plots = rrb.Grid(
        plot("angles/shoulder", "shoulder angle θ1 [rad]"),
        plot("angles/elbow", "elbow angle θ2 [rad]"),
        plot("energy/liapunov", "Liapunov function U [J]"),
        plot("torques/shoulder", "shoulder torque u1 [N m]"),
        plot("torques/elbow", "elbow torque u2 [N m]"),
        plot("energy/dissipation", "dissipation [W]"),
        plot("root_moment", "root moment [N m]"),
        plot("tip_deflection", "tip deflections [m]"),
        plot("modal", "modal coordinates (mass-normalised) [√kg m]"),
        grid_columns=3,
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Tabs(arm_view, rrb.TextDocumentView(origin="configuration", name="configuration")),
            plots,
            column_shares=[2, 3],
        ),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
        collapse_panels=True,
    )


def recording_name(result: fc.SimResult) -> str:
    return f"{result.config.name} {datetime.now():%Y-%m-%d %H:%M:%S}"


def new_recording() -> rr.RecordingStream:
    """A fresh recording of its own (never rerun's global one)."""
    return rr.RecordingStream(APP_ID, recording_id=uuid.uuid4())


def log_result(result: fc.SimResult, rec: rr.RecordingStream) -> None:
    """Everything about a run: name, default layout, time series, the 3D arm, configuration."""
    rec.send_recording_name(recording_name(result))
    rec.send_blueprint(blueprint(), make_active=True, make_default=True)
    log_configuration(result, rec)
    log_time_series(result, rec)
    log_torque_peaks(result, rec)
    log_arm(result, rec)


def recording_bytes(result: fc.SimResult) -> bytes:
    """A complete .rrd of a run (footer included), in memory."""
    rec = new_recording()
    stream = rec.binary_stream()
    log_result(result, rec)
    data = stream.read(flush=True, flush_timeout_sec=FLUSH_TIMEOUT_S)
    rec.disconnect()
    if data is None:
        raise RuntimeError("rerun produced no recording")
    return data


def write_recording(result: fc.SimResult, path: Path) -> None:
    Path(path).write_bytes(recording_bytes(result))


def start_rerun(*args: str, detach: bool = False) -> tuple[subprocess.Popen, str]:
    """Start the bundled `rerun` binary with its gRPC server on a free loopback port; returns
    the process once the server listens, and the server's URL."""
    port = free_port()
    process = subprocess.Popen(
        [str(RERUN_BINARY), "--bind", "127.0.0.1", "--port", str(port), *args],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        env={**os.environ, "RERUN_APP_ONLY": "true"}, start_new_session=detach)
    try:
        wait_for_port(port, process, SERVER_START_TIMEOUT_S, "rerun")
    except RuntimeError:
        process.kill()
        process.wait()
        raise
    return process, f"rerun+http://127.0.0.1:{port}/proxy"


def check_viewer_reachable(url: str) -> None:
    """Fail early, and clearly, when nothing listens at a viewer's gRPC URL."""
    if not url.startswith(GRPC_SCHEMES):
        raise ValueError(f"rerun URL must start with {', '.join(GRPC_SCHEMES)}, got {url!r}")
    parts = urlsplit(url)
    try:
        socket.create_connection((parts.hostname, parts.port or 443), timeout=3).close()
    except OSError as exc:
        raise RuntimeError(f"no rerun viewer is listening at {url} ({exc.strerror or exc}); "
                           "start one with `rerun`, or use --rerun web") from exc


class RerunOutput:
    """Where runs go: "web" (rerun's gRPC server and web viewer on loopback ports, started and
    stopped here), "spawn" (the native viewer, left open for the user), "connect" (a running
    viewer at `connect_url`) or "off".

    `viewer_url` is the link to show ("web": the web viewer already connected to the server).
    Each `send` is a recording of its own, so runs can be compared side by side in the viewer.
    """

    def __init__(self, mode: str, connect_url: str | None = None) -> None:
        if mode not in RERUN_MODES:
            raise ValueError(f"rerun mode must be one of {', '.join(RERUN_MODES)}, got {mode!r}")
        self.mode = mode
        self.viewer_url: str | None = None
        self.grpc_url: str | None = None
        self._server: subprocess.Popen | None = None
        if mode == "web":
            web_port = free_port()
            self._server, self.grpc_url = start_rerun("--serve-web", "--web-viewer-port",
                                                      str(web_port))
            atexit.register(self.close)
            try:
                wait_for_port(web_port, self._server, SERVER_START_TIMEOUT_S, "rerun")
            except RuntimeError:
                self.close()
                raise
            self.viewer_url = f"http://127.0.0.1:{web_port}/?url={quote(self.grpc_url, safe='')}"
        elif mode == "spawn":
            if sys.platform == "linux" and not (os.environ.get("DISPLAY")
                                                or os.environ.get("WAYLAND_DISPLAY")):
                raise RuntimeError("--rerun spawn needs a display (neither DISPLAY nor "
                                   "WAYLAND_DISPLAY is set); use --rerun web instead")
            _, self.grpc_url = start_rerun(detach=True)
        elif mode == "connect":
            self.grpc_url = self.viewer_url = connect_url or DEFAULT_CONNECT_URL
            check_viewer_reachable(self.grpc_url)

    def send(self, result: fc.SimResult) -> None:
        """Stream one run to the viewer as a new recording named "<preset> <time>"."""
        if self.grpc_url is None:
            return
        rec = new_recording()
        rec.connect_grpc(self.grpc_url)
        log_result(result, rec)
        try:
            rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except RuntimeError as exc:
            raise RuntimeError(f"could not send the run to the rerun viewer at {self.grpc_url} "
                               f"within {FLUSH_TIMEOUT_S:g} s") from exc

    def close(self) -> None:
        """Stop the web server started by this output (a spawned viewer stays open)."""
        if self._server is not None:
            stop_process(self._server, timeout_s=5.0)

