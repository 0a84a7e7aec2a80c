"""One run of a sweep, on a worker: `python -m firmware_host run` in-process, its summary back.

The worker gets a job (plain data: the run's arguments) and returns a result (plain data:
the exit code, summary.json's figures, where the run folder is, how long it took); frames
and tick logs stay in the run folder. Each run's output root is OUT/runs/<key>/: the run
folder firmware_host makes inside it, `run.log` (what the command printed) and `attempts`
(one line per start: a second line means the first attempt's worker died; its partial run
folder is removed before the retry).

Threads: one per worker. OMP/OpenBLAS/MKL are set by the worker's environment before numpy
is imported (tools.sweep.engine.ONE_THREAD_ENV, and Dask's nanny does the same); OpenCV's
own pool is set here, cv2.setNumThreads(1), before each run (idempotent).

Not RT-safe (a whole run).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import time
import traceback
from pathlib import Path
from typing import Any

ATTEMPTS = "attempts"
RUN_LOG = "run.log"


def _one_thread() -> dict[str, Any]:
    import cv2

    cv2.setNumThreads(1)
    env = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    return {"cv2_threads": cv2.getNumThreads(), **env}


def _start_attempt(root: Path) -> int:
    """Count this start in root/attempts and clear what a dead attempt left behind."""
    root.mkdir(parents=True, exist_ok=True)
    marker = root / ATTEMPTS
    n = len(marker.read_text().splitlines()) + 1 if marker.exists() else 1
    for p in root.iterdir():
        if p.is_dir():
            shutil.rmtree(p)
        elif p.name != ATTEMPTS:
            p.unlink()
    with open(marker, "a") as f:
        f.write(f"{n} {socket.gethostname()} pid {os.getpid()}\n")
    return n


def _worker_address() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return f"local pid {os.getpid()}"


def run_one(job: dict[str, Any]) -> dict[str, Any]:
    """Run job["argv"] (firmware_host.cli.main's arguments, --out set to the run's root
    OUT/runs/<key>) and return its result: exit code, summary, run folder (relative to OUT),
    attempts, task seconds, worker. An exception in the run is a result (status "error"),
    never raised: only a worker's death fails the task."""
    out = Path(job["out"])
    root = out / "runs" / job["key"]
    threads = _one_thread()
    attempt = _start_attempt(root)
    argv = [*job["argv"]]
    argv[argv.index("--out") + 1] = str(root)
    t0 = time.perf_counter_ns()
    code, error = None, None
    with open(root / RUN_LOG, "w") as log:
        with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
            try:
                from firmware_host import cli

                code = cli.main(argv)
            except SystemExit as e:  # argparse's own refusal: bad input
                code = e.code if isinstance(e.code, int) else 2
            except Exception as e:  # the run's traceback goes to run.log; the table says what
                traceback.print_exc()
                error = f"{type(e).__name__}: {e}"
    task_s = (time.perf_counter_ns() - t0) / 1e9
    folders = sorted(p for p in root.iterdir() if p.is_dir())
    summary = None
    if folders and (folders[-1] / "summary.json").is_file():
        summary = json.loads((folders[-1] / "summary.json").read_text())
    if error is None and summary is None:
        error = f"exit {code}: no summary.json ({_last_line(root / RUN_LOG)})"
    return {
        "key": job["key"],
        "status": "ok" if error is None else "error",
        "error": error,
        "exit_code": code,
        "final_line": _last_line(root / RUN_LOG),
        "summary": summary,
        "run_dir": str(folders[-1].relative_to(out)) if folders else str(root.relative_to(out)),
        "attempts": attempt,
        "task_s": round(task_s, 4),
        "worker": _worker_address(),
        "pid": os.getpid(),
        "threads": threads,
    }


def _last_line(path: Path) -> str:
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1] if lines else ""
