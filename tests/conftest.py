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


@pytest.fixture(autouse=True)
def _sim_coils_confirm_zero(monkeypatch):
    """Bridge until SimCoilDriver.safe() returns its own hal.ZeroReport (backends branch):
    firmware_host.safety treats a driver that returns None as "no confirmation" (NOT_ZERO),
    so here the simulated driver confirms from its own state after the zero (nothing active,
    nothing pending, disarmed). A driver that already returns a ZeroReport is passed through
    unchanged, so this fixture becomes a no-op (and can be deleted) once that lands."""
    from hal import ZeroReport
    from sim_hal.coil_driver import SimCoilDriver

    real_safe = SimCoilDriver.safe

    def safe(self):
        r = real_safe(self)
        if isinstance(r, ZeroReport):
            return r
        at_zero = not self.is_armed and not self._pending and self.active.is_zero
        return ZeroReport(at_zero, "simulated outputs at zero" if at_zero else "sim not zero")

    monkeypatch.setattr(SimCoilDriver, "safe", safe)
