"""summary.coil_sense on a made-up tick table: exact figures, the one-tick pairing, and null
when the coil driver senses nothing."""

from __future__ import annotations

import numpy as np

from firmware_host.runlog import STATE_NAMES, TickTable
from firmware_host.summary import coil_sense
from firmware_host.ticklog import TICK_COLUMNS

RUNNING = STATE_NAMES.index("RUNNING")
SAFE = STATE_NAMES.index("SAFE")


def table(cmd_a, sense_a, states) -> TickTable:
    t = TickTable(TICK_COLUMNS, len(cmd_a))
    for c, m, st in zip(cmd_a, sense_a, states, strict=True):
        row = t.new_row()
        row[t.index["state"]] = st
        for ax in ("x", "y", "z"):
            row[t.index[f"i_{ax}_amp"]] = c
            row[t.index[f"sense_{ax}_amp"]] = m
    return t


def test_each_sense_is_compared_with_the_command_of_the_tick_before():
    # commands 1, 2, 2, 2 A; the coils carry each one a tick later, at 98 % of it
    t = table([1.0, 2.0, 2.0, 2.0, 0.0], [0.0, 0.98, 1.96, 1.96, 1.96], [RUNNING] * 4 + [SAFE])
    s = coil_sense(t)
    # pairs (1 -> 0.98), (2 -> 1.96), (2 -> 1.96); the SAFE tick's pair is left out
    assert s["x"] == {"pairs": 3, "ratio_p50": 0.98, "error_p99_a": 0.04}
    assert s["x"] == s["y"] == s["z"]


def test_commands_under_a_tenth_of_an_amp_are_not_compared():
    t = table([0.05, 0.05, 0.05], [0.0, 0.03, 0.03], [RUNNING] * 3)
    assert coil_sense(t)["x"] == {"pairs": 0}


def test_no_sense_gives_null():
    t = table([1.0, 1.0], [np.nan, np.nan], [RUNNING] * 2)
    assert coil_sense(t) is None
