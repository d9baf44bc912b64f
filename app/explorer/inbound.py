"""What a tab may send the explorer, checked before viser acts on it.

viser hands every message a websocket sends to the handlers registered for its type, any of
its hundred-odd message types (uploads to any control among them), and its GUI handler sets
whatever property of a control a message names, casting the value as it goes (a NaN, a string
or a list for a number reaches the explorer, or raises inside viser). A tab of the explorer
sends only camera poses, new control values and the file of its one upload button, so:

- `guard_server` lets only those message types through, each no bigger than
  MAX_MESSAGE_BYTES (a part of an uploaded file no bigger than MAX_UPLOAD_MESSAGE_BYTES: the
  browser sends a file in parts of UPLOAD_PART_BYTES), of a control update only its "value"
  (the one property viser's browser client sends), and of an upload only messages whose
  fields have their types; everything else, share-link requests among it, is dropped unread.
  A connection that sends more than MAX_MESSAGES_PER_S (a browser sends tens a second) is
  closed, and so is one of an address whose tabs together send more than
  ADDRESS_MESSAGES_PER_S: a flood would take the server's time from every other tab.
- a websocket opened by a web page of another origin than the explorer's own (the Host the
  tab reached it at) or one allowed (`serve --allow-origin`) is closed before it is read (any
  site the instructor visits could otherwise open tabs through the instructor's browser), and
  so is one from an address with twice `serve --tabs-per-address` connections already.
- `screen_values` asks the owner of a set of controls whether each new value is one the
  control can take, before viser casts or stores it; a refused value never reaches viser.
- `UploadGate` lets an upload reach viser only for one upload button of a tab, only with a
  declared size within a limit, and only parts of that transfer within its declared size:
  what viser buffers for a tab is never more than the limit. Uploads are otherwise dropped.
- A connection that sends what viser cannot decode is closed by viser, and one that closes
  before its websocket opens is dropped; the traceback websockets logs for each becomes one
  line (`log_connection_failures_in_one_line`).

They replace viser 1.1's own handlers in place (its private `_incoming_handlers` and
`_handle_incoming_message`) and wrap the `recv` of each connection: if a viser upgrade moves
them, they raise when the server or a session starts, or tests/test_hostile.py fails.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Awaitable, Callable, Sequence
from typing import Any, Literal
from urllib.parse import urlsplit

import msgspec
import viser
from viser import _messages
from viser.infra import WebsockClientConnection, WebsockMessageHandler
from websockets.asyncio.server import ServerConnection

from .tab_callbacks import carry

MAX_MESSAGE_BYTES = 64 * 1024  # a tab's messages are a few hundred bytes; a bigger one closes it
UPLOAD_PART_BYTES = 512 * 1024  # viser's browser client sends an uploaded file in such parts
MAX_UPLOAD_MESSAGE_BYTES = UPLOAD_PART_BYTES + 4096  # a part with its fields; a bigger one closes
MAX_UPLOAD_PARTS = 64  # parts of one uploaded file at most (a browser sends one per 512 KiB)
# viser's client sends at most 50 camera poses and 20 control values a second (throttled) and
# a click per click: a connection over this rate, on average or in a burst, is closed.
MAX_MESSAGES_PER_S = 200
MAX_BURST = 400
# The tabs of one address together (a student's, or a flood from several): over this, the tab
# that sent the message is closed. A class behind one address (a proxy) stays far below it.
ADDRESS_MESSAGES_PER_S = 400
ADDRESS_BURST = 800
TABS_PER_ADDRESS = 8  # tabs with a session from one address (serve --tabs-per-address)
CLOSE_POLICY_VIOLATION = 1008  # the websocket close codes
CLOSE_MESSAGE_TOO_BIG = 1009
CAMERA_VECTORS = {"wxyz": 4, "position": 3, "look_at": 3, "up_direction": 3}
CAMERA_NUMBERS = ("fov", "near", "far", "image_height", "image_width")

Accepts = Callable[[viser.GuiInputHandle, Any], bool]
Refused = Callable[[viser.GuiInputHandle, Any], None]


def guard_server(server: viser.ViserServer, allowed_origins: Sequence[str] = (),
                 tabs_per_address: int = TABS_PER_ADDRESS) -> None:
    """From now on, let only camera poses and control values from tabs reach viser's handlers
    (see the module's docstring), only from pages of the explorer's own origin (the Host a tab
    reached it at) or of `allowed_origins` (behind a proxy, say), and at most
    2 x `tabs_per_address` connections from one address (server.Tabs gives sessions to at most
    `tabs_per_address`). Tabs connected before are disconnected (browsers reconnect)."""
    websock = server._websock_server
    closing: set[int] = set()  # connections refused, or being closed for sending too much
    per_address: dict[str, MessageRate] = {}  # the messages of every tab of an address

    async def admitted(client_id: int) -> bool:
        return client_id not in closing

    # The server's own GUI and scene (with no upload button: uploads are for a tab's own).
    _admit_only_tab_messages(websock, admitted, uploads=False)

    async def close(client_id: int, socket: ServerConnection, why: str) -> None:
        if client_id not in closing:
            closing.add(client_id)
            print(f"flexarm explorer: closed tab {client_id}: {why}", flush=True)
            await socket.close(CLOSE_POLICY_VIOLATION, why[:120])

    async def guard_connection(connection: WebsockClientConnection) -> None:
        """Runs as a tab connects, before its first message is read."""
        client_id = connection.client_id
        socket = websock._live_connections[client_id]
        socket.protocol.max_message_size = MAX_UPLOAD_MESSAGE_BYTES
        socket.recv = _small_unless_upload_part(socket)  # type: ignore[method-assign]
        rate, address = MessageRate(), client_address(socket)
        shared = per_address.setdefault(address, MessageRate(ADDRESS_MESSAGES_PER_S,
                                                             ADDRESS_BURST, latches=False))
        headers = socket.request.headers if socket.request is not None else {}
        origin = headers.get("Origin")
        tabs = sum(client_address(s) == address for s in websock._live_connections.values())

        async def within_rate(client_id: int) -> bool:
            if rate.allows() and shared.allows():
                return True
            await close(client_id, socket, (
                f"more than {MAX_MESSAGES_PER_S} messages a second" if rate.exceeded else
                f"the tabs of {address} sent more than {ADDRESS_MESSAGES_PER_S} messages a "
                "second"))
            return False

        _admit_only_tab_messages(connection, within_rate, uploads=True)
        if not same_origin(origin, headers.get("Host"), allowed_origins):
            await close(client_id, socket, f"a page of another origin ({origin!r}) opened it")
        elif tabs > 2 * tabs_per_address:
            await close(client_id, socket, f"{address} has {tabs - 1} tabs open already")

    async def forget(connection: WebsockClientConnection) -> None:
        closing.discard(connection.client_id)
        live = {client_address(s) for s in websock._live_connections.values()}
        for address in set(per_address) - live:
            del per_address[address]

    websock.on_client_connect(guard_connection)
    websock.on_client_disconnect(forget)
    websock.disconnect_all_clients()


def client_address(socket: ServerConnection) -> str:
    """The address a connection comes from ("127.0.0.1", "::1")."""
    address = socket.remote_address
    return str(address[0]) if address else "unknown"


def same_origin(origin: str | None, host: str | None, allowed: Sequence[str] = ()) -> bool:
    """Whether a websocket may open: sent without an Origin (not from a web page: a script, a
    test's client), or from a page of the explorer's own origin (its Origin names the Host the
    request was sent to) or of one of `allowed` (exact origins, "https://flexarm.example.org").
    A page elsewhere (another site, a file: or sandboxed page, whose Origin is "null") is
    refused: it could open tabs in a visitor's browser and use the explorer through it."""
    if origin is None or origin in allowed:
        return True
    parts = urlsplit(origin)
    return (parts.scheme in ("http", "https") and host is not None
            and parts.netloc.lower() == host.lower())


class MessageRate:
    """Messages against a rate on average and a burst at once (a token bucket): by default a
    tab's, MAX_MESSAGES_PER_S and MAX_BURST. If it `latches`, once over, always over."""

    def __init__(self, per_s: float = MAX_MESSAGES_PER_S, burst: float = MAX_BURST,
                 latches: bool = True) -> None:
        self.per_s, self.burst, self.latches = per_s, burst, latches
        self.allowance = float(burst)  # messages it may send now
        self.last = time.monotonic()
        self.exceeded = False

    def allows(self) -> bool:
        """Count one more message: is it within the rate?"""
        now = time.monotonic()
        self.allowance = min(self.burst, self.allowance + (now - self.last) * self.per_s)
        self.last = now
        if self.exceeded and self.latches:
            return False
        self.exceeded = self.allowance < 1.0
        if not self.exceeded:
            self.allowance -= 1
        return not self.exceeded


def log_connection_failures_in_one_line() -> None:
    """From now on, each failed connection is logged as one line (`OneLineConnectionFailures`);
    call it before the server starts listening."""
    logging.getLogger("websockets.server").addFilter(ONE_LINE_CONNECTION_FAILURES)


CONNECTION_FAILURES = {  # what websockets logs -> what it means here
    "opening handshake failed": "dropped a connection that did not open a websocket",
    "connection handler failed": "closed a connection that sent an unreadable message",
}


class OneLineConnectionFailures(logging.Filter):
    """websockets logs a traceback whenever a connection fails: before its websocket opened
    (a port scan, a health check, anything that is not a browser) or in viser's handler (which
    means the tab sent something viser could not decode). Anyone can cause either at will: the
    record becomes one line naming the error."""

    def filter(self, record: logging.LogRecord) -> bool:
        what = CONNECTION_FAILURES.get(record.msg) if record.exc_info else None
        if what is not None and record.exc_info is not None:
            error = record.exc_info[1]
            record.msg = f"flexarm explorer: {what} (%s: %.100s)"
            record.args = (type(error).__name__, error)
            record.exc_info, record.exc_text = None, None
        return True


ONE_LINE_CONNECTION_FAILURES = OneLineConnectionFailures()


class UploadPart(msgspec.Struct, forbid_unknown_fields=True):
    """A part of an uploaded file as a tab sends it (viser's FileTransferPart)."""

    type: Literal["FileTransferPart"]
    source_component_uuid: str
    transfer_uuid: str
    part_index: int
    content: bytes


def is_upload_part(raw: object) -> bool:
    """Whether a message as received is a part of an uploaded file, and nothing else (told
    without decoding anything else: msgspec stops at the first field that does not fit)."""
    try:
        msgspec.msgpack.decode(raw, type=UploadPart)  # type: ignore[call-overload]
    except (msgspec.DecodeError, TypeError):
        return False
    return True


def _small_unless_upload_part(socket: ServerConnection) -> Callable[..., Awaitable[Any]]:
    """The connection's `recv`, closing the connection on a message over MAX_MESSAGE_BYTES
    that is not a part of an uploaded file (the connection's own limit is the part's,
    MAX_UPLOAD_MESSAGE_BYTES, and websockets closes it beyond that)."""
    receive = socket.recv

    async def recv(*args: Any, **kwargs: Any) -> Any:
        raw = await receive(*args, **kwargs)
        if len(raw) > MAX_MESSAGE_BYTES and not is_upload_part(raw):
            await socket.close(CLOSE_MESSAGE_TOO_BIG, "message too big")
            return await receive(*args, **kwargs)  # raises ConnectionClosed
        return raw

    return recv


def _admit_only_tab_messages(handler: WebsockMessageHandler,
                             allowed: Callable[[int], Awaitable[bool]], uploads: bool) -> None:
    """Replace the handler's dispatch of incoming messages by one of messages from clients
    `allowed(client_id)` (asked for every message), as `admitted` lets them through."""
    dispatch = handler._handle_incoming_message

    async def admitted_only(client_id: int, message: _messages.Message) -> None:
        if not await allowed(client_id):
            return
        message = admitted(message, uploads)
        if message is not None:
            await dispatch(client_id, message)

    handler._handle_incoming_message = admitted_only  # type: ignore[method-assign]


UPLOAD_FIELDS = {  # the fields of an upload's messages and their types
    _messages.FileTransferStartUpload: {"source_component_uuid": str, "transfer_uuid": str,
                                        "filename": str, "mime_type": str, "part_count": int,
                                        "size_bytes": int},
    _messages.FileTransferPart: {"source_component_uuid": str, "transfer_uuid": str,
                                 "part_index": int, "content": bytes},
}


def admitted(message: _messages.Message, uploads: bool = False) -> _messages.Message | None:
    """The message as viser may handle it, or None to drop it: a camera pose of finite
    numbers, a control's new value (whatever else the update names is left out) or, if
    `uploads`, a message of an upload whose fields have their types (`UploadGate` decides
    whether it goes on)."""
    if type(message) is _messages.GuiUpdateMessage:
        if (isinstance(message.uuid, str) and isinstance(message.updates, dict)
                and "value" in message.updates):
            return _messages.GuiUpdateMessage(message.uuid, {"value": message.updates["value"]})
        return None
    if type(message) is _messages.ViewerCameraMessage:
        return message if camera_is_valid(message) else None
    fields = UPLOAD_FIELDS.get(type(message)) if uploads else None
    if fields is not None and all(
            isinstance(value := getattr(message, name), kind) and not isinstance(value, bool)
            for name, kind in fields.items()):
        return message
    return None


def is_finite_number(value: Any) -> bool:
    """An int or float (not a bool), neither NaN nor infinite."""
    return (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value))


def camera_is_valid(message: _messages.ViewerCameraMessage) -> bool:
    """Every field of a camera pose is a finite number, or a vector of them of its length."""
    vectors_ok = all(
        isinstance(v := getattr(message, name), list | tuple) and len(v) == n
        and all(is_finite_number(x) for x in v) for name, n in CAMERA_VECTORS.items())
    return vectors_ok and all(is_finite_number(getattr(message, n)) for n in CAMERA_NUMBERS)


def screen_values(gui: viser.GuiApi, accepts: Accepts, refused: Refused) -> None:
    """Before viser takes a tab's new value for one of `gui`'s controls, ask
    `accepts(handle, value)`. A refused value is not taken: the tab's control is set back to
    the value the server holds and `refused(handle, value)` is called. Both run on viser's
    event loop, so they must be quick; call this before adding the controls. A value taken is
    noted for its callback (`tab_callbacks.carry`)."""
    interface = gui._websock_interface
    handlers = interface._incoming_handlers[_messages.GuiUpdateMessage]
    (index,) = [i for i, h in enumerate(handlers) if getattr(h, "__self__", None) is gui]
    take = handlers[index]

    async def screened(client_id: int, message: _messages.GuiUpdateMessage) -> None:
        handle = gui._gui_input_handle_from_uuid.get(message.uuid)
        value = message.updates.get("value")
        if handle is not None and not accepts(handle, value):
            interface.queue_message(_messages.GuiUpdateMessage(message.uuid,
                                                               {"value": handle.value}))
            refused(handle, value)
            return
        if handle is not None and "value" in message.updates:
            carry(handle, value)  # (the value its callback reads, whatever is set meanwhile)
        await take(client_id, message)

    handlers[index] = screened


class UploadGate:
    """Which uploads of a tab's `gui` reach viser: only to `button` (none until it is set),
    with a declared size of at most `max_bytes` in at most MAX_UPLOAD_PARTS parts, one at a
    time (a new one drops the one under way), and only parts of that transfer within its
    declared size. viser buffers what it is let through, so a tab never has more than
    `max_bytes` buffered. An upload to the button that does not fit is refused and the tab
    told that the transfer is over (its button works again); one that sends more than it
    declared is dropped. Either calls `refused(filename, too_large)`: whether its declared
    size was over `max_bytes` (on viser's event loop: it must be quick). Create it before the
    controls, like `screen_values`."""

    def __init__(self, gui: viser.GuiApi, max_bytes: int,
                 refused: Callable[[str, bool], None]) -> None:
        self.gui, self.max_bytes, self.refused = gui, max_bytes, refused
        self.button: viser.GuiUploadButtonHandle | None = None
        self.transfer: tuple[str, list[int]] | None = None  # uuid, [bytes received, declared]
        self._start = self._replace(_messages.FileTransferStartUpload, self.start)
        self._part = self._replace(_messages.FileTransferPart, self.part)

    def _replace(self, kind: type[_messages.Message],
                 screened: Callable[[int, Any], None]) -> Callable[[int, Any], None]:
        """Put `screened` in place of viser's handler of `kind` for this GUI; its own."""
        handlers = self.gui._websock_interface._incoming_handlers[kind]
        (index,) = [i for i, h in enumerate(handlers) if getattr(h, "__self__", None) is self.gui]
        own = handlers[index]
        handlers[index] = screened
        return own

    def _to_button(self, message: _messages.FileTransferStartUpload
                   | _messages.FileTransferPart) -> bool:
        return self.button is not None and message.source_component_uuid == self.button._impl.uuid

    def _drop(self) -> None:
        """Forget the transfer under way, and what viser holds of it."""
        if self.transfer is not None:
            self.gui._current_file_upload_states.pop(self.transfer[0], None)
            self.transfer = None

    def start(self, client_id: int, message: _messages.FileTransferStartUpload) -> None:
        if not self._to_button(message):
            return
        self._drop()
        size, parts = message.size_bytes, message.part_count
        if not 0 <= size <= self.max_bytes or not (
                parts == 0 if size == 0 else 1 <= parts <= min(size, MAX_UPLOAD_PARTS)):
            self._release(message, size)
            self.refused(message.filename, size > self.max_bytes)
            return
        self.transfer = (message.transfer_uuid, [0, size])
        self._start(client_id, message)

    def part(self, client_id: int, message: _messages.FileTransferPart) -> None:
        transfer = self.transfer
        if transfer is None or message.transfer_uuid != transfer[0] or not self._to_button(
                message):
            return
        uuid, counts = transfer
        counts[0] += len(message.content)
        if counts[0] > counts[1]:  # more than it declared
            state = self.gui._current_file_upload_states.get(uuid)
            self._drop()
            self.refused("" if state is None else state["filename"], False)
            return
        self._part(client_id, message)
        if uuid not in self.gui._current_file_upload_states:  # complete
            self.transfer = None

    def _release(self, message: _messages.FileTransferStartUpload, size: int) -> None:
        """Tell the tab a transfer is over (its button is disabled until then)."""
        self.gui._websock_interface.queue_message(_messages.FileTransferPartAck(
            source_component_uuid=message.source_component_uuid,
            transfer_uuid=message.transfer_uuid, transferred_bytes=size, total_bytes=size))
