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
        # raise_signal runs the handler before it returns (os.kill to our own pid may be taken
        # by another thread and handled a few bytecodes later, after the raise below)
        signal.raise_signal(signum)
        raise AssertionError("the signal should have ended the run before this")

    monkeypatch.setattr(session, "build_devices", build)
    before = signal.getsignal(signal.SIGTERM)
    argv = ["run", "--config", "configs/sim.toml", "--path", "O", "--out", str(tmp_path)]
    # SIGINT as any fresh `python -m firmware_host` process has it (Python's default handler):
    # on an xdist worker something before this test can leave it ignored (4 of 6 make tests of
    # 4cd0896-504af78 failed here with SIGINT at SIG_IGN or SIG_DFL; which module, not found)
    old_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        assert main(argv) == 3
    finally:
        signal.signal(signal.SIGINT, old_int)
    assert capsys.readouterr().err.strip().splitlines()[-1] == words
    assert signal.getsignal(signal.SIGTERM) == before  # the CLI gave SIGTERM back
