"""The amplifier emulator on a pseudo-terminal, driven through the real pyserial stack."""

from __future__ import annotations

import math

import pytest

from hal import SinusoidSet
from hal.backends.serial_amp import (
    AmplifierDisconnected,
    AmplifierFault,
    AmplifierTimeout,
    PySerialLines,
    SerialAmpDriver,
    SerialAmpParams,
)
from hal.current_limits import CurrentLimits
from sim_hal.amp_emulator import FLAG_IL, FLAG_OT, FLAG_WDG, AmpEmulator
from tests.firmware_host.small_frames import SMALL_FRAMES

LIMITS = CurrentLimits((3.0, 3.0, 4.0), 50.0)
# How long a test waits for a reply it expects: only a bound on a hung test. The emulator
# answers in microseconds, but a loaded machine can hold its thread off the CPU for over a
# second (seen: read_line(1.0) -> None under load 18); the tests of timeouts set their own.
REPLY_WAIT_S = 10.0


@pytest.fixture
def emu():
    e = AmpEmulator(i_max_amp=(5.0, 5.0, 5.0), f_max_hz=200.0, idle_stop_s=10.0)
    e.start()
    yield e
    e.stop()
    assert not e.running


def driver(emu, **kw) -> SerialAmpDriver:
    p = SerialAmpParams(port=emu.port, timeout_s=kw.pop("timeout_s", REPLY_WAIT_S), **kw)
    return SerialAmpDriver(p, LIMITS)  # the default transport: pyserial on the pty


def test_driver_commands_the_emulated_amplifier_over_pyserial(emu):
    drv = driver(emu)
    drv.open()
    assert drv.identity == "swimmer-bench,EMU-3CH,SN0001,1.0"
    assert emu.snapshot().watchdog_ms == 500 and not emu.snapshot().output
    drv.arm()
    s = SinusoidSet(11.0, (1.25, 0.5, 3.0), (0.0, math.pi, -0.5 * math.pi))
    drv.write(s, 0)
    st = emu.snapshot()
    assert st.output and st.f_hz == [11.0] * 3
    assert st.amp_a == [1.25, 0.5, 3.0] and st.phase_deg == [0.0, 180.0, -90.0]
    drv.close()
    assert (
        not emu.snapshot().output
        and emu.received[-2].endswith("OUT 0")
        and emu.received[-1].endswith("STAT?")
    )


def test_dropped_ack_is_retried_over_the_real_port(emu):
    drv = driver(emu, timeout_s=0.2, retries=2)
    drv.open()
    drv.arm()
    emu.drop_acks(2)
    drv.write(SinusoidSet(5.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)), 0)
    assert drv.retries_used == 2 and emu.snapshot().amp_a[0] == 1.0
    drv.close()


def test_late_ack_is_skipped_over_the_real_port(emu):
    drv = driver(emu, timeout_s=0.2, retries=1)
    drv.open()
    drv.arm()
    emu.delay_acks(1)
    assert drv.request("OUT?") == "1"  # the late reply of attempt 1 came first; skipped
    assert drv.retries_used == 1
    drv.close()


def test_an_amplifier_that_stops_answering_raises_from_write(emu):
    drv = driver(emu, timeout_s=0.1, retries=1, reconnects=0)
    drv.open()
    drv.arm()
    emu.drop_acks(5)
    with pytest.raises(AmplifierTimeout):
        drv.write(SinusoidSet(5.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)), 0)
    drv.safe()  # OUT 0 reached the amplifier even though its acks were dropped
    assert not emu.snapshot().output and "not acknowledged" in drv.last_safe_error
    drv.close()


def test_overtemperature_fault_raises_from_write_with_the_temperature(emu):
    drv = driver(emu)
    drv.open()
    drv.arm()
    emu.set_temperature_c(86.5)
    with pytest.raises(AmplifierFault, match=r"overtemperature \(flags 0x01\), heat sink 86.5 C"):
        drv.write(SinusoidSet(5.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)), 0)
    assert emu.snapshot().flags == FLAG_OT and not emu.snapshot().output
    with pytest.raises(AmplifierFault, match="overtemperature"):
        drv.arm()  # the cause persists: CLR is refused
    emu.set_temperature_c(40.0)
    drv.arm()
    assert emu.snapshot().output
    drv.close()


def test_watchdog_turns_the_output_off_after_silence(emu):
    drv = driver(emu, watchdog_ms=2000)
    drv.open()
    drv.arm()
    emu.advance_idle_ms(1500)
    assert emu.snapshot().output
    emu.advance_idle_ms(600)
    assert not emu.snapshot().output and emu.snapshot().flags == FLAG_WDG
    with pytest.raises(AmplifierFault, match="watchdog expired"):
        drv.write(SinusoidSet(5.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)), 0)
    drv.close()


def test_injected_fault_latches_until_cleared(emu):
    drv = driver(emu)
    drv.open()
    drv.arm()
    emu.set_fault(FLAG_IL)
    with pytest.raises(AmplifierFault, match="interlock open"):
        drv.write(SinusoidSet.zero(), 0)
    drv.arm()  # CLR clears a fault whose cause is gone
    drv.write(SinusoidSet.zero(), 0)
    drv.close()


@pytest.mark.parametrize(
    "line, reply",
    [
        ("#3 FOO 1", "#3 ERR 1 UNKNOWN"),
        ("#4 AMP 1", "#4 ERR 2 SYNTAX"),
        ("#5 AMP 1 x", "#5 ERR 2 SYNTAX"),
        ("#6 AMP 4 1.0", "#6 ERR 3 RANGE"),
        ("#7 AMP 1 6.0", "#7 ERR 3 RANGE"),
        ("#8 FRQ 2 300", "#8 ERR 3 RANGE"),
        ("#9 SET 10 1 0 1 0 1", "#9 ERR 2 SYNTAX"),
        ("#10 " + "X" * 90, "#10 ERR 5 OVERFLOW"),
        ("PHS 3 45", "OK"),  # an untagged request gets an untagged reply
        ("#11 OUT?", "#11 OK 0"),
    ],
)
def test_every_request_is_answered_ok_or_with_an_error_code(emu, line, reply):
    port = PySerialLines(emu.port, 115200)
    try:
        port.write_line(line)
        assert port.read_line(REPLY_WAIT_S) == reply
    finally:
        port.close()


def test_per_channel_commands_set_one_channel(emu):
    port = PySerialLines(emu.port, 115200)
    try:
        for line in ("#1 AMP 2 1.5", "#2 FRQ 2 7.5", "#3 PHS 2 -45"):
            port.write_line(line)
            assert port.read_line(REPLY_WAIT_S) == line.split()[0] + " OK"
    finally:
        port.close()
    st = emu.snapshot()
    assert st.amp_a == [0.0, 1.5, 0.0] and st.f_hz == [0.0, 7.5, 0.0]
    assert st.phase_deg == [0.0, -45.0, 0.0]


def test_the_emulator_stops_itself_when_idle():
    e = AmpEmulator(poll_s=0.005, idle_stop_s=0.05)
    e.start()
    e._thread.join(timeout=2.0)  # bounded: it ends on its own after 50 ms of silence
    assert not e.running and e.stopped_because == "idle for 0.05 s"
    e.stop()


def test_the_whole_loop_runs_through_the_emulated_amplifier(tmp_path, monkeypatch):
    """Hardware in the loop: loop -> SerialAmpDriver -> pyserial -> pty -> emulator -> the
    simulated coils. The run must match the all-simulated run of the same config."""
    from firmware_host import session
    from firmware_host.loop import Devices
    from hal import CoilCalibration

    # the amplifier's line is under test, not the frames nor the plots: SMALL_FRAMES, no plots
    sets = ["run.duration_s=1.5", "run.plots=false", *SMALL_FRAMES]
    cfg = session.resolve_config("configs/sim.toml", sets)
    sim_only = session.build_devices
    emu = AmpEmulator(idle_stop_s=10.0)

    def through_the_emulator(cfg, start_pose) -> Devices:
        dev = sim_only(cfg, start_pose)
        sim_coils, clock = dev.coils, dev.clock
        sim_coils.open()
        sim_coils.arm()
        emu.on_output = lambda s: sim_coils.write(s, clock.now_ns())
        emu.start()
        limits = CurrentLimits.from_calibration(CoilCalibration.from_params(cfg.coils), 100.0)
        amp = SerialAmpDriver(SerialAmpParams(port=emu.port, timeout_s=1.0), limits)
        return Devices(dev.clock, dev.camera, amp, dev.truth, dev.frame_truth)

    monkeypatch.setattr(session, "build_devices", through_the_emulator)
    try:
        hil, _, r_hil = session.execute(cfg, "O", tmp_path / "hil")
    finally:
        emu.stop()
    monkeypatch.setattr(session, "build_devices", sim_only)
    ref, _, r_ref = session.execute(cfg, "O", tmp_path / "sim")

    assert hil["final_state"] == "STOPPED" and hil["ticks"] == ref["ticks"] == 150
    sets = [line for line in emu.received if " SET " in line]
    assert len(sets) == 150 + 1  # one per tick, plus the zero at open
    assert (
        emu.received[-2].endswith("OUT 0")
        and emu.received[-1].endswith("STAT?")
        and not emu.snapshot().output
    )
    # SET carries 0.1 mA and 0.001 deg: the trajectories agree to a hundredth of a pixel
    x, y = r_hil.ticks.col("true_x_mm"), r_hil.ticks.col("true_y_mm")
    assert math.hypot(x[-1] - x[0], y[-1] - y[0]) > 3.0  # the swimmer did swim
    assert max(abs(x - r_ref.ticks.col("true_x_mm"))) < 0.001
    assert max(abs(y - r_ref.ticks.col("true_y_mm"))) < 0.001


# ---- the hostile line over the real port (issue 11, section 4) ---------------------------
ONE_AMP = SinusoidSet(5.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@pytest.mark.parametrize("inject", ["stray_byte", "garbage_line", "long_line"])
def test_line_noise_before_a_reply_is_resynchronised_over_the_real_port(emu, inject):
    drv = driver(emu, timeout_s=0.5, retries=0)  # no retry: the reply itself must be found
    drv.open()
    drv.arm()
    getattr(emu, inject)()
    drv.write(ONE_AMP, 0)
    assert emu.snapshot().amp_a[0] == 1.0 and drv.skipped_lines == 1
    drv.write(ONE_AMP, 0)  # and the line is clean again afterwards
    assert drv.close() is None and not emu.snapshot().output


def test_a_200kB_line_without_a_terminator_costs_one_attempt_and_a_short_message(emu):
    drv = driver(emu, timeout_s=0.3, retries=1)
    drv.open()
    drv.arm()
    emu.long_line(200_000, newline=False)  # the reply is glued to its end: it is lost
    drv.write(ONE_AMP, 0)  # the retry's reply comes on a line of its own
    assert drv.retries_used == 1 and emu.snapshot().amp_a[0] == 1.0
    drv.close()


def test_a_hung_amplifier_times_out_and_is_not_confirmed_zero(emu):
    drv = driver(emu, timeout_s=0.05, retries=1, reconnects=0)
    drv.open()
    drv.arm()
    drv.write(ONE_AMP, 0)
    emu.hang()
    with pytest.raises(AmplifierTimeout):
        drv.write(ONE_AMP, 0)
    rep = drv.safe()
    assert not rep.confirmed and "watchdog turns it off 500 ms" in rep.how
    emu.resume()
    assert drv.safe().confirmed  # the amplifier answers again: OUT 0, STAT? says off
    drv.close()


def test_an_unplugged_amplifier_is_reported_as_a_disconnect(emu):
    drv = driver(emu, timeout_s=0.2)
    drv.open()
    drv.arm()
    emu.disconnect()
    with pytest.raises(AmplifierDisconnected, match="reconnect failed"):
        drv.write(ONE_AMP, 0)
    rep = drv.safe()
    assert not rep.confirmed and "OUT 0 not confirmed" in rep.how
    drv.close()


def test_line_noise_does_not_pet_the_watchdog(emu):
    drv = driver(emu, watchdog_ms=100)
    drv.open()
    drv.arm()
    drv.write(ONE_AMP, 0)
    emu.advance_idle_ms(60)
    drv._t.write_line("\x01\x02 noise")  # answered ERR 1: not a request it understood
    drv._t.read_line(0.5)
    emu.advance_idle_ms(60)
    assert not emu.snapshot().output and emu.snapshot().flags & FLAG_WDG
    drv.close()


# ---- the host dies (issue 11, section 2) -------------------------------------------------------
_HOST = """
import sys, time
from hal import SinusoidSet
from hal.backends.serial_amp import SerialAmpDriver, SerialAmpParams
from hal.current_limits import CurrentLimits
drv = SerialAmpDriver(SerialAmpParams(port=sys.argv[1], watchdog_ms=int(sys.argv[2]),
                      timeout_s=1.0), CurrentLimits((3.0, 3.0, 4.0), 50.0))
drv.open()
drv.arm()
s = SinusoidSet(11.0, (2.8, 0.0, 0.0), (0.0, 0.0, 0.0))
n = 0
while True:  # a 100 Hz loop, as the bench's: one SET per tick, then the pet
    drv.write(s, 0)
    drv.pet()
    n += 1
    if n == 5:
        print("running", flush=True)
    time.sleep(0.01)
"""


def test_sigkill_of_the_host_turns_the_output_off_within_the_watchdog_time(emu):
    """The host is SIGKILLed mid-run (no teardown runs); the amplifier's watchdog must turn
    the 2.8 A off by itself. Judged on the emulator's own clock (its idle count: the time the
    amplifier's firmware saw pass, which a busy test machine cannot stretch): off after at
    least watchdog_ms and at most one poll period more. The wall-clock figure is reported."""
    import os
    import signal
    import subprocess
    import sys
    import threading
    import time

    watchdog_ms = 200
    off = threading.Event()
    emu.on_output = lambda s: off.set() if s.is_zero else None
    host = subprocess.Popen(
        [sys.executable, "-c", _HOST, emu.port, str(watchdog_ms)],
        stdout=subprocess.PIPE,
        cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))),
    )
    try:
        assert host.stdout.readline() == b"running\n"
        off.clear()
        assert emu.currents().amp_a == (2.8, 0.0, 0.0)
        host.send_signal(signal.SIGKILL)
        t_kill_ns = time.monotonic_ns()
        host.wait(timeout=10.0)
        assert off.wait(timeout=10.0), f"the output stayed on: {emu.snapshot()}"
    finally:
        host.kill()
        host.wait()
    (idle_ms, t_off_ns), *_ = emu.watchdog_trips
    assert watchdog_ms <= idle_ms <= watchdog_ms + emu.poll_s * 1e3 + 1e-6
    assert emu.snapshot().flags & FLAG_WDG and emu.currents().is_zero
    wall_s = (t_off_ns - emu.last_request_ns) * 1e-9
    print(
        f"\nSIGKILL -> output off: emulator clock {idle_ms / 1e3:.3f} s after the last request, "
        f"wall {wall_s:.3f} s after it, {(t_off_ns - t_kill_ns) * 1e-9:.3f} s after the kill "
        f"(watchdog {watchdog_ms} ms, poll {emu.poll_s * 1e3:.0f} ms)"
    )
