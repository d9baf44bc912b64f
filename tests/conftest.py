"""Fixtures for the explorer's tests: a `flexarm serve` subprocess for the browser tests, and
Debian's headless Chromium driven by Playwright."""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator

import pytest
from serving import serve_flexarm

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run",
                 "--disable-quic"]


@pytest.fixture(scope="session")
def server_url() -> Iterator[str]:
    """`flexarm serve --rerun off` on a free loopback port."""
    with serve_flexarm() as served:
        yield served.url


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
