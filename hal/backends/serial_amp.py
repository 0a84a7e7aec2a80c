"""Serial coil amplifier backend: the ASCII line protocol of docs/amplifier_protocol.md.

Two layers (PyMeasure style): a line transport (PySerialLines on pyserial, or any object with
write_line / read_line / close, such as the replay transport of the tests) and the driver,
SerialAmpDriver, which is a hal.CoilDriver. Every request carries a tag; a reply is matched
by its tag, so a late acknowledgement of an earlier attempt is never taken for the current one.

The line is hostile (a USB-serial adapter, a noisy cable): a reply line is bounded by the
protocol's own maximum (MAX_LINE); a stray byte before a reply, a garbage line or an overlong
line is skipped and the driver resynchronises on the next line that carries its tag, all
within the attempt's timeout; error text quotes at most 80 characters of what came; a port
that disappears (SerialException, EIO, device gone) is reported as a disconnect, after one
reconnect attempt.

Capabilities (hal.protocols): DeadMan (the amplifier's watchdog: any request resets it, so the
per-tick SET pets it; pet() sends OUT? on a tick without one) and Diagnostics.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from hal.current_limits import CurrentLimits
from hal.messages import AXES, SinusoidSet
from hal.params import param
from hal.protocols import ZeroReport

_INSTALL = "the serial amplifier backend needs pyserial: `pip install pyserial`"
# search, not match: a stray byte before the tag is line noise, the reply after it is good
_REPLY = re.compile(r"#(\d+) (OK|ERR)(?: (.*))?$")
_FLAG_NAMES = ((0x01, "overtemperature"), (0x02, "overcurrent"), (0x04, "interlock open"),
               (0x08, "watchdog expired"), (0x10, "supply fault"))  # fmt: skip
_DEG = 180.0 / math.pi
MAX_LINE = 80  # the protocol's longest line, either way, without its terminator
_MAX_SKIPPED = 16  # stale or garbage lines skipped per attempt (the timeout bounds it too)
_CLIP = 80  # characters of a bad line quoted in an error message
_SLICE_S = 0.005  # longest single wait of the port inside one read_line


class SerialAmpUnavailable(ImportError):
    """pyserial is missing; str() is the one-line fix."""


class AmplifierError(RuntimeError):
    """The amplifier answered ERR, or something it said made no sense."""


class AmplifierTimeout(AmplifierError):
    """A request stayed unacknowledged after every retry."""


class AmplifierFault(AmplifierError):
    """The amplifier reports a latched fault (flags, temperature in the message)."""


class AmplifierDisconnected(AmplifierError):
    """The serial port went away (SerialException, EIO, device unplugged)."""


class GarbledLine(Exception):
    """A line that cannot be a reply (longer than MAX_LINE); str() is already clipped."""


def clip(text: str, n: int = _CLIP) -> str:
    """At most n characters of text, then '... (N bytes)': an error message stays readable
    whatever came down the line."""
    if len(text) <= n:
        return text
    return f"{text[:n]}... ({len(text)} bytes)"


@dataclass(frozen=True)
class SerialAmpParams:
    """[serial_amp]: the three-channel amplifier on a serial port."""

    port: str = param("/dev/ttyUSB0", "-", doc="serial device (COM3 on Windows)")
    baud: int = param(115200, "baud", 1200, 4_000_000, "line rate")
    timeout_s: float = param(0.05, "s", 0.001, 5.0, "wait for each reply")
    retries: int = param(2, "-", 0, 10, "resends of an unacknowledged request")
    reconnects: int = param(1, "-", 0, 5, "port reopen attempts when making the outputs safe")
    watchdog_ms: int = param(500, "ms", 0, 60000, "amplifier turns off without requests (0 off)")
    allow_no_watchdog: bool = param(
        False, "-", doc="accept watchdog_ms = 0 on the real bench (coils stay on if the PC dies)"
    )
    f_max_hz: float = param(100.0, "Hz", 0.0, 10000.0, "highest carrier frequency accepted")
    expect_model: str = param("", "-", doc="IDN? model must equal this ('' = any)")


def check_driver() -> str | None:
    """None if pyserial imports, else the one-line message saying what to install."""
    try:
        import serial  # noqa: F401
    except ImportError:
        return _INSTALL
    return None


class LineTransport(Protocol):
    def write_line(self, line: str) -> None: ...

    def read_line(self, timeout_s: float) -> str | None:
        """One reply line without its terminator, or None when none came within timeout_s."""
        ...

    def close(self) -> None: ...


class PySerialLines:
    """LineTransport on a pyserial port (imported here, when the port is opened).

    Reads whatever is waiting in one call and splits lines itself (pyserial's read_until
    reads byte by byte: about a second for a 200 kB line); a line longer than MAX_LINE is
    discarded up to its terminator and raises GarbledLine; the port failing raises
    AmplifierDisconnected. The port waits in slices of _SLICE_S, so its timeout (a termios
    call in pyserial) is set only for the last slice of a read.
    """

    def __init__(self, port: str, baud: int) -> None:
        try:
            import serial
        except ImportError as e:
            raise SerialAmpUnavailable(_INSTALL) from e
        self._serial = serial
        self.port = port
        try:
            self._ser = serial.Serial(port, baudrate=baud, timeout=_SLICE_S, write_timeout=1.0)
            self._ser.reset_input_buffer()
        except (serial.SerialException, OSError) as e:
            raise AmplifierDisconnected(f"cannot open serial port {port}: {e}") from e
        self._buf = bytearray()
        self._overlong = 0  # bytes of a too-long line discarded so far (0: not in one)

    def _gone(self, e: Exception) -> AmplifierDisconnected:
        return AmplifierDisconnected(f"serial port {self.port} disconnected: {e}")

    def write_line(self, line: str) -> None:
        try:
            self._ser.write(line.encode("ascii") + b"\n")
        except (self._serial.SerialException, OSError) as e:
            raise self._gone(e) from e

    def read_line(self, timeout_s: float) -> str | None:
        timer = self._serial.serialutil.Timeout(timeout_s)
        while True:
            nl = self._buf.find(b"\n")
            if nl >= 0:
                raw = bytes(self._buf[:nl])
                del self._buf[: nl + 1]
                if self._overlong:
                    n, self._overlong = self._overlong + len(raw), 0
                    raise GarbledLine(f"a line of {n} bytes, longer than {MAX_LINE}")
                if len(raw) > MAX_LINE + 1:  # + the '\r' of a CRLF line
                    raise GarbledLine(f"a line of {len(raw)} bytes, longer than {MAX_LINE}")
                return raw.decode("ascii", "replace").rstrip("\r")
            if len(self._buf) > MAX_LINE + 1:  # no terminator in sight: drop, keep counting
                self._overlong += len(self._buf)
                self._buf.clear()
            left = timer.time_left()
            if left <= 0:
                return None  # a cut line stays in the buffer for the next read
            try:
                wait_s = min(left, _SLICE_S)
                if self._ser.timeout != wait_s:
                    self._ser.timeout = wait_s
                chunk = self._ser.read(max(1, self._ser.in_waiting))
            except (self._serial.SerialException, OSError) as e:
                raise self._gone(e) from e
            self._buf += chunk

    def close(self) -> None:
        self._ser.close()


def _flag_text(flags: int) -> str:
    names = [n for bit, n in _FLAG_NAMES if flags & bit]
    return ", ".join(names) or "none"


class SerialAmpDriver:
    """hal.CoilDriver for the serial amplifier; channels 1, 2, 3 are axes x, y, z.

    transport_factory() opens a LineTransport (default: PySerialLines on params.port); it is
    called again to reconnect. The amplifier applies a command when it reads it, so
    t_apply_ns is not scheduled here (see docs/amplifier_protocol.md). now_ns reads the time
    that bounds each attempt to serial_amp.timeout_s (injected in tests).
    """

    def __init__(
        self,
        params: SerialAmpParams,
        limits: CurrentLimits,
        transport_factory: Callable[[], LineTransport] | None = None,
        now_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.params = params
        self.limits = limits
        self._factory = transport_factory or (lambda: PySerialLines(params.port, params.baud))
        self._now_ns = now_ns
        self._t: Any = None
        self._tag = 0
        self._armed = False
        self._opened = False
        self.identity: str | None = None
        self.device_limits: tuple[float, ...] | None = None
        self.last_flags = 0
        self.last_safe_error: str | None = None
        self.retries_used = 0  # attempts beyond the first, over the driver's life
        self.skipped_lines = 0  # garbage, overlong or stray-prefixed lines resynchronised over
        self.reconnects_used = 0  # port reopened after a disconnect
        self._requests_since_pet = 0
        self._last_junk: str | None = None

    # ---- requests -------------------------------------------------------------------------
    def _next_tag(self) -> int:
        self._tag = self._tag % 65535 + 1
        return self._tag

    def _reconnect_or_raise(self, command: str, e: Exception) -> None:
        """One reopen of the port after a disconnect; raises AmplifierDisconnected if that
        fails too."""
        try:
            self._reconnect()
        except Exception as e2:
            raise AmplifierDisconnected(
                f"{command!r}: serial port disconnected ({clip(str(e))}); "
                f"reconnect failed: {clip(str(e2))}"
            ) from e2
        self.reconnects_used += 1

    def _await(self, command: str, tag: int) -> str | None:
        """Read lines until the reply with this tag or the attempt's timeout. RT-safe."""
        t_end = self._now_ns() + round(self.params.timeout_s * 1e9)
        for _ in range(_MAX_SKIPPED + 1):
            left_s = (t_end - self._now_ns()) * 1e-9
            if left_s <= 0.0:
                return None
            try:
                line = self._t.read_line(left_s)
            except GarbledLine as e:
                self.skipped_lines += 1
                self._last_junk = str(e)
                continue
            if line is None:
                return None
            m = _REPLY.search(line)
            if m is None:  # not a reply at all: resynchronise on the next line
                self.skipped_lines += 1
                self._last_junk = f"unreadable reply {clip(line)!r}"
                continue
            if m.start():  # noise before the tag; the reply after it is good
                self.skipped_lines += 1
            if int(m.group(1)) != tag:
                continue  # a late reply to an earlier attempt
            if m.group(2) == "ERR":
                raise AmplifierError(f"{command!r} refused: ERR {clip(m.group(3) or '')}")
            return m.group(3) or ""
        return None

    def request(self, command: str, *, reconnect: bool = True) -> str:
        """Send one request and return what follows OK ('' for a bare OK). RT-safe.

        Raises AmplifierError on ERR, AmplifierTimeout when no attempt was acknowledged
        within its timeout, AmplifierDisconnected when the port is gone (after one reconnect
        attempt, unless reconnect=False)."""
        p = self.params
        if self._t is None:
            raise AmplifierError(f"{command!r}: port not open")
        self._last_junk = None
        reconnected = not reconnect
        attempt = 0
        while attempt <= p.retries:
            if attempt:
                self.retries_used += 1
            tag = self._next_tag()
            try:
                self._t.write_line(f"#{tag} {command}")
                reply = self._await(command, tag)
            except (AmplifierDisconnected, OSError) as e:
                if reconnected:
                    if isinstance(e, AmplifierDisconnected):
                        raise
                    raise AmplifierDisconnected(f"{command!r}: {clip(str(e))}") from e
                reconnected = True
                self._reconnect_or_raise(command, e)
                continue  # the same attempt again, on the new port
            if reply is not None:
                self._requests_since_pet += 1
                return reply
            attempt += 1
        junk = f"; last bad line: {self._last_junk}" if self._last_junk else ""
        raise AmplifierTimeout(
            f"{command!r} not acknowledged after {p.retries + 1} attempts of {p.timeout_s} s" + junk
        )

    def status(self) -> tuple[int, float, bool]:
        """(flags, heat-sink temperature C, output on) from STAT?."""
        parts = self.request("STAT?").split()
        try:
            return int(parts[0], 16), float(parts[1]), parts[2] == "1"
        except (IndexError, ValueError):
            bad = clip(" ".join(parts))
            raise AmplifierError(f"STAT? reply {bad!r} not 'flags temp out'") from None

    def _raise_fault(self, flags: int, temp_c: float | None = None) -> None:
        self.last_flags = flags
        if temp_c is None:
            try:
                _, temp_c, _ = self.status()
            except AmplifierError:
                pass
        where = "" if temp_c is None else f", heat sink {temp_c:.1f} C"
        raise AmplifierFault(f"amplifier fault: {_flag_text(flags)} (flags 0x{flags:02x}){where}")

    # ---- lifecycle --------------------------------------------------------------------------
    def open(self) -> None:
        """Connect, identify, check limits, outputs off and at zero. Not RT-safe."""
        p = self.params
        self._opened = True
        self._t = self._factory()
        self.identity = self.request("IDN?")
        fields = self.identity.split(",")
        if p.expect_model and (len(fields) < 2 or fields[1] != p.expect_model):
            raise AmplifierError(f"IDN? says {self.identity!r}, expected model {p.expect_model}")
        lim = self.request("LIM?").split()
        try:
            self.device_limits = tuple(float(v) for v in lim)
        except ValueError:
            raise AmplifierError(f"LIM? reply {lim!r} is not numbers") from None
        if len(self.device_limits) != 4:
            raise AmplifierError(f"LIM? reply {lim!r}: expected 3 currents and f_max")
        for k in range(3):
            if self.limits.i_max_amp[k] > self.device_limits[k]:
                raise ValueError(
                    f"axis {AXES[k]}: coil limit {self.limits.i_max_amp[k]} A is above the "
                    f"amplifier's {self.device_limits[k]} A"
                )
        if self.limits.f_max_hz > self.device_limits[3]:
            raise ValueError(
                f"f_max {self.limits.f_max_hz} Hz is above the amplifier's {self.device_limits[3]}"
            )
        self.request("OUT 0")
        self._set(SinusoidSet.zero())
        self.request(f"WDG {p.watchdog_ms}")
        flags, temp_c, _ = self.status()
        if flags:
            try:
                self.request("CLR")
            except AmplifierTimeout:
                raise
            except AmplifierError:
                self._raise_fault(flags, temp_c)

    def arm(self) -> None:
        """Clear old faults and switch the output stage on (at zero current)."""
        try:
            self.request("CLR")
            self.request("OUT 1")
        except AmplifierTimeout:
            raise
        except AmplifierError:  # refused: say which fault is latched
            flags, temp_c, _ = self.status()
            if flags:
                self._raise_fault(flags, temp_c)
            raise
        self._armed = True

    def _set(self, s: SinusoidSet) -> int:
        a, ph = s.amp_a, s.phase_rad
        reply = self.request(
            f"SET {s.f_hz:.4f} {a[0]:.4f} {ph[0] * _DEG:.3f} {a[1]:.4f} {ph[1] * _DEG:.3f} "
            f"{a[2]:.4f} {ph[2] * _DEG:.3f}"
        )
        try:
            return int(reply, 16)
        except ValueError:
            raise AmplifierError(f"SET reply {reply!r} is not a flag byte") from None

    def write(self, currents: SinusoidSet, t_apply_ns: int) -> None:
        """One SET with the limit-checked currents; a reported fault raises. RT-safe."""
        if not self._armed:
            raise RuntimeError("write while not armed")
        flags = self._set(self.limits.check(currents))
        if flags:
            self._raise_fault(flags)

    def safe(self) -> ZeroReport:
        """OUT 0, reconnecting if the port or the amplifier fails, then STAT? to confirm the
        output is off. Never raises; idempotent."""
        self._armed = False
        if not self._opened:
            return ZeroReport(True, "amplifier not opened: this driver never switched it on")
        errors = []
        report = None
        for attempt in range(self.params.reconnects + 1):
            try:
                if attempt or self._t is None:
                    self._reconnect()
                self.request("OUT 0", reconnect=False)
            except Exception as e:
                errors.append(f"{type(e).__name__}: {e}")
                continue
            try:
                flags, temp_c, out = self.status()
            except Exception as e:
                errors.append(f"STAT? after OUT 0: {type(e).__name__}: {e}")
                report = ZeroReport(False, f"OUT 0 acknowledged, STAT? unanswered: {clip(str(e))}")
                break
            if out:
                report = ZeroReport(False, "amplifier STAT? still says output on after OUT 0")
            else:
                report = ZeroReport(True, "amplifier STAT? says output off after OUT 0")
            break
        self.last_safe_error = "; ".join(errors) or None
        if report is None:
            w = self.params.watchdog_ms
            dead_man = (
                f"its watchdog turns it off {w} ms after the last request"
                if w
                else ("no watchdog (watchdog_ms = 0): it may stay on")
            )
            report = ZeroReport(False, f"OUT 0 not confirmed ({clip(errors[-1])}); {dead_man}")
        return report

    # ---- capabilities -----------------------------------------------------------------------
    def pet(self) -> None:
        """DeadMan: any request resets the amplifier's watchdog (docs/amplifier_protocol.md),
        so a tick that sent a SET has petted it already; otherwise send OUT?. RT-safe."""
        if self._requests_since_pet == 0 and self._armed:
            self.request("OUT?")
        self._requests_since_pet = 0

    @property
    def dead_man_ms(self) -> float:
        """The amplifier's watchdog time, ms (0: none)."""
        return float(self.params.watchdog_ms)

    def diagnostics(self) -> dict[str, object]:
        """Protections and counters in plain data. Not RT-safe."""
        w = self.params.watchdog_ms
        return {
            "backend": "serial_amp",
            "identity": self.identity,
            "protections": [f"amplifier watchdog {w} ms"] if w else [],
            "if_pc_dies": (
                f"the amplifier turns its output off {w} ms after the last request"
                if w
                else "none: the amplifier output holds its last command (watchdog_ms = 0)"
            ),
            "dead_man_ms": float(w),
            "retries_used": self.retries_used,
            "skipped_lines": self.skipped_lines,
            "reconnects_used": self.reconnects_used,
            "last_flags": self.last_flags,
            "last_safe_error": self.last_safe_error,
        }

    def _reconnect(self) -> None:
        if self._t is not None:
            try:
                self._t.close()
            except Exception:  # the old port is gone either way
                pass
            self._t = None
        self._t = self._factory()

    def close(self) -> None:
        """safe(), then release the port. Never raises."""
        self.safe()
        if self._t is not None:
            try:
                self._t.close()
            except Exception as e:
                self.last_safe_error = f"close: {type(e).__name__}: {e}"
            self._t = None
        self._opened = False
