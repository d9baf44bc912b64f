"""Exit statuses of the `flexarm` command and the one way to leave with an error (standard
library only at import: app.launch reads them before the physics is imported)."""

from __future__ import annotations

import sys
from typing import NoReturn

EXIT_INVALID = 2  # invalid input: the message names the field and its allowed range
EXIT_UNREACHABLE = 3  # the reference maneuver cannot reach the target
EXIT_FAILED = 4  # the simulation failed
EXIT_INTERRUPTED = 130  # Ctrl-C (128 + SIGINT, as a shell reports it); nothing is printed

MAX_MESSAGE_CHARS = 1000  # a message quoting a huge input value is cut here


def fail(status: int, message: str) -> NoReturn:
    """Print `flexarm: error: message` on stderr as one line (`one_line`, at most
    MAX_MESSAGE_CHARS: a file name may hold a newline) and exit with `status`."""
    from flexarm_core.config import one_line

    print(f"flexarm: error: {one_line(message, MAX_MESSAGE_CHARS)}", file=sys.stderr)
    raise SystemExit(status)
