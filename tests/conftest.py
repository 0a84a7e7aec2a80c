"""`pytest -m hardware --hardware` runs the tests that need the real bench; without
--hardware they are skipped with the reason.

Property tests (hypothesis) draw their examples from a fixed seed, like every other random
draw here: a run of make test is the same run everywhere (a failure found by a random search
would otherwise show up on one CI run in many and not again)."""

import pytest
from hypothesis import settings

settings.register_profile("seeded", derandomize=True)
settings.load_profile("seeded")


def pytest_addoption(parser):
    parser.addoption("--hardware", action="store_true", help="run tests that need the bench")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--hardware"):
        return
    skip = pytest.mark.skip(reason="needs the real bench: run with --hardware on the lab PC")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)
