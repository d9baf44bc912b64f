"""The explorer's controls: one handle per configuration value, gathered in `Controls`.

A control is named by the path of its configuration field, e.g. "maneuver.delta" or
"maneuver.target_deg[1]" (flexarm_core.config's paths, the names ConfigError uses). Allowed
ranges come from the field metadata; a slider's span is only the convenient dragging range and
always lies inside the allowed range. Values are checked by `replace_path`, whose ConfigError
names the field and its range.
"""

from __future__ import annotations

import reprlib
from dataclasses import dataclass
from typing import Any

import viser
from viser._gui_handles import GuiProgressBarHandle  # (viser does not export it)

import flexarm_core as fc
from flexarm_core.config import allowed_text, field_metadata

from ..labels import MAX_LABEL_CHARS
from .inbound import is_finite_number
from .tab_callbacks import assign
from .typed_numbers import shown_number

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
MAX_EXACT_INTEGER = 2**53  # an integer control takes whole numbers up to this (a double's)

def sweep_span(path: str) -> tuple[float, float]:
    """The range a sweep of this path starts with: its slider's span."""
    span = next(p.span for p in PARAMS if p.path == path)
    assert span is not None, path
    return span


def add_param_input(gui: viser.GuiApi, param: Param, value: Any) -> ParamInput:
    """A dropdown for a choice; for a number, a text box it is typed into (read on the
    server: typed_numbers.py) above a slider over the span (an integer slider for a mode
    count) or, with no span, above nothing the tab shows (a hidden number control that holds
    the value, as a slider does)."""
    meta = field_metadata(param.path)
    hint = f"{meta['doc']}. Allowed: {allowed_text(meta)}."
    if "choices" in meta:
        return ParamInput(gui.add_dropdown(param.label, meta["choices"], initial_value=value,
                                           hint=hint))
    typed = gui.add_text(param.label, shown_number(value), hint=hint)
    if "int_range" in meta:
        lo, hi = meta["int_range"]
        return ParamInput(gui.add_slider("", lo, hi, 1, int(value), hint=hint), typed)
    if "int" in meta:  # a whole number of anything
        return ParamInput(gui.add_number(param.label, int(value), step=1, visible=False),
                          typed)
    if param.span is None:
        return ParamInput(gui.add_number(param.label, float(value), visible=False), typed)
    lo, hi = min(param.span[0], value), max(param.span[1], value)
    marks = None if param.mark is None else ((lo, f"{lo:g}"), (param.mark, "paper"),
                                              (hi, f"{hi:g}"))
    return ParamInput(gui.add_slider("", lo, hi, param.step, float(value), marks=marks,
                                     hint=hint), typed)


@dataclass(frozen=True)
class ParamInput:
    """The controls of one configuration value: the one holding its value (a dropdown, a
    slider or a hidden number control) and, for a number, the text box it is typed into."""

    value: viser.GuiInputHandle
    typed: viser.GuiTextHandle | None = None


def hide_slider_boxes(gui: viser.GuiApi, sliders: list[viser.GuiSliderHandle]) -> None:
    """Hide the number box viser draws beside each of these sliders: that box rewrites what is
    typed ("1e9" becomes 19) before the server sees it, so numbers are typed into the text box
    above the slider instead. (viser gives a slider's root element the handle's id.)"""
    if sliders:
        ids = [f'[id="{slider._impl.uuid}"]' for slider in sliders]
        boxes = ", ".join(f"{id_} + .mantine-NumberInput-root" for id_ in ids)
        # (and room below each slider for its marks' labels, above the next value's box)
        gui.add_html(f"<style>{boxes} {{ display: none; }} "
                     f"{', '.join(ids)} {{ margin-bottom: 0.7em; }}</style>")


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
    assign(handle, value)


def accepts(handle: viser.GuiInputHandle, value: Any, within_span: bool = True) -> bool:
    """Whether a control can take a value a tab sent: a button a click (true), a checkbox true
    or false, a dropdown one of its options, a number box or a slider a finite number (a whole
    number up to MAX_EXACT_INTEGER for an integer control, which viser sends back as a 64-bit
    integer; within the slider's span if `within_span`), a text box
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
    if not is_finite_number(value) or (isinstance(handle.value, int) and not (
            abs(value) <= MAX_EXACT_INTEGER and value == int(value))):
        return False
    if within_span and isinstance(handle, viser.GuiSliderHandle):
        return handle.min <= value <= handle.max
    return True


def refusal(handle: viser.GuiInputHandle, value: Any, within_span: bool = True,
            label: str | None = None) -> str:
    """Why `accepts` refused a value: the control's label (or `label`, for a slider shown
    below the box that names it), what it takes and what came, e.g. "Speed [×]: must be a
    number in [0.1, 2], got nan"."""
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
    return f"{label or handle.label}: must be {takes}, got {reprlib.repr(value)}"


@dataclass
class ParamTabs:
    """The tabs of the configuration's values: Maneuver, Controller, Arm, Real arm (in the tab
    group after "Start here", the lessons, and before the Sweep tab)."""

    tabs: viser.GuiTabGroupHandle
    params: dict[str, viser.GuiInputHandle]  # by configuration path: the value's control
    typed: dict[str, viser.GuiTextHandle]  # by configuration path: a number's text box
    frequencies: viser.GuiMarkdownHandle  # the arm's modal frequencies, in the Arm tab


def add_param_tabs(gui: viser.GuiApi, tabs: viser.GuiTabGroupHandle,
                   config: fc.Config) -> ParamTabs:
    """The controls of each value of PARAMS, each showing its value in `config`, in its tab
    of `tabs`."""
    params: dict[str, viser.GuiInputHandle] = {}
    typed: dict[str, viser.GuiTextHandle] = {}
    sliders: list[viser.GuiSliderHandle] = []  # of the tab being built

    def add(group: tuple[Param, ...]) -> None:
        for param in group:
            made = add_param_input(gui, param, fc.get_path(config, param.path))
            params[param.path] = made.value
            if made.typed is not None:
                typed[param.path] = made.typed
            if isinstance(made.value, viser.GuiSliderHandle):
                sliders.append(made.value)

    def end_tab() -> None:
        hide_slider_boxes(gui, sliders)
        sliders.clear()

    with tabs.add_tab("Maneuver"):
        add(MANEUVER)
        with gui.add_folder("Advanced", expand_by_default=False):
            add(MANEUVER_ADVANCED)
        end_tab()
    with tabs.add_tab("Controller"):
        add(CONTROLLER)
        end_tab()
    with tabs.add_tab("Arm"):
        add(ARM)
        frequencies = gui.add_markdown("")
        with gui.add_folder("Advanced", expand_by_default=False):
            add(ARM_ADVANCED)
        end_tab()
    with tabs.add_tab("Real arm"):
        gui.add_markdown("The paper's arm is ideal. Each switch makes it more like a lab arm; "
                         "all are off (0) by default:\n\n" + "\n".join(
                             f"- **{param.label}**: {what}" for param, what in REAL_ARM))
        add(tuple(param for param, _ in REAL_ARM))
        end_tab()
    return ParamTabs(tabs, params, typed, frequencies)
