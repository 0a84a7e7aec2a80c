"""Safety state machine: IDLE -> ARMED -> RUNNING -> SAFE / STOPPED, and NOT_ZERO.

    IDLE --arm()--> ARMED --run()--> RUNNING --stop()--> STOPPED
      any state --trip(reason)--> SAFE --rearm()--> ARMED
      any zero that the driver does not confirm (after retries) --> NOT_ZERO (terminal)

SAFE means the coils are at zero, the driver said so, and the reason is logged. Every
transition into SAFE or STOPPED calls the coil driver's safe() *before* anything else
(logging, flushing, raising). The loop sends commands only through write(), which passes
them on only while RUNNING, so from SAFE (or STOPPED) nothing but an explicit rearm() makes
the outputs live again.

A zero is trusted only when the driver confirms it: safe() returns a hal.ZeroReport with
confirmed=True (sensed currents, the amplifier's status reply, DAQmx's write result). A
driver that returns anything else (None: an older driver) gives no confirmation, and one that
raises failed. An unconfirmed zero is retried at once, ZERO_ATTEMPTS times in all (no sleep
here: a backend may wait inside safe() within its own deadline); if none confirms, the state
is NOT_ZERO, "COILS NOT CONFIRMED ZERO", with how it failed, in events.log and in `reason`.
NOT_ZERO has no way out but closing: write() sends nothing, rearm() refuses, and every later
trip() or stop() tries the zero again (it may succeed then, and says so) but stays NOT_ZERO.
"""

from __future__ import annotations

import enum
from collections.abc import Callable

from hal import CoilDriver, SinusoidSet, ZeroReport

ZERO_ATTEMPTS = 3  # calls to safe() before a zero is declared not confirmed
NOT_ZERO_BANNER = "COILS NOT CONFIRMED ZERO"


class State(enum.Enum):
    IDLE = "IDLE"
    ARMED = "ARMED"
    RUNNING = "RUNNING"
    SAFE = "SAFE"
    STOPPED = "STOPPED"
    NOT_ZERO = "NOT_ZERO"  # terminal: the coils may still be energized


class SafetyError(RuntimeError):
    pass


def zero_once(coils: CoilDriver) -> ZeroReport:
    """One call to coils.safe(), its answer as a ZeroReport. Never raises."""
    try:
        r = coils.safe()
    except Exception as e:  # safe() must never raise; if a backend does anyway, say so
        return ZeroReport(False, f"coils.safe() raised {type(e).__name__}: {e}")
    if isinstance(r, ZeroReport):
        return r
    return ZeroReport(False, "driver gives no confirmation")


class Safety:
    def __init__(self, coils: CoilDriver, log_event: Callable[[str], None]) -> None:
        self.coils = coils
        self.state = State.IDLE
        self.reason: str | None = None
        self.trips = 0
        self.zero_calls = 0  # calls to coils.safe(), retries included
        self.last_zero: ZeroReport | None = None  # the newest zero's final answer
        self._log = log_event

    def _enter(self, new: State, why: str) -> None:
        old = self.state
        self.state = new
        self._log(f"state {old.value} -> {new.value}: {why}")

    def _say(self, message: str) -> None:
        try:
            self._log(message)
        except Exception:  # the coils come first; a failing log must not stop the zero
            pass

    def _zero(self) -> ZeroReport:
        """Zero the coils, retrying at once while the driver does not confirm. Never raises.

        RT-safe as far as the driver's safe() is (no sleep, no allocation but the report)."""
        failures: list[str] = []
        for _ in range(ZERO_ATTEMPTS):
            r = zero_once(self.coils)
            self.zero_calls += 1
            if r.confirmed:
                if failures:
                    r = ZeroReport(True, f"{r.how} (after {len(failures)} unconfirmed)")
                self.last_zero = r
                return r
            failures.append(r.how)
        how = failures[-1] if len(set(failures)) == 1 else "; ".join(failures)
        r = ZeroReport(False, f"{how} ({ZERO_ATTEMPTS} attempts)")
        self.last_zero = r
        return r

    def _check(self, r: ZeroReport, cause: str) -> None:
        """After a zero: an unconfirmed one puts the run in NOT_ZERO, loudly. Never raises."""
        if r.confirmed:
            if self.state is State.NOT_ZERO:
                self._say(f"coils now confirmed zero ({r.how}); state stays NOT_ZERO")
            return
        try:
            if self.state is not State.NOT_ZERO:
                first = self.reason
                self.reason = f"{NOT_ZERO_BANNER}: {r.how}" + (f" (after {first})" if first else "")
                self._enter(State.NOT_ZERO, f"!!! {NOT_ZERO_BANNER} !!! {r.how}; while {cause}")
            else:
                self._log(f"!!! {NOT_ZERO_BANNER} !!! still: {r.how}; while {cause}")
        except Exception:
            self.state = State.NOT_ZERO

    def arm(self) -> None:
        if self.state is not State.IDLE:
            raise SafetyError(f"arm from {self.state.value}; only from IDLE (use rearm from SAFE)")
        self.coils.arm()
        self._enter(State.ARMED, "outputs live, at zero")

    def run(self) -> None:
        if self.state is not State.ARMED:
            raise SafetyError(f"run from {self.state.value}; arm first")
        self._enter(State.RUNNING, "loop running")

    def write(self, currents: SinusoidSet, t_apply_ns: int) -> bool:
        """Send one command to the coils, only while RUNNING; True if it was sent. RT-safe.

        A backend error propagates (the caller trips). If a trip happened during the write
        (a signal handler runs between any two bytecodes), the write must not stand: the
        coils are zeroed again (and checked) before returning."""
        if self.state is not State.RUNNING:
            return False
        self.coils.write(currents, t_apply_ns)
        if self.state is not State.RUNNING:
            self._check(self._zero(), "undoing a write made during a trip")
            return False
        return True

    def trip(self, reason: str) -> None:
        """Zero the coils now, then record why (the first reason stays). Never raises."""
        r = self._zero()
        self.trips += 1
        try:
            if self.state not in (State.SAFE, State.NOT_ZERO):
                self.reason = reason
                if r.confirmed:
                    self._enter(State.SAFE, reason)
        except Exception:  # the coils are at zero and the state is SAFE: the log is second
            if r.confirmed:
                self.state = State.SAFE
        self._check(r, f"tripping: {reason}")

    def rearm(self) -> None:
        """The only way out of SAFE: outputs live again (at zero), back to ARMED."""
        if self.state is not State.SAFE:
            raise SafetyError(f"rearm from {self.state.value}; only from SAFE")
        self.reason = None
        self.coils.arm()
        self._enter(State.ARMED, "re-armed by request")

    def stop(self, why: str = "run finished") -> None:
        """A normal end: coils to zero, then STOPPED (a SAFE or NOT_ZERO run stays so)."""
        r = self._zero()
        if r.confirmed and self.state not in (State.SAFE, State.STOPPED, State.NOT_ZERO):
            self._enter(State.STOPPED, why)
        self._check(r, f"stopping: {why}")

    @property
    def live(self) -> bool:
        return self.state in (State.ARMED, State.RUNNING)

    @property
    def confirmed_zero(self) -> bool:
        """The newest zero was confirmed by the driver (False before any zero)."""
        return self.last_zero is not None and self.last_zero.confirmed
