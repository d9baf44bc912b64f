"""A benchmark module run on its own (`.venv/bin/python bench/bench_sweeps.py [--quick]`):
its rows as bench.py gets them, one JSON object a line, each with the median of its samples."""

from __future__ import annotations

import argparse
import json
import statistics
from collections.abc import Callable
from typing import Any


def run_alone(doc: str | None, run: Callable[[bool], list[dict[str, Any]]]) -> None:
    parser = argparse.ArgumentParser(description=(doc or "").splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    for row in run(parser.parse_args().quick):
        samples = row.pop("samples")
        row["median"] = statistics.median(samples) if samples else None
        print(json.dumps(row, ensure_ascii=False), flush=True)
