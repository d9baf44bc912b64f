"""The classroom soak: a class on one `flexarm serve` for ten minutes.

30 websocket clients (bench_sessions.Client: viser's protocol, as a page speaks it) and 2
headless Chromium tabs, while playing back, each do one thing a second at most: change δ every
5 s (a student trying values and watching the result), scrub the time slider every 30 s (which
pauses playback; they press Play again) and download the recording every 60 s, each member at
its own offset so the class's actions are spread evenly (a scrub or a download takes the place
of that second's change: 90 changes a member in ten minutes). `--every 1` makes every member change
δ each second: 32 runs a second, more than two cores can make, which shows where the server
saturates. Beside the class, the hostile part of one: 3 clients that make the arm as real
(and costly) as it gets and sweep it, one sweep after another, and one that asks for a
recording every 5 s and reads nothing (`--sweepers`, `--non-readers`). And an instructor's
tab (websocket, with the secret) sends the class a new δ every 30 s ("Send to class"). It
passes when, for the class:

- nothing fails: every change shows its tf, every download arrives whole, no run fails, no
  page error, no connection closes;
- the median update (a new δ to its tf on screen) is at most 500 ms;
- playback reaches every client at 27 frames a second or more (the time slider's moves it is
  sent; the clock draws 30);
- the server's memory (with its simulation workers) is flat after the first minute: it grows
  by at most 10% over the rest.
- every setting the instructor sends reaches every websocket tab of the class (its
  notification) within 2 s of the click.

The Chromium tabs draw no 3D scene. Software WebGL (SwiftShader, in Chromium's GPU process)
makes the explorer's scene costly even in a hidden canvas: one playing tab's GPU process took
1.2-1.4 cores of the two, and 0.2-0.3 with the page's animation frames once a second, in bursts
of 1.7 cores for 4 s every ~34 s. Beside the server's busy workers two such tabs took 0.85 of
the two cores, more than the server, and both pages stopped for 30 s and more at a time (their
own CPU down to 0.04 cores meanwhile: waiting on the GPU process they share). So each tab hides
its canvases (bench_explorer.HIDE_3D), takes its animation frames once a second
(SLOW_FRAMES_JS) and, once the explorer is up, loses its WebGL contexts (LOSE_3D_JS): three.js
draws nothing into a lost context, the GPU process idles (0-0.02 cores), and the page's GUI
plays, updates and downloads as before. What is measured here is the server. For the same
reason the class (this process, its clients and the tabs) runs at a lower CPU priority than the
server: in a classroom it runs on the students' machines, not on the server's cores. Chromium,
run as root, raises its own processes' priority (its GPU process above the server's, its pages
to the server's), which starved the tabs' pages behind the GPU process: every second the soak
sets each of its threads back to the class's (`keep_class_priority`).

    make soak       (or .venv/bin/python bench/soak.py [--clients 30] [--tabs 2] [--minutes 10])

Prints the figures and writes them to bench/soak.json; exits 1 if a criterion failed.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))  # see viser_client.py
from bench_explorer import (
    CHROMIUM,
    CHROMIUM_ARGS,
    DELTAS,
    FIRST_LOAD_MS,
    HIDE_3D_JS,
    UPDATE_MS,
    Tab,
    first_line,
    memory_samples,
    once_a_second,
    tf_texts,
)
from bench_sessions import (
    PRESET_DELTA,
    TIME_BOX,
    UPDATE_TIMEOUT_S,
    Client,
    server_rss_mb,
    student_address,
)
from serving import Served, serve_flexarm
from viser_client import decode_frame
from websockets.exceptions import ConnectionClosed

from app.explorer.class_tab import SENT_TITLE

TARGET_MEDIAN_S = 0.500
TARGET_FRAMES_PER_S = 27.0
MEMORY_GROWTH_LIMIT = 0.10
WARM_UP_S = 60.0  # memory is judged after this
CHANGE_EVERY, SCRUB_EVERY, DOWNLOAD_EVERY = 5, 30, 60  # [s], for each member of the class
CLASS_NICENESS = 10  # the clients' and tabs' CPU priority below the server's (see main)
# The page's animation frames once a second (the hidden scene's drawing; see above). Not
# fewer: viser's client applies part of what the server sends in its render loop, and with no
# animation frames at all the explorer never showed its first run.
SLOW_FRAMES_JS = ("window.requestAnimationFrame = "
                  "callback => setTimeout(() => callback(performance.now()), 1000);")
# Once the explorer is up: its WebGL contexts lost for good (see above; three.js skips drawing
# into a lost context, and nothing asks for it back).
LOSE_3D_JS = """[...document.querySelectorAll("canvas")].forEach(canvas => {
  const gl = canvas.getContext("webgl2");
  if (gl) gl.getExtension("WEBGL_lose_context")?.loseContext();
});"""
RESULTS = Path(__file__).with_name("soak.json")
SECRET = "soak-instructor-secret"
SEND_EVERY = 30  # [s] the instructor sends the class a new δ
TARGET_SEND_S = 2.0  # ... which reaches every tab within this


class SoakClient(Client):
    """A websocket client that also scrubs, presses Play and downloads recordings."""

    DOWNLOAD = "Download recording (.rrd)"
    download_id = ""  # the download button's uuid, from start()

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.sends: list[float] = []  # when the instructor's settings arrived [perf_counter s]

    def _watch(self, message: dict[str, Any]) -> None:
        super()._watch(message)
        if (message["type"] == "NotificationShowMessage"
                and message["props"].get("title") == SENT_TITLE):
            self.sends.append(time.perf_counter())

    async def set_delta(self, delta: float) -> float | None:  # type: ignore[override]
        """As Client.set_delta, but a setting the instructor sends meanwhile replaces the δ
        sent: then not timed (None), nor a timeout."""
        sends = len(self.sends)
        return await super().set_delta(delta, lambda: len(self.sends) > sends)

    def ready(self) -> bool:
        return super().ready() and self.tab.uuid_of(self.DOWNLOAD) is not None

    async def start(self) -> bool:
        started = await super().start()
        if started:
            self.download_id = self.tab.find(self.DOWNLOAD)
        return started

    @property
    def downloads(self) -> int:
        return self.tab.downloads

    async def scrub(self) -> None:
        """Move the time slider near the start (which pauses playback), then press Play. (Never
        to where it is, even if playback has just moved it: a slider moved to where it is does
        not report a change. Playback shows whole milliseconds; this goes between them.)"""
        to = 0.0015 if self.tab.value(self.time_id) == 0.0005 else 0.0005
        self.tab.send_update(self.time_id, {"value": to})
        for label in ("Play", "Pause"):  # the play button's label: "Pause" while playing
            if not await self.tab.until(
                    lambda label=label: self.tab.prop(self.pause_id, "label") == label,
                    UPDATE_TIMEOUT_S):
                self.timeouts.append(f"the play button did not turn to {label!r} "
                                     f"(the slider sent to {to:g} s)")
                return
            if label == "Play":
                self.click(self.pause_id)

    async def download(self) -> None:
        before = self.tab.downloads
        self.click(self.download_id)
        if not await self.tab.until(lambda: self.tab.downloads > before, UPDATE_TIMEOUT_S):
            self.timeouts.append(f"download not complete within {UPDATE_TIMEOUT_S:g} s")


REAL_ARM = {"Elbow backlash [deg]": 2.0, "Rate noise [deg/s]": 10.0,  # the costliest runs
            "Shoulder limit [N·m]": 1.2, "Elbow limit [N·m]": 0.3}


class Hostile(SoakClient):
    """A client besides the class, whose second k is `act(k)`; the server may close it (one
    that reads nothing is closed by the websocket's keepalive), which ends what it does."""

    async def act(self, k: int) -> None:
        raise NotImplementedError

    async def misbehave(self, k: int) -> None:
        if not self.tab.closed.is_set():
            with contextlib.suppress(ConnectionClosed):
                await self.act(k)


class Sweeper(Hostile):
    """The costliest student: makes the arm as real as it gets (backlash, rate noise, torque
    limits) and sweeps it, one 50-run sweep after another, making it real again after each
    setting the instructor sends. The class's criteria are measured on the others; this one
    must not spoil them."""

    async def start(self) -> bool:
        if not await super().start():
            return False
        self.make_real()
        self.tab.send_update(self.tab.find("Number of runs"), {"value": "50"})
        self.run_id = self.tab.find("Run sweep")
        return True

    def make_real(self) -> None:
        self.real_since = len(self.sends)
        for label, value in REAL_ARM.items():
            self.tab.send_update(self.tab.find(label), {"value": str(value)})  # typed

    async def act(self, k: int) -> None:
        """A new sweep whenever the last is done (the status line no longer runs one)."""
        if len(self.sends) > self.real_since:
            self.make_real()
        status = self.tab.text_containing("flexarm-status")
        if "sweep:" not in status:
            self.click(self.run_id)


class NonReader(Hostile):
    """A tab that asks for a recording every few seconds and reads nothing it is sent."""

    async def start(self) -> bool:
        if not await super().start():
            return False
        self.tab.stop_reading()
        return True

    async def act(self, k: int) -> None:
        if k % 5 == 0:
            self.click(self.download_id)


class Instructor(SoakClient):
    """The instructor's tab: with the secret, it sends the class a new δ every SEND_EVERY
    seconds and times each send from the click until every one of `students` had it."""

    def __init__(self, url: str, texts: dict[float, str], students: list[SoakClient],
                 every: int = SEND_EVERY) -> None:
        super().__init__(url, texts, "127.0.0.1")
        self.students, self.every = students, every
        self.send_seconds: list[float] = []
        self.missed: list[str] = []

    async def start(self) -> bool:
        if not await super().start():
            return False
        self.tab.send_update(self.tab.find("Instructor"), {"value": SECRET})
        self.tab.send_update(self.tab.find("Become instructor"), {"value": True})
        if not await self.tab.until(lambda: self.tab.uuid_of("Send to class") is not None,
                                    UPDATE_TIMEOUT_S):
            self.missed.append("the secret did not make a tab the instructor's")
            return False
        self.send_id = self.tab.find("Send to class")
        return True

    async def teach(self, k: int) -> None:
        if k % self.every != self.every // 2:
            return
        delta = DELTAS[1 + (k // self.every) % (len(DELTAS) - 1)]
        await self.set_delta(delta)
        before = [len(s.sends) for s in self.students]
        start = time.perf_counter()
        self.click(self.send_id)
        arrived = await asyncio.gather(*(
            s.tab.until(lambda s=s, n=n: len(s.sends) > n, UPDATE_TIMEOUT_S)
            for s, n in zip(self.students, before, strict=True)))
        if not all(arrived):
            self.missed.append(f"δ = {delta} sent at {k} s reached {sum(arrived)} of "
                               f"{len(arrived)} tabs within {UPDATE_TIMEOUT_S:g} s")
            return
        self.send_seconds.append(max(s.sends[n] for s, n in zip(self.students, before,
                                                                strict=True)) - start)


class PlaybackFrames:
    """The playback frames a page is sent, counted from its messages: each moves the time
    slider, the first slider after the time's box (websocket frames also carry results,
    downloads and status lines)."""

    def __init__(self) -> None:
        self.box_seen = False  # the time's box has come
        self.slider: str | None = None  # the time slider's uuid, once the page has it
        self.count = 0

    def see(self, message: dict[str, Any]) -> None:
        kind = message["type"]
        if kind == "GuiTextMessage" and message["props"].get("label") == TIME_BOX:
            self.box_seen = True
        elif kind == "GuiSliderMessage" and self.box_seen and self.slider is None:
            self.slider = message["uuid"]
        elif (kind == "GuiUpdateMessage" and message["uuid"] == self.slider
              and "value" in message["updates"]):
            self.count += 1


class SoakTab(Tab):
    """A headless Chromium tab doing what a SoakClient does, through the page."""

    def __init__(self, page: Any, texts: dict[float, str]) -> None:
        super().__init__(page, texts)
        self.playback = PlaybackFrames()
        self.downloads = 0
        page.on("websocket", lambda ws: ws.on("framereceived", self._frame))

    @property
    def frames(self) -> int:
        """Playback frames the page has been sent (PlaybackFrames)."""
        return self.playback.count

    def _frame(self, payload: str | bytes) -> None:
        if isinstance(payload, bytes):
            for message in decode_frame(payload):
                self.playback.see(message)

    async def open(self, url: str, hide_3d: bool = True) -> None:
        """Open the explorer and leave it playing."""
        await self.page.add_init_script(HIDE_3D_JS)
        await self.page.add_init_script(SLOW_FRAMES_JS)
        await self.page.goto(url, timeout=FIRST_LOAD_MS)
        await self.wait_for_text(self.texts[PRESET_DELTA], FIRST_LOAD_MS)
        await self.page.evaluate(LOSE_3D_JS)
        await self.show_maneuver()

    async def scrub(self) -> None:
        """Move the time slider to the start (which pauses playback), then press Play."""
        # The slider's keys, as a student's arrow keys would (playback keeps moving it): two,
        # so that one moves it even if playback had just put it at the start.
        slider = self.page.locator("label", has_text=TIME_BOX).locator(
            "xpath=following::*[@role='slider'][1]")
        for key in ("Home", "ArrowRight"):
            await slider.press(key, timeout=UPDATE_MS)
        play = self.page.get_by_role("button", name="Play")
        await play.dispatch_event("click", timeout=UPDATE_MS)

    async def download(self) -> None:
        button = self.page.get_by_role("button", name="Download recording (.rrd)")
        async with self.page.expect_download(timeout=UPDATE_MS) as download:
            await button.dispatch_event("click", timeout=UPDATE_MS)
        if await (await download.value).failure() is not None:
            self.errors.append("a download failed in the browser")
        else:
            self.downloads += 1


async def act(member: SoakClient | SoakTab, index: int, k: int, change_every: int,
              latencies: list[float], errors: list[str]) -> None:
    """Second k of member `index` of the class: now and then a new δ, a scrub or a download
    (at most one of them; the member's index shifts its schedule)."""
    k += index
    action = "a new δ"
    try:
        if k % DOWNLOAD_EVERY == DOWNLOAD_EVERY // 2:
            action = "a download"
            await member.download()
        elif k % SCRUB_EVERY == SCRUB_EVERY // 2:
            action = "scrubbing"
            await member.scrub()
        elif k % change_every == 0:
            taken = await member.set_delta(DELTAS[1 + (k // change_every) % (len(DELTAS) - 1)])
            if taken is not None:
                latencies.append(taken)
    except Exception as exc:  # a timeout in a tab is a failure of the run, not of the soak
        errors.append(f"{type(member).__name__} {index}, {action} at {k - index} s: "
                      f"{first_line(exc)}")


async def soak(served: Served, clients: int, tabs: int, seconds: float, change_every: int,
               sweepers: int = 0, non_readers: int = 0,
               send_every: int = SEND_EVERY) -> dict[str, Any]:
    from playwright.async_api import async_playwright

    texts = tf_texts()
    members: list[SoakClient | SoakTab] = [SoakClient(served.url, texts, student_address(k))
                                           for k in range(clients)]
    hostile: list[Hostile] = [
        kind(served.url, texts, student_address(clients + k))
        for k, kind in enumerate((*[Sweeper] * sweepers, *[NonReader] * non_readers))]
    instructors = [Instructor(served.url, texts, list(members), send_every)] if send_every else []
    for client in (*members, *hostile, *instructors):
        client.connect()
    ready = await asyncio.gather(*(c.start() for c in (*members, *hostile, *instructors)))
    if not all(ready):
        raise RuntimeError(f"{ready.count(False)} of {len(ready)} clients never showed a "
                           "result")
    async with async_playwright() as pw:
        browser = await pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        priority = asyncio.create_task(keep_class_priority())
        for _ in range(tabs):
            context = await browser.new_context(viewport={"width": 1280, "height": 800})
            tab = SoakTab(await context.new_page(), texts)
            await tab.open(served.url)
            members.append(tab)
        latencies: list[float] = []
        errors: list[str] = []
        frames_before = [m.frames for m in members]
        started = time.monotonic()
        async with memory_samples(lambda: server_rss_mb(served.pid)) as memory:
            await asyncio.gather(*(
                once_a_second(seconds, i / len(members),
                              lambda k, i=i, m=m: act(m, i, k, change_every, latencies,
                                                      errors))
                for i, m in enumerate(members)), *(
                once_a_second(seconds, 0.5, h.misbehave) for h in hostile),
                *(once_a_second(seconds, 0.25, i.teach) for i in instructors))
        elapsed = time.monotonic() - started
        frame_rates = [(m.frames - f0) / elapsed for m, f0 in zip(members, frames_before,
                                                                    strict=True)]
        priority.cancel()
        await browser.close()
    for client in (*members[:clients], *hostile, *instructors):
        client.close()
    for m in members:
        errors.extend(m.errors)
    for instructor in instructors:
        errors.extend(instructor.missed)
    downloads = sum(m.downloads for m in members)
    return {"latencies": latencies, "errors": errors, "memory_mb": memory,
            "frame_rates": frame_rates, "downloads": downloads, "seconds": elapsed,
            "sends": [s for i in instructors for s in i.send_seconds]}


def class_chromium_threads() -> list[int]:
    """The threads of every Chromium process this process started (through Playwright's
    driver): Linux's priorities are per thread, and Chromium sets them per thread."""
    parents, names = {}, {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:  # a process that just ended
            continue
        pid = int(stat.parent.name)
        names[pid] = text[text.index("(") + 1:text.rindex(")")]
        parents[pid] = int(text[text.rindex(")") + 2:].split()[1])
    threads = []
    for pid, name in names.items():
        ancestor = parents.get(pid)
        while ancestor not in (None, 0, 1, os.getpid()):
            ancestor = parents.get(ancestor)
        if ancestor == os.getpid() and name.startswith("chrom"):
            threads += [int(task.name) for task in Path(f"/proc/{pid}/task").glob("[0-9]*")]
    return threads


async def keep_class_priority() -> None:
    """Every second, Chromium's threads back to the class's priority (see the module's text);
    until cancelled."""
    while True:
        for thread in class_chromium_threads():
            try:
                if os.getpriority(os.PRIO_PROCESS, thread) < CLASS_NICENESS:
                    os.setpriority(os.PRIO_PROCESS, thread, CLASS_NICENESS)
            except OSError:  # a thread that just ended
                continue
        await asyncio.sleep(1.0)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=30)
    parser.add_argument("--tabs", type=int, default=2)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--every", type=int, default=CHANGE_EVERY,
                        help="seconds between one member's changes of δ")
    parser.add_argument("--sweepers", type=int, default=3,
                        help="clients besides the class that sweep the costliest real arm")
    parser.add_argument("--non-readers", type=int, default=1,
                        help="clients besides the class that download and read nothing")
    parser.add_argument("--send-every", type=int, default=SEND_EVERY,
                        help="seconds between the instructor's sends to the class (0: no "
                             "instructor)")
    args = parser.parse_args()
    with serve_flexarm("--instructor-token", SECRET) as served:
        # The class runs on this machine too; in a classroom it runs on the students' own. At a
        # lower CPU priority than the server, it measures the server rather than competing
        # with it for the cores (the Chromium tabs, started later, inherit the priority).
        os.nice(CLASS_NICENESS)
        m = asyncio.run(soak(served, args.clients, args.tabs, args.minutes * 60, args.every,
                             args.sweepers, args.non_readers, args.send_every))
    memory = m["memory_mb"]
    after_warm_up = memory[min(len(memory) - 1, int(WARM_UP_S / 5))]  # sampled every 5 s
    peak = max(memory[int(WARM_UP_S / 5):] or memory)
    growth = (peak - after_warm_up) / after_warm_up
    median = statistics.median(m["latencies"]) if m["latencies"] else float("inf")
    slowest_frames = min(m["frame_rates"])
    checks = {
        "no errors": not m["errors"],
        f"median update <= {TARGET_MEDIAN_S * 1e3:.0f} ms": median <= TARGET_MEDIAN_S,
        f"playback >= {TARGET_FRAMES_PER_S:g} frames/s per tab":
            slowest_frames >= TARGET_FRAMES_PER_S,
        f"memory after {WARM_UP_S:g} s grows <= {MEMORY_GROWTH_LIMIT:.0%}":
            growth <= MEMORY_GROWTH_LIMIT,
        f"every send reaches every tab within {TARGET_SEND_S:g} s":
            not args.send_every or (bool(m["sends"]) and max(m["sends"]) <= TARGET_SEND_S),
    }
    figures = {
        "clients": args.clients, "tabs": args.tabs, "sweepers": args.sweepers,
        "non_readers": args.non_readers, "seconds": round(m["seconds"]),
        "change_every_s": args.every,
        "updates": len(m["latencies"]), "median_update_s": median,
        "p95_update_s": (statistics.quantiles(m["latencies"], n=20)[-1]
                         if len(m["latencies"]) > 1 else median),
        "downloads": m["downloads"], "errors": len(m["errors"]),
        "slowest_frames_per_s": slowest_frames,
        "median_frames_per_s": statistics.median(m["frame_rates"]),
        "rss_mb_after_warm_up": after_warm_up, "rss_mb_peak_after_warm_up": peak,
        "rss_mb_end": memory[-1],
        "rss_growth_after_warm_up": growth,
        "sends": len(m["sends"]), "slowest_send_s": max(m["sends"], default=None),
        "median_send_s": statistics.median(m["sends"]) if m["sends"] else None,
        "checks": checks,
        "first_errors": m["errors"][:20], "rss_mb": memory,
        "frames_per_s": {"websocket": m["frame_rates"][:args.clients],  # each tab's
                         "chromium": m["frame_rates"][args.clients:]},
    }
    RESULTS.write_text(json.dumps(figures, indent=2, ensure_ascii=False) + "\n")
    print(f"{args.clients} websocket clients + {args.tabs} Chromium tabs, each changing δ "
          f"every {args.every} s, beside {args.sweepers} sweeping the costliest real arm and "
          f"{args.non_readers} reading nothing, for {m['seconds'] / 60:.1f} min: "
          f"{len(m['latencies'])} "
          "updates, median "
          f"{median * 1e3:.0f} ms (95th percentile {figures['p95_update_s'] * 1e3:.0f} ms); "
          f"{m['downloads']} downloads; {len(m['errors'])} errors; playback "
          f"{slowest_frames:.1f} frames/s in the slowest tab (median "
          f"{figures['median_frames_per_s']:.1f}; the Chromium tabs "
          f"{', '.join(f'{r:.1f}' for r in figures['frames_per_s']['chromium'])}); server RSS "
          f"{after_warm_up:.0f} MB after "
          f"{WARM_UP_S:g} s, at most {peak:.0f} MB after it ({growth:+.1%}), "
          f"{memory[-1]:.0f} MB at the end; {len(m['sends'])} sends to the class, the slowest "
          f"reaching every tab in {max(m['sends'], default=float('nan')):.2f} s")
    for name, ok in checks.items():
        print(f"  {'pass' if ok else 'FAIL'}  {name}")
    for error in m["errors"][:10]:
        print(f"  error: {error}", file=sys.stderr)
    return 0 if all(checks.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
