"""Browser fixtures: headless Chromium through Playwright for Python, Debian's own build.

Never `playwright install`: the browser is /usr/bin/chromium (apt-get install -y chromium
chromium-driver), launched with `executable_path`. Without it (or without the playwright
package) the browser tests skip with one line saying how to install it; with CI=true they
fail instead, so a CI machine that lost its browser does not pass by running nothing.

Screenshots and other artefacts go to tests/firmware_host/console/artifacts/ (ignored by git).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

ARTIFACTS = Path(__file__).resolve().parent / "artifacts"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    # a test page in the background must keep its timers (heartbeat) and frames going
    "--disable-background-timer-throttling",
    "--disable-renderer-backgrounding",
    "--disable-backgrounding-occluded-windows",
]
INSTALL_HINT = (
    "headless Chromium not found: apt-get install -y chromium chromium-driver "
    "and pip install -e '.[dev]' (playwright); CI=true makes this a failure"
)


# Playwright's wait_for_function runs its predicate at every animation frame unless given a
# polling interval: each wait would keep Chromium producing (and the test's node driver
# following) 60 frames a second. Every wait of these tests polls at this interval instead.
POLL_MS = 20


def wait_js(page, expression: str, arg=None, timeout: float | None = None):
    """page.wait_for_function(expression, arg=arg, timeout=timeout [ms]), polled every
    POLL_MS: the JS handle of the first truthy value."""
    return page.wait_for_function(expression, arg=arg, timeout=timeout, polling=POLL_MS)


def chromium_path() -> str | None:
    """$CHROMIUM if set (and there), else Debian's /usr/bin/chromium, else chromium on PATH."""
    if "CHROMIUM" in os.environ:
        path = os.environ["CHROMIUM"]
        return path if os.path.exists(path) else None
    return "/usr/bin/chromium" if os.path.exists("/usr/bin/chromium") else shutil.which("chromium")


def _missing(reason: str):
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"CI=true and {reason}")
    pytest.skip(reason)


@pytest.fixture(scope="session")
def browser():
    exe = chromium_path()
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _missing(INSTALL_HINT)
    if exe is None:
        _missing(INSTALL_HINT)
    ARTIFACTS.mkdir(exist_ok=True)
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS, headless=True)
        yield b
        b.close()


@pytest.fixture
def new_page(browser):
    """new_page(url) -> a page in a fresh context (own cookies), closed after the test."""
    contexts = []

    def make(url: str, init_script: str | None = None, viewport=(1400, 900)):
        ctx = browser.new_context(viewport={"width": viewport[0], "height": viewport[1]})
        ctx.set_default_timeout(15_000)  # an upper bound for a loaded machine, never a wait
        if init_script:
            ctx.add_init_script(init_script)
        contexts.append(ctx)
        page = ctx.new_page()
        page.goto(url)
        return page

    yield make
    for ctx in contexts:
        ctx.close()
