"""The explorer's controls: one handle per configuration value, gathered in `Controls`.

A control is named by the path of its configuration field, e.g. "maneuver.delta" or
"maneuver.target_deg[1]" (flexarm_core.config's paths, the names ConfigError uses). Allowed
ranges come from the field metadata; a slider's span is only the convenient dragging range and
always lies inside the allowed range. Values are checked by `replace_path`, whose ConfigError
names the field and its range.
"""

from __future__ import annotations

import math
import reprlib
from collections.abc import Sequence
from dataclasses import dataclass
from html import escape
from typing import Any

import viser
from viser._gui_handles import GuiProgressBarHandle  # (viser does not export it)

import flexarm_core as fc
from flexarm_core.config import (
    MAX_CONFIG_BYTES,
    REFERENCE_KINDS,
    allowed_text,
    field_metadata,
)
from flexarm_core.modes import BeamModes
from flexarm_core.result import describe_metric

from ..runs import MAX_LABEL_CHARS, max_error, residual_vibration_energy
from .charts import Plots, add_plots, add_sweep_charts
from .inbound import is_finite_number

PAPER_GAINS = fc.load_preset("paper").controller


@dataclass(frozen=True)
class Param:
    """One configuration value in the GUI: a slider over `span`, or a number box if None."""

    path: str
    label: str
    span: tuple[float, float] | None = None
    step: float = 0.01
    mark: float | None = None  # a value worth marking on the slider (the paper's gain)


MANEUVER = (
    Param("maneuver.initial_deg[0]", "θ1 start [deg]", (-180, 180), 1),
    Param("maneuver.initial_deg[1]", "θ2 start [deg]", (-180, 180), 1),
    Param("maneuver.target_deg[0]", "θ1 target [deg]", (-180, 180), 1),
    Param("maneuver.target_deg[1]", "θ2 target [deg]", (-180, 180), 1),
    Param("maneuver.delta", "δ [s]", (0.0, 0.5), 0.005),
    Param("maneuver.eta_ddot_max[0]", "η̈max shoulder [N·m]", (0.05, 5.0), 0.01),
    Param("maneuver.eta_ddot_max[1]", "η̈max elbow [N·m]", (0.01, 1.0), 0.001),
    Param("maneuver.reference", "Reference"),
    Param("maneuver.shaper", "Input shaper"),
)
MANEUVER_ADVANCED = (
    Param("maneuver.shaper_hz", "Shaper frequency [Hz] (0: tuned)"),
    Param("maneuver.kp", "Kp [1/s²]"),
    Param("maneuver.kv", "Kv [1/s]"),
)
CONTROLLER = (
    Param("controller.kind", "Controller"),
    Param("controller.g11", "g11 [N·m/rad]", (0.05, 30.0), 0.05, PAPER_GAINS.g11),
    Param("controller.g12", "g12 [N·m·s/rad]", (0.05, 30.0), 0.05, PAPER_GAINS.g12),
    Param("controller.g13", "g13 [1]", (-1.0, 0.95), 0.01, PAPER_GAINS.g13),
    Param("controller.g21", "g21 [N·m/rad]", (0.05, 30.0), 0.05, PAPER_GAINS.g21),
    Param("controller.g22", "g22 [N·m·s/rad]", (0.01, 10.0), 0.01, PAPER_GAINS.g22),
)
ARM = (
    Param("arm.link1.tip_mass", "Link-1 tip [kg]", (0.0, 2.0), 0.01),
    Param("arm.link1.tip_inertia", "Link-1 tip I [kg·m²]"),
    Param("arm.link2.tip_mass", "Payload [kg]", (0.0, 1.0), 0.005),
    Param("arm.link2.tip_inertia", "Payload I [kg·m²]"),
)
LINK_FIELDS = (("length", "l", "m"), ("hub_radius", "r", "m"), ("EI", "EI", "N·m²"),
               ("rho", "ρ", "kg/m"), ("hub_inertia", "I hub", "kg·m²"),
               ("hub_mass", "m hub", "kg"))
ARM_ADVANCED = (
    *(Param(f"arm.link{i}.{name}", f"{label}{i} [{unit}]")
      for i in (1, 2) for name, label, unit in LINK_FIELDS
      if (i, name) != (1, "hub_mass")),  # the shoulder hub sits on the fixed axis
    Param("arm.n_modes[0]", "Modes link 1"),
    Param("arm.n_modes[1]", "Modes link 2"),
    Param("simulation.settle", "Settle time [s]"),
)
# The real arm's switches, each off (0) in the paper's ideal model, with what it does.
REAL_ARM = (
    (Param("arm.damping_ratio[0]", "ζ link 1", (0.0, 0.1), 0.001),
     "structural damping of link 1's modes (a real beam's: about 0.005–0.02)"),
    (Param("arm.damping_ratio[1]", "ζ link 2", (0.0, 0.1), 0.001), "the same for link 2"),
    (Param("controller.torque_limit[0]", "Shoulder limit [N·m]", (0.0, 3.0), 0.01),
     "the shoulder motor saturates at this torque (0: no limit)"),
    (Param("controller.torque_limit[1]", "Elbow limit [N·m]", (0.0, 0.5), 0.005),
     "the same for the elbow motor"),
    (Param("controller.sample_rate", "Sampling rate [Hz]"),
     "a digital controller: sample, compute, hold the torque one period (0: continuous)"),
    (Param("controller.delay_samples", "Delay [samples]"),
     "periods between sampling and applying the torque (only when sampling)"),
    (Param("controller.sensor_noise.encoder_deg", "Encoder noise [deg]", (0.0, 0.1), 0.001),
     "white noise on the joint angles the controller reads"),
    (Param("controller.sensor_noise.rate_deg_s", "Rate noise [deg/s]", (0.0, 10.0), 0.1),
     "white noise on the joint rates"),
    (Param("controller.sensor_noise.root_moment_nm", "Root-moment noise [N·m]", (0.0, 0.05),
           0.0005), "white noise on the strain-gauge root moment"),
    (Param("controller.sensor_noise.seed", "Noise seed"),
     "the same seed, the same noise: two students with one seed see one run"),
    (Param("arm.elbow_backlash_deg", "Elbow backlash [deg]", (0.0, 2.0), 0.01),
     "play in the elbow's gears: a dead zone the motor turns through before it drives link 2"),
)
PARAMS = (MANEUVER + MANEUVER_ADVANCED + CONTROLLER + ARM + ARM_ADVANCED
          + tuple(param for param, _ in REAL_ARM))
SWEEP_PATHS = ("maneuver.delta", *(f"controller.g{ij}" for ij in (11, 12, 13, 21, 22)),
               "arm.link1.tip_mass", "arm.link2.tip_mass", "maneuver.target_deg[0]",
               "maneuver.target_deg[1]")  # the values the Sweep tab varies
SWEEP_COUNTS = (2, 50)  # runs in one sweep of the Sweep tab, at least and at most
NO_CHOICE = "—"  # the one option of a dropdown with nothing to choose yet
@dataclass(frozen=True)
class Comparison:
    """Runs of every choice of one value, made in one click and kept: "Compare controllers"."""

    name: str  # what is compared, as the button and the status line say it: "controllers"
    path: str  # the configuration value the runs differ in
    labels: dict[str, str]  # each choice, in the order run, -> its kept run's label


COMPARISONS = (
    Comparison("controllers", "controller.kind",
               {kind: kind for kind in ("open-loop", "nontracking", "tracking")}),
    Comparison("references", "maneuver.reference",
               {kind: f"{kind} reference" for kind in REFERENCE_KINDS}),
    Comparison("shapers", "maneuver.shaper",
               {"none": "no shaper", "zv": "ZV shaper", "zvd": "ZVD shaper"}),
)


def sweep_span(path: str) -> tuple[float, float]:
    """The range a sweep of this path starts with: its slider's span."""
    span = next(p.span for p in PARAMS if p.path == path)
    assert span is not None, path
    return span


def add_param_input(gui: viser.GuiApi, param: Param, value: Any) -> viser.GuiInputHandle:
    """A dropdown for a choice, an integer slider for a mode count, a slider over the span, or
    an unclamped number box (the server checks typed values and names the allowed range)."""
    meta = field_metadata(param.path)
    hint = f"{meta['doc']}. Allowed: {allowed_text(meta)}."
    if "choices" in meta:
        return gui.add_dropdown(param.label, meta["choices"], initial_value=value, hint=hint)
    if "int_range" in meta:
        lo, hi = meta["int_range"]
        return gui.add_slider(param.label, lo, hi, 1, int(value), hint=hint)
    if "int" in meta:  # a whole number of anything: a box that steps by one
        return gui.add_number(param.label, int(value), step=1, hint=hint)
    if param.span is None:
        return gui.add_number(param.label, float(value), step=_number_step(value), hint=hint)
    lo, hi = min(param.span[0], value), max(param.span[1], value)
    marks = None if param.mark is None else ((lo, f"{lo:g}"), (param.mark, "paper"),
                                              (hi, f"{hi:g}"))
    return gui.add_slider(param.label, lo, hi, param.step, float(value), marks=marks, hint=hint)


def _number_step(value: float) -> float:
    """A step two decades below the value's leading digit, so the box shows it exactly."""
    return 10.0 ** (math.floor(math.log10(abs(value))) - 2) if value else 1e-3


def widen_to(handle: viser.GuiInputHandle, value: Any) -> None:
    """Widen a slider that does not reach a value (typed into its box). The value itself is
    never written back into the control that reported it: that would report it again."""
    if isinstance(handle, viser.GuiSliderHandle):
        lo, hi = min(handle.min, value), max(handle.max, value)
        if (lo, hi) != (handle.min, handle.max):
            handle.min, handle.max = lo, hi


def show_value(handle: viser.GuiInputHandle, value: Any) -> None:
    """Put a value from the configuration into a control, widening a slider to reach it."""
    widen_to(handle, value)
    handle.value = value


def accepts(handle: viser.GuiInputHandle, value: Any, within_span: bool = True) -> bool:
    """Whether a control can take a value a tab sent: a button a click (true), a checkbox true
    or false, a dropdown one of its options, a number box or a slider a finite number (an
    integer for an integer slider; within the slider's span if `within_span`), a text box
    text (of at most MAX_LABEL_CHARS characters if `within_span`). A progress bar takes nothing
    from a tab, nor an upload button (its file comes as an upload, see inbound.UploadGate)."""
    if isinstance(handle, viser.GuiButtonHandle):
        return value is True
    if isinstance(handle, viser.GuiTextHandle):
        return isinstance(value, str) and (not within_span or len(value) <= MAX_LABEL_CHARS)
    if isinstance(handle, viser.GuiCheckboxHandle):
        return isinstance(value, bool)
    if isinstance(handle, viser.GuiDropdownHandle):
        return isinstance(value, str) and value in handle.options
    if not isinstance(handle, viser.GuiNumberHandle | viser.GuiSliderHandle):
        return False  # the explorer has no other kind of input
    if not is_finite_number(value) or (isinstance(handle.value, int) and value != int(value)):
        return False
    if within_span and isinstance(handle, viser.GuiSliderHandle):
        return handle.min <= value <= handle.max
    return True


def refusal(handle: viser.GuiInputHandle, value: Any, within_span: bool = True) -> str:
    """Why `accepts` refused a value: the control's label, what it takes and what came, e.g.
    "Speed [×]: must be a number in [0.1, 2], got nan"."""
    if isinstance(handle, GuiProgressBarHandle):
        return f"The progress bar shows progress and takes no value, got {reprlib.repr(value)}"
    if isinstance(handle, viser.GuiButtonHandle):
        takes = "true (a click)"
    elif isinstance(handle, viser.GuiUploadButtonHandle):
        takes = "a file chosen with the button"
    elif isinstance(handle, viser.GuiTextHandle):
        takes = f"text of at most {MAX_LABEL_CHARS} characters" if within_span else "text"
    elif isinstance(handle, viser.GuiCheckboxHandle):
        takes = "true or false"
    elif isinstance(handle, viser.GuiDropdownHandle):
        takes = "one of " + ", ".join(handle.options)
    else:
        kind = "an integer" if isinstance(handle.value, int) else "a number"
        spanned = within_span and isinstance(handle, viser.GuiSliderHandle)
        takes = f"{kind} in [{handle.min:g}, {handle.max:g}]" if spanned else f"{kind}, finite"
    return f"{handle.label}: must be {takes}, got {reprlib.repr(value)}"


@dataclass
class CompareControls:
    """Keeping runs to compare (the "Compare runs" folder)."""

    label: viser.GuiTextHandle  # the current run's label, which a kept run keeps
    keep: viser.GuiButtonHandle
    compare: tuple[viser.GuiButtonHandle, ...]  # one per compare.COMPARISONS
    show_arms: viser.GuiCheckboxHandle
    kept: viser.GuiDropdownHandle  # the kept runs by label
    remove: viser.GuiButtonHandle
    clear: viser.GuiButtonHandle


@dataclass
class SweepControls:
    """The Sweep tab: one value over a range, its runs' metrics against it."""

    tab: viser.GuiTabHandle  # where the progress bar goes when the first sweep starts
    path: viser.GuiDropdownHandle
    start: viser.GuiNumberHandle
    stop: viser.GuiNumberHandle
    count: viser.GuiNumberHandle
    run: viser.GuiButtonHandle
    charts: list[viser.GuiUplotHandle]  # tf, residual tip deflections, peak torques
    value: viser.GuiDropdownHandle  # the swept values
    use: viser.GuiButtonHandle
    progress: viser.GuiProgressBarHandle | None = None


@dataclass
class SettingsControls:
    """The tab's configuration as a file to download or upload (the "Preset" folder)."""

    name: viser.GuiTextHandle  # the name and description the downloaded file gives
    description: viser.GuiTextHandle
    download: viser.GuiButtonHandle
    upload: viser.GuiUploadButtonHandle


@dataclass
class Controls:
    """Every GUI handle of one session."""

    status: viser.GuiHtmlHandle
    preset: viser.GuiDropdownHandle
    reset: viser.GuiButtonHandle
    settings: SettingsControls
    play: viser.GuiButtonHandle
    speed: viser.GuiSliderHandle
    time: viser.GuiSliderHandle
    loop: viser.GuiCheckboxHandle
    magnification: viser.GuiSliderHandle
    ghost: viser.GuiCheckboxHandle
    top_down: viser.GuiButtonHandle
    params: dict[str, viser.GuiInputHandle]
    frequencies: viser.GuiMarkdownHandle
    download: viser.GuiButtonHandle
    data: viser.GuiButtonHandle  # the current run's time series as CSV
    figures: viser.GuiButtonHandle  # the current run's figures as a zip of PNGs
    rerun_link: viser.GuiHtmlHandle
    metrics: viser.GuiMarkdownHandle
    plots: Plots
    compare: CompareControls
    comparison: viser.GuiMarkdownHandle  # the metrics of the current and kept runs
    sweep: SweepControls
    tabs: viser.GuiTabGroupHandle  # Maneuver, Controller, Arm, Sweep (and more may follow)


def build_controls(gui: viser.GuiApi, preset: str, config: fc.Config,
                   choices: Sequence[str] | None = None) -> Controls:
    """The control panel (right) and the results panel (left: metrics and charts). The preset
    dropdown offers `choices` (default: the shipped presets) with `preset` chosen."""
    gui.add_markdown("**Flexible two-link arm** — near-minimum-time maneuver")
    status = gui.add_html(status_html("running", "starting…"))
    with gui.add_folder("Playback"):
        play = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE)
        speed = gui.add_slider("Speed [×]", 0.1, 2.0, 0.05, 0.5,
                               marks=((0.1, "0.1"), (1.0, "1"), (2.0, "2")))
        time = gui.add_slider("Time [s]", 0.0, 1.0, 0.001, 0.0)
        loop = gui.add_checkbox("Loop", True)
    with gui.add_folder("View"):
        magnification = gui.add_slider("Deflection ×", 1, 100, 1, 20,
                                       marks=((1, "×1"), (50, "×50"), (100, "×100")),
                                       hint="Magnification of the beam deflections in the 3D "
                                            "view (real deflections are millimetres).")
        ghost = gui.add_checkbox("Rigid ghost", True,
                                 hint="Translucent rigid arm following the reference.")
        top_down = gui.add_button("Top-down view", icon=viser.Icon.ARROW_DOWN)
    with gui.add_folder("Preset"):
        preset_handle = gui.add_dropdown("Preset", choices or fc.preset_names(),
                                         initial_value=preset)
        reset = gui.add_button("Reset to preset", icon=viser.Icon.REFRESH)
        settings = build_settings_controls(gui, config)
    handles: dict[str, viser.GuiInputHandle] = {}

    def add(group: tuple[Param, ...]) -> None:
        for param in group:
            handles[param.path] = add_param_input(gui, param, fc.get_path(config, param.path))

    tabs = gui.add_tab_group()
    with tabs.add_tab("Maneuver"):
        add(MANEUVER)
        with gui.add_folder("Advanced", expand_by_default=False):
            add(MANEUVER_ADVANCED)
    with tabs.add_tab("Controller"):
        add(CONTROLLER)
    with tabs.add_tab("Arm"):
        add(ARM)
        frequencies = gui.add_markdown("")
        with gui.add_folder("Advanced", expand_by_default=False):
            add(ARM_ADVANCED)
    with tabs.add_tab("Real arm"):
        gui.add_markdown("The paper's arm is ideal. Each switch makes it more like a lab arm; "
                         "all are off (0) by default:\n\n" + "\n".join(
                             f"- **{param.label}**: {what}" for param, what in REAL_ARM))
        add(tuple(param for param, _ in REAL_ARM))
    with tabs.add_tab("Sweep") as sweep_tab:
        sweep = build_sweep_controls(gui, sweep_tab)
    compare = build_compare_controls(gui)
    download = gui.add_button("Download recording (.rrd)", icon=viser.Icon.DOWNLOAD,
                              hint="The current run and the kept runs, in one file: each its own "
                                   "recording, to switch between in rerun.")
    data = gui.add_button("Download data (.csv)", icon=viser.Icon.TABLE_EXPORT,
                          hint="The current run's time series, with the columns of "
                               "`flexarm simulate --csv` (SI units, radians).")
    figures = gui.add_button("Download figures (.zip)", icon=viser.Icon.PHOTO,
                             hint="The paper's Figs. 4-9 and U(t) of the current run, as "
                                  "`flexarm figures` draws them (PNG, SI units).")
    rerun_link = gui.add_html("", visible=False)
    results = gui.add_panel()
    with results.add_tab("Results", viser.Icon.CHART_LINE):
        metrics = gui.add_markdown("")
        comparison = gui.add_markdown("")
        plots = add_plots(gui)
    results.dock_left()
    results.set_width(440)
    gui.main_panel.dock_right()  # the 3D view fills the space between the panels
    return Controls(status, preset_handle, reset, settings, play, speed, time, loop,
                    magnification, ghost, top_down, handles, frequencies, download, data,
                    figures, rerun_link, metrics, plots, compare, comparison, sweep, tabs)


def build_settings_controls(gui: viser.GuiApi, config: fc.Config) -> SettingsControls:
    name = gui.add_text("Settings name", config.name,
                        hint="The name the downloaded settings file gives; the file is "
                             "named by it.")
    description = gui.add_text("Description", config.description, multiline=True,
                               hint="What the downloaded settings are for (on one line in "
                                    "the file).")
    download = gui.add_button("Download settings (.toml)", icon=viser.Icon.FILE_DOWNLOAD,
                              hint="Every value of the controls as a preset file, for "
                                   "`flexarm simulate --config` or Upload settings.")
    upload = gui.add_upload_button("Upload settings", icon=viser.Icon.FILE_UPLOAD,
                                   mime_type=".toml,application/toml,text/plain",
                                   hint=f"Load a preset file (.toml, at most "
                                        f"{MAX_CONFIG_BYTES / 1e6:g} MB), checked as `flexarm "
                                        "simulate --config` checks one, and run it.")
    return SettingsControls(name, description, download, upload)


def build_compare_controls(gui: viser.GuiApi) -> CompareControls:
    with gui.add_folder("Compare runs"):
        label = gui.add_text("Run label", "", hint="What the current run is called when kept "
                             f"and downloaded (at most {MAX_LABEL_CHARS} characters).")
        keep = gui.add_button("Keep this run", icon=viser.Icon.PIN,
                              hint="Pin the current run under its label, drawn in every "
                                   "chart in its own colour (4 at most).")
        compare = tuple(
            gui.add_button(f"Compare {c.name}", icon=viser.Icon.ARROWS_SPLIT,
                           hint=f"Run {', '.join(c.labels)} ({c.path}) on this arm and "
                                f"maneuver, and keep the {len(c.labels)} runs.")
            for c in COMPARISONS)
        show_arms = gui.add_checkbox("Show kept arms", False,
                                     hint="Draw each kept run's arm too, in its colour, on the "
                                          "same playback clock.")
        kept = gui.add_dropdown("Kept run", (NO_CHOICE,), disabled=True)
        remove = gui.add_button("Remove", icon=viser.Icon.TRASH, disabled=True)
        clear = gui.add_button("Clear kept runs", icon=viser.Icon.CLEAR_ALL, disabled=True)
    return CompareControls(label, keep, compare, show_arms, kept, remove, clear)


def build_sweep_controls(gui: viser.GuiApi, tab: viser.GuiTabHandle) -> SweepControls:
    path = gui.add_dropdown("Vary", SWEEP_PATHS, initial_value=SWEEP_PATHS[0],
                            hint="The value to sweep, by its configuration path.")
    lo, hi = sweep_span(path.value)
    start = gui.add_number("From", lo, step=_number_step(hi), hint="The first value.")
    stop = gui.add_number("To", hi, step=_number_step(hi), hint="The last value.")
    count = gui.add_number("Number of runs", 7, step=1,
                           hint="Values from From to To, evenly spaced: an integer in "
                                f"[{SWEEP_COUNTS[0]}, {SWEEP_COUNTS[1]}].")
    run = gui.add_button("Run sweep", icon=viser.Icon.PLAYER_TRACK_NEXT,
                         hint="Simulate every value, one run at a time; a new sweep or "
                              "closing the tab stops it.")
    charts = add_sweep_charts(gui)
    value = gui.add_dropdown("Swept value", (NO_CHOICE,), disabled=True, visible=False)
    use = gui.add_button("Use this value", icon=viser.Icon.CHECK, disabled=True, visible=False)
    return SweepControls(tab, path, start, stop, count, run, charts, value, use)


STATUS_COLORS = {"ok": "#2b8a3e", "running": "#1c7ed6", "warning": "#e67700", "error": "#c92a2a"}


def status_html(kind: str, text: str) -> str:
    """The status line: kind is "ok", "running", "warning" (a run, of an arm that is not the
    paper's ideal one) or "error"."""
    return (f'<div class="flexarm-status flexarm-status-{kind}" style="padding: 0 0.75em; '
            f'color: {STATUS_COLORS[kind]}; font-size: 0.85em; overflow-wrap: anywhere">'
            f"{escape(text)}</div>")


def frequencies_markdown(modes1: BeamModes, modes2: BeamModes) -> str:
    """Clamped modal frequencies of both links, from `link_modes(arm)`."""
    def hz(modes: BeamModes) -> str:
        return ", ".join(f"{f:.3g}" for f in modes.omega / (2 * math.pi))

    return f"Modal frequencies: link 1 **{hz(modes1)} Hz**; link 2 **{hz(modes2)} Hz**"


def real_arm_warning(config: fc.Config) -> str | None:
    """What the status line says when a switch that makes runs incomparable with the ideal
    arm's is on (saturation, noise, sampling, backlash), so nobody compares unaware."""
    c, noise = config.controller, config.controller.sensor_noise
    on = [name for name, active in (
        ("torque limits", any(c.torque_limit)),
        ("sensor noise", any((noise.encoder_deg, noise.rate_deg_s, noise.root_moment_nm))),
        (f"sampling at {c.sample_rate:g} Hz", c.sample_rate > 0),
        ("elbow backlash", config.arm.elbow_backlash_deg > 0),
        ("damping", any(config.arm.damping_ratio))) if active]
    return None if not on else f"Real arm: {', '.join(on)} on (not the paper's ideal arm)."


def metrics_markdown(result: fc.SimResult,
                     others: dict[str, float | None] | None = None) -> str:
    """The metrics panel: a table of the run's summaries and its warnings; `others`, the tf of
    other reference kinds on the same arm and maneuver (fc.reference_times), beside tf."""
    m, gains = result.metrics, result.config.controller
    settle = describe_metric("settling_time_s", m.settling_time_s)
    peak = [f"{p:.3f} ({p / limit:.0%} of the {limit:.3g} peak)"
            for p, limit in zip(m.peak_torque_nm, result.config.maneuver.eta_ddot_max,
                                strict=True)]
    (track, against), tip, residual = (max_error(result), m.max_tip_deflection_m,
                                       m.residual_tip_deflection_m)
    rows = [
        "| | shoulder / link 1 | elbow / link 2 |",
        "|---|---|---|",
        f"| peak torque [N·m] | {peak[0]} | {peak[1]} |",
        f"| max error {against} [deg] | {track[0]:.3f} | {track[1]:.3f} |",
        f"| max tip deflection [mm] | {tip[0] * 1e3:.2f} | {tip[1] * 1e3:.2f} |",
        f"| residual tip deflection [mm] | {residual[0] * 1e3:.3f} | {residual[1] * 1e3:.3f} |",
    ]
    after_tf, last_second = residual_vibration_energy(result)
    shaping = ("" if m.shaper_hz is None else
               f" ({result.config.maneuver.shaper.upper()} shaper at {m.shaper_hz:.4g} Hz: "
               f"+{m.shaping_s:.4f} s)")
    if others:
        shaping += " (" + ", ".join(
            f"{kind}: {'cannot reach the target' if tf is None else f'{tf:.4f} s'}"
            for kind, tf in others.items()) + ")"
    header = (f"**tf = {m.tf_s:.4f} s**{shaping} · settling time {settle} · vibration energy "
              f"after tf ≤ {after_tf:.2e} J, in the last 1 s ≤ {last_second:.2e} J · max U "
              f"{m.max_liapunov:.3e} J (weighted by a2 = 1 − g13 = {1 - gains.g13:g}: compare "
              "it only at equal g13)")
    warnings = [f"⚠️ {w}" for w in m.warnings] or ["No warnings."]
    return "\n\n".join([header, "\n".join(rows), *warnings])
