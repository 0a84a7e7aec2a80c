"""`run --record` on the wall clock: what the loop keeps (tick p50/p99, misses) and what the
recorder process writes (frames written / dropped), with and without recording.

    python -m tools.bench_record [--config configs/sim.toml] [--duration S] [--repeat N]
                                 [--modes none,raw,overlay,overlay@25] [--out DIR]

Each case is one `python -m firmware_host run --realtime --path O` in its own process, as a
user runs it, with the wall-clock watchdogs widened (as the console's figures are) so that a
stall of a shared machine does not end the run SAFE. `overlay@25` is `--record overlay
--record-fps 25`. Prints one row per run and the load average before and after; the rows
go to DIR/bench_record.json. Wall-clock figures: noisy on a shared machine, compare the
rows of one invocation.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

WIDE_WATCHDOGS = [
    "safety.stale_frame_s=1.0", "safety.camera_timeout_s=2.0", "safety.max_miss_streak=1000",
    "safety.tick_hard_limit_ms=1000", "safety.progress_timeout_s=60",
]  # fmt: skip


def run_case(config: str, mode: str, duration_s: float, out: Path) -> dict:
    """One run; its summary's figures for this table."""
    argv = [sys.executable, "-m", "firmware_host", "run", "--config", config, "--path", "O"]
    argv += ["--out", str(out), "--realtime", "--duration", str(duration_s)]
    argv += ["--name", f"bench-{mode.replace('@', '-')}"]
    for s in WIDE_WATCHDOGS:
        argv += ["--set", s]
    if mode != "none":
        kind, _, fps = mode.partition("@")
        argv += ["--record", kind] + (["--record-fps", fps] if fps else [])
    p = subprocess.run(argv, capture_output=True, text=True)
    folder = next(
        (line.split(": ", 1)[1] for line in p.stdout.splitlines() if line.startswith("run folder")),
        None,
    )
    if folder is None:
        return {"mode": mode, "exit": p.returncode, "error": (p.stderr or p.stdout)[-300:]}
    s = json.loads((Path(folder.removesuffix(" (incomplete)")) / "summary.json").read_text())
    tick = s["stage_ms"]["tick"]
    rec = s.get("recording") or {}
    return {
        "mode": mode,
        "exit": p.returncode,
        "tick_p50_ms": tick["p50"],
        "tick_p99_ms": tick["p99"],
        "misses": s["deadline_misses"],
        "periods": s["periods"],
        "written": rec.get("frames"),
        "dropped": rec.get("dropped"),
        "failed": rec.get("failed"),
        "file_mb": _mb(Path(folder) / rec["file"]) if rec.get("file") else None,
    }


def _mb(path: Path) -> float | None:
    return round(path.stat().st_size / 1e6, 1) if path.is_file() else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/sim.toml")
    ap.add_argument("--duration", type=float, default=8.0)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--modes", default="none,raw,overlay,overlay@25")
    ap.add_argument("--out", default=None, help="where the runs go (default: a temp folder)")
    a = ap.parse_args(argv)
    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="bench_record-"))
    load0 = os.getloadavg()
    rows = []
    for _ in range(a.repeat):  # interleaved: the machine's load changes over the runs
        for mode in a.modes.split(","):
            row = run_case(a.config, mode, a.duration, out)
            rows.append(row)
            print(json.dumps(row), flush=True)
    load1 = os.getloadavg()
    print(f"load average before {load0[0]:.2f} {load0[1]:.2f}, after {load1[0]:.2f} {load1[1]:.2f}")
    (out / "bench_record.json").write_text(
        json.dumps({"rows": rows, "load_before": load0, "load_after": load1}, indent=1)
    )
    print(f"runs and bench_record.json in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
