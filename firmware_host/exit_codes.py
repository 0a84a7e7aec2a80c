"""The exit codes of every command of the project: one table, the same everywhere.

The CLI (`python -m firmware_host`), the console and the tools (tools.fault_campaign ...)
all return these numbers and print `final_line()` as a run's last line, so a script or an
operator reads the same answer from either.

    0  COMPLETED     the run did what was asked (path done or duration reached); coils zero
    1  FAULT         a fault ended the run: SAFE, coils confirmed zero, the reason logged
    2  BAD_INPUT     bad input (config, path, arguments, files): nothing was started
    3  OPERATOR_STOP Ctrl-C, SIGTERM, the console's stop or e-stop; coils confirmed zero
    4  NOT_ZERO      the coils were NOT confirmed zero at the end: check the bench now.
                     Takes precedence over every other outcome.

Why these numbers: 2 is what argparse (and most Unix tools) already use for usage errors;
1 stays "failed" for a shell's `if`; the new outcomes take the next free numbers, and the
most urgent one is never hidden by another (NOT_ZERO wins over all).
"""

from __future__ import annotations

import enum


class ExitCode(enum.IntEnum):
    COMPLETED = 0
    FAULT = 1
    BAD_INPUT = 2
    OPERATOR_STOP = 3
    NOT_ZERO = 4


MEANING: dict[ExitCode, str] = {
    ExitCode.COMPLETED: "completed",
    ExitCode.FAULT: "fault (SAFE, coils at zero)",
    ExitCode.BAD_INPUT: "bad input (nothing started)",
    ExitCode.OPERATOR_STOP: "operator stop (coils at zero)",
    ExitCode.NOT_ZERO: "COILS NOT CONFIRMED ZERO: check the bench",
}

# operator stops: a signal the operator sends, or the console's stop / e-stop
OPERATOR_SIGNALS = frozenset({"SIGINT", "SIGTERM"})
OPERATOR_REASONS = ("operator e-stop", "operator stop")


def for_run(
    state: str,
    *,
    reason: str | None = None,
    signal: str | None = None,
) -> ExitCode:
    """The exit code of a run that ended in `state` (a firmware_host.safety.State value).

    NOT_ZERO first: whatever else happened, the coils were not confirmed zero. Then an
    operator's stop (a signal, the console), then a fault (SAFE); anything else ended well."""
    if state == "NOT_ZERO":
        return ExitCode.NOT_ZERO
    if signal in OPERATOR_SIGNALS or (reason or "").startswith(OPERATOR_REASONS):
        return ExitCode.OPERATOR_STOP
    if state == "SAFE":
        return ExitCode.FAULT
    return ExitCode.COMPLETED


def final_line(code: ExitCode, detail: str | None = None) -> str:
    """The run's last line, saying in words how it ended: 'exit 1: fault (...): <detail>'."""
    text = f"exit {int(code)}: {MEANING[code]}"
    if detail and detail.startswith("COILS NOT CONFIRMED ZERO: "):
        detail = detail.removeprefix("COILS NOT CONFIRMED ZERO: ")  # said once is enough
    return f"{text}: {detail}" if detail else text


def table_markdown() -> str:
    """The table as the README shows it (a test keeps the README equal to this)."""
    rows = ["| code | meaning |", "|---|---|"]
    rows += [f"| {int(c)} | {MEANING[c]} |" for c in ExitCode]
    return "\n".join(rows)
