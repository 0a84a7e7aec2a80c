"""The console's Record: the loop hands every tracked frame to the sink while RECORD is on;
the real server process writes them losslessly (FrameRecorder) into the run folder, after a
disk-size check; a frame the server could not keep up with is counted, and shows in the CSV."""

from __future__ import annotations

import asyncio
import csv
import signal
import time

import aiohttp
import cv2
import numpy as np
import pytest

from firmware_host.commands import Ack, Command, Kind
from firmware_host.console.app import ConsoleLink
from firmware_host.console.ring import FrameRing, frame_slots
from firmware_host.console.validate import Limits
from firmware_host.ticklog import IDX, N_FIELDS
from tests.firmware_host.console.aio import run
from tests.firmware_host.console.test_server import Bench, json_of
from tests.firmware_host.loop_rig import ListSink, Script, make_rig
from tests.firmware_host.loop_rig import run as run_rig

T = 10.0  # s: the longest wait for anything
H, W = 64, 80


# ---- the loop side ------------------------------------------------------------------------------
def test_record_on_makes_the_loop_publish_every_tracked_frame_until_off(tmp_path):
    on = Command(1, Kind.RECORD, (1.0,))
    off = Command(2, Kind.RECORD, (0.0,))
    script = Script({20: on, 70: off})
    sink = ListSink()
    rig = make_rig(tmp_path, ["run.duration_s=1"], commands=script, sink=sink)
    result = run_rig(rig)
    assert script.ack_of(1).ok and script.ack_of(1).tick == 20
    assert script.ack_of(2).ok and script.ack_of(2).tick == 70
    seq = result.ticks.col("frame_seq")
    published = {i: img for i, img in sink.images}
    # while recording: the frame of every tick that got a new one, each frame once
    rec_ticks = [i for i in range(20, 70) if seq[i] == seq[i]]
    assert len(rec_ticks) >= 45  # the sim camera delivers a frame (almost) every tick
    assert [i for i in published if 20 <= i < 70] == rec_ticks
    assert len({seq[i] for i in rec_ticks}) == len(rec_ticks)
    # outside it: the live view's every 5th tick (100 Hz / console_frame_hz 20)
    assert [i for i in published if i < 20 or i >= 70] == [
        i for i in range(result.ticks.n) if (i < 20 or i >= 70) and i % 5 == 0
    ]
    # what was published is the frame that tick tracked (the sink's copy of the image)
    assert all(published[i].shape == (1024, 1280) for i in rec_ticks[:3])


def test_frame_ring_read_since_returns_every_frame_and_shows_an_overwritten_one_as_a_gap():
    ring = FrameRing.create((4, 5), n_slots=4)
    reader = FrameRing.attach(ring.name)
    try:
        for k in range(3):
            ring.write(np.full((4, 5), k, np.uint8), frame_seq=100 + k, t_ns=k, tick=k)
        got, nxt = reader.read_since(0)
        assert [f.frame_seq for f in got] == [100, 101, 102] and nxt == 3
        assert [int(f.image[0, 0]) for f in got] == [0, 1, 2]
        for k in range(3, 13):  # the reader away for 10 frames: the ring holds 4
            ring.write(np.full((4, 5), k, np.uint8), frame_seq=100 + k, t_ns=k, tick=k)
        got, nxt = reader.read_since(nxt)
        assert [f.index for f in got] == [10, 11, 12] and nxt == 13  # 3..9 lost: a gap
    finally:
        reader.close()
        ring.close()
    assert frame_slots(100.0) == 32 and frame_slots(5.0) == 4


# ---- the server process -------------------------------------------------------------------------
@pytest.fixture
def link(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    lk = ConsoleLink(
        Limits(image_w_px=W, image_h_px=H, rate_hz=100.0),
        (H, W),
        frame_every=1,
        out_dir=tmp_path,
        run_dir=run_dir,
        port=0,
    )
    lk.start()
    yield lk
    lk.close()


def _origin(url: str) -> str:
    return url.split("/?")[0].rstrip("/")


def _publish(link: ConsoleLink, tick: int, seq: int, image: np.ndarray) -> None:
    rec = np.full(N_FIELDS, np.nan)
    rec[IDX["tick"]], rec[IDX["frame_seq"]] = tick, seq
    rec[IDX["frame_t_ns"]] = 1_000_000 + 10_000_000 * seq
    link.sink.publish(rec, image)


async def _loop_takes(link: ConsoleLink) -> Command:
    t_end = time.monotonic() + T
    while time.monotonic() < t_end:
        cmd = link.commands.poll()  # the loop's once-per-tick poll
        if cmd is not None:
            return cmd
        await asyncio.sleep(0.002)
    raise AssertionError("no command reached the loop")


async def _stats(s: aiohttp.ClientSession, link: ConsoleLink) -> dict:
    async with s.get(link.url + "api/stats") as r:
        return await r.json()


async def _until(s, link, cond) -> dict:
    t_end = time.monotonic() + T
    while time.monotonic() < t_end:
        st = await _stats(s, link)
        if cond(st):
            return st
        await asyncio.sleep(0.005)
    raise AssertionError(f"condition not met: {st}")


async def _cmd(ws, link, seq: int, on: bool, tick: int) -> dict:
    """RECORD on/off from the page, taken and acked by the 'loop' at `tick`."""
    await ws.send_json({"type": "cmd", "seq": seq, "kind": "RECORD", "args": [on]})
    cmd = await _loop_takes(link)
    assert cmd.kind is Kind.RECORD and cmd.args == (1.0 if on else 0.0,)
    link.commands.ack(Ack(cmd.seq, True, "recording" if on else "recording off", tick))
    return await json_of(ws, "ack")


async def _telemetry_recording(ws) -> bool:
    return (await json_of(ws, "tick"))["recording"]


def _read_back(link: ConsoleLink, stem: str) -> tuple[list[dict], list[np.ndarray]]:
    run_dir = link.spec.run_dir
    with open(f"{run_dir}/{stem}.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    cap = cv2.VideoCapture(f"{run_dir}/{stem}.avi")
    images = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        images.append(img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    cap.release()
    return rows, images


def test_record_writes_every_published_frame_losslessly_and_off_closes_it(link):
    rng = np.random.default_rng(12)
    frames = [rng.integers(0, 256, (H, W), dtype=np.uint8) for _ in range(60)]

    async def go():
        async with aiohttp.ClientSession() as s:
            ws = await s.ws_connect(link.url + "ws", headers={"Origin": _origin(link.url)})
            await json_of(ws, "hello")
            _publish(link, 0, 0, frames[0])  # the live view's frame, before RECORD
            assert not await _telemetry_recording(ws)
            await ws.send_json({"type": "cmd", "seq": 1, "kind": "RECORD", "args": [True]})
            cmd = await _loop_takes(link)
            _publish(link, 4, 1, frames[1])  # after the post, before the loop applied it
            link.commands.ack(Ack(cmd.seq, True, "recording", 5))
            ack_on = await json_of(ws, "ack")
            for k in range(5, 55):  # every tick's frame, at most a ring's depth unread
                _publish(link, k, k, frames[k])
                if k % 10 == 0:
                    await _until(s, link, lambda st, k=k: st["record_written"] >= k - 5)
            assert await _telemetry_recording(ws)
            ack_off = await _cmd(ws, link, 2, False, 55)
            _publish(link, 55, 55, frames[55])  # after off: not in the recording
            st = await _stats(s, link)
            while await _telemetry_recording(ws):
                pass
            await ws.close()
            return ack_on, ack_off, st

    ack_on, ack_off, st = run(go())
    assert ack_on["ok"] and "rec-1.avi" in ack_on["message"] and "/min" in ack_on["message"]
    assert ack_off["ok"] and ack_off["message"] == "recording off: rec-1.avi: 50 frames, 0 lost"
    assert not st["recording"] and st["record_lost"] == 0
    rows, images = _read_back(link, "rec-1")
    assert [int(r["seq"]) for r in rows] == list(range(5, 55))
    assert [int(r["frame"]) for r in rows] == list(range(50))
    assert [int(r["t_ns"]) for r in rows] == [1_000_000 + 10_000_000 * k for k in range(5, 55)]
    assert len(images) == 50
    for k, img in zip(range(5, 55), images, strict=True):
        assert np.array_equal(img, frames[k]), k  # lossless


def test_a_server_that_falls_behind_counts_the_lost_frames_and_the_csv_shows_the_gap(link):
    rng = np.random.default_rng(13)
    n = 100

    async def go():
        async with aiohttp.ClientSession() as s:
            ws = await s.ws_connect(link.url + "ws", headers={"Origin": _origin(link.url)})
            await json_of(ws, "hello")
            await _cmd(ws, link, 1, True, 0)
            await _until(s, link, lambda st: st["recording"])
            link.proc.send_signal(signal.SIGSTOP)  # the server falls behind: it is not run
            try:
                for k in range(n):
                    _publish(link, k, k, rng.integers(0, 256, (H, W), dtype=np.uint8))
            finally:
                link.proc.send_signal(signal.SIGCONT)
            await _until(s, link, lambda st: st["record_written"] + st["record_lost"] >= 1)
            ack = await _cmd(ws, link, 2, False, n)
            await ws.close()
            return ack

    ack = run(go())
    rows, images = _read_back(link, "rec-1")
    written = len(rows)
    slots = link.frames.n_slots
    assert 1 <= written <= slots  # at most what the ring still held when the server woke
    seqs = [int(r["seq"]) for r in rows]
    assert seqs == list(range(n - written, n))  # the newest frames; the gap before them
    assert ack["message"] == f"recording off: rec-1.avi: {written} frames, {n - written} lost"
    assert len(images) == written


# ---- the size check (in process: the free-space function injected) ---------------------------
def test_record_is_refused_when_the_disk_cannot_hold_max_s_and_nothing_reaches_the_loop(tmp_path):
    async def go():
        async with Bench(tmp_path) as b:
            b.server.recorder.free_bytes = lambda path: 2_000_000_000  # 2 GB free
            ws, _ = await b.ws()
            await ws.send_json({"type": "cmd", "seq": 1, "kind": "RECORD", "args": [True]})
            refused = await json_of(ws, "ack")
            posted = b.slot.poll()
            b.server.recorder.free_bytes = lambda path: 10**13
            await ws.send_json({"type": "cmd", "seq": 2, "kind": "RECORD", "args": [True]})
            cmd = await b.loop_takes()
            await ws.close()
            return refused, posted, cmd, sorted(p.name for p in b.out.iterdir())

    refused, posted, cmd, files = run(go())
    # 2560 x 1024 Mono8 at 100 frames/s, raw: 15.7 GB a minute, 600 s need 157 GB
    assert refused["ok"] is False and refused["tick"] == -1
    assert refused["message"].startswith(
        "record refused: 15.7 GB/min, 600 s need 157.3 GB, 2.0 GB free under "
    )
    assert posted is None  # the loop was never asked
    assert cmd.kind is Kind.RECORD and files == ["rec-1.csv"]  # the second one passed


def test_record_off_without_a_recording_is_refused(tmp_path):
    async def go():
        async with Bench(tmp_path) as b:
            ws, _ = await b.ws()
            await ws.send_json({"type": "cmd", "seq": 1, "kind": "RECORD", "args": [False]})
            ack = await json_of(ws, "ack")
            await ws.close()
            return ack, b.slot.poll()

    ack, posted = run(go())
    assert (ack["ok"], ack["message"], posted) == (False, "not recording", None)


def test_console_record_max_s_out_of_range_stops_start_up_naming_the_key():
    from firmware_host import session
    from firmware_host.config import ConfigError

    cfg = session.resolve_config("configs/sim.toml", ["run.console_record_max_s=120"])
    assert cfg.run.console_record_max_s == 120.0
    with pytest.raises(ConfigError, match="console_record_max_s"):
        session.resolve_config("configs/sim.toml", ["run.console_record_max_s=0.5"])


def _link(tmp_path, **kw) -> ConsoleLink:
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    lk = ConsoleLink(
        Limits(image_w_px=W, image_h_px=H, rate_hz=100.0),
        (H, W),
        frame_every=1,
        out_dir=tmp_path,
        run_dir=run_dir,
        port=0,
        **kw,
    )
    lk.start()
    return lk


def test_recording_stops_by_itself_at_record_max_s(tmp_path):
    link = _link(tmp_path, record_max_s=0.1)  # 10 frames at 100 frames/s
    try:

        async def go():
            async with aiohttp.ClientSession() as s:
                ws = await s.ws_connect(link.url + "ws", headers={"Origin": _origin(link.url)})
                await json_of(ws, "hello")
                await _cmd(ws, link, 1, True, 0)
                for k in range(10):
                    _publish(link, k, k, np.full((H, W), k, np.uint8))
                off = await _loop_takes(link)  # the server's own RECORD off
                assert off.kind is Kind.RECORD and off.args == (0.0,)
                link.commands.ack(Ack(off.seq, True, "recording off", 10))
                await _until(s, link, lambda st: not st["recording"])
                await ws.close()

        run(go())
        rows, images = _read_back(link, "rec-1")
        assert [int(r["seq"]) for r in rows] == list(range(10))
        assert [int(img[0, 0]) for img in images] == list(range(10))
    finally:
        link.close()


def test_the_run_ending_while_recording_closes_the_files_with_what_came(tmp_path):
    link = _link(tmp_path)
    try:

        async def go():
            async with aiohttp.ClientSession() as s:
                ws = await s.ws_connect(link.url + "ws", headers={"Origin": _origin(link.url)})
                await json_of(ws, "hello")
                await _cmd(ws, link, 1, True, 0)
                for k in range(5):
                    _publish(link, k, k, np.full((H, W), 10 * k, np.uint8))
                await _until(s, link, lambda st: st["record_written"] == 5)
                await ws.close()

        run(go())
    finally:
        link.close()  # the loop's end: SIGTERM to the server, which closes the recording
    rows, images = _read_back(link, "rec-1")
    assert [int(r["seq"]) for r in rows] == list(range(5))
    assert [int(img[0, 0]) for img in images] == [0, 10, 20, 30, 40]
