"""Deadline arithmetic, overrun skipping, the camera phase lock and the hybrid sleep, all on
fake clocks: exact and deterministic."""

import pytest

from firmware_host.realtime import RealtimeClock
from firmware_host.scheduler import CameraPhaseLock, Scheduler
from tests.firmware_host.fakes import FakeClock

PERIOD = 10_000_000  # 100 Hz
US = 1_000


def test_ticks_start_on_absolute_deadlines():
    clock = FakeClock(5)
    s = Scheduler(clock, PERIOD)
    s.start()
    starts = []
    for _ in range(4):
        d, late = s.wait_next()
        starts.append(d)
        assert late == 0
        clock.work(3_000_000)  # 3 ms of work never accumulates into the next start
        assert s.finish_tick() == 0
    assert starts == [5, 5 + PERIOD, 5 + 2 * PERIOD, 5 + 3 * PERIOD]
    assert clock.sleeps == starts  # it waits for the deadline itself, not now + period
    assert s.stats.deadline_misses == 0


def test_a_late_start_does_not_shift_later_deadlines():
    clock = FakeClock(0)
    s = Scheduler(clock, PERIOD)
    s.start()
    s.wait_next()
    s.finish_tick()
    clock.work(PERIOD + 700_000)  # the OS woke us 0.7 ms late
    d, late = s.wait_next()
    assert (d, late) == (PERIOD, 700_000)
    clock.work(1_000_000)
    s.finish_tick()
    assert s.wait_next() == (2 * PERIOD, 0)
    assert s.stats.max_start_late_ns == 700_000


def test_overrun_skips_missed_periods_instead_of_bursting():
    clock = FakeClock(0)
    s = Scheduler(clock, PERIOD)
    s.start()
    s.wait_next()
    clock.work(25_000_000)  # 2.5 periods: the deadlines at 10 and 20 ms are gone
    assert s.finish_tick() == 2
    d, late = s.wait_next()
    assert d == 30_000_000 and late == 0
    assert s.stats.deadline_misses == 2 and s.stats.overruns == 1
    assert s.stats.miss_streak == 1
    clock.work(1_000_000)
    s.finish_tick()
    assert s.stats.miss_streak == 0 and s.stats.longest_miss_streak == 1


@pytest.mark.parametrize(
    ("work_ns", "skipped", "next_ns"),
    [
        (PERIOD, 0, PERIOD),  # ending exactly on the next deadline is on time
        (PERIOD + 1, 1, 2 * PERIOD),
        (2 * PERIOD, 1, 2 * PERIOD),  # exactly on the deadline after: start it at once
        (2 * PERIOD + 1, 2, 3 * PERIOD),
        (7 * PERIOD + 3, 7, 8 * PERIOD),
    ],
)
def test_skip_arithmetic_at_the_boundaries(work_ns, skipped, next_ns):
    clock = FakeClock(0)
    s = Scheduler(clock, PERIOD)
    s.start()
    s.wait_next()
    clock.work(work_ns)
    assert s.finish_tick() == skipped
    assert s.next_ns == next_ns
    assert s.stats.deadline_misses == skipped


def test_consecutive_overruns_make_a_streak_and_one_good_tick_ends_it():
    clock = FakeClock(0)
    s = Scheduler(clock, PERIOD)
    s.start()
    for k in range(4):
        s.wait_next()
        clock.work(PERIOD + 1_000_000)
        s.finish_tick()
        assert s.stats.miss_streak == k + 1
    s.wait_next()
    clock.work(1)
    s.finish_tick()
    assert (s.stats.miss_streak, s.stats.longest_miss_streak, s.stats.deadline_misses) == (0, 4, 4)


def test_slack_and_shift_move_the_next_deadline_only():
    clock = FakeClock(0)
    s = Scheduler(clock, PERIOD)
    s.start()
    s.wait_next()
    clock.work(2_500_000)
    s.finish_tick()
    assert s.slack_ns() == PERIOD - 2_500_000
    s.shift(-20_000)
    assert s.wait_next() == (PERIOD - 20_000, 0)
    s.finish_tick()
    assert s.next_ns == 2 * PERIOD - 20_000  # the shift holds for every later tick


def test_run_stops_when_the_tick_returns_false():
    clock = FakeClock(0)
    s = Scheduler(clock, PERIOD)
    seen = []
    s.run(lambda d, late: (seen.append(d), len(seen) < 3)[1], max_ticks=10)
    assert seen == [0, PERIOD, 2 * PERIOD]


def test_phase_lock_pulls_a_drifting_camera_back_by_a_bounded_step():
    lock = CameraPhaseLock(PERIOD, target_age_ns=200 * US, gain=0.1, max_step_ns=20 * US)
    assert lock.correction_ns(1_000_200_000, 990_000_000) == 0  # on target
    # ticks 100 us later than intended: move 10 us earlier
    assert lock.correction_ns(1_000_300_000, 990_000_000) == -10 * US
    # 1 ms early: the step is bounded
    assert lock.correction_ns(999_200_000, 990_000_000) == 20 * US
    # a frame one period older is the same phase, not a 10 ms error
    assert lock.correction_ns(1_000_200_000, 980_000_000) == 0
    # no new frame: the tick came before the frame, move later
    assert lock.correction_ns(1_000_200_000, None) == 20 * US


def test_a_camera_running_slow_stays_locked():
    # camera period 10.001 ms (100 ppm slow) against a 10 ms loop: without the lock the
    # ticks would slide 3 ms against the frames over these 3000 ticks
    cam_period = PERIOD + 1_000
    lock = CameraPhaseLock(PERIOD, target_age_ns=cam_period + 200 * US)
    next_ns, ages = cam_period + 200 * US, []
    for _ in range(3000):
        # the newest frame whose capture + one frame of latency has passed
        cap = (next_ns - cam_period) // cam_period * cam_period
        ages.append(next_ns - cap)
        next_ns += PERIOD + lock.correction_ns(next_ns, cap)
    tail = ages[-500:]
    assert max(tail) - min(tail) < 60 * US
    assert all(cam_period <= a <= cam_period + 400 * US for a in tail)


class FakeTime:
    """perf_counter_ns stand-in: each read moves 1 us (a spin costs time); sleep overshoots."""

    def __init__(self, overshoots_ns):
        self.t = 0
        self.overshoots = list(overshoots_ns)
        self.slept_to = []

    def time_ns(self):
        self.t += US
        return self.t

    def sleep_s(self, s):
        self.t += round(s * 1e9) + (self.overshoots.pop(0) if self.overshoots else 0)
        self.slept_to.append(self.t)


def test_hybrid_sleep_wakes_exactly_on_the_deadline_and_learns_the_os_overshoot():
    ft = FakeTime([400 * US] + [40 * US] * 2000)
    clk = RealtimeClock(50 * US, 2000 * US, time_ns=ft.time_ns, sleep_s=ft.sleep_s)
    assert clk.margin_ns == 500 * US  # starts cautious
    t = 0
    for k in range(2000):
        t += PERIOD
        clk.sleep_until(t)
        assert 0 <= clk.now_ns() - t <= 2 * US  # spun to it (each fake read costs 1 us)
        if k == 0:  # 1.5 x the 400 us overshoot (+1 us: reading the clock costs 1 us here)
            assert clk.margin_ns == pytest.approx(1.5 * 401 * US)
    assert clk.late_wakes == 0 and clk.sleeps == 2000
    # decayed to 1.5 x the steady 40 us overshoot
    assert clk.margin_ns == pytest.approx(1.5 * 41 * US, abs=1 * US)
    assert clk.max_overshoot_ns == 401 * US


def test_an_os_wake_past_the_deadline_is_counted_and_widens_the_margin():
    ft = FakeTime([3000 * US])
    clk = RealtimeClock(50 * US, 2000 * US, time_ns=ft.time_ns, sleep_s=ft.sleep_s)
    clk.sleep_until(PERIOD)
    assert clk.late_wakes == 1
    assert clk.margin_ns == 2000 * US  # bounded by spin_max
    before = ft.t
    clk.sleep_until(0)  # a past deadline returns at once
    assert ft.t - before <= 2 * US and clk.sleeps == 1


def test_idle_work_runs_once_in_each_wait_before_the_spin_and_its_lead_is_learned():
    ft = FakeTime([40 * US] * 200)
    clk = RealtimeClock(50 * US, 2000 * US, time_ns=ft.time_ns, sleep_s=ft.sleep_s)
    ran_at = []

    def idle():  # 300 us of work (a simulated world's catch-up)
        ran_at.append(ft.t)
        ft.t += 300 * US

    t = 0
    for _ in range(200):
        t += PERIOD
        clk.sleep_until(t, idle)
        assert 0 <= clk.now_ns() - t <= 2 * US  # the deadline is still met exactly
    assert len(ran_at) == 200 and clk.idle_skipped == 0
    # the OS wakes it earlier by 1.5 x the idle work's peak (+ the clock reads around it)
    assert clk.idle_lead_ns == pytest.approx(1.5 * 301 * US, abs=2 * US)
    assert clk.stats()["idle_total_ms"] == pytest.approx(200 * 0.301, abs=0.2)
    # it ran in the wait, after the OS sleep: inside [deadline - lead - margin, deadline)
    d = 200 * PERIOD
    assert d - clk.idle_lead_ns - clk.margin_ns - 5 * US <= ran_at[-1] < d


def test_idle_work_is_skipped_when_a_late_wake_leaves_no_time_for_it():
    ft = FakeTime([0] * 3 + [3000 * US])  # the fourth OS sleep wakes 3 ms late
    clk = RealtimeClock(50 * US, 2000 * US, time_ns=ft.time_ns, sleep_s=ft.sleep_s)
    calls = []

    def idle():
        calls.append(ft.t)
        ft.t += 300 * US

    for k in range(1, 5):
        clk.sleep_until(k * PERIOD, idle)
    assert len(calls) == 3 and clk.idle_skipped == 1  # no idle past the deadline
    assert clk.late_wakes == 1


def test_the_scheduler_lends_its_waits_to_idle_work_only_when_given_it():
    ft = FakeTime([])
    clk = RealtimeClock(50 * US, 2000 * US, time_ns=ft.time_ns, sleep_s=ft.sleep_s)
    calls = []
    s = Scheduler(clk, PERIOD, idle=lambda: calls.append(ft.t))
    s.start(PERIOD)
    for _ in range(3):
        s.wait_next()
        s.finish_tick()
    assert len(calls) == 3
    s = Scheduler(FakeClock(0), PERIOD)  # a clock without idle work: sleep_until(t) as ever
    s.start()
    s.wait_next()


def test_one_stall_inside_idle_work_does_not_shut_it_out_of_later_waits():
    ft = FakeTime([40 * US] * 300)
    clk = RealtimeClock(50 * US, 2000 * US, time_ns=ft.time_ns, sleep_s=ft.sleep_s)
    took = [300 * US] * 300
    took[5] = 50_000 * US  # the machine stalled 50 ms inside one idle

    def idle():
        ft.t += took.pop(0)

    t = 0
    for _ in range(300):
        t = max(t + PERIOD, ft.t + PERIOD)  # the next deadline after the stall
        clk.sleep_until(t, idle)
    assert clk.idle_skipped == 0  # every later wait still had room for it
    assert clk.idle_lead_ns <= clk.idle_max_ns


def test_idle_work_longer_than_a_short_spin_still_ends_before_the_deadline():
    # timing.spin_max_us = 100 (a console run whose wake-up is not under test) and 1 ms of
    # idle work (the tracker's rehearsal): the OS wakes it early enough for the work, not
    # just for the spin, so every deadline is met exactly and no wait goes without it
    ft = FakeTime([40 * US] * 100)
    clk = RealtimeClock(50 * US, 100 * US, time_ns=ft.time_ns, sleep_s=ft.sleep_s)

    def idle():
        ft.t += 1000 * US

    t = 0
    for k in range(100):
        t += PERIOD
        clk.sleep_until(t, idle)
        if k >= 1:  # the first wait learns the work's length (it is skipped or late once)
            assert 0 <= clk.now_ns() - t <= 2 * US
    assert clk.idle_lead_ns == pytest.approx(1.5 * 1001 * US, abs=2 * US)
    assert clk.margin_ns <= 100 * US  # the spin stays as short as asked
