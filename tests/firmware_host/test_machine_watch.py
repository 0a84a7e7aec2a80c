"""What the real-clock tests set aside (tests.firmware_host.machine_watch), on made-up probe
results and timing rows: which gaps are the machine's, and which ticks the OS or the machine
took the CPU from."""

import numpy as np

from tests.firmware_host.machine_watch import MachineWatch, disturbed_ticks, stall_spans

MS = 1_000_000
PERIOD = 10 * MS


def _probe(fifo: bool, gaps=(), wakes=()) -> dict:
    return {"fifo": fifo, "gaps": [list(g) for g in gaps], "wakes": [list(w) for w in wakes],
            "t0_ns": 0, "t1_ns": 10_000 * MS}  # fmt: skip


def test_at_sched_fifo_every_gap_and_late_wake_is_the_machines():
    r = _probe(True, gaps=[(5 * MS, 2 * MS, 0), (1 * MS, 300_000, 300_000)],
               wakes=[(8 * MS, 150_000), (9 * MS, 400_000)])  # fmt: skip
    # a gap with no CPU time across it counts too: steal time is charged to no thread
    assert stall_spans([r]).tolist() == [
        [1 * MS, 1 * MS + 300_000], [5 * MS, 7 * MS], [9 * MS, 9 * MS + 400_000]]  # fmt: skip


def test_without_sched_fifo_only_a_gap_with_its_cpu_time_running_on_is_a_stall():
    r = _probe(
        False, gaps=[(5 * MS, 2 * MS, 0), (20 * MS, 2 * MS, 2 * MS)], wakes=[(9 * MS, 900_000)]
    )  # another process may have had the CPU: not one
    assert stall_spans([r]).tolist() == [[20 * MS, 22 * MS]]
    assert stall_spans([]).shape == (0, 2)


class _Timing:
    def __init__(self, **cols: np.ndarray) -> None:
        self.cols = cols

    def col(self, name: str) -> np.ndarray:
        return self.cols[name]


def _timing(n: int, **over: dict[int, float]) -> _Timing:
    cols = {
        "t_ns": np.arange(n) * float(PERIOD) + 100 * MS,
        "tick_us": np.full(n, 1000.0),
        "tick_cpu_us": np.full(n, 1000.0),
        "start_late_us": np.full(n, 10.0),
        "slack_us": np.full(n, 9000.0),
        "ctx_switches": np.zeros(n),
        "runq_wait_us": np.zeros(n),
    }
    for name, rows in over.items():
        for i, v in rows.items():
            cols[name][i] = v
    return _Timing(**cols)


def test_each_reason_sets_aside_its_own_ticks_and_is_counted():
    watch = MachineWatch([0])  # not entered: its results are set by hand
    watch.watched = (0, 10_000 * MS)
    # a machine stall inside tick 4's window [deadline - lead, end]
    watch.stalls = np.array([[140 * MS + 500_000, 140 * MS + 900_000]], np.int64)
    tm = _timing(8, ctx_switches={1: 1.0}, tick_us={2: 1200.0},
                 runq_wait_us={3: 250.0, 5: 90.0, 6: np.nan})  # fmt: skip
    d = disturbed_ticks(tm, watch, offset_ns=0, lead_ns=2 * MS, period_ns=PERIOD)
    assert np.flatnonzero(d.mask).tolist() == [1, 2, 3, 4]
    assert d.reasons == {
        "context switch in the tick": 1,
        "thread off CPU": 1,  # 200 us of wall time beyond its CPU time
        "waited on the run queue": 1,  # 250 us; 90 us is under the 100 us it takes
        "machine stall seen by the probe": 1,
        "outside the probe's watch": 0,
    }
    # a wait the kernel did not report (NaN) is unknown, and sets nothing aside by itself
    assert not d.mask[6]
    assert d.note().startswith("4 ticks judged, 4 set aside")
