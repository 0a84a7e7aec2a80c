"""The console page in headless Chromium against a scripted server (fake_server.py): what
the operator sees, and what each click and key sends. What the loop then does with those
commands is tested against the real stack in test_browser_stack.py."""

from __future__ import annotations

import json
import math

import pytest

from tests.firmware_host.console.conftest import wait_js
from tests.firmware_host.console.fake_server import CONFIG, FakeConsoleServer

pytestmark = pytest.mark.browser

W, H = CONFIG["image_w_px"], CONFIG["image_h_px"]


@pytest.fixture(scope="module")
def fake():
    srv = FakeConsoleServer()
    srv.start()
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def page(fake, browser):
    """The module's one controlling page: a page load costs Chromium ~0.6 s of CPU, and its
    first frames as much again; `console` gives each test this page as a fresh one."""
    fake.reset()
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    ctx.set_default_timeout(15_000)  # an upper bound for a loaded machine, never a wait
    pg = ctx.new_page()
    pg.goto(fake.url)
    wait_js(pg, "window.__consoleTest && window.__consoleTest.state().role === 'control'")
    yield pg
    ctx.close()


# what a test may leave on the page that a fresh page would not have
UNDO_JS = """() => {
  window.__consoleTest.resumeHeartbeat();
  delete navigator.getGamepads;  // a stub pad: the page's own Gamepad API again
  const dlg = document.getElementById("rearmdlg");
  if (dlg.open) dlg.close("cancel");
  document.activeElement?.blur();
  document.getElementById("events").replaceChildren();
}"""


def last_seq(page) -> int:
    """The seq of the newest command the page sent (0 if none)."""
    return page.evaluate(
        "(s => s.length ? s[s.length - 1].seq : 0)(window.__consoleTest.state().sent)"
    )


@pytest.fixture
def console(fake, page):
    """A controlling page, connected and showing frames, as a fresh page would be: the
    module's page with what the last test left undone, and the server's state reset."""
    page.evaluate(UNDO_JS)
    page.uncheck("#freeze")
    page.uncheck("#manual")  # sends MANUAL 0 if the last test left manual on
    page.check("input[name=tool][value=select]")
    seq = last_seq(page)  # answered before the server forgets the commands
    wait_js(
        page, "s => s === 0 || window.__consoleTest.state().acks.some(a => a.seq === s)", arg=seq
    )
    gen = fake.reset(keep_clients=True)
    page.evaluate("s => { window.__seq0 = s; }", seq)  # wait_sent counts what follows
    # One wait for three conditions, which come in their own time (a tick each 50 ms, a frame
    # each 100 ms, the status panel at 10 Hz): waited one after the other they took the sum,
    # with the page drawing all along. The page shows the reset telemetry (its tick carries
    # the new generation), then a frame shown after that one: frames flow (the page was never
    # reloaded, and so had shown frames long before); and the status panel shows the reset
    # telemetry.
    wait_js(page, RESET_SHOWN_JS, arg=gen)
    return page


RESET_SHOWN_JS = """g => {
  const s = window.__consoleTest.state();
  if ((s.tick || {}).test_gen !== g) return false;
  if (window.__resetGen !== g) {  // the first poll that sees the reset tick
    window.__resetGen = g;
    window.__resetFrames = s.framesShown;
  }
  return s.framesShown >= window.__resetFrames + 1
    && document.getElementById('state').textContent === 'RUNNING'
    && document.getElementById('lost').hidden
    && document.getElementById('safepanel').hidden;
}"""


def wait_sent(fake, page, kind, n=1):
    """Wait until the server holds n commands of this kind (sent since the test began);
    return them."""
    wait_js(
        page,
        """([k, n]) => window.__consoleTest.state().sent.filter(
             s => s.kind === k && s.seq > (window.__seq0 || 0)).length >= n""",
        arg=[kind, n],
    )
    # the page sent them; the server reads them a moment later
    for _ in range(200):
        got = fake.sent(kind)
        if len(got) >= n:
            return got
        page.wait_for_timeout(10)
    raise AssertionError(f"server got {len(fake.sent(kind))} {kind}, wanted {n}")


def canvas_map(page):
    """(u, v) image px -> screen point on the live view (the image is scaled to fit), for the
    view's box now: read once for a whole stroke (each read is a round trip to the page)."""
    box = page.locator("#view").bounding_box()
    s = min(box["width"] / W, box["height"] / H)
    ox = (box["width"] - s * W) / 2
    oy = (box["height"] - s * H) / 2
    return lambda u_px, v_px: (box["x"] + ox + s * u_px, box["y"] + oy + s * v_px)


def canvas_point(page, u_px, v_px):
    """Screen point of image pixel (u, v) on the live view."""
    return canvas_map(page)(u_px, v_px)


def test_page_loads_shows_frames_status_and_plots(console):
    st = console.evaluate("window.__consoleTest.state()")
    assert st["connected"] and st["framesShown"] >= 2
    wait_js(console, "document.getElementById('s_b').textContent === '60.0 G'")
    assert console.inner_text("#state") == "RUNNING"
    assert console.inner_text("#i_x") == "1.000"
    assert console.inner_text("#se_z") == "-0.210"
    assert console.inner_text("#s_lat") == "12.0 ms"
    assert console.locator("#plots .uplot").count() == 4
    assert console.locator("#lost").is_hidden()
    assert console.locator("#estop").is_visible() and console.locator("#estop").is_enabled()


def test_lost_badge_shown_when_tracker_lost(console, fake):
    fake.set_tick(lost=1, track_score=0.1)
    console.wait_for_selector("#lost", state="visible")
    assert console.inner_text("#lost") == "LOST"


def test_click_on_frame_selects_swimmer_at_that_image_pixel(console, fake):
    console.mouse.click(*canvas_point(console, 200, 300))
    (cmd,) = wait_sent(fake, console, "SELECT_POINT")
    u, v = cmd["args"]
    assert abs(u - 200) <= 1.5 and abs(v - 300) <= 1.5


def test_drag_box_on_frozen_frame_selects_that_box(console, fake):
    console.check("#freeze")
    console.wait_for_selector("#frozenbadge", state="visible")
    shown = console.evaluate("window.__consoleTest.state().framesShown")
    to_screen = canvas_map(console)
    x0, y0 = to_screen(100, 120)
    x1, y1 = to_screen(160, 150)
    console.mouse.move(x0, y0)
    console.mouse.down()
    console.mouse.move(x1, y1, steps=5)
    console.mouse.up()
    (cmd,) = wait_sent(fake, console, "SELECT_BOX")
    u, v, w, h = cmd["args"]
    assert abs(u - 100) <= 1.5 and abs(v - 120) <= 1.5
    assert abs(w - 60) <= 2 and abs(h - 30) <= 2
    # the frame stayed frozen while the server kept sending new ones
    assert console.evaluate("window.__consoleTest.state().framesShown") == shown


def test_frozen_view_follows_the_telemetry_redrawn_at_most_every_100_ms(console, fake):
    """On a frozen frame the overlays still move with the telemetry (20 messages a second
    here, 60 from the real server), redrawn no sooner than 100 ms after the last redraw:
    each is a software-rendered frame in Chromium, beside the loop."""
    console.check("#freeze")
    console.wait_for_selector("#frozenbadge", state="visible")
    st0 = console.evaluate("window.__consoleTest.state()")
    # ten messages later, and at least one redraw for them (a loaded machine: later, not more)
    wait_js(
        console,
        "([n, d]) => window.__consoleTest.state().ticksIn >= n + 10"
        " && window.__consoleTest.state().draws > d",
        arg=[st0["ticksIn"], st0["draws"]],
    )
    st1 = console.evaluate("window.__consoleTest.state()")
    draws = st1["draws"] - st0["draws"]
    elapsed_ms = st1["nowMs"] - st0["nowMs"]
    # redraws 100 ms apart or more: at most one per 100 ms of the window, plus its first
    assert draws <= elapsed_ms / 100 + 1, (draws, elapsed_ms, st1["ticksIn"] - st0["ticksIn"])


def test_drawn_path_sent_as_image_points(console, fake):
    console.check("input[name=tool][value=draw]")
    pts = [(200 + 100 * math.cos(a / 10), 256 + 100 * math.sin(a / 10)) for a in range(0, 40)]
    to_screen = canvas_map(console)
    console.mouse.move(*to_screen(*pts[0]))
    console.mouse.down()
    for p in pts[1:]:
        console.mouse.move(*to_screen(*p))
    # let go 3.5 px further along the arc: closer than the 4 px between kept points, and yet
    # the path ends there (it once ended at the last kept point, up to 4 px short)
    end = (200 + 100 * math.cos(3.935), 256 + 100 * math.sin(3.935))
    console.mouse.move(*to_screen(*end))
    console.mouse.up()
    (cmd,) = wait_sent(fake, console, "SET_PATH")
    assert cmd["name"] == "drawn"
    got = cmd["points_px"]
    assert len(got) >= 10
    assert abs(got[0][0] - pts[0][0]) <= 1.5 and abs(got[0][1] - pts[0][1]) <= 1.5
    assert abs(got[-1][0] - end[0]) <= 1.5 and abs(got[-1][1] - end[1]) <= 1.5
    for u, v in got:  # every point on the drawn arc (radius 100 px about (200, 256))
        assert abs(math.hypot(u - 200, v - 256) - 100) <= 3
    assert fake.sent("SELECT_POINT") == [] and fake.sent("SELECT_BOX") == []


def test_path_by_name_and_uploaded_csv(console, fake, tmp_path):
    console.select_option("#pathname", "figure8")
    console.click("#setpath")
    (cmd,) = wait_sent(fake, console, "SET_PATH")
    assert cmd["name"] == "figure8"
    csv = tmp_path / "upload.csv"
    csv.write_text("x_mm,y_mm\n0,0\n10,0\n10,10\n")
    console.set_input_files("#pathfile", str(csv))
    cmd = wait_sent(fake, console, "SET_PATH", 2)[1]
    assert cmd["name"] == "upload.csv" and cmd["text"] == csv.read_text()


@pytest.mark.parametrize("key", ["Space", "Escape"])
def test_estop_key_is_never_swallowed_by_a_focused_control(console, fake, key):
    console.focus("#start")  # Space on a focused button would click it
    console.keyboard.press(key)
    (cmd,) = wait_sent(fake, console, "ESTOP")
    assert cmd["args"] == []
    console.focus("#pathname")
    console.keyboard.press(key)
    wait_sent(fake, console, "ESTOP", 2)
    assert fake.sent("START") == []


def test_estop_button_and_run_buttons(console, fake):
    for sel, kind in [("#start", "START"), ("#pause", "PAUSE"), ("#stop", "STOP")]:
        console.click(sel)
        wait_sent(fake, console, kind)
    console.click("#estop")
    wait_sent(fake, console, "ESTOP")
    console.check("#record")
    (rec,) = wait_sent(fake, console, "RECORD")
    assert rec["args"] == [1]


def test_rearm_only_after_the_reason_is_shown_and_confirmed(console, fake):
    assert console.locator("#safepanel").is_hidden()
    fake.set_tick(state="SAFE", reason="operator e-stop", b_gauss=0.0)
    console.wait_for_selector("#safepanel", state="visible")
    assert console.inner_text("#safereason") == "operator e-stop"
    console.click("#rearm")
    assert console.inner_text("#rearmreason") == "operator e-stop"
    console.click("#rearmcancel")
    console.wait_for_selector("#rearmdlg", state="hidden")
    console.click("#rearm")
    console.click("#rearmok")
    wait_sent(fake, console, "REARM")
    assert len(fake.sent("REARM")) == 1


def test_refused_command_shown_with_its_reason(console, fake):
    fake.refuse["SET_PATH"] = "path leaves the dish: 61.0 mm > 48.0 mm"
    console.click("#setpath")
    console.wait_for_selector("#events li.err")
    assert "path leaves the dish" in console.inner_text("#events li.err")


def _manual_inputs(fake):
    return [c["args"] for c in fake.sent("MANUAL_INPUT")]


def test_manual_mode_by_keys(console, fake):
    console.check("#manual")
    (m,) = wait_sent(fake, console, "MANUAL")
    assert m["args"] == [1]
    console.locator("#view").click(position={"x": 5, "y": 5})  # focus leaves the checkbox
    console.keyboard.press("KeyW")  # off -> b_min
    console.keyboard.press("KeyW")  # + 5 G
    console.keyboard.down("ArrowUp")  # image up: -90 deg
    console.keyboard.down("ArrowRight")  # and right: -45 deg
    console.keyboard.up("ArrowUp")
    console.keyboard.up("ArrowRight")
    want_b = CONFIG["b_min_gauss"] + 5
    wait_js(console, "b => window.__consoleTest.state().manual.b === b", arg=want_b)
    n0 = len(_manual_inputs(fake))
    wait_sent(fake, console, "MANUAL_INPUT", n0 + 2)
    b, d, f, held = _manual_inputs(fake)[-1]
    assert b == want_b and held == 1 and f == CONFIG["f_nominal_hz"]
    assert d == pytest.approx(-math.pi / 4, abs=1e-3)
    for _ in range(10):  # S steps down and never below zero
        console.keyboard.press("KeyS")
    wait_js(console, "window.__consoleTest.state().manual.b === 0")
    # arrows steer only in manual mode; outside it they send nothing
    console.uncheck("#manual")
    wait_sent(fake, console, "MANUAL", 2)
    n = len(_manual_inputs(fake))
    console.keyboard.press("KeyW")
    console.wait_for_timeout(200)
    assert len(_manual_inputs(fake)) == n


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


def test_manual_mode_by_gamepad_with_dead_man(console, fake):
    page = console
    page.evaluate(GAMEPAD_STUB)  # a pad plugged in: the page reads it from now on
    wait_js(page, "window.__consoleTest.state().manual.source === 'pad: stub pad'")
    page.check("#manual")
    # stick fully down-left, dead-man held: B = b_max, direction 135 deg (image y down)
    page.evaluate("() => { window.__pad.axes = [-0.7071, 0.7071, 0, 0]; window.__pad.a = true; }")
    wait_js(page, "window.__consoleTest.state().manual.deadMan === true")
    n0 = len(_manual_inputs(fake))
    wait_sent(fake, page, "MANUAL_INPUT", n0 + 2)
    b, d, _f, held = _manual_inputs(fake)[-1]
    assert held == 1 and b == pytest.approx(CONFIG["b_max_gauss"], abs=0.1)
    assert d == pytest.approx(3 * math.pi / 4, abs=1e-3)
    assert page.inner_text("#man_src") == "pad: stub pad"
    # dead-man released: the page asks for no field, whatever the stick says
    page.evaluate("() => { window.__pad.a = false; }")
    wait_js(page, "window.__consoleTest.state().manual.deadMan === false")
    n1 = len(_manual_inputs(fake))
    wait_sent(fake, page, "MANUAL_INPUT", n1 + 2)
    b, _d, _f, held = _manual_inputs(fake)[-1]
    assert b == 0 and held == 0


def test_heartbeat_and_its_loss(console, fake):
    n0 = len(fake.sent("HEARTBEAT"))
    wait_sent(fake, console, "HEARTBEAT", n0 + 3)
    console.check("#manual")
    wait_sent(fake, console, "MANUAL_INPUT", 2)
    console.evaluate("window.__consoleTest.pauseHeartbeat()")
    # after the pause, neither heartbeats nor manual input leave the page: once the server
    # holds the last command the page sent before it (a message already on the wire)
    last = last_seq(console)
    for _ in range(200):
        if any(c.get("seq", 0) >= last for c in fake.sent()):
            break
        console.wait_for_timeout(10)
    else:
        raise AssertionError(f"server never got the page's command #{last}")
    hb, mi = len(fake.sent("HEARTBEAT")), len(fake.sent("MANUAL_INPUT"))
    console.wait_for_timeout(400)
    assert (len(fake.sent("HEARTBEAT")), len(fake.sent("MANUAL_INPUT"))) == (hb, mi)
    console.evaluate("window.__consoleTest.resumeHeartbeat()")
    wait_sent(fake, console, "HEARTBEAT", hb + 1)


def test_second_client_is_view_only_but_may_estop(console, fake, new_page):
    viewer = new_page(fake.url)
    wait_js(viewer, "window.__consoleTest && window.__consoleTest.state().connected")
    wait_js(viewer, "window.__consoleTest.state().framesShown >= 1")
    assert viewer.inner_text("#role") == "view only"
    for sel in ["#start", "#pause", "#stop", "#setpath", "#pathfile", "#manual", "#record"]:
        assert viewer.locator(sel).is_disabled(), sel
    assert "view only" in viewer.evaluate(
        "getComputedStyle(document.querySelector('fieldset[disabled]'), '::after').content"
    )
    # the viewer sees the same status as the controller
    wait_js(viewer, "document.getElementById('s_b').textContent === '60.0 G'")
    # it sends no heartbeat, but anyone watching may stop the coils
    assert viewer.locator("#estop").is_enabled()
    viewer.keyboard.press("Space")
    wait_js(viewer, "window.__consoleTest.state().acks.some(a => a.kind === 'ESTOP' && a.ok)")
    assert viewer.evaluate("window.__consoleTest.state().sent.every(s => s.kind === 'ESTOP')")


def test_run_history_lists_run_folders(fake, new_page):
    page = new_page(fake.url + "runs")
    page.wait_for_selector("#runs tbody tr")
    row = page.inner_text("#runs tbody tr")
    assert "20261216T000000Z-sim-O" in row and "rmsd 1.2 mm" in row and "ticks.csv" in row
    assert json.loads(page.evaluate("JSON.stringify(document.title)")).endswith("run history")
