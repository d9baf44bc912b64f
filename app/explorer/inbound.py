"""What a tab may send the explorer, checked before viser acts on it.

viser hands every message a websocket sends to the handlers registered for its type, any of
its hundred-odd message types (uploads to any control among them), and its GUI handler sets
whatever property of a control a message names, casting the value as it goes (a NaN, a string
or a list for a number reaches the explorer, or raises inside viser). A tab of the explorer
sends only camera poses and new control values, so:

- `guard_server` lets only those two message types through, each no bigger than
  MAX_MESSAGE_BYTES, and of a control update only its "value" (the one property viser's
  browser client sends); everything else, uploads and share-link requests among it, is
  dropped unread. A connection that sends more than MAX_MESSAGES_PER_S (a browser sends
  tens a second) is closed: a flood would take the server's time from every other tab.
- `screen_values` asks the owner of a set of controls whether each new value is one the
  control can take, before viser casts or stores it; a refused value never reaches viser.
- A connection that sends what viser cannot decode is closed by viser, and one that closes
  before its websocket opens is dropped; the traceback websockets logs for each becomes one
  line (`log_connection_failures_in_one_line`).

Both replace viser 1.1's own handlers in place (its private `_incoming_handlers` and
`_handle_incoming_message`): if a viser upgrade moves them, they raise when the server or a
session starts, or tests/test_hostile.py fails.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Awaitable, Callable
from typing import Any

import viser
from viser import _messages
from viser.infra import WebsockClientConnection, WebsockMessageHandler

MAX_MESSAGE_BYTES = 64 * 1024  # a tab's messages are a few hundred bytes; a bigger one closes it
# viser's client sends at most 50 camera poses and 20 control values a second (throttled) and
# a click per click: a connection over this rate, on average or in a burst, is closed.
MAX_MESSAGES_PER_S = 200
MAX_BURST = 400
CLOSE_POLICY_VIOLATION = 1008  # the websocket close code
CAMERA_VECTORS = {"wxyz": 4, "position": 3, "look_at": 3, "up_direction": 3}
CAMERA_NUMBERS = ("fov", "near", "far", "image_height", "image_width")

Accepts = Callable[[viser.GuiInputHandle, Any], bool]
Refused = Callable[[viser.GuiInputHandle, Any], None]


def guard_server(server: viser.ViserServer) -> None:
    """From now on, let only camera poses and control values from tabs reach viser's handlers
    (see the module's docstring). Tabs connected before are disconnected (browsers reconnect)."""
    websock = server._websock_server
    flooding: set[int] = set()  # connections being closed for sending too much

    async def not_flooding(client_id: int) -> bool:
        return client_id not in flooding

    _admit_only_tab_messages(websock, not_flooding)  # the server's own GUI's and scene's

    async def guard_connection(connection: WebsockClientConnection) -> None:
        """Runs as a tab connects, before its first message is read."""
        socket = websock._live_connections[connection.client_id]
        socket.protocol.max_message_size = MAX_MESSAGE_BYTES
        rate = MessageRate()

        async def within_rate(client_id: int) -> bool:
            if rate.allows():
                return True
            if client_id not in flooding:
                flooding.add(client_id)
                print(f"flexarm explorer: closed tab {client_id}: more than "
                      f"{MAX_MESSAGES_PER_S} messages a second", flush=True)
                await socket.close(CLOSE_POLICY_VIOLATION, "too many messages")
            return False

        _admit_only_tab_messages(connection, within_rate)

    async def forget(connection: WebsockClientConnection) -> None:
        flooding.discard(connection.client_id)

    websock.on_client_connect(guard_connection)
    websock.on_client_disconnect(forget)
    websock.disconnect_all_clients()


class MessageRate:
    """A tab's messages against MAX_MESSAGES_PER_S on average and MAX_BURST at once (a token
    bucket); once over, always over."""

    def __init__(self) -> None:
        self.allowance = float(MAX_BURST)  # messages it may send now
        self.last = time.monotonic()
        self.exceeded = False

    def allows(self) -> bool:
        """Count one more message: is the tab still within the rate?"""
        now = time.monotonic()
        self.allowance = min(MAX_BURST, self.allowance + (now - self.last) * MAX_MESSAGES_PER_S)
        self.last = now
        self.allowance -= 1
        self.exceeded = self.exceeded or self.allowance < 0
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


def _admit_only_tab_messages(handler: WebsockMessageHandler,
                             allowed: Callable[[int], Awaitable[bool]]) -> None:
    """Replace the handler's dispatch of incoming messages by one of messages from clients
    `allowed(client_id)` (asked for every message), as `admitted` lets them through."""
    dispatch = handler._handle_incoming_message

    async def admitted_only(client_id: int, message: _messages.Message) -> None:
        if not await allowed(client_id):
            return
        message = admitted(message)
        if message is not None:
            await dispatch(client_id, message)

    handler._handle_incoming_message = admitted_only  # type: ignore[method-assign]


def admitted(message: _messages.Message) -> _messages.Message | None:
    """The message as viser may handle it, or None to drop it: a camera pose of finite
    numbers, or a control's new value (whatever else the update names is left out)."""
    if type(message) is _messages.GuiUpdateMessage:
        if (isinstance(message.uuid, str) and isinstance(message.updates, dict)
                and "value" in message.updates):
            return _messages.GuiUpdateMessage(message.uuid, {"value": message.updates["value"]})
        return None
    if type(message) is _messages.ViewerCameraMessage:
        return message if camera_is_valid(message) else None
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
    event loop, so they must be quick; call this before adding the controls."""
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
        await take(client_id, message)

    handlers[index] = screened
