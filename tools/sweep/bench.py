"""`python -m tools.sweep.bench --config configs/sim.toml [--runs 8] [--duration 3] [--out DIR]`:
the sweep engine's scaling and overhead, one command (issue 15's figures).

The same sweep (path O, every run stopped by --duration so that each does the same ticks;
speed gain drawn by Latin hypercube) on a LocalCluster of 1 worker, then of 2, in this one
session, each into a fresh folder. Per cluster size:
- runs per minute: runs / wall, wall from the first submit to the last result (the cluster's
  start-up is not a run's cost);
- scheduling overhead: 1 - (the runs' mean time inside the task) / (wall per run per worker,
  wall * workers / runs): what Dask, the journal and idle workers cost beside the runs;
- task seconds median and p99, and the load average before and after (a shared machine's
  figures are not the engine's).
Goals: 2 workers >= 1.8x the runs per minute of 1, overhead <= 5 %. Prints a table, writes
DIR/bench.json; exit 0 when both goals are met, 1 when not (with the load beside them).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from tools.sweep import engine, plan, spec

RATIO_GOAL = 1.8
OVERHEAD_GOAL = 0.05


def _spec(runs: int, duration_s: float) -> spec.SweepSpec:
    return spec.parse(
        f"""
[sweep]
name = "bench"
paths = ["O"]
duration_s = {duration_s!r}
sampling = "lhs"
runs = {runs}
seed = 15
[vary]
"sim.swimmer.speed_gain" = {{ uniform = [0.6, 0.9] }}
"""
    )


def measure(config: str, out: Path, workers: int, runs: int, duration_s: float) -> dict:
    jobs = plan.make_plan(_spec(runs, duration_s), config)
    load0 = os.getloadavg()
    results, stats = engine.run_sweep(
        jobs, config, out / f"w{workers}", workers=workers, progress=False, echo=lambda s: None
    )
    load1 = os.getloadavg()
    task_s = np.array([r["task_s"] for r in results.values() if r["task_s"] is not None])
    per_run_s = stats.wall_s * workers / len(jobs)
    return {
        "workers": workers,
        "runs": len(jobs),
        "errors": stats.errors,
        "wall_s": round(stats.wall_s, 3),
        "runs_per_min": round(60.0 * len(jobs) / stats.wall_s, 3),
        "task_s_mean": round(float(task_s.mean()), 4),
        "task_s_p50": round(float(np.median(task_s)), 4),
        "task_s_p99": round(float(np.percentile(task_s, 99)), 4),
        "wall_per_run_s": round(per_run_s, 4),
        "overhead": round(1.0 - float(task_s.mean()) / per_run_s, 4),
        "load_before": [round(x, 2) for x in load0],
        "load_after": [round(x, 2) for x in load1],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m tools.sweep.bench", description=__doc__.split("\n")[0]
    )
    p.add_argument("--config", default="configs/sim.toml")
    p.add_argument("--runs", type=int, default=8, help="runs per cluster size (even)")
    p.add_argument("--duration", type=float, default=3.0, help="sim seconds per run")
    p.add_argument("--out", help="folder (default: a temporary one, removed)")
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="sweep-bench-") as tmp:
        out = Path(a.out or tmp)
        rows = [measure(a.config, out, w, a.runs, a.duration) for w in (1, 2)]
        ratio = rows[1]["runs_per_min"] / rows[0]["runs_per_min"]
        worst_overhead = max(r["overhead"] for r in rows)
        res = {"rows": rows, "ratio_2_to_1": round(ratio, 3), "cpus": os.cpu_count()}
        print(f"{'workers':>7} {'runs':>4} {'wall s':>7} {'runs/min':>8} {'task p50':>8} "
              f"{'task p99':>8} {'overhead':>8}  load before -> after")  # fmt: skip
        for r in rows:
            print(
                f"{r['workers']:>7} {r['runs']:>4} {r['wall_s']:>7.1f} {r['runs_per_min']:>8.2f} "
                f"{r['task_s_p50']:>8.2f} {r['task_s_p99']:>8.2f} {100 * r['overhead']:>7.1f}%"
                f"  {r['load_before']} -> {r['load_after']}"
            )
        ok_ratio, ok_over = ratio >= RATIO_GOAL, worst_overhead <= OVERHEAD_GOAL
        met = {True: "met", False: "NOT met"}
        print(f"2 workers / 1 worker: {ratio:.2f}x runs per minute (goal >= {RATIO_GOAL}): "
              f"{met[ok_ratio]}")  # fmt: skip
        print(f"scheduling overhead: at most {100 * worst_overhead:.1f} % of a run "
              f"(goal <= {100 * OVERHEAD_GOAL:.0f} %): {met[ok_over]}")  # fmt: skip
        if a.out:
            (out / "bench.json").write_text(json.dumps(res, indent=1) + "\n")
    return 0 if ok_ratio and ok_over else 1


if __name__ == "__main__":
    sys.exit(main())
