"""Fixtures for the explorer's tests: a viser server in-process, and for the browser tests a
`flexarm serve` subprocess plus Debian's headless Chromium driven by Playwright."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.ports import SERVING, free_port, stop_process, wait_for_output, wait_for_port

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run",
                 "--disable-quic"]
SERVER_START_TIMEOUT_S = 60.0


@pytest.fixture(scope="session")
def server_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """`flexarm serve --rerun off` on a free loopback port."""
    port = free_port()
    log = tmp_path_factory.mktemp("serve") / "serve.log"
    flexarm = Path(sys.executable).with_name("flexarm")
    with log.open("w") as out:
        process = subprocess.Popen(
            [str(flexarm), "serve", "--host", "127.0.0.1", "--port", str(port), "--rerun", "off"],
            stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        try:
            wait_for_port(port, process, SERVER_START_TIMEOUT_S, "flexarm serve")
        except RuntimeError as exc:
            raise RuntimeError(f"{exc}\n{log.read_text()}") from exc
        # Tabs that connect before the server guards them are disconnected (a browser
        # reconnects, a test's websocket client does not): wait until it says so.
        wait_for_output(log.read_text, SERVING, process, SERVER_START_TIMEOUT_S, "flexarm serve")
        yield f"http://127.0.0.1:{port}"
    finally:
        stop_process(process)


@pytest.fixture(scope="session")
def browser() -> Iterator[object]:
    """Headless Chromium; skipped only when it is absent locally, never in CI."""
    if shutil.which(CHROMIUM) is None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"{CHROMIUM} is missing in CI (.ci/run installs Debian's chromium)")
        pytest.skip(f"{CHROMIUM} not installed (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield browser
        browser.close()
