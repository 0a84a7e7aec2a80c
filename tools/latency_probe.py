"""How long this machine takes a CPU away from a real-time thread (a cyclictest-style probe).

    python -m tools.latency_probe --duration 60 [--cpus 0,1] [--out DIR] \\
        [--period-ms 10 --tick-ms 2.3]

A deadline miss has two possible owners: the loop (a stage ran long) or the machine (the
loop's thread was not running when its deadline came). This probe measures the second with
no loop at all. On each CPU, in its own process and at SCHED_FIFO where the OS grants it, a
thread reads the clock back to back for spin_ms, then sleeps sleep_ms, over and over:

    gap          two clock reads further apart than threshold_us: the CPU was taken away
                 (an interrupt storm, a higher-priority thread, or the hypervisor stopping
                 the virtual CPU). cpu_ms is the thread's own CPU time across the gap: equal
                 to the gap when the guest kernel still counted the thread as running (its
                 vCPU was stopped from outside, on a kernel without steal-time accounting),
                 ~0 when the kernel ran something else, served an interrupt, or charged the
                 time to the hypervisor as steal (CONFIG_PARAVIRT_TIME_ACCOUNTING, as on
                 this project's 2-core test VM). At SCHED_FIFO every gap is the machine's.
    wake late    how long after the end of each sleep the thread ran again (cyclictest's
                 figure: OS and timer wake-up latency).
    machine-wide gaps on different CPUs that overlap in time: the whole machine paused.

The spin is duty-cycled (spin_ms of every spin_ms + sleep_ms) so that SCHED_FIFO's run-time
limit (950 ms a second by default) never throttles the probe itself.

With --period-ms and --tick-ms (the loop's period and tick p99), the summary counts the gaps
and late wake-ups longer than the loop's slack, period - tick: each such stall can cost a
loop deadline no matter what the loop does. tools.timing_audit runs this probe before its
loop (--probe-s).
Exit code 0, or 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np


def probe_cpu(
    cpu: int,
    duration_s: float,
    threshold_us: float = 200.0,
    spin_ms: float = 9.0,
    sleep_ms: float = 1.0,
    fifo_priority: int | None = 50,
    *,
    now_ns: Callable[[], int] = time.monotonic_ns,
    cpu_ns: Callable[[], int] = time.thread_time_ns,
    sleep_s: Callable[[float], None] = time.sleep,
    stop: Callable[[], bool] | None = None,
) -> dict[str, object]:
    """Run the probe on one CPU (pinned; -1: wherever the OS puts it), at SCHED_FIFO
    fifo_priority (None: as it is). Blocks duration_s, or until stop() returns True (asked
    once per spin + sleep cycle: a probe beside a run of unknown length). The clocks and the
    sleep are injectable, so that the gap arithmetic is testable without waiting.

    Returns {"cpu", "fifo", "affinity", "duration_s", "t0_ns", "t1_ns",
    "gaps": [[t_ns, gap_ns, cpu_ns], ...], "wake_late_ns": [...],
    "wakes": [[t_wake_ns, late_ns], ...]}; t_ns on CLOCK_MONOTONIC, comparable across
    processes; [t0_ns, t1_ns] is the time watched."""
    notes = {"cpu": cpu, "fifo": False, "affinity": False}
    if cpu >= 0:
        try:
            os.sched_setaffinity(0, {cpu})
            notes["affinity"] = True
        except (OSError, AttributeError, ValueError):
            pass
    if fifo_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo_priority))
            notes["fifo"] = True
        except (OSError, AttributeError):
            pass
    now, cpu_now = now_ns, cpu_ns  # short names for the inner loop
    thr = int(threshold_us * 1e3)
    spin_ns = int(spin_ms * 1e6)
    gaps: list[tuple[int, int, int]] = []
    wake_late: list[int] = []
    wakes: list[tuple[int, int]] = []
    t_end = now() + int(duration_s * 1e9)
    t = t0 = now()
    while t < t_end and not (stop is not None and stop()):
        spin_end = t + spin_ns
        # Thread CPU time is a system call: read it only at the spin's start and at a gap.
        # Between those the thread ran (no gap), so its CPU time there equals the wall time.
        prev = mark = t
        mark_cpu = cpu_now()
        while t < spin_end:
            t = now()
            if t - prev > thr:
                c = cpu_now()
                gaps.append((prev, t - prev, (c - mark_cpu) - (prev - mark)))
                mark, mark_cpu = now(), cpu_now()
                t = mark
            prev = t
        wake = now() + int(sleep_ms * 1e6)
        sleep_s(sleep_ms * 1e-3)
        t = now()
        wake_late.append(t - wake)
        wakes.append((wake, t - wake))
    notes["duration_s"] = duration_s
    notes["t0_ns"], notes["t1_ns"] = t0, t
    notes["gaps"] = [list(g) for g in gaps]
    notes["wake_late_ns"] = wake_late
    notes["wakes"] = [list(w) for w in wakes]
    return notes


def machine_wide(per_cpu: list[dict]) -> list[tuple[int, int]]:
    """Overlaps of gaps on different CPUs: [(t_start_ns, overlap_ns)], merged, in time order.

    An overlap means every CPU in it was stopped at the same time."""
    if len(per_cpu) < 2:
        return []
    spans = [[(g[0], g[0] + g[1]) for g in r["gaps"]] for r in per_cpu]
    common = spans[0]
    for other in spans[1:]:
        nxt = []
        for a0, a1 in common:
            for b0, b1 in other:
                lo, hi = max(a0, b0), min(a1, b1)
                if hi > lo:
                    nxt.append((lo, hi))
        common = sorted(nxt)
    return [(lo, hi - lo) for lo, hi in common]


def _pct_us(v_ns: np.ndarray) -> dict[str, float]:
    if v_ns.size == 0:
        return {"n": 0}
    p50, p99, p999 = np.percentile(v_ns, [50.0, 99.0, 99.9]) / 1e3
    return {
        "n": int(v_ns.size),
        "p50": round(float(p50), 1),
        "p99": round(float(p99), 1),
        "p99.9": round(float(p999), 1),
        "max": round(float(v_ns.max()) / 1e3, 1),
    }


def summarize(
    per_cpu: list[dict], period_ms: float | None = None, tick_ms: float | None = None
) -> dict[str, object]:
    """The probe's figures: per CPU and for the machine."""
    slack_ns = None
    if period_ms is not None and tick_ms is not None:
        slack_ns = max(0.0, (period_ms - tick_ms) * 1e6)
    cpus = []
    all_gaps = []
    for r in per_cpu:
        g = np.asarray(r["gaps"], dtype=np.int64).reshape(-1, 3)
        all_gaps.append(g)
        minutes = r["duration_s"] / 60.0
        gap_ns = g[:, 1]
        worst = g[np.argmax(gap_ns)] if len(g) else None
        c = {
            "cpu": r["cpu"],
            "sched_fifo": r["fifo"],
            "pinned": r["affinity"],
            "duration_s": r["duration_s"],
            "gaps": int(len(g)),
            "gaps_over_1ms": int(np.count_nonzero(gap_ns > 1_000_000)),
            "gaps_over_5ms": int(np.count_nonzero(gap_ns > 5_000_000)),
            "gaps_over_10ms": int(np.count_nonzero(gap_ns > 10_000_000)),
            "gaps_over_1ms_per_min": round(np.count_nonzero(gap_ns > 1_000_000) / minutes, 2),
            "longest_gap_ms": round(float(gap_ns.max()) / 1e6, 3) if len(g) else 0.0,
            "longest_gap_cpu_ms": round(float(worst[2]) / 1e6, 3) if worst is not None else 0.0,
            "time_lost_pct": round(100.0 * float(gap_ns.sum()) / (r["duration_s"] * 1e9), 4),
            "wake_late_us": _pct_us(np.asarray(r["wake_late_ns"], dtype=np.float64)),
        }
        if slack_ns is not None:
            late = np.asarray(r["wake_late_ns"], dtype=np.int64)
            c["stalls_over_loop_slack"] = int(
                np.count_nonzero(gap_ns > slack_ns) + np.count_nonzero(late > slack_ns)
            )
        cpus.append(c)
    both = machine_wide(per_cpu)
    g_all = np.concatenate(all_gaps) if all_gaps else np.zeros((0, 3), np.int64)
    out: dict[str, object] = {
        "cpus": cpus,
        "longest_gap_ms": round(float(g_all[:, 1].max()) / 1e6, 3) if len(g_all) else 0.0,
        "machine_wide_pauses": len(both),
        "machine_wide_longest_ms": round(max((d for _, d in both), default=0) / 1e6, 3),
    }
    wake_max = [c["wake_late_us"].get("max", 0.0) for c in cpus]
    out["longest_wake_late_ms"] = round(max(wake_max, default=0.0) / 1e3, 3)
    if slack_ns is not None:
        out["loop_slack_ms"] = round(slack_ns / 1e6, 3)
        out["stalls_over_loop_slack"] = sum(c["stalls_over_loop_slack"] for c in cpus)
    return out


def run_probe(
    duration_s: float, cpus: list[int] | None = None, threshold_us: float = 200.0
) -> list[dict]:
    """The probe on every CPU at once, one process each (spawned: no inherited threads)."""
    if cpus is None:
        cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [-1]
    ctx = mp.get_context("spawn")
    with ctx.Pool(len(cpus)) as pool:
        jobs = [pool.apply_async(probe_cpu, (c, duration_s, threshold_us)) for c in cpus]
        return [j.get(timeout=duration_s + 60.0) for j in jobs]


def summary_line(s: dict) -> str:
    parts = [
        f"cpu {c['cpu']}: {c['gaps_over_1ms']} stalls > 1 ms "
        f"({c['gaps_over_1ms_per_min']}/min), longest {c['longest_gap_ms']} ms "
        f"(thread CPU time across it {c['longest_gap_cpu_ms']} ms), "
        f"wake-up p99 {c['wake_late_us'].get('p99')} us"
        for c in s["cpus"]
    ]
    line = "; ".join(parts) + (
        f"; machine-wide pauses {s['machine_wide_pauses']} "
        f"(longest {s['machine_wide_longest_ms']} ms)"
    )
    if "stalls_over_loop_slack" in s:
        line += "; stalls (gaps or late wake-ups) longer than the loop's slack "
        line += f"{s['loop_slack_ms']} ms: {s['stalls_over_loop_slack']}"
    return line


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m tools.latency_probe", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--duration", type=float, default=60.0, help="s (default 60)")
    ap.add_argument("--cpus", help="comma-separated CPUs (default: every CPU this process may use)")
    ap.add_argument("--threshold-us", type=float, default=200.0, help="a gap is longer (200)")
    ap.add_argument("--period-ms", type=float, help="loop period, to count stalls over its slack")
    ap.add_argument("--tick-ms", type=float, help="loop tick compute p99, ms")
    ap.add_argument("--out", help="folder for probe.json (created)")
    args = ap.parse_args(argv)
    try:
        cpus = [int(c) for c in args.cpus.split(",")] if args.cpus else None
    except ValueError:
        print(f"latency_probe: --cpus must be integers, got {args.cpus!r}", file=sys.stderr)
        return 2
    if not 0.1 <= args.duration <= 86400 or args.threshold_us <= 0:
        print("latency_probe: need 0.1 <= --duration <= 86400 and --threshold-us > 0",
              file=sys.stderr)  # fmt: skip
        return 2
    if (args.period_ms is None) != (args.tick_ms is None):
        print("latency_probe: --period-ms and --tick-ms go together", file=sys.stderr)
        return 2
    n_cpu = os.cpu_count() or 1
    if cpus is not None and any(not 0 <= c < n_cpu for c in cpus):
        print(f"latency_probe: --cpus must be within 0..{n_cpu - 1}", file=sys.stderr)
        return 2
    per_cpu = run_probe(args.duration, cpus, args.threshold_us)
    s = summarize(per_cpu, args.period_ms, args.tick_ms)
    s["threshold_us"] = args.threshold_us
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "probe.json").write_text(json.dumps(s, indent=2) + "\n")
    print(f"latency probe, {args.duration} s: {summary_line(s)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
