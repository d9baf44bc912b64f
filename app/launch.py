"""The `flexarm` console script: app.cli.main, after starting, for a sweep or a tune on local
workers, the server those workers are forked from (flexarm_core.sweeps.worker_context). Started
here, before app.cli's imports (most of a short command's time), the server imports what a run
needs while this process loads and checks the command. Nothing but the standard library is
imported before app.cli."""

from __future__ import annotations

import multiprocessing
import sys

from .exits import EXIT_INTERRUPTED

WORKER_COMMANDS = ("sweep", "tune")
WORKER_PRELOAD = "flexarm_core.worker"  # flexarm_core.sweeps.WORKER_PRELOAD, not imported here


def uses_local_workers(args: list[str]) -> bool:
    """Whether this command line runs a sweep or a tune on local workers: not on a Dask
    cluster (--scheduler), nor only asking for its help."""
    return (args[:1] in ([command] for command in WORKER_COMMANDS)
            and not any(a in ("-h", "--help") or a.partition("=")[0] == "--scheduler"
                        for a in args))


def start_worker_server() -> None:
    """Start the local workers' server (forkserver, importing WORKER_PRELOAD) and return at
    once; where there is no forkserver the workers are spawned, later, as they are needed."""
    if "forkserver" in multiprocessing.get_all_start_methods():
        from multiprocessing import forkserver

        multiprocessing.set_forkserver_preload([WORKER_PRELOAD])
        forkserver.ensure_running()


def main() -> None:
    """Run the command of sys.argv (app.cli.main); Ctrl-C ends it quietly with status 130."""
    try:
        if uses_local_workers(sys.argv[1:]):
            start_worker_server()
        from .cli import main as run_command
    except KeyboardInterrupt:
        raise SystemExit(EXIT_INTERRUPTED) from None
    run_command()
