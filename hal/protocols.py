"""One small Protocol per device. Real backends (hal/backends) and simulated devices (sim_hal)
both implement these, so the loop cannot tell them apart.

Lifecycle (DESIGN.md): open -> arm (outputs live) -> write... -> safe (outputs zero) -> close.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from hal.messages import Frame, SinusoidSet


@runtime_checkable
class Clock(Protocol):
    """The only thing in the project that reads or waits on time."""

    def now_ns(self) -> int:
        """Current loop time, ns. RT-safe."""
        ...

    def sleep_until(self, t_ns: int) -> None:
        """Block until now_ns() >= t_ns (a virtual clock jumps there). RT-safe."""
        ...


@runtime_checkable
class Camera(Protocol):
    def open(self) -> None:
        """Connect and start streaming. Not RT-safe."""
        ...

    def read(self) -> Frame | None:
        """Newest frame, or None when no new frame arrived since the last read. RT-safe."""
        ...

    def close(self) -> None: ...


@runtime_checkable
class CoilDriver(Protocol):
    """Three coil currents. A driver that senses the currents it drives (NI current sense,
    the simulated coils) also offers measured_amp_a() -> (x, y, z) amplitude in A, or None
    while it has no measurement yet; the loop logs it each tick next to the command."""

    def open(self) -> None:
        """Connect and configure; outputs stay at zero. Not RT-safe."""
        ...

    def arm(self) -> None:
        """Make outputs live (still zero until the first write)."""
        ...

    def write(self, currents: SinusoidSet, t_apply_ns: int) -> None:
        """Command these currents from loop time t_apply_ns on. RT-safe.

        Raises on any backend fault; the caller then calls safe()."""
        ...

    def safe(self) -> None:
        """Bring every output to zero now. Must never raise; idempotent."""
        ...

    def close(self) -> None:
        """safe(), then release the device."""
        ...
