"""Make docs/report.png, the README's picture of an opened report page: the paper preset
compared with the open-loop and nontracking controllers (as "Compare controllers" keeps them),
opened from a file in Debian's headless Chromium with every other request refused, paused
mid-maneuver.

    .venv/bin/python docs/report_screenshot.py
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from playwright.sync_api import Route, sync_playwright

import flexarm_core as fc
from app.report import report_html
from app.runs import KeptRun
from app.style import KEPT

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS.parent / "tests"))
from conftest import CHROMIUM, CHROMIUM_ARGS  # noqa: E402  (the tests' browser, as they run it)

LOAD_MS = 120_000  # software WebGL is slow to start
VIEWPORT = {"width": 1280, "height": 1020}
PAUSE_AT = 0.3  # the scrubber's share of the run where the picture is taken


def main() -> None:
    paper = fc.load_preset("paper")
    kept = [KeptRun(kind, fc.simulate(fc.replace_path(paper, "controller.kind", kind)), color)
            for kind, color in zip(("open-loop", "nontracking"), KEPT, strict=False)]
    with tempfile.TemporaryDirectory() as folder, sync_playwright() as playwright:
        path = Path(folder) / "flexarm-paper.html"
        path.write_text(report_html(fc.simulate(paper), None, kept), encoding="utf-8")
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport=VIEWPORT)

        def only_the_file(route: Route) -> None:
            (route.continue_ if route.request.url == path.as_uri() else route.abort)()

        page.route("**/*", only_the_file)
        page.goto(path.as_uri(), timeout=LOAD_MS)
        player = page.frame_locator("iframe.player")
        scrubber = player.locator(".mantine-Slider-root")
        scrubber.wait_for(timeout=LOAD_MS)
        notice = player.locator(".mantine-Notification-closeButton")  # "software WebGL"
        if notice.count():
            notice.first.click()
        box = scrubber.bounding_box()
        assert box is not None
        scrubber.click(position={"x": PAUSE_AT * box["width"], "y": box["height"] / 2})
        view, shown = player.locator("canvas").first, [b""]
        while shown[-1] != (frame := view.screenshot()):  # until the paused view stands still
            shown.append(frame)
        page.screenshot(path=DOCS / "report.png")
        browser.close()
    print(DOCS / "report.png")


if __name__ == "__main__":
    main()
