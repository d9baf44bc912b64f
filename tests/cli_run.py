"""`flexarm ARGS` run in the test's own process, with its exit status and output."""

from __future__ import annotations

import contextlib
import io
import subprocess

from app import cli


def run_flexarm(args: list[str]) -> subprocess.CompletedProcess:
    """`flexarm ARGS` through cli.main (what the console script calls)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            cli.main(args)
            status = 0
        except SystemExit as exc:
            status = exc.code if isinstance(exc.code, int) else 1
    return subprocess.CompletedProcess(args, status, out.getvalue(), err.getvalue())
