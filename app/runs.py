"""Runs compared with each other: what a run is called (its label, typed by the user, so
untrusted: cleaned when taken and escaped wherever it is shown; made safe for a file name or an
entity path), a run kept for comparison with its label and colour, and two measures that
compare runs honestly where the metrics mislead (`max_error`, `residual_vibration_energy`)."""

from __future__ import annotations

import re
import unicodedata
from dataclasses import dataclass
from html import escape

import numpy as np

import flexarm_core as fc
from flexarm_core.controller import control_law
from flexarm_core.model import kinetic_energy, potential_energy

from .style import Color

MAX_LABEL_CHARS = 40
MAX_KEPT = 4  # runs kept beside the current one, in a tab or a recording
MAX_KEPT_BYTES = 25_000_000  # the arrays of one kept run at most (the paper preset's: 0.9 MB)
GREEK = {"δ": "delta", "θ": "theta", "η": "eta", "ρ": "rho", "ω": "omega"}
MARKDOWN_SPECIAL = re.compile(r"([\\`*_{}\[\]()#+\-.!|~$])")


@dataclass(frozen=True)
class KeptRun:
    """A run kept for comparison: its label and its colour in every view."""

    label: str
    result: fc.SimResult
    color: Color


def result_bytes(result: fc.SimResult) -> int:
    """The memory a result's arrays take [bytes]."""
    return sum(value.nbytes for value in vars(result).values() if isinstance(value, np.ndarray))


def one_line_text(text: str) -> str:
    """Text on one line (runs of whitespace, line breaks too, become one space), printable
    characters only: as a label or a preset file's name or description holds it."""
    return "".join(ch for ch in " ".join(text.split()) if ch.isprintable())


def clean_label(text: str) -> str:
    """A label as typed, on one line (`one_line_text`), cut to MAX_LABEL_CHARS."""
    return one_line_text(text)[:MAX_LABEL_CHARS].strip()


def file_safe(label: str) -> str:
    """A label as a file name part: lowercase, [a-z0-9.-] only, "δ = 0.2, open-loop" ->
    "delta0.2-open-loop" (Greek letters spelled out, a name joined to its value, "g11 = 3" ->
    "g11-3", other marks dropped)."""
    text = "".join(GREEK.get(ch, ch) for ch in label.lower())
    text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode()
    text = re.sub(r"(?<=[a-z])\s*=\s*", "", text)  # "delta = 0.2" -> "delta0.2"
    text = re.sub(r"[^a-z0-9.]+", "-", text)
    return re.sub(r"-{2,}", "-", text).strip("-.")


def markdown_text(text: str) -> str:
    """Text shown as itself in markdown that may render HTML (viser's does): HTML escaped,
    markdown's punctuation backslash-escaped."""
    return escape(MARKDOWN_SPECIAL.sub(r"\\\1", text), quote=False)


def download_name(preset: str, label: str | None, suffix: str = ".rrd") -> str:
    """"flexarm-paper-delta0.2-open-loop.rrd": the preset, then the label file-safe (none for
    an unnamed run), then the suffix."""
    slug = file_safe(label) if label else ""
    return f"flexarm-{file_safe(preset) or 'run'}{'-' + slug if slug else ''}{suffix}"


def max_error(result: fc.SimResult) -> tuple[list[float], str]:
    """The largest joint angle errors [deg] and what they are measured against: the reference
    followed, or for a controller that holds the target, that target once tf has passed."""
    if not control_law(result.config.controller).holds_target:
        return result.metrics.max_tracking_error_deg, "vs the reference"
    after = result.t >= min(result.tf, result.t[-1])
    target = np.radians(result.config.maneuver.target_deg)
    error = np.degrees(np.max(np.abs(result.theta[after] - target), axis=0))
    return error.tolist(), "vs the held target, t ≥ tf"


def vibration_energy(result: fc.SimResult) -> np.ndarray:
    """The links' vibration energy over time (T,) [J]: the modes' strain energy ½ qᵀ K q plus
    their kinetic energy ½ q̇ᵀ M(q) q̇ with the joint rates held at zero. Unlike U it weighs
    nothing by the gains, so it compares any two runs."""
    modal_rates = result.q_dot.copy()
    modal_rates[:, :2] = 0.0
    return (kinetic_energy(result.model, result.q, modal_rates)
            + potential_energy(result.model, result.q))


def residual_vibration_energy(result: fc.SimResult) -> tuple[float, float]:
    """The largest vibration energy [J] after the maneuver (t >= tf), and in the last second
    (the window of the residual tip deflections): what the maneuver leaves, and what is left
    of it at the end."""
    energy = vibration_energy(result)
    after = result.t >= min(result.tf, result.t[-1])
    last_second = result.t >= result.t[-1] - 1.0
    return float(np.max(energy[after])), float(np.max(energy[last_second]))
