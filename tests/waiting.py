"""Waiting on a condition with a deadline: how the tests and benchmarks wait for anything
another thread or process does (never a fixed sleep; the deadline is only a safety net)."""

from __future__ import annotations

import time
from collections.abc import Callable

WAIT_S = 30.0
POLL_S = 0.01


def wait_until(condition: Callable[[], object], what: str, timeout_s: float = WAIT_S) -> None:
    """Until `condition()` is true, checked every POLL_S; AssertionError naming `what` if
    timeout_s pass first."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(POLL_S)
