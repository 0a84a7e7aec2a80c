"""What makes a wall-clock run behave like firmware: a precise clock, garbage collection off
the hot path, and the OS's real-time measures where it grants them.

RealtimeClock   hal.Clock on the monotonic clock; sleep_until is a hybrid sleep that learns
                how late the OS wakes it and spins only that long (plus a guard).
RunQueueWait    the loop thread's wait for a CPU while runnable, per tick (the kernel's
                schedstat): how long the OS held a tick back.
GcPolicy        gc.freeze() after start-up, automatic collection off, young collections only
                when the loop hands it slack time.
RealtimeMode    SCHED_FIFO, CPU affinity, 1 ns timer slack, single-threaded OpenCV for the
                loop thread; each says whether the OS granted it, and all are undone at exit.

None of this applies on the virtual clock, where time does not pass during a tick.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2

_PR_SET_TIMERSLACK = 29
_PR_GET_TIMERSLACK = 30


class RealtimeClock:
    """hal.Clock: monotonic wall time in ns since construction, with a hybrid sleep.

    sleep_until(t) asks the OS to wake it margin_ns before t, then spins on the clock to t.
    The margin follows the recent worst OS wake-up overshoot: it jumps up at once when a
    wake-up is late, decays by decay per sleep, and is kept in [spin_min_ns, spin_max_ns]. With
    SCHED_FIFO the OS wakes within tens of us, so the loop spins ~0.1 ms a tick instead of the
    fixed 1 ms of sim_hal.WallClock; under load the margin widens before deadlines are lost.
    The time source and the sleep are injectable, so the logic is testable without waiting.

    sleep_until(t, idle) lends the wait to idle work (the simulated world's physics catch-up,
    which is no part of a real bench's tick): the OS wakes it a little earlier, idle() runs, and
    the spin takes the rest. How much earlier follows idle's recent worst duration, as the
    margin follows the OS; idle is skipped when a late wake leaves no time for it.
    """

    def __init__(
        self,
        spin_min_ns: int = 50_000,
        spin_max_ns: int = 2_000_000,
        *,
        guard: float = 1.5,
        decay: float = 1.0 - 1.0 / 256.0,
        idle_max_ns: int = 3_000_000,
        time_ns: Callable[[], int] = time.perf_counter_ns,
        sleep_s: Callable[[float], None] = time.sleep,
    ) -> None:
        if not 0 <= spin_min_ns <= spin_max_ns:
            raise ValueError(f"need 0 <= spin_min_ns <= spin_max_ns, got {spin_min_ns}, "
                             f"{spin_max_ns}")  # fmt: skip
        self._time_ns = time_ns
        self._sleep_s = sleep_s
        self.spin_min_ns = int(spin_min_ns)
        self.spin_max_ns = int(spin_max_ns)
        # idle work's lead is its own, not the spin's: a short spin (timing.spin_max_us) must
        # not start a longer idle work so late that it runs past the deadline
        self.idle_max_ns = int(idle_max_ns)
        self._guard = guard
        self._decay = decay
        # start at 0.5 ms (or the bounds): the first sleeps, at start-up, teach the margin
        self.margin_ns = min(self.spin_max_ns, max(self.spin_min_ns, 500_000))
        self._peak_ns = self.margin_ns / guard
        self.sleeps = 0  # OS sleeps taken
        self.late_wakes = 0  # OS sleeps that woke after the deadline itself
        self.max_overshoot_ns = 0
        self.spin_ns_total = 0
        # idle work (sleep_until's idle): its lead before the margin follows its peak duration
        self.idle_lead_ns = 0
        self._idle_peak_ns = 0.0
        self.idle_ns_total = 0
        self.idle_skipped = 0  # sleeps that had idle work but no time for it
        self._origin_ns = time_ns()

    @classmethod
    def from_params(cls, p) -> RealtimeClock:
        """From [timing] (firmware_host.run_params.TimingParams): spin_min_us, spin_max_us."""
        return cls(round(p.spin_min_us * 1e3), round(p.spin_max_us * 1e3))

    def now_ns(self) -> int:
        """Loop time, ns since construction. RT-safe."""
        return self._time_ns() - self._origin_ns

    def sleep_until(self, t_ns: int, idle: Callable[[], None] | None = None) -> None:
        """Block until now_ns() >= t_ns (at once for a past deadline); idle() runs once in
        the wait if there is time for it. RT-safe (if idle is)."""
        now = self.now_ns()
        wake = t_ns - self.margin_ns - (self.idle_lead_ns if idle is not None else 0)
        if wake > now:
            self._sleep_s((wake - now) * 1e-9)
            now = self.now_ns()
            over = now - wake
            self.sleeps += 1
            if now > t_ns:
                self.late_wakes += 1
            if over > self.max_overshoot_ns:
                self.max_overshoot_ns = over
            # peak: up at once, down slowly; margin = guard * peak, within the bounds
            self._peak_ns = max(float(over), self._peak_ns * self._decay)
            m = int(self._guard * self._peak_ns)
            self.margin_ns = min(self.spin_max_ns, max(self.spin_min_ns, m))
        if idle is not None:
            now = self._idle(idle, t_ns, now)
        t_spin = now
        while now < t_ns:
            now = self.now_ns()
        self.spin_ns_total += now - t_spin

    def _idle(self, idle: Callable[[], None], t_ns: int, now: int) -> int:
        """idle() if its recent peak fits before t_ns; its lead learns as the margin does."""
        if t_ns - now < self._idle_peak_ns:
            self.idle_skipped += 1
            return now
        idle()
        end = self.now_ns()
        took = end - now
        self.idle_ns_total += took
        # learned up to idle_max only: one stall inside idle (the VM paused, a long catch-up)
        # must not make every later wait too short for it for thousands of ticks
        self._idle_peak_ns = max(
            float(min(took, self.idle_max_ns)), self._idle_peak_ns * self._decay
        )
        self.idle_lead_ns = min(self.idle_max_ns, int(self._guard * self._idle_peak_ns))
        return end

    def stats(self) -> dict[str, float]:
        return {
            "sleeps": self.sleeps,
            "late_wakes": self.late_wakes,
            "max_overshoot_us": round(self.max_overshoot_ns / 1e3, 1),
            "spin_margin_us": round(self.margin_ns / 1e3, 1),
            "spin_total_ms": round(self.spin_ns_total / 1e6, 1),
            "idle_total_ms": round(self.idle_ns_total / 1e6, 1),
            "idle_lead_us": round(self.idle_lead_ns / 1e3, 1),
            "idle_skipped": self.idle_skipped,
        }


class RunQueueWait:
    """How long one thread has been runnable but not running (ready, waiting for the OS to
    give it a CPU), from the kernel's /proc/thread-self/schedstat (Linux, CONFIG_SCHED_INFO).

    open() on the thread to watch (the file is that thread's from then on, whoever reads it);
    then mark() before the wait for a deadline and since_mark_us() after the tick give the
    wait the OS imposed on that tick: a late wake-up, or a preemption inside it. Both are one
    pread of a ~30-byte file, RT-safe. Where the kernel does not say (or before open()),
    since_mark_us() is NaN: unknown, never 0."""

    def __init__(self) -> None:
        self._fd: int | None = None
        self._mark_ns = -1

    def open(self) -> bool:
        """True if the kernel reports the calling thread's run-queue wait."""
        try:
            fd = os.open("/proc/thread-self/schedstat", os.O_RDONLY)
        except OSError:
            return False
        self._fd = fd
        if self._read_ns() < 0:
            self.close()
            return False
        return True

    def _read_ns(self) -> int:
        try:  # "cpu time ns, run-queue wait ns, time slices", read from offset 0 each time
            return int(os.pread(self._fd, 64, 0).split()[1])
        except (OSError, ValueError, IndexError):
            return -1

    def mark(self) -> None:
        """Now is where the next since_mark_us() counts from. RT-safe."""
        self._mark_ns = self._read_ns() if self._fd is not None else -1

    def since_mark_us(self) -> float:
        """Run-queue wait since mark(), us (NaN: unknown). RT-safe."""
        if self._mark_ns < 0:
            return math.nan
        now = self._read_ns()
        return (now - self._mark_ns) / 1e3 if now >= 0 else math.nan

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        self._mark_ns = -1


class GcPolicy:
    """Garbage collection off the hot path.

    start(): one full collection, gc.freeze() (everything alive after start-up is never
    scanned again) and automatic collection off. The loop then calls collect_if_due() only in
    slack time; it collects the youngest generation once gc.get_count()[0] reaches
    young_threshold, every tenth time the middle one too, and never the frozen heap.
    stop() restores the interpreter's automatic collection.
    """

    def __init__(self, enabled: bool = True, young_threshold: int = 700) -> None:
        self.enabled = enabled
        self.young_threshold = young_threshold
        self.collections = 0
        self.frozen = 0
        self._was_enabled = gc.isenabled()
        self._active = False

    def start(self) -> str:
        if not self.enabled:
            return "gc: left automatic (timing.gc_freeze = false)"
        self._was_enabled = gc.isenabled()
        gc.collect()
        gc.freeze()
        gc.disable()
        self._active = True
        self.frozen = gc.get_freeze_count()
        return (
            f"gc: {self.frozen} objects frozen, automatic collection off, "
            "young collections in slack time only"
        )

    def due(self) -> bool:
        """A collection is due (cheap: reads a counter). RT-safe."""
        return self._active and gc.get_count()[0] >= self.young_threshold

    def collect_if_due(self) -> bool:
        """Collect the young generations if due; call only in slack time."""
        if not self.due():
            return False
        self.collections += 1
        gc.collect(1 if self.collections % 10 == 0 else 0)
        return True

    def stop(self) -> None:
        if not self._active:
            return
        self._active = False
        gc.unfreeze()
        if self._was_enabled:
            gc.enable()


@dataclass
class Grants:
    """What the OS granted, one line each for the run log."""

    lines: list[str] = field(default_factory=list)
    sched_fifo: bool = False
    affinity: bool = False

    def as_dict(self) -> dict[str, object]:
        return {"sched_fifo": self.sched_fifo, "affinity": self.affinity, "notes": self.lines}


def _libc():
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name, use_errno=True) if name else None
    except OSError:
        return None


_LIBC = _libc()


def opencv_on_one_thread() -> int:
    """OpenCV's work on the calling thread alone (cv2.setNumThreads(1)); returns the number of
    threads it had, for cv2.setNumThreads to put back. Its results do not depend on it."""
    old = cv2.getNumThreads()
    cv2.setNumThreads(1)
    return old


class RealtimeMode:
    """Context manager: the OS's real-time measures for the calling (loop) thread.

    Each measure is asked for only when configured, each failure is reported, never raised,
    and everything is put back on exit. SCHED_RESET_ON_FORK keeps child processes (a
    simulated camera, a log writer) out of the real-time class.
    """

    def __init__(
        self,
        sched_fifo: bool,
        priority: int,
        cpu: int,
        *,
        single_thread_cv: bool = True,
        osmod=os,
    ) -> None:
        self.want_fifo = sched_fifo
        self.priority = priority
        self.cpu = cpu
        self.single_thread_cv = single_thread_cv
        self._os = osmod
        self._restore: list[Callable[[], None]] = []
        self.grants = Grants()

    def __enter__(self) -> Grants:
        g = self.grants
        o = self._os
        if self.cpu >= 0:
            try:
                old = o.sched_getaffinity(0)
                o.sched_setaffinity(0, {self.cpu})
                self._restore.append(lambda: o.sched_setaffinity(0, old))
                g.affinity = True
                g.lines.append(f"CPU affinity {{{self.cpu}}}: granted")
            except (OSError, AttributeError, ValueError) as e:
                g.lines.append(f"CPU affinity {{{self.cpu}}}: refused ({type(e).__name__}: {e})")
        else:
            g.lines.append("CPU affinity: not requested (timing.cpu_affinity = -1)")
        if self.want_fifo:
            try:
                pol = o.sched_getscheduler(0)
                prm = o.sched_getparam(0)
                o.sched_setscheduler(
                    0, o.SCHED_FIFO | o.SCHED_RESET_ON_FORK, o.sched_param(self.priority)
                )
                self._restore.append(lambda: o.sched_setscheduler(0, pol, prm))
                g.sched_fifo = True
                g.lines.append(f"SCHED_FIFO priority {self.priority}: granted")
            except (OSError, AttributeError) as e:
                g.lines.append(f"SCHED_FIFO priority {self.priority}: refused "
                               f"({type(e).__name__}: {e})")  # fmt: skip
        else:
            g.lines.append("SCHED_FIFO: not requested (timing.sched_fifo = false)")
        g.lines.append(self._timer_slack())
        if self.single_thread_cv:
            g.lines.append(self._cv_threads())
        return g

    def _timer_slack(self) -> str:
        """1 ns timer slack: the OS may otherwise delay a wake-up by 50 us to batch timers."""
        if _LIBC is None or self._os is not os:
            return "timer slack: unchanged (no libc prctl)"
        old = _LIBC.prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0)
        if old < 0 or _LIBC.prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0) != 0:
            return "timer slack 1 ns: refused"
        self._restore.append(lambda: _LIBC.prctl(_PR_SET_TIMERSLACK, old, 0, 0, 0))
        return f"timer slack 1 ns: granted (was {old} ns)"

    def _cv_threads(self) -> str:
        """OpenCV's worker threads would run outside the loop's priority: keep its work on
        the loop thread."""
        old = opencv_on_one_thread()
        self._restore.append(lambda: cv2.setNumThreads(old))
        return f"OpenCV threads: 1 (was {old})"

    def __exit__(self, *exc) -> None:
        while self._restore:
            try:
                self._restore.pop()()
            except (OSError, ValueError):  # restoring must not hide the run's own outcome
                pass
