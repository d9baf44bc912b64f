"""flexarm in a Jupyter notebook: `show` displays a run, or runs compared, inline as their
report page (app/report.py: the arm in 3D, the charts, the tables, every parameter) in an
iframe; `.save(path)` writes the same page to share.

    from app.notebook import show
    show(fc.simulate(config))
    show({"tracking": tracking, "open-loop": open_loop})   # compared, labelled by the keys
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from html import escape
from pathlib import Path

import flexarm_core as fc

from .labels import clean_label, unique_label
from .report import report_html
from .runs import MAX_KEPT, KeptRun
from .style import KEPT

HEIGHT_PX = 900  # the iframe's height in the notebook


@dataclass(frozen=True)
class Report:
    """A report page, shown inline by Jupyter (`_repr_html_`) and written by `save`."""

    html: str
    height: int = HEIGHT_PX

    def __repr__(self) -> str:
        return f"<flexarm report page, {len(self.html) / 1e6:.1f} MB: save(path) writes it>"

    def _repr_html_(self) -> str:
        """The page in an iframe of its own (its scripts and styles stay inside it)."""
        return (f'<div class="flexarm-report"><iframe title="flexarm report" '
                f'srcdoc="{escape(self.html)}" style="width: 100%; height: {self.height}px; '
                'border: 1px solid #dee2e6"></iframe></div>')

    def save(self, path: str | Path) -> Path:
        """Write the page to a file (UTF-8) and return its path."""
        path = Path(path)
        path.write_text(self.html, encoding="utf-8")
        return path


def show(runs: fc.SimResult | Sequence[fc.SimResult] | Mapping[str, fc.SimResult],
         height: int = HEIGHT_PX) -> Report:
    """The report of a run, or of several compared (a sequence, labelled "run 1", "run 2", ...,
    or a mapping label -> run): the first is the report's run, the others (at most MAX_KEPT)
    are drawn beside it in their own colours."""
    if isinstance(runs, fc.SimResult):
        return Report(report_html(runs), height)
    pairs = (list(runs.items()) if isinstance(runs, Mapping) else
             [(f"run {i}", run) for i, run in enumerate(runs, start=1)])
    if not 1 <= len(pairs) <= 1 + MAX_KEPT:
        raise ValueError(f"show: one run, or up to {1 + MAX_KEPT} compared; got {len(pairs)}")
    if not all(isinstance(run, fc.SimResult) for _, run in pairs):
        raise TypeError("show: the runs must be flexarm_core.SimResult (from fc.simulate)")
    labels: list[str] = []
    for label, _ in pairs:  # one line each, at most 40 characters, none twice
        labels.append(unique_label(clean_label(str(label)) or "run", labels))
    (first, current), *others = zip(labels, (run for _, run in pairs), strict=True)
    kept = [KeptRun(label, run, color)
            for (label, run), color in zip(others, KEPT, strict=False)]
    return Report(report_html(current, first, kept), height)
