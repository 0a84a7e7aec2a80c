"""tools.sweep on real Dask (issue 15): no mock, 127.0.0.1 only, every process started here
is stopped here, on every way out.

1. A LocalCluster of 2 workers: three very short runs of path O; the table is complete, a run
   made twice gives the same row (timing columns aside), a rerun skips the finished runs.
2. A separately started `dask scheduler` and two `dask worker` processes (subprocesses, a
   free port): the sweep's command line against them; one worker is SIGKILLed in the middle
   of a run, which is then retried on the other; the table is complete.

One module: one pytest-xdist group (tests/conftest.py), so that the two clusters never run
at once. Each run is 0.3 s of simulated time (~1-2 s of a core, most of it the plots).
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from tools.sweep import engine, journal, plan, report, spec, table

CONFIG = "configs/sim.toml"
REPO = Path(__file__).resolve().parents[2]


def _spec_text(runs: int) -> str:
    return f"""
[sweep]
name = "tiny"
paths = ["O"]
duration_s = 0.3
sampling = "lhs"
runs = {runs}
seed = 7

[vary]
"sim.swimmer.speed_gain" = {{ uniform = [0.5, 1.0] }}
"sim.camera.latency_frames" = [1, 2]

[success]
exit_ok = true
max = {{ rmsd_mm = 3.0 }}
"""


def _deterministic(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if not table.is_timing(k)} for r in rows]


@pytest.fixture(scope="module")
def local_client():
    with engine.dask_client(workers=2) as client:
        yield client


def test_local_cluster_sweep_is_complete_deterministic_and_resumes(tmp_path, local_client):
    s = spec.parse(_spec_text(3))
    jobs = plan.make_plan(s, CONFIG)
    said: list[str] = []
    res_a, st_a = engine.run_sweep(
        jobs, CONFIG, tmp_path / "a", client=local_client, progress=False, echo=said.append
    )
    assert (st_a.executed, st_a.skipped, st_a.errors, st_a.workers) == (3, 0, 0, 2)
    assert len(said) == 3 and said[-1].startswith("[3/3] run ")
    rows_a = table.rows(jobs, res_a, s)
    assert [r["run"] for r in rows_a] == [0, 1, 2]
    assert all(r["status"] == "ok" and r["exit_code"] == 0 for r in rows_a)
    assert all(r["success"] and r["ticks"] > 0 and r["rmsd_mm"] >= 0 for r in rows_a)
    assert len({r["pid"] for r in rows_a}) == 2  # both workers ran
    for r in res_a.values():  # one thread of each kind per worker
        assert r["threads"] == {
            "cv2_threads": 1,
            "OMP_NUM_THREADS": "1",
            "OPENBLAS_NUM_THREADS": "1",
        }
        assert (tmp_path / "a" / r["run_dir"] / "summary.json").is_file()

    # an interrupted sweep: runs 0 and 2 finished, run 1 not; the rerun makes run 1 only
    b = tmp_path / "b"
    b.mkdir()
    done = journal.load(tmp_path / "a" / journal.FILE)
    for j in (jobs[0], jobs[2]):
        journal.append(b / journal.FILE, done[j.key])
    res_b, st_b = engine.run_sweep(
        jobs, CONFIG, b, client=local_client, progress=False, echo=said.append
    )
    assert (st_b.executed, st_b.skipped) == (1, 2)
    assert [p.name for p in (b / "runs").iterdir()] == [jobs[1].key]
    rows_b = table.rows(jobs, res_b, s)
    assert _deterministic(rows_b) == _deterministic(rows_a)  # run 1 made twice: the same row
    _, st_c = engine.run_sweep(jobs, CONFIG, b, client=local_client, progress=False)
    assert (st_c.executed, st_c.skipped) == (0, 3)

    table.write(rows_b, b)
    rep = report.write(rows_b, jobs, s, CONFIG, b).read_text()
    assert "Success: 3 of 3 (100.0 %)" in rep and (b / "heatmaps.png").stat().st_size > 0
    assert jobs[1].command(CONFIG) in rep
    with open(b / "results.csv") as f:
        assert len(list(csv.DictReader(f))) == 3


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture
def external_cluster(tmp_path):
    """`dask scheduler` and two `dask worker --no-nanny` on 127.0.0.1: (address, worker pid
    by address). The scheduler retries a run whose worker died once, as the README says."""
    from distributed import Client

    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = (
        os.environ
        | engine.ONE_THREAD_ENV
        | {
            "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "1",
            "DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION": "1.0",
        }
    )
    log = open(tmp_path / "cluster.log", "w")
    procs: list[subprocess.Popen] = []
    try:
        local = ["--host", "127.0.0.1", "--no-dashboard", "--dashboard-address", "127.0.0.1:0"]
        cmds = [["distributed.cli.dask_scheduler", "--port", str(port), *local]]
        cmds += [["distributed.cli.dask_worker", addr, "--nthreads", "1", "--no-nanny", *local,
                  "--name", f"w{i}"] for i in range(2)]  # fmt: skip
        for c in cmds:  # `dask scheduler` / `dask worker`, by module: this venv's, not PATH's
            procs.append(subprocess.Popen(
                [sys.executable, "-m", *c], env=env, cwd=REPO, stdout=log, stderr=log))  # fmt: skip
        with Client(addr, timeout="60s") as c:
            c.wait_for_workers(2, timeout=60)
            pids = c.run(os.getpid)
        assert sorted(pids.values()) == sorted(p.pid for p in procs[1:])
        yield addr, pids
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
        for p in procs:
            p.wait(timeout=30)
        log.close()


def _busy_worker(out: Path, done: set[str], pids: set[int]) -> tuple[str, int] | None:
    """A run in the middle of its work and its worker's pid: started (attempts names the
    pid), not reported, not past its last line."""
    for marker in sorted((out / "runs").glob("*/attempts")):
        key = marker.parent.name
        pid = int(marker.read_text().split()[-1])
        log = marker.parent / "run.log"
        ended = log.exists() and any(ln.startswith("exit ") for ln in log.read_text().splitlines())
        if key not in done and pid in pids and not ended:
            return key, pid
    return None


def test_external_cluster_worker_killed_mid_run_is_retried_on_the_other(tmp_path, external_cluster):
    addr, pids = external_cluster
    spec_path = tmp_path / "tiny.toml"
    spec_path.write_text(_spec_text(3))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "tools.sweep", "--config", CONFIG, "--spec", str(spec_path),
           "--out", str(out), "--scheduler", addr, "--no-progress"]  # fmt: skip
    err = open(tmp_path / "sweep.err", "w")
    sweep = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=err, text=True)
    guard = threading.Timer(180, sweep.kill)  # a hung sweep fails the test, never hangs it
    guard.start()
    lines, done, killed = [], set(), None
    try:
        for line in sweep.stdout:
            lines.append(line)
            if line.startswith("["):
                done.add(line.split()[3].rstrip(":"))
                if killed is None:
                    killed = _busy_worker(out, done, set(pids.values()))
                    if killed is not None:
                        os.kill(killed[1], signal.SIGKILL)
        rc = sweep.wait(timeout=60)
    finally:
        guard.cancel()
        if sweep.poll() is None:
            sweep.kill()
            sweep.wait()
        err.close()
    text = "".join(lines)
    assert rc == 0, text + (tmp_path / "sweep.err").read_text()
    assert killed is not None, text
    assert "note:" not in text  # the scheduler retries once, as the engine wants
    assert "3 runs made, 0 skipped (done before), 0 errors" in text
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["run"]) for r in rows] == [0, 1, 2]
    assert all(r["status"] == "ok" and r["exit_code"] == "0" for r in rows)
    victim = next(r for r in rows if r["key"] == killed[0])
    survivor = next(a for a, p in pids.items() if p != killed[1])
    assert victim["attempts"] == "2" and victim["worker"] == survivor
    lines_of = (out / "runs" / killed[0] / "attempts").read_text().split("\n")
    assert [ln.split()[-1] for ln in lines_of if ln] == [str(killed[1]), str(pids[survivor])]
    summary = json.loads((out / victim["run_dir"] / "summary.json").read_text())
    assert summary["ticks"] == int(victim["ticks"])
    shutil.rmtree(out / "runs")  # the run folders are large; the table has what is asserted
