"""The run history the console serves: the run folders under --out, read-only."""

from __future__ import annotations

import json
from pathlib import Path


def list_runs(out_dir: Path) -> list[dict]:
    """The run folders under out_dir, newest first, with their summary line and files."""
    from firmware_host.summary import one_line

    runs = []
    if not out_dir.is_dir():
        return runs
    for d in sorted((p for p in out_dir.iterdir() if p.is_dir()), reverse=True):
        line, summary = None, None
        try:
            summary = json.loads((d / "summary.json").read_text())
            line = one_line(summary)
        except (OSError, ValueError, KeyError, TypeError):
            pass
        files = sorted(p.name for p in d.iterdir() if p.is_file())
        runs.append({
            "name": d.name,
            "summary": line,
            "final_state": summary.get("final_state") if isinstance(summary, dict) else None,
            "files": [f"/runs/{d.name}/{f}" for f in files],
            "plots": [f"/runs/{d.name}/{f}" for f in files if f.endswith(".png")],
        })  # fmt: skip
    return runs


def safe_run_file(out_dir: Path, folder: str, file: str) -> Path | None:
    """out_dir/folder/file if it is a file inside out_dir (no .., no symlink out), else None."""
    try:
        f = (out_dir / folder / file).resolve()
    except (OSError, RuntimeError):
        return None
    if not f.is_relative_to(out_dir) or f == out_dir or not f.is_file():
        return None
    return f
