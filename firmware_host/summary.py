"""The figures of a run (summary.json), computed as the run goes.

Definitions (README "Figures"):
- approach: from where the swimmer was put down to the path (firmware_host.approach): time_s
  and distance_mm (swum) until it is first within servo.arrival_tolerance_mm of the path,
  and start_distance_mm; 0 s and 0 mm for a swimmer put down on the path.
- rmsd_mm: RMS over the run's ticks from the path's reaching on (after the approach) of the
  distance from the *true* swimmer position to the nearest point of the desired path (paper
  Fig. 11a); the estimate stands in on a real bench.
- heading_rms_deg / heading_max_abs_deg: error of the true heading against the guidance's
  desired heading, over the ticks that follow the path (phase "follow", after the approach);
  turn-in-place phases at sharp corners are reported apart under "turn" (paper Fig. 11b).
- ideal_time_s: path length / the model's speed at the nominal field; time_ratio: the run's
  time over it.
- track_center_rms_mm: the tracker's measurement against where the body truly is in each
  frame (at its capture time, the body's side-to-side wobble included).
- coil_sense: the coils' sensed current amplitude against the command they carry, per axis
  (null when the coil driver senses no current).

How: a RunAccumulator receives every chunk of tick records as the log writes it
(RunLog.add_reader), keeps sums, counts, maxima and the open turn phase, never the rows:
its memory does not grow with the run. Percentiles need order statistics, which no bounded
stream can give exactly; they are read back after the run from the tick log in bounded
chunks (firmware_host.quantiles, exact: numpy's numbers to the last bit). If the log lost
rows (a write failure in a long run) the percentiles are null and `percentiles` says why;
every other figure still comes from the stream.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator

import numpy as np

from firmware_host.approach import Approach
from firmware_host.path_distance import for_path
from firmware_host.quantiles import lerp, order_statistics, ranks_for
from firmware_host.ticklog import (
    IDX,
    N_FIELDS,
    PHASE_NAMES,
    READ_CHUNK_ROWS,
    STAGES,
    STATE_NAMES,
    TICK_COLUMNS,
    TIMING_COLUMNS,
)
from servo import ServoParams

# the path is reached within this of it (the follower's own tolerance at the path's end)
ARRIVAL_TOLERANCE_MM = ServoParams().arrival_tolerance_mm
_RUNNING = STATE_NAMES.index("RUNNING")  # the ticks that drove the coils
_FOLLOW = PHASE_NAMES.index("follow")
_TURN = PHASE_NAMES.index("turn")
_AXES = ("x", "y", "z")
# series whose percentiles the summary reports: name -> (record field, percentiles)
_TIMED = {f"{s}_ms": (f"{s}_us", (50.0, 99.0)) for s in STAGES}
_TIMED |= {
    "start_late_ms": ("start_late_us", (50.0, 99.0, 99.9)),
    "latency_ms": ("latency_us", (50.0, 99.0, 99.9)),
}


def _abs_heading_error_deg(ref_deg: np.ndarray, heading_deg: np.ndarray) -> np.ndarray:
    """|(ref - heading + 180) % 360 - 180|, the wrapped error, in one buffer."""
    e = np.subtract(ref_deg, heading_deg)
    e += 180.0
    np.remainder(e, 360.0, out=e)
    e -= 180.0
    return np.abs(e, out=e)


def path_distances(path, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
    """path.distance_to for every point (firmware_host.path_distance; the same numbers)."""
    return for_path(path)(x_mm, y_mm)


class _Sum:
    """Count, sum of squares (compensated: the run may be 10^7 ticks) and max of finite
    values."""

    __slots__ = ("c", "n", "s", "mx")

    def __init__(self) -> None:
        self.n, self.s, self.c, self.mx = 0, 0.0, 0.0, -math.inf

    def add(self, a: np.ndarray) -> None:
        a = a[np.isfinite(a)]
        if not a.size:
            return
        self.n += a.size
        y = float(np.sum(a * a)) - self.c  # Kahan: the chunks' sums, not their rounding
        t = self.s + y
        self.c = (t - self.s) - y
        self.s = t
        self.mx = max(self.mx, float(a.max()))

    def rms(self) -> float:
        return math.sqrt(self.s / self.n) if self.n else math.nan

    def max(self) -> float:
        return self.mx if self.n else math.nan


class _Series:
    """Count, min and max of one series of finite values (its percentiles come later)."""

    __slots__ = ("hi", "lo", "n")

    def __init__(self) -> None:
        self.n, self.lo, self.hi = 0, math.inf, -math.inf

    def add(self, v: np.ndarray) -> None:
        if v.size:
            self.n += v.size
            self.lo = min(self.lo, float(v.min()))
            self.hi = max(self.hi, float(v.max()))


def _series(rows: np.ndarray, prev: np.ndarray | None) -> dict[str, np.ndarray]:
    """The finite values of every percentile series in a chunk of records; `prev` is the
    record before the chunk (coil sense pairs a tick with the one before it)."""
    out = {}
    for name, (field, _) in _TIMED.items():
        v = rows[:, IDX[field]] / 1e3
        out[name] = v[np.isfinite(v)]

    def ext(name: str) -> np.ndarray:  # the column with the record before the chunk
        v = rows[:, IDX[name]]
        return v if prev is None else np.concatenate([prev[IDX[name] : IDX[name] + 1], v])

    running = ext("state") == _RUNNING
    for ax in _AXES:
        c = ext(f"i_{ax}_amp")[:-1]
        m = ext(f"sense_{ax}_amp")[1:]
        ok = running[:-1] & running[1:] & np.isfinite(c) & np.isfinite(m) & (c >= 0.1)
        out[f"sense_ratio_{ax}"] = m[ok] / c[ok]
        out[f"sense_error_{ax}"] = np.abs(m[ok] - c[ok])
    return out


_TIMED_IDX = {name: IDX[field] for name, (field, _) in _TIMED.items()}
_SENSE_COLS = [IDX[f"sense_{ax}_amp"] for ax in _AXES]
_SENSE_IDX = {ax: (IDX[f"i_{ax}_amp"], IDX[f"sense_{ax}_amp"]) for ax in _AXES}


def _extents(rows: np.ndarray, prev: np.ndarray | None, series: dict[str, _Series]) -> None:
    """series[name].add(v) for every v of _series(rows, prev), without making the values:
    while the run goes only their count, min and max are kept. A timed column with no NaN or
    inf (the usual case) is not filtered; a chunk without a finite sensed current makes no
    pairs (the usual case: no current sense). The log hands over chunks of 32 rows, or of
    one, where numpy's per-call cost is all of it. The same numbers as _series'."""
    # x -> x / 1e3 is monotonic and keeps NaN, inf and finite apart: the min and max of a
    # raw column, divided, are those of its ms values (no array of them is made)
    for name, j in _TIMED_IDX.items():
        col = rows[:, j]
        lo, hi, k = float(col.min()) / 1e3, float(col.max()) / 1e3, len(rows)
        if not (math.isfinite(lo) and math.isfinite(hi)):  # NaN or inf among them
            v = col / 1e3
            v = v[np.isfinite(v)]
            if not v.size:
                continue
            lo, hi, k = float(v.min()), float(v.max()), v.size
        s = series[name]
        s.n += k
        s.lo = min(s.lo, lo)
        s.hi = max(s.hi, hi)
    running = None
    for ax, (ic, sc) in _SENSE_IDX.items():
        m = rows[1:, sc] if prev is None else rows[:, sc]  # the senses of ticks 1.. of _series
        if not np.isfinite(m).any():
            continue  # no pair (no sensed current: the common case)
        if running is None:
            running = rows[:, IDX["state"]] == _RUNNING
            if prev is not None:
                running = np.concatenate([[prev[IDX["state"]] == _RUNNING], running])
        c = rows[:-1, ic] if prev is None else np.concatenate([prev[ic : ic + 1], rows[:-1, ic]])
        ok = running[:-1] & running[1:] & np.isfinite(c) & np.isfinite(m) & (c >= 0.1)
        series[f"sense_ratio_{ax}"].add(m[ok] / c[ok])
        series[f"sense_error_{ax}"].add(np.abs(m[ok] - c[ok]))


def _series_chunks(chunks: Iterator[np.ndarray]) -> Iterator[dict[str, np.ndarray]]:
    prev = None
    for rows in chunks:
        if len(rows):
            yield _series(rows, prev)
            prev = rows[-1].copy()


class RunAccumulator:
    """The summary's state, fed with every chunk of records in order (a RunLog reader).

    Memory: a few hundred floats, whatever the run's length. Not RT-safe: called from the
    log's spill, between ticks (a 32-row chunk: ~0.1 ms)."""

    def __init__(self, path, arrival_tolerance_mm: float = ARRIVAL_TOLERANCE_MM) -> None:
        self.path = path
        self._dist = for_path(path) if path is not None else None  # indexed before the run
        self.n = 0
        self.truth_seen = False
        # the estimate stands in for the truth until (unless) the truth is seen
        self.disp = {"true": _Sum(), "est": _Sum()}
        self.herr = {"true": _Sum(), "est": _Sum()}
        self.approach = {src: Approach(arrival_tolerance_mm) for src in ("true", "est")}
        self.follow_any = False
        self.track = _Sum()
        self.lost = 0.0
        self.turns = 0
        self.turn_ticks = 0
        self._in_turn = False
        self._span = {"true": -math.inf, "est": -math.inf}  # the open turn's max |error|
        self._turn_max: dict[str, float | None] = {"true": None, "est": None}
        self.series = {name: _Series() for name in _series(np.full((1, N_FIELDS), np.nan), None)}
        self.sense_seen = dict.fromkeys(_AXES, False)
        self._prev: np.ndarray | None = None

    def __call__(self, rows: np.ndarray) -> None:
        if not len(rows):
            return
        col = rows.T  # col[IDX[name]]: a column, a view (no copy, no dict of them per chunk)
        self.n += len(rows)
        if not self.truth_seen and np.isfinite(col[IDX["true_x_mm"]]).any():
            self.truth_seen = True
        running = col[IDX["state"]] == _RUNNING
        phase = col[IDX["phase"]]
        follow = running & (phase == _FOLLOW)
        turn = phase == _TURN
        any_turn = self._in_turn or bool(turn.any())
        herr = {}
        for src in ("true", "est") if not self.truth_seen else ("true",):
            x, y = col[IDX[f"{src}_x_mm"]], col[IDX[f"{src}_y_mm"]]
            ok = np.flatnonzero(running & np.isfinite(x))
            on_path = np.zeros(len(rows), dtype=bool)  # the approach is done at these ticks
            if ok.size:
                d = self._dist(x[ok], y[ok])
                k = self.approach[src].feed(col[IDX["t_ns"]][ok], x[ok], y[ok], d)
                if k is not None:  # the path's figures start where the path is reached
                    on_path[ok[k] :] = True
                    self.disp[src].add(d[k:])
            elif self.approach[src].reached:
                on_path[:] = True
            on_path &= follow
            counted = bool(on_path.any())
            if counted or any_turn:  # the error is read at these ticks only
                herr[src] = _abs_heading_error_deg(
                    col[IDX["ref_heading_deg"]], col[IDX[f"{src}_heading_deg"]]
                )
            if counted:
                self.herr[src].add(herr[src][on_path])
            self.follow_any |= counted
        if any_turn:
            self._add_turns(turn, herr)
        fx, fy = col[IDX["frame_true_x_mm"]], col[IDX["frame_true_y_mm"]]
        mx, my = col[IDX["meas_x_mm"]], col[IDX["meas_y_mm"]]
        m = np.isfinite(fx) & np.isfinite(mx)
        if m.any():
            self.track.add(np.hypot(mx[m] - fx[m], my[m] - fy[m]))
        lost = col[IDX["lost"]]
        # np.nansum's figure (the flags are whole numbers: exact in any order) without its copy
        self.lost += float(np.add.reduce(lost, where=~np.isnan(lost)))
        self._sense_flags(rows)
        _extents(rows, self._prev, self.series)
        self._prev = rows[-1].copy()

    def series_only(self, rows: np.ndarray) -> None:
        """Only the percentile series and the sense flags (no path needed)."""
        if not len(rows):
            return
        self.n += len(rows)
        self._sense_flags(rows)
        _extents(rows, self._prev, self.series)
        self._prev = rows[-1].copy()

    def _sense_flags(self, rows: np.ndarray) -> None:
        if not all(self.sense_seen.values()):
            seen = np.isfinite(rows[:, _SENSE_COLS]).any(axis=0)
            for ax, s in zip(_AXES, seen.tolist(), strict=True):
                self.sense_seen[ax] |= s

    def _add_turns(self, turn: np.ndarray, herr: dict[str, np.ndarray]) -> None:
        """Turn phases (runs of phase "turn"), carried across chunks: count, ticks, and the
        largest |heading error| of each (NaN if the phase has one, as np.max gives)."""
        flips = np.flatnonzero(turn != np.concatenate([[self._in_turn], turn[:-1]]))
        pos = 0
        for i in [*flips.tolist(), len(turn)]:
            if self._in_turn and i > pos:
                self.turn_ticks += i - pos
                for src, e in herr.items():
                    self._span[src] = float(np.maximum(self._span[src], np.max(e[pos:i])))
            if i == len(turn):
                break
            if self._in_turn:
                self._close_turn()
            else:
                self._span = dict.fromkeys(self._span, -math.inf)
            self._in_turn = not self._in_turn
            pos = i

    def _close_turn(self) -> None:
        self.turns += 1
        for src, m in self._span.items():
            best = self._turn_max[src]
            if best is None or m > best:  # Python's max() over the phases, NaN included
                self._turn_max[src] = m

    def finish(self) -> None:
        """The end of the run: a turn phase still open counts (called once, by summary)."""
        if self._in_turn:
            self._close_turn()
            self._in_turn = False

    # ---- the percentiles, read back ------------------------------------------------------------
    def percentiles(
        self, chunks: Callable[[], Iterator[np.ndarray]]
    ) -> dict[str, dict[str, float]] | None:
        """Exact percentiles of every series, from the records read back in chunks (None if
        they cannot be read back)."""
        wanted, plan = {}, {}
        for name, s in self.series.items():
            pcts = _TIMED[name][1] if name in _TIMED else (50.0, 99.0)
            plan[name] = {p: ranks_for(s.n, p) for p in pcts} if s.n else {}
            wanted[name] = (
                s.n,
                s.lo,
                s.hi,
                {r for lo, hi, _ in plan[name].values() for r in (lo, hi)},
            )
        try:
            got = order_statistics(lambda: _series_chunks(chunks()), wanted)
        except LookupError:
            return None
        out = {}
        for name, by_p in plan.items():
            res = {}
            for p, (lo, hi, g) in by_p.items():
                a, b = got[name, lo], got[name, hi]
                # np.median is the mean of the two middle values, not the lerp
                res[p] = (a + b) / 2 if name.startswith("sense_ratio") else lerp(a, b, g)
            out[name] = res
        return out


class _Cols:
    """A table seen through .col() only (no .chunks())."""

    def __init__(self, table) -> None:
        self.n, self.columns, self.col = table.n, table.columns, table.col


def _table_chunks(t, tm) -> Iterator[np.ndarray]:
    """Records rebuilt from the tick and timing tables in bounded chunks (any table with
    .n, .columns, .col(): a TickLog's views, a TickTable, the tools' own)."""
    chunks = getattr(t, "chunks", None)
    if chunks is not None and getattr(tm, "chunks", None) is not None:
        yield from chunks()
        return
    for i0 in range(0, t.n, READ_CHUNK_ROWS):
        i1 = min(t.n, i0 + READ_CHUNK_ROWS)
        rows = np.full((i1 - i0, N_FIELDS), np.nan)
        for table, names in ((t, TICK_COLUMNS), (tm, TIMING_COLUMNS)):
            if table is None:
                continue
            for c in names:
                if c in table.columns:
                    rows[:, IDX[c]] = table.col(c)[i0:i1]
        yield rows


def _stats(name: str, pct: dict | None, s: _Series, *, p999: bool = False) -> dict[str, float]:
    keys = ("p50", "p99", "p99.9", "max") if p999 else ("p50", "p99", "max")
    if s.n == 0:
        return dict.fromkeys(keys, math.nan)
    label = {"p50": 50.0, "p99": 99.0, "p99.9": 99.9}
    out = {
        k: round(float(pct[name][label[k]]), 4) if pct is not None else math.nan
        for k in keys
        if k in label
    }
    out["max"] = round(s.hi, 4)
    return out


def _coil_sense(acc: RunAccumulator, pct: dict | None) -> dict | None:
    if not all(acc.sense_seen.values()):
        return None
    out = {}
    for ax in _AXES:
        s = acc.series[f"sense_ratio_{ax}"]
        if s.n == 0:
            out[ax] = {"pairs": 0}
            continue
        ratio = pct[f"sense_ratio_{ax}"][50.0] if pct is not None else math.nan
        err = pct[f"sense_error_{ax}"][99.0] if pct is not None else math.nan
        out[ax] = {
            "pairs": s.n,
            "ratio_p50": round(float(ratio), 4),
            "error_p99_a": round(float(err), 4),
        }
    return out


def coil_sense(t) -> dict | None:
    """Sensed against commanded current amplitude per axis (None: the driver senses none).

    The sense of tick k is what the coils carry when it is read, i.e. the command of tick
    k - 1 (written a period earlier); pairs are taken while both ticks drove the coils and
    that command was at least 0.1 A. ratio_p50: median sensed / commanded; error_p99_a: p99
    of |sensed - commanded|."""
    acc = RunAccumulator(path=None)
    for rows in _table_chunks(t, None):
        acc.series_only(rows)
    return _coil_sense(acc, acc.percentiles(lambda: _table_chunks(t, None)))


def compute(
    result,
    path,
    *,
    seed: int,
    rate_hz: float,
    ideal_time_s: float,
    acc: RunAccumulator | None = None,
    arrival_tolerance_mm: float = ARRIVAL_TOLERANCE_MM,
) -> dict:
    """summary.json's figures of a finished run (a firmware_host.loop.LoopResult).

    acc: the accumulator the run's log fed (RunLog.add_reader); without it, or if it did not
    see every tick, the tables are read once in chunks to feed a new one."""
    t, tm = result.ticks, result.timing
    source = lambda: _table_chunks(t, tm)  # noqa: E731
    if acc is None or acc.n != t.n:
        acc = RunAccumulator(path, arrival_tolerance_mm)
        try:
            for rows in source():
                acc(rows)
        except LookupError:  # rows lost: the figures of the rows still there (col: NaN)
            acc = RunAccumulator(path, arrival_tolerance_mm)
            for rows in _table_chunks(_Cols(t), _Cols(tm)):
                acc(rows)
    acc.finish()
    pct = acc.percentiles(source)
    dt_s = 1.0 / rate_hz
    src = "true" if acc.truth_seen else "est"
    disp, herr = acc.disp[src], acc.herr[src]
    n_ticks = t.n
    sim_time_s = n_ticks * dt_s
    ideal_s = ideal_time_s  # the path at the model's nominal speed
    turn_max = acc._turn_max[src]
    ser = acc.series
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
        "approach": acc.approach[src].figures(),
        "rmsd_mm": round(disp.rms(), 4),
        "displacement_max_mm": round(disp.max(), 4),
        "heading_rms_deg": round(herr.rms(), 4),
        # np.nanmax over the follow ticks: NaN when none is finite
        "heading_max_abs_deg": round(herr.max(), 4) if acc.follow_any else math.nan,
        "turn": {
            "phases": acc.turns,
            "duration_s": round(acc.turn_ticks * dt_s, 3),
            "heading_max_abs_deg": round(float(turn_max), 3) if acc.turns else 0.0,
        },
        "track_center_rms_mm": round(acc.track.rms(), 4),
        "track_lost_frames": int(acc.lost),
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
        "truth": "simulator" if acc.truth_seen else "estimate",
        "stage_ms": {s: _stats(f"{s}_ms", pct, ser[f"{s}_ms"]) for s in STAGES},
        "start_late_ms": _stats("start_late_ms", pct, ser["start_late_ms"], p999=True),
        "latency_ms": _stats("latency_ms", pct, ser["latency_ms"], p999=True),
        "coil_sense": _coil_sense(acc, pct),
        "percentiles": "exact"
        if pct is not None
        else "null: the tick log lost rows (a write failure), so they cannot be read back",
    }
    return summary


def one_line(s: dict) -> str:
    st = s["stage_ms"]["tick"]
    a = s.get("approach") or {}
    # said only when there was one (a start off the path): the rmsd is after it
    approach = f"approach {a['time_s']} s over {a['distance_mm']} mm, " if a.get("time_s") else ""
    return (
        f"path {s['path']}: completed={s['completed']} in {s['sim_time_s']} s, {approach}"
        f"rmsd {s['rmsd_mm']} mm, heading rms {s['heading_rms_deg']} deg "
        f"(max {s['heading_max_abs_deg']}), tracker rms {s['track_center_rms_mm']} mm, "
        f"lost {s['track_lost_frames']}, tick p50/p99 {st['p50']}/{st['p99']} ms, "
        f"misses {s['deadline_misses']}, state {s['final_state']}"
    )
