"""The explorer's callback pool: one tab's callbacks one at a time in the order they came,
other tabs' meanwhile, a failure carried by its own future, a callback reading the value its
message carried; and a real server uses it."""

from __future__ import annotations

import hashlib
import threading
from concurrent.futures import ThreadPoolExecutor
from types import SimpleNamespace

import viser
from waiting import WAIT_S

from app.explorer.tab_callbacks import TabCallbacks, run_tab_callbacks_in_order, tab_of
from app.ports import free_port


def event(tab: int) -> SimpleNamespace:
    """What viser passes a GUI callback, as far as the pool reads it."""
    return SimpleNamespace(client_id=tab)


def test_a_tab_waits_for_its_own_callback_and_not_for_another_tabs() -> None:
    with ThreadPoolExecutor(4) as pool:
        callbacks, order, release = TabCallbacks(pool), [], threading.Event()

        def first(_: object) -> None:
            assert release.wait(WAIT_S)
            order.append("a1")

        a1 = callbacks.submit(first, event(1))
        a2 = callbacks.submit(lambda _: order.append("a2"), event(1))
        b1 = callbacks.submit(lambda _: order.append("b1"), event(2))
        b1.result(WAIT_S)  # while a1 waits
        assert order == ["b1"] and not a2.done()
        release.set()
        a2.result(WAIT_S)
        assert a1.done() and order == ["b1", "a1", "a2"]
    assert callbacks.waiting == {}  # nothing kept for tabs with nothing to run


def test_many_callbacks_of_a_tab_run_in_the_order_they_came() -> None:
    """Each does some work that lets other threads run (hashing a block, as a callback sets
    values and sends messages): on a plain pool of 8 threads they finish out of order."""
    block = bytes(200_000)

    def work(e: SimpleNamespace, k: int) -> None:
        hashlib.sha256(block).digest()
        seen[e.client_id].append(k)

    with ThreadPoolExecutor(8) as pool:
        callbacks, seen = TabCallbacks(pool), {1: [], 2: []}
        futures = [callbacks.submit(work, event(1 + k % 2), k) for k in range(400)]
        for future in futures:
            future.result(WAIT_S)
    assert seen[1] == list(range(0, 400, 2)) and seen[2] == list(range(1, 400, 2))


def test_a_failing_callback_fails_its_own_future_only() -> None:
    with ThreadPoolExecutor(2) as pool:
        callbacks = TabCallbacks(pool)
        failed = callbacks.submit(lambda _: 1 / 0, event(1))
        after = callbacks.submit(lambda _: "ran", event(1))
        assert after.result(WAIT_S) == "ran"
        assert isinstance(failed.exception(WAIT_S), ZeroDivisionError)
        assert callbacks.submit(lambda: "no tab").result(WAIT_S) == "no tab"


def test_a_callback_is_known_by_its_tab() -> None:
    assert tab_of((event(7),)) == 7
    assert tab_of((SimpleNamespace(client_id=None),)) is None
    assert tab_of(("text",)) is None and tab_of(()) is None


def test_a_server_gives_each_tab_the_pool() -> None:
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        run_tab_callbacks_in_order(server)
        assert isinstance(server._thread_executor, TabCallbacks)
        assert server.gui._thread_executor is server._thread_executor
        assert server.scene._thread_executor is server._thread_executor
    finally:
        server.stop()


def test_a_callback_reads_the_value_its_message_carried() -> None:
    """As viser's handler does, each message stores its value in the control and then queues
    the callback; the tab's earlier callback (a preset loaded, say) sets the control meanwhile.
    The callback still reads what its message carried, and the control keeps it; with a newer
    message for the control waiting, it reads the newest."""
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        run_tab_callbacks_in_order(server)
        callbacks, box = server._thread_executor, server.gui.add_text("δ", "0.1")
        reset = server.gui.add_button("Reset to preset")
        tab, read, loading = SimpleNamespace(client_id=1), [], threading.Event()

        def sent(value: str) -> viser.GuiEvent:
            box._impl.value = value
            return viser.GuiEvent(client=tab, client_id=1, target=box)

        def load(_: object) -> None:
            assert loading.wait(WAIT_S)
            box.value = "0.1"  # what a preset loaded sets

        first = callbacks.submit(load, viser.GuiEvent(client=tab, client_id=1, target=reset))
        then = callbacks.submit(lambda event: read.append(event.target.value), sent("0.25"))
        loading.set()
        first.result(WAIT_S)
        then.result(WAIT_S)
        assert read == ["0.25"] and box.value == "0.25"

        loading.clear()
        callbacks.submit(load, viser.GuiEvent(client=tab, client_id=1, target=reset))
        last = [callbacks.submit(lambda event: read.append(event.target.value), sent(value))
                for value in ("0.3", "0.35")][-1]
        loading.set()
        last.result(WAIT_S)
        assert read == ["0.25", "0.35", "0.35"] and box.value == "0.35"
    finally:
        server.stop()
