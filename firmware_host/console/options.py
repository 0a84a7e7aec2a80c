"""The `console` subcommand's options (kept apart: the CLI builds its parser without
importing the server)."""

from __future__ import annotations


def add_arguments(p) -> None:
    """The `console` subcommand's options (firmware_host.cli)."""
    p.add_argument("--config", required=True, help="TOML config file (configs/sim.toml)")
    p.add_argument("--port", type=int, default=8080, help="HTTP port (default 8080)")
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to bind (default 127.0.0.1; any other needs the token printed at start)",
    )
    p.add_argument("--path", default="O", help="first path: O, N, line, square, figure8, a file")
    p.add_argument("--out", default="runs", help="folder for run folders (default runs/)")
    p.add_argument("--duration", type=float, help="longest run, s (default: until STOP)")
    p.add_argument("--name", help="run name (run.name)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override a config key (repeatable)",
    )
    from firmware_host.run_options import add_path_scale

    add_path_scale(p)  # --path-scale: the first path's and the uploads' SVG size
