"""The reduced fault campaign (tools.fault_campaign --quick), as make test runs it."""

from __future__ import annotations

import csv

from firmware_host.exit_codes import ExitCode
from tools import fault_campaign


def test_quick_campaign_has_no_traceback_and_no_silent_unconfirmed_zero(tmp_path):
    rows = fault_campaign.run("configs/sim.toml", tmp_path, quick=True)
    by = {r.fault: r for r in rows}
    assert [r.fault for r in rows if r.traceback != "no"] == []
    assert [r.fault for r in rows if r.silent_unconfirmed] == []
    for name in fault_campaign.QUICK_SIM:  # the simulated coils confirm every zero
        r = by[name]
        assert r.zero_confirmed == "yes" and r.state != "RUNNING", r
        # in the fault's own tick; a frozen camera once its 0.1 s timeout has passed
        assert int(r.ticks_to_zero) <= (11 if name == "camera timeout" else 0), r
    assert by["coil error"].exit_code == str(int(ExitCode.FAULT))
    assert by["SIGTERM"].exit_code == str(int(ExitCode.OPERATOR_STOP))
    assert by["unwritable out"].exit_code == str(int(ExitCode.BAD_INPUT))
    assert by["disk full"].exit_code in (str(int(ExitCode.FAULT)), str(int(ExitCode.NOT_ZERO)))
    # both tables written, the CSV with one row per fault
    with open(tmp_path / "campaign.csv", newline="") as f:
        assert [r["fault"] for r in csv.DictReader(f)] == [r.fault for r in rows]
    assert "| fault | state |" in (tmp_path / "campaign.md").read_text()
