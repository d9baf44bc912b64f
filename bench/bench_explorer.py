"""The explorer rows of the benchmark (the README's speed targets): `flexarm serve` driven by
headless Chromium.

- slider change to updated metrics: one tab, playback paused, the δ control's value typed (its
  slider moves with it) and the time measured until the metrics panel shows the new tf (the
  run's metrics are shown only when it has finished);
- a sweep: one tab, paused, its Sweep tab set to 20 runs of maneuver.delta over the δ slider's
  span; the time from the "Run sweep" click until the status line reports the 20 runs (the
  server sends that after the sweep's charts and its full progress bar, which are then checked
  in the page), over SWEEP_REPEATS sweeps;
- another tab during sweeps: that tab runs its 20-run sweeps back to back while a second tab
  changes δ once a second (as the slider change does); the second tab's update time;
- concurrent sessions: N tabs (20), each changing δ once per second for 60 s; the median
  update time, the errors (timeouts, page errors, failed runs) and the server's memory.

All are timed by the page's own clock, from the input (or click) event that carries the new
value to the moment the new text is in the page (Playwright's own round trips and polling
would add 100s of ms). They are timed without WebGL drawing: the single tab and the two sweep
tabs keep their 3D view (paused, so it is not redrawn continuously; the sweep's charts are
canvases too); the concurrent tabs hide their canvases (`HIDE_3D`), since with software WebGL
one frame takes ~200 ms of a page's main thread and 20 such tabs would take both cores from
the server being measured. (A hidden canvas keeps its size and is still drawn into, once a
second, by Chromium's GPU process: bench/soak.py's tabs also lose their WebGL contexts.)

bench.py calls `run()` when Chromium and Playwright are there; alone:

    .venv/bin/python bench/bench_explorer.py [--sessions 20] [--seconds 60] [--sweep-seconds 30]

(`--sessions 0`: the single-tab and sweep rows only.)
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import json
import shutil
import statistics
import sys
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from pathlib import Path
from typing import Any

import flexarm_core as fc
from app.explorer.controls import SWEEP_COUNTS, SWEEP_PATHS, sweep_span
from flexarm_core.model import build_model
from flexarm_core.reference import plan_reference

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))  # see viser_client.py
from conftest import CHROMIUM, CHROMIUM_ARGS  # the tests' browser, as they run it
from serving import serve_flexarm

FIRST_LOAD_MS = 180_000  # software WebGL is slow to start, more so with many tabs
UPDATE_MS = 30_000
TARGET_LATENCY_S = 0.250
TARGET_CONCURRENT_S = 0.500
TARGET_SWEEP_S = 3.0  # Run sweep to its charts, 20 runs
TARGET_DURING_SWEEP_S = 1.0  # another tab's δ change to its tf while sweeps run (median)
SWEEP_PATH = "maneuver.delta"
SWEEP_RUNS = 20
SWEEP_REPEATS = 5  # sweeps timed in the one tab
SWEEP_LOAD_S = 30.0  # how long the other tab changes δ while sweeps run [s]
SWEEP_MS = 120_000  # a sweep that has not finished by then is an error
assert SWEEP_PATH in SWEEP_PATHS and SWEEP_COUNTS[0] <= SWEEP_RUNS <= SWEEP_COUNTS[1]
SWEEP_OVER = f"Sweep of {SWEEP_PATH}:"  # how the status line starts once a sweep has run
SWEEP_DONE = f"{SWEEP_OVER} {SWEEP_RUNS} runs."  # ... all its runs, none failed
MEMORY_GROWTH_LIMIT = 0.10  # "flat": the server grows by at most 10% over the run
DELTAS = [round(0.10 + 0.01 * k, 2) for k in range(20)]  # δ values cycled through [s]
HIDE_3D = "canvas { display: none !important; }"  # no WebGL drawing in the timed tabs
HIDE_3D_JS = f"""document.addEventListener("DOMContentLoaded", () => {{
  const style = document.createElement("style");
  style.textContent = "{HIDE_3D}";
  document.head.appendChild(style);
}});"""
POLL_MS = 10


def tf_texts() -> dict[float, str]:
    """The metrics panel's tf text for the paper preset at each δ of DELTAS."""
    paper = fc.load_preset("paper")
    model = build_model(paper.arm)
    out = {}
    for delta in DELTAS:
        maneuver = dataclasses.replace(paper.maneuver, delta=delta)
        out[delta] = f"tf = {plan_reference(model, maneuver).tf:.4f} s"
    return out


def first_line(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {(str(exc).splitlines() or [''])[0]}"


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


async def once_a_second(seconds: float, offset: float,
                        change: Callable[[int], Awaitable[None]]) -> None:
    """change(k) once a second for `seconds` of wall-clock time, the first `offset` s late.

    A change that takes longer than a second delays the next one; none starts after
    `seconds`, and one still running then is cancelled, so the schedule ends on time however
    loaded the machine is."""
    await asyncio.sleep(offset)
    start = time.perf_counter()
    deadline = start + seconds

    async def changes() -> None:
        k = 0
        while time.perf_counter() < deadline:
            await change(k)
            k += 1
            await asyncio.sleep(max(0.0, min(start + k, deadline) - time.perf_counter()))

    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(changes(), max(0.0, deadline - time.perf_counter()))


@contextlib.asynccontextmanager
async def memory_samples(measure: Callable[[], float],
                         period_s: float = 5.0) -> AsyncIterator[list[float]]:
    """measure() [MB] on entry, every period_s inside the block, and on exit."""
    memory = [measure()]

    async def sample() -> None:
        while True:
            await asyncio.sleep(period_s)
            memory.append(measure())

    sampler = asyncio.create_task(sample())
    try:
        yield memory
    finally:
        sampler.cancel()
        memory.append(measure())


class Tab:
    """One browser context on the explorer: its own session on the server."""

    def __init__(self, page: Any, texts: dict[float, str]) -> None:
        self.page = page
        self.texts = texts
        self.errors: list[str] = []
        page.on("pageerror", lambda exc: self.errors.append(f"page error: {exc}"))
        self.k = 0
        self.opened = False

    async def wait_for_text(self, text: str, timeout_ms: float) -> None:
        await self.page.wait_for_function("t => document.body.innerText.includes(t)",
                                          arg=text, timeout=timeout_ms, polling=POLL_MS)

    async def open(self, url: str, hide_3d: bool = False) -> None:
        if hide_3d:
            await self.page.add_init_script(HIDE_3D_JS)
        await self.page.goto(url, timeout=FIRST_LOAD_MS)
        await self.wait_for_text(self.texts[0.1], FIRST_LOAD_MS)
        # A DOM click: Playwright's input click waits for a rendered frame, which a tab busy
        # with software WebGL may not give in time while other tabs are open.
        await self.page.get_by_role("button", name="Pause").dispatch_event("click",
                                                                           timeout=UPDATE_MS)
        await self.page.get_by_role("button", name="Play").wait_for(timeout=UPDATE_MS)
        await self.show_maneuver()
        self.opened = True

    async def show_maneuver(self) -> None:
        """The Maneuver tab of the controls, where δ is (a page opens on "Start here"): a
        pointer's click (a tab ignores a DOM click event)."""
        await self.page.get_by_role("tab", name="Maneuver").click(timeout=UPDATE_MS)

    def row(self, label: str) -> Any:
        """The control labelled `label`: its label, slider and number box."""
        return self.page.locator("label", has_text=label).locator(
            "xpath=ancestor::div[.//input[not(@type='hidden')]][1]")

    def box(self, label: str) -> Any:
        """The typeable box of the control labelled `label` (a number box or a slider's)."""
        return self.row(label).locator("input:not([type=hidden])").last

    async def change(self) -> float:
        """Type the next δ and wait for its tf in the metrics: seconds from the input event
        that carries the new value (viser sends it to the server at once) until the new tf is
        in the page, both by the page's own clock, so Playwright's round trips don't count."""
        self.k += 1
        return await self.set_delta(DELTAS[self.k % len(DELTAS)])

    async def set_delta(self, delta: float) -> float:
        """Type δ and wait for its tf in the metrics (see `change`) [s]."""
        box = self.box("δ [s]")
        await box.evaluate(WATCH_JS, self.texts[delta])
        await box.fill(str(delta), timeout=UPDATE_MS)
        await box.press("Tab", timeout=UPDATE_MS)
        await self.wait_for_text(self.texts[delta], UPDATE_MS)
        elapsed_ms = await self.page.evaluate(
            "() => window.flexarmUpdate.then(([start, end]) => end - start)")
        return elapsed_ms / 1000

    async def set_up_sweep(self) -> None:
        """The Sweep tab, its value SWEEP_PATH (chosen if another is shown) and SWEEP_RUNS runs
        typed; From and To stay at the value's slider span."""
        await self.page.get_by_role("tab", name="Sweep").click(timeout=UPDATE_MS)
        vary = self.box("Vary")
        if await vary.input_value(timeout=UPDATE_MS) != SWEEP_PATH:
            await vary.click(timeout=UPDATE_MS)
            await self.page.get_by_role("option", name=SWEEP_PATH, exact=True).click(
                timeout=UPDATE_MS)
        count = self.box("Number of runs")
        await count.fill(str(SWEEP_RUNS), timeout=UPDATE_MS)
        await count.press("Tab", timeout=UPDATE_MS)
        shown = (await vary.input_value(timeout=UPDATE_MS),
                 await count.input_value(timeout=UPDATE_MS))
        if shown != (SWEEP_PATH, str(SWEEP_RUNS)):
            raise RuntimeError(f"the Sweep tab shows {shown}, not {(SWEEP_PATH, SWEEP_RUNS)}")

    async def start_sweep(self) -> None:
        """Press "Run sweep", watching for its status line (`finish_sweep` waits for it)."""
        run = self.page.get_by_role("button", name="Run sweep")
        await run.evaluate(WATCH_JS, {"text": SWEEP_OVER, "event": "click"})
        # A DOM click, as for Pause in `open`: no wait for a rendered frame.
        await run.dispatch_event("click", timeout=UPDATE_MS)

    async def finish_sweep(self) -> float:
        """Seconds from the "Run sweep" click until the status line reports the sweep's runs
        (the page's clock); an error unless it reports SWEEP_RUNS runs and none failed."""
        watched = await self.page.wait_for_function(
            "() => window.flexarmUpdated && [...window.flexarmUpdated, "
            "document.querySelector('.flexarm-status').innerText]",
            timeout=SWEEP_MS, polling=POLL_MS)
        start, end, status = await watched.json_value()
        if status.strip() != SWEEP_DONE:
            raise RuntimeError(f"sweep status: {status}")
        return (end - start) / 1000

    async def check_sweep_shown(self) -> None:
        """The finished sweep in the page: the progress bar full and the tf chart against the
        swept value visible."""
        await self.page.wait_for_function(
            "() => [...document.querySelectorAll('[role=progressbar]')]"
            ".some(bar => bar.getAttribute('aria-valuenow') === '100')",
            timeout=UPDATE_MS, polling=POLL_MS)
        await self.page.locator(".uplot", has_text=f"tf [s] against {SWEEP_PATH}").wait_for(
            timeout=UPDATE_MS)


# Records [event time, time the text appeared] for one change in window.flexarmUpdate (a
# promise) and window.flexarmUpdated (null until then). The watch is the text, timed from the
# element's next "input" event, or {text, event} for another event ("click"). The text must
# appear anew: if it is in the page at the event (a status line that will say the same again),
# the time is taken once it has gone and come back.
WATCH_JS = """(element, watch) => {
  const {text, event} = typeof watch === "string" ? {text: watch, event: "input"} : watch;
  window.flexarmUpdated = null;
  window.flexarmUpdate = new Promise(resolve => {
    let start = null, gone = false;
    const seen = () => document.body.textContent.includes(text);
    element.addEventListener(event, () => { start = performance.now(); gone = !seen(); },
                             {once: true});
    const observer = new MutationObserver(() => {
      if (start === null) return;
      if (!seen()) { gone = true; return; }
      if (gone) {
        observer.disconnect();
        window.flexarmUpdated = [start, performance.now()];
        resolve(window.flexarmUpdated);
      }
    });
    observer.observe(document.body, {subtree: true, childList: true, characterData: true});
  });
}"""


def within(t: float, spans: list[tuple[float, float]]) -> bool:
    """Whether t falls inside one of `spans` ([start, end] on the same clock)."""
    return any(a <= t <= b for a, b in spans)


async def measure_sweeps(browser: Any, url: str, texts: dict[float, str], repeats: int,
                         seconds: float) -> dict[str, Any]:
    """One tab's 20-run sweeps (`repeats`, one after another), then the same tab sweeping back
    to back while a second tab changes δ once a second for `seconds`."""
    contexts = [await browser.new_context(viewport={"width": 1280, "height": 800})
                for _ in range(2)]
    try:
        sweeper, other = [Tab(await c.new_page(), texts) for c in contexts]
        await sweeper.open(url)
        await sweeper.set_up_sweep()
        alone = []
        for _ in range(repeats):
            await sweeper.start_sweep()
            alone.append(await sweeper.finish_sweep())
            await sweeper.check_sweep_shown()

        await other.open(url)
        errors: list[str] = []
        changes: list[tuple[float, float | None]] = []  # (began, seconds or None: not shown)
        cut = 0  # changes still waiting for their tf when the schedule ended
        spans: list[tuple[float, float]] = []  # each sweep under load, click to its status
        loaded: list[float] = []
        sweeping, done = asyncio.Event(), asyncio.Event()

        async def sweeps() -> None:
            try:
                while not done.is_set():
                    await sweeper.start_sweep()
                    began = time.perf_counter()  # the click has been given
                    sweeping.set()
                    loaded.append(await sweeper.finish_sweep())
                    spans.append((began, time.perf_counter()))
            except Exception as exc:  # a sweep that failed or timed out: an error of the run
                errors.append(f"sweep: {first_line(exc)}")
            finally:
                sweeping.set()

        async def change(_: int) -> None:
            nonlocal cut
            began, seconds_taken = time.perf_counter(), None
            try:
                seconds_taken = await other.change()
            except asyncio.CancelledError:  # the schedule ended first
                cut += 1
                raise
            except Exception as exc:  # a timeout is an error of the run, not ours
                errors.append(first_line(exc))
            finally:
                changes.append((began, seconds_taken))

        back_to_back = asyncio.create_task(sweeps())
        await sweeping.wait()  # the first sweep has been asked for
        await once_a_second(seconds, 0.0, change)
        done.set()
        await back_to_back  # ends with the sweep in progress
        errors.extend(sweeper.errors + other.errors)
    finally:
        for c in contexts:
            await c.close()
    during = [seconds for began, seconds in changes if within(began, spans)]
    return {"alone": alone, "latencies": [s for s in during if s is not None],
            "errors": errors, "loaded": loaded, "changes": len(changes), "during": len(during),
            "cut": cut}


async def measure(url: str, server_pid: int, changes: int, sessions: int,
                  seconds: float, sweep_seconds: float) -> dict[str, Any]:
    from playwright.async_api import async_playwright

    texts = tf_texts()
    async with async_playwright() as pw:
        browser = await pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            # One tab, sequential changes.
            context = await browser.new_context(viewport={"width": 1280, "height": 800})
            tab = Tab(await context.new_page(), texts)
            await tab.open(url)
            single = [await tab.change() for _ in range(changes)]
            await context.close()

            # Sweeps in one tab, alone and beside another tab's changes.
            try:
                sweeps: dict[str, Any] = await measure_sweeps(browser, url, texts,
                                                              SWEEP_REPEATS, sweep_seconds)
            except Exception as exc:  # reported in the sweep rows; the other rows go on
                sweeps = {"error": first_line(exc)}
            if sessions == 0:
                return {"single": single, "sweeps": sweeps}

            # Many tabs, each changing a value once per second.
            contexts = [await browser.new_context(viewport={"width": 1280, "height": 800})
                        for _ in range(sessions)]
            tabs = [Tab(await c.new_page(), texts) for c in contexts]
            opened = time.perf_counter()
            errors: list[str] = []
            for k, t in enumerate(tabs):  # one after another: all at once starves them all
                try:
                    await t.open(url, hide_3d=True)
                except Exception as exc:  # the explorer did not come up in this tab
                    errors.append(f"tab {k} did not open: {first_line(exc)}")
                print(f"    tab {k + 1}/{sessions} open after {time.perf_counter() - opened:.0f} s",
                      file=sys.stderr, flush=True)
            open_s = time.perf_counter() - opened
            tabs = [t for t in tabs if t.opened]
            latencies: list[float] = []

            async def change(t: Tab) -> None:
                try:
                    latencies.append(await t.change())
                except Exception as exc:  # a timeout is an error of the run, not ours
                    errors.append(first_line(exc))

            async with memory_samples(lambda: rss_mb(server_pid)) as memory:
                await asyncio.gather(*(once_a_second(seconds, k / sessions,
                                                     lambda _, t=t: change(t))
                                       for k, t in enumerate(tabs)))
            for t in tabs:
                errors.extend(t.errors)
                status = await t.page.locator(".flexarm-status").inner_text(timeout=UPDATE_MS)
                if "failed" in status.lower():
                    errors.append(f"status: {status}")
            for c in contexts:
                await c.close()
        finally:
            await browser.close()
    return {"single": single, "sweeps": sweeps, "latencies": latencies, "errors": errors,
            "memory_mb": memory, "open_s": open_s, "tabs": len(tabs)}


def available() -> str | None:
    """Why the explorer rows cannot run here, or None."""
    if shutil.which(CHROMIUM) is None:
        return f"{CHROMIUM} not installed"
    try:
        import playwright.async_api  # noqa: F401
    except ImportError:
        return "playwright not installed"
    return None


def sweep_rows(m: dict[str, Any], seconds: float) -> list[dict[str, Any]]:
    """The two sweep rows from measure_sweeps' figures (error rows if it could not run)."""
    alone_case = f"explorer: {SWEEP_RUNS}-run δ sweep, Run → chart"
    during_case = "explorer: other tab's slider latency during a sweep"
    if "error" in m:
        return [{"case": case, "unit": "s", "samples": [], "target": target,
                 "error": m["error"]}
                for case, target in ((alone_case, TARGET_SWEEP_S),
                                     (during_case, TARGET_DURING_SWEEP_S))]
    lo, hi = sweep_span(SWEEP_PATH)
    loaded, errors = m["loaded"], m["errors"]
    loaded_text = (f"{len(loaded)} sweeps, median {statistics.median(loaded):.2f} s"
                   if loaded else "no sweep finished")
    veto = (f"{len(errors)} errors" if errors else
            "no δ change shown while a sweep ran" if not m["latencies"] else None)
    return [
        {"case": alone_case, "unit": "s", "samples": m["alone"], "target": TARGET_SWEEP_S,
         "note": f"headless Chromium, paused; δ from {lo:g} to {hi:g} s; from the Run sweep "
                 f"click to the status line's “{SWEEP_RUNS} runs”, with the progress bar full "
                 "and the tf chart shown"},
        {"case": during_case, "unit": "s", "samples": m["latencies"],
         "target": TARGET_DURING_SWEEP_S, "veto": veto,
         "note": f"2 headless Chromium tabs, paused: one runs {SWEEP_RUNS}-run δ sweeps back to "
                 f"back ({loaded_text}), the other changes δ once a second for {seconds:g} s; "
                 f"the {m['during']} of its {m['changes']} changes made while a sweep ran "
                 f"({m['cut']} still waiting for its tf at the end); {len(errors)} errors",
         "extra": {"errors": errors[:20], "sweep_s": loaded}},
    ]


def run(sessions: int = 20, seconds: float = 60.0, changes: int = 15,
        sweep_seconds: float = SWEEP_LOAD_S) -> list[dict[str, Any]]:
    """The explorer rows, as dicts of bench.Row fields: one tab's update latency, a sweep and
    another tab's update latency during sweeps, and with sessions > 0 the concurrent
    sessions."""
    with serve_flexarm() as served:
        m = asyncio.run(measure(served.url, served.pid, changes, sessions, seconds,
                                sweep_seconds))
    single = {"case": "explorer: slider change to updated metrics, 1 tab", "unit": "s",
              "samples": m["single"], "target": TARGET_LATENCY_S,
              "note": "headless Chromium, paused; from the δ input event to the new tf in the page"}
    sweeps = sweep_rows(m["sweeps"], sweep_seconds)
    if sessions == 0:
        return [single, *sweeps]
    memory = m["memory_mb"]
    growth = (memory[-1] - memory[0]) / memory[0]
    errors = m["errors"]  # tabs that did not open, changes that timed out, page errors
    concurrent_ok = not errors and growth <= MEMORY_GROWTH_LIMIT
    return [
        single,
        *sweeps,
        {"case": f"explorer: {sessions} sessions, 1 change/s each for {seconds:g} s",
         "unit": "s", "samples": m["latencies"], "target": TARGET_CONCURRENT_S,
         "veto": None if concurrent_ok else (
             f"{len(errors)} errors" if errors else f"server memory grew {growth:.0%}"),
         "note": f"{m['tabs']} of {sessions} tabs opened in {m['open_s']:.0f} s; "
                 f"{len(errors)} errors; server RSS {memory[0]:.0f} → {memory[-1]:.0f} MB "
                 f"({growth:+.1%})",
         "extra": {"errors": errors[:20], "server_rss_mb": memory, "open_s": m["open_s"]}},
    ]


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=int, default=20)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--changes", type=int, default=15)
    parser.add_argument("--sweep-seconds", type=float, default=SWEEP_LOAD_S,
                        help="how long the other tab changes δ while sweeps run")
    args = parser.parse_args()
    reason = available()
    if reason:
        raise SystemExit(f"explorer benchmark unavailable: {reason}")
    print(json.dumps(run(args.sessions, args.seconds, args.changes, args.sweep_seconds),
                     indent=2, ensure_ascii=False))
