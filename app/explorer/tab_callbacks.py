"""Each tab's callbacks one at a time, in the order its messages came.

viser reads a tab's messages in order on its event loop but runs the callback of each on its
thread pool as soon as a thread is free, so two messages a tab sends back to back (a number
typed and then "Run sweep", a preset chosen and then a value) may be acted on in either
order, or at once: the sweep could run without the number. `TabCallbacks` takes the place of
viser's pool (its private `_thread_executor`, which each tab's GUI and scene are given when
the tab connects): a callback for a tab (its event, camera or client handle says which) waits
for that tab's one before it, and tabs take turns on the pool, so a tab sending many
messages holds one thread, not all of them. Anything else runs on the pool as before.

viser stores a new value in its control as the message comes and a callback reads the control
when it runs, so the explorer's own work in between (a preset loaded, a number taken, the time
slider moved by playback) could overwrite what the tab sent: "1.2" typed after "1" could be
read as 1, a scrub as the playback's time. So a callback for a control's new value runs with the
control holding the value its message carried, or a newer one's if the tab has sent it
another since (and the tab shown it). The value is the message's own, noted by `carry` before
viser stores it: the explorer may set the control between viser storing the value and queueing
the callback (a thread of the pool can run in between).

A value the explorer sets in a control can also cross one the tab sends it (a preset's δ on its
way to the tab as a δ typed leaves it): the tab then shows the preset's while the server holds
the one typed. So once a tab that sent a control a value after the explorer set it has left the
control alone for ECHO_AFTER_S, it is sent the value the server holds, if that is still its own
(not while the tab is typing: each message would overwrite what is typed since). viser's
setter queues a new value for the tab before it stores it, so an echo in between would send
the tab the old value after the new one; the explorer sets a control with `assign`, and an
echo waits until no `assign` of its control is under way. This also uses viser 1.1's private
state (a handle's `_impl`); tests/test_tab_callbacks.py fails if an upgrade moves it."""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from typing import Any

import viser
from viser import _messages

Sent = tuple[viser.GuiInputHandle, Any]  # a control and the value a message of the tab set
Call = tuple[Future, Callable[..., Any], tuple[Any, ...], dict[str, Any], Sent | None]
ECHO_AFTER_S = 0.6  # [s] a tab left a control this long is sent its value, if it may not show it
ECHO_RETRY_S = 0.05  # [s] an echo due while the explorer sets the control waits this long
ASSIGNING = threading.Lock()  # over the counts of `assign`s under way and an echo's check and send


def tab_of(args: tuple[Any, ...]) -> int | None:
    """The client id of the tab a callback's first argument (a GuiEvent, a scene event, a
    CameraHandle or a ClientHandle) belongs to; None for any other."""
    if not args:
        return None
    first = args[0]
    if isinstance(first, viser.CameraHandle):
        first = first.client
    client_id = getattr(first, "client_id", None)
    return client_id if isinstance(client_id, int) else None


def carry(handle: viser.GuiInputHandle, value: Any) -> None:
    """Note the value a tab's message brings a control (not a button), as viser will cast
    it, for the callback of that message (`sent_value`), and if the explorer has set the
    control since the tab's last value, send the tab the value held once it has left the
    control (`echo_when_left`). Call it on viser's event loop, before viser's handler takes
    the message; a value viser cannot cast is left for viser to refuse."""
    state = handle._impl
    if state.is_button:
        return
    try:
        held = as_held(state.value, value)
    except (TypeError, ValueError):
        state.__dict__.pop("carried", None)
        return
    last = state.__dict__.get("from_tab", carry)  # (carry: the tab has sent it nothing yet)
    set_since = last is carry or state.value != last
    state.carried = state.from_tab = held
    state.from_tab_at = time.monotonic()
    if set_since and not state.__dict__.get("echo_due", False):
        state.echo_due = True
        loop = state.gui_api._event_loop
        loop.call_soon_threadsafe(loop.call_later, ECHO_AFTER_S, echo_when_left, handle)


def echo_when_left(handle: viser.GuiInputHandle) -> None:
    """Once the tab has sent `handle` nothing for ECHO_AFTER_S, send it the value held if that
    is the tab's own last one (on viser's event loop), once no `assign` of it is under way."""
    state = handle._impl
    left_for = time.monotonic() - state.from_tab_at
    if left_for < ECHO_AFTER_S:
        state.gui_api._event_loop.call_later(ECHO_AFTER_S - left_for, echo_when_left, handle)
        return
    with ASSIGNING:
        if state.__dict__.get("assigning", 0):
            state.gui_api._event_loop.call_later(ECHO_RETRY_S, echo_when_left, handle)
            return
        state.echo_due = False
        if state.value == state.from_tab:
            send_held(handle)


def assign(handle: viser.GuiInputHandle, value: Any) -> None:
    """`handle.value = value`, for the explorer's own values: viser's setter sends the value
    and then stores it, and an echo (`echo_when_left`) waits until both are done."""
    state = handle._impl
    with ASSIGNING:
        state.assigning = state.__dict__.get("assigning", 0) + 1
    try:
        handle.value = value
    finally:
        with ASSIGNING:
            state.assigning -= 1


def as_held(current: Any, value: Any) -> Any:
    """A value a tab sent, cast as viser's handler casts it for a control holding `current`."""
    if isinstance(current, tuple):
        return tuple(type(current[0])(v) for v in value) if current else tuple(value)
    return type(current)(value)


def sent_value(args: tuple[Any, ...]) -> Sent | None:
    """The control and the value a tab's message has just brought it (noted by `carry`, or
    else as viser stored it), if a callback's first argument is the event of a new value from
    a tab (not a click)."""
    event = args[0] if args else None
    if not isinstance(event, viser.GuiEvent) or event.client is None:
        return None
    state = event.target._impl
    if state.is_button:
        return None
    return event.target, state.__dict__.pop("carried", state.value)


def restore(sent: Sent) -> None:
    """Put the value back into its control, and into the tab, if it has changed since."""
    handle, value = sent
    state = handle._impl
    if state.removed or state.value == value:
        return
    state.value = value  # (as viser's handler does: no callbacks)
    send_held(handle)


def send_held(handle: viser.GuiInputHandle) -> None:
    """Send the tab the value its control holds, unless the control or the tab is gone."""
    state = handle._impl
    tab = state.gui_api._websock_interface
    if not (state.removed or tab.get_message_buffer().done):
        tab.queue_message(_messages.GuiUpdateMessage(state.uuid, {"value": state.value}))


class TabCallbacks(Executor):
    """An executor over `pool` that runs the calls for one tab in the order they were
    submitted, one at a time (see the module's docstring)."""

    def __init__(self, pool: ThreadPoolExecutor) -> None:
        self.pool = pool
        self.lock = threading.Lock()
        self.waiting: dict[int, deque[Call]] = {}  # tab -> its calls, the first one running

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        tab = tab_of(args)
        if tab is None:
            return self.pool.submit(fn, *args, **kwargs)
        future: Future = Future()
        with self.lock:
            calls = self.waiting.setdefault(tab, deque())
            calls.append((future, fn, args, kwargs, sent_value(args)))
            first = len(calls) == 1
        if first:
            self.pool.submit(self._run_first, tab)
        return future

    def _run_first(self, tab: int) -> None:
        """Run the tab's first call, then put its next (if any) at the back of the pool's
        queue, behind the other tabs'."""
        with self.lock:
            calls = self.waiting[tab]
            future, fn, args, kwargs, sent = calls[0]
            if sent is not None:  # the newest value the tab has sent the control
                sent = [c[4] for c in calls if c[4] is not None and c[4][0] is sent[0]][-1]
        if future.set_running_or_notify_cancel():
            try:
                if sent is not None:
                    restore(sent)
                future.set_result(fn(*args, **kwargs))
            except BaseException as exc:  # (the future carries it: viser prints it)
                future.set_exception(exc)
        with self.lock:
            calls = self.waiting[tab]
            calls.popleft()
            more = bool(calls)
            if not more:
                del self.waiting[tab]
        if more:
            self.pool.submit(self._run_first, tab)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self.pool.shutdown(wait=wait, cancel_futures=cancel_futures)


def run_tab_callbacks_in_order(server: viser.ViserServer) -> None:
    """Give `server`, before any tab connects, a TabCallbacks over its own thread pool; raise
    if viser keeps its pool elsewhere than this viser release does (an upgrade moved it)."""
    pool = server._thread_executor
    apis = (server.gui, server.scene)
    if not isinstance(pool, ThreadPoolExecutor) or any(
            getattr(api, "_thread_executor", None) is not pool for api in apis):
        raise RuntimeError("viser's callback pool is not where flexarm expects it")
    server._thread_executor = callbacks = TabCallbacks(pool)
    for api in apis:
        api._thread_executor = callbacks
