"""`python -m tools.sweep --config FILE --spec SPEC.toml --out DIR [--workers N]
[--scheduler ADDRESS] [--no-progress] [--check | --report-only]`

Every run of the spec (tools.sweep.spec) is `python -m firmware_host run` on the virtual
clock in its own folder under DIR/runs/, on Dask (tools.sweep.engine); then DIR/results.csv
(and .parquet), DIR/report.md and DIR/heatmaps.png. Rerunning the same command skips the
runs already finished. --check validates the spec and every run, and runs nothing;
--report-only writes the table and the report of the runs finished so far, and runs nothing
(while a sweep is still going, or after one was interrupted).

Exit codes (firmware_host.exit_codes): 0 every run made (failed runs included: they are the
sweep's findings), 1 some runs ended in an error (their workers died twice, or an exception),
2 bad input (one line; nothing run), 3 interrupted (Ctrl-C: what finished is kept).
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from firmware_host.config import ConfigError
from firmware_host.exit_codes import ExitCode


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        print(f"tools.sweep: {message}", file=sys.stderr)
        raise SystemExit(int(ExitCode.BAD_INPUT))


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m tools.sweep", description=__doc__.split("\n")[0])
    p.add_argument("--config", required=True, help="a simulated bench's config (configs/sim.toml)")
    p.add_argument("--spec", required=True, help="the sweep spec (sweeps/robustness.toml)")
    p.add_argument("--out", required=True, help="folder for the runs, the table, the report")
    p.add_argument("--workers", type=int, help="LocalCluster workers (default: the cores)")
    p.add_argument("--scheduler", help="an existing Dask scheduler, tcp://host:8786")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (one line a run)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--check", action="store_true", help="validate the spec and runs; run none")
    mode.add_argument(
        "--report-only", action="store_true", help="table and report of the finished runs"
    )
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    from tools.sweep import engine, journal, plan, spec

    try:
        if args.workers is not None and args.workers < 1:
            raise ConfigError(f"--workers {args.workers}: at least 1")
        if args.workers is not None and args.scheduler:
            raise ConfigError("--workers is for the embedded LocalCluster, not with --scheduler")
        sw = spec.load(args.spec)
        jobs = plan.make_plan(sw, args.config)
        out = Path(args.out)
        if out.exists() and not out.is_dir():
            raise ConfigError(f"--out {out} is a file, not a folder")
    except ConfigError as e:
        print(f"tools.sweep: {e}", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
    print(f"sweep {sw.name}: {len(jobs)} runs of {', '.join(sw.paths)} ({sw.sampling})")
    if args.check:
        return int(ExitCode.COMPLETED)
    if args.report_only:
        done = journal.load(out / journal.FILE)
        results = {j.key: done[j.key] for j in jobs if j.key in done}
        stats = engine.SweepStats(skipped=len(results))
        return _write(jobs, results, sw, args.config, out, stats, len(jobs))
    out.mkdir(parents=True, exist_ok=True)
    (out / "spec.toml").write_text(sw.text)
    shutil.copyfile(args.config, out / "config.toml")
    try:
        results, stats = engine.run_sweep(
            jobs,
            args.config,
            out,
            workers=args.workers,
            scheduler=args.scheduler,
            progress=not args.no_progress,
        )
    except KeyboardInterrupt:
        print("interrupted: the finished runs are kept; rerun to go on", file=sys.stderr)
        return int(ExitCode.OPERATOR_STOP)
    except (OSError, TimeoutError) as e:  # no scheduler at that address, a port refused
        where = f"the scheduler at {args.scheduler}" if args.scheduler else "a LocalCluster"
        print(f"tools.sweep: cannot start on {where}: {e}", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
    return _write(jobs, results, sw, args.config, out, stats, len(jobs))


def _write(jobs, results, sw, config: str, out: Path, stats, n_planned: int) -> int:
    """The table and the report; the closing lines; the exit code."""
    from tools.sweep import report, table

    rows = table.rows(jobs, results, sw)
    files = table.write(rows, out)
    line = (
        f"{stats.executed} runs made, {stats.skipped} skipped (done before), "
        f"{stats.errors} errors; {stats.workers} workers, {stats.wall_s:.1f} s"
    )
    if len(rows) < n_planned:
        line += f"; {n_planned - len(rows)} of {n_planned} runs not made yet"
    rep = report.write(rows, jobs, sw, config, out, stats_line=line)
    n_ok = sum(bool(r["success"]) for r in rows)
    print(line)
    print(f"success {n_ok}/{len(rows)}; table {', '.join(map(str, files))}; report {rep}")
    errors = sum(r["status"] != "ok" for r in rows)
    return int(ExitCode.FAULT if errors else ExitCode.COMPLETED)
