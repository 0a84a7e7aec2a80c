"""The CPU time of the tick's own stages (estimate, control, actuate) and of its bookkeeping,
measured inside the real loop on the virtual clock, A/B against another commit in one run.

    python -m tools.bench_stages [--config configs/sim.toml] [--ticks 1200] [--rounds 3]
        [--ab 42c857a] [--path O] [--out DIR]

One round is one run of the loop (`firmware_host run`'s devices, stages and watchdog, the
simulated bench on the virtual clock) for --ticks ticks. The tick times its stages with
time.perf_counter_ns; here that name, in firmware_host.tick only, reads time.thread_time_ns
instead, so the record's stage columns are the loop thread's CPU time in each stage (a busy
machine takes wall time from a stage, not CPU time). Around each Tick.step the bench reads
the thread's CPU time too: bookkeeping = the whole step - the stages' span (t0..t5), i.e. the
record (new_record), rusage, the clocks and truth logging. Garbage collection is frozen and
off during a round, as the real-clock loop has it (timing.gc_freeze).

--ab REF runs the same rounds on `git archive REF` (unpacked into a temporary directory,
imported first on sys.path), interleaved with this tree's (A B A B ...) so a change in the
machine's load hits both alike. Each round is a child process. The first 50 ticks of a
round (start-up, caches) are left out. Figures: median and p99 per stage, microseconds.
Figures, not checks: the tests never time anything.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import resource
import subprocess
import sys
import tarfile
import tempfile
import time
import types
from pathlib import Path

import numpy as np

_ROOT = Path(__file__).resolve().parents[1]
_SKIP = 50  # start-up ticks left out
STAGE_COLUMNS = ("camera_us", "track_us", "estimate_us", "control_us", "actuate_us", "tick_us")
_CTX = "preempted"  # involuntary context switches of the loop thread during the step


def measure(config_path: str, path_name: str, ticks: int) -> dict[str, list[float]]:
    """One round in this process: per-tick CPU us of each stage and of the bookkeeping."""
    from firmware_host import config, session
    from firmware_host import tick as tick_mod
    from firmware_host.bench_config import BenchConfig
    from firmware_host.runlog import RunLog
    from servo import PathFollower, SpeedModel

    # the tick's stage timer reads the thread's CPU clock instead of the wall clock
    tick_mod.time = types.SimpleNamespace(
        perf_counter_ns=time.thread_time_ns, thread_time_ns=time.thread_time_ns
    )
    rate = config.load(BenchConfig, config_path, []).run.rate_hz
    sets = [f"run.duration_s={(ticks + 5) / rate}", "run.realtime=false"]
    cfg = config.load(BenchConfig, config_path, sets)
    path = session.get_path(path_name, cfg)
    start = path.start_pose()
    devices = session.build_devices(cfg, start)
    step_cpu: list[int] = []
    preempted: list[int] = []  # the OS took the CPU away in the step (caches cold after)
    with tempfile.TemporaryDirectory() as tmp:
        log = RunLog(Path(tmp), devices.clock.now_ns)
        follower = PathFollower(cfg.servo, path, SpeedModel.from_params(cfg.servo.model))
        loop = session.make_loop(cfg, devices, follower, log)
        inner = loop.tick.step
        tt = time.thread_time_ns
        ru, who = resource.getrusage, resource.RUSAGE_THREAD

        def step(deadline_ns: int):
            n0 = ru(who).ru_nivcsw
            c0 = tt()
            rec = inner(deadline_ns)
            step_cpu.append(tt() - c0)
            preempted.append(ru(who).ru_nivcsw - n0)
            return rec

        loop.tick.step = step
        # gc as on the real clock (firmware_host.realtime.GcPolicy): collected and frozen
        # before the run, automatic collection off, so none lands in a stage at random
        gc.collect()
        gc.freeze()
        gc.disable()
        try:
            res = loop.run(heading_hint_rad=start[2])
        finally:
            gc.enable()
        out = {c: np.array(res.timing.col(c), dtype=float) for c in STAGE_COLUMNS}
        log.close()
    n = min(len(step_cpu), len(out["tick_us"]))
    out["bookkeeping_us"] = np.asarray(step_cpu[:n], dtype=float) / 1e3 - out["tick_us"][:n]
    out[_CTX] = np.asarray(preempted[:n], dtype=float)
    return {k: [float(x) for x in v[_SKIP:n]] for k, v in out.items()}


def _unpack(ref: str, into: Path) -> Path:
    """`git archive ref` of this repository, unpacked under `into`."""
    tar = into / "ref.tar"
    with open(tar, "wb") as f:
        subprocess.run(["git", "archive", ref], cwd=_ROOT, stdout=f, check=True)
    tree = into / "tree"
    with tarfile.open(tar) as t:
        t.extractall(tree, filter="data")
    return tree


def _child(tree: Path, config_path: str, path_name: str, ticks: int) -> dict[str, list[float]]:
    """One round in a child process, with `tree`'s packages imported (this file's code)."""
    code = (
        "import json, runpy, sys; sys.path.insert(0, sys.argv[1]); "
        "m = runpy.run_path(sys.argv[2]); "
        "print(json.dumps(m['measure'](sys.argv[3], sys.argv[4], int(sys.argv[5]))))"
    )
    cfg = str(Path(config_path).resolve())
    args = [sys.executable, "-c", code, str(tree), __file__, cfg, path_name, str(ticks)]
    r = subprocess.run(args, cwd=tree, capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def _stats(v) -> dict[str, float]:
    a = np.asarray(v, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"n": 0}
    p50, p99 = np.percentile(a, [50.0, 99.0])
    return {"n": int(a.size), "p50_us": round(float(p50), 2), "p99_us": round(float(p99), 2)}


def run(config_path: str, path_name: str, ticks: int, rounds: int, ab: str | None) -> dict:
    """Interleaved rounds of this tree (and of commit `ab`): per-stage p50 / p99, load."""
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"this tree": _ROOT}
        if ab:
            trees = {ab: _unpack(ab, Path(tmp)), **trees}
        samples: dict[str, dict[str, list[float]]] = {k: {} for k in trees}
        for _ in range(rounds):
            for name, tree in trees.items():
                for k, v in _child(tree, config_path, path_name, ticks).items():
                    samples[name].setdefault(k, []).extend(v)
    load1 = os.getloadavg()
    out: dict[str, object] = {}
    for name, cols in samples.items():
        # undisturbed: ticks the OS did not preempt the loop thread in (cold caches after)
        calm = np.asarray(cols.pop(_CTX)) == 0
        out[name] = {k: _stats(v) for k, v in cols.items()}
        out[name] |= {f"{k} undisturbed": _stats(np.asarray(v)[calm]) for k, v in cols.items()}
        out[name]["ticks set aside (preempted)"] = int(np.count_nonzero(~calm))
    out["load_avg"] = {"start": [round(x, 2) for x in load0], "end": [round(x, 2) for x in load1]}
    out["rounds"], out["ticks"], out["path"] = rounds, ticks, path_name
    return out


def _cells(st: dict) -> str:
    if not st["n"]:  # every tick of the rounds set aside
        return f"{'-':>11s}{'-':>11s}"
    return f"{st['p50_us']:11.1f}{st['p99_us']:11.1f}"


def print_table(out: dict) -> None:
    names = [k for k in out if k not in ("load_avg", "rounds", "ticks", "path")]
    print(f"\nCPU time per tick (us), {out['rounds']} rounds x {out['ticks']} ticks, "
          f"path {out['path']}")  # fmt: skip
    print(f"{'':27s}" + "".join(f"{n:>22s}" for n in names))
    print(f"{'':27s}" + "".join(f"{'p50':>11s}{'p99':>11s}" for _ in names))
    shown = ("estimate_us", "control_us", "actuate_us", "bookkeeping_us", *STAGE_COLUMNS[:2],
             "tick_us")  # fmt: skip
    for k in (*shown, *(f"{k} undisturbed" for k in shown)):
        cells = "".join(_cells(out[n][k]) for n in names)
        print(f"{k:27s}{cells}")
    aside = [out[n]["ticks set aside (preempted)"] for n in names]
    print(
        f"undisturbed: ticks the OS did not preempt; set aside: {aside} of "
        f"{[out[n]['tick_us']['n'] for n in names]}"
    )
    print(f"load average {out['load_avg']['start']} -> {out['load_avg']['end']} "
          f"({os.cpu_count()} CPUs, shared machine)")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m tools.bench_stages", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--config", default="configs/sim.toml")
    ap.add_argument("--path", default="O")
    ap.add_argument("--ticks", type=int, default=1200, help="ticks per round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--ab", metavar="REF", help="also measure this commit, interleaved")
    ap.add_argument("--out", help="write bench_stages.json here")
    a = ap.parse_args(argv)
    out = run(a.config, a.path, a.ticks, a.rounds, a.ab)
    print_table(out)
    if a.out:
        d = Path(a.out)
        d.mkdir(parents=True, exist_ok=True)
        (d / "bench_stages.json").write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
