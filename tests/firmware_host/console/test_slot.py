"""The command slot: one command at a time to the loop, every ack back to the server."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_host.commands import Ack, Command, Kind
from firmware_host.console.slot import ACK_SLOTS, MAX_POINTS, CommandSlot, ShmCommandSource


@pytest.fixture
def pair():
    loop_side = CommandSlot.create()
    server_side = CommandSlot.attach(loop_side.name)
    yield ShmCommandSource(loop_side), server_side
    server_side.close()
    loop_side.close()


def test_nothing_posted_polls_none(pair):
    source, _ = pair
    assert source.poll() is None
    assert source.poll() is None


def test_command_round_trip_with_args_name_and_time(pair):
    source, server = pair
    cmd = Command(seq=1, kind=Kind.MANUAL_INPUT, args=(40.0, 1.5, 11.0, 1.0), t_ns=123456789)
    assert server.post(cmd)
    got = source.poll()
    assert got == cmd
    assert source.poll() is None  # taken once


def test_path_points_round_trip_in_full(pair):
    source, server = pair
    rng = np.random.default_rng(3)
    pts = rng.uniform(-40, 40, size=(MAX_POINTS, 2))
    assert server.post(Command(seq=5, kind=Kind.SET_PATH, name="drawn", points_mm=pts))
    got = source.poll()
    assert got.kind is Kind.SET_PATH and got.name == "drawn" and got.seq == 5
    np.testing.assert_array_equal(got.points_mm, pts)
    # the next command without points carries none (no leftovers from the last one)
    assert server.post(Command(seq=6, kind=Kind.SET_PATH, name="O"))
    got = source.poll()
    assert got.points_mm is None and got.name == "O"


def test_server_cannot_overwrite_a_command_not_taken_yet(pair):
    source, server = pair
    assert server.post(Command(seq=1, kind=Kind.START))
    assert server.busy
    assert not server.post(Command(seq=2, kind=Kind.ESTOP))
    assert source.poll().kind is Kind.START
    assert not server.busy
    assert server.post(Command(seq=2, kind=Kind.ESTOP))
    assert source.poll().kind is Kind.ESTOP


def test_command_that_does_not_fit_is_refused_before_anything_is_written(pair):
    source, server = pair
    with pytest.raises(ValueError, match="points_mm"):
        server.post(Command(1, Kind.SET_PATH, points_mm=np.zeros((MAX_POINTS + 1, 2))))
    with pytest.raises(ValueError, match="name"):
        server.post(Command(1, Kind.SET_PATH, name="x" * 32))
    with pytest.raises(ValueError, match="args"):
        server.post(Command(1, Kind.MANUAL_INPUT, args=(0.0,) * 9))
    assert not server.busy and source.poll() is None


def test_ack_round_trip_in_order(pair):
    source, server = pair
    source.ack(Ack(1, True, "e-stop: coils at zero", 41))
    source.ack(Ack(2, False, "B 90 G above servo.b_max_gauss 80 G", -1))
    acks, nxt = server.acks_since(0)
    assert acks == [
        Ack(1, True, "e-stop: coils at zero", 41),
        Ack(2, False, "B 90 G above servo.b_max_gauss 80 G", -1),
    ]
    assert server.acks_since(nxt) == ([], nxt)


def test_long_message_is_cut_at_a_character_boundary(pair):
    source, server = pair
    source.ack(Ack(1, False, "é" * 150, 3))  # 300 bytes of UTF-8
    (ack,), _ = server.acks_since(0)
    assert ack.message == "é" * 100


def test_acks_beyond_the_ring_are_counted_as_dropped(pair):
    source, server = pair
    for n in range(ACK_SLOTS + 10):
        source.ack(Ack(n + 1, True, "ok", n))
    acks, nxt = server.acks_since(0)
    assert nxt == ACK_SLOTS + 10
    assert [a.seq for a in acks] == list(range(12, ACK_SLOTS + 11))
    assert server.acks_dropped == 11
