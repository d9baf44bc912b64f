"""What the server has sent a tab that the tab has not read yet, and keeping it bounded.

viser keeps every message for a tab in a buffer of the tab's own until its websocket has
written it, and writes only as fast as the tab reads. Most messages replace an older one of the
same kind in that buffer (a control's value, the arm's pose, a chart's data), but the parts of
a downloaded file do not: a tab that stops reading (stalled, or hostile) would keep every file
it asked for in the server's memory. So a tab's downloads go one at a time, the next only once
the last has left (`unread_bytes` small again: downloads.py), and a connection holding more
than MAX_UNREAD_BYTES beyond the file it is being sent is closed (`close_connection`), which
frees its buffers.

`tab_updates` sends a group of updates to a tab and tells the updates refused because the tab
has closed (its session ends) from a fault while it is still connected (raised, to be said).
`one_wakeup` sends the updates of many tabs in a row (a round of playback frames) with one
wake-up of viser's event loop instead of one a tab.

Like inbound.py, this reads viser 1.1's private state (`_client_state_from_id`,
`_live_connections`, a tab's `_websock_connection`, its buffer's atomic blocks);
tests/test_hostile.py and tests/test_app.py fail if an upgrade moves it.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress

import viser
from viser import _messages
from viser.infra._async_message_buffer import AsyncMessageBuffer

MAX_UNREAD_BYTES = 16 * 1024 * 1024  # beyond the file being sent, a tab is closed
SENT_BYTES = 256 * 1024  # a download has left once no more than this is unread


def unread_bytes(server: viser.ViserServer, client_id: int) -> int:
    """What is waiting to reach a tab [bytes]: the file parts in its buffer and whatever its
    websocket has written but the tab not read (0 for a tab that has gone)."""
    websock = server._websock_server
    state = websock._client_state_from_id.get(client_id)
    socket = websock._live_connections.get(client_id)
    if state is None or socket is None:
        return 0
    buffer = state.message_buffer
    with buffer.buffer_lock:
        messages = list(buffer.message_from_id.values())
    parts = sum(len(m.content) for m in messages if isinstance(m, _messages.FileTransferPart))
    transport = getattr(socket, "transport", None)
    written = transport.get_write_buffer_size() if transport is not None else 0
    return parts + written


def close_connection(server: viser.ViserServer, client_id: int, reason: str) -> None:
    """Close a tab's connection (from any thread): viser then drops its buffers, and the tab's
    session is closed as for any tab that leaves."""
    websock = server._websock_server
    socket = websock._live_connections.get(client_id)
    loop = websock._background_event_loop
    if socket is None or loop is None:
        return
    print(f"flexarm explorer: closed tab {client_id}: {reason}", flush=True)
    asyncio.run_coroutine_threadsafe(socket.close(1008, reason[:120]), loop)


class Connection:
    """One tab's connection, as its session sees it: `unread()`, `is_open()` and
    `close(reason)`."""

    def __init__(self, server: viser.ViserServer, client_id: int) -> None:
        self.server, self.client_id = server, client_id

    def unread(self) -> int:
        return unread_bytes(self.server, self.client_id)

    def is_open(self) -> bool:
        return self.client_id in self.server.get_clients()

    def close(self, reason: str) -> None:
        close_connection(self.server, self.client_id, reason)


@contextmanager
def tab_updates(client: viser.ClientHandle | viser.ViserServer, connection: Connection | None,
                closed: Callable[[], None]) -> Iterator[None]:
    """A group of updates to a tab, sent together (inside `one_wakeup`, when the round ends).
    viser raises RuntimeError for updates to the handles of a tab that has closed, possibly
    before its session has been told: closed() then. From a tab still connected it is a fault,
    and raised for the caller to report (a session closed for it would leave the tab open and
    dead)."""
    try:
        _hold_for_round(client)
        with client.atomic():
            yield
    except RuntimeError:
        if connection is not None and connection.is_open():
            raise
        closed()


_round = threading.local()  # .held: the buffers a round on this thread holds, by id


def _hold_for_round(client: viser.ClientHandle | viser.ViserServer) -> None:
    """Inside `one_wakeup` on this thread, the tab's buffer held until the round ends."""
    held: dict[int, AsyncMessageBuffer] | None = getattr(_round, "held", None)
    if held is None or not isinstance(client, viser.ClientHandle):
        return
    buffer = client._websock_connection.get_message_buffer()
    if id(buffer) not in held:
        buffer.atomic_start()
        held[id(buffer)] = buffer


@contextmanager
def one_wakeup(server: viser.ViserServer) -> Iterator[None]:
    """Every tab's updates inside (made in `tab_updates` blocks, on this thread), sent together
    when it ends, with one wake-up of viser's event loop. viser wakes its loop at the end of
    each atomic block, from the thread that ends it, by writing to the loop's pipe; that write
    lets go of the interpreter's lock, and the thread then waits for the loop to give it back
    (up to 5 ms) before its next tab: a round of 30 playing tabs' frames took 6.6-7.8 ms
    (median), against 4.5-5.4 ms with one wake-up. Here a tab's buffer is held in an atomic
    block from its first update in the round to the round's end (its own blocks nest inside
    it), and one call on the loop lets them all go and flushes them. Measured with 30 playing
    tabs (bench/bench_sessions.py):

    - the flush: a sender woken for a message otherwise first waits out its batching window
      (1/60 s), and when the next round began within it, the frame was held back until that
      round had replaced it (the median tab 28 frames a second, 29 with the flush);
    - the hold from a tab's first update: held from the round's start, the tabs drawn late in
      it could not send the frames of the round before meanwhile, and the later a tab was
      drawn, the more frames it lost (29.3-29.5 frames a second in the first, 27.3-27.6 in
      the slowest; 28.4-28.8 in the slowest held from its first update)."""
    loop = server._websock_server._background_event_loop
    held: dict[int, AsyncMessageBuffer] = {}
    _round.held = held
    try:
        yield
    finally:
        _round.held = None
        buffers = list(held.values())
        for buffer in buffers:
            with buffer.buffer_lock:
                buffer.atomic_counter -= 1

        def wake() -> None:
            for buffer in buffers:
                buffer.message_event.set()
                buffer.flush_event.set()

        if loop is not None and buffers:
            with suppress(RuntimeError):  # (the loop has stopped: nothing to wake)
                loop.call_soon_threadsafe(wake)
