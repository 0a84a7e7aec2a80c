"""A scripted stand-in for the console server, to test the page alone in a browser.

It speaks docs/console_protocol.md with server.py's routes (/ the page and its files,
/runs, /api/runs, /ws): says hello (the first client gets control, the others view),
streams tick messages and JPEG frames that the test sets, records every command the page
sends and answers each with an ack (ok, or the refusal the test asked for; a viewer's "view
only", except ESTOP, as server.py does), and refuses a websocket whose Origin is not its
own. It has no loop behind it: what the loop does with a command is the business of the
real-stack tests (test_browser_stack.py); this one checks what the page shows and sends.
"""

from __future__ import annotations

import asyncio
import json
import struct
import threading
import time
from pathlib import Path

import cv2
import numpy as np
from aiohttp import WSMsgType, web

STATIC = Path(__file__).resolve().parents[3] / "firmware_host" / "console" / "static"

CONFIG = {
    "image_w_px": 640,
    "image_h_px": 512,
    "b_max_gauss": 80.0,
    "b_min_gauss": 20.0,
    "f_max_hz": 40.0,
    "f_nominal_hz": 11.0,
    "region_radius_mm": 48.0,
    "heartbeat_ms": 100,
    "rate_hz": 100.0,
    "paths": ["O", "N", "line", "square", "figure8"],
    "camera_map": {"px_per_mm": 5.0, "u0_px": 320.0, "v0_px": 256.0},
}


def base_tick() -> dict:
    return {
        "type": "tick", "tick": 0, "t_ns": 0, "state": "RUNNING", "phase": "follow",
        "meas_x_mm": 0.0, "meas_y_mm": 0.0, "meas_heading_deg": 0.0, "track_score": 0.9,
        "lost": 0, "est_x_mm": 0.0, "est_y_mm": 0.0, "est_heading_deg": 0.0,
        "cross_track_mm": 0.5, "heading_err_deg": 2.0, "b_gauss": 60.0, "f_hz": 11.0,
        "direction_deg": 10.0, "i_x_amp": 1.0, "i_y_amp": 0.5, "i_z_amp": -0.2,
        "sense_x_amp": 0.99, "sense_y_amp": 0.49, "sense_z_amp": -0.21,
        "meas_u_px": 320.0, "meas_v_px": 256.0, "est_u_px": 321.0, "est_v_px": 257.0,
        "ref_u_px": 340.0, "ref_v_px": 250.0, "box_px": [300.0, 246.0, 40.0, 20.0],
        "tick_us": 900.0, "latency_us": 12000.0, "deadline_misses": 0, "loop_hz": 100.0,
        "reason": None, "manual": False, "recording": False,
    }  # fmt: skip


def jpeg_frame(w: int, h: int, k: int) -> bytes:
    """A gray dish with a dark swimmer moving along x: frame k."""
    img = np.full((h, w), 150, np.uint8)
    cv2.circle(img, (w // 2, h // 2), min(w, h) // 2 - 4, 170, -1)
    u = w // 4 + (k * 3) % (w // 2)
    cv2.rectangle(img, (u - 18, h // 2 - 6), (u + 18, h // 2 + 6), 40, -1)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])
    assert ok
    return buf.tobytes()


class FakeConsoleServer:
    """Run in a thread of its own: start(), .url, then stop(). Thread-safe getters."""

    def __init__(self) -> None:
        self.commands: list[dict] = []
        self.refuse: dict[str, str] = {}  # kind -> message: answer it ok=False
        self.gen = 0
        self.tick = base_tick()
        self.path_px: list[list[float]] = []
        self.refused_origins: list[str] = []
        self._lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._clients: list[web.WebSocketResponse] = []
        self._control: web.WebSocketResponse | None = None
        self._ready = threading.Event()
        self._stop: asyncio.Event | None = None
        self.port = 0

    # --- test side ---

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/"

    def sent(self, kind: str | None = None) -> list[dict]:
        with self._lock:
            return [c for c in self.commands if kind is None or c.get("kind") == kind]

    def set_tick(self, **fields) -> None:
        with self._lock:
            self.tick.update(fields)

    def reset(self, keep_clients: bool = False) -> int:
        """Forget the last test; returns the new generation, which every tick from now on
        carries as `test_gen` (the page ignores it; a test waits for it to know the page shows
        the reset state). Unless keep_clients, first wait for the last test's pages to go (so
        the next page gets control)."""
        deadline = time.monotonic() + 10
        while not keep_clients and self._clients and time.monotonic() < deadline:
            time.sleep(0.01)
        with self._lock:
            self.commands.clear()
            self.refuse.clear()
            self.gen += 1
            self.tick = base_tick()
            self.tick["test_gen"] = self.gen
            self.path_px = []
            return self.gen

    def start(self) -> None:
        threading.Thread(target=self._run, name="fake-console", daemon=True).start()
        if not self._ready.wait(10):
            raise RuntimeError("fake console server did not start")

    def stop(self) -> None:
        if self._loop and self._stop:
            self._loop.call_soon_threadsafe(self._stop.set)

    # --- server side ---

    def _run(self) -> None:
        asyncio.run(self._main())

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        app = web.Application()
        app.router.add_get("/ws", self._ws)
        app.router.add_get("/api/runs", self._runs)
        app.router.add_get("/", self._page("index.html"))
        app.router.add_get("/runs", self._page("runs.html"))
        app.router.add_static("/", STATIC)
        runner = web.AppRunner(app)
        await runner.setup()
        site = web.TCPSite(runner, "127.0.0.1", 0)
        await site.start()
        self.port = site._server.sockets[0].getsockname()[1]
        pump = asyncio.create_task(self._pump())
        self._ready.set()
        await self._stop.wait()
        pump.cancel()
        for ws in list(self._clients):
            await ws.close()
        await runner.cleanup()

    def _page(self, name: str):
        async def handler(request: web.Request) -> web.FileResponse:
            return web.FileResponse(STATIC / name)

        return handler

    async def _runs(self, request: web.Request) -> web.Response:
        name = "20261216T000000Z-sim-O"
        files = [f"/runs/{name}/{f}" for f in ("summary.json", "ticks.csv")]
        return web.json_response(
            {"runs": [{"name": name, "summary": "done: rmsd 1.2 mm", "files": files, "plots": []}]}
        )

    async def _ws(self, request: web.Request) -> web.StreamResponse:
        origin = request.headers.get("Origin", "")
        if origin != f"http://127.0.0.1:{self.port}":
            with self._lock:
                self.refused_origins.append(origin)
            return web.Response(status=403, text="foreign origin")
        ws = web.WebSocketResponse()
        await ws.prepare(request)
        role = "control" if self._control is None else "view"
        if role == "control":
            self._control = ws
        self._clients.append(ws)
        await ws.send_str(json.dumps({"type": "hello", "role": role, "config": CONFIG}))
        try:
            async for msg in ws:
                if msg.type != WSMsgType.TEXT:
                    continue
                cmd = json.loads(msg.data)
                cmd["_t"] = time.monotonic()
                with self._lock:
                    self.commands.append(cmd)
                    refusal = self.refuse.get(cmd.get("kind"))
                if ws is not self._control and cmd.get("kind") != "ESTOP":
                    ack = {"ok": False, "message": "view only"}
                elif refusal is not None:
                    ack = {"ok": False, "message": refusal}
                else:
                    ack = {"ok": True, "message": ""}
                await ws.send_str(
                    json.dumps({"type": "ack", "seq": cmd.get("seq"), "tick": 0, **ack})
                )
        finally:
            self._clients.remove(ws)
            if self._control is ws:
                self._control = None
        return ws

    async def _pump(self) -> None:
        """Ticks at 20 Hz, a frame every second tick (10 fps), the path when it changes: the
        page's tests wait on what it shows, never on the rate, and each tick is a redraw that
        Chromium renders in software (0.52 s of CPU a second at 50 Hz / 17 fps, 0.36 here)."""
        k = 0
        sent_path: list | None = None
        w, h = CONFIG["image_w_px"], CONFIG["image_h_px"]
        while True:
            await asyncio.sleep(0.05)
            k += 1
            with self._lock:
                self.tick["tick"] = k
                self.tick["t_ns"] = k * 50_000_000
                text = json.dumps(self.tick)
                path = list(self.path_px)
            frame = (
                struct.pack("<QQ", k, k * 50_000_000) + jpeg_frame(w, h, k) if k % 2 == 0 else None
            )
            for ws in list(self._clients):
                try:
                    await ws.send_str(text)
                    if path != sent_path:
                        await ws.send_str(
                            json.dumps({"type": "path", "name": "x", "points_px": path})
                        )
                    if frame is not None:
                        await ws.send_bytes(frame)
                except ConnectionError:
                    pass
            sent_path = path
