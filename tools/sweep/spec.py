"""A sweep spec (TOML): the runs to make and what counts as success. Pure: no Dask, no runs.

    [sweep]
    name = "robustness"
    paths = ["N"]               # one or more paths of `firmware_host run --path`
    duration_s = 80.0           # --duration of every run (optional: the config's)
    sampling = "lhs"            # "lhs" (Latin hypercube, `runs` of them) or "grid"
    runs = 200                  # lhs: the number of runs
    repeats = 1                 # grid: runs per grid point (each with its own seed)
    seed = 2026                 # root seed: run i gets SeedSequence(seed).spawn(n)[i]

    [set]                       # overrides of every run (any --set key)
    "sim.camera.noise_sigma" = 6.0

    [vary]                      # the axes, each any --set key (nested tables work too)
    "sim.swimmer.speed_gain" = { uniform = [0.375, 1.125] }
    "sim.swimmer.heading_lag_s" = { range = [0.15, 0.45], step = 0.1 }   # a list of values
    "sim.camera.fps" = [50.0, 100.0]                                     # a list of values
    "sim.disturbance.drift_mm_s" = { loguniform = [0.05, 1.0] }
    "sim.camera.noise_sigma" = { normal = [4.0, 2.0], clip = [0.0, 12.0] }
    [vary.appearance]           # keys set together: one axis whose values are rows
    keys = ["sim.camera.water_gray", "sim.camera.body_gray", "sim.camera.joint_gray"]
    values = [[170.0, 50.0, 110.0], [40.0, 220.0, 170.0]]
    names = ["dark", "bright"]  # optional: the values' names in the table and the report

    [success]                   # all must hold
    exit_ok = true              # the run ended with exit 0 (firmware_host.exit_codes)
    path_completed = true       # summary.json "completed": the path's end was reached
    max = { rmsd_mm = 3.0 }     # summary figures (dotted for nested ones) and their bounds

    [report]
    axes = ["sim.swimmer.speed_gain", "sim.swimmer.heading_lag_s"]   # the heatmaps' x and y
    bins = 6                    # bins of a continuous axis
    worst = 10                  # worst cases listed

A grid needs every axis discrete (a list or range + step). An integer key (e.g.
sim.camera.latency_frames) takes rounded samples. The keys are checked against the config's
parameter tables, like --set; a spec naming the real bench is refused (a sweep runs only the
simulated bench, DESIGN.md).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_host.bench_config import BenchConfig
from firmware_host.config import ConfigError

_DISTS = ("values", "range", "uniform", "loguniform", "normal")
_SAMPLING = ("lhs", "grid")
PATH_AXIS = "path"  # the axis of the spec's paths when it names more than one


class SpecError(ConfigError):
    """A spec problem, one line naming the key and what is allowed (exit 2, nothing run)."""


@dataclass(frozen=True)
class Axis:
    """One varied key. kind "values": a finite list (grid-able, stratified by lhs);
    "uniform" / "loguniform" on [lo, hi]; "normal" (mu, sigma) cut to [lo, hi]. A coupled
    axis (`keys`) is named by `key`; each of its values is a row, one value per key."""

    key: str
    kind: str
    values: tuple = ()
    lo: float = -math.inf
    hi: float = math.inf
    mu: float = 0.0
    sigma: float = 0.0
    integer: bool = False
    keys: tuple[str, ...] = ()
    names: tuple[str, ...] = ()

    @property
    def discrete(self) -> bool:
        return self.kind == "values"

    def label(self, value: Any) -> Any:
        """A coupled value's name (its row's position in `names`, else the row as text)."""
        if not self.keys:
            return value
        if self.names:
            return self.names[self.values.index(value)]
        return "/".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value)


@dataclass(frozen=True)
class Success:
    """What a good run is; `judge` says why a run is not one."""

    exit_ok: bool = True
    path_completed: bool = False
    max: tuple[tuple[str, float], ...] = ()

    def judge(self, exit_code: int | None, summary: dict | None) -> str:
        """'' for a success, else the first reason it is not one (the failure's class)."""
        if summary is None:
            return "no summary"
        if self.exit_ok and exit_code != 0:
            return f"exit {exit_code}"
        if self.path_completed and not summary.get("completed"):
            return "path not finished"
        for name, bound in self.max:
            v = figure(summary, name)
            if v is None or not math.isfinite(v) or v > bound:
                return f"{name} over {bound:g}"
        return ""


@dataclass(frozen=True)
class SweepSpec:
    name: str
    paths: tuple[str, ...]
    duration_s: float | None
    sampling: str
    runs: int  # lhs: runs; grid: repeats per grid point
    seed: int
    axes: tuple[Axis, ...]
    fixed: tuple[tuple[str, Any], ...] = ()
    success: Success = field(default_factory=Success)
    report_axes: tuple[str, ...] = ()
    bins: int = 6
    worst: int = 10
    text: str = ""  # the spec file as read (copied next to the results)

    def axis(self, key: str) -> Axis:
        return next(a for a in self.axes if a.key == key)


def figure(summary: dict, name: str) -> float | None:
    """A summary figure by dotted name ('rmsd_mm', 'turn.heading_max_abs_deg'), or None."""
    node: Any = summary
    for part in name.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    if isinstance(node, bool) or not isinstance(node, int | float):
        return None
    return float(node)


def param_type(key: str) -> type:
    """The Python type of a config key ('sim.camera.fps' -> float); SpecError if unknown."""
    cls: Any = BenchConfig
    parts = key.split(".")
    for i, part in enumerate(parts):
        if not (
            dataclasses.is_dataclass(cls) and part in {f.name for f in dataclasses.fields(cls)}
        ):
            raise SpecError(f"unknown key {key} (see python -m firmware_host params)")
        cls = typing.get_type_hints(cls)[part]
        if dataclasses.is_dataclass(cls) != (i < len(parts) - 1):
            raise SpecError(
                f"{key} is a table, not a key" if i == len(parts) - 1 else f"unknown key {key}"
            )
    return cls


def _flatten(table: dict, prefix: str, is_leaf) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and not is_leaf(v):
            out |= _flatten(v, key + ".", is_leaf)
        else:
            out[key] = v
    return out


def _num(where: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise SpecError(f"{where}: {v!r} is not a finite number")
    return float(v)


def _pair(where: str, v: Any) -> tuple[float, float]:
    if not isinstance(v, list) or len(v) != 2:
        raise SpecError(f"{where}: expected [low, high], got {v!r}")
    lo, hi = _num(where, v[0]), _num(where, v[1])
    if not lo < hi:
        raise SpecError(f"{where}: low {lo:g} must be below high {hi:g}")
    return lo, hi


def _range_values(where: str, lo: float, hi: float, step: Any) -> tuple[float, ...]:
    step = _num(where + ".step", step)
    if step <= 0:
        raise SpecError(f"{where}.step must be > 0, got {step:g}")
    n = math.floor((hi - lo) / step + 1e-9) + 1  # hi itself when it lies on the step
    if n > 10_000:
        raise SpecError(f"{where}: {n} values, more than 10000")
    return tuple(round(lo + i * step, 12) for i in range(n))


def _coupled(name: str, raw: dict) -> Axis:
    where = f"vary {name}"
    if set(raw) - {"keys", "values", "names"}:
        raise SpecError(f"{where}: a coupled axis takes keys, values and names only")
    keys, rows = raw["keys"], raw.get("values")
    if not isinstance(keys, list) or not keys or not all(isinstance(k, str) for k in keys):
        raise SpecError(f"{where}.keys: expected a list of --set keys")
    if len(set(keys)) != len(keys):
        raise SpecError(f"{where}.keys: a key twice")
    for k in keys:
        param_type(k)
    if not isinstance(rows, list) or not rows:
        raise SpecError(f"{where}.values: expected a list of rows")
    for r in rows:
        if not isinstance(r, list) or len(r) != len(keys):
            raise SpecError(f"{where}.values: each row needs {len(keys)} values, got {r!r}")
        for k, v in zip(keys, r, strict=True):
            _refuse_bench(k, v)
    values = tuple(tuple(r) for r in rows)
    if len(set(map(repr, values))) != len(values):
        raise SpecError(f"{where}.values: a row twice")
    names = raw.get("names", [])
    if names and (len(names) != len(rows) or len(set(map(str, names))) != len(names)):
        raise SpecError(f"{where}.names: one different name per row")
    return Axis(name, "values", values=values, keys=tuple(keys), names=tuple(map(str, names)))


def parse_axis(key: str, raw: Any) -> Axis:
    """One [vary] entry: a list, a table naming one distribution, or a coupled axis (a
    table with keys and values)."""
    if isinstance(raw, dict) and "keys" in raw:
        return _coupled(key, raw)
    where = f"vary {key}"
    typ = str if key == PATH_AXIS else param_type(key)
    integer = typ is int
    if isinstance(raw, list):
        raw = {"values": raw}
    if not isinstance(raw, dict):
        raise SpecError(f"{where}: expected a list or a table with one of {', '.join(_DISTS)}")
    kinds = [k for k in _DISTS if k in raw]
    extra = set(raw) - set(_DISTS) - {"step", "clip"}
    if len(kinds) != 1 or extra:
        raise SpecError(f"{where}: expected exactly one of {', '.join(_DISTS)} (got {sorted(raw)})")
    kind = kinds[0]
    if kind == "values":
        vals = raw["values"]
        if not isinstance(vals, list) or not vals or len(set(map(repr, vals))) != len(vals):
            raise SpecError(f"{where}: values must be a non-empty list without repeats")
        return Axis(key, "values", values=tuple(vals), integer=integer)
    if kind == "range":
        lo, hi = _pair(where + ".range", raw["range"])
        if "step" not in raw:
            raise SpecError(f"{where}: range needs a step (or use uniform = [lo, hi])")
        vals = _range_values(where, lo, hi, raw["step"])
        if integer:
            vals = tuple(dict.fromkeys(int(round(v)) for v in vals))
        return Axis(key, "values", values=vals, integer=integer)
    if typ is str or typ is bool:
        raise SpecError(f"{where}: a {typ.__name__} key takes a list of values")
    if kind in ("uniform", "loguniform"):
        lo, hi = _pair(f"{where}.{kind}", raw[kind])
        if kind == "loguniform" and lo <= 0:
            raise SpecError(f"{where}.loguniform: low must be > 0, got {lo:g}")
        return Axis(key, kind, lo=lo, hi=hi, integer=integer)
    mu_sigma = raw["normal"]
    if not isinstance(mu_sigma, list) or len(mu_sigma) != 2:
        raise SpecError(f"{where}.normal: expected [mu, sigma]")
    mu, sigma = _num(where, mu_sigma[0]), _num(where, mu_sigma[1])
    if sigma <= 0:
        raise SpecError(f"{where}.normal: sigma must be > 0")
    lo, hi = _pair(where + ".clip", raw["clip"]) if "clip" in raw else (-math.inf, math.inf)
    return Axis(key, "normal", lo=lo, hi=hi, mu=mu, sigma=sigma, integer=integer)


def _refuse_bench(key: str, value: Any) -> None:
    if key == "run.backend" and value != "sim":
        raise SpecError(
            f"{key} = {value!r}: a sweep runs only the simulated bench (run.backend = 'sim')"
        )
    if key == "run.realtime" and value is not False:
        raise SpecError(f"{key} = {value!r}: a sweep runs on the virtual clock")


def _int(where: str, v: Any, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise SpecError(f"{where} = {v!r} is not allowed (expected an integer in [{lo}, {hi}])")
    return v


def parse(text: str) -> SweepSpec:
    """A spec from TOML text. Raises SpecError (one line) for anything not allowed."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SpecError(f"spec: not valid TOML ({e})") from None
    unknown = set(data) - {"sweep", "set", "vary", "success", "report"}
    if unknown:
        raise SpecError(f"spec: unknown table(s) {', '.join(sorted(unknown))}")
    sw = dict(data.get("sweep", {}))
    known = {"name", "paths", "duration_s", "sampling", "runs", "repeats", "seed"}
    if set(sw) - known:
        raise SpecError(f"[sweep]: unknown key(s) {', '.join(sorted(set(sw) - known))}")
    paths = sw.get("paths", ["O"])
    if isinstance(paths, str):
        paths = [paths]
    if not paths or not all(isinstance(p, str) and p for p in paths):
        raise SpecError("[sweep] paths: expected a list of path names")
    sampling = sw.get("sampling", "lhs")
    if sampling not in _SAMPLING:
        raise SpecError(f"[sweep] sampling = {sampling!r}: expected 'lhs' or 'grid'")
    if sampling == "lhs":
        if "repeats" in sw:
            raise SpecError("[sweep] repeats is for a grid; lhs takes runs")
        runs = _int("[sweep] runs", sw.get("runs", 0), 1, 1_000_000)
    else:
        if "runs" in sw:
            raise SpecError("[sweep] runs is for lhs; a grid takes repeats (runs per point)")
        runs = _int("[sweep] repeats", sw.get("repeats", 1), 1, 10_000)
    seed = _int("[sweep] seed", sw.get("seed", 0), 0, 2**63 - 1)
    duration = sw.get("duration_s")
    if duration is not None:
        duration = _num("[sweep] duration_s", duration)

    fixed = _flatten(data.get("set", {}), "", lambda v: False)
    for k, v in fixed.items():
        param_type(k)
        _refuse_bench(k, v)
    is_dist = lambda v: any(d in v for d in _DISTS)  # noqa: E731
    axes = [parse_axis(k, v) for k, v in _flatten(data.get("vary", {}), "", is_dist).items()]
    seen: set[str] = set()
    for a in axes:
        for k in a.keys or (a.key,):
            if k in fixed:
                raise SpecError(f"{k} is both in [set] and in [vary]")
            if k in seen:
                raise SpecError(f"{k} is varied twice")
            seen.add(k)
        if a.key in ("run.backend", "run.realtime") and a.kind == "values":
            for v in a.values:
                _refuse_bench(a.key, v)
        if {"sim.seed", "run.duration_s"} & set(a.keys or (a.key,)):
            raise SpecError(
                f"vary {a.key}: sim.seed and run.duration_s are set by the sweep "
                "([sweep] seed, duration_s)"
            )
    if len(paths) > 1:
        axes.insert(0, Axis(PATH_AXIS, "values", values=tuple(paths)))
    if sampling == "grid":
        cont = [a.key for a in axes if not a.discrete]
        if cont:
            raise SpecError(f"a grid needs lists or range + step: {', '.join(cont)} not so")

    su = dict(data.get("success", {}))
    extra = set(su) - {"exit_ok", "path_completed", "max"}
    if extra:
        raise SpecError(f"[success]: unknown key(s) {', '.join(sorted(extra))}")
    bounds = _flatten(su.get("max", {}), "", lambda v: False)
    success = Success(
        exit_ok=bool(su.get("exit_ok", True)),
        path_completed=bool(su.get("path_completed", False)),
        max=tuple((k, _num(f"[success] max.{k}", v)) for k, v in bounds.items()),
    )
    rep = dict(data.get("report", {}))
    default_axes = [a.key for a in axes[:2]] if len(axes) >= 2 else []  # none: no heatmap
    rep_axes = tuple(rep.get("axes", default_axes))
    names = {a.key for a in axes}
    for k in rep_axes:
        if k not in names:
            raise SpecError(f"[report] axes: {k} is not a [vary] key")
    if len(rep_axes) not in (0, 2) or len(set(rep_axes)) != len(rep_axes):
        raise SpecError("[report] axes: expected two different [vary] keys")
    return SweepSpec(
        name=str(sw.get("name", "sweep")),
        paths=tuple(paths),
        duration_s=duration,
        sampling=sampling,
        runs=runs,
        seed=seed,
        axes=tuple(axes),
        fixed=tuple(fixed.items()),
        success=success,
        report_axes=rep_axes,
        bins=_int("[report] bins", rep.get("bins", 6), 1, 100),
        worst=_int("[report] worst", rep.get("worst", 10), 0, 10_000),
        text=text,
    )


def load(path: str | Path) -> SweepSpec:
    """parse() of a file; an unreadable file is a SpecError too."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise SpecError(f"spec {p} cannot be read: {getattr(e, 'strerror', None) or e}") from None
    return parse(text)
