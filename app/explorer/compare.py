"""Comparing runs: the "Compare runs" folder of a tab (`KeptRunsPanel`), the runs it keeps
beside the current one, the comparisons that run every choice of one value in one click, and a
run's default label (what it changes from its preset)."""

from __future__ import annotations

import math
import re
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache, partial

import viser

import flexarm_core as fc
from flexarm_core.config import REFERENCE_KINDS

from ..labels import MAX_LABEL_CHARS, clean_label, unique_label
from ..runs import MAX_KEPT, MAX_KEPT_BYTES, KeptRun, result_bytes
from ..style import KEPT, Color
from .controls import NO_CHOICE, PARAMS
from .run_queue import Batch, RunQueue, describe_failure
from .tab_callbacks import assign

PRESET_LABEL = "{} preset"  # the label of a run that differs from its preset in nothing
PARAM_NAMES = {p.path: re.sub(r"\s*\[.*\]$", "", p.label) for p in PARAMS}  # "δ [s]" -> "δ"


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


def describe_changes(config: fc.Config, preset: fc.Config) -> str:
    """What a configuration changes from its preset, as a short label: "δ = 0.2, open-loop"
    (the controller by its kind alone), "paper preset" if nothing, cut to MAX_LABEL_CHARS."""
    parts = []
    for path, value, original, meta in fc.iter_changed_fields(config, preset):
        if "doc" not in meta:
            continue
        pairs = (list(enumerate(value)) if isinstance(value, tuple) else [(None, value)])
        for index, item in pairs:
            if index is not None and item == original[index]:
                continue
            key = path if index is None else f"{path}[{index}]"
            if key == "controller.kind":
                parts.append(str(item))
            else:
                name = PARAM_NAMES.get(key, key.rsplit(".", 1)[-1])
                parts.append(f"{name} = {item:g}" if isinstance(item, float) else
                             f"{name} = {item}")
    label = ", ".join(parts) or PRESET_LABEL.format(preset.name)
    return label if len(label) <= MAX_LABEL_CHARS else label[:MAX_LABEL_CHARS - 1] + "…"


@cache
def _preset(name: str) -> fc.Config | None:
    return fc.load_preset(name) if name in fc.preset_names() else None


def default_label(config: fc.Config) -> str:
    """A run's label until the user types one: what it changes from the preset it is named
    after (its name alone if that is not a preset)."""
    preset = _preset(config.name)
    return config.name if preset is None else describe_changes(config, preset)


def comparison_labels(config: fc.Config, comparison: Comparison) -> list[str]:
    """The labels of a comparison's runs of `config`, each with what else the runs change
    from their preset: "δ = 0.3, tracking" (just "tracking" on the preset itself)."""
    preset = _preset(config.name)
    if preset is None:
        context = config.name
    else:
        same = fc.replace_path(config, comparison.path, fc.get_path(preset, comparison.path))
        context = describe_changes(same, preset)
        context = "" if context == PRESET_LABEL.format(preset.name) else context
    labels = [label if not context else f"{context}, {label}"
              for label in comparison.labels.values()]
    return [label if len(label) <= MAX_LABEL_CHARS else label[:MAX_LABEL_CHARS - 1] + "…"
            for label in labels]


def plain_number(value: float) -> str:
    """A swept value as a dropdown shows it (and reads it back): "0.025", "-0.25"."""
    return f"{value:.12g}" if math.isfinite(value) else str(value)


def free_color(kept: Sequence[KeptRun]) -> Color:
    """The first kept-run colour no kept run has (a run keeps its colour until removed)."""
    used = {k.color for k in kept}
    return next(c for c in KEPT if c not in used)


def too_long_to_keep(result: fc.SimResult) -> str:
    return f"too long to keep ({result_bytes(result) / 1e6:.0f} MB of samples)"


@dataclass
class CompareControls:
    """Keeping runs to compare (the "Compare runs" folder)."""

    label: viser.GuiTextHandle  # the current run's label, which a kept run keeps
    keep: viser.GuiButtonHandle
    compare: tuple[viser.GuiButtonHandle, ...]  # one per COMPARISONS
    show_arms: viser.GuiCheckboxHandle
    show_references: viser.GuiCheckboxHandle
    kept: viser.GuiDropdownHandle  # the kept runs by label
    remove: viser.GuiButtonHandle
    clear: viser.GuiButtonHandle


def add_compare_controls(gui: viser.GuiApi) -> CompareControls:
    with gui.add_folder("Compare runs"):
        label = gui.add_text("Run label", "", hint="What the current run is called when kept "
                             f"and downloaded (at most {MAX_LABEL_CHARS} characters).")
        keep = gui.add_button("Keep this run", icon=viser.Icon.PIN,
                              hint="Pin the current run under its label, drawn in every "
                                   f"chart in its own colour ({MAX_KEPT} at most).")
        compare = tuple(
            gui.add_button(f"Compare {c.name}", icon=viser.Icon.ARROWS_SPLIT,
                           hint=f"Run {', '.join(c.labels)} ({c.path}) on this arm and "
                                f"maneuver, and keep the {len(c.labels)} runs.")
            for c in COMPARISONS)
        show_arms = gui.add_checkbox("Show kept arms", False,
                                     hint="Draw each kept run's arm too, in its colour, on the "
                                          "same playback clock.")
        show_references = gui.add_checkbox(
            "Show kept references", False,
            hint="Draw each kept run's reference too (joint angles, torques, root moment), "
                 "dashed in a paler shade of its colour.")
        kept = gui.add_dropdown("Kept run", (NO_CHOICE,), disabled=True)
        remove = gui.add_button("Remove", icon=viser.Icon.TRASH, disabled=True)
        clear = gui.add_button("Clear kept runs", icon=viser.Icon.CLEAR_ALL, disabled=True)
    return CompareControls(label, keep, compare, show_arms, show_references, kept, remove,
                           clear)


class KeptRunsPanel:
    """The "Compare runs" folder of one tab and the runs it keeps (at most MAX_KEPT), drawn
    beside the current run in every view.

    It reaches the tab through `runs` (a comparison's runs are a group of the tab's RunQueue,
    made by `simulate`), `current()` (the configuration in the controls and the run on
    screen), `redraw()` (the kept runs changed) and `tell(kind, text)` (the status line, see
    Session.tell)."""

    def __init__(self, gui: viser.GuiApi, runs: RunQueue,
                 simulate: Callable[[fc.Config], fc.SimResult],
                 current: Callable[[], tuple[fc.Config, fc.SimResult | None]],
                 redraw: Callable[[], None], tell: Callable[[str | None, str], None]) -> None:
        self.runs, self.simulate, self.current = runs, simulate, current
        self.redraw, self.tell = redraw, tell
        self.kept: tuple[KeptRun, ...] = ()  # oldest first
        self.lock = threading.Lock()
        self.controls = c = add_compare_controls(gui)
        c.keep.on_click(lambda _: self.keep())
        for button, comparison in zip(c.compare, COMPARISONS, strict=True):
            button.on_click(lambda _, comparison=comparison: self.compare(comparison))
        c.remove.on_click(lambda _: self.remove(c.kept.value))
        c.clear.on_click(lambda _: self.clear())

    def label(self) -> str:
        """The current run's label: as typed (cleaned), or what it changes from its preset."""
        typed = clean_label(self.controls.label.value)
        if typed:
            return typed
        _, result = self.current()
        return default_label(result.config) if result is not None else ""

    def new_run(self, result: fc.SimResult) -> None:
        """A new run on screen: its default label in the label box."""
        assign(self.controls.label, default_label(result.config))

    def show(self) -> None:
        """The kept runs' controls as the kept runs are (within the tab's update)."""
        c = self.controls
        labels = tuple(k.label for k in self.kept) or (NO_CHOICE,)
        if c.kept.options != labels:
            c.kept.options = labels
        for handle in (c.kept, c.remove, c.clear):
            handle.disabled = not self.kept

    def keep(self) -> None:
        """Keep the current run under its label (made unique), if fewer than MAX_KEPT are."""
        _, result = self.current()
        if result is not None:
            self.add(self.label(), result)

    def add(self, label: str, result: fc.SimResult) -> None:
        """Keep a run under this label (made unique), if fewer than MAX_KEPT are: the current
        run, or one the instructor shows the class (class_tab.py)."""
        if result_bytes(result) > MAX_KEPT_BYTES:
            self.tell("error", f"This run is too long to keep ({result_bytes(result) / 1e6:.0f} "
                               f"MB of samples; a kept run may take {MAX_KEPT_BYTES / 1e6:.0f} "
                               "MB): shorten simulation.settle or use fewer modes.")
            return
        with self.lock:
            same = [k.label for k in self.kept if k.result is result]
            full = len(self.kept) >= MAX_KEPT
            if not same and not full:
                label = unique_label(label, [k.label for k in self.kept])
                self.kept += (KeptRun(label, result, free_color(self.kept)),)
        if same:
            self.tell("error", f"This run is kept already, as “{same[0]}”.")
        elif full:
            self.tell("error", f"Already {MAX_KEPT} kept runs, as many as a tab keeps: remove "
                               "one (Compare runs) to keep this one.")
        else:
            self.redraw()
            self.tell("ok", f"Kept “{label}” ({len(self.kept)} of {MAX_KEPT}).")

    def remove(self, label: str) -> None:
        with self.lock:
            before = len(self.kept)
            self.kept = tuple(k for k in self.kept if k.label != label)
            removed = len(self.kept) < before
        if removed:
            self.redraw()
            self.tell("ok", f"Removed “{label}”.")

    def clear(self) -> None:
        with self.lock:
            count, self.kept = len(self.kept), ()
        self.redraw()
        self.tell("ok", f"Cleared {count} kept run{'s' if count != 1 else ''}.")

    def compare(self, comparison: Comparison) -> None:
        """Run every choice of the comparison's value on the current arm and maneuver, as a
        group, and keep the runs under their labels once all have run (`_compared`)."""
        config, _ = self.current()
        configs = [fc.replace_path(config, comparison.path, choice)
                   for choice in comparison.labels]
        outcomes: dict[int, fc.SimResult | Exception] = {}
        self.tell(None, "")  # what a button did before is old news
        labels = comparison_labels(config, comparison)
        self.runs.add("compare", Batch(configs, self.simulate,
                                       partial(self._compared, comparison, labels, outcomes)))

    def _compared(self, comparison: Comparison, labels: list[str],
                  outcomes: dict[int, fc.SimResult | Exception],
                  batch: Batch[fc.Config, fc.SimResult], index: int,
                  outcome: fc.SimResult | Exception) -> None:
        outcomes[index] = outcome
        if not batch.done or not self.runs.retire("compare", batch):
            return  # more to come, or asked for again since, or the tab has gone
        runs = [(label, outcomes[i]) for i, label in enumerate(labels)]
        ran = [(label, r) for label, r in runs
               if isinstance(r, fc.SimResult) and result_bytes(r) <= MAX_KEPT_BYTES]
        kept_labels = [label for label, _ in ran]
        with self.lock:
            stay = [k for k in self.kept if k.label not in kept_labels]
            replaced = [k for k in self.kept if k.label in kept_labels]
            if len(stay) + len(ran) > MAX_KEPT:
                cut = len(stay) + len(ran) - MAX_KEPT
                replaced, stay = replaced + stay[:cut], stay[cut:]
            for label, result in ran:
                stay.append(KeptRun(label, result, free_color(stay)))
            self.kept = tuple(stay)
        self.redraw()
        failed = [f"{label}: " + (describe_failure(r) if isinstance(r, Exception)
                                  else too_long_to_keep(r))
                  for label, r in runs if label not in kept_labels]
        text = f"Compared {comparison.name}: kept {', '.join(kept_labels) or 'none'}"
        if replaced:
            text += (f", replacing {', '.join(f'“{k.label}”' for k in replaced)} to keep at "
                     f"most {MAX_KEPT}")
        self.tell("error" if failed else "ok", ". ".join([text, *failed]) + ".")
