"""What a rerun recording of a run contains: time series, the 3D arm, the configuration and
a default layout.

One `log_*` function per concern, each sending whole arrays with `send_columns` on the
"sim_time" timeline (simulated seconds); `recording_bytes` / `write_recording` make a complete
.rrd file of a run. Where recordings are sent live is app/rerun_viewer.py.

A run downloaded with the runs kept beside it (`comparison_bytes`) is one .rrd holding each
run as a recording of its own, the current run first, all of one application and so under the
same default layout: rerun's viewer lists them in its recordings panel, named by their labels,
and shows whichever is picked the same way, on the same timeline. rerun-sdk 0.41 writes one
recording per file (two finished .rrd files, footers and all, do not concatenate into one its
reader accepts), so the runs are written one by one and joined by rerun's own `rerun rrd merge`.

rerun-sdk keeps every recording stream it creates, with its two threads and its buffers, until
`release_recordings()` drops those that nothing refers to any more: a long-running server calls
it after each recording (the explorer makes one per run it streams and per download).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import rerun_bindings

import flexarm_core as fc
from flexarm_core.model import beam_points

from .labels import markdown_text
from .runs import KeptRun
from .style import ELBOW, GHOST, PAYLOAD, PEAK, SHOULDER, Color, paler, series_color
from .tables import metric_table, parameter_table

APP_ID = "flexarm"
TIMELINE = "sim_time"
BEAM_POINTS = 32  # points along each drawn beam
# The 3D arm is drawn at most this often: viewers show <= 60 frames/s, and 250 Hz still gives
# 6 frames per period of the paper preset's fastest mode (42.6 Hz). The plots keep every sample.
ARM_RATE_HZ = 250.0
HUB_THICKNESS = 0.02  # drawn height of the hub cylinders [m]
FLUSH_TIMEOUT_S = 10.0
MERGE_TIMEOUT_S = 60.0  # `rerun rrd merge` of a comparison (far longer than it takes)


@dataclass(frozen=True)
class Line:
    """One plotted line: its entity path, legend name, samples (T,) and style."""

    path: str
    name: str
    values: np.ndarray
    color: Color
    width: float = 2.0


def result_lines(result: fc.SimResult) -> list[Line]:
    """Every time series of a run (SimResult.series) as a plotted line: references paler and
    thinner than the line they belong to, modes of a link in lighter shades of its colour."""
    lines = []
    for s in result.series().values():
        if s.path.startswith("rates/"):  # a recording plots the angles, not their rates
            continue
        color, width = series_color(s.name, s.joint), 2.0
        if s.reference:
            color, width = paler(color), 1.5
        elif s.name == "root_moment_true":
            width = 1.0
        elif s.path.startswith("modal/"):
            n_modes = (result.model.modes1, result.model.modes2)[s.joint].n
            color = paler(color, 0.6 * (int(s.name[1:]) - 1) / n_modes)
        lines.append(Line(s.path, f"{s.label} [{s.unit}]", s.values, color, width))
    return lines


def sim_time(t: np.ndarray) -> list[rr.TimeColumn]:
    """The "sim_time" index of samples at times t [s], rounded to whole nanoseconds (rerun
    would truncate 1.025 s to 1.024999999 s)."""
    return [rr.TimeColumn(TIMELINE, duration=np.round(t * 1e9).astype("timedelta64[ns]"))]


def log_line(rec: rr.RecordingStream, t: np.ndarray, line: Line) -> None:
    rec.log(line.path, rr.SeriesLines(colors=line.color, names=line.name, widths=line.width),
            static=True)
    rec.send_columns(line.path, indexes=sim_time(t),
                     columns=rr.Scalars.columns(scalars=line.values))


def log_time_series(result: fc.SimResult, rec: rr.RecordingStream) -> None:
    for line in result_lines(result):
        log_line(rec, result.t, line)


def log_torque_peaks(result: fc.SimResult, rec: rr.RecordingStream) -> None:
    """The actuator peaks ±eta_ddot_max as flat lines across the whole run."""
    ends = result.t[[0, -1]]
    for joint, peak in zip(("shoulder", "elbow"), result.config.maneuver.eta_ddot_max,
                           strict=True):
        for sign, label in ((1, "upper"), (-1, "lower")):
            log_line(rec, ends, Line(f"torques/{joint}/peak_{label}",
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

    links = [SHOULDER, ELBOW]
    rec.log("arm", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("arm/beams", rr.LineStrips3D.from_fields(colors=links, radii=0.004), static=True)
    rec.send_columns("arm/beams", indexes=times, columns=rr.LineStrips3D.columns(
        strips=interleave(link1, link2)).partition([2] * T))
    rec.log("arm/reference", rr.LineStrips3D.from_fields(
        colors=GHOST, radii=0.002, labels="rigid reference"), static=True)
    rec.send_columns("arm/reference", indexes=times, columns=rr.LineStrips3D.columns(
        strips=interleave(ghost1, ghost2)).partition([2] * T))
    rec.log("arm/hubs", rr.Cylinders3D.from_fields(
        lengths=HUB_THICKNESS, radii=[arm.link1.hub_radius, arm.link2.hub_radius],
        colors=[paler(c, 0.3) for c in links]), static=True)
    hubs = interleave(np.zeros((T, 3)), link1[:, -1])  # shoulder axis, elbow axis
    rec.send_columns("arm/hubs", indexes=times,
                     columns=rr.Cylinders3D.columns(centers=hubs).partition([2] * T))
    rec.log("arm/payload", rr.Points3D.from_fields(
        radii=0.015, colors=PAYLOAD, labels="payload"), static=True)
    rec.send_columns("arm/payload", indexes=times,
                     columns=rr.Points3D.columns(positions=link2[:, -1]))


def configuration_markdown(result: fc.SimResult, label: str | None = None) -> str:
    """The run explained: preset, versions, every parameter with its unit, and the metrics."""
    cfg, m = result.config, result.metrics
    named = [] if label is None else [f"- label: {markdown_text(label)}"]
    lines = [
        f"# flexarm run: {cfg.name}", "", cfg.description, "", *named,
        f"- preset / configuration name: `{cfg.name}`",
        f"- software: flexarm {fc.__version__}, rerun-sdk {rr.__version__}",
        f"- logged: {datetime.now().astimezone():%Y-%m-%d %H:%M:%S %Z}", "",
        "## Parameters", "", *parameter_table(cfg), "",
        "## Metrics", "", *metric_table([("value", m)]),
        "", "## Warnings", "", *([f"- {w}" for w in m.warnings] or ["none"]),
    ]
    return "\n".join(lines) + "\n"


def log_configuration(result: fc.SimResult, rec: rr.RecordingStream,
                      label: str | None = None) -> None:
    rec.log("configuration", rr.TextDocument(configuration_markdown(result, label),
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


def recording_name(result: fc.SimResult, label: str | None = None,
                   place: tuple[int, int] | None = None) -> str:
    """"paper 2026-01-05 10:00:00", with a label "paper · δ = 0.2 · 2026-..." (none if it is
    the name itself), and " (2 of 3)" for the second run of a comparison of three."""
    stamp = f"{datetime.now():%Y-%m-%d %H:%M:%S}"
    name = f"{result.config.name} {stamp}" if label in (None, result.config.name) else (
        f"{result.config.name} · {label} · {stamp}")
    return name if place is None else f"{name} ({place[0]} of {place[1]})"


def new_recording() -> rr.RecordingStream:
    """A fresh recording of its own (never rerun's global one)."""
    return rr.RecordingStream(APP_ID, recording_id=uuid.uuid4())


def release_recordings() -> None:
    """Free the threads and buffers of every recording stream that nothing refers to any more
    (rerun-sdk keeps them until asked; its own `rr.init` asks the same way)."""
    rerun_bindings.flush_and_cleanup_orphaned_recordings()


def send_blueprint(rec: rr.RecordingStream) -> None:
    """The default layout (`blueprint()`) into a recording, active and default.

    What `rec.send_blueprint` does, except that the blueprint's own stream is disconnected when
    sent: rerun-sdk 0.41 leaves it tied to its memory sink, which keeps it, its two threads and
    its buffer from ever being released."""
    stream = rr.RecordingStream._from_native(rerun_bindings.new_blueprint(
        application_id=APP_ID, make_default=False, make_thread_default=False,
        default_enabled=True))
    stream.set_time("blueprint", sequence=0)
    blueprint()._log_to_stream(stream)
    rerun_bindings.send_blueprint(stream.memory_recording().storage, make_active=True,
                                  make_default=True, recording=rec.to_native())
    stream.disconnect()


def log_result(result: fc.SimResult, rec: rr.RecordingStream, label: str | None = None,
               place: tuple[int, int] | None = None) -> None:
    """Everything about a run: name (`recording_name`), default layout, time series, the 3D
    arm, configuration. Of a comparison's runs only the first carries the layout: rerun's
    viewer lays out every recording of an application by the same blueprint."""
    rec.send_recording_name(recording_name(result, label, place))
    if place is None or place[0] == 1:
        send_blueprint(rec)
    log_configuration(result, rec, label=label)
    log_time_series(result, rec)
    log_torque_peaks(result, rec)
    log_arm(result, rec)


def recording_bytes(result: fc.SimResult, label: str | None = None,
                    kept: Sequence[KeptRun] = ()) -> bytes:
    """A complete .rrd of a run (footer included), in memory; with runs kept beside it, the
    comparison of them all (`comparison_bytes`). Every recording stream made is released."""
    return comparison_bytes([(result, label), *((run.result, run.label) for run in kept)])


def comparison_bytes(runs: Sequence[tuple[fc.SimResult, str | None]]) -> bytes:
    """One .rrd of several (run, label) pairs, each its own recording in the order given,
    named by its label and its place ("(2 of 3)"), all under one default layout (of one
    pair: its recording alone, without a place)."""
    if len(runs) == 1:
        return _recording(*runs[0])
    with tempfile.TemporaryDirectory(prefix="flexarm-comparison-") as folder:
        parts = []
        for i, (result, label) in enumerate(runs):
            parts.append(Path(folder) / f"{i}.rrd")
            parts[-1].write_bytes(_recording(result, label, (i + 1, len(runs))))
        joined = Path(folder) / "comparison.rrd"
        merge = subprocess.run(
            [sys.executable, "-m", "rerun_cli", "rrd", "merge", *map(str, parts), "-o",
             str(joined)], capture_output=True, text=True, timeout=MERGE_TIMEOUT_S, check=False)
        if merge.returncode != 0 or not joined.is_file():
            last = (merge.stderr.strip().splitlines() or ["no message"])[-1]
            raise RuntimeError(f"rerun could not join the recordings: {last}")
        return joined.read_bytes()


def _recording(result: fc.SimResult, label: str | None,
               place: tuple[int, int] | None = None) -> bytes:
    try:
        data = _encoded(result, label, place)
    finally:
        release_recordings()  # after _encoded returned: nothing refers to its stream any more
    if data is None:
        raise RuntimeError("rerun produced no recording")
    return data


def _encoded(result: fc.SimResult, label: str | None,
             place: tuple[int, int] | None) -> bytes | None:
    rec = new_recording()
    stream = rec.binary_stream()
    log_result(result, rec, label, place)
    data = stream.read(flush=True, flush_timeout_sec=FLUSH_TIMEOUT_S)
    rec.disconnect()
    return data


def write_recording(result: fc.SimResult, path: Path) -> None:
    Path(path).write_bytes(recording_bytes(result))
