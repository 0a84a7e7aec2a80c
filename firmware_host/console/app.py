"""`python -m firmware_host console`: the loop and the operator console, as two processes.

    console --config FILE [--port 8080] [--host H] [--path NAME] [--out DIR] [--duration S]
            [--set section.key=value ...]

This process (the loop's) creates the shared-memory blocks (record ring, frame ring, command
slot), starts the server process (firmware_host.console.server) on them, prints the URL, and
runs the loop as `firmware_host run` does, writing the run folder. The loop ticks in ARMED
with the coils at zero until the operator selects the swimmer and presses START; the run
lasts until STOP, Ctrl-C or --duration. On every exit path the coils are zeroed first (the
loop's safety chain), then the server is stopped and the blocks are unlinked. The server
ignores SIGINT: Ctrl-C is this process's to handle.

The simulated bench runs in real time here (the console paces the sim on the wall clock).
"""

from __future__ import annotations

import json
import os
import secrets
import selectors
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

from firmware_host.console.ring import FrameRing, RecordRing, ShmRecordSink, frame_slots
from firmware_host.console.slot import CommandSlot, ShmCommandSource
from firmware_host.console.spec import ServerSpec, is_loopback
from firmware_host.console.validate import Limits

FRAMES_PER_S = 20.0  # copied into the frame ring: the browser is asked for >= 15
DEFAULT_DURATION_S = 36000.0  # the longest run the config allows: "until STOP or Ctrl-C"
_START_TIMEOUT_S = 30.0


def image_shape(cfg) -> tuple[int, ...]:
    """The camera image's shape, for the frame ring's slot size."""
    if cfg.run.backend == "sim":
        return (cfg.sim.camera.height_px, cfg.sim.camera.width_px)
    for sub in ("vimba", "opencv"):  # a real camera: its configured size, colour to be safe
        p = getattr(cfg.camera, sub, None)
        h, w = getattr(p, "height_px", None), getattr(p, "width_px", None)
        if h and w:
            return (int(h), int(w), 3)
    return (1024, 1280, 3)


class ConsoleLink:
    """The loop process's end of the console: the blocks, the server process, and the
    sink / command source the loop is built with. Use as a context manager."""

    def __init__(
        self,
        limits: Limits,
        shape: tuple[int, ...],
        *,
        frame_every: int,
        out_dir: str | os.PathLike = "runs",
        run_dir: str | os.PathLike = "",
        host: str = "127.0.0.1",
        port: int = 8080,
        clock_origin_ns: int = 0,
        path_name: str = "",
        path_points_px: list | None = None,
        record_fps_hz: float = 0.0,
        record_max_s: float = 600.0,
    ) -> None:
        self.token = None if is_loopback(host) else secrets.token_urlsafe(16)
        self.records = RecordRing.create(256)
        # deep enough that the server's recorder may lag a fraction of a second at the
        # camera's rate without losing a frame (Record writes every one)
        fps = record_fps_hz or limits.rate_hz
        self.frames = FrameRing.create(shape, n_slots=frame_slots(fps))
        self.slot = CommandSlot.create()
        self.sink = ShmRecordSink(self.records, self.frames, frame_every)
        self.commands = ShmCommandSource(self.slot)
        self.spec = ServerSpec(
            records=self.records.name,
            frames=self.frames.name,
            slot=self.slot.name,
            limits=limits.to_json(),
            out_dir=str(out_dir),
            run_dir=str(run_dir),
            host=host,
            port=port,
            token=self.token,
            clock_origin_ns=clock_origin_ns,
            path_name=path_name,
            path_points_px=path_points_px,
            record_fps_hz=fps,
            record_max_s=record_max_s,
        )
        self.proc: subprocess.Popen | None = None
        self.url: str | None = None

    def start(self) -> str:
        """Start the server process; returns its URL once it listens. Not RT-safe."""
        root = str(Path(__file__).resolve().parents[2])
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "firmware_host.console.server", "-"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
            text=True,
        )
        self.proc.stdin.write(json.dumps(asdict(self.spec)) + "\n")  # the token: not in argv
        self.proc.stdin.close()
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + _START_TIMEOUT_S
        line = ""
        while not line and time.monotonic() < deadline:
            if sel.select(timeout=0.1):
                line = self.proc.stdout.readline()
                if not line:
                    break  # the server ended before it listened
        sel.close()
        if not line:
            try:
                code = self.proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                code = None
            self.close()
            raise RuntimeError(f"console server did not start (exit code {code})")
        self.url = json.loads(line)["url"]
        return self.url

    def close(self) -> None:
        """Stop the server (SIGTERM, then kill), release and unlink the blocks. Idempotent."""
        proc, self.proc = self.proc, None
        if proc is not None:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            if proc.stdout is not None:
                proc.stdout.close()
        for block in (self.slot, self.frames, self.records):
            block.close()

    def __enter__(self) -> ConsoleLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def record_fps_hz(cfg) -> float:
    """Frames a second a recording gets: one per new camera frame, at most one per tick (the
    simulated camera's fps, or the loop's rate: at sync = camera, the camera's own)."""
    if cfg.run.backend == "sim":
        fps = float(cfg.sim.camera.fps)
        return fps if cfg.run.sync == "camera" else min(fps, cfg.run.rate_hz)
    return float(cfg.run.rate_hz)


def path_px(path, camera_map) -> list:
    """A servo.Path's points in image pixels (the page draws them)."""
    return [[round(u, 1), round(v, 1)] for u, v in (camera_map.to_px(x, y) for x, y in
                                                     path.points_mm)]  # fmt: skip


def run_from_args(args) -> int:
    """The console run: the loop in this process, the server in its own; the same run, run
    folder, summary and exit code as `firmware_host run` (session.execute_and_report)."""
    from firmware_host.config import ConfigError
    from firmware_host.run_options import overrides
    from firmware_host.session import execute_and_report, get_path, resolve_config

    cfg = resolve_config(
        args.config,
        list(args.set) + overrides(args),
        duration=args.duration if args.duration is not None else DEFAULT_DURATION_S,
        realtime=True,  # the operator watches: the simulated bench keeps wall-clock time
        name=args.name,
    )
    get_path(args.path, cfg)  # a bad path is refused before anything starts

    def attach(cfg, devices, run_dir, path) -> ConsoleLink:
        link = ConsoleLink(
            Limits.from_config(cfg, image_shape(cfg)[:2]),
            image_shape(cfg),
            frame_every=1,  # the loop offers a frame about console_frame_hz times a second
            out_dir=args.out,
            run_dir=run_dir,
            host=args.host,
            port=args.port,
            clock_origin_ns=getattr(devices.clock, "_origin_ns", 0),
            path_name=path.name,
            path_points_px=path_px(path, cfg.camera_map),
            record_fps_hz=record_fps_hz(cfg),
            record_max_s=cfg.run.console_record_max_s,
        )
        try:
            url = link.start()
        except RuntimeError as e:  # a port in use, an address not on this host: one line
            raise ConfigError(f"console: {e} on {args.host}:{args.port} (see above)") from None
        print(f"console: {url}", flush=True)
        if link.token:
            print(f"console: token {link.token} (bound to {args.host}: keep it private)")
        print("console: Ctrl-C stops the run (coils to zero first)", flush=True)
        return link

    return execute_and_report(cfg, args.path, args.out, console=attach)
