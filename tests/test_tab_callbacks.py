"""The explorer's callback pool: one tab's callbacks one at a time in the order they came,
other tabs' meanwhile, a failure carried by its own future, a callback reading the value its
message carried, a tab shown a value that crossed its own sent its own after (and never its
own after the explorer's new one); and a real server uses it."""

from __future__ import annotations

import hashlib
import threading
from concurrent.futures import ThreadPoolExecutor
from types import SimpleNamespace
from typing import Any

import pytest
import viser
from viser_client import ViserTab
from waiting import WAIT_S, wait_until

from app.explorer import tab_callbacks
from app.explorer.inbound import screen_values
from app.explorer.tab_callbacks import TabCallbacks, carry, run_tab_callbacks_in_order, tab_of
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
    """As the explorer's screen and viser's handler do, each message's value is noted and
    stored in the control, and then the callback queued; the tab's earlier callback (a preset
    loaded, say) sets the control meanwhile, even before the callback is queued. The callback
    still reads what its message carried, and the control keeps it; with a newer message for
    the control waiting, it reads the newest."""
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        run_tab_callbacks_in_order(server)
        callbacks, box = server._thread_executor, server.gui.add_text("δ", "0.1")
        reset = server.gui.add_button("Reset to preset")
        tab, read, loading = SimpleNamespace(client_id=1), [], threading.Event()

        def sent(value: str, set_meanwhile: str | None = None) -> viser.GuiEvent:
            carry(box, value)
            box._impl.value = value
            if set_meanwhile is not None:
                box.value = set_meanwhile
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

        callbacks.submit(lambda event: read.append(event.target.value),
                         sent("0.4", set_meanwhile="0.1")).result(WAIT_S)
        assert read[-1] == "0.4" and box.value == "0.4"
    finally:
        server.stop()


def test_a_tab_that_may_show_what_was_set_as_it_sent_a_value_is_sent_its_own() -> None:
    """The explorer sets a box while the tab's own value for it is on its way (the tab reads
    nothing meanwhile): the tab is shown the explorer's value, then, once it has left the box
    alone for a moment, its own, which the server holds."""
    port = free_port()
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    run_tab_callbacks_in_order(server)
    boxes: list[viser.GuiTextHandle] = []
    taken: list[str] = []

    @server.on_client_connect
    def _(client: viser.ClientHandle) -> None:
        screen_values(client.gui, lambda handle, value: True, lambda handle, value: None)
        box = client.gui.add_text("δ", "0.1")
        box.on_update(lambda event: event.client is None or taken.append(event.target.value))
        boxes.append(box)  # (taken: what the tab sent; None is the box set by the server)

    sent: list[str] = []  # the values the server sent the box

    def keep_value(message: dict) -> None:
        if "value" in message.get("updates", {}):
            sent.append(message["updates"]["value"])

    try:
        with ViserTab(f"http://127.0.0.1:{port}", on_message=keep_value) as tab:
            uuid = tab.find("δ")
            tab.send_update(uuid, {"value": "0.2"})
            wait_until(lambda: taken == ["0.2"], "the tab's first value taken")
            tab.stop_reading()
            frames = tab.frames
            boxes[0].value = "0.1"  # (a preset's value, say)
            tab.wait_for(lambda: tab.frames > frames, "the explorer's value on its way")
            tab.send_update(uuid, {"value": "0.3"})
            wait_until(lambda: taken[-1:] == ["0.3"], "the tab's own value taken")
            tab.reading.set()
            tab.wait_for(lambda: sent[-2:] == ["0.1", "0.3"], "the explorer's value, then the "
                         "tab's own")
            assert tab.value(uuid) == "0.3" == boxes[0].value
    finally:
        server.stop()


def test_a_value_the_explorer_sets_while_the_tabs_own_is_echoed_is_what_the_tab_shows(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """viser's setter sends a new value before it stores it. An echo of the tab's own value
    (due once the tab has left the box alone) that came in between would send the tab the old
    value after the explorer's, and the tab would show a value the server no longer holds
    (which, as the server holds it already, it would never be sent again). Here the explorer's
    value waits, sent but not stored, until the echo has come: the tab still ends with it."""
    echo_came, echo_when_left = threading.Event(), tab_callbacks.echo_when_left

    def echo_noted(handle: viser.GuiInputHandle) -> None:
        echo_when_left(handle)
        echo_came.set()

    monkeypatch.setattr(tab_callbacks, "echo_when_left", echo_noted)
    port = free_port()
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    run_tab_callbacks_in_order(server)
    boxes: list[viser.GuiTextHandle] = []

    @server.on_client_connect
    def _(client: viser.ClientHandle) -> None:
        screen_values(client.gui, lambda handle, value: True, lambda handle, value: None)
        boxes.extend((client.gui.add_text("g11", "15"), client.gui.add_text("after", "")))

    try:
        with ViserTab(f"http://127.0.0.1:{port}") as tab:
            uuid, (box, after) = tab.find("g11"), boxes
            tab.send_update(uuid, {"value": "e,2"})
            wait_until(lambda: box.value == "e,2", "the tab's value held")
            interface = box._impl.gui_api._websock_interface
            queue = interface.queue_message

            def queue_then_wait(message: Any) -> None:
                queue(message)
                if getattr(message, "updates", None) == {"value": "15"}:
                    assert echo_came.wait(WAIT_S), "no echo came"

            interface.queue_message = queue_then_wait
            setting = threading.Thread(target=tab_callbacks.assign, args=(box, "15"))
            setting.start()
            setting.join(WAIT_S)
            assert not setting.is_alive(), "the explorer's value never stored"
            interface.queue_message = queue
            wait_until(lambda: not box._impl.echo_due, "the echo done")
            after.value = "sent"  # (the tab has what was sent before once it has this)
            tab.wait_for(lambda: tab.value(tab.find("after")) == "sent", "what was sent")
            assert tab.value(uuid) == "15" == box.value
    finally:
        server.stop()
