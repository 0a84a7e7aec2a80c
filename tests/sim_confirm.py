"""Bridge until SimCoilDriver.safe() returns its own hal.ZeroReport (backends branch).

firmware_host.safety treats a driver that returns None as "no confirmation" (NOT_ZERO, exit
4), so for the tests the simulated driver confirms from its own state after the zero (nothing
active, nothing pending, disarmed). A driver that already returns a ZeroReport is passed
through unchanged, so this becomes a no-op (and can be deleted) once that lands. install() is
called by tests/conftest.py, and by the test scripts run in a subprocess.
"""

from __future__ import annotations

from collections.abc import Callable


def install() -> Callable[[], None]:
    """Patch SimCoilDriver.safe; returns the undo."""
    from hal import ZeroReport
    from sim_hal.coil_driver import SimCoilDriver

    real_safe = SimCoilDriver.safe

    def safe(self):
        r = real_safe(self)
        if isinstance(r, ZeroReport):
            return r
        at_zero = not self.is_armed and not self._pending and self.active.is_zero
        return ZeroReport(at_zero, "simulated outputs at zero" if at_zero else "sim not zero")

    SimCoilDriver.safe = safe

    def undo() -> None:
        SimCoilDriver.safe = real_safe

    return undo
