"""What the OS and the machine did to a real-clock run, tick by tick, so that a timing test
judges the loop on the ticks where it had the CPU, and says how many it set aside and why.

- MachineWatch runs tools.latency_probe beside the run, one process per CPU the loop is not
  pinned to (so the probe never competes with the loop thread), duty-cycled low (1 ms spin
  every 5 ms) so that it is not itself the load. At SCHED_FIFO it sees a stall of the
  machine as a gap in its own clock reads or a wake-up late by more than the threshold
  (nothing of an ordinary priority can take its CPU); without SCHED_FIFO, as a gap with its
  CPU time running on (the vCPU stopped from outside, on a kernel without steal-time
  accounting).
- The loop logs its own thread's run-queue wait per tick (timing.csv runq_wait_us, from the
  kernel's schedstat): a loop thread that was runnable but not running (another real-time
  thread of the same priority held its CPU, as another bench or test run on this shared
  machine does) waited on the OS, not on itself.
- disturbed_ticks() marks the ticks that the OS took the CPU from (a context switch in the
  tick, wall time beyond the thread's CPU time, a run-queue wait before or in it) and those that
  overlap a stall the probe saw or fall outside the probe's watch.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from dataclasses import dataclass, field

import numpy as np

from tools.latency_probe import probe_cpu

SPIN_MS = 1.0
SLEEP_MS = 4.0
STALL_US = 200.0  # a gap or a late wake-up longer than this is a stall
OFF_CPU_US = 50.0  # tick wall time beyond its CPU time: the thread was not running
RUNQ_US = 100.0  # run-queue wait of the loop thread before or in a tick: the OS held it back


def _probe_until(cpu: int, stop, ready, results, fifo_priority: int | None) -> None:
    """The child process: the probe on one CPU until stop is set."""
    parent = os.getppid()
    ready.put(cpu)
    r = probe_cpu(cpu, 3600.0, STALL_US, SPIN_MS, SLEEP_MS, fifo_priority,
                  stop=lambda: stop.is_set() or os.getppid() != parent)  # fmt: skip
    results.put(r)


class MachineWatch:
    """tools.latency_probe on `cpus` from __enter__ to __exit__ (spawned processes).

    fifo_priority: below the loop's (the probe must never delay it) and above the simulated
    camera's render process (else a render running when the probe should wake makes a late
    wake-up that is no stall of the machine).

    After exit, `.stalls` is an (n, 2) int64 array of [t_start_ns, t_end_ns] on
    CLOCK_MONOTONIC and `.watched` the common interval every probe covered (None: no probe)."""

    def __init__(self, cpus: list[int], fifo_priority: int | None = 45) -> None:
        self.cpus = list(cpus)
        self.fifo_priority = fifo_priority
        self.per_cpu: list[dict] = []
        self.stalls = np.zeros((0, 2), np.int64)
        self.watched: tuple[int, int] | None = None

    def __enter__(self) -> MachineWatch:
        if not self.cpus:  # one CPU: nowhere to probe without competing with the loop
            return self
        ctx = mp.get_context("spawn")
        self._stop = ctx.Event()
        self._results = ctx.Queue()
        ready = ctx.Queue()
        self._procs = [
            ctx.Process(
                target=_probe_until,
                args=(c, self._stop, ready, self._results, self.fifo_priority),
                daemon=True,
            )
            for c in self.cpus
        ]
        for p in self._procs:
            p.start()
        for _ in self._procs:  # each probe is about to watch (a spawn takes a while)
            ready.get(timeout=60.0)
        return self

    def __exit__(self, *exc) -> None:
        if not self.cpus:
            return
        self._stop.set()
        try:
            got = [self._results.get(timeout=60.0) for _ in self._procs]
        finally:
            for p in self._procs:
                p.join(timeout=10.0)
                if p.is_alive():
                    p.kill()
        self.per_cpu = [r for r in got if "gaps" in r]
        self.stalls = stall_spans(self.per_cpu)
        if self.per_cpu:
            self.watched = (
                max(r["t0_ns"] for r in self.per_cpu),
                min(r["t1_ns"] for r in self.per_cpu),
            )

    @property
    def fifo(self) -> bool:
        return bool(self.per_cpu) and all(r["fifo"] for r in self.per_cpu)


def stall_spans(per_cpu: list[dict]) -> np.ndarray:
    """The machine's stalls in the probes' results (tools.latency_probe.probe_cpu): an (n, 2)
    int64 array of [t_start_ns, t_end_ns], in time order."""
    spans = []
    for r in per_cpu:
        for t_ns, gap_ns, cpu_ns in r["gaps"]:
            # At SCHED_FIFO nothing of an ordinary priority can take the probe's CPU: every
            # gap is the machine's (an interrupt, a kernel thread above it, the hypervisor).
            # Its CPU time across the gap cannot tell which: a kernel with steal-time
            # accounting (this one: CONFIG_PARAVIRT_TIME_ACCOUNTING) charges a stopped vCPU
            # to no thread. At SCHED_OTHER only a gap with the CPU time running on is surely
            # not another process of this machine.
            if r["fifo"] or cpu_ns >= 0.5 * gap_ns:
                spans.append((t_ns, t_ns + gap_ns))
        if r["fifo"]:  # at SCHED_FIFO a late wake-up is the machine's, not a queue's
            for t_wake, late in r["wakes"]:
                if late > STALL_US * 1e3:
                    spans.append((t_wake, t_wake + late))
    return np.asarray(sorted(spans), np.int64).reshape(-1, 2)


def loop_and_probe_cpus() -> tuple[int, list[int]]:
    """The CPU to pin the loop to (the last one this process may use) and the others."""
    cpus = sorted(os.sched_getaffinity(0))
    return cpus[-1], cpus[:-1]


def monotonic_offset_ns(clock) -> int:
    """CLOCK_MONOTONIC minus loop time (a RealtimeClock counts perf_counter_ns, which is
    CLOCK_MONOTONIC on Linux, from its construction)."""
    assert (
        time.get_clock_info("perf_counter").implementation
        == time.get_clock_info("monotonic").implementation
    )
    return time.monotonic_ns() - clock.now_ns()


@dataclass
class Disturbed:
    """Per tick: set aside (True) and the counts of each reason (a tick may have several)."""

    mask: np.ndarray
    reasons: dict[str, int] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.mask.sum())

    def note(self) -> str:
        why = ", ".join(f"{k}: {v}" for k, v in self.reasons.items())
        return f"{self.mask.size - self.n} ticks judged, {self.n} set aside ({why})"


def disturbed_ticks(timing, watch: MachineWatch, offset_ns: int, lead_ns: int, period_ns: int):
    """Which ticks of a run's timing table the OS or the machine took the CPU from.

    A tick's window is [deadline - lead_ns, end of the tick]: lead_ns covers the wake-up
    before it (the clock's spin); the end is where the scheduler judged it (next deadline -
    slack), which is also after the tick's own log row is filled."""
    t_ns = timing.col("t_ns")
    tick_us, cpu_us = timing.col("tick_us"), timing.col("tick_cpu_us")
    late_us = np.nan_to_num(timing.col("start_late_us"))
    slack_us = timing.col("slack_us")
    switched = timing.col("ctx_switches") > 0
    off_cpu = tick_us - cpu_us > OFF_CPU_US
    lo = t_ns + offset_ns - lead_ns
    end_ns = np.fmax((late_us + tick_us) * 1e3, period_ns - slack_us * 1e3)
    hi = t_ns + offset_ns + end_ns
    stalled = np.zeros(len(t_ns), bool)
    unwatched = np.zeros(len(t_ns), bool)
    if watch.cpus:
        w0, w1 = watch.watched
        unwatched = (lo < w0) | (hi > w1)
        s = watch.stalls
        if len(s):
            # a stall overlaps [lo, hi] if it starts before hi and ends after lo
            idx = np.searchsorted(s[:, 0], hi, side="right") - 1  # the last starting <= hi
            ends = np.maximum.accumulate(s[:, 1])
            stalled = (idx >= 0) & (ends[np.maximum(idx, 0)] > lo)
    # NaN (a kernel without schedstat) compares False: not seen, as no sample was before
    waited = timing.col("runq_wait_us") > RUNQ_US
    mask = switched | off_cpu | waited | stalled | unwatched
    reasons = {
        "context switch in the tick": int(switched.sum()),
        "thread off CPU": int(off_cpu.sum()),
        "waited on the run queue": int(waited.sum()),
        "machine stall seen by the probe": int(stalled.sum()),
        "outside the probe's watch": int(unwatched.sum()),
    }
    if not watch.cpus:
        reasons["no CPU left for the probe: machine stalls not looked for"] = 0
    return Disturbed(mask, reasons)
