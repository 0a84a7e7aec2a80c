"""summary.coil_sense on a made-up tick table: exact figures, the one-tick pairing, and null
when the coil driver senses nothing."""

from __future__ import annotations

import math

import numpy as np

from firmware_host.runlog import STATE_NAMES, TickTable
from firmware_host.summary import coil_sense
from firmware_host.ticklog import TICK_COLUMNS

RUNNING = STATE_NAMES.index("RUNNING")
SAFE = STATE_NAMES.index("SAFE")


def table(cmd_a, sense_a, states) -> TickTable:
    t = TickTable(TICK_COLUMNS, len(cmd_a))
    for c, m, st in zip(cmd_a, sense_a, states, strict=True):
        row = t.new_row()
        row[t.index["state"]] = st
        for ax in ("x", "y", "z"):
            row[t.index[f"i_{ax}_amp"]] = c
            row[t.index[f"sense_{ax}_amp"]] = m
    return t


def test_each_sense_is_compared_with_the_command_of_the_tick_before():
    # commands 1, 2, 2, 2 A; the coils carry each one a tick later, at 98 % of it
    t = table([1.0, 2.0, 2.0, 2.0, 0.0], [0.0, 0.98, 1.96, 1.96, 1.96], [RUNNING] * 4 + [SAFE])
    s = coil_sense(t)
    # pairs (1 -> 0.98), (2 -> 1.96), (2 -> 1.96); the SAFE tick's pair is left out
    assert s["x"] == {"pairs": 3, "ratio_p50": 0.98, "error_p99_a": 0.04}
    assert s["x"] == s["y"] == s["z"]


def test_commands_under_a_tenth_of_an_amp_are_not_compared():
    t = table([0.05, 0.05, 0.05], [0.0, 0.03, 0.03], [RUNNING] * 3)
    assert coil_sense(t)["x"] == {"pairs": 0}


def test_no_sense_gives_null():
    t = table([1.0, 1.0], [np.nan, np.nan], [RUNNING] * 2)
    assert coil_sense(t) is None


# ---- the summary computed as the run goes equals the one computed from the full table ----


def _recorded_table(n: int, seed: int = 5) -> np.ndarray:
    """A seeded run's records: a swimmer near the square path, turn phases (some across a
    spill boundary), frames every other tick, a lost frame now and then, sensed currents,
    the last ticks SAFE; timings as the wall clock gives them (integer ns / 1e3)."""
    from firmware_host.ticklog import IDX, N_FIELDS, PHASE_NAMES

    rng = np.random.default_rng(seed)
    r = np.full((n, N_FIELDS), np.nan)
    r[:, IDX["tick"]] = np.arange(n)
    r[:, IDX["t_ns"]] = np.arange(n) * 5_000_000  # 200 Hz
    r[:, IDX["state"]] = RUNNING
    r[-40:, IDX["state"]] = SAFE
    phase = np.full(n, PHASE_NAMES.index("follow"), dtype=float)
    for a in rng.integers(0, n - 60, 12):
        phase[a : a + rng.integers(5, 60)] = PHASE_NAMES.index("turn")
    r[:, IDX["phase"]] = phase
    s = np.linspace(0, 4 * 30.0, n)
    r[:, IDX["true_x_mm"]] = np.clip(s, 0, 30) + rng.normal(0, 0.3, n)
    r[:, IDX["true_y_mm"]] = rng.normal(0, 0.3, n)
    r[:, IDX["est_x_mm"]] = r[:, IDX["true_x_mm"]] + rng.normal(0, 0.1, n)
    r[:, IDX["est_y_mm"]] = r[:, IDX["true_y_mm"]] + rng.normal(0, 0.1, n)
    r[:, IDX["true_heading_deg"]] = rng.normal(0, 3, n)
    r[:, IDX["est_heading_deg"]] = rng.normal(0, 3, n)
    r[:, IDX["ref_heading_deg"]] = rng.normal(0, 4, n)
    r[rng.random(n) < 0.02, IDX["true_heading_deg"]] = np.nan
    frames = np.arange(n) % 2 == 0
    r[frames, IDX["meas_x_mm"]] = r[frames, IDX["true_x_mm"]] + rng.normal(0, 0.2, frames.sum())
    r[frames, IDX["meas_y_mm"]] = r[frames, IDX["true_y_mm"]] + rng.normal(0, 0.2, frames.sum())
    r[frames, IDX["frame_true_x_mm"]] = r[frames, IDX["true_x_mm"]]
    r[frames, IDX["frame_true_y_mm"]] = r[frames, IDX["true_y_mm"]]
    r[:, IDX["lost"]] = (rng.random(n) < 0.01).astype(float)
    for ax in ("x", "y", "z"):
        cmd = np.abs(rng.normal(1.0, 0.6, n))
        r[:, IDX[f"i_{ax}_amp"]] = cmd
        r[:, IDX[f"sense_{ax}_amp"]] = np.concatenate([[0.0], cmd[:-1]]) * rng.normal(0.98, 0.01, n)
    for c in ("start_late_us", "camera_us", "track_us", "estimate_us", "control_us",
              "actuate_us", "tick_us", "latency_us"):  # fmt: skip
        r[:, IDX[c]] = rng.integers(1_000, 4_000_000, n) / 1e3
    r[rng.random(n) < 0.05, IDX["latency_us"]] = np.nan
    return r


def _reference(cols: dict, path, rate_hz: float) -> dict:
    """The summary's figures as computed from whole columns (summary.py before issue 11)."""
    from firmware_host.ticklog import STAGES

    def stats(a, p999=False):
        a = a[np.isfinite(a)]
        keys = ("p50", "p99", "p99.9", "max") if p999 else ("p50", "p99", "max")
        q = {"p50": 50.0, "p99": 99.0, "p99.9": 99.9}
        out = {k: round(float(np.percentile(a, q[k])), 4) for k in keys if k in q}
        out["max"] = round(float(a.max()), 4)
        return out

    def rms(a):
        a = a[np.isfinite(a)]
        return float(np.sqrt(np.mean(a**2)))

    running = cols["state"] == RUNNING

    def sense(ax):
        c, m = cols[f"i_{ax}_amp"][:-1], cols[f"sense_{ax}_amp"][1:]
        ok = running[:-1] & running[1:] & np.isfinite(c) & np.isfinite(m) & (c >= 0.1)
        return {
            "pairs": int(ok.sum()),
            "ratio_p50": round(float(np.median(m[ok] / c[ok])), 4),
            "error_p99_a": round(float(np.percentile(np.abs(m[ok] - c[ok]), 99.0)), 4),
        }

    x, y, hd = cols["true_x_mm"], cols["true_y_mm"], cols["true_heading_deg"]
    ok = running & np.isfinite(x)
    d = np.full(len(x), np.nan)
    d[ok] = [path.distance_to(a, b) for a, b in zip(x[ok], y[ok], strict=True)]
    # the approach: up to the first running tick within 1 mm (the arrival tolerance) of the
    # path; the path's figures from that tick on
    first, reach = np.flatnonzero(ok)[0], np.flatnonzero(ok & (d <= 1.0))[0]
    on = np.arange(len(x)) >= reach
    disp = d[ok & on]
    swum = np.flatnonzero(ok)[np.flatnonzero(ok) <= reach]
    herr = (cols["ref_heading_deg"] - hd + 180.0) % 360.0 - 180.0
    follow = running & (cols["phase"] == 0) & on
    turn = cols["phase"] == 1
    spans, start = [], None
    for i, p in enumerate(turn):
        if p and start is None:
            start = i
        elif not p and start is not None:
            spans.append((start, i))
            start = None
    if start is not None:
        spans.append((start, len(turn)))
    m = np.isfinite(cols["frame_true_x_mm"]) & np.isfinite(cols["meas_x_mm"])
    track = np.hypot(
        cols["meas_x_mm"][m] - cols["frame_true_x_mm"][m],
        cols["meas_y_mm"][m] - cols["frame_true_y_mm"][m],
    )
    return {
        "approach": {
            "reached": True,
            "time_s": round((cols["t_ns"][reach] - cols["t_ns"][first]) / 1e9, 3),
            "distance_mm": round(float(np.hypot(np.diff(x[swum]), np.diff(y[swum])).sum()), 3),
            "start_distance_mm": round(float(d[first]), 3),
            "tolerance_mm": 1.0,
        },
        "rmsd_mm": round(rms(disp), 4),
        "displacement_max_mm": round(float(disp.max()), 4),
        "heading_rms_deg": round(rms(herr[follow]), 4),
        "heading_max_abs_deg": round(float(np.nanmax(np.abs(herr[follow]))), 4),
        "turn": {
            "phases": len(spans),
            "duration_s": round(sum(b - a for a, b in spans) / rate_hz, 3),
            "heading_max_abs_deg": round(float(max(np.abs(herr[a:b]).max() for a, b in spans)), 3),
        },
        "track_center_rms_mm": round(rms(track), 4),
        "track_lost_frames": int(np.nansum(cols["lost"])),
        "stage_ms": {s: stats(cols[f"{s}_us"] / 1e3) for s in STAGES},
        "start_late_ms": stats(cols["start_late_us"] / 1e3, p999=True),
        "latency_ms": stats(cols["latency_us"] / 1e3, p999=True),
        "coil_sense": {ax: sense(ax) for ax in ("x", "y", "z")},
    }


def test_summary_streamed_through_the_log_equals_the_summary_of_the_full_table(tmp_path):
    from types import SimpleNamespace

    from firmware_host import summary
    from firmware_host.runlog import RunLog
    from firmware_host.ticklog import IDX, TickLog
    from servo import make_path

    path = make_path("square")
    rows = _recorded_table(5000)
    log = RunLog(tmp_path, lambda: 0)
    acc = summary.RunAccumulator(path)
    log.add_reader(acc)
    tl = TickLog(log, ring_rows=256)  # the ring wraps: percentiles come back from records.npy
    for row in rows:
        tl.new_record()[:] = row
        if tl.pending() >= 32:
            tl.spill(32)
    tl.close()
    log.close()
    result = SimpleNamespace(
        ticks=tl.ticks, timing=tl.timing, completed=False, state=SimpleNamespace(value="SAFE"),
        reason="test", deadline_misses=0, periods=5000, overruns=0, longest_miss_streak=0,
        budgets_ms={}, over_budget={}, realtime={}, signal=None,
    )  # fmt: skip
    s = summary.compute(result, path, seed=1, rate_hz=200.0, ideal_time_s=10.0, acc=acc)
    assert acc.n == 5000 and s["percentiles"] == "exact"
    ref = _reference({name: rows[:, i] for name, i in IDX.items()}, path, 200.0)
    assert ref["coil_sense"]["x"]["pairs"] > 4000 and ref["turn"]["phases"] >= 8
    # reached in the middle of a chunk, hundreds of ticks in: the approach spans chunks
    assert 2.0 < ref["approach"]["time_s"] < 4.0 and ref["approach"]["start_distance_mm"] > 14
    assert {k: s[k] for k in ref} == ref
    # and the same numbers from the table alone (no accumulator: read back in chunks)
    s2 = summary.compute(result, path, seed=1, rate_hz=200.0, ideal_time_s=10.0)
    assert s2 == s


def test_percentiles_are_null_not_wrong_when_the_log_lost_rows(tmp_path):
    from types import SimpleNamespace

    from firmware_host import summary
    from firmware_host.runlog import RunLog
    from firmware_host.ticklog import IDX, TickLog
    from servo import make_path
    from tests.firmware_host.test_runlog import Disk

    path = make_path("square")
    rows = _recorded_table(3000, seed=8)
    log = RunLog(tmp_path, lambda: 0, opener=Disk(200_000).open)
    acc = summary.RunAccumulator(path)
    log.add_reader(acc)
    tl = TickLog(log, ring_rows=256)
    for row in rows:
        tl.new_record()[:] = row
        if tl.pending() >= 32:
            try:
                tl.spill(32)
            except Exception as e:
                assert "disk full" in str(e)
    tl.close()
    log.close()
    result = SimpleNamespace(
        ticks=tl.ticks, timing=tl.timing, completed=False, state=SimpleNamespace(value="SAFE"),
        reason="test", deadline_misses=0, periods=3000, overruns=0, longest_miss_streak=0,
        budgets_ms={}, over_budget={}, realtime={}, signal=None,
    )  # fmt: skip
    s = summary.compute(result, path, seed=1, rate_hz=200.0, ideal_time_s=10.0, acc=acc)
    assert s["percentiles"].startswith("null")
    assert math.isnan(s["stage_ms"]["tick"]["p50"]) and math.isnan(s["latency_ms"]["p99"])
    full = _reference({n: rows[:, i] for n, i in IDX.items()}, path, 200.0)
    # everything the stream keeps is still exact: rmsd, heading, turns, maxima
    for k in ("approach", "rmsd_mm", "heading_rms_deg", "turn", "track_center_rms_mm",
              "track_lost_frames"):  # fmt: skip
        assert s[k] == full[k]
    assert s["stage_ms"]["tick"]["max"] == full["stage_ms"]["tick"]["max"]


def test_the_running_extents_are_count_min_and_max_of_the_series_values():
    """While the run goes the accumulator keeps only each series' count, min and max
    (summary._extents, column by column); they must be those of the values _series gives the
    percentiles, chunk boundaries, NaN, infinities and sense pairs across chunks included."""
    from firmware_host import summary
    from firmware_host.ticklog import IDX

    rng = np.random.default_rng(3)
    rows = _recorded_table(3000, seed=9)
    for c in ("camera_us", "track_us", "latency_us", "sense_y_amp", "i_z_amp"):
        bad = rng.random(len(rows)) < 0.03
        rows[bad, IDX[c]] = rng.choice([np.nan, np.inf, -np.inf], int(bad.sum()))
    rows[:, IDX["actuate_us"]] = np.nan  # a stage never timed
    fast = {name: summary._Series() for name in summary._series(rows[:1], None)}
    slow = {name: summary._Series() for name in fast}
    prev = None
    for piece in np.split(rows, [1, 2, 33, 700, 701, 2999]):
        summary._extents(piece, prev, fast)
        for name, v in summary._series(piece, prev).items():
            slow[name].add(v)
        prev = piece[-1].copy()
    got = {k: (s.n, s.lo, s.hi) for k, s in fast.items()}
    assert got == {k: (s.n, s.lo, s.hi) for k, s in slow.items()}
    assert got["actuate_ms"][0] == 0 and 0 < got["camera_ms"][0] < len(rows)
    assert 0 < got["sense_ratio_y"][0] < got["sense_ratio_x"][0]
