"""The sweep's engine: Dask distributed, an embedded LocalCluster or a cluster by address.

- LocalCluster (default): worker processes on 127.0.0.1, one thread each, as many as cores
  (--workers N), no dashboard; each worker's environment holds one BLAS/OpenMP thread
  (ONE_THREAD_ENV, set before the worker imports numpy).
- --scheduler tcp://host:8786: an existing cluster (`dask scheduler` / `dask worker`, or
  dask-jobqueue). The workers must see this checkout and OUT at the same paths.

A run whose worker dies is retried once on another worker, then recorded as an error with
the reason: Dask's own rescheduling with `distributed.scheduler.allowed-failures = 1` (set
here for the LocalCluster; for a cluster, start its scheduler with
DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=1: the engine says so if it is not). An
exception inside a run is not retried (it would fail the same way): the task returns it as
the run's error (tools.sweep.task).

Resume: every result is appended to OUT/results.jsonl as it arrives (tools.sweep.journal);
a rerun skips the keys that finished there. Timing (`SweepStats`): wall from the first
submit to the last result, beside the seconds each run spent inside its task.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tools.sweep import journal
from tools.sweep.plan import RunJob
from tools.sweep.task import ATTEMPTS, run_one

ONE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
ALLOWED_FAILURES = 1  # a run whose worker dies: one retry


@dataclass
class SweepStats:
    """How the sweep went: runs executed and skipped (resume), wall seconds from the first
    submit to the last result, the workers the cluster had."""

    executed: int = 0
    skipped: int = 0
    errors: int = 0
    wall_s: float = 0.0
    workers: int = 0


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None, echo=print) -> Iterator:
    """A distributed.Client: on a new LocalCluster, or on the cluster at `scheduler`. The
    LocalCluster and its worker processes are stopped on every way out."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler, timeout="30s") as client:
            n = client.run_on_scheduler(_allowed_failures)
            if n != ALLOWED_FAILURES:
                echo(
                    f"note: the scheduler at {scheduler} retries a run whose worker died {n} "
                    f"time(s) (distributed.scheduler.allowed-failures); start it with "
                    f"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES={ALLOWED_FAILURES} for one"
                )
            yield client
        return
    n = workers or os.cpu_count() or 1
    settings = {
        "distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
        # one run at a time per worker: none waits in a worker's queue (a worker's death
        # then costs only the run it was doing)
        "distributed.scheduler.worker-saturation": 1.0,
    }
    with dask.config.set(settings):
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",  # its HTTP server on loopback, any free port
            env=ONE_THREAD_ENV,
            silence_logs=logging.ERROR,
        )
    with cluster, Client(cluster) as client:
        yield client


def _allowed_failures(dask_scheduler=None) -> int:
    return int(dask_scheduler.allowed_failures)


def _error_result(job: RunJob, out: Path, exc: BaseException) -> dict[str, Any]:
    """A run whose task failed (its workers died): the reason, and the attempts its root
    recorded (when OUT is visible here)."""
    marker = out / "runs" / job.key / ATTEMPTS
    try:
        attempts = len(marker.read_text().splitlines())
    except OSError:
        attempts = None
    return {
        "key": job.key,
        "status": "error",
        "error": f"{type(exc).__name__}: {exc}",
        "exit_code": None,
        "final_line": "",
        "summary": None,
        "run_dir": f"runs/{job.key}",
        "attempts": attempts,
        "task_s": None,
        "worker": None,
        "pid": None,
        "threads": None,
    }


def run_sweep(
    jobs: list[RunJob],
    config: str,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    echo: Callable[[str], None] = print,
    client=None,
) -> tuple[dict[str, dict], SweepStats]:
    """Every job not yet finished in OUT/results.jsonl, on Dask (`client`: one already
    connected, else dask_client(workers, scheduler)); returns (result of every finished job
    by key, stats). An interrupted sweep (Ctrl-C) keeps what finished for the next rerun."""
    from distributed import as_completed
    from tqdm import tqdm

    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    log = out / journal.FILE
    done = journal.load(log)
    results = {j.key: done[j.key] for j in jobs if journal.finished(done.get(j.key))}
    todo = [j for j in jobs if j.key not in results]
    stats = SweepStats(skipped=len(results))
    if not todo:
        return results, stats
    cfg_abs = str(Path(config).resolve())
    given = contextlib.nullcontext(client) if client is not None else None
    with given or dask_client(workers, scheduler, echo) as client:
        stats.workers = len(client.scheduler_info(n_workers=-1)["workers"])
        t0 = time.perf_counter_ns()
        futures = {
            client.submit(
                run_one,
                {"key": j.key, "out": str(out), "argv": j.argv(cfg_abs, "-")},
                key=f"sweep-run-{j.key}",
                pure=False,
            ): j
            for j in todo
        }
        bar = tqdm(total=len(todo), unit="run", disable=not progress, dynamic_ncols=True)
        say = bar.write if progress else echo
        try:
            for i, fut in enumerate(as_completed(futures), 1):
                job = futures.pop(fut)
                try:
                    r = fut.result()
                except Exception as e:  # KilledWorker (its workers died), a lost result
                    r = _error_result(job, out, e)
                results[job.key] = r = journal.append(log, r)
                stats.executed += 1
                stats.errors += r["status"] != "ok"
                bar.update()
                say(_line(i, len(todo), job, r))
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
        finally:
            bar.close()
        stats.wall_s = (time.perf_counter_ns() - t0) / 1e9
    return results, stats


def _line(i: int, n: int, job: RunJob, r: dict) -> str:
    what = r["error"] if r["status"] != "ok" else f"exit {r['exit_code']}"
    where = f"on {r['worker']} (pid {r['pid']})" if r["worker"] else ""
    took = f"in {r['task_s']:.1f} s " if r["task_s"] is not None else ""
    return f"[{i}/{n}] run {job.index} {job.key}: {what} {took}{where}".rstrip()
