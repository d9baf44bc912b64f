"""What a run is called: its label, typed by the user (so untrusted: cleaned when taken and
escaped wherever it is shown), and the same made safe for a file name."""

from __future__ import annotations

import re
import unicodedata
from collections.abc import Sequence
from html import escape

from flexarm_core.config import one_line

MAX_LABEL_CHARS = 40
GREEK = {"δ": "delta", "θ": "theta", "η": "eta", "ρ": "rho", "ω": "omega"}
MARKDOWN_SPECIAL = re.compile(r"([\\`*_{}\[\]()#+\-.!|~$])")


def clean_label(text: str) -> str:
    """A label as typed, on one line and at most MAX_LABEL_CHARS (`one_line`)."""
    return one_line(text, MAX_LABEL_CHARS)


def unique_label(label: str, taken: Sequence[str]) -> str:
    """The label, or with " 2", " 3", ... appended if a kept run has it already."""
    candidate, n = label, 1
    while candidate in taken:
        n += 1
        suffix = f" {n}"
        candidate = label[:MAX_LABEL_CHARS - len(suffix)] + suffix
    return candidate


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
    an unnamed run, nor for one labelled with the preset's own name), then the suffix."""
    name = file_safe(preset) or "run"
    slug = file_safe(label) if label else ""
    return f"flexarm-{name}{'-' + slug if slug and slug != name else ''}{suffix}"
