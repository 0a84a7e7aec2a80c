"""`python -m firmware_host`: the command line.

    run     --config FILE --path NAME --out DIR [--duration S] [--seed N] [--realtime]
            [--calibration FILE] [--set section.key=value ...] [--path-scale fit|mm]
            [--format csv|parquet|both] [--quiet]
            [--record raw|overlay [--record-fps F]]
    doctor  --config FILE       check every configured device and driver, in plain words
    params  [--config FILE] [--json]   every config key with its default, unit and range
    console --config FILE [--port 8080] [--host H]   the loop and the operator console

Exit codes (firmware_host.exit_codes, the same table for every command and tool):
0 completed, 1 fault (SAFE), 2 bad input (one line on stderr naming it; nothing started),
3 operator stop (Ctrl-C, SIGTERM, console stop / e-stop), 4 coils NOT confirmed zero (takes
precedence). A run's last line says in words which it was.
"""

from __future__ import annotations

import argparse
import signal
import sys

from firmware_host.config import ConfigError
from firmware_host.exit_codes import ExitCode, final_line

EXIT_OK, EXIT_FAULT, EXIT_USAGE = ExitCode.COMPLETED, ExitCode.FAULT, ExitCode.BAD_INPUT


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, not a usage dump, saying what it was
        print(f"firmware_host: {final_line(EXIT_USAGE, message)}", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m firmware_host", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)
    r = sub.add_parser("run", help="run the closed loop on a path")
    r.add_argument("--config", required=True, help="TOML config file (configs/sim.toml)")
    r.add_argument(
        "--path", required=True, help="O, N, line, square, figure8, or a .csv / .svg file"
    )
    r.add_argument("--out", default="runs", help="folder for run folders (default runs/)")
    r.add_argument("--duration", type=float, help="longest run, s (run.duration_s)")
    r.add_argument("--seed", type=int, help="simulator seed (sim.seed)")
    r.add_argument("--realtime", action="store_true", help="pace the sim on the wall clock")
    r.add_argument("--name", help="run name (run.name)")
    r.add_argument(
        "--calibration",
        metavar="FILE",
        help="speed calibration from tools.characterize; replaces [servo.model]",
    )
    r.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override a config key (repeatable)",
    )
    from firmware_host import run_options

    run_options.add_run_arguments(r)  # --path-scale, --format, --quiet
    r.add_argument(
        "--record",
        choices=("raw", "overlay"),
        help="record the frames into the run folder: raw (lossless rec.avi) or overlay "
        "(overlay.mp4 for a talk: path, box, heading, reference drawn)",
    )
    r.add_argument(
        "--record-fps",
        type=float,
        metavar="F",
        help="frames a second recorded (default: the camera's rate, every frame)",
    )
    dp = sub.add_parser("doctor", help="check every configured device and driver")
    dp.add_argument("--config", required=True, help="TOML config file (configs/bench.toml)")
    pp = sub.add_parser("params", help="list every config key with unit, default and range")
    pp.add_argument("--config", help="also validate this file (with --json: its values too)")
    pp.add_argument(
        "--json", action="store_true", help="every key as JSON: type, unit, default, range, doc"
    )
    from firmware_host.console.options import add_arguments as console_arguments

    console_arguments(sub.add_parser("console", help="the loop and the operator console"))
    return p


class _Terminated(KeyboardInterrupt):
    """SIGTERM before the loop took its signals: an operator's stop, as Ctrl-C is."""


def _on_sigterm(signum, frame):
    raise _Terminated


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:  # until the loop installs its own (and after it gives them back)
        old_term = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread: the caller handles signals
        old_term = None
    try:
        return _main(args)
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


def _main(args) -> int:
    try:
        if args.cmd == "params":
            from firmware_host import config
            from firmware_host.bench_config import BenchConfig

            cfg = config.load(BenchConfig, args.config) if args.config else None
            if args.json:
                import json

                keys = config.describe_json(BenchConfig, cfg)
                print(json.dumps({"keys": keys}, indent=1, allow_nan=False))
            else:
                print("\n".join(config.describe(BenchConfig)))
            return int(EXIT_OK)
        if args.cmd == "doctor":
            from firmware_host.doctor import doctor

            rep = doctor(args.config)
            print(rep.text())
            return int(EXIT_USAGE if rep.unreadable else (EXIT_OK if rep.ok else EXIT_FAULT))
        if args.cmd == "console":
            from firmware_host.console.app import run_from_args as console_run

            return console_run(args)
        from firmware_host.session import run_from_args

        return run_from_args(args)
    except ConfigError as e:
        print(f"firmware_host: {final_line(EXIT_USAGE, _one_line(str(e)))}", file=sys.stderr)
        return int(EXIT_USAGE)
    except KeyboardInterrupt as e:  # Ctrl-C before the loop took over its signals: nothing live
        what = "SIGTERM" if isinstance(e, _Terminated) else "interrupted"
        print(final_line(ExitCode.OPERATOR_STOP, f"{what} before the run"), file=sys.stderr)
        return int(ExitCode.OPERATOR_STOP)


def _one_line(text: str) -> str:
    """A message for one stderr line: no newline may split it."""
    return " ".join(text.split("\n")) if "\n" in text else text
