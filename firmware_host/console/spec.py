"""What the loop process hands the server process (app.py -> server.py), apart from the
server itself: the loop process builds a spec and never serves, so it does not import
aiohttp (server.py's import of it cost each `console` start ~0.26 s of CPU in the loop's
process, which then started the server in a process of its own anyway)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class ServerSpec:
    """Everything the server process needs, as JSON (written by app.py)."""

    records: str  # shared-memory block names
    frames: str
    slot: str
    limits: dict
    out_dir: str = "runs"
    run_dir: str = ""  # this run's folder: events.log is read from there
    host: str = "127.0.0.1"
    port: int = 8080
    token: str | None = None
    clock_origin_ns: int = 0  # the loop clock's zero on time.perf_counter_ns
    path_name: str = ""
    path_points_px: list | None = None
    record_fps_hz: float = 0.0  # frames a second while recording (0: limits' rate_hz)
    record_max_s: float = 600.0  # run.console_record_max_s


def is_loopback(host: str) -> bool:
    return host in ("127.0.0.1", "localhost", "::1") or host.startswith("127.")
