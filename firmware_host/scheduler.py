"""Fixed-rate scheduler with absolute deadlines (ros2_control style).

Tick k starts at t0 + k * period (plus any phase shifts a camera lock asked for): the next
deadline is always `next += period`, never `now + period`, so the work of one tick never
pushes the later ones back. A tick that runs past the next deadline skips the periods it
overran (they are counted as deadline misses) instead of bursting through them to catch up.

Only the Clock reads and waits on time: how precisely a tick starts is the clock's business
(firmware_host.realtime.RealtimeClock sleeps, then spins). Everything here is integer ns.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from hal import Clock


@dataclass
class SchedulerStats:
    ticks: int = 0
    deadline_misses: int = 0  # periods skipped because a tick overran
    overruns: int = 0  # ticks that ended after the next deadline
    miss_streak: int = 0  # consecutive overrunning ticks, up to now
    longest_miss_streak: int = 0
    max_start_late_ns: int = 0


class Scheduler:
    """Absolute-deadline tick scheduler over a hal.Clock."""

    def __init__(
        self, clock: Clock, period_ns: int, idle: Callable[[], None] | None = None
    ) -> None:
        """idle: work lent the wait before each deadline (a simulated world's catch-up on
        the wall clock); only a clock whose sleep_until takes it (RealtimeClock)."""
        if period_ns <= 0:
            raise ValueError(f"period must be > 0 ns, got {period_ns}")
        self.clock = clock
        self._idle = idle
        self.period_ns = int(period_ns)
        self.stats = SchedulerStats()
        self.next_ns: int | None = None

    def start(self, t0_ns: int | None = None) -> None:
        """The first deadline: t0_ns, or now."""
        self.next_ns = self.clock.now_ns() if t0_ns is None else int(t0_ns)

    def wait_next(self) -> tuple[int, int]:
        """Wait for the next deadline; return (deadline_ns, start_late_ns). RT-safe."""
        assert self.next_ns is not None, "start() first"
        deadline = self.next_ns
        if self._idle is None:
            self.clock.sleep_until(deadline)
        else:
            self.clock.sleep_until(deadline, self._idle)
        late = self.clock.now_ns() - deadline
        if late > self.stats.max_start_late_ns:
            self.stats.max_start_late_ns = late
        return deadline, late

    def finish_tick(self, now_ns: int | None = None) -> int:
        """Advance to the next deadline after a tick ended at now_ns (default: now).

        Returns the periods skipped (0 unless the tick overran). RT-safe."""
        assert self.next_ns is not None, "start() first"
        st = self.stats
        st.ticks += 1
        self.next_ns += self.period_ns
        now = self.clock.now_ns() if now_ns is None else now_ns
        if now <= self.next_ns:  # ending exactly on the deadline is still on time
            st.miss_streak = 0
            return 0
        # Overran: skip every deadline already passed, next += k * period, k >= 1.
        skipped = (now - self.next_ns - 1) // self.period_ns + 1
        self.next_ns += skipped * self.period_ns
        st.deadline_misses += skipped
        st.overruns += 1
        st.miss_streak += 1
        st.longest_miss_streak = max(st.longest_miss_streak, st.miss_streak)
        return skipped

    def slack_ns(self, now_ns: int | None = None) -> int:
        """Time left before the next deadline (negative: it has passed). RT-safe."""
        assert self.next_ns is not None, "start() first"
        return self.next_ns - (self.clock.now_ns() if now_ns is None else now_ns)

    def shift(self, dt_ns: int) -> None:
        """Move the next deadline (and so every later one) by dt_ns: a phase correction,
        e.g. to stay locked to a camera whose clock drifts. RT-safe."""
        assert self.next_ns is not None, "start() first"
        self.next_ns += int(dt_ns)

    def run(self, tick: Callable[[int, int], bool], max_ticks: int) -> None:
        """Call tick(deadline_ns, late_ns) each period until it returns False or max_ticks."""
        if self.next_ns is None:
            self.start()
        for _ in range(max_ticks):
            deadline, late = self.wait_next()
            go_on = tick(deadline, late)
            self.finish_tick()
            if not go_on:
                break


class CameraPhaseLock:
    """Keeps each tick a fixed time after its frame's capture (sync = camera).

    At lock, the age of the frame at its tick, deadline - capture, is the target. Each tick
    with a new frame, the age error (wrapped into one period) is corrected by gain, at most
    max_step_ns per tick, so the ticks follow a camera whose clock drifts from the host's
    without a jump. A tick that found no new frame came too early: it moves one step later.
    Pure arithmetic on ns; the caller applies the result with Scheduler.shift().
    """

    def __init__(self, period_ns: int, target_age_ns: int, gain: float = 0.1, max_step_ns=20_000):
        if period_ns <= 0:
            raise ValueError(f"period must be > 0 ns, got {period_ns}")
        self.period_ns = int(period_ns)
        self.target_age_ns = int(target_age_ns)
        self.gain = float(gain)
        self.max_step_ns = int(max_step_ns)

    def correction_ns(self, deadline_ns: int, frame_t_ns: int | None) -> int:
        """The shift for the next deadline after the tick at deadline_ns. RT-safe."""
        if frame_t_ns is None:
            return self.max_step_ns
        p = self.period_ns
        err = deadline_ns - frame_t_ns - self.target_age_ns
        err = (err + p // 2) % p - p // 2  # a frame more or less behind is not a phase error
        step = -round(self.gain * err)
        return max(-self.max_step_ns, min(self.max_step_ns, step))
