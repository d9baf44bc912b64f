"""The explorer's server: a viser server with one independent `Session` per browser tab, a
pool of simulation workers and one playback clock shared by all of them. What a tab may send
it is checked in inbound.py; SECURITY.md says what the server exposes."""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import ipaddress
import os
import re
import secrets
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Literal, Protocol

import viser

import flexarm_core as fc
from flexarm_core.config import shown

from ..exits import EXIT_INVALID, fail
from ..files import resolve_config
from ..pool import SimulationPool
from ..ports import MAX_PORT, link_host, network_names, resolve_host
from .class_tab import PATHS
from .classroom import Classroom
from .inbound import (
    TABS_PER_ADDRESS,
    client_address,
    guard_server,
    log_connection_failures_in_one_line,
)
from .join import add_class_address, class_address_message
from .outbound import Connection, one_wakeup
from .playback import PlaybackClock
from .preset_panel import choice_label
from .scene import set_initial_view
from .session import Session
from .tab_callbacks import run_tab_callbacks_in_order
from .viser_lookups import share_viser_lookups

if TYPE_CHECKING:
    from ..rerun_viewer import RerunOutput

RUN_TIME_LIMIT_S = 20.0  # a run that takes longer is stopped (budgeted runs take seconds)
RUN_THREADS = 64  # sessions waiting for a run at once (more wait their turn for a thread)
TOKEN_VARIABLE = "FLEXARM_INSTRUCTOR_TOKEN"  # the instructor secret, if not --instructor-token
TOKEN_CHARS = re.compile(r"[A-Za-z0-9_\-.~]{12,40}")  # a secret given: letters, digits, -_.~


def instructor_secret(given: str | None) -> tuple[str, bool]:
    """The instructor secret: --instructor-token, else $FLEXARM_INSTRUCTOR_TOKEN, else a new
    random one (16 bytes, URL-safe); and whether it was given (then it is not printed). Exits 2
    for a given one of other than 12-40 letters, digits and -_.~."""
    given = given if given is not None else os.environ.get(TOKEN_VARIABLE)
    if given is None:
        return secrets.token_urlsafe(16), False
    if not TOKEN_CHARS.fullmatch(given):
        fail(EXIT_INVALID, f"--instructor-token (or ${TOKEN_VARIABLE}): must be 12 to 40 "
                           "letters, digits and -_.~")
    return given, True


def instructor_message(secret: str, given: bool) -> str:
    """What `serve` prints of the instructor secret: the secret itself if it made it."""
    where = ("the one given (--instructor-token or $" + TOKEN_VARIABLE + ")" if given
             else secret)
    return (f"flexarm explorer: instructor secret: {where}  (type it into \"Instructor\" in any "
            "tab, then \"Become instructor\": that tab runs the class)")


def stop_on_signal(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def url(host: str, port: int) -> str:
    """The explorer's address for a browser: http://host:port ([host] for an IPv6 address)."""
    bare = ":" in host and not host.startswith("[")
    return f"http://[{host}]:{port}" if bare else f"http://{host}:{port}"


def host_names(address: str) -> list[str]:
    """The names a browser reaches a server bound to `address` by, as a link writes them:
    the address itself on loopback, else network_names ([...] around an IPv6 address)."""
    if ipaddress.ip_address(address).is_loopback:
        return [f"[{address}]" if ":" in address else address]
    return [f"[{n}]" if ":" in n else n for n in network_names(address)]


def browser_host(server: viser.ViserServer, client: viser.ClientHandle) -> str | None:
    """The host a tab's browser reached the explorer at (its address bar's, from the Host
    header of its websocket), or None if unknown or not a plain name or address. (viser keeps
    the connection private.)"""
    connections = getattr(getattr(server, "_websock_server", None), "_live_connections", {})
    connection = connections.get(client.client_id)
    request = getattr(connection, "request", None)
    return link_host(request.headers.get("Host") if request is not None else None)


def startup_message(host: str, address: str, port: int,
                    rerun_output: RerunOutput | None = None) -> str:
    """What `serve` prints once it listens on `address` (what `host` resolved to): the address
    to open and the rerun viewer's; for one other machines can reach, also where else they
    reach both and a warning that the explorer has no authentication."""
    names = host_names(address)
    viewers = [] if rerun_output is None else [
        v for v in (rerun_output.viewer_link(n) for n in names) if v is not None]
    if ipaddress.ip_address(address).is_loopback:
        return "\n".join([f"flexarm explorer: {url(host, port)}  (Ctrl-C to stop)",
                          *(f"rerun viewer: {v}" for v in viewers[:1])])
    first, *others = names
    lines = [f"flexarm explorer: {url(first, port)}  (Ctrl-C to stop)"]
    if others:
        lines.append("flexarm explorer: also at " + " or ".join(url(o, port) for o in others))
    lines += [f"rerun viewer: {v}" for v in dict.fromkeys(viewers)]
    lines.append("flexarm explorer: warning: the explorer has no authentication: anyone who can "
                 "reach this port can use it. Run it only on a trusted classroom network, or "
                 "behind a reverse proxy that asks for a password (see SECURITY.md).")
    return "\n".join(lines)


class Closable(Protocol):
    """A tab's session as `Tabs` sees it."""

    def close(self) -> None: ...


class Collector:
    """Frees what closed tabs held, soon after they close. A tab's session is part of reference
    cycles (its parts call back into it, its controls' callbacks hold it), which Python frees
    only in a full collection, and those are rare in a long-running server: a session holding
    a long run would keep its memory for hours. `soon()` asks for full collections, made on a
    thread of its own (a few tens of milliseconds each) at once and then COLLECT_AFTER_S later
    (viser, or a run still finishing, may let go of a session only after the first), and the
    C library then gives the memory freed back to the system (glibc's malloc keeps it
    otherwise, which would let one class's long runs raise the server's memory for good)."""

    def __init__(self) -> None:
        self.asked = threading.Event()
        self.trim = release_free_memory()
        map_large_blocks()
        threading.Thread(target=self._run, name="collect", daemon=True).start()

    def soon(self) -> None:
        self.asked.set()

    def _run(self) -> None:
        while True:
            self.asked.wait()
            self.asked.clear()
            for pause in (0.0, *COLLECT_AFTER_S):
                if self.asked.wait(pause):  # asked again meanwhile: start over
                    break
                gc.collect()
                self.trim()


COLLECT_AFTER_S = (1.0, 2.0, 4.0, 8.0)  # pauses between a close's collections [s]
FULL_COLLECTION_AFTER = 100  # Python's full collections: after this many of its middle
# generation's (its default: 10)


MAPPED_BLOCK_BYTES = 1 << 20  # blocks of this size or more come from, and go back to, the system


def map_large_blocks() -> None:
    """glibc's mallopt(M_MMAP_THRESHOLD, MAPPED_BLOCK_BYTES): a block that large (a long run's
    arrays, a recording) is mapped on its own and unmapped when freed. By default glibc raises
    this threshold to the largest block freed so far (up to 32 MB), after which such blocks come
    from the heap, where what is left around them keeps their pages; a no-op where the C
    library has no mallopt."""
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").mallopt
    except (OSError, AttributeError):
        return
    mallopt(M_MMAP_THRESHOLD, MAPPED_BLOCK_BYTES)


M_MMAP_THRESHOLD = -3  # (glibc's malloc.h)


def release_free_memory() -> Callable[[], object]:
    """glibc's malloc_trim(0), which returns the heap's free memory to the system; a no-op
    where the C library has none (macOS, musl)."""
    try:
        trim = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim
    except (OSError, AttributeError):
        return lambda: None
    return lambda: trim(0)


class Tabs:
    """The session of each connected tab, race-free, and at most `limit` from one address.

    viser reports a tab's connection and then its disconnection on its event loop, but the
    session, which takes a while to build, is built on its thread pool, so a tab may close while
    its session is being built. A tab is entered as it connects (`opened`, on the event loop,
    so always before `closed`); a session whose tab has left by the time it is built is closed
    at once instead of kept, and a tab that left before its session was begun gets none. A tab
    from an address (`address_of(client)`) that has `limit` sessions already gets none either,
    only a message saying so. A closed session's memory is freed soon after (`Collector`).
    Each change prints one line with the number of sessions open."""

    def __init__(self, new_session: Callable[[viser.ClientHandle], Closable],
                 address_of: Callable[[viser.ClientHandle], str] = lambda _: "",
                 limit: int = TABS_PER_ADDRESS) -> None:
        self.new_session, self.address_of, self.limit = new_session, address_of, limit
        self.sessions: dict[int, Closable | None] = {}  # client id -> session, None: being built
        self.addresses: dict[int, str] = {}  # client id -> address, of the tabs given one
        self.lock = threading.Lock()
        self.collector = Collector()

    def open_count(self) -> int:
        """How many sessions are built and open."""
        return sum(session is not None for session in self.sessions.values())

    async def opened(self, client: viser.ClientHandle) -> None:
        """On viser's event loop, as the tab connects."""
        with self.lock:
            self.sessions[client.client_id] = None

    def build(self, client: viser.ClientHandle) -> None:
        """On viser's thread pool, after `opened`."""
        address = self.address_of(client)
        with self.lock:
            if client.client_id not in self.sessions:
                return  # the tab has left already
            crowded = sum(a == address for a in self.addresses.values()) >= self.limit
            if not crowded:
                self.addresses[client.client_id] = address
        if crowded:
            client.gui.add_markdown(TOO_MANY_TABS.format(count=self.limit, address=address))
            print(f"flexarm explorer: tab {client.client_id} refused: {address} has "
                  f"{self.limit} tabs open", flush=True)
            return
        session = self.new_session(client)
        with self.lock:
            kept = client.client_id in self.sessions
            if kept:
                self.sessions[client.client_id] = session
                self._report(client, "opened")
        if not kept:
            session.close()

    async def closed(self, client: viser.ClientHandle) -> None:
        """On viser's event loop, as the tab disconnects."""
        with self.lock:
            session = self.sessions.pop(client.client_id, None)
            self.addresses.pop(client.client_id, None)
            if session is not None:
                self._report(client, "closed")
        if session is not None:
            session.close()
            self.collector.soon()

    def close_all(self) -> None:
        with self.lock:
            sessions, self.sessions = list(self.sessions.values()), {}
            self.addresses.clear()
        for session in sessions:
            if session is not None:
                session.close()

    def _report(self, client: viser.ClientHandle, what: str) -> None:
        print(f"flexarm explorer: tab {client.client_id} {what} ({self.open_count()} open)",
              flush=True)


TOO_MANY_TABS = ("**This tab has no session:** {count} tabs of the explorer are open from this "
                 "address ({address}) already, as many as it serves to one address. Close one "
                 "of them and reload this page.")


def tab_address(server: viser.ViserServer, client: viser.ClientHandle) -> str:
    """The address a tab's connection comes from ("" if it has gone). (viser keeps the
    connection private.)"""
    socket = server._websock_server._live_connections.get(client.client_id)
    return client_address(socket) if socket is not None else ""


ORIGIN = re.compile(r"https?://[A-Za-z0-9.\-\[\]:]+")  # scheme://host[:port], nothing more
MAX_TABS_PER_ADDRESS = 1000


def starting_point(preset: str | None, config: Path | None) -> tuple[str, fc.Config | None]:
    """What every new tab starts from: the preset dropdown's choice and, for --config, the
    configuration it stands for (read as `simulate --config` reads it); exits 2 otherwise."""
    if config is None:
        name = preset or "paper"
        if name not in fc.preset_names():
            fail(EXIT_INVALID, f"--preset: unknown preset {name!r}; available: "
                               f"{', '.join(fc.preset_names())}")
        return name, None
    start = resolve_config(preset, config, default="paper")
    return choice_label(start, config.name, fc.preset_names()), start


def serve(
    host: str = "127.0.0.1",
    port: int = 8080,
    preset: str | None = None,
    config: Path | None = None,
    rerun: Literal["web", "spawn", "connect", "off"] = "web",
    rerun_url: str | None = None,
    rerun_port: int | None = None,
    tabs_per_address: int = TABS_PER_ADDRESS,
    allow_origin: tuple[str, ...] = (),
    hide_answers: bool = False,
    instructor_token: str | None = None,
) -> None:
    """Start the explorer and serve it until Ctrl-C (the options: app.cli.serve, the command
    `flexarm serve`)."""
    from ..rerun_viewer import RerunOutput  # lazily: rerun is not needed by the rest of the app

    if not 1 <= port <= MAX_PORT:
        fail(EXIT_INVALID, f"--port: must be in [1, {MAX_PORT}], got {shown(port)}")
    if rerun_port is not None and rerun != "web":
        fail(EXIT_INVALID, "--rerun-port: only with --rerun web (the web viewer's port)")
    if rerun_port is not None and not 1 <= rerun_port < MAX_PORT:
        fail(EXIT_INVALID, f"--rerun-port: must be in [1, {MAX_PORT - 1}] (its data take the "
                           f"port after it), got {shown(rerun_port)}")
    if not 1 <= tabs_per_address <= MAX_TABS_PER_ADDRESS:
        fail(EXIT_INVALID, f"--tabs-per-address: must be an integer in "
                           f"[1, {MAX_TABS_PER_ADDRESS}], got {shown(tabs_per_address)}")
    for origin in allow_origin:
        if not ORIGIN.fullmatch(origin):
            fail(EXIT_INVALID, f"--allow-origin: must be an origin such as "
                               f"https://flexarm.example.org[:port], got {origin!r}")
    try:
        address = resolve_host(host)
    except ValueError as exc:
        fail(EXIT_INVALID, f"--host: {exc}")
    choice, start = starting_point(preset, config)
    secret, given = instructor_secret(instructor_token)
    classroom = Classroom(secret, start or fc.load_preset(choice), PATHS)
    # A tab that closes mid-frame gets a last update or two; that is expected, not a problem.
    warnings.filterwarnings("ignore", message=r"Queued a \w+ on a closed connection")
    simulations = SimulationPool(preset or "paper", time_limit=RUN_TIME_LIMIT_S)
    try:
        rerun_output = RerunOutput(rerun, rerun_url, bind=address, port=rerun_port)
    except (ValueError, RuntimeError) as exc:
        fail(EXIT_INVALID, f"{'--rerun-port' if rerun_port else f'--rerun {rerun}'}: {exc}")
    first_host = host_names(address)[0]
    shared = not ipaddress.ip_address(address).is_loopback  # students open it
    log_connection_failures_in_one_line()
    share_viser_lookups()
    # Python's own full collections, rarer: with a class's 30 tabs each took 50-110 ms, all of
    # the server stopped meanwhile (every tab's playback), and freed almost nothing (0-200
    # objects); a closed tab's memory is freed by the collections made as it closes (Collector).
    gc.set_threshold(*gc.get_threshold()[:2], FULL_COLLECTION_AFTER)
    server = viser.ViserServer(host=host, port=port, label="flexarm explorer")
    run_tab_callbacks_in_order(server)
    server.gui.configure_theme(control_width="medium", show_share_button=False)
    set_initial_view(server.initial_camera, (start or fc.load_preset(choice)).arm)
    # A thread per session waiting for its run: the pool decides who runs next.
    executor = ThreadPoolExecutor(max_workers=RUN_THREADS, thread_name_prefix="simulate")
    streamer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="rerun")

    def report_stream_failure(future: Future) -> None:
        if future.exception() is not None:
            print(f"flexarm: rerun: {future.exception()}", file=sys.stderr)

    def stream(result: fc.SimResult) -> None:
        # Off the simulation thread, in order; a viewer that went away is reported, not fatal.
        streamer.submit(rerun_output.send, result).add_done_callback(report_stream_failure)

    playback = PlaybackClock(lambda: one_wakeup(server))

    def new_session(client: viser.ClientHandle) -> Session:
        # The tab's controls go out together: each message queued outside an atomic block
        # wakes viser's event loop, which took half of a tab's build (73 ms against 34).
        with client.atomic():
            session = Session(client, choice, executor, playback,
                              None if rerun == "off" else stream, simulations.new_lane(), start,
                              Connection(server, client.client_id), not hide_answers, classroom)
            viewer = rerun_output.viewer_link(browser_host(server, client) or first_host)
            if viewer is not None:
                session.downloads.link_viewer(viewer)
            if shared:
                add_class_address(client.gui, url(first_host, server.get_port()))
        return session

    tabs = Tabs(new_session, partial(tab_address, server), tabs_per_address)
    server.on_client_connect(tabs.opened)  # first: the other runs after it
    server.on_client_connect(tabs.build)
    server.on_client_disconnect(tabs.closed)
    guard_server(server, allow_origin, tabs_per_address)  # (disconnects tabs before it)

    # (viser takes the next free port if this one is taken)
    print(startup_message(host, address, server.get_port(), rerun_output), flush=True)
    print(instructor_message(secret, given), flush=True)
    if shared:
        print(class_address_message(url(first_host, server.get_port())), flush=True)
    signal.signal(signal.SIGTERM, stop_on_signal)  # `kill` stops as cleanly as Ctrl-C
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        print("flexarm explorer: stopping", flush=True)
    finally:
        tabs.close_all()
        server.stop()
        executor.shutdown(wait=False, cancel_futures=True)
        simulations.close()
        streamer.shutdown(wait=False, cancel_futures=True)
        rerun_output.close()
