"""The serial amplifier driver, replayed against scripted command/reply pairs."""

from __future__ import annotations

import math
import sys

import pytest

from hal import SinusoidSet
from hal.backends.serial_amp import (
    AmplifierDisconnected,
    AmplifierError,
    AmplifierFault,
    AmplifierTimeout,
    PySerialLines,
    SerialAmpDriver,
    SerialAmpParams,
    SerialAmpUnavailable,
)
from hal.current_limits import CurrentLimitError, CurrentLimits
from hal.protocols import DeadMan, Diagnostics, ZeroReport
from tests.hal.backends.replay import TIMEOUT, ReplayLines, expected_protocol

LIMITS = CurrentLimits((3.0, 3.0, 4.0), 50.0)
OPEN = [
    ("#1 IDN?", "#1 OK swimmer-bench,EMU-3CH,SN7,1.0"),
    ("#2 LIM?", "#2 OK 5.0000 5.0000 5.0000 200.0000"),
    ("#3 OUT 0", "#3 OK"),
    ("#4 SET 0.0000 0.0000 0.000 0.0000 0.000 0.0000 0.000", "#4 OK 00"),
    ("#5 WDG 500", "#5 OK"),
    ("#6 STAT?", "#6 OK 00 31.5 0"),
]
ARM = [("#7 CLR", "#7 OK"), ("#8 OUT 1", "#8 OK")]


def driver(transport, **kw) -> SerialAmpDriver:
    return SerialAmpDriver(SerialAmpParams(**kw), LIMITS, lambda: transport)


def test_open_identifies_checks_limits_and_leaves_outputs_off_at_zero():
    with expected_protocol(OPEN) as t:
        drv = driver(t)
        drv.open()
    assert drv.identity == "swimmer-bench,EMU-3CH,SN7,1.0"
    assert drv.device_limits == (5.0, 5.0, 5.0, 200.0)


def test_open_clears_a_latched_fault_left_from_before():
    script = OPEN[:-1] + [("#6 STAT?", "#6 OK 08 31.5 0"), ("#7 CLR", "#7 OK")]
    with expected_protocol(script) as t:
        driver(t).open()


def test_open_stops_on_a_fault_that_will_not_clear():
    script = OPEN[:-1] + [("#6 STAT?", "#6 OK 01 85.0 0"), ("#7 CLR", "#7 ERR 4 FAULT")]
    with expected_protocol(script) as t:
        with pytest.raises(AmplifierFault, match=r"overtemperature .*85\.0 C"):
            driver(t).open()


def test_coil_limit_above_the_amplifiers_is_refused_at_open():
    script = [OPEN[0], ("#2 LIM?", "#2 OK 5.0000 2.0000 5.0000 200.0000")]
    with expected_protocol(script) as t:
        with pytest.raises(ValueError, match="axis y: coil limit 3.0 A is above"):
            driver(t).open()


def test_wrong_model_is_refused_at_open():
    with expected_protocol(OPEN[:1]) as t:
        with pytest.raises(AmplifierError, match="expected model HEA-3"):
            driver(t, expect_model="HEA-3").open()


def test_write_sends_one_set_with_phases_in_degrees():
    s = SinusoidSet(11.0, (1.25, 0.5, 3.0), (0.0, math.pi, -0.5 * math.pi))
    script = (
        OPEN + ARM + [("#9 SET 11.0000 1.2500 0.000 0.5000 180.000 3.0000 -90.000", "#9 OK 00")]
    )
    with expected_protocol(script) as t:
        drv = driver(t)
        drv.open()
        drv.arm()
        drv.write(s, 0)


def test_write_before_arm_raises_without_sending():
    with expected_protocol(OPEN) as t:
        drv = driver(t)
        drv.open()
        with pytest.raises(RuntimeError, match="not armed"):
            drv.write(SinusoidSet.zero(), 0)


def test_over_limit_current_is_refused_before_anything_is_sent():
    with expected_protocol(OPEN + ARM) as t:
        drv = driver(t)
        drv.open()
        drv.arm()
        with pytest.raises(CurrentLimitError, match="axis z"):
            drv.write(SinusoidSet(10.0, (0.0, 0.0, 4.5), (0.0, 0.0, 0.0)), 0)


def test_dropped_ack_is_retried_with_a_new_tag():
    set_ = "SET 5.0000 1.0000 0.000 0.0000 0.000 0.0000 0.000"
    script = OPEN + ARM + [(f"#9 {set_}", TIMEOUT), (f"#10 {set_}", "#10 OK 00")]
    with expected_protocol(script) as t:
        drv = driver(t)
        drv.open()
        drv.arm()
        drv.write(SinusoidSet(5.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)), 0)
    assert drv.retries_used == 1


def test_late_ack_of_an_earlier_attempt_is_not_taken_for_the_current_one():
    script = (
        OPEN
        + ARM
        + [
            ("#9 OUT?", TIMEOUT),
            ("#10 OUT?", ("#9 OK 0", "#10 OK 1")),  # the late reply says 0: must be skipped
        ]
    )
    with expected_protocol(script) as t:
        drv = driver(t)
        drv.open()
        drv.arm()
        assert drv.request("OUT?") == "1"


def test_command_unacknowledged_after_every_retry_raises():
    set_ = "SET 5.0000 1.0000 0.000 0.0000 0.000 0.0000 0.000"
    script = OPEN + ARM + [(f"#{n} {set_}", TIMEOUT) for n in (9, 10, 11)]
    with expected_protocol(script) as t:
        drv = driver(t, retries=2)
        drv.open()
        drv.arm()
        with pytest.raises(AmplifierTimeout, match="not acknowledged after 3 attempts"):
            drv.write(SinusoidSet(5.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)), 0)


def test_err_reply_raises_and_is_not_retried():
    script = OPEN + ARM + [("#9 FRQ 4 10", "#9 ERR 3 RANGE")]
    with expected_protocol(script) as t:
        drv = driver(t)
        drv.open()
        drv.arm()
        with pytest.raises(AmplifierError, match="ERR 3 RANGE"):
            drv.request("FRQ 4 10")


def test_fault_flags_in_the_set_reply_raise_with_the_temperature():
    script = (
        OPEN
        + ARM
        + [
            ("#9 SET 5.0000 1.0000 0.000 0.0000 0.000 0.0000 0.000", "#9 OK 01"),
            ("#10 STAT?", "#10 OK 01 83.4 0"),
        ]
    )
    with expected_protocol(script) as t:
        drv = driver(t)
        drv.open()
        drv.arm()
        with pytest.raises(AmplifierFault, match=r"overtemperature \(flags 0x01\), heat sink 83.4"):
            drv.write(SinusoidSet(5.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)), 0)


def test_arm_refused_by_a_latched_fault_names_it():
    script = OPEN + [("#7 CLR", "#7 ERR 4 FAULT"), ("#8 STAT?", "#8 OK 04 30.0 0")]
    with expected_protocol(script) as t:
        drv = driver(t)
        drv.open()
        with pytest.raises(AmplifierFault, match=r"interlock open \(flags 0x04\), heat sink 30.0"):
            drv.arm()


def test_a_reply_that_never_becomes_readable_times_out_quoting_it():
    script = [("#1 IDN?", "hello"), ("#2 IDN?", "hello")]
    with expected_protocol(script) as t:
        with pytest.raises(AmplifierTimeout, match="last bad line: unreadable reply 'hello'"):
            driver(t, retries=1).open()


def test_safe_switches_off_confirms_by_status_and_is_idempotent():
    script = OPEN + ARM
    script += [("#9 OUT 0", "#9 OK"), ("#10 STAT?", "#10 OK 00 31.5 0")]
    script += [("#11 OUT 0", "#11 OK"), ("#12 STAT?", "#12 OK 00 31.5 0")]
    with expected_protocol(script) as t:
        drv = driver(t)
        drv.open()
        drv.arm()
        first, second = drv.safe(), drv.safe()
    assert first == second == ZeroReport(True, "amplifier STAT? says output off after OUT 0")
    assert drv.last_safe_error is None


def test_safe_is_not_confirmed_when_the_status_still_says_output_on():
    script = OPEN + ARM + [("#9 OUT 0", "#9 OK"), ("#10 STAT?", "#10 OK 00 31.5 1")]
    with expected_protocol(script) as t:
        drv = driver(t)
        drv.open()
        drv.arm()
        rep = drv.safe()
    assert not rep.confirmed and "still says output on" in rep.how


def test_safe_is_not_confirmed_when_the_status_goes_unanswered():
    script = OPEN + ARM + [("#9 OUT 0", "#9 OK"), ("#10 STAT?", TIMEOUT)]
    with expected_protocol(script) as t:
        drv = driver(t, retries=0)
        drv.open()
        drv.arm()
        rep = drv.safe()
    assert not rep.confirmed and rep.how.startswith("OUT 0 acknowledged, STAT? unanswered")


def test_safe_reconnects_when_the_amplifier_stays_silent():
    first = ReplayLines(OPEN + ARM + [(f"#{n} OUT 0", TIMEOUT) for n in (9, 10)])
    second = ReplayLines([("#11 OUT 0", "#11 OK"), ("#12 STAT?", "#12 OK 08 31.5 0")])
    ports = iter([first, second])
    drv = SerialAmpDriver(SerialAmpParams(retries=1, reconnects=1), LIMITS, lambda: next(ports))
    drv.open()
    drv.arm()
    assert drv.safe().confirmed
    first.assert_done()
    second.assert_done()
    assert first.closed and "not acknowledged" in drv.last_safe_error


def test_safe_never_raises_when_the_port_cannot_be_reopened():
    first = ReplayLines(OPEN + ARM)

    def ports():
        yield first
        while True:
            yield None  # the factory fails: the port is gone

    it = ports()

    def factory():
        t = next(it)
        if t is None:
            raise OSError("cannot open serial port /dev/ttyUSB0: no such device")
        return t

    drv = SerialAmpDriver(SerialAmpParams(reconnects=2), LIMITS, factory)
    drv.open()
    drv.arm()
    first.closed = True  # the cable is pulled: writes fail
    rep = drv.safe()
    first.assert_done()
    assert drv.last_safe_error.count("no such device") == 2
    assert not rep.confirmed and "watchdog turns it off 500 ms after" in rep.how
    assert len(rep.how) < 300  # readable for the operator
    drv.close()


def test_safe_before_open_does_nothing():
    with expected_protocol([]) as t:
        drv = driver(t)
        assert drv.safe().confirmed  # nothing was ever switched on by this driver
        drv.close()


def test_missing_pyserial_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "serial", None)
    with pytest.raises(SerialAmpUnavailable, match="pip install pyserial"):
        PySerialLines("/dev/null", 115200)


def test_the_replay_fails_on_a_leftover_and_on_a_wrong_command():
    with pytest.raises(AssertionError, match="never sent"):
        with expected_protocol(OPEN + ARM) as t:
            driver(t).open()
    t = ReplayLines([("#1 IDN?", "#1 OK x,y,z,w")])
    with pytest.raises(AssertionError, match="expected '#1 IDN\\?'"):
        t.write_line("#1 LIM?")


# ---- the hostile line (issue 11, section 4) ----------------------------------------------
SET_1A = "SET 5.0000 1.0000 0.000 0.0000 0.000 0.0000 0.000"
ONE_AMP = SinusoidSet(5.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def armed(t, **kw) -> SerialAmpDriver:
    drv = driver(t, **kw)
    drv.open()
    drv.arm()
    return drv


def test_a_stray_byte_before_a_valid_reply_is_resynchronised_without_a_retry():
    script = OPEN + ARM + [(f"#9 {SET_1A}", "\x07#9 OK 00")]
    with expected_protocol(script) as t:
        drv = armed(t)
        drv.write(ONE_AMP, 0)
    assert drv.retries_used == 0 and drv.skipped_lines == 1


def test_a_garbage_line_is_skipped_and_the_reply_after_it_taken():
    script = OPEN + ARM + [(f"#9 {SET_1A}", ("\xff\xfe?? noise", "#9 OK 00"))]
    with expected_protocol(script) as t:
        drv = armed(t)
        drv.write(ONE_AMP, 0)
    assert drv.retries_used == 0 and drv.skipped_lines == 1


def test_garbage_in_place_of_the_reply_is_retried_within_the_deadline():
    script = OPEN + ARM + [(f"#9 {SET_1A}", "garbage"), (f"#10 {SET_1A}", "#10 OK 00")]
    with expected_protocol(script) as t:
        drv = armed(t, retries=1)
        drv.write(ONE_AMP, 0)
    assert drv.retries_used == 1


class _Clock:
    def __init__(self) -> None:
        self.t_ns = 0

    def __call__(self) -> int:
        return self.t_ns


def test_an_endless_stream_of_garbage_cannot_outlast_the_attempts_timeout():
    """Every line costs 20 ms of the 50 ms attempt: three lines, then the next attempt."""
    clock = _Clock()

    class Babbling(ReplayLines):
        babble = False

        def read_line(self, timeout_s):
            if not self.babble:
                return super().read_line(timeout_s)
            clock.t_ns += 20_000_000
            return "noise"

    t = Babbling(OPEN + ARM + [(f"#9 {SET_1A}", None), (f"#10 {SET_1A}", None)])
    drv = SerialAmpDriver(SerialAmpParams(retries=1), LIMITS, lambda: t, now_ns=clock)
    drv.open()
    drv.arm()
    t.babble = True
    with pytest.raises(AmplifierTimeout, match="after 2 attempts of 0.05 s"):
        drv.write(ONE_AMP, 0)
    t.assert_done()
    assert clock.t_ns == 2 * 3 * 20_000_000  # bounded by the deadline, not by the noise


def test_error_text_quotes_a_huge_line_at_a_readable_length():
    huge = "#9 ERR 2 " + "X" * 200_018
    script = OPEN + ARM + [("#9 FRQ 1 x", huge)]
    with expected_protocol(script) as t:
        drv = armed(t)
        with pytest.raises(AmplifierError) as e:
            drv.request("FRQ 1 x")
    assert len(str(e.value)) < 160 and "... (200020 bytes)" in str(e.value)


def test_a_disconnect_is_reported_as_such_after_one_reconnect_attempt():
    first = ReplayLines(OPEN + ARM)
    opened = []

    def factory():
        if not opened:
            opened.append(first)
            return first
        opened.append(None)
        raise AmplifierDisconnected("cannot open serial port /dev/ttyUSB0: no such device")

    drv = SerialAmpDriver(SerialAmpParams(), LIMITS, factory)
    drv.open()
    drv.arm()
    first.closed = True  # unplugged: the next write fails with OSError
    with pytest.raises(AmplifierDisconnected, match="reconnect failed: cannot open serial port"):
        drv.write(ONE_AMP, 0)
    assert len(opened) == 2  # exactly one reconnect attempt
    first.assert_done()


def test_a_disconnect_that_a_reconnect_cures_resends_the_command_on_the_new_port():
    first = ReplayLines(OPEN + ARM)
    second = ReplayLines([(f"#10 {SET_1A}", "#10 OK 00")])
    ports = iter([first, second])
    drv = SerialAmpDriver(SerialAmpParams(), LIMITS, lambda: next(ports))
    drv.open()
    drv.arm()
    first.closed = True
    drv.write(ONE_AMP, 0)
    first.assert_done()
    second.assert_done()
    assert drv.reconnects_used == 1 and drv.retries_used == 0


# ---- the dead-man: the amplifier's watchdog ---------------------------------------------------
def test_pet_is_free_after_a_set_and_an_out_query_on_a_tick_without_one():
    script = OPEN + ARM + [(f"#9 {SET_1A}", "#9 OK 00"), ("#10 OUT?", "#10 OK 1")]
    with expected_protocol(script) as t:
        drv = armed(t)
        assert isinstance(drv, DeadMan) and drv.dead_man_ms == 500.0
        drv.write(ONE_AMP, 0)
        drv.pet()  # the SET already reset the watchdog: nothing sent
        drv.pet()  # no request since: OUT? resets it
    assert isinstance(drv, Diagnostics)
    d = drv.diagnostics()
    assert d["protections"] == ["amplifier watchdog 500 ms"] and d["dead_man_ms"] == 500.0


def test_without_a_watchdog_diagnostics_say_the_output_holds():
    with expected_protocol(OPEN[:4] + [("#5 WDG 0", "#5 OK"), OPEN[5]]) as t:
        drv = driver(t, watchdog_ms=0, allow_no_watchdog=True)
        drv.open()
    d = drv.diagnostics()
    assert d["protections"] == [] and d["if_pc_dies"].startswith("none:")
