"""The operator console end to end: `python -m firmware_host console` (the loop, the server
process, the page) in headless Chromium, clicked as an operator would, and checked against
the run folder the loop writes (ticks.csv, events.log).

One loop + server for the module, on the simulated bench in real time at 640 x 512 px (5
px/mm). The whole-frame acquisition is left to the operator (run.acquire = operator: the
same path in the loop as a failed acquisition): the run starts ARMED with no target, and the
operator selects the swimmer by a click. The tests
run in file order on that one run (each sets up what it needs: re-arm, path, manual); every
wait is for a condition, with a generous upper bound.
"""

from __future__ import annotations

import csv
import math
import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from firmware_host.ticklog import STATE_NAMES
from tests.firmware_host.console.conftest import ARTIFACTS, wait_js

pytestmark = [pytest.mark.browser, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[3]
W, H, PX_PER_MM = 640, 512, 5.0
B_MIN, B_MAX = 20.0, 80.0  # configs/sim.toml [servo]
SETS = [
    f"sim.camera.width_px={W}",
    f"sim.camera.height_px={H}",
    f"camera_map.px_per_mm={PX_PER_MM}",
    f"camera_map.u0_px={W / 2}",
    f"camera_map.v0_px={H / 2}",
    # no auto-acquisition: the operator has to point at the swimmer (the loop takes the path
    # of a failed acquisition; the tracker now finds this swimmer by itself otherwise)
    "run.acquire=operator",
    f"tracker.body_length_px={3 * 2 * PX_PER_MM + 2 * PX_PER_MM}",  # two 3 mm blocks + joint
    f"tracker.body_width_px={2 * PX_PER_MM}",
    # The machine running these is shared (CI, other builds): the wall-clock watchdogs are
    # loosened so that a stalled core does not trip the run. These tests judge the console;
    # the loop's timing is judged by the timing audit (tools.timing_audit, tools.bench_console).
    "safety.tick_hard_limit_ms=5000",
    "safety.max_miss_streak=10000",
    "safety.camera_timeout_s=10",
    "safety.stale_frame_s=10",
    "safety.progress_timeout_s=60",
    # nor is the tick's wake-up under test here: the clock sleeps to 0.1 ms before each
    # deadline and spins the rest, instead of up to 2 ms (a fifth of a core at 100 Hz)
    "timing.spin_max_us=100",
    # the drawn path is short (8 mm): "at its end" within 3 mm, as the test asks of it too
    "servo.arrival_tolerance_mm=3",
    # 10 frames a second to the page instead of 20: no test here is about the frame rate,
    # and each frame is a JPEG encoded by the server and decoded and drawn by Chromium
    "run.console_frame_hz=10",
    # no figures at the end of the run (Ctrl-C): no test reads them, and drawing them took
    # the stack ~1.4 s to stop
    "run.plots=false",
]
SCREENSHOT_ENV = "CONSOLE_SCREENSHOT"  # =1: the mid-run screenshot (artifacts/console_midrun.png)
LONG_S = 90.0  # upper bound of any wait on the live loop (a loaded machine), never a pause


class Stack:
    def __init__(self, out: Path) -> None:
        self.out = out
        cmd = [sys.executable, "-m", "firmware_host", "console", "--config", "configs/sim.toml"]
        cmd += ["--port", "0", "--out", str(out), "--path", "O", "--duration", "600"]
        for s in SETS:
            cmd += ["--set", s]
        self.proc = subprocess.Popen(
            cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        self.lines: list[str] = []
        self.url = self._wait_url()

    def _wait_url(self) -> str:
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + 60
        try:
            while time.monotonic() < deadline:
                if not sel.select(timeout=0.2):
                    continue
                line = self.proc.stdout.readline()
                if not line:
                    break
                self.lines.append(line)
                if line.startswith("console: http"):
                    return line.split(" ", 1)[1].strip()
        finally:
            sel.close()
        self.stop()
        raise RuntimeError("console did not start:\n" + "".join(self.lines))

    @property
    def run_dir(self) -> Path:
        (d,) = [p for p in self.out.iterdir() if p.is_dir()]
        return d

    def ticks(self) -> list[dict]:
        """ticks.csv as written so far (the loop spills finished rows between ticks)."""
        with (self.run_dir / "ticks.csv").open() as f:
            return [r for r in csv.DictReader(f) if r.get("tick")]

    def events(self) -> str:
        return (self.run_dir / "events.log").read_text()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)  # Ctrl-C: coils to zero first, then down
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc.stdout.close()


@pytest.fixture(scope="module")
def stack(browser, tmp_path_factory):  # browser first: no Chromium, no loop started
    s = Stack(tmp_path_factory.mktemp("console-runs"))
    yield s
    s.stop()


@pytest.fixture(scope="module")
def op(stack, browser):
    """The operator's page: connected, in control, showing frames. One page for the module,
    as one operator at one run (the tests run in file order and each leaves the page as an
    operator would): a page load costs Chromium ~0.6 s of CPU, and the page's frames as much
    again until it shows two."""
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    ctx.set_default_timeout(15_000)  # an upper bound for a loaded machine, never a wait
    page = ctx.new_page()
    page.goto(stack.url)
    wait_js(
        page,
        "window.__consoleTest && window.__consoleTest.state().role === 'control'",
        timeout=LONG_S * 1000,
    )
    wait_js(page, "window.__consoleTest.state().framesShown >= 2", timeout=LONG_S * 1000)
    wait_js(page, "window.__consoleTest.state().tick !== null")
    yield page
    ctx.close()


def tick(page) -> dict:
    return page.evaluate("window.__consoleTest.state().tick")


def wait_tick(page, cond_js: str, timeout_s: float = LONG_S) -> dict:
    """Wait until the newest telemetry satisfies cond_js (a JS expression of `t`)."""
    wait_js(
        page,
        f"(() => {{ const t = window.__consoleTest.state().tick; return t && ({cond_js}); }})()",
        timeout=timeout_s * 1000,
    )
    return tick(page)


def command(page, selector_or_key: str, kind: str, timeout_s: float = LONG_S) -> dict:
    """Click a control (or press a key), then wait for the ack of the command it sent."""
    n = page.evaluate(
        "k => window.__consoleTest.state().sent.filter(s => s.kind === k).length", kind
    )
    if selector_or_key.startswith("key:"):
        page.keyboard.press(selector_or_key[4:])
    else:
        page.click(selector_or_key)
    wait_js(
        page,
        "([k, n]) => window.__consoleTest.state().sent.filter(s => s.kind === k).length > n",
        arg=[kind, n],
    )
    seq = page.evaluate(
        "k => window.__consoleTest.state().sent.filter(s => s.kind === k).pop().seq", kind
    )
    wait_js(
        page,
        "s => window.__consoleTest.state().acks.some(a => a.seq === s)",
        arg=seq,
        timeout=timeout_s * 1000,
    )
    return page.evaluate("s => window.__consoleTest.state().acks.find(a => a.seq === s)", seq)


def last_seq(page) -> int:
    """The seq of the newest command the page sent (heartbeats included): an ack for a later
    command has a larger seq. (The page keeps its last 500 acks: a count of them stops
    growing on a page open for a minute, a seq does not.)"""
    return page.evaluate(
        "(s => s.length ? s[s.length - 1].seq : 0)(window.__consoleTest.state().sent)"
    )


def wait_ack(page, kind: str, after_seq: int, timeout_s: float = LONG_S) -> dict:
    """The ack of the first command of this kind sent after the one with seq after_seq."""
    return wait_js(
        page,
        "([k, s]) => window.__consoleTest.state().acks.find(a => a.kind === k && a.seq > s)",
        arg=[kind, after_seq],
        timeout=timeout_s * 1000,
    ).json_value()


def screen_map(page):
    """(u, v) image px -> screen point on the live view, for the view's box now: read once
    for a whole stroke (each read is a round trip to the page)."""
    box = page.locator("#view").bounding_box()
    s = min(box["width"] / W, box["height"] / H)
    ox, oy = (box["width"] - s * W) / 2, (box["height"] - s * H) / 2
    return lambda u_px, v_px: (box["x"] + ox + s * u_px, box["y"] + oy + s * v_px)


def screen_xy(page, u_px: float, v_px: float) -> tuple[float, float]:
    return screen_map(page)(u_px, v_px)


def to_px(x_mm: float, y_mm: float) -> tuple[float, float]:
    return W / 2 + PX_PER_MM * x_mm, H / 2 + PX_PER_MM * y_mm


def ticks_through(stack: Stack, n: int) -> list[dict]:
    """ticks.csv rows up to tick n at least (waits for the loop to spill them)."""
    deadline = time.monotonic() + LONG_S
    while True:
        rows = stack.ticks()
        if rows and int(float(rows[-1]["tick"])) >= n:
            return rows
        if time.monotonic() > deadline:
            raise AssertionError(f"ticks.csv has no tick {n} yet ({len(rows)} rows)")
        time.sleep(0.05)  # waiting on another process's file, not pacing the test


def row(rows: list[dict], n: int) -> dict:
    (r,) = [r for r in rows if int(float(r["tick"])) == n]
    return r


def state_of(r: dict) -> str:
    st = r["state"]  # ticks.csv writes the state by name (the record holds its index)
    return st if st in STATE_NAMES else STATE_NAMES[int(float(st))]


def select_swimmer(page) -> dict:
    t = tick(page)
    # where the operator sees it on the image (the sim's truth when the frame was taken)
    u, v = to_px(t["frame_true_x_mm"], t["frame_true_y_mm"])
    page.mouse.click(*screen_xy(page, u, v))
    return t


def on_swimmer(t: dict) -> bool:
    """The tracker is on the swimmer: within half its body length (7 mm) of its centre, as
    the sim's truth has it when that frame was taken (never fed to a stage)."""
    if t["lost"] != 0 or t["meas_x_mm"] is None:
        return False
    dx, dy = t["meas_x_mm"] - t["frame_true_x_mm"], t["meas_y_mm"] - t["frame_true_y_mm"]
    return math.hypot(dx, dy) < 3.5


def ensure_tracked(page) -> dict:
    """As an operator after a loss: select the swimmer again if the tracker is not on it."""
    t = tick(page)
    if not on_swimmer(t):
        seq = last_seq(page)
        select_swimmer(page)
        wait_ack(page, "SELECT_POINT", seq)
        t = wait_tick(page, f"t.lost === 0 && t.tick > {t['tick'] + 5}")
    return t


def test_page_loads_and_shows_frames_of_a_run_whose_acquisition_failed(op, stack):
    wait_js(op, "window.__consoleTest.state().framesShown >= 10")
    t = wait_tick(op, "t.state === 'ARMED' && Number.isFinite(t.true_x_mm)")
    assert t["b_gauss"] == 0 and t["i_x_amp"] == 0
    assert "acquisition left to the operator" in stack.events()
    assert "acquired swimmer" not in stack.events()
    wait_js(op, "document.getElementById('state').textContent === 'ARMED'")


def test_foreign_origin_is_refused(stack, browser):
    """A page of another site, open in the operator's browser, opens a socket to the console."""
    ctx = browser.new_context()
    page = ctx.new_page()
    page.route(
        "http://other-site.test/**",
        lambda route: route.fulfill(status=200, content_type="text/html", body="<p>hi</p>"),
    )
    page.goto("http://other-site.test/")
    ws_url = stack.url.split("?")[0].replace("http://", "ws://") + "ws"
    outcome = page.evaluate(
        """url => new Promise(done => {
            const ws = new WebSocket(url);
            ws.onopen = () => { done("open"); ws.close(); };
            ws.onerror = () => done("refused");
        })""",
        ws_url,
    )
    ctx.close()
    assert outcome == "refused"


def test_bad_commands_answered_with_an_error_and_nothing_applied(op, stack):
    ack = command(op, "#start", "START")
    assert not ack["ok"] and "select the swimmer" in ack["message"]
    # a path drawn off the dish: refused by the server, the path stays
    path_before = op.evaluate("window.__consoleTest.state().sent.length")
    op.check("input[name=tool][value=draw]")
    to_screen = screen_map(op)
    op.mouse.move(*to_screen(W / 2, H / 2))
    op.mouse.down()
    for k in range(1, 11):
        op.mouse.move(*to_screen(W / 2 + k * 30, H / 2 + k * 24))
    op.mouse.up()
    wait_js(
        op,
        "n => window.__consoleTest.state().acks.some(a => a.kind === 'SET_PATH' && !a.ok)",
        arg=path_before,
    )
    ack = op.evaluate("window.__consoleTest.state().acks.find(a => a.kind === 'SET_PATH')")
    assert "outside safety.region_radius_mm" in ack["message"]
    assert "path_" not in " ".join(p.name for p in stack.run_dir.iterdir())  # nothing saved
    op.wait_for_selector("#events li.err")
    t = tick(op)
    assert t["state"] == "ARMED" and t["b_gauss"] == 0
    op.check("input[name=tool][value=select]")  # the next test selects by a click


def test_click_on_the_swimmer_then_it_is_tracked(op, stack):
    select_swimmer(op)
    ack = wait_js(
        op, "window.__consoleTest.state().acks.find(a => a.kind === 'SELECT_POINT')"
    ).json_value()
    assert ack["ok"], ack["message"]
    t = wait_tick(op, "t.lost === 0 && Number.isFinite(t.meas_x_mm)")
    assert on_swimmer(t), t
    t1 = wait_tick(op, f"t.tick >= {t['tick'] + 50}")  # and still on it half a second later
    assert on_swimmer(t1), t1
    assert op.locator("#lost").is_hidden()


def _draw(page, pts_px):
    page.check("input[name=tool][value=draw]")
    to_screen = screen_map(page)
    page.mouse.move(*to_screen(*pts_px[0]))
    page.mouse.down()
    for p in pts_px[1:]:
        page.mouse.move(*to_screen(*p), steps=3)
    page.mouse.up()
    page.check("input[name=tool][value=select]")


def test_drawn_path_is_followed_to_the_end(op, stack):
    t = ensure_tracked(op)
    # a straight 8 mm from the swimmer along its heading, drawn with the mouse
    hd = math.radians(t["est_heading_deg"])
    x0, y0 = t["est_x_mm"], t["est_y_mm"]
    pts = [to_px(x0 + s * math.cos(hd), y0 + s * math.sin(hd)) for s in range(0, 9)]
    seq = last_seq(op)
    _draw(op, pts)
    ack = wait_ack(op, "SET_PATH", seq)
    assert ack["ok"], ack["message"]
    assert any(p.name.startswith("path_") for p in stack.run_dir.iterdir())  # saved in the run
    ack = command(op, "#start", "START")
    assert ack["ok"], ack["message"]
    wait_tick(op, "t.state === 'RUNNING'")
    t = wait_tick(op, "t.phase === 'done' || t.state !== 'RUNNING'", timeout_s=120)
    assert t["phase"] == "done", (t["state"], t["reason"], stack.events()[-600:])
    assert t["state"] == "RUNNING"
    # the path the page shows is the drawn one (as the server sent it back), and the tick that
    # declared it done had the swimmer at its end (servo.arrival_tolerance_mm = 3 mm)
    u, v = op.evaluate("window.__consoleTest.state().pathPx").pop()
    end_x, end_y = (u - W / 2) / PX_PER_MM, (v - H / 2) / PX_PER_MM
    assert math.hypot(end_x - (x0 + 8 * math.cos(hd)), end_y - (y0 + 8 * math.sin(hd))) < 0.5
    rows = ticks_through(stack, t["tick"])
    first = next(r for r in rows if r["phase"] in ("done", "2"))
    err_mm = math.hypot(float(first["est_x_mm"]) - end_x, float(first["est_y_mm"]) - end_y)
    # 3 mm, plus the follower judging arrival on its own (predicted) pose, not the record's
    assert err_mm <= 3.5, (err_mm, first)


def test_estop_during_a_run_zeroes_the_coils_in_the_same_tick(op, stack):
    ensure_tracked(op)
    op.select_option("#pathname", "O")
    ack = command(op, "#setpath", "SET_PATH")
    assert ack["ok"], ack["message"]
    ack = command(op, "#start", "START")
    assert ack["ok"], ack["message"]
    t = wait_tick(op, "t.state === 'RUNNING' && t.b_gauss > 0 && Math.abs(t.i_x_amp) > 0")
    if os.environ.get(SCREENSHOT_ENV):
        # the console mid-run (docs/console.png is one of these): a second of path, trail,
        # plots. On request only: nothing reads it, and the second of run it waits for costs
        # every process of the stack (~1.5 CPU s with the screenshot)
        wait_tick(op, f"t.tick >= {t['tick'] + 100} && t.b_gauss > 0")
        ARTIFACTS.mkdir(exist_ok=True)
        op.screenshot(path=str(ARTIFACTS / "console_midrun.png"), full_page=True)
    ack = command(op, "key:Space", "ESTOP")
    assert ack["ok"], ack["message"]
    n = ack["tick"]
    rows = ticks_through(stack, n + 1)
    before, at = row(rows, n - 1), row(rows, n)
    assert state_of(before) == "RUNNING" and float(before["b_gauss"]) > 0
    # the tick that took the command is SAFE with every commanded current at zero
    assert state_of(at) == "SAFE"
    assert [float(at[f"i_{a}_amp"]) for a in "xyz"] == [0.0, 0.0, 0.0]
    assert float(at["b_gauss"]) == 0.0
    for r in rows:  # and so is every tick after it
        if int(float(r["tick"])) > n:
            assert state_of(r) == "SAFE" and float(r["b_gauss"]) == 0.0
    # no later than the first tick due after the command was in the slot (the ack's
    # posted_t_ns, loop time): a tick polls the slot before its stages, at or after its
    # deadline. Judged from the post, not the arrival (t_ns): the server's own delay between
    # the two is this machine's scheduling (4 ticks once, beside a full make test at load 12)
    t_arr, t_post = ack["t_ns"], ack["posted_t_ns"]
    assert 0 <= t_arr <= t_post, (t_arr, t_post)
    first_due = min(int(float(r["tick"])) for r in rows if float(r["t_ns"]) >= t_post)
    assert n <= first_due, (t_post, first_due, n)
    # the page shows the reason; re-arm only through the dialog that repeats it
    op.wait_for_selector("#safepanel", state="visible")
    wait_js(op, "document.getElementById('safereason').textContent === 'operator e-stop'")
    op.click("#rearm")
    assert op.inner_text("#rearmreason") == "operator e-stop"
    ack = command(op, "#rearmok", "REARM")
    assert ack["ok"], ack["message"]
    wait_tick(op, "t.state === 'ARMED'")


def test_manual_mode_by_keys_then_heartbeat_loss_zeroes_the_field(op, stack):
    wait_tick(op, "t.state === 'ARMED'")
    op.check("#manual")
    assert command(op, "#start", "START")["ok"]
    op.locator("#view").click(position={"x": 3, "y": 3})  # focus off the controls
    wait_tick(op, "t.state === 'RUNNING' && t.phase === 'manual'")
    op.keyboard.press("KeyW")  # off -> b_min
    op.keyboard.press("KeyW")  # + 5 G
    op.keyboard.press("ArrowDown")  # image down: +90 deg
    t = wait_tick(op, f"t.b_gauss === {B_MIN + 5} && Math.abs(t.direction_deg - 90) < 0.5")
    assert t["phase"] == "manual" and max(abs(t[f"i_{a}_amp"]) for a in "xyz") > 0
    # the page goes quiet (no heartbeat, no input): the loop sets B = 0 by itself
    op.evaluate("window.__consoleTest.pauseHeartbeat()")
    t = wait_tick(op, "t.b_gauss === 0")
    assert t["state"] == "RUNNING" and t["phase"] == "manual"
    assert "manual: no input for" in stack.events()
    op.evaluate("window.__consoleTest.resumeHeartbeat()")
    wait_tick(op, f"t.b_gauss === {B_MIN + 5}")  # input again: the field is back


GAMEPAD_STUB = """
window.__pad = {axes: [0, 0, 0, 0], a: false};
navigator.getGamepads = () => [{
  id: "stub pad", index: 0, connected: true, mapping: "standard", timestamp: performance.now(),
  axes: window.__pad.axes.slice(),
  buttons: Array.from({length: 17}, (_, i) => ({
    pressed: i === 0 && window.__pad.a, touched: false, value: i === 0 && window.__pad.a ? 1 : 0,
  })),
}];
"""


def test_manual_mode_by_gamepad_with_dead_man(op):
    page = op  # a pad plugged into the operator's computer: the page reads it from now on
    page.evaluate(GAMEPAD_STUB)
    wait_js(page, "window.__consoleTest.state().manual.source === 'pad: stub pad'")
    page.check("#manual")  # the loop keeps manual on; this page says so too
    wait_tick(page, "t.state === 'RUNNING' && t.phase === 'manual'")
    # stick half right (past the dead zone), dead-man held
    page.evaluate("() => { window.__pad.axes = [0.575, 0, 0, 0]; window.__pad.a = true; }")
    want_b = B_MIN + (B_MAX - B_MIN) * (0.575 - 0.15) / 0.85
    t = wait_tick(page, f"Math.abs(t.b_gauss - {want_b}) < 0.05 && Math.abs(t.direction_deg) < 0.5")
    assert t["phase"] == "manual"
    page.evaluate("() => { window.__pad.a = false; }")  # released: B = 0, stick or not
    wait_tick(page, "t.b_gauss === 0")
    assert command(page, "#stop", "STOP")["ok"]
    wait_tick(page, "t.state === 'STOPPED'")
