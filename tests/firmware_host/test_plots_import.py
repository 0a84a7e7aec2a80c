"""matplotlib is imported by the first plot, not by `python -m firmware_host` itself: its
import was most of the start-up of every process that runs the loop (a console, a CLI
check, each test worker), whether or not it ever draws. The plots themselves are checked
in test_closed_loop.py (the run folder) and test_runlog.py."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_session_cli_and_console_start_without_matplotlib():
    code = (
        "import sys, firmware_host.session, firmware_host.cli, firmware_host.console.app\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'matplotlib'))"
    )
    p = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]"
