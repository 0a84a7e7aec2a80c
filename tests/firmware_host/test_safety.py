import pytest

from firmware_host.safety import NOT_ZERO_BANNER, ZERO_ATTEMPTS, Safety, SafetyError, State
from hal import SinusoidSet, ZeroReport
from tests.firmware_host.fakes import RecordingCoils

CMD = SinusoidSet(11.0, (1.0, 0.5, 2.0), (0.0, 0.0, 1.57))
OK = ZeroReport(True, "sensed |i| < 5 mA")


def make():
    events = []
    coils = RecordingCoils()
    return Safety(coils, events.append), coils, events


def running():
    s, coils, events = make()
    s.arm()
    s.run()
    return s, coils, events


def test_trip_zeroes_coils_before_logging_and_needs_explicit_rearm():
    order = []
    coils = RecordingCoils()
    coils.safe = lambda: order.append("coils zero") or OK  # type: ignore[method-assign]
    s = Safety(coils, lambda msg: order.append(msg))
    s.arm()
    s.run()
    order.clear()
    s.trip("camera timeout")
    assert order[0] == "coils zero"
    assert "camera timeout" in order[1]
    assert s.state is State.SAFE and s.reason == "camera timeout"
    with pytest.raises(SafetyError):
        s.arm()
    with pytest.raises(SafetyError):
        s.run()
    s.rearm()
    assert s.state is State.ARMED


def test_writes_reach_the_coils_only_while_running():
    s, coils, _ = make()
    assert not s.write(CMD, 0)  # IDLE
    s.arm()
    assert not s.write(CMD, 0)  # ARMED: live, but the loop has not started
    s.run()
    assert s.write(CMD, 5)
    s.trip("fault")
    assert not s.write(CMD, 10)  # SAFE
    assert coils.writes == [(CMD, 5)]


def test_from_safe_only_an_explicit_rearm_makes_the_outputs_live_again():
    s, coils, events = running()
    s.trip("tracker lost")
    assert not s.write(CMD, 0)
    s.rearm()
    assert coils.armed and "re-armed by request" in events[-1] and s.reason is None
    assert not s.write(CMD, 1)  # ARMED, not yet RUNNING
    s.run()
    assert s.write(CMD, 2)
    assert coils.writes == [(CMD, 2)]


def test_a_trip_during_a_write_does_not_let_that_write_stand():
    s, coils, _ = running()
    real_write = coils.write

    def write_interrupted(currents, t_apply_ns):
        real_write(currents, t_apply_ns)
        s.trip("signal SIGINT")  # a signal handler running in the middle of the write

    coils.write = write_interrupted  # type: ignore[method-assign]
    assert not s.write(CMD, 0)
    # zeroed by the trip, and once more after the write returned
    assert coils.calls.count("safe") == 2 and not coils.armed
    assert s.state is State.SAFE and s.reason == "signal SIGINT"


def test_the_first_reason_stays_and_later_trips_still_zero_the_coils():
    s, coils, events = running()
    s.trip("camera timeout")
    s.trip("signal SIGTERM")
    assert s.reason == "camera timeout" and s.trips == 2
    assert coils.calls.count("safe") == 2
    assert sum("-> SAFE" in e for e in events) == 1


def test_trip_never_raises_even_when_the_backend_safe_does():
    s, coils, events = running()

    def broken_safe():
        raise OSError("bus off")

    coils.safe = broken_safe  # type: ignore[method-assign]
    s.trip("coil driver error")  # a zero that raised is not a confirmed zero
    assert s.state is State.NOT_ZERO
    assert "coils.safe() raised OSError: bus off" in events[-1]


def test_trip_never_raises_when_the_log_fails():
    coils = RecordingCoils()

    def full_disk(msg):
        if "SAFE" in msg:
            raise OSError("no space left")

    s = Safety(coils, full_disk)
    s.arm()
    s.run()
    s.trip("fault")
    assert s.state is State.SAFE and coils.calls[-1] == "safe"


def test_run_needs_arm_and_stop_keeps_a_safe_run_safe():
    s, coils, _ = make()
    with pytest.raises(SafetyError):
        s.run()
    s.arm()
    s.run()
    s.trip("fault")
    s.stop()
    assert s.state is State.SAFE
    assert coils.calls.count("safe") == 2


def test_rearm_only_from_safe():
    s, _, _ = running()
    with pytest.raises(SafetyError):
        s.rearm()
    s.stop()
    with pytest.raises(SafetyError):
        s.rearm()  # a finished run is not re-armed: it is a new run


def test_normal_stop_zeroes_coils():
    s, coils, events = make()
    s.arm()
    s.run()
    s.stop("path completed")
    assert s.state is State.STOPPED
    assert coils.calls[-1] == "safe"
    assert "path completed" in events[-1]
    assert not s.write(CMD, 0)


class UnconfirmedCoils(RecordingCoils):
    """A driver whose zero is confirmed only from its n-th safe() call on (never: None)."""

    def __init__(self, confirm_from: int | None, answer=None) -> None:
        super().__init__()
        self.confirm_from = confirm_from
        self.answer = answer if answer is not None else ZeroReport(False, "no reply to OUT 0")

    def safe(self):
        super().safe()
        n = self.calls.count("safe")
        if self.confirm_from is not None and n >= self.confirm_from:
            return ZeroReport(True, "amplifier STATUS OFF")
        return self.answer


def running_with(coils):
    events = []
    s = Safety(coils, events.append)
    s.arm()
    s.run()
    return s, events


def test_an_unconfirmed_zero_is_retried_at_once_and_a_late_confirmation_is_safe():
    coils = UnconfirmedCoils(confirm_from=3)
    s, events = running_with(coils)
    s.trip("amplifier timeout")
    assert coils.calls.count("safe") == ZERO_ATTEMPTS == 3
    assert s.state is State.SAFE and s.reason == "amplifier timeout"
    assert s.confirmed_zero and "after 2 unconfirmed" in s.last_zero.how


def test_a_zero_never_confirmed_is_not_zero_in_words_an_operator_cannot_miss():
    coils = UnconfirmedCoils(confirm_from=None)
    s, events = running_with(coils)
    s.trip("amplifier timeout")
    assert coils.calls.count("safe") == ZERO_ATTEMPTS
    assert s.state is State.NOT_ZERO and not s.confirmed_zero
    assert s.reason.startswith(NOT_ZERO_BANNER) and "no reply to OUT 0" in s.reason
    assert "amplifier timeout" in s.reason  # what led to it stays readable
    line = events[-1]
    assert "RUNNING -> NOT_ZERO" in line and "COILS NOT CONFIRMED ZERO" in line
    assert "no reply to OUT 0" in line and not any("-> SAFE" in e for e in events)


def test_a_driver_returning_none_gives_no_confirmation():
    coils = UnconfirmedCoils(confirm_from=None, answer=None)
    coils.answer = None
    s, events = running_with(coils)
    s.stop("path completed")
    assert s.state is State.NOT_ZERO
    assert "driver gives no confirmation" in s.reason and "STOPPED" not in " ".join(events)


def test_not_zero_is_terminal_but_every_later_zero_is_still_tried():
    coils = UnconfirmedCoils(confirm_from=4)  # the first trip's 3 attempts fail
    s, events = running_with(coils)
    s.trip("amplifier timeout")
    assert s.state is State.NOT_ZERO
    reason = s.reason
    assert not s.write(CMD, 0) and coils.writes == []
    with pytest.raises(SafetyError):
        s.rearm()
    with pytest.raises(SafetyError):
        s.arm()
    s.stop()  # the teardown's zero: confirmed now, said so, but the run stays NOT_ZERO
    assert coils.calls.count("safe") == 4
    assert s.state is State.NOT_ZERO and s.reason == reason
    assert "now confirmed zero" in events[-1] and "stays NOT_ZERO" in events[-1]


def test_a_write_during_a_trip_that_cannot_be_undone_is_not_zero():
    coils = UnconfirmedCoils(confirm_from=1)
    s, events = running_with(coils)
    real_write = coils.write

    def write_interrupted(currents, t_apply_ns):
        real_write(currents, t_apply_ns)
        s.trip("signal SIGINT")  # confirmed (call 1) ...
        coils.confirm_from = None  # ... but the undo of this write is not

    coils.write = write_interrupted  # type: ignore[method-assign]
    assert not s.write(CMD, 0)
    assert s.state is State.NOT_ZERO and "undoing a write" in events[-1]
    assert coils.calls.count("safe") == 1 + ZERO_ATTEMPTS


def test_not_zero_survives_a_log_that_fails():
    def full_disk(msg):
        raise OSError("no space left")

    s = Safety(UnconfirmedCoils(confirm_from=None), full_disk)
    s.state = State.RUNNING
    s.trip("fault")
    assert s.state is State.NOT_ZERO
