"""Loopback ports and processes for the servers the app starts (rerun) and the tests and
benchmark start (`flexarm serve`), and the checks of where `flexarm serve` may listen."""

from __future__ import annotations

import ipaddress
import re
import socket
import subprocess
import time
from collections.abc import Callable

MAX_PORT = 65535
PROBE_ADDRESS = "192.0.2.1"  # TEST-NET-1 (RFC 5737): never reached, only routed to
HOST_NAME = re.compile(r"[A-Za-z0-9.-]{1,253}|\[[0-9A-Fa-f:.]{2,45}\]")  # as a link has it


def resolve_host(host: str) -> str:
    """The IP address a server listening on `host` binds to; ValueError, saying why, if this
    machine cannot listen there (not an IP address or a known name, or not one of this
    machine's addresses). Quick: something written as an IP address is never looked up."""
    numeric = host.replace(".", "").isdigit() or ":" in host
    flags = socket.AI_PASSIVE | (socket.AI_NUMERICHOST if numeric else 0)
    try:
        family, _, _, _, address = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM,
                                                      flags=flags)[0]
    except (socket.gaierror, UnicodeError) as exc:
        kind = "a valid IP address" if numeric else "an IP address or a known host name"
        raise ValueError(f"{host!r} is not {kind}") from exc
    try:
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.bind(address)  # port 0: checks the address only
    except OSError as exc:
        raise ValueError(f"{host!r} is not an address of this machine ({exc.strerror})") from exc
    return address[0]


def network_names(address: str) -> list[str]:
    """Where other machines reach a server bound to `address`: that address, or for 0.0.0.0
    and :: (every interface) this machine's address on its default route, if it has one, and
    its host name."""
    if not ipaddress.ip_address(address).is_unspecified:
        return [address]
    names = []
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect((PROBE_ADDRESS, 9))  # a UDP "connection" sends nothing: picks the route
            names.append(s.getsockname()[0])
    except OSError:
        pass  # no route off this machine
    return [*names, socket.gethostname()]


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on this address right now (loopback by default)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def reachable_address(bind: str) -> str:
    """Where this machine reaches a server bound to `bind`: that address, or loopback for
    every interface (0.0.0.0, ::)."""
    if ipaddress.ip_address(bind).is_unspecified:
        return "::1" if ":" in bind else "127.0.0.1"
    return bind


def wait_for_port(port: int, process: subprocess.Popen, timeout_s: float, name: str,
                  host: str = "127.0.0.1") -> None:
    """Until something listens on host:port (loopback by default); RuntimeError if `process`
    (called `name`) exits first or the time runs out."""
    deadline = time.monotonic() + timeout_s
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"{name} exited with status {process.returncode} on start")
        with socket.socket(family) as s:
            if s.connect_ex((host, port)) == 0:
                return
        time.sleep(0.05)
    raise RuntimeError(f"{name} did not listen on {host}:{port} within {timeout_s:g} s")


def port_is_free(host: str, port: int) -> bool:
    """Whether a server could listen on host:port now."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


SERVING = "flexarm explorer: http"  # what `flexarm serve` prints once its tabs are guarded


def wait_for_output(read: Callable[[], str], text: str, process: subprocess.Popen,
                    timeout_s: float, name: str) -> None:
    """Until `text` is in what `read()` returns (a process's output so far); RuntimeError,
    with that output, if `process` (called `name`) exits first or the time runs out."""
    deadline = time.monotonic() + timeout_s
    while text not in read():
        if process.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"{name} did not print {text!r}:\n{read()[-2000:]}")
        time.sleep(0.05)


def stop_process(process: subprocess.Popen, timeout_s: float = 10.0) -> None:
    """Terminate a server process, killing it if it has not exited within timeout_s."""
    if process.poll() is not None:
        return
    process.terminate()
    try:
        process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def link_host(header: str | None) -> str | None:
    """The host of an HTTP Host header ("192.168.1.20:8080" -> "192.168.1.20", "[::1]:8080"
    -> "[::1]"), or None unless it is a plain host name or IP address (a header is whatever
    the browser, or anyone, sent)."""
    if not header:
        return None
    host = header.partition("]")[0] + "]" if header.startswith("[") else header.partition(":")[0]
    return host if HOST_NAME.fullmatch(host) else None
