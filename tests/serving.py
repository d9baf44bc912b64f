"""A real `flexarm serve` for the tests and benchmarks that need one: started on a free port,
used once it says it is serving, stopped when the `with` block ends."""

from __future__ import annotations

import contextlib
import re
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from app.ports import SERVING, free_port, stop_process, wait_for_output

FLEXARM = Path(sys.executable).with_name("flexarm")
START_S = 60.0  # imports, the worker pool and viser take seconds on a loaded machine
SERVING_PORT = re.compile(re.escape(SERVING) + r"\S*:(\d+)")  # the port it printed


@dataclass(frozen=True)
class Served:
    """A running `flexarm serve`: where it listens (on loopback), its process and its output."""

    url: str
    port: int
    process: subprocess.Popen
    log: Path  # its stdout and stderr

    @property
    def pid(self) -> int:
        return self.process.pid

    def output(self) -> str:
        """What it has printed so far."""
        return self.log.read_text(errors="replace")

    def status(self) -> dict[str, int]:
        """Threads, VmRSS and its peak VmHWM [kB] of the server process (Linux /proc)."""
        fields = dict(line.split(":", 1) for line in
                      Path(f"/proc/{self.pid}/status").read_text().splitlines())
        return {"threads": int(fields["Threads"]), "rss_kb": int(fields["VmRSS"].split()[0]),
                "peak_kb": int(fields["VmHWM"].split()[0])}

    def reset_peak(self) -> None:
        """Start VmHWM afresh from VmRSS now (Linux: 5 to /proc/<pid>/clear_refs)."""
        Path(f"/proc/{self.pid}/clear_refs").write_text("5")


@contextlib.contextmanager
def serve_flexarm(*options: str, host: str = "127.0.0.1", rerun: str = "off",
                  log: Path | None = None, own_process_group: bool = False,
                  timeout_s: float = START_S) -> Iterator[Served]:
    """`flexarm serve --host HOST --port P --rerun RERUN OPTIONS...` on a free port P, yielded
    once it has printed that it is serving: its tabs are guarded then, and a tab that connected
    before would have been disconnected (a browser reconnects, a websocket client does not).
    The port is the one it printed (viser takes the next free one if P was taken meanwhile).
    Its output goes to `log`, or to a temporary file removed at the end; `own_process_group`
    starts it in a process group of its own, as a terminal does. Stopped (SIGTERM, then
    SIGKILL) when the block ends, unless it has exited already; RuntimeError, with its output,
    if it exits or has not said it is serving within timeout_s."""
    with contextlib.ExitStack() as stack:
        if log is None:
            log = Path(stack.enter_context(tempfile.TemporaryDirectory(
                prefix="flexarm-serve-"))) / "serve.log"
        with log.open("w") as out:
            process = subprocess.Popen(
                [str(FLEXARM), "serve", "--host", host, "--port", str(free_port()),
                 "--rerun", rerun, *options],
                stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                start_new_session=own_process_group)
        stack.callback(stop_process, process)
        wait_for_output(log.read_text, SERVING, process, timeout_s, "flexarm serve")
        found = SERVING_PORT.search(log.read_text())
        if found is None:
            raise RuntimeError(f"flexarm serve printed no port:\n{log.read_text()[-2000:]}")
        port = int(found.group(1))
        reached = "127.0.0.1" if host in ("0.0.0.0", "") else host  # where this machine is
        yield Served(f"http://{reached}:{port}", port, process, log)
