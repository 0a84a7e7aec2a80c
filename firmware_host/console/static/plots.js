// Live plots of the last minute (uPlot, vendored): cross-track error, heading error, B, and
// the coil currents commanded per axis. Samples are kept at <= 20 Hz (1200 points a minute a
// series) and the charts are redrawn at ~5 Hz: cheap enough beside the live view.

/* global uPlot */

const WINDOW_S = 60;
const SAMPLE_DT_S = 0.05;

const CHARTS = [
  { title: "cross-track error (mm)", series: [["cross_track_mm", "mm", "#5fb3d9"]] },
  { title: "heading error (deg)", series: [["heading_err_deg", "deg", "#c08cff"]] },
  { title: "B (G)", series: [["b_gauss", "G", "#e0b14a"]] },
  {
    title: "coil current commanded (A)",
    series: [
      ["i_x_amp", "x A", "#e5534b"],
      ["i_y_amp", "y A", "#5cc48a"],
      ["i_z_amp", "z A", "#5fb3d9"],
    ],
  },
];

export class Plots {
  constructor(root) {
    this.root = root;
    this.t = [];
    this.cols = {};
    for (const c of CHARTS) for (const [k] of c.series) this.cols[k] = [];
    this.lastT = -Infinity;
    this.charts = [];
    this.dirty = false;
    if (typeof uPlot === "undefined") {
      root.textContent = "plots unavailable (uPlot did not load)";
      return;
    }
    for (const c of CHARTS) {
      const el = document.createElement("div");
      el.className = "plot";
      root.appendChild(el);
      const opts = {
        title: c.title,
        width: 300,
        height: 120,
        legend: { show: false },
        cursor: { show: false },
        scales: { x: { time: false } },
        axes: [
          { stroke: "#7d8793", grid: { stroke: "#232932" }, ticks: { stroke: "#2a3039" } },
          { stroke: "#7d8793", grid: { stroke: "#232932" }, ticks: { stroke: "#2a3039" }, size: 44 },
        ],
        series: [
          {},
          ...c.series.map(([, label, color]) => ({ label, stroke: color, width: 1.25, points: { show: false } })),
        ],
      };
      const chart = new uPlot(opts, [[], ...c.series.map(() => [])], el);
      this.charts.push({ chart, keys: c.series.map(([k]) => k), el });
    }
    const resize = () => {
      for (const { chart, el } of this.charts) {
        chart.setSize({ width: Math.max(150, el.clientWidth - 2), height: 120 });
      }
    };
    new ResizeObserver(resize).observe(root);
    setInterval(() => this._redraw(), 200);
  }

  push(tick) {
    const tS = tick.t_ns / 1e9;
    if (!Number.isFinite(tS)) return;
    if (tS < this.lastT) this._clear(); // a new run: loop time starts over
    if (tS - this.lastT < SAMPLE_DT_S) return;
    this.lastT = tS;
    this.t.push(tS);
    for (const k in this.cols) {
      const v = tick[k];
      this.cols[k].push(Number.isFinite(v) ? v : null);
    }
    let drop = 0;
    while (drop < this.t.length && this.t[drop] < tS - WINDOW_S) drop++;
    if (drop > 0) {
      this.t.splice(0, drop);
      for (const k in this.cols) this.cols[k].splice(0, drop);
    }
    this.dirty = true;
  }

  _clear() {
    this.t = [];
    for (const k in this.cols) this.cols[k] = [];
    this.lastT = -Infinity;
  }

  _redraw() {
    if (!this.dirty) return;
    this.dirty = false;
    for (const { chart, keys } of this.charts) {
      chart.setData([this.t, ...keys.map((k) => this.cols[k])]);
    }
  }
}
