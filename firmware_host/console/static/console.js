// The operator console page: wires the websocket (conn.js), the live view (view.js), the
// plots (plots.js) and manual input (manual.js) to the controls. Protocol:
// docs/console_protocol.md. The page is a viewer and a source of commands; the safety chain
// stays in the loop: E-STOP is one message, and the loop zeroes the field by itself when the
// heartbeat (every 100 ms from here) stops.

import { Connection } from "./conn.js";
import { ManualInput } from "./manual.js";
import { Plots } from "./plots.js";
import { LiveView } from "./view.js";

const HEARTBEAT_MS = 100;
const MANUAL_INPUT_MS = 50; // >= 20 Hz while manual
const STATUS_MS = 100; // the status panel is redrawn at 10 Hz, whatever the telemetry rate
const EVENTS_MAX = 200;

const $ = (id) => document.getElementById(id);

const st = {
  role: "view",
  config: {},
  tick: null,
  state: "—",
  reason: null,
  ticksIn: 0,
  framesIn: 0, // JPEGs received; framesShown (view.js) counts those decoded and drawn
  acks: [],
  sent: [],
  heartbeatPaused: false,
  shownTick: null, // the telemetry the status panel shows
};

// ---------- connection ----------

const conn = new Connection({
  open: () => setConn(true),
  close: () => {
    setConn(false);
    setRole("view");
  },
  hello: (m) => {
    st.config = m.config || {};
    setRole(m.role);
    const c = st.config;
    if (c.image_w_px && c.image_h_px) view.setImageSize(c.image_w_px, c.image_h_px);
    manual.configure(c);
    const sel = $("pathname");
    sel.innerHTML = "";
    for (const p of c.paths || ["O", "N", "line", "square", "figure8"]) {
      const o = document.createElement("option");
      o.value = p;
      o.textContent = p;
      sel.appendChild(o);
    }
    logEvent(`connected as ${m.role}`);
  },
  tick: (t) => {
    st.tick = t;
    st.ticksIn++;
    view.setTick(t);
    plots.push(t);
  },
  path: (m) => view.setPath(m.points_px),
  frame: (_seq, _tNs, blob) => {
    st.framesIn++;
    $("viewhint").hidden = true;
    view.pushFrame(blob);
  },
  ack: (m) => {
    st.acks.push(m);
    if (st.acks.length > 500) st.acks.splice(0, st.acks.length - 500);
    if (m.kind === "HEARTBEAT" && m.ok) return;
    if (m.kind === "MANUAL_INPUT" && m.ok) return;
    logEvent(`${m.kind} #${m.seq}: ${m.ok ? "ok" : "refused"}${m.message ? ": " + m.message : ""}`, m.ok ? "ok" : "err");
  },
  event: (m) => logEvent(m.text),
});

function send(kind, opts) {
  const seq = conn.send(kind, opts);
  if (seq) {
    st.sent.push({ seq, kind, ms: performance.now() });
    if (st.sent.length > 500) st.sent.splice(0, st.sent.length - 500);
  } else if (kind !== "HEARTBEAT" && kind !== "MANUAL_INPUT") {
    logEvent(`${kind} not sent: not connected`, "err");
  }
  return seq;
}

function setConn(on) {
  const b = $("conn");
  b.textContent = on ? "connected" : "disconnected: reconnecting";
  b.className = `badge ${on ? "on" : "off"}`;
}

function setRole(role) {
  st.role = role === "control" ? "control" : "view";
  const b = $("role");
  b.textContent = st.role === "control" ? "control" : "view only";
  b.className = `badge role ${st.role}`;
  const disabled = st.role !== "control";
  for (const el of document.querySelectorAll("[data-control]")) el.disabled = disabled;
}

function logEvent(text, cls = "") {
  const li = document.createElement("li");
  const now = new Date();
  li.textContent = `${now.toTimeString().slice(0, 8)} ${text}`;
  if (cls) li.className = cls;
  const ol = $("events");
  ol.prepend(li);
  while (ol.children.length > EVENTS_MAX) ol.lastChild.remove();
}

// ---------- live view, plots, manual input ----------

const view = new LiveView($("view"), {
  onSelectPoint: (u, v) => send("SELECT_POINT", { args: [u, v] }),
  onSelectBox: (u, v, w, h) => send("SELECT_BOX", { args: [u, v, w, h] }),
  onDrawPath: (pts) => send("SET_PATH", { name: "drawn", points_px: pts }),
});
const plots = new Plots($("plots"));
const manual = new ManualInput();

$("view").addEventListener("mousemove", (ev) => {
  const [u, v] = view.toImage(ev);
  $("cursor").textContent = `${u.toFixed(0)}, ${v.toFixed(0)} px`;
});
$("freeze").addEventListener("change", (ev) => {
  view.frozen = ev.target.checked;
  $("frozenbadge").hidden = !view.frozen;
});
for (const r of document.querySelectorAll("input[name=tool]")) {
  r.addEventListener("change", () => {
    view.tool = document.querySelector("input[name=tool]:checked").value;
  });
}

// ---------- controls ----------

// Anyone watching may stop the coils (the server takes ESTOP from a viewer too); only the
// controlling client may move them.
function estop() {
  send("ESTOP");
}
$("estop").addEventListener("click", estop);
$("start").addEventListener("click", () => send("START"));
$("pause").addEventListener("click", () => send("PAUSE"));
$("stop").addEventListener("click", () => send("STOP"));
$("record").addEventListener("change", (ev) => send("RECORD", { args: [ev.target.checked ? 1 : 0] }));
$("manual").addEventListener("change", (ev) => {
  manual.keyB = 0; // entering or leaving manual never starts with a field on
  send("MANUAL", { args: [ev.target.checked ? 1 : 0] });
});
$("setpath").addEventListener("click", () => send("SET_PATH", { name: $("pathname").value }));
$("pathfile").addEventListener("change", async (ev) => {
  const f = ev.target.files[0];
  if (!f) return;
  // the server parses the file as `--path file.csv|.svg` would, by the name's suffix
  const text = await f.text();
  send("SET_PATH", { name: f.name, text });
  ev.target.value = "";
});

// Re-arm: only from SAFE, only after the reason has been shown and confirmed.
$("rearm").addEventListener("click", () => {
  $("rearmreason").textContent = st.reason || "(no reason given)";
  $("rearmdlg").showModal();
});
$("rearmdlg").addEventListener("close", () => {
  if ($("rearmdlg").returnValue === "rearm") send("REARM");
});

// Keys. E-STOP on Space and Esc is caught first (capture phase on window), whatever has the
// focus: a focused button would otherwise take Space as a click, a dialog Esc as "close".
window.addEventListener(
  "keydown",
  (ev) => {
    if (ev.code === "Space" || ev.key === "Escape") {
      ev.preventDefault();
      ev.stopPropagation();
      if (!ev.repeat) estop();
      return;
    }
    if (isManual() && manual.key(ev, true)) {
      ev.preventDefault();
      ev.stopPropagation();
    }
  },
  true,
);
window.addEventListener(
  "keyup",
  (ev) => {
    if (ev.code === "Space") ev.preventDefault(); // no click on keyup either
    if (isManual()) manual.key(ev, false);
  },
  true,
);
window.addEventListener("blur", () => manual.releaseKeys());

function isManual() {
  return $("manual").checked;
}

// ---------- timers ----------

setInterval(() => {
  if (!st.heartbeatPaused && st.role === "control") send("HEARTBEAT");
}, HEARTBEAT_MS);

setInterval(() => {
  const m = manual.sample();
  setText("man_b", `${m.b.toFixed(1)} G`);
  setText("man_dir", `${deg(m.dirRad).toFixed(0)} °`);
  setText("man_src", m.source);
  setText("man_dm", m.deadMan ? "held" : "released");
  if (st.heartbeatPaused || st.role !== "control" || !isManual()) return;
  send("MANUAL_INPUT", { args: [round3(m.b), round3(m.dirRad), m.f, m.deadMan ? 1 : 0] });
}, MANUAL_INPUT_MS);

let telT0 = performance.now();
let telN0 = 0;
let framesN0 = 0;
setInterval(() => {
  const now = performance.now();
  if (now - telT0 >= 1000) {
    const dt = (now - telT0) / 1000;
    setText("s_tel", `${((st.ticksIn - telN0) / dt).toFixed(0)} Hz`);
    setText("s_fps", `${((view.framesShown - framesN0) / dt).toFixed(1)} fps`);
    telT0 = now;
    telN0 = st.ticksIn;
    framesN0 = view.framesShown;
  }
  renderStatus(st.tick);
}, STATUS_MS);

// ---------- status panel ----------

function renderStatus(t) {
  if (!t || t === st.shownTick) return; // no new telemetry: nothing to redraw
  st.shownTick = t;
  st.state = t.state;
  st.reason = t.reason ?? null;
  setText("state", t.state);
  const sb = $("state");
  if (sb.dataset.state !== t.state) sb.dataset.state = t.state;
  setText("reason", t.reason ? `reason: ${t.reason}` : "");
  setHidden("safepanel", t.state !== "SAFE");
  setText("safereason", t.reason || "—");
  const lost = t.lost === 1 || t.lost === true;
  setHidden("lost", !lost);
  setHidden("recbadge", !t.recording);
  const rec = $("record");
  if (document.activeElement !== rec && rec.checked !== Boolean(t.recording)) {
    rec.checked = Boolean(t.recording);
  }
  setText("s_phase", t.phase ?? "—");
  setText("s_score", fmt(t.track_score, 2));
  setText("s_b", fmt(t.b_gauss, 1, "G"));
  setText("s_f", fmt(t.f_hz, 1, "Hz"));
  setText("s_dir", fmt(t.direction_deg, 1, "°"));
  setText("s_head", fmt(t.est_heading_deg, 1, "°"));
  setText("s_xt", fmt(t.cross_track_mm, 2, "mm"));
  setText("s_he", fmt(t.heading_err_deg, 1, "°"));
  for (const a of ["x", "y", "z"]) {
    setText(`i_${a}`, fmt(t[`i_${a}_amp`], 3));
    setText(`se_${a}`, fmt(t[`sense_${a}_amp`], 3));
  }
  setText("s_loop", fmt(t.loop_hz, 1, "Hz"));
  setText("s_tick", fmt(t.tick_us / 1000, 2, "ms"));
  setText("s_miss", String(t.deadline_misses ?? "—"));
  setText("s_lat", fmt(t.latency_us / 1000, 1, "ms"));
}

// Write a text or a visibility only when it changes: each write, even of the same text,
// invalidates the panel's style and layout and costs the page a new frame (paint, commit,
// composite), at 10-20 Hz.
function setText(id, text) {
  const el = $(id);
  if (el.textContent !== text) el.textContent = text;
}

function setHidden(id, hidden) {
  const el = $(id);
  if (el.hidden !== hidden) el.hidden = hidden;
}

function fmt(x, digits, unit = "") {
  if (typeof x !== "number" || !Number.isFinite(x)) return "—";
  return unit ? `${x.toFixed(digits)} ${unit}` : x.toFixed(digits);
}

function deg(rad) {
  return (rad * 180) / Math.PI;
}

function round3(x) {
  return Math.round(x * 1000) / 1000;
}

// ---------- test hooks (the browser tests; harmless to an operator) ----------

window.__consoleTest = {
  // stop every periodic message: what the loop sees when the page hangs or the network drops
  pauseHeartbeat: () => {
    st.heartbeatPaused = true;
  },
  resumeHeartbeat: () => {
    st.heartbeatPaused = false;
  },
  state: () => ({
    role: st.role,
    connected: conn.open,
    framesShown: view.framesShown,
    draws: view.draws,
    nowMs: performance.now(),
    framesIn: st.framesIn,
    ticksIn: st.ticksIn,
    tick: st.tick,
    acks: st.acks.slice(),
    sent: st.sent.slice(),
    manual: manual.last,
    pathPx: view.pathPx,
  }),
};

setRole("view");
conn.connect();
