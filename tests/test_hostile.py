"""Hostile and careless tabs against a real `flexarm serve`: values no control takes, properties
a browser never sends, uploads, preset names that are paths, tabs that leave during setup and
many downloads; and `flexarm serve` refusing an address it cannot listen on. Each is refused
clearly in that tab (never a traceback, never a loop), the server keeps serving the others,
and what it held for a tab is released.

The tabs are tests/viser_client.py's websocket clients; memory and threads are the server
process's VmRSS and Threads in /proc/<pid>/status."""

from __future__ import annotations

import asyncio
import contextlib
import html
import io
import math
import os
import re
import signal
import socket
import subprocess
import threading
import time
import uuid
from collections.abc import Callable, Coroutine, Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
import segno
import viser
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from processes import cpu_ticks
from serving import FLEXARM, START_S, Served, serve_flexarm
from viser_client import CAMERA, ViserTab, running_tab, status_line
from waiting import WAIT_S, wait_until
from websockets.exceptions import ConnectionClosed

import flexarm_core as fc
from app.explorer.controls import PARAMS
from app.explorer.inbound import MAX_BURST, MAX_MESSAGE_BYTES, UPLOAD_PART_BYTES
from app.explorer.join import class_address_message
from app.explorer.playback import PlaybackClock
from app.explorer.player import MAGNIFICATION_LABEL, SPEED_LABEL, TIME_LABEL
from app.explorer.server import Tabs, startup_message
from app.explorer.session import Session
from app.pool import START_TIMEOUT_S
from app.ports import free_port, stop_process

LABEL_PATHS = {p.label: p.path for p in PARAMS}
PLAYBACK = (SPEED_LABEL, TIME_LABEL, MAGNIFICATION_LABEL)  # numbers typed, not configuration
BAD_VALUES = (math.nan, math.inf, -math.inf, "abc", [1, 2], {"a": 1}, None)
MEMORY_TOLERANCE = 0.10  # "back to baseline": within 10%
# One control of each kind: a parameter's box (a number, an integer, one with no slider) and
# dropdown; the playback's boxes, a checkbox, a button and the preset's dropdown.
EACH_MESSAGE_SHOWN = ("δ [s]", "Modes link 1", "EI1 [N·m²]", "Controller", "Speed [×]",
                      "Deflection ×", "Loop", "Play", "Preset")


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    """`flexarm serve --rerun off` on a free loopback port, its output in a file."""
    with serve_flexarm(log=tmp_path_factory.mktemp("hostile") / "serve.log") as served:
        yield served


def config_message(path: str, value: Any) -> str:
    """What the configuration says of this value at this path (the paper preset's)."""
    with pytest.raises(fc.ConfigError) as refused:
        fc.replace_path(fc.load_preset("paper"), path, value)
    return str(refused.value)


def tf_text(delta: float) -> str:
    """The metrics panel's tf for the paper preset with this δ."""
    config = fc.replace_path(fc.load_preset("paper"), "maneuver.delta", delta)
    return f"tf = {fc.simulate(config).metrics.tf_s:.4f} s"


def pause(tab: ViserTab) -> None:
    tab.send_update(tab.find("Pause"), {"value": True})
    tab.find("Play")  # the button's label turns to Play


def test_values_no_control_takes_are_refused_in_that_tab_only(served: Served) -> None:
    with running_tab(served.url) as hostile, running_tab(served.url) as other:
        pause(hostile)  # so that everything it receives answers what it sends
        log_before, received_before, sent = len(served.output()), hostile.received, 0
        for uuid_, control in hostile.inputs().items():
            label = control["props"]["label"]
            # Every bad value for every control; each message is waited for on one control of
            # each kind, and on the others only the last (they are handled in order).
            for i, value in enumerate(BAD_VALUES):
                answers = hostile.value_updates.get(uuid_, 0)
                hostile.send_update(uuid_, {"value": value})
                sent += 1
                if label not in EACH_MESSAGE_SHOWN and i < len(BAD_VALUES) - 1:
                    continue
                if control["type"] == "GuiTextMessage" and label in (*LABEL_PATHS, *PLAYBACK):
                    expected = (f"{LABEL_PATHS.get(label, label)}: 'abc' is not a number"
                                if value == "abc" else f"{label}: must be text")
                elif label in LABEL_PATHS:  # the configuration's message: field and range
                    expected = config_message(LABEL_PATHS[label], value)
                else:
                    expected = f"{label}: must be "
                hostile.wait_for(lambda expected=expected: expected in status_line(hostile),
                                 f"{label} refusing {value!r}")
                hostile.wait_for(lambda u=uuid_, n=answers: hostile.value_updates.get(u, 0) > n,
                                 f"{label} set back to the server's value")
        # Each refused value is answered by at most a message or two: nothing loops.
        assert hostile.received - received_before <= 3 * sent + 50
        output = served.output()[log_before:]
        assert "Traceback" not in output and "Error" not in output, output[:2000]
        # Nothing refused was taken: both tabs go on, a new value runs and shows its result.
        expected_tf = tf_text(0.3)
        for tab in (hostile, other):
            tab.send_update(tab.find("δ [s]"), {"value": "0.3"})
            tab.wait_for(lambda tab=tab: expected_tf in tab.text_containing("tf ="),
                         "the run of δ = 0.3")
            # (the status follows once the tab's turn on the pool is over)
            tab.wait_for(lambda tab=tab: "Simulated in" in status_line(tab), "the run's status")
        time_slider = other.slider_below(TIME_LABEL)
        shown = other.value(time_slider)
        other.wait_for(lambda: other.value(time_slider) != shown, "the other tab playing")


def test_integers_too_big_to_send_back_are_refused_and_the_tab_goes_on(served: Served) -> None:
    """viser sends an integer control's value back as a 64-bit integer: a whole number beyond
    that (or beyond a double's exact integers) is refused with the field's message, not taken
    (which would close the tab when the value could not be sent back)."""
    with running_tab(served.url) as tab:
        for label in ("Modes link 1", "Delay [samples]", "Noise seed"):
            uuid_ = tab.find(label)
            for value in ("1e30", str(2**63), str(-(2**63)), "1152921504606846976"):
                tab.send_update(uuid_, {"value": value})  # typed into its box
                expected = config_message(LABEL_PATHS[label], int(float(value)))
                tab.wait_for(lambda expected=expected: expected in status_line(tab),
                             f"{label} refusing {value!r}")
        assert tab.close_error is None and not tab.closed.is_set()
        tab.send_update(tab.find("δ [s]"), {"value": "0.3"})
        tab.wait_for(lambda: tf_text(0.3) in tab.text_containing("tf ="), "the run of δ = 0.3")


def test_properties_a_browser_never_sends_are_ignored(served: Served) -> None:
    with running_tab(served.url) as tab:
        for uuid_ in tab.inputs():
            tab.send_update(uuid_, {"update_cb": "x", "sync_cb": 1, "label": "hacked",
                                    "removed": True, "min": math.nan})
            tab.send_update(uuid_, {"props": {"label": "hacked"}})
        tab.send_update(tab.find("δ [s]"), {"value": "0.25", "update_cb": []})
        expected_tf = tf_text(0.25)
        tab.wait_for(lambda: expected_tf in tab.text_containing("tf ="), "the run of δ = 0.25")
        pause(tab)  # the controls' callbacks are all still there
        assert "Traceback" not in served.output()


def test_an_upload_to_a_control_is_refused_and_not_buffered(served: Served) -> None:
    part, parts = 60 * 1024, 350  # 21 MB in parts under the size limit, sent within the rate
    with running_tab(served.url) as tab:
        delta = tab.find("δ [s]")
        before = served.status()["rss_kb"]
        transfer = str(uuid.uuid4())
        tab.send({"type": "FileTransferStartUpload", "source_component_uuid": delta,
                  "transfer_uuid": transfer, "filename": "x.bin", "mime_type": "text/plain",
                  "part_count": parts, "size_bytes": part * parts})
        content = b"x" * part
        for index in range(parts):
            tab.send({"type": "FileTransferPart", "source_component_uuid": delta,
                      "transfer_uuid": transfer, "part_index": index, "content": content})
        pause(tab)  # everything sent before has been handled
        grown_mb = (served.status()["rss_kb"] - before) / 1024
        assert tab.acks == 0 and grown_mb < 8, f"{tab.acks} parts acknowledged, +{grown_mb} MB"
    with ViserTab(served.url) as big:  # one message over the size limit closes its connection
        big.send({"type": "FileTransferPart", "source_component_uuid": None,
                  "transfer_uuid": "x", "part_index": 0, "content": b"x" * 2**20})
        assert big.closed.wait(WAIT_S)


def start_upload(tab: ViserTab, button: str, name: str, size: int, parts: int) -> str:
    """Start an upload as the browser does (FileTransferStartUpload): its transfer's uuid."""
    transfer = str(uuid.uuid4())
    tab.send({"type": "FileTransferStartUpload", "source_component_uuid": button,
              "transfer_uuid": transfer, "filename": name, "mime_type": "",
              "part_count": parts, "size_bytes": size})
    return transfer


def send_part(tab: ViserTab, button: str, transfer: str, index: int, content: bytes) -> None:
    tab.send({"type": "FileTransferPart", "source_component_uuid": button,
              "transfer_uuid": transfer, "part_index": index, "content": content})


def test_an_oversized_upload_is_refused_with_a_message_and_not_buffered(served: Served) -> None:
    part = UPLOAD_PART_BYTES  # as a browser sends a 5 MB file
    with running_tab(served.url) as tab, running_tab(served.url) as other:
        button = tab.find("Upload settings", inputs_only=False)
        before, log_from = served.status()["rss_kb"], len(served.output())
        transfer = start_upload(tab, button, "big.rrd", 10 * part, 10)
        tab.wait_for(lambda: "Settings not loaded: big.rrd: larger than 1,000,000 bytes (a "
                     "preset is 1 KB)." in status_line(tab), "the refusal")
        tab.wait_for(lambda: tab.acks == 1, "the tab told the transfer is over")
        for index in range(10):
            send_part(tab, button, transfer, index, b"x" * part)
        pause(tab)  # everything sent before has been handled
        grown_mb = (served.status()["rss_kb"] - before) / 1024
        assert tab.acks == 1 and grown_mb < 4, f"{tab.acks} acknowledgements, +{grown_mb} MB"
        # Declared within the limit, but more sent than declared: dropped, and said.
        transfer = start_upload(tab, button, "liar.toml", 1000, 1)
        send_part(tab, button, transfer, 0, b"#" * 2000)
        tab.wait_for(lambda: "liar.toml: the upload sent other than it declared"
                     in status_line(tab), "the second refusal")
        assert tab.acks == 1
        # To another control than the upload button: dropped unread.
        transfer = start_upload(tab, tab.find("δ [s]"), "x.toml", 10, 1)
        send_part(tab, tab.find("δ [s]"), transfer, 0, b"#" * 10)
        # A settings file within the limit, to the button: loaded and run.
        mine = fc.replace_paths(fc.load_preset("paper"), {"name": "mine",
                                                          "maneuver.delta": 0.2})
        content = fc.config_to_toml(mine).encode()
        transfer = start_upload(tab, button, "mine.toml", len(content), 1)
        send_part(tab, button, transfer, 0, content)
        expected_tf = tf_text(0.2)
        tab.wait_for(lambda: expected_tf in tab.text_containing("tf ="), "the uploaded run")
        assert tab.value(tab.find("Preset")) == "mine" and tab.acks == 2
        tab.send_update(button, {"value": {"name": "x", "content": b"x"}})  # not as a file
        tab.wait_for(lambda: "Upload settings: must be a file chosen with the button, got "
                     in status_line(tab), "the value refused")
        other.send_update(other.find("δ [s]"), {"value": "0.3"})  # the other tab goes on
        other.wait_for(lambda: tf_text(0.3) in other.text_containing("tf ="), "δ = 0.3")
        assert "Traceback" not in served.output()[log_from:]


def test_a_big_message_that_is_not_an_uploaded_part_closes_its_tab(served: Served) -> None:
    with running_tab(served.url) as tab, running_tab(served.url) as other:
        tab.send_update(tab.find("Run label"), {"value": "x" * (MAX_MESSAGE_BYTES + 1)})
        assert tab.closed.wait(WAIT_S)
        other.send_update(other.find("δ [s]"), {"value": "0.3"})
        other.wait_for(lambda: tf_text(0.3) in other.text_containing("tf ="), "δ = 0.3")


def test_a_tab_that_floods_the_server_is_closed_and_the_others_go_on(served: Served) -> None:
    with running_tab(served.url) as other, running_tab(served.url) as flooding:
        delta, log_from = flooding.find("δ [s]"), len(served.output())
        for i in range(MAX_BURST + 1000):
            try:
                flooding.send_update(delta, {"value": math.nan if i % 2 else "0.2"})
            except ConnectionClosed:
                break
        assert flooding.closed.wait(WAIT_S)
        wait_until(lambda: "more than 200 messages a second" in served.output()[log_from:],
                   "the line saying why the tab was closed")
        expected_tf = tf_text(0.3)
        other.send_update(other.find("δ [s]"), {"value": "0.3"})
        other.wait_for(lambda: expected_tf in other.text_containing("tf ="), "the run of δ = 0.3")
        time_slider = other.slider_below(TIME_LABEL)
        shown = other.value(time_slider)
        other.wait_for(lambda: other.value(time_slider) != shown, "the other tab playing")
        assert "Traceback" not in served.output()[log_from:]


def test_preset_names_that_are_paths_are_refused(served: Served) -> None:
    with running_tab(served.url) as tab:
        preset = tab.find("Preset")
        for name in ("../../x", "/etc/passwd", "../assets/presets/paper", "paper.toml"):
            tab.send_update(preset, {"value": name})
            tab.wait_for(lambda name=name: f"Preset: must be one of "
                         f"{', '.join(fc.preset_names())}, got {name!r}" in status_line(tab),
                         f"{name!r} refused")
            assert tab.value(preset) == "paper"
        tab.send_update(preset, {"value": "de-luca-siciliano-1991"})  # a shipped one loads
        tab.wait_for(lambda: "Simulated in" in status_line(tab), "the preset's run")


def test_a_session_refuses_a_preset_that_is_not_shipped() -> None:
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    with ThreadPoolExecutor(max_workers=1) as executor:
        session = Session(server, "paper", executor, PlaybackClock())
        try:
            session.presets.load_preset("../../etc/x")
            shown = html.unescape(session.controls.status.content)
            assert "preset: unknown preset '../../etc/x'; available: " in shown
            assert session.config == fc.load_preset("paper")
        finally:
            session.close()
            server.stop()


class Built:
    """Stands in for a Session in Tabs: records whether it was closed."""

    def __init__(self) -> None:
        self.closed = False

    def close(self) -> None:
        self.closed = True


def on_event_loop(coroutine: Coroutine[Any, Any, None]) -> None:
    """Run a coroutine to its end on an event loop of its own, as viser's loop would run it
    (in a thread: this one may have a loop running already, Playwright's)."""
    thread = threading.Thread(target=asyncio.run, args=(coroutine,))
    thread.start()
    thread.join(WAIT_S)


def test_a_tab_that_leaves_while_its_session_is_built_keeps_no_session() -> None:
    building, release = threading.Event(), threading.Event()
    built: list[Built] = []

    def new_session(client: object) -> Built:
        building.set()
        assert release.wait(WAIT_S)
        built.append(Built())
        return built[-1]

    tabs = Tabs(new_session)
    left, stays = SimpleNamespace(client_id=1), SimpleNamespace(client_id=2)
    on_event_loop(tabs.opened(left))
    builder = threading.Thread(target=tabs.build, args=(left,))
    builder.start()
    assert building.wait(WAIT_S)
    on_event_loop(tabs.closed(left))  # while its session is being built
    release.set()
    builder.join(WAIT_S)
    assert built[0].closed and tabs.sessions == {}
    on_event_loop(tabs.opened(stays))
    tabs.build(stays)
    assert not built[1].closed and tabs.open_count() == 1
    on_event_loop(tabs.closed(stays))
    assert built[1].closed and tabs.open_count() == 0
    gone = SimpleNamespace(client_id=3)  # left before its session was begun: none is built
    on_event_loop(tabs.opened(gone))
    on_event_loop(tabs.closed(gone))
    tabs.build(gone)
    assert len(built) == 2 and tabs.sessions == {}


def drop_during_setup(served: Served, wait: bool) -> None:
    """A tab that closes as soon as it has asked for a session (its camera pose sent), or if
    `wait`, once its session has begun sending its controls."""
    with ViserTab(served.url) as tab:
        if wait:
            tab.wait_for(lambda: bool(tab.elements), "the first control")


def open_count(served: Served, client_log_from: int) -> list[int]:
    return [int(n) for n in re.findall(r"tab \d+ (?:opened|closed) \((\d+) open\)",
                                       served.output()[client_log_from:])]


def warm_up(served: Served, one_round: Callable[[], None], rounds: int = 8) -> None:
    """Repeat `one_round` until a round adds no thread to the server: its thread pools (viser's
    alone grows to 32 threads, each with its own malloc arena) have their working size, so a
    baseline taken next counts what a tab leaves behind, not what the pools grow by."""
    for _ in range(rounds):
        before = served.status()["threads"]
        one_round()
        if served.status()["threads"] <= before:
            return
    raise AssertionError(f"the server's threads still grow after {rounds} rounds: "
                         f"{served.status()}")


def test_tabs_that_leave_during_setup_leave_no_session_and_no_memory(served: Served) -> None:
    """200 tabs that close while their sessions are being set up, twice: each time every
    session is closed after them, and the second 200 leave the server's memory where the
    first left it (what a tab left behind would grow both times)."""
    def tabs_leave(count: int) -> dict[str, int]:
        for i in range(count):
            drop_during_setup(served, wait=i % 2 == 1)
        # The tabs have left, but the server may not have closed the last one's session yet.
        wait_until(lambda: re.findall(r"(\d+) total\)", served.output())[-1:] == ["0"],
                   "the server to close every connection")
        log_from = len(served.output())
        with running_tab(served.url):  # the only session now open is this one's
            wait_until(lambda: open_count(served, log_from)[:1] == [1], "this tab's session")
        wait_until(lambda: open_count(served, log_from)[-1:] == [0], "every session closed")
        return served.status()

    warm_up(served, lambda: tabs_leave(50))
    log_start = len(served.output())
    first = tabs_leave(200)
    second = tabs_leave(200)
    print(f"200 tabs that left during setup, twice: {first} -> {second}")
    assert second["threads"] <= first["threads"] + 2, f"threads {first} -> {second}"
    assert second["rss_kb"] <= first["rss_kb"] * (1 + MEMORY_TOLERANCE), (first, second)
    assert "Traceback" not in served.output()[log_start:]


def test_downloads_release_their_recordings(served: Served) -> None:
    """50 downloads of a recording (2.5 MB each) after 3: a recording kept for each would
    raise the server's memory by 125 MB. They leave no thread behind and raise the process's
    high-water mark (VmHWM) by at most MEMORY_TOLERANCE over where the first 3 took it. (Its
    resident memory at one moment is no measure: the allocator returns freed memory when it
    will, so it was 193 MB once after the first 3 and 215 MB after the 50, below the 228 MB
    the first 3 had reached.)"""
    with running_tab(served.url) as tab:
        download = tab.find("Download recording (.rrd)")

        def one() -> None:
            done = tab.downloads
            tab.send_update(download, {"value": True})
            tab.wait_for(lambda: tab.downloads > done, "a download")

        for _ in range(3):
            one()
        baseline, log_start = served.status(), len(served.output())
        for _ in range(50):
            one()
        after = served.status()
    print(f"50 downloads: {baseline} -> {after}")
    assert "Traceback" not in served.output()[log_start:]
    assert after["threads"] <= baseline["threads"] + 2, f"threads {baseline} -> {after}"
    assert after["peak_kb"] <= baseline["peak_kb"] * (1 + MEMORY_TOLERANCE), (baseline, after)


def thread_count() -> int:
    return int(next(line.split()[1] for line in Path("/proc/self/status").read_text()
                    .splitlines() if line.startswith("Threads:")))


def test_runs_sent_to_the_rerun_viewer_release_their_recordings() -> None:
    from app.rerun_viewer import RerunOutput

    result = fc.simulate(fc.load_preset("paper"))
    output = RerunOutput("web")
    try:
        output.send(result)
        baseline = thread_count()
        for _ in range(20):
            output.send(result)
        assert thread_count() <= baseline + 2
    finally:
        output.close()


def test_serve_refuses_where_it_cannot_listen_at_once() -> None:
    refused = {
        ("--port", "70000"): "flexarm: error: --port: must be in [1, 65535], got 70000",
        ("--port", "-5"): "flexarm: error: --port: must be in [1, 65535], got -5",
        ("--host", "256.1.1.1"): "flexarm: error: --host: '256.1.1.1' is not a valid IP "
                                 "address",
    }
    started = {args: subprocess.Popen([str(FLEXARM), "serve", "--rerun", "off", *args],
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      stdin=subprocess.DEVNULL, text=True)
               for args in refused}  # side by side: each takes seconds to import
    for args, process in started.items():
        try:
            stdout, stderr = process.communicate(timeout=START_S)  # (it used to hang)
        finally:
            stop_process(process)
        assert (process.returncode, stdout, stderr) == (2, "", refused[args] + "\n"), args


def test_a_server_other_machines_reach_says_where_and_warns() -> None:
    assert startup_message("127.0.0.1", "127.0.0.1", 8080) == (
        "flexarm explorer: http://127.0.0.1:8080  (Ctrl-C to stop)")
    assert startup_message("localhost", "127.0.0.1", 8080).count("\n") == 0
    everywhere = startup_message("0.0.0.0", "0.0.0.0", 8080)
    assert f"http://{socket.gethostname()}:8080" in everywhere
    assert "http://0.0.0.0" not in everywhere
    assert "warning: the explorer has no authentication" in everywhere
    one = startup_message("192.168.1.5", "192.168.1.5", 8080).splitlines()
    assert one[0] == "flexarm explorer: http://192.168.1.5:8080  (Ctrl-C to stop)"
    assert "no authentication" in one[-1] and len(one) == 2
    assert "http://[fd00::5]:8080" in startup_message("fd00::5", "fd00::5", 8080)


def simulation_workers(served: Served) -> list[int]:
    """The server's simulation worker processes (not multiprocessing's resource tracker)."""
    pids = [int(c) for task in Path(f"/proc/{served.pid}/task").iterdir()
            for c in (task / "children").read_text().split()]
    return [pid for pid in pids
            if b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()]


def test_a_worker_killed_mid_run_costs_that_run_only(served: Served) -> None:
    with running_tab(served.url) as tab:
        metrics = tab.text_containing("tf =")
        tab.send_update(tab.find("Modes link 1"), {"value": "6"})
        # Its metrics, then the status after them (not the status of the run before).
        tab.wait_for(lambda: tab.text_containing("tf =") != metrics
                     and "Simulated in" in status_line(tab), "the six-mode run")
        workers = simulation_workers(served)
        assert workers, "the simulations run in worker processes"
        tab.send_update(tab.find("Settle time [s]"), {"value": "40"})  # a run of seconds
        busy = sum(cpu_ticks(pid) for pid in workers)
        tab.wait_for(lambda: sum(cpu_ticks(pid) for pid in workers) > busy + 20,
                     "a worker to be 0.2 s into the long run")
        for pid in workers:  # as the out-of-memory killer would
            os.kill(pid, signal.SIGKILL)
        tab.wait_for(lambda: "worker process running this simulation stopped" in status_line(tab),
                     "the tab to be told")
        tab.send_update(tab.find("Settle time [s]"), {"value": "2"})
        # on new workers, which start as the pool allows them to (seconds on a loaded machine)
        tab.wait_for(lambda: "Simulated in" in status_line(tab), "the next run",
                     START_TIMEOUT_S)
        assert not set(workers) & set(simulation_workers(served))  # replaced
    with running_tab(served.url):  # a new tab works too
        pass


def test_tabs_that_never_read_their_downloads_hold_one_each_and_free_it(served: Served) -> None:
    """Tabs that ask for download after download and read none of them: the server makes one
    for each, keeps only what it has not sent of it, refuses the others until it has left
    (once the tab reads again, its status says so), and frees it all when the tabs go. The
    server's peak memory over all of it stays within 100 MB of where it began."""
    with running_tab(served.url):
        pass
    wait_until(lambda: open_count(served, 0)[-1:] == [0], "every session closed")
    tabs = [running_tab(served.url) for _ in range(4)]
    try:
        buttons = [tab.find("Download recording (.rrd)") for tab in tabs]
        baseline = served.status()
        served.reset_peak()
        for tab in tabs:
            tab.stop_reading()
        for _ in range(20):
            for tab, button in zip(tabs, buttons, strict=True):
                tab.send_update(button, {"value": True})
        for tab in tabs:
            tab.reading.set()  # reads again: one recording, and the others refused
            tab.wait_for(lambda tab=tab: tab.downloads >= 1 and "Not downloaded: the last "
                         "download is still on its way" in status_line(tab), "the refusals")
    finally:
        for tab in tabs:
            tab.close()
    wait_until(lambda: open_count(served, 0)[-1:] == [0], "every session closed")
    after = served.status()
    print(f"4 tabs x 20 downloads, unread: {baseline} -> {after}")
    grown = after["peak_kb"] - baseline["rss_kb"]
    assert grown < 100_000, f"the server grew by {grown / 1e3:.0f} MB at its peak"
    assert after["rss_kb"] <= baseline["rss_kb"] * (1 + MEMORY_TOLERANCE), (baseline, after)


@pytest.mark.parametrize("origin", ["http://evil.example", "null", "file://",
                                    "http://127.0.0.1:1"])
def test_a_page_of_another_origin_cannot_open_a_tab(served: Served, origin: str) -> None:
    """A web page elsewhere (in the instructor's own browser, say) that opens the explorer's
    websocket is closed before it gets a session; the explorer's own page is let in."""
    log_from = len(served.output())
    tab = ViserTab(served.url, camera=False, origin=origin)
    try:
        with contextlib.suppress(ConnectionClosed):  # (it may be closed already)
            tab.send(CAMERA)  # asks for a session
        tab.wait_for(tab.closed.is_set, "the cross-origin tab to be closed")
        assert "a page of another origin" in served.output()[log_from:]
        assert not tab.elements  # no session: no controls were sent
    finally:
        tab.close()
    with ViserTab(served.url, origin=served.url) as own:  # the explorer's own page
        own.wait_for(lambda: "Simulated in" in status_line(own), "the first run")


def test_tabs_over_the_limit_of_an_address_are_told_and_others_served(tmp_path) -> None:
    with serve_flexarm("--tabs-per-address", "2", log=tmp_path / "serve.log") as served:
        first = [ViserTab(served.url, source="127.0.0.3") for _ in range(2)]
        try:
            for tab in first:
                tab.wait_for(lambda tab=tab: "Simulated in" in status_line(tab), "a first run")
            with ViserTab(served.url, source="127.0.0.3") as third:
                third.wait_for(lambda: bool(third.text_containing("This tab has no session")),
                               "the refused tab's message")
                assert "127.0.0.3" in third.text_containing("This tab has no session")
                assert not third.inputs()  # no controls: nothing to run
            with ViserTab(served.url, source="127.0.0.4") as elsewhere:
                elsewhere.wait_for(lambda: "Simulated in" in status_line(elsewhere),
                                   "another address's run")
            extra = [ViserTab(served.url, camera=False, source="127.0.0.3") for _ in range(3)]
            try:  # beyond twice the limit a connection is closed at once
                extra[-1].wait_for(extra[-1].closed.is_set, "the connection to be closed")
                assert "127.0.0.3 has 4 tabs open already" in served.output()
            finally:
                for tab in extra:
                    tab.close()
        finally:
            for tab in first:
                tab.close()


def test_floods_from_the_tabs_of_one_address_leave_others_their_share(served: Served) -> None:
    """Five tabs of one address change δ 150 times a second each (within one tab's limit,
    over the address's): they are closed, one by one, while the address sends too much, and a
    tab of another address keeps seeing its changes' results within a second."""
    victim = ViserTab(served.url, source="127.0.0.6")
    flooders = [ViserTab(served.url, source="127.0.0.5") for _ in range(5)]
    try:
        victim.wait_for(lambda: "Simulated in" in status_line(victim), "the victim's first run")
        boxes = [tab.find("δ [s]") for tab in flooders]
        stop = threading.Event()

        def flood(tab: ViserTab, box: str) -> None:
            k = 0
            while not stop.is_set() and not tab.closed.is_set():
                k += 1
                try:
                    tab.send_update(box, {"value": f"{0.1 + 0.001 * (k % 100):g}"})
                except ConnectionClosed:
                    return
                stop.wait(1 / 150)

        threads = [threading.Thread(target=flood, args=pair, daemon=True)
                   for pair in zip(flooders, boxes, strict=True)]
        for thread in threads:
            thread.start()
        wait_until(lambda: any(tab.closed.is_set() for tab in flooders), "a flood closed")
        latencies = []  # while the others flood on
        delta = victim.find("δ [s]")
        for value in (0.15, 0.2, 0.25, 0.3, 0.35):
            expected, started = tf_text(value), time.monotonic()
            victim.send_update(delta, {"value": str(value)})
            victim.wait_for(lambda expected=expected: expected in victim.text_containing("tf ="),
                            f"the victim's run of δ = {value}")
            latencies.append(time.monotonic() - started)
        stop.set()
        for thread in threads:
            thread.join(WAIT_S)
        print(f"victim latencies under the flood: {[f'{t:.3f}' for t in latencies]}")
        assert sorted(latencies)[len(latencies) // 2] < 1.0
        assert "the tabs of 127.0.0.5 sent more than" in served.output()
        assert not victim.closed.is_set()
    finally:
        for tab in (victim, *flooders):
            tab.close()


def test_closed_tabs_free_their_results(served: Served) -> None:
    """Rounds of tabs each holding a run of 200,000 samples (as many as a run may have), then
    leaving: most of what they held is freed once they have gone (one tab's run may stay until
    the next tab comes), and round after round the memory does not grow."""
    big = fc.replace_paths(fc.load_preset("paper"), {"name": "big", "simulation.settle": 18.0,
                                                     "simulation.sample_rate": 10_000.0})
    assert fc.run_budget(big).n_samples >= 190_000
    content = fc.config_to_toml(big).encode()
    with running_tab(served.url):
        pass
    wait_until(lambda: open_count(served, 0)[-1:] == [0], "every session closed")
    baseline, left = served.status()["rss_kb"], []
    for _ in range(3):
        tabs = [running_tab(served.url) for _ in range(4)]
        try:
            for tab in tabs:
                button = tab.find("Upload settings", inputs_only=False)
                send_part(tab, button, start_upload(tab, button, "big.toml", len(content), 1),
                          0, content)
            for tab in tabs:  # the big run on screen: its 19 s on the time slider
                slider = tab.slider_below(TIME_LABEL)
                tab.wait_for(lambda tab=tab, slider=slider: tab.prop(slider, "max") > 19.0,
                             "the big run")
            holding = served.status()["rss_kb"]
        finally:
            for tab in tabs:
                tab.close()
        wait_until(lambda: open_count(served, 0)[-1:] == [0], "every session closed")
        assert holding - baseline > 150_000  # they did hold their runs (55 MB each)
        freed = baseline + 0.4 * (holding - baseline)
        wait_until(lambda freed=freed: served.status()["rss_kb"] <= freed,
                   f"the memory of the tabs that left freed ({holding} kB held)")
        left.append(served.status()["rss_kb"])
    print(f"4 tabs holding 200k samples, 3 times: {baseline} kB -> {left}")
    one_run = (holding - baseline) / 4
    assert left[-1] <= left[0] + one_run  # not another round's worth each round


def test_a_shared_explorer_gives_students_its_address_as_a_qr_code(tmp_path) -> None:
    """`serve` prints the address students open as a QR code after its startup message, and
    any tab shows the same, large, to project."""
    message = class_address_message("http://192.0.2.10:8080")  # TEST-NET: never reached
    expected = io.StringIO()
    segno.make("http://192.0.2.10:8080", error="m").terminal(out=expected, compact=True)
    assert expected.getvalue().rstrip("\n") in message
    with serve_flexarm(host="0.0.0.0", log=tmp_path / "serve.log") as served:
        # (the rest of the startup message may follow the address by a moment)
        wait_until(lambda: "Students open " in served.output(), "the class address message")
        first = re.search(r"flexarm explorer: (http://\S+)", served.output())
        assert first is not None and "Students open " + first[1] in served.output()
        with running_tab(served.url) as tab:
            tab.send_update(tab.find("Class address (QR)"), {"value": True})
            tab.wait_for(lambda: "<svg" in tab.text_containing(first[1]), "the QR code")


def test_a_loopback_explorer_shows_no_class_address(served: Served) -> None:
    assert "Students open" not in served.output()
    with running_tab(served.url) as tab:
        assert tab.uuid_of("Class address (QR)") is None


COSTLIEST_REAL_ARM = {"Elbow backlash [deg]": 2.0, "Rate noise [deg/s]": 10.0,
                      "Shoulder limit [N·m]": 1.2, "Elbow limit [N·m]": 0.3}


def test_tabs_sweeping_the_costliest_runs_leave_a_paper_tab_its_turn(served: Served) -> None:
    """Two tabs make the arm as real (and costly) as it gets and sweep it, 50 runs after 50
    runs: their runs are heavy and never take the last free worker, and tabs take turns, so a
    tab of the paper preset keeps seeing its changes' results within a second."""
    attackers = [ViserTab(served.url, source=f"127.0.0.{7 + k}") for k in range(2)]
    victim = ViserTab(served.url, source="127.0.0.9")
    try:
        for tab in (*attackers, victim):
            tab.wait_for(lambda tab=tab: "Simulated in" in status_line(tab), "a first run")
        for tab in attackers:
            for label, value in COSTLIEST_REAL_ARM.items():
                tab.send_update(tab.find(label), {"value": str(value)})  # typed
            tab.send_update(tab.find("Number of runs"), {"value": "50"})
            tab.send_update(tab.find("Run sweep"), {"value": True})
        for tab in attackers:
            tab.wait_for(lambda tab=tab: "sweep: " in status_line(tab), "the sweeps under way")
        latencies, delta = [], victim.find("δ [s]")
        for value in (0.15, 0.2, 0.25, 0.3, 0.35):
            expected, started = tf_text(value), time.monotonic()
            victim.send_update(delta, {"value": str(value)})
            victim.wait_for(lambda expected=expected: expected in victim.text_containing("tf ="),
                            f"the paper tab's run of δ = {value}")
            latencies.append(time.monotonic() - started)
        print(f"paper tab latencies beside two costly sweeps: {[f'{t:.3f}' for t in latencies]}")
        statuses = [status_line(tab) for tab in attackers]
        assert all("sweep: " in s for s in statuses), statuses  # still sweeping meanwhile
        assert sorted(latencies)[len(latencies) // 2] < 1.0
    finally:
        for tab in (victim, *attackers):
            tab.close()


def test_a_tabs_messages_are_acted_on_in_the_order_it_sent_them(served: Served) -> None:
    """A δ typed and at once "Download settings (.toml)": the file has the δ typed, the click
    being acted on after the number, as they were sent. (viser runs each callback as soon as
    a thread of its pool is free: the click's could otherwise run before the number's.)"""
    files: dict[str, list[bytes]] = {}

    def keep_parts(message: dict[str, Any]) -> None:
        if message.get("type") == "FileTransferPart":
            files.setdefault(message["transfer_uuid"], []).append(message["content"])

    with ViserTab(served.url, on_message=keep_parts) as tab:
        tab.wait_for(lambda: "Simulated in" in status_line(tab), "the first run")
        delta, download = tab.find("δ [s]"), tab.find("Download settings (.toml)")
        for count, value in enumerate(("0.25", "0.3", "0.35", "0.2"), start=1):
            tab.send_update(delta, {"value": value})
            tab.send_update(download, {"value": True})
            tab.wait_for(lambda count=count: tab.downloads == count, f"settings file {count}")
            settings = b"".join(list(files.values())[-1]).decode()  # the newest file
            assert f"delta = {value}\n" in settings, settings


def test_a_value_typed_right_after_a_reset_is_the_one_taken(served: Served) -> None:
    """"Reset to preset" (which sets every control) and at once a δ typed: the δ runs and its
    box shows it, the reset having set the box meanwhile (even in the tab, the reset's value
    crossing the one typed) without undoing what was typed."""
    with running_tab(served.url) as tab:
        delta, reset = tab.find("δ [s]"), tab.find("Reset to preset")
        for value in (0.25, 0.3, 0.2):
            tab.send_update(reset, {"value": True})
            tab.send_update(delta, {"value": str(value)})
            tab.wait_for(lambda value=value: tf_text(value) in tab.text_containing("tf ="),
                         f"the run of δ = {value}, typed after the reset")
            tab.wait_for(lambda: "Simulated in" in status_line(tab), "the run's status")
            tab.wait_for(lambda value=value: tab.value(delta) == str(value),
                         f"the box showing δ = {value}")


def spelled_number(text: str) -> float | None:
    """The number a person means by `text`, by Python's own float() (a comma read as the
    decimal point): None for text that is no plain decimal number (letters, two separators,
    float()'s "inf", "nan" and "1_000", a number beyond a double)."""
    typed = text.strip()
    if not re.fullmatch(r"[0-9.,eE+-]+", typed) or typed.count(".") + typed.count(",") > 1:
        return None
    try:
        value = float(typed.replace(",", "."))
    except ValueError:
        return None
    return value if math.isfinite(value) else None


TYPED = st.one_of(
    st.floats(0.0, 50.0).flatmap(lambda x: st.sampled_from(
        [repr(x), f"{x:e}", f"{x:E}", f"{x:.3f}".replace(".", ","), f" {x:g} ", f"+{x:.2e}"])),
    st.text(alphabet="0123456789.,eE+- x", max_size=7))


@settings(max_examples=30, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=TYPED)
def test_text_typed_into_a_number_box_runs_as_the_number_it_spells_or_is_refused(
        served: Served, text: str) -> None:
    """Through the websocket, as a browser sends what is typed into g11's box: the value
    the server then holds (its slider shows it) is the number the text spells, or the text is
    refused with g11's message and the value stays what it was; never another number."""
    with running_tab(served.url) as tab:
        box = tab.find("g11 [N·m/rad]")
        slider = next(uuid_ for uuid_, element in tab.inputs().items()
                      if element["type"] == "GuiSliderMessage"
                      and element["props"]["hint"] == tab.prop(box, "hint"))
        before = tab.value(slider)
        tab.send_update(box, {"value": text})
        spelled = spelled_number(text)
        allowed = spelled is not None and _config_error(fc.load_preset("paper"), spelled) is None
        if allowed and spelled != before:
            tab.wait_for(lambda: tab.value(slider) == spelled, f"g11 = {spelled} from {text!r}")
        elif not allowed:
            tab.wait_for(lambda: "controller.g11: " in status_line(tab), f"{text!r} refused")
            assert tab.value(slider) == before
            tab.wait_for(lambda: spelled_number(tab.value(box)) == before,
                         "the box showing the value in effect")


def _config_error(config: fc.Config, g11: float) -> fc.ConfigError | None:
    try:
        fc.replace_path(config, "controller.g11", g11)
    except fc.ConfigError as exc:
        return exc
    return None
