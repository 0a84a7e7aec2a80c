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


# `make test` runs the suite on pytest-xdist workers (--dist loadgroup). A group's tests
# run on one worker, one after another:
# - realtime: runs on the wall clock at SCHED_FIFO (two at once would take each other's CPU);
#   the rest of the suite runs beside them on the other workers, which they are built to bear
#   (tests/firmware_host/test_realtime_loop.py judges only what the loop controls);
# - sim_reference / sim_stressed: tests sharing the session's closed-loop runs
#   (tests/firmware_host/conftest.py): the reference O and N runs, the stressed O and N runs;
# - a key may name one test (module::name, a prefix of its node id): the longest key wins;
# - every other module is a group of its own, so that its module-scoped fixtures (a rendered
#   scene, a closed-loop run) are made once, not once per worker.
XDIST_GROUPS = {
    "tests/firmware_host/test_realtime_loop.py": "realtime",
    "tests/tools/test_timing_audit.py": "realtime",
    "tests/firmware_host/test_closed_loop.py": "sim_reference",
    "tests/firmware_host/test_servo_scenarios.py": "sim_reference",
    "tests/firmware_host/test_servo_scenarios.py::test_stressed": "sim_stressed",
    # one Chromium and one Playwright driver for both browser modules (the session's browser,
    # tests/firmware_host/console/conftest.py): ~2-3 s of CPU less than one each
    "tests/firmware_host/console/test_browser_stack.py": "browser",
    "tests/firmware_host/console/test_browser_page.py": "browser",
    # two independent closed loops: one worker each
    "tests/tracker/test_closed_loop_appearance.py::test_a_swimmer_of_another_look_completes"
    "_path_o_like_the_reference[low_contrast]": "appearance_low_contrast",
}

# A worker takes the next group in the queue when it is nearly out of work, so the longest
# groups go first (longest processing time first): what is left at the end is short, and no
# worker starts a 60 s group when the others are about to finish. Seconds on one worker of
# `make test` on this 2-core machine (2026-12-16 09:45, after issue 10's cuts, quiet,
# `--durations=0` summed per group); a group not listed is under 2 s. Nothing but the order
# depends on these figures.
GROUP_COST_S = {
    "realtime": 42,  # the wall clock: 20 s run, 12 fault runs, the SIGINT run, the 2 s audit
    "browser": 22,  # a live console run and the page against a scripted server
    "sim_reference": 13,
    "sim_stressed": 8,
    "tests/tools/test_sweep_dask.py": 7,  # two Dask clusters, 8 short runs
    "tests/firmware_host/test_ticklog.py": 7,  # 10^7 rows in a subprocess
    "tests/servo/test_closed_loop.py": 7,
    "tests/tracker/test_msftm_challenges.py": 6,
    "tests/tracker/test_closed_loop_appearance.py": 5,
    "appearance_low_contrast": 4,
    "tests/tools/test_bench_tracker.py": 4,
    "tests/tools/test_calibrate_camera.py": 4,
    "tests/firmware_host/console/test_app.py": 4,
    "tests/tools/test_characterize.py": 3,
    "tests/sim_hal/test_amp_emulator.py": 3,
    "tests/firmware_host/console/test_record.py": 3,
    "tests/tracker/test_polarity.py": 3,
    "tests/firmware_host/test_operator.py": 3,
    "tests/tracker/test_msftm.py": 2,
    "tests/tools/test_fault_campaign.py": 2,
    "tests/hal/backends/test_nidaq_interpreter.py": 2,
    "tests/tracker/test_estimator.py": 2,
}


def xdist_group_of(nodeid: str) -> str:
    module = nodeid.split("::")[0]
    keys = [k for k in XDIST_GROUPS if nodeid.startswith(k) and (k == module or "::" in k)]
    return XDIST_GROUPS[max(keys, key=len)] if keys else module


def pytest_configure(config):
    # xdist orders the groups by their number of tests unless told not to; the order of the
    # collection (longest first, below) is the one wanted
    if hasattr(config.option, "loadscopereorder"):
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(config, items):
    groups = {}
    for item in items:
        groups[item] = group = xdist_group_of(item.nodeid)
        item.add_marker(pytest.mark.xdist_group(group))
    # longest groups first; a group's tests stay together and in file order (stable sort)
    first = {}
    for i, item in enumerate(items):
        first.setdefault(groups[item], i)
    items.sort(key=lambda it: (-GROUP_COST_S.get(groups[it], 0), first[groups[it]]))
    if config.getoption("--hardware"):
        return
    skip = pytest.mark.skip(reason="needs the real bench: run with --hardware on the lab PC")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)
