"""The figures of a run (summary.json), computed from the tick and timing tables.

Definitions (README "Figures"):
- rmsd_mm: RMS over the run's ticks of the distance from the *true* swimmer position to the
  nearest point of the desired path (paper Fig. 11a); the estimate stands in on a real bench.
- heading_rms_deg / heading_max_abs_deg: error of the true heading against the guidance's
  desired heading, over the ticks that follow the path (phase "follow"); turn-in-place phases
  at sharp corners are reported apart under "turn" (paper Fig. 11b).
- ideal_time_s: path length / the model's speed at the nominal field; time_ratio: the run's
  time over it.
- track_center_rms_mm: the tracker's measurement against where the body truly is in each
  frame (at its capture time, the body's side-to-side wobble included).
- coil_sense: the coils' sensed current amplitude against the command they carry, per axis
  (null when the coil driver senses no current).
"""

from __future__ import annotations

import math

import numpy as np

from firmware_host.loop import LoopResult
from firmware_host.runlog import PHASE_NAMES, STATE_NAMES
from firmware_host.ticklog import STAGES

_RUNNING = STATE_NAMES.index("RUNNING")  # the ticks that drove the coils
_FOLLOW = PHASE_NAMES.index("follow")
_TURN = PHASE_NAMES.index("turn")


def _stats(a: np.ndarray, *, p999: bool = False) -> dict[str, float]:
    a = a[np.isfinite(a)]
    keys = ("p50", "p99", "p99.9", "max") if p999 else ("p50", "p99", "max")
    if a.size == 0:
        return dict.fromkeys(keys, math.nan)
    q = {"p50": 50.0, "p99": 99.0, "p99.9": 99.9}
    out = {k: round(float(np.percentile(a, q[k])), 4) for k in keys if k in q}
    out["max"] = round(float(a.max()), 4)
    return out


def _rms(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(a**2))) if a.size else math.nan


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (a + 180.0) % 360.0 - 180.0


def _turn_phases(phase: np.ndarray, dt_s: float) -> list[tuple[int, int]]:
    spans, start = [], None
    for i, p in enumerate(phase):
        if p == _TURN and start is None:
            start = i
        elif p != _TURN and start is not None:
            spans.append((start, i))
            start = None
    if start is not None:
        spans.append((start, len(phase)))
    return spans


def coil_sense(t) -> dict | None:
    """Sensed against commanded current amplitude per axis (None: the driver senses none).

    The sense of tick k is what the coils carry when it is read, i.e. the command of tick
    k - 1 (written a period earlier); pairs are taken while both ticks drove the coils and
    that command was at least 0.1 A. ratio_p50: median sensed / commanded; error_p99_a: p99
    of |sensed - commanded|."""
    out = {}
    running = t.col("state") == _RUNNING
    for ax in ("x", "y", "z"):
        sense = t.col(f"sense_{ax}_amp")
        if not np.isfinite(sense).any():
            return None
        cmd = t.col(f"i_{ax}_amp")
        c, m = cmd[:-1], sense[1:]
        ok = running[:-1] & running[1:] & np.isfinite(c) & np.isfinite(m) & (c >= 0.1)
        if not ok.any():
            out[ax] = {"pairs": 0}
            continue
        out[ax] = {
            "pairs": int(ok.sum()),
            "ratio_p50": round(float(np.median(m[ok] / c[ok])), 4),
            "error_p99_a": round(float(np.percentile(np.abs(m[ok] - c[ok]), 99.0)), 4),
        }
    return out


def compute(result: LoopResult, path, *, seed: int, rate_hz: float, ideal_time_s: float) -> dict:
    t, tm = result.ticks, result.timing
    dt_s = 1.0 / rate_hz
    have_truth = np.isfinite(t.col("true_x_mm")).any()
    x = t.col("true_x_mm") if have_truth else t.col("est_x_mm")
    y = t.col("true_y_mm") if have_truth else t.col("est_y_mm")
    hd = t.col("true_heading_deg") if have_truth else t.col("est_heading_deg")
    running = t.col("state") == _RUNNING
    ok = running & np.isfinite(x)
    disp = np.array([path.distance_to(xi, yi) for xi, yi in zip(x[ok], y[ok], strict=True)])
    herr = _wrap_deg(t.col("ref_heading_deg") - hd)
    phase = t.col("phase")
    follow = running & (phase == _FOLLOW)

    # Tracker against where the body truly is in each frame (capture time, wobble included).
    fx, fy = t.col("frame_true_x_mm"), t.col("frame_true_y_mm")
    m = np.isfinite(fx) & np.isfinite(t.col("meas_x_mm"))
    track_err = np.hypot(t.col("meas_x_mm")[m] - fx[m], t.col("meas_y_mm")[m] - fy[m])

    turns = _turn_phases(phase, dt_s)
    turn_err = [np.abs(herr[a:b]) for a, b in turns]
    n_ticks = t.n
    sim_time_s = n_ticks * dt_s
    ideal_s = ideal_time_s  # the path at the model's nominal speed
    summary = {
        "path": path.name,
        "seed": seed,
        "sim_time_s": round(sim_time_s, 3),
        "ticks": n_ticks,
        "completed": bool(result.completed),
        "ideal_time_s": round(ideal_s, 3),
        "time_ratio": round(sim_time_s / ideal_s, 4) if result.completed else None,
        "final_state": result.state.value,
        "safe_reason": result.reason,
        "rmsd_mm": round(_rms(disp), 4),
        "displacement_max_mm": round(float(disp.max()), 4) if disp.size else math.nan,
        "heading_rms_deg": round(_rms(herr[follow]), 4),
        "heading_max_abs_deg": round(float(np.nanmax(np.abs(herr[follow]))), 4)
        if follow.any()
        else math.nan,
        "turn": {
            "phases": len(turns),
            "duration_s": round(sum(b - a for a, b in turns) * dt_s, 3),
            "heading_max_abs_deg": round(float(max(e.max() for e in turn_err)), 3)
            if turn_err
            else 0.0,
        },
        "track_center_rms_mm": round(_rms(track_err), 4),
        "track_lost_frames": int(np.nansum(t.col("lost"))),
        "deadline_misses": int(result.deadline_misses),
        "periods": int(result.periods),
        "miss_rate_pct": round(100.0 * result.deadline_misses / result.periods, 4)
        if result.periods
        else 0.0,
        "overruns": int(result.overruns),
        "longest_miss_streak": int(result.longest_miss_streak),
        "budgets_ms": result.budgets_ms,
        "over_budget": result.over_budget,
        "realtime": result.realtime,
        "signal": result.signal,
        "truth": "simulator" if have_truth else "estimate",
        "stage_ms": {s: _stats(tm.col(f"{s}_us") / 1e3) for s in STAGES},
        "start_late_ms": _stats(tm.col("start_late_us") / 1e3, p999=True),
        "latency_ms": _stats(tm.col("latency_us") / 1e3, p999=True),
        "coil_sense": coil_sense(t),
    }
    return summary


def one_line(s: dict) -> str:
    st = s["stage_ms"]["tick"]
    return (
        f"path {s['path']}: completed={s['completed']} in {s['sim_time_s']} s, "
        f"rmsd {s['rmsd_mm']} mm, heading rms {s['heading_rms_deg']} deg "
        f"(max {s['heading_max_abs_deg']}), tracker rms {s['track_center_rms_mm']} mm, "
        f"lost {s['track_lost_frames']}, tick p50/p99 {st['p50']}/{st['p99']} ms, "
        f"misses {s['deadline_misses']}, state {s['final_state']}"
    )
