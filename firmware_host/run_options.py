"""The command-line options of `run` (and `console`) about inputs and outputs, in one block:
--path-scale (how an SVG path file is sized), --format (the tick log as CSV, Parquet or both)
and --quiet (no progress bar).

--path-scale is the config key run.path_scale (a run's resolved config.toml says how its
drawing was sized); --format and --quiet change only what is written or shown, not the run.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from firmware_host.config import ConfigError

FORMATS = ("csv", "parquet", "both")
PATH_SCALES = ("fit", "mm")


@dataclass(frozen=True)
class RunOptions:
    """What `run` writes and shows besides the run itself: the tick log's formats and
    whether a progress bar may be drawn (firmware_host.progress: only on a terminal)."""

    log_format: str = "csv"
    progress: bool = False

    @property
    def tables(self) -> tuple[str, ...]:
        """The tick log's file formats: ("csv",), ("parquet",) or ("csv", "parquet")."""
        return ("csv", "parquet") if self.log_format == "both" else (self.log_format,)


def add_path_scale(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--path-scale",
        choices=PATH_SCALES,
        help="an SVG path file's size: fit = its larger side 40 mm (default), mm = the "
        "drawing's own units (refused if it leaves the dish) (run.path_scale)",
    )


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    """`run`'s options of this module."""
    add_path_scale(p)
    p.add_argument(
        "--format",
        dest="log_format",
        choices=FORMATS,
        default="csv",
        help="tick log as ticks.csv/timing.csv (default), as .parquet files (pip install "
        "-e '.[parquet]'), or both",
    )
    p.add_argument(
        "--quiet", action="store_true", help="no progress bar on stderr (none off a terminal)"
    )


def overrides(args: argparse.Namespace) -> list[str]:
    """The config overrides these options make (after --set: the option wins)."""
    scale = getattr(args, "path_scale", None)
    return [f'run.path_scale="{scale}"'] if scale else []


def run_options(args: argparse.Namespace) -> RunOptions:
    """`run`'s RunOptions; ConfigError (exit 2, nothing started) when Parquet is asked for
    and pyarrow is not installed."""
    opts = RunOptions(
        log_format=getattr(args, "log_format", "csv"),
        progress=not getattr(args, "quiet", False),
    )
    if "parquet" in opts.tables:
        from firmware_host.parquet_log import check_pyarrow

        try:
            check_pyarrow()
        except ImportError as e:
            raise ConfigError(str(e)) from None
    return opts
