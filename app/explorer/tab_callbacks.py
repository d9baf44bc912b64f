"""Each tab's callbacks one at a time, in the order its messages came.

viser reads a tab's messages in order on its event loop but runs the callback of each on its
thread pool as soon as a thread is free, so two messages a tab sends back to back (a number
typed and then "Run sweep", a preset chosen and then a value) may be acted on in either
order, or at once: the sweep could run without the number. `TabCallbacks` takes the place of
viser's pool (its private `_thread_executor`, which each tab's GUI and scene are given when
the tab connects): a callback for a tab (its event, camera or client handle says which) waits
for that tab's one before it, and tabs take turns on the pool, so a tab sending many
messages holds one thread, not all of them. Anything else runs on the pool as before."""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from typing import Any

import viser

Call = tuple[Future, Callable[..., Any], tuple[Any, ...], dict[str, Any]]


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
            calls.append((future, fn, args, kwargs))
            first = len(calls) == 1
        if first:
            self.pool.submit(self._run_first, tab)
        return future

    def _run_first(self, tab: int) -> None:
        """Run the tab's first call, then put its next (if any) at the back of the pool's
        queue, behind the other tabs'."""
        with self.lock:
            future, fn, args, kwargs = self.waiting[tab][0]
        if future.set_running_or_notify_cancel():
            try:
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
