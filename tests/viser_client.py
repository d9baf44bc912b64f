"""A browser tab without a browser: the one client of viser's websocket protocol, for the tests
that play a well-behaved or a hostile tab against `flexarm serve` and for the benchmarks that
play a class of them (bench/bench_sessions.py, bench/soak.py).

It lives here, beside the tests' other helpers, because pytest already puts tests/ on sys.path
(the tests import it by name, as they import waiting.py and serving.py); the benchmarks are
scripts in bench/ and put tests/ on their own sys.path to import the same modules. Neither is
installed with the app: they are how its tests and benchmarks drive it.

The protocol (viser/infra/_infra.py, _messages.py): a client sends each message as a msgpack
map with its class name under "type" and its fields by name; the server sends frames of
[8-byte length of the msgpack][8-byte length of the zstd-compressed msgpack][compressed
msgpack][binary buffers], where the msgpack is {"messages": [...], ...}. A tab counts as
connected (the server builds its session) once it has sent its first camera pose.

A tab receives on a thread of its own, so a test can block on it (`wait_for`) and asyncio code
can await it (`until`) while other tabs or a browser go on in the same event loop.
"""

from __future__ import annotations

import asyncio
import html
import re
import threading
from collections.abc import Callable
from typing import Any

import msgspec
import viser
import websockets.sync.client
import zstandard
from waiting import WAIT_S, wait_until
from websockets.exceptions import ConnectionClosed

CAMERA = {"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0],
          "position": [0.0, -1.0, 1.0], "fov": 1.0, "near": 0.01, "far": 100.0,
          "image_height": 600, "image_width": 800, "look_at": [0.0, 0.0, 0.0],
          "up_direction": [0.0, 0.0, 1.0]}


def decode_frame(frame: bytes) -> list[dict[str, Any]]:
    """The messages of one frame the server sent (binary buffers left as placeholders)."""
    size = int.from_bytes(frame[0:8], "little")
    compressed = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + compressed],
                                                    max_output_size=size)
    return msgspec.msgpack.decode(inner)["messages"]


class ViserTab:
    """One connected tab: the GUI elements the server created for it, kept up to date.

    `elements` maps each GUI element's uuid to {"type": message type, "value": ..., "props":
    {...}} (the value the server or, since, the tab itself last set); `received` counts the
    messages the server sent, `value_updates` the new values it sent for each control (by
    uuid: the time slider's are the playback frames), `downloads` the files it sent whole,
    `acks` its acknowledgements of uploaded parts, `close_error` why the connection ended if
    it did not end normally. Use as a context manager, or call `close()`."""

    def __init__(self, url: str, camera: bool = True,
                 on_message: Callable[[dict[str, Any]], None] | None = None,
                 origin: str | None = None, source: str | None = None) -> None:
        """Connect to a server at http(s)://host:port; send a camera pose (so the server builds
        the tab's session) unless `camera` is False. `on_message` sees each message the server
        sends, on the receiving thread, after the tab has taken it in. `origin` is the Origin
        header a browser sends (the page's origin; none by default, as a script sends), and
        `source` the address to connect from (another loopback address, say: 127.0.0.2)."""
        ws_url = url.replace("http://", "ws://", 1).replace("https://", "wss://", 1)
        self.ws = websockets.sync.client.connect(
            ws_url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None,
            open_timeout=WAIT_S, origin=origin,  # type: ignore[arg-type]
            ping_interval=None,  # as a browser: it answers the server's pings, sends none
            **({} if source is None else {"source_address": (source, 0)}))
        self.reading = threading.Event()  # cleared: the tab stops reading (`stop_reading`)
        self.reading.set()
        self.on_message = on_message
        self.elements: dict[str, dict[str, Any]] = {}
        self.frames = 0  # frames that have come, read or not (`stop_reading`)
        self.received = 0
        self.value_updates: dict[str, int] = {}
        self.downloads = 0
        self.acks = 0
        self.transfers: dict[str, list[int]] = {}  # download uuid -> [bytes expected, received]
        self.close_error: str | None = None
        self.closed = threading.Event()
        self.lock = threading.Lock()
        self.waiters: list[tuple[asyncio.AbstractEventLoop, asyncio.Event]] = []  # `until`s
        self.thread = threading.Thread(target=self._receive, name="viser-tab", daemon=True)
        self.thread.start()
        if camera:
            self.send(CAMERA)

    def __enter__(self) -> ViserTab:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.reading.set()  # (a tab that stopped reading leaves all the same)
        self.ws.close()
        self.thread.join(WAIT_S)

    def send(self, message: dict[str, Any]) -> None:
        """Send one message: a dict with "type" (a viser message class name) and its fields."""
        self.ws.send(msgspec.msgpack.encode(message))

    def send_update(self, uuid: str, updates: dict[str, Any]) -> None:
        """A GuiUpdateMessage, what a browser sends when a control changes; the control holds
        the new value, as a browser's does, until the server sends it another."""
        with self.lock:
            if uuid in self.elements and "value" in updates:
                self.elements[uuid]["value"] = updates["value"]
        self.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": updates})

    def stop_reading(self) -> None:
        """From the next frame on, read nothing the server sends (as a stalled or hostile tab
        does: the server's writes to it back up); sending still works."""
        self.reading.clear()

    def _receive(self) -> None:
        try:
            for frame in self.ws:  # ends quietly when the connection closes normally
                self.frames += 1
                self.reading.wait()
                if isinstance(frame, bytes):
                    for message in decode_frame(frame):
                        self._apply(message)
                        if self.on_message is not None:
                            self.on_message(message)
                    self._wake()
        except ConnectionClosed as exc:
            self.close_error = f"connection closed: {exc}"
        finally:
            self.closed.set()
            self._wake()

    def _wake(self) -> None:
        """Let every `until` check its condition again."""
        with self.lock:
            waiters = list(self.waiters)
        for loop, changed in waiters:
            loop.call_soon_threadsafe(changed.set)

    def _apply(self, message: dict[str, Any]) -> None:
        kind = message.get("type", "")
        with self.lock:
            self.received += 1
            if kind.startswith("Gui") and "props" in message and "uuid" in message:
                self.elements[message["uuid"]] = {"type": kind, "value": message.get("value"),
                                                  "input": "value" in message,
                                                  "props": dict(message["props"])}
            elif kind == "GuiUpdateMessage" and message["uuid"] in self.elements:
                element = self.elements[message["uuid"]]
                for name, value in message["updates"].items():
                    if name == "value":
                        element["value"] = value
                        self.value_updates[message["uuid"]] = (
                            self.value_updates.get(message["uuid"], 0) + 1)
                    else:
                        element["props"][name] = value
            elif kind == "GuiRemoveMessage":
                self.elements.pop(message["uuid"], None)
            elif kind == "FileTransferStartDownload":
                self.transfers[message["transfer_uuid"]] = [message["size_bytes"], 0]
            elif kind == "FileTransferPart" and message["transfer_uuid"] in self.transfers:
                transfer = self.transfers[message["transfer_uuid"]]
                transfer[1] += len(message["content"])
                if transfer[1] >= transfer[0]:
                    del self.transfers[message["transfer_uuid"]]
                    self.downloads += 1
            elif kind == "FileTransferPartAck":
                self.acks += 1

    def wait_for(self, condition: Callable[[], bool], what: str,
                 timeout_s: float = WAIT_S) -> None:
        """Until `condition()` holds; AssertionError naming `what` if the time runs out."""
        wait_until(condition, what, timeout_s)

    async def until(self, condition: Callable[[], bool], timeout_s: float = WAIT_S) -> bool:
        """For asyncio code: True once `condition()` holds, checked now and after each frame
        the server sends (a condition of this tab's state, then: it is not polled); False if
        timeout_s pass first."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        changed = asyncio.Event()
        with self.lock:
            self.waiters.append((loop, changed))
        try:
            while not condition():
                remaining = deadline - loop.time()
                if remaining <= 0:
                    return False
                try:
                    await asyncio.wait_for(changed.wait(), remaining)
                except TimeoutError:
                    return condition()
                changed.clear()  # (set after the state changed: the check below sees it)
            return True
        finally:
            with self.lock:
                self.waiters.remove((loop, changed))

    def uuid_of(self, label: str, inputs_only: bool = True) -> str | None:
        """The uuid of the control with this label, None if the server has not sent one; of
        any element with it (an upload button, say: it has no value) unless `inputs_only`."""
        with self.lock:
            return next((uuid for uuid, e in self.elements.items()
                         if (e["input"] or not inputs_only)
                         and e["props"].get("label") == label), None)

    def find(self, label: str, inputs_only: bool = True) -> str:
        """The uuid of the control with this label (waits until the server has sent it); of
        any element with it unless `inputs_only`."""
        found: list[str | None] = [None]

        def present() -> bool:
            found[0] = self.uuid_of(label, inputs_only)
            return found[0] is not None

        self.wait_for(present, f"a control labelled {label!r}")
        return str(found[0])

    def slider_below(self, label: str) -> str:
        """The uuid of the slider below the text box labelled `label` (a number is typed into
        the box or dragged on the slider): the first slider the server sent after the box
        (waits until it has)."""
        found: list[str | None] = [None]

        def present() -> bool:
            with self.lock:
                after = False
                for uuid, element in self.elements.items():
                    if element["input"] and element["props"].get("label") == label:
                        after = True
                    elif after and element["type"] == "GuiSliderMessage":
                        found[0] = uuid
                        return True
            return False

        self.wait_for(present, f"the slider below {label!r}")
        return str(found[0])

    def inputs(self) -> dict[str, dict[str, Any]]:
        """Every control (an element with a value: inputs and buttons), by uuid (a snapshot)."""
        with self.lock:
            return {uuid: {**e, "props": dict(e["props"])} for uuid, e in self.elements.items()
                    if e["input"]}

    def text_containing(self, marker: str) -> str:
        """The content of the first HTML or Markdown element whose content contains `marker`
        ("" if none)."""
        with self.lock:
            for e in self.elements.values():
                for name in ("content", "_markdown"):  # HTML, Markdown
                    content = e["props"].get(name)
                    if isinstance(content, str) and marker in content:
                        return content
        return ""

    def value(self, uuid: str) -> Any:
        with self.lock:
            return self.elements[uuid]["value"]

    def prop(self, uuid: str, name: str) -> Any:
        """One property of an element as the server last sent it (None if it sent none)."""
        with self.lock:
            return self.elements[uuid]["props"].get(name)


def status_line(tab: ViserTab) -> str:
    """The text of the explorer's status line in this tab (tags dropped, entities decoded)."""
    return html.unescape(re.sub(r"<[^>]+>", "", tab.text_containing("flexarm-status")))


def running_tab(url: str) -> ViserTab:
    """A tab on the explorer at `url` once its session has finished its first run."""
    tab = ViserTab(url)
    tab.wait_for(lambda: "Simulated in" in status_line(tab), "the first run")
    return tab
