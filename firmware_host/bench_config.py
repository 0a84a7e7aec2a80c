"""The whole config tree: one section per package's parameter table."""

from __future__ import annotations

from dataclasses import dataclass

from firmware_host.devices import CameraParams, CoilDriverParams
from firmware_host.run_params import RunParams, SafetyParams, TimingParams
from hal import CameraCalibration, CoilParams
from hal.backends.nidaq import NiDaqParams
from hal.backends.scpi_generator import ScpiGeneratorParams
from hal.backends.serial_amp import SerialAmpParams
from hal.backends.usbtmc import UsbtmcParams
from hal.params import section
from servo import ServoParams
from sim_hal import SimParams
from tracker import EstimatorParams, MSFTMParams


@dataclass(frozen=True)
class BenchConfig:
    run: RunParams = section(RunParams)
    safety: SafetyParams = section(SafetyParams)
    timing: TimingParams = section(TimingParams)
    coils: CoilParams = section(CoilParams)
    camera_map: CameraCalibration = section(CameraCalibration)
    tracker: MSFTMParams = section(MSFTMParams)
    estimator: EstimatorParams = section(EstimatorParams)
    servo: ServoParams = section(ServoParams)
    sim: SimParams = section(SimParams)
    # the real bench (run.backend = "bench")
    coil_driver: CoilDriverParams = section(CoilDriverParams)
    nidaq: NiDaqParams = section(NiDaqParams)
    serial_amp: SerialAmpParams = section(SerialAmpParams)
    generator: ScpiGeneratorParams = section(ScpiGeneratorParams)
    usbtmc: UsbtmcParams = section(UsbtmcParams)
    camera: CameraParams = section(CameraParams)

    def __post_init__(self) -> None:
        # Issue 11: with watchdog_ms = 0 a killed or frozen PC leaves the amplifier driving
        # the coils indefinitely; the real bench refuses that unless it is asked for by name.
        sa = self.serial_amp
        if (
            self.run.backend == "bench"
            and self.coil_driver.backend == "serial_amp"
            and sa.watchdog_ms == 0
            and not sa.allow_no_watchdog
        ):
            raise ValueError(
                "serial_amp.watchdog_ms = 0 leaves the coils on if the PC dies: set a "
                "watchdog (e.g. 500 ms), or serial_amp.allow_no_watchdog = true to accept that"
            )
