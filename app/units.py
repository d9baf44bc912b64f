"""The units flexarm shows its numbers in: SI, or the paper's (degrees and ounce-inches, the
units it quotes its gains and torques in). One choice applies to the explorer's Results panel,
its charts, the data (.csv: a units row under the column names), the figures and the report;
`flexarm simulate --csv` and `flexarm figures` take it as `--units`.

A quantity is named by its SI unit, as flexarm_core.result.SERIES_INFO names it ("rad", "N m");
`Units.of` gives the unit it is shown in and the value shown per SI value. On screen angles are
in degrees and tip deflections in millimetres in either (`on_screen`): a person reads 45°, not
0.785 rad; files in SI keep radians and metres.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

OZ_IN = 7.0615518e-3  # [N·m] one ounce-inch (docs/model.md)
DEG_PER_RAD = 180 / math.pi
MM_PER_M = 1e3


@dataclass(frozen=True)
class Units:
    """A way of showing quantities: for each SI unit it changes, the unit shown and the value
    shown per SI value (one it does not list is shown in SI)."""

    name: str  # "si" or "paper", as --units names it
    label: str  # as the explorer's Units menu offers it
    shown: Mapping[str, tuple[str, float]]

    def of(self, si_unit: str) -> tuple[str, float]:
        """(unit shown, shown value per SI value) of a quantity in `si_unit`."""
        return self.shown.get(si_unit, (si_unit, 1.0))


SI = Units("si", "SI (N·m)", {"N m": ("N·m", 1.0), "N m/rad": ("N·m/rad", 1.0),
                              "N m/(rad/s)": ("N·m·s/rad", 1.0)})
PAPER = Units("paper", "The paper's (oz-in)", {
    "rad": ("deg", DEG_PER_RAD), "rad/s": ("deg/s", DEG_PER_RAD), "N m": ("oz-in", 1 / OZ_IN),
    "N m/rad": ("oz-in/rad", 1 / OZ_IN), "N m/(rad/s)": ("oz-in/(rad/s)", 1 / OZ_IN)})
UNITS = {units.name: units for units in (SI, PAPER)}
SCREEN = {"rad": ("deg", DEG_PER_RAD), "rad/s": ("deg/s", DEG_PER_RAD), "m": ("mm", MM_PER_M)}


def on_screen(units: Units, si_unit: str) -> tuple[str, float]:
    """(unit shown, shown value per SI value) of a quantity in the explorer and the report:
    angles in degrees, lengths in millimetres, the rest in `units`."""
    return SCREEN.get(si_unit) or units.of(si_unit)
