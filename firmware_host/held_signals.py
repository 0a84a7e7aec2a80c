"""Signals after the loop: SIGINT / SIGTERM while session.execute computes and writes the
summary, or draws the plots (issue 11, section 3: no traceback, the summary kept).

The loop handles signals while it runs (firmware_host.loop: trip SAFE, then only noted in
its teardown) and gives back whatever handler it found, which during session.execute is this
one. Until the summary is written a signal is only recorded (held), so summary.json is never
cut short; afterwards (`release()`, before the plots) a signal stops the plotting at once by
raising Interrupted, which session.execute catches. Either way the run then exits with the
operator-stop code (firmware_host.exit_codes), the coils having been zeroed by the loop.
Not RT-safe (handlers are installed and restored around the whole post-run phase).
"""

from __future__ import annotations

import signal
from types import FrameType


class Interrupted(BaseException):
    """A signal during the plots (a BaseException, like KeyboardInterrupt, so that the
    plots' own `except Exception` does not swallow it). Never escapes session.execute."""


class HeldSignals:
    """Context manager: SIGINT / SIGTERM recorded (the first one's name in `.signal`); after
    release(), the first one also raises Interrupted. Outside the main thread it installs
    nothing (the caller handles signals there)."""

    WHICH = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signal: str | None = None
        self._raise = False
        self._old: dict[int, object] = {}

    def __enter__(self) -> HeldSignals:
        for s in self.WHICH:
            try:
                self._old[s] = signal.signal(s, self._on_signal)
            except ValueError:  # not the main thread
                pass
        return self

    def __exit__(self, *exc: object) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)

    def release(self) -> None:
        """From now on a signal interrupts (raises Interrupted in the main thread)."""
        self._raise = True

    def hold(self) -> None:
        """Back to recording only."""
        self._raise = False

    def _on_signal(self, signum: int, _frame: FrameType | None) -> None:
        name = signal.Signals(signum).name
        self.signal = self.signal or name
        if self._raise:
            self._raise = False  # once: a second Ctrl-C cannot interrupt the handling
            raise Interrupted(name)
