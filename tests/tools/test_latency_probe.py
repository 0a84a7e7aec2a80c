"""tools.latency_probe: gap and wake-up arithmetic on a scripted fake machine (exact), the
cross-CPU overlap and the summary figures, and one short real run through the command line."""

from __future__ import annotations

import json

import pytest

from tools.latency_probe import machine_wide, main, probe_cpu, summarize

READ_NS = 1_000  # the fake clock advances this much per read


class FakeMachine:
    """A clock that advances READ_NS per read and, at scripted instants, jumps: a stall.
    A stall on CPU (a hypervisor pause) also advances the thread's CPU time; one off CPU
    (the OS ran something else) does not. Each sleep wakes scripted ns late."""

    def __init__(self, stalls, wake_late_ns):
        self.t = 0
        self.cpu = 0
        self.stalls = sorted(stalls)  # (at_ns, gap_ns, on_cpu)
        self.wake_late = list(wake_late_ns)
        self.sleeps = 0

    def now(self) -> int:
        self.t += READ_NS
        self.cpu += READ_NS
        while self.stalls and self.t >= self.stalls[0][0]:
            _, gap, on_cpu = self.stalls.pop(0)
            self.t += gap
            self.cpu += gap if on_cpu else 0
        return self.t

    def cpu_now(self) -> int:
        return self.cpu

    def sleep(self, s: float) -> None:
        late = self.wake_late[self.sleeps] if self.sleeps < len(self.wake_late) else 0
        self.sleeps += 1
        self.t += round(s * 1e9) + late


def run_fake(m: FakeMachine, duration_s=0.05):
    return probe_cpu(
        -1, duration_s, fifo_priority=None, now_ns=m.now, cpu_ns=m.cpu_now, sleep_s=m.sleep
    )


def test_a_stall_on_cpu_and_one_off_cpu_are_found_with_their_length_and_cpu_time():
    m = FakeMachine([(2_000_000, 5_000_000, True), (25_000_000, 700_000, False)], [])
    r = run_fake(m)
    assert [g[1:] for g in r["gaps"]] == [[5_000_000 + READ_NS, 5_000_000 + READ_NS],
                                          [700_000 + READ_NS, READ_NS]]  # fmt: skip
    # the gap starts at the last clock read before the stall
    assert 2_000_000 - READ_NS <= r["gaps"][0][0] < 2_000_000
    assert r["fifo"] is False and r["affinity"] is False


def test_reads_closer_than_the_threshold_are_not_gaps_and_every_sleep_is_timed():
    m = FakeMachine([(3_000_000, 150_000, True)], [40_000, 12_000_000, 60_000])
    r = run_fake(m)
    assert r["gaps"] == []  # 151 us < 200 us
    # one sleep per 9 ms spin + 1 ms sleep cycle; the wake-up latency as scripted (+1 read)
    assert r["wake_late_ns"][:3] == [40_000 + READ_NS, 12_000_000 + READ_NS, 60_000 + READ_NS]
    assert len(r["wake_late_ns"]) == m.sleeps


def test_each_wake_up_is_timed_and_stop_ends_the_probe_before_its_duration():
    m = FakeMachine([], [40_000, 70_000, 0, 0])
    r = probe_cpu(-1, 10.0, fifo_priority=None, now_ns=m.now, cpu_ns=m.cpu_now,
                  sleep_s=m.sleep, stop=lambda: m.sleeps >= 3)  # fmt: skip
    assert m.sleeps == 3  # asked once per cycle: three cycles, not the 10 s
    # each wake-up: when the sleep should have ended, and how late it did (+1 read)
    assert [w[1] for w in r["wakes"]] == [40_000 + READ_NS, 70_000 + READ_NS, READ_NS]
    assert [w[1] for w in r["wakes"]] == r["wake_late_ns"]
    assert r["t0_ns"] < r["wakes"][0][0] < r["wakes"][1][0] < r["wakes"][2][0] < r["t1_ns"]
    # one 9 ms spin and a 1 ms sleep per cycle: the wake-ups are ~10 ms apart
    assert 10_000_000 <= r["wakes"][1][0] - r["wakes"][0][0] <= 10_200_000


def per_cpu(cpu, gaps, wake=(50_000,), duration_s=60.0):
    return {"cpu": cpu, "fifo": True, "affinity": True, "duration_s": duration_s,
            "gaps": [list(g) for g in gaps], "wake_late_ns": list(wake)}  # fmt: skip


def test_overlapping_gaps_on_both_cpus_are_machine_wide_pauses():
    a = per_cpu(0, [(100, 1_000, 1_000), (10_000, 500, 500), (50_000, 2_000, 0)])
    b = per_cpu(1, [(600, 2_000, 2_000), (10_400, 50, 50)])
    assert machine_wide([a, b]) == [(600, 500), (10_400, 50)]
    assert machine_wide([a]) == []


def test_summary_counts_stalls_by_length_and_those_longer_than_the_loop_slack():
    ms = 1_000_000
    a = per_cpu(0, [(0, 12 * ms, 12 * ms), (100 * ms, 6 * ms, 0), (200 * ms, int(0.5 * ms), 0)],
                wake=[40_000] * 98 + [9 * ms, 30_000])  # fmt: skip
    b = per_cpu(1, [(1 * ms, 2 * ms, 2 * ms)])
    s = summarize([a, b], period_ms=10.0, tick_ms=2.0)  # slack 8 ms
    c0, c1 = s["cpus"]
    assert (c0["gaps"], c0["gaps_over_1ms"], c0["gaps_over_5ms"], c0["gaps_over_10ms"]) == (
        3, 2, 2, 1)  # fmt: skip
    assert c0["gaps_over_1ms_per_min"] == 2.0  # 60 s of probing
    assert (c0["longest_gap_ms"], c0["longest_gap_cpu_ms"]) == (12.0, 12.0)
    assert c0["wake_late_us"]["max"] == 9000.0 and c0["wake_late_us"]["p50"] == 40.0
    # over the 8 ms slack: the 12 ms gap and the 9 ms late wake-up on cpu 0, nothing on cpu 1
    assert (c0["stalls_over_loop_slack"], c1["stalls_over_loop_slack"]) == (2, 0)
    assert s["stalls_over_loop_slack"] == 2 and s["loop_slack_ms"] == 8.0
    assert s["longest_gap_ms"] == 12.0 and s["longest_wake_late_ms"] == 9.0
    assert (s["machine_wide_pauses"], s["machine_wide_longest_ms"]) == (1, 2.0)
    assert "stalls_over_loop_slack" not in summarize([a, b])


@pytest.mark.parametrize(
    "argv",
    [["--cpus", "a"], ["--cpus", "99"], ["--duration", "0"], ["--period-ms", "10"]],
)
def test_bad_arguments_exit_2(argv, capsys):
    assert main(argv) == 2
    assert "latency_probe:" in capsys.readouterr().err


def test_a_short_real_probe_writes_its_figures(tmp_path, capsys):
    """Real clock, 0.3 s on CPU 0: the tool works on this machine (figures not asserted:
    they are the machine's)."""
    assert main(["--duration", "0.3", "--cpus", "0", "--out", str(tmp_path),
                 "--period-ms", "10", "--tick-ms", "2"]) == 0  # fmt: skip
    s = json.loads((tmp_path / "probe.json").read_text())
    (c,) = s["cpus"]
    assert c["cpu"] == 0 and c["pinned"] is True
    assert 5 <= c["wake_late_us"]["n"] <= 31  # one sleep per cycle of >= 10 ms
    assert c["gaps"] >= c["gaps_over_1ms"] >= c["gaps_over_10ms"]
    assert "latency probe, 0.3 s: cpu 0:" in capsys.readouterr().out
