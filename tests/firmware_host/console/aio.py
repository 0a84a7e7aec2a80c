"""asyncio for the console tests: in a thread of its own, since the browser tests' Playwright
(sync API) keeps an event loop running in the main thread for the whole session."""

from __future__ import annotations

import asyncio
from concurrent.futures import ThreadPoolExecutor


def run(coro, timeout_s: float = 60.0):
    """Run a coroutine to its end on a fresh event loop in another thread; its result."""
    with ThreadPoolExecutor(1) as pool:
        return pool.submit(asyncio.run, asyncio.wait_for(coro, timeout_s)).result()
