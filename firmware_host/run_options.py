"""The command-line options of `run` (and `console`) about inputs and outputs, in one block:
--path-scale (how an SVG path file is sized).

--path-scale is the config key run.path_scale (a run's resolved config.toml says how its
drawing was sized).
"""

from __future__ import annotations

import argparse

PATH_SCALES = ("fit", "mm")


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


def overrides(args: argparse.Namespace) -> list[str]:
    """The config overrides these options make (after --set: the option wins)."""
    scale = getattr(args, "path_scale", None)
    return [f'run.path_scale="{scale}"'] if scale else []
