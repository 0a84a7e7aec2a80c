"""The loop on the real clock: the simulated bench at 100 Hz, 1280 x 1024 frames rendered in
the camera's own process, paced by the wall clock with the real-time measures the OS grants.

The machine is shared (2 cores, other test runs beside this one, a hypervisor that now and
then holds a virtual CPU for tens of ms), so a timing figure is judged on what the loop
controls, never retried:
- the tick's work by the loop thread's own CPU time (tick_cpu_us), over every tick;
- wall-clock figures (start jitter, stage times, deadline misses) over the ticks the OS did
  not take the CPU from: no context switch in the tick, no wall time beyond the thread's
  CPU time, no machine stall seen by tools.latency_probe running beside the run on the other
  CPU(s) (tests.firmware_host.machine_watch; the loop is pinned to the last CPU so that the
  probe never competes with it). Every assertion says how many ticks were set aside and why.
The targets are issue 5's: tick-start jitter p99 <= 1 ms (at SCHED_FIFO: skipped with the
reason where the OS refuses it), every stage's p99 within its [timing] budget, deadline
misses <= 0.1 % of the periods. The exact budget arithmetic (stage times, over-budget counts,
misses, skips) is checked on fake clocks in test_scheduler.py and below.

The watchdog's limits are widened for the timing run (it is the timing under test; one stall
must not end it), and for each fault run all but the limit under test (fault_runs.WIDE).
Then each fault once on the real clock: SAFE in the tick its condition holds, coil currents
zero in the log.
"""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from firmware_host import session
from firmware_host.realtime import GcPolicy, RealtimeMode
from firmware_host.ticklog import STAGES, TIMING_COLUMNS
from hal import CameraCalibration, CoilCalibration, CoilParams, FieldCommand
from sim_hal import SimBench, SimParams
from tests.firmware_host.fault_runs import (
    CONFIG,
    FAULTS,
    RUNNING,
    WIDE,
    expected_safe_row,
    first_safe_row,
    run_every_fault,
    safety_params,
    zero_currents,
)
from tests.firmware_host.machine_watch import (
    Disturbed,
    MachineWatch,
    disturbed_ticks,
    loop_and_probe_cpus,
    monotonic_offset_ns,
)
from tests.firmware_host.small_frames import SMALL_FRAMES

ROOT = Path(__file__).resolve().parents[2]
DURATION_S = 20.0


JITTER_MS = 1.0
JUDGED_MIN = 0.5  # of the ticks: fewer left to judge and the machine was not fit to judge on


@dataclass
class RtRun:
    cfg: object
    summary: dict
    run_dir: Path
    result: object
    watch: MachineWatch
    offset_ns: int  # CLOCK_MONOTONIC - loop time

    def disturbed(self) -> Disturbed:
        lead_ns = round(self.cfg.timing.spin_max_us * 1e3)  # the clock wakes this early at most
        r = self.result
        return disturbed_ticks(r.timing, self.watch, self.offset_ns, lead_ns, r.period_ns)


@pytest.fixture(scope="module")
def rt_run(tmp_path_factory):
    """One run of DURATION_S, never redone, with the machine probe beside it."""
    loop_cpu, probe_cpus = loop_and_probe_cpus()
    # no figures: no test here reads them (their ~1.5 s of CPU after the run is the plots')
    sets = [f"run.duration_s={DURATION_S}", *WIDE, f"timing.cpu_affinity={loop_cpu}"]
    sets.append("run.plots=false")
    cfg = session.resolve_config(CONFIG, sets, realtime=True)
    made = {}
    real_build = session.build_devices

    def build(c, start):
        dev = real_build(c, start)
        made["clock"] = dev.clock
        return dev

    # below the loop's priority (it never delays a tick), above the render process's
    watch = MachineWatch(probe_cpus, fifo_priority=cfg.timing.fifo_priority - 5)
    with pytest.MonkeyPatch.context() as mp, watch:
        mp.setattr(session, "build_devices", build)
        s, run_dir, result = session.execute(cfg, "O", tmp_path_factory.mktemp("rt"))
        offset_ns = monotonic_offset_ns(made["clock"])
    return RtRun(cfg, s, run_dir, result, watch, offset_ns)


@pytest.fixture(scope="module")
def judged(rt_run) -> Disturbed:
    """The ticks to judge wall-clock figures on (~mask), and why the others were set aside."""
    d = rt_run.disturbed()
    print(f"real-clock run: {d.note()}")  # shown with -rA: how much of the run was judged
    return d


def _enough_judged(d: Disturbed) -> None:
    assert d.mask.size - d.n >= JUDGED_MIN * d.mask.size, f"too few to judge: {d.note()}"


def _ms(result, col: str) -> np.ndarray:
    v = result.timing.col(col) / 1e3
    return v[np.isfinite(v)]


def _ms_judged(result, col: str, d: Disturbed) -> np.ndarray:
    v = result.timing.col(col)[~d.mask] / 1e3
    return v[np.isfinite(v)]


def test_the_realtime_run_covers_the_duration_at_1280_x_1024(rt_run):
    cfg, result = rt_run.cfg, rt_run.result
    assert (cfg.sim.camera.width_px, cfg.sim.camera.height_px) == (1280, 1024)
    assert cfg.run.rate_hz == 100.0 and cfg.run.realtime
    assert result.state.value == "STOPPED", result.reason
    assert result.periods == int(DURATION_S * cfg.run.rate_hz)
    assert result.realtime["realtime"] and "clock" in result.realtime


def test_tick_start_jitter_p99_is_within_1_ms(rt_run, judged):
    result = rt_run.result
    jitter = _ms(result, "start_late_us")
    # every tick logs its start (a period skipped after an overrun has no tick: a stall of
    # the machine skips a run of them, counted by the deadline-miss test, not here)
    assert jitter.size >= 0.99 * result.ticks.n
    if not result.realtime.get("sched_fifo"):
        pytest.skip("the OS refused SCHED_FIFO: the wake-up jitter is the ordinary scheduler's")
    _enough_judged(judged)
    p99 = np.percentile(_ms_judged(result, "start_late_us", judged), 99)
    assert p99 <= JITTER_MS, f"p99 {p99:.3f} ms; {judged.note()}"


def test_every_stage_p99_is_within_its_budget(rt_run, judged):
    cfg, result = rt_run.cfg, rt_run.result
    _enough_judged(judged)
    # the tick's work by the loop thread's own CPU time, on every tick
    cpu = _ms(result, "tick_cpu_us")
    assert cpu.size >= 0.99 * result.ticks.n
    p99 = np.percentile(cpu, 99)
    assert p99 <= cfg.timing.budget_ms("tick"), f"tick CPU time p99 {p99:.3f} ms"
    # each stage's wall time where the thread ran throughout (per-stage CPU time is not
    # logged: there, wall time is CPU time)
    for stage in STAGES:
        v = _ms(result, f"{stage}_us")
        assert v.size >= 0.99 * result.ticks.n, stage
        p99 = np.percentile(_ms_judged(result, f"{stage}_us", judged), 99)
        budget = cfg.timing.budget_ms(stage)
        assert p99 <= budget, f"{stage} p99 {p99:.3f} ms > {budget} ms; {judged.note()}"


def test_each_tick_logs_its_cpu_time_page_faults_context_switches_and_run_queue_wait(
    rt_run, judged
):
    result = rt_run.result
    _enough_judged(judged)
    tick, cpu = result.timing.col("tick_us"), result.timing.col("tick_cpu_us")
    faults, switches = result.timing.col("page_faults"), result.timing.col("ctx_switches")
    assert np.isfinite(cpu).all() and (cpu > 0).all()
    # CPU time is spent within the tick's wall time: the two clocks are read a few us apart
    # (~5 us here); a machine stall between those reads is charged to the thread: judged
    # where the machine did not stall. The typical tick (median) shows the read gap only; the
    # tail also carries the hypervisor's CPU-time accounting (p99 50.9 us seen once in a full
    # make test on 2 cores, 3 workers): bounded far below any stage budget (>= 1 ms), so a
    # CPU time that were wrong by a stage's worth still fails
    excess = (cpu - tick)[~judged.mask]
    med, p99 = np.median(excess), np.percentile(excess, 99)
    assert med <= 25.0, f"median {med:.1f} us; {judged.note()}"
    assert p99 <= 250.0, f"p99 {p99:.1f} us; {judged.note()}"
    assert np.median(cpu) >= 0.5 * np.median(tick)  # the loop thread ran its own ticks
    for v in (faults, switches):
        assert np.isfinite(v).all() and (v >= 0).all() and (v == np.round(v)).all()
    # the OS's hold on the loop thread (runnable, not running), before or in each tick, from
    # the kernel's schedstat where it has one (else unknown: NaN, never 0)
    runq = result.timing.col("runq_wait_us")
    if os.path.exists("/proc/thread-self/schedstat"):
        assert np.isfinite(runq).all() and (runq >= 0).all()
    else:
        assert np.isnan(runq).all()


def test_deadline_misses_are_at_most_a_tenth_of_a_percent(rt_run, judged):
    s, result = rt_run.summary, rt_run.result
    _enough_judged(judged)
    skipped = np.nan_to_num(result.timing.col("skipped")).astype(int)
    # the log and the scheduler agree on every missed period
    assert skipped.sum() == result.deadline_misses
    assert s["deadline_misses"] == result.deadline_misses
    # a miss is the loop's when its tick had the CPU and started on time (a late wake-up is
    # the OS's, judged by the jitter test): those must stay within 0.1 % of the periods
    woken_late = np.nan_to_num(result.timing.col("start_late_us")) > JITTER_MS * 1e3
    aside = judged.mask | woken_late
    own, other = int(skipped[~aside].sum()), int(skipped[aside].sum())
    assert own <= 0.001 * result.periods, (
        f"{own} periods missed by ticks that had the CPU and started on time, "
        f"{other} more by ticks set aside ({int(woken_late.sum())} woken > {JITTER_MS} ms "
        f"late); {judged.note()}"
    )


def test_end_to_end_latency_is_logged_per_tick_and_summarised(rt_run):
    cfg, s, run_dir, result = rt_run.cfg, rt_run.summary, rt_run.run_dir, rt_run.result
    header = (run_dir / "timing.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == TIMING_COLUMNS
    lat = _ms(result, "latency_us")
    assert lat.size >= 0.99 * result.ticks.n
    frame_ms = 1e3 / cfg.sim.camera.fps
    # one frame of camera latency, then the tick: never less, and within the next period
    assert lat.min() >= cfg.sim.camera.latency_frames * frame_ms
    assert np.percentile(lat, 50) <= (cfg.sim.camera.latency_frames + 2) * frame_ms
    assert s["latency_ms"]["p50"] == pytest.approx(np.percentile(lat, 50), abs=1e-3)


def test_the_run_log_says_which_realtime_measures_were_granted(rt_run):
    run_dir, result = rt_run.run_dir, rt_run.result
    events = (run_dir / "events.log").read_text()
    for what in ("SCHED_FIFO", "CPU affinity", "timer slack", "gc: "):
        assert f"{what}" in events
    fifo = [ln for ln in events.splitlines() if "SCHED_FIFO" in ln][0]
    assert ("granted" in fifo) == result.realtime["sched_fifo"]
    assert result.realtime["gc"]["frozen"] > 0


def test_the_loop_gives_back_the_process_as_it_found_it(rt_run):
    assert gc.isenabled() and gc.get_freeze_count() == 0
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


@pytest.fixture(scope="module")
def rt_faults(tmp_path_factory):
    return run_every_fault(tmp_path_factory.mktemp("rt-faults"), realtime=True)


@pytest.mark.parametrize("kind", list(FAULTS))
def test_each_fault_on_the_real_clock_reaches_safe_within_one_tick(rt_faults, kind):
    run = rt_faults[kind]
    state = run.cols["state"]
    i = first_safe_row(run)
    assert i == expected_safe_row(run, safety_params(kind)), run.result.reason
    assert i == len(state) - 1
    assert (state[:i] == RUNNING).all()
    assert FAULTS[kind][3] in run.result.reason
    rows = run.csv_rows()
    assert len(rows) == i + 1 and rows[i]["state"] == "SAFE" and zero_currents(rows[i])
    assert not zero_currents(rows[i - 1])
    assert run.bench.coils.active.is_zero and not run.bench.coils.is_armed


def test_sigint_zeroes_the_coils_flushes_the_log_and_exits_non_zero(tmp_path):
    script = textwrap.dedent(
        f"""
        import signal, sys
        from firmware_host import cli, session
        from sim_hal.faults import FaultyCamera, FaultyCoils, Trigger
        build = session.build_devices
        def with_signal(cfg, start):
            dev = build(cfg, start)
            # 1 s after the loop first drives the coils (however long start-up took)
            trig = Trigger(dev.clock, after_start_ns=1_000_000_000)
            dev.camera = FaultyCamera(dev.camera, trig, "signal", signum=signal.SIGINT)
            dev.coils = FaultyCoils(dev.coils, trig)
            return dev
        session.build_devices = with_signal
        wide = [a for w in {[*SMALL_FRAMES, *WIDE]!r} for a in ("--set", w)]
        sys.exit(cli.main(["run", "--config", "{CONFIG}", "--path", "O", "--realtime",
                           "--duration", "20", "--out", "{tmp_path}", *wide]))
        """
    )
    p = subprocess.run(
        [sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert p.returncode == 3, p.stderr  # an operator's stop (firmware_host.exit_codes)
    assert "exit 3: operator stop (coils at zero): signal SIGINT" in p.stdout
    (run_dir,) = tmp_path.iterdir()
    lines = (run_dir / "ticks.csv").read_text().splitlines()
    header = lines[0].split(",")
    last = dict(zip(header, lines[-1].split(","), strict=True))
    assert last["state"] == "SAFE" and zero_currents(last)
    assert len(lines) > 50  # every tick up to the signal is on disk
    events = (run_dir / "events.log").read_text()
    assert "RUNNING -> SAFE: signal SIGINT" in events
    assert json.loads((run_dir / "summary.json").read_text())["final_state"] == "SAFE"


def test_the_camera_process_renders_the_same_frames_as_the_in_process_camera():
    p = SimParams(seed=3)
    cal = CoilCalibration.from_params(CoilParams())
    benches = [
        SimBench(p, cal, CameraCalibration(), (-20.0, 10.0, 0.3), camera_process=cp)
        for cp in (False, True)
    ]
    try:
        for b in benches:
            b.coils.open()
            b.coils.arm()
            b.camera.open()
            b.coils.write(cal.currents_for(FieldCommand(60.0, 11.0, 0.3)), 0)
        seen = 0
        for _ in range(60):
            frames = []
            for b in benches:
                b.clock.advance(7_000_000)  # not a multiple of the frame period
                frames.append(b.camera.read())
            a, c = frames
            assert (a is None) == (c is None)
            if a is not None:
                seen += 1
                assert (a.seq, a.t_ns) == (c.seq, c.t_ns)
                assert np.array_equal(a.image, c.image)
                assert benches[0].frame_truth(a.seq) == benches[1].frame_truth(c.seq)
        assert seen >= 35
    finally:
        for b in benches:
            b.camera.close()
    proc = benches[1].camera
    assert proc._proc is None and not proc.is_open


class _RefusingOs:
    """An os module where the real-time calls are not allowed (an unprivileged user)."""

    SCHED_FIFO, SCHED_RESET_ON_FORK = os.SCHED_FIFO, os.SCHED_RESET_ON_FORK
    sched_param = os.sched_param

    def sched_getaffinity(self, pid):
        return {0, 1}

    def sched_setaffinity(self, pid, cpus):
        raise PermissionError("Operation not permitted")

    def sched_getscheduler(self, pid):
        return os.SCHED_OTHER

    def sched_getparam(self, pid):
        return os.sched_param(0)

    def sched_setscheduler(self, pid, policy, param):
        raise PermissionError("Operation not permitted")


def test_realtime_measures_that_the_os_refuses_are_reported_not_raised():
    with RealtimeMode(True, 50, 1, single_thread_cv=False, osmod=_RefusingOs()) as g:
        pass
    assert not g.sched_fifo and not g.affinity
    assert any("SCHED_FIFO priority 50: refused (PermissionError" in ln for ln in g.lines)
    assert any("CPU affinity {1}: refused" in ln for ln in g.lines)


def test_realtime_mode_restores_the_thread_it_changed():
    policy, cpus = os.sched_getscheduler(0), os.sched_getaffinity(0)
    with RealtimeMode(True, 10, min(cpus)) as g:
        if g.sched_fifo:
            assert os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO
        if g.affinity:
            assert os.sched_getaffinity(0) == {min(cpus)}
    assert os.sched_getscheduler(0) == policy and os.sched_getaffinity(0) == cpus


def test_gc_policy_collects_only_when_asked_and_restores_automatic_gc():
    g = GcPolicy(young_threshold=50)
    g.start()
    try:
        assert not gc.isenabled() and gc.get_freeze_count() == g.frozen > 0
        keep = [[] for _ in range(60)]  # live container objects count towards a collection
        assert g.due()
        assert g.collect_if_due() and gc.get_count()[0] < 50 and g.collections == 1
        assert not g.collect_if_due() and len(keep) == 60
    finally:
        g.stop()
    assert gc.isenabled() and gc.get_freeze_count() == 0


# ---- the budget arithmetic, exact: a fake perf counter on the virtual clock ----------------
class _StageCosts:
    """time.perf_counter_ns stand-in that moves only inside a stage's own call, by a cost
    scripted on the tick's deadline (on the virtual clock no time passes during a tick)."""

    def __init__(self, clock_now) -> None:
        self.t_ns = 0
        self.now = clock_now
        self.written: list[int] = []

    def perf_counter_ns(self) -> int:
        return self.t_ns

    def costly(self, fn, cost_ns):
        def call(*a, **k):
            self.t_ns += cost_ns(self.now())
            return fn(*a, **k)

        return call


PERIOD_NS = 10_000_000


def _k(t_ns: int) -> int:
    return int(t_ns) // PERIOD_NS


COSTS_NS = {  # stage -> cost of its call at deadline t; over budget on some ticks, by design
    "camera": lambda t: 300_000 + (800_000 if _k(t) % 10 == 0 else 0),  # 1.1 ms > 1 ms
    "track": lambda t: 1_200_000 + (1_300_000 if _k(t) % 7 == 3 else 0),  # 2.5 ms > 2 ms
    "estimate": lambda t: 400_000,
    "control": lambda t: 100_000 + (500_000 if _k(t) % 13 == 5 else 0),  # 0.6 ms > 0.5 ms
    "actuate": lambda t: 50_000,
}


def test_stage_times_and_over_budget_counts_are_exact_on_a_fake_perf_counter(tmp_path, monkeypatch):
    import time

    sets = ["run.duration_s=3.0", "sim.camera.width_px=640", "sim.camera.height_px=512",
            "camera_map.u0_px=320", "camera_map.v0_px=256"]  # fmt: skip
    cfg = session.resolve_config(CONFIG, sets)
    made = {}
    real_build, real_make_loop = session.build_devices, session.make_loop

    def build(c, start):
        dev = real_build(c, start)
        costs = made["costs"] = _StageCosts(dev.clock.now_ns)
        monkeypatch.setattr(time, "perf_counter_ns", costs.perf_counter_ns)
        dev.camera.read = costs.costly(dev.camera.read, COSTS_NS["camera"])
        write = dev.coils.write

        def write_logged(currents, t_apply_ns):
            costs.written.append(dev.clock.now_ns())
            return write(currents, t_apply_ns)

        dev.coils.write = costs.costly(write_logged, COSTS_NS["actuate"])
        return dev

    def make_loop(c, devices, servo, log):
        loop = real_make_loop(c, devices, servo, log)
        costs = made["costs"]
        servo.step = costs.costly(servo.step, COSTS_NS["control"])
        loop.tracker.update = costs.costly(loop.tracker.update, COSTS_NS["track"])
        loop.est.update = costs.costly(loop.est.update, COSTS_NS["estimate"])
        return loop

    monkeypatch.setattr(session, "build_devices", build)
    monkeypatch.setattr(session, "make_loop", make_loop)
    monkeypatch.setattr(session.plots, "write_all", lambda *a, **k: None)  # not under test
    s, _, result = session.execute(cfg, "O", tmp_path)
    tm, tk = result.timing, result.ticks
    t = tm.col("t_ns").astype(np.int64)
    assert tm.n == int(3.0 * cfg.run.rate_hz) and np.all(np.diff(t) == PERIOD_NS)
    tracked = np.isfinite(tk.col("meas_x_mm"))  # a frame came and the tracker ran on it
    written = np.isin(t, made["costs"].written)  # the coils were written in this tick
    assert tracked.sum() > 0.9 * tm.n and written.sum() > 0.9 * tm.n
    want_ns = {
        "camera": np.array([COSTS_NS["camera"](x) for x in t]),
        "track": np.where(tracked, [COSTS_NS["track"](x) for x in t], 0),
        "estimate": np.where(tracked, COSTS_NS["estimate"](0), 0),
        "control": np.array([COSTS_NS["control"](x) for x in t]),
        "actuate": np.where(written, COSTS_NS["actuate"](0), 0),
    }
    want_ns["tick"] = sum(want_ns.values())
    for stage in STAGES:
        v = tm.col(f"{stage}_us")
        assert np.array_equal(v, want_ns[stage] / 1e3), stage
        over = int(np.count_nonzero(want_ns[stage] > cfg.timing.budget_ms(stage) * 1e6))
        assert result.over_budget[stage] == over, stage
        assert s["stage_ms"][stage]["p99"] == round(float(np.percentile(v / 1e3, 99)), 4)
    # the script puts each stage over its budget on a known set of ticks
    assert result.over_budget["camera"] == np.count_nonzero(t // PERIOD_NS % 10 == 0)
    assert result.over_budget["track"] == np.count_nonzero(tracked & (t // PERIOD_NS % 7 == 3))
    assert result.over_budget["control"] == np.count_nonzero(t // PERIOD_NS % 13 == 5)
    assert result.over_budget["estimate"] == result.over_budget["actuate"] == 0
    assert 0 < result.over_budget["tick"] < result.over_budget["track"]
    # no time passes on the virtual clock during a tick: no deadline is missed
    assert result.deadline_misses == 0 and np.all(tm.col("skipped") == 0)
