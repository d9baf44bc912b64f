"""Runs kept to compare with the current one: a run with its label and colour, and how much a
tab or a recording keeps."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import flexarm_core as fc

from .style import Color

MAX_KEPT = 8  # runs kept beside the current one, in a tab or a recording
MAX_KEPT_BYTES = 12_500_000  # the arrays of one kept run at most, so a tab's kept runs hold
# 100 MB at most (the paper preset's: 0.9 MB)


@dataclass(frozen=True)
class KeptRun:
    """A run kept for comparison: its label and its colour in every view."""

    label: str
    result: fc.SimResult
    color: Color


def result_bytes(result: fc.SimResult) -> int:
    """The memory a result's arrays take [bytes]."""
    return sum(value.nbytes for value in vars(result).values() if isinstance(value, np.ndarray))
