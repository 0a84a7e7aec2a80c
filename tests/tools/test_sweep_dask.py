"""tools.sweep on real Dask (issue 15): no mock, 127.0.0.1 only, every process started here
is stopped here, on every way out.

1. A LocalCluster of 2 workers: three very short runs of path O; the table is complete, a run
   made twice gives the same row (timing columns aside), a rerun skips the finished runs.
2. A separately started `dask scheduler` and two `dask worker` processes (subprocesses, a
   free port), the sweep connected by address; one worker is SIGKILLed in the middle of a
   run, which is then retried on the other; the table is complete.
3. The command line without a cluster: --check, the real bench refused, --report-only.

One module: one pytest-xdist group (tests/conftest.py), so that the two clusters never run
at once. Each run is 0.3 s of simulated time without its figures (run.plots = false: no
test reads them, and drawing them cost ~1 s of a core a run, three times the run itself), on
640 x 512 frames (tests/firmware_host/small_frames.py: a run's scene and ticks cost half),
but for the killed-worker test, whose kill needs a run in progress when a result comes.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from tests.firmware_host.small_frames import SMALL_FRAMES
from tools.sweep import cli as sweep_cli
from tools.sweep import engine, journal, plan, spec, table

CONFIG = "configs/sim.toml"
REPO = Path(__file__).resolve().parents[2]


# no test here is about frames: a quarter of the pixels, the same 10 px/mm (paths O and N fit)
_SMALL = "\n".join(f'"{k}" = {v}' for k, v in (s.split("=") for s in SMALL_FRAMES))


def _spec_text(runs: int, small: bool = True) -> str:
    frames = _SMALL if small else ""
    return f"""
[sweep]
name = "tiny"
paths = ["O"]
duration_s = 0.3
sampling = "lhs"
runs = {runs}
seed = 7

[set]
"run.plots" = false
{frames}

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
    with open(b / "results.csv") as f:
        assert [int(r["run"]) for r in csv.DictReader(f)] == [0, 1, 2]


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
    # a sweep left without workers would wait for them for ever: past this, the cluster is
    # stopped, the sweep's futures fail and so does the test (it never hangs)
    guard = threading.Timer(300, lambda: [p.kill() for p in procs])
    guard.start()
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
        guard.cancel()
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
    # full frames: a run lasts long enough that a result finds the other worker mid-run
    s = spec.parse(_spec_text(3, small=False))
    jobs = plan.make_plan(s, CONFIG)
    out = tmp_path / "out"
    said, done, killed = [], set(), []

    def on_result(line: str) -> None:
        """The sweep's line for each result (in the sweep's own thread): at the first that
        finds a worker in the middle of a run, that worker is SIGKILLed."""
        said.append(line)
        done.add(line.split()[3].rstrip(":"))
        if not killed:
            busy = _busy_worker(out, done, set(pids.values()))
            if busy is not None:
                os.kill(busy[1], signal.SIGKILL)
                killed.append(busy)

    results, stats = engine.run_sweep(
        jobs, CONFIG, out, scheduler=addr, progress=False, echo=on_result
    )
    text = "\n".join(said)
    assert killed, text
    assert not any(ln.startswith("note:") for ln in said)  # the scheduler retries once
    assert (stats.executed, stats.errors, stats.workers) == (3, 0, 2), text
    rows = table.rows(jobs, results, s)
    assert [r["run"] for r in rows] == [0, 1, 2]
    assert all(r["status"] == "ok" and r["exit_code"] == 0 for r in rows), text
    key, dead_pid = killed[0]
    victim = next(r for r in rows if r["key"] == key)
    survivor = next(a for a, p in pids.items() if p != dead_pid)
    assert victim["attempts"] == 2 and victim["worker"] == survivor
    starts = (out / "runs" / key / "attempts").read_text().splitlines()
    assert [ln.split()[-1] for ln in starts] == [str(dead_pid), str(pids[survivor])]
    summary = json.loads((out / victim["run_dir"] / "summary.json").read_text())
    assert summary["ticks"] == victim["ticks"] > 0  # the retry's own, complete run folder
    assert len([p for p in (out / "runs" / key).iterdir() if p.is_dir()]) == 1


def test_command_line_checks_refuses_and_reports_without_running(tmp_path, capsys):
    spec_path = tmp_path / "tiny.toml"
    spec_path.write_text(_spec_text(3))
    base = ["--config", CONFIG, "--spec", str(spec_path), "--out", str(tmp_path / "o")]
    assert sweep_cli.main([*base, "--check"]) == 0
    assert "sweep tiny: 3 runs of O (lhs)" in capsys.readouterr().out
    assert not (tmp_path / "o").exists()
    bench = ["--config", "configs/bench.example.toml", *base[2:]]
    assert sweep_cli.main(bench) == 2
    assert "only the simulated bench" in capsys.readouterr().err
    # a sweep in progress: one run in the journal, the table and report of that one
    jobs = plan.make_plan(spec.parse(_spec_text(3)), CONFIG)
    (tmp_path / "o").mkdir()
    r = {"key": jobs[1].key, "status": "ok", "error": None, "exit_code": 0, "attempts": 1,
         "final_line": "exit 0", "summary": {"rmsd_mm": 0.5, "final_state": "STOPPED"},
         "run_dir": "runs/x", "task_s": 1.0, "worker": "w", "pid": 1, "threads": None}  # fmt: skip
    journal.append(tmp_path / "o" / journal.FILE, r)
    assert sweep_cli.main([*base, "--report-only"]) == 0
    assert "2 of 3 runs not made yet" in capsys.readouterr().out
    with open(tmp_path / "o" / "results.csv") as f:
        assert [row["key"] for row in csv.DictReader(f)] == [jobs[1].key]
    rep = (tmp_path / "o" / "report.md").read_text()
    assert "Success: 1 of 1 (100.0 %)" in rep and jobs[1].command(CONFIG) in rep
    assert (tmp_path / "o" / "heatmaps.png").stat().st_size > 0
