"""The rerun viewer: where the explorer's runs go (a web viewer it starts, the native viewer,
a running viewer, or nowhere), and the processes and checks that takes."""

from __future__ import annotations

import atexit
import os
import socket
import subprocess
import sys
from pathlib import Path
from urllib.parse import quote, urlsplit

import rerun_cli

import flexarm_core as fc

from .ports import free_port, port_is_free, reachable_address, stop_process, wait_for_port
from .recording import FLUSH_TIMEOUT_S, log_result, new_recording, release_recordings

RERUN_MODES = ("web", "spawn", "connect", "off")
DEFAULT_CONNECT_URL = "rerun+http://127.0.0.1:9876/proxy"
GRPC_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")
RERUN_BINARY = Path(rerun_cli.__file__).parent / "rerun"  # the viewer/server of rerun-sdk
SERVER_START_TIMEOUT_S = 15.0
# What the web server keeps of the recordings sent to it, for viewers that connect later; past
# this, the oldest are dropped (rerun's default is 1 GiB).
SERVER_MEMORY_LIMIT = "256MiB"
LOOPBACK = "127.0.0.1"


def start_rerun(*args: str, bind: str = LOOPBACK, port: int | None = None,
                detach: bool = False) -> tuple[subprocess.Popen, int]:
    """Start the bundled `rerun` binary with its gRPC server on `port` of `bind` (a free one
    if None); returns the process once the server listens, and the server's port."""
    port = port or free_port(reachable_address(bind))
    process = subprocess.Popen(
        [str(RERUN_BINARY), "--bind", bind, "--port", str(port), *args],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        env={**os.environ, "RERUN_APP_ONLY": "true"}, start_new_session=detach)
    try:
        wait_for_port(port, process, SERVER_START_TIMEOUT_S, "rerun", reachable_address(bind))
    except RuntimeError:
        process.kill()
        process.wait()
        raise
    return process, port


def grpc_url(host: str, port: int) -> str:
    return f"rerun+http://{host}:{port}/proxy"


def check_viewer_reachable(url: str) -> None:
    """Fail early, and clearly, when nothing listens at a viewer's gRPC URL."""
    if not url.startswith(GRPC_SCHEMES):
        raise ValueError(f"rerun URL must start with {', '.join(GRPC_SCHEMES)}, got {url!r}")
    parts = urlsplit(url)
    try:
        socket.create_connection((parts.hostname, parts.port or 443), timeout=3).close()
    except OSError as exc:
        raise RuntimeError(f"no rerun viewer is listening at {url} ({exc.strerror or exc}); "
                           "start one with `rerun`, or use --rerun web") from exc


class RerunOutput:
    """Where runs go: "web" (rerun's gRPC server and web viewer, started and stopped here, on
    `bind`: loopback unless the explorer is shared), "spawn" (the native viewer, left open for
    the user), "connect" (a running viewer at `connect_url`) or "off".

    `viewer_url` is the link to show ("web": the web viewer already connected to the server),
    and `viewer_link(host)` the same for a browser that reached the explorer at `host`. Each
    `send` is a recording of its own, so runs can be compared side by side in the viewer.
    """

    def __init__(self, mode: str, connect_url: str | None = None,
                 bind: str = LOOPBACK, port: int | None = None) -> None:
        """`port`, for "web": the web viewer's (its data, the gRPC server, on port + 1); free
        ones if None. ValueError if a port is taken."""
        if mode not in RERUN_MODES:
            raise ValueError(f"rerun mode must be one of {', '.join(RERUN_MODES)}, got {mode!r}")
        self.mode = mode
        self.viewer_url: str | None = None
        self.grpc_url: str | None = None
        self._server: subprocess.Popen | None = None
        self._ports: tuple[int, int] | None = None  # "web": (gRPC, web viewer)
        # The explorer streams to the server where this machine reaches it.
        local = reachable_address(bind)
        if mode == "web":
            web_port = port or free_port(local)
            data_port = web_port + 1 if port else None
            for taken in (p for p in (port, data_port) if p and not port_is_free(local, p)):
                raise ValueError(f"port {taken} is in use on {local} (the web viewer takes "
                                 "--rerun-port and its data the port after it)")
            self._server, grpc_port = start_rerun(
                "--serve-web", "--web-viewer-port", str(web_port),
                "--server-memory-limit", SERVER_MEMORY_LIMIT, bind=bind, port=data_port)
            atexit.register(self.close)
            try:
                wait_for_port(web_port, self._server, SERVER_START_TIMEOUT_S, "rerun", local)
            except RuntimeError:
                self.close()
                raise
            self._ports = (grpc_port, web_port)
            self.grpc_url = grpc_url(local, grpc_port)
            self.viewer_url = self.viewer_link(local)
        elif mode == "spawn":
            if sys.platform == "linux" and not (os.environ.get("DISPLAY")
                                                or os.environ.get("WAYLAND_DISPLAY")):
                raise RuntimeError("--rerun spawn needs a display (neither DISPLAY nor "
                                   "WAYLAND_DISPLAY is set); use --rerun web instead")
            _, port = start_rerun(detach=True)
            self.grpc_url = grpc_url(LOOPBACK, port)
        elif mode == "connect":
            self.grpc_url = self.viewer_url = connect_url or DEFAULT_CONNECT_URL
            check_viewer_reachable(self.grpc_url)

    def viewer_link(self, host: str) -> str | None:
        """The viewer's link for a browser that reached the explorer at `host` (a host name or
        IP address, as in its address bar): the web viewer and its data at that same host, so
        a student's browser on the classroom network reaches both."""
        if self._ports is None:
            return self.viewer_url
        port, web_port = self._ports
        return f"http://{host}:{web_port}/?url={quote(grpc_url(host, port), safe='')}"

    def send(self, result: fc.SimResult) -> None:
        """Stream one run to the viewer as a new recording named "<preset> <time>"; its
        recording stream is released once sent."""
        if self.grpc_url is None:
            return
        try:
            self._stream(result, self.grpc_url)
        finally:
            release_recordings()  # after _stream returned: nothing refers to its stream

    @staticmethod
    def _stream(result: fc.SimResult, url: str) -> None:
        rec = new_recording()
        rec.connect_grpc(url)
        log_result(result, rec)
        try:
            rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except RuntimeError as exc:
            raise RuntimeError(f"could not send the run to the rerun viewer at {url} "
                               f"within {FLUSH_TIMEOUT_S:g} s") from exc
        finally:
            rec.disconnect()

    def close(self) -> None:
        """Stop the web server started by this output (a spawned viewer stays open)."""
        if self._server is not None:
            stop_process(self._server, timeout_s=5.0)

