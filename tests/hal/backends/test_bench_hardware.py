"""Tests that need the real bench: `pytest -m hardware --hardware` on the lab PC.

Without --hardware every test here is skipped with the reason. The devices are read from
the [nidaq], [serial_amp], [usbtmc], [generator] tables of $SWIMMER_BENCH_CONFIG (default
configs/bench.example.toml; a missing table takes the parameter defaults). Currents are kept
to HW_I_MAX_AMP whatever the config says, so the coils barely warm.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

import pytest

from hal import SinusoidSet
from hal.current_limits import CurrentLimits

pytestmark = pytest.mark.hardware
HW_I_MAX_AMP = 0.2
LIMITS = CurrentLimits((HW_I_MAX_AMP,) * 3, 50.0)
PERIOD_NS = 10_000_000
SMALL = SinusoidSet(11.0, (0.15, 0.1, 0.15), (0.0, 3.14159, -1.5708))


@pytest.fixture(autouse=True)
def _needs_the_bench(request):
    # The root conftest skips marked tests without --hardware; this guard holds even alone.
    if not request.config.getoption("--hardware", default=False):
        pytest.skip("needs the real bench: run with --hardware on the lab PC")


def bench_params(table: str, cls):
    from firmware_host.config import build

    path = Path(os.environ.get("SWIMMER_BENCH_CONFIG", "configs/bench.example.toml"))
    data = tomllib.loads(path.read_text()) if path.is_file() else {}
    return build(cls, data.get(table, {}), table + ".")


def test_nidaq_streams_without_underflow_and_ramps_down():
    from hal.backends.nidaq import NiDaqCoilDriver, NiDaqParams
    from sim_hal.clock import WallClock

    clock = WallClock()
    drv = NiDaqCoilDriver(bench_params("nidaq", NiDaqParams), LIMITS, clock, PERIOD_NS)
    drv.open()
    try:
        drv.arm()
        t = clock.now_ns()
        for _ in range(300):  # 3 s at 100 Hz
            t += PERIOD_NS
            clock.sleep_until(t)
            drv.write(SMALL, t + drv.params.write_ahead_ticks * PERIOD_NS)
        assert drv.stats.late_applies == 0 and drv.stats.min_backlog_samples > 0
        sensed = drv.measured_amp_a()
        if sensed is not None:
            for got, want in zip(sensed, SMALL.amp_a, strict=True):
                assert abs(got - want) < 0.1 * want + 0.01
        zero = drv.safe()
        assert zero.confirmed, zero.how
    finally:
        drv.close()
    assert drv.stats.last_safe_error is None


def test_serial_amplifier_identifies_runs_and_switches_off():
    from hal.backends.serial_amp import SerialAmpDriver, SerialAmpParams

    drv = SerialAmpDriver(bench_params("serial_amp", SerialAmpParams), LIMITS)
    drv.open()
    try:
        assert drv.identity
        drv.arm()
        for _ in range(20):
            drv.write(SMALL, 0)
        flags, temp_c, out = drv.status()
        assert flags == 0 and out and 0.0 < temp_c < 80.0
        zero = drv.safe()
        assert zero.confirmed, zero.how
    finally:
        drv.close()
    assert drv.last_safe_error is None


def test_usbtmc_generator_identifies_runs_and_switches_off():
    from hal.backends.scpi_generator import ScpiGeneratorDriver, ScpiGeneratorParams
    from hal.backends.usbtmc import UsbtmcParams, UsbtmcTransport

    usb = bench_params("usbtmc", UsbtmcParams)
    drv = ScpiGeneratorDriver(
        bench_params("generator", ScpiGeneratorParams), LIMITS, lambda: UsbtmcTransport.open(usb)
    )
    drv.open()
    try:
        assert drv.identity
        drv.arm()
        for _ in range(5):
            drv.write(SMALL, 0)
        zero = drv.safe()
        assert zero.confirmed, zero.how
    finally:
        drv.close()
    assert drv.last_safe_error is None
