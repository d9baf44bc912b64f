"""The explorer: a viser server with one independent `Session` per browser tab.

A session owns its parameters, last good result, playback state, GUI and scene. Changing a
value builds (and so validates) a new Config and asks for a run; runs happen on a shared
thread pool, one at a time per session, always of the latest configuration (changes made
while a run is in progress coalesce into one more run, which throttles a dragged slider and
still finishes on its final value), and sessions take turns on the pool. One playback clock
animates the last good result of every session.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import socket
import sys
import threading
import time
import traceback
import warnings
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from contextlib import contextmanager
from html import escape
from typing import Any, Literal

import numpy as np
import viser

import flexarm_core as fc
from flexarm_core.model import link_modes

from .gui import (
    PARAMS,
    build_controls,
    frequencies_markdown,
    get_value,
    metrics_markdown,
    set_value,
    show_value,
    status_html,
)
from .scene import ArmScene, set_initial_view, view_from_above

FRAME_S = 1 / 30  # animation frame period [s]
PLAYBACK_SHARE = 0.5  # under load, frames slow down so drawing takes at most this share of
# the server's time (the rest is for simulations and GUI updates)
MARKER_S = 0.4  # while playing, the chart marker moves this often [s]
SETTLED_S = 1.0  # a result on screen this long unchanged goes to `on_result` (Rerun) [s]


def describe_failure(exc: Exception) -> str:
    """A one-line message for a run that produced no result."""
    if isinstance(exc, fc.ConfigError):
        return f"Invalid configuration: {exc}"
    if isinstance(exc, fc.UnreachableTargetError):
        return f"The reference cannot reach the target: {exc}"
    if isinstance(exc, fc.SimulationError):
        return f"The simulation failed: {exc}"
    return f"The simulation failed unexpectedly ({type(exc).__name__}: {exc})"


class Session:
    """One browser tab. `client` is a viser ClientHandle (or, in tests, the server itself)."""

    def __init__(self, client: viser.ClientHandle | viser.ViserServer, preset: str,
                 executor: Executor,
                 on_result: Callable[[fc.SimResult], None] | None = None,
                 simulate: Callable[[fc.Config], fc.SimResult] | None = None) -> None:
        """`on_result` gets each result that stayed on screen for SETTLED_S, so a dragged
        slider streams the value it stopped at rather than every intermediate run. Runs are
        `simulate(config)` (default fc.simulate) on the executor's threads."""
        self.client = client
        self.executor = executor
        self.on_result = on_result
        self.simulate = simulate
        self.lock = threading.Lock()
        self.closed = False
        self.params: dict[str, Any] = fc.config_to_dict(fc.load_preset(preset))
        self.pending: fc.Config | None = None  # the newest config not yet simulated
        self.running = False
        self.result: fc.SimResult | None = None  # the last good result
        self.run_seconds = 0.0  # duration of the last good run
        self.input_error: str | None = None  # the current values do not form a Config
        self.run_error: str | None = None  # the last run failed
        self.syncing = False  # the handles are being set from self.params
        self.playing = True
        self.t_now = 0.0
        self.redraw = False
        self.last_marker = 0.0
        self.installed_at = 0.0  # when self.result was installed
        self.passed_on: fc.SimResult | None = None  # the last result given to on_result
        self.arm_shown: fc.ArmParams | None = None  # the arm whose frequencies are shown
        self.controls = build_controls(client.gui, preset, self.params)
        self.arm = ArmScene(client.scene)
        self._connect_callbacks()
        self.apply_params()
        PLAYBACK.add(self)

    # Parameters -------------------------------------------------------------------------

    def _connect_callbacks(self) -> None:
        c = self.controls
        for path, handle in c.params.items():
            handle.on_update(lambda event, path=path: self.on_param(path, event.target.value))
        c.preset.on_update(lambda _: self.load_preset(c.preset.value))
        c.reset.on_click(lambda _: self.load_preset(c.preset.value))
        c.play.on_click(lambda _: self.toggle_play())
        c.time.on_update(self._on_time)
        for handle in (c.magnification, c.ghost):
            handle.on_update(lambda _: self._request_redraw())
        c.top_down.on_click(self._on_top_down)
        c.download.on_click(self._on_download)

    def on_param(self, path: str, value: Any) -> None:
        if self.syncing:
            return
        show_value(self.controls.params[path], value)  # a slider widens to a typed value
        with self.lock:
            set_value(self.params, path, value)
        self.apply_params()

    def load_preset(self, name: str) -> None:
        """Every value from a preset file, then one run."""
        with self.lock:
            self.params = fc.config_to_dict(fc.load_preset(name))
        self.syncing = True
        try:
            for param in PARAMS:
                show_value(self.controls.params[param.path], get_value(self.params, param.path))
        finally:
            self.syncing = False
        self.apply_params()

    def apply_params(self) -> None:
        """Validate the current values; if they form a Config, ask for a run of it."""
        try:
            with self.lock:
                config = fc.config_from_dict(self.params)
        except fc.ConfigError as exc:
            self.input_error = str(exc)
            self.show_status()
            return
        self.input_error = None
        if config.arm != self.arm_shown:  # the modes change only with the arm
            self.arm_shown = config.arm
            self.controls.frequencies.content = frequencies_markdown(*link_modes(config.arm))
        self.request_run(config)

    # Simulation ------------------------------------------------------------------------

    def request_run(self, config: fc.Config) -> None:
        with self.lock:
            self.pending = config
            if self.running:
                return
            self.running = True
        self.show_status()
        self.executor.submit(self._run_pending)

    def _run_pending(self) -> None:
        """Run the newest pending config, then queue up again for any newer one: sessions
        take turns on the pool, so one dragging user cannot hold a worker."""
        with self.lock:
            config, self.pending = self.pending, None
            self.running = config is not None and not self.closed
        if config is None or not self.running:
            self.show_status()
            return
        start = time.perf_counter()
        try:
            result = (self.simulate or fc.simulate)(config)
            self.run_seconds = time.perf_counter() - start
            self.install(result)
        except Exception as exc:  # any failure is shown; the last good result stays
            self.run_error = describe_failure(exc)
        else:
            self.run_error = None
        self.executor.submit(self._run_pending)

    def install(self, result: fc.SimResult) -> None:
        """Make a new result the one on screen (metrics, charts, playback range)."""
        if self.closed:
            return
        c = self.controls
        end = float(result.t[-1])
        self.t_now = min(self.t_now, end)
        with self.updating_tab():
            c.metrics.content = metrics_markdown(result.metrics,
                                                 result.config.maneuver.eta_ddot_max)
            c.time.max = end
            c.plots.show(result, self.t_now)
            self.arm.fit(result.config.arm)
        self.result = result
        self.installed_at = time.perf_counter()
        self._request_redraw()

    def show_status(self) -> None:
        if self.input_error is not None:
            kind, text = "error", (f"{self.input_error}. Showing the last good result; "
                                   "correct the value to re-simulate.")
        elif self.running:
            kind, text = "running", "Running…"
        elif self.run_error is not None:
            kind, text = "error", f"{self.run_error} Showing the last good result."
        else:
            kind, text = "ok", f"Simulated in {self.run_seconds * 1e3:.0f} ms."
        with self.updating_tab():
            self.controls.status.content = status_html(kind, text)

    @contextmanager
    def updating_tab(self) -> Iterator[None]:
        """Send a group of updates to the tab. viser raises RuntimeError for updates to the
        handles of a tab that has closed, possibly before `close` is called: end the session."""
        try:
            with self.client.atomic():
                yield
        except RuntimeError:
            self.close()

    # Playback --------------------------------------------------------------------------

    def toggle_play(self) -> None:
        result = self.result
        if not self.playing and result is not None and self.t_now >= result.t[-1]:
            self.t_now = 0.0
        self.set_playing(not self.playing)

    def set_playing(self, playing: bool) -> None:
        self.playing = playing
        play = self.controls.play
        play.label, play.icon = (("Pause", viser.Icon.PLAYER_PAUSE) if playing
                                 else ("Play", viser.Icon.PLAYER_PLAY))
        self._request_redraw()

    def _on_time(self, event: viser.GuiEvent) -> None:
        if event.client is None:  # set by the animation itself
            return
        self.t_now = float(self.controls.time.value)
        if self.playing:
            self.set_playing(False)  # scrubbing pauses
        self._request_redraw()

    def _request_redraw(self) -> None:
        self.redraw = True

    def _advance(self, result: fc.SimResult, dt: float) -> None:
        end = float(result.t[-1])
        t = self.t_now + dt * self.controls.speed.value
        if t > end:
            if self.controls.loop.value:
                t = 0.0
            else:
                t = end
                self.set_playing(False)
        self.t_now = t
        self.redraw = True

    def tick(self, now: float, dt: float) -> None:
        """One step of the playback clock, dt seconds after the last: advance, draw if
        anything changed, and pass on a result that has settled."""
        result = self.result
        if result is None or self.closed:
            return
        if self.playing:
            self._advance(result, dt)
        if self.redraw:
            self.redraw = False
            self.draw_frame(result, now)
        settled = now - self.installed_at >= SETTLED_S
        if self.on_result is not None and result is not self.passed_on and settled:
            self.passed_on = result
            self.on_result(result)

    def draw_frame(self, result: fc.SimResult, now: float) -> None:
        c = self.controls
        index = min(int(np.searchsorted(result.t, self.t_now)), len(result.t) - 1)
        with self.updating_tab():
            self.arm.draw(result, index, c.magnification.value, c.ghost.value)
            c.time.value = round(self.t_now, 3)
            if not self.playing or now - self.last_marker >= MARKER_S:
                c.plots.mark(self.t_now)
                self.last_marker = now

    # Buttons ---------------------------------------------------------------------------

    def _on_top_down(self, event: viser.GuiEvent) -> None:
        if event.client is not None and self.result is not None:
            view_from_above(event.client.camera, self.result.config.arm)

    def _on_download(self, event: viser.GuiEvent) -> None:
        if event.client is None or self.result is None:
            return
        from .rerun_log import recording_bytes  # lazily: rerun is only needed here

        name = self.result.config.name
        event.client.send_file_download(f"flexarm-{name}.rrd", recording_bytes(self.result),
                                        save_immediately=True)

    def close(self) -> None:
        """The tab is gone: stop animating and drop any run still in flight."""
        self.closed = True
        PLAYBACK.remove(self)


class PlaybackClock:
    """One thread that ticks every session of the process, FRAME_S apart. When drawing all
    of them takes longer than PLAYBACK_SHARE of the time, frames come further apart (playback
    stays in real time, with fewer frames) instead of simulations and GUI updates waiting."""

    def __init__(self) -> None:
        self.sessions: list[Session] = []
        self.lock = threading.Lock()
        self.thread: threading.Thread | None = None

    def add(self, session: Session) -> None:
        with self.lock:
            self.sessions.append(session)
            if self.thread is None:
                self.thread = threading.Thread(target=self._run, name="playback", daemon=True)
                self.thread.start()

    def remove(self, session: Session) -> None:
        with self.lock:
            if session in self.sessions:
                self.sessions.remove(session)

    def _run(self) -> None:
        last = time.perf_counter()
        busy = 0.0  # how long the last round of drawing took [s]
        while True:
            time.sleep(max(FRAME_S - busy, busy * (1 / PLAYBACK_SHARE - 1)))
            now = time.perf_counter()
            dt, last = now - last, now
            with self.lock:
                sessions = list(self.sessions)
            for session in sessions:
                try:
                    session.tick(now, dt)
                except Exception:  # one broken session must not stop the others' playback
                    traceback.print_exc()
                    self.remove(session)
                    session.close()
            busy = time.perf_counter() - now


PLAYBACK = PlaybackClock()  # animates every session of this process


def warm_up(preset: str) -> None:
    """Load the compiled kernels in a worker process before its first real run."""
    fc.simulate(fc.load_preset(preset))


class SimulationPool:
    """fc.simulate in worker processes, one per core: much of a run is Python and numpy that
    holds the GIL, so threads alone would run the sessions' simulations one at a time. Calls
    block the calling thread (a session's scheduling thread) until the result is back."""

    def __init__(self, preset: str, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 2
        self.processes = ProcessPoolExecutor(
            max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
            initializer=warm_up, initargs=(preset,))
        for future in [self.processes.submit(int) for _ in range(self.workers)]:
            future.result()  # every worker started and warmed up

    def __call__(self, config: fc.Config) -> fc.SimResult:
        return self.processes.submit(fc.simulate, config).result()

    def close(self) -> None:
        self.processes.shutdown(wait=False, cancel_futures=True)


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
    from .cli import EXIT_INVALID, fail
    from .rerun_log import RerunOutput  # lazily: rerun is not needed by the rest of the app

    if preset not in fc.preset_names():
        fail(EXIT_INVALID, f"--preset: unknown preset {preset!r}; available: "
                           f"{', '.join(fc.preset_names())}")
    # A tab that closes mid-frame gets a last update or two; that is expected, not a problem.
    warnings.filterwarnings("ignore", message=r"Queued a \w+ on a closed connection")
    simulations = SimulationPool(preset)
    try:
        rerun_output = RerunOutput(rerun, rerun_url)
    except (ValueError, RuntimeError) as exc:
        fail(EXIT_INVALID, f"--rerun {rerun}: {exc}")
    server = viser.ViserServer(host=host, port=port, label="flexarm explorer")
    server.gui.configure_theme(control_width="large", show_share_button=False)
    set_initial_view(server.initial_camera, fc.load_preset(preset).arm)
    executor = ThreadPoolExecutor(max_workers=simulations.workers, thread_name_prefix="simulate")
    streamer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="rerun")

    def report_stream_failure(future: Future) -> None:
        if future.exception() is not None:
            print(f"flexarm: rerun: {future.exception()}", file=sys.stderr)

    def stream(result: fc.SimResult) -> None:
        # Off the simulation thread, in order; a viewer that went away is reported, not fatal.
        streamer.submit(rerun_output.send, result).add_done_callback(report_stream_failure)

    sessions: dict[int, Session] = {}

    @server.on_client_connect
    def _(client: viser.ClientHandle) -> None:
        session = Session(client, preset, executor, None if rerun == "off" else stream,
                          simulations)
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
