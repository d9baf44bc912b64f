"""Comparing runs: a run's default label (what differs from its preset), the runs a tab keeps,
and the table of their metrics side by side, with the measures that compare honestly.

Two metrics mislead across runs, so the table says what they are:

- "max tracking error" is measured against the reference the controller follows; the
  nontracking controller (Eq. 9) follows no maneuver but holds the target from t = 0, so its
  error is measured against that target once the maneuver time tf has passed;
- U weighs the arm's energy by a2 = 1 - g13, so max U compares runs with the same g13 only. The
  vibration energy (the modes' strain and kinetic energy) after tf compares any two.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from functools import cache

import flexarm_core as fc
from flexarm_core.result import describe_metric

from ..runs import (
    MAX_LABEL_CHARS,
    KeptRun,
    markdown_text,
    max_error,
    residual_vibration_energy,
)
from ..style import KEPT, Color
from .controls import PARAMS

PRESET_LABEL = "{} preset"  # the label of a run that differs from its preset in nothing
PARAM_NAMES = {p.path: re.sub(r"\s*\[.*\]$", "", p.label) for p in PARAMS}  # "δ [s]" -> "δ"


def describe_changes(config: fc.Config, preset: fc.Config) -> str:
    """What a configuration changes from its preset, as a short label: "δ = 0.2, open-loop"
    (the controller by its kind alone), "paper preset" if nothing, cut to MAX_LABEL_CHARS."""
    parts = []
    for (path, value, meta), (_, original, _) in zip(fc.iter_fields(config),
                                                     fc.iter_fields(preset), strict=True):
        if "doc" not in meta or value == original:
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


def plain_number(value: float) -> str:
    """A swept value as a dropdown shows it (and reads it back): "0.025", "-0.25"."""
    return f"{value:.12g}" if math.isfinite(value) else str(value)


def unique_label(label: str, taken: Sequence[str]) -> str:
    """The label, or with " 2", " 3", ... appended if a kept run has it already."""
    candidate, n = label, 1
    while candidate in taken:
        n += 1
        suffix = f" {n}"
        candidate = label[:MAX_LABEL_CHARS - len(suffix)] + suffix
    return candidate


def free_color(kept: Sequence[KeptRun]) -> Color:
    """The first kept-run colour no kept run has (a run keeps its colour until removed)."""
    used = {k.color for k in kept}
    return next(c for c in KEPT if c not in used)


def _pair(values: Sequence[float], scale: float, fmt: str) -> str:
    return " / ".join(format(v * scale, fmt) for v in values)


def _column(result: fc.SimResult) -> list[str]:
    """One run's cells, in the order of ROWS."""
    m, cfg = result.metrics, result.config
    error, against = max_error(result)
    return [
        cfg.controller.kind,
        f"{m.tf_s:.4f}",
        describe_metric("settling_time_s", m.settling_time_s).removesuffix(" s"),
        _pair(m.peak_torque_nm, 1.0, ".3f"),
        _pair(m.max_tip_deflection_m, 1e3, ".2f"),
        _pair(m.residual_tip_deflection_m, 1e3, ".3f"),
        f"{_pair(error, 1.0, '.3f')} {against}",
        _pair(residual_vibration_energy(result), 1.0, ".2e"),
        f"{m.max_liapunov:.3e} (g13 = {cfg.controller.g13:g})",
    ]


ROWS = ("controller", "tf [s]", "settling time [s]", "peak torque u1 / u2 [N·m]",
        "max tip deflection 1 / 2 [mm]", "residual tip deflection 1 / 2 [mm] (last 1 s)",
        "max error θ1 / θ2 [deg]", "vibration energy [J]: max after tf / in the last 1 s",
        "max U [J] (weights depend on g13)")
CAPTION = (
    "*Max error* is measured against the reference the controller follows; nontracking "
    "follows none and holds the target from t = 0, so its error is measured against the "
    "target after tf. *Max U* weighs the arm's energy by a2 = 1 − g13 (and means nothing "
    "open-loop): compare it only between runs with the same g13. *Vibration energy* compares "
    "any runs: the strain + kinetic energy of the links' modes, ½ qᵀ K q + ½ q̇ᵀ M q̇ of the "
    "modal coordinates (joint rates held at zero), at its largest after tf (what the maneuver "
    "leaves) and in the last second (what is left of it).")


def comparison_markdown(label: str, result: fc.SimResult, kept: Sequence[KeptRun]) -> str:
    """The metrics of the current run and the kept runs side by side, one column each; empty
    with nothing kept."""
    if not kept:
        return ""
    names = [f"current: {markdown_text(label)}", *(markdown_text(k.label) for k in kept)]
    columns = [_column(result), *(_column(k.result) for k in kept)]
    lines = ["**Compared runs**", "", "| | " + " | ".join(names) + " |",
             "|---" * (len(names) + 1) + "|"]
    for i, row in enumerate(ROWS):
        lines.append(f"| {row} | " + " | ".join(column[i] for column in columns) + " |")
    return "\n".join([*lines, "", CAPTION])

