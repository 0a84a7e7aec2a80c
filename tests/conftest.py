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


# `make test` runs the suite on two pytest-xdist workers (--dist loadgroup). A group's tests
# run on one worker, one after another:
# - realtime: runs on the wall clock at SCHED_FIFO (two at once would take each other's CPU);
#   the rest of the suite runs beside them on the other worker, which they are built to bear
#   (tests/firmware_host/test_realtime_loop.py judges only what the loop controls);
# - sim_runs: modules sharing the session's closed-loop runs (tests/firmware_host/conftest.py);
# - every other module is a group of its own, so that its module-scoped fixtures (a rendered
#   scene, a closed-loop run) are made once, not once per worker.
XDIST_GROUPS = {
    "tests/firmware_host/test_realtime_loop.py": "realtime",
    "tests/tools/test_timing_audit.py": "realtime",
    "tests/firmware_host/test_closed_loop.py": "sim_runs",
    "tests/firmware_host/test_servo_scenarios.py": "sim_runs",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        module = item.nodeid.split("::")[0]
        item.add_marker(pytest.mark.xdist_group(XDIST_GROUPS.get(module, module)))
    if config.getoption("--hardware"):
        return
    skip = pytest.mark.skip(reason="needs the real bench: run with --hardware on the lab PC")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)
