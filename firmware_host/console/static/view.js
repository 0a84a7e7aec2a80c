// The live view: the newest JPEG frame scaled to fit the canvas, and over it the path, the
// trail, the reference point, the Kalman estimate, the tracked box and the heading arrow.
// Mouse: click = select the swimmer at a point, drag = select by box, or (draw tool) drag a path.
// All overlay positions arrive in image pixels; the canvas maps them with one scale + offset.

const TRAIL_N = 400; // estimate positions kept for the trail (a few seconds at 50+ Hz)
const DRAG_MIN_PX = 6; // a drag shorter than this (screen px) is a click
const DRAW_STEP_PX = 4; // a drawn path keeps a point every 4 image px of mouse travel
// Telemetry (60 Hz from the server) redraws the view no sooner than this after its last
// draw. A frame (10-20 fps) is drawn as soon as it is decoded, with the newest telemetry
// over it: while frames come, the overlays move with the image they are drawn on; on a
// frozen frame (or none) they move at 10 Hz, as the status panel. Each redraw is a
// software-rendered canvas frame in Chromium (~10 ms of CPU), beside the loop on the lab PC.
const TICK_REDRAW_MS = 100;

export class LiveView {
  constructor(canvas, { onSelectPoint, onSelectBox, onDrawPath }) {
    this.canvas = canvas;
    // opaque: every draw fills the whole canvas first, so the compositor need not blend it
    // with the page under it (software compositing: ~10 % of the page's CPU)
    this.ctx = canvas.getContext("2d", { alpha: false });
    this.cb = { onSelectPoint, onSelectBox, onDrawPath };
    this.imageW = 1280;
    this.imageH = 1024;
    this.bitmap = null; // the frame on screen
    this.frozen = false;
    this.tool = "select";
    this.tick = null;
    this.pathPx = [];
    this.trail = [];
    this.drag = null; // {u0, v0, u, v, sx0, sy0, points}
    this.framesShown = 0;
    this.draws = 0; // redraws of the view (the tests count them)
    this.decoding = false;
    this.nextBlob = null;
    this._raf = 0; // the animation frame asked for, 0 if none
    this._tickTimer = 0; // a telemetry redraw waiting for TICK_REDRAW_MS to pass, 0 if none
    this._lastDrawMs = -Infinity;
    this._drawAfterDecode = false;
    this._bindMouse();
    // the canvas follows its CSS box: a resized window redraws even when nothing else moves
    new ResizeObserver(() => this.invalidate()).observe(canvas);
    this.invalidate();
  }

  // Redraw at the next animation frame, once however many changes come before it. No frame
  // is asked for while nothing changes: an animation frame requested every frame keeps the
  // renderer producing 60 main frames a second (34 a second when asked, on the fake server's
  // 20 ticks/s + 10 fps), each rendered in software without a GPU, and the browser shares
  // the machine with the loop.
  invalidate() {
    if (this._raf) return;
    if (this.decoding) {
      // a frame is being decoded (a few ms): draw once with it, not now and again then
      this._drawAfterDecode = true;
      return;
    }
    this._raf = requestAnimationFrame(() => {
      this._raf = 0;
      this.draw();
    });
  }

  // Redraw for new telemetry: at once if the last draw is TICK_REDRAW_MS old, else when it
  // is (or earlier, with the next frame, drag or path: each draw shows the newest tick).
  invalidateTick() {
    if (this._raf || this._tickTimer) return;
    const waitMs = this._lastDrawMs + TICK_REDRAW_MS - performance.now();
    if (waitMs <= 0) {
      this.invalidate();
      return;
    }
    this._tickTimer = setTimeout(() => {
      this._tickTimer = 0;
      this.invalidate();
    }, waitMs);
  }

  setImageSize(w, h) {
    this.imageW = w;
    this.imageH = h;
    this.canvas.parentElement.style.aspectRatio = `${w} / ${h}`;
    this.invalidate();
  }

  // A JPEG arrived. Decode off the main path; while one decodes keep only the newest blob,
  // so a slow machine shows fewer frames instead of a growing backlog.
  pushFrame(blob) {
    if (this.frozen) return;
    if (this.decoding) {
      this.nextBlob = blob;
      return;
    }
    this.decoding = true;
    createImageBitmap(blob)
      .then((bmp) => {
        if (!this.frozen) {
          this.bitmap?.close?.();
          this.bitmap = bmp;
          this.framesShown++;
          this._drawAfterDecode = true;
        } else {
          bmp.close?.();
        }
      })
      .catch(() => {})
      .finally(() => {
        this.decoding = false;
        if (this._drawAfterDecode) {
          this._drawAfterDecode = false;
          this.invalidate();
        }
        const next = this.nextBlob;
        this.nextBlob = null;
        if (next) this.pushFrame(next);
      });
  }

  setTick(t) {
    this.tick = t;
    this.invalidateTick();
    if (Number.isFinite(t.est_u_px) && Number.isFinite(t.est_v_px)) {
      this.trail.push([t.est_u_px, t.est_v_px]);
      if (this.trail.length > TRAIL_N) this.trail.splice(0, this.trail.length - TRAIL_N);
    }
  }

  setPath(pointsPx) {
    this.pathPx = pointsPx || [];
    this.invalidate();
  }

  // canvas size in device pixels follows its CSS box; image -> canvas: s * (u, v) + (ox, oy)
  _fit() {
    const c = this.canvas;
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(c.clientWidth * dpr));
    const h = Math.max(1, Math.round(c.clientHeight * dpr));
    if (c.width !== w || c.height !== h) {
      c.width = w;
      c.height = h;
    }
    const s = Math.min(w / this.imageW, h / this.imageH);
    return { s, ox: (w - s * this.imageW) / 2, oy: (h - s * this.imageH) / 2, dpr };
  }

  // a mouse event -> image pixels (clamped to the image)
  toImage(ev) {
    const r = this.canvas.getBoundingClientRect();
    const { s, ox, oy, dpr } = this._fit();
    const u = ((ev.clientX - r.left) * dpr - ox) / s;
    const v = ((ev.clientY - r.top) * dpr - oy) / s;
    return [Math.min(this.imageW, Math.max(0, u)), Math.min(this.imageH, Math.max(0, v))];
  }

  _bindMouse() {
    const c = this.canvas;
    c.addEventListener("mousedown", (ev) => {
      if (ev.button !== 0) return;
      const [u, v] = this.toImage(ev);
      this.drag = { u0: u, v0: v, u, v, sx0: ev.clientX, sy0: ev.clientY, points: [[u, v]] };
      this.invalidate();
      ev.preventDefault();
    });
    window.addEventListener("mousemove", (ev) => {
      const [u, v] = this.toImage(ev);
      this.cursor = [u, v];
      if (!this.drag) return;
      this.drag.u = u;
      this.drag.v = v;
      this.invalidate(); // the box or the path follows the mouse
      if (this.tool === "draw") {
        const last = this.drag.points[this.drag.points.length - 1];
        if (Math.hypot(u - last[0], v - last[1]) >= DRAW_STEP_PX) this.drag.points.push([u, v]);
      }
    });
    window.addEventListener("mouseup", (ev) => {
      const d = this.drag;
      if (!d) return;
      this.drag = null;
      this.invalidate(); // the box or the drawn stroke goes
      const moved = Math.hypot(ev.clientX - d.sx0, ev.clientY - d.sy0) >= DRAG_MIN_PX;
      if (this.tool === "draw") {
        // the path ends where the button was let go: moves closer than DRAW_STEP_PX to the
        // last kept point were not kept, so the release point takes its place (or is added)
        const end = this.toImage(ev);
        const last = d.points[d.points.length - 1];
        if (d.points.length >= 2 && Math.hypot(end[0] - last[0], end[1] - last[1]) < DRAW_STEP_PX) {
          d.points[d.points.length - 1] = end;
        } else if (end[0] !== last[0] || end[1] !== last[1]) {
          d.points.push(end);
        }
        if (moved && d.points.length >= 2) this.cb.onDrawPath(roundPts(d.points));
      } else if (!moved) {
        this.cb.onSelectPoint(round1(d.u0), round1(d.v0));
      } else {
        const u = Math.min(d.u0, d.u);
        const v = Math.min(d.v0, d.v);
        this.cb.onSelectBox(round1(u), round1(v), round1(Math.abs(d.u - d.u0)), round1(Math.abs(d.v - d.v0)));
      }
    });
  }

  draw() {
    this.draws++;
    this._lastDrawMs = performance.now();
    if (this._tickTimer) {
      clearTimeout(this._tickTimer); // this draw shows the newest telemetry already
      this._tickTimer = 0;
    }
    const { s, ox, oy, dpr } = this._fit();
    const g = this.ctx;
    const P = (u, v) => [ox + s * u, oy + s * v];
    g.setTransform(1, 0, 0, 1, 0, 0);
    g.fillStyle = "#000";
    g.fillRect(0, 0, this.canvas.width, this.canvas.height);
    if (this.bitmap) g.drawImage(this.bitmap, ox, oy, s * this.imageW, s * this.imageH);
    g.lineWidth = 1.5 * dpr;

    // path (blue), then the trail of estimates (fading cyan)
    polyline(g, this.pathPx.map(([u, v]) => P(u, v)), "rgba(95,179,217,0.85)", [6 * dpr, 4 * dpr]);
    const n = this.trail.length;
    for (let i = 1; i < n; i++) {
      const a = P(...this.trail[i - 1]);
      const b = P(...this.trail[i]);
      g.strokeStyle = `rgba(120,220,200,${(0.15 + 0.75 * (i / n)).toFixed(3)})`;
      g.beginPath();
      g.moveTo(...a);
      g.lineTo(...b);
      g.stroke();
    }

    const t = this.tick;
    if (t) {
      const lost = t.lost === 1 || t.lost === true;
      if (Number.isFinite(t.ref_u_px)) {
        const [x, y] = P(t.ref_u_px, t.ref_v_px);
        g.strokeStyle = "#e0b14a";
        g.beginPath();
        g.arc(x, y, 6 * dpr, 0, 2 * Math.PI);
        g.stroke();
        cross(g, x, y, 3 * dpr, "#e0b14a");
      }
      if (Array.isArray(t.box_px) && t.box_px.length === 4) {
        const [u, v, w, h] = t.box_px;
        const [x, y] = P(u, v);
        g.strokeStyle = lost ? "#e5534b" : "#5cc48a";
        g.strokeRect(x, y, s * w, s * h);
      }
      if (Number.isFinite(t.meas_u_px) && !lost) {
        // heading arrow from the measurement: image axes (x right, y down) = world axes
        const [x, y] = P(t.meas_u_px, t.meas_v_px);
        const hd = (t.meas_heading_deg * Math.PI) / 180;
        if (Number.isFinite(hd)) arrow(g, x, y, hd, 40 * dpr, "#5cc48a", dpr);
      }
      if (Number.isFinite(t.est_u_px)) {
        const [x, y] = P(t.est_u_px, t.est_v_px);
        cross(g, x, y, 7 * dpr, "#c08cff");
        const he = (t.est_heading_deg * Math.PI) / 180;
        if (Number.isFinite(he)) arrow(g, x, y, he, 22 * dpr, "#c08cff", dpr);
      }
      // the field's commanded direction: a compass at the bottom left (B > 0 only)
      if (t.b_gauss > 0 && Number.isFinite(t.direction_deg)) {
        const cx = 34 * dpr;
        const cy = this.canvas.height - 34 * dpr;
        g.strokeStyle = "rgba(255,255,255,0.35)";
        g.beginPath();
        g.arc(cx, cy, 24 * dpr, 0, 2 * Math.PI);
        g.stroke();
        arrow(g, cx, cy, (t.direction_deg * Math.PI) / 180, 22 * dpr, "#e0b14a", dpr);
      }
      if (Number.isFinite(t.track_score)) {
        g.font = `${12 * dpr}px ui-monospace, monospace`;
        g.fillStyle = lost ? "#e5534b" : "#d5dae1";
        g.fillText(`score ${t.track_score.toFixed(2)}`, 10 * dpr, 52 * dpr);
      }
    }

    const d = this.drag;
    if (d) {
      if (this.tool === "draw") {
        polyline(g, d.points.map(([u, v]) => P(u, v)), "#ff9d3d", []);
      } else {
        const [x0, y0] = P(d.u0, d.v0);
        const [x1, y1] = P(d.u, d.v);
        g.setLineDash([4 * dpr, 3 * dpr]);
        g.strokeStyle = "#ff9d3d";
        g.strokeRect(Math.min(x0, x1), Math.min(y0, y1), Math.abs(x1 - x0), Math.abs(y1 - y0));
        g.setLineDash([]);
      }
    }
  }
}

function round1(x) {
  return Math.round(x * 10) / 10;
}

function roundPts(pts) {
  return pts.map(([u, v]) => [round1(u), round1(v)]);
}

function polyline(g, pts, color, dash) {
  if (pts.length < 2) return;
  g.setLineDash(dash);
  g.strokeStyle = color;
  g.beginPath();
  g.moveTo(...pts[0]);
  for (let i = 1; i < pts.length; i++) g.lineTo(...pts[i]);
  g.stroke();
  g.setLineDash([]);
}

function cross(g, x, y, r, color) {
  g.strokeStyle = color;
  g.beginPath();
  g.moveTo(x - r, y);
  g.lineTo(x + r, y);
  g.moveTo(x, y - r);
  g.lineTo(x, y + r);
  g.stroke();
}

function arrow(g, x, y, rad, len, color, dpr) {
  const x1 = x + len * Math.cos(rad);
  const y1 = y + len * Math.sin(rad);
  const a = 7 * dpr;
  g.strokeStyle = color;
  g.beginPath();
  g.moveTo(x, y);
  g.lineTo(x1, y1);
  g.moveTo(x1, y1);
  g.lineTo(x1 - a * Math.cos(rad - 0.45), y1 - a * Math.sin(rad - 0.45));
  g.moveTo(x1, y1);
  g.lineTo(x1 - a * Math.cos(rad + 0.45), y1 - a * Math.sin(rad + 0.45));
  g.stroke();
}
