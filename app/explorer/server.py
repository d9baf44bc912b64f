"""The explorer's server: a viser server with one independent `Session` per browser tab, a
pool of simulation workers and one playback clock shared by all of them."""

from __future__ import annotations

import signal
import socket
import sys
import time
import warnings
from concurrent.futures import Future, ThreadPoolExecutor
from html import escape
from typing import Literal

import viser

import flexarm_core as fc

from ..exits import EXIT_INVALID, fail
from ..pool import SimulationPool
from .playback import PlaybackClock
from .scene import set_initial_view
from .session import Session

RUN_TIME_LIMIT_S = 20.0  # a run that takes longer is stopped (budgeted runs take seconds)
RUN_THREADS = 64  # sessions waiting for a run at once (more wait their turn for a thread)


def stop_on_signal(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def serve(
    host: str = "127.0.0.1",
    port: int = 8080,
    preset: str = "paper",
    rerun: Literal["web", "spawn", "connect", "off"] = "web",
    rerun_url: str | None = None,
) -> None:
    """Start the explorer and serve it until Ctrl-C.

    Args:
        host: address to bind; 0.0.0.0 shares the explorer with the local network.
        port: port to listen on.
        preset: preset every new tab starts from (a name in assets/presets/).
        rerun: also stream each run that stays on screen to Rerun: web (link in the GUI),
            spawn, connect, or off.
        rerun_url: Rerun gRPC address for --rerun connect.
    """
    from ..rerun_viewer import RerunOutput  # lazily: rerun is not needed by the rest of the app

    if preset not in fc.preset_names():
        fail(EXIT_INVALID, f"--preset: unknown preset {preset!r}; available: "
                           f"{', '.join(fc.preset_names())}")
    # A tab that closes mid-frame gets a last update or two; that is expected, not a problem.
    warnings.filterwarnings("ignore", message=r"Queued a \w+ on a closed connection")
    simulations = SimulationPool(preset, time_limit=RUN_TIME_LIMIT_S)
    try:
        rerun_output = RerunOutput(rerun, rerun_url)
    except (ValueError, RuntimeError) as exc:
        fail(EXIT_INVALID, f"--rerun {rerun}: {exc}")
    server = viser.ViserServer(host=host, port=port, label="flexarm explorer")
    server.gui.configure_theme(control_width="large", show_share_button=False)
    set_initial_view(server.initial_camera, fc.load_preset(preset).arm)
    # A thread per session waiting for its run: the pool decides who runs next.
    executor = ThreadPoolExecutor(max_workers=RUN_THREADS, thread_name_prefix="simulate")
    streamer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="rerun")

    def report_stream_failure(future: Future) -> None:
        if future.exception() is not None:
            print(f"flexarm: rerun: {future.exception()}", file=sys.stderr)

    def stream(result: fc.SimResult) -> None:
        # Off the simulation thread, in order; a viewer that went away is reported, not fatal.
        streamer.submit(rerun_output.send, result).add_done_callback(report_stream_failure)

    sessions: dict[int, Session] = {}
    playback = PlaybackClock()

    @server.on_client_connect
    def _(client: viser.ClientHandle) -> None:
        session = Session(client, preset, executor, playback,
                          None if rerun == "off" else stream, simulations)
        if rerun_output.viewer_url is not None:
            link = session.controls.rerun_link
            link.content = (f'<a href="{escape(rerun_output.viewer_url)}" target="_blank" '
                            'rel="noopener" style="padding: 0 0.75em">Open the Rerun viewer '
                            "(every run is a recording)</a>")
            link.visible = True
        sessions[client.client_id] = session

    @server.on_client_disconnect
    def _(client: viser.ClientHandle) -> None:
        session = sessions.pop(client.client_id, None)
        if session is not None:
            session.close()

    shown_host = socket.gethostname() if host in ("0.0.0.0", "::") else host
    print(f"flexarm explorer: http://{shown_host}:{server.get_port()}  (Ctrl-C to stop)",
          flush=True)
    signal.signal(signal.SIGTERM, stop_on_signal)  # `kill` stops as cleanly as Ctrl-C
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        print("flexarm explorer: stopping", flush=True)
    finally:
        for session in list(sessions.values()):
            session.close()
        server.stop()
        executor.shutdown(wait=False, cancel_futures=True)
        simulations.close()
        streamer.shutdown(wait=False, cancel_futures=True)
        rerun_output.close()
