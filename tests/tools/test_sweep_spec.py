"""tools.sweep without Dask: the spec, the sampling, the seeds, the keys, the table, the
journal and the report's ordering. Pure and fast (no run is made)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_host import cli as fh_cli
from tools.sweep import journal, plan, report, sampling, spec, table
from tools.sweep.spec import SpecError

CONFIG = "configs/sim.toml"

BASE = """
[sweep]
name = "t"
paths = ["O"]
duration_s = 0.5
sampling = "lhs"
runs = 12
seed = 42

[set]
"sim.camera.noise_sigma" = 5.0

[vary]
"sim.swimmer.speed_gain" = { uniform = [0.5, 1.0] }
"sim.camera.latency_frames" = [0, 1, 2]
[vary.sim.disturbance]
drift_mm_s = { loguniform = [0.05, 1.0] }

[success]
exit_ok = true
max = { rmsd_mm = 3.0 }
"""


def test_spec_reads_axes_fixed_overrides_and_success():
    s = spec.parse(BASE)
    assert [a.key for a in s.axes] == [
        "sim.swimmer.speed_gain",
        "sim.camera.latency_frames",
        "sim.disturbance.drift_mm_s",  # a nested table is one dotted key
    ]
    assert s.axis("sim.camera.latency_frames").integer
    assert s.fixed == (("sim.camera.noise_sigma", 5.0),)
    assert s.report_axes == ("sim.swimmer.speed_gain", "sim.camera.latency_frames")
    assert s.success.judge(0, {"rmsd_mm": 2.9}) == ""
    assert s.success.judge(0, {"rmsd_mm": 3.1}) == "rmsd_mm over 3"
    assert s.success.judge(1, {"rmsd_mm": 0.1}) == "exit 1"
    assert s.success.judge(0, {"rmsd_mm": float("nan")}) == "rmsd_mm over 3"


@pytest.mark.parametrize(
    "change, words",
    [
        (
            ('"sim.camera.latency_frames" = [0, 1, 2]', '"sim.camera.latncy" = [0, 1]'),
            "unknown key",
        ),
        (("runs = 12", "runs = 12\nrepeats = 2"), "repeats is for a grid"),
        (("uniform = [0.5, 1.0]", "uniform = [1.0, 0.5]"), "must be below"),
        (("[set]", '[set]\n"run.backend" = "bench"'), "only the simulated bench"),
        (("[set]", '[set]\n"run.realtime" = true'), "virtual clock"),
        (("[vary]", '[vary]\n"run.backend" = ["sim", "bench"]'), "only the simulated bench"),
        (("[vary]", '[vary]\n"sim.seed" = [1, 2]'), "set by the sweep"),
        (('sampling = "lhs"\nruns = 12', 'sampling = "grid"'), "a grid needs lists"),
        (("[success]", "[success]\nmin = 3"), "unknown key"),
    ],
)
def test_spec_refuses_with_the_reason(change, words):
    with pytest.raises(SpecError, match=words):
        spec.parse(BASE.replace(*change))


def test_plan_refuses_a_value_out_of_range_like_set():
    s = spec.parse(BASE.replace("uniform = [0.5, 1.0]", "uniform = [5.0, 11.0]"))
    with pytest.raises(SpecError, match=r"run \d+: .*sim.swimmer.speed_gain = .* not allowed"):
        plan.make_plan(s, CONFIG)


def test_plan_refuses_a_config_that_names_the_real_bench():
    with pytest.raises(SpecError, match="only the simulated bench"):
        plan.make_plan(spec.parse(BASE), "configs/bench.example.toml")


@given(st.integers(1, 40), st.integers(1, 5), st.integers(0, 2**32))
def test_lhs_puts_one_point_in_every_stratum_of_every_axis(n, d, seed):
    u = sampling.lhs_unit(n, d, np.random.default_rng(seed))
    assert u.shape == (n, d)
    for j in range(d):
        assert sorted(np.floor(u[:, j] * n).astype(int).tolist()) == list(range(n))


def test_lhs_stratifies_a_value_list_and_keeps_samples_in_range():
    s = spec.parse(BASE)
    pts = sampling.points(s)
    counts = np.bincount([p["sim.camera.latency_frames"] for p in pts], minlength=3)
    assert counts.tolist() == [4, 4, 4]  # 12 runs over 3 values
    g = [p["sim.swimmer.speed_gain"] for p in pts]
    assert all(0.5 <= v <= 1.0 for v in g)
    assert sorted(int((v - 0.5) / 0.5 * 12) for v in g) == list(range(12))
    d = [p["sim.disturbance.drift_mm_s"] for p in pts]
    assert all(0.05 <= v <= 1.0 for v in d)
    assert all(isinstance(p["sim.camera.latency_frames"], int) for p in pts)


def test_normal_is_cut_to_its_clip_and_integer_keys_are_rounded():
    axis = spec.parse_axis("sim.camera.noise_sigma", {"normal": [4.0, 3.0], "clip": [1.0, 6.0]})
    vals = [sampling.value_at(axis, u) for u in np.linspace(0, 0.999, 50)]
    assert min(vals) >= 1.0 and max(vals) <= 6.0 and vals == sorted(vals)
    ax_int = spec.parse_axis("sim.camera.latency_frames", {"uniform": [0.0, 3.0]})
    assert {sampling.value_at(ax_int, u) for u in np.linspace(0, 0.999, 50)} == {0, 1, 2, 3}


def test_grid_is_the_product_times_repeats_with_range_steps():
    s = spec.parse(
        """
[sweep]
sampling = "grid"
repeats = 2
[vary]
"sim.swimmer.speed_gain" = { range = [0.5, 1.0], step = 0.25 }
"sim.camera.fps" = [50.0, 100.0]
"""
    )
    pts = sampling.points(s)
    assert len(pts) == 3 * 2 * 2
    assert sorted({p["sim.swimmer.speed_gain"] for p in pts}) == [0.5, 0.75, 1.0]
    assert pts[0] == pts[1]  # a point's repeats are in a row, each with its own seed


def test_seeds_are_seedsequence_spawn_and_the_plan_is_reproducible():
    s = spec.parse(BASE)
    seeds = sampling.run_seeds(42, 12)
    ref = [int(c.generate_state(1)[0]) for c in np.random.SeedSequence(42).spawn(12)]
    assert seeds == ref and len(set(seeds)) == 12
    a, b = plan.make_plan(s, CONFIG), plan.make_plan(s, CONFIG)
    assert a == b
    assert [j.seed for j in a] == seeds
    assert len({j.key for j in a}) == 12


def test_run_key_changes_with_any_input_but_not_the_order_of_overrides():
    k = plan.run_key(b"cfg", "O", 1.0, 5, ["a.b=1", "c.d=2"])
    assert k == plan.run_key(b"cfg", "O", 1.0, 5, ["c.d=2", "a.b=1"])
    others = [
        plan.run_key(b"cfg2", "O", 1.0, 5, ["a.b=1", "c.d=2"]),
        plan.run_key(b"cfg", "N", 1.0, 5, ["a.b=1", "c.d=2"]),
        plan.run_key(b"cfg", "O", 2.0, 5, ["a.b=1", "c.d=2"]),
        plan.run_key(b"cfg", "O", 1.0, 6, ["a.b=1", "c.d=2"]),
        plan.run_key(b"cfg", "O", 1.0, 5, ["a.b=1", "c.d=3"]),
    ]
    assert k not in others and len(set(others)) == len(others)


def test_the_reproduce_line_is_the_run_commands_own_arguments():
    job = plan.make_plan(spec.parse(BASE), CONFIG)[3]
    line = job.command(CONFIG)
    assert line.startswith("python -m firmware_host run --config configs/sim.toml --path O ")
    args = fh_cli._parser().parse_args(job.argv(CONFIG, "runs/"))
    assert (args.seed, args.duration, args.path) == (job.seed, 0.5, "O")
    assert args.set == job.overrides()
    assert f"sim.swimmer.speed_gain={dict(job.varied)['sim.swimmer.speed_gain']!r}" in args.set


def _result(key, status="ok", code=0, summary=None, **kw):
    r = {"key": key, "status": status, "error": None, "exit_code": code, "final_line": "",
         "summary": summary, "run_dir": f"runs/{key}", "attempts": 1, "task_s": 1.0,
         "worker": "w", "pid": 1, "threads": None}  # fmt: skip
    return r | kw


def test_journal_last_line_wins_cut_lines_ignored_errors_not_finished(tmp_path):
    p = tmp_path / journal.FILE
    journal.append(p, _result("a", status="error", error="KilledWorker: x"))
    journal.append(p, _result("a", summary={"rmsd_mm": float("nan")}))
    journal.append(p, _result("b", status="error"))
    with open(p, "a") as f:
        f.write('{"key": "c", "status": "o')  # a crash mid-line
    done = journal.load(p)
    assert set(done) == {"a", "b"}
    assert journal.finished(done["a"]) and not journal.finished(done["b"])
    assert done["a"]["summary"]["rmsd_mm"] is None  # NaN kept as null (JSON has no NaN)


def test_table_rows_in_run_order_classes_and_timing_last(tmp_path):
    s = spec.parse(BASE)
    jobs = plan.make_plan(s, CONFIG)[:3]

    def summ(rmsd, state="STOPPED", why=None):
        return {"rmsd_mm": rmsd, "final_state": state, "safe_reason": why, "completed": False,
                "turn": {"phases": 0}, "stage_ms": {"tick": {"p50": 1.0}},
                "over_budget": ["tick"]}  # fmt: skip

    results = {
        jobs[2].key: _result(jobs[2].key, summary=summ(0.5)),
        jobs[0].key: _result(
            jobs[0].key, code=1, summary=summ(9.0, "SAFE", "tracker lost for 520 ms (> 0.5 s)")
        ),  # fmt: skip
        jobs[1].key: _result(
            jobs[1].key,
            status="error",
            code=None,
            error="KilledWorker: ('sweep-run-x', <WorkerState ...>)",
        ),  # fmt: skip
    }
    rows = table.rows(jobs, results, s)
    assert [r["run"] for r in rows] == [0, 1, 2]
    assert [r["failure"] for r in rows] == [
        "SAFE: tracker lost for # ms",
        "error: KilledWorker",
        "",
    ]
    assert [r["success"] for r in rows] == [False, False, True]
    cols = table.columns(rows)
    assert cols[:4] == ["run", "key", "path", "seed"]
    assert cols[4:7] == [a.key for a in s.axes]
    first_timing = min(i for i, c in enumerate(cols) if table.is_timing(c))
    assert all(table.is_timing(c) for c in cols[first_timing:])
    assert "turn.phases" in cols and "stage_ms.tick.p50" in cols[first_timing:]
    files = table.write(rows, tmp_path)
    back = list(csv.DictReader(open(tmp_path / "results.csv")))
    assert [b["failure"] for b in back] == [r["failure"] for r in rows]
    assert json.loads(back[0]["over_budget"]) == ["tick"]
    try:
        import pyarrow.parquet as pq
    except ImportError:
        assert files == [tmp_path / "results.csv"]
    else:
        t = pq.read_table(tmp_path / "results.parquet").to_pylist()
        assert [r["rmsd_mm"] for r in t] == [9.0, None, 0.5]
    assert [r["run"] for r in report.worst(rows, 3)] == [1, 0, 2]  # errors, failures, rest


COUPLED = """
[sweep]
sampling = "grid"
[vary]
"sim.camera.fps" = [50.0, 100.0]
[vary.appearance]
keys = ["sim.camera.water_gray", "sim.camera.body_gray"]
values = [[170.0, 50.0], [40.0, 220.0]]
names = ["dark", "bright"]
"""


def test_a_coupled_axis_sets_its_keys_together_and_is_named_in_the_table():
    s = spec.parse(COUPLED)
    jobs = plan.make_plan(s, CONFIG)
    assert len(jobs) == 4
    sets = [dict(j.sets) for j in jobs]
    assert {(d["sim.camera.water_gray"], d["sim.camera.body_gray"]) for d in sets} == {
        (170.0, 50.0), (40.0, 220.0)}  # fmt: skip
    varied = dict(jobs[1].varied)
    assert varied["appearance"] == "bright" and varied["sim.camera.body_gray"] == 220.0
    assert "--set sim.camera.water_gray=40.0 --set sim.camera.body_gray=220.0" in jobs[1].command(
        CONFIG
    )
    rows = table.rows(jobs, {j.key: _result(j.key, summary={"rmsd_mm": 1.0}) for j in jobs}, s)
    g = report.grids(rows, s)
    assert g["xl"] == ["50.0", "100.0"] and g["yl"] == ["dark", "bright"]
    assert g["count"].tolist() == [[1, 1], [1, 1]]


@pytest.mark.parametrize(
    "change, words",
    [
        (("[[170.0, 50.0], [40.0, 220.0]]", "[[170.0, 50.0], [40.0]]"), "each row needs 2"),
        (('names = ["dark", "bright"]', 'names = ["dark"]'), "one different name per row"),
        (('"sim.camera.body_gray"]', '"sim.camera.fps"]'), "varied twice"),
        (('"sim.camera.water_gray",', '"run.backend",'), "only the simulated bench"),
    ],
)
def test_a_coupled_axis_refuses_with_the_reason(change, words):
    with pytest.raises(SpecError, match=words):
        spec.parse(COUPLED.replace(*change))
