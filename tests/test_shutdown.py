"""`flexarm serve` stops cleanly on Ctrl-C or `kill`: exit status 0, no traceback (from the
server or its simulation workers) and no process left behind."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from processes import children, running
from serving import serve_flexarm
from waiting import wait_until

STOP_S = 30.0


@pytest.mark.parametrize(("signum", "to_group"), [
    (signal.SIGINT, True),  # Ctrl-C in a terminal: the server and its workers get it
    (signal.SIGTERM, False),  # `kill PID`
])
def test_serve_stops_quietly_and_leaves_no_process(signum: int, to_group: bool,
                                                   tmp_path: Path) -> None:
    # In its own process group, as in a terminal.
    with serve_flexarm(log=tmp_path / "serve.log", own_process_group=True) as served:
        workers = children(served.pid)
        assert workers, "the simulation workers are child processes"
        if to_group:
            os.killpg(served.pid, signum)
        else:
            served.process.send_signal(signum)
        assert served.process.wait(timeout=STOP_S) == 0
    output = served.output()
    assert "Traceback" not in output and "KeyboardInterrupt" not in output, output
    assert "stopping" in output
    # Workers end with the server; multiprocessing's resource tracker a moment after it.
    wait_until(lambda: not any(running(pid) for pid in workers), "the workers to end", STOP_S)
