"""The console's two processes: the loop's end (ConsoleLink) starts the real server process,
talks to it through shared memory, and takes it down with the blocks."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import time

import aiohttp
import numpy as np
import pytest

from firmware_host.commands import Ack, Kind
from firmware_host.console.app import ConsoleLink
from firmware_host.console.validate import Limits
from firmware_host.ticklog import IDX, N_FIELDS
from tests.firmware_host.console.aio import run
from tests.firmware_host.fault_runs import WIDE

T = 10.0  # s: the longest wait for anything


@pytest.fixture
def link(tmp_path):
    lk = ConsoleLink(Limits(), (64, 80), frame_every=1, out_dir=tmp_path, port=0)
    lk.start()
    yield lk
    lk.close()


def _origin(url: str) -> str:
    return url.split("/?")[0].rstrip("/")


async def _talk(link: ConsoleLink) -> dict:
    out = {}
    async with aiohttp.ClientSession() as s:
        ws = await s.ws_connect(link.url + "ws", headers={"Origin": _origin(link.url)})
        hello = json.loads((await ws.receive(timeout=T)).data)
        out["role"] = hello["role"]
        rec = np.full(N_FIELDS, np.nan)
        rec[IDX["tick"]], rec[IDX["b_gauss"]] = 3, 55.0
        link.sink.publish(rec, np.full((64, 80), 128, np.uint8))
        got_tick = got_frame = False
        while not (got_tick and got_frame):
            m = await ws.receive(timeout=T)
            if m.type == aiohttp.WSMsgType.BINARY:
                got_frame = True
            elif json.loads(m.data)["type"] == "tick":
                out["tick_b"] = json.loads(m.data)["b_gauss"]
                got_tick = True
        await ws.send_json({"type": "cmd", "seq": 1, "kind": "ESTOP"})
        t_end = time.monotonic() + T
        cmd = None
        while cmd is None and time.monotonic() < t_end:
            cmd = link.commands.poll()  # the loop's once-per-tick poll
            await asyncio.sleep(0.005)
        out["kind"] = cmd.kind
        link.commands.ack(Ack(cmd.seq, True, "e-stop: coils at zero", 17))
        while (d := json.loads((await ws.receive(timeout=T)).data))["type"] != "ack":
            pass
        out["ack"] = d
        await ws.close()
    return out


def test_loop_and_server_processes_talk_through_shared_memory(link):
    assert link.url.startswith("http://127.0.0.1:")
    out = run(_talk(link))
    assert out["role"] == "control" and out["tick_b"] == 55.0 and out["kind"] is Kind.ESTOP
    t_ns = out["ack"].pop("t_ns")
    assert t_ns > 0  # stamped on arrival
    assert out["ack"].pop("posted_t_ns") >= t_ns  # and when it went into the slot
    assert out["ack"] == {"type": "ack", "seq": 1, "ok": True,
                          "message": "e-stop: coils at zero", "tick": 17}  # fmt: skip


def test_server_ignores_sigint_and_close_ends_it_and_unlinks_the_blocks(link):
    proc = link.proc
    names = [link.records.name, link.frames.name, link.slot.name]
    assert all(os.path.exists(f"/dev/shm/{n}") for n in names)
    proc.send_signal(signal.SIGINT)  # Ctrl-C reaches the whole process group

    async def params():
        async with aiohttp.ClientSession() as s:
            async with s.get(link.url + "api/params") as r:
                return r.status

    assert run(params()) == 200  # still serving: the loop process owns shutdown
    assert proc.poll() is None
    link.close()
    assert proc.poll() is not None
    assert not any(os.path.exists(f"/dev/shm/{n}") for n in names)
    link.close()  # idempotent


@pytest.mark.slow
def test_console_run_on_the_sim_starts_on_command_and_ctrl_c_stops_both(tmp_path):
    """The whole `console` command: URL printed, ARMED until START, RUNNING records reach a
    client, Ctrl-C ends the loop (coils at zero in its last record) and the server with it."""
    import subprocess
    import sys

    # the watchdog's wall-clock limits widened (WIDE): a stall of the shared machine must
    # not end the run before Ctrl-C does; the lifecycle is under test, not the watchdog
    wide = [a for w in WIDE for a in ("--set", w)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "firmware_host", "console", "--config", "configs/sim.toml",
         "--port", "0", "--out", str(tmp_path), "--duration", "60", *wide,
         # no figures after Ctrl-C: none is checked here, and they cost ~1.1 s of CPU
         "--set", "run.plots=false"],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        url = None
        while url is None:
            line = proc.stdout.readline()
            assert line, "console ended before printing its URL"
            if line.startswith("console: http"):
                url = line.split(" ", 1)[1].strip()

        async def drive() -> list[str]:
            states = []
            async with aiohttp.ClientSession() as s:
                ws = await s.ws_connect(url + "ws", headers={"Origin": _origin(url)})
                while not states or states[-1] != "ARMED":  # coils at zero, until START
                    m = await ws.receive(timeout=T)
                    if m.type == aiohttp.WSMsgType.TEXT:
                        d = json.loads(m.data)
                        if d["type"] == "tick":
                            states.append(d["state"])
                            assert d["state"] != "RUNNING"  # not before START
                            if d["state"] == "ARMED":
                                assert d["b_gauss"] in (0.0, None)
                await ws.send_json({"type": "cmd", "seq": 1, "kind": "START"})
                while states[-1] != "RUNNING":
                    m = await ws.receive(timeout=T)
                    if m.type == aiohttp.WSMsgType.TEXT:
                        d = json.loads(m.data)
                        if d["type"] == "tick":
                            states.append(d["state"])
                await ws.close()
            return states

        states = run(drive())
        assert "ARMED" in states and states[-1] == "RUNNING"
        proc.send_signal(signal.SIGINT)
        rest = proc.communicate(timeout=60)[0]
        # an operator's stop, said in words on the last line (firmware_host.exit_codes)
        assert proc.returncode == 3
        assert "run folder:" in rest
        assert (
            rest.strip()
            .splitlines()[-1]
            .startswith("exit 3: operator stop (coils at zero): signal SIGINT")
        )
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    (run_dir,) = [d for d in tmp_path.iterdir() if d.is_dir()]
    assert (run_dir / "summary.json").is_file() and (run_dir / "events.log").is_file()
    last = (run_dir / "ticks.csv").read_text().strip().splitlines()
    head, row = last[0].split(","), last[-1].split(",")
    assert all(float(row[head.index(c)]) == 0.0 for c in ("i_x_amp", "i_y_amp", "i_z_amp"))

    async def gone() -> bool:
        try:
            async with aiohttp.ClientSession() as s, s.get(url + "api/params"):
                return False
        except aiohttp.ClientConnectionError:
            return True

    assert run(gone())  # the server process ended with the loop
