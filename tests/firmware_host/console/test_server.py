"""The console server against a fake loop: the test writes the rings and answers the slot."""

from __future__ import annotations

import asyncio
import json
import os
import struct

import cv2
import numpy as np
import pytest
from aiohttp import WSMsgType
from aiohttp.test_utils import TestClient, TestServer

from firmware_host.commands import Ack, Kind
from firmware_host.console.ring import FrameRing, RecordRing
from firmware_host.console.server import ConsoleServer, ServerSpec
from firmware_host.console.slot import CommandSlot
from firmware_host.console.validate import Limits
from firmware_host.ticklog import IDX, N_FIELDS, STATE_NAMES
from hal import CameraCalibration
from tests.firmware_host.console.aio import run

CAM = CameraCalibration()  # 10 px/mm, dish centre at (640, 512)
UPGRADE = {
    "Connection": "Upgrade",
    "Upgrade": "websocket",
    "Sec-WebSocket-Version": "13",
    "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ==",
}
T = 5.0  # s: the longest wait for a message (a message that never comes fails the test)


class Bench:
    """The loop's side of the shared memory, and a server attached to it."""

    def __init__(self, tmp_path, token=None, host="127.0.0.1") -> None:
        self.records, self.frames = RecordRing.create(64), FrameRing.create((1024, 2560))
        self.slot = CommandSlot.create()
        self.out = tmp_path / "runs"
        self.out.mkdir()
        spec = ServerSpec(
            records=self.records.name,
            frames=self.frames.name,
            slot=self.slot.name,
            limits=Limits(image_w_px=2560).to_json(),
            out_dir=str(self.out),
            host=host,
            token=token,
            path_name="O",
        )
        self.server = ConsoleServer(
            spec,
            RecordRing.attach(spec.records),
            FrameRing.attach(spec.frames),
            CommandSlot.attach(spec.slot),
        )

    async def __aenter__(self) -> Bench:
        self.ts = TestServer(self.server.app(), host="127.0.0.1")
        await self.ts.start_server()
        self.server.set_port(self.ts.port)
        self.origin = f"http://127.0.0.1:{self.ts.port}"
        self.client = TestClient(self.ts)
        await self.client.start_server()
        return self

    async def __aexit__(self, *exc) -> None:
        await self.client.close()
        for x in (self.server.records, self.server.frames, self.server.slot):
            x.close()
        for x in (self.records, self.frames, self.slot):
            x.close()

    async def ws(self, origin: str | None = "", headers: dict | None = None):
        h = {"Origin": self.origin if origin == "" else origin} if origin is not None else {}
        ws = await self.client.ws_connect("/ws", headers={**h, **(headers or {})})
        hello = await json_of(ws, "hello")
        return ws, hello

    async def loop_takes(self):
        """The loop's poll, once per 'tick', until a command comes."""
        for _ in range(int(T / 0.002)):
            cmd = self.slot.poll()
            if cmd is not None:
                return cmd
            await asyncio.sleep(0.002)
        raise AssertionError("no command reached the slot")


async def json_of(ws, kind: str) -> dict:
    """The next text message of this type (others are skipped)."""
    while True:
        msg = await ws.receive(timeout=T)
        assert msg.type in (WSMsgType.TEXT, WSMsgType.BINARY), msg
        if msg.type == WSMsgType.TEXT:
            d = json.loads(msg.data)
            if d["type"] == kind:
                return d


def test_foreign_or_missing_origin_gets_403_and_no_socket(tmp_path):
    async def go():
        async with Bench(tmp_path) as b:
            for origin in ("http://evil.example", "null", f"http://localhost.evil:{b.ts.port}"):
                r = await b.client.get("/ws", headers={"Origin": origin, **UPGRADE})
                assert r.status == 403, origin
            r = await b.client.get("/ws", headers=UPGRADE)  # no Origin at all
            assert r.status == 403
            ws, hello = await b.ws()  # our own origin: a socket
            assert hello["role"] == "control"
            await ws.close()

    run(go())


def test_foreign_host_header_is_refused(tmp_path):
    async def go():
        async with Bench(tmp_path) as b:
            r = await b.client.get("/api/params", headers={"Host": "rebound.example:80"})
            assert r.status == 403
            r = await b.client.get("/api/params")
            assert r.status == 200
            assert (await r.json())["b_max_gauss"] == 80.0

    run(go())


def test_first_client_controls_others_view_and_control_passes_on(tmp_path):
    async def go():
        async with Bench(tmp_path) as b:
            ws1, h1 = await b.ws()
            ws2, h2 = await b.ws()
            assert (h1["role"], h2["role"]) == ("control", "view")
            assert h1["config"]["b_max_gauss"] == 80.0 and h1["config"]["image_w_px"] == 2560
            await ws2.send_json({"type": "cmd", "seq": 1, "kind": "START", "args": []})
            ack = await json_of(ws2, "ack")
            assert (ack["seq"], ack["ok"], ack["message"]) == (1, False, "view only")
            assert not b.slot._hdr[1]  # nothing posted
            await ws1.close()
            again = await json_of(ws2, "hello")
            assert again["role"] == "control"

    run(go())


def test_viewer_may_still_press_estop(tmp_path):
    async def go():
        async with Bench(tmp_path) as b:
            ws1, _ = await b.ws()
            ws2, _ = await b.ws()
            await ws2.send_json({"type": "cmd", "seq": 9, "kind": "ESTOP"})
            cmd = await b.loop_takes()
            assert cmd.kind is Kind.ESTOP

    run(go())


def test_command_round_trip_stamped_on_arrival_and_acked_with_the_tick(tmp_path):
    async def go():
        async with Bench(tmp_path) as b:
            ws, _ = await b.ws()
            await ws.send_json({"type": "cmd", "seq": 7, "kind": "MANUAL_INPUT",
                                "args": [40, 0.5, 11, 1]})  # fmt: skip
            cmd = await b.loop_takes()
            assert cmd.kind is Kind.MANUAL_INPUT and cmd.args == (40.0, 0.5, 11.0, 1.0)
            assert cmd.t_ns > 0
            b.slot.ack(Ack(cmd.seq, True, "manual input", 1234))
            ack = await json_of(ws, "ack")
            posted_t_ns = ack.pop("posted_t_ns")  # noted just after the write into the slot
            assert cmd.t_ns <= posted_t_ns
            assert ack == {"type": "ack", "seq": 7, "ok": True, "message": "manual input",
                           "tick": 1234, "t_ns": cmd.t_ns}  # fmt: skip

    run(go())


@pytest.mark.parametrize(
    ("cmd", "why"),
    [
        ({"kind": "MANUAL_INPUT", "args": [90, 0, 11, 1]}, "B 90 G outside"),
        ({"kind": "MANUAL_INPUT", "args": [10, 0, 11, 1]}, "B 10 G outside"),
        ({"kind": "MANUAL_INPUT", "args": [40, 0, 45, 1]}, "f 45 Hz outside"),
        ({"kind": "MANUAL_INPUT", "args": [40, "x", 11, 1]}, "numbers"),
        ({"kind": "SET_PATH", "points_px": [[640, 512], [640 + 490, 512]]}, "outside safety"),
        ({"kind": "SET_PATH", "points_px": [[640, 512]] * 4097}, "at most 4096"),
        ({"kind": "SET_PATH", "name": "spiral"}, "unknown path"),
        ({"kind": "SET_PATH", "name": "p.csv", "text": "x_mm,y_mm\n0,0\n60,0\n"}, "outside"),
        ({"kind": "SET_PATH", "name": "p.csv", "text": "x_mm,y_mm\n0,0\n"}, "at least 2"),
        ({"kind": "SET_PATH", "name": "p.txt", "text": "0,0\n1,1\n"}, ".csv or .svg"),
        ({"kind": "SET_PATH", "name": "p.svg", "text": "<svg"}, "p.svg"),
        ({"kind": "SELECT_BOX", "args": [2500, 10, 100, 50]}, "outside the frame"),
        ({"kind": "SELECT_POINT", "args": [-5, 10]}, "outside the frame"),
        ({"kind": "RECORD", "args": [2]}, "0 or 1"),
        ({"kind": "LAUNCH"}, "unknown command kind"),
    ],
)
def test_bad_command_is_answered_with_the_reason_and_nothing_forwarded(tmp_path, cmd, why):
    async def go():
        async with Bench(tmp_path) as b:
            ws, _ = await b.ws()
            await ws.send_json({"type": "cmd", "seq": 3, **cmd})
            ack = await json_of(ws, "ack")
            assert ack["seq"] == 3 and ack["ok"] is False and why in ack["message"]
            await asyncio.sleep(0.02)  # the pump ran ~20 times meanwhile
            assert b.slot.poll() is None

    run(go())


def test_drawn_path_goes_to_the_loop_in_mm_and_back_to_pages_in_px(tmp_path):
    async def go():
        async with Bench(tmp_path) as b:
            ws, _ = await b.ws()
            first = await json_of(ws, "path")
            assert first["name"] == "O"
            px = [[640, 512], [840, 512], [840, 312]]
            await ws.send_json({"type": "cmd", "seq": 1, "kind": "SET_PATH", "points_px": px})
            cmd = await b.loop_takes()
            np.testing.assert_allclose(cmd.points_mm, [CAM.to_mm(u, v) for u, v in px])
            assert cmd.name == "drawn"
            b.slot.ack(Ack(cmd.seq, True, "path drawn", 10))
            path = await json_of(ws, "path")
            assert path["name"] == "drawn" and path["points_px"] == px

    run(go())


def test_uploaded_csv_path_goes_to_the_loop_in_mm_as_the_file_says(tmp_path):
    async def go():
        async with Bench(tmp_path) as b:
            ws, _ = await b.ws()
            await json_of(ws, "path")
            text = "x_mm,y_mm\n0,0\n10,0\n10,-5\n"
            await ws.send_json({"type": "cmd", "seq": 1, "kind": "SET_PATH",
                                "name": "lab.csv", "text": text})  # fmt: skip
            cmd = await b.loop_takes()
            np.testing.assert_allclose(cmd.points_mm, [[0, 0], [10, 0], [10, -5]])
            assert cmd.name == "lab.csv"

    run(go())


def test_estop_goes_ahead_of_queued_commands(tmp_path):
    async def go():
        async with Bench(tmp_path) as b:
            b.server.recorder.free_bytes = lambda path: 10**15  # RECORD passes the disk check
            ws, _ = await b.ws()
            await ws.send_json({"type": "cmd", "seq": 1, "kind": "START"})
            while not b.slot.busy:  # START is in the slot; the loop has not taken it
                await asyncio.sleep(0.001)
            for i, kind in enumerate(("PAUSE", "RECORD", "ESTOP"), start=2):
                args = [1] if kind == "RECORD" else []
                await ws.send_json({"type": "cmd", "seq": i, "kind": kind, "args": args})
            while len(b.server.pending) < 3:  # all three arrived and wait
                await asyncio.sleep(0.001)
            kinds = []
            for _ in range(4):
                kinds.append((await b.loop_takes()).kind)
            # START was in the slot already; the e-stop overtakes whatever still waits
            assert kinds == [Kind.START, Kind.ESTOP, Kind.PAUSE, Kind.RECORD]

    run(go())


def _record(tick: int, state: str = "RUNNING") -> np.ndarray:
    r = np.full(N_FIELDS, np.nan)
    r[IDX["tick"]], r[IDX["t_ns"]] = tick, tick * 10_000_000
    r[IDX["state"]] = STATE_NAMES.index(state)
    r[IDX["phase"]] = 0
    r[IDX["est_x_mm"]], r[IDX["est_y_mm"]] = 10.0, -5.0
    r[IDX["b_gauss"]], r[IDX["skipped"]] = 60.0, 0
    return r


def test_telemetry_sends_the_newest_record_by_name_with_pixels(tmp_path):
    async def go():
        async with Bench(tmp_path) as b:
            ws, _ = await b.ws()
            for t in range(5):
                b.records.write(_record(t))
            rec = b.records  # a skipped period in the last record: one deadline miss
            last = _record(5, "SAFE")
            last[IDX["skipped"]] = 1
            rec.write(last)
            m = await json_of(ws, "tick")
            while m["tick"] != 5:
                m = await json_of(ws, "tick")
            assert m["state"] == "SAFE" and m["phase"] == "follow" and m["b_gauss"] == 60.0
            assert m["meas_x_mm"] is None and m["meas_u_px"] is None  # NaN -> null
            assert (m["est_u_px"], m["est_v_px"]) == (740.0, 462.0)
            assert m["deadline_misses"] == 1 and m["loop_hz"] == pytest.approx(100.0)
            assert m["manual"] is False

    run(go())


def test_frames_arrive_as_jpeg_with_header_scaled_to_1280_wide(tmp_path):
    async def go():
        async with Bench(tmp_path) as b:
            ws, _ = await b.ws()
            img = np.zeros((1024, 2560), np.uint8)
            img[:, 1280:] = 200
            b.frames.write(img, frame_seq=42, t_ns=999, tick=40)
            while True:
                msg = await ws.receive(timeout=T)
                if msg.type == WSMsgType.BINARY:
                    break
            seq, t_ns = struct.unpack("<QQ", msg.data[:16])
            assert (seq, t_ns) == (42, 999)
            out = cv2.imdecode(np.frombuffer(msg.data[16:], np.uint8), cv2.IMREAD_GRAYSCALE)
            assert out.shape == (512, 1280)
            assert abs(int(out[256, 100])) < 10 and abs(int(out[256, 1200]) - 200) < 10

    run(go())


def test_run_history_lists_folders_and_serves_files_only_inside_out(tmp_path):
    async def go():
        async with Bench(tmp_path) as b:
            d = b.out / "20261216T000000Z-sim-O"
            d.mkdir()
            (d / "trajectory.png").write_bytes(b"\x89PNG")
            (d / "summary.json").write_text(json.dumps({"final_state": "STOPPED"}))
            (tmp_path / "secret.txt").write_text("no")
            os.symlink(tmp_path / "secret.txt", d / "link.txt")
            runs = (await (await b.client.get("/api/runs")).json())["runs"]
            assert runs[0]["name"] == d.name and runs[0]["final_state"] == "STOPPED"
            assert f"/runs/{d.name}/trajectory.png" in runs[0]["plots"]
            r = await b.client.get(f"/runs/{d.name}/trajectory.png")
            assert r.status == 200 and await r.read() == b"\x89PNG"
            for bad in (f"/runs/{d.name}/link.txt", f"/runs/{d.name}/%2E%2E/%2E%2E/secret.txt",
                        "/runs/../secret.txt", f"/runs/{d.name}/nothing.png"):  # fmt: skip
                r = await b.client.get(bad)
                assert r.status == 404, bad
            r = await b.client.get("/runs")
            assert r.status == 200 and "runs.js" in await r.text()  # the page's history view

    run(go())


def test_non_loopback_host_needs_the_token_then_a_cookie(tmp_path):
    async def go():
        async with Bench(tmp_path, token="s3cret", host="192.0.2.7") as b:
            assert (await b.client.get("/api/params")).status == 401
            assert (await b.client.get("/?token=wrong")).status == 401
            r = await b.client.get("/?token=s3cret")
            assert r.status == 200
            # the cookie now opens the API and the socket
            assert (await b.client.get("/api/params")).status == 200
            ws, hello = await b.ws()
            assert hello["role"] == "control"
            await ws.close()
            # bound to all addresses: the page's origin is whatever name the operator used
            host = {"Host": "bench-pc.lab:8080"}
            ws, _ = await b.ws(origin="http://bench-pc.lab:8080", headers=host)
            await ws.close()
            r = await b.client.get("/ws", headers={"Origin": "http://evil.example", **UPGRADE})
            assert r.status == 403

    run(go())


def test_page_and_its_files_are_served_from_static(tmp_path):
    async def go():
        async with Bench(tmp_path) as b:
            r = await b.client.get("/")
            assert r.status == 200 and "console.js" in await r.text()
            r = await b.client.get("/console.js")
            assert r.status == 200
            r = await b.client.get("/vendor/uplot/uPlot.iife.min.js")
            assert r.status == 200
            r = await b.client.get("/%2E%2E/server.py")  # nothing beside static/
            assert r.status in (403, 404)

    run(go())
