"""The devices of a run and how they are built: `build_devices` is the one factory of both
the simulated bench and the real one, and `Capabilities.of` resolves, once at wiring, what
optional features the devices have (the loop never looks one up per tick).

Every backend module is imported only here and only when chosen, so a lab PC needs just the
drivers of its own bench, and the simulated bench needs none.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from hal import Camera, Clock, CoilCalibration, CoilDriver, CurrentSense, DeadMan
from hal.backends.opencv_camera import OpenCVCameraParams
from hal.backends.vimba_camera import VimbaCameraParams
from hal.params import param, section


@dataclass(frozen=True)
class CameraParams:
    """[camera]: which real camera, and each backend's own table."""

    backend: str = param(
        "vimba",
        "-",
        doc="vimba: Allied Vision (VmbPy); opencv: UVC camera or video file",
        choices=("vimba", "opencv"),
    )
    vimba: VimbaCameraParams = section(VimbaCameraParams)
    opencv: OpenCVCameraParams = section(OpenCVCameraParams)


@dataclass(frozen=True)
class CoilDriverParams:
    """[coil_driver]: which coil backend drives the amplifiers."""

    backend: str = param(
        "nidaq",
        "-",
        doc="nidaq: CompactDAQ AO; serial_amp: ASCII amplifier; generator: USBTMC SCPI generator",
        choices=("nidaq", "serial_amp", "generator"),
    )


def make_camera(p: CameraParams, clock: Clock) -> Camera:
    """The configured real camera (not opened)."""
    if p.backend == "vimba":
        from hal.backends.vimba_camera import VimbaCamera

        return VimbaCamera(p.vimba, clock)
    from hal.backends.opencv_camera import OpenCVCamera

    return OpenCVCamera(p.opencv, clock)


def make_coil_driver(cfg, cal: CoilCalibration, clock: Clock, period_ns: int) -> CoilDriver:
    """The configured coil backend (not opened); every one checks the current limits."""
    from hal.current_limits import CurrentLimits

    which = cfg.coil_driver.backend
    if which == "nidaq":
        from hal.backends.nidaq import NiDaqCoilDriver

        limits = CurrentLimits.from_calibration(cal, cfg.nidaq.f_max_hz)
        return NiDaqCoilDriver(cfg.nidaq, limits, clock, period_ns)
    if which == "serial_amp":
        from hal.backends.serial_amp import SerialAmpDriver

        return SerialAmpDriver(
            cfg.serial_amp, CurrentLimits.from_calibration(cal, cfg.serial_amp.f_max_hz)
        )
    from hal.backends.scpi_generator import ScpiGeneratorDriver
    from hal.backends.usbtmc import UsbtmcTransport

    # The generator speaks SCPI over USBTMC; the two backends are composed here, since a
    # backend never imports another.
    limits = CurrentLimits.from_calibration(cal, cfg.generator.f_max_hz)
    return ScpiGeneratorDriver(cfg.generator, limits, lambda: UsbtmcTransport.open(cfg.usbtmc))


@dataclass
class Devices:
    clock: Clock
    camera: Camera
    coils: CoilDriver
    truth: Callable[[], object] | None = None  # sim only: for scoring and logging
    frame_truth: Callable[[int], tuple[float, float]] | None = None  # sim: body in frame seq
    # sim on the wall clock: the world's catch-up, lent the loop's wait (RealtimeClock's idle)
    idle: Callable[[], None] | None = None


@runtime_checkable
class CameraReport(Protocol):
    """A camera that reports on itself (the simulated camera rendering in its own process)."""

    realtime_note: str  # what the OS granted the camera's process ("" until it says)
    late_renders: int  # frames not ready when due (wall clock)


@runtime_checkable
class FiniteCamera(Protocol):
    """A camera whose frames come to an end (a replayed video: hal.backends.opencv_camera).

    finished: every frame was delivered (also set when the file was cut short, but then the
    read that found the cut raised, and that is a fault). frames_delivered: frames read so
    far. A live camera of the same class keeps finished False."""

    finished: bool
    frames_delivered: int


@runtime_checkable
class ClockStats(Protocol):
    """A clock that keeps figures on its own precision (firmware_host.realtime.RealtimeClock)."""

    def stats(self) -> dict[str, float]: ...


@dataclass(frozen=True)
class Capabilities:
    """The optional features of a run's devices, resolved once when the loop is wired."""

    sense: Callable[[], tuple[float, float, float] | None] | None  # CurrentSense.measured_amp_a
    pet: Callable[[], None] | None  # DeadMan.pet: once per tick
    dead_man_ms: float  # 0: no hardware dead-man
    camera_report: CameraReport | None
    clock_stats: ClockStats | None
    finite_camera: FiniteCamera | None = None  # a replay: the run ends STOPPED at its end
    idle: Callable[[], None] | None = None  # Devices.idle: for the scheduler's waits

    @classmethod
    def of(cls, dev: Devices) -> Capabilities:
        from firmware_host.realtime import RealtimeClock  # (imports OpenCV: not at module load)

        coils = dev.coils
        dead_man = isinstance(coils, DeadMan)
        return cls(
            sense=coils.measured_amp_a if isinstance(coils, CurrentSense) else None,
            pet=coils.pet if dead_man else None,
            dead_man_ms=float(coils.dead_man_ms) if dead_man else 0.0,
            camera_report=dev.camera if isinstance(dev.camera, CameraReport) else None,
            clock_stats=dev.clock if isinstance(dev.clock, ClockStats) else None,
            finite_camera=dev.camera if isinstance(dev.camera, FiniteCamera) else None,
            idle=dev.idle if isinstance(dev.clock, RealtimeClock) else None,
        )


def build_devices(cfg, start_pose: tuple[float, float, float]) -> Devices:
    """The bench named by run.backend (not opened): the simulated one (its swimmer placed at
    start_pose, x_mm, y_mm, heading_rad), or the real devices of [camera] and [coil_driver]."""
    from firmware_host.realtime import RealtimeClock

    cal = CoilCalibration.from_params(cfg.coils)
    if cfg.run.backend == "bench":
        clock = RealtimeClock.from_params(cfg.timing)  # one clock: the camera maps onto it
        period_ns = round(1e9 / cfg.run.rate_hz)
        return Devices(
            clock=clock,
            camera=make_camera(cfg.camera, clock),
            coils=make_coil_driver(cfg, cal, clock, period_ns),
        )
    from sim_hal import SimBench

    rt = cfg.run.realtime
    bench = SimBench(
        cfg.sim,
        cal,
        cfg.camera_map,
        start_pose=start_pose,
        realtime=rt,
        clock=RealtimeClock.from_params(cfg.timing) if rt else None,
        camera_process=rt and cfg.run.sim_camera_process,
    )
    cam_map = cfg.camera_map

    def frame_truth_mm(seq: int) -> tuple[float, float]:
        """Where the body is drawn in frame seq (wobble included), mm: the tracker's truth."""
        return cam_map.to_mm(*bench.frame_truth(seq).centre_px)

    return Devices(
        clock=bench.clock,
        camera=bench.camera,
        coils=bench.coils,
        truth=bench.truth,
        frame_truth=frame_truth_mm,
        idle=bench.idle if rt else None,
    )
