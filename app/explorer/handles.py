"""Every GUI handle of one tab in one place, gathered by the session from the parts that own
them (for the tests, and anyone looking for a control by what it is)."""

from __future__ import annotations

from dataclasses import dataclass

import viser

from .charts import Plots
from .compare import CompareControls
from .preset_panel import SettingsControls
from .sweep_tab import SweepControls
from .tune_tab import TuneControls


@dataclass
class Controls:
    """Every GUI handle of one tab, gathered from the parts that own them."""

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
    params: dict[str, viser.GuiInputHandle]  # by configuration path: the value's control
    typed: dict[str, viser.GuiTextHandle]  # by configuration path: a number's text box
    frequencies: viser.GuiMarkdownHandle
    download: viser.GuiButtonHandle  # the recording (.rrd) of the current and kept runs
    data: viser.GuiButtonHandle  # the current run's time series as CSV
    figures: viser.GuiButtonHandle  # the current run's figures as a zip of PNGs
    rerun_link: viser.GuiHtmlHandle
    units: viser.GuiDropdownHandle  # the Results panel's and the downloads' (app/units.py)
    metrics: viser.GuiMarkdownHandle
    plots: Plots
    compare: CompareControls
    comparison: viser.GuiMarkdownHandle  # the metrics of the current and kept runs
    sweep: SweepControls
    tune: TuneControls
    tabs: viser.GuiTabGroupHandle  # Maneuver, Controller, Arm, Real arm, Sweep, Tune, Lessons
