"""An operator's stop before the loop takes its signals (while the devices are built): exit 3
and a final line saying so, for SIGTERM as for Ctrl-C; nothing was driven."""

from __future__ import annotations

import signal

import pytest

from firmware_host import session
from firmware_host.cli import main


@pytest.mark.parametrize(
    "signum, words",
    [
        (signal.SIGINT, "exit 3: operator stop (coils at zero): interrupted before the run"),
        (signal.SIGTERM, "exit 3: operator stop (coils at zero): SIGTERM before the run"),
    ],
)
def test_a_signal_before_the_loop_is_an_operator_stop_said_in_words(
    tmp_path, capsys, monkeypatch, signum, words
):
    def build(cfg, start):  # the signal arrives while the bench is being built
        # The handler in place is called as the interpreter calls it on a signal: Python's
        # default_int_handler for SIGINT (as in any fresh `python -m firmware_host`
        # process), the CLI's own for SIGTERM. Not os.kill to our own pid (another thread
        # may take it, handled a few bytecodes later), nor signal.raise_signal: in 2 of 4
        # make tests of 4cd0896 (fresh clones, an xdist worker after other modules) its
        # SIGINT handler had not run when it returned (cause not found); a real signal's way
        # to the handler is test_realtime_loop.py's SIGINT run, in a process of its own.
        signal.getsignal(signum)(signum, None)
        raise AssertionError("the signal should have ended the run before this")

    monkeypatch.setattr(session, "build_devices", build)
    before = signal.getsignal(signal.SIGTERM)
    argv = ["run", "--config", "configs/sim.toml", "--path", "O", "--out", str(tmp_path)]
    assert main(argv) == 3
    assert capsys.readouterr().err.strip().splitlines()[-1] == words
    assert signal.getsignal(signal.SIGTERM) == before  # the CLI gave SIGTERM back
