"""The SCPI function-generator driver, replayed command by command."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hal import SinusoidSet
from hal.backends.scpi_generator import ScpiError, ScpiGeneratorDriver, ScpiGeneratorParams
from hal.backends.usbtmc import UsbtmcTransport
from hal.current_limits import CurrentLimitError, CurrentLimits
from hal.protocols import ZeroReport
from tests.hal.backends.replay import ReplayBulk, ReplayScpi, expected_protocol
from tests.hal.backends.test_usbtmc import in_frame, out_frame, request_frame

LIMITS = CurrentLimits((2.0, 2.0, 2.0), 50.0)
NO_ERR = ("SYST:ERR?", '+0,"No error"')
IDN = ("*IDN?", "Keysight Technologies,33600A,MY123,A.02")


def channel_setup(c: int) -> list:
    return [
        (f"OUTP{c} OFF", None),
        (f"OUTP{c}:LOAD INF", None),
        (f"SOUR{c}:FUNC SIN", None),
        (f"SOUR{c}:VOLT:UNIT VPP", None),
        (f"SOUR{c}:VOLT:OFFS 0", None),
        (f"SOUR{c}:VOLT 0.0020", None),
        (f"SOUR{c}:PHAS 0.000", None),
    ]


OPEN = [IDN, ("*RST", None), ("*CLS", None)] + sum((channel_setup(c) for c in (1, 2, 3)), [])
OPEN += [NO_ERR]
ARM = [("OUTP1 ON", None), ("OUTP2 ON", None), ("OUTP3 ON", None), NO_ERR]


def driver(t, **kw) -> ScpiGeneratorDriver:
    p = ScpiGeneratorParams(gain_a_per_v_x=0.5, gain_a_per_v_y=1.0, gain_a_per_v_z=2.0, **kw)
    return ScpiGeneratorDriver(p, LIMITS, lambda: t)


def opened(t, **kw) -> ScpiGeneratorDriver:
    d = driver(t, **kw)
    d.open()
    d.arm()
    return d


def test_open_resets_and_sets_every_channel_to_a_minimal_sine_with_output_off():
    with expected_protocol(OPEN, ReplayScpi) as t:
        drv = driver(t)
        drv.open()
    assert drv.identity.startswith("Keysight")


def test_wrong_identity_is_refused():
    with expected_protocol([IDN], ReplayScpi) as t:
        with pytest.raises(ScpiError, match="expected 'Rigol'"):
            driver(t, expect_idn="Rigol").open()


def test_write_sets_frequency_vpp_phase_per_channel_and_syncs():
    s = SinusoidSet(11.0, (0.2, 0.1, 0.2), (0.0, math.pi, -0.5 * math.pi))
    script = (
        OPEN
        + ARM
        + [
            ("SOUR1:FREQ 11.000000", None),
            ("SOUR2:FREQ 11.000000", None),
            ("SOUR3:FREQ 11.000000", None),
            ("SOUR1:VOLT 0.8000", None),  # 2 * 0.2 A / 0.5 A/V
            ("SOUR2:VOLT 0.2000", None),
            ("SOUR2:PHAS 180.000", None),
            ("SOUR3:VOLT 0.2000", None),
            ("SOUR3:PHAS -90.000", None),
            ("PHAS:SYNC", None),
            NO_ERR,
        ]
    )
    with expected_protocol(script, ReplayScpi) as t:
        opened(t).write(s, 0)


def test_an_unchanged_command_sends_nothing():
    s = SinusoidSet(11.0, (0.2, 0.0, 0.0), (0.0, 0.0, 0.0))
    script = (
        OPEN
        + ARM
        + [
            *[(f"SOUR{c}:FREQ 11.000000", None) for c in (1, 2, 3)],
            ("SOUR1:VOLT 0.8000", None),
            ("PHAS:SYNC", None),
            NO_ERR,
        ]
    )
    with expected_protocol(script, ReplayScpi) as t:
        drv = opened(t)
        drv.write(s, 0)
        drv.write(s, 1)


def test_a_large_step_is_spread_over_writes_of_at_most_max_step():
    s = SinusoidSet(5.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    f = [(f"SOUR{c}:FREQ 5.000000", None) for c in (1, 2, 3)]
    script = OPEN + ARM + f + [("SOUR1:VOLT 1.0000", None), ("PHAS:SYNC", None), NO_ERR]
    script += [("SOUR1:VOLT 2.0000", None), NO_ERR]
    script += [("SOUR1:VOLT 3.0000", None), NO_ERR]
    script += [("SOUR1:VOLT 4.0000", None), NO_ERR]  # 1 A at 0.5 A/V: 4 Vpp, reached
    with expected_protocol(script, ReplayScpi) as t:
        drv = opened(t, max_step_a=0.25)
        for _ in range(5):
            drv.write(s, 0)
    np.testing.assert_allclose(drv.phasors_a, [1.0, 0.0, 0.0])


class Recorder:
    """A generator that accepts everything and reports no error."""

    def __init__(self) -> None:
        self.sent: list[str] = []

    def write(self, command: str) -> None:
        self.sent.append(command)

    def query(self, command: str) -> str:
        self.sent.append(command)
        return "Keysight,33600A,MY1,1" if command == "*IDN?" else '+0,"No error"'

    def close(self) -> None:
        pass


def test_a_sign_flip_passes_through_small_currents_not_a_phase_jump():
    rng = np.random.default_rng(1)
    t = Recorder()
    drv = opened(t, max_step_a=0.3)
    prev = drv.phasors_a
    for k in range(40):
        a = float(rng.uniform(0.8, 1.0))
        phase = 0.0 if k < 10 else math.pi
        drv.write(SinusoidSet(7.0, (a, 0.0, 0.0), (phase, 0.0, 0.0)), 0)
        # |dP| <= max_step_a: no update moves a coil current by more than 0.3 A
        assert np.abs(drv.phasors_a - prev).max() <= 0.3 + 1e-12
        prev = drv.phasors_a
    assert prev[0].real < -0.7
    vpp = [float(c.split()[1]) for c in t.sent if c.startswith("SOUR1:VOLT ")]
    assert min(vpp[8:]) < 0.5  # through small amplitudes on the way from + to -
    assert max(np.abs(np.diff(vpp))) <= 2 * 0.3 / 0.5 + 1e-4


def test_generator_error_after_a_write_raises():
    s = SinusoidSet(11.0, (0.2, 0.0, 0.0), (0.0, 0.0, 0.0))
    script = (
        OPEN
        + ARM
        + [
            *[(f"SOUR{c}:FREQ 11.000000", None) for c in (1, 2, 3)],
            ("SOUR1:VOLT 0.8000", None),
            ("PHAS:SYNC", None),
            ("SYST:ERR?", '-222,"Data out of range"'),
        ]
    )
    with expected_protocol(script, ReplayScpi) as t:
        with pytest.raises(ScpiError, match="Data out of range"):
            opened(t).write(s, 0)


def test_over_limit_and_dc_commands_are_refused_before_sending():
    with expected_protocol(OPEN + ARM, ReplayScpi) as t:
        drv = opened(t)
        with pytest.raises(CurrentLimitError, match="axis x"):
            drv.write(SinusoidSet(10.0, (2.5, 0.0, 0.0), (0.0, 0.0, 0.0)), 0)
        with pytest.raises(ValueError, match="no DC"):
            drv.write(SinusoidSet(0.0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)), 0)


def test_limits_needing_more_than_the_generator_range_are_refused_at_construction():
    p = ScpiGeneratorParams(gain_a_per_v_y=0.1, max_vpp=10.0)  # 2 A -> 40 Vpp
    with pytest.raises(ValueError, match="axis y"):
        ScpiGeneratorDriver(p, LIMITS, lambda: None)


OFF = sum(([(f"OUTP{c} OFF", None), (f"SOUR{c}:VOLT 0.0020", None)] for c in (1, 2, 3)), [])


def test_safe_turns_outputs_off_and_minimum_amplitude_and_never_raises():
    confirm = [("OUTP1?", "0"), ("OUTP2?", "0"), ("OUTP3?", "0")]
    with expected_protocol(OPEN + ARM + OFF + confirm + OFF + confirm, ReplayScpi) as t:
        drv = opened(t)
        assert drv.safe() == ZeroReport(True, "generator OUTP? says every channel off")
        assert drv.safe().confirmed
    assert drv.last_safe_error is None
    with expected_protocol(OPEN + ARM, ReplayScpi) as t:
        drv = opened(t)
        t.steps.clear()  # the generator is gone: every command fails
        rep = drv.safe()
        t.failures.clear()
    assert drv.last_safe_error.count("AssertionError") == 9
    assert not rep.confirmed and "channel 1 unanswered" in rep.how and "no dead-man" in rep.how


def test_a_channel_still_on_after_safe_is_not_confirmed():
    confirm = [("OUTP1?", "0"), ("OUTP2?", "ON"), ("OUTP3?", "OFF")]
    with expected_protocol(OPEN + ARM + OFF + confirm, ReplayScpi) as t:
        rep = opened(t).safe()
    assert rep == ZeroReport(
        False, "generator output not confirmed off: channel 2 says 'ON' (no dead-man)"
    )


def test_close_turns_the_outputs_off_first_and_diagnostics_say_there_is_no_dead_man():
    confirm = [("OUTP1?", "0"), ("OUTP2?", "0"), ("OUTP3?", "0")]
    with expected_protocol(OPEN + ARM + OFF + confirm, ReplayScpi) as t:
        drv = opened(t)
        drv.close()
    assert t.closed and drv.diagnostics()["if_pc_dies"].startswith("none: the generator has no")


def test_driver_over_usbtmc_frames_every_command_of_open():
    """The composition the bench uses: the SCPI driver on the USBTMC transport."""
    script, tag = [], 0
    for cmd, reply in OPEN:
        tag += 1
        script.append((out_frame(tag, cmd.encode() + b"\n"), None))
        if reply is not None:
            tag += 1
            script.append((request_frame(tag), in_frame(tag, reply.encode() + b"\n")))
    with expected_protocol(script, ReplayBulk) as pipe:
        drv = driver(UsbtmcTransport(pipe))
        drv.open()
    assert drv.identity == IDN[1] and tag == 27  # 25 messages, 2 of them queries
