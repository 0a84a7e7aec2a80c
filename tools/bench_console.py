"""The operator console's figures (issue 12), with the real page in headless Chromium.

    python -m tools.bench_console --config configs/sim.toml [--phase-s 60] [--out DIR]
        [--chromium /usr/bin/chromium] [--set section.key=value ...]

One console run (`python -m firmware_host console`, the simulated bench in real time), in
the same session:

1. A plain websocket client presses START and leaves; the loop runs PHASE s with no client
   connected (phase A: no telemetry, no JPEG encoding).
2. The page opens in headless Chromium and stays PHASE s (phase B). Measured in the browser
   (a hook on the page's WebSocket): frames/s, telemetry messages/s; from the acks of the
   page's own heartbeats: ticks from a command's arrival at the server (t_ns, loop time) to
   the tick that applied it (ticks.csv says which tick was running at t_ns).
3. E-STOP by the Space key: key press -> the first telemetry message with SAFE and zero
   currents in the browser (ms), and arrival -> the first ticks.csv row with SAFE and zero
   currents (ticks).
4. Ctrl-C ends the run; timing.csv gives tick p99 and deadline misses in A and in B.

Targets: browser >= 15 frames/s, telemetry >= 50 Hz, a command applied <= 2 ticks after it
reaches the server, tick p99 in B within +0.2 ms of A, misses in B no more than in A. The
figures go to DIR/bench_console.json and stdout, with the load average: wall-clock figures
from a shared machine are only indicative.
"""

from __future__ import annotations

import argparse
import asyncio
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-background-timer-throttling",
    "--disable-renderer-backgrounding",
]

# Counts what the page receives, without touching the page's code: a wrapper around the
# WebSocket constructor, and the first Space keydown (capture phase, before the page's).
HOOK_JS = """
window.__b = {frames: [], ticks: [], acks: [], estopAt: null, safeAt: null,
              firstTickTns: null, lastTickTns: null};
window.addEventListener("keydown", (e) => {
  if (e.code === "Space" && window.__b.estopAt === null) window.__b.estopAt = performance.now();
}, true);
(() => {
  const W = window.WebSocket;
  function Hooked(url, protocols) {
    const ws = protocols === undefined ? new W(url) : new W(url, protocols);
    ws.addEventListener("message", (ev) => {
      const t = performance.now(), b = window.__b;
      if (typeof ev.data !== "string") { b.frames.push(t); return; }
      const m = JSON.parse(ev.data);
      if (m.type === "tick") {
        b.ticks.push(t);
        if (b.firstTickTns === null) b.firstTickTns = m.t_ns;
        b.lastTickTns = m.t_ns;
        if (b.estopAt !== null && b.safeAt === null && m.state === "SAFE" &&
            m.i_x_amp === 0 && m.i_y_amp === 0 && m.i_z_amp === 0) b.safeAt = t;
      } else if (m.type === "ack") {
        b.acks.push(m);
      }
    });
    return ws;
  }
  Hooked.prototype = W.prototype;
  for (const k of ["CONNECTING", "OPEN", "CLOSING", "CLOSED"]) Hooked[k] = W[k];
  window.WebSocket = Hooked;
})();
"""


def _rate_per_s(times_ms: list[float], window_s: float) -> float:
    """Messages per second over the last window_s of a list of arrival times (ms)."""
    t = np.asarray(times_ms)
    if len(t) < 2:
        return 0.0
    t = t[t >= t[-1] - window_s * 1e3]
    return (len(t) - 1) * 1e3 / (t[-1] - t[0]) if t[-1] > t[0] else 0.0


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        rows = list(csv.reader(f))
    head, body = rows[0], rows[1:]
    cols = {}
    for i, name in enumerate(head):
        cells = [r[i] for r in body]
        try:
            cols[name] = np.array([float(c) if c not in ("", "nan") else np.nan for c in cells])
        except ValueError:  # a column of names (state, phase)
            cols[name] = np.array(cells)
    return cols


def _start_console(args, out: Path) -> tuple[subprocess.Popen, str]:
    duration = 2 * args.phase_s + 120
    cmd = [sys.executable, "-m", "firmware_host", "console", "--config", args.config,
           "--port", "0", "--out", str(out), "--duration", str(duration),
           "--name", "bench-console"]  # fmt: skip
    for s in args.set:
        cmd += ["--set", s]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    t_end = time.monotonic() + 120
    while time.monotonic() < t_end:
        line = proc.stdout.readline()
        if not line:
            break
        print(line.rstrip(), flush=True)
        if line.startswith("console: http"):
            return proc, line.split(" ", 1)[1].strip()
    proc.kill()
    raise SystemExit("bench_console: the console did not print its URL")


async def _press_start(url: str) -> int:
    """START from a plain client, then leave; returns the command's arrival t_ns."""
    import aiohttp

    origin = url.split("/?")[0].rstrip("/")
    async with aiohttp.ClientSession() as s:
        ws = await s.ws_connect(url.rstrip("/") + "/ws", headers={"Origin": origin})
        await ws.send_json({"type": "cmd", "seq": 1, "kind": "START", "args": []})
        while True:
            m = await ws.receive(timeout=30)
            if m.type == aiohttp.WSMsgType.TEXT and json.loads(m.data)["type"] == "ack":
                ack = json.loads(m.data)
                break
        await ws.close()
    if not ack["ok"]:
        raise SystemExit(f"bench_console: START refused: {ack['message']}")
    return int(ack["t_ns"])


def _stats(url: str) -> dict:
    import urllib.request

    with urllib.request.urlopen(url.split("?")[0] + "api/stats", timeout=10) as r:
        return json.loads(r.read())


def _tick_at(ticks: dict, t_ns: float) -> float:
    """The tick number running when t_ns came (the last tick started at or before it)."""
    i = int(np.searchsorted(ticks["t_ns"], t_ns, side="right")) - 1
    return ticks["tick"][max(i, 0)]


def _phase(timing: dict, t0_ns: float, t1_ns: float) -> dict:
    sel = (timing["t_ns"] >= t0_ns) & (timing["t_ns"] < t1_ns)
    tick_us = timing["tick_us"][sel]
    tick_us = tick_us[np.isfinite(tick_us)]
    skipped = np.nan_to_num(timing["skipped"][sel])
    return {
        "ticks": int(sel.sum()),
        "tick_p50_ms": round(float(np.percentile(tick_us, 50)) / 1e3, 3) if len(tick_us) else None,
        "tick_p99_ms": round(float(np.percentile(tick_us, 99)) / 1e3, 3) if len(tick_us) else None,
        "misses": int((skipped > 0).sum()),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.bench_console", description=__doc__)
    p.add_argument("--config", default="configs/sim.toml")
    p.add_argument("--phase-s", type=float, default=60.0, help="each phase, s (default 60)")
    p.add_argument("--out", default="runs/bench_console")
    p.add_argument("--chromium", default="/usr/bin/chromium")
    p.add_argument("--set", action="append", default=[])
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    load_start = os.getloadavg()

    from playwright.sync_api import sync_playwright

    proc, url = _start_console(args, out)
    res: dict = {"config": args.config, "phase_s": args.phase_s, "url": url}
    try:
        t_a0 = asyncio.run(_press_start(url))
        print(f"phase A: {args.phase_s:g} s with no client", flush=True)
        time.sleep(args.phase_s)  # a tool on the wall clock, not a test
        with sync_playwright() as pw:
            browser = pw.chromium.launch(
                executable_path=args.chromium, args=CHROMIUM_ARGS, headless=True
            )
            ctx = browser.new_context(viewport={"width": 1600, "height": 1000})
            ctx.add_init_script(HOOK_JS)
            page = ctx.new_page()
            page.goto(url)
            print(f"phase B: {args.phase_s:g} s with the page in Chromium", flush=True)
            page.wait_for_timeout(max(0.0, args.phase_s - 10.0) * 1e3)
            st0 = _stats(url)
            page.wait_for_timeout(min(10.0, args.phase_s) * 1e3)
            st1 = _stats(url)
            dt = st1["t_s"] - st0["t_s"]
            res["server_frames_per_s"] = round((st1["frames_sent"] - st0["frames_sent"]) / dt, 1)
            res["server_telemetry_hz"] = round((st1["ticks_sent"] - st0["ticks_sent"]) / dt, 1)
            b = page.evaluate("window.__b")
            res["browser_frames_per_s"] = round(_rate_per_s(b["frames"], 10.0), 1)
            res["browser_telemetry_hz"] = round(_rate_per_s(b["ticks"], 10.0), 1)
            t_b0, t_b1 = b["firstTickTns"], b["lastTickTns"]
            page.screenshot(path=str(out / "console.png"))
            page.keyboard.press("Space")
            page.wait_for_function(
                "window.__b.safeAt !== null && window.__b.acks.some("
                "(a) => (a.message || '').toLowerCase().includes('e-stop'))",
                timeout=30_000,
            )
            b = page.evaluate("window.__b")
            res["estop_key_to_zero_in_browser_ms"] = round(b["safeAt"] - b["estopAt"], 1)
            acks = b["acks"]
            browser.close()
        proc.send_signal(signal.SIGINT)  # Ctrl-C: the loop zeroes the coils, then stops all
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    run_dir = max((d for d in out.iterdir() if d.is_dir() and "bench-console" in d.name),
                  key=lambda d: d.name)  # fmt: skip
    ticks, timing = _read_csv(run_dir / "ticks.csv"), _read_csv(run_dir / "timing.csv")
    res["run_dir"] = str(run_dir)
    res["phase_a"] = _phase(timing, t_a0, t_a0 + args.phase_s * 1e9)
    res["phase_b"] = _phase(timing, t_b0, t_b1)
    for key, (t0, t1) in (
        ("phase_a", (t_a0, t_a0 + args.phase_s * 1e9)),
        ("phase_b", (t_b0, t_b1)),
    ):
        sel = (ticks["t_ns"] >= t0) & (ticks["t_ns"] < t1)
        names, counts = np.unique(ticks["state"][sel], return_counts=True)
        res[key]["states"] = {str(n): int(c) for n, c in zip(names, counts, strict=True)}
    events = (run_dir / "events.log").read_text().splitlines()
    res["safe_events"] = [e.split(" ", 1)[1] for e in events if "-> SAFE" in e]
    pa, pb = res["phase_a"], res["phase_b"]
    if pa["tick_p99_ms"] is not None and pb["tick_p99_ms"] is not None:
        res["tick_p99_delta_ms"] = round(pb["tick_p99_ms"] - pa["tick_p99_ms"], 3)
    delays = [
        a["tick"] - _tick_at(ticks, a["t_ns"])
        for a in acks
        if a.get("t_ns") is not None and a["tick"] >= 0 and a["ok"]
    ]
    res["acks"] = [
        {**{k: a.get(k) for k in ("seq", "ok", "message", "tick", "t_ns")},
         "delay_ticks": a["tick"] - _tick_at(ticks, a["t_ns"]) if a.get("t_ns") else None}
        for a in acks
    ]  # fmt: skip
    if delays:
        d = np.array(delays)
        res["command_delay_ticks"] = {
            "n": len(d), "median": float(np.median(d)), "p99": float(np.percentile(d, 99)),
            "max": float(d.max()),
        }  # fmt: skip
    estop = [a for a in acks if "e-stop" in a.get("message", "").lower() and a.get("t_ns")]
    if estop:
        t_arr = estop[-1]["t_ns"]
        zero = (
            (ticks["t_ns"] >= t_arr)
            & (ticks["state"] == "SAFE")
            & (ticks["i_x_amp"] == 0) & (ticks["i_y_amp"] == 0) & (ticks["i_z_amp"] == 0)
        )  # fmt: skip
        if zero.any():
            i = int(np.argmax(zero))
            res["estop_arrival_to_zero_in_log_ticks"] = float(
                ticks["tick"][i] - _tick_at(ticks, t_arr)
            )
            res["estop_arrival_to_zero_in_log_ms"] = round((ticks["t_ns"][i] - t_arr) / 1e6, 2)
    res["load_avg_start"] = [round(x, 2) for x in load_start]
    res["load_avg_end"] = [round(x, 2) for x in os.getloadavg()]
    res["note"] = "wall-clock figures; the machine may be shared (see load_avg)"
    (out / "bench_console.json").write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps({k: v for k, v in res.items() if k != "acks"}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
