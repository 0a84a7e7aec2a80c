"""A sweep's runs: each one's path, seed and overrides, its key, and its command line.

A run is `python -m firmware_host run --config CONFIG --path P --out OUT [--duration S]
--seed N --set k=v ...`; the job handed to a worker is that argument list (firmware_host.cli
parses it, the same code path as the command), so the report's reproduce line is exact.

The key (resume, run folder name): a hash of the config file's bytes, the path, the duration,
the seed and the overrides, so that rerunning the same spec finds its finished runs and a
changed config or value is a new run.
"""

from __future__ import annotations

import hashlib
import json
import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from firmware_host import session
from firmware_host.config import ConfigError
from tools.sweep import sampling
from tools.sweep.spec import PATH_AXIS, SpecError, SweepSpec


def toml_value(v: Any) -> str:
    """A value as --set writes it (TOML: strings quoted, booleans lower case)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string for the characters a key takes
    if isinstance(v, float):
        return repr(v)
    return str(v)


@dataclass(frozen=True)
class RunJob:
    """One run of a sweep. Only this crosses to a worker (as_dict), never a frame."""

    index: int
    key: str
    path: str
    seed: int
    duration_s: float | None
    sets: tuple[tuple[str, Any], ...]  # [set] then [vary] overrides
    varied: tuple[tuple[str, Any], ...]  # the axes' values (path included)

    def overrides(self) -> list[str]:
        return [f"{k}={toml_value(v)}" for k, v in self.sets]

    def argv(self, config: str, out: str) -> list[str]:
        """firmware_host.cli.main's arguments for this run."""
        a = ["run", "--config", config, "--path", self.path, "--out", out]
        if self.duration_s is not None:
            a += ["--duration", repr(self.duration_s)]
        a += ["--seed", str(self.seed)]
        for s in self.overrides():
            a += ["--set", s]
        return a

    def command(self, config: str, out: str = "runs/") -> str:
        """The shell line that reproduces this run."""
        return "python -m firmware_host " + shlex.join(self.argv(config, out))


def run_key(config_bytes: bytes, path: str, duration_s, seed: int, overrides: list[str]) -> str:
    h = hashlib.sha256(config_bytes)
    h.update(json.dumps([path, duration_s, seed, sorted(overrides)]).encode())
    return h.hexdigest()[:16]


def make_plan(spec: SweepSpec, config_path: str | Path) -> list[RunJob]:
    """Every run of the spec, validated like `firmware_host run` would (SpecError naming the
    first runs refused, and why); a config or a run naming the real bench is refused."""
    try:
        config_bytes = Path(config_path).read_bytes()
    except OSError as e:
        raise SpecError(f"config {config_path} cannot be read: {e.strerror or e}") from None
    pts = sampling.points(spec)
    seeds = sampling.run_seeds(spec.seed, len(pts))
    jobs, bad = [], []
    for i, (pt, seed) in enumerate(zip(pts, seeds, strict=True)):
        path = pt.get(PATH_AXIS, spec.paths[0])
        sets, varied = _overrides(spec, pt)
        job = RunJob(i, "", path, seed, spec.duration_s, sets, varied)
        key = run_key(config_bytes, path, spec.duration_s, seed, job.overrides())
        job = RunJob(i, key, path, seed, spec.duration_s, sets, varied)
        try:
            check_run(job, str(config_path))
        except ConfigError as e:
            bad.append(f"run {i}: {e}")
            if len(bad) >= 3:
                break
            continue
        jobs.append(job)
    if bad:
        raise SpecError("refused: " + "; ".join(bad))
    return jobs


def _overrides(spec: SweepSpec, pt: dict[str, Any]) -> tuple[tuple, tuple]:
    """A point's overrides ([set] first) and its varied values for the table: a coupled
    axis gives its name's label, then each of its keys."""
    sets, varied = list(spec.fixed), []
    for k, v in pt.items():
        if k == PATH_AXIS:
            varied.append((k, v))
            continue
        axis = spec.axis(k)
        pairs = list(zip(axis.keys, v, strict=True)) if axis.keys else [(k, v)]
        sets += pairs
        varied += ([(k, axis.label(v))] if axis.keys else []) + pairs
    return tuple(sets), tuple(varied)


def check_run(job: RunJob, config: str) -> None:
    """What `run` checks before it starts anything (session.run_from_args), and the
    simulated bench on the virtual clock. Raises ConfigError."""
    cfg = session.resolve_config(config, job.overrides(), duration=job.duration_s, seed=job.seed)
    if cfg.run.backend != "sim":
        raise SpecError(
            f"run.backend = {cfg.run.backend!r}: a sweep runs only the simulated bench "
            "(use a sim config such as configs/sim.toml)"
        )
    if cfg.run.realtime:
        raise SpecError("run.realtime = true: a sweep runs on the virtual clock")
    if cfg.run.acquire != "auto":
        raise SpecError("run.acquire must be 'auto' in a sweep (no operator)")
    session.get_path(job.path, cfg)
