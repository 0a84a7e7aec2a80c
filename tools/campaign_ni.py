"""The fault campaign's NI rows (issue 11, section 6): the real NiDaqCoilDriver on the fake
DAQmx task model (sim_hal.fake_daqmx), zeroed through firmware_host.safety.Safety as the loop
does it, on a virtual clock (so a row takes milliseconds and is the same every time).

Why the task model and not the autospec'd LibraryInterpreter of the interpreter-call tests: an
underflow is the device running out of samples, which needs the sample clock modelled against
the host's clock; the model has it (and DAQmx's -200217 / -200290 refusals), the call-counting
mock only returns canned values. The model's writes still go through nidaqmx's own stream
writer, so the driver's DAQmx calls are the ones it makes on the bench.

    NI underflow           the host stalls 50 ms (more than write_ahead_ticks x 10 ms queued):
                           the buffer runs dry, the next write raises NiDaqUnderflow -> SAFE;
                           the output held its last sample until safe()'s static 0 V, which
                           DAQmx confirms (the buffer size reset before on-demand timing)
    NI failed static zero  the same underflow, and every static 0 V write then fails (task
                           aborted): the zero is not confirmed -> NOT_ZERO, exit 4; the chassis
                           watchdog, left unpetted, sets the AO to 0 V by itself
"""

from __future__ import annotations

from hal import SinusoidSet
from tools.fault_campaign import ReportingCoils, Row, _note

PERIOD_NS = 10_000_000  # 100 Hz ticks
STALL_NS = 50_000_000
KINDS = ("NI underflow", "NI failed static zero")


def ni_fault(kind: str) -> Row:
    """One NI row: 0.5 s of ticks, the stall, the fault's tick, the zero, close."""
    from firmware_host import exit_codes
    from firmware_host.safety import Safety
    from firmware_host.tick import stage_fault
    from hal.backends.nidaq import NiDaqCoilDriver, NiDaqParams
    from hal.current_limits import CurrentLimits
    from sim_hal.fake_daqmx import FakeDaqError, FakeDaqFactory, VirtualClock

    row = Row(kind)
    clock = VirtualClock(1_000_000_000)
    p = NiDaqParams()
    fac = FakeDaqFactory(clock)  # unit gains, as NiDaqParams' defaults
    drv = NiDaqCoilDriver(
        p, CurrentLimits((3.0, 3.0, 3.0), p.f_max_hz), clock, PERIOD_NS,
        task_factory=fac, watchdog_factory=fac.watchdog,
    )  # fmt: skip
    coils = ReportingCoils(drv)
    events: list[str] = []
    safety = Safety(coils, events.append)
    cmd = SinusoidSet(11.0, (2.0, 1.0, 0.5), (0.0, 1.0, 2.0))
    t_tick = clock.now_ns()
    t_trip = None
    n_statics = 0
    ticks = 0
    try:
        drv.open()
        safety.arm()
        safety.run()
        for k in range(100):
            t_tick += PERIOD_NS
            if k == 50:  # the host stalls (a page-in, a frozen VM): no writes for 50 ms
                t_tick += STALL_NS
                if kind == "NI failed static zero":
                    fac.ao.fail_static_write = FakeDaqError(-200088, "task aborted")
            clock.sleep_until(t_tick)
            ticks += 1
            try:
                safety.write(cmd, t_tick)
                drv.pet()
            except Exception as e:  # the loop's mapping of a coil-write exception
                t_trip, n_statics = clock.now_ns(), len(fac.ao.statics)
                safety.trip(stage_fault("coil write", e))
                break
        safety.stop()  # the loop's teardown
        drv.close()  # after an unconfirmed zero: waits (on the clock) for the watchdog expiry
    except Exception as e:  # a campaign row never raises: what went wrong is its note
        row.note = f"campaign error: {type(e).__name__}: {e}"[:100]
        return row
    row.state = safety.state.value
    row.ticks_to_zero = "0" if t_trip is not None else "?"  # zeroed in the fault's own tick
    row.zero_confirmed = coils.confirmed()
    row.exit_code = str(int(exit_codes.for_run(row.state, reason=safety.reason)))
    if t_trip is not None and len(fac.ao.statics) > n_statics and not fac.ao.statics[-1].any():
        row.output_off_s = "0.000 (static 0 V)"
    elif t_trip is not None and fac.wdt is not None and fac.wdt.expired_at_close:
        off_ns = fac.wdt._last_ns + round(fac.wdt.timeout_s * 1e9) - t_trip
        row.output_off_s = f"{off_ns / 1e9:.3f} (chassis watchdog)"
    else:
        row.output_off_s = "still on"
    how = coils.reports[-1].how if coils.reports else "no zero asked"
    row.note = f"{_note(safety.reason, 60)}; zero: {how}"[:160]
    return row
