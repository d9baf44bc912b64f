"""`flexarm serve` stops cleanly on Ctrl-C or `kill`: exit status 0, no traceback (from the
server or its simulation workers) and no process left behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from processes import children, running

from app.ports import free_port

START_S = 60.0
STOP_S = 30.0


@pytest.mark.parametrize(("signum", "to_group"), [
    (signal.SIGINT, True),  # Ctrl-C in a terminal: the server and its workers get it
    (signal.SIGTERM, False),  # `kill PID`
])
def test_serve_stops_quietly_and_leaves_no_process(signum: int, to_group: bool,
                                                   tmp_path: Path) -> None:
    port = free_port()
    flexarm = Path(sys.executable).with_name("flexarm")
    log = tmp_path / "serve.log"
    with log.open("w") as out:
        process = subprocess.Popen(
            [str(flexarm), "serve", "--port", str(port), "--rerun", "off"],
            stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True)  # its own process group, as in a terminal
    try:
        deadline = time.monotonic() + START_S
        while "flexarm explorer: http://" not in log.read_text():  # listening
            assert process.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.05)
        workers = children(process.pid)
        assert workers, "the simulation workers are child processes"
        if to_group:
            os.killpg(process.pid, signum)
        else:
            process.send_signal(signum)
        assert process.wait(timeout=STOP_S) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    output = log.read_text()
    assert "Traceback" not in output and "KeyboardInterrupt" not in output, output
    assert "stopping" in output
    # Workers end with the server; multiprocessing's resource tracker a moment after it.
    deadline = time.monotonic() + STOP_S
    while left := [pid for pid in workers if running(pid)]:
        assert time.monotonic() < deadline, f"processes left behind: {left}"
        time.sleep(0.05)
