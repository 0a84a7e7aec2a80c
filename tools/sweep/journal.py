"""OUT/results.jsonl: one line per result as it arrives, the sweep's memory for resume.

A line is a run's result (tools.sweep.task) as JSON, written whole and flushed; the last line
of a key wins. A line cut short by a crash is ignored (that run is made again). A run counts
as finished when it left a summary; an error (its workers died, an exception) is tried again
by the next rerun.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

FILE = "results.jsonl"


def finished(result: dict[str, Any] | None) -> bool:
    return result is not None and result.get("status") == "ok"


def _clean(v: Any) -> Any:
    """NaN and inf as null: JSON has neither (summary.json writes NaN for 'no value')."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_clean(x) for x in v]
    return v


def append(path: Path, result: dict[str, Any]) -> dict[str, Any]:
    """Write one result; returns it as the journal holds it (NaN as None), so that a fresh
    result and one read back on resume are the same."""
    result = _clean(result)
    line = json.dumps(result, sort_keys=True, allow_nan=False)
    with open(path, "a") as f:
        f.write(line + "\n")
        f.flush()
        os.fsync(f.fileno())
    return result


def load(path: Path) -> dict[str, dict[str, Any]]:
    """Every key's last complete result ({} when there is no journal yet)."""
    out: dict[str, dict[str, Any]] = {}
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        return out
    for line in text.splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(r, dict) and isinstance(r.get("key"), str):
            out[r["key"]] = r
    return out
