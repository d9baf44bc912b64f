"""A run's tables as Markdown, as a recording's configuration document and the report page
show them: every parameter with its value, unit and meaning, and every metric."""

from __future__ import annotations

from collections.abc import Sequence

import flexarm_core as fc
from flexarm_core.result import metric_rows


def parameter_rows(config: fc.Config) -> list[str]:
    """Markdown table rows `| path | value | unit | meaning |` of every parameter field."""
    rows = []
    for path, value, meta in fc.iter_fields(config):
        if "doc" in meta:
            shown = ", ".join(map(str, value)) if isinstance(value, tuple) else str(value)
            doc = meta["doc"].replace("|", "\\|")
            rows.append(f"| `{path}` | {shown} | {meta.get('unit', '')} | {doc} |")
    return rows


def parameter_table(config: fc.Config) -> list[str]:
    """The Markdown table of every parameter: header, then `parameter_rows`."""
    return ["| parameter | value | unit | meaning |", "|---|---|---|---|",
            *parameter_rows(config)]


def metric_table(columns: Sequence[tuple[str, fc.Metrics]]) -> list[str]:
    """The Markdown table of every metric but the warnings (metric_rows), a column for each
    (heading, metrics) given; the headings are Markdown as given."""
    rows = [metric_rows(metrics) for _, metrics in columns]
    lines = ["| metric | " + " | ".join(heading for heading, _ in columns) + " |",
             "|---" * (len(columns) + 1) + "|"]
    for i, (label, _) in enumerate(rows[0]):
        lines.append(f"| {label} | " + " | ".join(row[i][1] for row in rows) + " |")
    return lines
