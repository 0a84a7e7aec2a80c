"""Ctrl-C (SIGINT) or SIGTERM after the loop returned, while session.execute writes the
summary or draws the plots: no traceback, the summary kept, the operator-stop exit code
(issue 11, section 3). The signal is raised from inside the patched step itself: no sleeps."""

from __future__ import annotations

import json
import signal

import pytest

from firmware_host import session
from firmware_host.cli import main

CFG = "configs/sim.toml"


def _cli(tmp_path, capsys):
    argv = ["run", "--config", CFG, "--path", "O", "--out", str(tmp_path), "--duration", "0.5"]
    code = main(argv)
    cap = capsys.readouterr()
    (run_dir,) = tmp_path.iterdir()
    return code, cap.out.strip().splitlines(), cap.err, run_dir


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_plots_are_drawn_keeps_the_summary_and_exits_operator_stop(
    tmp_path, capsys, monkeypatch, signum
):
    drawn = []

    def plots_then_ctrl_c(result, path, run_dir, rate_hz):
        drawn.append("trajectory.png")
        signal.raise_signal(signum)  # the operator gives up waiting for the plots
        for _ in range(1000):  # the handler runs within a few bytecodes of the signal
            drawn.append("more")
        return []

    old = signal.getsignal(signal.SIGINT)
    monkeypatch.setattr(session.plots, "write_all", plots_then_ctrl_c)
    code, out, err, run_dir = _cli(tmp_path, capsys)
    name = signal.Signals(signum).name
    assert code == 3  # operator stop (firmware_host.exit_codes)
    assert "Traceback" not in err
    assert drawn[0] == "trajectory.png" and len(drawn) < 1001  # the plotting was cut short
    assert out[-1] == (
        f"exit 3: operator stop (coils at zero): signal {name} while drawing the plots: "
        "summary kept, the rest not drawn (run duration 0.5 s reached)"
    )
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["final_state"] == "STOPPED"
    events = (run_dir / "events.log").read_text().splitlines()
    assert events[-1].startswith(f"signal {name} while drawing the plots")
    assert signal.getsignal(signal.SIGINT) is old  # the handlers are given back


def test_a_signal_while_the_summary_is_computed_is_held_until_it_is_written(
    tmp_path, capsys, monkeypatch
):
    real_compute = session.summary.compute
    seen = []

    def compute_with_ctrl_c(*a, **kw):
        signal.raise_signal(signal.SIGINT)  # held: the summary is still computed
        seen.append("computed")
        return real_compute(*a, **kw)

    def plots(*a, **kw):
        seen.append("plots")
        return []

    monkeypatch.setattr(session.summary, "compute", compute_with_ctrl_c)
    monkeypatch.setattr(session.plots, "write_all", plots)
    code, out, err, run_dir = _cli(tmp_path, capsys)
    assert code == 3 and "Traceback" not in err
    assert seen == ["computed"]  # then no plots: the operator asked to stop
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["final_state"] == "STOPPED" and s["ticks"] > 0
    assert out[-1].startswith(
        "exit 3: operator stop (coils at zero): signal SIGINT after the run: summary kept, "
        "plots not drawn"
    )
    events = (run_dir / "events.log").read_text()
    assert "end: STOPPED" in events
    assert events.splitlines()[-1] == "signal SIGINT after the run: summary kept, plots not drawn"


def test_without_a_signal_the_plots_are_drawn_and_the_run_exits_completed(
    tmp_path, capsys, monkeypatch
):
    calls = []
    monkeypatch.setattr(session.plots, "write_all", lambda *a, **k: calls.append(1) or [])
    code, out, err, run_dir = _cli(tmp_path, capsys)
    assert code == 0 and calls == [1]
    assert out[-1] == "exit 0: completed: duration 0.5 s reached"
