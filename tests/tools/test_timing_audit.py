"""The timing audit: its figures from a timing table (exact), the lap-after-lap workload, and
one short real run at 168 Hz through the command line."""

from __future__ import annotations

import json
import os
import tomllib

import numpy as np
import pytest

from firmware_host.bench_config import BenchConfig
from firmware_host.loop import LoopResult
from firmware_host.runlog import TickTable
from firmware_host.safety import State
from firmware_host.ticklog import TICK_COLUMNS, TIMING_COLUMNS
from tools.timing_audit import TARGETS, Laps, analyse, main, miss_causes

CONFIG = "configs/sim.toml"


def result_with(late_us, tick_us, misses=0, state=State.STOPPED) -> LoopResult:
    n = len(late_us)
    tm = TickTable(TIMING_COLUMNS, n)
    for k in range(n):
        row = tm.new_row()
        row[tm.index["tick"]] = k
        row[tm.index["start_late_us"]] = late_us[k]
        for s in ("camera", "track", "estimate", "control", "actuate"):
            row[tm.index[f"{s}_us"]] = tick_us[k] / 5.0
        row[tm.index["tick_us"]] = tick_us[k]
        row[tm.index["latency_us"]] = 12_000.0
    return LoopResult(
        completed=False,
        state=state,
        reason=None if state is State.STOPPED else "fault",
        ticks=TickTable(TICK_COLUMNS, 1),
        timing=tm,
        deadline_misses=misses,
        period_ns=10_000_000,
        periods=n + misses,
    )


def test_figures_and_verdict_from_a_known_timing_table():
    late = np.arange(1000, dtype=float)  # 0 ... 999 us
    tick = np.full(1000, 2000.0)
    a = analyse(result_with(late, tick), BenchConfig(), TARGETS)
    j = a["jitter_ms"]
    assert (j["p50"], j["p99"], j["max"]) == (0.4995, 0.989, 0.999)
    assert a["stage_ms"]["tick"]["p99"] == 2.0 and a["stage_ms"]["tick"]["budget_ms"] == 4.0
    assert a["latency_ms"]["p50"] == 12.0
    # jitter p99 0.98901 ms (shown to 0.1 us) is over the 0.5 ms target: that alone fails it
    assert a["verdict"] == {
        "deadline_misses": True,
        "jitter_p99": False,
        "tick_p99": True,
        "ran_to_the_end": True,
    }
    assert not a["pass"]


def test_one_miss_or_a_safe_end_fails_the_audit():
    quiet = np.full(500, 3.0)
    tick = np.full(500, 1500.0)
    assert analyse(result_with(quiet, tick), BenchConfig(), TARGETS)["pass"]
    one = analyse(result_with(quiet, tick, misses=1), BenchConfig(), TARGETS)
    assert not one["pass"] and one["miss_rate_pct"] == pytest.approx(100 / 501, abs=1e-4)
    safe = analyse(result_with(quiet, tick, state=State.SAFE), BenchConfig(), TARGETS)
    assert not safe["pass"] and not safe["verdict"]["ran_to_the_end"]


def test_each_missed_deadline_is_put_down_to_a_late_start_off_cpu_or_a_long_tick():
    n = 10
    r = result_with(np.full(n, 3.0), np.full(n, 1500.0), misses=6)
    tm = r.timing
    col = tm.index
    tm.data[:, col["tick_cpu_us"]] = 1500.0
    tm.data[:, col["page_faults"]] = 0.0
    tm.data[:, col["ctx_switches"]] = 0.0
    tm.data[:, col["skipped"]] = 0.0
    tm.data[:, col["t_ns"]] = np.arange(n) * 10_000_000.0
    tm.data[:, col["runq_wait_us"]] = np.nan  # a kernel that does not say ...
    tm.data[2, col["runq_wait_us"]] = 11_500.0  # ... but for the tick the OS held back

    def overrun(i, late_us, stages_us, cpu_us, skipped, faults=0.0):
        row = tm.data[i]
        row[col["start_late_us"]] = late_us
        for s, v in zip(("camera", "track", "estimate", "control", "actuate"), stages_us,
                        strict=True):  # fmt: skip
            row[col[f"{s}_us"]] = v
        row[col["tick_us"]] = sum(stages_us)
        row[col["tick_cpu_us"]] = cpu_us
        row[col["skipped"]] = skipped
        row[col["page_faults"]] = faults

    overrun(2, 12_000.0, (300, 600, 200, 50, 50), 1200.0, 1)  # woke 12 ms late
    overrun(5, 2.0, (300, 14_000, 200, 50, 50), 900.0, 2)  # 14.6 ms tick, 0.9 ms of CPU
    overrun(7, 1.0, (23_000, 15_000, 200, 50, 50), 38_300.0, 3, faults=4)
    m = miss_causes(r, BenchConfig().timing)
    assert m["by_cause"] == {"late start": 1, "off CPU": 2, "long tick": 3}
    assert [(t["tick"], t["t_s"], t["skipped"]) for t in m["ticks"]] == [
        (2, 0.02, 1), (5, 0.05, 2), (7, 0.07, 3)]  # fmt: skip
    last = m["ticks"][2]
    # camera (1 ms budget) and track (2 ms budget) ran over; the others did not
    assert last["stages_over_budget_ms"] == {"camera": 23.0, "track": 15.0}
    assert (last["tick_ms"], last["tick_cpu_ms"], last["page_faults"]) == (38.3, 38.3, 4)
    # the OS's share of the late start, where the kernel says it; unknown is None, not 0
    assert [t["runq_wait_ms"] for t in m["ticks"]] == [11.5, None, None]
    assert miss_causes(r, BenchConfig().timing, listed=1)["ticks"][0]["tick"] == 2
    assert analyse(r, BenchConfig(), TARGETS)["misses_by_cause"] == m


class _Follower:
    def __init__(self, steps_per_lap: int) -> None:
        self.n = steps_per_lap
        self.k = 0
        self.resets = 0

    def reset(self) -> None:
        self.k = 0
        self.resets += 1

    def step(self, pose, dt_s):
        self.k += 1

        class Out:
            done = self.k > self.n

        return Out()


def test_laps_restart_the_path_at_its_end_so_the_loop_never_stops():
    f = _Follower(steps_per_lap=3)
    laps = Laps(f)
    outs = [laps.step(None, 0.01) for _ in range(10)]
    assert not any(o.done for o in outs)
    assert laps.laps == f.resets == 3


def test_bad_input_exits_2_with_nothing_started(tmp_path, capsys):
    rc = main(["--config", CONFIG, "--rate", "500", "--duration", "1", "--out", str(tmp_path)])
    assert rc == 2
    assert "run.rate_hz = 500.0 is not allowed" in capsys.readouterr().err
    assert not (tmp_path / "audit.json").exists()


def test_an_audit_at_168_hz_runs_the_camera_at_168_fps_and_writes_every_file(tmp_path):
    out = tmp_path / "a168"
    # a stall of the shared machine must not end the run early: the timing is under test
    wide = ["--set", "safety.tick_hard_limit_ms=1000", "--set", "safety.stale_frame_s=1.0"]
    # one second of run: the rate, the files and the report are under test, not the figures
    rc = main(["--config", CONFIG, "--rate", "168", "--duration", "1", "--out", str(out),
               "--probe-s", "1", *wide])  # fmt: skip
    a = json.loads((out / "audit.json").read_text())
    assert rc == (0 if a["pass"] else 1)
    cfg = tomllib.loads((out / "config.toml").read_text())
    assert cfg["run"]["rate_hz"] == 168.0 and cfg["sim"]["camera"]["fps"] == 168.0
    assert cfg["run"]["realtime"] is True
    assert a["rate_hz"] == pytest.approx(168.0, abs=1e-3)
    assert a["period_ns"] == round(1e9 / 168.0)
    assert a["periods"] == int(1e9 / a["period_ns"])  # 167: 168 periods are 1.000000008 s
    assert a["final_state"] == "STOPPED"
    for key in ("p50", "p99", "p99.9", "max"):
        assert key in a["jitter_ms"] and key in a["latency_ms"]
    assert set(a["stage_ms"]) == {"camera", "track", "estimate", "control", "actuate", "tick"}
    assert a["machine"]["cores"] >= 1 and len(a["machine"]["load_avg_start"]) == 3
    assert "camera_render_ms" in a  # the simulated camera rendered in its own process
    for name in ("report.md", "report.png", "histograms.png", "timing.csv", "events.log"):
        assert (out / name).stat().st_size > 0, name
    report = (out / "report.md").read_text()
    assert report.startswith("# Timing audit: " + ("PASS" if a["pass"] else "FAIL"))
    assert "jitter p99 <= 0.5 ms" in report
    # the machine probe ran first, on every CPU, and its slack is the loop's
    p = a["machine_probe"]
    assert p["duration_s"] == 1.0 and len(p["cpus"]) == len(os.sched_getaffinity(0))
    tick_p99 = a["stage_ms"]["tick"]["p99"]
    assert p["loop_slack_ms"] == pytest.approx(max(0.0, 1e3 / 168.0 - tick_p99), abs=1e-3)
    assert "Machine probe (1.0 s before the run" in report
    assert "Missed deadlines by cause:" in report
