"""Timing audit of the closed loop in real time, for a lab to keep with its bench.

    python -m tools.timing_audit --config configs/sim.toml --rate 100 --duration 600 \\
        --out runs/audit-100 [--path O] [--sync fixed|camera] [--set section.key=value ...]

Runs the loop a user runs (`python -m firmware_host run --realtime`: the same devices,
stages, watchdog and real-time measures) at RATE Hz for DURATION s; on the simulated bench
the camera runs at RATE fps too. The path is followed lap after lap, so a long audit never
ends at the path's end. DIR receives:

    audit.json      jitter (tick start after its deadline) p50 / p99 / p99.9 / max; every
                    stage's latency against its [timing] budget; end-to-end latency (capture
                    -> field in effect); slack; deadline misses; the OS's real-time grants;
                    the machine (CPU, load average, steal time); the targets and the verdict
    histograms.png  jitter, tick compute, stages, end-to-end latency
    report.md       one page: verdict, figures, machine, grants (report.png: the same page
                    as an image, with the histograms)
    config.toml, events.log, ticks.csv, timing.csv   the run's own log

Before the loop, tools.latency_probe measures the machine on its own for --probe-s s (30 by
default): how long the OS or the hypervisor takes a CPU away from a real-time thread. Each
missed deadline is attributed (late start, off CPU, or the stage that ran long), and the
report says whether the machine alone stalls longer than the loop's slack.

Targets (issue 5): zero deadline misses, jitter p99 <= 0.5 ms, tick compute p99 <= 4 ms.
Exit code 0 when every target is met, 1 when one is not (or the run ended SAFE), 2 on bad
input.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

from firmware_host import config, session
from firmware_host.bench_config import BenchConfig
from firmware_host.config import ConfigError
from firmware_host.loop import ClosedLoop, LoopResult
from firmware_host.runlog import RunLog
from firmware_host.ticklog import STAGES
from servo import PathFollower, SpeedModel
from tools import latency_probe

TARGETS = {"deadline_misses_max": 0, "jitter_p99_ms_max": 0.5, "tick_p99_ms_max": 4.0}


class Laps:
    """A path follower that starts the path again each time it reaches the end."""

    def __init__(self, follower: PathFollower) -> None:
        self.follower = follower
        self.laps = 0

    def step(self, pose, dt_s: float):
        out = self.follower.step(pose, dt_s)
        if out.done:
            self.laps += 1
            self.follower.reset()
            out = self.follower.step(pose, dt_s)
        return out


def _pct(a: np.ndarray) -> dict[str, float]:
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"n": 0}
    p50, p99, p999 = np.percentile(a, [50.0, 99.0, 99.9])
    return {
        "n": int(a.size),
        "p50": round(float(p50), 4),
        "p99": round(float(p99), 4),
        "p99.9": round(float(p999), 4),
        "max": round(float(a.max()), 4),
    }


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _cpu_times() -> list[int] | None:
    """Aggregate /proc/stat cpu line (user nice system idle iowait irq softirq steal ...)."""
    try:
        return [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return None


def _machine(before: list[int] | None, after: list[int] | None) -> dict[str, object]:
    m: dict[str, object] = {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "kernel": platform.release(),
        "python": platform.python_version(),
    }
    if before and after and len(before) > 7:
        d = [b - a for a, b in zip(before, after, strict=False)]
        total = sum(d[:8]) or 1
        m["cpu_busy_pct"] = round(100.0 * (total - d[3] - d[4]) / total, 1)
        m["steal_pct"] = round(100.0 * d[7] / total, 2)
    return m


def build_loop(cfg, path_name: str, out_dir: Path) -> tuple[ClosedLoop, Laps, RunLog, object]:
    """The loop of session.execute, with the servo following the path lap after lap."""
    path = session.get_path(path_name, cfg)
    start = path.start_pose()
    devices = session.build_devices(cfg, start)
    log = RunLog(out_dir, devices.clock.now_ns)
    log.write_config(config.dump_toml(cfg))
    log.event(
        f"timing audit: path {path.name} (laps), rate {cfg.run.rate_hz} Hz, sync {cfg.run.sync}, "
        f"duration {cfg.run.duration_s} s"
    )
    laps = Laps(PathFollower(cfg.servo, path, SpeedModel.from_params(cfg.servo.model)))
    loop = session.make_loop(cfg, devices, laps, log)
    return loop, laps, log, start


def analyse(result: LoopResult, cfg, targets: dict[str, float]) -> dict[str, object]:
    """The audit figures from a run's timing table (all ticks of the run)."""
    tm = result.timing
    ms = {s: tm.col(f"{s}_us") / 1e3 for s in STAGES}
    stages = {}
    for s in STAGES:
        st = _pct(ms[s])
        st["budget_ms"] = cfg.timing.budget_ms(s)
        st["over_budget_ticks"] = result.over_budget.get(s, 0)
        st["p99_within_budget"] = bool(st.get("p99", np.inf) <= st["budget_ms"])
        stages[s] = st
    jitter = _pct(tm.col("start_late_us") / 1e3)
    periods = max(1, result.periods)
    verdict = {
        "deadline_misses": result.deadline_misses <= targets["deadline_misses_max"],
        "jitter_p99": jitter.get("p99", np.inf) <= targets["jitter_p99_ms_max"],
        "tick_p99": stages["tick"].get("p99", np.inf) <= targets["tick_p99_ms_max"],
        "ran_to_the_end": result.state.value == "STOPPED",
    }
    return {
        "rate_hz": round(1e9 / result.period_ns, 3),
        "period_ns": result.period_ns,
        "ticks": tm.n,
        "periods": result.periods,
        "deadline_misses": result.deadline_misses,
        "miss_rate_pct": round(100.0 * result.deadline_misses / periods, 4),
        "overruns": result.overruns,
        "longest_miss_streak": result.longest_miss_streak,
        "jitter_ms": jitter,
        "stage_ms": stages,
        "latency_ms": _pct(tm.col("latency_us") / 1e3),
        "slack_ms": _pct(tm.col("slack_us") / 1e3),
        "housekeeping_ms": _pct(tm.col("housekeeping_us") / 1e3),
        "misses_by_cause": miss_causes(result, cfg.timing),
        "final_state": result.state.value,
        "safe_reason": result.reason,
        "realtime": result.realtime,
        "targets": targets,
        "verdict": verdict,
        "pass": all(verdict.values()),
    }


def _ms_or_none(us: float) -> float | None:
    return round(float(us) / 1e3, 3) if np.isfinite(us) else None


def miss_causes(result: LoopResult, timing, listed: int = 50) -> dict[str, object]:
    """Who lost each missed deadline, from the timing rows of the ticks that overran.

    late start   the tick started so late that most of its lateness came before it ran: the
                 loop's thread was not running when its deadline came (OS or machine)
    off CPU      the tick ran long but the thread's CPU time in it was under half its wall
                 time: the OS ran something else in the middle of the tick, or (a kernel
                 with steal-time accounting) the hypervisor stopped the CPU
    long tick    the tick ran long on CPU time; the row names the stages over their budget,
                 and the page faults and context switches in it. With neither, either the
                 code took that long or the machine stopped the CPU while it ran (on a kernel
                 without steal-time accounting a hypervisor pause is charged to the running
                 thread; tools.latency_probe measures those)
    Each listed tick also says how long the OS kept the loop's thread waiting for a CPU
    while it was runnable, before or in the tick (runq_wait_ms; None: the kernel does not
    say): the OS's share of a late start.
    """
    tm = result.timing
    col = tm.col
    rows = np.flatnonzero(col("skipped") > 0)
    causes: dict[str, int] = {}
    ticks = []
    for i in rows:
        late, tick, cpu = (float(col(k)[i]) for k in ("start_late_us", "tick_us", "tick_cpu_us"))
        if late >= tick:
            cause = "late start"
        elif np.isfinite(cpu) and cpu < 0.5 * tick:
            cause = "off CPU"
        else:
            cause = "long tick"
        over = {
            s: round(float(col(f"{s}_us")[i]) / 1e3, 3)
            for s in STAGES[:-1]
            if col(f"{s}_us")[i] > timing.budget_ms(s) * 1e3
        }
        causes[cause] = causes.get(cause, 0) + int(col("skipped")[i])
        if len(ticks) < listed:
            ticks.append({
                "tick": int(col("tick")[i]),
                "t_s": round(float(col("t_ns")[i]) / 1e9, 3),
                "start_late_ms": round(late / 1e3, 3),
                "tick_ms": round(tick / 1e3, 3),
                "tick_cpu_ms": round(cpu / 1e3, 3),
                "stages_over_budget_ms": over,
                "page_faults": int(col("page_faults")[i]),
                "ctx_switches": int(col("ctx_switches")[i]),
                "runq_wait_ms": _ms_or_none(col("runq_wait_us")[i]),
                "skipped": int(col("skipped")[i]),
                "cause": cause,
            })  # fmt: skip
    return {"by_cause": causes, "ticks": ticks}


def _hist(ax, v: np.ndarray, label: str, color: str, limit: float | None = None) -> None:
    v = v[np.isfinite(v)]
    if v.size:
        ax.hist(v, bins=80, histtype="step", log=True, label=label, color=color)
    if limit is not None:
        ax.axvline(limit, color=color, ls=":", lw=1)


def write_histograms(result: LoopResult, a: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tm = result.timing
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    ax = axes[0, 0]
    _hist(ax, tm.col("start_late_us") / 1e3, "tick start - deadline", "C0",
          a["targets"]["jitter_p99_ms_max"])  # fmt: skip
    ax.set_xlabel("jitter (ms)")
    ax.set_title(f"tick-start jitter, p99 {a['jitter_ms'].get('p99')} ms")
    ax = axes[0, 1]
    _hist(ax, tm.col("tick_us") / 1e3, "tick compute", "C3", a["targets"]["tick_p99_ms_max"])
    ax.set_xlabel("ms")
    ax.set_title(f"tick compute (camera ... actuate), p99 {a['stage_ms']['tick'].get('p99')} ms")
    ax = axes[1, 0]
    for i, s in enumerate(STAGES[:-1]):
        _hist(ax, tm.col(f"{s}_us") / 1e3, s, f"C{i}", a["stage_ms"][s]["budget_ms"])
    ax.set_xlabel("ms (dotted: budget)")
    ax.set_title("stage latencies")
    ax.legend(fontsize=8)
    ax = axes[1, 1]
    _hist(ax, tm.col("latency_us") / 1e3, "capture -> field in effect", "C4")
    ax.set_xlabel("ms")
    ax.set_title(f"end-to-end latency, p50 {a['latency_ms'].get('p50')} ms")
    for ax in axes.flat:
        ax.set_ylabel("ticks")
        ax.grid(alpha=0.3)
    fig.suptitle(f"Timing audit: {a['rate_hz']} Hz, {a['ticks']} ticks")
    fig.tight_layout()
    fig.savefig(out / "histograms.png", dpi=100)
    plt.close(fig)


def _row(name: str, s: dict, budget: float | None = None) -> str:
    b = "" if budget is None else f"{budget:g}"
    cells = [s.get(k, "") for k in ("p50", "p99", "p99.9", "max")]
    return f"| {name} | " + " | ".join(f"{c}" for c in cells) + f" | {b} |"


def report_lines(a: dict, args, machine: dict) -> list[str]:
    ok = "PASS" if a["pass"] else "FAIL"
    t = a["targets"]
    v = a["verdict"]
    mark = {True: "met", False: "**not met**"}
    lines = [
        f"# Timing audit: {ok}",
        "",
        f"{time.strftime('%Y-%m-%d %H:%M:%S %Z')} - config `{args.config}`, path {args.path} "
        f"(laps), {a['rate_hz']} Hz, sync {a['realtime'].get('sync')}, "
        f"{args.duration} s, {a['ticks']} ticks, final state {a['final_state']}"
        + (f" ({a['safe_reason']})" if a["safe_reason"] else ""),
        "",
        "| target | measured | |",
        "|---|---|---|",
        f"| deadline misses <= {t['deadline_misses_max']} | {a['deadline_misses']} "
        f"({a['miss_rate_pct']} % of {a['periods']} periods) | {mark[v['deadline_misses']]} |",
        f"| jitter p99 <= {t['jitter_p99_ms_max']} ms | {a['jitter_ms'].get('p99')} ms "
        f"| {mark[v['jitter_p99']]} |",
        f"| tick compute p99 <= {t['tick_p99_ms_max']} ms | {a['stage_ms']['tick'].get('p99')} ms"
        f" | {mark[v['tick_p99']]} |",
        "",
        "| ms | p50 | p99 | p99.9 | max | budget |",
        "|---|---|---|---|---|---|",
        _row("jitter (start - deadline)", a["jitter_ms"]),
    ]
    for s in STAGES:
        lines.append(_row(s, a["stage_ms"][s], a["stage_ms"][s]["budget_ms"]))
    lines += [
        _row("end-to-end latency", a["latency_ms"]),
        _row("slack", a["slack_ms"]),
        _row("housekeeping (gc, log)", a["housekeeping_ms"]),
        "",
        f"Overruns {a['overruns']}, longest miss streak {a['longest_miss_streak']}. "
        "Missed deadlines by cause: "
        + (", ".join(f"{k} {n}" for k, n in a["misses_by_cause"]["by_cause"].items()) or "none")
        + " (audit.json lists the ticks).",
        "",
    ]
    p = a.get("machine_probe")
    if p is not None:
        lines += [
            f"Machine probe ({p['duration_s']} s before the run, tools.latency_probe: one "
            "SCHED_FIFO clock-reading thread per CPU, no loop): "
            + latency_probe.summary_line(p)
            + ".",
            "",
        ]
        if p["stalls_over_loop_slack"] and a["deadline_misses"]:
            lines += [
                "The machine on its own stalled longer than the loop's slack "
                f"({p['loop_slack_ms']} ms = period - tick p99) {p['stalls_over_loop_slack']} "
                f"times in {p['duration_s']} s: each such stall can cost a deadline whatever the "
                "loop does, so misses at this rate are the machine's, and a zero-miss audit "
                "needs a machine that does not stall (bare metal, an isolated core).",
                "",
            ]
    lines += [
        "Machine: " + ", ".join(f"{k} {v}" for k, v in machine.items()),
        "",
        "Real-time measures: " + "; ".join(a["realtime"].get("notes", ["none (virtual clock)"])),
        "",
        "Clock: " + json.dumps(a["realtime"].get("clock", {})),
        f"GC: {json.dumps(a['realtime'].get('gc', {}))}",
    ]
    if "camera_render_ms" in a:
        lines.append(f"Sim camera process, render: {json.dumps(a['camera_render_ms'])}")
    lines += ["", "![histograms](histograms.png)", ""]
    return lines


def write_report_png(lines: list[str], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(8.27, 11.69))  # A4 portrait
    page = [ln.replace("**", "") for ln in lines if not ln.startswith("![")]
    text = "\n".join(textwrap.fill(ln, 150, subsequent_indent="    ") or ln for ln in page)
    fig.text(0.04, 0.98, text, va="top", ha="left", family="monospace", fontsize=6.2, wrap=True)
    img = mpimg.imread(out / "histograms.png")
    ax = fig.add_axes((0.03, 0.02, 0.94, 0.45))
    ax.imshow(img)
    ax.axis("off")
    fig.savefig(out / "report.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m tools.timing_audit", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--config", required=True)
    ap.add_argument("--rate", type=float, required=True, help="loop rate, Hz (20-200)")
    ap.add_argument("--duration", type=float, required=True, help="s")
    ap.add_argument("--out", required=True, help="folder for the audit (created)")
    ap.add_argument("--path", default="O")
    ap.add_argument("--sync", choices=("fixed", "camera"), help="run.sync (default: the config's)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--jitter-p99-ms", type=float, default=TARGETS["jitter_p99_ms_max"])
    ap.add_argument("--tick-p99-ms", type=float, default=TARGETS["tick_p99_ms_max"])
    ap.add_argument("--max-misses", type=int, default=TARGETS["deadline_misses_max"])
    ap.add_argument(
        "--probe-s",
        type=float,
        default=30.0,
        help="run tools.latency_probe this long before the loop (0: no probe; default 30)",
    )
    args = ap.parse_args(argv)
    if not (args.probe_s == 0 or 1.0 <= args.probe_s <= 3600.0):
        print("timing_audit: --probe-s must be 0 or within 1 ... 3600 s", file=sys.stderr)
        return 2
    targets = {
        "deadline_misses_max": args.max_misses,
        "jitter_p99_ms_max": args.jitter_p99_ms,
        "tick_p99_ms_max": args.tick_p99_ms,
    }
    sets = [f"run.rate_hz={args.rate}", f"run.duration_s={args.duration}", "run.realtime=true"]
    if args.sync:
        sets.append(f'run.sync="{args.sync}"')
    try:
        cfg = config.load(BenchConfig, args.config, sets + list(args.set))
        if cfg.run.backend == "sim":  # the simulated camera runs at the loop's rate
            cfg = config.load(
                BenchConfig, args.config, sets + [f"sim.camera.fps={args.rate}"] + args.set
            )
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        loop, laps, log, start = build_loop(cfg, args.path, out)
    except ConfigError as e:
        print(f"timing_audit: {e}", file=sys.stderr)
        return 2
    probe = None
    if args.probe_s > 0:  # the machine on its own, before the loop shares it
        log.event(f"machine probe: tools.latency_probe for {args.probe_s} s on every CPU")
        probe = latency_probe.run_probe(args.probe_s)
    load_before = os.getloadavg()
    cpu_before = _cpu_times()
    ru0 = resource.getrusage(resource.RUSAGE_SELF)
    try:
        result = loop.run(heading_hint_rad=start[2])
    finally:
        log.close()
    ru1 = resource.getrusage(resource.RUSAGE_SELF)
    machine = _machine(cpu_before, _cpu_times())
    machine["load_avg_start"] = [round(x, 2) for x in load_before]
    machine["load_avg_end"] = [round(x, 2) for x in os.getloadavg()]
    a = analyse(result, cfg, targets)
    a["laps"] = laps.laps
    a["loop_process_cpu_s"] = round(
        (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime), 2
    )
    render = getattr(loop.dev.camera, "render_ns", None)
    if render:
        a["camera_render_ms"] = _pct(np.asarray(render, dtype=np.float64) / 1e6)
    a["machine"] = machine
    if probe is not None:
        tick_p99 = a["stage_ms"]["tick"].get("p99", 0.0)
        a["machine_probe"] = latency_probe.summarize(probe, result.period_ns / 1e6, tick_p99)
        a["machine_probe"]["duration_s"] = args.probe_s
    a["command"] = " ".join(["python -m tools.timing_audit", *(argv or sys.argv[1:])])
    (out / "audit.json").write_text(json.dumps(a, indent=2) + "\n")
    write_histograms(result, a, out)
    lines = report_lines(a, args, machine)
    (out / "report.md").write_text("\n".join(lines))
    write_report_png(lines, out)
    j, tk = a["jitter_ms"], a["stage_ms"]["tick"]
    print(
        f"timing audit {'PASS' if a['pass'] else 'FAIL'}: {a['ticks']} ticks at {a['rate_hz']} Hz, "
        f"misses {a['deadline_misses']}, jitter p99 {j.get('p99')} ms (max {j.get('max')}), "
        f"tick p99 {tk.get('p99')} ms, latency p50 {a['latency_ms'].get('p50')} ms, "
        f"load {machine['load_avg_start'][0]} -> {machine['load_avg_end'][0]}; {out}/report.md"
    )
    return 0 if a["pass"] else 1


if __name__ == "__main__":
    sys.exit(main())
