"""Emulator of the serial coil amplifier (docs/amplifier_protocol.md) on a pseudo-terminal.

`AmpEmulator().start()` opens a pty pair and returns the slave's device name; a real
pyserial port opened on that name talks to the emulator's background thread exactly as to
the amplifier. Fault injection: dropped and late acknowledgements, overtemperature (set the
heat-sink temperature), any latched fault flag, the watchdog, and a hostile line: bytes before
the next reply (a stray byte, a garbage line, a 200 kB line), a hang (nothing read is
answered until resume()) and a disconnect (the pty goes away, as an unplugged USB adapter).
For hardware-in-the-loop runs, on_output(SinusoidSet) is called whenever the currents the
amplifier makes change (SET, output on/off, a fault), e.g. to drive the simulated bench's
coils.

The thread is bounded: it stops itself after `idle_stop_s` without a request or after
`max_lines` requests, and stop() joins it. Its only notion of time is the select() poll:
each poll that times out counts `poll_s` of idle time (a lower bound of the real idle
time), which is what the watchdog and the self-stop use; advance_idle_ms() adds idle time
without waiting, for tests. Each watchdog expiry is recorded in watchdog_trips with the idle
time the emulator had counted and the monotonic time it happened (for the SIGKILL test).
"""

from __future__ import annotations

import math
import os
import re
import select
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from hal.messages import SinusoidSet

FLAG_OT = 0x01  # overtemperature
FLAG_OC = 0x02  # overcurrent
FLAG_IL = 0x04  # interlock open
FLAG_WDG = 0x08  # watchdog expired
FLAG_SUP = 0x10  # supply fault
MAX_LINE = 80
_TAG = re.compile(r"#(\d{1,5}) (.*)$")
_ERR = {1: "UNKNOWN", 2: "SYNTAX", 3: "RANGE", 4: "FAULT", 5: "OVERFLOW"}


class _Refused(Exception):
    def __init__(self, code: int) -> None:
        super().__init__(code)
        self.code = code


@dataclass
class AmpState:
    """What the amplifier is doing (a copy is handed out by snapshot())."""

    amp_a: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    f_hz: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    phase_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    output: bool = False
    flags: int = 0
    temp_c: float = 35.0
    watchdog_ms: int = 0
    requests: int = 0


class AmpEmulator:
    def __init__(
        self,
        *,
        model: str = "EMU-3CH",
        serial_no: str = "SN0001",
        firmware: str = "1.0",
        i_max_amp: tuple[float, float, float] = (10.0, 10.0, 10.0),
        f_max_hz: float = 1000.0,
        overtemp_c: float = 80.0,
        poll_s: float = 0.01,
        idle_stop_s: float = 30.0,
        max_lines: int = 200_000,
        on_output: Callable[[SinusoidSet], None] | None = None,
    ) -> None:
        self.identity = f"swimmer-bench,{model},{serial_no},{firmware}"
        self.i_max_amp = tuple(i_max_amp)
        self.f_max_hz = f_max_hz
        self.overtemp_c = overtemp_c
        self.poll_s = poll_s
        self.idle_stop_s = idle_stop_s
        self.max_lines = max_lines
        self.on_output = on_output
        self._last_output: SinusoidSet | None = None
        self._state = AmpState()
        self._lock = threading.Lock()
        self._drop = 0  # acknowledgements to swallow
        self._hold = 0  # acknowledgements to send late (before the next one)
        self._held: list[bytes] = []
        self._idle_ms = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._master = self._slave = -1
        self.port: str | None = None
        self.received: list[str] = []  # every request line, in order (bounded by max_lines)
        self.stopped_because: str | None = None
        self._inject: list[bytes] = []  # sent just before the next reply
        self._hang = False
        self._disconnect = False
        self.last_request_ns = 0  # time.monotonic_ns() of the last request that reset the watchdog
        self.watchdog_trips: list[tuple[float, int]] = []  # (idle ms counted, monotonic ns)

    # ---- lifecycle --------------------------------------------------------------------------
    def start(self) -> str:
        """Open the pty, start serving; returns the device name for serial.Serial()."""
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line editing: bytes pass as they are
        self.port = os.ttyname(self._slave)
        self._thread = threading.Thread(target=self._serve, name="amp-emulator", daemon=True)
        self._thread.start()
        return self.port

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1

    def __enter__(self) -> AmpEmulator:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # ---- fault injection and inspection ---------------------------------------------------------
    def drop_acks(self, n: int = 1) -> None:
        """Execute the next n requests but never answer them."""
        with self._lock:
            self._drop += n

    def delay_acks(self, n: int = 1) -> None:
        """Answer the next n requests late: each reply goes out just before the next one."""
        with self._lock:
            self._hold += n

    def set_temperature_c(self, temp_c: float) -> None:
        """Heat-sink temperature; at or above overtemp_c the OT fault latches."""
        with self._lock:
            self._state.temp_c = temp_c
            self._check_temperature()
        self._notify()

    def set_fault(self, flag: int) -> None:
        """Latch a fault flag (output off), as the hardware would."""
        with self._lock:
            self._state.flags |= flag
            self._state.output = False
        self._notify()

    def inject_before_next_reply(self, data: bytes) -> None:
        """Send these bytes just before the next reply (line noise)."""
        with self._lock:
            self._inject.append(bytes(data))

    def stray_byte(self) -> None:
        """One noise byte glued to the front of the next reply."""
        self.inject_before_next_reply(b"\x07")

    def garbage_line(self) -> None:
        """A whole line of garbage before the next reply."""
        self.inject_before_next_reply(b"\xff\xfe?? noise ##\n")

    def long_line(self, n_bytes: int = 200_000, newline: bool = True) -> None:
        """A runaway line of n_bytes (with or without its terminator) before the next reply."""
        self.inject_before_next_reply(b"A" * n_bytes + (b"\n" if newline else b""))

    def hang(self) -> None:
        """Stop answering (requests are read and ignored: a frozen firmware) until resume()."""
        with self._lock:
            self._hang = True

    def resume(self) -> None:
        with self._lock:
            self._hang = False

    def disconnect(self) -> None:
        """The device goes away: the pty is closed, the host's port fails (EIO / hang-up)."""
        self._disconnect = True
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def advance_idle_ms(self, ms: float) -> None:
        """Count ms of silence on the line now (the watchdog sees it)."""
        with self._lock:
            self._idle(ms)
        self._notify()

    def _notify(self) -> None:
        """Tell on_output about a change of the output currents (called without the lock)."""
        if self.on_output is None:
            return
        with self._lock:
            out = self._currents()
        if out != self._last_output:
            self._last_output = out
            self.on_output(out)

    def currents(self) -> SinusoidSet:
        """The coil currents the amplifier makes now (zero with the output off). Channel 1's
        frequency stands for all three (SET gives them one; SinusoidSet has one)."""
        with self._lock:
            return self._currents()

    def _currents(self) -> SinusoidSet:
        s = self._state
        if not s.output:
            return SinusoidSet.zero()
        rad = tuple(math.radians(p) for p in s.phase_deg)
        return SinusoidSet(s.f_hz[0], (s.amp_a[0], s.amp_a[1], s.amp_a[2]), rad)

    def snapshot(self) -> AmpState:
        with self._lock:
            s = self._state
            return replace(s, amp_a=list(s.amp_a), f_hz=list(s.f_hz), phase_deg=list(s.phase_deg))

    # ---- the amplifier ------------------------------------------------------------------------
    def _check_temperature(self) -> None:
        if self._state.temp_c >= self.overtemp_c:
            self._state.flags |= FLAG_OT
            self._state.output = False

    def _idle(self, ms: float) -> None:
        s = self._state
        self._idle_ms += ms
        if s.watchdog_ms and s.output and self._idle_ms >= s.watchdog_ms:
            s.output = False
            s.flags |= FLAG_WDG
            self.watchdog_trips.append((self._idle_ms, time.monotonic_ns()))

    def _serve(self) -> None:
        buf = b""
        idle_s = 0.0
        while not self._stop.is_set():
            if self._disconnect:
                for fd in (self._master, self._slave):
                    os.close(fd)
                self._master = self._slave = -1
                self.stopped_because = "disconnected"
                return
            ready, _, _ = select.select([self._master], [], [], self.poll_s)
            if not ready:
                idle_s += self.poll_s
                with self._lock:
                    self._idle(self.poll_s * 1e3)
                self._notify()
                if idle_s >= self.idle_stop_s:
                    self.stopped_because = f"idle for {self.idle_stop_s} s"
                    return
                continue
            try:
                chunk = os.read(self._master, 4096)
            except OSError:
                self.stopped_because = "pty closed"
                return
            buf += chunk
            while b"\n" in buf:
                raw, buf = buf.split(b"\n", 1)
                idle_s = 0.0
                self._answer(raw.rstrip(b"\r"))
                if len(self.received) >= self.max_lines:
                    self.stopped_because = f"{self.max_lines} requests"
                    return
            if len(buf) > 4 * MAX_LINE:  # a runaway line without terminator
                buf = b""
                self._reply(None, f"ERR 5 {_ERR[5]}")

    def _answer(self, raw: bytes) -> None:
        line = raw.decode("ascii", "replace")
        self.received.append(line)
        tag = None
        m = _TAG.match(line)
        if m:
            tag, line = m.group(1), m.group(2)
        with self._lock:
            if self._hang:
                return
            self._state.requests += 1
            self._check_temperature()
            if len(raw) > MAX_LINE:
                reply = f"ERR 5 {_ERR[5]}"
            else:
                try:
                    reply = "OK" + "".join(" " + v for v in self._execute(line.split()))
                except _Refused as e:
                    reply = f"ERR {e.code} {_ERR[e.code]}"
            # Only a request the amplifier understood resets the watchdog (docs): line noise
            # from a dying host or a failing adapter must not keep the coils on.
            if reply.startswith(("OK", "ERR 3", "ERR 4")):
                self._idle_ms = 0.0
                self.last_request_ns = time.monotonic_ns()
            drop = self._drop > 0
            self._drop -= drop
            hold = not drop and self._hold > 0
            self._hold -= hold
        # Hardware-in-the-loop: the new output reaches the simulated world before the reply
        # leaves, so it is in effect when the host's request returns.
        self._notify()
        if not drop:
            self._reply(tag, reply, hold)

    def _reply(self, tag: str | None, reply: str, hold: bool = False) -> None:
        data = ((f"#{tag} " if tag else "") + reply + "\n").encode("ascii")
        if hold:
            self._held.append(data)
            return
        with self._lock:
            noise, self._inject = b"".join(self._inject), []
        out = b"".join(self._held) + noise + data
        self._held.clear()
        while out:  # a 200 kB injection is more than one write of a pty takes
            out = out[os.write(self._master, out) :]

    def _execute(self, words: list[str]) -> list[str]:
        """One request (lock held); returns the values after OK, raises _Refused."""
        if not words:
            raise _Refused(1)
        cmd, args = words[0], words[1:]
        s = self._state

        def nums(n: int) -> list[float]:
            if len(args) != n:
                raise _Refused(2)
            try:
                return [float(a) for a in args]
            except ValueError:
                raise _Refused(2) from None

        def channel(v: float) -> int:
            if v not in (1.0, 2.0, 3.0):
                raise _Refused(3)
            return int(v) - 1

        if cmd == "IDN?" and not args:
            return [self.identity]
        if cmd == "LIM?" and not args:
            return [f"{i:.4f}" for i in self.i_max_amp] + [f"{self.f_max_hz:.4f}"]
        if cmd == "STAT?" and not args:
            return [f"{s.flags:02x}", f"{s.temp_c:.1f}", "1" if s.output else "0"]
        if cmd == "OUT?" and not args:
            return ["1" if s.output else "0"]
        if cmd == "AMP":
            ch, a = nums(2)
            k = channel(ch)
            if not 0.0 <= a <= self.i_max_amp[k]:
                raise _Refused(3)
            s.amp_a[k] = a
            return []
        if cmd == "FRQ":
            ch, f = nums(2)
            k = channel(ch)
            if not 0.0 <= f <= self.f_max_hz:
                raise _Refused(3)
            s.f_hz[k] = f
            return []
        if cmd == "PHS":
            ch, p = nums(2)
            s.phase_deg[channel(ch)] = p
            return []
        if cmd == "SET":
            f, *ap = nums(7)
            amps, phases = ap[0::2], ap[1::2]
            if not 0.0 <= f <= self.f_max_hz or not all(
                0.0 <= a <= lim for a, lim in zip(amps, self.i_max_amp, strict=True)
            ):
                raise _Refused(3)
            s.f_hz = [f, f, f]
            s.amp_a, s.phase_deg = amps, phases
            return [f"{s.flags:02x}"]
        if cmd == "OUT":
            (on,) = nums(1)
            if on not in (0.0, 1.0):
                raise _Refused(3)
            if on and s.flags:
                raise _Refused(4)
            s.output = bool(on)
            return []
        if cmd == "CLR" and not args:
            s.flags = 0
            self._check_temperature()
            if s.flags:
                raise _Refused(4)
            return []
        if cmd == "WDG":
            (ms,) = nums(1)
            if ms < 0 or ms != int(ms):
                raise _Refused(3)
            s.watchdog_ms = int(ms)
            return []
        if cmd in ("IDN?", "LIM?", "STAT?", "OUT?", "CLR"):
            raise _Refused(2)
        raise _Refused(1)
