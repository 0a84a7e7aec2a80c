"""The results table: one row per run, the overrides and every summary figure.

Columns, in order: run, key, path, seed, the varied keys, success, failure (the class of a
failed run, '' for a success), status, exit_code, error, final_line, attempts, then every
figure of summary.json flattened with dots (turn.phases, stage_ms.tick.p99 ...), then the
timing columns. Rows are in run order whatever order the runs finished in, so the same spec
gives the same table except in the TIMING columns (wall-clock measures: the stages' times,
the budgets they went over, where and how long each task ran).

Written as OUT/results.csv, and OUT/results.parquet when pyarrow imports (the `parquet`
extra). A list or table value is written as JSON text.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path
from typing import Any

from tools.sweep.plan import RunJob
from tools.sweep.spec import SweepSpec

TIMING_PREFIXES = ("stage_ms.", "over_budget", "task_s", "worker", "pid", "run_dir")
_TAIL = ["task_s", "worker", "pid", "run_dir"]


def is_timing(column: str) -> bool:
    return column.startswith(TIMING_PREFIXES)


def flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict) and v:
            out |= flatten(v, f"{prefix}{k}.")
        else:
            out[f"{prefix}{k}"] = v
    return out


def failure_class(result: dict, verdict: str) -> str:
    """What kind of failure a run is, in a few words, numbers taken out so that runs of one
    kind share it: 'error: KilledWorker', 'SAFE: tracker lost for # ms', 'SAFE: start-up
    failed: swimmer not found in the first frame', 'path not finished', 'rmsd_mm over 3'."""
    if result["status"] != "ok":
        return "error: " + (result.get("error") or "").split(":")[0]
    s = result["summary"] or {}
    if s.get("final_state") == "SAFE":
        parts = re.sub(r"\(.*?\)", "", s.get("safe_reason") or "").split(":")
        why = parts[0] + (
            f":{parts[1]}" if len(parts) > 1 and not re.search(r"\d", parts[1]) else ""
        )
        return "SAFE: " + re.sub(r"-?\d+(\.\d+)?", "#", why).strip()
    return verdict


def rows(jobs: list[RunJob], results: dict[str, dict], spec: SweepSpec) -> list[dict[str, Any]]:
    """One row per job that has a result, in run order."""
    out = []
    for job in jobs:
        r = results.get(job.key)
        if r is None:
            continue
        verdict = spec.success.judge(r.get("exit_code"), r.get("summary"))
        row: dict[str, Any] = {"run": job.index, "key": job.key, "path": job.path}
        row["seed"] = job.seed
        row |= {k: v for k, v in job.varied if k != "path"}
        ok = r["status"] == "ok" and not verdict
        row |= {
            "success": ok,
            "failure": "" if ok else failure_class(r, verdict),
            "status": r["status"],
            "exit_code": r.get("exit_code"),
            "error": r.get("error") or "",
            "final_line": r.get("final_line") or "",
            "attempts": r.get("attempts"),
        }
        row |= flatten(r.get("summary") or {})
        row |= {k: r.get(k) for k in _TAIL}
        out.append(row)
    return out


def columns(table: list[dict[str, Any]]) -> list[str]:
    """Every column once, in the rows' order (head, varied keys, status, figures), the
    timing columns last (a row without a summary has no figures: it must not put its
    timing columns before the others')."""
    seen: dict[str, None] = {}
    for row in table:
        seen |= dict.fromkeys(row)
    return [c for c in seen if not is_timing(c)] + [c for c in seen if is_timing(c)]


def _cell(v: Any) -> Any:
    if isinstance(v, list | tuple | dict):
        return json.dumps(v, sort_keys=True)
    return v


def write(table: list[dict[str, Any]], out: str | Path) -> list[Path]:
    """results.csv (always) and results.parquet (when pyarrow imports); the files written."""
    out = Path(out)
    cols = columns(table)
    csv_path = out / "results.csv"
    with open(csv_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for row in table:
            w.writerow({c: "" if row.get(c) is None else _cell(row.get(c)) for c in cols})
    written = [csv_path]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return written
    data = {c: [_cell(row.get(c)) for row in table] for c in cols}
    arrays = {}
    for c, vals in data.items():
        try:
            arrays[c] = pa.array(vals)
        except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed types: as text
            arrays[c] = pa.array([None if v is None else str(v) for v in vals])
    pq.write_table(pa.table(arrays), out / "results.parquet")
    written.append(out / "results.parquet")
    return written
