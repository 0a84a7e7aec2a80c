"""Test doubles for the loop: a fake clock that the test moves, a recording coil driver."""

from __future__ import annotations

from hal import SinusoidSet, ZeroReport


class FakeClock:
    """now_ns() returns what the test set; sleep_until jumps there; work() costs time."""

    def __init__(self, t_ns: int = 0) -> None:
        self.t_ns = t_ns
        self.sleeps: list[int] = []

    def now_ns(self) -> int:
        return self.t_ns

    def sleep_until(self, t_ns: int) -> None:
        self.sleeps.append(t_ns)
        self.t_ns = max(self.t_ns, t_ns)

    def work(self, dt_ns: int) -> None:
        self.t_ns += dt_ns


class RecordingCoils:
    def __init__(self, fail_on_write: int | None = None) -> None:
        self.calls: list[str] = []
        self.writes: list[tuple[SinusoidSet, int]] = []
        self.armed = False
        self.fail_on_write = fail_on_write

    def open(self) -> None:
        self.calls.append("open")

    def arm(self) -> None:
        self.calls.append("arm")
        self.armed = True

    def write(self, currents: SinusoidSet, t_apply_ns: int) -> None:
        if not self.armed:
            raise RuntimeError("write before arm")
        if self.fail_on_write is not None and len(self.writes) == self.fail_on_write:
            raise OSError("amplifier fault")
        self.writes.append((currents, t_apply_ns))

    def safe(self) -> ZeroReport:
        self.calls.append("safe")
        self.armed = False
        return ZeroReport(True, "fake driver: outputs recorded at zero")

    def close(self) -> None:
        self.safe()
        self.calls.append("close")
