"""One small Protocol per device. Real backends (hal/backends) and simulated devices (sim_hal)
both implement these, so the loop cannot tell them apart.

Lifecycle (DESIGN.md): open -> arm (outputs live) -> write... -> safe (outputs zero) -> close.
"""

from __future__ import annotations

from dataclasses import dataclass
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


@dataclass(frozen=True, slots=True)
class ZeroReport:
    """What CoilDriver.safe() knows about the outputs after it commanded zero.

    confirmed: the device itself said the outputs are at zero (sensed currents under the
               limit, the amplifier's status reply, DAQmx's write result). False when the
               zero could not be sent, was not acknowledged, or could not be checked.
    how:       in words, what confirmed it ("sensed |i| < 5 mA", "amplifier STATUS OFF") or
               what failed ("no reply to OUT 0 within 50 ms"); shown to the operator.
    """

    confirmed: bool
    how: str


@runtime_checkable
class CoilDriver(Protocol):
    """Three coil currents. Optional features are the small capability Protocols below
    (CurrentSense, DeadMan, Diagnostics), resolved once when the devices are wired."""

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

    def safe(self) -> ZeroReport:
        """Bring every output to zero now and say whether the device confirmed it.
        Must never raise; idempotent."""
        ...

    def close(self) -> None:
        """safe(), then release the device."""
        ...


# ---- optional capabilities of a coil driver (isinstance-checked once, at wiring) ----------


@runtime_checkable
class CurrentSense(Protocol):
    """A driver that senses the currents it drives (NI AI current sense, the simulated coils)."""

    def measured_amp_a(self) -> tuple[float, float, float] | None:
        """Sensed amplitude per axis, A, or None while nothing is measured yet. RT-safe."""
        ...


@runtime_checkable
class DeadMan(Protocol):
    """A driver whose hardware zeroes the outputs by itself when the host stops petting it
    (the serial amplifier's watchdog, the cDAQ chassis watchdog timer)."""

    def pet(self) -> None:
        """Tell the hardware the host is alive; called once per tick. RT-safe."""
        ...

    @property
    def dead_man_ms(self) -> float:
        """How long after the last pet the hardware zeroes the outputs, ms (0: none)."""
        ...


@runtime_checkable
class Diagnostics(Protocol):
    """A driver that can describe its protections and health in words (doctor, console)."""

    def diagnostics(self) -> dict[str, object]:
        """Plain-data description: protections present, counters, last error. Not RT-safe."""
        ...
