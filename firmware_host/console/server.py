"""The console server process: the page's files, `/ws` (docs/console_protocol.md), the run
history, and the checks that stand between a browser and the coils.

aiohttp rather than Starlette + uvicorn + websockets: one package (HTTP, websocket, static
files, a test client) on one asyncio loop we start ourselves in a plain process, with no
ASGI server to configure, fewer wheels for an offline lab PC, and an Origin check that is a
few lines before the upgrade.

The process reads the loop only through the rings and writes to it only through the command
slot (ring.py, slot.py). It ignores SIGINT (the loop process owns shutdown and ends this one
with SIGTERM), and exits by itself if the loop process goes away.

    python -m firmware_host.console.server -     (app.py starts it and writes the spec, a
                                                  line of JSON, to its stdin)
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import re
import secrets
import signal
import struct
import sys
import time
from collections import deque
from pathlib import Path

import numpy as np
from aiohttp import WSMsgType, web

from firmware_host.commands import Ack, Command, Kind
from firmware_host.console.history import list_runs, safe_run_file
from firmware_host.console.recorder import ConsoleRecorder, disk_free_bytes
from firmware_host.console.ring import FrameRing, RecordRing
from firmware_host.console.slot import CommandSlot
from firmware_host.console.spec import ServerSpec, is_loopback
from firmware_host.console.validate import Invalid, Limits, check
from firmware_host.ticklog import IDX, PHASE_NAMES, RECORD_FIELDS, STATE_NAMES

STATIC_DIR = Path(__file__).resolve().parent / "static"
TELEMETRY_PERIOD_S = 1 / 60  # the newest record 60 times a second: >= 50 Hz with margin
FRAME_POLL_S = 0.005
PUMP_PERIOD_S = 0.002  # queued commands and acks; a command for a free slot goes at once
RECORD_PERIOD_S = 0.01  # frames to the recorder: 1 frame at 100 fps, the ring holds ~32
NICE = -5  # the server process's nice value, where the OS allows it
EVENTS_PERIOD_S = 0.2
JPEG_QUALITY = 80
MAX_SENT_WIDTH_PX = 1280
MAX_PENDING = 64
TOKEN_COOKIE = "console_token"
_LOOPBACK = ("127.0.0.1", "localhost", "[::1]")
_REPLACEABLE = (Kind.HEARTBEAT, Kind.MANUAL_INPUT)  # only the newest one matters
_SAFE_RE = re.compile(r"-> SAFE: (.*)$")
_PX_PAIRS = (("meas", "meas_x_mm", "meas_y_mm"), ("est", "est_x_mm", "est_y_mm"),
             ("ref", "ref_x_mm", "ref_y_mm"))  # fmt: skip


def _num(x: float):
    return None if x != x else float(x)  # JSON has no NaN


class Client:
    def __init__(self, ws: web.WebSocketResponse) -> None:
        self.ws = ws
        self.role = "view"
        self.sending_frame = False


class ConsoleServer:
    """The server's state and routes. `app()` is the aiohttp application."""

    def __init__(self, spec: ServerSpec, records: RecordRing, frames: FrameRing,
                 slot: CommandSlot, free_bytes=disk_free_bytes) -> None:  # fmt: skip
        self.spec = spec
        self.limits = Limits.from_json(spec.limits)
        self.cam = self.limits.calibration()
        self.records, self.frames, self.slot = records, frames, slot
        self.out_dir = Path(spec.out_dir).resolve()
        self.clients: list[Client] = []  # in order of arrival: the first one controls
        self.pending: deque[Command] = deque()
        self.routes: dict[int, tuple[Client, int, Command]] = {}  # server seq -> origin
        self._posted_t_ns: dict[int, int] = {}  # server seq -> loop time it went into the slot
        self._seq = 0
        self._next_ack = slot.acks_since(0)[1]  # acks from before we started are not ours
        self._next_rec = 0
        self._tick_t_ns: deque[float] = deque(maxlen=200)
        self.deadline_misses = 0
        self.reason: str | None = None
        self.recording = False  # the loop acked RECORD on, and not yet off
        self._auto_off = False  # RECORD off sent by the server itself at record_max_s
        self.recorder = ConsoleRecorder(
            frames,
            Path(spec.run_dir or spec.out_dir),
            spec.record_fps_hz or self.limits.rate_hz,
            spec.record_max_s,
            self.limits.image_w_px * self.limits.image_h_px,
            free_bytes,
        )
        self.path_msg = {"type": "path", "name": spec.path_name,
                         "points_px": spec.path_points_px or []}  # fmt: skip
        self.events: deque[str] = deque(maxlen=50)
        self._events_pos = 0
        self.allowed_origins: set[str] = set()
        self.allowed_hosts: set[str] = set()
        self.set_port(spec.port)
        self.sent = {"ticks": 0, "frames": 0}

    def set_port(self, port: int) -> None:
        """The origins and Host headers this server answers (after binding: port 0)."""
        self.spec.port = port
        names = [*_LOOPBACK] + ([] if is_loopback(self.spec.host) else [self.spec.host])
        self.allowed_hosts = {f"{n}:{port}" for n in names}
        self.allowed_origins = {f"http://{h}" for h in self.allowed_hosts}

    # ---- HTTP -------------------------------------------------------------------------------
    def app(self) -> web.Application:
        app = web.Application(middlewares=[self._guard])
        app.router.add_get("/", self.index)
        app.router.add_get("/ws", self.websocket)
        app.router.add_get("/api/params", self.api_params)
        app.router.add_get("/api/runs", self.api_runs)
        app.router.add_get("/api/stats", self.api_stats)
        app.router.add_get("/runs", self.runs_page)
        app.router.add_get("/runs/{folder}/{file:.+}", self.run_file)
        if STATIC_DIR.is_dir():  # the page's files, by the names index.html uses: last
            app.router.add_static("/", STATIC_DIR)
        app.on_startup.append(self._start_tasks)
        app.on_cleanup.append(self._stop_tasks)
        return app

    @web.middleware
    async def _guard(self, request: web.Request, handler):
        """The token (non-loopback --host) and, on loopback, the Host header (a foreign
        site's name rebound to 127.0.0.1 must not reach the API)."""
        tok = self.spec.token
        if tok is None:
            if request.host not in self.allowed_hosts:
                return web.Response(status=403, text="unknown Host")
            return await handler(request)
        given = request.query.get("token") or request.cookies.get(TOKEN_COOKIE) or ""
        if not secrets.compare_digest(given.encode(), tok.encode()):
            return web.Response(status=401, text="token required: open the URL printed at start")
        resp = await handler(request)
        if request.query.get("token") and isinstance(resp, web.StreamResponse):
            resp.set_cookie(TOKEN_COOKIE, tok, httponly=True, samesite="Strict")
        return resp

    async def index(self, request: web.Request) -> web.StreamResponse:
        page = STATIC_DIR / "index.html"
        if page.is_file():
            return web.FileResponse(page)
        return web.Response(text="console server running; the page (static/index.html) is "
                                 "not installed", content_type="text/plain")  # fmt: skip

    async def api_params(self, request: web.Request) -> web.Response:
        return web.json_response(self.limits.to_json())

    async def api_stats(self, request: web.Request) -> web.Response:
        """What the server has sent and dropped (for tools.bench_console)."""
        return web.json_response({
            "ticks_sent": self.sent["ticks"], "frames_sent": self.sent["frames"],
            "clients": len(self.clients), "pending": len(self.pending),
            "records_dropped": self.records.dropped, "frames_dropped": self.frames.dropped,
            "acks_dropped": self.slot.acks_dropped, "t_s": time.monotonic(),
            "nice": os.getpriority(os.PRIO_PROCESS, 0), **self.recorder.stats(),
        })  # fmt: skip

    async def api_runs(self, request: web.Request) -> web.Response:
        return web.json_response({"runs": list_runs(self.out_dir)})

    async def runs_page(self, request: web.Request) -> web.StreamResponse:
        page = STATIC_DIR / "runs.html"
        if page.is_file():
            return web.FileResponse(page)
        rows = "".join(
            f"<li><b>{r['name']}</b> {r['summary'] or ''} "
            + " ".join(f'<a href="{u}">{Path(u).name}</a>' for u in r["files"])
            + "</li>"
            for r in list_runs(self.out_dir)
        )
        return web.Response(text=f"<h1>Runs</h1><ul>{rows}</ul>", content_type="text/html")

    async def run_file(self, request: web.Request) -> web.StreamResponse:
        f = safe_run_file(self.out_dir, request.match_info["folder"], request.match_info["file"])
        if f is None:
            raise web.HTTPNotFound()
        return web.FileResponse(f)

    # ---- websocket --------------------------------------------------------------------------
    async def websocket(self, request: web.Request) -> web.StreamResponse:
        origin = request.headers.get("Origin")
        own = origin in self.allowed_origins
        if self.spec.token is not None:  # --host 0.0.0.0: the operator's name for this host is
            own = own or origin == f"http://{request.host}"  # the Host it asked (token checked)
        if not own:
            # a page of another site open in the operator's browser: no socket, no coils
            return web.Response(status=403, text=f"Origin {origin!r} not allowed")
        ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=1 << 20)
        await ws.prepare(request)
        client = Client(ws)
        self.clients.append(client)
        if not any(c.role == "control" for c in self.clients):
            client.role = "control"
        try:
            await ws.send_json(self.hello(client))
            await ws.send_json(self.path_msg)
            for line in self.events:
                await ws.send_json({"type": "event", "text": line})
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    await self.on_text(client, msg.data)
                elif msg.type == WSMsgType.ERROR:
                    break
        finally:
            self.clients.remove(client)
            if client.role == "control" and self.clients:
                nxt = self.clients[0]  # the next to have come takes over control
                nxt.role = "control"
                await _send(nxt, self.hello(nxt))
        return ws

    def hello(self, client: Client) -> dict:
        return {"type": "hello", "role": client.role, "config": self.limits.to_json()}

    async def on_text(self, client: Client, data: str) -> None:
        try:
            msg = json.loads(data)
        except ValueError:
            await _send(client, {"type": "ack", "seq": -1, "ok": False,
                                 "message": "not JSON", "tick": -1})  # fmt: skip
            return
        if not isinstance(msg, dict) or msg.get("type") != "cmd":
            return
        cseq = msg.get("seq", -1)
        if client.role != "control" and msg.get("kind") != "ESTOP":
            # anyone watching may stop the coils; only the controller may move them
            await self.answer(client, cseq, False, "view only")
            return
        t_ns = time.perf_counter_ns() - self.spec.clock_origin_ns  # arrival, on loop time
        self._seq += 1
        try:
            cmd = check(msg, self.limits, self.cam, self._seq, t_ns)
        except Invalid as e:
            await self.answer(client, cseq, False, str(e))
            return
        if cmd.kind is Kind.RECORD:
            refused = self.before_record(bool(cmd.args[0]))
            if refused is not None:
                await self.answer(client, cseq, False, refused)
                return
        await self.enqueue(client, cseq, cmd)

    def before_record(self, on: bool) -> str | None:
        """RECORD on: the size check and the files open before the loop is asked (None),
        or why not. RECORD off without a recording: refused."""
        if not on:
            return None if self.recorder.active else "not recording"
        ok, message = self.recorder.prepare()
        return None if ok else message

    async def enqueue(self, client: Client, cseq, cmd: Command) -> None:
        if cmd.kind is Kind.ESTOP:
            self.pending.appendleft(cmd)  # ahead of everything
        else:
            if cmd.kind in _REPLACEABLE:
                for i, old in enumerate(self.pending):
                    if old.kind is cmd.kind:
                        self.pending[i] = cmd
                        c, s, _ = self.routes.pop(old.seq)
                        await self.answer(c, s, True, "superseded by a newer one")
                        break
                else:
                    self.pending.append(cmd)
            elif len(self.pending) >= MAX_PENDING:
                await self.answer(client, cseq, False, "loop not taking commands")
                return
            else:
                self.pending.append(cmd)
        self.routes[cmd.seq] = (client, cseq, cmd)
        self._post_next()  # now, not at the next pump

    async def answer(self, client: Client | None, cseq, ok: bool, message: str, tick: int = -1):
        if client is None:  # the server's own command (RECORD off at record_max_s)
            return
        await _send(client, {"type": "ack", "seq": cseq, "ok": ok, "message": message,
                             "tick": tick})  # fmt: skip

    # ---- background tasks -------------------------------------------------------------------
    async def _start_tasks(self, app: web.Application) -> None:
        self._tasks = [
            asyncio.create_task(_every(PUMP_PERIOD_S, self.pump)),
            asyncio.create_task(_every(TELEMETRY_PERIOD_S, self.telemetry)),
            asyncio.create_task(self.frame_task()),
            asyncio.create_task(_every(EVENTS_PERIOD_S, self.tail_events)),
            asyncio.create_task(_every(RECORD_PERIOD_S, self.record_pump)),
        ]

    async def _stop_tasks(self, app: web.Application) -> None:
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        if self.recorder.active:  # the run ended while recording: what came is kept
            self.recorder.stop()

    async def pump(self) -> None:
        """Commands into the slot (one per loop tick gets through), acks back to the page."""
        self._post_next()
        acks, self._next_ack = self.slot.acks_since(self._next_ack)
        for a in acks:
            await self.on_ack(a)

    def _post_next(self) -> None:
        """The first pending command into the slot if the loop took the last one. Its loop time
        is noted just after the write: every tick that starts from then on sees it (the ack's
        posted_t_ns; t_ns, the arrival, also counts this process's own delays)."""
        if self.pending and self.slot.post(self.pending[0]):
            cmd = self.pending.popleft()
            self._posted_t_ns[cmd.seq] = time.perf_counter_ns() - self.spec.clock_origin_ns

    async def on_ack(self, a: Ack) -> None:
        route = self.routes.pop(a.seq, None)
        posted_t_ns = self._posted_t_ns.pop(a.seq, -1)
        if route is None:
            return
        client, cseq, cmd = route
        if a.ok and cmd.kind is Kind.SET_PATH:
            self.path_msg = {"type": "path", "name": cmd.name, "points_px": self._path_px(cmd)}
            await self.broadcast(self.path_msg)
        message = a.message
        if cmd.kind is Kind.RECORD:
            message = self.after_record(bool(cmd.args[0]), a)
        if client in self.clients:  # t_ns: its arrival here, on loop time (for latency)
            await _send(client, {"type": "ack", "seq": cseq, "ok": a.ok, "message": message,
                                 "tick": a.tick, "t_ns": cmd.t_ns,
                                 "posted_t_ns": posted_t_ns})  # fmt: skip

    def after_record(self, on: bool, a: Ack) -> str:
        """The loop's answer to RECORD: the recording starts at its tick, or ends before it
        (or, refused, the prepared files go). The ack's message says which file, how big."""
        rec = self.recorder
        if on and a.ok:
            rec.started(a.tick)
            self.recording = True
            return f"recording on: {rec.name}.avi in the run folder, {rec.estimate().text()}"
        if on:
            rec.abort()
            return a.message
        if a.ok:
            self.recording = self._auto_off = False
            return "recording off: " + rec.stop(a.tick)
        return a.message

    async def record_pump(self) -> None:
        """Every frame of the recording from the ring to the recorder; at max_s, RECORD off
        (the size check's promise to the disk)."""
        if self.recording and self.recorder.pump() and not self._auto_off:
            self._auto_off = True
            self._seq += 1
            off = Command(self._seq, Kind.RECORD, (0.0,), t_ns=time.perf_counter_ns()
                          - self.spec.clock_origin_ns)  # fmt: skip
            await self.broadcast({"type": "event", "text": f"record: "
                                  f"{self.recorder.max_s:g} s reached, recording off"})  # fmt: skip
            await self.enqueue(None, -1, off)

    def _path_px(self, cmd: Command) -> list:
        if cmd.points_mm is not None:
            pts = cmd.points_mm
        else:
            from servo import make_path

            pts = make_path(cmd.name).points_mm
        return [[round(u, 1), round(v, 1)] for u, v in (self.cam.to_px(x, y) for x, y in pts)]

    async def broadcast(self, msg: dict) -> None:
        text = json.dumps(msg)
        for c in list(self.clients):
            await _send_str(c, text)

    async def telemetry(self) -> None:
        recs, self._next_rec = self.records.read_since(self._next_rec)
        if not len(recs):
            return
        for r in recs:  # every record counts for the loop rate and the misses
            self._tick_t_ns.append(r[IDX["t_ns"]])
            sk = r[IDX["skipped"]]
            if sk == sk and sk > 0:
                self.deadline_misses += int(sk)
        if self.clients:
            await self.broadcast(self.tick_message(recs[-1]))
            self.sent["ticks"] += 1

    def tick_message(self, r: np.ndarray) -> dict:
        m: dict = {"type": "tick"}
        for name in RECORD_FIELDS:
            m[name] = _num(r[IDX[name]])
        st, ph = r[IDX["state"]], r[IDX["phase"]]
        m["state"] = STATE_NAMES[int(st)] if st == st else None
        m["phase"] = PHASE_NAMES[int(ph)] if ph == ph else None
        for tag, xk, yk in _PX_PAIRS:
            x, y = r[IDX[xk]], r[IDX[yk]]
            u, v = self.cam.to_px(x, y) if x == x and y == y else (math.nan, math.nan)
            m[f"{tag}_u_px"], m[f"{tag}_v_px"] = _num(u), _num(v)
        if "box_u_px" in IDX:  # the tracker's box, when the record carries it
            box = [r[IDX[f"box_{k}_px"]] for k in ("u", "v", "w", "h")]
            m["box_px"] = None if any(b != b for b in box) else [float(b) for b in box]
        else:
            m["box_px"] = None
        t = self._tick_t_ns
        m["loop_hz"] = (len(t) - 1) * 1e9 / (t[-1] - t[0]) if len(t) > 1 and t[-1] > t[0] else None
        m["deadline_misses"] = self.deadline_misses
        m["reason"] = self.reason
        m["manual"] = m["phase"] == "manual"
        m["recording"] = self.recording
        return m

    async def frame_task(self) -> None:
        import cv2  # the server's own import: JPEG encoding happens here, never in the loop

        loop = asyncio.get_running_loop()
        after = 0
        while True:
            await asyncio.sleep(FRAME_POLL_S)
            if not self.clients:
                continue
            f = self.frames.latest(after)
            if f is None:
                continue
            after = f.index + 1
            jpeg = await loop.run_in_executor(None, encode_jpeg, cv2, f.image)
            data = struct.pack("<QQ", f.frame_seq, f.t_ns) + jpeg
            for c in list(self.clients):
                if not c.sending_frame:  # a slow browser skips frames, never queues them
                    asyncio.create_task(self._send_frame(c, data))
            self.sent["frames"] += 1

    async def _send_frame(self, c: Client, data: bytes) -> None:
        c.sending_frame = True
        try:
            await c.ws.send_bytes(data)
        except (ConnectionError, RuntimeError):
            pass
        finally:
            c.sending_frame = False

    async def tail_events(self) -> None:
        if not self.spec.run_dir:
            return
        f = Path(self.spec.run_dir) / "events.log"
        try:
            with f.open("rb") as fh:
                fh.seek(self._events_pos)
                chunk = fh.read()
        except FileNotFoundError:
            return
        end = chunk.rfind(b"\n") + 1  # whole lines only
        self._events_pos += end
        for raw in chunk[:end].decode(errors="replace").splitlines():
            text = raw.split(" ", 1)[1] if " " in raw else raw  # drop the t_ns stamp
            if m := _SAFE_RE.search(text):
                self.reason = m.group(1)
            elif "-> ARMED" in text or "-> RUNNING" in text:
                self.reason = None
            self.events.append(text)
            await self.broadcast({"type": "event", "text": text})


def encode_jpeg(cv2, image: np.ndarray) -> bytes:
    """JPEG of a frame, at most MAX_SENT_WIDTH_PX wide (quality ~80). Not RT-safe."""
    h, w = image.shape[:2]
    if w > MAX_SENT_WIDTH_PX:
        s = MAX_SENT_WIDTH_PX / w
        image = cv2.resize(image, (MAX_SENT_WIDTH_PX, round(h * s)), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


async def _send(c: Client, msg: dict) -> None:
    await _send_str(c, json.dumps(msg))


async def _send_str(c: Client, text: str) -> None:
    try:
        await c.ws.send_str(text)
    except (ConnectionError, RuntimeError):
        pass  # the client is leaving; its handler removes it


async def _every(period_s: float, step) -> None:
    """step() on absolute deadlines (next += period): the rate does not sag by the step's
    own time; a step that overran skips the deadlines it missed."""
    loop = asyncio.get_running_loop()
    t_next = loop.time()
    while True:
        await step()
        t_next += period_s
        now = loop.time()
        if t_next < now:
            t_next = now
        await asyncio.sleep(t_next - now)


async def serve(spec: ServerSpec, ready=None, stop: asyncio.Event | None = None) -> None:
    """Attach to the loop's blocks, bind, report the URL through ready(url), run until stop."""
    records, frames = RecordRing.attach(spec.records), FrameRing.attach(spec.frames)
    slot = CommandSlot.attach(spec.slot)
    server = ConsoleServer(spec, records, frames, slot)
    runner = web.AppRunner(server.app(), access_log=None)
    await runner.setup()
    try:
        site = web.TCPSite(runner, spec.host, spec.port)
        await site.start()
        port = site._server.sockets[0].getsockname()[1]  # noqa: SLF001  (port 0: the OS chose)
        server.set_port(port)
        host = spec.host if ":" not in spec.host else f"[{spec.host}]"
        url = f"http://{host}:{port}/" + (f"?token={spec.token}" if spec.token else "")
        if ready is not None:
            ready(url)
        await (stop or asyncio.Event()).wait()
    finally:
        await runner.cleanup()
        slot.close()
        frames.close()
        records.close()


def main(argv: list[str] | None = None) -> int:
    """The server process (started by app.py)."""
    argv = sys.argv[1:] if argv is None else argv
    text = sys.stdin.readline() if argv[0] == "-" else Path(argv[0]).read_text()
    spec = ServerSpec(**json.loads(text))
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the loop process's to handle
    try:  # ahead of ordinary processes (the E-STOP path runs here), never of the RT loop
        os.setpriority(os.PRIO_PROCESS, 0, NICE)
    except (OSError, AttributeError):
        pass  # not permitted: ordinary priority
    parent = os.getppid()

    async def run() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        loop.add_signal_handler(signal.SIGTERM, stop.set)

        async def orphaned() -> None:
            while os.getppid() == parent:
                await asyncio.sleep(0.5)
            stop.set()  # the loop process is gone: nothing left to serve

        watch = asyncio.create_task(orphaned())
        await serve(spec, ready=lambda url: print(json.dumps({"url": url}), flush=True), stop=stop)
        watch.cancel()

    asyncio.run(run())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
