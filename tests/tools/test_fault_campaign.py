"""The reduced fault campaign (tools.fault_campaign --quick), as make test runs it."""

from __future__ import annotations

import csv

from firmware_host.exit_codes import ExitCode
from tests.firmware_host.small_frames import SMALL_FRAMES
from tools import fault_campaign


def test_quick_campaign_has_no_traceback_and_no_silent_unconfirmed_zero(tmp_path):
    # the safety chain is not about frames: 640 x 512 at the same 10 px/mm (--set)
    rows = fault_campaign.run("configs/sim.toml", tmp_path, quick=True, sets=SMALL_FRAMES)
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
    assert by["disk full"].state in ("SAFE", "NOT_ZERO")  # read from the final line
    assert by["NI underflow"].state == "SAFE" and by["NI failed static zero"].state == "NOT_ZERO"
    # both tables written, the CSV with one row per fault
    with open(tmp_path / "campaign.csv", newline="") as f:
        assert [r["fault"] for r in csv.DictReader(f)] == [r.fault for r in rows]
    assert "| fault | state |" in (tmp_path / "campaign.md").read_text()


def test_ni_rows_underflow_is_safe_and_confirmed_a_failed_static_zero_is_not_zero():
    from tools.campaign_ni import ni_fault

    r = ni_fault("NI underflow")
    assert (r.state, r.zero_confirmed, r.exit_code) == ("SAFE", "yes", str(int(ExitCode.FAULT)))
    assert r.ticks_to_zero == "0" and r.output_off_s == "0.000 (static 0 V)"
    assert "NiDaqUnderflow" in r.note and "DAQmx wrote the static 0 V" in r.note
    r = ni_fault("NI failed static zero")
    assert (r.state, r.zero_confirmed) == ("NOT_ZERO", "NO")
    assert r.exit_code == str(int(ExitCode.NOT_ZERO)) and not r.silent_unconfirmed
    # the chassis watchdog (100 ms, petted every 25 ms) sets the AO to 0 V by itself
    assert r.output_off_s.endswith("(chassis watchdog)")
    assert 0.0 < float(r.output_off_s.split()[0]) <= 0.100
    assert "static 0 V write failed" in r.note


def test_without_a_tmpfs_the_disk_fills_at_200_kb_of_log_files(tmp_path, monkeypatch):
    """Not root, or no mount: the run log's files share 200 kB of an injected disk."""
    from firmware_host import session

    monkeypatch.setattr(fault_campaign, "_try_tmpfs", lambda path: False)
    monkeypatch.setattr(session.plots, "write_all", lambda *a, **k: None)  # not under test
    r = fault_campaign.disk_full("configs/sim.toml", tmp_path, tuple(SMALL_FRAMES))
    assert r.traceback == "no" and r.exit_code == str(int(ExitCode.FAULT)), r
    assert r.state == "SAFE" and r.zero_confirmed == "yes", r
    assert r.note.startswith("200 kB disk injected") and "LogWriteError" in r.note, r
    on_disk = sum(p.stat().st_size for p in (tmp_path / "tmpfs").rglob("*.npy"))
    on_disk += sum(p.stat().st_size for p in (tmp_path / "tmpfs").rglob("*.csv"))
    assert 100_000 < on_disk <= 200_000  # the tables ended where the disk was full
